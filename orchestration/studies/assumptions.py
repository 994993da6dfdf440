"""The assumptions that may decide the Table-1 comparison, as variants of the station-keeping pair.

The paper leaves most of the set-up open (docs/paper.md, "Choices the paper left open").
Each :class:`Variant` changes one of our choices and is run over several seeds with both
laws (:mod:`orchestration.jobs`), so its mean ratio comes with an interval. The list
covers what the attribution (:mod:`.attribution`) points at and what a reader would ask:

* ``restoring_compensation``: eq. (11) feeds g^(eta) forward; ``forces`` keeps only its
  force rows (no restoring *moment*), ``none`` drops it. Both laws, same meaning.
* ``inside_region_control = off``: the paper's text ("inside the region the control
  input is turned off") instead of eq. (11). The proposed law only: set-point tracking
  has no region, so its runs stay those of the nominal scenario.
* ``nominal_z_G``: the nominal metacentric arm. The feed-forward z^_G W^ sin(theta)
  cancels that much of ODIN's own pendulum stiffness z_G W (0.05 m in the plant).
* ``reference.s[4..6]``: the attitude part of the region scale B (eq. 4); 1 (our
  default) makes a 0.25 rad tilt as large in f as a 0.25 m offset. Set-point tracking
  ignores the region, so only the proposed law's runs change.
* ``d_v``: the vertical thrusters' arm, plant and controller together (the paper gives no
  layout). A moment costs 1 / (2 d_v^2) thrust squared per (N m)^2.
* ``nominal_m``, ``K``, ``disturbance_std``: the model error, the shared gains and the
  disturbance level (the first sensitivity study varied these on one seed).

Nothing here is tuned to make either law win: every variant is applied to both laws
(except where a parameter exists in one law only), the seeds are the same, the nominal
error is the scenario's unless the variant is about it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

#: The station-keeping pair the variants change (baseline, proposed scenario).
STATION = ("station-setpoint", "station-hinf")


@dataclass(frozen=True)
class Variant:
    """One changed assumption: ``both`` for both laws, ``proposed`` for the proposed law only."""

    key: str                     # folder name under sensitivity/
    assumption: str              # what is varied (a parameter or option)
    label: str                   # its value, for the table
    both: dict[str, Any] = field(default_factory=dict)
    proposed: dict[str, Any] = field(default_factory=dict)
    note: str = ""

    def overrides(self) -> str:
        """The overrides as ``--set`` arguments (for the report)."""
        parts = [f"--set {k}={_literal(v)}" for k, v in self.both.items()]
        parts += [f"--set {k}={_literal(v)} (H-inf only)" for k, v in self.proposed.items()]
        return " ".join(parts) or "(the scenario files)"


def _literal(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(_literal(x) for x in v) + "]"
    return repr(v)


def _vector(params: dict, name: str, n: int = 6) -> list[float]:
    return [float(params[f"{name}[{i}]"]) for i in range(1, n + 1)]


def variants(scenario: str = STATION[1]) -> list[Variant]:
    """Every variant of the study, scaled from ``scenario``'s own values where they scale."""
    from odin_model.params import OdinParameters, ThrusterParameters

    from ..core.scenario import load_scenario

    params = load_scenario(scenario).parameters
    ctrl = params["controller"]
    K = _vector(ctrl, "K")
    dist = _vector(params["current"], "disturbance_std")
    plant, thr = OdinParameters(), ThrusterParameters()
    zg = float(ctrl["nominal_z_G"])
    m_hat = float(ctrl["nominal_m"])

    def scaled(v, s):
        return [x * s for x in v]

    out = [
        Variant("nominal", "nominal", "our scenario, eq. (11) as printed",
                note=f"eq. (11) as printed, z^_G = {zg:g} m, s = 1, d_v = {thr.d_v:g} m"),
        Variant("restoring-forces", "restoring_compensation", '"forces"',
                both={"controller.restoring_compensation": "forces"},
                note="g^ without its moment rows: ODIN's own pendulum stiffness acts on roll and pitch"),
        Variant("restoring-none", "restoring_compensation", '"none"',
                both={"controller.restoring_compensation": "none"}, note="no g^ at all"),
        Variant("inside-off", "inside_region_control", '"off" (H-inf only)',
                proposed={"controller.inside_region_control": "off"},
                note="the paper's text: tau = 0 while inside the region"),
        Variant("zG-exact", "nominal_z_G", f"{plant.z_G:g} m (exact)",
                both={"controller.nominal_z_G": plant.z_G},
                note="the feed-forward cancels all of ODIN's pendulum stiffness"),
        Variant("zG-low", "nominal_z_G", "0.04 m (-20 %)", both={"controller.nominal_z_G": 0.04},
                note="twice our z^_G error: more net pendulum stiffness left"),
        Variant("attitude-scale-10", "reference.s[4..6]", "10 1/rad^2",
                both={"reference.s": [1.0, 1.0, 1.0, 10.0, 10.0, 10.0]},
                note="attitude errors count 10 times more in f: the region is thinner in roll/pitch"),
        Variant("attitude-scale-100", "reference.s[4..6]", "100 1/rad^2",
                both={"reference.s": [1.0, 1.0, 1.0, 100.0, 100.0, 100.0]},
                note="a 0.025 rad tilt alone reaches the region boundary"),
        Variant("dv-short", "d_v (plant and controller)", "0.2 m",
                both={"plant.d_v": 0.2, "controller.d_v": 0.2}, note="a shorter arm: moments cost more"),
        Variant("dv-long", "d_v (plant and controller)", "0.5 m",
                both={"plant.d_v": 0.5, "controller.d_v": 0.5}, note="a longer arm: moments cost less"),
        Variant("mass-exact", "nominal_m", f"{plant.m:g} kg (exact)", both={"controller.nominal_m": plant.m},
                note=f"no mass error (the scenario: {m_hat:g} kg)"),
        Variant("mass-1pc", "nominal_m", f"{plant.m * 1.01:g} kg (+1 %)",
                both={"controller.nominal_m": plant.m * 1.01}, note="a larger mass error"),
        Variant("K-half", "K", "0.5 x scenario", both={"controller.K": scaled(K, 0.5)},
                note="the FMU default"),
        Variant("K-double", "K", "2 x scenario", both={"controller.K": scaled(K, 2.0)}),
        Variant("no-disturbance", "disturbance", "off", both={"current.disturbance_enabled": False},
                note="current only"),
        Variant("disturbance-double", "disturbance", "2 x std", both={"current.disturbance_std": scaled(dist, 2.0)}),
    ]
    return out
