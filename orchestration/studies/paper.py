"""Reproduce the paper (Ismail & Dunnigan 2013): Table 1, Figures 2-6, a summary.

:func:`run_paper` builds the FMUs, runs the four paper scenarios (each into a
run directory of its own, as ``odin-cosim run`` writes them) and calls
:func:`make_report`, which works *only* from those saved run directories, so a
test (or a user) can recompute every number and every plotted array from the
time series.

Table 1 of the paper gives, per vertical thruster, the 2-norm of its sampled
force series and as "Total input" the 2-norm of the four values (the paper's own
numbers check: sqrt(45.20^2 + 71.38^2 + 45.38^2 + 66.96^2) = 116.97). The
paper's "Thrusters 1-4" are our vertical thrusters 5-8; we use the force the
plant actually applied (``plant.thrust_applied[5..8]``, after saturation). A
2-norm of samples grows with sqrt(sample count), so the table also gives the
RMS (2-norm / sqrt(N)) and states the sampling interval, duration and N.

The metrics are in :mod:`.metrics`, the figures in :mod:`.figures`, the sensitivity
study in :mod:`.sensitivity`.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from .. import config
from .experiments import (
    BASELINE_LABEL,
    EXPERIMENT_TITLES,
    EXPERIMENTS,
    PAPER_BASELINE,
    PAPER_BASELINE_TOTAL,
    PAPER_PROPOSED,
    PAPER_PROPOSED_TOTAL,
    PAPER_RATIO,
    PAPER_SCENARIOS,
    PROPOSED_LABEL,
)
from .figures import make_figures
from .metrics import VERTICAL, read_complete_run, table1_pair, tracking_metrics


def default_out_dir() -> Path:
    """``<results>/paper`` (:func:`orchestration.config.results_dir`)."""
    return config.results_dir() / "paper"


# --------------------------------------------------------------------------- Table 1


def table1(out_dir: Path, experiments: Iterable[str] = tuple(EXPERIMENTS)) -> dict[str, Any]:
    """Table 1 for each experiment, from the saved run directories ``out_dir/<scenario>``."""
    out_dir = Path(out_dir)
    tables: dict[str, Any] = {}
    for exp in experiments:
        base_name, prop_name = EXPERIMENTS[exp]
        tables[exp] = table1_pair(out_dir / base_name, out_dir / prop_name)
        tables[exp]["baseline_scenario"], tables[exp]["proposed_scenario"] = base_name, prop_name
    return tables


def _table_rows(exp: str, t: dict[str, Any]) -> list[dict[str, Any]]:
    rows = []
    names = [f"Thruster {k} (our {v})" for k, v in enumerate(VERTICAL, start=1)] + ["Total input"]
    b, p = t["baseline"], t["proposed"]
    bn, pn = b["norms"] + [b["total"]], p["norms"] + [p["total"]]
    br, pr = b["rms"] + [b["rms_total"]], p["rms"] + [p["rms_total"]]
    pb = list(PAPER_BASELINE) + [PAPER_BASELINE_TOTAL]
    pp = list(PAPER_PROPOSED) + [PAPER_PROPOSED_TOTAL]
    s = t["sampling_baseline"]
    for i, name in enumerate(names):
        rows.append({
            "experiment": exp, "quantity": name,
            "baseline_norm_N": bn[i], "proposed_norm_N": pn[i], "ratio": pn[i] / bn[i] if bn[i] else float("nan"),
            "baseline_rms_N": br[i], "proposed_rms_N": pr[i],
            "paper_baseline_N": pb[i], "paper_proposed_N": pp[i], "paper_ratio": pp[i] / pb[i],
            "step_s": s["step"], "duration_s": s["duration"], "samples": s["samples"],
        })
    return rows


TABLE_FIELDS = ["experiment", "quantity", "baseline_norm_N", "proposed_norm_N", "ratio",
                "baseline_rms_N", "proposed_rms_N", "paper_baseline_N", "paper_proposed_N",
                "paper_ratio", "step_s", "duration_s", "samples"]


def write_table1(out_dir: Path, tables: dict[str, Any]) -> list[dict[str, Any]]:
    """``table1.csv`` (all experiments, one row per thruster and total) and ``table1.md``."""
    out_dir = Path(out_dir)
    rows = [r for exp, t in tables.items() for r in _table_rows(exp, t)]
    with open(out_dir / "table1.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=TABLE_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    md = ["# Table 1: vehicle forces for the four vertical thrusters (N)", "",
          "Per thruster: the 2-norm of its sampled applied-force series "
          "(`plant.thrust_applied[5..8]`; the paper's thrusters 1-4 are our vertical thrusters 5-8). "
          "Total input: the 2-norm of the four. RMS = 2-norm / sqrt(samples), independent of the "
          "sample count. Paper: Ismail & Dunnigan 2013, Table 1 (its sampling interval and duration "
          "are not given, so only the ratios are comparable).", ""]
    for exp, t in tables.items():
        s = t["sampling_baseline"]
        base = BASELINE_LABEL[exp]
        md += [f"## {EXPERIMENT_TITLES[exp]}", "",
               f"Sampling interval {s['step']:g} s, duration {s['duration']:g} s, "
               f"{s['samples']} samples per thruster (t = 0 included). Runs: "
               f"`{t['baseline_scenario']}` (baseline: {base}) and `{t['proposed_scenario']}` "
               f"(proposed: {PROPOSED_LABEL}).", "",
               f"| | {base} 2-norm | H-inf 2-norm | ratio | {base} RMS | H-inf RMS | "
               "paper set-point | paper H-inf | paper ratio |",
               "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in rows:
            if r["experiment"] != exp:
                continue
            md.append(f"| {r['quantity']} | {r['baseline_norm_N']:.2f} | {r['proposed_norm_N']:.2f} | "
                      f"{r['ratio']:.3f} | {r['baseline_rms_N']:.4f} | {r['proposed_rms_N']:.4f} | "
                      f"{r['paper_baseline_N']:.2f} | {r['paper_proposed_N']:.2f} | "
                      f"{r['paper_ratio']:.3f} |")
        md += ["", f"Total-input ratio proposed/baseline: **{t['ratio']:.3f}** "
               f"(paper: 111.30/116.97 = {PAPER_RATIO:.3f}).", ""]
    (out_dir / "table1.md").write_text("\n".join(md))
    return rows


# --------------------------------------------------------------------------- summary


def shared_gains(runs: dict[str, tuple[dict, Any]]) -> dict[str, Any]:
    """Controller parameters of every paper run, split into shared-and-equal and law-specific."""
    params = {name: meta["parameters"].get("controller", {}) for name, (meta, _) in runs.items()}
    keys = set().union(*params.values())
    shared, specific = {}, {}
    for k in sorted(keys):
        vals = {n: p.get(k) for n, p in params.items()}
        present = [v for v in vals.values() if v is not None]
        if len(present) == len(vals) and all(v == present[0] for v in present):
            shared[k] = present[0]
        else:
            specific[k] = vals
    return {"shared": shared, "specific": specific}


def write_summary(out_dir: Path, tables: dict[str, Any], runs: dict[str, tuple[dict, Any]]) -> str:
    out_dir = Path(out_dir)
    lines = ["# Paper reproduction: summary", "",
             "Every number below is computed from the saved run directories in this folder "
             "(`orchestration.studies.paper.make_report`). Region: f = sum s_i (eta_i - eta_d,i)^2 - kappa_r^2 "
             "(eq. 22), inside when f <= 0 (from `controller.region_f` / `controller.inside_region`); "
             "excursion outside = max(0, sqrt(f + kappa_r^2) - kappa_r); thrust energy = "
             "integral of the sum over all 8 applied thruster forces squared (trapezoid).", ""]
    lines += ["## Does the proposed controller use less total vertical thrust?", ""]
    for exp, t in tables.items():
        b, p = t["baseline"]["total"], t["proposed"]["total"]
        pct = 100.0 * (1.0 - p / b)
        s = t["sampling_baseline"]
        verdict = (f"**Yes**: the region H-infinity controller uses {pct:.1f} % less total vertical "
                   f"thrust than {BASELINE_LABEL[exp]}" if p < b else
                   f"**No**: the region H-infinity controller uses {-pct:.1f} % more total vertical "
                   f"thrust than {BASELINE_LABEL[exp]}")
        lines.append(f"- {EXPERIMENT_TITLES[exp].split(' (')[0]} ({s['duration']:g} s, {s['step']:g} s "
                     f"sampling): {verdict} (Total input {p:.2f} N vs {b:.2f} N, ratio {t['ratio']:.3f}; "
                     f"paper {PAPER_RATIO:.3f}, i.e. {100 * (1 - PAPER_RATIO):.1f} % less).")
    g = shared_gains(runs)
    sh = {k: v for k, v in g["shared"].items()}
    lines += ["", "Gains: both laws use the same values of "
              + ", ".join(f"`{k}` = {v}" for k, v in sh.items() if not k.startswith("nominal_"))
              + " and the same (wrong) nominal model ("
              + ", ".join(f"`{k}` = {v}" for k, v in sh.items() if k.startswith("nominal_"))
              + "). Parameters that exist in only one law or differ between runs: "
              + "; ".join(f"`{k}`: " + ", ".join(f"{n} = {v}" for n, v in vals.items() if v is not None)
                          for k, vals in g["specific"].items())
              + ". beta and kappa (the H-infinity terms) exist only in the proposed law; "
              "`setpoint_mode` selects set-point tracking (plain error) vs region tracking in the "
              "baseline controller. No gain was tuned for this comparison.", ""]
    lines += ["## Tracking metrics", "",
              "| experiment | run | controller | inside [%] | inside [s] | worst excursion [m] | "
              "RMS excursion [m] | thrust energy [N^2 s] | vertical thrust energy [N^2 s] | "
              "RMS position error [m] |",
              "|---|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    metrics = {}
    for exp, (base, prop) in EXPERIMENTS.items():
        for run, lab in ((base, BASELINE_LABEL[exp]), (prop, PROPOSED_LABEL)):
            if run not in runs:
                continue
            m = tracking_metrics(*runs[run])
            metrics[run] = m
            lines.append(f"| {exp} | `{run}` | {lab} | {m['inside_percent']:.1f} | {m['inside_s']:.2f} | "
                         f"{m['max_excursion_m']:.4f} | {m['rms_excursion_m']:.4f} | "
                         f"{m['thrust_energy_N2s']:.1f} | {m['vertical_thrust_energy_N2s']:.1f} | "
                         f"{m['rms_position_error_m']:.4f} |")
    lines += ["", "RMS excursion is over all samples (zero while inside). Table 1 with the "
              "per-thruster values: `table1.md`; figures: `fig*.png`, `thrust_*.png`, `region_f_*.png` "
              "(their data: `figures_data.json`).", ""]
    text = "\n".join(lines)
    (out_dir / "summary.md").write_text(text)
    (out_dir / "summary.json").write_text(json.dumps({"tables": tables, "metrics": metrics,
                                                      "gains": g}, indent=1, default=str))
    return text


def make_report(out_dir: Path | None = None) -> dict[str, Any]:
    """Table 1, figures and summary, computed only from ``out_dir/<scenario>/`` run directories."""
    out_dir = Path(out_dir) if out_dir is not None else default_out_dir()
    runs = {name: read_complete_run(out_dir / name) for name in PAPER_SCENARIOS}
    tables = table1(out_dir)
    rows = write_table1(out_dir, tables)
    figures = make_figures(out_dir, runs)
    summary = write_summary(out_dir, tables, runs)
    return {"tables": tables, "rows": rows, "figures": figures, "summary": summary}


# --------------------------------------------------------------------------- running


@dataclass
class PaperRun:
    scenario: str
    directory: Path
    wall_time: float
    steps: int


def run_one(name: str, out: Path, duration: float | None, sets: list[str] | None,
             progress: bool) -> PaperRun:
    from ..core.run import run_scenario
    from ..core.scenario import load_scenario

    scenario = load_scenario(name).with_overrides(None, sets or [], duration)
    t0 = time.perf_counter()
    result = run_scenario(scenario, out, csv=False, progress=progress)
    if result.status != "complete":
        raise RuntimeError(f"{name}: run {result.status} at t = {result.end_time:g} s: {result.error}")
    return PaperRun(name, out, time.perf_counter() - t0, result.steps)


def run_paper(out_dir: Path | str | None = None, progress: bool = True, duration: float | None = None,
              build: bool = True) -> dict[str, Any]:
    """Build the FMUs, run the four paper scenarios into ``out_dir/<scenario>/``, make the report."""
    out_dir = Path(out_dir) if out_dir is not None else default_out_dir()
    out_dir.mkdir(parents=True, exist_ok=True)
    if build:
        from fmus.build import build_all

        build_all(config.fmu_dir())
    runs = []
    for name in PAPER_SCENARIOS:
        runs.append(run_one(name, out_dir / name, duration, None, progress))
        if progress:
            print(f"{name}: {runs[-1].steps} steps in {runs[-1].wall_time:.1f} s -> {runs[-1].directory}")
    report = make_report(out_dir)
    report["runs"] = runs
    return report
