"""``odin-cosim bench``: speed and memory of a scenario, our master next to libcosim and Ecos.

Every measurement runs in a fresh interpreter (``python -m orchestration.interop.bench
--child ...``), so the FMUs' libraries, the memory peak and the timings of one run
never leak into the next; repeats of the three masters are interleaved, so a
busy machine slows them alike, and the figures printed are medians.

Printed per master: wall time of the run, real-time factor (simulated seconds per
wall second). For our master also: the time spent inside the FMUs' FMI calls
(fmi2DoStep, fmi2GetReal, fmi2SetReal) per instance and the rest (the master: the
algorithm, bookkeeping and the result writer), measured in a separate run whose
hot-path FMI calls are timed through the master's ``fmi_call_logger`` hook (the timing
itself counts as master time);
and the peak resident memory of a run and of a run 10 times longer.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..procs import hard_exit
from .external import TOOLS


# ------------------------------------------------------------------ the child
def child(scenario_name: str, duration: float, timed: bool) -> dict:
    """One run of our master (in this fresh process); returns its figures."""
    from ..core.run import run_scenario
    from ..core.scenario import load_scenario

    scenario = load_scenario(scenario_name).with_overrides(duration=duration)
    timing: dict[str, float] = {}

    def on_fmi_call(instance: str, function: str, seconds: float) -> None:
        timing[instance] = timing.get(instance, 0.0) + seconds

    with tempfile.TemporaryDirectory(prefix="odin-bench-") as tmp:
        t = time.perf_counter()
        result = run_scenario(scenario, Path(tmp) / "run", progress=False,
                              fmi_call_logger=on_fmi_call if timed else None)
        wall = time.perf_counter() - t
    if result.status != "complete":
        raise RuntimeError(f"benchmark run {result.status}: {result.error}")
    return {
        "wall_s": wall,
        "loop_s": result.wall_time,
        "steps": result.steps,
        "simulated_s": duration,
        "fmu_s": timing,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def _run_child(scenario: str, duration: float, timed: bool) -> dict:
    out = subprocess.run(
        [sys.executable, "-m", "orchestration.interop.bench", "--child", scenario, str(duration)]
        + (["--timed"] if timed else []),
        capture_output=True, text=True, env=dict(os.environ),
    )
    if out.returncode != 0:
        raise RuntimeError(f"benchmark child failed ({out.returncode}): {out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


# ----------------------------------------------------------------- the parent
def bench(scenario: str = "lawnmower-hinf", duration: float = 60.0, repeats: int = 3,
          tools=TOOLS, memory: bool = True) -> dict:
    """Measure and return every figure (see the module docstring)."""
    from ..core.scenario import load_scenario
    from ..core.system import read_ssd
    from .crosscheck import real_outputs
    from .external import run_ecos, run_libcosim
    from .ssp import export_ssp

    sc = load_scenario(scenario).with_overrides(duration=duration)
    runners = {"libcosim": run_libcosim, "ecos": run_ecos}
    walls: dict[str, list[float]] = {"odin-cosim": [], **{t: [] for t in tools}}
    with tempfile.TemporaryDirectory(prefix="odin-bench-") as tmp:
        ssp = export_ssp(sc, Path(tmp) / f"{scenario}.ssp")
        recorded = real_outputs(read_ssd(ssp))  # all they can record: every Real output
        for _ in range(repeats):
            walls["odin-cosim"].append(_run_child(scenario, duration, timed=False)["wall_s"])
            for tool in tools:
                t = time.perf_counter()
                df = runners[tool](ssp, sc.start_time + duration, sc.step, variables=recorded)
                walls[tool].append(df.attrs.get("load_s", 0.0) + df.attrs.get("run_s", time.perf_counter() - t))
    timed = _run_child(scenario, duration, timed=True)
    result = {
        "scenario": scenario, "duration_s": duration, "step_s": sc.step, "repeats": repeats,
        "wall_s": {k: statistics.median(v) for k, v in walls.items()},
        "all_wall_s": walls,
        "fmu_s": timed["fmu_s"], "timed_loop_s": timed["loop_s"],
    }
    result["real_time_factor"] = {k: duration / v for k, v in result["wall_s"].items()}
    fmu_total = sum(timed["fmu_s"].values())
    result["master_share"] = 1.0 - fmu_total / timed["loop_s"] if timed["loop_s"] else None
    if memory:
        short = _run_child(scenario, duration, timed=False)["peak_rss_mb"]
        long = _run_child(scenario, 10 * duration, timed=False)["peak_rss_mb"]
        result["peak_rss_mb"] = {"duration": short, "10x duration": long, "ratio": long / short}
    return result


def format_bench(r: dict) -> str:
    lines = [f"scenario {r['scenario']}: {r['duration_s']:g} s at h = {r['step_s']:g} s, "
             f"medians of {r['repeats']} interleaved runs"]
    ours = r["wall_s"]["odin-cosim"]
    lines.append(f"{'master':12s} {'wall [s]':>9s} {'x real time':>12s} {'vs ours':>8s}")
    for name, wall in r["wall_s"].items():
        lines.append(f"{name:12s} {wall:9.3f} {r['real_time_factor'][name]:12.1f} {wall / ours:8.2f}")
    loop = r["timed_loop_s"]
    lines.append(f"time inside the FMUs (timed run, loop {loop:.3f} s):")
    for name, t in sorted(r["fmu_s"].items(), key=lambda kv: -kv[1]):
        lines.append(f"  {name:12s} {t:8.3f} s  {100 * t / loop:5.1f} %")
    lines.append(f"  {'master':12s} {loop - sum(r['fmu_s'].values()):8.3f} s  {100 * r['master_share']:5.1f} %")
    if "peak_rss_mb" in r:
        m = r["peak_rss_mb"]
        lines.append(f"peak memory: {m['duration']:.1f} MB ({r['duration_s']:g} s), "
                     f"{m['10x duration']:.1f} MB ({10 * r['duration_s']:g} s): ratio {m['ratio']:.2f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m orchestration.interop.bench")
    p.add_argument("--child", nargs=2, metavar=("SCENARIO", "DURATION"))
    p.add_argument("--timed", action="store_true")
    args = p.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child[0], float(args.child[1]), args.timed)))
        hard_exit(0)  # skip the FMU libraries' teardown (orchestration/procs.py)
    p.error("use `odin-cosim bench`")
    return 2


if __name__ == "__main__":  # pragma: no cover
    main()
