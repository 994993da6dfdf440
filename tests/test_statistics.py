"""The report's statistics, fingerprint and grid file, on known values.

Expected values: hand-computed medians; Student's t interval from scipy.stats.t; the BCa
interval from scipy.stats.bootstrap called here; the paper's Table 1 (its own per-thruster
ratios must have distance 0 to themselves); the shipped grid file (38 variants: 3 readings,
their factors one at a time).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from orchestration.errors import ReportError
from orchestration.studies import assumptions, fingerprint
from orchestration.studies.experiments import PAPER_BASELINE, PAPER_PROPOSED
from orchestration.studies.uncertainty import mean_interval, single_draws


def test_median_of_an_even_count_is_the_mean_of_the_middle_two():
    assert mean_interval([4.0, 1.0, 3.0, 2.0])["median"] == 2.5
    assert mean_interval([1.0, 5.0, 2.0])["median"] == 2.0


def test_t_and_bca_intervals_are_scipys():
    x = np.array([1.21, 1.05, 0.98, 1.44, 1.12, 1.30, 0.96, 1.18])
    iv = mean_interval(x)
    half = stats.t.ppf(0.975, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x))
    assert (iv["t_low"], iv["t_high"]) == pytest.approx((x.mean() - half, x.mean() + half), rel=1e-14)
    ci = stats.bootstrap((x,), np.mean, n_resamples=10000, method="BCa",
                         random_state=np.random.default_rng(20130)).confidence_interval
    assert (iv["bca_low"], iv["bca_high"]) == pytest.approx((ci.low, ci.high), rel=1e-12)
    # with two distinct values BCa is not defined: NaN, the t interval still is
    iv2 = mean_interval([1.0, 1.0, 2.0])
    assert math.isnan(iv2["bca_low"]) and math.isfinite(iv2["t_low"])


def test_single_draws_count_and_percentile():
    d = single_draws([0.90, 0.95, 0.952, 1.10, 1.20], 0.952)
    assert (d["at_or_below"], d["n"], d["percentile"]) == (3, 5, 60.0)


def test_the_papers_own_fingerprint_is_at_distance_zero():
    fp = fingerprint.of_pair(PAPER_BASELINE, PAPER_PROPOSED)
    assert fp["thruster_ratios"] == pytest.approx([42.20 / 45.20, 66.80 / 71.38, 42.78 / 45.38, 65.69 / 66.96])
    # the paper's totals are rounded to 0.01 N: distance of rounding only
    assert fp["distance"] < 1e-4
    assert sum(fp["baseline_shares"]) == pytest.approx(1.0)
    # thruster ratios 5 % high everywhere: distance ln(1.05)
    assert fingerprint.distance([r * 1.05 for r in fingerprint.PAPER_THRUSTER_RATIOS],
                                fingerprint.PAPER_TOTAL_RATIO) == pytest.approx(math.log(1.05))
    assert fingerprint.distance([1, 1, 1, -1], 1.0) == math.inf


def test_fingerprint_over_seeds_averages_the_ratios_seed_by_seed():
    a = fingerprint.of_pair([10, 10, 10, 10], [9, 10, 11, 12])
    b = fingerprint.of_pair([10, 10, 10, 10], [11, 10, 9, 8])
    fp = fingerprint.over_seeds([a, b])
    assert fp["thruster_ratios"] == pytest.approx([1.0, 1.0, 1.0, 1.0])
    assert fp["n"] == 2 and fp["seed_distance_min"] == min(a["distance"], b["distance"])


def test_the_shipped_grid_expands_to_every_reading_and_factor():
    g = assumptions.load_grid()
    assert list(g.readings) == ["reference", "forces", "locked"]
    assert len(g.variants) == 38 and g.seeds == 8 and g.fingerprint_tolerance == 0.05
    assert [v.key for v in g.variants[:2]] == ["reference/centre", "reference/moment-quarter"]
    keys = [v.key for v in g.variants]
    assert len(set(keys)) == len(keys)
    by = {v.key: v for v in g.variants}
    assert by["locked/zG-low"].both == {"plant.attitude_locked": True, "controller.nominal_z_G": 0.04}
    assert by["forces/baseline-samelaw"].baseline_scenario == "station-hinf-point"
    assert by["reference/inside-off"].overrides_of("baseline") == {}
    # the moment factor exists under the reference reading only
    assert not any(k.startswith(("forces/moment", "locked/moment")) for k in keys)
    # runs two variants share have one label; others differ
    assert by["reference/inside-off"].run_label("baseline") == by["reference/centre"].run_label("baseline")
    assert by["forces/baseline-samelaw"].run_label("proposed") == by["forces/centre"].run_label("proposed")
    assert by["locked/centre"].run_label("baseline") != by["reference/centre"].run_label("baseline")


@pytest.mark.parametrize("text, says", [
    ("seeds = 8\nbaseline = 'station-setpoint'\nproposed = 'station-hinf'\nfingerprint_tolerance = 0.05\n"
     "[readings.a]\nlabel = 'x'\nbogus = 1\n", "readings.a: unknown key 'bogus'"),
    ("seeds = 8\nbaseline = 'station-setpoint'\nproposed = 'nope'\nfingerprint_tolerance = 0.05\n"
     "[readings.a]\nlabel = 'x'\n", "proposed = 'nope'"),
    ("seeds = 1\nbaseline = 'station-setpoint'\nproposed = 'station-hinf'\nfingerprint_tolerance = 0.05\n"
     "[readings.a]\nlabel = 'x'\n", "seeds = 1"),
    ("seeds = 8\nbaseline = 'station-setpoint'\nproposed = 'station-hinf'\nfingerprint_tolerance = 0.05\n"
     "[readings.a]\nlabel = 'x'\n[factors.f]\nlabel = 'f'\nreadings = ['b']\n"
     "levels = [{key = 'k', label = 'k', both = {'plant.m' = 1.0}}]\n", "factors.f.readings: 'b'"),
    ("seeds = 8\nbaseline = 'station-setpoint'\nproposed = 'station-hinf'\nfingerprint_tolerance = 0.05\n"
     "[readings.a]\nlabel = 'x'\n[factors.f]\nlabel = 'f'\n"
     "levels = [{key = 'k', label = 'k', both = {'m' = 1.0}}]\n", "'m' is not 'instance.parameter'"),
    ("seeds = 8\nbaseline = 'station-setpoint'\nproposed = 'station-hinf'\nfingerprint_tolerance = 0.05\n"
     "[readings.a]\nlabel = 'x'\n[factors.f]\nlabel = 'f'\n"
     "levels = [{key = 'k', label = 'k', both = {'plant.m' = 1.0}}, {key = 'k', label = 'j', "
     "both = {'plant.m' = 2.0}}]\n", "levels[1].key: 'k'"),
    ("seeds = 8\nbaseline = 'station-setpoint'\nproposed = 'station-hinf'\nfingerprint_tolerance = 0.05\n"
     "[readings.a]\nlabel = 'x'\n[factors.f]\nlabel = 'f'\nlevels = [{key = 'k', label = 'k'}]\n",
     "changes nothing"),
])
def test_a_bad_grid_file_is_named_with_its_key(tmp_path, text, says):
    path = tmp_path / "grid.toml"
    path.write_text(text)
    with pytest.raises(ReportError, match=str(path).replace(".", r"\.") + ".*") as err:
        assumptions.load_grid(path)
    assert says in str(err.value)


def test_share_distance_is_zero_for_the_papers_split_and_measures_an_even_one():
    paper_b, paper_p = fingerprint.PAPER_SHARES["baseline"], fingerprint.PAPER_SHARES["proposed"]
    assert fingerprint.share_distance(paper_b, paper_p) == 0.0
    # an even split (0.25 each) is farthest from the paper's thruster 2 share (71.38^2 / 116.97^2)
    even = [0.25] * 4
    assert fingerprint.share_distance(even, even) == pytest.approx(
        max(abs(0.25 - 71.38 ** 2 / 116.97 ** 2), abs(0.25 - 66.80 ** 2 / 111.30 ** 2)), abs=1e-4)
