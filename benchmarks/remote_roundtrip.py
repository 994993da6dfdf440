"""Round-trip overhead per communication step of a proxy FMU, measured (docs/performance.md).

One step is what our master does to the controller: fmi2SetReal of its Real inputs,
fmi2DoStep, fmi2GetReal of its Real outputs (the controller's counts, read from its model
description). Timed per step (wall clock, ``perf_counter_ns``), in this process, through
fmpy-loaded libraries and raw ctypes calls, for:

* ``RemoteProbe`` (tests/remote_probe: a C FMU doing next to nothing, called with the
  controller's shape: SetReal of n_in values, GetReal of n_out) in-process, and behind a
  proxy: its own backend (a socketpair), a server on a Unix socket, the same without
  batching (three round trips a step); the proxy's time minus the in-process time is the
  overhead of the transport, the server and the proxy, per step;
* ``RegionHinfController`` in-process and behind a proxy with its own backend (the
  controller's own work moves to the backend process: the difference is the overhead
  again, plus what the two processes cost each other on a shared machine).

Variants run interleaved, ``--block`` steps each, ``--rounds`` times; the figures are the
median and the 99th percentile of the per-step times, and the overhead (median minus the
in-process median; p99 minus the in-process median).

    .venv/bin/python benchmarks/remote_roundtrip.py [--rounds 40] [--block 500]
"""

from __future__ import annotations

import argparse
import ctypes
import os
import statistics
import sys
import tempfile
import time
from ctypes import c_double, c_size_t, c_uint, c_void_p
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


class Stepper:
    """One instance and its per-step calls, prepared (ctypes arrays made once)."""

    def __init__(self, fmu: Path, name: str, inputs: list[int], outputs: list[int],
                 values: list[float], env: dict[str, str] | None = None):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        from orchestration.core.fmi import logging_callbacks

        self.name = name
        old = {k: os.environ.get(k) for k in (env or {})}
        os.environ.update(env or {})
        try:
            md = read_model_description(str(fmu))
            self.cb = logging_callbacks(lambda *a: None)
            self.slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                                   modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
            self.slave.instantiate(callbacks=self.cb, loggingOn=False)
        finally:
            for k, v in old.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        lib = ctypes.PyDLL(self.slave.dll._name, handle=self.slave.dll._handle)
        c = c_void_p(self.slave.component)
        lib.fmi2SetupExperiment(c, 0, c_double(0), c_double(0), 0, c_double(0))
        lib.fmi2EnterInitializationMode(c)
        lib.fmi2ExitInitializationMode(c)
        self.set = lib.fmi2SetReal
        self.step_fn = lib.fmi2DoStep
        self.get = lib.fmi2GetReal
        self.c = c
        self.in_refs = (c_uint * len(inputs))(*inputs)
        self.in_vals = (c_double * len(inputs))(*values)
        self.n_in = c_size_t(len(inputs))
        self.out_refs = (c_uint * len(outputs))(*outputs)
        self.out_vals = (c_double * len(outputs))()
        self.n_out = c_size_t(len(outputs))
        self.t = 0.0
        self.h = c_double(0.01)
        self.times: list[int] = []

    def run(self, n: int) -> None:
        clock = time.perf_counter_ns
        times = self.times
        c, set_, step, get = self.c, self.set, self.step_fn, self.get
        ir, iv, ni, orf, ov, no, h = (self.in_refs, self.in_vals, self.n_in, self.out_refs,
                                      self.out_vals, self.n_out, self.h)
        for _ in range(n):
            t0 = clock()
            st = set_(c, ir, ni, iv) | step(c, c_double(self.t), h, 1) | get(c, orf, no, ov)
            times.append(clock() - t0)
            if st > 1:
                raise RuntimeError(f"{self.name}: a call failed (status {st})")
            self.t += 0.01


def _percentile(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(round(q * (len(s) - 1))))]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=40)
    p.add_argument("--block", type=int, default=500)
    args = p.parse_args(argv)

    from fmpy import read_model_description

    from orchestration import config
    from orchestration.remote.launcher import start_backend
    from orchestration.remote.proxy import build_proxy
    from tests.remote_probe import VR, build_probe_fmu

    controller = config.fmu_dir() / "RegionHinfController.fmu"
    md = read_model_description(str(controller))
    inputs = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    c_in = [v.valueReference for v in inputs]
    c_vals = [float(v.start or 0.0) for v in inputs]  # the start values: a valid input
    c_out = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    with tempfile.TemporaryDirectory(prefix="odin-remote-bench-") as tmp:
        tmp = Path(tmp)
        probe = build_probe_fmu(tmp / "probe")
        p_in = [VR["u"]] * len(c_in)
        p_out = [VR["y"], VR["x"], VR["u"], VR["k"]] * (len(c_out) // 4) + [VR["y"]] * (len(c_out) % 4)
        server = start_backend(probe)
        own = build_proxy(probe, tmp / "own" / "RemoteProbe.fmu").path
        unix = build_proxy(probe, tmp / "unix" / "RemoteProbe.fmu", connect=server.address).path
        cproxy = build_proxy(controller, tmp / "c" / "RegionHinfController.fmu").path
        variants = [
            Stepper(probe, "probe in-process", p_in, p_out, c_vals),
            Stepper(own, "probe, own backend", p_in, p_out, c_vals),
            Stepper(unix, "probe, unix server", p_in, p_out, c_vals),
            Stepper(unix, "probe, unix, no batching", p_in, p_out, c_vals,
                    {"ODIN_COSIM_PROXY_BATCH": "0"}),
            Stepper(controller, "controller in-process", c_in, c_out, c_vals),
            Stepper(cproxy, "controller, own backend", c_in, c_out, c_vals),
        ]
        for v in variants:  # warm-up: caches, prepared calls, the prefetch plan
            v.run(200)
            v.times.clear()
        for _ in range(args.rounds):
            for v in variants:
                v.run(args.block)
        load = os.getloadavg()
        print(f"{time.strftime('%Y-%m-%d %H:%M')}, load average {load[0]:.2f} {load[1]:.2f} "
              f"{load[2]:.2f}, {os.cpu_count()} cores; {args.rounds} rounds x {args.block} steps "
              f"per variant, interleaved")
        print(f"one step: SetReal of {len(c_in)}, DoStep, GetReal of {len(c_out)} "
              f"(the controller's Real inputs and outputs)")
        print(f"  {'variant':28s} {'median us':>10s} {'p99 us':>9s} {'overhead median':>16s} "
              f"{'overhead p99':>13s}")
        base = {}
        for v in variants:
            us = [t / 1000 for t in v.times]
            med, p99 = statistics.median(us), _percentile(us, 0.99)
            kind = v.name.split()[0].rstrip(",")
            if "in-process" in v.name:
                base[kind] = med
                extra = ""
            else:
                extra = f"{med - base[kind]:16.1f} {p99 - base[kind]:13.1f}"
            print(f"  {v.name:28s} {med:10.1f} {p99:9.1f} {extra}")
        server.stop()
    sys.stdout.flush()
    os._exit(0)  # FMU libraries stay loaded: no teardown (orchestration/procs.py)


if __name__ == "__main__":
    main()
