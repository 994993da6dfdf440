"""The project's FMUs: one pythonfmu slave script per component, and their build.

``FMU_SOURCES`` maps each model name to its slave script; ``odin-cosim build``
(:mod:`fmus.build`) turns every entry into ``build/fmus/<ModelName>.fmu``.
"""

from __future__ import annotations

import os
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: Root of the source tree (an editable install keeps it).
PROJECT_ROOT = HERE.parent
#: Where ``odin-cosim build`` writes FMUs; override with ODIN_COSIM_FMU_DIR.
FMUS_DIR = Path(os.environ.get("ODIN_COSIM_FMU_DIR", PROJECT_ROOT / "build" / "fmus"))

#: Model name -> slave script. Later components add their line here.
FMU_SOURCES: dict[str, Path] = {
    "OdinPlant": HERE / "plant" / "odin_plant.py",
    "LawnmowerReference": HERE / "reference" / "lawnmower_reference.py",
    "RegionHinfController": HERE / "controller" / "region_hinf_controller.py",
    "RegionTrackingController": HERE / "controller" / "region_tracking_controller.py",
    "OceanCurrent": HERE / "current" / "ocean_current.py",
}
