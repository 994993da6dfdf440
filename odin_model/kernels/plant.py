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


def _rates(phi, th, psi, u, v, w, p, q, r, ext, vc, c: PlantConstants) -> tuple:
    """d/dt [eta, nu] at the attitude and velocity given, with ``ext`` = tau + tau_dist."""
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
    vcx, vcy, vcz = vc
    ur = u - (R00 * vcx + R10 * vcy + R20 * vcz)
    vr = v - (R01 * vcx + R11 * vcy + R21 * vcz)
    wr = w - (R02 * vcx + R12 * vcy + R22 * vcz)
    m, mz, zG, k = c.m, c.mz, c.z_G, c.k_a
    dt, dr1, dr2 = c.d_t, c.d_r1, c.d_r2
    x0, x1, x2, x3, x4, x5 = ext
    # tau + tau_dist - C_RB(nu) nu - C_A(nu_r) nu_r - D(nu_r) nu_r (A.3)
    f0 = x0 - (mz * r * p + m * (w * q - v * r)) - k * (wr * q - vr * r) - dt * abs(ur) * ur
    f1 = x1 - (mz * r * q + m * (u * r - w * p)) - k * (ur * r - wr * p) - dt * abs(vr) * vr
    f2 = (x2 - (m * (v - zG * p) * p - m * (u + zG * q) * q) - k * (vr * p - ur * q)
          - dt * abs(wr) * wr)
    f3 = x3 - mz * (w * p - u * r) - (dr1 * abs(p) + dr2) * p
    f4 = x4 - mz * (w * q - v * r) - (dr1 * abs(q) + dr2) * q
    f5 = x5 - (dr1 * abs(r) + dr2) * r
    if c.restoring:  # - g(eta) (A.3)
        wb, zw = c.wb, c.zw
        f0 -= wb * sth
        f1 += wb * cth * sphi
        f2 += wb * cth * cphi
        f3 -= zw * cth * sphi
        f4 -= zw * sth
    M00, M04, M11, M13, M22, M31, M33, M40, M44, M55 = c.Mi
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
    ext = [a + b for a, b in zip(tau, dist)]
    return list(_rates(*s[3:], ext, vc, c))


def rk4_step(s: Sequence[float], dt: float, tau, vc, dist, c: PlantConstants) -> list[float]:
    """One classical RK4 step of :func:`derivative` with the inputs held (12 floats).

    Written out: the positions x, y, z do not enter the rates, so the stages are
    evaluated at the attitude and velocity only.
    """
    ext = [a + b for a, b in zip(tau, dist)]
    _, _, _, a3, a4, a5, a6, a7, a8, a9, a10, a11 = s
    h2 = 0.5 * dt
    k1 = _rates(a3, a4, a5, a6, a7, a8, a9, a10, a11, ext, vc, c)
    k2 = _rates(a3 + h2 * k1[3], a4 + h2 * k1[4], a5 + h2 * k1[5], a6 + h2 * k1[6],
                a7 + h2 * k1[7], a8 + h2 * k1[8], a9 + h2 * k1[9], a10 + h2 * k1[10],
                a11 + h2 * k1[11], ext, vc, c)
    k3 = _rates(a3 + h2 * k2[3], a4 + h2 * k2[4], a5 + h2 * k2[5], a6 + h2 * k2[6],
                a7 + h2 * k2[7], a8 + h2 * k2[8], a9 + h2 * k2[9], a10 + h2 * k2[10],
                a11 + h2 * k2[11], ext, vc, c)
    k4 = _rates(a3 + dt * k3[3], a4 + dt * k3[4], a5 + dt * k3[5], a6 + dt * k3[6],
                a7 + dt * k3[7], a8 + dt * k3[8], a9 + dt * k3[9], a10 + dt * k3[10],
                a11 + dt * k3[11], ext, vc, c)
    h6 = dt / 6.0
    return [a + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
            for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4)]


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
