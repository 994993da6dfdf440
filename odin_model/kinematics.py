"""Kinematics of a 6-DOF vehicle: eq. (1) of the paper (Fossen 1994, ch. 2).

eta = [x, y, z, phi, theta, psi] (NED position, ZYX Euler angles) and
nu = [u, v, w, p, q, r] (body-frame velocities) are related by
``eta_dot = J(eta_2) nu`` with ``J = blockdiag(J1(eta_2), J2(eta_2))``.

All functions are pure; angles in rad, arrays of shape (3,), (6,), (3, 3) or (6, 6).
"""

from __future__ import annotations

import math

import numpy as np

#: |cos(theta)| below this is treated as the Euler-angle singularity (theta = +-90 deg).
GIMBAL_LOCK_COS = 1e-6


def J1(phi: float, theta: float, psi: float) -> np.ndarray:
    """Rotation body -> NED, J1 = Rz(psi) Ry(theta) Rx(phi), eq. (1) (Fossen 2011, eq. 2.18)."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    return np.array(
        [
            [cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth],
            [spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi],
            [-sth, cth * sphi, cth * cphi],
        ]
    )


def _check_gimbal(theta: float) -> float:
    cth = math.cos(theta)
    if abs(cth) < GIMBAL_LOCK_COS:
        raise ValueError(
            f"J2 is singular at theta = {float(theta)!r} rad (|cos(theta)| < {GIMBAL_LOCK_COS})"
        )
    return cth


def J2(phi: float, theta: float) -> np.ndarray:
    """Euler-angle rates from body rates, eta2_dot = J2 nu2, eq. (1) (Fossen 2011, eq. 2.28)."""
    cth = _check_gimbal(theta)
    cphi, sphi = math.cos(phi), math.sin(phi)
    tth = math.sin(theta) / cth
    return np.array(
        [
            [1.0, sphi * tth, cphi * tth],
            [0.0, cphi, -sphi],
            [0.0, sphi / cth, cphi / cth],
        ]
    )


def J2_inv(phi: float, theta: float) -> np.ndarray:
    """Inverse of J2: nu2 = J2^-1 eta2_dot (Fossen 2011, eq. 2.29); defined for all angles."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    return np.array(
        [
            [1.0, 0.0, -sth],
            [0.0, cphi, cth * sphi],
            [0.0, -sphi, cth * cphi],
        ]
    )


def J(eta: np.ndarray) -> np.ndarray:
    """Full 6x6 transformation of eq. (1): eta_dot = J(eta_2) nu."""
    phi, theta, psi = eta[3], eta[4], eta[5]
    out = np.zeros((6, 6))
    out[:3, :3] = J1(phi, theta, psi)
    out[3:, 3:] = J2(phi, theta)
    return out


def J_inv(eta: np.ndarray) -> np.ndarray:
    """Inverse of J: ``blockdiag(J1^T, J2^-1)`` (J1 is orthogonal), used in eqs. (9), (10)."""
    phi, theta, psi = eta[3], eta[4], eta[5]
    _check_gimbal(theta)
    out = np.zeros((6, 6))
    out[:3, :3] = J1(phi, theta, psi).T
    out[3:, 3:] = J2_inv(phi, theta)
    return out


def skew(a: np.ndarray) -> np.ndarray:
    """Cross-product matrix S(a), S(a) b = a x b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def J_inv_dot(eta: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """Time derivative of J^-1(eta_2) along the motion, the j^-1 term of eq. (12).

    d/dt J1^T = -S(nu_2) J1^T (since J1_dot = J1 S(nu_2)), and d/dt J2^-1 follows
    from the partial derivatives of J2^-1 in phi and theta with
    [phi_dot, theta_dot] from eta2_dot = J2 nu_2.
    """
    phi, theta, psi = eta[3], eta[4], eta[5]
    eta2_dot = J2(phi, theta) @ nu[3:]
    phi_dot, theta_dot = eta2_dot[0], eta2_dot[1]
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    d_phi = np.array([[0.0, 0.0, 0.0], [0.0, -sphi, cth * cphi], [0.0, -cphi, -cth * sphi]])
    d_theta = np.array([[0.0, 0.0, -cth], [0.0, 0.0, -sth * sphi], [0.0, 0.0, -sth * cphi]])
    out = np.zeros((6, 6))
    out[:3, :3] = -skew(nu[3:]) @ J1(phi, theta, psi).T
    out[3:, 3:] = d_phi * phi_dot + d_theta * theta_dot
    return out


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


def pose_error(eta: np.ndarray, eta_d: np.ndarray) -> np.ndarray:
    """delta_eta = eta - eta_d with the three angle differences wrapped to [-pi, pi)."""
    d = np.asarray(eta, dtype=float) - np.asarray(eta_d, dtype=float)
    d[3:] = wrap_angle(d[3:])
    return d
