"""Campaign throughput with 1 and 2 local Dask workers (issue 8 target: 2 workers >= 1.8x).

    python benchmarks/sweep_scaling.py [--runs-per-controller 8] [--duration 75] [--repeats 3]

The campaign is the station-keeping pair (set-point tracking and region H-infinity) over
``--runs-per-controller`` seeds, ``--duration`` simulated seconds each: the shipped
``orchestration/data/sweeps/seeds.toml`` with its seed list and duration replaced. Both clusters
(LocalCluster, processes, one thread per worker) are started first and kept; the repeats
alternate 1 and 2 workers, each into a fresh folder, and time ``run_sweep`` from planning to
the last run's metrics (cluster start-up excluded, printed separately). Prints runs per
minute (median of the repeats) and the ratio. FMUs: build/fmus or $ODIN_COSIM_FMU_DIR.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs-per-controller", type=int, default=8)
    ap.add_argument("--duration", type=float, default=75.0,
                    help="simulated seconds per run (default: %(default)s, the paper scenarios')")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", default="1,2", help="worker counts to compare (default: %(default)s)")
    args = ap.parse_args()

    from orchestration.campaign.executor import run_sweep, start_client
    from orchestration.campaign.spec import load_sweep

    text = (ROOT / "orchestration" / "sweeps" / "seeds.toml").read_text()
    seeds = ", ".join(str(100 + i) for i in range(args.runs_per_controller))
    lines = []
    for line in text.splitlines():
        if line.startswith("seed = "):
            line = f"seed = [{seeds}]"
        elif line.startswith("duration = "):
            line = f"duration = {args.duration!r}"
        lines.append(line)
    tmp = Path(tempfile.mkdtemp(prefix="sweep-scaling-"))
    sweep_file = tmp / "scaling.toml"
    sweep_file.write_text("\n".join(lines) + "\n")
    sweep = load_sweep(sweep_file)

    counts = [int(x) for x in args.workers.split(",")]
    clients = {}
    for n in counts:
        t0 = time.perf_counter()
        clients[n] = start_client(workers=n)
        print(f"LocalCluster with {n} worker(s) started in {time.perf_counter() - t0:.1f} s")
    times: dict[int, list[float]] = {n: [] for n in counts}
    n_runs = None
    try:
        for r in range(args.repeats):
            for n in counts:
                out = tmp / f"w{n}-r{r}"
                t0 = time.perf_counter()
                res = run_sweep(sweep, out, client=clients[n][0], progress=False, report=False)
                dt = time.perf_counter() - t0
                if res.failed:
                    print(f"  {len(res.failed)} runs failed: {res.failed[:3]}", file=sys.stderr)
                    return 1
                n_runs = len(res.executed)
                times[n].append(dt)
                print(f"repeat {r + 1}: {n} worker(s): {n_runs} runs in {dt:.2f} s "
                      f"({60 * n_runs / dt:.1f} runs/min)")
    finally:
        for client, cluster in clients.values():
            client.close()
            cluster.close()
    print(f"\ncampaign: {n_runs} runs (2 controllers x {args.runs_per_controller} seeds, "
          f"{args.duration:g} s simulated each), {os.cpu_count()} CPUs, median of {args.repeats}")
    rpm = {}
    for n in counts:
        med = statistics.median(times[n])
        rpm[n] = 60 * n_runs / med
        print(f"  {n} worker(s): {med:.2f} s wall, {rpm[n]:.1f} runs/min "
              f"(all: {', '.join(f'{t:.2f}' for t in times[n])} s)")
    if len(counts) >= 2:
        a, b = counts[0], counts[-1]
        print(f"  ratio {b} vs {a} worker(s): {rpm[b] / rpm[a]:.2f}x (target >= 1.8x)")
    return 0


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    os._exit(code)
