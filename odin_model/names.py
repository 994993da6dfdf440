"""Variable names, sizes and units of the FMU interfaces: the one place for them.

The interface is fixed by docs/design.md section 1: FMI structured names
(``eta[1]`` ... ``eta[6]``), SI units, the unit in each description. The FMU
adapters, the master, the tests and the plots all take names from here.
"""

from __future__ import annotations

from typing import NamedTuple

POSE_UNITS = ("m", "m", "m", "rad", "rad", "rad")
VEL_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
ACC_UNITS = ("m/s2", "m/s2", "m/s2", "rad/s2", "rad/s2", "rad/s2")
FORCE_UNITS = ("N", "N", "N", "N.m", "N.m", "N.m")
POSE_LABELS = ("x", "y", "z", "phi", "theta", "psi")
VEL_LABELS = ("u", "v", "w", "p", "q", "r")
FORCE_LABELS = ("X", "Y", "Z", "K", "M", "N")


class Vector(NamedTuple):
    """An FMI vector variable ``name[1..size]``."""

    name: str
    units: tuple[str, ...]
    labels: tuple[str, ...]
    meaning: str

    @property
    def size(self) -> int:
        return len(self.units)

    def element(self, i: int) -> str:
        """Structured name of element i (0-based index, 1-based name)."""
        return f"{self.name}[{i + 1}]"

    def elements(self) -> list[str]:
        return [self.element(i) for i in range(self.size)]

    def description(self, i: int) -> str:
        return f"{self.meaning}: {self.labels[i]} [{self.units[i]}]"


def _thrusters(meaning: str) -> tuple[tuple[str, ...], tuple[str, ...], str]:
    labels = tuple(
        f"thruster {i} ({'horizontal' if i <= 4 else 'vertical'})" for i in range(1, 9)
    )
    return ("N",) * 8, labels, meaning


ETA = Vector("eta", POSE_UNITS, POSE_LABELS, "pose in NED, ZYX Euler angles")
NU = Vector("nu", VEL_UNITS, VEL_LABELS, "body-frame velocity")
ETA_D = Vector("eta_d", POSE_UNITS, POSE_LABELS, "desired pose")
ETA_D_DOT = Vector("eta_d_dot", VEL_UNITS, POSE_LABELS, "desired pose rate")
ETA_D_DDOT = Vector("eta_d_ddot", ACC_UNITS, POSE_LABELS, "desired pose acceleration")
REGION_SCALE = Vector(
    "region_scale", ("1/m2",) * 3 + ("1/rad2",) * 3, POSE_LABELS,
    "diagonal of the region scaling B (eq. 4), s_i of eq. (22)",
)
THRUST = Vector("thrust", *_thrusters("thruster force command"))
THRUST_APPLIED = Vector("thrust_applied", *_thrusters("thruster force after saturation"))
TAU = Vector("tau", FORCE_UNITS, FORCE_LABELS, "generalized body force")
CURRENT_NED = Vector("current_ned", ("m/s",) * 3, ("north", "east", "down"), "ocean current velocity in NED")
DISTURBANCE = Vector("disturbance", FORCE_UNITS, FORCE_LABELS, "random generalized disturbance, body frame")
# e_B = max(0, f) df/deta with f dimensionless (s_i in 1/m2, 1/rad2): units 1/m, 1/rad.
E_B = Vector("e_B", ("1/m",) * 3 + ("1/rad",) * 3, POSE_LABELS, "region error (eq. 8)")
R_FILTERED = Vector("r", VEL_UNITS, VEL_LABELS, "filtered tracking error (eq. 10)")
#: The H-infinity law's state, int e_B dt (eq. 9): units of e_B times s.
E_B_INTEGRAL = Vector("e_B_integral", ("s/m",) * 3 + ("s/rad",) * 3, POSE_LABELS,
                      "integral of the region error e_B over time (eq. 9), the H-infinity state")
#: The terms of the commanded tau (odin_model.control.TAU_TERMS order); tau is their sum.
TAU_FEEDBACK = Vector("tau_feedback", FORCE_UNITS, FORCE_LABELS,
                      "feedback term of tau: -K_v r (eq. 11) or -K_s s - J^T k_p e (baseline)")
TAU_INERTIA = Vector("tau_inertia", FORCE_UNITS, FORCE_LABELS,
                     "inertia term of tau: M^ v_r_dot (eq. 11)")
TAU_CORIOLIS = Vector("tau_coriolis", FORCE_UNITS, FORCE_LABELS,
                      "Coriolis term of tau: C^(nu) v_r (eq. 11)")
TAU_DAMPING = Vector("tau_damping", FORCE_UNITS, FORCE_LABELS,
                     "damping term of tau: D^(nu) v_r (0 without damping compensation)")
TAU_RESTORING = Vector("tau_restoring", FORCE_UNITS, FORCE_LABELS,
                       "restoring term of tau: g^(eta) as compensated (restoring_compensation)")
TAU_TERMS = (TAU_FEEDBACK, TAU_INERTIA, TAU_CORIOLIS, TAU_DAMPING, TAU_RESTORING)
ETA0 = Vector("eta0", POSE_UNITS, POSE_LABELS, "initial pose")
NU0 = Vector("nu0", VEL_UNITS, VEL_LABELS, "initial body velocity")

#: Every vector of the interface, by name.
VECTORS: dict[str, Vector] = {
    v.name: v
    for v in (
        ETA, NU, ETA_D, ETA_D_DOT, ETA_D_DDOT, REGION_SCALE, THRUST, THRUST_APPLIED,
        TAU, CURRENT_NED, DISTURBANCE, E_B, R_FILTERED, E_B_INTEGRAL, *TAU_TERMS, ETA0, NU0,
    )
}

#: Units the FMUs use, with their SI base-unit exponents for <UnitDefinitions>.
UNIT_EXPONENTS: dict[str, dict[str, int]] = {
    "m": {"m": 1},
    "rad": {"rad": 1},
    "m/s": {"m": 1, "s": -1},
    "rad/s": {"rad": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad/s2": {"rad": 1, "s": -2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "kg/m3": {"kg": 1, "m": -3},
    "s": {"s": 1},
    "1/s": {"s": -1},
    "1/m2": {"m": -2},
    "1/m": {"m": -1},
    "1/rad": {"rad": -1},
    "s/m": {"s": 1, "m": -1},
    "s/rad": {"s": 1, "rad": -1},
    "1/s2": {"s": -2},
    "1/rad2": {"rad": -2},
    "1": {},
    "N.s2/m2": {"kg": 1, "m": -1},
    "N.m.s2": {"kg": 1, "m": 2},
    "N.m.s": {"kg": 1, "m": 2, "s": -1},
    "N.s/m": {"kg": 1, "s": -1},
    "m2/s3": {"m": 2, "s": -3},
    "N2.s": {"kg": 2, "m": 2, "s": -3},
}
