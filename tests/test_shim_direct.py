"""The loader shim's three paths against each other (fmus/native, shim_fast.h).

* ``native`` (the default): the shim serves fmi2GetReal, fmi2SetReal and fmi2GetBoolean of
  a step from the slave's native store and the FMUs step with the C kernels;
* ``direct`` (``ODIN_COSIM_NATIVE=0``): the shim calls the FMU's Python object itself for the
  calls of a step, the values and kernels in Python;
* ``pythonfmu`` (``ODIN_COSIM_SHIM_DIRECT=0``): every call through pythonfmu's C++ library.

They are independent implementations of the same calls, so the expected value of every
check here is another path: the same statuses (and the statuses the FMI 2.0 standard asks
for, section 2.1.3: Error for a call that cannot be honoured), the same values, the same
number of logged errors, and a closed-loop run identical bit for bit. The switches are read
when an FMU is instantiated (the shim's once per process), so each path runs in a
subprocess of its own.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Run in a subprocess: a fixed sequence of calls on every FMU, through fmpy and the raw
#: C functions (tests/fmi_helpers.py), printed as JSON.
PROBE = r'''
import gc, json, math, sys
sys.path.insert(0, sys.argv[2])
from pathlib import Path
from tests.fmi_helpers import DirectFmu

out, native = {}, 0
for path in sorted(Path(sys.argv[1]).glob("*.fmu")):
    f = DirectFmu(path)
    slave = next(o for o in gc.get_objects() if any(k.__name__ == "OdinSlave" for k in type(o).__mro__)
                 and o.modelName == path.stem)
    native += slave._block is not None
    del slave
    rec = []
    reals = [v for v in f.md.modelVariables if v.type == "Real"]
    outs = [v.valueReference for v in reals if v.causality == "output"]
    ins = [v for v in reals if v.causality == "input"]
    others = [v.valueReference for v in f.md.modelVariables if v.type != "Real"]
    bools = [v.valueReference for v in f.md.modelVariables
             if v.type == "Boolean" and v.causality == "output"]
    ints = [v.valueReference for v in f.md.modelVariables if v.type == "Integer"]
    rec.append(("step before init", f.raw_step(0.0, 0.01)))
    rec.append(("init", f.raw_init()))
    status, values = f.raw_get("Real", outs)
    rec.append(("get outputs", status, [repr(x) for x in values]))
    rec.append(("get outputs again", *f.raw_get("Real", outs)))
    if others:
        rec.append(("get real of another type", f.raw_get("Real", others[:1])[0]))
        rec.append(("set real of another type", f.raw_set("Real", others[:1], [1.0])))
    rec.append(("get unknown reference", f.raw_get("Real", [10 ** 6])[0]))
    if ins:
        vrs = [v.valueReference for v in ins]
        starts = [float(v.start) if v.start is not None else 0.0 for v in ins]
        rec.append(("set inputs", f.raw_set("Real", vrs, starts)))
        rec.append(("set a NaN input", f.raw_set("Real", vrs[:1], [math.nan])))
        rec.append(("set inputs again (a repeated request)", f.raw_set("Real", vrs, starts)))
    if bools:
        rec.append(("get boolean", *f.raw_get("Boolean", bools)))
    if ints:
        rec.append(("get integer", *f.raw_get("Integer", ints)))
    rec.append(("step", f.raw_step(0.0, 0.01)))
    rec.append(("step with a gap", f.raw_step(0.5, 0.01)))
    rec.append(("step", f.raw_step(0.01, 0.01)))
    status, values = f.raw_get("Real", outs)
    rec.append(("get after steps", status, [repr(x) for x in values]))
    rec.append(("terminate", f.raw_terminate()))
    rec.append(("step after terminate", f.raw_step(0.02, 0.01)))
    rec.append(("errors logged", len(f.errors())))
    out[path.stem] = rec
    f.close()
out["direct path on"] = hasattr(sys, "_odin_cosim_claims")
out["native stores"] = native
print(json.dumps(out))
'''


PATHS = ("native", "direct", "pythonfmu")
META = ("direct path on", "native stores")


def _env(path: str) -> dict:
    env = dict(os.environ)
    env.pop("ODIN_COSIM_SHIM_DIRECT", None)
    env.pop("ODIN_COSIM_NATIVE", None)
    if path == "direct":
        env["ODIN_COSIM_NATIVE"] = "0"
    elif path == "pythonfmu":
        env["ODIN_COSIM_SHIM_DIRECT"] = "0"
    return env


def _probe(fmu_dir: Path, path: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", PROBE, str(fmu_dir), str(ROOT)], env=_env(path),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def probes(fmu_dir):
    return {path: _probe(fmu_dir, path) for path in PATHS}


def test_the_switches_select_the_path(probes):
    assert probes["native"]["direct path on"] is True and probes["native"]["native stores"] == 5
    assert probes["direct"]["direct path on"] is True and probes["direct"]["native stores"] == 0
    assert probes["pythonfmu"]["direct path on"] is False and probes["pythonfmu"]["native stores"] == 0


@pytest.mark.parametrize("path", ["native", "direct"])
def test_every_path_gives_the_same_statuses_values_and_errors(probes, path):
    for fmu in probes["pythonfmu"]:
        if fmu in META:
            continue
        assert probes[path][fmu] == probes["pythonfmu"][fmu], fmu


@pytest.mark.parametrize("path", ["native", "direct"])
def test_the_shims_paths_return_the_statuses_the_standard_asks_for(probes, path):
    # FMI 2.0 section 4.2.4 (state machine) and 2.1.3: 0 = OK, 3 = Error.
    for fmu, rec in probes[path].items():
        if fmu in META:
            continue
        by = {r[0]: r[1:] for r in rec}
        assert by["step before init"][0] == 3, fmu
        assert by["get outputs"][0] == 0 and all(x != "nan" for x in by["get outputs"][1]), fmu
        assert by["get unknown reference"][0] == 3, fmu
        assert by["step"][0] == 0 and by["step with a gap"][0] == 3, fmu
        assert by["step after terminate"][0] == 3, fmu
        if "get real of another type" in by:
            assert by["get real of another type"][0] == 3 and by["set real of another type"][0] == 3
        if "set a NaN input" in by:
            assert by["set inputs"][0] == 0 and by["set a NaN input"][0] == 3, fmu
        assert by["errors logged"][0] >= 4, fmu  # every Error status came with its message


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["lawnmower-hinf", "station-setpoint", "lawnmower-region"])
def test_a_closed_loop_run_is_identical_on_every_path(tmp_path, fmu_dir, scenario):
    frames = []
    for path in PATHS:
        out = tmp_path / path
        proc = subprocess.run(
            [sys.executable, "-m", "orchestration.cli", "run", scenario, "--duration", "5",
             "--quiet", "--out", str(out)], env=_env(path), cwd=ROOT,
            capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        frames.append(pd.read_parquet(out / "timeseries.parquet"))
    assert len(frames[0]) == 501
    for df in frames[1:]:
        pd.testing.assert_frame_equal(frames[0], df, check_exact=True)
