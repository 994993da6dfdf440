"""``RegionHinfController`` FMU: region-based nonlinear H-infinity control, eqs. (8)-(12).

A thin adapter over :func:`odin_model.control.region_hinf_control` (the shared
interface, nominal model and allocation are in
:class:`odin_model.control_fmu.RegionControllerSlave`). Inputs ``eta``, ``nu``,
``eta_d``, ``eta_d_dot``, ``eta_d_ddot``, ``region_scale``; outputs ``thrust[1..8]``,
the commanded ``tau[1..6]``, ``region_f``, ``inside_region``, ``e_B[1..6]``, the
filtered error ``r[1..6]`` (10), ``potential``, the terms of tau (``tau_feedback`` ...,
odin_model/control_fmu.py) and the state ``e_B_integral[1..6]``.

With ``setpoint_mode`` the law is (9)-(12) on the plain pose error delta_eta (its
derivative and integral in place of e_B's): set-point tracking that differs from the
region law in nothing but the error (docs/control.md).

State: the integral of the region error in (9), reset at the end of
initialization and advanced once per communication step,
``integral += h e_B`` with e_B evaluated from the inputs held during the step:
those of t_k under Jacobi (explicit Euler), those of t_k+1 under our Gauss-Seidel
order, where the plant has already stepped (implicit Euler; docs/control.md).
The integral is part of the FMU state (get/set/serialize FMU state restore it).

If alpha^2 > 2 beta (Remark 1) does not hold, a warning is logged at
initialization; it is not an error.
"""

from __future__ import annotations

from odin_model.control import RegionHinfGains, remark1_warning
from odin_model.control_fmu import RegionControllerSlave
from odin_model.fmu_support import DefaultExperiment
from odin_model.kernels.generated import point_error, region_error


class RegionHinfController(RegionControllerSlave):
    """Region-based nonlinear H-infinity controller (see the module docstring)."""

    description = (
        "Region-based nonlinear H-infinity optimal control of ODIN (Ismail & Dunnigan 2013, "
        "eqs. 8-12) with a nominal model and saturation-aware thruster allocation."
    )
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.01)
    gains_class = RegionHinfGains
    hinf = True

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

    def configure_gains(self, p: dict) -> None:
        self.gains = RegionHinfGains(
            alpha=p["alpha"], beta=p["beta"], K=self.parameter_vector(self.K), kappa=p["kappa"],
            k_p=p["k_p"], kappa_r=p["kappa_r"], setpoint_mode=p["setpoint_mode"],
        )
        self.gains.validate()
        message = remark1_warning(p["alpha"], p["beta"])
        if message is not None:
            self.warn(message)

    def law_gains(self) -> dict:
        g = self.gains
        return dict(alpha=g.alpha, beta=g.beta, K_fb=g.K_v.diagonal(), k_p=g.k_p, kappa_r=g.kappa_r)

    def advance(self, h: float, eta, eta_d, s) -> None:
        # Only the error (e_B of (8), or delta_eta) is needed for the integral of (9).
        if self.gains.setpoint_mode:
            e0, e1, e2, e3, e4, e5 = point_error(eta, eta_d)
        else:
            _, e0, e1, e2, e3, e4, e5 = region_error(eta, eta_d, s, self.gains.kappa_r)
        i0, i1, i2, i3, i4, i5 = self.integral
        self.integral[:] = [i0 + h * e0, i1 + h * e1, i2 + h * e2, i3 + h * e3, i4 + h * e4,
                         i5 + h * e5]
