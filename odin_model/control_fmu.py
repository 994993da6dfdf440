"""What the two controller FMUs share: interface, parameters, nominal model, allocation.

:class:`RegionControllerSlave` is the thin FMI adapter over :mod:`odin_model.control`
used by ``RegionHinfController`` and ``RegionTrackingController``
(``fmus/controller/``). It registers

* inputs ``eta``, ``nu``, ``eta_d``, ``eta_d_dot``, ``eta_d_ddot``, ``region_scale``
  (docs/design.md section 1);
* outputs ``thrust[1..8]`` (saturation-aware weighted pseudo-inverse allocation,
  :func:`odin_model.thrusters.allocate`, with the controller's own thruster
  geometry), the commanded ``tau[1..6]``, ``region_f``, ``inside_region``,
  ``e_B[1..6]``, ``r[1..6]`` and ``potential``; the law is static in the inputs,
  and each output declares exactly the inputs it reads (:func:`output_dependencies`);
* the shared parameters ``alpha``, ``K[1..6]``, ``k_p``, ``kappa_r``,
  ``damping_compensation``, the nominal model ``nominal_*`` (defaults: the plant's
  appendix values exactly), ``d_h``, ``d_v``, ``max_thrust`` and
  ``allocation_weights[1..8]``.

Subclasses add their own parameters and implement :meth:`law` (inputs -> ControlResult)
and, if they have state, :meth:`advance`.
"""

from __future__ import annotations

import numpy as np
from pythonfmu.enums import Fmi2Status

from . import names
from .control import ControlResult, RegionTrackingGains, nominal_model
from .fmu_support import OdinSlave
from .params import (
    ODIN_PARAMETER_TABLE,
    THRUSTER_PARAMETER_TABLE,
    OdinParameters,
    ThrusterParameters,
)
from .region import validate_scale
from .thrusters import N_THRUSTERS, allocate, thruster_matrix, weighted_pinv

#: Diagonal gain K[1..6] of the laws (a parameter vector of the controllers).
K_GAIN = names.Vector(
    "K", ("N.s/m",) * 3 + ("N.m.s",) * 3, names.VEL_LABELS,
    "diagonal of the gain K (K_v = K + I/kappa^2 in eq. 11; K_s of the baseline)",
)
#: Allocation weights (diagonal of W in the weighted pseudo-inverse).
ALLOCATION_WEIGHTS = names.Vector(
    "allocation_weights", ("1",) * N_THRUSTERS,
    tuple(f"thruster {i}" for i in range(1, N_THRUSTERS + 1)),
    "allocation weight, diagonal of W (thrust^T W thrust is minimized)",
)

INPUTS = (
    names.ETA, names.NU, names.ETA_D, names.ETA_D_DOT, names.ETA_D_DDOT, names.REGION_SCALE,
)

#: An attitude with no angle a multiple of pi/2: J^-1 there has only its structural zeros.
_GENERIC_ATTITUDE = np.array([0.0, 0.0, 0.0, 0.3, 0.2, 0.1])


def _closure(A: np.ndarray) -> np.ndarray:
    """Transitive closure of a square boolean matrix (with the diagonal)."""
    C = A | np.eye(len(A), dtype=bool)
    while True:
        nxt = (C.astype(int) @ C.astype(int)) > 0
        if (nxt == C).all():
            return C
        C = nxt


def output_dependencies() -> dict[str, list[str]]:
    """Output element -> the input elements it depends on directly, for both laws.

    Derived from the laws (odin_model/control.py, odin_model/region.py), as the union
    over the parameters (set-point mode, weights, saturation) at a generic point
    (outside the region, no zero velocity or angle), so it is exact there:

    * ``region_f``, ``inside_region``, ``potential``, ``e_B[i]``: f (22) and e_B = f
      grad f (8) read every eta, eta_d and region_scale (set-point mode: e_B[i] =
      delta_eta_i and P read fewer, a subset);
    * ``r[i]`` = nu_i - v_r,i with v_r = J^-1(eta) (eta_d_dot - alpha e_B - beta int e_B)
      (9), (10): eta, eta_d, region_scale (through e_B), nu[i], and eta_d_dot[j]
      where J^-1[i, j] is not structurally zero (J2^-1 has zeros);
    * ``tau[i]``: every input but eta_d_ddot, which enters only through
      M^ J^-1 eta_d_ddot in M^ v_r_dot (11): eta_d_ddot[j] where (M^ J^-1)[i, j] is not
      structurally zero (M^ with the default nominal parameters, z_G != 0);
    * ``thrust[k]``: the tau[i] that the allocation couples to thruster k; with
      general weights and the redistribution after saturation that is every tau row
      connected to k through T (horizontal: X, Y, N; vertical: Z, K, M).
    """
    from .dynamics import mass_matrix
    from .kinematics import J_inv

    region = [*names.ETA.elements(), *names.ETA_D.elements(), *names.REGION_SCALE.elements()]
    order = [e for vec in INPUTS for e in vec.elements()]

    def ordered(deps):
        deps = set(deps)
        return [e for e in order if e in deps]

    Ji = J_inv(_GENERIC_ATTITUDE) != 0.0
    MJ = (mass_matrix(OdinParameters()) != 0.0).astype(int) @ Ji.astype(int) > 0
    tdefaults = ThrusterParameters()
    T = thruster_matrix(tdefaults.d_h, tdefaults.d_v) != 0.0
    coupled = T.T.astype(int) @ _closure(T.astype(int) @ T.T.astype(int) > 0).astype(int) > 0

    deps: dict[str, list[str]] = {}
    for name in ("region_f", "inside_region", "potential", *names.E_B.elements()):
        deps[name] = ordered(region)
    for i in range(6):
        deps[names.R_FILTERED.element(i)] = ordered(
            region + [names.NU.element(i)]
            + [names.ETA_D_DOT.element(j) for j in np.flatnonzero(Ji[i])]
        )
        deps[names.TAU.element(i)] = ordered(
            region + names.NU.elements() + names.ETA_D_DOT.elements()
            + [names.ETA_D_DDOT.element(j) for j in np.flatnonzero(MJ[i])]
        )
    for k in range(N_THRUSTERS):
        deps[names.THRUST.element(k)] = ordered(
            d for i in np.flatnonzero(coupled[k]) for d in deps[names.TAU.element(i)]
        )
    return deps


class RegionControllerSlave(OdinSlave):
    """Base of the region controller FMUs (see the module docstring)."""

    #: Label used in error messages.
    law_name = "controller"
    #: Gains dataclass of the law (odin_model.control): its defaults are the parameters'.
    gains_class: type = RegionTrackingGains

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        gains = self.gains_class()  # the defaults of the law's gains
        self.add_parameter(
            "alpha", gains.alpha, "1/s", "weight of the region error e_B in v_r (eq. 9), > 0"
        )
        self.K = self.add_vector(K_GAIN, "parameter", start=gains.K)
        self.add_parameter(
            "k_p", gains.k_p, "1", "potential gain of eqs. (5)-(6), > 0"
        )
        self.add_parameter(
            "kappa_r", gains.kappa_r, "1",
            "region tolerance kappa_r of eq. (22), >= 0 (paper: 0.25)",
        )
        self.add_boolean_parameter(
            "damping_compensation", True,
            "add the nominal damping D^(nu) v_r to the model compensation (the paper's C(v) "
            "includes hydrodynamic damping)",
        )
        defaults = OdinParameters()
        for field, unit, text in ODIN_PARAMETER_TABLE:
            self.add_parameter(f"nominal_{field}", getattr(defaults, field), unit, f"nominal {text}")
        tdefaults = ThrusterParameters()
        for field, unit, text in THRUSTER_PARAMETER_TABLE:
            self.add_parameter(
                field, getattr(tdefaults, field), unit, f"{text} used by the allocation"
            )
        self.weights = self.add_vector(
            ALLOCATION_WEIGHTS, "parameter", start=np.ones(N_THRUSTERS)
        )

        self.eta = self.add_vector(names.ETA, "input")
        self.nu = self.add_vector(names.NU, "input")
        self.eta_d = self.add_vector(names.ETA_D, "input")
        self.eta_d_dot = self.add_vector(names.ETA_D_DOT, "input")
        self.eta_d_ddot = self.add_vector(names.ETA_D_DDOT, "input")
        self.region_scale = self.add_vector(names.REGION_SCALE, "input", start=np.ones(6))

        deps = output_dependencies()

        def per_element(vec):
            return [deps[e] for e in vec.elements()]

        self.thrust = self.add_vector(names.THRUST, "output", depends_on=per_element(names.THRUST))
        self.tau = self.add_vector(
            names.TAU, "output", depends_on=per_element(names.TAU),
            description="commanded generalized body force (before allocation), element {i}",
        )
        self.e_B = self.add_vector(names.E_B, "output", depends_on=per_element(names.E_B))
        self.r = self.add_vector(
            names.R_FILTERED, "output", depends_on=per_element(names.R_FILTERED)
        )
        self._f = 0.0
        self._inside = True
        self._P = 0.0
        self.add_output(
            "region_f", lambda: self._f, "1", "region function f of eq. (22) (<= 0: inside)",
            depends_on=deps["region_f"],
        )
        self.add_output(
            "inside_region", lambda: self._inside, "1", "f <= 0: inside the desired region (3)",
            depends_on=deps["inside_region"], boolean=True,
        )
        self.add_output(
            "potential", lambda: self._P, "1", "potential P of eq. (6)",
            depends_on=deps["potential"],
        )

    # --------------------------------------------------------------- configure
    def nominal_parameters(self) -> OdinParameters:
        return OdinParameters(
            **{f: getattr(self, f"nominal_{f}") for f, _, _ in ODIN_PARAMETER_TABLE}
        )

    def configure(self) -> None:
        prefix = f"{self.modelName}: parameter "
        try:
            self.configure_gains()
        except ValueError as exc:
            raise ValueError(prefix + str(exc)) from None
        try:
            self.nominal_parameters().validate()
        except ValueError as exc:
            raise ValueError(prefix + "nominal_" + str(exc)) from None
        try:
            thr = ThrusterParameters(**{f: getattr(self, f) for f, _, _ in THRUSTER_PARAMETER_TABLE})
            thr.validate()
        except ValueError as exc:
            raise ValueError(prefix + str(exc)) from None
        for i, w in enumerate(self.weights):
            if not w > 0.0:
                raise ValueError(f"{prefix}allocation_weights[{i + 1}] must be > 0, got {float(w)!r}")
        validate_scale(self.region_scale)
        self.model = nominal_model(self.nominal_parameters())
        self.T = thruster_matrix(thr.d_h, thr.d_v)
        self.max_thrust = thr.max_thrust
        self.allocation_w = self.weights.copy()
        self.T_pinv = weighted_pinv(self.T, self.allocation_w)
        self.reset_state()

    def configure_gains(self) -> None:  # pragma: no cover - abstract
        """Build and validate the gains; ``ValueError`` naming the parameter."""
        raise NotImplementedError

    def warn(self, message: str) -> None:
        """Log a warning (fmi2Warning) naming this instance."""
        self.log(f"{self.modelName} '{self.instance_name}': {message}", status=Fmi2Status.warning)

    def reset_state(self) -> None:
        """Reset internal state at the end of initialization."""

    # ------------------------------------------------------------------- law
    def law(self) -> ControlResult:  # pragma: no cover - abstract
        raise NotImplementedError

    def advance(self, h: float) -> None:
        """Update internal state over a step of size h (inputs held); none by default."""

    def step(self, t: float, h: float) -> bool:
        try:
            validate_scale(self.region_scale)
        except ValueError as exc:
            return self.fail(f"{exc} at t = {t:g} s; step refused")
        self.advance(h)
        return True

    def compute_outputs(self) -> None:
        if not getattr(self, "_configured", False):
            return
        validate_scale(self.region_scale)
        res = self.law()
        self.tau[:] = res.tau
        self.thrust[:] = allocate(res.tau, self.T, self.max_thrust, self.allocation_w, self.T_pinv)
        self.e_B[:] = res.e_B
        self.r[:] = res.r
        self._f = float(res.f)
        self._inside = bool(res.inside)
        self._P = float(res.P)
