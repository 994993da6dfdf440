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


def region(eta, nu, eta_d, eta_d_dot, s, kappa_r: float, k_p: float, setpoint: bool,
           att=None) -> Region:
    """f = sum s_i d_i^2 - kappa_r^2 (22), e_B = max(0, f) 2 s d (8) and e_B_dot; or, in
    set-point mode, e = delta_eta, e_dot = delta_eta_dot, P = k_p/2 |delta_eta|^2."""
    cphi, sphi, cth, sth, R = att or _attitude(eta)
    d = [eta[0] - eta_d[0], eta[1] - eta_d[1], eta[2] - eta_d[2],
         wrap(eta[3] - eta_d[3]), wrap(eta[4] - eta_d[4]), wrap(eta[5] - eta_d[5])]
    u, v, w, p, q, r = nu
    tth = sth / cth
    d_dot = [R[0] * u + R[1] * v + R[2] * w - eta_d_dot[0],
             R[3] * u + R[4] * v + R[5] * w - eta_d_dot[1],
             R[6] * u + R[7] * v + R[8] * w - eta_d_dot[2],
             p + sphi * tth * q + cphi * tth * r - eta_d_dot[3],
             cphi * q - sphi * r - eta_d_dot[4],
             sphi / cth * q + cphi / cth * r - eta_d_dot[5]]
    f = sum([si * di * di for si, di in zip(s, d)]) - kappa_r * kappa_r
    inside = f <= 0.0
    if setpoint:
        return Region(f, inside, d, d_dot, 0.5 * k_p * sum([x * x for x in d]))
    if inside:
        zero = [0.0] * 6
        return Region(f, True, zero, zero, 0.0)
    grad = [2.0 * si * di for si, di in zip(s, d)]
    f_dot = sum([g * x for g, x in zip(grad, d_dot)])
    two_f = f * 2.0
    e = [f * g for g in grad]
    e_dot = [f_dot * g + two_f * si * x for g, si, x in zip(grad, s, d_dot)]
    return Region(f, False, e, e_dot, 0.5 * k_p * (f * f))


def region_error(eta, eta_d, s, kappa_r: float) -> list[float]:
    """e_B of (8) alone (the integral of the H-infinity law needs only this)."""
    d = [eta[0] - eta_d[0], eta[1] - eta_d[1], eta[2] - eta_d[2],
         wrap(eta[3] - eta_d[3]), wrap(eta[4] - eta_d[4]), wrap(eta[5] - eta_d[5])]
    f = sum([si * di * di for si, di in zip(s, d)]) - kappa_r * kappa_r
    if f <= 0.0:
        return [0.0] * 6
    return [f * (2.0 * si * di) for si, di in zip(s, d)]


class LawResult(NamedTuple):
    """tau and its terms (lists of 6 floats), the region quantities, r (10) or s."""

    tau: list
    terms: tuple          # (feedback, inertia, coriolis, damping, restoring)
    region: Region
    r: list


def law(eta, nu, eta_d, eta_d_dot, eta_d_ddot, s, integral, *, alpha: float, beta: float,
        K_fb: Sequence[float], k_p: float, kappa_r: float, hinf: bool, setpoint: bool,
        nominal: NominalConstants, damping: bool, restoring: str, off_inside: bool) -> LawResult:
    """Either law on floats (the matrix forms are :func:`odin_model.control.region_hinf_control`
    and :func:`~odin_model.control.region_tracking_control`).

    ``hinf``: the region H-infinity law (9)-(11) with ``K_fb`` = diag of K_v = K + I/kappa^2
    and the integral; else the baseline with ``K_fb`` = K, ``beta`` unused, the integral
    zero, and the -J^T k_p e term. ``restoring`` is ``restoring_compensation`` (full,
    forces, none); ``off_inside``: tau = 0 while f <= 0 (the paper's text).
    """
    att = _attitude(eta)
    cphi, sphi, cth, sth, R = att
    reg = region(eta, nu, eta_d, eta_d_dot, s, kappa_r, k_p, setpoint and not hinf, att)
    e, e_dot = reg.e, reg.e_dot
    u, v, w, p, q, r = nu
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = R
    # w = eta_d_dot - alpha e - beta int e_B, w_dot = eta_d_ddot - alpha e_dot - beta e
    if hinf:
        wv = [a - alpha * b - beta * c for a, b, c in zip(eta_d_dot, e, integral)]
        wd = [a - alpha * b - beta * c for a, b, c in zip(eta_d_ddot, e_dot, e)]
    else:
        wv = [a - alpha * b for a, b in zip(eta_d_dot, e)]
        wd = [a - alpha * b for a, b in zip(eta_d_ddot, e_dot)]
    # v_r = J^-1 w: J1^T w1, J2^-1 w2 (Fossen 2.29)
    a0 = R00 * wv[0] + R10 * wv[1] + R20 * wv[2]
    a1 = R01 * wv[0] + R11 * wv[1] + R21 * wv[2]
    a2 = R02 * wv[0] + R12 * wv[1] + R22 * wv[2]
    vr = [a0, a1, a2,
          wv[3] - sth * wv[5],
          cphi * wv[4] + cth * sphi * wv[5],
          -sphi * wv[4] + cth * cphi * wv[5]]
    # v_r_dot = d/dt(J^-1) w + J^-1 w_dot
    tth = sth / cth
    phi_dot = p + sphi * tth * q + cphi * tth * r
    th_dot = cphi * q - sphi * r
    vrd = [
        -(q * a2 - r * a1) + (R00 * wd[0] + R10 * wd[1] + R20 * wd[2]),   # -S(nu2) J1^T w1
        -(r * a0 - p * a2) + (R01 * wd[0] + R11 * wd[1] + R21 * wd[2]),
        -(p * a1 - q * a0) + (R02 * wd[0] + R12 * wd[1] + R22 * wd[2]),
        -cth * th_dot * wv[5] + (wd[3] - sth * wd[5]),
        -sphi * phi_dot * wv[4] + (cth * cphi * phi_dot - sth * sphi * th_dot) * wv[5]
        + (cphi * wd[4] + cth * sphi * wd[5]),
        -cphi * phi_dot * wv[4] + (-cth * sphi * phi_dot - sth * cphi * th_dot) * wv[5]
        + (-sphi * wd[4] + cth * cphi * wd[5]),
    ]
    rr = [x - y for x, y in zip(nu, vr)]
    if reg.inside and off_inside:
        zero = [0.0] * 6
        return LawResult(zero, (zero, zero, zero, zero, zero), reg, rr)
    c = nominal
    # feedback: -K_v r (H-inf), -K s - J^T k_p e (baseline)
    if hinf:
        fb = [-k * x for k, x in zip(K_fb, rr)]
    else:
        ke = [k_p * x for x in e]
        jt = [R00 * ke[0] + R10 * ke[1] + R20 * ke[2],
              R01 * ke[0] + R11 * ke[1] + R21 * ke[2],
              R02 * ke[0] + R12 * ke[1] + R22 * ke[2],
              ke[3],
              sphi * tth * ke[3] + cphi * ke[4] + sphi / cth * ke[5],
              cphi * tth * ke[3] - sphi * ke[4] + cphi / cth * ke[5]]
        fb = [-k * x - y for k, x, y in zip(K_fb, rr, jt)]
    # M^ v_r_dot
    M00, M04, M11, M13, M22, M31, M33, M40, M44, M55 = c.M
    inertia = [M00 * vrd[0] + M04 * vrd[4], M11 * vrd[1] + M13 * vrd[3], M22 * vrd[2],
               M31 * vrd[1] + M33 * vrd[3], M40 * vrd[0] + M44 * vrd[4], M55 * vrd[5]]
    # C^(nu) v_r = C_RB(nu) v_r + C_A(nu) v_r (A.3)
    m, mz, zG, I, k = c.m, c.mz, c.z_G, c.inertia, c.k_a
    x0, x1, x2, x3, x4, x5 = vr
    coriolis = [
        mz * r * x3 + m * w * x4 - m * v * x5 + (k * w * x4 - k * v * x5),
        -m * w * x3 + mz * r * x4 + m * u * x5 + (-k * w * x3 + k * u * x5),
        m * (v - zG * p) * x3 - m * (u + zG * q) * x4 + (k * v * x3 - k * u * x4),
        -mz * r * x0 + m * w * x1 - m * (v - zG * p) * x2 + I * r * x4 - I * q * x5
        + (k * w * x1 - k * v * x2),
        -m * w * x0 - mz * r * x1 + m * (u + zG * q) * x2 - I * r * x3 + I * p * x5
        + (-k * w * x0 + k * u * x2),
        m * v * x0 - m * u * x1 + I * q * x3 - I * p * x4 + (k * v * x0 - k * u * x1),
    ]
    if damping:  # D^(nu) v_r
        dt, dr1, dr2 = c.d_t, c.d_r1, c.d_r2
        damp = [dt * abs(u) * x0, dt * abs(v) * x1, dt * abs(w) * x2, (dr1 * abs(p) + dr2) * x3,
                (dr1 * abs(q) + dr2) * x4, (dr1 * abs(r) + dr2) * x5]
    else:
        damp = [0.0] * 6
    # g^(eta) as compensated
    if restoring == "none":
        rest = [0.0] * 6
    else:
        wb = c.wb
        rest = [wb * sth, -wb * cth * sphi, -wb * cth * cphi, 0.0, 0.0, 0.0]
        if restoring == "full":
            rest[3] = c.zw * cth * sphi
            rest[4] = c.zw * sth
    tau = [a + b + cc + d + g for a, b, cc, d, g in zip(fb, inertia, coriolis, damp, rest)]
    return LawResult(tau, (fb, inertia, coriolis, damp, rest), reg, rr)


__all__ = ["Allocation", "LawResult", "NominalConstants", "RESTORING_COMPENSATION", "Region",
           "law", "region", "region_error", "wrap"]
