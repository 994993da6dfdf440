"""Intervals for a mean over seeds: Student's t and a percentile bootstrap.

A Table-1 ratio from one seed is one draw of a random quantity (the disturbance and
current realization decide it). Over n independent seeds the mean ratio gets a 95 %
interval two ways, both reported:

* **t interval**: mean +- t_{0.975, n-1} s / sqrt(n), s the sample standard deviation;
  exact if the per-seed values are normal, good for n >= ~30 otherwise (central limit).
* **percentile bootstrap**: the 2.5 % and 97.5 % quantiles of the means of
  ``resamples`` resamples with replacement (a fixed RNG seed, so the report is
  reproducible); assumes only that the seeds are exchangeable draws.

When both agree the interval does not hinge on normality. An interval that excludes 1
decides the direction of a ratio at the 5 % level; one that excludes the paper's 0.952
says the paper's number is not what our model gives under those assumptions.
"""

from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np

#: Confidence level of every interval in the report.
LEVEL = 0.95
#: Bootstrap resamples and RNG seed (fixed: the report is reproducible).
RESAMPLES = 10000
BOOTSTRAP_SEED = 20130


def mean_interval(values: Iterable[float], level: float = LEVEL, resamples: int = RESAMPLES,
                  seed: int = BOOTSTRAP_SEED) -> dict[str, Any]:
    """n, mean, sample std, the t interval and the bootstrap interval of the mean of ``values``.

    Non-finite values are dropped (and counted in ``dropped``); fewer than two values give
    NaN intervals.
    """
    from scipy import stats

    x = np.asarray(list(values), dtype=float)
    finite = x[np.isfinite(x)]
    n = int(len(finite))
    out: dict[str, Any] = {"n": n, "dropped": int(len(x) - n), "level": level,
                           "mean": float(np.mean(finite)) if n else math.nan,
                           "std": math.nan, "t_low": math.nan, "t_high": math.nan,
                           "boot_low": math.nan, "boot_high": math.nan,
                           "min": float(np.min(finite)) if n else math.nan,
                           "max": float(np.max(finite)) if n else math.nan}
    if n < 2:
        return out
    s = float(np.std(finite, ddof=1))
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * s / math.sqrt(n)
    rng = np.random.default_rng(seed)
    means = finite[rng.integers(0, n, size=(resamples, n))].mean(axis=1)
    lo, hi = np.quantile(means, [0.5 - level / 2, 0.5 + level / 2])
    out.update(std=s, t_low=out["mean"] - half, t_high=out["mean"] + half,
               boot_low=float(lo), boot_high=float(hi))
    return out


def side(interval: dict[str, Any], value: float) -> str:
    """``"below"``, ``"above"`` or ``"contains"``: where the t and bootstrap intervals both lie
    relative to ``value`` (``"contains"`` unless both exclude it on the same side)."""
    lows, highs = (interval["t_low"], interval["boot_low"]), (interval["t_high"], interval["boot_high"])
    if all(h < value for h in highs):
        return "below"
    if all(lo > value for lo in lows):
        return "above"
    return "contains"


def format_interval(iv: dict[str, Any], digits: int = 3) -> str:
    """``0.987 [0.962, 1.012] (t; bootstrap [0.963, 1.010], n = 32)``."""
    f = f"{{:.{digits}f}}"
    if iv["n"] < 2:
        return f"{f.format(iv['mean'])} (n = {iv['n']}, no interval)"
    return (f"{f.format(iv['mean'])} [{f.format(iv['t_low'])}, {f.format(iv['t_high'])}] "
            f"(95 % t; bootstrap [{f.format(iv['boot_low'])}, {f.format(iv['boot_high'])}], n = {iv['n']})")
