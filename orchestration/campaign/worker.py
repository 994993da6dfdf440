"""One run of a campaign, in a process of its own: ``python -m orchestration.campaign.worker TASK.json``.

Started by :func:`orchestration.campaign.launch.execute_task` (the Dask task). Runs the
scenario of ``TASK.json`` into the task's directory, writes ``metrics.json`` and
the dataset link, then leaves with ``os._exit``: pythonfmu 0.7's native
libraries can corrupt the heap at interpreter teardown, which must not turn a
finished run into a crash. If the parent (the Dask worker) dies, the kernel
sends this process SIGTERM (Linux ``PR_SET_PDEATHSIG``); the run then stops
between two steps and is recorded as ``interrupted``, so a resume re-runs it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import sys
import time
import traceback
from pathlib import Path

from ..procs import run_and_exit


def _die_with_parent() -> None:
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() == 1:  # the parent is already gone
            os.kill(os.getpid(), signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def base_row(task: dict) -> dict:
    """The identity fields of a task's metrics row (status and error still None)."""
    import socket

    return {"run_id": task["run_id"], "point_id": task["point_id"], "controller": task["controller"],
            "campaign": task["campaign"], "attempt": task["attempt"], "status": None, "error": None,
            "values": task["values"], "host": socket.gethostname()}


def run_task(task_path: Path) -> dict:
    """Body of the run process: run, metrics, dataset link."""
    from ..core.results import write_json_atomic
    from ..core.run import run_scenario
    from ..core.scenario import scenario_from_dict
    from ..studies.metrics import run_metrics

    task_path = Path(task_path)
    run_dir = task_path.parent
    task = json.loads(task_path.read_text())
    row = base_row(task)
    row["started"] = time.time()
    part = Path(task["timeseries_dir"]) / f"run_id={task['run_id']}" / "part-0.parquet"
    part.unlink(missing_ok=True)
    for stale in ("run.json", "timeseries.parquet"):
        (run_dir / stale).unlink(missing_ok=True)
    try:
        scenario = scenario_from_dict(task["scenario"], Path(task["scenario_source"]))
        scenario = dataclasses.replace(scenario, name=task["run_id"])
        res = run_scenario(scenario, run_dir, csv=False, progress=False)
        row.update(status=res.status, error=res.error, steps=res.steps, end_time=res.end_time,
                   sim_wall_time_s=res.wall_time)
    except Exception as exc:  # set-up failed before run_scenario wrote anything
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}")
        if not (run_dir / "run.json").is_file():
            write_json_atomic(run_dir / "run.json", {"scenario": task["run_id"], "status": "failed",
                                                     "error": row["error"]})
    if row["status"] == "complete":
        try:
            row.update(run_metrics(run_dir))
        except Exception as exc:
            row["metrics_error"] = f"{type(exc).__name__}: {exc}"
        part.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(run_dir / "timeseries.parquet", part)
        except OSError:
            import shutil

            shutil.copyfile(run_dir / "timeseries.parquet", part)
    row["finished"] = time.time()
    write_json_atomic(run_dir / "metrics.json", row)
    return row


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python -m orchestration.campaign.worker TASK.json", file=sys.stderr)
        return 2
    _die_with_parent()
    try:
        row = run_task(argv[0])
    except BaseException:
        traceback.print_exc()
        return 1
    return 0 if row.get("status") in ("complete", "failed", "interrupted") else 1


if __name__ == "__main__":  # pragma: no cover
    run_and_exit(lambda: main(sys.argv[1:]))
