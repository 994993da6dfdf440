"""Scenarios with components behind proxies: the remote runs of tests, scripts, benchmarks.

:func:`with_proxies` returns a scenario in which the named instances run proxy FMUs of
the FMUs they ran (each instance its own backend process, or a server's address), so
``run_scenario`` (our master), ``export_ssp`` (libcosim, Ecos) and anything else that takes
a scenario run them out of process with nothing else changed: same system, parameters,
seeds, step.
"""

from __future__ import annotations

from pathlib import Path

from ..core.scenario import Scenario
from ..core.read import read
from .proxy import build_proxy


def component_fmu(scenario: Scenario, instance: str) -> Path:
    """The FMU file ``instance`` runs in ``scenario`` (its component swaps applied), as the
    run's read stage finds it (:func:`orchestration.core.read.read`)."""
    from ..errors import ScenarioError

    setup = read(scenario)
    try:
        if setup.system.archive is not None:
            raise ScenarioError(f"{scenario.source}: the system is an .ssp archive; proxies are "
                                f"made from the FMUs of a system file (.ssd)")
        if instance not in setup.fmus:
            raise ScenarioError(f"{scenario.source}: no instance {instance!r}; instances: "
                                f"{list(setup.fmus)}")
        return Path(setup.fmus[instance])
    finally:
        setup.system.close()


def with_proxies(scenario: Scenario, instances, folder: str | Path,
                 connect: dict[str, str] | None = None, **build) -> Scenario:
    """``scenario`` with each of ``instances`` behind a proxy FMU written into ``folder``
    (``connect[instance]``: a server's address; else an own backend per instance).
    ``build``: further arguments of :func:`~orchestration.remote.proxy.build_proxy`."""
    folder = Path(folder)
    swaps = {}
    for inst in instances:
        fmu = component_fmu(scenario, inst)
        out = folder / inst / fmu.name
        build_proxy(fmu, out, connect=(connect or {}).get(inst), **build)
        swaps[inst] = str(out)
    return scenario.with_overrides(components=swaps)
