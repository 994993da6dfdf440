"""Build the project's FMUs with pythonfmu and complete what pythonfmu leaves out.

``build_fmu`` turns one slave script (``fmus/<component>/<name>.py``) into
``build/fmus/<ModelName>.fmu``:

1. **Vendoring without collisions.** A pythonfmu FMU runs in the host's Python
   interpreter and shares ``sys.modules`` with every other FMU of the process
   (docs/design.md section 3). The shared model package ``odin_model`` is therefore
   copied, whole (every file of every subpackage), into the FMU's resources under a
   name unique to the model and to the content, ``odin_model_<model>_<hash>``, and
   the slave module is renamed the same way; the script's ``odin_model`` imports are
   rewritten to match. The package must use relative imports only: an absolute
   ``odin_model`` import inside it would reach the host's copy, so the build fails on
   one, and it fails if the copy differs from the package. Two FMUs, or two versions
   of one FMU, never import each other's copy.
2. **ModelStructure.** pythonfmu 0.7 lists outputs without dependencies and writes
   no ``InitialUnknowns``, so ``fmpy validate`` reports a problem for every FMU it
   builds. We rewrite ``ModelStructure`` from the dependencies each slave declares
   (``OdinSlave.model_structure``, per output element): ``Outputs`` with their
   direct input dependencies (indices ascending; a name that is not an input
   fails the build), and ``InitialUnknowns`` for every calculated output (no
   ``dependencies`` attribute: they may depend on every parameter).
3. **Units.** Each Real gets its ``unit`` and the FMU a ``UnitDefinitions`` block
   with SI base-unit exponents.
4. **Reproducible identity.** The GUID is derived from the content hash, so the
   same sources give the same GUID, and a changed model a different one.
5. **Validation.** The result must pass ``fmpy.validation.validate_fmu`` with zero
   problems, or the build fails and leaves no FMU behind.
6. **OSP-IS file.** ``<ModelName>_OspModelDescription.xml`` with the FMU's variable
   groups is written beside it (:mod:`fmus.osp`).
"""

from __future__ import annotations

import hashlib
import importlib.util
import re
import shutil
import sys
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

import odin_model
from odin_model.names import UNIT_EXPONENTS

from . import FMUS
from .osp import write_osp_model_description

#: Namespace for the content-derived GUIDs.
GUID_NAMESPACE = uuid.UUID("5d6b0b1e-8d4f-4f0e-9a57-0d1a5a9c0d1e")
MODEL_PACKAGE = "odin_model"


class BuildError(RuntimeError):
    """An FMU could not be built or does not validate."""


@dataclass(frozen=True)
class BuiltFmu:
    model_name: str
    path: Path
    guid: str
    tag: str


PACKAGE_DIR = Path(odin_model.__file__).resolve().parent


def package_files() -> list[Path]:
    """Every file of the ``odin_model`` package, subpackages included, relative to it.

    Bytecode caches are left out; nothing else is.
    """
    return sorted(
        p.relative_to(PACKAGE_DIR) for p in PACKAGE_DIR.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".pyc", ".pyo")
    )


def content_tag(script: Path) -> str:
    """Hash of the slave script and the whole model package: identifies an FMU's sources."""
    h = hashlib.sha256()
    h.update(script.name.encode())
    h.update(script.read_bytes())
    for rel in package_files():
        h.update(rel.as_posix().encode())
        h.update((PACKAGE_DIR / rel).read_bytes())
    return h.hexdigest()[:10]


_ABSOLUTE_SELF_IMPORT = re.compile(rf"^\s*(from|import)\s+{MODEL_PACKAGE}\b", re.MULTILINE)


def copy_package(dest: Path) -> None:
    """Copy the whole ``odin_model`` package to ``dest``; :class:`BuildError` if it cannot be.

    Fails on an absolute ``odin_model`` import inside the package (the vendored copy
    would import the host's package) and if the copy is not file for file the package.
    """
    files = package_files()
    for rel in files:
        if rel.suffix == ".py" and _ABSOLUTE_SELF_IMPORT.search((PACKAGE_DIR / rel).read_text()):
            raise BuildError(f"{MODEL_PACKAGE}/{rel.as_posix()}: imports {MODEL_PACKAGE} by its "
                             f"absolute name; the package is vendored under another name, so "
                             f"it must use relative imports only")
    for rel in files:
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(PACKAGE_DIR / rel, target)
    copied = sorted(p.relative_to(dest) for p in dest.rglob("*") if p.is_file())
    if copied != files or any((dest / r).read_bytes() != (PACKAGE_DIR / r).read_bytes()
                              for r in files):
        raise BuildError(f"vendoring {MODEL_PACKAGE} into {dest} did not copy the package exactly")


_IMPORT_RE = re.compile(rf"^(\s*)(from|import)(\s+){MODEL_PACKAGE}\b", re.MULTILINE)


def vendor_sources(script: Path, model_name: str, workdir: Path) -> tuple[Path, Path, str]:
    """Copy the script and the model package into ``workdir`` under unique names.

    Returns the renamed script, the vendored package folder and the content tag.
    """
    tag = content_tag(script)
    unique = f"{model_name.lower()}_{tag}"
    package_name = f"{MODEL_PACKAGE}_{unique}"
    pkg_dir = workdir / package_name
    pkg_dir.mkdir()
    copy_package(pkg_dir)
    source = script.read_text()
    rewritten = _IMPORT_RE.sub(lambda m: f"{m.group(1)}{m.group(2)}{m.group(3)}{package_name}", source)
    if rewritten == source:
        raise BuildError(f"{script}: no 'odin_model' import found to vendor")
    new_script = workdir / f"{script.stem}_{unique}.py"
    new_script.write_text(rewritten)
    return new_script, pkg_dir, tag


def _load_slave(script: Path, model_name: str):
    """Import the vendored script from its folder and instantiate the slave class."""
    sys.path.insert(0, str(script.parent))
    try:
        spec = importlib.util.spec_from_file_location(script.stem, script)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        cls = getattr(module, model_name)
        return cls(instance_name="build")
    finally:
        sys.path.remove(str(script.parent))
        for name in [n for n in sys.modules if n.startswith(f"{MODEL_PACKAGE}_{model_name.lower()}_")]:
            del sys.modules[name]


def complete_model_description(xml_text: bytes, slave, guid: str) -> bytes:
    """Add units, a full ModelStructure and the GUID to pythonfmu's modelDescription.xml."""
    root = ET.fromstring(xml_text)
    root.set("guid", "{" + guid + "}")
    root.set("generationDateAndTime", "1970-01-01T00:00:00Z")  # reproducible builds
    root.set("variableNamingConvention", "structured")

    variables = root.find("ModelVariables")
    index = {sv.get("name"): i + 1 for i, sv in enumerate(variables)}
    units = slave.units()
    used_units = sorted({units[n] for n in units})
    for sv in variables:
        real = sv.find("Real")
        if real is not None and sv.get("name") in units:
            real.set("unit", units[sv.get("name")])

    unknown_units = [u for u in used_units if u not in UNIT_EXPONENTS]
    if unknown_units:
        raise BuildError(f"{slave.modelName}: units without a definition: {unknown_units}")
    unit_defs = ET.Element("UnitDefinitions")
    for u in used_units:
        unit = ET.SubElement(unit_defs, "Unit", name=u)
        exps = UNIT_EXPONENTS[u]
        if exps:
            ET.SubElement(unit, "BaseUnit", {k: str(v) for k, v in exps.items()})
    cs = root.find("CoSimulation")
    root.insert(list(root).index(cs) + 1, unit_defs)

    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    deps = slave.model_structure()
    outputs = [sv.get("name") for sv in variables if sv.get("causality") == "output"]
    missing = set(outputs) ^ set(deps)
    if missing:
        raise BuildError(f"{slave.modelName}: outputs without declared dependencies: {sorted(missing)}")
    inputs = {sv.get("name") for sv in variables if sv.get("causality") == "input"}
    for name in outputs:
        not_inputs = [d for d in deps[name] if d not in inputs]
        if not_inputs:
            raise BuildError(f"{slave.modelName}: {name} depends on non-inputs {not_inputs}")
    if outputs:
        out_node = ET.SubElement(structure, "Outputs")
        for name in outputs:
            dep_idx = " ".join(str(i) for i in sorted(index[d] for d in deps[name]))
            ET.SubElement(out_node, "Unknown", index=str(index[name]), dependencies=dep_idx)
        init_node = ET.SubElement(structure, "InitialUnknowns")
        for name in outputs:
            ET.SubElement(init_node, "Unknown", index=str(index[name]))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def build_fmu(model_name: str, dest_dir: Path) -> BuiltFmu:
    """Build, complete and validate one FMU into ``dest_dir``; returns where it went."""
    from fmpy.validation import validate_fmu
    from pythonfmu.builder import FmuBuilder

    script = FMUS[model_name].script
    dest_dir = Path(dest_dir)
    dest_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="odin_build_") as tmp:
        tmp = Path(tmp)
        src = tmp / "src"
        src.mkdir()
        vscript, pkg_dir, tag = vendor_sources(script, model_name, src)
        raw = FmuBuilder.build_FMU(vscript, dest=tmp / "raw", project_files=[pkg_dir])
        sys.modules.pop(vscript.stem, None)
        slave = _load_slave(vscript, model_name)
        guid = str(uuid.uuid5(GUID_NAMESPACE, f"{model_name}:{tag}"))
        staged = tmp / f"{model_name}.fmu"
        with zipfile.ZipFile(raw) as zin, zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                data = zin.read(item.filename)
                if item.filename == "modelDescription.xml":
                    data = complete_model_description(data, slave, guid)
                zout.writestr(item.filename, data)
        problems = validate_fmu(str(staged))
        if problems:
            raise BuildError(f"{model_name}: fmpy validate found problems:\n  " + "\n  ".join(problems))
        target = dest_dir / f"{model_name}.fmu"
        shutil.move(str(staged), target)
    write_osp_model_description(target)  # <ModelName>_OspModelDescription.xml beside it
    return BuiltFmu(model_name=model_name, path=target, guid="{" + guid + "}", tag=tag)


def build_all(dest_dir: Path, models: list[str] | None = None) -> list[BuiltFmu]:
    """Build every FMU of the project (or the named ones) into ``dest_dir``."""
    names = list(FMUS) if not models else models
    unknown = [m for m in names if m not in FMUS]
    if unknown:
        raise BuildError(f"unknown FMU(s) {unknown}; known: {sorted(FMUS)}")
    return [build_fmu(m, dest_dir) for m in names]
