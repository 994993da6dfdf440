"""A proxy FMU whose backend dies mid-run: reported at that step; with checkpoints the run
restarts the backend from the last one and completes (orchestration/core/run.py).

Expected values: the uninterrupted in-process run of the same scenario (the reference),
bit for bit: a restart restores every FMU's state of the checkpoint (the FMU's own
serialized bytes, docs/remote.md) and recomputes the steps after it, so nothing may differ.
The backend is killed between two steps, inside the master's step loop, and the test waits
until the kernel has made it a zombie (its socket is closed then) before the loop goes on:
a known state, no race.
"""

from __future__ import annotations

import json
import os
import signal
import time

import pandas as pd
import pytest

from orchestration.core.master import Master
from orchestration.core.run import RESTARTS_PER_CHECKPOINT, run_scenario
from orchestration.core.scenario import load_scenario
from orchestration.remote.scenarios import with_proxies

KILL_AT = 130  # after step 130 (t = 1.3 s); checkpoints every 0.5 s: the last at step 100


@pytest.fixture(scope="module")
def short():
    return load_scenario("lawnmower-hinf").with_overrides(duration=2.0)


@pytest.fixture(scope="module")
def reference(short, tmp_path_factory, fmu_dir):
    out = tmp_path_factory.mktemp("ref") / "run"
    assert run_scenario(short, out, progress=False).status == "complete"
    return pd.read_parquet(out / "timeseries.parquet")


def _zombie(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except FileNotFoundError:  # reaped already
        return True


def _kill_backend_at(monkeypatch, step: int, every_time: bool = False) -> list[int]:
    """Kill the controller's backend (SIGKILL) when the master is about to make step + 1."""
    killed: list[int] = []
    real_step = Master.step

    def step_then_kill(self):
        if self.k == step and (every_time or not killed):
            pid = self.backend_pids()["controller"]
            os.kill(pid, signal.SIGKILL)
            end = time.monotonic() + 60
            while not _zombie(pid):  # the kernel closes its socket when it is a zombie
                assert time.monotonic() < end, f"backend {pid} did not die"
                time.sleep(0.001)
            killed.append(pid)
        return real_step(self)

    monkeypatch.setattr(Master, "step", step_then_kill)
    return killed


def test_a_killed_backend_restarts_from_the_checkpoint_and_the_run_is_identical(
        short, reference, tmp_path, monkeypatch):
    remote = with_proxies(short, ["controller"], tmp_path / "proxies")
    killed = _kill_backend_at(monkeypatch, KILL_AT)
    res = run_scenario(remote, tmp_path / "run", progress=False, checkpoint_every=0.5)
    assert len(killed) == 1
    assert res.status == "complete", res.error
    assert pd.read_parquet(tmp_path / "run" / "timeseries.parquet").equals(reference)
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    (r,) = meta["restarts"]
    assert r["instances"] == ["controller"] and r["failed_at_step"] == KILL_AT
    assert r["restarted_from_step"] == 100 and "backend" in r["error"]
    assert meta["rows"] == len(reference) and meta["steps_completed"] == 200


def test_without_checkpoints_the_run_fails_at_that_step_and_says_how_to_restart(
        short, tmp_path, monkeypatch):
    remote = with_proxies(short, ["controller"], tmp_path / "proxies")
    _kill_backend_at(monkeypatch, KILL_AT)
    res = run_scenario(remote, tmp_path / "run", progress=False)
    assert res.status == "failed" and res.steps == KILL_AT  # reported within one step
    assert res.error.startswith("controller: ") and "backend" in res.error
    assert "with --checkpoint-every the run restarts the backend" in res.error
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert meta["rows"] == KILL_AT + 1 and "restarts" not in meta


def test_a_backend_that_dies_every_time_ends_the_run(short, tmp_path, monkeypatch):
    remote = with_proxies(short, ["controller"], tmp_path / "proxies")
    killed = _kill_backend_at(monkeypatch, KILL_AT, every_time=True)
    res = run_scenario(remote, tmp_path / "run", progress=False, checkpoint_every=0.5)
    assert res.status == "failed" and len(killed) == RESTARTS_PER_CHECKPOINT + 1
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    assert len(meta["restarts"]) == RESTARTS_PER_CHECKPOINT
    assert meta["rows"] == KILL_AT + 1  # the rows up to the failure, once each
    df = pd.read_parquet(tmp_path / "run" / "timeseries.parquet")
    assert df["time"].is_monotonic_increasing and len(df) == KILL_AT + 1
