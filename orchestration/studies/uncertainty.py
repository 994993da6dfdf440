"""Statistics over seeds: the mean with its intervals, and where one draw lies among the seeds.

A Table-1 ratio from one seed is one draw of a random quantity (the disturbance and current
realization decide it). Two questions need two answers:

* **What does the model give on average?** Over n independent seeds the mean ratio gets a
  95 % interval two ways (:func:`mean_interval`):

  - **t interval** (the one the report quotes): mean +- t_{0.975, n-1} s / sqrt(n), s the
    sample standard deviation; exact for normal per-seed values, good otherwise as n grows;
  - **BCa bootstrap** (bias-corrected and accelerated, Efron 1987; ``scipy.stats.bootstrap``
    with ``method="BCa"``, a fixed RNG seed so the report is reproducible). The plain
    percentile bootstrap is too narrow at small n (its coverage of a mean falls well below
    95 % for n < 10); BCa corrects for bias and skew. It needs at least 3 distinct values
    (NaN otherwise).

  When both agree the interval does not hinge on normality. An interval that excludes 1
  decides the direction of a ratio at the 5 % level.
* **Could one draw look like the paper's?** The paper reports a single run, so its 0.952 is
  compared with the *distribution of single-seed ratios* (:func:`single_draws`): the share of
  seeds at or below it and its percentile among them, not with the interval of the mean.

The median of an even count is the mean of the two middle values (``numpy.median``).
"""

from __future__ import annotations

import math
import warnings
from typing import Any, Iterable

import numpy as np

#: Confidence level of every interval in the report.
LEVEL = 0.95
#: Bootstrap resamples and RNG seed (fixed: the report is reproducible).
RESAMPLES = 10000
BOOTSTRAP_SEED = 20130


def _finite(values: Iterable[float]) -> tuple[np.ndarray, int]:
    x = np.asarray(list(values), dtype=float)
    finite = x[np.isfinite(x)]
    return finite, int(len(x) - len(finite))


def bca_interval(x: np.ndarray, level: float = LEVEL, resamples: int = RESAMPLES,
                 seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """The BCa bootstrap interval of the mean of ``x`` (NaN, NaN for fewer than 3 distinct values)."""
    from scipy import stats

    if len(np.unique(x)) < 3:
        return math.nan, math.nan
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # degenerate resamples: scipy warns and returns NaN
        res = stats.bootstrap((x,), np.mean, confidence_level=level, n_resamples=resamples,
                              method="BCa", random_state=np.random.default_rng(seed))
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return lo, hi


def mean_interval(values: Iterable[float], level: float = LEVEL, resamples: int = RESAMPLES,
                  seed: int = BOOTSTRAP_SEED) -> dict[str, Any]:
    """n, mean, median, sample std, range, the t interval and the BCa interval of the mean.

    Non-finite values are dropped (and counted in ``dropped``); fewer than two values give
    NaN intervals.
    """
    from scipy import stats

    finite, dropped = _finite(values)
    n = int(len(finite))
    out: dict[str, Any] = {"n": n, "dropped": dropped, "level": level,
                           "mean": float(np.mean(finite)) if n else math.nan,
                           "median": float(np.median(finite)) if n else math.nan,
                           "std": math.nan, "t_low": math.nan, "t_high": math.nan,
                           "bca_low": math.nan, "bca_high": math.nan,
                           "min": float(np.min(finite)) if n else math.nan,
                           "max": float(np.max(finite)) if n else math.nan}
    if n < 2:
        return out
    s = float(np.std(finite, ddof=1))
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * s / math.sqrt(n)
    lo, hi = bca_interval(finite, level, resamples, seed)
    out.update(std=s, t_low=out["mean"] - half, t_high=out["mean"] + half, bca_low=lo, bca_high=hi)
    return out


def single_draws(values: Iterable[float], value: float) -> dict[str, Any]:
    """Where ``value`` lies among single draws: how many are at or below it, their share, and
    its percentile rank (the share at or below, in %; ``scipy.stats.percentileofscore`` with
    ``kind="weak"``)."""
    finite, _ = _finite(values)
    n = int(len(finite))
    at_or_below = int(np.sum(finite <= value))
    return {"value": value, "n": n, "at_or_below": at_or_below,
            "share_at_or_below": at_or_below / n if n else math.nan,
            "percentile": 100.0 * at_or_below / n if n else math.nan}


def side(interval: dict[str, Any], value: float) -> str:
    """``"below"``, ``"above"`` or ``"contains"``: where the t interval lies relative to ``value``."""
    if interval["t_high"] < value:
        return "below"
    if interval["t_low"] > value:
        return "above"
    return "contains"


def format_interval(iv: dict[str, Any], digits: int = 3) -> str:
    """``0.987 [0.962, 1.012] (95 % t; BCa [0.963, 1.010], n = 32)``."""
    f = f"{{:.{digits}f}}"
    if iv["n"] < 2:
        return f"{f.format(iv['mean'])} (n = {iv['n']}, no interval)"
    bca = ("BCa -" if not math.isfinite(iv["bca_low"]) else
           f"BCa [{f.format(iv['bca_low'])}, {f.format(iv['bca_high'])}]")
    return (f"{f.format(iv['mean'])} [{f.format(iv['t_low'])}, {f.format(iv['t_high'])}] "
            f"(95 % t; {bca}, n = {iv['n']})")
