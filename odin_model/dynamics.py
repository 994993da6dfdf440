"""ODIN 6-DOF dynamics, appendix eqs. (A.1)-(A.3), with ocean current.

The plant integrated by the ``OdinPlant`` FMU is (docs/design.md section 2)::

    M nu_dot + C_RB(nu) nu + C_A(nu_r) nu_r + D(nu_r) nu_r + g(eta) = tau + tau_dist
    eta_dot  = J(eta_2) nu                                           (1)

with the relative velocity ``nu_r = nu - nu_c``, ``nu_c = [J1(eta_2)^T v_c; 0]``
for a current ``v_c`` given in NED (Fossen 2011, sec. 10.3), and
``M = M_RB + M_A``. The controllers reuse M, C and g as their nominal model.

Every function is pure: arrays in, arrays out, nothing mutated. Units: SI
(m, rad, m/s, rad/s, N, N m, kg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .kinematics import J1, J2
from .params import OdinParameters


def M_rb(p: OdinParameters) -> np.ndarray:
    """Rigid-body inertia matrix M_RB, eq. (A.2)."""
    m, mz, inertia = p.m, p.m * p.z_G, p.inertia
    return np.array(
        [
            [m, 0.0, 0.0, 0.0, mz, 0.0],
            [0.0, m, 0.0, -mz, 0.0, 0.0],
            [0.0, 0.0, m, 0.0, 0.0, 0.0],
            [0.0, -mz, 0.0, inertia, 0.0, 0.0],
            [mz, 0.0, 0.0, 0.0, inertia, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0, inertia],
        ]
    )


def M_a(p: OdinParameters) -> np.ndarray:
    """Added-mass matrix M_A = diag(X_u_dot, Y_v_dot, Z_w_dot, 0, 0, 0), eq. (A.3)."""
    a = p.added_mass
    return np.diag([a, a, a, 0.0, 0.0, 0.0])


def mass_matrix(p: OdinParameters) -> np.ndarray:
    """M = M_RB + M_A, the inertia matrix of (A.1); symmetric positive definite (Property 1)."""
    return M_rb(p) + M_a(p)


def C_rb(nu: np.ndarray, p: OdinParameters) -> np.ndarray:
    """Rigid-body Coriolis-centripetal matrix C_RB(nu), eq. (A.3), skew-symmetric."""
    u1, u2, u3, u4, u5, u6 = nu
    m, zG, inertia = p.m, p.z_G, p.inertia
    return np.array(
        [
            [0.0, 0.0, 0.0, m * zG * u6, m * u3, -m * u2],
            [0.0, 0.0, 0.0, -m * u3, m * zG * u6, m * u1],
            [0.0, 0.0, 0.0, m * (u2 - zG * u4), -m * (u1 + zG * u5), 0.0],
            [-m * zG * u6, m * u3, -m * (u2 - zG * u4), 0.0, inertia * u6, -inertia * u5],
            [-m * u3, -m * zG * u6, m * (u1 + zG * u5), -inertia * u6, 0.0, inertia * u4],
            [m * u2, -m * u1, 0.0, inertia * u5, -inertia * u4, 0.0],
        ]
    )


def C_a(nu: np.ndarray, p: OdinParameters) -> np.ndarray:
    """Added-mass Coriolis-centripetal matrix C_A(nu), eq. (A.3), skew-symmetric.

    The appendix prints the entries with the vehicle mass m (``added_mass_coriolis
    = "paper"``, the default). Fossen's added-mass form (2011, eq. 6.43) for
    M_A = diag(a, a, a, 0, 0, 0) has the same pattern with a = X_u_dot in place of
    m (``"fossen"``). docs/design.md section 2 and docs/model.md discuss the difference.
    """
    u1, u2, u3 = nu[0], nu[1], nu[2]
    k = p.m if p.added_mass_coriolis == "paper" else p.added_mass
    S = np.array([[0.0, k * u3, -k * u2], [-k * u3, 0.0, k * u1], [k * u2, -k * u1, 0.0]])
    out = np.zeros((6, 6))
    out[:3, 3:] = S
    out[3:, :3] = S
    return out


def C(nu: np.ndarray, p: OdinParameters) -> np.ndarray:
    """C(nu) = C_RB(nu) + C_A(nu), the Coriolis matrix of (A.1) and of (2) (Property 2)."""
    return C_rb(nu, p) + C_a(nu, p)


def D(nu: np.ndarray, p: OdinParameters) -> np.ndarray:
    """Hydrodynamic damping D(nu), eq. (A.3): diagonal and positive definite.

    The appendix's damping factors are negative and D carries minus signs, so
    ``D = diag(-d_t1 |u|, -d_t1 |v|, -d_t1 |w|, -d_r1 |p| - d_r2, ...)`` >= 0.
    """
    a = np.abs(np.asarray(nu, dtype=float))
    return np.diag(
        [
            -p.d_t1 * a[0],
            -p.d_t1 * a[1],
            -p.d_t1 * a[2],
            -p.d_r1 * a[3] - p.d_r2,
            -p.d_r1 * a[4] - p.d_r2,
            -p.d_r1 * a[5] - p.d_r2,
        ]
    )


def g_vec(eta: np.ndarray, p: OdinParameters) -> np.ndarray:
    """Restoring forces and moments g(eta), eq. (A.3).

    ``W - B = m g - (4/3) pi r^3 rho g``; the restoring moments come from z_G only
    (centre of buoyancy at the geometric centre).
    """
    phi, theta = eta[3], eta[4]
    wb = p.weight - p.buoyancy
    cth, sth = math.cos(theta), math.sin(theta)
    cphi, sphi = math.cos(phi), math.sin(phi)
    zw = p.z_G * p.weight
    return np.array(
        [wb * sth, -wb * cth * sphi, -wb * cth * cphi, zw * cth * sphi, zw * sth, 0.0]
    )


def C_rb_times(nu: np.ndarray, p: OdinParameters) -> np.ndarray:
    """C_RB(nu) nu of (A.3) without forming the matrix (the plant's hot path).

    Expanded from :func:`C_rb`; ``tests/test_dynamics.py`` checks the two agree.
    """
    u1, u2, u3, u4, u5, u6 = nu.tolist()
    m, mz = p.m, p.m * p.z_G
    return np.array([
        mz * u6 * u4 + m * (u3 * u5 - u2 * u6),
        mz * u6 * u5 + m * (u1 * u6 - u3 * u4),
        m * (u2 - p.z_G * u4) * u4 - m * (u1 + p.z_G * u5) * u5,
        mz * (u3 * u4 - u1 * u6),
        mz * (u3 * u5 - u2 * u6),
        0.0,
    ])


def C_a_times(nu: np.ndarray, p: OdinParameters) -> np.ndarray:
    """C_A(nu) nu of (A.3) without forming the matrix: ``k (nu_2 x nu_1)`` on the forces.

    k is m (paper) or X_u_dot (Fossen), as in :func:`C_a`; the moment rows vanish
    because M_A has no rotational added mass. Checked against :func:`C_a` in the tests.
    """
    a1, a2, a3, a4, a5, a6 = nu.tolist()
    k = p.m if p.added_mass_coriolis == "paper" else p.added_mass
    return np.array([k * (a3 * a5 - a2 * a6), k * (a1 * a6 - a3 * a4), k * (a2 * a4 - a1 * a5),
                     0.0, 0.0, 0.0])


def D_times(nu: np.ndarray, p: OdinParameters) -> np.ndarray:
    """D(nu) nu of (A.3) without forming the matrix (D is diagonal)."""
    u1, u2, u3, u4, u5, u6 = nu.tolist()
    dt, dr1, dr2 = -p.d_t1, -p.d_r1, -p.d_r2
    return np.array([
        dt * abs(u1) * u1, dt * abs(u2) * u2, dt * abs(u3) * u3,
        (dr1 * abs(u4) + dr2) * u4, (dr1 * abs(u5) + dr2) * u5, (dr1 * abs(u6) + dr2) * u6,
    ])


def current_body(eta: np.ndarray, v_c_ned: np.ndarray) -> np.ndarray:
    """nu_c = [J1(eta_2)^T v_c; 0]: the NED current expressed in the body frame."""
    out = np.zeros(6)
    out[:3] = J1(eta[3], eta[4], eta[5]).T @ np.asarray(v_c_ned, dtype=float)
    return out


@dataclass(frozen=True)
class PlantModel:
    """Constant matrices of the plant, computed once from the parameters.

    Attributes
    ----------
    params : OdinParameters
        The constants the model was built from.
    M : ndarray, shape (6, 6)
        M_RB + M_A.
    M_inv : ndarray, shape (6, 6)
        Its inverse (M is constant, so it is inverted once).
    restoring : bool
        If False, g(eta) is switched off (used by the energy tests).
    attitude_locked : bool
        If True, the attitude is held: eta_2 and nu_2 = 0 stay as they are and only the
        translation moves (:func:`plant_derivative`, the constrained model below).
    """

    params: OdinParameters
    M: np.ndarray
    M_inv: np.ndarray
    restoring: bool = True
    attitude_locked: bool = False

    @classmethod
    def from_params(cls, params: OdinParameters, restoring: bool = True,
                    attitude_locked: bool = False) -> "PlantModel":
        params.validate()
        M = mass_matrix(params)
        return cls(params=params, M=M, M_inv=np.linalg.inv(M), restoring=restoring,
                   attitude_locked=attitude_locked)


def plant_derivative(
    eta: np.ndarray,
    nu: np.ndarray,
    tau: np.ndarray,
    model: PlantModel,
    v_c_ned: np.ndarray | None = None,
    tau_dist: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """State derivative of the plant: (A.1) with current, and (1).

    Parameters
    ----------
    eta, nu : ndarray, shape (6,)
        Pose [m, rad] and body velocity [m/s, rad/s].
    tau : ndarray, shape (6,)
        Applied generalized thruster force [N, N m] (body frame).
    model : PlantModel
        Constant matrices and parameters.
    v_c_ned : ndarray, shape (3,), optional
        Ocean current velocity in NED [m/s]; zero if omitted.
    tau_dist : ndarray, shape (6,), optional
        Generalized disturbance force [N, N m] (body frame); zero if omitted.

    Returns
    -------
    eta_dot, nu_dot : ndarray, shape (6,)

    Notes
    -----
    With ``model.attitude_locked`` the vehicle is constrained to translate: nu_2 = 0 and
    eta_2 constant (a constrained 3-DOF model, docs/model.md). The constraint moment takes up
    the moment rows of (A.1), so nu_2_dot = 0 and the force rows read
    ``M_11 nu_1_dot = [tau + tau_dist - C_RB(nu) nu - C_A(nu_r) nu_r - D(nu_r) nu_r - g(eta)]_1``
    with M_11 = (m + X_u_dot) I the translational block of M (the coupling M_12 nu_2_dot
    vanishes with nu_2_dot); ``nu`` must have nu_2 = 0.
    """
    p = model.params
    nu = np.asarray(nu, dtype=float)
    R = J1(eta[3], eta[4], eta[5])
    if v_c_ned is None:
        nu_r = nu
    else:
        nu_r = nu.copy()
        nu_r[:3] -= R.T @ np.asarray(v_c_ned, dtype=float)  # nu_c = [J1^T v_c; 0]
    force = np.asarray(tau, dtype=float) - C_rb_times(nu, p) - C_a_times(nu_r, p) - D_times(nu_r, p)
    if model.restoring:
        force = force - g_vec(eta, p)
    if tau_dist is not None:
        force = force + tau_dist
    eta_dot = np.concatenate([R @ nu[:3], J2(eta[3], eta[4]) @ nu[3:]])  # eq. (1)
    if model.attitude_locked:
        if np.any(nu[3:] != 0.0):
            raise ValueError(f"an attitude-locked plant has nu_2 = 0, got {nu[3:]!r}")
        nu_dot = np.zeros(6)
        nu_dot[:3] = np.linalg.solve(model.M[:3, :3], force[:3])  # the constraint takes the moments
        return eta_dot, nu_dot
    return eta_dot, model.M_inv @ force


def rk4_step(
    eta: np.ndarray,
    nu: np.ndarray,
    dt: float,
    tau: np.ndarray,
    model: PlantModel,
    v_c_ned: np.ndarray | None = None,
    tau_dist: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One classical fourth-order Runge-Kutta step of :func:`plant_derivative`.

    The inputs are held constant over the step (zero-order hold, as in FMI
    co-simulation). Local error O(dt^5), global error O(dt^4).
    """

    def f(e, n):
        return plant_derivative(e, n, tau, model, v_c_ned, tau_dist)

    k1e, k1n = f(eta, nu)
    k2e, k2n = f(eta + 0.5 * dt * k1e, nu + 0.5 * dt * k1n)
    k3e, k3n = f(eta + 0.5 * dt * k2e, nu + 0.5 * dt * k2n)
    k4e, k4n = f(eta + dt * k3e, nu + dt * k3n)
    eta_new = eta + dt / 6.0 * (k1e + 2.0 * k2e + 2.0 * k3e + k4e)
    nu_new = nu + dt / 6.0 * (k1n + 2.0 * k2n + 2.0 * k3n + k4n)
    return eta_new, nu_new


def kinetic_energy(nu: np.ndarray, model: PlantModel) -> float:
    """Kinetic energy 1/2 nu^T M nu [J]."""
    nu = np.asarray(nu, dtype=float)
    return 0.5 * float(nu @ model.M @ nu)
