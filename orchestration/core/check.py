"""Checks of a run's set-up against the FMUs' model descriptions: one module.

Every check that needs to know what the FMUs are (their variables, causalities, types,
units) is here, each returning a list of problems that name the instance and variable.
"""

from __future__ import annotations

from typing import Any

from .ssp.model import SSP_TYPE_OF, Connection, System, units_of, variable_unit


def check_connectors(system: System, model_descriptions: dict[str, Any]) -> list[str]:
    """Every declared connector that does not match its FMU variable (name, kind, type, unit).

    odin-cosim converts no units: a connector's unit must be the variable's (or a unit of
    the same definition under another name).
    """
    problems: list[str] = []
    for inst, comp in system.components.items():
        md = model_descriptions.get(inst)
        if md is None or not comp.connectors:
            continue
        variables = {v.name: v for v in md.modelVariables}
        fmu_units = units_of([md])
        for con in comp.connectors:
            v = variables.get(con.name)
            where = f"connector {inst}.{con.name}"
            if v is None:
                problems.append(f"{where}: the FMU has no variable {con.name!r}")
                continue
            if con.kind in ("input", "output", "parameter") and v.causality != con.kind:
                problems.append(f"{where}: kind {con.kind!r}, the FMU variable has causality "
                                f"{v.causality!r}")
            want = SSP_TYPE_OF.get(v.type, v.type)
            have = "Integer" if con.type == "Enumeration" else con.type
            if have != want:
                problems.append(f"{where}: type {con.type}, the FMU variable is {v.type}")
            unit = variable_unit(v)
            if con.unit and con.unit != unit:
                a, b = system.units.get(con.unit), fmu_units.get(unit or "")
                if not (a is not None and b is not None and a.same_quantity(b)):
                    problems.append(f"{where}: unit {con.unit!r}, the FMU variable's is "
                                    f"{unit!r} (odin-cosim converts no units)")
    return problems


def check_connections(
    system: System,
    model_descriptions: dict[str, Any],
    parameters: dict[str, dict[str, Any]] | None = None,
    allow_unconnected: bool = False,
) -> list[str]:
    """Every problem of the wiring, each naming the instance and variable.

    Checks: unknown instance, unknown variable, start not an output / end not an
    input, type mismatch, an input connected twice, an input left unconnected,
    parameters that the FMU does not have (``parameters`` defaults to the system's own)
    and declared connectors that do not match the FMU (:func:`check_connectors`).
    With ``allow_unconnected`` an unconnected input keeps its start value (or the
    value set as a parameter) instead of being an error.
    """
    if parameters is None:
        parameters = {n: c.parameters for n, c in system.components.items()}
    problems: list[str] = []
    variables = {
        name: {v.name: v for v in md.modelVariables} for name, md in model_descriptions.items()
    }
    driven: dict[tuple[str, str], Connection] = {}
    for con in system.connections:
        ends = []
        for inst, var, want in ((con.start, con.start_var, "output"), (con.end, con.end_var, "input")):
            if inst not in variables:
                problems.append(f"connection {con}: unknown instance {inst!r}")
                ends.append(None)
                continue
            v = variables[inst].get(var)
            if v is None:
                problems.append(f"connection {con}: {inst} has no variable {var!r}")
                ends.append(None)
                continue
            if v.causality != want:
                problems.append(f"connection {con}: {inst}.{var} has causality {v.causality!r}, expected {want!r}")
            ends.append(v)
        if all(ends) and ends[0].type != ends[1].type:
            problems.append(f"connection {con}: type mismatch {ends[0].type} -> {ends[1].type}")
        key = (con.end, con.end_var)
        if key in driven:
            problems.append(f"input {con.end}.{con.end_var} connected twice: from {driven[key]} and {con}")
        else:
            driven[key] = con
    for inst, vs in variables.items():
        for v in vs.values():
            if not allow_unconnected and v.causality == "input" and (inst, v.name) not in driven:
                problems.append(f"input {inst}.{v.name} is not connected")
        for pname in parameters.get(inst, {}):
            v = vs.get(pname)
            if v is None:
                problems.append(f"component {inst}: FMU has no variable {pname!r} to set")
            elif v.causality not in ("parameter", "input") and v.initial != "exact":
                problems.append(f"component {inst}: {pname!r} has causality {v.causality!r}; cannot be set")
    problems += check_connectors(system, model_descriptions)
    return problems
