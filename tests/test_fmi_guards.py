"""No Python exception reaches pythonfmu (odin_model/fmu_support.py): bad value references
through fmpy's fmi2Get*/fmi2Set* log an fmi2Error naming the reference, return NaN / 0 /
false, apply nothing, and the FMU (and the host process) carries on.
"""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from odin_model.fmu_support import OdinSlave
from tests.fmi_helpers import DirectFmu

BAD_VR = 99999  # no FMU of the project has that many variables


def _errors(f):
    return [m for status, m in f.messages if status == 3]


@pytest.fixture
def plant(fmu_paths):
    f = DirectFmu(fmu_paths["OdinPlant"])
    yield f
    f.close()


def test_get_real_with_an_unknown_value_reference_logs_and_returns_nan(plant):
    plant.init()
    good = plant.vr["eta[1]"]
    values = plant.slave.getReal([good, BAD_VR, good])
    assert all(math.isnan(v) for v in values), values
    errors = _errors(plant)
    assert len(errors) == 1 and "fmi2GetReal" in errors[0] and str(BAD_VR) in errors[0], errors
    # the FMU is still usable
    assert plant.slave.getReal([good]) == [1.5]
    plant.run(0.2, 0.1)
    assert np.all(np.isfinite(plant.vector("eta", 6)))


def test_get_real_of_a_boolean_logs_and_returns_nan(plant):
    vr = plant.vr["restoring"]
    values = plant.slave.getReal([vr])
    assert math.isnan(values[0])
    assert any(f"value reference {vr}" in m and "restoring" in m for m in _errors(plant))


def test_set_real_with_a_bad_reference_applies_none_of_the_values(plant):
    plant.init()
    t1, t2 = plant.vr["thrust[1]"], plant.vr["thrust[2]"]
    tau1 = plant.vr["tau[1]"]  # an output: not settable
    plant.slave.setReal([t1, BAD_VR, t2], [10.0, 1.0, 20.0])
    plant.slave.setReal([t1, tau1], [10.0, 1.0])
    assert plant.slave.getReal([t1, t2]) == [0.0, 0.0]  # nothing applied
    errors = _errors(plant)
    assert len(errors) == 2, errors
    assert str(BAD_VR) in errors[0] and "no value set" in errors[0]
    assert f"value reference {tau1}" in errors[1] and "cannot be set" in errors[1]


def test_integer_and_boolean_access_with_bad_references(plant):
    sub, rest = plant.vr["substeps"], plant.vr["restoring"]
    assert plant.slave.getInteger([sub, BAD_VR]) == [0, 0]
    assert plant.slave.getBoolean([rest, sub]) == [False, False]
    plant.slave.setInteger([sub, rest], [4, 1])
    plant.slave.setBoolean([rest, BAD_VR], [False, True])
    assert plant.slave.getInteger([sub]) == [1] and plant.slave.getBoolean([rest]) == [True]
    errors = _errors(plant)
    assert [e.split(":")[1].strip() for e in errors] == [
        "fmi2GetInteger", "fmi2GetBoolean", "fmi2SetInteger", "fmi2SetBoolean"
    ], errors
    plant.init()
    assert not _errors(plant)[4:]  # the parameters were not touched: initialization is fine


def test_overriding_a_guarded_entry_point_is_refused():
    with pytest.raises(TypeError, match="do_step"):
        class Bad(OdinSlave):  # noqa: F841
            def do_step(self, current_time, step_size):
                raise RuntimeError


def test_host_process_survives_bad_value_references(fmu_paths):
    # pythonfmu 0.7 turns an exception into fmi2Fatal and corrupts the host's heap; run
    # the bad calls in a fresh interpreter and require a clean exit.
    script = textwrap.dedent(f"""
        import math
        from tests.fmi_helpers import DirectFmu
        f = DirectFmu({str(fmu_paths["RegionHinfController"])!r})
        f.init()
        for _ in range(3):
            assert math.isnan(f.slave.getReal([{BAD_VR}])[0])
            f.slave.setReal([{BAD_VR}], [1.0])
            f.slave.getBoolean([{BAD_VR}])
        f.slave.doStep(0.0, 0.1)
        assert sum(1 for s, m in f.messages if s == 3 and "{BAD_VR}" in m) == 9, f.messages
        f.close()
        print("survived")
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120, cwd=str(__import__("pathlib").Path(__file__).parents[1]))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "survived" in proc.stdout
