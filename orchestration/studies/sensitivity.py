"""Sensitivity of the Table-1 ratio: the station-keeping pair re-run with overrides.

:func:`sensitivity` runs both controllers of an experiment for each variant
(``--set``-style overrides applied to both runs) and writes the Table-1 ratio of each
variant to ``sensitivity.csv``.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

from .experiments import EXPERIMENTS
from .metrics import read_complete_run, table1_pair, tracking_metrics
from .paper import default_out_dir, run_one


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

    from ..core.scenario import load_scenario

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
            run_one(name, d / name, duration, sets, progress)
        t = table1_pair(d / base, d / prop)
        mb, mp = (tracking_metrics(*read_complete_run(d / n)) for n in (base, prop))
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
