"""Scenarios: TOML files that say what to run, validated before anything runs.

A scenario file::

    name = "lawnmower-hinf"             # default: the file name
    description = "..."
    system = "closed_loop"              # a shipped system (orchestration/data/systems/*.ssd) or a path
    duration = 200.0                    # s, > 0
    step = 0.01                         # s, communication step, > 0 and <= duration
    start_time = 0.0                    # s
    scheme = "gauss-seidel"             # or "jacobi"
    seed = 7                            # applied to every component with a "seed" parameter
    record = ["plant.*", "controller.thrust[*]"]   # glob patterns; default: every output
    record_every = 1                    # keep every n-th communication point
    allow_unconnected_inputs = false    # true: unconnected inputs keep their start values

    [components]                        # swap an FMU: one line
    controller = "RegionTrackingController.fmu"

    [parameters.controller]             # per instance; a list sets name[1..n]
    K = [50.0, 50.0, 50.0, 10.0, 10.0, 10.0]
    kappa_r = 0.25

Unknown keys, wrong types and impossible values raise :class:`ScenarioError`
naming the file and the key. Parameter names are checked against the FMUs when
the master sets up (orchestration/core/system.py: check_connections).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from ..config import SCENARIO_DIR, SYSTEM_DIR
from ..errors import ScenarioError
from .validate import NUMBER, SCHEMES, check_table, expand_vectors

_KEYS = {
    "name": str, "description": str, "system": str, "duration": NUMBER, "step": NUMBER,
    "start_time": NUMBER, "scheme": str, "seed": int, "record": list, "record_every": int,
    "components": dict, "parameters": dict, "allow_unconnected_inputs": bool,
}


@dataclass(frozen=True)
class Scenario:
    name: str
    system: Path
    duration: float
    step: float
    source: str = "<memory>"
    description: str = ""
    start_time: float = 0.0
    scheme: str = "gauss-seidel"
    seed: int | None = None
    record: tuple[str, ...] = ()
    record_every: int = 1
    allow_unconnected_inputs: bool = False
    components: dict[str, str] = field(default_factory=dict)
    parameters: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def n_steps(self) -> int:
        """Number of communication steps: round(duration / step)."""
        return int(round(self.duration / self.step))

    def to_toml_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "name": self.name, "description": self.description, "system": str(self.system),
            "duration": self.duration, "step": self.step, "start_time": self.start_time,
            "scheme": self.scheme, "record_every": self.record_every,
            "allow_unconnected_inputs": self.allow_unconnected_inputs,
        }
        if self.seed is not None:
            d["seed"] = self.seed
        if self.record:
            d["record"] = list(self.record)
        if self.components:
            d["components"] = dict(self.components)
        if self.parameters:
            d["parameters"] = {k: dict(v) for k, v in self.parameters.items()}
        return d

    def with_overrides(self, scheme: str | None = None, sets: list[str] | None = None,
                       duration: float | None = None) -> "Scenario":
        """Apply ``--scheme``, ``--duration`` and ``--set instance.param=value``."""
        params = {k: dict(v) for k, v in self.parameters.items()}
        for item in sets or []:
            inst, pname, value = parse_set(item)
            params.setdefault(inst, {}).update(expand_vectors({pname: value}, f"--set {item}"))
        new = replace(self, parameters=params, scheme=scheme or self.scheme,
                      duration=self.duration if duration is None else float(duration))
        _check_values(new, "command line" if (scheme or duration is not None) else new.source)
        return new


def parse_set(item: str) -> tuple[str, str, Any]:
    """``instance.param=value`` -> (instance, param, value); the value is a TOML literal."""
    if "=" not in item or "." not in item.split("=", 1)[0]:
        raise ScenarioError(f"--set {item!r}: expected instance.parameter=value")
    lhs, rhs = item.split("=", 1)
    inst, pname = lhs.strip().split(".", 1)
    try:
        value = tomllib.loads(f"v = {rhs.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = rhs.strip()  # a bare word is a string
    return inst, pname, value


def resolve_system(name: str, base: Path) -> Path:
    candidates = [base / name, SYSTEM_DIR / name, SYSTEM_DIR / f"{name}.ssd"]
    for c in candidates:
        if c.is_file():
            return c.resolve()
    raise ScenarioError(
        f"system {name!r} not found (looked for {', '.join(str(c) for c in candidates)})"
    )


def find_scenario(name_or_path: str) -> Path:
    """A path to a TOML file, or the name of a shipped scenario."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    shipped = SCENARIO_DIR / f"{name_or_path}.toml"
    if shipped.is_file():
        return shipped
    raise ScenarioError(
        f"no scenario {name_or_path!r}: not a file, and not one of {', '.join(list_scenarios())}"
    )


def list_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Read and validate a scenario file (or a shipped scenario by name)."""
    path = find_scenario(str(name_or_path))
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    return scenario_from_dict(data, path)


def scenario_from_dict(data: dict[str, Any], path: Path) -> Scenario:
    where = str(path)
    check_table(where, "", data, _KEYS)
    for key in ("system", "duration", "step"):
        if key not in data:
            raise ScenarioError(f"{where}: missing key {key!r}")
    components = data.get("components", {})
    for inst, src in components.items():
        if not isinstance(src, str):
            raise ScenarioError(f"{where}: components.{inst} must be an FMU file name, got {src!r}")
    params: dict[str, dict[str, Any]] = {}
    for inst, values in data.get("parameters", {}).items():
        if not isinstance(values, dict):
            raise ScenarioError(f"{where}: parameters.{inst} must be a table of parameter values")
        params[inst] = expand_vectors(values, f"{where}: parameters.{inst}")
    record = data.get("record", [])
    if not all(isinstance(r, str) for r in record):
        raise ScenarioError(f"{where}: record must be a list of 'instance.variable' patterns")
    scenario = Scenario(
        name=data.get("name", path.stem),
        description=data.get("description", ""),
        system=resolve_system(data["system"], path.parent),
        duration=float(data["duration"]),
        step=float(data["step"]),
        start_time=float(data.get("start_time", 0.0)),
        scheme=data.get("scheme", "gauss-seidel"),
        seed=data.get("seed"),
        record=tuple(record),
        record_every=data.get("record_every", 1),
        allow_unconnected_inputs=data.get("allow_unconnected_inputs", False),
        components=dict(components),
        parameters=params,
        source=where,
    )
    _check_values(scenario, where)
    return scenario


def _check_values(s: Scenario, where: str) -> None:
    for key in ("duration", "step", "start_time"):
        if not math.isfinite(getattr(s, key)):
            raise ScenarioError(f"{where}: {key} must be finite, got {getattr(s, key)!r}")
    if s.duration <= 0:
        raise ScenarioError(f"{where}: duration must be > 0 s, got {s.duration!r}")
    if s.step <= 0:
        raise ScenarioError(f"{where}: step must be > 0 s, got {s.step!r}")
    if s.step > s.duration:
        raise ScenarioError(f"{where}: step ({s.step} s) is longer than duration ({s.duration} s)")
    if abs(s.n_steps * s.step - s.duration) > 1e-9 * s.duration:
        raise ScenarioError(f"{where}: duration ({s.duration} s) is not a multiple of step ({s.step} s)")
    if s.scheme not in SCHEMES:
        raise ScenarioError(f"{where}: scheme must be one of {', '.join(SCHEMES)}, got {s.scheme!r}")
    if s.record_every < 1:
        raise ScenarioError(f"{where}: record_every must be >= 1, got {s.record_every!r}")
    if s.seed is not None and not 0 <= s.seed < 2**31:
        raise ScenarioError(f"{where}: seed must be in [0, 2^31), got {s.seed!r}")
