"""The floor of one FMI call into a pythonfmu FMU, measured (docs/performance.md).

Builds, in a temporary folder, two minimal pythonfmu 0.7 FMUs behind the project's loader
shim (:mod:`fmus.native`): ``do_step`` returns True, ``get_real`` returns a slice of a
list, ``set_real`` stores a slice, ``get_boolean`` returns one flag. ``FloorPythonfmu``
is called through pythonfmu's C++ library (as any pythonfmu FMU); ``FloorDirect`` offers
itself to the shim's direct path, as the project's adapter does (odin_model/fmu_support,
fmus/native/shim_fast.h). Both are loaded with fmpy in this process and the raw calls the
master makes are timed (``fmi2DoStep``; ``fmi2GetReal``/``fmi2SetReal`` of n values;
``fmi2GetBoolean`` of 1), through :mod:`orchestration.core.fmi` (ctypes on a PyDLL handle,
no argtypes). Also: a ctypes call of a C function that does nothing, and the Python
bodies called directly. CPU time (``time.process_time``) per call, the median of
``--repeats`` rounds of ``--calls`` calls.

    .venv/bin/python benchmarks/fmi_floor.py [--calls 20000] [--repeats 7]
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import os
import statistics
import sys
import tempfile
import textwrap
import time
from pathlib import Path

SLAVE = textwrap.dedent('''
    import sys
    import threading

    from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


    class {name}(Fmi2Slave):
        """The least a pythonfmu FMU can do per call."""

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            if {claim}:  # as OdinSlave.__init__: offer this object to the shim's direct path
                claims = getattr(sys, "_odin_cosim_claims", None)
                if claims and threading.get_ident() in claims:
                    claims[threading.get_ident()].append(self)
            self.v = [0.0] * 128
            self.flag = False
            for i in range(64):
                self.register_variable(Real(f"u{{i}}", causality=Fmi2Causality.input,
                                            getter=lambda: 0.0, setter=lambda x: None))
            for i in range(64):
                self.register_variable(Real(f"y{{i}}", causality=Fmi2Causality.output,
                                            getter=lambda: 0.0))
            self.register_variable(Boolean("b", causality=Fmi2Causality.output,
                                           variability=Fmi2Variability.discrete,
                                           getter=lambda: False))

        def do_step(self, current_time, step_size):
            return True

        def get_real(self, vrs):
            return self.v[64:64 + len(vrs)]

        def set_real(self, vrs, values):
            self.v[:len(values)] = values

        def get_boolean(self, vrs):
            return [self.flag]
''')


def build(tmp: Path, name: str, claim: bool) -> Path:
    from pythonfmu.builder import FmuBuilder

    from fmus.native import wrap_fmu

    script = tmp / f"{name.lower()}.py"
    script.write_text(SLAVE.format(name=name, claim=claim))
    fmu = Path(FmuBuilder.build_FMU(script, dest=tmp))
    wrap_fmu(fmu, "2")
    return fmu


def per_call(fn, calls: int, repeats: int) -> float:
    """Median CPU microseconds per call of ``fn``."""
    out = []
    for _ in range(repeats):
        t = time.process_time()
        for _ in range(calls):
            fn()
        out.append((time.process_time() - t) / calls * 1e6)
    return statistics.median(out)


def measure(fmu: Path, tmp: Path, calls: int, repeats: int) -> list[tuple[str, float]]:
    from fmpy import extract, read_model_description

    from orchestration.core.fmi import open_instance

    md = read_model_description(str(fmu))
    inst = open_instance(md.modelName, md, extract(str(fmu), str(tmp / md.modelName)),
                         lambda *a: None, logging_on=False)
    inst.instantiate()
    inst.enter_initialization(0.0)
    inst.exit_initialization()
    t_arg, h_arg = ctypes.c_double(0.0), ctypes.c_double(0.01)
    step = inst.stepper(t_arg, h_arg)

    def do_step():
        step()
        t_arg.value += 0.01

    rows = [("fmi2DoStep", per_call(do_step, calls, repeats))]
    for n in (6, 12, 24, 64):
        store = (ctypes.c_double * n)()
        rows.append((f"fmi2GetReal of {n}",
                     per_call(inst.real_reader(list(range(64, 64 + n)), store, 0), calls, repeats)))
        rows.append((f"fmi2SetReal of {n}",
                     per_call(inst.real_writer(list(range(n)), store, 0), calls, repeats)))
    read, _ = inst.discrete_reader("Boolean", [128])
    rows.append(("fmi2GetBoolean of 1", per_call(read, calls, repeats)))
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--calls", type=int, default=20000)
    p.add_argument("--repeats", type=int, default=7)
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="odin-floor-") as tmp:
        tmp = Path(tmp)
        through = measure(build(tmp, "FloorPythonfmu", False), tmp, args.calls, args.repeats)
        direct = measure(build(tmp, "FloorDirect", True), tmp, args.calls, args.repeats)
        nothing = ctypes.PyDLL(None).Py_IsInitialized
        slave = next(o for o in gc.get_objects() if type(o).__name__ == "FloorDirect")
        vrs12, vals12 = list(range(64, 76)), [0.0] * 12
        print(f"CPU time per call [us], median of {args.repeats} x {args.calls} calls")
        print(f"  {'call':24s} {'through pythonfmu':>18s} {'direct path':>12s}")
        for (name, a), (_, b) in zip(through, direct):
            print(f"  {name:24s} {a:18.2f} {b:12.2f}")
        print(f"  ctypes call of a C function doing nothing  {per_call(nothing, args.calls, args.repeats):6.2f}")
        print(f"  Python body alone: do_step                 "
              f"{per_call(lambda: slave.do_step(0.0, 0.01), args.calls, args.repeats):6.2f}")
        print(f"  Python body alone: get_real of 12          "
              f"{per_call(lambda: slave.get_real(vrs12), args.calls, args.repeats):6.2f}")
        print(f"  Python body alone: set_real of 12          "
              f"{per_call(lambda: slave.set_real(vrs12, vals12), args.calls, args.repeats):6.2f}")
    sys.stdout.flush()
    os._exit(0)  # the FMUs' libraries stay loaded: leave without teardown (orchestration/procs.py)


if __name__ == "__main__":
    main()
