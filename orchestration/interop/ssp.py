"""SSP 1.0 archives of scenarios: export, controller swap, and running one in our master.

:func:`export_ssp` writes one ``.ssp`` file that holds everything a scenario needs:
``SystemStructure.ssd`` (components with sources ``resources/<Model>.fmu``, the
connections, every parameter of the scenario inline in one parameter set named
``parameters``, the DefaultExperiment start and stop time and the OSP
``FixedStepAlgorithm`` annotation with the step) and the FMUs under ``resources/``.
Our master, libcosim and Ecos all run that file as it is (:func:`run_ssp` for ours).

The cross-check against libcosim and Ecos is in :mod:`.crosscheck`.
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

from ..core.system import NS, Component, System, read_ssd, write_ssd
from ..core.validate import to_fmi_type

SSD_NAME = "SystemStructure.ssd"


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

    Parameters are those the master would apply (:func:`orchestration.core.run.build_master`:
    system file, then scenario, then the seed), each converted to its FMU variable's
    type. The step goes into the OSP annotation, ``start_time`` and
    ``start_time + duration`` into ``ssd:DefaultExperiment``. The coupling scheme is
    not part of SSP: libcosim and Ecos always use Jacobi.
    """
    from ..core.run import build_master

    out_file = Path(out_file)
    master = build_master(scenario)
    system = master.system
    components, sources, members = {}, {}, {}
    for name, comp in system.components.items():
        md = master.model_descriptions[name]
        kinds = {v.name: v.type for v in md.modelVariables}
        params = {p: to_fmi_type(v, kinds[p]) for p, v in master.parameters[name].items()}
        components[name] = Component(name, comp.source, params)
        member = f"resources/{md.modelName}.fmu"
        sources[name] = member
        members[member] = master.fmu_path(name)
    exported = System(system.name, components, list(system.connections), system.base,
                      scenario.step, scenario.start_time, scenario.start_time + scenario.duration)
    with tempfile.TemporaryDirectory(prefix="odin-ssp-") as tmp:
        ssd = write_ssd(exported, Path(tmp) / SSD_NAME, sources=sources)
        _add_connectors(ssd, master.model_descriptions)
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

    Returns a table like :func:`orchestration.interop.external.run_libcosim`: ``time`` and one
    column per ``instance.variable`` (default every output), row 0 after
    initialization, row k after k steps. ``stop_time`` defaults to the
    DefaultExperiment's.
    """
    from ..core.master import Master
    from ..errors import MasterError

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
