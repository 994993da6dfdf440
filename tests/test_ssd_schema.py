"""System files against the SSP 1.0 XML schema, and what fmpy's own SSP runner makes of ours.

Expected values: the normative SSP 1.0 XSD files (XML Schema 1.0) that fmpy ships in
``fmpy/ssp/schema/``, validated with lxml (:mod:`orchestration.core.ssp.schema`); the
units and exponents of the FMUs' model descriptions (``odin_model.names.UNIT_EXPONENTS``);
our master's Jacobi run of the same archive (``run_ssp``) for fmpy.ssp.
"""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy import read_model_description

from odin_model.names import UNIT_EXPONENTS
from orchestration import config
from orchestration.core.scenario import list_scenarios, load_scenario
from orchestration.core.ssp.schema import schema_dir, schema_problems, validate_ssd
from orchestration.core.ssp import (
    NS,
    Component,
    Connection,
    Connector,
    FmuPin,
    System,
    Unit,
    connectors_of,
    read_ssd,
    write_ssd,
)
from orchestration.errors import ScenarioError
from orchestration.interop.ssp import export_ssp, run_ssp

SHIPPED = sorted(config.SYSTEM_DIR.glob("*.ssd"))


def test_lxml_and_the_ssp_schema_are_there():
    import lxml  # noqa: F401  (fmpy depends on it)

    for name in ("SystemStructureDescription.xsd", "SystemStructureCommon.xsd",
                 "SystemStructureParameterValues.xsd"):
        assert (schema_dir() / name).is_file()


@pytest.mark.parametrize("path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_every_shipped_ssd_is_valid_against_the_ssp_1_0_xsd(path):
    assert schema_problems(path) == []


@pytest.mark.parametrize("path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_every_shipped_ssd_passes_every_check_with_the_built_fmus(path):
    assert validate_ssd(path) == []


@pytest.mark.parametrize("path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_connectors_are_the_fmus_inputs_and_outputs_with_their_units(path):
    system = read_ssd(path)
    for name, comp in system.components.items():
        md = read_model_description(str(system.fmu_path(name)))
        assert comp.connectors == connectors_of(md), name
        for con in comp.connectors:
            if con.type == "Real":
                assert con.unit and system.units[con.unit] == Unit(con.unit, **UNIT_EXPONENTS[con.unit])


def _exportable():
    out = []
    for name in list_scenarios():
        try:
            load_scenario(name)
            out.append(name)
        except ScenarioError:  # pragma: no cover - a shipped base that does not run alone
            pass
    return out


@pytest.fixture(scope="module")
def exported(tmp_path_factory, fmu_paths) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("exported")
    return {name: export_ssp(load_scenario(name), folder / f"{name}.ssp") for name in _exportable()}


@pytest.mark.parametrize("scenario", _exportable())
def test_the_export_of_every_shipped_scenario_is_valid(exported, scenario):
    ssp = exported[scenario]
    with zipfile.ZipFile(ssp) as z:
        ssd = z.read("SystemStructure.ssd")
    tmp = ssp.with_suffix(".ssd")
    tmp.write_bytes(ssd)
    assert schema_problems(tmp) == []
    assert validate_ssd(ssp) == []  # and its FMUs, pins, wiring and connector units


@pytest.mark.parametrize("scenario", _exportable())
def test_exported_connectors_carry_the_fmu_units(exported, scenario):
    with read_ssd(exported[scenario]) as system:
        for name, comp in system.components.items():
            md = read_model_description(str(system.fmu_path(name)))
            units = {v.name: v.unit for v in md.modelVariables}
            reals = [c for c in comp.connectors if c.type == "Real"]
            assert reals and all(c.unit == units[c.name] for c in reals), name
            assert {c.name for c in comp.connectors} == {
                v.name for v in md.modelVariables if v.causality in ("input", "output")}
        used = {c.unit for comp in system.components.values() for c in comp.connectors if c.unit}
        assert set(system.units) == used
        for u in used:
            assert system.units[u] == Unit(u, **UNIT_EXPONENTS[u]), u


def test_the_writer_output_is_valid_and_round_trips(tmp_path, fmu_paths):
    md = read_model_description(str(fmu_paths["OdinPlant"]))
    alone = System("alone", {"plant": Component("plant", "OdinPlant.fmu", {"m": 126.0, "substeps": 2,
                                                                         "restoring": True},
                                                connectors_of(md),
                                                FmuPin("a" * 64, "{g}", "system file"))},
                   [], step=0.01, start_time=0.0)
    path = write_ssd(alone, tmp_path / "alone.ssd")
    root = ET.parse(path).getroot()
    assert root.find("ssd:System/ssd:Connections", NS) is None   # not an empty element
    assert schema_problems(path) == []
    back = read_ssd(path)
    assert back.components["plant"].connectors == connectors_of(md)
    assert back.components["plant"].pin == FmuPin("a" * 64, "{g}", "system file")
    assert back.components["plant"].parameters == {"m": 126.0, "substeps": 2, "restoring": True}
    assert set(back.units) == {c.unit for c in connectors_of(md) if c.unit}
    # A system without components or connectors is valid, too.
    assert schema_problems(write_ssd(System("empty", {}, []), tmp_path / "empty.ssd")) == []


def test_validate_ssd_names_each_problem(tmp_path, fmu_paths):
    # The shipped plant_only.ssd as it was: an empty ssd:Connections fails the XSD.
    old = (config.SYSTEM_DIR / "plant_only.ssd").read_text()
    old = old.replace("  </ssd:System>", "    <ssd:Connections />\n  </ssd:System>")
    (tmp_path / "old.ssd").write_text(old)
    problems = validate_ssd(tmp_path / "old.ssd")
    assert len(problems) == 1 and "Connections" in problems[0] and "Missing child" in problems[0]
    assert problems[0].startswith(f"{tmp_path / 'old.ssd'}:")

    # A connection through an undeclared connector, a connector in degrees on a radian
    # variable, a unit without a definition.
    md = read_model_description(str(fmu_paths["OdinPlant"]))
    cons = [c if c.name != "eta[4]" else Connector("eta[4]", "output", "Real", "deg")
            for c in connectors_of(md) if c.name != "thrust[1]"]
    system = System("s", {"p0": Component("p0", "OdinPlant.fmu", connectors=cons),
                          "p1": Component("p1", "OdinPlant.fmu", connectors=connectors_of(md))},
                    [Connection("p1", "eta[1]", "p0", "thrust[1]")],
                    units={"deg": Unit("deg", rad=1, factor=0.017453292519943295)})
    path = write_ssd(system, tmp_path / "s.ssd")
    problems = validate_ssd(path)
    assert any("p0 declares no connector 'thrust[1]'" in p for p in problems), problems
    assert any("connector p0.eta[4]: unit 'deg', the FMU variable's is 'rad'" in p
               for p in problems), problems
    text = path.read_text().replace('<ssc:Unit name="deg">', '<ssc:Unit name="degree">')
    path.write_text(text)
    assert any("unit 'deg' is not defined in ssd:Units" in p for p in validate_ssd(path))
    assert validate_ssd(tmp_path / "nowhere.ssd") == [f"{tmp_path / 'nowhere.ssd'}: no such file"]


def test_fmpy_reads_our_archive_with_its_schema_check(exported):
    from fmpy.ssp.ssd import read_ssd as fmpy_read_ssd

    ssd = fmpy_read_ssd(str(exported["lawnmower-hinf"]), validate=True)  # raises on an XSD error
    names = {c.name for c in ssd.system.elements}
    assert names == {"reference", "current", "controller", "plant"}


# ------------------------------------------------------------------ fmpy.ssp.simulate_ssp
FMPY_CHILD = r"""
import json, sys
import fmpy.ssp.simulation as S
from fmpy.ssp.ssd import Parameter, ParameterSet

archive, mode, stop, step = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4])
kw = {}
if mode in ("initialized", "initialized+parameters"):
    # What fmpy.ssp.simulate_ssp lacks: the connectors start from the outputs after
    # initialization, propagated once along the connections, instead of 0.0.
    pairs = []
    get_connections = S.get_connections
    S.get_connections = lambda system: pairs.extend(get_connections(system)) or pairs
    instantiate = S.instantiate_fmu
    def instantiate_and_read(component, *a, **k):
        instantiate(component, *a, **k)
        for c in component.connectors:
            if c.kind == "output":
                c.value = S.get_value(component, c.name)
    S.instantiate_fmu = instantiate_and_read
    do_step, first = S.do_step, [True]
    def propagate_then_step(component, t, h):
        if first[0]:
            first[0] = False
            for a, b in pairs:
                b.value = a.value
        do_step(component, t, h)
    S.do_step = propagate_then_step
if mode == "initialized+parameters":
    # fmpy applies only the parameter_set argument, never the SSD's bindings; Booleans
    # as numbers (its set_value takes value != 0.0).
    from orchestration.core.ssp import read_ssd
    with read_ssd(archive) as system:
        kw["parameter_set"] = ParameterSet(name="p", parameters=[
            Parameter(name=f"{c}.{p}", value=float(v) if isinstance(v, bool) else v)
            for c, comp in system.components.items() for p, v in comp.parameters.items()])
out = {"mode": mode}
try:
    r = S.simulate_ssp(archive, stop_time=stop, step_size=step, **kw)
    out.update(ok=True, time=r["time"].tolist(),
               eta=[r[f"plant.eta[{i}]"].tolist() for i in range(1, 7)])
except Exception as exc:
    out.update(ok=False, error=f"{type(exc).__name__}: {exc}")
print(json.dumps(out))
sys.stdout.flush()
import os
os._exit(0)  # fmpy unloads the FMU libraries: a pythonfmu host must not tear down
"""


def _fmpy(archive: Path, mode: str, stop: float, step: float) -> tuple[dict, str]:
    proc = subprocess.run([sys.executable, "-c", FMPY_CHILD, str(archive), mode, str(stop),
                           str(step)], capture_output=True, text=True, timeout=300,
                          check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.strip().splitlines()
    return json.loads(lines[-1]), "\n".join(lines[:-1])


@pytest.mark.slow
def test_fmpy_ssp_cannot_run_our_archive_and_why(exported):
    """fmpy 0.3's ``fmpy.ssp.simulate_ssp`` (fmpy/ssp/simulation.py) sets every connector to
    0.0 before the loop and every input connector into its FMU before each doStep, the
    first one included, so the controller gets region_scale = 0 at t0 and refuses. Nothing
    in an SSP 1.0 file can change that (SSP 1.0 connectors have no start value, and the
    SSD's parameter bindings are never applied). With the connectors started from the
    outputs after initialization (patched here), and the parameters passed as
    ``parameter_set``, it reproduces our Jacobi run (one row later: it labels each row
    with the time at the start of the step).
    """
    archive = exported["lawnmower-hinf"]
    stop, step = 1.0, 0.01
    plain, messages = _fmpy(archive, "plain", stop, step)
    assert not plain["ok"] and "fmi2DoStep" in plain["error"]
    assert "fmi2DoStep at t = 0 s refused: region_scale[1] must be finite and > 0" in messages
    assert "got 0.0" in messages

    ours = run_ssp(archive, stop)[[f"plant.eta[{i}]" for i in range(1, 7)]].to_numpy()
    defaults, _ = _fmpy(archive, "initialized", stop, step)
    assert defaults["ok"], defaults.get("error")
    eta = np.array(defaults["eta"]).T
    assert np.abs(eta - ours[1:len(eta) + 1]).max() > 1e-6   # the bindings were ignored

    fixed, _ = _fmpy(archive, "initialized+parameters", stop, step)
    assert fixed["ok"], fixed.get("error")
    eta = np.array(fixed["eta"]).T
    assert len(eta) == int(round(stop / step))
    assert fixed["time"][0] == 0.0
    assert np.abs(eta - ours[1:]).max() < 1e-12
