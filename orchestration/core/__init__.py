"""The co-simulation engine: the master, system files, scenarios, runs and their results.

``core`` imports nothing of ``orchestration`` above it (only :mod:`orchestration.config`
and :mod:`orchestration.errors` beside it); studies, campaigns and interop build on it.

Modules: :mod:`.master` (the algorithm), :mod:`.system` (SSP 1.0 systems and wiring
checks), :mod:`.scenario` (TOML scenarios), :mod:`.run` (one run: master, recorder,
metadata), :mod:`.results` (parquet/CSV, ``run.json``), :mod:`.checks` (FMU contract),
:mod:`.fmi` (FMI 2.0/3.0 instances and callbacks), :mod:`.archive` (safe extraction of
``.ssp`` archives), :mod:`.ssd_check` (SSP 1.0 schema and wiring checks of system files),
:mod:`.inputs` (input files), :mod:`.freshness` (stale FMUs), :mod:`.validate` (validators
shared by all of them).
"""
