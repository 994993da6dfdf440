"""The paper's two experiments and its published numbers (Ismail & Dunnigan 2013).

One place for what the paper says and which of our scenarios reproduce it: the
(baseline, proposed) scenario pair of each experiment, their labels, and Table 1.
"""

from __future__ import annotations

#: The comparisons of the report: (baseline, proposed) scenario names. The paper's two
#: experiments (Table 1: station keeping; Figs. 2-6: the lawnmower against conventional
#: region tracking) and the lawnmower against Table 1's baseline, set-point tracking (the
#: paper's "maintain at depth -1.2 m" fits the constant-depth lawnmower as well).
EXPERIMENTS: dict[str, tuple[str, str]] = {
    "station": ("station-setpoint", "station-hinf"),
    "lawnmower": ("lawnmower-region", "lawnmower-hinf"),
    "lawnmower-setpoint": ("lawnmower-setpoint", "lawnmower-hinf"),
}
EXPERIMENT_TITLES = {
    "station": "Station keeping at [1.5, 0, -1.2] m (Table 1 of the paper)",
    "lawnmower": "Lawnmower tracking (Figs. 2-6 of the paper) against conventional region tracking",
    "lawnmower-setpoint": "Lawnmower tracking against set-point tracking (Table 1's baseline law)",
}
BASELINE_LABEL = {"station": "set-point tracking", "lawnmower": "conventional region tracking",
                  "lawnmower-setpoint": "set-point tracking"}
#: The one experiment the paper gives Table 1 for.
PAPER_TABLE1_EXPERIMENT = "station"
PROPOSED_LABEL = "region nonlinear H-infinity"
PAPER_SCENARIOS = list(dict.fromkeys(name for pair in EXPERIMENTS.values() for name in pair))

# Table 1 of the paper (N): set-point tracking vs nonlinear H-infinity.
PAPER_BASELINE = (45.20, 71.38, 45.38, 66.96)
PAPER_PROPOSED = (42.20, 66.80, 42.78, 65.69)
PAPER_BASELINE_TOTAL = 116.97
PAPER_PROPOSED_TOTAL = 111.30
PAPER_RATIO = PAPER_PROPOSED_TOTAL / PAPER_BASELINE_TOTAL  # 0.9515...
