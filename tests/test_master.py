"""The master on the closed loop: scheme convergence, a real difference between the
schemes, the derived order, initial value propagation, and a paper scenario end to end.

Expected values: the Gauss-Seidel/Jacobi difference is O(h) (Jacobi delays the
controller's answer by one step); the bound on the excursion is the measured
worst case of the shipped scenario with a margin, stated below.
"""

from __future__ import annotations

import numpy as np
import pytest

from orchestration import cli
from orchestration.core.results import read_run
from orchestration.core.run import build_master, run_scenario
from orchestration.core.scenario import load_scenario

POS = [f"plant.eta[{i}]" for i in (1, 2, 3)]


def positions(scenario, tmp_path, tag):
    result = run_scenario(scenario, tmp_path / tag, progress=False)
    assert result.status == "complete", result.error
    _, df = read_run(tmp_path / tag)
    return df.set_index(np.round(df["time"].to_numpy(), 9))[POS]


def scheme_difference(tmp_path, h, duration=20.0):
    base = load_scenario("lawnmower-hinf").with_overrides(duration=duration)
    from dataclasses import replace

    s = replace(base, step=h)
    gs = positions(s.with_overrides(scheme="gauss-seidel"), tmp_path, f"gs{h}")
    ja = positions(s.with_overrides(scheme="jacobi"), tmp_path, f"ja{h}")
    common = np.round(np.arange(0.0, duration + 1e-9, 0.04), 9)  # points on every grid
    return float(np.abs(gs.loc[common].to_numpy() - ja.loc[common].to_numpy()).max())


@pytest.mark.slow
def test_gauss_seidel_and_jacobi_agree_as_the_step_shrinks(tmp_path):
    d = {h: scheme_difference(tmp_path, h) for h in (0.04, 0.02, 0.01)}
    # First order: halving h roughly halves the difference (ratio > 1.5 each time).
    assert d[0.04] > 1.5 * d[0.02] > 2.25 * d[0.01] > 0.0, d
    # ... and the switch is not a no-op: at h = 40 ms the schemes differ by > 0.1 mm.
    assert d[0.04] > 1e-4, d


def test_order_breaks_the_loop_at_the_plant():
    # controller.thrust depends directly on eta (ModelStructure), plant.eta does not
    # depend on thrust: the plant steps before the controller.
    master = build_master(load_scenario("calm"))
    assert master.order == ["reference", "current", "plant", "controller"]


def test_initial_values_are_propagated_before_the_first_step():
    # At t0 the controller sees the plant's eta(0) and the reference's eta_d(0), and the
    # plant's applied thrust is the controller's first command, not a start value of 0.
    master = build_master(load_scenario("station-hinf"))
    try:
        master.setup()
        assert master.value("plant", "eta[1]") == pytest.approx(1.5)
        cmd = [master.value("controller", f"thrust[{i}]") for i in range(5, 9)]
        applied = [master.value("plant", f"thrust_applied[{i}]") for i in range(5, 9)]
        assert np.allclose(cmd, applied) and abs(sum(cmd)) > 1.0
    finally:
        master.close()


@pytest.mark.slow
def test_paper_scenario_end_to_end_from_the_cli(tmp_path):
    # The full lawnmower-hinf scenario (120 s, 12000 steps) through `odin-cosim run`.
    out = tmp_path / "run"
    assert cli.main(["run", "lawnmower-hinf", "--out", str(out), "--quiet", "--csv"]) == 0
    meta, df = read_run(out)
    assert meta["status"] == "complete" and len(df) == 12001
    assert (out / "timeseries.csv").is_file() and (out / "scenario.toml").is_file()
    # Distance of the vehicle from the region tube sqrt(sum s_i delta_i^2) <= kappa_r:
    delta = np.stack([df[f"plant.eta[{i}]"] - df[f"reference.eta_d[{i}]"] for i in range(1, 7)], 1)
    s = np.stack([df[f"reference.region_scale[{i}]"] for i in range(1, 7)], 1)
    excursion = np.maximum(0.0, np.sqrt((s * delta**2).sum(1)) - 0.25)
    # Measured on this scenario (seed 2013): worst excursion 0.069 m outside the 0.25 m
    # region; asserted with a margin of about 2x.
    assert excursion.max() < 0.15
