"""The layers of docs/architecture.md, read from the import statements of the code.

Expected values: the rules of docs/architecture.md (who may import whom, and that every
layer reaches the master and the plan through their public surface only) and "no import
circle between the project's modules". Every import counts, including the ones inside
functions: a lazy import is still a dependency. The packages and the scripts of
``benchmarks/`` and ``scripts/`` (run as files, nothing imports them) are read alike.

These are hand-written rather than import-linter contracts: import-linter reads
importable packages only (``benchmarks/`` and ``scripts/`` are folders of scripts), has no
contract for "no import circle between any two modules" (its acyclic contract is about
siblings of one package), and says nothing about attribute access, which the public
surface rule is about.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("odin_model", "fmus", "orchestration")
#: Folders of scripts that use the packages (nothing imports them).
SCRIPTS = ("benchmarks", "scripts")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES + SCRIPTS:
        for path in (ROOT / pkg).rglob("*.py"):
            out[_module_name(path)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Project modules imported by module ``name`` (resolved to modules, not names)."""
    tree = ast.parse(path.read_text())
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # "from pkg import mod" imports the module pkg.mod; "from mod import name" mod
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in MODULES else mod
                       for a in node.names]
        for t in targets:
            while t and t not in MODULES:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _layer(module: str) -> str:
    parts = module.split(".")
    if parts[0] != "orchestration" or len(parts) == 1:
        return parts[0]
    return f"orchestration.{parts[1]}"


#: layer -> the layers it may import (besides itself). docs/architecture.md.
ALLOWED = {
    "odin_model": set(),
    "fmus": {"odin_model"},
    "orchestration": {"odin_model", "fmus"},  # the package docstring module
    "orchestration.errors": set(),
    "orchestration.procs": set(),
    "orchestration.config": {"fmus", "odin_model", "orchestration.errors"},
    "orchestration.core": {"odin_model", "fmus", "orchestration.config", "orchestration.errors",
                           "orchestration.procs"},
    "orchestration.studies": {"odin_model", "fmus", "orchestration.config", "orchestration.errors",
                              "orchestration.procs", "orchestration.core"},
    "orchestration.campaign": {"odin_model", "fmus", "orchestration.config", "orchestration.errors",
                               "orchestration.procs", "orchestration.core",
                               "orchestration.studies.metrics"},
    "orchestration.interop": {"odin_model", "fmus", "orchestration.config", "orchestration.errors",
                              "orchestration.procs", "orchestration.core"},
    "orchestration.remote": {"odin_model", "fmus", "orchestration.config", "orchestration.errors",
                             "orchestration.procs", "orchestration.core"},
    "orchestration.jobs": {"odin_model", "fmus", "orchestration.config", "orchestration.errors",
                           "orchestration.procs", "orchestration.core", "orchestration.studies",
                           "orchestration.campaign"},
    "orchestration.cli": {"odin_model", "fmus", "orchestration.config", "orchestration.errors",
                          "orchestration.procs", "orchestration.core", "orchestration.studies",
                          "orchestration.campaign", "orchestration.interop", "orchestration.jobs",
                          "orchestration.remote"},
}
_EVERYTHING = set(ALLOWED) - {"orchestration"}
ALLOWED["benchmarks"] = set(_EVERYTHING)
ALLOWED["scripts"] = set(_EVERYTHING)


def _allowed(src: str, dst: str) -> bool:
    ls, ld = _layer(src), _layer(dst)
    if ls == ld:
        return True
    rules = ALLOWED[ls]
    return ld in rules or dst in rules


def test_every_module_is_in_a_known_layer():
    assert {_layer(m) for m in MODULES} <= set(ALLOWED)
    assert any(m.startswith("benchmarks.") for m in MODULES)   # the scripts are read too


def test_nothing_imports_the_scripts():
    users = sorted(m for m, deps in GRAPH.items() for d in deps
                   if _layer(d) in SCRIPTS and _layer(m) not in SCRIPTS)
    assert not users, f"{users} import benchmarks/ or scripts/"


def _private_names(path: Path) -> set[str]:
    """The private attributes a module's classes define (``self._x = ...``, ``def _x``)."""
    names = set()
    for cls in (n for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.ClassDef)):
        for node in ast.walk(cls):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and \
                    node.name.startswith("_") and not node.name.startswith("__"):
                names.add(node.name)
            if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) and \
                    isinstance(node.value, ast.Name) and node.value.id == "self" and \
                    node.attr.startswith("_") and not node.attr.startswith("__"):
                names.add(node.attr)
    return names


#: The modules whose objects other layers use through their public surface only.
SURFACES = ("orchestration.core.master", "orchestration.core.plan")


@pytest.mark.parametrize("module", sorted(m for m in MODULES if not m.startswith("orchestration.core")
                                          and m.split(".")[0] in ("orchestration",) + SCRIPTS))
def test_callers_use_the_public_surface_of_the_master_and_the_plan(module):
    private = set().union(*(_private_names(MODULES[s]) for s in SURFACES))
    bad = sorted({node.attr for node in ast.walk(ast.parse(MODULES[module].read_text()))
                  if isinstance(node, ast.Attribute) and node.attr in private
                  and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"))})
    assert not bad, (f"{module} reads {bad}, private to {', '.join(SURFACES)}; use their public "
                     f"surface (docs/architecture.md)")


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_follow_the_layers(module):
    bad = sorted(d for d in GRAPH[module] if not _allowed(module, d))
    assert not bad, f"{module} imports {bad}, which docs/architecture.md does not allow"


def test_no_import_circle():
    # Tarjan's strongly connected components: a component of more than one module is a circle.
    index, low, stack, on_stack, circles = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            # a package importing its own submodule (e.g. __init__ re-exporting) is no circle
            if len(comp) > 1:
                circles.append(sorted(comp))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    assert not circles, f"import circles: {circles}"


def test_no_file_names_a_document_outside_the_repository():
    # The design notes the project started from are docs/design.md now; nothing may point
    # at a file that is not in the repository.
    offenders = []
    for path in ROOT.rglob("*"):
        if (path.suffix in (".py", ".md", ".toml", ".sh", ".ssd", ".txt") and path.is_file()
                and not any(p in (".venv", ".git", "build", "results") for p in path.parts)
                and path != Path(__file__).resolve()):
            if "DESIGN.md" in path.read_text(errors="replace"):
                offenders.append(str(path.relative_to(ROOT)))
    assert not offenders
