"""A co-simulation system as data: components, their FMUs, connectors and connections.

The exchange format is SSP 1.0 (``SystemStructure.ssd``), which libcosim and Ecos
read as well. :func:`read_ssd` parses the subset we use (components with an FMU
``source``, their connectors with types and units, parameter bindings inline or in an
``.ssv`` file, connections, the units, the default experiment and the OSP fixed-step
annotation); :func:`write_ssd` writes it back, valid against the SSP 1.0 XSD.

**Archives.** An ``.ssp`` is unpacked into a private temporary folder of its own
(:mod:`orchestration.core.archive`: limits, no zip slip, no links), which the
:class:`System` owns: :meth:`System.close` removes it (also ``with read_ssd(p) as
system:``; the master's ``close`` closes its system), as does garbage collection.

**Where FMUs come from** (:meth:`System.fmu_path`). A component's ``source`` from a
system file is resolved

* in an ``.ssp``: inside the archive only. A missing FMU is an error naming the
  component: an archive is meant to freeze its FMUs, so nothing is taken from elsewhere;
* in a ``.ssd`` file (or an unpacked SSP folder): relative to the file's folder, as SSP
  prescribes; a bare file name that is not there is looked up in the FMU folder
  (:func:`orchestration.config.fmu_dir`), so the shipped systems name their FMUs as
  ``OdinPlant.fmu`` (logged at INFO level, and :meth:`System.fmu_identity` says
  ``resolved_by="FMU folder"``).

An absolute ``source`` (or a ``file:`` URI), and one whose ``..`` leaves the folder of the
system file or the archive, is refused unless the file is read with
``allow_outside=True``: an FMU is native code that runs with the user's rights, so a
system file received from elsewhere could otherwise load and run any shared library of
the machine. Sources set by the caller (:meth:`System.with_source`, a scenario's
``[components]``, a :class:`System` built in code) are the caller's choice and are not
confined.

**FMU identity and pins.** :meth:`System.fmu_identity` gives each FMU's file, GUID (FMI
3.0: instantiation token) and SHA-256. A component of a system file may pin its FMU with
an annotation (:func:`export_ssp <orchestration.interop.ssp.export_ssp>` writes one for
every component)::

    <ssd:Component name="plant" source="resources/OdinPlant.fmu">
      ...
      <ssd:Annotations>
        <ssc:Annotation type="org.odin-cosim.fmu">
          <odin:Fmu xmlns:odin="urn:odin-cosim:ssp:1" sha256="9f2c...e1" guid="{eba3...}"/>
        </ssc:Annotation>
      </ssd:Annotations>
    </ssd:Component>

and a caller may pin (``read_ssd(path, pins={"plant": {"sha256": ...}})`` or
:meth:`System.with_pins`). A pinned FMU whose hash or GUID differs is refused before any
of its code is loaded, naming the component, the expected and the found value.

:func:`check_connections` checks a system against the FMUs' model descriptions
before anything runs and reports every problem with its name (connectors included:
odin-cosim converts no units, so a connector's unit must be its FMU variable's).
"""

from __future__ import annotations

import logging
import os
import re
import zipfile
from collections.abc import Iterable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlparse
from xml.etree import ElementTree as ET

from .. import config
from ..errors import SystemFileError
from .archive import SSD_NAME, ArchiveLimits, Extraction, extract_archive
from .files import file_sha256

log = logging.getLogger("odin_cosim.system")

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
#: Namespace of odin-cosim's own annotations (the FMU pins).
ODIN_NS = "urn:odin-cosim:ssp:1"
NS = {"ssd": SSD_NS, "ssc": SSC_NS, "ssv": SSV_NS, "osp": OSP_NS, "odin": ODIN_NS}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)

FMU_MIME = "application/x-fmu-sharedlibrary"
#: ``type`` of the component annotation that pins the FMU (``odin:Fmu sha256 guid``).
FMU_ANNOTATION = "org.odin-cosim.fmu"
#: Name of every inline parameter set written by :func:`write_ssd`. One common name:
#: Ecos applies one parameter set, chosen by name, to all components.
PARAMETER_SET = "parameters"
#: The SI base units of an SSP (and FMI) unit definition, in the schema's order.
BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
#: SSP connector types.
CONNECTOR_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")
#: FMI variable type -> SSP connector type.
SSP_TYPE_OF = {"Real": "Real", "Float64": "Real", "Float32": "Real", "Integer": "Integer",
               "Int8": "Integer", "Int16": "Integer", "Int32": "Integer", "Int64": "Integer",
               "UInt8": "Integer", "UInt16": "Integer", "UInt32": "Integer", "UInt64": "Integer",
               "Enumeration": "Integer", "Boolean": "Boolean", "String": "String",
               "Binary": "Binary"}
_SHA256 = re.compile(r"^[0-9a-f]{64}$")


# ----------------------------------------------------------------------------- data
@dataclass(frozen=True)
class Unit:
    """An SSP 1.0 / FMI unit: SI base-unit exponents; value in SI = factor * value + offset."""

    name: str
    kg: int = 0
    m: int = 0
    s: int = 0
    A: int = 0
    K: int = 0
    mol: int = 0
    cd: int = 0
    rad: int = 0
    factor: float = 1.0
    offset: float = 0.0

    def same_quantity(self, other: Unit) -> bool:
        """Same exponents, factor and offset (the names may differ)."""
        return all(getattr(self, f.name) == getattr(other, f.name) for f in fields(self)
                   if f.name != "name")

    @classmethod
    def known(cls, name: str) -> Unit | None:
        """The unit ``name`` of the project's FMUs (``odin_model.names.UNIT_EXPONENTS``)."""
        from odin_model.names import UNIT_EXPONENTS

        exps = UNIT_EXPONENTS.get(name)
        return None if exps is None else cls(name, **exps)

    @classmethod
    def from_fmi(cls, unit: Any) -> Unit:
        """From an fmpy ``Unit`` of a model description's ``UnitDefinitions``."""
        base = unit.baseUnit
        if base is None:
            return cls(unit.name)
        return cls(unit.name, **{k: int(getattr(base, k) or 0) for k in BASE_UNITS},
                   factor=float(base.factor), offset=float(base.offset))


@dataclass(frozen=True)
class Connector:
    """An ``ssd:Connector``: a variable of the component, with its type and unit."""

    name: str
    kind: str                 # input, output, parameter, calculatedParameter, inout
    type: str = "Real"        # one of CONNECTOR_TYPES
    unit: str | None = None


@dataclass(frozen=True)
class FmuPin:
    """What a component's FMU must be: its SHA-256 and/or GUID. ``origin`` says who pinned."""

    sha256: str | None = None
    guid: str | None = None
    origin: str = "caller"

    def __post_init__(self):
        if self.sha256 is not None:
            object.__setattr__(self, "sha256", str(self.sha256).strip().lower())
            if not _SHA256.match(self.sha256):
                raise SystemFileError(f"FMU pin ({self.origin}): sha256 must be 64 hexadecimal "
                                      f"digits, got {self.sha256!r}")
        if self.sha256 is None and not self.guid:
            raise SystemFileError(f"FMU pin ({self.origin}): give a sha256, a guid or both")


@dataclass(frozen=True)
class FmuIdentity:
    """The FMU a component runs: where it is, how it was found, its GUID and SHA-256."""

    path: Path
    origin: str               # for records: the file, or "archive.ssp!resources/X.fmu"
    resolved_by: str          # "archive", "system folder", "FMU folder", "outside (allowed)", "caller"
    guid: str
    sha256: str


@dataclass
class Component:
    """One FMU instance of the system.

    ``from_file``: the source was read from a system file (resolved by the rules of the
    module docstring); ``pin``: the system file's pin of the FMU.
    """

    name: str
    source: str
    parameters: dict[str, Any] = field(default_factory=dict)
    connectors: list[Connector] = field(default_factory=list)
    pin: FmuPin | None = None
    from_file: bool = False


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
    """Components (in declaration order) and connections; ``base`` resolves sources.

    A system read from an ``.ssp`` holds its :attr:`extraction` (a private temporary
    folder): :meth:`close` it when done (or use ``with``). ``path`` is the file the user
    named (the ``.ssd``, the folder or the ``.ssp``); ``pins`` are the caller's.
    """

    name: str
    components: dict[str, Component]
    connections: list[Connection]
    base: Path = Path(".")
    step: float | None = None
    start_time: float | None = None
    stop_time: float | None = None
    units: dict[str, Unit] = field(default_factory=dict)
    path: Path | None = None
    allow_outside: bool = False
    pins: dict[str, FmuPin] = field(default_factory=dict)
    extraction: Extraction | None = field(default=None, repr=False, compare=False)
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    # ------------------------------------------------------------------ lifetime
    @property
    def archive(self) -> Path | None:
        """The ``.ssp`` the system was read from, if any."""
        return self.extraction.archive if self.extraction is not None else None

    @property
    def closed(self) -> bool:
        return self.extraction is not None and self.extraction.closed

    def close(self) -> None:
        """Remove the archive's temporary folder (idempotent; nothing to do for an .ssd).

        Copies made by :meth:`with_source` and :meth:`with_pins` share the folder: closing
        one closes them all.
        """
        if self.extraction is not None:
            self.extraction.close()
        self._cache.clear()

    def __enter__(self) -> System:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ FMUs
    @property
    def _where(self) -> str:
        if self.archive is not None:
            return str(self.archive)
        return str(self.path) if self.path is not None else f"system {self.name!r}"

    def fmu_path(self, name: str) -> Path:
        """The FMU file of component ``name`` (module docstring), its pins checked."""
        path, resolved_by = self._resolve(name)
        if self.components[name].pin is not None or name in self.pins:
            self._check_pins(name, self._identity(name, path, resolved_by))
        return path

    def fmu_identity(self, name: str) -> FmuIdentity:
        """File, origin, how it was found, GUID and SHA-256 of component ``name``'s FMU."""
        path, resolved_by = self._resolve(name)
        ident = self._identity(name, path, resolved_by)
        self._check_pins(name, ident)
        return ident

    def identities(self) -> dict[str, FmuIdentity]:
        """:meth:`fmu_identity` of every component."""
        return {name: self.fmu_identity(name) for name in self.components}

    def _resolve(self, name: str) -> tuple[Path, str]:
        if name not in self.components:
            raise SystemFileError(f"{self._where}: unknown component {name!r}; components: "
                                  f"{list(self.components)}")
        if self.closed:
            raise SystemFileError(f"{self._where}: the system is closed (the archive's temporary "
                                  f"folder is removed); read it again")
        comp = self.components[name]
        source = comp.source
        if not comp.from_file:
            p = Path(source)
            path = p if p.is_absolute() else self.base / p
            if path.is_file():
                return path, "caller"
            fallback = config.fmu_dir() / p.name
            if fallback.is_file():
                return fallback, "FMU folder"
            raise SystemFileError(
                f"component {name!r}: FMU {source!r} not found (looked in {path} and {fallback}); "
                f"run 'odin-cosim build' first")
        archive = self.archive
        try:
            path, outside = source_target(source, self.base)
        except ValueError as exc:
            raise SystemFileError(f"{self._where}: component {name!r}: source {source!r}: {exc}") from None
        if outside and not self.allow_outside:
            scope = "the archive" if archive is not None else f"the folder of the system file ({self.base})"
            raise SystemFileError(
                f"{self._where}: component {name!r}: source {source!r} lies outside {scope}: "
                f"refused (read the file with allow_outside=True only if you trust it: an FMU "
                f"is native code that runs with your rights)")
        if path.is_file():
            return path, ("outside (allowed)" if outside else
                          "archive" if archive is not None else "system folder")
        if archive is not None:
            raise SystemFileError(
                f"{archive}: component {name!r}: FMU {source!r} is not in the archive (the FMUs "
                f"of an archive are never taken from anywhere else)")
        if _bare(source):
            fallback = config.fmu_dir() / source
            if fallback.is_file():
                if self._cache.get(("fallback", name)) != fallback:
                    self._cache[("fallback", name)] = fallback
                    log.info("%s: component %s: %s is not beside the system file; using %s "
                             "from the FMU folder", self._where, name, source, fallback)
                return fallback, "FMU folder"
            raise SystemFileError(
                f"{self._where}: component {name!r}: FMU {source!r} not found (looked in {path} "
                f"and {fallback}); run 'odin-cosim build' first")
        raise SystemFileError(f"{self._where}: component {name!r}: FMU {source!r} not found "
                              f"({path} does not exist)")

    def _origin(self, path: Path, resolved_by: str) -> str:
        if resolved_by == "archive":
            return f"{self.archive}!{path.relative_to(self.extraction.path).as_posix()}"
        return str(path)

    def _identity(self, name: str, path: Path, resolved_by: str) -> FmuIdentity:
        try:
            st = path.stat()
        except OSError as exc:
            raise SystemFileError(f"component {name!r}: cannot read {path} ({exc.strerror})") from None
        signature = (str(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
        cached = self._cache.get(("identity", name))
        if cached is not None and cached[0] == signature:
            return cached[1]
        ident = FmuIdentity(path, self._origin(path, resolved_by), resolved_by,
                            fmu_guid(path, f"component {name!r}"), file_sha256(path))
        self._cache[("identity", name)] = (signature, ident)
        return ident

    def _check_pins(self, name: str, ident: FmuIdentity) -> None:
        for pin in (self.components[name].pin, self.pins.get(name)):
            if pin is None:
                continue
            for what, want, found in (("SHA-256", pin.sha256, ident.sha256),
                                      ("GUID", pin.guid, ident.guid)):
                if want is not None and want != found:
                    raise SystemFileError(
                        f"{self._where}: component {name!r}: FMU {ident.origin} has {what} {found}, "
                        f"but the {pin.origin} pins {want}: refused")

    # ------------------------------------------------------------------ copies
    def with_source(self, name: str, source: str) -> System:
        """A copy with one component's FMU replaced (e.g. swapping the controller).

        The new source is the caller's (not confined); the component's connectors and
        the system file's pin belong to the old FMU and are dropped; the caller's pins stay.
        """
        if name not in self.components:
            raise SystemFileError(f"unknown component {name!r}; components: {list(self.components)}")
        comps = {
            n: (Component(c.name, source, dict(c.parameters)) if n == name else
                replace(c, parameters=dict(c.parameters), connectors=list(c.connectors)))
            for n, c in self.components.items()
        }
        return replace(self, components=comps, connections=list(self.connections),
                       units=dict(self.units), pins=dict(self.pins))

    def with_pins(self, pins: dict[str, Any] | None) -> System:
        """A copy with the caller's pins added: ``{instance: sha256}`` or
        ``{instance: {"sha256": ..., "guid": ...}}`` (or :class:`FmuPin`)."""
        merged = dict(self.pins)
        merged.update(parse_pins(pins, self.components, self._where))
        return replace(self, components=dict(self.components), connections=list(self.connections),
                       units=dict(self.units), pins=merged)


def parse_pins(pins: dict[str, Any] | None, components: Iterable[str], where: str) -> dict[str, FmuPin]:
    """``{instance: sha256 | {"sha256": .., "guid": ..} | FmuPin}`` -> ``{instance: FmuPin}``."""
    out: dict[str, FmuPin] = {}
    for inst, value in (pins or {}).items():
        if inst not in components:
            raise SystemFileError(f"{where}: pins for unknown component {inst!r}; components: "
                                  f"{list(components)}")
        try:
            if isinstance(value, FmuPin):
                out[inst] = value
            elif isinstance(value, str):
                out[inst] = FmuPin(sha256=value)
            elif isinstance(value, dict) and set(value) <= {"sha256", "guid"}:
                out[inst] = FmuPin(value.get("sha256"), value.get("guid"))
            else:
                raise SystemFileError(f"must be a SHA-256 string or a table with sha256 and/or "
                                      f"guid, got {value!r}")
        except SystemFileError as exc:
            raise SystemFileError(f"{where}: pin of component {inst!r}: {exc}") from None
    return out


def fmu_guid(path: Path, who: str = "FMU") -> str:
    """The ``guid`` (FMI 2.0) or ``instantiationToken`` (FMI 3.0) of an FMU file."""
    try:
        with zipfile.ZipFile(path) as z:
            root = ET.fromstring(z.read("modelDescription.xml"))
    except (zipfile.BadZipFile, KeyError, ET.ParseError, OSError, EOFError) as exc:
        raise SystemFileError(f"{who}: {path} is not an FMU (a zip holding modelDescription.xml): "
                              f"{exc}") from None
    return root.get("guid") or root.get("instantiationToken") or ""


def _bare(source: str) -> bool:
    """A plain file name: no folder, no URI scheme."""
    return "/" not in source and "\\" not in source and ":" not in source and source not in ("", ".", "..")


def source_target(source: str, base: Path) -> tuple[Path, bool]:
    """The file a system file's ``source`` names, and whether it lies outside ``base``.

    ``source`` is a relative path (to ``base``), an absolute path or a ``file:`` URI
    (SSP: a URI reference); other URI schemes are a ValueError. Checked on the names
    (``os.path.normpath``), not by following links: an archive holds no links.
    """
    if not source.strip():
        raise ValueError("empty")
    parsed = urlparse(source)
    if len(parsed.scheme) > 1:  # a drive letter is not a scheme
        if parsed.scheme != "file":
            raise ValueError(f"URI scheme {parsed.scheme!r} is not supported (a relative path "
                             f"or a file: URI)")
        if parsed.netloc not in ("", "localhost"):
            raise ValueError(f"a file: URI with a host ({parsed.netloc!r}) is not supported")
        target = Path(unquote(parsed.path))
    else:
        target = Path(source)
    base = Path(os.path.normpath(os.path.abspath(base)))
    full = Path(os.path.normpath(target if target.is_absolute() else base / target))
    return full, not (full == base or base in full.parents)


# ----------------------------------------------------------------------------- reading
def _q(tag: str) -> str:
    prefix, local = tag.split(":")
    return f"{{{NS[prefix]}}}{local}"


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _parse_value(elem: ET.Element, where: str, what: str) -> Any:
    kind = _local(elem.tag)
    value = elem.get("value")
    if value is None:
        raise SystemFileError(f"{where}: {what}: ssv:{kind} has no value attribute")
    try:
        if kind == "Real":
            return float(value)
        if kind == "Integer":
            return int(value)
        if kind == "Boolean":
            v = value.strip().lower()
            if v not in ("true", "false", "1", "0"):
                raise ValueError(value)
            return v in ("true", "1")
    except ValueError:
        raise SystemFileError(f"{where}: {what}: {value!r} is not an ssv:{kind} value") from None
    if kind in ("String", "Enumeration"):
        return value
    raise SystemFileError(f"{where}: {what}: ssv:{kind} values are not supported")


def _parameter_set(ps: ET.Element, where: str, comp: str, prefix: str) -> dict[str, Any]:
    params: dict[str, Any] = {}
    for p in ps.findall("ssv:Parameters/ssv:Parameter", NS):
        pname = p.get("name")
        if not pname:
            raise SystemFileError(f"{where}: component {comp!r}: a parameter without a name")
        value_el = next((c for c in p if c.tag.startswith(f"{{{SSV_NS}}}")), None)
        if value_el is None:
            raise SystemFileError(f"{where}: parameter {comp}.{pname} has no value")
        params[prefix + pname] = _parse_value(value_el, where, f"parameter {comp}.{pname}")
    return params


def _read_xml(path: Path, where: str) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise SystemFileError(f"{where}: not valid XML: {exc}") from None
    except OSError as exc:
        raise SystemFileError(f"{where}: cannot be read ({exc.strerror})") from None


def _bindings(comp_el: ET.Element, name: str, where: str, base: Path, archive: Path | None,
              allow_outside: bool) -> dict[str, Any]:
    params: dict[str, Any] = {}
    for binding in comp_el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        if binding.find("ssd:ParameterMapping", NS) is not None:
            raise SystemFileError(f"{where}: component {name!r}: ssd:ParameterMapping is not "
                                  f"supported by odin-cosim")
        btype = binding.get("type", "application/x-ssp-parameter-set")
        if btype != "application/x-ssp-parameter-set":
            raise SystemFileError(f"{where}: component {name!r}: parameter binding of type "
                                  f"{btype!r} is not supported")
        prefix = binding.get("prefix", "")
        source = binding.get("source")
        if source is not None:
            try:
                path, outside = source_target(source, base)
            except ValueError as exc:
                raise SystemFileError(f"{where}: component {name!r}: parameter source "
                                      f"{source!r}: {exc}") from None
            if outside and not allow_outside:
                raise SystemFileError(f"{where}: component {name!r}: parameter source {source!r} "
                                      f"lies outside {'the archive' if archive else base}: refused")
            if not path.is_file():
                raise SystemFileError(f"{where}: component {name!r}: parameter file {source!r} "
                                      f"not found{' in the archive' if archive else f' ({path})'}")
            swhere = f"{archive}!{source}" if archive else str(path)
            root = _read_xml(path, swhere)
            if root.tag != _q("ssv:ParameterSet"):
                raise SystemFileError(f"{swhere}: root element is not ssv:ParameterSet")
            params.update(_parameter_set(root, swhere, name, prefix))
        for ps in binding.findall("ssd:ParameterValues/ssv:ParameterSet", NS):
            params.update(_parameter_set(ps, where, name, prefix))
    return params


def _connectors(comp_el: ET.Element, name: str, where: str) -> list[Connector]:
    out = []
    for c in comp_el.findall("ssd:Connectors/ssd:Connector", NS):
        cname, kind = c.get("name"), c.get("kind")
        if not cname or not kind:
            raise SystemFileError(f"{where}: component {name!r}: a connector lacks a name or a kind")
        typed = next((t for t in c if t.tag.startswith(f"{{{SSC_NS}}}")
                      and _local(t.tag) in CONNECTOR_TYPES), None)
        out.append(Connector(cname, kind, _local(typed.tag) if typed is not None else "Real",
                             typed.get("unit") if typed is not None else None))
    return out


def _pin(comp_el: ET.Element, name: str, where: str) -> FmuPin | None:
    for ann in comp_el.findall("ssd:Annotations/ssc:Annotation", NS):
        if ann.get("type") != FMU_ANNOTATION:
            continue
        fmu = ann.find("odin:Fmu", NS)
        if fmu is None:
            raise SystemFileError(f"{where}: component {name!r}: annotation {FMU_ANNOTATION} "
                                  f"without an odin:Fmu element")
        try:
            return FmuPin(fmu.get("sha256"), fmu.get("guid"), origin="system file")
        except SystemFileError as exc:
            raise SystemFileError(f"{where}: component {name!r}: {exc}") from None
    return None


def _units(root: ET.Element, where: str) -> dict[str, Unit]:
    units: dict[str, Unit] = {}
    for u in root.findall("ssd:Units/ssc:Unit", NS):
        uname = u.get("name")
        base = u.find("ssc:BaseUnit", NS)
        if not uname or base is None:
            raise SystemFileError(f"{where}: an ssc:Unit lacks a name or an ssc:BaseUnit")
        try:
            units[uname] = Unit(uname, **{k: int(base.get(k, 0)) for k in BASE_UNITS},
                                factor=float(base.get("factor", 1.0)),
                                offset=float(base.get("offset", 0.0)))
        except ValueError:
            raise SystemFileError(f"{where}: unit {uname!r}: an exponent is not an integer or the "
                                  f"factor/offset not a number") from None
    return units


def _float_attr(el: ET.Element, attr: str, where: str) -> float | None:
    value = el.get(attr)
    if not value:
        return None
    try:
        return float(value)
    except ValueError:
        raise SystemFileError(f"{where}: {attr}={value!r} is not a number") from None


def read_ssd(path: str | Path, *, allow_outside: bool = False, pins: dict[str, Any] | None = None,
             limits: ArchiveLimits | None = None) -> System:
    """Read a ``SystemStructure.ssd`` file, a folder holding one, or an ``.ssp`` archive.

    Parameters
    ----------
    path : path
        ``.ssd`` file, SSP folder or ``.ssp`` (unpacked into a private temporary folder
        that the returned system owns: :meth:`System.close`, or ``with``).
    allow_outside : bool
        Let component and parameter sources name files outside the system file's folder
        (or the archive): absolute paths, ``file:`` URIs, ``..``. Off by default
        (module docstring: an FMU is native code).
    pins : dict, optional
        The caller's pins, ``{instance: sha256 | {"sha256": .., "guid": ..}}``.
    limits : ArchiveLimits, optional
        Limits of an archive (:class:`~orchestration.core.archive.ArchiveLimits`).

    Raises
    ------
    SystemFileError
        Naming the file (``archive.ssp!SystemStructure.ssd`` inside an archive) and what
        was expected.
    """
    path = Path(path)
    if not path.exists():
        raise SystemFileError(f"system file {path} does not exist")
    if path.is_file() and path.suffix.lower() == ".ssp":
        return read_extracted(extract_archive(path, limits), allow_outside=allow_outside, pins=pins)
    ssd_file = ssd_file_of(path)
    system = _read(ssd_file, str(ssd_file), None, allow_outside)
    system.path = path
    system.pins = parse_pins(pins, system.components, str(ssd_file))
    return system


def ssd_file_of(path: Path) -> Path:
    """The ``SystemStructure.ssd`` of a folder, or the file itself."""
    if path.is_dir():
        if not (path / SSD_NAME).is_file():
            raise SystemFileError(f"{path}: a folder without {SSD_NAME}")
        return path / SSD_NAME
    return path


def read_extracted(extraction: Extraction, *, allow_outside: bool = False,
                   pins: dict[str, Any] | None = None) -> System:
    """The system of an unpacked archive (:func:`~orchestration.core.archive.extract_archive`);
    the system owns the extraction from here on (closed on any error)."""
    where = f"{extraction.archive}!{SSD_NAME}"
    try:
        system = _read(extraction.path / SSD_NAME, where, extraction, allow_outside)
        system.path = extraction.archive
        system.pins = parse_pins(pins, system.components, where)
        return system
    except BaseException:
        extraction.close()
        raise


def _read(ssd_file: Path, where: str, extraction: Extraction | None, allow_outside: bool) -> System:
    root = _read_xml(ssd_file, where)
    if root.tag != _q("ssd:SystemStructureDescription"):
        raise SystemFileError(f"{where}: root element is not ssd:SystemStructureDescription")
    sys_el = root.find("ssd:System", NS)
    if sys_el is None:
        raise SystemFileError(f"{where}: no ssd:System element")
    base = extraction.path if extraction is not None else ssd_file.parent.resolve()
    archive = extraction.archive if extraction is not None else None
    elements = sys_el.find("ssd:Elements", NS)
    for child in (elements if elements is not None else []):
        if child.tag != _q("ssd:Component"):
            raise SystemFileError(f"{where}: ssd:{_local(child.tag)} in ssd:Elements is not "
                                  f"supported (only ssd:Component)")
    if sys_el.find("ssd:Connectors", NS) is not None:
        raise SystemFileError(f"{where}: connectors of the system itself are not supported")
    components: dict[str, Component] = {}
    for comp in sys_el.findall("ssd:Elements/ssd:Component", NS):
        name, source = comp.get("name"), comp.get("source")
        if not name or not source:
            raise SystemFileError(f"{where}: a component lacks a name or a source")
        if name in components:
            raise SystemFileError(f"{where}: component name {name!r} used twice")
        ctype = comp.get("type", FMU_MIME)
        if ctype != FMU_MIME:
            raise SystemFileError(f"{where}: component {name!r}: type {ctype!r} is not supported "
                                  f"(only {FMU_MIME})")
        components[name] = Component(
            name, source, _bindings(comp, name, where, base, archive, allow_outside),
            _connectors(comp, name, where), _pin(comp, name, where), from_file=True)
    connections = []
    for c in sys_el.findall("ssd:Connections/ssd:Connection", NS):
        ends = (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        if not all(ends):
            raise SystemFileError(f"{where}: a connection lacks startElement, startConnector, "
                                  f"endElement or endConnector (connections to the system's own "
                                  f"connectors are not supported)")
        connections.append(Connection(*ends))
    step = start = stop = None
    de = root.find("ssd:DefaultExperiment", NS)
    if de is not None:
        start = _float_attr(de, "startTime", where)
        stop = _float_attr(de, "stopTime", where)
        fsa = de.find(".//osp:FixedStepAlgorithm", NS)
        if fsa is not None:
            step = _float_attr(fsa, "baseStepSize", where)
    return System(sys_el.get("name") or root.get("name") or ssd_file.stem, components, connections,
                  base, step, start, stop, units=_units(root, where),
                  allow_outside=allow_outside, extraction=extraction)


# ----------------------------------------------------------------------------- writing
def _value_element(parent: ET.Element, value: Any) -> None:
    if isinstance(value, bool):
        ET.SubElement(parent, _q("ssv:Boolean"), value="true" if value else "false")
    elif isinstance(value, int):
        ET.SubElement(parent, _q("ssv:Integer"), value=str(value))
    elif isinstance(value, float):
        ET.SubElement(parent, _q("ssv:Real"), value=repr(value))
    else:
        ET.SubElement(parent, _q("ssv:String"), value=str(value))


def variable_unit(v: Any) -> str | None:
    """The unit of an fmpy model variable (its own, else its declared type's)."""
    if getattr(v, "unit", None):
        return v.unit
    declared = getattr(v, "declaredType", None)
    return getattr(declared, "unit", None) or None


def connectors_of(md: Any) -> list[Connector]:
    """A connector for every input and output of an FMU (fmpy ``ModelDescription``), typed
    and with the variable's unit, in model-description order."""
    return [Connector(v.name, v.causality, SSP_TYPE_OF.get(v.type, v.type),
                      variable_unit(v) if SSP_TYPE_OF.get(v.type) == "Real" else None)
            for v in md.modelVariables if v.causality in ("input", "output")]


def units_of(mds: Iterable[Any]) -> dict[str, Unit]:
    """Every unit definition of the FMUs (fmpy model descriptions)."""
    out: dict[str, Unit] = {}
    for md in mds:
        for u in md.unitDefinitions or []:
            out.setdefault(u.name, Unit.from_fmi(u))
    return out


def _connector_element(parent: ET.Element, con: Connector) -> None:
    c = ET.SubElement(parent, _q("ssd:Connector"), name=con.name, kind=con.kind)
    if con.type == "Real" and con.unit:
        ET.SubElement(c, _q("ssc:Real"), unit=con.unit)
    elif con.type == "Enumeration":  # SSP needs the enumeration's name: we write Integers
        ET.SubElement(c, _q("ssc:Integer"))
    else:
        ET.SubElement(c, _q(f"ssc:{con.type}"))


def _unit_element(parent: ET.Element, unit: Unit) -> None:
    u = ET.SubElement(parent, _q("ssc:Unit"), name=unit.name)
    attrs = {k: str(getattr(unit, k)) for k in BASE_UNITS if getattr(unit, k)}
    if unit.factor != 1.0:
        attrs["factor"] = repr(float(unit.factor))
    if unit.offset != 0.0:
        attrs["offset"] = repr(float(unit.offset))
    ET.SubElement(u, _q("ssc:BaseUnit"), attrs)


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
    root = ET.Element(_q("ssd:SystemStructureDescription"), version="1.0", name=system.name)
    sys_el = ET.SubElement(root, _q("ssd:System"), name=system.name)
    if system.components:
        elements = ET.SubElement(sys_el, _q("ssd:Elements"))
    used_units: dict[str, str] = {}
    for comp in system.components.values():
        src = (sources or {}).get(comp.name, comp.source)
        c = ET.SubElement(elements, _q("ssd:Component"), name=comp.name, type=FMU_MIME, source=src)
        if comp.connectors:
            cons = ET.SubElement(c, _q("ssd:Connectors"))
            for con in comp.connectors:
                _connector_element(cons, con)
                if con.type == "Real" and con.unit:
                    used_units.setdefault(con.unit, f"{comp.name}.{con.name}")
        if comp.parameters:
            pb = ET.SubElement(ET.SubElement(c, _q("ssd:ParameterBindings")), _q("ssd:ParameterBinding"))
            ps = ET.SubElement(ET.SubElement(pb, _q("ssd:ParameterValues")), _q("ssv:ParameterSet"),
                               version="1.0", name=PARAMETER_SET)
            params = ET.SubElement(ps, _q("ssv:Parameters"))
            for pname, value in comp.parameters.items():
                _value_element(ET.SubElement(params, _q("ssv:Parameter"), name=pname), value)
        if comp.pin is not None:
            ann = ET.SubElement(ET.SubElement(c, _q("ssd:Annotations")), _q("ssc:Annotation"),
                                type=FMU_ANNOTATION)
            attrs = {k: v for k, v in (("sha256", comp.pin.sha256), ("guid", comp.pin.guid)) if v}
            ET.SubElement(ann, _q("odin:Fmu"), attrs)
    if system.connections:
        conns = ET.SubElement(sys_el, _q("ssd:Connections"))
        for con in system.connections:
            ET.SubElement(conns, _q("ssd:Connection"), startElement=con.start,
                          startConnector=con.start_var, endElement=con.end, endConnector=con.end_var)
    if used_units:
        units_el = ET.SubElement(root, _q("ssd:Units"))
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


# ----------------------------------------------------------------------------- editing
def set_connectors(comp_el: ET.Element, connectors: list[Connector]) -> None:
    """Replace the ``ssd:Connectors`` of an ``ssd:Component`` element (SSP puts them first)."""
    for old in comp_el.findall("ssd:Connectors", NS):
        comp_el.remove(old)
    if connectors:
        el = ET.Element(_q("ssd:Connectors"))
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
        anns = ET.SubElement(comp_el, _q("ssd:Annotations"))  # last, as the schema wants
    ann = ET.SubElement(anns, _q("ssc:Annotation"), type=FMU_ANNOTATION)
    ET.SubElement(ann, _q("odin:Fmu"), {k: v for k, v in (("sha256", pin.sha256),
                                                          ("guid", pin.guid)) if v})


def set_units(root: ET.Element, known: dict[str, Unit], where: str = "SystemStructure.ssd") -> None:
    """Rewrite the ``ssd:Units`` of an SSD root to define exactly the units its connectors use.

    Definitions from ``known``, else the file's own, else the project's
    (``odin_model.names.UNIT_EXPONENTS``); a unit without any is a SystemFileError.
    """
    own = _units(root, where)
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
        el = ET.Element(_q("ssd:Units"))
        for name in sorted(used):
            _unit_element(el, used[name])
        after = [i for i, c in enumerate(root) if c.tag in (_q("ssd:System"), _q("ssd:Enumerations"))]
        root.insert(after[-1] + 1 if after else 0, el)


# ----------------------------------------------------------------------------- checks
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
