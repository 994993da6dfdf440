"""``odin-cosim bench``: speed and memory of the step loop and of whole runs, our master next
to libcosim and Ecos on the same FMUs.

Every measurement runs in a fresh interpreter (``python -m orchestration.interop.bench
--child ...``, which imports no more than a run does, or the ``odin-cosim`` console script
itself), so the FMUs' libraries, the memory peak and the timings of one run never leak
into the next; the repeats of the three
masters are interleaved, so a busy machine slows them alike, and the figures printed are
medians. Figures:

* **the step loop** of ``scenario`` (``duration`` simulated seconds): ours is
  :meth:`Master.step <orchestration.core.master.Master.step>` alone, after set-up and 200
  warm-up steps, in CPU time (``time.process_time``, which other processes do not inflate)
  and wall time per step; libcosim's and Ecos's is their stepping loop with their
  observer (wall time, as they report it), per step. The real-time factor is the
  communication step over the time per step.
* **whole runs**, for each of :data:`WHOLE_RUNS` (the 120 s lawnmower-hinf run and the
  75 s station-hinf run, each at its own duration): ours is ``odin-cosim run SCENARIO
  --quiet`` from process start to exit (interpreter, imports, FMU loading, the run,
  the parquet file; CPU of the process and wall time); libcosim's and Ecos's is their
  load and run times (``load_s + run_s``: without their interpreter start and the harness
  that collects their results).
* **inside the step loop** (ours): a run whose hot-path FMI calls are timed through the
  master's ``fmi_call_logger`` hook with the thread's CPU time (the cost of reading that
  clock, calibrated, is subtracted from every call), per instance; the master's share is
  what the untimed loop spends outside those calls.
* **peak memory** of a run and of a run 10 times longer (the process's peak resident set,
  ``VmHWM``).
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

#: The whole runs the targets are stated for (docs/performance.md): scenario, its duration.
WHOLE_RUNS = (("lawnmower-hinf", None), ("station-hinf", None))
#: Steps before the step loop is timed (first calls, caches).
WARMUP_STEPS = 200


# ------------------------------------------------------------------ the children
def child_loop(scenario_name: str, duration: float) -> dict:
    """The step loop alone, in this fresh process: CPU and wall time per step."""
    from ..core.run import build_master
    from ..core.scenario import load_scenario

    sc = load_scenario(scenario_name).with_overrides(duration=duration)
    master = build_master(sc)
    master.setup()
    n = max(1, sc.n_steps - WARMUP_STEPS)
    for _ in range(min(WARMUP_STEPS, sc.n_steps)):
        master.step()
    c, w = time.process_time(), time.perf_counter()
    for _ in range(n):
        master.step()
    cpu, wall = time.process_time() - c, time.perf_counter() - w
    return {"steps": n, "step_s": sc.step, "cpu_us": cpu / n * 1e6, "wall_us": wall / n * 1e6}


def child_calls(scenario_name: str, duration: float) -> dict:
    """The step loop with every hot-path FMI call timed (thread CPU time, per instance)."""
    from ..core.run import build_master
    from ..core.scenario import load_scenario

    clock = time.thread_time_ns
    reps = 20000
    acc: dict[str, float] = {}
    calls = [0]
    overhead = [0.0]
    intervals: list[float] = []

    def logger(instance: str, function: str, ns: float) -> None:
        if not instance:  # the calibration's no-op
            intervals.append(ns)
            return
        acc[instance] = acc.get(instance, 0.0) + ns - overhead[0]
        calls[0] += 1

    sc = load_scenario(scenario_name).with_overrides(duration=duration)
    master = build_master(sc, fmi_call_logger=logger, fmi_call_clock=clock)  # on the CPU clock
    timed = master.timed_call  # the hook as the loop uses it, to calibrate its cost
    master.setup()
    for _ in range(min(WARMUP_STEPS, sc.n_steps)):
        master.step()
    # the hook around a no-op (a builtin of about 40 ns): what it measures of itself inside
    # the interval (the clock reading, the call through the closure), subtracted from every
    # call, and what it adds outside the interval (the logger), subtracted from the master
    noop = timed("", "", int)
    c = clock()
    for _ in range(reps):
        noop()
    per_noop = (clock() - c) / reps
    overhead[0] = statistics.median(intervals)
    hook_ns = per_noop - overhead[0]
    acc.clear()
    calls[0] = 0
    n = max(1, sc.n_steps - WARMUP_STEPS)
    c = clock()
    for _ in range(n):
        master.step()
    total = clock() - c
    per_step = calls[0] / n
    inside = sum(acc.values()) / n
    return {"steps": n, "calls_per_step": per_step, "clock_read_ns": overhead[0],
            "hook_ns": hook_ns, "timed_loop_us": total / n / 1e3,
            # the loop less the calls less the hook: the master's own time per step
            "master_us": max(0.0, total / n - inside - per_step * hook_ns) / 1e3,
            "fmu_us": {k: v / n / 1e3 for k, v in acc.items()}}


def child_memory(scenario_name: str, duration: float) -> dict:
    """One whole run of our master in this process; its peak resident memory."""
    from ..core.run import run_scenario
    from ..core.scenario import load_scenario

    scenario = load_scenario(scenario_name).with_overrides(duration=duration)
    with tempfile.TemporaryDirectory(prefix="odin-bench-") as tmp:
        result = run_scenario(scenario, Path(tmp) / "run", progress=False)
    if result.status != "complete":
        raise RuntimeError(f"benchmark run {result.status}: {result.error}")
    return {"peak_rss_mb": peak_rss_mb()}


def peak_rss_mb() -> float:
    """This process's peak resident memory [MB]: ``VmHWM`` (Linux), else ``ru_maxrss``.

    ``ru_maxrss`` survives ``execve``: a child started by a large parent reports at least
    the parent's size (the benchmark's parent had grown to 190 MB), ``VmHWM`` is the
    process's own."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


CHILDREN = {"loop": child_loop, "calls": child_calls, "memory": child_memory}


def _run_child(kind: str, scenario: str, duration: float) -> dict:
    out = subprocess.run(
        [sys.executable, "-m", "orchestration.interop.bench", "--child", kind, scenario,
         str(duration)], capture_output=True, text=True, env=dict(os.environ),
    )
    if out.returncode != 0:
        raise RuntimeError(f"benchmark child failed ({out.returncode}): {out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def whole_run(scenario: str, duration: float | None = None) -> dict:
    """``odin-cosim run`` from process start to exit: wall and CPU seconds."""
    with tempfile.TemporaryDirectory(prefix="odin-bench-") as tmp:
        cmd = [sys.executable, "-m", "orchestration.cli", "run", scenario, "--quiet",
               "--out", str(Path(tmp) / "run")]
        if duration is not None:
            cmd += ["--duration", repr(float(duration))]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        out = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
        wall = time.perf_counter() - t
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if out.returncode != 0:
        raise RuntimeError(f"odin-cosim run {scenario} failed ({out.returncode}): {out.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu}


# ----------------------------------------------------------------- the parent
def _median(values):
    return statistics.median(values) if values else None


def _tool_run(runner, ssp, scenario, duration: float, errors: list, tool: str):
    """The tool's table of a run of ``scenario`` (every Real output), or None (the reason
    in ``errors``)."""
    from ..core.ssp import read_ssd
    from .crosscheck import real_outputs

    try:
        return runner(ssp, scenario.start_time + duration, scenario.step,
                      variables=real_outputs(read_ssd(ssp)))
    except RuntimeError as exc:
        errors.append(f"{tool}, {scenario.name} {duration:g} s: {str(exc).splitlines()[0]}")
        return None


def bench(scenario: str = "lawnmower-hinf", duration: float | None = 60.0, repeats: int = 3,
          tools=None, memory: bool = True, whole_runs=WHOLE_RUNS) -> dict:
    """Measure and return every figure (see the module docstring); ``tools``: default
    every external master (:data:`orchestration.interop.external.TOOLS`)."""
    from ..core.scenario import load_scenario
    from .external import TOOLS, run_ecos, run_libcosim
    from .ssp import export_ssp

    tools = TOOLS if tools is None else tools
    runners = {"libcosim": run_libcosim, "ecos": run_ecos}
    sc = load_scenario(scenario)
    duration = float(duration if duration is not None else sc.duration)
    sc = sc.with_overrides(duration=duration)
    wholes = [(name, float(d if d is not None else load_scenario(name).duration))
              for name, d in whole_runs]
    loop: dict[str, dict[str, list[float]]] = {"odin-cosim": {"cpu_us": [], "wall_us": []},
                                               **{t: {"wall_us": []} for t in tools}}
    whole: dict[str, dict[str, dict[str, list[float]]]] = {
        name: {"odin-cosim": {"wall_s": [], "cpu_s": []}, **{t: {"wall_s": []} for t in tools}}
        for name, _ in wholes}
    load = os.getloadavg()
    errors: list[str] = []
    with tempfile.TemporaryDirectory(prefix="odin-bench-") as tmp:
        ssps = {}  # (scenario, duration) -> (Scenario, exported .ssp)
        for i, (name, d) in enumerate([(scenario, duration), *wholes]):
            s = load_scenario(name).with_overrides(duration=d)
            ssps.setdefault((name, d), (s, export_ssp(s, Path(tmp) / f"{i}-{name}.ssp")))
        for _ in range(repeats):
            r = _run_child("loop", scenario, duration)
            loop["odin-cosim"]["cpu_us"].append(r["cpu_us"])
            loop["odin-cosim"]["wall_us"].append(r["wall_us"])
            for tool in tools:
                s, ssp = ssps[(scenario, duration)]
                df = _tool_run(runners[tool], ssp, s, duration, errors, tool)
                if df is not None:
                    loop[tool]["wall_us"].append(df.attrs["run_s"] / s.n_steps * 1e6)
            for name, d in wholes:
                r = whole_run(name, d)
                whole[name]["odin-cosim"]["wall_s"].append(r["wall_s"])
                whole[name]["odin-cosim"]["cpu_s"].append(r["cpu_s"])
                for tool in tools:
                    s, ssp = ssps[(name, d)]
                    df = _tool_run(runners[tool], ssp, s, d, errors, tool)
                    if df is not None:
                        whole[name][tool]["wall_s"].append(df.attrs["load_s"] + df.attrs["run_s"])
    calls = _run_child("calls", scenario, duration)
    result = {
        "scenario": scenario, "duration_s": duration, "step_s": sc.step, "repeats": repeats,
        "load_average": load,
        "loop_us": {m: {k: _median(v) for k, v in fig.items()} for m, fig in loop.items()},
        "all_loop_us": loop,
        "whole": {name: {"duration_s": d, **{m: {k: _median(v) for k, v in fig.items()}
                                              for m, fig in whole[name].items()}}
                  for name, d in wholes},
        "all_whole": whole,
        "calls": calls,
        "errors": sorted(set(errors)),
    }
    result["loop_real_time_factor"] = {
        m: sc.step / (v.get("cpu_us") or v["wall_us"]) * 1e6 if (v.get("cpu_us") or v["wall_us"])
        else None for m, v in result["loop_us"].items()}
    inside = sum(calls["fmu_us"].values())
    result["master_share"] = calls["master_us"] / (calls["master_us"] + inside)
    for name, d in wholes:
        w = result["whole"][name]
        w["real_time_factor"] = {m: d / w[m]["wall_s"] if w[m]["wall_s"] else None
                                 for m in w if isinstance(w[m], dict)}
    if memory:
        short = _run_child("memory", scenario, duration)["peak_rss_mb"]
        long = _run_child("memory", scenario, 10 * duration)["peak_rss_mb"]
        result["peak_rss_mb"] = {"duration": short, "10x duration": long, "ratio": long / short}
    return result


def _num(x, fmt: str, width: int) -> str:
    return format(x, fmt).rjust(width) if x is not None else "n/a".rjust(width)


def format_bench(r: dict) -> str:
    h = r["step_s"]
    la = ", ".join(f"{x:.2f}" for x in r["load_average"])
    lines = [f"scenario {r['scenario']}: {r['duration_s']:g} s at h = {h:g} s; medians of "
             f"{r['repeats']} interleaved repeats (load average before: {la})",
             "step loop (ours: Master.step; libcosim, Ecos: their stepping loop with observer)",
             f"  {'master':12s} {'us/step CPU':>12s} {'us/step wall':>13s} {'x real time':>12s} "
             f"{'vs ours':>8s}"]
    base = r["loop_us"]["odin-cosim"]["cpu_us"]
    for name, v in r["loop_us"].items():
        t = v.get("cpu_us") or v["wall_us"]
        lines.append(f"  {name:12s} {_num(v.get('cpu_us'), '.1f', 12)} {_num(v['wall_us'], '.1f', 13)} "
                     f"{_num(r['loop_real_time_factor'][name], '.1f', 12)} "
                     f"{_num(t / base if t else None, '.2f', 8)}")
    masters = list(r["loop_us"])
    lines.append("whole runs, wall time (ours: odin-cosim run, process start to exit; "
                 "theirs: load + run)")
    lines.append(f"  {'scenario':16s} {'sim':>5s} " + "".join(
        f" {m + ' [s]':>15s} {'x RT':>6s}" for m in masters))
    for name, w in r["whole"].items():
        cells = "".join(f" {_num(w[m]['wall_s'], '.3f', 15)} {_num(w['real_time_factor'][m], '.1f', 6)}"
                        for m in masters)
        lines.append(f"  {name:16s} {w['duration_s']:4g}s{cells}")
        lines.append(f"  {'':16s} {'':5s}  (ours: {w['odin-cosim']['cpu_s']:.3f} s CPU)")
    c = r["calls"]
    lines.append(f"inside the step loop (ours, a timed run: {c['calls_per_step']:.0f} FMI calls per "
                 f"step on the thread's CPU clock; the clock reading ({c['clock_read_ns']:.0f} ns) "
                 f"and the hook ({c['hook_ns']:.0f} ns per call) subtracted):")
    whole_loop = sum(c["fmu_us"].values()) + c["master_us"]
    for name, us in sorted(c["fmu_us"].items(), key=lambda kv: -kv[1]):
        lines.append(f"  {name:12s} {us:8.1f} us/step  {100 * us / whole_loop:5.1f} %  "
                     f"(its FMI calls: the C crossing and the Python in the FMU)")
    lines.append(f"  {'master':12s} {c['master_us']:8.1f} us/step  {100 * r['master_share']:5.1f} %  "
                 f"(Master.step's own Python and ctypes dispatch)")
    if "peak_rss_mb" in r:
        m = r["peak_rss_mb"]
        lines.append(f"peak memory: {m['duration']:.1f} MB ({r['duration_s']:g} s), "
                     f"{m['10x duration']:.1f} MB ({10 * r['duration_s']:g} s): ratio {m['ratio']:.2f}")
    for e in r.get("errors", []):
        lines.append(f"n/a: {e}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m orchestration.interop.bench")
    p.add_argument("--child", nargs=3, metavar=("KIND", "SCENARIO", "DURATION"))
    args = p.parse_args(argv)
    if args.child:
        kind, scenario, duration = args.child
        print(json.dumps(CHILDREN[kind](scenario, float(duration))))
        hard_exit(0)  # skip the FMU libraries' teardown (orchestration/procs.py)
    p.error("use `odin-cosim bench`")
    return 2


if __name__ == "__main__":  # pragma: no cover
    main()
