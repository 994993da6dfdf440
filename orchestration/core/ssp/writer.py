"""Writing SSP 1.0 system files: :func:`write_ssd`, and edits of an ``.ssd`` tree in place.

:func:`write_ssd` writes a :class:`~.model.System` as a ``SystemStructure.ssd`` valid
against the SSP 1.0 XSD; :func:`set_connectors`, :func:`set_pin` and :func:`set_units`
change one part of a parsed file and leave the rest as it was (the controller swap of an
archive, :func:`orchestration.interop.ssp.swap_source`).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from ...errors import SystemFileError
from .model import (
    BASE_UNITS,
    FMU_ANNOTATION,
    FMU_MIME,
    NS,
    PARAMETER_SET,
    Connector,
    FmuPin,
    System,
    Unit,
    qname,
)
from .reader import read_units


def _value_element(parent: ET.Element, value: Any) -> None:
    if isinstance(value, bool):
        ET.SubElement(parent, qname("ssv:Boolean"), value="true" if value else "false")
    elif isinstance(value, int):
        ET.SubElement(parent, qname("ssv:Integer"), value=str(value))
    elif isinstance(value, float):
        ET.SubElement(parent, qname("ssv:Real"), value=repr(value))
    else:
        ET.SubElement(parent, qname("ssv:String"), value=str(value))



def _connector_element(parent: ET.Element, con: Connector) -> None:
    c = ET.SubElement(parent, qname("ssd:Connector"), name=con.name, kind=con.kind)
    if con.type == "Real" and con.unit:
        ET.SubElement(c, qname("ssc:Real"), unit=con.unit)
    elif con.type == "Enumeration":  # SSP needs the enumeration's name: we write Integers
        ET.SubElement(c, qname("ssc:Integer"))
    else:
        ET.SubElement(c, qname(f"ssc:{con.type}"))


def _unit_element(parent: ET.Element, unit: Unit) -> None:
    u = ET.SubElement(parent, qname("ssc:Unit"), name=unit.name)
    attrs = {k: str(getattr(unit, k)) for k in BASE_UNITS if getattr(unit, k)}
    if unit.factor != 1.0:
        attrs["factor"] = repr(float(unit.factor))
    if unit.offset != 0.0:
        attrs["offset"] = repr(float(unit.offset))
    ET.SubElement(u, qname("ssc:BaseUnit"), attrs)


def write_ssd(system: System, path: str | Path, sources: dict[str, str] | None = None) -> Path:
    """Write ``system`` as an SSP 1.0 ``SystemStructure.ssd`` (valid against the SSP 1.0 XSD).

    ``sources`` overrides component sources (e.g. ``resources/OdinPlant.fmu`` inside
    an ``.ssp``). Per component: its connectors (typed, Reals with their unit), its
    parameters inline as one ``ssv:ParameterSet`` named :data:`PARAMETER_SET`, and its
    pin as an ``org.odin-cosim.fmu`` annotation. The units the connectors use go into
    ``ssd:Units`` (definitions from ``system.units``, else the project's
    ``odin_model.names.UNIT_EXPONENTS``). The fixed step goes into the OSP annotation
    ``osp:FixedStepAlgorithm baseStepSize`` of ``ssd:DefaultExperiment`` that libcosim
    reads. Empty ``ssd:Elements``/``ssd:Connections`` are left out (the XSD requires at
    least one child).
    """
    path = Path(path)
    root = ET.Element(qname("ssd:SystemStructureDescription"), version="1.0", name=system.name)
    sys_el = ET.SubElement(root, qname("ssd:System"), name=system.name)
    if system.components:
        elements = ET.SubElement(sys_el, qname("ssd:Elements"))
    used_units: dict[str, str] = {}
    for comp in system.components.values():
        src = (sources or {}).get(comp.name, comp.source)
        c = ET.SubElement(elements, qname("ssd:Component"), name=comp.name, type=FMU_MIME, source=src)
        if comp.connectors:
            cons = ET.SubElement(c, qname("ssd:Connectors"))
            for con in comp.connectors:
                _connector_element(cons, con)
                if con.type == "Real" and con.unit:
                    used_units.setdefault(con.unit, f"{comp.name}.{con.name}")
        if comp.parameters:
            pb = ET.SubElement(ET.SubElement(c, qname("ssd:ParameterBindings")), qname("ssd:ParameterBinding"))
            ps = ET.SubElement(ET.SubElement(pb, qname("ssd:ParameterValues")), qname("ssv:ParameterSet"),
                               version="1.0", name=PARAMETER_SET)
            params = ET.SubElement(ps, qname("ssv:Parameters"))
            for pname, value in comp.parameters.items():
                _value_element(ET.SubElement(params, qname("ssv:Parameter"), name=pname), value)
        if comp.pin is not None:
            ann = ET.SubElement(ET.SubElement(c, qname("ssd:Annotations")), qname("ssc:Annotation"),
                                type=FMU_ANNOTATION)
            attrs = {k: v for k, v in (("sha256", comp.pin.sha256), ("guid", comp.pin.guid)) if v}
            ET.SubElement(ann, qname("odin:Fmu"), attrs)
    if system.connections:
        conns = ET.SubElement(sys_el, qname("ssd:Connections"))
        for con in system.connections:
            ET.SubElement(conns, qname("ssd:Connection"), startElement=con.start,
                          startConnector=con.start_var, endElement=con.end, endConnector=con.end_var)
    if used_units:
        units_el = ET.SubElement(root, qname("ssd:Units"))
        for uname, user in sorted(used_units.items()):
            unit = system.units.get(uname) or Unit.known(uname)
            if unit is None:
                raise SystemFileError(f"{path}: unit {uname!r} of connector {user} has no "
                                      f"definition (system.units or odin_model.names.UNIT_EXPONENTS)")
            _unit_element(units_el, replace(unit, name=uname))
    de_attrs = {}
    if system.start_time is not None:
        de_attrs["startTime"] = repr(float(system.start_time))
    if system.stop_time is not None:
        de_attrs["stopTime"] = repr(float(system.stop_time))
    de = ET.SubElement(root, qname("ssd:DefaultExperiment"), de_attrs)
    if system.step is not None:
        ann = ET.SubElement(ET.SubElement(de, qname("ssd:Annotations")), qname("ssc:Annotation"),
                            type="com.opensimulationplatform")
        alg = ET.SubElement(ann, qname("osp:Algorithm"))
        ET.SubElement(alg, qname("osp:FixedStepAlgorithm"), baseStepSize=repr(float(system.step)))
    ET.indent(root)
    path.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path


# ----------------------------------------------------------------------------- editing
def set_connectors(comp_el: ET.Element, connectors: list[Connector]) -> None:
    """Replace the ``ssd:Connectors`` of an ``ssd:Component`` element (SSP puts them first)."""
    for old in comp_el.findall("ssd:Connectors", NS):
        comp_el.remove(old)
    if connectors:
        el = ET.Element(qname("ssd:Connectors"))
        for con in connectors:
            _connector_element(el, con)
        comp_el.insert(0, el)


def set_pin(comp_el: ET.Element, pin: FmuPin | None) -> None:
    """Replace the ``org.odin-cosim.fmu`` annotation (the FMU pin) of an ``ssd:Component``."""
    anns = comp_el.find("ssd:Annotations", NS)
    if anns is not None:
        for ann in anns.findall("ssc:Annotation", NS):
            if ann.get("type") == FMU_ANNOTATION:
                anns.remove(ann)
        if not len(anns):
            comp_el.remove(anns)
            anns = None
    if pin is None:
        return
    if anns is None:
        anns = ET.SubElement(comp_el, qname("ssd:Annotations"))  # last, as the schema wants
    ann = ET.SubElement(anns, qname("ssc:Annotation"), type=FMU_ANNOTATION)
    ET.SubElement(ann, qname("odin:Fmu"), {k: v for k, v in (("sha256", pin.sha256),
                                                          ("guid", pin.guid)) if v})


def set_units(root: ET.Element, known: dict[str, Unit], where: str = "SystemStructure.ssd") -> None:
    """Rewrite the ``ssd:Units`` of an SSD root to define exactly the units its connectors use.

    Definitions from ``known``, else the file's own, else the project's
    (``odin_model.names.UNIT_EXPONENTS``); a unit without any is a SystemFileError.
    """
    own = read_units(root, where)
    used: dict[str, Unit] = {}
    for real in root.iterfind(".//ssd:Connector/ssc:Real", NS):
        name = real.get("unit")
        if name and name not in used:
            unit = known.get(name) or own.get(name) or Unit.known(name)
            if unit is None:
                raise SystemFileError(f"{where}: unit {name!r} of a connector has no definition")
            used[name] = replace(unit, name=name)
    for old in root.findall("ssd:Units", NS):
        root.remove(old)
    if used:
        el = ET.Element(qname("ssd:Units"))
        for name in sorted(used):
            _unit_element(el, used[name])
        after = [i for i, c in enumerate(root) if c.tag in (qname("ssd:System"), qname("ssd:Enumerations"))]
        root.insert(after[-1] + 1 if after else 0, el)
