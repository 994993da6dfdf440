"""Cross-check: one exported scenario in our master (Jacobi), libcosim and Ecos.

:func:`crosscheck` runs the ``.ssp`` of a scenario in each tool and returns the largest
absolute difference per output group (``plant.eta``, ``controller.thrust``, ...) of each
tool against our master; :func:`format_crosscheck` is the table ``odin-cosim
crosscheck`` prints. docs/interop.md gives the measured differences and what they mean.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..core.ssp import read_ssd
from .external import TOOLS
from .ssp import export_ssp, run_ssp


def group_of(column: str) -> str:
    """``plant.eta[3]`` -> ``plant.eta``: the vector an output belongs to."""
    return column.split("[", 1)[0]


def compare(ours: pd.DataFrame, theirs: pd.DataFrame, first: int = 0) -> dict[str, float]:
    """Largest absolute difference per output group over the common communication points.

    ``first=1`` leaves out the point after initialization (t0).

    Rows are matched by index (communication point k); the times of both tables
    must agree to within a nanosecond (they differ in the last bits: t0 + k h here,
    integer nanoseconds in libcosim, a running sum in Ecos).
    """
    n = min(len(ours), len(theirs))
    dt = np.abs(ours["time"].to_numpy()[:n] - theirs["time"].to_numpy()[:n]).max()
    if dt > 1e-9:
        raise ValueError(f"communication points differ by {dt} s")
    out: dict[str, float] = {}
    for col in ours.columns:
        if col == "time" or col not in theirs.columns:
            continue
        d = float(np.abs(ours[col].to_numpy(float)[first:n]
                         - theirs[col].to_numpy(float)[first:n]).max())
        g = group_of(col)
        out[g] = max(out.get(g, 0.0), d)
    out["time"] = float(dt)
    return out


def real_outputs(system) -> list[str]:
    """``instance.variable`` of every Real output of a system.

    libcosim's time-series observer records Real and Integer outputs only, so the
    comparisons with it (crosscheck, bench) use these.
    """
    from fmpy import read_model_description

    return [f"{name}.{v.name}" for name in system.components
            for v in read_model_description(str(system.fmu_path(name))).modelVariables
            if v.causality == "output" and v.type == "Real"]


def crosscheck(scenario, duration: float | None = None, tools=TOOLS, *,
               ssp: str | Path | None = None, keep: str | Path | None = None,
               rebuild_stale: bool = False) -> dict:
    """Run ``scenario`` exported to an ``.ssp`` in our master (Jacobi), libcosim and Ecos.

    Parameters
    ----------
    scenario : Scenario
        Exported with :func:`export_ssp` (``duration`` overrides its duration).
    tools : sequence of {"libcosim", "ecos"}
    ssp : path, optional
        Run this ``.ssp`` instead of exporting ``scenario`` (``scenario`` may then be None).
    keep : path, optional
        Where to write the exported ``.ssp`` (default: a temporary file).
    rebuild_stale : bool
        Rebuild the scenario's missing or stale project FMUs before exporting (the CLI).

    Returns
    -------
    dict
        ``differences``: tool -> {group: max |tool - ours|} (plus ``time``: the largest
        difference of the communication times); ``points``: communication points
        compared; ``runtime_s``: wall time per run; ``versions``; ``errors``: tool ->
        message of each tool that failed (then absent from ``differences``).
        ``differences_after_init``: as ``differences`` without the point t0.
    """
    from .external import run_ecos, run_libcosim, tool_versions

    unknown = [t for t in tools if t not in TOOLS]
    if unknown:
        raise ValueError(f"unknown tool(s) {unknown}; choose from {TOOLS}")
    runners = {"libcosim": run_libcosim, "ecos": run_ecos}
    with tempfile.TemporaryDirectory(prefix="odin-crosscheck-") as tmp:
        if ssp is None:
            if duration is not None:
                scenario = scenario.with_overrides(duration=duration)
            ssp = export_ssp(scenario, Path(keep) if keep else Path(tmp) / f"{scenario.name}.ssp",
                             rebuild_stale=rebuild_stale)
        else:
            ssp = Path(ssp)
        with read_ssd(ssp) as system:
            t0 = system.start_time or 0.0
            stop = system.stop_time if duration is None or scenario is None else t0 + duration
            t = time.perf_counter()
            ours = run_ssp(system, stop, "jacobi")
            elapsed = time.perf_counter() - t
            real = real_outputs(system)
        result: dict[str, Any] = {
            "ssp": str(ssp), "step": system.step, "start_time": t0, "stop_time": stop,
            "points": len(ours), "differences": {}, "differences_after_init": {}, "errors": {},
            "runtime_s": {"odin-cosim": elapsed},
        }
        ours = ours[["time"] + real]
        for tool in tools:
            t = time.perf_counter()
            try:
                theirs = runners[tool](ssp, stop, system.step, variables=real, start_time=t0)
            except RuntimeError as exc:
                result["errors"][tool] = str(exc)
                continue
            result["runtime_s"][tool] = time.perf_counter() - t
            if len(theirs) != len(ours):
                result["errors"][tool] = f"{len(theirs)} communication points, ours {len(ours)}"
                continue
            result["differences"][tool] = compare(ours, theirs)
            result["differences_after_init"][tool] = compare(ours, theirs, first=1)
        result["versions"] = tool_versions()
    return result


def format_crosscheck(result: dict) -> str:
    """The table ``odin-cosim crosscheck`` prints: one row per group, one column per tool."""
    tools = list(result["differences"])
    groups = sorted({g for d in result["differences"].values() for g in d if g != "time"})
    lines = [f"{result['points']} communication points, step {result['step']} s, "
             f"t = {result['start_time']:g} .. {result['stop_time']:g} s; "
             f"max |tool - odin-cosim (jacobi)|"]
    lines.append(f"{'group':28s}" + "".join(f"{t:>14s}{t + ' k>0':>14s}" for t in tools))
    for g in groups + ["time"]:
        lines.append(f"{g:28s}" + "".join(
            f"{result['differences'][t].get(g, float('nan')):14.3e}"
            f"{result['differences_after_init'][t].get(g, float('nan')):14.3e}" for t in tools))
    runtimes = ", ".join(f"{k} {v:.2f} s" for k, v in result["runtime_s"].items())
    lines.append(f"wall time: {runtimes}")
    for tool, err in result["errors"].items():
        lines.append(f"{tool}: FAILED: {err.splitlines()[0]}")
    return "\n".join(lines)
