"""``RegionHinfController`` FMU: region-based nonlinear H-infinity control, eqs. (8)-(12).

A thin adapter over :func:`odin_model.control.region_hinf_control` (the shared
interface, nominal model and allocation are in
:class:`odin_model.control_fmu.RegionControllerSlave`). Inputs ``eta``, ``nu``,
``eta_d``, ``eta_d_dot``, ``eta_d_ddot``, ``region_scale``; outputs ``thrust[1..8]``,
the commanded ``tau[1..6]``, ``region_f``, ``inside_region``, ``e_B[1..6]``, the
filtered error ``r[1..6]`` (10) and ``potential``.

State: the integral of the region error in (9), reset at the end of
initialization and advanced once per communication step,
``integral += h e_B`` with e_B evaluated from the inputs held during the step:
those of t_k under Jacobi (explicit Euler), those of t_k+1 under our Gauss-Seidel
order, where the plant has already stepped (implicit Euler; docs/control.md).
FMU-state saving is not offered (pythonfmu would not save the integral).

If alpha^2 > 2 beta (Remark 1) does not hold, a warning is logged at
initialization; it is not an error.
"""

from __future__ import annotations

import numpy as np
from pythonfmu.default_experiment import DefaultExperiment

from odin_model.control import (
    RegionHinfGains,
    integrate_region_error,
    region_hinf_control,
    remark1_warning,
)
from odin_model.control_fmu import RegionControllerSlave
from odin_model.region import region_error


class RegionHinfController(RegionControllerSlave):
    """Region-based nonlinear H-infinity controller (see the module docstring)."""

    description = (
        "Region-based nonlinear H-infinity optimal control of ODIN (Ismail & Dunnigan 2013, "
        "eqs. 8-12) with a nominal model and saturation-aware thruster allocation."
    )
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.01)
    gains_class = RegionHinfGains

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        gains = self.gains_class()
        self.add_parameter(
            "beta", gains.beta, "1/s2",
            "weight of the integral of e_B in v_r (eq. 9), > 0; Remark 1 asks alpha^2 > 2 beta",
        )
        self.add_parameter(
            "kappa", gains.kappa, "1",
            "L2 attenuation gain kappa: K_v = K + I/kappa^2 (eq. 11), > 0",
        )
        self.integral = np.zeros(6)

    def configure_gains(self) -> None:
        self.gains = RegionHinfGains(
            alpha=self.alpha, beta=self.beta, K=tuple(self.K), kappa=self.kappa,
            k_p=self.k_p, kappa_r=self.kappa_r,
        )
        self.gains.validate()
        message = remark1_warning(self.alpha, self.beta)
        if message is not None:
            self.warn(message)

    def reset_state(self) -> None:
        self.integral = np.zeros(6)

    def law(self):
        return region_hinf_control(
            self.eta, self.nu, self.eta_d, self.eta_d_dot, self.eta_d_ddot,
            self.region_scale, self.integral, self.gains, self.model,
            self.damping_compensation,
        )

    def advance(self, h: float) -> None:
        # Only e_B (8) is needed for the integral of (9): not the whole law.
        e_B = region_error(self.eta, self.eta_d, self.region_scale, self.kappa_r)
        self.integral = integrate_region_error(self.integral, e_B, h)
