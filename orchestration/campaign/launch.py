"""Starting one run of a campaign in a process of its own (the Dask task).

Every run is a task on a Dask distributed cluster
(a ``LocalCluster`` of processes with one thread each by default, or an existing
scheduler). The task (:func:`execute_task`) starts the run process (:mod:`.worker`):
pythonfmu FMUs run Python in the host process and their native libraries can
crash at teardown, so each run lives in its own process that ends with
``os._exit``; a crash is recorded as a run with status ``crashed`` and the end of
its stderr, never lost.

The run process is forked from a fork server that has the heavy modules imported
(:data:`FORKSERVER_PRELOAD`), so it starts in milliseconds; where no fork server is
possible it is a new interpreter, ``python -m orchestration.campaign.worker TASK.json``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from .. import config
from ..core.results import write_json_atomic
from ..procs import run_and_exit
from .worker import base_row


def fmu_dir_env() -> dict[str, str]:
    """The FMU folder of this process, for the run processes (which may be elsewhere)."""
    env = os.environ.get(config.FMU_DIR_ENV)
    return {config.FMU_DIR_ENV: env} if env else {}


#: Modules the fork server imports once, so that a run process starts in milliseconds
#: instead of paying Python's and these packages' import time (~0.6 s) every run.
FORKSERVER_PRELOAD = ["numpy", "pandas", "pyarrow.parquet", "fmpy", "orchestration.core.run",
                      "orchestration.campaign.worker", "orchestration.studies.metrics"]
_FORK_CONTEXT = None


def _fork_context():
    """A multiprocessing forkserver context with :data:`FORKSERVER_PRELOAD`, or None.

    None where fork servers are unavailable (not POSIX) or where this process may not
    have children (a daemonic Dask worker): the run then starts with ``subprocess``.
    """
    global _FORK_CONTEXT
    import multiprocessing as mp

    if mp.current_process().daemon or "forkserver" not in mp.get_all_start_methods():
        return None
    if _FORK_CONTEXT is None:
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(FORKSERVER_PRELOAD)
        _FORK_CONTEXT = ctx
    return _FORK_CONTEXT


def _forked_run(task_path: str, log_path: str, env: dict[str, str]) -> None:
    """Body of a forked run process: stderr to the run's log, run, leave with os._exit."""
    from . import worker

    os.environ.update(env)
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 2)
    run_and_exit(lambda: worker.main([task_path]))


def _launch(task_path: Path, timeout: float | None, env: dict[str, str]) -> tuple[int | None, str]:
    """Run one task in a process of its own; (exit code or None on timeout, error text)."""
    ctx = _fork_context()
    if ctx is None:
        cmd = [sys.executable, "-m", "orchestration.campaign.worker", str(task_path)]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                                  env={**os.environ, **env})
            return proc.returncode, proc.stderr
        except subprocess.TimeoutExpired as exc:
            return None, f"timeout: still running after {timeout:g} s\n{exc.stderr or ''}"
        except OSError as exc:
            return None, f"could not start the run process: {exc}"
    log = task_path.parent / "worker.log"
    proc = ctx.Process(target=_forked_run, args=(str(task_path), str(log), env), daemon=False)
    proc.start()
    proc.join(timeout)
    if proc.is_alive():  # SIGTERM stops the run between two steps ("interrupted")
        proc.terminate()
        proc.join(10)
        if proc.is_alive():
            proc.kill()
            proc.join()
        text = log.read_text(errors="replace") if log.is_file() else ""
        return None, f"timeout: still running after {timeout:g} s\n{text}"
    text = log.read_text(errors="replace") if log.is_file() else ""
    return proc.exitcode, text


def execute_task(task_path: str, timeout: float | None = None, env: dict[str, str] | None = None) -> dict:
    """Run one task in a process of its own (the Dask task). Always returns the run's metrics row.

    The run process is forked from a fork server that has the heavy modules imported
    (:data:`FORKSERVER_PRELOAD`); each run still gets a fresh process, so the FMUs'
    libraries and any crash stay in it. Without a fork server it is a new interpreter.
    """
    task_path = Path(task_path)
    run_dir = task_path.parent
    task = json.loads(task_path.read_text())
    metrics_path = run_dir / "metrics.json"
    metrics_path.unlink(missing_ok=True)
    t0 = time.time()
    rc, err = _launch(task_path, timeout, dict(env or {}))
    row = None
    if metrics_path.is_file():
        try:
            row = json.loads(metrics_path.read_text())
        except ValueError:
            row = None
    if row is None or row.get("attempt") != task["attempt"]:
        tail = "\n".join((err or "").strip().splitlines()[-15:])
        row = base_row(task)
        row.update(status="crashed", error=(f"run process exited with code {rc}" if rc is not None else "")
                   + (f": {tail}" if tail else ""), started=t0, finished=time.time())
        write_json_atomic(metrics_path, row)
    row["wall_time_s"] = time.time() - t0
    write_json_atomic(metrics_path, row)
    return row



