"""The paper's figures (Figs. 2-6), thruster forces and f(t), from saved runs.

:func:`make_figures` draws every figure of the report and returns, for each, the
arrays actually handed to matplotlib (read back from the artists) with the run and
column each came from; ``figures_data.json`` holds them, so a test can compare the
plotted data with the saved time series.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .experiments import BASELINE_LABEL, EXPERIMENTS, PROPOSED_LABEL
from .metrics import THRUST_COLUMNS, VERTICAL, tracking_metrics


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
    ax.invert_zaxis()  # NED: z is positive down, so deeper is drawn lower
    rec.extra("z_down", bool(ax.zaxis_inverted()))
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
        rec.line(ax, "start", _src(run, *vcols, stride=10 ** 9), x[:1], y[:1], z[:1], "x", color="k", ms=10,
                 label="initial position")
        ax.set_xlabel("x (north) [m]"); ax.set_ylabel("y (east) [m]"); ax.set_zlabel("z (down) [m]")
        ax.invert_zaxis()  # NED: z is positive down, so deeper is drawn lower
        rec.extra("z_down", bool(ax.zaxis_inverted()))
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
        fig, axes = plt.subplots(2, 1, figsize=(10.5, 6), sharex=True)
        rec.start(key, f"{key}.png", f"Vertical thruster forces, {exp}")
        for ax, run, lab in ((axes[0], base, BASELINE_LABEL[exp]), (axes[1], prop, PROPOSED_LABEL)):
            t = col(run, "time")
            for i, c in zip(VERTICAL, THRUST_COLUMNS):
                rec.line(ax, f"{run}:{c}", _src(run, "time", c), t, col(run, c), lw=0.7,
                         label=f"thruster {i} (paper {i - 4})")
            ax.set_ylabel("applied force [N]"); ax.set_title(f"{run}: {lab}", fontsize=9)
            # Outside the axes, so no legend covers data.
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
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

    return rec.figures


def make_study_figures(out_dir: Path, seeds: dict | None, sens: dict | None,
                       paper_ratio: float) -> dict[str, Any]:
    """``seeds_ratio.png`` (the ratio per seed, the mean and its interval) and
    ``sensitivity.png`` (each variant's mean ratio with its interval), where they ran."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    rec = _Recorder()
    if seeds is not None:
        rows, iv = seeds["rows"], seeds["interval"]
        fig, ax = plt.subplots(figsize=(9, 4))
        rec.start("seeds_ratio", "seeds_ratio.png", "Table-1 ratio per seed")
        rec.line(ax, "ratio", {"csv": "table1_seeds.csv", "columns": ["seed", "ratio"]},
                 [r["seed"] for r in rows], [r["ratio"] for r in rows], "o", color="tab:blue", ms=4,
                 label="ratio H-inf / set-point, one seed")
        ax.axhspan(iv["t_low"], iv["t_high"], color="tab:blue", alpha=0.15,
                   label=f"mean {iv['mean']:.3f}, 95 % t interval [{iv['t_low']:.3f}, {iv['t_high']:.3f}]")
        rec.extra("interval", {k: iv[k] for k in ("mean", "t_low", "t_high", "boot_low", "boot_high")})
        ax.axhline(iv["mean"], color="tab:blue", lw=1)
        ax.axhline(1.0, color="k", lw=0.8, ls="--", label="1 (equal thrust)")
        ax.axhline(paper_ratio, color="tab:red", lw=0.8, ls=":", label=f"paper {paper_ratio:.3f}")
        ax.set_xlabel("seed"); ax.set_ylabel("Total-input ratio")
        ax.set_title("Table 1 (station keeping) over seeds", fontsize=9)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
        fig.tight_layout(); fig.savefig(out_dir / "seeds_ratio.png", dpi=110); plt.close(fig)
    if sens is not None:
        rows = sens["rows"]
        fig, ax = plt.subplots(figsize=(9, 0.35 * len(rows) + 1.5))
        rec.start("sensitivity", "sensitivity.png", "Table-1 ratio per assumption")
        y = np.arange(len(rows))[::-1]
        mean = np.array([r["mean_ratio"] for r in rows])
        lo, hi = np.array([r["t_low"] for r in rows]), np.array([r["t_high"] for r in rows])
        ax.errorbar(mean, y, xerr=[mean - lo, hi - mean], fmt="o", color="tab:blue", ms=4, capsize=3)
        rec.extra("rows", {"csv": "sensitivity.csv", "variant": [r["variant"] for r in rows],
                           "mean": mean.tolist(), "t_low": lo.tolist(), "t_high": hi.tolist(), "y": y.tolist()})
        ax.axvline(1.0, color="k", lw=0.8, ls="--")
        ax.axvline(paper_ratio, color="tab:red", lw=0.8, ls=":")
        ax.set_yticks(y, [f"{r['assumption']}: {r['value']}" for r in rows], fontsize=7)
        ax.set_xlabel("mean Total-input ratio H-inf / set-point, 95 % t interval (dashed: 1; dotted: paper)")
        ax.set_title(f"Station keeping, {len(sens['seeds'])} seeds per variant", fontsize=9)
        fig.tight_layout(); fig.savefig(out_dir / "sensitivity.png", dpi=110); plt.close(fig)
    return rec.figures
