"""The co-simulation engine: the master, system files, scenarios, runs and their results.

``core`` imports nothing of ``orchestration`` above it (only :mod:`orchestration.config`
and :mod:`orchestration.errors` beside it); studies, campaigns and interop build on it.

Modules: :mod:`.master` (the algorithm), :mod:`.ssp` (SSP 1.0 systems: data model,
reader, writer, schema checks, archives), :mod:`.check` (a set-up against the FMUs),
:mod:`.scenario` (TOML scenarios), :mod:`.run` (one run: master, recorder, metadata),
:mod:`.results` (parquet/CSV, ``run.json``), :mod:`.checks` (FMU contract), :mod:`.fmi`
(FMI 2.0/3.0 instances and callbacks), :mod:`.inputs` (input files), :mod:`.freshness`
(stale FMUs), :mod:`.validate` (validators shared by all of them).
"""
