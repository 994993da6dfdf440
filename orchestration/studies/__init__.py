"""What is computed from saved runs: metrics, the paper report, its figures, the seed and
grid studies.

:mod:`.metrics` (Table-1 norms, tracking metrics, the per-run campaign row),
:mod:`.experiments` (the paper's experiments and published numbers), :mod:`.attribution`
(where the Table-1 thrust goes), :mod:`.uncertainty` (intervals over seeds), :mod:`.seeds`
(Table 1 over a campaign's seeds), :mod:`.fingerprint` (the per-thruster pattern and its
distance to the paper's), :mod:`.assumptions` (the grid: readings of the paper's conditions
and our open choices, ``orchestration/data/studies/readings.toml``), :mod:`.paper` (the report of ``odin-cosim paper``), :mod:`.figures` (Figs. 2-6 and
the study figures), :mod:`.plot` (``odin-cosim plot``). Everything reads saved run or
campaign directories, so it can be recomputed; what runs them is :mod:`orchestration.jobs`.
A new study is a module here.
"""
