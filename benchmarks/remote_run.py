"""A whole run with the controller remote against the same run in-process (docs/performance.md).

Each run is a fresh process (``python benchmarks/remote_run.py child ...``) that builds the
scenario's master (orchestration.core.run.build_master), times ``setup()`` (for the remote
run this includes starting the controller's backend process and its Python) and the step
loop separately, and prints them; the parent also times the child as a whole process.
In-process and remote runs alternate, ``--repeats`` each; medians are printed.

    .venv/bin/python benchmarks/remote_run.py [SCENARIO] [--duration S] [--repeats N]
                                              [--instances controller,...]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def child(scenario_name: str, duration: float, proxies: str) -> None:
    from orchestration.core.run import build_master
    from orchestration.core.scenario import load_scenario

    scenario = load_scenario(scenario_name).with_overrides(duration=duration)
    if proxies:
        scenario = scenario.with_overrides(components=json.loads(proxies))
    master = build_master(scenario)
    t0 = time.perf_counter()
    master.setup()
    t1 = time.perf_counter()
    step = master.step
    for _ in range(scenario.n_steps):
        step()
    t2 = time.perf_counter()
    master.close()
    t3 = time.perf_counter()
    print(json.dumps({"setup_s": t1 - t0, "loop_s": t2 - t1, "close_s": t3 - t2,
                      "steps": scenario.n_steps}))
    sys.stdout.flush()
    os._exit(0)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenario", nargs="?", default="lawnmower-hinf")
    p.add_argument("--duration", type=float, default=120.0)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--instances", default="controller")
    args = p.parse_args(argv)

    from orchestration.core.scenario import load_scenario
    from orchestration.remote.scenarios import with_proxies

    instances = [i for i in args.instances.split(",") if i]
    with tempfile.TemporaryDirectory(prefix="odin-remote-run-") as tmp:
        remote = with_proxies(load_scenario(args.scenario), instances, tmp)
        swaps = json.dumps({i: remote.components[i] for i in instances})
        rows = {"in-process": [], "remote": []}
        for _ in range(args.repeats):
            for kind, proxies in (("in-process", ""), ("remote", swaps)):
                t = time.perf_counter()
                out = subprocess.run([sys.executable, __file__, "child", args.scenario,
                                      repr(args.duration), proxies], capture_output=True, text=True,
                                     check=True, cwd=ROOT).stdout
                fig = json.loads(out.strip().splitlines()[-1])
                fig["process_s"] = time.perf_counter() - t
                rows[kind].append(fig)
    load = os.getloadavg()
    steps = rows["in-process"][0]["steps"]
    print(f"{time.strftime('%Y-%m-%d %H:%M')}, load average {load[0]:.2f} {load[1]:.2f} "
          f"{load[2]:.2f}; {args.scenario}, {args.duration:g} s simulated ({steps} steps), "
          f"{', '.join(instances)} remote (own backend); medians of {args.repeats} alternating runs")
    print(f"  {'':12s} {'setup [s]':>10s} {'loop [s]':>10s} {'us/step':>9s} {'process [s]':>12s}")
    med = {}
    for kind, figs in rows.items():
        m = {k: statistics.median(f[k] for f in figs) for k in ("setup_s", "loop_s", "process_s")}
        med[kind] = m
        print(f"  {kind:12s} {m['setup_s']:10.3f} {m['loop_s']:10.3f} "
              f"{m['loop_s'] / steps * 1e6:9.1f} {m['process_s']:12.3f}")
    for kind, figs in rows.items():
        print(f"  {kind:12s} step loop of each run [s]: "
              + " ".join(f"{f['loop_s']:.3f}" for f in figs))
    r = {k: med["remote"][k] / med["in-process"][k] for k in ("loop_s", "process_s")}
    print(f"  remote / in-process: step loop {r['loop_s']:.2f}x, whole process {r['process_s']:.2f}x")
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "child":
        child(sys.argv[2], float(sys.argv[3]), sys.argv[4] if len(sys.argv) > 4 else "")
    sys.exit(main())
