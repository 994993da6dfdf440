"""A paced run and how well it kept its deadlines (docs/performance.md, "Real-time runs").

Runs a scenario with ``--real-time FACTOR`` (default: lawnmower-hinf at 100 Hz for 600 s,
i.e. 60 000 deadlines in 10 minutes) and prints run.json's ``real_time`` figures: missed
deadlines, lateness percentiles (the jitter), the total and rolling real-time factors, the
scheduling it got, and the CPU time the pacing took (process CPU over wall time). With
``--remote INSTANCE`` that component runs behind a proxy in its own backend process (the
software-in-the-loop split, docs/remote.md).

    .venv/bin/python benchmarks/realtime.py [--duration 600] [--factor 1] [--policy fifo]
        [--scenario lawnmower-hinf] [--remote controller]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="lawnmower-hinf")
    ap.add_argument("--duration", type=float, default=600.0, help="simulated seconds (default: 600)")
    ap.add_argument("--factor", type=float, default=1.0, help="target real-time factor (default: 1)")
    ap.add_argument("--policy", choices=["fifo", "normal"], default="fifo")
    ap.add_argument("--remote", action="append", default=[], metavar="INSTANCE",
                    help="run this component behind a proxy, in its own backend process")
    args = ap.parse_args(argv)

    from orchestration.core.run import run_scenario
    from orchestration.core.scenario import load_scenario

    sc = load_scenario(args.scenario).with_overrides(duration=args.duration)
    with tempfile.TemporaryDirectory(prefix="odin-realtime-") as tmp:
        if args.remote:
            from orchestration.remote.scenarios import with_proxies

            sc = with_proxies(sc, args.remote, Path(tmp) / "proxies")
        load = os.getloadavg()
        cpu0, wall0 = time.process_time(), time.perf_counter()
        res = run_scenario(sc, Path(tmp) / "run", progress=False, real_time=args.factor,
                           real_time_policy=args.policy)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        if res.status != "complete":
            print(f"the run {res.status}: {res.error}", file=sys.stderr)
            return 1
        rt = json.loads((Path(tmp) / "run" / "run.json").read_text())["real_time"]
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    lat = rt["lateness_ms"]
    print(f"{args.scenario}: {args.duration:g} s at h = {sc.step:g} s, target {args.factor:g}x real time"
          f"{', remote: ' + ', '.join(args.remote) if args.remote else ''}; scheduling: {rt['scheduling']}")
    print(f"load average before: {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f}")
    print(f"deadlines: {rt['steps']}, missed {rt['missed_deadlines']} "
          f"({100 * rt['missed_fraction']:.3f} %)")
    print(f"lateness [ms]: p50 {lat['p50']:.3f}  p90 {lat['p90']:.3f}  p99 {lat['p99']:.3f}  "
          f"p99.9 {lat['p99.9']:.3f}  max {lat['max']:.3f}")
    print(f"real-time factor: total {rt['total_factor']:.6f}, last {rt['rolling_window_s']:g} s "
          f"{rt['rolling_factor']:.6f}; spin at the end {rt['spin_ms']:.3f} ms")
    print(f"CPU: this process {cpu:.1f} s of {wall:.1f} s wall ({100 * cpu / wall:.1f} %)"
          f"{f'; backends {children.ru_utime + children.ru_stime:.1f} s' if args.remote else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
