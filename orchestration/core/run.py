"""Run a scenario: master + recorder + metadata, robust to faults.

:func:`run_scenario` writes a run directory (see :mod:`orchestration.core.results`).
docs/guarantees.md says what survives which fault; in short:

* the directory is locked while the run writes it (a second run into it is refused), and
  what an earlier run left there is removed first, so its files never mix with this run's;
* whatever happens after the master is set up, the time series holds every recorded row
  up to the last completed step (up to the last flush, about a second, after SIGKILL) and
  ``run.json`` says whether the run is ``complete``, ``failed`` (with the error and the
  time it stopped at) or ``interrupted`` (SIGINT, SIGTERM, SIGHUP);
* with ``checkpoint_every`` the FMU states are saved every that many simulated seconds
  (``checkpoint.json``), and :func:`resume_run` continues a run that was killed or
  interrupted from its last checkpoint, with results identical to an uninterrupted run;
* with ``checkpoint_every``, a step that fails because a proxy FMU lost its backend
  (docs/remote.md) does not end the run: every FMU goes back to the last checkpoint of
  this run (which starts a new backend), the rows after it are dropped, and the run goes
  on from there, bit for bit as if nothing had happened (``run.json``: ``restarts``); at
  most :data:`RESTARTS_PER_CHECKPOINT` times from one checkpoint;
* with ``real_time`` the steps are paced to the wall clock (:mod:`.realtime`;
  ``run.json``: ``real_time``).
"""

from __future__ import annotations

import base64
import functools
import json
import logging
import os
import platform
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import tomli_w

from ..errors import ConfigError, MasterError, OdinCosimError, ScenarioError
from .files import file_sha256, json_bytes
from .master import Master
from .realtime import Pacer
from .plan import Plan, json_value, plan_scenario
from .results import (
    RunLock,
    TimeSeriesWriter,
    clear_run,
    part_files,
    write_bytes_atomic,
    write_json_atomic,
)
from .scenario import Scenario

PACKAGES = ("odin-cosim", "fmpy", "pythonfmu", "pythonfmu3", "numpy", "scipy", "pandas", "pyarrow")
log = logging.getLogger("odin_cosim")


#: Signals that stop a run between two steps, cleanly ("interrupted").
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
CHECKPOINT = "checkpoint.json"
#: How often a run restarts from one checkpoint after a lost backend before it fails (a
#: backend that dies again on the same way is a fault of the FMU, not of the process).
RESTARTS_PER_CHECKPOINT = 2


_FMU_LOG_LEVELS = {0: logging.INFO, 1: logging.WARNING, 2: logging.WARNING}


def log_fmu_message(rec) -> None:
    """An FMU's log message (a :class:`~orchestration.core.master.LogRecord`) to the
    ``odin_cosim.fmu`` logger; a message of status error or worse is in the run's error."""
    if rec.status < 3:
        logging.getLogger("odin_cosim.fmu").log(
            _FMU_LOG_LEVELS.get(rec.status, logging.INFO), "%s: %s", rec.instance, rec.message)


class RunInterrupted(Exception):
    """SIGINT, SIGTERM or SIGHUP arrived during a run."""


@dataclass
class RunResult:
    directory: Path
    status: str
    steps: int
    end_time: float
    wall_time: float
    error: str | None = None
    #: simulated seconds computed by this call (a resumed run: since the checkpoint)
    simulated: float = 0.0
    #: a paced run's figures (run.json's ``real_time``), else None
    real_time: dict | None = None


@functools.lru_cache(maxsize=1)
def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in PACKAGES:
        try:
            out[pkg] = importlib_metadata.version(pkg)
        except importlib_metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


@functools.lru_cache(maxsize=1)
def _git_revision() -> str | None:
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             cwd=Path(__file__).parent, timeout=5)
        if rev.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain"], capture_output=True, text=True,
                               cwd=Path(__file__).parent, timeout=5).stdout.strip()
        return rev.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def _fmu_record(plan: Plan, name: str) -> dict[str, Any]:
    """run.json's record of one component's FMU: where it came from, how it was found, its
    GUID and SHA-256 (an archive's FMU is named ``x.ssp!resources/X.fmu``, not its temporary copy)."""
    inst = plan.instance(name)
    ident, md = inst.identity, inst.model
    return {"file": ident.origin, "resolved_by": ident.resolved_by, "guid": ident.guid,
            "model": md.modelName, "fmi_version": md.fmiVersion, "sha256": ident.sha256}


def build_master(scenario: Scenario, fmi_call_logger=None, record: bool = True,
                 on_message=None, inputs=None, unzip_dirs: dict[str, str] | None = None,
                 fmi_call_clock=None, rebuild_stale: bool = False) -> Master:
    """The master of ``scenario``'s plan (:func:`~orchestration.core.plan.plan_scenario`).

    ``fmi_call_logger`` (with ``fmi_call_clock``), ``on_message`` and ``unzip_dirs`` are
    the :class:`Master`'s; with ``record`` the master reads the outputs the scenario
    records (``record`` patterns), else every output; ``inputs`` is an input file
    (:class:`~orchestration.core.inputs.InputTable`); ``rebuild_stale`` rebuilds stale
    project FMUs first. The plan (``master.plan``) owns the system: close it when done.
    """
    plan = plan_scenario(scenario, inputs, record, rebuild_stale)
    try:
        return Master(plan, fmi_call_logger=fmi_call_logger, on_message=on_message,
                      unzip_dirs=unzip_dirs, fmi_call_clock=fmi_call_clock)
    except BaseException:
        plan.close()
        raise


def _prepare(out_dir: Path) -> None:
    """The run directory exists and is a writable folder; ConfigError naming it if not."""
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"--out {out_dir}: exists and is not a folder")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--out {out_dir}: cannot create the folder ({exc.strerror})") from None
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise ConfigError(f"--out {out_dir}: the folder is not writable")


def _checkpoint(master: Master, writer: TimeSeriesWriter, out_dir: Path, rows_before: int) -> tuple:
    """Flush the rows, then save every FMU state and the master's position (atomic).
    Returns (the checkpoint, with the states as bytes; where the writer stood), for a
    restart in this process."""
    writer.flush()
    cp = master.checkpoint()
    states = cp["states"]
    cp["states"] = {k: base64.b64encode(v).decode() for k, v in states.items()}
    cp.update(parts=writer.parts, rows=rows_before + writer.rows,
              saved=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
    write_bytes_atomic(out_dir / CHECKPOINT, json_bytes(cp, indent=None))
    return dict(cp, states=states), writer.mark()


def _load_checkpoint(out_dir: Path) -> dict[str, Any]:
    path = out_dir / CHECKPOINT
    try:
        cp = json.loads(path.read_text())
        cp["states"] = {k: base64.b64decode(v) for k, v in cp["states"].items()}
        return cp
    except FileNotFoundError:
        raise ConfigError(f"{out_dir}: no {CHECKPOINT} to resume from (run with "
                          f"--checkpoint-every SECONDS)") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{path}: not a checkpoint ({exc})") from None


def _rows_up_to_checkpoint(out_dir: Path, cp: dict[str, Any]) -> None:
    """Leave exactly the rows of the checkpoint in the parts (the later ones are recomputed).

    The parts may have been assembled already (``odin-cosim recover``): the checkpoint's
    rows are then taken back from ``timeseries.parquet`` into the first part.
    """
    import pyarrow.parquet as pq

    from .results import PARTS, TIMESERIES, write_part

    parts = part_files(out_dir)
    if len(parts) >= cp["parts"] and all(p.name == f"part-{i:05d}.parquet"
                                         for i, p in enumerate(parts[:cp["parts"]])):
        for extra in parts[cp["parts"]:]:
            extra.unlink()
        (out_dir / TIMESERIES).unlink(missing_ok=True)
        return
    series = out_dir / TIMESERIES
    if not series.is_file():
        raise ConfigError(f"{out_dir}: the rows before the checkpoint are gone (no parts, no "
                          f"{TIMESERIES}); the run cannot be resumed")
    table = pq.read_table(series)
    if table.num_rows < cp["rows"]:
        raise ConfigError(f"{series}: {table.num_rows} rows, the checkpoint needs {cp['rows']}")
    for part in parts:
        part.unlink()
    (out_dir / PARTS).mkdir(exist_ok=True)
    write_part(out_dir / PARTS / "part-00000.parquet", table.slice(0, cp["rows"]))
    series.unlink()


def run_scenario(scenario: Scenario, out_dir: str | Path, csv: bool = False,
                 progress: bool | None = None, fmi_call_logger=None,
                 checkpoint_every: float | None = None, on_message=None,
                 resume: bool = False, inputs=None,
                 unzip_dirs: dict[str, str] | None = None,
                 rebuild_stale: bool = False, real_time: float | None = None,
                 real_time_policy: str = "fifo") -> RunResult:
    """Run ``scenario`` and write its run directory ``out_dir`` (module docstring).

    ``progress``: a progress bar on stderr (default: only if stderr is a terminal);
    ``fmi_call_logger`` and ``on_message``: see :class:`~orchestration.core.master.Master`;
    ``checkpoint_every``: save the FMU states every that many simulated seconds;
    ``resume``: continue the run in ``out_dir`` from its checkpoint (:func:`resume_run`);
    ``inputs``: an input file driving unconnected inputs (:mod:`orchestration.core.inputs`);
    ``unzip_dirs``: ``{FMU file: folder}`` already unzipped (a campaign's shared copies);
    ``rebuild_stale``: rebuild the missing or stale project FMUs first (the CLI's run);
    ``real_time``: pace the steps to the wall clock at this real-time factor (:mod:`.realtime`;
    ``real_time_policy``: its scheduling, "fifo" or "normal").

    The run reads the scenario's system once, checks it and plans it
    (:func:`~orchestration.core.plan.plan_scenario`) before anything is written.
    """
    out_dir = Path(out_dir)
    if checkpoint_every is not None and not (checkpoint_every > 0 and checkpoint_every < float("inf")):
        raise ScenarioError(f"--checkpoint-every must be a number of seconds > 0, got {checkpoint_every!r}")
    if checkpoint_every is not None and \
            max(1, int(round(checkpoint_every / scenario.step))) >= scenario.n_steps:
        raise ScenarioError(f"--checkpoint-every {checkpoint_every:g}: no checkpoint would be "
                            f"written (the run is {scenario.duration:g} s long, and none is "
                            f"kept at its end); give fewer seconds than the duration")
    if real_time is not None:
        try:
            Pacer(scenario.step, real_time, policy=real_time_policy)
        except ValueError as exc:
            raise ScenarioError(str(exc)) from None
    master = build_master(scenario, fmi_call_logger, on_message=on_message, inputs=inputs,
                          unzip_dirs=unzip_dirs, rebuild_stale=rebuild_stale)  # checks
    try:
        _prepare(out_dir)
        lock = RunLock(out_dir).acquire()
    except BaseException:
        master.close()
        master.plan.close()
        raise
    try:
        pacing = (real_time, real_time_policy) if real_time is not None else None
        return _run_locked(scenario, master, out_dir, csv, progress, checkpoint_every, resume,
                           pacing)
    finally:
        lock.release()


def _run_locked(scenario, master, out_dir, csv, progress, checkpoint_every, resume,
                pacing=None) -> RunResult:
    plan = master.plan
    cp = _load_checkpoint(out_dir) if resume else None
    if cp is None:
        clear_run(out_dir)
        write_bytes_atomic(out_dir / "scenario.toml", tomli_w.dumps(scenario.to_toml_dict()).encode())
        meta: dict[str, Any] = {
            "scenario": scenario.name,
            "scenario_source": scenario.source,
            "status": "running",
            "scheme": scenario.scheme,
            "step": scenario.step,
            "start_time": scenario.start_time,
            "duration": scenario.duration,
            "seed": scenario.seed,
            "record_every": scenario.record_every,
            "order": list(plan.order),
            "fmus": {i.name: _fmu_record(plan, i.name) for i in plan.instances},
            "parameters": {k: {p: json_value(x) for p, x in v.items()}
                           for k, v in plan.parameters.items()},
            "effective_parameters": {k: dict(v) for k, v in plan.effective_parameters.items()},
            "parameter_sources": {k: dict(v) for k, v in plan.parameter_sources.items()},
            "dropped_parameters": {k: list(v) for k, v in plan.dropped_parameters.items()},
            "input_file": None if master.inputs is None else {
                "file": str(master.inputs.path), "sha256": file_sha256(master.inputs.path),
                "columns": master.inputs.columns, "interpolation": master.inputs.interpolation},
            "versions": dict(_versions()),
            "git_revision": _git_revision(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
    else:
        meta = json.loads((out_dir / "run.json").read_text())
        meta.update(status="running", resumed_from_step=cp["k"],
                    resumed=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
        _rows_up_to_checkpoint(out_dir, cp)
    units, descriptions = list(plan.recording.units), list(plan.recording.descriptions)
    meta["columns"] = {"time": "s", **dict(zip(master.output_names, units))}
    write_json_atomic(out_dir / "run.json", meta)

    writer = None
    status, error = "failed", None
    rows_before = cp["rows"] if cp else 0
    k0 = cp["k"] if cp else 0
    steps = k0
    t_wall = time.perf_counter()

    # The handler only sets a flag, checked between steps: raising from it could land
    # inside an FMU's Python code, which must never see an exception.
    received: list[str] = []

    def on_signal(signum, frame):
        received.append(signal.Signals(signum).name)

    old_handlers = {}
    for sig in STOP_SIGNALS:
        try:
            old_handlers[sig] = signal.signal(sig, on_signal)
        except ValueError:  # not in the main thread
            pass
    bar = None
    n = scenario.n_steps
    every = scenario.record_every
    cp_steps = max(1, int(round(checkpoint_every / scenario.step))) if checkpoint_every else 0
    pacer = Pacer(scenario.step, pacing[0], policy=pacing[1]) if pacing is not None else None
    restarts: list[dict[str, Any]] = []
    try:
        master.setup()
        if cp is not None:
            master.restore(cp)
        sources, select = master.record_layout()
        writer = TimeSeriesWriter(out_dir, master.output_names, master.output_types(), sources,
                                  select, units=units, descriptions=descriptions, csv=csv,
                                  first_part=cp["parts"] if cp else 0,
                                  background=pacer is not None)
        if cp is None:
            writer.append(master.time)
        if progress is None:
            progress = sys.stderr.isatty()
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=n, initial=k0, unit="step", desc=scenario.name, file=sys.stderr,
                       mininterval=0.5, leave=False)
        step = master.step
        append = writer.append
        last_cp, from_last = None, 0  # this run's last checkpoint, restarts from it
        if pacer is not None:
            pacer.start(master.backend_pids().values())
        while steps < n:
            if received:
                raise RunInterrupted(received[0])
            try:
                step()
            except MasterError as exc:
                lost = master.lost_backends()
                if not lost or last_cp is None or from_last >= RESTARTS_PER_CHECKPOINT:
                    if lost and last_cp is None and not cp_steps:
                        raise MasterError(f"{exc} (with --checkpoint-every the run restarts "
                                          f"the backend from the last checkpoint)") from None
                    raise
                cp_state, mark = last_cp
                restarts.append(_restart(master, writer, cp_state, mark, lost, steps, exc))
                from_last += 1
                steps = cp_state["k"]
                if bar is not None:
                    bar.n = steps
                if pacer is not None:
                    pacer.start(master.backend_pids().values())
                continue
            steps += 1
            if steps % every == 0 or steps == n:
                append(master.time)
            if cp_steps and steps % cp_steps == 0 and steps < n:
                last_cp, from_last = _checkpoint(master, writer, out_dir, rows_before), 0
            if pacer is not None:
                pacer.wait()
            if bar is not None and steps % 100 == 0:
                bar.update(100)
                if pacer is not None:
                    bar.set_postfix_str(pacer.progress_text(), refresh=False)
        if received:
            raise RunInterrupted(received[0])
        status = "complete"
    except RunInterrupted as exc:
        status, error = "interrupted", f"received {exc}"
    except OdinCosimError as exc:
        status, error = "failed", str(exc)
    except Exception as exc:  # keep the results of any other failure, too (a full disk...)
        status, error = "failed", f"{type(exc).__name__}: {exc}"
    finally:
        if pacer is not None:
            pacer.stop()
        for sig, handler in old_handlers.items():
            signal.signal(sig, handler)
        if bar is not None:
            bar.close()
        if writer is not None:
            try:
                writer.close()
            except Exception as exc:
                status = "failed"
                error = f"{error}; then {exc}" if error else str(exc)
        master.close()
        master.plan.close()  # an archive's private folder
    wall = time.perf_counter() - t_wall
    rows = rows_before + (writer.rows if writer is not None else 0)
    meta.update(
        status=status,
        error=error,
        steps_completed=steps,
        end_time=scenario.start_time + steps * scenario.step,
        rows=rows,
        wall_time_s=wall,
        real_time_factor=((steps - k0) * scenario.step / wall) if wall > 0 else None,
        finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    )
    if restarts:
        meta["restarts"] = meta.get("restarts", []) + restarts
    if pacer is not None:
        meta["real_time"] = pacer.stats()
    if status != "complete":
        meta["stopped_at"] = (
            f"after {steps} of {scenario.n_steps} steps, t = {meta['end_time']:g} s"
        )
        if (out_dir / CHECKPOINT).is_file():
            meta["resume"] = f"odin-cosim resume {out_dir}"
    else:
        (out_dir / CHECKPOINT).unlink(missing_ok=True)
    try:
        write_json_atomic(out_dir / "run.json", meta)
    except OSError as exc:
        error = f"{error}; run.json could not be written either ({exc})" if error else \
            f"run.json could not be written ({exc})"
        status = "failed"
    return RunResult(out_dir, status, steps, meta["end_time"], wall, error,
                     simulated=(steps - k0) * scenario.step, real_time=meta.get("real_time"))


def _restart(master: Master, writer: TimeSeriesWriter, cp: dict, mark, lost: list[str], at: int,
             exc: Exception) -> dict[str, Any]:
    """Back to the checkpoint ``cp`` after ``lost`` proxies lost their backends at step
    ``at``: every FMU's state (a lost proxy starts a new backend as it is set), the
    master's position, the rows (those after the checkpoint go). Returns run.json's record."""
    t_fail, t_cp = master.t0 + at * master.h, master.t0 + cp["k"] * master.h
    log.warning("%s: the backend was lost at t = %g s; restarting from the checkpoint at "
                "t = %g s (%s)", ", ".join(lost), t_fail, t_cp, exc)
    master.restore(cp)
    writer.rewind(mark)
    return {"instances": lost, "failed_at_step": at, "failed_at_time": t_fail,
            "restarted_from_step": cp["k"], "error": str(exc)}


def resume_run(out_dir: str | Path, csv: bool = False, progress: bool | None = None,
               checkpoint_every: float | None = None) -> RunResult:
    """Continue the run in ``out_dir`` from its ``checkpoint.json`` (same scenario, same FMUs).

    The rows after the checkpoint are recomputed; the result is identical to a run that
    was never stopped.
    """
    from .scenario import scenario_from_dict, tomllib

    out_dir = Path(out_dir)
    path = out_dir / "scenario.toml"
    if not path.is_file():
        raise ConfigError(f"{out_dir}: no scenario.toml (not a run directory)")
    meta = json.loads((out_dir / "run.json").read_text()) if (out_dir / "run.json").is_file() else {}
    if meta.get("status") == "complete":
        raise ConfigError(f"{out_dir}: the run is complete; nothing to resume")
    data = tomllib.loads(path.read_text())
    scenario = scenario_from_dict(data, Path(meta.get("scenario_source", path)))
    return run_scenario(scenario, out_dir, csv=csv, progress=progress, resume=True,
                        checkpoint_every=checkpoint_every)
