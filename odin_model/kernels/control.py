"""The region function, e_B and both control laws on Python floats (the controllers' hot path).

The same equations as :func:`odin_model.region.region_state`,
:func:`odin_model.control.region_hinf_control` and
:func:`odin_model.control.region_tracking_control`, written out; the nominal model's
constants come from its :class:`~odin_model.dynamics.PlantModel` (its ``M`` and
parameters), the allocation's from :func:`~odin_model.thrusters.weighted_pinv`.
:func:`law` returns the terms of tau separately, in the order
:data:`odin_model.control.TAU_TERMS`; tau is their sum in that order, exactly.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

from ..control import RESTORING_COMPENSATION
from ..dynamics import PlantModel
from ..kinematics import GIMBAL_LOCK_COS
from ..thrusters import allocate

_PI, _TWO_PI = math.pi, 2.0 * math.pi


def wrap(a: float) -> float:
    """An angle wrapped to [-pi, pi), as :func:`odin_model.kinematics.wrap_angle`."""
    return (a + _PI) % _TWO_PI - _PI


class NominalConstants(NamedTuple):
    """Constants of the model terms of (11), as floats (from the nominal PlantModel)."""

    M: tuple            # the ten nonzero entries of M^ (pattern of (A.2))
    m: float
    mz: float
    z_G: float
    inertia: float
    k_a: float
    d_t: float
    d_r1: float
    d_r2: float
    wb: float
    zw: float

    @classmethod
    def from_model(cls, model: PlantModel) -> "NominalConstants":
        p, M = model.params, model.M
        return cls(
            M=(float(M[0, 0]), float(M[0, 4]), float(M[1, 1]), float(M[1, 3]), float(M[2, 2]),
               float(M[3, 1]), float(M[3, 3]), float(M[4, 0]), float(M[4, 4]), float(M[5, 5])),
            m=float(p.m), mz=float(p.m * p.z_G), z_G=float(p.z_G), inertia=float(p.inertia),
            k_a=float(p.m if p.added_mass_coriolis == "paper" else p.added_mass),
            d_t=float(-p.d_t1), d_r1=float(-p.d_r1), d_r2=float(-p.d_r2),
            wb=float(p.weight - p.buoyancy), zw=float(p.z_G * p.weight),
        )


class Allocation:
    """thrust = T_W^+ tau when no thruster saturates, else the redistribution (numpy)."""

    def __init__(self, T: np.ndarray, pinv: np.ndarray, max_thrust: float,
                 weights: np.ndarray | None = None):
        self.T, self.pinv, self.max_thrust, self.weights = T, pinv, float(max_thrust), weights
        rows = []
        for row in pinv:
            terms = [(j, float(c)) for j, c in enumerate(row) if c != 0.0]
            if len(terms) > 3:
                rows = None
                break
            while len(terms) < 3:
                terms.append((0, 0.0))
            rows.append(tuple(x for term in terms for x in term))
        self._rows = rows

    def __call__(self, tau: Sequence[float]) -> list[float]:
        mt = self.max_thrust
        if self._rows is not None:
            thrust = [c0 * tau[j0] + c1 * tau[j1] + c2 * tau[j2]
                      for j0, c0, j1, c1, j2, c2 in self._rows]
        else:  # pragma: no cover - not with the thruster matrix of docs/design.md
            thrust = (self.pinv @ np.asarray(tau, dtype=float)).tolist()
        if max(thrust) <= mt and min(thrust) >= -mt:
            return thrust
        return allocate(np.asarray(tau, dtype=float), self.T, mt, self.weights, self.pinv).tolist()


class Region(NamedTuple):
    """f (22), whether inside (3), the error e and its derivative (e_B of (8), or delta_eta)."""

    f: float
    inside: bool
    e: list
    e_dot: list
    P: float


def _attitude(eta):
    phi, th, psi = eta[3], eta[4], eta[5]
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(th), math.sin(th)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    if abs(cth) < GIMBAL_LOCK_COS:
        raise ValueError(f"J2 is singular at theta = {th!r} rad (|cos(theta)| < {GIMBAL_LOCK_COS})")
    R = (cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth,
         spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi,
         -sth, cth * sphi, cth * cphi)
    return cphi, sphi, cth, sth, R


def _pose_error(eta, eta_d):
    """delta_eta with the angle differences wrapped to [-pi, pi) (6 floats)."""
    return (eta[0] - eta_d[0], eta[1] - eta_d[1], eta[2] - eta_d[2],
            (eta[3] - eta_d[3] + _PI) % _TWO_PI - _PI,
            (eta[4] - eta_d[4] + _PI) % _TWO_PI - _PI,
            (eta[5] - eta_d[5] + _PI) % _TWO_PI - _PI)


def region(eta, nu, eta_d, eta_d_dot, s, kappa_r: float, k_p: float, setpoint: bool,
           att=None) -> Region:
    """f = sum s_i d_i^2 - kappa_r^2 (22), e_B = max(0, f) 2 s d (8) and e_B_dot; or, in
    set-point mode, e = delta_eta, e_dot = delta_eta_dot, P = k_p/2 |delta_eta|^2."""
    cphi, sphi, cth, sth, R = att or _attitude(eta)
    d0, d1, d2, d3, d4, d5 = _pose_error(eta, eta_d)
    u, v, w, p, q, r = nu
    tth = sth / cth
    dd0 = R[0] * u + R[1] * v + R[2] * w - eta_d_dot[0]
    dd1 = R[3] * u + R[4] * v + R[5] * w - eta_d_dot[1]
    dd2 = R[6] * u + R[7] * v + R[8] * w - eta_d_dot[2]
    dd3 = p + sphi * tth * q + cphi * tth * r - eta_d_dot[3]
    dd4 = cphi * q - sphi * r - eta_d_dot[4]
    dd5 = sphi / cth * q + cphi / cth * r - eta_d_dot[5]
    s0, s1, s2, s3, s4, s5 = s
    f = (s0 * d0 * d0 + s1 * d1 * d1 + s2 * d2 * d2 + s3 * d3 * d3 + s4 * d4 * d4
         + s5 * d5 * d5) - kappa_r * kappa_r
    inside = f <= 0.0
    if setpoint:
        P = 0.5 * k_p * (d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3 + d4 * d4 + d5 * d5)
        return Region(f, inside, [d0, d1, d2, d3, d4, d5], [dd0, dd1, dd2, dd3, dd4, dd5], P)
    if inside:
        zero = [0.0] * 6
        return Region(f, True, zero, zero, 0.0)
    g0, g1, g2, g3, g4, g5 = 2.0 * s0 * d0, 2.0 * s1 * d1, 2.0 * s2 * d2, 2.0 * s3 * d3, \
        2.0 * s4 * d4, 2.0 * s5 * d5
    f_dot = g0 * dd0 + g1 * dd1 + g2 * dd2 + g3 * dd3 + g4 * dd4 + g5 * dd5
    tf = f * 2.0
    return Region(f, False, [f * g0, f * g1, f * g2, f * g3, f * g4, f * g5],
                  [f_dot * g0 + tf * s0 * dd0, f_dot * g1 + tf * s1 * dd1,
                   f_dot * g2 + tf * s2 * dd2, f_dot * g3 + tf * s3 * dd3,
                   f_dot * g4 + tf * s4 * dd4, f_dot * g5 + tf * s5 * dd5],
                  0.5 * k_p * (f * f))


def pose_error(eta, eta_d) -> list[float]:
    """delta_eta, angle differences wrapped (the set-point laws' error; 6 floats)."""
    return list(_pose_error(eta, eta_d))


def region_error(eta, eta_d, s, kappa_r: float) -> list[float]:
    """e_B of (8) alone (the integral of the H-infinity law needs only this)."""
    d0, d1, d2, d3, d4, d5 = _pose_error(eta, eta_d)
    s0, s1, s2, s3, s4, s5 = s
    f = (s0 * d0 * d0 + s1 * d1 * d1 + s2 * d2 * d2 + s3 * d3 * d3 + s4 * d4 * d4
         + s5 * d5 * d5) - kappa_r * kappa_r
    if f <= 0.0:
        return [0.0] * 6
    return [f * (2.0 * s0 * d0), f * (2.0 * s1 * d1), f * (2.0 * s2 * d2), f * (2.0 * s3 * d3),
            f * (2.0 * s4 * d4), f * (2.0 * s5 * d5)]


class LawResult(NamedTuple):
    """tau and its terms (lists of 6 floats), the region quantities, r (10) or s."""

    tau: list
    terms: tuple          # (feedback, inertia, coriolis, damping, restoring)
    region: Region
    r: list


_ZERO6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class LawConfig(NamedTuple):
    """The settings of :func:`law` (fixed for a run: built once from the parameters).

    ``hinf``: the region H-infinity law (9)-(11) with ``K_fb`` = diag of K_v = K + I/kappa^2
    and the integral; else the baseline with ``K_fb`` = K, ``beta`` unused, the integral
    zero, and the -J^T k_p e term. ``setpoint``: either law on the plain pose error
    delta_eta instead of e_B (the integral is then that of delta_eta). ``restoring`` is
    ``restoring_compensation`` (full, forces, none); ``off_inside``: tau = 0 while f <= 0
    (the paper's text); ``damping``: the nominal damping D^(nu) v_r is compensated.
    """

    alpha: float
    beta: float
    K_fb: Sequence[float]
    k_p: float
    kappa_r: float
    hinf: bool
    setpoint: bool
    nominal: NominalConstants
    damping: bool
    restoring: str
    off_inside: bool


def law(eta, nu, eta_d, eta_d_dot, eta_d_ddot, s, integral, config: LawConfig) -> LawResult:
    """Either law on floats (the matrix forms are :func:`odin_model.control.region_hinf_control`
    and :func:`~odin_model.control.region_tracking_control`), with the settings ``config``
    (:class:`LawConfig`). Written out element by element (list comprehensions cost twice
    as much here).
    """
    alpha, beta, K_fb, k_p, kappa_r, hinf, setpoint, nominal, damping, restoring, off_inside = config
    att = _attitude(eta)
    cphi, sphi, cth, sth, R = att
    reg = region(eta, nu, eta_d, eta_d_dot, s, kappa_r, k_p, setpoint, att)
    e0, e1, e2, e3, e4, e5 = reg.e
    ed0, ed1, ed2, ed3, ed4, ed5 = reg.e_dot
    u, v, w, p, q, r = nu
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = R
    # w = eta_d_dot - alpha e - beta int e_B, w_dot = eta_d_ddot - alpha e_dot - beta e
    a0, a1, a2, a3, a4, a5 = eta_d_dot
    b0, b1, b2, b3, b4, b5 = eta_d_ddot
    if hinf:
        i0, i1, i2, i3, i4, i5 = integral
        w0, w1, w2 = a0 - alpha * e0 - beta * i0, a1 - alpha * e1 - beta * i1, a2 - alpha * e2 - beta * i2
        w3, w4, w5 = a3 - alpha * e3 - beta * i3, a4 - alpha * e4 - beta * i4, a5 - alpha * e5 - beta * i5
        z0, z1, z2 = b0 - alpha * ed0 - beta * e0, b1 - alpha * ed1 - beta * e1, b2 - alpha * ed2 - beta * e2
        z3, z4, z5 = b3 - alpha * ed3 - beta * e3, b4 - alpha * ed4 - beta * e4, b5 - alpha * ed5 - beta * e5
    else:
        w0, w1, w2, w3, w4, w5 = a0 - alpha * e0, a1 - alpha * e1, a2 - alpha * e2, \
            a3 - alpha * e3, a4 - alpha * e4, a5 - alpha * e5
        z0, z1, z2, z3, z4, z5 = b0 - alpha * ed0, b1 - alpha * ed1, b2 - alpha * ed2, \
            b3 - alpha * ed3, b4 - alpha * ed4, b5 - alpha * ed5
    # v_r = J^-1 w: J1^T w1, J2^-1 w2 (Fossen 2.29)
    x0 = R00 * w0 + R10 * w1 + R20 * w2
    x1 = R01 * w0 + R11 * w1 + R21 * w2
    x2 = R02 * w0 + R12 * w1 + R22 * w2
    x3 = w3 - sth * w5
    x4 = cphi * w4 + cth * sphi * w5
    x5 = -sphi * w4 + cth * cphi * w5
    # v_r_dot = d/dt(J^-1) w + J^-1 w_dot; d/dt J1^T = -S(nu2) J1^T
    tth = sth / cth
    phi_dot = p + sphi * tth * q + cphi * tth * r
    th_dot = cphi * q - sphi * r
    y0 = -(q * x2 - r * x1) + (R00 * z0 + R10 * z1 + R20 * z2)
    y1 = -(r * x0 - p * x2) + (R01 * z0 + R11 * z1 + R21 * z2)
    y2 = -(p * x1 - q * x0) + (R02 * z0 + R12 * z1 + R22 * z2)
    y3 = -cth * th_dot * w5 + (z3 - sth * z5)
    y4 = (-sphi * phi_dot * w4 + (cth * cphi * phi_dot - sth * sphi * th_dot) * w5
          + (cphi * z4 + cth * sphi * z5))
    y5 = (-cphi * phi_dot * w4 + (-cth * sphi * phi_dot - sth * cphi * th_dot) * w5
          + (-sphi * z4 + cth * cphi * z5))
    rr = [u - x0, v - x1, w - x2, p - x3, q - x4, r - x5]
    if reg.inside and off_inside:
        zero = [0.0] * 6
        return LawResult(zero, (zero, zero, zero, zero, zero), reg, rr)
    M, m, mz, zG, I, k, dt, dr1, dr2, wb, zw = nominal
    k0, k1, k2, k3, k4, k5 = K_fb
    r0, r1, r2, r3, r4, r5 = rr
    if hinf:  # -K_v r
        f0, f1, f2, f3, f4, f5 = -k0 * r0, -k1 * r1, -k2 * r2, -k3 * r3, -k4 * r4, -k5 * r5
    else:  # -K s - J^T k_p e
        q0, q1, q2, q3, q4, q5 = k_p * e0, k_p * e1, k_p * e2, k_p * e3, k_p * e4, k_p * e5
        f0 = -k0 * r0 - (R00 * q0 + R10 * q1 + R20 * q2)
        f1 = -k1 * r1 - (R01 * q0 + R11 * q1 + R21 * q2)
        f2 = -k2 * r2 - (R02 * q0 + R12 * q1 + R22 * q2)
        f3 = -k3 * r3 - q3
        f4 = -k4 * r4 - (sphi * tth * q3 + cphi * q4 + sphi / cth * q5)
        f5 = -k5 * r5 - (cphi * tth * q3 - sphi * q4 + cphi / cth * q5)
    # M^ v_r_dot
    M00, M04, M11, M13, M22, M31, M33, M40, M44, M55 = M
    n0, n1, n2 = M00 * y0 + M04 * y4, M11 * y1 + M13 * y3, M22 * y2
    n3, n4, n5 = M31 * y1 + M33 * y3, M40 * y0 + M44 * y4, M55 * y5
    # C^(nu) v_r = C_RB(nu) v_r + C_A(nu) v_r (A.3)
    c0 = mz * r * x3 + m * w * x4 - m * v * x5 + (k * w * x4 - k * v * x5)
    c1 = -m * w * x3 + mz * r * x4 + m * u * x5 + (-k * w * x3 + k * u * x5)
    c2 = m * (v - zG * p) * x3 - m * (u + zG * q) * x4 + (k * v * x3 - k * u * x4)
    c3 = (-mz * r * x0 + m * w * x1 - m * (v - zG * p) * x2 + I * r * x4 - I * q * x5
          + (k * w * x1 - k * v * x2))
    c4 = (-m * w * x0 - mz * r * x1 + m * (u + zG * q) * x2 - I * r * x3 + I * p * x5
          + (-k * w * x0 + k * u * x2))
    c5 = m * v * x0 - m * u * x1 + I * q * x3 - I * p * x4 + (k * v * x0 - k * u * x1)
    if damping:  # D^(nu) v_r
        d0, d1, d2 = dt * abs(u) * x0, dt * abs(v) * x1, dt * abs(w) * x2
        d3, d4, d5 = (dr1 * abs(p) + dr2) * x3, (dr1 * abs(q) + dr2) * x4, (dr1 * abs(r) + dr2) * x5
    else:
        d0 = d1 = d2 = d3 = d4 = d5 = 0.0
    # g^(eta) as compensated
    g0 = g1 = g2 = g3 = g4 = g5 = 0.0
    if restoring != "none":
        g0, g1, g2 = wb * sth, -wb * cth * sphi, -wb * cth * cphi
        if restoring == "full":
            g3, g4 = zw * cth * sphi, zw * sth
    tau = [f0 + n0 + c0 + d0 + g0, f1 + n1 + c1 + d1 + g1, f2 + n2 + c2 + d2 + g2,
           f3 + n3 + c3 + d3 + g3, f4 + n4 + c4 + d4 + g4, f5 + n5 + c5 + d5 + g5]
    return LawResult(tau, ([f0, f1, f2, f3, f4, f5], [n0, n1, n2, n3, n4, n5],
                           [c0, c1, c2, c3, c4, c5], [d0, d1, d2, d3, d4, d5],
                           [g0, g1, g2, g3, g4, g5]), reg, rr)


__all__ = ["Allocation", "LawConfig", "LawResult", "NominalConstants", "RESTORING_COMPENSATION",
           "Region", "law", "pose_error", "region", "region_error", "wrap"]
