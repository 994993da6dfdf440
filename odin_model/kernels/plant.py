"""The plant's derivative and RK4 step on Python floats (the OdinPlant FMU's hot path).

The same equations as :func:`odin_model.dynamics.plant_derivative` and
:func:`odin_model.dynamics.rk4_step`, written out::

    M nu_dot = tau + tau_dist - C_RB(nu) nu - C_A(nu_r) nu_r - D(nu_r) nu_r - g(eta)   (A.1)
    eta_dot  = J(eta_2) nu                                                           (1)

with nu_r = nu - [J1^T v_c; 0]. M^-1 is the plant model's own inverse (``PlantModel.M_inv``),
applied through its nonzero entries: M couples surge with pitch and sway with roll (z_G),
so M^-1 has the same pattern; :class:`PlantConstants` checks it.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

from ..dynamics import PlantModel
from ..kinematics import GIMBAL_LOCK_COS

#: Nonzero pattern of M and M^-1 (0-based): (u, q), (v, p) coupled through m z_G.
_M_PATTERN = {(0, 0), (0, 4), (1, 1), (1, 3), (2, 2), (3, 1), (3, 3), (4, 0), (4, 4), (5, 5)}


class PlantConstants(NamedTuple):
    """The constants of the plant's derivative, as floats (from a :class:`PlantModel`)."""

    m: float
    mz: float          # m z_G
    z_G: float
    k_a: float         # the coefficient of C_A: m (paper) or X_u_dot (Fossen)
    d_t: float         # -d_t1 >= 0
    d_r1: float        # -d_r1 >= 0
    d_r2: float        # -d_r2 >= 0
    wb: float          # W - B
    zw: float          # z_G W
    restoring: bool
    Mi: tuple          # the ten nonzero entries of M^-1, in the order of _M_PATTERN_ORDER

    @classmethod
    def from_model(cls, model: PlantModel) -> "PlantConstants":
        p = model.params
        Mi = model.M_inv
        nonzero = {(i, j) for i in range(6) for j in range(6) if Mi[i, j] != 0.0}
        if not nonzero <= _M_PATTERN:
            raise ValueError(f"M^-1 has entries outside the pattern of (A.2): {sorted(nonzero - _M_PATTERN)}")
        return cls(
            m=float(p.m), mz=float(p.m * p.z_G), z_G=float(p.z_G),
            k_a=float(p.m if p.added_mass_coriolis == "paper" else p.added_mass),
            d_t=float(-p.d_t1), d_r1=float(-p.d_r1), d_r2=float(-p.d_r2),
            wb=float(p.weight - p.buoyancy), zw=float(p.z_G * p.weight),
            restoring=bool(model.restoring),
            Mi=tuple(float(Mi[i, j]) for i, j in _M_PATTERN_ORDER),
        )


_M_PATTERN_ORDER = ((0, 0), (0, 4), (1, 1), (1, 3), (2, 2), (3, 1), (3, 3), (4, 0), (4, 4), (5, 5))


def _rates(phi, th, psi, u, v, w, p, q, r, x0, x1, x2, x3, x4, x5, vcx, vcy, vcz,
           c: PlantConstants) -> tuple:
    """d/dt [eta, nu] at the attitude and velocity given, with ``x`` = tau + tau_dist and
    ``vc`` the current in NED (scalars: the RK4 stages call this four times a step)."""
    m, mz, zG, k, dt, dr1, dr2, wb, zw, restoring, Mi = c
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(th), math.sin(th)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    if abs(cth) < GIMBAL_LOCK_COS:
        raise ValueError(f"J2 is singular at theta = {th!r} rad (|cos(theta)| < {GIMBAL_LOCK_COS})")
    # J1 = Rz Ry Rx, Fossen (2.18)
    R00, R01, R02 = cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth
    R10, R11, R12 = spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi
    R20, R21, R22 = -sth, cth * sphi, cth * cphi
    # nu_r = nu - [J1^T v_c; 0]
    ur = u - (R00 * vcx + R10 * vcy + R20 * vcz)
    vr = v - (R01 * vcx + R11 * vcy + R21 * vcz)
    wr = w - (R02 * vcx + R12 * vcy + R22 * vcz)
    # tau + tau_dist - C_RB(nu) nu - C_A(nu_r) nu_r - D(nu_r) nu_r (A.3)
    f0 = x0 - (mz * r * p + m * (w * q - v * r)) - k * (wr * q - vr * r) - dt * abs(ur) * ur
    f1 = x1 - (mz * r * q + m * (u * r - w * p)) - k * (ur * r - wr * p) - dt * abs(vr) * vr
    f2 = (x2 - (m * (v - zG * p) * p - m * (u + zG * q) * q) - k * (vr * p - ur * q)
          - dt * abs(wr) * wr)
    f3 = x3 - mz * (w * p - u * r) - (dr1 * abs(p) + dr2) * p
    f4 = x4 - mz * (w * q - v * r) - (dr1 * abs(q) + dr2) * q
    f5 = x5 - (dr1 * abs(r) + dr2) * r
    if restoring:  # - g(eta) (A.3)
        f0 -= wb * sth
        f1 += wb * cth * sphi
        f2 += wb * cth * cphi
        f3 -= zw * cth * sphi
        f4 -= zw * sth
    M00, M04, M11, M13, M22, M31, M33, M40, M44, M55 = Mi
    tth = sth / cth
    return (
        R00 * u + R01 * v + R02 * w,
        R10 * u + R11 * v + R12 * w,
        R20 * u + R21 * v + R22 * w,
        p + sphi * tth * q + cphi * tth * r,          # J2 (Fossen 2.28)
        cphi * q - sphi * r,
        sphi / cth * q + cphi / cth * r,
        M00 * f0 + M04 * f4,
        M11 * f1 + M13 * f3,
        M22 * f2,
        M31 * f1 + M33 * f3,
        M40 * f0 + M44 * f4,
        M55 * f5,
    )


def derivative(s: Sequence[float], tau: Sequence[float], vc: Sequence[float],
               dist: Sequence[float], c: PlantConstants) -> list[float]:
    """d/dt [eta, nu] (12 floats) at the state ``s = [eta, nu]`` (A.1), (1).

    ``tau`` and ``dist`` are body-frame generalized forces [N, N m], ``vc`` the current
    in NED [m/s]. Raises ``ValueError`` at the Euler-angle singularity (|cos theta| < 1e-6).
    """
    x0, x1, x2, x3, x4, x5 = [a + b for a, b in zip(tau, dist)]
    return list(_rates(*s[3:], x0, x1, x2, x3, x4, x5, *vc, c))


def rk4_step(s: Sequence[float], dt: float, tau, vc, dist, c: PlantConstants) -> list[float]:
    """One classical RK4 step of :func:`derivative` with the inputs held (12 floats).

    Written out: the positions x, y, z do not enter the rates, so the stages are
    evaluated at the attitude and velocity only.
    """
    t0, t1, t2, t3, t4, t5 = tau
    d0, d1, d2, d3, d4, d5 = dist
    x0, x1, x2, x3, x4, x5 = t0 + d0, t1 + d1, t2 + d2, t3 + d3, t4 + d4, t5 + d5
    vcx, vcy, vcz = vc
    a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11 = s
    h2 = 0.5 * dt
    _, _, _, b3, b4, b5, b6, b7, b8, b9, b10, b11 = k1 = _rates(
        a3, a4, a5, a6, a7, a8, a9, a10, a11, x0, x1, x2, x3, x4, x5, vcx, vcy, vcz, c)
    _, _, _, b3, b4, b5, b6, b7, b8, b9, b10, b11 = k2 = _rates(
        a3 + h2 * b3, a4 + h2 * b4, a5 + h2 * b5, a6 + h2 * b6, a7 + h2 * b7, a8 + h2 * b8,
        a9 + h2 * b9, a10 + h2 * b10, a11 + h2 * b11, x0, x1, x2, x3, x4, x5, vcx, vcy, vcz, c)
    _, _, _, b3, b4, b5, b6, b7, b8, b9, b10, b11 = k3 = _rates(
        a3 + h2 * b3, a4 + h2 * b4, a5 + h2 * b5, a6 + h2 * b6, a7 + h2 * b7, a8 + h2 * b8,
        a9 + h2 * b9, a10 + h2 * b10, a11 + h2 * b11, x0, x1, x2, x3, x4, x5, vcx, vcy, vcz, c)
    k4 = _rates(
        a3 + dt * b3, a4 + dt * b4, a5 + dt * b5, a6 + dt * b6, a7 + dt * b7, a8 + dt * b8,
        a9 + dt * b9, a10 + dt * b10, a11 + dt * b11, x0, x1, x2, x3, x4, x5, vcx, vcy, vcz, c)
    h6 = dt / 6.0
    p0, p1, p2, p3, p4, p5, p6, p7, p8, p9, p10, p11 = k1
    q0, q1, q2, q3, q4, q5, q6, q7, q8, q9, q10, q11 = k2
    r0, r1, r2, r3, r4, r5, r6, r7, r8, r9, r10, r11 = k3
    s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, s10, s11 = k4
    # s + h/6 (k1 + 2 k2 + 2 k3 + k4), element by element
    return [a0 + h6 * (p0 + 2.0 * q0 + 2.0 * r0 + s0), a1 + h6 * (p1 + 2.0 * q1 + 2.0 * r1 + s1),
            a2 + h6 * (p2 + 2.0 * q2 + 2.0 * r2 + s2), a3 + h6 * (p3 + 2.0 * q3 + 2.0 * r3 + s3),
            a4 + h6 * (p4 + 2.0 * q4 + 2.0 * r4 + s4), a5 + h6 * (p5 + 2.0 * q5 + 2.0 * r5 + s5),
            a6 + h6 * (p6 + 2.0 * q6 + 2.0 * r6 + s6), a7 + h6 * (p7 + 2.0 * q7 + 2.0 * r7 + s7),
            a8 + h6 * (p8 + 2.0 * q8 + 2.0 * r8 + s8), a9 + h6 * (p9 + 2.0 * q9 + 2.0 * r9 + s9),
            a10 + h6 * (p10 + 2.0 * q10 + 2.0 * r10 + s10),
            a11 + h6 * (p11 + 2.0 * q11 + 2.0 * r11 + s11)]


class LockedConstants(NamedTuple):
    """The constants of the attitude-locked plant (a :class:`PlantModel` with
    ``attitude_locked``, at the held attitude eta_2): J1(eta_2) and g(eta_2)'s force rows
    are constant, so they are computed once."""

    R: tuple           # J1(eta_2), row by row (9 floats)
    m_t: float         # m + X_u_dot, the translational block of M (diagonal)
    d_t: float         # -d_t1 >= 0
    g: tuple           # the force rows of g(eta_2) (0 without restoring forces)

    @classmethod
    def from_model(cls, model: PlantModel, eta2: Sequence[float]) -> "LockedConstants":
        from ..dynamics import g_vec
        from ..kinematics import J1

        p = model.params
        R = J1(*eta2)
        g = g_vec([0.0, 0.0, 0.0, *eta2], p)[:3] if model.restoring else (0.0, 0.0, 0.0)
        return cls(R=tuple(float(x) for x in R.ravel()), m_t=float(model.M[0, 0]),
                   d_t=float(-p.d_t1), g=tuple(float(x) for x in g))


def rk4_step_locked(s: Sequence[float], dt: float, tau, vc, dist, c: LockedConstants) -> list[float]:
    """One RK4 step of the attitude-locked plant (the state ``s = [eta, nu]``, 12 floats).

    :func:`odin_model.dynamics.plant_derivative` with ``attitude_locked``: eta_2 and
    nu_2 = 0 stay, and with nu_2 = 0 the force rows of (A.1) lose C_RB(nu) nu and
    C_A(nu_r) nu_r, so ``(m + X_u_dot) nu_1_dot = tau_1 + tau_dist,1 - D_1 nu_r,1 - g_1``
    with ``nu_r,1 = nu_1 - J1^T v_c``; ``eta_1_dot = J1 nu_1``. The moment rows of tau and
    tau_dist are taken up by the constraint.
    """
    R00, R01, R02, R10, R11, R12, R20, R21, R22 = c.R
    m_t, d, (g0, g1, g2) = c.m_t, c.d_t, c.g
    vcx, vcy, vcz = vc
    # J1^T v_c: the current in the body frame (constant: the attitude is held)
    cu = R00 * vcx + R10 * vcy + R20 * vcz
    cv = R01 * vcx + R11 * vcy + R21 * vcz
    cw = R02 * vcx + R12 * vcy + R22 * vcz
    x0, x1, x2 = tau[0] + dist[0] - g0, tau[1] + dist[1] - g1, tau[2] + dist[2] - g2

    def acc(u, v, w):
        ur, vr, wr = u - cu, v - cv, w - cw
        return ((x0 - d * abs(ur) * ur) / m_t, (x1 - d * abs(vr) * vr) / m_t,
                (x2 - d * abs(wr) * wr) / m_t)

    u, v, w = s[6], s[7], s[8]
    h2 = 0.5 * dt
    a1 = acc(u, v, w)
    n2 = (u + h2 * a1[0], v + h2 * a1[1], w + h2 * a1[2])
    a2 = acc(*n2)
    n3 = (u + h2 * a2[0], v + h2 * a2[1], w + h2 * a2[2])
    a3 = acc(*n3)
    n4 = (u + dt * a3[0], v + dt * a3[1], w + dt * a3[2])
    a4 = acc(*n4)
    h6 = dt / 6.0
    # the velocity at the four stages, for eta_1_dot = J1 nu_1
    su = u + 2.0 * n2[0] + 2.0 * n3[0] + n4[0]
    sv = v + 2.0 * n2[1] + 2.0 * n3[1] + n4[1]
    sw = w + 2.0 * n2[2] + 2.0 * n3[2] + n4[2]
    return [s[0] + h6 * (R00 * su + R01 * sv + R02 * sw),
            s[1] + h6 * (R10 * su + R11 * sv + R12 * sw),
            s[2] + h6 * (R20 * su + R21 * sv + R22 * sw),
            s[3], s[4], s[5],
            u + h6 * (a1[0] + 2.0 * a2[0] + 2.0 * a3[0] + a4[0]),
            v + h6 * (a1[1] + 2.0 * a2[1] + 2.0 * a3[1] + a4[1]),
            w + h6 * (a1[2] + 2.0 * a2[2] + 2.0 * a3[2] + a4[2]),
            0.0, 0.0, 0.0]


class ThrusterMap:
    """sat(thrust) and tau = T sat(thrust): the plant's direct feedthrough, on floats.

    T (:func:`odin_model.thrusters.thruster_matrix`) is applied through its nonzero entries,
    at most four per row (each row reads the horizontal or the vertical thrusters only).
    """

    def __init__(self, T, max_thrust: float):
        rows = []
        for row in T:
            terms = [(j, float(c)) for j, c in enumerate(row) if c != 0.0]
            if len(terms) > 4:
                raise ValueError(f"a row of T has {len(terms)} nonzero entries (at most 4 expected)")
            terms += [(0, 0.0)] * (4 - len(terms))
            rows.append(tuple(x for term in terms for x in term))
        self._rows = rows
        self.max_thrust = float(max_thrust)

    def __call__(self, thrust: Sequence[float]) -> tuple[list[float], list[float]]:
        mt = self.max_thrust
        sat = [mt if f > mt else (-mt if f < -mt else f) for f in thrust]
        return sat, [c0 * sat[j0] + c1 * sat[j1] + c2 * sat[j2] + c3 * sat[j3]
                     for j0, c0, j1, c1, j2, c2, j3, c3 in self._rows]
