"""Paced runs (orchestration/core/realtime.py, ``odin-cosim run --real-time``).

Expected values: the pacer's definition (module docstring): step j is released at
``wall0 + j h / factor``, a step whose work ends after that is a missed deadline, the
lateness is the release less the deadline. The pacer runs here on a clock the test drives
(the work of a step and the wake-up delay of a sleep are numbers the test chooses), so the
deadlines, the misses, the percentiles and the factors are known exactly; no test measures
real time. A real paced run is checked for what pacing must not change: the time series,
bit for bit.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pandas as pd
import pytest

from orchestration import cli
from orchestration.core import realtime
from orchestration.core.realtime import Pacer
from orchestration.core.run import run_scenario
from orchestration.core.scenario import load_scenario


class FakeTime:
    """A wall clock that moves only when the loop works or sleeps."""

    def __init__(self, wake_delay=0.0):
        self.now = 100.0
        self.wake_delay = wake_delay  # how late every sleep wakes (s), or a callable of the sleep number
        self.sleeps = []

    def clock(self):
        self.now += 1e-7  # reading the clock takes 100 ns (so the spin loop ends)
        return self.now

    def sleep(self, s):
        self.sleeps.append(s)
        d = self.wake_delay(len(self.sleeps)) if callable(self.wake_delay) else self.wake_delay
        self.now += s + d


def _pace(work, h=0.01, factor=1.0, wake_delay=0.0, **kw):
    """Run a pacer over steps that take work[j] seconds each; (pacer, release times)."""
    ft = FakeTime(wake_delay)
    p = Pacer(h, factor, clock=ft.clock, sleep=ft.sleep, policy="normal", **kw)
    p.start()
    wall0 = ft.now
    releases = []
    for w in work:
        ft.now += w
        p.wait()
        releases.append(ft.now - wall0)
    return p, np.array(releases)


def test_steps_on_time_are_released_at_their_deadlines():
    p, rel = _pace([0.002] * 500, h=0.01, factor=1.0)
    deadlines = 0.01 * np.arange(1, 501)
    assert np.all(rel >= deadlines) and np.max(rel - deadlines) < 1e-6
    assert p.missed == 0 and p.steps == 500
    assert p.total_factor == pytest.approx(1.0, rel=1e-6)
    assert p.rolling_factor == pytest.approx(1.0, rel=1e-6)
    assert p.lateness(0.99) <= 1e-6


def test_the_factor_scales_the_deadlines():
    p, rel = _pace([0.0001] * 100, h=0.01, factor=4.0)
    assert rel[-1] == pytest.approx(100 * 0.01 / 4.0, abs=1e-6)
    assert p.total_factor == pytest.approx(4.0, rel=1e-5)


def test_a_stall_misses_deadlines_and_the_next_ones_catch_up():
    # step 10 takes 35 ms (3.5 periods): it misses its deadline; the next two steps (1 ms of
    # work each) are still behind theirs and go at once; from step 13 on the loop is on time
    work = [0.001] * 30
    work[9] = 0.035
    p, rel = _pace(work)
    deadlines = 0.01 * np.arange(1, 31)
    late = rel - deadlines
    missed = [j for j in range(30) if late[j] > 1e-6]
    assert missed == [9, 10, 11] and p.missed == 3
    assert late[9] == pytest.approx(rel[8] + 0.035 - deadlines[9], abs=1e-6)
    assert np.all(late[12:] < 1e-6)  # deadlines are absolute: no drift after the stall
    assert p.max_lateness == pytest.approx(late.max(), abs=1e-6)


@pytest.mark.parametrize("longest, resolution", [(0.0105, 1.01e-6), (0.02, 1.01e-3)])
def test_lateness_percentiles_are_those_of_the_releases(longest, resolution):
    # work uniform in [0, longest]: some steps overrun a 10 ms period; with 20 ms the loop
    # falls behind by hundreds of ms (the 1 ms bins above 100 ms)
    rng = np.random.default_rng(7)
    work = rng.uniform(0.0, longest, 2000)
    p, rel = _pace(list(work))
    late = rel - 0.01 * np.arange(1, 2001)
    assert late.max() > (0.1 if longest > 0.015 else 1e-4)
    for q in (0.5, 0.9, 0.99, 0.999):
        exact = np.sort(late)[max(0, math.ceil(q * len(late)) - 1)]
        assert abs(p.lateness(q) - exact) <= resolution
    ends = np.concatenate([[0.0], rel[:-1]]) + work  # when each step's work ended
    assert p.missed == int(np.sum(ends > 0.01 * np.arange(1, 2001)))
    s = p.stats()
    assert s["missed_fraction"] == p.missed / 2000 and s["lateness_ms"]["max"] == pytest.approx(late.max() * 1e3)


def test_the_spin_adapts_to_how_late_sleeps_wake():
    # every sleep wakes 2 ms late: with the initial 0.5 ms spin the first releases are late;
    # after ADAPT_EVERY sleeps the spin covers 1.25 x 2 ms and the releases are on time
    n = 200
    p, rel = _pace([0.001] * n, wake_delay=0.002)
    late = rel - 0.01 * np.arange(1, n + 1)
    assert np.all(late[:realtime.ADAPT_EVERY - 1] > 1e-3)
    assert p.spin == pytest.approx(1.25 * 0.002, rel=1e-4)  # (the delay as read: + a clock tick)
    assert np.all(late[realtime.ADAPT_EVERY + 1:] < 1e-6)


def test_the_spin_never_exceeds_half_a_period():
    p, _ = _pace([0.001] * 100, wake_delay=0.006)  # 1.25 x 6 ms is more than 5 ms
    assert p.spin == pytest.approx(0.005)


def test_a_restart_anchors_the_deadlines_again():
    ft = FakeTime()
    p = Pacer(0.01, clock=ft.clock, sleep=ft.sleep, policy="normal")
    p.start()
    for _ in range(5):
        p.wait()
    ft.now += 1.0  # a restart took a second
    p.start()
    t0 = ft.now
    p.wait()
    assert ft.now - t0 == pytest.approx(0.01, abs=1e-6) and p.missed == 0 and p.restarts == 1


@pytest.mark.parametrize("factor", [0.0, -1.0, float("nan"), float("inf"), "2"])
def test_a_factor_that_is_not_a_positive_number_is_refused(factor):
    with pytest.raises(ValueError, match="--real-time FACTOR must be a number > 0"):
        Pacer(0.01, factor)


def test_the_real_time_policy_is_asked_for_and_given_back(monkeypatch):
    calls = []
    monkeypatch.setattr(os, "sched_getscheduler", lambda pid: 0)
    monkeypatch.setattr(os, "sched_getparam", lambda pid: os.sched_param(0))
    monkeypatch.setattr(os, "sched_setscheduler", lambda pid, policy, param: calls.append((policy, param.sched_priority)))
    ft = FakeTime()
    p = Pacer(0.01, clock=ft.clock, sleep=ft.sleep)
    p.start()
    assert calls == [(os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, 1)]
    assert p.stats()["scheduling"].startswith("SCHED_FIFO priority 1")
    p.stop()
    assert calls[-1] == (0, 0)


def test_the_backends_the_loop_waits_for_are_raised_with_it(monkeypatch):
    # a paced loop with proxy backends: each backend process gets the same policy, also one
    # started by a restart, and each goes back at the end; one that is gone stays as it is
    calls = []
    monkeypatch.setattr(os, "sched_getscheduler", lambda pid: 0)
    monkeypatch.setattr(os, "sched_getparam", lambda pid: os.sched_param(0))

    def set_(pid, policy, param):
        if pid == 666:
            raise ProcessLookupError(3, "No such process")
        calls.append((pid, param.sched_priority))

    monkeypatch.setattr(os, "sched_setscheduler", set_)
    ft = FakeTime()
    p = Pacer(0.01, clock=ft.clock, sleep=ft.sleep)
    p.start([4242])
    p.start([4242, 4343, 666])  # after a restart: 4343 is new, 666 gone already
    assert calls == [(0, 1), (4242, 1), (4343, 1)]
    assert "and 2 backend processes" in p.stats()["scheduling"]
    assert "backend 666 at normal priority (No such process)" in p.stats()["scheduling"]
    p.stop()
    assert sorted(calls[3:]) == [(0, 0), (4242, 0), (4343, 0)]


def test_a_real_time_policy_not_permitted_is_said(monkeypatch):
    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    ft = FakeTime()
    p = Pacer(0.01, clock=ft.clock, sleep=ft.sleep)
    p.start()
    p.wait()
    assert "SCHED_FIFO not permitted: Operation not permitted" in p.stats()["scheduling"]
    p.stop()  # nothing to give back


def test_a_paced_run_computes_the_same_series(tmp_path, fmu_dir):
    # pacing waits between steps and changes nothing else: the same rows, bit for bit
    sc = load_scenario("lawnmower-hinf").with_overrides(duration=2.0)
    free = run_scenario(sc, tmp_path / "free", progress=False)
    paced = run_scenario(sc, tmp_path / "paced", progress=False, real_time=50.0, real_time_policy="normal")
    assert free.status == paced.status == "complete"
    a, b = (pd.read_parquet(tmp_path / d / "timeseries.parquet") for d in ("free", "paced"))
    assert a.equals(b)
    rt = json.loads((tmp_path / "paced" / "run.json").read_text())["real_time"]
    assert rt["target_factor"] == 50.0 and rt["steps"] == 200 and rt["restarts"] == 0
    assert rt["scheduling"] == "normal (as asked)"
    assert 0 <= rt["missed_deadlines"] <= 200 and set(rt["lateness_ms"]) == {"p50", "p90", "p99", "p99.9", "max"}
    assert "real_time" not in json.loads((tmp_path / "free" / "run.json").read_text())


@pytest.mark.parametrize("value", ["0", "-2", "nan"])
def test_a_bad_real_time_factor_is_a_one_line_error(tmp_path, fmu_dir, capsys, value):
    out = tmp_path / "run"
    assert cli.main(["run", "open-loop", "--duration", "0.1", "--quiet", "--out", str(out),
                     "--real-time", value]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--real-time FACTOR must be a number > 0" in err[0]
    assert not out.exists()
