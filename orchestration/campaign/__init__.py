"""Monte Carlo campaigns (docs/sweep.md): many runs of a scenario on Dask.

:mod:`.spec` (the sweep file), :mod:`.plan` (its runs, their ids, what a resume keeps),
:mod:`.launch` (one run in a process of its own: the Dask task), :mod:`.worker` (the
body of that process), :mod:`.executor` (the campaign on a cluster, the summary),
:mod:`.report` (distributions and paired ratios). Builds on :mod:`orchestration.core`
and the metrics of :mod:`orchestration.studies.metrics`.
"""
