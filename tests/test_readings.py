"""The readings of the paper's "attitude kept constant" and the same-law baseline, as model options.

* ``plant.attitude_locked``: the constrained translational model of
  :func:`odin_model.dynamics.plant_derivative`. Expected values: (a) the held attitude
  exactly (eta_2 = eta0[4..6], nu_2 = 0) under moments of thrust and disturbance; (b) an
  independent path to the same translation: with z_G = 0 and no applied moment the 6-DOF
  model keeps nu_2 = 0 by itself (every moment row of (A.1) vanishes), and its force rows then
  reduce to the locked ones, which do not contain z_G (C_RB(nu) nu, C_A(nu_r) nu_r lose their
  force rows with nu_2 = 0, M_11 = (m + X_u_dot) I, g_1 at zero attitude is -(W - B) e_z);
  (c) the matrix form (numpy, dynamics.plant_derivative) integrated by dynamics.rk4_step.
* ``current.disturbance_moment_scale`` / ``disturbance_force_scale``: one realization,
  scaled part by part (the scaled output divided by the scale is the unscaled output).
* ``controller.setpoint_mode`` of the region H-infinity law: eq. (9)-(12) with delta_eta in
  place of e_B, computed here independently from kinematics and dynamics (not control.py).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from odin_model import dynamics
from odin_model.kinematics import J, J_inv, J_inv_dot, pose_error
from odin_model.params import OdinParameters
from tests.fmi_helpers import DirectFmu

THRUST = [3.0, -2.0, 1.0, 4.0, 5.0, -1.0, 2.5, 0.7]   # every row of T: forces and moments
H = 0.05


def _plant(fmu_paths, **params):
    fmu = DirectFmu(fmu_paths["OdinPlant"])
    fmu.set(substeps=5, **params)
    return fmu


def _trajectory(fmu, steps, thrust, vc=(0.08, -0.05, 0.01), dist=(1.0, -0.5, 0.3, 0.4, -0.3, 0.2)):
    fmu.init()
    fmu.set_vector("thrust", thrust)
    fmu.set_vector("current_ned", vc)
    fmu.set_vector("disturbance", dist)
    out = []
    t = 0.0
    for k in range(steps):
        fmu.slave.doStep(t, H)
        t = (k + 1) * H
        out.append(np.concatenate([fmu.vector("eta", 6), fmu.vector("nu", 6)]))
    return np.array(out)


def test_locked_attitude_stays_at_eta0_under_moments(fmu_paths):
    eta0 = [1.5, 0.0, -1.2, 0.1, -0.05, 0.3]
    fmu = _plant(fmu_paths, attitude_locked=True)
    fmu.set_vector("eta0", eta0)
    rec = _trajectory(fmu, 200, THRUST)
    fmu.close()
    assert (rec[:, 3:6] == np.array(eta0[3:])).all()      # exactly, not approximately
    assert (rec[:, 9:12] == 0.0).all()
    assert np.abs(rec[-1, :3] - eta0[:3]).max() > 0.05    # and the vehicle does translate


def test_locked_translation_equals_the_free_model_without_moments(fmu_paths):
    # (b) of the module docstring: z_G = 0, thrust with zero K, M, N rows, moment-free
    # disturbance; the free model never rotates and must translate as the locked one (whose
    # plant has z_G = 0.05 and gets moments from thrust and disturbance).
    d_v = 0.31
    # N: d_h(f1 + f2 - f3 - f4) = 0, K: d_v(f5 - f7) = 0, M: d_v(f8 - f6) = 0; X = 5, Y = 1
    thrust = [4.0, -2.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0]
    dist = (1.0, -0.5, 0.3, 0.0, 0.0, 0.0)
    free = _plant(fmu_paths, z_G=0.0, d_h=0.31, d_v=d_v)
    a = _trajectory(free, 200, thrust, dist=dist)
    free.close()
    locked = _plant(fmu_paths, attitude_locked=True)
    b = _trajectory(locked, 200, thrust, dist=(1.0, -0.5, 0.3, 0.7, -0.4, 0.2))
    locked.close()
    # the free model never rotates: its moment rows cancel to rounding (1e-19 rad here)
    assert np.abs(a[:, 3:6]).max() < 1e-15 and np.abs(a[:, 9:12]).max() < 1e-15
    np.testing.assert_allclose(b[:, [0, 1, 2, 6, 7, 8]], a[:, [0, 1, 2, 6, 7, 8]], rtol=0, atol=1e-12)


def test_locked_plant_fmu_equals_the_matrix_form(fmu_paths):
    eta0 = np.array([1.5, 0.0, -1.2, 0.05, 0.1, -0.2])
    fmu = _plant(fmu_paths, attitude_locked=True)
    fmu.set_vector("eta0", eta0)
    vc, dist = np.array([0.1, 0.02, 0.0]), np.array([0.5, 0.2, -0.3, 1.0, 1.0, 1.0])
    rec = _trajectory(fmu, 100, THRUST, vc=vc, dist=dist)
    fmu.close()
    from odin_model.thrusters import saturate, thruster_matrix

    model = dynamics.PlantModel.from_params(OdinParameters(), attitude_locked=True)
    tau = thruster_matrix(0.31, 0.31) @ saturate(THRUST, 50.0)
    eta, nu = eta0.copy(), np.zeros(6)
    for k in range(100):
        for _ in range(5):  # substeps of 10 ms
            eta, nu = dynamics.rk4_step(eta, nu, H / 5, tau, model, vc, dist)
        np.testing.assert_allclose(np.concatenate([eta, nu]), rec[k], rtol=1e-12, atol=1e-13)


def test_locked_plant_refuses_an_initial_rotation(fmu_paths):
    fmu = _plant(fmu_paths, attitude_locked=True)
    fmu.set_vector("nu0", [0, 0, 0, 0.1, 0, 0])
    status = fmu.raw_init()
    fmu.close()
    assert status == 3  # fmi2Error: nu0[4..6] must be 0
    assert any("nu0[4..6] must be 0 with attitude_locked" in m for _, m in fmu.messages)


@pytest.mark.parametrize("force, moment", [(1.0, 0.0), (0.0, 1.0), (0.5, 0.25)])
def test_disturbance_scales_scale_one_realization_part_by_part(fmu_paths, force, moment):
    def series(**params):
        fmu = DirectFmu(fmu_paths["OceanCurrent"])
        fmu.set(seed=7, **params)
        fmu.init()
        rec = []
        for k in range(300):
            fmu.slave.doStep(k * 0.01, 0.01)
            rec.append(fmu.vector("disturbance", 6))
        fmu.close()
        return np.array(rec)

    ref = series()
    got = series(disturbance_force_scale=force, disturbance_moment_scale=moment)
    np.testing.assert_array_equal(got[:, :3], force * ref[:, :3])
    np.testing.assert_array_equal(got[:, 3:], moment * ref[:, 3:])
    assert (ref.std(axis=0) > 0.05).all()  # every component moves (stds 2 N, 0.5 N m by default)


def _hinf_point_tau(eta, nu, eta_d, eta_d_dot, eta_d_ddot, integral, g, nominal):
    """Eq. (9)-(11) with delta_eta in place of e_B, from the kinematics and dynamics only."""
    d = pose_error(eta, eta_d)
    d_dot = J(eta) @ nu - eta_d_dot
    w = eta_d_dot - g["alpha"] * d - g["beta"] * integral
    w_dot = eta_d_ddot - g["alpha"] * d_dot - g["beta"] * d
    v_r = J_inv(eta) @ w                                             # (9)
    v_r_dot = J_inv_dot(eta, nu) @ w + J_inv(eta) @ w_dot            # d/dt of (9)
    K_v = np.diag(np.asarray(g["K"]) + 1.0 / g["kappa"] ** 2)
    M = dynamics.mass_matrix(nominal)
    return (-K_v @ (nu - v_r) + M @ v_r_dot + dynamics.C(nu, nominal) @ v_r        # (10), (11)
            + dynamics.D(nu, nominal) @ v_r + dynamics.g_vec(eta, nominal))


def test_hinf_setpoint_mode_is_eq_11_with_the_point_error(fmu_paths):
    rng = np.random.default_rng(11)
    g = dict(alpha=0.8, beta=0.15, K=[150.0, 160.0, 170.0, 12.0, 13.0, 14.0], kappa=0.9)
    fmu = DirectFmu(fmu_paths["RegionHinfController"])
    fmu.set(setpoint_mode=True, alpha=g["alpha"], beta=g["beta"], kappa=g["kappa"], nominal_z_G=0.045)
    fmu.set_vector("K", g["K"])
    fmu.init()
    nominal = OdinParameters(z_G=0.045)
    integral = np.zeros(6)
    t = 0.0
    for k in range(5):
        eta = np.array([1.5, 0, -1.2, 0, 0, 0]) + rng.normal(0, [0.3, 0.3, 0.3, 0.2, 0.2, 0.5])
        nu = rng.normal(0, 0.2, 6)
        eta_d = np.array([1.5, 0, -1.2, 0, 0, 3.0])   # yaw near pi: the wrap matters
        eta_d_dot, eta_d_ddot = rng.normal(0, 0.1, 6), rng.normal(0, 0.05, 6)
        for name, v in (("eta", eta), ("nu", nu), ("eta_d", eta_d), ("eta_d_dot", eta_d_dot),
                        ("eta_d_ddot", eta_d_ddot)):
            fmu.set_vector(name, v)
        expected = _hinf_point_tau(eta, nu, eta_d, eta_d_dot, eta_d_ddot, integral, g, nominal)
        np.testing.assert_allclose(fmu.vector("tau", 6), expected, rtol=1e-11, atol=1e-9)
        np.testing.assert_allclose(fmu.vector("e_B", 6), pose_error(eta, eta_d), rtol=0, atol=1e-15)
        assert fmu.get("potential") == pytest.approx(50.0 * float(pose_error(eta, eta_d) @ pose_error(eta, eta_d)))
        fmu.slave.doStep(t, 0.1)                       # the integral takes this step's inputs
        integral = integral + 0.1 * pose_error(eta, eta_d)
        t += 0.1
        np.testing.assert_allclose(fmu.vector("e_B_integral", 6), integral, rtol=1e-13, atol=1e-15)
    fmu.close()
    assert math.isfinite(float(integral.sum()))
