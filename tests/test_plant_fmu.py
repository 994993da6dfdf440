"""The OdinPlant FMU, run through fmpy, against analytic steady states of (A.1).

Expected numbers are derived here from the appendix constants (odin_model.params):
W - B, the quadratic damping d_t1 and the angular damping d_r1, d_r2.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from odin_model.params import OdinParameters, ThrusterParameters
from tests.fmi_helpers import DirectFmu

P = OdinParameters()
TP = ThrusterParameters()
WB = P.weight - P.buoyancy  # 2.0773 N, net weight in water
HOVER = WB / 4.0  # each vertical thruster's share of W - B


@pytest.fixture
def plant(fmu_paths):
    # Communication step 0.05 s below, 5 RK4 substeps: dt = 10 ms.
    fmu = DirectFmu(fmu_paths["OdinPlant"])
    fmu.set(substeps=5)
    yield fmu
    fmu.close()


def state(f):
    return np.concatenate([f.vector("eta", 6), f.vector("nu", 6)])


def test_free_sinking_follows_the_analytic_tanh_law(plant):
    # Pure heave: (m + Z_w_dot) w_dot = (W - B) - (-d_t1) w^2  =>
    # w(t) = w_t tanh(t a0 / w_t), z(t) = z0 + (w_t^2 / a0) ln cosh(t a0 / w_t),
    # with w_t = sqrt((W - B) / -d_t1) and a0 = (W - B) / (m + Z_w_dot).
    plant.init()
    rec = plant.run(60.0, 0.05, record=state)
    t = 0.05 * np.arange(1, rec.shape[0] + 1)
    w_t = math.sqrt(WB / -P.d_t1)
    a0 = WB / (P.m + P.added_mass)
    assert w_t == pytest.approx(0.09153, abs=1e-5)
    np.testing.assert_allclose(rec[:, 8], w_t * np.tanh(t * a0 / w_t), atol=1e-9)
    np.testing.assert_allclose(
        rec[:, 2], -1.2 + w_t**2 / a0 * np.log(np.cosh(t * a0 / w_t)), atol=1e-8
    )
    # nothing else moves
    np.testing.assert_allclose(rec[:, [0, 1, 3, 4, 5]], [[1.5, 0, 0, 0, 0]] * len(t), atol=1e-12)
    np.testing.assert_allclose(rec[:, [6, 7, 9, 10, 11]], 0.0, atol=1e-12)


@pytest.mark.slow
def test_terminal_surge_speed_under_constant_thrust(plant):
    # Thrusters 1 and 3 push F each along x (row X of T), the vertical ones carry
    # W - B. Steady state of (A.1): -d_t1 u^2 = 2 F, theta = 0 (z_G W sin(theta) = 0).
    F = 10.0
    plant.set_vector("thrust", [F, 0, F, 0, HOVER, HOVER, HOVER, HOVER])
    plant.init()
    plant.run(200.0, 0.05)
    u_t = math.sqrt(2 * F / -P.d_t1)
    nu = plant.vector("nu", 6)
    assert nu[0] == pytest.approx(u_t, rel=1e-6)
    np.testing.assert_allclose(nu[[1, 3, 4, 5]], 0.0, atol=1e-7)
    # The start-up pitches the vehicle (m z_G couples surge and pitch in M_RB), the tilted
    # vertical thrusters leave a heave velocity, and pure quadratic damping removes it
    # only like (m + Z_w_dot) / (-d_t1 t) ~ 4e-3 at t = 200 s.
    assert abs(nu[2]) < (P.m + P.added_mass) / (-P.d_t1 * 200.0)
    eta = plant.vector("eta", 6)
    assert eta[4] == pytest.approx(0.0, abs=1e-6)
    # the applied force is T sat(thrust): X = 2F, Z = -(W - B)
    tau = plant.vector("tau", 6)
    np.testing.assert_allclose(tau, [2 * F, 0, -WB, 0, 0, 0], atol=1e-12)


def test_pure_yaw_moment_gives_yaw_rotation_only(plant):
    # t1 = t2 = a, t3 = t4 = -a gives X = Y = 0, N = 4 d_h a (rows of T). Steady yaw rate
    # from (-d_r1 |r| - d_r2) r = N: r = (d_r2 + sqrt(d_r2^2 - 4 d_r1 N)) / (-2 d_r1).
    a = 5.0
    N = 4 * TP.d_h * a
    plant.set_vector("thrust", [a, a, -a, -a, HOVER, HOVER, HOVER, HOVER])
    plant.init()
    plant.run(30.0, 0.05)
    r_ss = (P.d_r2 + math.sqrt(P.d_r2**2 - 4 * P.d_r1 * N)) / (-2 * P.d_r1)
    assert r_ss == pytest.approx(0.02613, abs=1e-5)
    nu, eta = plant.vector("nu", 6), plant.vector("eta", 6)
    assert nu[5] == pytest.approx(r_ss, rel=1e-9)
    np.testing.assert_allclose(nu[:5], 0.0, atol=1e-12)
    np.testing.assert_allclose(eta[:5], [1.5, 0, -1.2, 0, 0], atol=1e-10)
    assert eta[5] > 0.5  # it has turned


def test_saturation_is_applied(plant):
    plant.set_vector("thrust", [1e3, -1e3, 0, 0, 0, 0, 0, 0])
    plant.init()
    applied = plant.vector("thrust_applied", 8)
    np.testing.assert_allclose(applied[:2], [TP.max_thrust, -TP.max_thrust])


def _final_state(path, substeps):
    f = DirectFmu(path)
    try:
        f.set(substeps=substeps)
        f.set_vector("thrust", [12, -6, 4, 9, 3, -2, 5, 1])
        f.set_vector("current_ned", [0.2, -0.1, 0.05])
        f.set_vector("disturbance", [1, -2, 0.5, 0.3, -0.2, 0.4])
        f.init()
        f.run(60.0, 0.04)
        return state(f)
    finally:
        f.close()


@pytest.mark.slow
def test_rk4_converges_with_fourth_order(fmu_paths):
    # RK4 has global error O(dt^4): halving dt divides the change of the state after
    # 60 s by ~2^4. dt = 0.04 s / substeps; from 4 substeps (dt = 10 ms, half the fastest
    # time constant I / -d_r2 = 20 ms) on, the observed order is asymptotic.
    xs = [_final_state(fmu_paths["OdinPlant"], n) for n in (4, 8, 16, 32)]
    d = [np.abs(a - b).max() for a, b in zip(xs, xs[1:])]
    orders = [math.log2(d[i] / d[i + 1]) for i in range(2)]
    assert all(3.7 < p < 4.4 for p in orders), (d, orders)


def test_non_finite_input_is_refused_and_not_applied(plant):
    # odin_model/fmu_support: a non-finite Real for an input is an fmi2Error naming it,
    # and the value is not applied: the input keeps its value, the next step is normal.
    plant.init()
    plant.run(1.0, 0.1)
    plant.set(**{"thrust[3]": 2.0})
    before = state(plant)
    assert plant.raw_set_named(**{"thrust[3]": float("nan")}) == 3
    errors = plant.errors()
    assert errors and "thrust[3]" in errors[-1] and "no value set" in errors[-1], plant.messages
    assert plant.get("thrust[3]") == 2.0
    np.testing.assert_array_equal(before, state(plant))
    plant.slave.doStep(1.0, 0.1)
    assert np.all(np.isfinite(plant.vector("eta", 6)))


@pytest.mark.parametrize(
    "name, value", [("m", -1.0), ("d_t1", 248.0), ("max_thrust", 0.0), ("substeps", 0)],
)
def test_bad_parameter_is_an_fmi_error_naming_it(fmu_paths, name, value):
    # odin_model/fmu_support: exitInitializationMode returns fmi2Error naming the
    # parameter, the instance stays in InitializationMode and doStep is refused (Error).
    f = DirectFmu(fmu_paths["OdinPlant"])
    try:
        f.set(**{name: value})
        assert f.raw_init() == 3
        errors = f.errors()
        assert errors and name in errors[0], f.messages
        assert "np." not in errors[0], errors[0]  # plain numbers ("got -1.0"), no NumPy reprs
        assert f"got {value!r}" in errors[0], errors[0]
        assert f.raw_step(0.0, 0.1) == 3
        assert np.all(np.isfinite(f.vector("eta", 6)))
    finally:
        f.close()


@pytest.mark.parametrize("name, value", [("m", float("nan")), ("eta0[2]", float("inf"))])
def test_non_finite_parameter_is_refused_when_set(fmu_paths, name, value):
    # A non-finite Real is refused by fmi2SetReal itself (Error), naming it; the default stays.
    f = DirectFmu(fmu_paths["OdinPlant"])
    try:
        default = f.get(name)
        assert f.raw_set_named(**{name: value}) == 3
        errors = f.errors()
        assert errors and name in errors[0] and f"got {value!r}" in errors[0], f.messages
        assert f.get(name) == default
    finally:
        f.close()
