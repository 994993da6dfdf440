"""Physical parameters of the ODIN AUV: the one place where every constant lives.

Every value carries its unit and its source. "Appendix" means the appendix of
Ismail & Dunnigan (2013), which takes ODIN's model from Podder & Sarkar (2001)
and Choi, Yuh & Keevil (1993). Values marked *assumption* are not in the paper;
`docs/model.md` explains each choice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Literal

#: Coriolis form of the added mass, see :func:`odin_model.dynamics.C_a`.
AddedMassCoriolis = Literal["paper", "fossen"]


@dataclass(frozen=True)
class OdinParameters:
    """Rigid-body, hydrostatic and hydrodynamic constants of ODIN (appendix, A.2-A.3).

    Attributes
    ----------
    r : float
        Hull radius r_ODIN [m] (appendix: 0.31).
    m : float
        Mass [kg] (appendix: 125.0).
    z_G : float
        Centre of gravity below the geometric centre [m] (appendix: 0.05).
    rho_v : float
        Average density of the vehicle [kg/m^3], used for the moments of inertia
        (appendix: 965).
    rho : float
        Water density [kg/m^3] (appendix: 1000, fresh water).
    g : float
        Gravitational acceleration [m/s^2] (appendix: 9.81).
    d_t1 : float
        Translational quadratic damping factor [N s^2/m^2] (appendix: -248).
    d_r1 : float
        Angular quadratic damping factor [N m s^2] (appendix: -280).
    d_r2 : float
        Angular linear damping factor [N m s] (appendix: -230).
    added_mass_coriolis : {"paper", "fossen"}
        ``"paper"``: C_A(v) as printed in (A.3), with the mass m in its entries.
        ``"fossen"``: the added-mass form of Fossen (2011), eq. (6.43), with X_u_dot
        in place of m. Default ``"paper"`` (docs/design.md section 2).

    Notes
    -----
    The damping factors are negative as printed; D(v) carries minus signs, so
    D is positive definite (docs/design.md section 2).
    """

    r: float = 0.31
    m: float = 125.0
    z_G: float = 0.05
    rho_v: float = 965.0
    rho: float = 1000.0
    g: float = 9.81
    d_t1: float = -248.0
    d_r1: float = -280.0
    d_r2: float = -230.0
    added_mass_coriolis: AddedMassCoriolis = "paper"

    # --- derived quantities (odin_model/symbolic/model.py: derived_constants) -----
    def _derived(self) -> tuple:
        from .kernels.generated import derived_constants

        return derived_constants([self.r, self.m, self.rho_v, self.rho, self.g])

    @property
    def inertia(self) -> float:
        """I_xx = I_yy = I_zz = (8/15) pi rho_v r^5 [kg m^2] (appendix, below A.2)."""
        return self._derived()[0]

    @property
    def added_mass(self) -> float:
        """X_u_dot = Y_v_dot = Z_w_dot = (2/3) pi rho r^3 [kg] (appendix)."""
        return self._derived()[1]

    @property
    def weight(self) -> float:
        """W = m g [N]."""
        return self._derived()[2]

    @property
    def buoyancy(self) -> float:
        """B = (4/3) pi r^3 rho g [N] (appendix, g(eta) in A.3)."""
        return self._derived()[3]

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first parameter that is not physical."""
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "added_mass_coriolis":
                if value not in ("paper", "fossen"):
                    raise ValueError(
                        f"added_mass_coriolis must be 'paper' or 'fossen', got {value!r}"
                    )
                continue
            if not math.isfinite(value):
                raise ValueError(f"{f.name} must be finite, got {float(value)!r}")
        for name in ("r", "m", "rho_v", "rho"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0, got {float(getattr(self, name))!r}")
        if self.g < 0.0:
            raise ValueError(f"g must be >= 0, got {float(self.g)!r}")
        for name in ("d_t1", "d_r1", "d_r2"):
            if getattr(self, name) > 0.0:
                raise ValueError(
                    f"{name} must be <= 0 (the appendix prints damping factors as "
                    f"negative numbers), got {float(getattr(self, name))!r}"
                )

    def with_changes(self, **changes: float) -> "OdinParameters":
        """Return a copy with some constants changed (e.g. a perturbed nominal model)."""
        return replace(self, **changes)


@dataclass(frozen=True)
class ThrusterParameters:
    """Geometry and limits of ODIN's eight thrusters (*assumption*, docs/design.md section 2).

    Attributes
    ----------
    d_h : float
        Moment arm of the four horizontal thrusters about the z axis [m].
        *Assumption*: the hull radius, 0.31 m (thrusters mounted tangentially on the
        equator).
    d_v : float
        Moment arm of the four vertical thrusters about the x / y axes [m].
        *Assumption*: 0.31 m, as d_h.
    max_thrust : float
        Symmetric saturation of every thruster [N]: |thrust_i| <= max_thrust.
        *Assumption*: 50 N; the paper gives no limit.
    """

    d_h: float = 0.31
    d_v: float = 0.31
    max_thrust: float = 50.0

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first parameter that is not physical."""
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"{f.name} must be finite and > 0, got {float(value)!r}")


#: The constants of :class:`OdinParameters` that the FMUs expose as parameters:
#: (field, unit, description). All come from the appendix. The plant registers them
#: as ``<field>`` ("<description> (appendix)"), the controllers' nominal model as
#: ``nominal_<field>`` ("nominal <description>").
ODIN_PARAMETER_TABLE: tuple[tuple[str, str, str], ...] = (
    ("r", "m", "hull radius r_ODIN"),
    ("m", "kg", "mass"),
    ("z_G", "m", "centre of gravity below the geometric centre"),
    ("rho_v", "kg/m3", "average vehicle density, for the inertia"),
    ("rho", "kg/m3", "water density"),
    ("g", "m/s2", "gravitational acceleration"),
    ("d_t1", "N.s2/m2", "translational quadratic damping factor, negative"),
    ("d_r1", "N.m.s2", "angular quadratic damping factor, negative"),
    ("d_r2", "N.m.s", "angular linear damping factor, negative"),
)

#: The fields of :class:`ThrusterParameters` as FMU parameters: (field, unit, description).
#: All are assumptions: the plant describes them as "<description> (assumption)", the
#: controllers (which use them for the allocation) as "<description> used by the allocation".
THRUSTER_PARAMETER_TABLE: tuple[tuple[str, str, str], ...] = (
    ("d_h", "m", "moment arm of the horizontal thrusters"),
    ("d_v", "m", "moment arm of the vertical thrusters"),
    ("max_thrust", "N", "saturation of each thruster"),
)


#: Initial pose of the paper's experiments: eta(0) = [1.5, 0, -1.2] m, attitude 0
#: (Section 4). The depth -1.2 m is used literally as z = -1.2 in NED (docs/design.md).
PAPER_ETA0 = (1.5, 0.0, -1.2, 0.0, 0.0, 0.0)
