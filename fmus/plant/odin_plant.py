"""``OdinPlant`` FMU: ODIN 6-DOF dynamics, appendix (A.1)-(A.3), eight thrusters.

A thin adapter over :mod:`odin_model.dynamics`: inputs ``thrust[1..8]`` (N),
``current_ned[1..3]`` (m/s, NED) and ``disturbance[1..6]`` (N, N m, body);
outputs ``eta[1..6]``, ``nu[1..6]``, the applied ``tau[1..6]`` and the saturated
``thrust_applied[1..8]``. Each communication step [t_k, t_k + h] is integrated
with ``substeps`` classical RK4 steps of size h / substeps on the grid
t_k + j h / substeps (inputs held constant), so no time is accumulated by
repeated addition.

Run standalone (``fmpy simulate``) with its defaults, the vehicle starts at the
paper's eta(0) = [1.5, 0, -1.2, 0, 0, 0] and, with no thrust, sinks slowly
because W > B.
"""

from __future__ import annotations

import numpy as np
from pythonfmu.default_experiment import DefaultExperiment

from odin_model import names
from odin_model.dynamics import PlantModel, rk4_step
from odin_model.fmu_support import OdinSlave
from odin_model.params import (
    ODIN_PARAMETER_TABLE,
    PAPER_ETA0,
    THRUSTER_PARAMETER_TABLE,
    OdinParameters,
    ThrusterParameters,
)
from odin_model.thrusters import saturate, thruster_matrix

class OdinPlant(OdinSlave):
    """ODIN AUV plant (see the module docstring)."""

    description = (
        "ODIN AUV 6-DOF dynamics (Ismail & Dunnigan 2013, appendix A.1-A.3) with ocean "
        "current through the relative velocity and 8 saturated thrusters; fixed-step RK4."
    )
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.01)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        defaults, tdefaults = OdinParameters(), ThrusterParameters()
        for field, unit, text in ODIN_PARAMETER_TABLE:
            self.add_parameter(field, getattr(defaults, field), unit, f"{text} (appendix)")
        self.add_boolean_parameter(
            "fossen_added_mass_coriolis", False,
            "C_A(v) with X_u_dot in place of m (Fossen's added-mass form) instead of the "
            "appendix as printed",
        )
        for field, unit, text in THRUSTER_PARAMETER_TABLE:
            self.add_parameter(field, getattr(tdefaults, field), unit, f"{text} (assumption)")
        self.add_integer_parameter(
            "substeps", 1,
            "RK4 steps per communication step (>= 1); keep h / substeps <= 10 ms, half the "
            "fastest time constant I / -d_r2 = 20 ms",
        )
        self.add_boolean_parameter(
            "restoring", True, "include the restoring forces g(eta) (switch off for tests)"
        )
        self.eta0 = self.add_vector(names.ETA0, "parameter", start=PAPER_ETA0)
        self.nu0 = self.add_vector(names.NU0, "parameter")

        self.thrust = self.add_vector(names.THRUST, "input")
        self.current_ned = self.add_vector(names.CURRENT_NED, "input")
        self.disturbance = self.add_vector(names.DISTURBANCE, "input")

        self.eta = self.add_vector(names.ETA, "output", start=PAPER_ETA0)
        self.nu = self.add_vector(names.NU, "output")
        # Direct feedthrough: tau = T sat(thrust), thrust_applied = sat(thrust) (elementwise).
        # tau[i] reads the thrust[j] with T[i, j] != 0; the arms are validated > 0, so
        # the default arms give the sparsity of every allowed T.
        T = thruster_matrix(tdefaults.d_h, tdefaults.d_v)
        self.tau = self.add_vector(
            names.TAU, "output",
            depends_on=lambda i: [names.THRUST.element(j) for j in np.flatnonzero(T[i])],
        )
        self.thrust_applied = self.add_vector(
            names.THRUST_APPLIED, "output", depends_on=lambda i: [names.THRUST.element(i)]
        )
        self.configure()

    def configure(self) -> None:
        params = OdinParameters(
            **{f: getattr(self, f) for f, _, _ in ODIN_PARAMETER_TABLE},
            added_mass_coriolis="fossen" if self.fossen_added_mass_coriolis else "paper",
        )
        thrusters = ThrusterParameters(**{f: getattr(self, f) for f, _, _ in THRUSTER_PARAMETER_TABLE})
        params.validate()
        thrusters.validate()
        if self.substeps < 1:
            raise ValueError(f"OdinPlant: parameter substeps must be >= 1, got {self.substeps}")
        self.model = PlantModel.from_params(params, restoring=self.restoring)
        self.T = thruster_matrix(thrusters.d_h, thrusters.d_v)
        self.max_thrust = thrusters.max_thrust
        self.eta[:] = self.eta0
        self.nu[:] = self.nu0

    def step(self, t: float, h: float) -> bool:
        tau = self.T @ saturate(self.thrust, self.max_thrust)
        v_c, dist = self.current_ned.copy(), self.disturbance.copy()
        eta, nu = self.eta.copy(), self.nu.copy()
        dt = h / self.substeps
        for _ in range(self.substeps):
            eta, nu = rk4_step(eta, nu, dt, tau, self.model, v_c, dist)
        if not (np.all(np.isfinite(eta)) and np.all(np.isfinite(nu))):
            return self.fail(
                f"state became non-finite in [{t:g}, {t + h:g}] s; state kept at t = {t:g} s"
            )
        self.eta[:] = eta
        self.nu[:] = nu
        return True

    def compute_outputs(self) -> None:
        applied = saturate(self.thrust, self.max_thrust)
        self.thrust_applied[:] = applied
        self.tau[:] = self.T @ applied
