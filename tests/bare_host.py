"""Run an .ssp in libcosim or Ecos with nothing but their bindings and the standard library.

    python tests/bare_host.py TOOL SSP STOP STEP VARIABLE... > values.json

The host of issue 23 whose Python has no numpy: a virtual environment holding only
libcosimpy and ecospy (tests/test_remote_hosts.py makes one). This script imports nothing
else (no numpy, no pandas, no odin-cosim): it runs ``round(STOP / STEP)`` steps of fixed
size and prints one JSON object: ``{"rows": [[t, v1, v2, ...], ...]}`` with a row after
every step (``repr`` of each float, so the values survive exactly), and ``numpy`` telling
whether numpy could be imported here.
"""

from __future__ import annotations

import importlib.util
import json
import os
import sys


def _libcosim(ssp: str, n: int, step: float, variables: list[str]) -> list[list[float]]:
    from ctypes import POINTER, c_bool, c_char_p, c_int64

    from libcosimpy._internal import get_last_error_message, libcosimc, wrap_function
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    create = wrap_function(libcosimc(), "cosim_ssp_fixed_step_execution_create",
                           argtypes=[c_char_p, c_bool, c_int64, c_int64],
                           restype=POINTER(CosimExecution))
    ptr = create(ssp.encode(), True, 0, int(round(step * 1e9)))
    if not ptr:
        raise RuntimeError(f"libcosim cannot load {ssp}: {get_last_error_message()}")
    ex = CosimExecution(CosimExecution._CosimExecution__create_key, ptr)
    index = {s.name.decode(): s.index for s in ex.slave_infos()}
    refs = {(name, v.name.decode()): v.reference for name, i in index.items()
            for v in ex.slave_variables(i)}
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer)
    wanted = [(index[v.split(".", 1)[0]], refs[tuple(v.split(".", 1))]) for v in variables]
    rows = []
    for k in range(1, n + 1):
        if not ex.step(1):
            raise RuntimeError(f"libcosim step {k} failed: {get_last_error_message()}")
        rows.append([k * step] + [observer.last_real_values(i, [r])[0] for i, r in wanted])
    return rows


def _ecos(ssp: str, n: int, step: float, variables: list[str]) -> list[list[float]]:
    from ecospy import EcosLib, EcosSimulation

    EcosLib.set_log_level("warn")
    sim = EcosSimulation(ssp_path=ssp, step_size=step)
    if not sim.init(0.0, "parameters"):
        raise RuntimeError(f"Ecos init failed: {EcosLib.get_last_error()}")
    ids = [v.replace(".", "::", 1) for v in variables]
    rows = []
    for k in range(1, n + 1):
        sim.step(1)
        rows.append([k * step] + [sim.get_real(i) for i in ids])
    sim.terminate()
    return rows


def main(argv: list[str]) -> int:
    tool, ssp, stop, step, *variables = argv
    n = int(round(float(stop) / float(step)))
    rows = (_libcosim if tool == "libcosim" else _ecos)(ssp, n, float(step), variables)
    print(json.dumps({"rows": rows, "numpy": importlib.util.find_spec("numpy") is not None}))
    sys.stdout.flush()
    os._exit(0)  # the tools' teardown is not ours to test


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
