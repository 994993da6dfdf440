"""Properties of the ODIN equations (A.1)-(A.3) and eq. (1), on the pure functions.

Expected values come from the equations themselves (Properties 1 and 2 of the
paper, positive definiteness of D, J J^-1 = I) and from the appendix constants.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from odin_model import dynamics as dyn
from odin_model.kinematics import J, J_inv, J_inv_dot
from odin_model.params import OdinParameters

rng = np.random.default_rng(20131)
P = OdinParameters()
P_FOSSEN = OdinParameters(added_mass_coriolis="fossen")


def random_nu(scale=1.0):
    return rng.normal(0.0, scale, 6)


def test_appendix_derived_constants():
    # Hand-evaluated from the appendix: I = 8/15 pi 965 0.31^5, X_u_dot = 2/3 pi 1000 0.31^3,
    # W - B = 125 * 9.81 - 4/3 pi 0.31^3 1000 9.81.
    assert P.inertia == pytest.approx(8 / 15 * math.pi * 965 * 0.31**5, rel=1e-15)
    assert P.inertia == pytest.approx(4.6290, abs=1e-4)
    assert P.added_mass == pytest.approx(62.3941, abs=1e-4)
    assert P.weight - P.buoyancy == pytest.approx(2.0773, abs=1e-4)


def test_mass_matrix_symmetric_positive_definite():
    # Property 1: M = M^T > 0.
    M = dyn.mass_matrix(P)
    assert np.array_equal(M, M.T)
    assert np.linalg.eigvalsh(M).min() > 0.0
    assert M[0, 0] == pytest.approx(P.m + P.added_mass)
    assert M[3, 3] == pytest.approx(P.inertia)


@pytest.mark.parametrize("params", [P, P_FOSSEN], ids=["paper", "fossen"])
def test_coriolis_skew_symmetric_and_power_free(params):
    # Property 2: C(nu) = -C(nu)^T, hence nu^T C(nu) nu = 0.
    for _ in range(50):
        nu = random_nu()
        for Cm in (dyn.C_rb(nu, params), dyn.C_a(nu, params), dyn.C(nu, params)):
            np.testing.assert_allclose(Cm, -Cm.T, atol=0.0)
            assert abs(nu @ Cm @ nu) < 1e-10 * (1 + np.abs(Cm).max())


def test_fossen_form_differs_from_paper_only_by_the_factor():
    # "fossen" replaces m by X_u_dot in every entry of C_A (docs/model.md).
    nu = random_nu()
    np.testing.assert_allclose(
        dyn.C_a(nu, P_FOSSEN) * P.m, dyn.C_a(nu, P) * P.added_mass, rtol=1e-14
    )


def test_damping_positive_definite():
    # D(nu) = diag(-d_t1|u|, ..., -d_r1|p| - d_r2, ...) with negative appendix factors.
    for _ in range(50):
        nu = random_nu()
        Dm = dyn.D(nu, P)
        assert -P.d_r2 > 0 and np.all(np.diag(Dm)[3:] >= -P.d_r2)
        x = random_nu()
        assert x @ Dm @ x >= 0.0
    assert np.linalg.eigvalsh(dyn.D(np.ones(6), P)).min() > 0


def test_restoring_forces_at_rest_and_tilted():
    # g(eta) of (A.3): level vehicle feels only W - B in heave; a roll angle phi gives
    # the righting moment z_G W sin(phi).
    wb = P.weight - P.buoyancy
    np.testing.assert_allclose(dyn.g_vec(np.zeros(6), P), [0, 0, -wb, 0, 0, 0], atol=1e-15)
    g = dyn.g_vec(np.array([0, 0, 0, 0.1, 0, 0]), P)
    assert g[3] == pytest.approx(P.z_G * P.weight * math.sin(0.1))


def test_J_times_J_inverse_is_identity():
    for _ in range(50):
        eta = np.concatenate([rng.normal(size=3), rng.uniform(-1.2, 1.2, 3)])
        np.testing.assert_allclose(J(eta) @ J_inv(eta), np.eye(6), atol=1e-12)


def test_J_inv_dot_matches_finite_difference():
    # d/dt J^-1 along eta_dot = J nu, against a central difference in time.
    eta = np.array([0.3, -0.2, 1.0, 0.2, -0.3, 0.7])
    nu = np.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.2])
    h = 1e-6
    eta_dot = J(eta) @ nu
    fd = (J_inv(eta + h * eta_dot) - J_inv(eta - h * eta_dot)) / (2 * h)
    np.testing.assert_allclose(J_inv_dot(eta, nu), fd, atol=1e-8)


def test_J2_singularity_is_reported():
    with pytest.raises(ValueError, match="theta"):
        J_inv(np.array([0, 0, 0, 0, math.pi / 2, 0]))


def test_kinetic_energy_never_increases_without_input_and_restoring():
    # With tau = 0, no current and g switched off, d/dt (1/2 nu^T M nu) = -nu^T D nu <= 0
    # (C is skew-symmetric). Checked on RK4 steps from a random initial velocity.
    model = dyn.PlantModel.from_params(P, restoring=False)
    eta, nu = np.zeros(6), np.array([0.8, -0.5, 0.3, 0.6, -0.4, 0.9])
    energies = [dyn.kinetic_energy(nu, model)]
    for _ in range(3000):
        eta, nu = dyn.rk4_step(eta, nu, 0.002, np.zeros(6), model)
        energies.append(dyn.kinetic_energy(nu, model))
    e = np.array(energies)
    assert np.all(np.diff(e) <= 1e-12 * e[0])
    assert e[-1] < 0.05 * e[0]  # and it really decays


def test_current_enters_through_relative_velocity():
    # A vehicle drifting with a constant current (nu = nu_c, level) feels no damping
    # and no added-mass Coriolis force: nu_dot = M^-1 (-C_RB(nu) nu - g) only.
    model = dyn.PlantModel.from_params(P)
    v_c = np.array([0.2, -0.1, 0.0])
    eta = np.zeros(6)
    nu = dyn.current_body(eta, v_c)
    _, nu_dot = dyn.plant_derivative(eta, nu, np.zeros(6), model, v_c)
    expected = model.M_inv @ (-dyn.C_rb(nu, P) @ nu - dyn.g_vec(eta, P))
    np.testing.assert_allclose(nu_dot, expected, atol=1e-15)


@pytest.mark.parametrize("params", [P, P_FOSSEN], ids=["paper", "fossen"])
def test_plant_rates_are_the_matrices_of_A3(params):
    # The plant's kernel (plant_rates, generated with common subexpressions eliminated)
    # against (A.1) assembled from the model's matrices (other generated functions, entry by
    # entry): M nu_dot = x - C_RB(nu) nu - C_A(nu_r) nu_r - D(nu_r) nu_r - g(eta), eta_dot = J nu.
    from odin_model.kinematics import J

    model = dyn.PlantModel.from_params(params)
    for _ in range(50):
        nu = random_nu()
        eta = np.concatenate([rng.normal(0, 1, 3), rng.normal(0, 0.4, 3)])
        x, v_c = rng.normal(0, 10, 6), rng.normal(0, 0.2, 3)
        eta_dot, nu_dot = dyn.plant_derivative(eta, nu, x, model, v_c)
        nu_r = nu - dyn.current_body(eta, v_c)
        force = (x - dyn.C_rb(nu, params) @ nu - dyn.C_a(nu_r, params) @ nu_r
                 - dyn.D(nu_r, params) @ nu_r - dyn.g_vec(eta, params))
        np.testing.assert_allclose(model.M @ nu_dot, force, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(eta_dot, J(eta) @ nu, rtol=1e-12, atol=1e-14)
