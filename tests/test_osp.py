"""OSP-IS files ``<ModelName>_OspModelDescription.xml``: content; libcosim connects by group.

The structural checks mirror OSP-IS 1.0's schema where it constrains what we write
(root, version, element order, at most three variables in a physical group, unique
names, units defined) and the OSP validator's rules (each variable exists in the FMU,
with the same unit; one causality per group; a group connection joins groups of one
type and opposite causality). The end-to-end test has libcosim load an
``OspSystemStructure.xml`` of the closed loop wired only by ``VariableGroupConnection``
and compares its run with libcosim's run of the shipped ``closed_loop.ssd``.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
from fmpy import read_model_description

from fmus import FMUS
from fmus.osp import MAX_PHYSICAL, OSP_NS, SUFFIX, TYPE_ORDER, osp_path
from odin_model.names import UNIT_EXPONENTS
from orchestration.config import SYSTEM_DIR
from orchestration.interop.external import _child_env, run_libcosim
from orchestration.interop.ssp import _add_connectors

Q = f"{{{OSP_NS}}}"
STEP, STEPS = 0.01, 30
#: The closed loop's components (as in closed_loop.ssd).
COMPONENTS = {"reference": "LawnmowerReference", "current": "OceanCurrent",
              "controller": "RegionHinfController", "plant": "OdinPlant"}


def _md(fmu: Path) -> dict[str, dict]:
    """Name -> causality and unit, FMI 2.0 (``<ScalarVariable><Real unit=>``) or FMI 3.0
    (``<Float64 unit=>``)."""
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    return {v.get("name"): {"causality": v.get("causality", "local"),
                            "unit": v[0].get("unit") if v.tag == "ScalarVariable" else v.get("unit")}
            for v in root.find("ModelVariables")}


def _groups(osp_file: Path) -> dict[str, tuple[str, list[tuple[str, str]]]]:
    """Group name -> (OSP type, [(ref, unit)])."""
    root = ET.parse(osp_file).getroot()
    return {g.get("name"): (g.tag.removeprefix(Q),
                            [(v.get("ref"), v.get("unit")) for v in g.findall(f"{Q}Variable")])
            for g in root.find(f"{Q}VariableGroups")}


@pytest.fixture(params=["2", "3"])
def built(request) -> Path:
    """The folder of the FMI 2.0 build, then of the FMI 3.0 build (both get OSP files)."""
    return request.getfixturevalue("fmu_dir" if request.param == "2" else "fmu3_dir")


@pytest.mark.parametrize("model", list(FMUS))
def test_osp_file_is_well_formed_and_matches_the_fmu(built, model):
    fmu_dir = built
    fmu = fmu_dir / f"{model}.fmu"
    path = fmu_dir / f"{model}{SUFFIX}"
    assert osp_path(fmu) == path and path.is_file(), "the build writes it beside the FMU"
    root = ET.parse(path).getroot()
    assert root.tag == f"{Q}OspModelDescription" and root.get("version") == "1.0"
    assert [c.tag for c in root] == [f"{Q}UnitDefinitions", f"{Q}VariableGroups"]
    units = {u.get("name"): u.find(f"{Q}BaseUnit").attrib
             for u in root.find(f"{Q}UnitDefinitions")}
    for name, base in units.items():
        assert {k: int(v) for k, v in base.items()} == UNIT_EXPONENTS[name]

    elements = list(root.find(f"{Q}VariableGroups"))
    assert elements, "every FMU has grouped inputs or outputs"
    order = [TYPE_ORDER.index(g.tag.removeprefix(Q)) for g in elements]
    assert order == sorted(order), "VariableGroupsType is an xs:sequence: types in schema order"
    names = [g.get("name") for g in elements]
    assert len(names) == len(set(names)), "group names are unique per file"

    md = _md(fmu)
    for g in elements:
        kind = g.tag.removeprefix(Q)
        assert list(g) and all(v.tag == f"{Q}Variable" for v in g)
        if kind != "Generic":
            assert len(g) <= MAX_PHYSICAL, f"{g.get('name')}: OSP-IS allows <= 3 variables"
        causalities = set()
        for v in g:
            ref, unit = v.get("ref"), v.get("unit")
            assert ref in md, f"{model}: {ref} is not a variable of the FMU"
            assert unit == md[ref]["unit"] and unit in units, f"{model}: {ref} unit {unit}"
            causalities.add(md[ref]["causality"])
        assert len(causalities) == 1 and causalities <= {"input", "output"}, g.get("name")


@pytest.mark.parametrize("model", list(FMUS))
def test_fmi3_builds_get_the_same_groups_as_fmi2_builds(fmu_dir, fmu3_dir, model):
    # Expected: the FMI 2.0 build's file (the variables have the same names, causalities and
    # units in both versions, so the groups must be the same, in the same order); an empty
    # file (what FMI 3.0 builds got before) fails the first assertion.
    two, three = (_groups(d / f"{model}{SUFFIX}") for d in (fmu_dir, fmu3_dir))
    assert two and list(three.items()) == list(two.items())
    # and so the whole file, unit definitions included, byte for byte
    assert (fmu3_dir / f"{model}{SUFFIX}").read_bytes() == (fmu_dir / f"{model}{SUFFIX}").read_bytes()


def test_every_input_of_every_fmu_is_in_a_group(fmu_dir):
    """Only scalars are left for plain VariableConnections: no FMU has one as input."""
    for model in FMUS:
        grouped = {ref for _, vs in _groups(fmu_dir / f"{model}{SUFFIX}").values() for ref, _ in vs}
        inputs = {n for n, d in _md(fmu_dir / f"{model}.fmu").items() if d["causality"] == "input"}
        assert inputs <= grouped, f"{model}: ungrouped inputs {sorted(inputs - grouped)}"


def group_connections(fmu_dir: Path) -> list[tuple[str, str, str]]:
    """(output component, input component, group): every output group meets the
    input group of the same name in another component."""
    groups, causality = {}, {}
    for comp, model in COMPONENTS.items():
        groups[comp] = _groups(fmu_dir / f"{model}{SUFFIX}")
        md = _md(fmu_dir / f"{model}.fmu")
        causality[comp] = {g: md[vs[0][0]]["causality"] for g, (_, vs) in groups[comp].items()}
    out = []
    for a in COMPONENTS:
        for b in COMPONENTS:
            for name, (kind, vs) in groups[a].items():
                if causality[a][name] == "output" and causality[b].get(name) == "input":
                    assert groups[b][name][0] == kind, f"{a}.{name} and {b}.{name}: one type"
                    assert len(groups[b][name][1]) == len(vs)
                    out.append((a, b, name))
    return out


def test_group_connections_give_the_closed_loop_wiring(fmu_dir):
    """Connecting by group name wires exactly the variables closed_loop.ssd connects."""
    by_group = set()
    for a, b, name in group_connections(fmu_dir):
        ga = _groups(fmu_dir / f"{COMPONENTS[a]}{SUFFIX}")[name][1]
        gb = _groups(fmu_dir / f"{COMPONENTS[b]}{SUFFIX}")[name][1]
        by_group |= {(a, ra, b, rb) for (ra, _), (rb, _) in zip(ga, gb)}
    ssd = ET.parse(SYSTEM_DIR / "closed_loop.ssd").getroot()
    shipped = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
                c.get("endConnector")) for c in ssd.iter() if c.tag.endswith("}Connection")}
    assert by_group == shipped


def osp_system_structure(fmu_dir: Path) -> str:
    sims = "".join(f'<Simulator name="{c}" source="{m}.fmu"/>' for c, m in COMPONENTS.items())
    conns = "".join(
        f'<VariableGroupConnection><VariableGroup simulator="{a}" name="{g}"/>'
        f'<VariableGroup simulator="{b}" name="{g}"/></VariableGroupConnection>'
        for a, b, g in group_connections(fmu_dir))
    return f"""<?xml version="1.0" encoding="utf-8"?>
<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">
  <StartTime>0.0</StartTime>
  <BaseStepSize>{STEP}</BaseStepSize>
  <Algorithm>fixedStep</Algorithm>
  <Simulators>{sims}</Simulators>
  <Connections>{conns}</Connections>
</OspSystemStructure>
"""


# The child: libcosimpy loads the OspSystemStructure.xml and records the plant's
# pose after initialization and after every step. It leaves with os._exit, as
# orchestration.interop.external does: unloading pythonfmu libraries crashes Python.
CHILD = r"""
import json, os, sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
log_output_level(CosimLogLevel.WARNING)
path, steps, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
ex = CosimExecution.from_osp_config_file(path)
index = {s.name.decode(): s.index for s in ex.slave_infos()}
vr = {d.name.decode(): d.reference for d in ex.slave_variables(index["plant"])}
refs = [vr[f"eta[{i}]"] for i in range(1, 7)]
obs = CosimObserver.create_last_value()
ex.add_observer(obs)
rows = []
for k in range(steps):
    assert ex.step(1)
    rows.append(obs.last_real_values(index["plant"], refs))
json.dump({"rows": rows}, open(out, "w"))
sys.stdout.flush()
os._exit(0)
"""


@pytest.mark.skipif(importlib.util.find_spec("libcosimpy") is None,
                    reason="libcosimpy not installed")
@pytest.mark.interop
def test_libcosim_runs_the_closed_loop_connected_by_groups(fmu_dir, tmp_path):
    for model in COMPONENTS.values():
        shutil.copy(fmu_dir / f"{model}.fmu", tmp_path)
        shutil.copy(fmu_dir / f"{model}{SUFFIX}", tmp_path)
    (tmp_path / "OspSystemStructure.xml").write_text(osp_system_structure(fmu_dir))
    out = tmp_path / "osp.json"
    proc = subprocess.run([sys.executable, "-c", CHILD, str(tmp_path / "OspSystemStructure.xml"),
                           str(STEPS), str(out)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True, env=_child_env(str(tmp_path)), timeout=300)
    assert proc.returncode == 0 and out.exists(), proc.stdout[-3000:]
    rows = json.loads(out.read_text())["rows"]

    # The shipped SSD, with the connectors libcosim needs (as export_ssp adds them).
    shutil.copy(SYSTEM_DIR / "closed_loop.ssd", tmp_path / "closed_loop.ssd")
    _add_connectors(tmp_path / "closed_loop.ssd",
                    {c: read_model_description(str(tmp_path / f"{m}.fmu"))
                     for c, m in COMPONENTS.items()})
    ref = run_libcosim(tmp_path / "closed_loop.ssd", STEPS * STEP, STEP,
                       [f"plant.eta[{i}]" for i in range(1, 7)], timeout=300)
    expected = ref.drop(columns="time").to_numpy()[1:]  # row 0 is after initialization
    assert len(rows) == STEPS == len(expected)
    # Same FMUs, same wiring, same algorithm: the same numbers, bit for bit.
    assert [list(r) for r in expected] == rows
    assert expected[-1][0] != expected[0][0], "the vehicle moves: the loop is closed"
