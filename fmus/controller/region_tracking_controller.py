"""``RegionTrackingController`` FMU: the conventional region tracking baseline.

Region reaching / region tracking control after Li, Hou & Cheah (2010) with a
nominal model in place of the adaptive one (:func:`odin_model.control.region_tracking_control`)::

    v_r = J^-1 (eta_d_dot - alpha e_B),   s = nu - v_r
    tau = -K s - J^T k_p e_B + M^ v_r_dot + C^(nu) v_r [+ D^(nu) v_r] + g^(eta)

With ``setpoint_mode`` the plain pose error delta_eta replaces e_B: point
tracking, the paper's Table 1 "set-point tracking control" (kappa_r -> 0 would
instead give an error cubic in delta_eta). Same inputs and outputs as
``RegionHinfController``; the ``r[1..6]`` output carries the sliding vector s.
Stateless.
"""

from __future__ import annotations

from odin_model.control import RegionTrackingGains
from odin_model.control_fmu import RegionControllerSlave
from odin_model.fmu_support import DefaultExperiment


class RegionTrackingController(RegionControllerSlave):
    """Conventional region tracking controller (see the module docstring)."""

    description = (
        "Conventional region tracking control of ODIN (Li, Hou & Cheah 2010) with a nominal "
        "model, optional set-point (point tracking) mode, thruster allocation."
    )
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=0.01)
    gains_class = RegionTrackingGains

    def configure_gains(self, p: dict) -> None:
        self.gains = RegionTrackingGains(
            alpha=p["alpha"], K=self.parameter_vector(self.K), k_p=p["k_p"],
            kappa_r=p["kappa_r"], setpoint_mode=p["setpoint_mode"],
        )
        self.gains.validate()

    def law_gains(self) -> dict:
        g = self.gains
        return dict(alpha=g.alpha, beta=0.0, K_fb=g.K, k_p=g.k_p, kappa_r=g.kappa_r)
