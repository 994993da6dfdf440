"""The shim's direct path when the Python side misbehaves (fmus/native/shim_fast.h).

Each case runs in a subprocess of its own, on the OceanCurrent FMU: the FMU's Python object
(an ``OdinSlave``) is found in the process and one of its methods replaced by one that
returns what no correct adapter returns. The expected statuses are the FMI 2.0 standard's
(section 2.1.3: Error when a value cannot be delivered, Fatal when the FMU itself failed)
and, where pythonfmu's own path behaves well, the same as that path
(``ODIN_COSIM_SHIM_DIRECT=0``). These were found by a review of the direct path; five of
the six failed (a wrong status, a wrong value, or a crashed process) before their fix, the
sixth (a value that is not a number) guards what already held.

They test the direct path's calls into the slave's Python methods and the conversion of
what those return, so they run with the values kept in Python (``ODIN_COSIM_NATIVE=0``):
with the native store the shim answers a Get of Reals from the store and never calls the
replaced method (tests/test_native_store.py covers that path).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

CASE = r'''
import ctypes, gc, json, os, sys
sys.path.insert(0, sys.argv[3])
from tests.fmi_helpers import DirectFmu

f = DirectFmu(sys.argv[1])
case, out = sys.argv[2], {"direct": hasattr(sys, "_odin_cosim_claims")}
out["init"] = f.raw_init()
slave = next(o for o in gc.get_objects()
             if any(k.__name__ == "OdinSlave" for k in type(o).__mro__))
md = f.md
reals = [v.valueReference for v in md.modelVariables if v.type == "Real" and v.causality == "output"]
ints = [v.valueReference for v in md.modelVariables if v.type == "Integer"]
bools = [v.valueReference for v in md.modelVariables if v.type == "Boolean"]
if case == "integer out of 32 bits":
    slave._read = lambda call, vrs, *a: [2 ** 31 + 5]
    out["status"], out["values"] = f.raw_get("Integer", ints[:1])
elif case == "a value that is not a number":
    slave._recent_gets = []
    slave._read = lambda call, vrs, *a: ["x"] * len(vrs)
    out["status"] = f.raw_get("Real", reals[:2])[0]
elif case == "a conversion that shrinks the list":
    class Shrink:
        def __init__(self, items):
            self.items = items
        def __bool__(self):
            self.items.clear()
            return True
    def read(call, vrs, *a):
        items = [None, True]
        items[0] = Shrink(items)
        return items
    slave._read = read
    out["status"] = f.raw_get("Boolean", [bools[0], bools[0]])[0]
elif case == "a step result whose truth raises":
    class Bad:
        def __bool__(self):
            raise RuntimeError("no truth")
    slave._step_checked = lambda t, h: Bad()
    out["status"] = f.raw_step(0.0, 0.01)
elif case == "the Python side changes the list of references":
    slave._recent_gets = []
    a, b = reals[0], reals[1]
    slave._real[a], slave._real[b] = 111.0, 222.0
    slave._dirty = False
    def read(call, vrs, kind, store, bad):
        values = [store[v] for v in vrs]
        vrs[0] = b  # a misbehaving slave writes into the list it was given
        return values
    slave._read = read
    first = f.raw_get("Real", [a])
    second = f.raw_get("Real", [a])
    out["status"], out["values"] = second[0], [first[1][0], second[1][0]]
elif case == "a reset that fails":
    cls = type(slave)
    original = cls.__init__
    def failing(self, **kwargs):
        original(self, **kwargs)
        raise RuntimeError("constructor failed after its claim")
    del slave
    cls.__init__ = failing
    out["reset"] = f.slave.dll.fmi2Reset(f.slave.component)
    cls.__init__ = original
    out["status"] = f.raw_step(0.0, 0.01)
    out["messages"] = [m for _, m in f.messages[-2:]]
print(json.dumps(out))
sys.stdout.flush()
os._exit(0)
'''


def _case(fmu: Path, case: str, direct: bool) -> dict:
    env = dict(os.environ)
    env.pop("ODIN_COSIM_SHIM_DIRECT", None)
    env["ODIN_COSIM_NATIVE"] = "0"  # the Python methods these cases replace are called
    if not direct:
        env["ODIN_COSIM_SHIM_DIRECT"] = "0"
    proc = subprocess.run([sys.executable, "-c", CASE, str(fmu), case, str(ROOT)], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{case}: exit {proc.returncode}\n{proc.stderr[-2000:]}"
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["direct"] is direct and result["init"] == 0
    return result


@pytest.fixture(scope="module")
def current(fmu_paths) -> Path:
    return fmu_paths["OceanCurrent"]


def test_an_integer_outside_32_bits_is_an_error_not_a_wrapped_value(current):
    assert _case(current, "integer out of 32 bits", True)["status"] == 3


def test_a_value_that_is_not_a_number_is_an_error(current):
    # pythonfmu's own path returns with the Python exception still set (the ctypes host
    # raises SystemError): only the direct path.
    assert _case(current, "a value that is not a number", True)["status"] == 3


def test_a_conversion_that_shrinks_the_list_is_an_error_not_a_crash(current):
    # pythonfmu's own path dereferences the missing item (SIGSEGV): only the direct path.
    assert _case(current, "a conversion that shrinks the list", True)["status"] == 3


def test_a_step_result_whose_truth_raises_is_fatal(current):
    assert _case(current, "a step result whose truth raises", True)["status"] == 4


def test_a_list_the_python_side_changed_is_not_passed_again(current):
    r = _case(current, "the Python side changes the list of references", True)
    assert r["status"] == 0 and r["values"] == [111.0, 111.0]


def test_after_a_failed_reset_the_instance_answers_as_pythonfmu_does(current):
    direct = _case(current, "a reset that fails", True)
    plain = _case(current, "a reset that fails", False)
    assert direct["reset"] >= 3 and direct["status"] >= 3
    assert (direct["reset"], direct["status"]) == (plain["reset"], plain["status"])
    assert not any("Instantiated" in m for m in direct["messages"])  # no half-built object
