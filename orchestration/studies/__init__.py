"""What is computed from runs: metrics, the paper reproduction, figures, sensitivity.

:mod:`.metrics` (Table-1 norms, tracking metrics, the per-run campaign row),
:mod:`.experiments` (the paper's experiments and published numbers), :mod:`.paper`
(``odin-cosim paper``: run, Table 1, summary), :mod:`.figures` (Figs. 2-6),
:mod:`.sensitivity` (the Table-1 ratio under overrides). Everything is computed from
saved run directories, so it can be recomputed. A new study is a module here.
"""
