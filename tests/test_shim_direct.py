"""The loader shim's direct path against pythonfmu's own path (fmus/native, shim_fast.h).

For the calls of a step the shim calls the FMU's Python object itself instead of going
through pythonfmu's C++ library; ``ODIN_COSIM_SHIM_DIRECT=0`` switches that off. The two
are independent implementations of the same calls, so the expected value of every check
here is the other path: the same statuses (and the statuses the FMI 2.0 standard asks
for, section 2.1.3: Error for a call that cannot be honoured), the same values, the same
number of logged errors, and a closed-loop run identical bit for bit. The switch is read
once per process, so each path runs in a subprocess of its own.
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
import json, math, sys
sys.path.insert(0, sys.argv[2])
from pathlib import Path
from tests.fmi_helpers import DirectFmu

out = {}
for path in sorted(Path(sys.argv[1]).glob("*.fmu")):
    f = DirectFmu(path)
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
print(json.dumps(out))
'''


def _env(direct: bool) -> dict:
    env = dict(os.environ)
    if direct:
        env.pop("ODIN_COSIM_SHIM_DIRECT", None)
    else:
        env["ODIN_COSIM_SHIM_DIRECT"] = "0"
    return env


def _probe(fmu_dir: Path, direct: bool) -> dict:
    proc = subprocess.run([sys.executable, "-c", PROBE, str(fmu_dir), str(ROOT)], env=_env(direct),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def probes(fmu_dir):
    return _probe(fmu_dir, True), _probe(fmu_dir, False)


def test_the_switch_selects_the_path(probes):
    direct, pythonfmu = probes
    assert direct["direct path on"] is True
    assert pythonfmu["direct path on"] is False


def test_both_paths_give_the_same_statuses_values_and_errors(probes):
    direct, pythonfmu = probes
    for fmu in pythonfmu:
        if fmu == "direct path on":
            continue
        assert direct[fmu] == pythonfmu[fmu], fmu


def test_the_direct_path_returns_the_statuses_the_standard_asks_for(probes):
    # FMI 2.0 section 4.2.4 (state machine) and 2.1.3: 0 = OK, 3 = Error.
    direct, _ = probes
    for fmu, rec in direct.items():
        if fmu == "direct path on":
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
def test_a_closed_loop_run_is_identical_on_both_paths(tmp_path, fmu_dir):
    frames = []
    for direct in (True, False):
        out = tmp_path / ("direct" if direct else "pythonfmu")
        proc = subprocess.run(
            [sys.executable, "-m", "orchestration.cli", "run", "lawnmower-hinf", "--duration", "5",
             "--quiet", "--out", str(out)], env=_env(direct), cwd=ROOT,
            capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        frames.append(pd.read_parquet(out / "timeseries.parquet"))
    assert len(frames[0]) == 501
    pd.testing.assert_frame_equal(frames[0], frames[1], check_exact=True)
