"""The project's FMUs: one pythonfmu slave script per component, and their build.

:data:`FMUS` is the registry, the one place that says which FMUs exist: model name ->
:class:`FmuSpec` (the slave script and the interface contract of docs/design.md
section 1). ``odin-cosim build`` (:mod:`fmus.build`) turns every entry into
``<fmu dir>/<ModelName>.fmu``; ``odin-cosim validate`` checks each built FMU against its
contract. Where the FMUs go is configuration (:func:`orchestration.config.fmu_dir`),
not a fact of this package.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from odin_model import names

HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class FmuSpec:
    """One FMU of the project.

    Attributes
    ----------
    model_name : str
        The FMU's ``modelName`` (and file name ``<model_name>.fmu``).
    script : Path
        The pythonfmu slave script that defines the class ``model_name``.
    role : str
        The component it plays in the closed loop (docs/design.md section 1).
    inputs, outputs : tuple of Vector
        The interface vectors every build must have, with this causality.
    """

    model_name: str
    script: Path
    role: str
    inputs: tuple[names.Vector, ...]
    outputs: tuple[names.Vector, ...]


_CONTROLLER_INPUTS = (names.ETA, names.NU, names.ETA_D, names.ETA_D_DOT, names.ETA_D_DDOT,
                      names.REGION_SCALE)
_CONTROLLER_OUTPUTS = (names.THRUST, names.TAU, names.E_B, names.R_FILTERED)

#: Model name -> FmuSpec. A new FMU adds its entry here (docs/architecture.md).
FMUS: dict[str, FmuSpec] = {
    spec.model_name: spec
    for spec in (
        FmuSpec("OdinPlant", HERE / "plant" / "odin_plant.py", "plant",
                (names.THRUST, names.CURRENT_NED, names.DISTURBANCE),
                (names.ETA, names.NU, names.TAU, names.THRUST_APPLIED)),
        FmuSpec("LawnmowerReference", HERE / "reference" / "lawnmower_reference.py", "reference",
                (), (names.ETA_D, names.ETA_D_DOT, names.ETA_D_DDOT, names.REGION_SCALE)),
        FmuSpec("RegionHinfController", HERE / "controller" / "region_hinf_controller.py",
                "controller", _CONTROLLER_INPUTS, _CONTROLLER_OUTPUTS),
        FmuSpec("RegionTrackingController", HERE / "controller" / "region_tracking_controller.py",
                "controller", _CONTROLLER_INPUTS, _CONTROLLER_OUTPUTS),
        FmuSpec("OceanCurrent", HERE / "current" / "ocean_current.py", "current",
                (), (names.CURRENT_NED, names.DISTURBANCE)),
    )
}
