"""Checks of built FMUs: fmpy's validation plus the project's interface contract.

``check_fmu`` returns a list of problems (empty: fine), in the style of
``fmpy.validation.validate_fmu``.
"""

from __future__ import annotations

from pathlib import Path

from odin_model import names

#: Interface contract of DESIGN.md section 1: model name -> (inputs, outputs) vectors.
INTERFACES: dict[str, tuple[tuple[names.Vector, ...], tuple[names.Vector, ...]]] = {
    "OdinPlant": (
        (names.THRUST, names.CURRENT_NED, names.DISTURBANCE),
        (names.ETA, names.NU, names.TAU, names.THRUST_APPLIED),
    ),
    "LawnmowerReference": (
        (),
        (names.ETA_D, names.ETA_D_DOT, names.ETA_D_DDOT, names.REGION_SCALE),
    ),
    "RegionHinfController": (
        (names.ETA, names.NU, names.ETA_D, names.ETA_D_DOT, names.ETA_D_DDOT, names.REGION_SCALE),
        (names.THRUST, names.TAU, names.E_B, names.R_FILTERED),
    ),
    "RegionTrackingController": (
        (names.ETA, names.NU, names.ETA_D, names.ETA_D_DOT, names.ETA_D_DDOT, names.REGION_SCALE),
        (names.THRUST, names.TAU, names.E_B, names.R_FILTERED),
    ),
    "OceanCurrent": ((), (names.CURRENT_NED, names.DISTURBANCE)),
}


def check_fmu(path: str | Path) -> list[str]:
    """fmpy's validation, then the interface contract and unit presence."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    path = Path(path)
    if not path.is_file():
        return [f"{path}: no such FMU file"]
    problems = [f"{path.name}: {p}" for p in validate_fmu(str(path))]
    if problems:
        return problems
    md = read_model_description(str(path))
    by_name = {v.name: v for v in md.modelVariables}
    for v in md.modelVariables:
        if v.type == "Real" and v.causality in ("input", "output", "parameter") and not v.unit:
            problems.append(f"{path.name}: variable {v.name} has no unit")
    if md.coSimulation is None:
        problems.append(f"{path.name}: not a co-simulation FMU")
    contract = INTERFACES.get(md.modelName)
    if contract is not None:
        for causality, vectors in zip(("input", "output"), contract):
            for vec in vectors:
                for el in vec.elements():
                    var = by_name.get(el)
                    if var is None:
                        problems.append(f"{path.name}: missing {causality} {el} (DESIGN.md section 1)")
                    elif var.causality != causality:
                        problems.append(
                            f"{path.name}: {el} has causality {var.causality}, expected {causality}"
                        )
    return problems
