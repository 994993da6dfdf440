"""Running a campaign on Dask: submit its runs, collect their rows, write the summary.

Execution (:func:`run_sweep`): every run is a task on a Dask distributed cluster
(a ``LocalCluster`` of processes with one thread each by default, or an existing
scheduler), started by :func:`.launch.execute_task` in a process of its own. Outputs in ``OUT``::

    sweep.toml, campaign.json          the sweep file and every point (id, controller, values)
    runs/<run_id>/                     the run directory (run.json, timeseries.parquet,
                                       scenario.toml) + task.json + metrics.json
    timeseries/run_id=<run_id>/part-0.parquet   hive-partitioned dataset of complete runs
                                       (hard links to the run's parquet file)
    summary.parquet, summary.csv       one row per run: parameters, controller, status,
                                       error, metrics, wall time (rewritten as runs finish)
    report/                            :func:`make_report` (:mod:`.report`)
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ..core.results import write_json_atomic
from ..studies.metrics import METRIC_COLUMNS
from .launch import execute_task, fmu_dir_env
from .plan import Point, check_parameters, default_out, plan, read_row
from .spec import Sweep, load_sweep


@dataclass
class SweepResult:
    out: Path
    points: list[Point]
    executed: list[str]
    skipped: list[str]
    rows: dict[str, dict]
    wall_time: float

    @property
    def failed(self) -> list[str]:
        return [rid for rid, r in self.rows.items() if r.get("status") != "complete"]


def summary_frame(sweep: Sweep, points: list[Point], out: Path):
    """One row per point: parameters, controller, status (``pending`` if never run), metrics."""
    import pandas as pd

    rows = []
    for p in points:
        r = read_row(out, p.run_id) or {"status": "pending"}
        row = {"run_id": p.run_id, "point_id": p.point_id, "controller": p.controller,
               "status": r.get("status"), "error": r.get("error")}
        for k, v in p.values.items():
            row[f"param.{k}"] = json.dumps(v) if isinstance(v, list) else v
        row["seed"] = p.scenario.seed
        row["duration"] = p.scenario.duration
        for k in METRIC_COLUMNS:
            row[k] = r.get(k, float("nan"))
        for k in ("steps", "end_time", "sim_wall_time_s", "wall_time_s", "host", "metrics_error"):
            row[k] = r.get(k)
        row["started"] = pd.to_datetime(r["started"], unit="s", utc=True) if r.get("started") else pd.NaT
        row["finished"] = pd.to_datetime(r["finished"], unit="s", utc=True) if r.get("finished") else pd.NaT
        rows.append(row)
    df = pd.DataFrame(rows)
    for k in ("steps",):
        df[k] = pd.to_numeric(df[k], errors="coerce").astype("Int64")
    for k in ("end_time", "sim_wall_time_s", "wall_time_s", *METRIC_COLUMNS):
        df[k] = pd.to_numeric(df[k], errors="coerce")
    for k in ("error", "host", "metrics_error"):
        df[k] = df[k].astype("string")
    return df


def write_summary(sweep: Sweep, points: list[Point], out: Path):
    """``summary.parquet`` and ``summary.csv`` (each replaced atomically)."""
    out = Path(out)
    df = summary_frame(sweep, points, out)
    tmp = out / "summary.parquet.tmp"
    df.to_parquet(tmp, index=False)
    os.replace(tmp, out / "summary.parquet")
    tmp = out / "summary.csv.tmp"
    df.to_csv(tmp, index=False)
    os.replace(tmp, out / "summary.csv")
    return df


def _write_campaign(sweep: Sweep, points: list[Point], out: Path) -> None:
    (out / "sweep.toml").write_text(sweep.text or "")
    write_json_atomic(out / "campaign.json", {
        "name": sweep.name, "source": sweep.source, "description": sweep.description,
        "baseline": sweep.baseline_label, "controllers": [dataclasses.asdict(c) for c in sweep.controllers],
        "swept": [p.key for p in (*sweep.grid, *sweep.sample)],
        "points": [{"run_id": p.run_id, "point_id": p.point_id, "controller": p.controller,
                    "values": p.values} for p in points]})


def _task(sweep: Sweep, p: Point, out: Path) -> Path:
    run_dir = out / "runs" / p.run_id
    run_dir.mkdir(parents=True, exist_ok=True)
    task = {"run_id": p.run_id, "point_id": p.point_id, "controller": p.controller, "values": p.values,
            "campaign": sweep.name, "attempt": f"{time.time():.6f}-{os.getpid()}",
            "scenario": p.scenario.to_toml_dict(), "scenario_source": p.scenario.source,
            "timeseries_dir": str((out / "timeseries").resolve())}
    write_json_atomic(run_dir / "task.json", task)
    return run_dir / "task.json"


def start_client(workers: int | None = None, scheduler: str | None = None):
    """(client, cluster or None): an existing scheduler, or a LocalCluster of processes."""
    import logging

    from dask.distributed import Client, LocalCluster

    for name in ("distributed", "distributed.worker", "distributed.nanny", "distributed.scheduler"):
        logging.getLogger(name).setLevel(logging.ERROR)
    if scheduler:
        return Client(scheduler), None
    n = workers or os.cpu_count() or 1
    import dask

    # Non-daemonic workers may fork their run processes from a fork server (_launch).
    dask.config.set({"distributed.worker.daemon": False})
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run_sweep(sweep: Sweep | str | Path, out: str | Path | None = None, workers: int | None = None,
              scheduler: str | None = None, client=None, retry_failed: bool = False,
              progress: bool = True, report: bool = True, summary_every: float = 10.0) -> SweepResult:
    """Run (or resume) a campaign into ``out``; see the module docstring."""
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    out = Path(out) if out is not None else default_out(sweep)
    t0 = time.perf_counter()
    points, todo, kept = plan(sweep, out, retry_failed)
    check_parameters(sweep, points)
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    (out / "timeseries").mkdir(exist_ok=True)
    _write_campaign(sweep, points, out)
    rows: dict[str, dict] = {p.run_id: read_row(out, p.run_id) for p in kept}
    executed: list[str] = []
    if todo:
        own = client is None
        cluster = None
        if own:
            client, cluster = start_client(workers, scheduler)
        bar = None
        futures = []
        try:
            from dask.distributed import as_completed

            env = fmu_dir_env()
            by_key = {}
            for p in todo:
                f = client.submit(execute_task, str(_task(sweep, p, out).resolve()), sweep.timeout, env,
                                  key=f"odin-run-{p.run_id}-{time.time_ns()}", pure=False, retries=0)
                by_key[f.key] = p
                futures.append(f)
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=len(points), initial=len(kept), unit="run", desc=sweep.name, file=sys.stderr)
            last = time.monotonic()
            n_bad = sum(1 for r in rows.values() if r.get("status") != "complete")
            for fut in as_completed(futures):
                p = by_key[fut.key]
                try:
                    row = fut.result()
                except Exception as exc:  # the task itself died (worker lost...): record it
                    row = {"run_id": p.run_id, "point_id": p.point_id, "controller": p.controller,
                           "status": "crashed", "error": f"dask task failed: {type(exc).__name__}: {exc}",
                           "values": p.values, "finished": time.time()}
                    write_json_atomic(out / "runs" / p.run_id / "metrics.json", row)
                rows[p.run_id] = row
                executed.append(p.run_id)
                if row.get("status") != "complete":
                    n_bad += 1
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(failed=n_bad, refresh=False)
                if time.monotonic() - last > summary_every:
                    write_summary(sweep, points, out)
                    last = time.monotonic()
        except BaseException:
            for f in futures:
                f.cancel()
            raise
        finally:
            if bar is not None:
                bar.close()
            write_summary(sweep, points, out)
            if own:
                client.close()
                if cluster is not None:
                    cluster.close()
    else:
        write_summary(sweep, points, out)
    result = SweepResult(out, points, executed, [p.run_id for p in kept], rows, time.perf_counter() - t0)
    if report:
        from .report import make_report

        make_report(out)
    return result
