"""Monte Carlo campaigns (docs/sweep.md): many runs of a scenario on Dask.

:mod:`.spec` (the sweep file), :mod:`.plan` (its runs, their ids, what a resume keeps),
:mod:`.dataset` (verifying a kept run, the parquet dataset of the complete runs),
:mod:`.launch` (one run in a process of its own: the Dask task), :mod:`.preload` (what a
worker's fork server imports once for all its runs), :mod:`.worker` (the body of a run
process), :mod:`.executor` (the campaign on a cluster, options, signals, the summary),
:mod:`.report` (distributions and paired ratios). Builds on :mod:`orchestration.core`
and the metrics of :mod:`orchestration.studies.metrics`.
"""
