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

:func:`sensitivity` re-runs the station-keeping pair with ``--set``-style
overrides and writes the Table-1 ratio for each variant to ``sensitivity.csv``.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np

# The two experiments of the paper: (baseline, proposed) scenario names.
EXPERIMENTS: dict[str, tuple[str, str]] = {
    "station": ("station-setpoint", "station-hinf"),
    "lawnmower": ("lawnmower-region", "lawnmower-hinf"),
}
EXPERIMENT_TITLES = {
    "station": "Station keeping at [1.5, 0, -1.2] m (Table 1 of the paper)",
    "lawnmower": "Lawnmower tracking (Figs. 2-6 of the paper), same table",
}
BASELINE_LABEL = {"station": "set-point tracking", "lawnmower": "conventional region tracking"}
PROPOSED_LABEL = "region nonlinear H-infinity"
PAPER_SCENARIOS = [name for pair in EXPERIMENTS.values() for name in pair]

# Table 1 of the paper (N): set-point tracking vs nonlinear H-infinity.
PAPER_BASELINE = (45.20, 71.38, 45.38, 66.96)
PAPER_PROPOSED = (42.20, 66.80, 42.78, 65.69)
PAPER_BASELINE_TOTAL = 116.97
PAPER_PROPOSED_TOTAL = 111.30
PAPER_RATIO = PAPER_PROPOSED_TOTAL / PAPER_BASELINE_TOTAL  # 0.9515...

VERTICAL = (5, 6, 7, 8)  # our vertical thrusters = the paper's thrusters 1-4
THRUST_COLUMNS = [f"plant.thrust_applied[{i}]" for i in VERTICAL]
ALL_THRUST_COLUMNS = [f"plant.thrust_applied[{i}]" for i in range(1, 9)]


def default_out_dir() -> Path:
    from fmus import PROJECT_ROOT

    return Path(PROJECT_ROOT) / "results" / "paper"


# --------------------------------------------------------------------------- numbers


def total_norm(values: Iterable[float]) -> float:
    """'Total input' of Table 1: the 2-norm of the per-thruster 2-norms."""
    v = np.asarray(list(values), dtype=float)
    return float(np.sqrt(np.sum(v * v)))


def thruster_norms(df, columns: list[str] = THRUST_COLUMNS) -> dict[str, Any]:
    """2-norm and RMS of each thruster's sampled force series, and their totals."""
    x = df[columns].to_numpy(dtype=float)
    n = x.shape[0]
    norms = np.sqrt(np.sum(x * x, axis=0))
    rms = norms / math.sqrt(n)
    return {"norms": [float(v) for v in norms], "total": total_norm(norms),
            "rms": [float(v) for v in rms], "rms_total": total_norm(rms), "samples": int(n)}


def _sampling(meta: dict, df) -> dict[str, float]:
    t = df["time"].to_numpy(dtype=float)
    return {"step": float(meta.get("step", float(np.median(np.diff(t))) if len(t) > 1 else 0.0)),
            "duration": float(t[-1] - t[0]) if len(t) else 0.0, "samples": int(len(t))}


def _read(run_dir: Path):
    from .results import read_run

    meta, df = read_run(run_dir)
    if meta.get("status") != "complete":
        raise RuntimeError(f"{run_dir}: run status {meta.get('status')!r}, not complete")
    return meta, df


def table1(out_dir: Path, experiments: Iterable[str] = tuple(EXPERIMENTS)) -> dict[str, Any]:
    """Table 1 for each experiment, from the saved run directories ``out_dir/<scenario>``."""
    out_dir = Path(out_dir)
    tables: dict[str, Any] = {}
    for exp in experiments:
        base_name, prop_name = EXPERIMENTS[exp]
        tables[exp] = table1_pair(out_dir / base_name, out_dir / prop_name)
        tables[exp]["baseline_scenario"], tables[exp]["proposed_scenario"] = base_name, prop_name
    return tables


def table1_pair(baseline_dir: Path, proposed_dir: Path) -> dict[str, Any]:
    """Table 1 for one (baseline, proposed) pair of run directories."""
    mb, db = _read(Path(baseline_dir))
    mp, dp = _read(Path(proposed_dir))
    b, p = thruster_norms(db), thruster_norms(dp)
    sb, sp = _sampling(mb, db), _sampling(mp, dp)
    return {"baseline": b, "proposed": p, "ratio": p["total"] / b["total"],
            "rms_ratio": p["rms_total"] / b["rms_total"], "sampling_baseline": sb,
            "sampling_proposed": sp}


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


# --------------------------------------------------------------------------- tracking metrics


def tracking_metrics(meta: dict, df) -> dict[str, float]:
    """Time inside the region, excursion outside it, thrust energy, position error."""
    t = df["time"].to_numpy(dtype=float)
    dt = np.diff(t)
    duration = float(t[-1] - t[0])
    kappa_r = float(meta["parameters"]["controller"].get("kappa_r", 0.25))
    f = df["controller.region_f"].to_numpy(dtype=float)
    inside = df["controller.inside_region"].to_numpy(dtype=bool)
    t_inside = float(np.sum(dt * inside[:-1]))  # sample-and-hold over each interval
    exc = np.maximum(0.0, np.sqrt(np.maximum(f + kappa_r ** 2, 0.0)) - kappa_r)
    th = df[ALL_THRUST_COLUMNS].to_numpy(dtype=float)
    tv = df[THRUST_COLUMNS].to_numpy(dtype=float)
    p = np.sum(th * th, axis=1)
    pv = np.sum(tv * tv, axis=1)
    e_pos = np.linalg.norm(df[[f"plant.eta[{i}]" for i in (1, 2, 3)]].to_numpy(dtype=float)
                           - df[[f"reference.eta_d[{i}]" for i in (1, 2, 3)]].to_numpy(dtype=float), axis=1)
    return {
        "duration_s": duration, "kappa_r": kappa_r,
        "inside_s": t_inside, "inside_percent": 100.0 * t_inside / duration if duration else float("nan"),
        "max_excursion_m": float(np.max(exc)), "rms_excursion_m": float(np.sqrt(np.mean(exc * exc))),
        "thrust_energy_N2s": float(np.trapezoid(p, t)),
        "vertical_thrust_energy_N2s": float(np.trapezoid(pv, t)),
        "rms_position_error_m": float(np.sqrt(np.mean(e_pos * e_pos))),
        "max_position_error_m": float(np.max(e_pos)),
    }


# --------------------------------------------------------------------------- figures


class _Recorder:
    """Records the arrays actually handed to matplotlib (read back from the artists)."""

    def __init__(self):
        self.figures: dict[str, Any] = {}
        self._current: dict[str, Any] | None = None

    def start(self, key: str, file: str, title: str) -> None:
        self._current = {"file": file, "title": title, "series": {}}
        self.figures[key] = self._current

    def line(self, ax, name: str, source: dict | None, *arrays, **kw):
        (ln,) = ax.plot(*arrays, **kw)
        if hasattr(ln, "get_data_3d"):  # 3-D axes
            xs, ys, zs = ln.get_data_3d()
            data = {"x": np.asarray(xs, float).tolist(), "y": np.asarray(ys, float).tolist(),
                    "z": np.asarray(zs, float).tolist()}
        else:
            data = {"x": np.asarray(ln.get_xdata(), float).tolist(),
                    "y": np.asarray(ln.get_ydata(), float).tolist()}
        if source is not None:
            data["source"] = source
        if kw.get("label"):
            data["label"] = kw["label"]
        self._current["series"][name] = data
        return ln

    def extra(self, name: str, value: Any) -> None:
        self._current["series"][name] = value


def _src(run: str, *cols: str, stride: int = 1) -> dict:
    return {"run": run, "columns": list(cols), "stride": stride}


def _tube_rings(ax3d, x, y, z, radius, stride):
    """Horizontal rings of radius kappa_r around the desired path (a sketch of the tube)."""
    th = np.linspace(0.0, 2 * np.pi, 25)
    for k in range(0, len(x), stride):
        ax3d.plot(x[k] + radius * np.cos(th), y[k] + radius * np.sin(th), np.full_like(th, z[k]),
                  color="tab:green", alpha=0.25, lw=0.6)


def make_figures(out_dir: Path, runs: dict[str, tuple[dict, Any]]) -> dict[str, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    out_dir = Path(out_dir)
    rec = _Recorder()

    def col(run, c):
        return runs[run][1][c].to_numpy(dtype=float)

    # Fig. 2: desired lawnmower path, start marked "x".
    ref_run = "lawnmower-hinf"
    xd, yd, zd = (col(ref_run, f"reference.eta_d[{i}]") for i in (1, 2, 3))
    fig = plt.figure(figsize=(7, 5.5))
    ax = fig.add_subplot(projection="3d")
    rec.start("fig2", "fig2_desired_path.png", "Desired lawnmower trajectory, x = initial position")
    rec.line(ax, "desired", _src(ref_run, "reference.eta_d[1]", "reference.eta_d[2]", "reference.eta_d[3]"),
             xd, yd, zd, color="tab:green", label="desired path")
    rec.line(ax, "start", _src(ref_run, "plant.eta[1]", "plant.eta[2]", "plant.eta[3]", stride=10 ** 9),
             col(ref_run, "plant.eta[1]")[:1], col(ref_run, "plant.eta[2]")[:1],
             col(ref_run, "plant.eta[3]")[:1], "x", color="k", ms=10, label="initial position")
    ax.set_xlabel("x (north) [m]"); ax.set_ylabel("y (east) [m]"); ax.set_zlabel("z (down) [m]")
    ax.set_title("Fig. 2: desired lawnmower trajectory"); ax.legend()
    fig.savefig(out_dir / "fig2_desired_path.png", dpi=110); plt.close(fig)

    # Figs. 3-6: 3-D and planar views with the region tube.
    views = [("fig3", "fig4", "lawnmower-region", "conventional region tracking control"),
             ("fig5", "fig6", "lawnmower-hinf", "nonlinear H-infinity control with region function")]
    for k3, k2, run, title in views:
        meta, df = runs[run]
        kappa = float(meta["parameters"]["controller"].get("kappa_r", 0.25))
        x, y, z = (col(run, f"plant.eta[{i}]") for i in (1, 2, 3))
        xd, yd, zd = (col(run, f"reference.eta_d[{i}]") for i in (1, 2, 3))
        stride = max(1, len(xd) // 150)
        dcols = ("reference.eta_d[1]", "reference.eta_d[2]", "reference.eta_d[3]")
        vcols = ("plant.eta[1]", "plant.eta[2]", "plant.eta[3]")
        fig = plt.figure(figsize=(7, 5.5))
        ax = fig.add_subplot(projection="3d")
        rec.start(k3, f"{k3}_3d_{run}.png", f"Three-dimensional view: {title}")
        _tube_rings(ax, xd, yd, zd, kappa, stride)
        rec.extra("tube", {"radius": kappa, "stride": stride, "source": _src(run, *dcols, stride=stride)})
        rec.line(ax, "desired", _src(run, *dcols), xd, yd, zd, color="tab:green", lw=1, label="desired path")
        rec.line(ax, "vehicle", _src(run, *vcols), x, y, z, color="tab:blue", lw=1.2, label="vehicle path")
        ax.set_xlabel("x [m]"); ax.set_ylabel("y [m]"); ax.set_zlabel("z [m]")
        ax.set_title(f"{'Fig. 3' if k3 == 'fig3' else 'Fig. 5'}: {title}\n(rings: region radius "
                     f"kappa_r = {kappa:g} m)", fontsize=9)
        ax.legend(fontsize=8)
        fig.savefig(out_dir / f"{k3}_3d_{run}.png", dpi=110); plt.close(fig)

        fig, ax = plt.subplots(figsize=(7, 5.5))
        rec.start(k2, f"{k2}_planar_{run}.png", f"Planar view: {title}")
        ax.add_collection(PatchCollection([Circle((xd[k], yd[k]), kappa) for k in range(0, len(xd), stride)],
                                          facecolor="tab:green", edgecolor="none", alpha=0.12))
        rec.extra("tube", {"radius": kappa, "stride": stride, "source": _src(run, *dcols[:2], stride=stride)})
        rec.line(ax, "desired", _src(run, *dcols[:2]), xd, yd, color="tab:green", lw=1, label="desired path")
        rec.line(ax, "vehicle", _src(run, *vcols[:2]), x, y, color="tab:blue", lw=1.2, label="vehicle path")
        rec.line(ax, "start", _src(run, *vcols[:2], stride=10 ** 9), x[:1], y[:1], "x", color="k", ms=10,
                 label="initial position")
        ax.set_aspect("equal"); ax.set_xlabel("x (north) [m]"); ax.set_ylabel("y (east) [m]")
        ax.set_title(f"{'Fig. 4' if k2 == 'fig4' else 'Fig. 6'}: planar view, {title}\n"
                     f"(band: region radius kappa_r = {kappa:g} m)", fontsize=9)
        ax.legend(fontsize=8)
        fig.savefig(out_dir / f"{k2}_planar_{run}.png", dpi=110); plt.close(fig)

    # Thruster forces and f(t) for both experiments.
    for exp, (base, prop) in EXPERIMENTS.items():
        key = f"thrust_{exp}"
        fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        rec.start(key, f"{key}.png", f"Vertical thruster forces, {exp}")
        for ax, run, lab in ((axes[0], base, BASELINE_LABEL[exp]), (axes[1], prop, PROPOSED_LABEL)):
            t = col(run, "time")
            for i, c in zip(VERTICAL, THRUST_COLUMNS):
                rec.line(ax, f"{run}:{c}", _src(run, "time", c), t, col(run, c), lw=0.7,
                         label=f"thruster {i} (paper {i - 4})")
            ax.set_ylabel("applied force [N]"); ax.set_title(f"{run}: {lab}", fontsize=9)
            ax.legend(fontsize=7, ncol=4)
        axes[1].set_xlabel("time [s]")
        fig.tight_layout(); fig.savefig(out_dir / f"{key}.png", dpi=110); plt.close(fig)

        key = f"region_f_{exp}"
        fig, ax = plt.subplots(figsize=(9, 4))
        rec.start(key, f"{key}.png", f"Region function f(t), {exp}")
        for run, lab, color in ((base, BASELINE_LABEL[exp], "tab:orange"), (prop, PROPOSED_LABEL, "tab:blue")):
            meta, df = runs[run]
            m = tracking_metrics(meta, df)
            rec.line(ax, run, _src(run, "time", "controller.region_f"), col(run, "time"),
                     col(run, "controller.region_f"), lw=0.8, color=color,
                     label=f"{lab}: inside {m['inside_percent']:.1f} % of the time")
        t = col(base, "time")
        ax.axhline(0.0, color="k", lw=0.8, ls="--")
        rec.extra("zero", 0.0)
        ax.set_xlabel("time [s]"); ax.set_ylabel("f [m^2]  (<= 0: inside)")
        ax.set_title(f"Region function f(t) = sum s_i (eta_i - eta_d,i)^2 - kappa_r^2, {exp}", fontsize=9)
        ax.legend(fontsize=8)
        fig.tight_layout(); fig.savefig(out_dir / f"{key}.png", dpi=110); plt.close(fig)

    (out_dir / "figures_data.json").write_text(json.dumps(rec.figures))
    return rec.figures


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
             "(`orchestration.paper.make_report`). Region: f = sum s_i (eta_i - eta_d,i)^2 - kappa_r^2 "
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
    runs = {name: _read(out_dir / name) for name in PAPER_SCENARIOS}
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


def _run_one(name: str, out: Path, duration: float | None, sets: list[str] | None,
             progress: bool) -> PaperRun:
    from .run import run_scenario
    from .scenario import load_scenario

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
        import os

        from fmus import FMUS_DIR
        from fmus.build import build_all

        build_all(Path(os.environ.get("ODIN_COSIM_FMU_DIR", FMUS_DIR)))
    runs = []
    for name in PAPER_SCENARIOS:
        runs.append(_run_one(name, out_dir / name, duration, None, progress))
        if progress:
            print(f"{name}: {runs[-1].steps} steps in {runs[-1].wall_time:.1f} s -> {runs[-1].directory}")
    report = make_report(out_dir)
    report["runs"] = runs
    return report


# Variants of the station-keeping pair for the sensitivity study: (parameter, value label, --set list).
#: Scenario whose K and disturbance std the variants scale (its values, not copies of them).
SENSITIVITY_SCENARIO = "station-hinf"
#: Nominal-mass errors of the study [kg], added to the plant's m (exact in binary).
_MASS_ERRORS = (0.0, 0.125, 0.5, 1.25, 2.0)


def _vec(v, s):
    return "[" + ", ".join(repr(x * s) for x in v) + "]"


def _short(v):
    return "[" + ",".join(f"{x:g}" for x in v) + "]"


def _scenario_vector(params: dict, name: str, n: int = 6) -> list[float]:
    return [float(params[f"{name}[{i}]"]) for i in range(1, n + 1)]


def sensitivity_variants(scenario: str = SENSITIVITY_SCENARIO) -> list[tuple[str, str, list[str]]]:
    """The study's variants: nominal mass errors about the plant's m (OdinParameters), and
    K and the disturbance std of ``scenario`` scaled."""
    from odin_model.params import OdinParameters

    from .scenario import load_scenario

    params = load_scenario(scenario).parameters
    K = _scenario_vector(params["controller"], "K")
    dist = _scenario_vector(params["current"], "disturbance_std")
    m0 = OdinParameters().m
    return (
        [("nominal", "scenario values", [])]
        + [("nominal_m", f"{m:g} kg ({100 * (m / m0 - 1):+.1f} %)", [f"controller.nominal_m={m!r}"])
           for m in (m0 + dm for dm in _MASS_ERRORS)]
        + [("K", f"{s:g} x {_short(K)}", [f"controller.K={_vec(K, s)}"]) for s in (0.5, 2.0)]
        + [("disturbance_std", f"{s:g} x {_short(dist)}", [f"current.disturbance_std={_vec(dist, s)}"]
            if s > 0 else ["current.disturbance_enabled=false"]) for s in (0.0, 2.0)]
    )


def sensitivity(out_dir: Path | str | None = None, duration: float | None = None,
                experiment: str = "station", variants=None, progress: bool = False) -> list[dict]:
    """Table-1 ratio of ``experiment`` for each variant; writes ``out_dir/sensitivity.csv``."""
    out_dir = Path(out_dir) if out_dir is not None else default_out_dir() / "sensitivity"
    out_dir.mkdir(parents=True, exist_ok=True)
    base, prop = EXPERIMENTS[experiment]
    rows = []
    for i, (param, label, sets) in enumerate(variants or sensitivity_variants()):
        d = out_dir / f"{i:02d}-{param}"
        t0 = time.perf_counter()
        for name in (base, prop):
            _run_one(name, d / name, duration, sets, progress)
        t = table1_pair(d / base, d / prop)
        mb, mp = (tracking_metrics(*_read(d / n)) for n in (base, prop))
        rows.append({"experiment": experiment, "parameter": param, "value": label,
                     "set": " ".join(f"--set {s}" for s in sets),
                     "baseline_total_N": t["baseline"]["total"], "proposed_total_N": t["proposed"]["total"],
                     "ratio": t["ratio"], "baseline_rms_total_N": t["baseline"]["rms_total"],
                     "proposed_rms_total_N": t["proposed"]["rms_total"],
                     "baseline_inside_percent": mb["inside_percent"],
                     "proposed_inside_percent": mp["inside_percent"],
                     "duration_s": t["sampling_baseline"]["duration"],
                     "wall_time_s": time.perf_counter() - t0})
        if progress:
            print(f"{param} = {label}: ratio {t['ratio']:.4f}")
    with open(out_dir / "sensitivity.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return rows
