"""Region function, potential and region error: eqs. (3)-(8) and (22) of the paper.

The desired region is the ellipsoid (22) around the reference eta_d::

    f(delta_eta) = sum_i s_i (eta_i - eta_d,i)^2 - kappa_r^2  <= 0        (22), (3)

with the diagonal scaling ``s = diag(B)`` (eq. 4; the paper: B = I, kappa_r = 0.25)
and the three angle differences wrapped to [-pi, pi) (:func:`odin_model.kinematics.pose_error`).
From it (eqs. 5-8)::

    P      = k_p / 2 max(0, f)^2                                          (5), (6)
    df/deta = 2 s * delta_eta                 (elementwise; gradient of (22))
    e_B    = max(0, f) (df/deta)^T                                        (8)

so ``dP/deta = k_p e_B`` (7). Inside the region (f <= 0) the potential and the
region error are exactly zero.

The time derivative of e_B (needed by v_r_dot, eq. 12) is computed analytically::

    e_B_dot = 1[f > 0] f_dot (df/deta) + max(0, f) 2 s * delta_eta_dot
    f_dot   = (df/deta) . delta_eta_dot,   delta_eta_dot = J(eta) nu - eta_d_dot

The scaling B(t) is assumed constant over a communication step: the terms in
s_dot are neglected (they vanish for the paper's constant B = I). e_B is
continuous but not differentiable on the boundary f = 0: e_B_dot jumps there by
f_dot df/deta (one-sided derivatives; the value for f > 0 is used outside).

Units: the paper treats the region values as pure numbers (B = I mixes m and
rad in one sum); with s in 1/m^2 and 1/rad^2 f is dimensionless.
All functions are pure, arrays of shape (6,). The equations are written once, in
odin_model/symbolic/model.py (``region_quantities``); these functions evaluate the kernels
generated from them and give the results their numpy shape.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .kernels import generated as _g

#: The paper's region tolerance kappa_r of (22) (Section 4: "kappa_r is set to 0.25").
KAPPA_R = 0.25


def validate_scale(s: np.ndarray, name: str = "region_scale") -> np.ndarray:
    """Return ``s`` as a float array; ``ValueError`` naming ``name`` unless all s_i > 0.

    B = diag(s) must be nonsingular (eq. 4) and positive (so that (22) is an ellipsoid).
    """
    s = np.asarray(s, dtype=float)
    if s.shape != (6,):
        raise ValueError(f"{name} must have 6 elements, got shape {s.shape}")
    for i, v in enumerate(s):
        if not np.isfinite(v) or v <= 0.0:
            raise ValueError(
                f"{name}[{i + 1}] must be finite and > 0 (B = diag(s) nonsingular and "
                f"positive, eq. 4), got {float(v)!r}"
            )
    return s


def _floats(x) -> list[float]:
    return [float(v) for v in x]


def region_function(eta: np.ndarray, eta_d: np.ndarray, s: np.ndarray, kappa_r: float) -> float:
    """f = sum_i s_i delta_eta_i^2 - kappa_r^2, eq. (22); the region is f <= 0 (3)."""
    return float(_g.region_error(_floats(eta), _floats(eta_d), _floats(s), float(kappa_r))[0])


def region_gradient(eta: np.ndarray, eta_d: np.ndarray, s: np.ndarray) -> np.ndarray:
    """df/deta = 2 s * delta_eta (elementwise), the gradient of (22)."""
    z = [0.0] * 6
    return np.array(_g.region_state(_floats(eta), z, _floats(eta_d), z, _floats(s), 0.0)[13:19])


def potential(f: float, k_p: float) -> float:
    """P = k_p / 2 max(0, f)^2, eqs. (5)-(6)."""
    return 0.5 * k_p * max(0.0, f) ** 2


def region_error(eta: np.ndarray, eta_d: np.ndarray, s: np.ndarray, kappa_r: float) -> np.ndarray:
    """e_B = max(0, f) (df/deta)^T, eq. (8); exactly zero inside the region."""
    return np.array(_g.region_error(_floats(eta), _floats(eta_d), _floats(s), float(kappa_r))[1:])


def region_section(delta_eta: np.ndarray, s: np.ndarray, kappa_r: float,
                   axes: tuple[int, ...]) -> np.ndarray:
    """Semi-axes of the region (22) along ``axes``, the other errors as they are.

    The region is the ellipsoid sum_i s_i d_i^2 <= kappa_r^2 in the errors d = delta_eta.
    Holding the errors of every axis not in ``axes``, the errors along ``axes`` that keep
    the pose inside form an ellipse (or interval) with semi-axes sqrt(rho^2 / s_k),
    rho^2 = max(0, kappa_r^2 - sum_{i not in axes} s_i d_i^2): the region as it applies
    at that instant (rho = 0: no error along ``axes`` brings the pose inside). With zero
    errors elsewhere it is the region's own cut, kappa_r / sqrt(s_k).

    Parameters
    ----------
    delta_eta, s : ndarray, shape (6,) or (n, 6)
        Pose errors (angles wrapped) and the diagonal of B, one row per instant.
    kappa_r : float
    axes : tuple of int
        0-based axes of the section (e.g. (0, 1): the horizontal plane; (2,): depth).

    Returns
    -------
    ndarray, shape (len(axes),) or (n, len(axes))
    """
    d = np.asarray(delta_eta, dtype=float)
    s = np.broadcast_to(np.asarray(s, dtype=float), d.shape)
    others = [i for i in range(d.shape[-1]) if i not in axes]
    rest = np.sum(s[..., others] * d[..., others] ** 2, axis=-1)
    rho2 = np.maximum(0.0, kappa_r * kappa_r - rest)
    return np.sqrt(rho2[..., None] / s[..., list(axes)])


class RegionState(NamedTuple):
    """Everything the control laws need from the region at one instant.

    Attributes
    ----------
    delta_eta : ndarray (6,)
        eta - eta_d, angles wrapped [m, rad].
    delta_eta_dot : ndarray (6,)
        J(eta) nu - eta_d_dot [m/s, rad/s].
    f : float
        Region function (22).
    inside : bool
        f <= 0 (3).
    grad : ndarray (6,)
        df/deta = 2 s * delta_eta.
    e_B : ndarray (6,)
        Region error (8).
    e_B_dot : ndarray (6,)
        Its time derivative (s_dot neglected, see the module docstring).
    """

    delta_eta: np.ndarray
    delta_eta_dot: np.ndarray
    f: float
    inside: bool
    grad: np.ndarray
    e_B: np.ndarray
    e_B_dot: np.ndarray


def region_state(
    eta: np.ndarray,
    nu: np.ndarray,
    eta_d: np.ndarray,
    eta_d_dot: np.ndarray,
    s: np.ndarray,
    kappa_r: float,
) -> RegionState:
    """Evaluate (22), its gradient, e_B (8) and e_B_dot at one instant (the kernel
    ``region_state``: ``e_B_dot = 1[f > 0] f_dot grad + max(0, f) 2 s * delta_eta_dot``
    with ``f_dot = grad . delta_eta_dot`` and ``delta_eta_dot = J(eta) nu - eta_d_dot``; B
    constant over the step: s_dot neglected)."""
    q = _g.region_state(_floats(eta), _floats(nu), _floats(eta_d), _floats(eta_d_dot), _floats(s),
                        float(kappa_r))
    f = float(q[12])
    return RegionState(np.array(q[:6]), np.array(q[6:12]), f, f <= 0.0, np.array(q[13:19]),
                       np.array(q[19:25]), np.array(q[25:31]))
