"""The paper pipeline (issue 6) on short runs: Table 1, figures and summary from the saved series."""

from __future__ import annotations

import csv
import json
import re

import numpy as np
import pandas as pd
import pytest

from orchestration.studies import experiments, metrics, paper, sensitivity

pytestmark = pytest.mark.slow

DURATION = 12.0
VERTICAL_COLS = [f"plant.thrust_applied[{i}]" for i in (5, 6, 7, 8)]


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory, fmu_dir):
    out = tmp_path_factory.mktemp("paper")
    paper.run_paper(out, progress=False, duration=DURATION, build=False)
    return out


def _series(run_dir) -> pd.DataFrame:
    return pd.read_parquet(run_dir / "timeseries.parquet")


def test_paper_total_norm_reproduces_the_papers_own_check():
    assert metrics.total_norm([45.20, 71.38, 45.38, 66.96]) == pytest.approx(116.97, abs=0.005)
    assert metrics.total_norm([42.20, 66.80, 42.78, 65.69]) == pytest.approx(111.30, abs=0.005)
    assert experiments.PAPER_RATIO == pytest.approx(0.952, abs=5e-4)


def test_run_directories_are_complete_runs(report_dir):
    for name in experiments.PAPER_SCENARIOS:
        meta = json.loads((report_dir / name / "run.json").read_text())
        assert meta["status"] == "complete"
        assert meta["duration"] == DURATION
        assert (report_dir / name / "scenario.toml").is_file()
    # Same environment and the same shared gains in both runs of each experiment.
    for base, prop in experiments.EXPERIMENTS.values():
        pb, pp = (json.loads((report_dir / n / "run.json").read_text())["parameters"] for n in (base, prop))
        assert pb["current"] == pp["current"]
        for k in ("alpha", "k_p", "kappa_r", "nominal_m", *[f"K[{i}]" for i in range(1, 7)]):
            assert pb["controller"][k] == pp["controller"][k]


def test_table1_recomputed_from_the_saved_series(report_dir):
    with open(report_dir / "table1.csv") as fh:
        rows = list(csv.DictReader(fh))
    md = (report_dir / "table1.md").read_text()
    assert {r["experiment"] for r in rows} == set(experiments.EXPERIMENTS)
    for exp, (base, prop) in experiments.EXPERIMENTS.items():
        mine = [r for r in rows if r["experiment"] == exp]
        assert len(mine) == 5 and mine[-1]["quantity"] == "Total input"
        got = {}
        for role, name in (("baseline", base), ("proposed", prop)):
            df = _series(report_dir / name)
            x = df[VERTICAL_COLS].to_numpy()
            norms = np.linalg.norm(x, axis=0)
            total = np.linalg.norm(norms)
            rms = np.sqrt(np.mean(x * x, axis=0))
            got[role] = total
            for i in range(4):
                assert float(mine[i][f"{role}_norm_N"]) == pytest.approx(norms[i], rel=1e-12)
                assert float(mine[i][f"{role}_rms_N"]) == pytest.approx(rms[i], rel=1e-12)
            assert float(mine[4][f"{role}_norm_N"]) == pytest.approx(total, rel=1e-12)
            assert float(mine[4][f"{role}_rms_N"]) == pytest.approx(np.linalg.norm(rms), rel=1e-12)
            assert int(mine[4]["samples"]) == len(df)
            assert float(mine[4]["duration_s"]) == pytest.approx(df["time"].iloc[-1] - df["time"].iloc[0])
        ratio = got["proposed"] / got["baseline"]
        assert float(mine[4]["ratio"]) == pytest.approx(ratio, rel=1e-12)
        assert float(mine[4]["paper_ratio"]) == pytest.approx(111.30 / 116.97)
        # The Markdown table carries the same numbers (rounded) and the sampling.
        section = md.split(f"## {experiments.EXPERIMENT_TITLES[exp]}")[1].split("\n## ")[0]
        total_line = next(line for line in section.splitlines() if line.startswith("| Total input"))
        cells = [c.strip() for c in total_line.strip("|").split("|")]
        assert float(cells[1]) == pytest.approx(got["baseline"], abs=0.006)
        assert float(cells[2]) == pytest.approx(got["proposed"], abs=0.006)
        assert f"**{ratio:.3f}**" in section and "0.952" in section
        assert "Sampling interval 0.01 s" in section and f"duration {DURATION:g} s" in section


def test_figures_exist_and_plot_the_saved_series(report_dir):
    data = json.loads((report_dir / "figures_data.json").read_text())
    expected = {"fig2", "fig3", "fig4", "fig5", "fig6", "thrust_station", "thrust_lawnmower",
                "region_f_station", "region_f_lawnmower"}
    assert expected <= set(data)
    series_cache: dict[str, pd.DataFrame] = {}
    checked = 0
    for key, fig in data.items():
        png = report_dir / fig["file"]
        assert png.is_file() and png.stat().st_size > 5000
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        for name, s in fig["series"].items():
            if not isinstance(s, dict) or "source" not in s:
                continue
            src = s["source"]
            df = series_cache.setdefault(src["run"], _series(report_dir / src["run"]))
            if "radius" in s:  # the region tube: radius kappa_r of that run
                meta = json.loads((report_dir / src["run"] / "run.json").read_text())
                assert s["radius"] == meta["parameters"]["controller"]["kappa_r"]
                continue
            axes = ["x", "y", "z"][:len(src["columns"])]
            for ax, col in zip(axes, src["columns"]):
                want = df[col].to_numpy(dtype=float)[::src["stride"]]
                np.testing.assert_array_equal(np.asarray(s[ax]), want, err_msg=f"{key}/{name}/{ax}")
                checked += 1
    assert checked > 30
    # f(t) against 0, with the inside share (recomputed here) in the legend.
    for exp, (base, prop) in experiments.EXPERIMENTS.items():
        fig = data[f"region_f_{exp}"]
        assert fig["series"]["zero"] == 0.0
        for run in (base, prop):
            df = _series(report_dir / run)
            t = df["time"].to_numpy()
            share = 100 * np.sum(np.diff(t) * df["controller.inside_region"].to_numpy()[:-1]) / (t[-1] - t[0])
            assert f"inside {share:.1f} %" in fig["series"][run]["label"]
    # Fig. 2 marks the start with an "x" at the vehicle's initial position [1.5, 0, -1.2].
    start = data["fig2"]["series"]["start"]
    assert [start["x"][0], start["y"][0], start["z"][0]] == pytest.approx([1.5, 0.0, -1.2])


def test_summary_states_the_comparison_plainly(report_dir):
    text = (report_dir / "summary.md").read_text()
    with open(report_dir / "table1.csv") as fh:
        totals = {r["experiment"]: r for r in csv.DictReader(fh) if r["quantity"] == "Total input"}
    for exp, r in totals.items():
        b, p = float(r["baseline_norm_N"]), float(r["proposed_norm_N"])
        word, direction = ("Yes", "less") if p < b else ("No", "more")
        pct = abs(100 * (1 - p / b))
        assert re.search(rf"\*\*{word}\*\*: the region H-infinity controller uses {pct:.1f} % {direction} "
                         r"total vertical thrust", text), exp
    assert "No gain was tuned for this comparison" in text
    assert "beta and kappa" in text and "`alpha` = 1.0" in text and "`k_p` = 100.0" in text
    for name in experiments.PAPER_SCENARIOS:
        assert f"`{name}`" in text
    # Thrust energy recomputed independently for one run.
    df = _series(report_dir / "station-hinf")
    th = df[[f"plant.thrust_applied[{i}]" for i in range(1, 9)]].to_numpy()
    energy = np.trapezoid(np.sum(th * th, axis=1), df["time"].to_numpy())
    summary = json.loads((report_dir / "summary.json").read_text())
    assert summary["metrics"]["station-hinf"]["thrust_energy_N2s"] == pytest.approx(energy, rel=1e-12)


def test_make_report_is_reproducible_from_the_run_directories(report_dir):
    before = (report_dir / "table1.csv").read_text()
    paper.make_report(report_dir)
    assert (report_dir / "table1.csv").read_text() == before


def test_sensitivity_writes_the_ratio_per_variant(tmp_path, fmu_dir):
    variants = [("nominal", "scenario values", []),
                ("nominal_m", "125.0 kg", ["controller.nominal_m=125.0"])]
    rows = sensitivity.sensitivity(tmp_path, duration=3.0, variants=variants)
    with open(tmp_path / "sensitivity.csv") as fh:
        written = list(csv.DictReader(fh))
    assert [r["parameter"] for r in written] == ["nominal", "nominal_m"]
    for r in rows:
        assert r["ratio"] == pytest.approx(r["proposed_total_N"] / r["baseline_total_N"])
    meta = json.loads((tmp_path / "01-nominal_m" / "station-hinf" / "run.json").read_text())
    assert meta["parameters"]["controller"]["nominal_m"] == 125.0


def test_sensitivity_variants_scale_the_scenario_values():
    # K and the disturbance std come from the station-hinf scenario, the mass errors are
    # relative to the plant's m (OdinParameters), not copies of them.
    from odin_model.params import OdinParameters
    from orchestration.core.scenario import load_scenario

    params = load_scenario(sensitivity.SENSITIVITY_SCENARIO).parameters
    K = [params["controller"][f"K[{i}]"] for i in range(1, 7)]
    dist = [params["current"][f"disturbance_std[{i}]"] for i in range(1, 7)]
    variants = {(p, label): sets for p, label, sets in sensitivity.sensitivity_variants()}
    assert variants[("K", "2 x [200,200,200,20,20,20]")] == [f"controller.K={[2 * k for k in K]!r}"]
    assert variants[("disturbance_std", "2 x [2,2,2,0.5,0.5,0.5]")] == [
        f"current.disturbance_std={[2 * d for d in dist]!r}"
    ]
    m0 = OdinParameters().m
    assert variants[("nominal_m", f"{m0:g} kg (+0.0 %)")] == [f"controller.nominal_m={m0!r}"]
