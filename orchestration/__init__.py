"""Co-simulation orchestration of the ODIN FMUs, in four layers (docs/architecture.md).

* :mod:`orchestration.core`: the engine (master, system files, scenarios, runs, results);
* :mod:`orchestration.studies`: what is computed from saved runs (metrics, the paper
  report, attribution, intervals over seeds, figures, plots);
* :mod:`orchestration.campaign`: Monte Carlo campaigns on Dask;
* :mod:`orchestration.interop`: SSP export, other FMI tools (libcosim, Ecos), benchmark;
* :mod:`orchestration.jobs`: jobs composed of the others (``odin-cosim paper``: the paper
  runs, the seed and sensitivity campaigns, the report);

beside them :mod:`orchestration.cli` (``odin-cosim``), :mod:`orchestration.config`
(where things are), :mod:`orchestration.errors` (the exceptions) and
:mod:`orchestration.procs` (leaving a process that loaded FMUs). Shipped data
(scenarios, systems, sweeps) is in ``orchestration/data/``.
"""
