"""The OdinPlant FMU in two external FMI masters, libcosim and Ecos, from a hand-written SSD.

The reference is independent of both tools and of our master: fmpy's own
single-FMU simulation of the same FMU with the same parameters, and the analytic
free-sinking law of (A.1). Each tool runs in a fresh subprocess
(orchestration.interop.external), so an FMU crash fails a test instead of killing pytest.
"""

from __future__ import annotations

import importlib.util
import json
import math
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from odin_model.params import OdinParameters
from orchestration.interop.external import run_ecos, run_libcosim, tool_versions

pytestmark = pytest.mark.interop

P = OdinParameters()
STOP, STEP = 10.0, 0.05
PARAMS = {"eta0[1]": 2.0, "substeps": 2}  # no inputs: the plant sinks freely from x = 2 m


def _installed(package: str) -> bool:
    # find_spec, not import: the tools' native libraries stay out of the pytest
    # process. An installed ecospy whose libtbb.so.12 is missing fails, not skips.
    return importlib.util.find_spec(package) is not None


needs_libcosim = pytest.mark.skipif(
    not _installed("libcosimpy"), reason="libcosimpy not installed (pip install -e .[interop])")
needs_ecos = pytest.mark.skipif(
    not _installed("ecospy"),
    reason="ecospy not installed (pip install -e .[interop]; it needs Debian's libtbb12)")
TOOLS = [pytest.param(run_libcosim, id="libcosim", marks=needs_libcosim),
         pytest.param(run_ecos, id="ecos", marks=needs_ecos)]

NS = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
      'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
      'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
      'xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"')


def parameter_set(values: dict, ns: str = "") -> str:
    def typed(v):
        return f'<ssv:Integer value="{v}"/>' if isinstance(v, int) else f'<ssv:Real value="{v!r}"/>'
    params = "".join(f'<ssv:Parameter name="{k}">{typed(v)}</ssv:Parameter>'
                     for k, v in values.items())
    return (f'<ssv:ParameterSet {ns} version="1.0" name="initialValues">'
            f"<ssv:Parameters>{params}</ssv:Parameters></ssv:ParameterSet>")


def ssd(source: str, binding: str, step: float = STEP) -> str:
    """One component ``plant``; its parameters inline or from an SSV file (``binding``)."""
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription {NS} name="odin-plant-only" version="1.0">
  <ssd:System name="odin">
    <ssd:Elements>
      <ssd:Component name="plant" source="{source}">
        <ssd:ParameterBindings>{binding}</ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="{STOP}">
    <ssd:Annotations>
      <ssc:Annotation type="com.opensimulationplatform">
        <osp:Algorithm><osp:FixedStepAlgorithm baseStepSize="{step}"/></osp:Algorithm>
      </ssc:Annotation>
    </ssd:Annotations>
  </ssd:DefaultExperiment>
</ssd:SystemStructureDescription>
"""


def inline(values: dict) -> str:
    return ("<ssd:ParameterBinding><ssd:ParameterValues>" + parameter_set(values)
            + "</ssd:ParameterValues></ssd:ParameterBinding>")


@pytest.fixture(scope="module")
def systems(tmp_path_factory, fmu_paths):
    """The same system twice: a folder whose SSD points at the session's FMU with
    inline parameters, and an .ssp archive with the FMU and an SSV file inside."""
    fmu = fmu_paths["OdinPlant"]
    base = tmp_path_factory.mktemp("ssp")
    folder = base / "folder"
    folder.mkdir()
    (folder / "SystemStructure.ssd").write_text(ssd(str(fmu), inline(PARAMS)))
    archive = base / "plant.ssp"
    with zipfile.ZipFile(archive, "w") as z:
        z.writestr("SystemStructure.ssd", ssd(
            "resources/OdinPlant.fmu", '<ssd:ParameterBinding source="plant.ssv"/>'))
        z.writestr("plant.ssv", '<?xml version="1.0" encoding="UTF-8"?>\n'
                   + parameter_set(PARAMS, 'xmlns:ssv="http://ssp-standard.org/SSP1/'
                                           'SystemStructureParameterValues"'))
        z.write(fmu, "resources/OdinPlant.fmu")
    return {"folder": folder, "ssp": archive}


FMPY_SCRIPT = """
import sys, json, numpy as np, fmpy
r = fmpy.simulate_fmu(sys.argv[1], start_values=json.loads(sys.argv[2]), step_size={step},
                      output_interval={step}, stop_time={stop})
np.save(sys.argv[3], r)
"""


@pytest.fixture(scope="module")
def fmpy_reference(tmp_path_factory, fmu_paths):
    # fmpy.simulate_fmu unloads the FMU's library at the end, which crashes Python
    # later (pythonfmu): run it in a subprocess like the tools.
    out = tmp_path_factory.mktemp("fmpy") / "ref.npy"
    script = FMPY_SCRIPT.format(step=STEP, stop=STOP)
    subprocess.run([sys.executable, "-c", script, str(fmu_paths["OdinPlant"]), json.dumps(PARAMS),
                    str(out)], check=True, capture_output=True, timeout=300)
    return np.load(out)


@pytest.mark.parametrize("form", ["folder", "ssp"])
@pytest.mark.parametrize("run", TOOLS)
def test_same_trajectory_as_fmpy(run, form, systems, fmpy_reference):
    # Same FMU, same parameters, no inputs, same step: the three masters make the same
    # FMI calls except for the time arguments of fmi2DoStep, which each computes from
    # its own clock (fmpy t0 + n h, libcosim integer nanoseconds, Ecos a running sum).
    # The communication step h, and with it the RK4 step h / substeps, then differs in
    # its last bit; measured max difference ~6e-16 over all outputs. Bound: 1e-12.
    ref = fmpy_reference
    outputs = [n for n in ref.dtype.names if n != "time"]
    df = run(systems[form], STOP, STEP, [f"plant.{n}" for n in outputs]
             + ["plant.substeps", "plant.eta0[1]"])
    assert len(df) == len(ref) == round(STOP / STEP) + 1  # t0 row and one per step
    np.testing.assert_allclose(df["time"], ref["time"], rtol=0, atol=1e-9)
    # the parameter binding reached the FMU
    assert (df["plant.substeps"] == 2).all() and (df["plant.eta0[1]"] == 2.0).all()
    diff = {n: np.abs(df[f"plant.{n}"].to_numpy() - ref[n]).max() for n in outputs}
    assert max(diff.values()) < 1e-12, sorted(diff.items(), key=lambda kv: -kv[1])[:3]
    assert df["plant.nu[3]"].iloc[-1] > 0.05  # it did sink: not a trivially constant run


@pytest.mark.parametrize("run", TOOLS)
def test_free_sinking_follows_the_tanh_law(run, systems):
    # Pure heave: (m + Z_w_dot) w_dot = (W - B) - (-d_t1) w^2, so
    # w(t) = w_t tanh(t a0 / w_t), z(t) = z0 + (w_t^2 / a0) ln cosh(t a0 / w_t),
    # with w_t = sqrt((W - B) / -d_t1), a0 = (W - B) / (m + X_u_dot) (X = Y = Z_w_dot).
    df = run(systems["folder"], STOP, STEP)
    t = df["time"].to_numpy()
    wb = P.weight - P.buoyancy
    w_t = math.sqrt(wb / -P.d_t1)
    a0 = wb / (P.m + P.added_mass)
    # RK4 at 0.05 s / 2 substeps: measured error 1.1e-13 (w), 1.9e-13 (z), below the bounds
    np.testing.assert_allclose(df["plant.nu[3]"], w_t * np.tanh(t * a0 / w_t), rtol=0, atol=1e-9)
    z = -1.2 + w_t**2 / a0 * np.log(np.cosh(t * a0 / w_t))
    np.testing.assert_allclose(df["plant.eta[3]"], z, rtol=0, atol=1e-8)
    np.testing.assert_allclose(df["plant.eta[1]"], 2.0, rtol=0, atol=0)  # eta0[1] bound to 2
    for c in ["eta[2]", "eta[4]", "eta[5]", "eta[6]", "nu[1]", "nu[2]", "nu[4]", "nu[5]", "nu[6]"]:
        np.testing.assert_allclose(df[f"plant.{c}"], 0.0, rtol=0, atol=1e-12)


@needs_libcosim
def test_libcosim_takes_the_step_from_the_osp_annotation(tmp_path, fmu_paths):
    (tmp_path / "SystemStructure.ssd").write_text(
        ssd(str(fmu_paths["OdinPlant"]), inline(PARAMS), step=0.04))
    df = run_libcosim(tmp_path, 1.0, None, ["plant.eta[3]"])
    assert len(df) == 26
    np.testing.assert_allclose(np.diff(df["time"]), 0.04, rtol=0, atol=1e-12)


@needs_libcosim
def test_libcosim_failure_is_a_runtime_error_with_the_fmu_message(tmp_path, fmu_paths):
    (tmp_path / "SystemStructure.ssd").write_text(
        ssd(str(fmu_paths["OdinPlant"]), inline({"substeps": 0})))
    with pytest.raises(RuntimeError) as exc:
        run_libcosim(tmp_path, 1.0, STEP)
    text = str(exc.value)
    # The FMU returns fmi2Error from fmi2ExitInitializationMode (odin_model/fmu_support,
    # the loader shim of fmus/native): libcosim acts on the status, throws its "Model
    # error" (libcosimpy 0.0.6 does not catch it: the child aborts) with the FMU's message.
    assert text.startswith("libcosim failed with exit code")
    assert "Model error" in text and "substeps must be >= 1" in text


@needs_ecos
def test_ecos_does_not_report_fmu_errors(tmp_path, fmu_paths):
    # Known limit of Ecos 0.7.2 (docs/interop.md): it ignores fmi2Error from
    # fmi2ExitInitializationMode and fmi2DoStep; time advances, outputs stay frozen
    # at their start values. If this test fails, Ecos changed: update the docs.
    (tmp_path / "SystemStructure.ssd").write_text(
        ssd(str(fmu_paths["OdinPlant"]), inline({"substeps": 0, "eta0[1]": 2.0})))
    df = run_ecos(tmp_path, 1.0, STEP, ["plant.eta[1]", "plant.eta[3]"])
    assert len(df) == 21
    assert (df["plant.eta[1]"] == 1.5).all() and (df["plant.eta[3]"] == -1.2).all()


def _ecos_cli(tmp_path, ssp, stop: float, step: float, parameter_set: str) -> dict:
    """Run the ``ecos`` executable of the ecospy wheel as docs/interop.md says: copied, made
    executable, under ``env -i``. Its CSV as {column: [text of each value]}
    (``plant::eta[1][REAL]`` becomes ``plant.eta[1]``)."""
    import csv
    import shutil
    import stat
    from pathlib import Path

    wheel = Path(importlib.util.find_spec("ecospy").submodule_search_locations[0])
    exe = tmp_path / "ecos"
    if not exe.exists():
        shutil.copyfile(wheel / "binaries" / "ecos", exe)
        exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    work = tmp_path / parameter_set
    work.mkdir()
    proc = subprocess.run(["env", "-i", str(exe), "simulate", "--path", str(ssp), "--stepSize",
                           repr(step), "--stopTime", repr(stop), "--parameterSet", parameter_set],
                          cwd=work, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    (out,) = work.glob("*.csv")
    with out.open(newline="") as fh:
        rows = list(csv.reader(fh, skipinitialspace=True))
    columns = {}
    for j, name in enumerate(rows[0]):
        key = name.replace("::", ".", 1).rsplit("[", 1)[0] if "::" in name else name
        columns[key] = [r[j] for r in rows[1:] if r]
    return columns


@needs_ecos
def test_the_ecos_command_line_of_the_docs_runs_an_exported_ssp(tmp_path):
    # Expected: the same .ssp run by ecospy (run_ecos, with the archive's parameter set),
    # to the six decimals Ecos writes; under a set name the archive lacks (the docs' old
    # "initialValues") the parameters are not applied, so the values differ.
    from orchestration.core.scenario import load_scenario
    from orchestration.core.ssp.model import PARAMETER_SET
    from orchestration.interop.ssp import export_ssp

    stop, step = 1.0, 0.05
    ssp = export_ssp(load_scenario("lawnmower-hinf").with_overrides(duration=stop),
                     tmp_path / "odin.ssp")
    watched = ["plant.eta[1]", "plant.eta[2]", "plant.eta[6]", "controller.tau[1]"]
    table = _ecos_cli(tmp_path, ssp, stop, step, PARAMETER_SET)
    got = {k: [float(x) for x in table[k]] for k in ["time", *watched]}
    n = round(stop / step)
    assert got["time"] == pytest.approx([k * step for k in range(n)], abs=1e-9)
    want = run_ecos(ssp, stop, step, variables=watched)
    for name in watched:
        ref = want[name].to_numpy()[:n]
        assert np.abs(np.array(got[name]) - ref).max() <= 5.1e-7, name  # "%f": 6 decimals
    assert np.ptp(got["plant.eta[1]"]) > 1e-3  # it moved
    other = [float(x) for x in _ecos_cli(tmp_path, ssp, stop, step, "initialValues")["plant.eta[1]"]]
    assert max(abs(a - b) for a, b in zip(other, got["plant.eta[1]"])) > 1e-6


def test_tool_versions():
    versions = tool_versions()
    assert set(versions) == {"libcosimpy", "libcosim", "libcosimc", "ecospy", "ecos"}
    if _installed("libcosimpy"):
        assert versions["libcosimpy"] and versions["libcosim"]
    if _installed("ecospy"):
        assert versions["ecospy"] and versions["ecos"]
