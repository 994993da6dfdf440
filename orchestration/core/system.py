"""A co-simulation system as data: components, their FMUs, and the connections.

The exchange format is SSP 1.0 (``SystemStructure.ssd``), which libcosim and Ecos
read as well. :func:`read_ssd` parses the subset we use (components with an FMU
``source``, inline parameter bindings, connections, the default experiment and
the OSP fixed-step annotation); :func:`write_ssd` writes it back.

FMU sources are resolved relative to the SSD file, as SSP prescribes; a bare file
name that is not found there is looked up in the build folder (``build/fmus``),
so the shipped systems name FMUs as ``OdinPlant.fmu`` (the FMU folder is
:func:`orchestration.config.fmu_dir`).

:func:`check_connections` checks a system against the FMUs' model descriptions
before anything runs and reports every problem with its name.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from .. import config
from ..errors import SystemFileError

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
NS = {"ssd": SSD_NS, "ssc": SSC_NS, "ssv": SSV_NS, "osp": OSP_NS}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)

FMU_MIME = "application/x-fmu-sharedlibrary"
#: Name of every inline parameter set written by :func:`write_ssd`. One common name:
#: Ecos applies one parameter set, chosen by name, to all components.
PARAMETER_SET = "parameters"


@dataclass
class Component:
    """One FMU instance of the system."""

    name: str
    source: str
    parameters: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Connection:
    """``start.variable -> end.variable`` (an output to an input)."""

    start: str
    start_var: str
    end: str
    end_var: str

    def __str__(self) -> str:
        return f"{self.start}.{self.start_var} -> {self.end}.{self.end_var}"


@dataclass
class System:
    """Components (in declaration order) and connections; ``base`` resolves sources."""

    name: str
    components: dict[str, Component]
    connections: list[Connection]
    base: Path = Path(".")
    step: float | None = None
    start_time: float | None = None
    stop_time: float | None = None

    def fmu_path(self, name: str) -> Path:
        """Resolve the FMU file of component ``name``."""
        source = self.components[name].source
        path = (self.base / source) if not Path(source).is_absolute() else Path(source)
        if path.is_file():
            return path
        fallback = config.fmu_dir() / Path(source).name
        if fallback.is_file():
            return fallback
        raise SystemFileError(
            f"component {name!r}: FMU {source!r} not found (looked in {path} and {fallback}); "
            f"run 'odin-cosim build' first"
        )

    def with_source(self, name: str, source: str) -> "System":
        """A copy with one component's FMU replaced (e.g. swapping the controller)."""
        if name not in self.components:
            raise SystemFileError(f"unknown component {name!r}; components: {list(self.components)}")
        comps = {
            n: Component(c.name, source if n == name else c.source, dict(c.parameters))
            for n, c in self.components.items()
        }
        return System(self.name, comps, list(self.connections), self.base, self.step,
                      self.start_time, self.stop_time)


def _q(tag: str) -> str:
    prefix, local = tag.split(":")
    return f"{{{NS[prefix]}}}{local}"


def _parse_value(elem: ET.Element) -> Any:
    kind = elem.tag.split("}")[1]
    value = elem.get("value")
    if kind == "Real":
        return float(value)
    if kind == "Integer":
        return int(value)
    if kind == "Boolean":
        return value.strip().lower() in ("true", "1")
    return value


def read_ssd(path: str | Path) -> System:
    """Read a ``SystemStructure.ssd`` file, or an ``.ssp`` archive (extracted next to it)."""
    path = Path(path)
    if not path.is_file():
        raise SystemFileError(f"system file {path} does not exist")
    if path.suffix == ".ssp":
        target = path.with_suffix(".ssp.d")
        with zipfile.ZipFile(path) as z:
            z.extractall(target)
        path = target / "SystemStructure.ssd"
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise SystemFileError(f"{path}: not valid XML: {exc}") from None
    if root.tag != _q("ssd:SystemStructureDescription"):
        raise SystemFileError(f"{path}: root element is not ssd:SystemStructureDescription")
    sys_el = root.find("ssd:System", NS)
    if sys_el is None:
        raise SystemFileError(f"{path}: no ssd:System element")
    components: dict[str, Component] = {}
    for comp in sys_el.findall("ssd:Elements/ssd:Component", NS):
        name, source = comp.get("name"), comp.get("source")
        if not name or not source:
            raise SystemFileError(f"{path}: a component lacks a name or a source")
        if name in components:
            raise SystemFileError(f"{path}: component name {name!r} used twice")
        params: dict[str, Any] = {}
        for p in comp.findall("ssd:ParameterBindings/ssd:ParameterBinding/"
                              "ssd:ParameterValues/ssv:ParameterSet/ssv:Parameters/ssv:Parameter", NS):
            value_el = next(iter(p), None)
            if value_el is None:
                raise SystemFileError(f"{path}: parameter {name}.{p.get('name')} has no value")
            params[p.get("name")] = _parse_value(value_el)
        components[name] = Component(name, source, params)
    connections = [
        Connection(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        for c in sys_el.findall("ssd:Connections/ssd:Connection", NS)
    ]
    step = start = stop = None
    de = root.find("ssd:DefaultExperiment", NS)
    if de is not None:
        start = float(de.get("startTime")) if de.get("startTime") else None
        stop = float(de.get("stopTime")) if de.get("stopTime") else None
        fsa = de.find(".//osp:FixedStepAlgorithm", NS)
        if fsa is not None and fsa.get("baseStepSize"):
            step = float(fsa.get("baseStepSize"))
    return System(sys_el.get("name") or root.get("name") or path.stem, components, connections,
                  path.parent, step, start, stop)


def _value_element(parent: ET.Element, value: Any) -> None:
    if isinstance(value, bool):
        ET.SubElement(parent, _q("ssv:Boolean"), value="true" if value else "false")
    elif isinstance(value, int):
        ET.SubElement(parent, _q("ssv:Integer"), value=str(value))
    elif isinstance(value, float):
        ET.SubElement(parent, _q("ssv:Real"), value=repr(value))
    else:
        ET.SubElement(parent, _q("ssv:String"), value=str(value))


def write_ssd(system: System, path: str | Path, sources: dict[str, str] | None = None) -> Path:
    """Write ``system`` as an SSP 1.0 ``SystemStructure.ssd``.

    ``sources`` overrides component sources (e.g. ``resources/OdinPlant.fmu`` inside
    an ``.ssp``). Parameter values are written inline as ``ssv:ParameterSet``; the
    fixed step goes both into ``ssd:DefaultExperiment`` and into the OSP annotation
    ``osp:FixedStepAlgorithm baseStepSize`` that libcosim reads.
    """
    path = Path(path)
    root = ET.Element(_q("ssd:SystemStructureDescription"), version="1.0", name=system.name)
    sys_el = ET.SubElement(root, _q("ssd:System"), name=system.name)
    elements = ET.SubElement(sys_el, _q("ssd:Elements"))
    for comp in system.components.values():
        src = (sources or {}).get(comp.name, comp.source)
        c = ET.SubElement(elements, _q("ssd:Component"), name=comp.name, type=FMU_MIME, source=src)
        if comp.parameters:
            pb = ET.SubElement(ET.SubElement(c, _q("ssd:ParameterBindings")), _q("ssd:ParameterBinding"))
            ps = ET.SubElement(ET.SubElement(pb, _q("ssd:ParameterValues")), _q("ssv:ParameterSet"),
                               version="1.0", name=PARAMETER_SET)
            params = ET.SubElement(ps, _q("ssv:Parameters"))
            for pname, value in comp.parameters.items():
                _value_element(ET.SubElement(params, _q("ssv:Parameter"), name=pname), value)
    conns = ET.SubElement(sys_el, _q("ssd:Connections"))
    for con in system.connections:
        ET.SubElement(conns, _q("ssd:Connection"), startElement=con.start, startConnector=con.start_var,
                      endElement=con.end, endConnector=con.end_var)
    de_attrs = {}
    if system.start_time is not None:
        de_attrs["startTime"] = repr(float(system.start_time))
    if system.stop_time is not None:
        de_attrs["stopTime"] = repr(float(system.stop_time))
    de = ET.SubElement(root, _q("ssd:DefaultExperiment"), de_attrs)
    if system.step is not None:
        ann = ET.SubElement(ET.SubElement(de, _q("ssd:Annotations")), _q("ssc:Annotation"),
                            type="com.opensimulationplatform")
        alg = ET.SubElement(ann, _q("osp:Algorithm"))
        ET.SubElement(alg, _q("osp:FixedStepAlgorithm"), baseStepSize=repr(float(system.step)))
    ET.indent(root)
    path.parent.mkdir(parents=True, exist_ok=True)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path


def check_connections(
    system: System,
    model_descriptions: dict[str, Any],
    parameters: dict[str, dict[str, Any]] | None = None,
    allow_unconnected: bool = False,
) -> list[str]:
    """Every problem of the wiring, each naming the instance and variable.

    Checks: unknown instance, unknown variable, start not an output / end not an
    input, type mismatch, an input connected twice, an input left unconnected, and
    parameters that the FMU does not have (``parameters`` defaults to the system's own).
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
    return problems
