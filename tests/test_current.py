"""The OceanCurrent model (odin_model/current.py) and its FMU, against the theory of the processes.

Expected values come from the continuous-time processes (docs/current.md):

* speed x = V_c - V_mean, dx/dt = -mu x + w, E[w(t) w(s)] = q delta(t - s): the
  unbounded process has stationary mean V_mean, variance q / (2 mu) and
  autocorrelation exp(-mu |tau|) (Fossen 2011, sec. 8.3; any text on the
  Ornstein-Uhlenbeck process);
* disturbance: stationary Ornstein-Uhlenbeck per axis with std sigma_i and
  autocorrelation exp(-|tau| / T_f) (white for T_f = 0).

Sampled on a grid of step h these are AR(1) sequences with rho = exp(-mu h). The
statistical tolerances are 4 standard errors of the estimator for an AR(1)
sequence of N Gaussian samples (Bartlett / Priestley, large-N formulas):

* mean:      SE = sigma sqrt((1 + rho) / ((1 - rho) N))            (N_eff = N (1-rho)/(1+rho))
* variance:  SE = sigma^2 sqrt(2 (1 + rho^2) / ((1 - rho^2) N))
* r_k:       SE = sqrt(((1 + rho^2)(1 - rho^(2k)) / (1 - rho^2) - 2 k rho^(2k)) / N)

With fixed seeds the tests are deterministic; for a random seed a 4-SE check fails
with probability ~6e-5 per estimate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from odin_model.current import (
    CurrentParameters,
    OceanGenerator,
    current_direction,
    gauss_markov_coefficients,
    sample_series,
)
from odin_model.kernels.generated import speed_step
from tests.fmi_helpers import DirectFmu

K_SE = 4.0  # tolerance, in standard errors


def se_mean(sigma, rho, n):
    return sigma * math.sqrt((1 + rho) / ((1 - rho) * n))


def se_var(sigma, rho, n):
    return sigma**2 * math.sqrt(2 * (1 + rho**2) / ((1 - rho**2) * n))


def se_acf(rho, k, n):
    r2k = rho ** (2 * k)
    return math.sqrt(((1 + rho**2) * (1 - r2k) / (1 - rho**2) - 2 * k * r2k) / n)


def acf(x, k):
    x = x - x.mean()
    return float(np.dot(x[:-k], x[k:]) / np.dot(x, x))


def outputs(f):
    return np.concatenate(
        [f.vector("current_ned", 3), f.vector("disturbance", 6), [f.get("current_speed")]]
    )


def open_fmu(fmu_paths, **params):
    f = DirectFmu(fmu_paths["OceanCurrent"])
    std = params.pop("disturbance_std", None)
    if std is not None:
        f.set_vector("disturbance_std", std)
    f.set(**params)
    return f


def run_fmu(fmu_paths, stop, step, **params):
    """Outputs at t = 0 (after initialization) and at every communication point."""
    f = open_fmu(fmu_paths, **params)
    try:
        f.init()
        first = outputs(f)
        rec = f.run(stop, step, record=outputs)
        assert not [m for s, m in f.messages if s >= 2], f.messages
        return np.vstack([first, rec.reshape(-1, first.size)])
    finally:
        f.close()


# ------------------------------------------------------------------ pure functions
def test_bound_rejects_the_proposed_sample_and_keeps_the_previous_value():
    # phi = 1, sigma_d = 1: V_{j+1} = V_j + xi_j unless outside [0, 1] (Fossen: integration
    # stopped), the generated speed_step of the model's recursion.
    v, out = 0.5, []
    for xi in (0.3, 0.4, -0.2, -0.9, 0.05):
        (v,) = speed_step([v, 0.5, 1.0, 1.0, 0.0, 1.0, xi])
        out.append(v)
    np.testing.assert_allclose(out, [0.8, 0.8, 0.6, 0.6, 0.65], rtol=0, atol=1e-15)


def test_zero_noise_relaxes_exactly_like_the_ode():
    # q = 0: dV/dt = -mu (V - V_mean) => V(t_j) = V_mean + (V0 - V_mean) exp(-mu j dt),
    # which the exact discretization reproduces to rounding; V0 = V_mean is a constant current.
    p = CurrentParameters(speed0=0.18, speed_mean=0.1, speed_noise_intensity=0.0, dt=0.5,
                          disturbance_enabled=False)
    v, _ = sample_series(p, 400)
    t = 0.5 * np.arange(401)
    np.testing.assert_allclose(v, 0.1 + 0.08 * np.exp(-p.mu * t), rtol=1e-12)
    const, _ = sample_series(CurrentParameters(speed_noise_intensity=0.0), 1000)
    assert np.all(const == 0.1)


def test_exact_discretization_coefficients():
    # sigma_d^2 = q/(2 mu) (1 - exp(-2 mu dt)) -> q dt for mu dt -> 0 (white-noise increment)
    phi, s = gauss_markov_coefficients(0.05, 1e-3, 1e-6)
    assert phi == pytest.approx(math.exp(-5e-8), rel=1e-15)
    assert s**2 == pytest.approx(1e-3 * 1e-6, rel=1e-6)


@pytest.mark.parametrize("dt, n", [(1.0, 1_000_000), (5.0, 200_000)])
def test_unbounded_speed_statistics_match_the_gauss_markov_process(dt, n):
    # Wide bounds [0, 100] m/s around V_mean = 1 m/s with std 0.1 m/s are never reached
    # (10 sigma), so the samples are the unbounded process at t_j = j dt; the exact
    # discretization gives the same stationary statistics for every dt (dt = 5 s is
    # a quarter of 1/mu: an Euler step would give the variance 0.1^2 / (1 - mu dt / 2), +14 %).
    mu, sigma = 0.05, 0.1
    q = 2 * mu * sigma**2  # variance q / (2 mu) = sigma^2
    p = CurrentParameters(speed0=1.0, speed_mean=1.0, speed_min=0.0, speed_max=100.0, mu=mu,
                          speed_noise_intensity=q, dt=dt, seed=7, disturbance_enabled=False)
    v, _ = sample_series(p, n)
    x = v[1:]
    rho = math.exp(-mu * dt)
    assert abs(x.mean() - 1.0) < K_SE * se_mean(sigma, rho, n)
    assert abs(x.var() - sigma**2) < K_SE * se_var(sigma, rho, n)
    # correlation time 1/mu: lag-one autocorrelation exp(-mu dt) and autocorrelation
    # at the lag k = 1/(mu dt) (one correlation time): exp(-1)
    assert abs(acf(x, 1) - rho) < K_SE * se_acf(rho, 1, n)
    k = round(1 / (mu * dt))
    assert abs(acf(x, k) - math.exp(-1.0)) < K_SE * se_acf(rho, k, n)
    tau_hat = -dt / math.log(acf(x, 1))
    assert abs(tau_hat - 1 / mu) < 0.05 * (1 / mu)


@pytest.mark.parametrize("time_constant", [1.0, 0.0])
def test_disturbance_variance_per_axis(time_constant):
    # Stationary OU with std sigma_i (T_f = 1 s, sampled at dt = 0.1 s: rho = exp(-0.1)),
    # or white samples (T_f = 0: rho = 0); started in the stationary law.
    std = (2.0, 3.0, 1.0, 0.5, 0.2, 0.8)
    dt, n = 0.1, 200_000
    p = CurrentParameters(current_enabled=False, disturbance_std=std, dt=dt, seed=11,
                          disturbance_time_constant=time_constant)
    _, d = sample_series(p, n - 1)
    rho = math.exp(-dt / time_constant) if time_constant else 0.0
    for i, s in enumerate(std):
        col = d[:, i]
        assert abs(col.mean()) < K_SE * se_mean(s, rho, n), i
        assert abs(col.var() - s**2) < K_SE * se_var(s, rho, n), i
        assert abs(acf(col, 1) - rho) < K_SE * se_acf(rho, 1, n), i
    # independent axes: correlation coefficient within 4 / sqrt(N_eff)
    c = np.corrcoef(d.T)[np.triu_indices(6, 1)]
    assert np.all(np.abs(c) < K_SE * math.sqrt((1 + rho**2) / ((1 - rho**2) * n)))


def test_streams_are_separate():
    # switching the current off leaves the disturbance path unchanged (and vice versa)
    a = sample_series(CurrentParameters(), 500)
    b = sample_series(CurrentParameters(current_enabled=False), 500)
    c = sample_series(CurrentParameters(disturbance_enabled=False), 500)
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(a[0], c[0])
    assert np.all(b[0] == 0.0) and np.all(c[1] == 0.0)


# ----------------------------------------------------------------------- the FMU
def test_outputs_at_t0_are_the_initial_state(fmu_paths):
    # defaults: speed0 = 0.1 m/s, beta_c = 30 deg, alpha_c = 0; disturbance = first sample
    out = run_fmu(fmu_paths, 0.0, 0.01)[0]
    p = CurrentParameters()
    _, d = sample_series(p, 0)
    np.testing.assert_allclose(out[:3], 0.1 * np.array([math.cos(math.pi / 6), 0.5, 0.0]),
                               rtol=1e-15)
    np.testing.assert_array_equal(out[3:9], d[0])
    assert out[9] == 0.1


@pytest.mark.slow
def test_speed_stays_within_bounds_and_direction_is_fixed_over_a_long_run(fmu_paths):
    # 20000 s (1000 correlation times) with a noise large enough (stationary std
    # 0.063 m/s around 0.1 m/s) that the bounds [0.05, 0.2] m/s are hit often.
    beta, alpha = math.radians(-120.0), math.radians(10.0)
    rec = run_fmu(fmu_paths, 20000.0, 1.0, speed_noise_intensity=4e-4, dt=0.1,
                  beta_c=beta, alpha_c=alpha, seed=3)
    speed, v_c = rec[:, 9], rec[:, :3]
    assert speed.min() >= 0.05 and speed.max() <= 0.2
    assert speed.min() < 0.0501 and speed.max() > 0.1999  # the bounds are active
    # current_ned = V_c * direction, the unit direction never changes
    u = current_direction(beta, alpha)
    np.testing.assert_allclose(v_c, speed[:, None] * u[None, :], rtol=0, atol=1e-16)
    np.testing.assert_allclose(v_c / np.linalg.norm(v_c, axis=1)[:, None], np.tile(u, (len(v_c), 1)),
                               rtol=0, atol=1e-15)
    # same run through the pure functions: bit-identical (grid j = 10 k)
    v, _ = sample_series(CurrentParameters(speed_noise_intensity=4e-4, dt=0.1, beta_c=beta,
                                           alpha_c=alpha, seed=3), 200_000)
    np.testing.assert_array_equal(speed, v[::10])


@pytest.mark.slow
def test_statistics_through_the_fmu(fmu_paths):
    # Unbounded speed (bounds [0, 10] m/s, mean 1 m/s, std 0.1 m/s) with mu = 0.2 1/s, and
    # the disturbance with T_f = 1 s, both read at the communication points t_k = k s:
    # AR(1) with rho = exp(-0.2) and exp(-1), N = 20000.
    mu, sigma, n = 0.2, 0.1, 20_000
    std = (2.0, 2.0, 2.0, 0.5, 0.5, 0.5)
    rec = run_fmu(fmu_paths, float(n), 1.0, speed0=1.0, speed_mean=1.0, speed_min=0.0,
                  speed_max=10.0, mu=mu, speed_noise_intensity=2 * mu * sigma**2, dt=0.1,
                  disturbance_std=std, disturbance_time_constant=1.0, seed=5)[1:]
    v = rec[:, 9]
    rho = math.exp(-mu)
    assert abs(v.mean() - 1.0) < K_SE * se_mean(sigma, rho, n)
    assert abs(v.var() - sigma**2) < K_SE * se_var(sigma, rho, n)
    assert abs(acf(v, 1) - rho) < K_SE * se_acf(rho, 1, n)
    rho_d = math.exp(-1.0)
    for i, s in enumerate(std):
        assert abs(rec[:, 3 + i].var() - s**2) < K_SE * se_var(s, rho_d, n), i


def test_same_seed_is_bit_identical_another_seed_differs(fmu_paths):
    a = run_fmu(fmu_paths, 200.0, 0.05, seed=42)
    b = run_fmu(fmu_paths, 200.0, 0.05, seed=42)
    c = run_fmu(fmu_paths, 200.0, 0.05, seed=43)
    np.testing.assert_array_equal(a, b)
    # another seed: a different path (the speed starts at speed0 = 0.1 in both, and a
    # rejected sample can coincide only by chance), a different disturbance everywhere
    assert np.mean(a[1:, 9] != c[1:, 9]) > 0.99
    assert np.mean(a[:, 3:9] != c[:, 3:9]) > 0.99


def test_outputs_do_not_depend_on_the_communication_step(fmu_paths):
    # dt = 0.01 s; communication steps dt and 5 dt give identical values at common
    # times t = 5 k dt, and equal the pure-function samples on the grid.
    fine = run_fmu(fmu_paths, 50.0, 0.01)
    coarse = run_fmu(fmu_paths, 50.0, 0.05)
    np.testing.assert_array_equal(fine[::5], coarse)
    v, d = sample_series(CurrentParameters(), 5000)
    np.testing.assert_array_equal(fine[:, 9], v)
    np.testing.assert_array_equal(fine[:, 3:9], d)


def test_step_that_is_not_a_multiple_of_dt_holds_the_last_sample(fmu_paths):
    # h = 0.037 s, dt = 0.01 s: the output at t_k = k h is the sample at grid index
    # floor(k h / dt) = floor(37 k / 10) (zero-order hold), computed in integers.
    rec = run_fmu(fmu_paths, 37.0, 0.037)
    v, d = sample_series(CurrentParameters(), 3700)
    idx = (37 * np.arange(rec.shape[0])) // 10
    np.testing.assert_array_equal(rec[:, 9], v[idx])
    np.testing.assert_array_equal(rec[:, 3:9], d[idx])


def test_switched_off_outputs_are_zero(fmu_paths):
    rec = run_fmu(fmu_paths, 5.0, 0.1, current_enabled=False, disturbance_enabled=False)
    assert np.all(rec == 0.0)


@pytest.mark.parametrize(
    "name, params",
    [
        ("speed_min", {"speed_min": 0.3, "speed_max": 0.2, "speed0": 0.25, "speed_mean": 0.25}),
        ("speed_min", {"speed_min": -0.1}),
        ("speed0", {"speed0": 0.5}),
        ("speed_mean", {"speed_mean": 0.01}),
        ("speed_noise_intensity", {"speed_noise_intensity": -1e-4}),
        ("disturbance_std[4]", {"disturbance_std": [2, 2, 2, -0.5, 0.5, 0.5]}),
        ("disturbance_time_constant", {"disturbance_time_constant": -1.0}),
        ("mu", {"mu": 0.0}),
        ("seed", {"seed": -3}),
    ],
)
def test_bad_parameter_is_an_fmi_error_naming_it(fmu_paths, name, params):
    # odin_model/fmu_support: exitInitializationMode returns fmi2Error naming the
    # parameter, and doStep is refused (Error) in the InitializationMode it stays in.
    f = open_fmu(fmu_paths, **params)
    try:
        assert f.raw_init() == 3
        assert f.errors() and name in f.errors()[0], f.messages
        assert f.raw_step(0.0, 0.1) == 3
        assert np.all(np.isfinite(outputs(f)))
    finally:
        f.close()


@pytest.mark.parametrize(
    "name, params",
    [("dt", {"dt": float("nan")}), ("beta_c", {"beta_c": float("inf")}),
     ("disturbance_std[2]", {"disturbance_std": [2, float("nan"), 2, 0.5, 0.5, 0.5]})],
)
def test_non_finite_parameter_is_refused_when_set(fmu_paths, name, params):
    # fmi2SetReal itself refuses a non-finite value with fmi2Error, naming it; the default
    # stays and the initialization succeeds (odin_model/fmu_support).
    f = DirectFmu(fmu_paths["OceanCurrent"])
    try:
        std = params.pop("disturbance_std", None)
        if std is not None:
            params.update({f"disturbance_std[{i + 1}]": x for i, x in enumerate(std)})
        assert f.raw_set_named(**params) == 3
        errors = f.errors()
        assert errors and name in errors[0] and "must be finite" in errors[0], f.messages
        assert math.isfinite(f.get(name))
        f.init()
        f.slave.doStep(0.0, 0.1)
    finally:
        f.close()


def test_generator_in_python_matches_grid_index_rounding():
    # t = k h computed in floating point lands on the grid point despite rounding
    g = OceanGenerator(CurrentParameters(dt=0.1))
    assert g.grid_index(0.3) == 3 and g.grid_index(0.7 * 3) == 21 and g.grid_index(0.29) == 2
