"""Run a scenario: master + recorder + metadata, robust to failures and Ctrl-C.

:func:`run_scenario` writes a run directory (see :mod:`orchestration.core.results`).
Whatever happens after the master is set up, the time series holds every
recorded row up to the last completed step and ``run.json`` says whether the run
is ``complete``, ``failed`` (with the error and the time it stopped at) or
``interrupted`` (SIGINT or SIGTERM).
"""

from __future__ import annotations

import fnmatch
import hashlib
import platform
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from ..errors import MasterError, ScenarioError
from .master import Master
from .results import TimeSeriesWriter, write_json_atomic
from .scenario import Scenario
from .system import read_ssd

PACKAGES = ("odin-cosim", "fmpy", "pythonfmu", "numpy", "scipy", "pandas", "pyarrow")


class RunInterrupted(Exception):
    """SIGINT/SIGTERM arrived during a run."""


@dataclass
class RunResult:
    directory: Path
    status: str
    steps: int
    end_time: float
    wall_time: float
    error: str | None = None


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in PACKAGES:
        try:
            out[pkg] = importlib_metadata.version(pkg)
        except importlib_metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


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


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def build_master(scenario: Scenario, fmi_call_logger=None, record: bool = True) -> Master:
    """The system of the scenario with its component swaps, seeds and parameters applied.

    ``fmi_call_logger`` is passed to the :class:`Master` (timing of the FMI calls); with
    ``record`` the master reads the outputs the scenario records (``record`` patterns),
    else every output.
    """
    system = read_ssd(scenario.system)
    for inst, source in scenario.components.items():
        system = system.with_source(inst, source)
    params = {k: dict(v) for k, v in scenario.parameters.items()}
    unknown = [i for i in params if i not in system.components]
    if unknown:
        raise ScenarioError(
            f"{scenario.source}: parameters for unknown instance(s) {unknown}; "
            f"instances: {list(system.components)}"
        )
    recorded = None
    if record and scenario.record:
        outputs = _system_outputs(system)
        recorded = [outputs[i] for i in _selection(outputs, scenario.record, scenario.source)]
    master = Master(system, scenario.step, scenario.start_time, scenario.scheme, params,
                    allow_unconnected=scenario.allow_unconnected_inputs,
                    fmi_call_logger=fmi_call_logger, record=recorded)
    if scenario.seed is not None:
        for name, md in master.model_descriptions.items():
            if any(v.name == "seed" for v in md.modelVariables):
                master.parameters[name].setdefault("seed", scenario.seed)
    return master


def _system_outputs(system) -> list[str]:
    """``instance.variable`` of every output of every component (model description order)."""
    from fmpy import read_model_description

    return [f"{name}.{v.name}" for name in system.components
            for v in read_model_description(str(system.fmu_path(name))).modelVariables
            if v.causality == "output"]


def _selection(names: list[str], patterns: tuple[str, ...], where: str) -> np.ndarray:
    if not patterns:
        return np.arange(len(names))
    keep = []
    for pat in patterns:
        hits = [i for i, n in enumerate(names) if fnmatch.fnmatchcase(n, pat.replace("[", "[[]"))]
        if not hits:
            raise ScenarioError(f"{where}: record pattern {pat!r} matches no output")
        keep.extend(hits)
    return np.array(sorted(set(keep)))


def run_scenario(scenario: Scenario, out_dir: str | Path, csv: bool = False,
                 progress: bool = True, fmi_call_logger=None) -> RunResult:
    """Run ``scenario`` and write its run directory ``out_dir``.

    ``fmi_call_logger``: see :class:`~orchestration.core.master.Master`.
    """
    out_dir = Path(out_dir)
    master = build_master(scenario, fmi_call_logger)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "scenario.toml").write_text(tomli_w.dumps(scenario.to_toml_dict()))
    meta: dict[str, Any] = {
        "scenario": scenario.name,
        "scenario_source": scenario.source,
        "status": "running",
        "scheme": scenario.scheme,
        "step": scenario.step,
        "start_time": scenario.start_time,
        "duration": scenario.duration,
        "seed": scenario.seed,
        "order": master.order,
        "fmus": {
            name: {"file": str(master.fmu_path(name)), "guid": md.guid,
                   "model": md.modelName, "sha256": _sha256(master.fmu_path(name))}
            for name, md in master.model_descriptions.items()
        },
        "parameters": master.parameters,
        "versions": _versions(),
        "git_revision": _git_revision(),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    write_json_atomic(out_dir / "run.json", meta)

    writer = None
    status, error, steps = "failed", None, 0
    t_wall = time.perf_counter()

    # The handler only sets a flag, checked between steps: raising from it could land
    # inside an FMU's Python code, which must never see an exception.
    received: list[str] = []

    def on_signal(signum, frame):
        received.append(signal.Signals(signum).name)

    old_handlers = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old_handlers[sig] = signal.signal(sig, on_signal)
        except ValueError:  # not in the main thread
            pass
    bar = None
    try:
        master.setup()
        sources, select = master.record_layout()
        writer = TimeSeriesWriter(out_dir, master.output_names, master.output_types(), sources,
                                  select, csv=csv)
        writer.append(master.time)
        n = scenario.n_steps
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=n, unit="step", desc=scenario.name, file=sys.stderr,
                       mininterval=0.5, leave=False)
        every = scenario.record_every
        for k in range(n):
            if received:
                raise RunInterrupted(received[0])
            master.step()
            steps = k + 1
            if steps % every == 0 or steps == n:
                writer.append(master.time)
            if bar is not None and steps % 100 == 0:
                bar.update(100)
        if received:
            raise RunInterrupted(received[0])
        status = "complete"
    except RunInterrupted as exc:
        status, error = "interrupted", f"received {exc}"
    except (MasterError, ScenarioError) as exc:
        status, error = "failed", str(exc)
    except Exception as exc:  # keep the results of any other failure, too
        status, error = "failed", f"{type(exc).__name__}: {exc}"
    finally:
        for sig, handler in old_handlers.items():
            signal.signal(sig, handler)
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
        master.close()
    wall = time.perf_counter() - t_wall
    meta.update(
        status=status,
        error=error,
        steps_completed=steps,
        end_time=scenario.start_time + steps * scenario.step,
        rows=writer.rows if writer is not None else 0,
        wall_time_s=wall,
        real_time_factor=(steps * scenario.step / wall) if wall > 0 else None,
        finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    )
    if status != "complete":
        meta["stopped_at"] = (
            f"after {steps} of {scenario.n_steps} steps, t = {meta['end_time']:g} s"
        )
    write_json_atomic(out_dir / "run.json", meta)
    return RunResult(out_dir, status, steps, meta["end_time"], wall, error)
