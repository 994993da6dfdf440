"""Parallel stepping under Jacobi: FMUs in their own processes, stepped at once (issue 23).

Under the Jacobi scheme every FMU steps from the same inputs, so the DoSteps of one
communication step may run concurrently; with every component behind a proxy each runs in
a backend process of its own, so on 2 cores two can compute at the same time. This
prototype measures what that gives, per communication step (medians of interleaved
rounds, CPU and wall):

* ``in-process``: the master (Jacobi), all FMUs in this process: the reference;
* ``remote, sequential``: the master (Jacobi), every component behind a proxy: each DoStep
  a round trip, one after the other;
* ``remote, threads``: the same system, the DoSteps of a step started on one thread per
  instance (ctypes ``CDLL`` calls, which release the GIL while a proxy waits for its
  backend), joined, then the master's reads and writes as in ``Master.step``;
* and the same three with the plant made heavy (``substeps``: its RK4 runs that many
  internal steps per communication step), where one FMU's compute, not the round trips,
  dominates a step; and with the current generator made heavy too (its internal sampling
  step ``dt`` made small), so that two FMUs have much to compute.

The threaded variant is built here from the master's parts (its nodes and data moves), as
a measurement: the master itself stays sequential (docs/performance.md says why).

    .venv/bin/python benchmarks/parallel_jacobi.py [--steps 2000] [--rounds 5] [--heavy 20000]
"""

from __future__ import annotations

import argparse
import ctypes
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

INSTANCES = ["reference", "current", "plant", "controller"]


class ThreadedJacobi:
    """One thread per instance; a step starts every DoStep, waits for all, then reads and
    writes as the master's Jacobi step does."""

    def __init__(self, master):
        self.m = master
        self.calls = []
        for _, dll, component in master.handles():
            lib = ctypes.CDLL(dll._name, handle=dll._handle)  # releases the GIL in the call
            fn = lib.fmi2DoStep
            fn.restype = ctypes.c_int
            fn.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
            self.calls.append((fn, ctypes.c_void_p(component)))
        n = len(self.calls)
        self.go = [threading.Event() for _ in range(n)]
        self.done = threading.Barrier(n + 1)
        self.status = [0] * n
        self.t = 0.0
        self.stop = False
        self.threads = [threading.Thread(target=self._worker, args=(i,), daemon=True) for i in range(n)]
        for th in self.threads:
            th.start()

    def _worker(self, i):
        fn, comp = self.calls[i]
        while True:
            self.go[i].wait()
            self.go[i].clear()
            if self.stop:
                return
            self.status[i] = fn(comp, self.t, self.m.h, 1)
            self.done.wait()

    def step(self):
        m = self.m
        self.t = m.t0 + m.k * m.h
        for e in self.go:
            e.set()
        self.done.wait()
        if max(self.status) > 1:
            raise RuntimeError(f"a DoStep returned {self.status}")
        m.exchange()
        m.k += 1

    def close(self):
        self.stop = True
        for e in self.go:
            e.set()
        for th in self.threads:
            th.join()


def _time(step, steps):
    c, w = time.process_time(), time.perf_counter()
    for _ in range(steps):
        step()
    return (time.process_time() - c) / steps * 1e6, (time.perf_counter() - w) / steps * 1e6


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="lawnmower-hinf")
    ap.add_argument("--steps", type=int, default=2000, help="steps per round (default: 2000)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--heavy", type=int, default=20000,
                    help="the plant's substeps in the heavy variants (default: 20000)")
    ap.add_argument("--heavy-dt", type=float, default=2e-5,
                    help="the current's internal step in the two-heavy variant (default: 2e-5 s)")
    args = ap.parse_args(argv)

    from orchestration.core.run import build_master
    from orchestration.core.scenario import load_scenario
    from orchestration.remote.scenarios import with_proxies

    load = os.getloadavg()
    print(f"{args.scenario}, Jacobi, {args.steps} steps x {args.rounds} interleaved rounds; "
          f"{os.cpu_count()} cores; load average before: {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f}")
    with tempfile.TemporaryDirectory(prefix="odin-parallel-") as tmp:
        plant = f"plant.substeps={args.heavy}"
        for label, sets in (("light (the scenario as shipped)", []),
                            (f"one heavy (plant substeps = {args.heavy})", [plant]),
                            (f"two heavy (and current dt = {args.heavy_dt:g} s)",
                             [plant, f"current.dt={args.heavy_dt!r}"])):
            sc = load_scenario(args.scenario).with_overrides("jacobi", sets or None,
                                                              duration=1e6)
            remote = with_proxies(sc, INSTANCES, Path(tmp) / f"p{len(sets)}")
            masters = {"in-process": build_master(sc), "remote, sequential": build_master(remote),
                       "remote, threads": build_master(remote)}
            for m in masters.values():
                m.setup()
                for _ in range(50):
                    m.step()
            threaded = ThreadedJacobi(masters["remote, threads"])
            steppers = {"in-process": masters["in-process"].step,
                        "remote, sequential": masters["remote, sequential"].step,
                        "remote, threads": threaded.step}
            rounds = {k: [] for k in steppers}
            for _ in range(args.rounds):
                for name, step in steppers.items():
                    rounds[name].append(_time(step, args.steps))
            threaded.close()
            # the three masters computed the same steps: the same outputs (a check, not a timing)
            a, b, c = (m.values for m in masters.values())
            same = bool((a == b).all() and (b == c).all())
            print(f"\n{label}: outputs identical across the three: {same}")
            print(f"  {'variant':22s} {'us/step CPU':>12s} {'us/step wall':>13s} {'wall vs sequential':>19s}")
            seq_wall = statistics.median(w for _, w in rounds["remote, sequential"])
            for name, r in rounds.items():
                cpu, wall = statistics.median(c for c, _ in r), statistics.median(w for _, w in r)
                print(f"  {name:22s} {cpu:12.1f} {wall:13.1f} {seq_wall / wall:18.2f}x")
            for m in masters.values():
                m.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
