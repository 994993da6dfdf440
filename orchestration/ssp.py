"""SSP 1.0 archives of scenarios, and the cross-check against libcosim and Ecos.

:func:`export_ssp` writes one ``.ssp`` file that holds everything a scenario needs:
``SystemStructure.ssd`` (components with sources ``resources/<Model>.fmu``, the
connections, every parameter of the scenario inline in one parameter set named
``parameters``, the DefaultExperiment start and stop time and the OSP
``FixedStepAlgorithm`` annotation with the step) and the FMUs under ``resources/``.
Our master, libcosim and Ecos all run that file as it is (:func:`run_ssp` for ours).

:func:`crosscheck` runs one exported scenario in our master (Jacobi), libcosim and
Ecos and returns the largest absolute difference per output group (``plant.eta``,
``controller.thrust``, ...) of each tool against our master.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import numpy as np
import pandas as pd

from .system import NS, Component, System, read_ssd, write_ssd

TOOLS = ("libcosim", "ecos")
SSD_NAME = "SystemStructure.ssd"


def _typed(value: Any, kind: str) -> Any:
    """A parameter value converted to the FMU variable's type (TOML ``4`` for a Real)."""
    if kind == "Real":
        return float(value)
    if kind in ("Integer", "Enumeration"):
        return int(value)
    if kind == "Boolean":
        return bool(value)
    return str(value)


def _atomic_zip(out_file: Path, members: dict[str, Path]) -> Path:
    """Write a zip of ``{archive name: file}`` to ``out_file`` via a temp file + rename."""
    out_file.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out_file.name}.", suffix=".tmp", dir=out_file.parent)
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
            for arcname, path in members.items():
                z.write(path, arcname)
        os.replace(tmp, out_file)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out_file


def export_ssp(scenario, out_file: str | Path) -> Path:
    """Write ``scenario`` as a self-contained SSP 1.0 archive ``out_file``.

    Parameters are those the master would apply (:func:`orchestration.run.build_master`:
    system file, then scenario, then the seed), each converted to its FMU variable's
    type. The step goes into the OSP annotation, ``start_time`` and
    ``start_time + duration`` into ``ssd:DefaultExperiment``. The coupling scheme is
    not part of SSP: libcosim and Ecos always use Jacobi.
    """
    from .run import build_master

    out_file = Path(out_file)
    master = build_master(scenario)
    system = master.system
    components, sources, members = {}, {}, {}
    for name, comp in system.components.items():
        md = master._mds[name]
        kinds = {v.name: v.type for v in md.modelVariables}
        params = {p: _typed(v, kinds[p]) for p, v in master.parameters[name].items()}
        components[name] = Component(name, comp.source, params)
        member = f"resources/{md.modelName}.fmu"
        sources[name] = member
        members[member] = system.fmu_path(name)
    exported = System(system.name, components, list(system.connections), system.base,
                      scenario.step, scenario.start_time, scenario.start_time + scenario.duration)
    with tempfile.TemporaryDirectory(prefix="odin-ssp-") as tmp:
        ssd = write_ssd(exported, Path(tmp) / SSD_NAME, sources=sources)
        _add_connectors(ssd, master._mds)
        return _atomic_zip(out_file, {SSD_NAME: ssd, **members})


def _add_connectors(ssd: Path, mds: dict[str, Any]) -> None:
    """Declare every input and output of each component as an ``ssd:Connector``.

    libcosim and Ecos resolve a connection's ends through the component's connectors
    (``No connector named ...`` otherwise); SSP puts ``ssd:Connectors`` first.
    """
    tree = ET.parse(ssd)
    for comp in tree.getroot().iter(f"{{{NS['ssd']}}}Component"):
        md = mds[comp.get("name")]
        connectors = ET.Element(f"{{{NS['ssd']}}}Connectors")
        for v in md.modelVariables:
            if v.causality in ("input", "output"):
                c = ET.SubElement(connectors, f"{{{NS['ssd']}}}Connector", name=v.name,
                                  kind=v.causality)
                kind = "Integer" if v.type == "Enumeration" else v.type
                ET.SubElement(c, f"{{{NS['ssc']}}}{kind}")
        comp.insert(0, connectors)
    ET.indent(tree.getroot())
    tree.write(ssd, encoding="utf-8", xml_declaration=True)


def swap_source(ssp: str | Path, instance: str, fmu: str | Path, out_file: str | Path) -> dict:
    """Copy ``ssp`` to ``out_file`` with component ``instance`` running ``fmu`` instead.

    Only the component's ``source`` changes (to ``resources/<file name>``, the FMU
    is added to the archive), plus one thing our master needs: parameter bindings
    naming a variable the new FMU does not have are removed (libcosim and Ecos only
    log a warning for those, our master rejects them). Returns
    ``{"source": new source, "dropped": [parameter names removed]}``.
    """
    from fmpy import read_model_description

    ssp, fmu, out_file = Path(ssp), Path(fmu), Path(out_file)
    have = {v.name for v in read_model_description(str(fmu)).modelVariables}
    source = f"resources/{fmu.name}"
    dropped: list[str] = []
    with tempfile.TemporaryDirectory(prefix="odin-ssp-") as tmp:
        tmp = Path(tmp)
        with zipfile.ZipFile(ssp) as z:
            z.extractall(tmp)
            names = z.namelist()
        tree = ET.parse(tmp / SSD_NAME)
        comp = next((c for c in tree.getroot().iter(f"{{{NS['ssd']}}}Component")
                     if c.get("name") == instance), None)
        if comp is None:
            raise ValueError(f"{ssp}: no component {instance!r}")
        comp.set("source", source)
        for params in comp.iter(f"{{{NS['ssv']}}}Parameters"):
            for p in list(params):
                if p.get("name") not in have:
                    params.remove(p)
                    dropped.append(p.get("name"))
        tree.write(tmp / SSD_NAME, encoding="utf-8", xml_declaration=True)
        shutil.copyfile(fmu, tmp / source)
        members = {n: tmp / n for n in names if not n.endswith("/")}
        members[source] = tmp / source
        _atomic_zip(out_file, members)
    return {"source": source, "dropped": dropped}


def run_ssp(ssp: str | Path, stop_time: float | None = None, scheme: str = "jacobi",
            variables: list[str] | None = None) -> pd.DataFrame:
    """Run an ``.ssp`` (or ``.ssd``) in our master, with its own step, start time and parameters.

    Returns a table like :func:`orchestration.external.run_libcosim`: ``time`` and one
    column per ``instance.variable`` (default every output), row 0 after
    initialization, row k after k steps. ``stop_time`` defaults to the
    DefaultExperiment's.
    """
    from .master import Master, MasterError

    system = read_ssd(ssp)
    if system.step is None:
        raise MasterError(f"{ssp}: no OSP FixedStepAlgorithm baseStepSize (the step)")
    t0 = system.start_time or 0.0
    stop = system.stop_time if stop_time is None else stop_time
    if stop is None:
        raise MasterError(f"{ssp}: no stop time given and none in the DefaultExperiment")
    n = int(round((stop - t0) / system.step))
    master = Master(system, system.step, t0, scheme)
    t_start = time.perf_counter()
    try:
        master.setup()
        names = master.output_names
        cols = list(range(len(names))) if variables is None else [names.index(v) for v in variables]
        times = np.empty(n + 1)
        rows = np.empty((n + 1, len(cols)))
        times[0], rows[0] = master.time, master.values[cols]
        for k in range(1, n + 1):
            master.step()
            times[k], rows[k] = master.time, master.values[cols]
    finally:
        master.close()
    df = pd.DataFrame(rows, columns=[names[i] for i in cols])
    df.insert(0, "time", times)
    df.attrs.update(tool="odin-cosim", scheme=scheme, run_s=time.perf_counter() - t_start)
    return df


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
               ssp: str | Path | None = None, keep: str | Path | None = None) -> dict:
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
            ssp = export_ssp(scenario, Path(keep) if keep else Path(tmp) / f"{scenario.name}.ssp")
        else:
            ssp = Path(ssp)
        system = read_ssd(ssp)
        t0 = system.start_time or 0.0
        stop = system.stop_time if duration is None or scenario is None else t0 + duration
        t = time.perf_counter()
        ours = run_ssp(ssp, stop, "jacobi")
        result: dict[str, Any] = {
            "ssp": str(ssp), "step": system.step, "start_time": t0, "stop_time": stop,
            "points": len(ours), "differences": {}, "differences_after_init": {}, "errors": {},
            "runtime_s": {"odin-cosim": time.perf_counter() - t},
        }
        real = real_outputs(system)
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
