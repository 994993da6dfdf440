"""Monte Carlo campaigns: a grid or a random sample of scenario parameters, run on Dask.

A sweep file (TOML)::

    name = "seeds"                      # default: the file name
    description = "..."
    base = "station-hinf"               # scenario (shipped name, or path relative to this file)
    duration = 10.0                     # optional: every run's duration [s]
    scheme = "gauss-seidel"             # optional: every run's coupling scheme
    baseline = "setpoint"               # the controller the report divides by (default: the first)
    timeout = 600.0                     # optional: a run still going after this many s is "crashed"

    [controllers.setpoint]              # one table per controller to compare (label: [A-Za-z0-9_-]+)
    scenario = "station-setpoint"       # its scenario (default: base)
    # fmu = "RegionTrackingController.fmu"          # swap the "controller" component
    # parameters = { "controller.setpoint_mode" = true }   # extra overrides, TOML values
    [controllers.hinf]
    scenario = "station-hinf"

    [grid]                              # cartesian product of every list
    seed = [1, 2, 3, 4]                 # the scenario seed (disturbance and current realization)
    "current.speed_mean" = [0.05, 0.1]  # instance.parameter = [values]; a list value sets a vector
    "controller.K" = { values = [0.5, 1.0, 2.0], scale = true }   # factors on the scenario's value

    [sample]                            # n random points, drawn from the distributions below
    n = 100
    seed = 1                            # the RNG seed of the draw (not the scenario seed)
    [sample.params]
    seed = { randint = [0, 1000000] }                # inclusive bounds
    "current.beta_c" = { uniform = [0.0, 6.283185307179586] }
    "controller.nominal_m" = { normal = [125.25, 0.5] }
    "current.disturbance_std" = { uniform = [0.5, 2.0], scale = true }
    "controller.kappa_r" = { choice = [0.2, 0.25, 0.3] }

The runs are controllers x grid points x sample points. The sample is drawn
once (the same n points for every controller and grid point, so runs that differ
only by controller are paired), one independent stream per parameter
(``numpy.random.default_rng([seed, crc32(name)])``): raising ``n`` keeps the
first points and their run ids, so a campaign can be extended.

Run ids are ``<controller>-<12 hex>``, a SHA-256 of the controller label, the
swept values and the fully resolved scenario (parameters, components, duration,
step, scheme, seed, system file): deterministic, and a change of the base
scenario gives new ids instead of silently reusing old results. ``point_id``
hashes the swept values only; runs with the same ``point_id`` are paired.

Execution (:func:`run_sweep`): every run is a task on a Dask distributed cluster
(a ``LocalCluster`` of processes with one thread each by default, or an existing
scheduler). The task starts ``python -m orchestration.sweep_worker TASK.json``:
pythonfmu FMUs run Python in the host process and their native libraries can
crash at teardown, so each run lives in its own process that ends with
``os._exit``; a crash is recorded as a run with status ``crashed`` and the end of
its stderr, never lost. Outputs in ``OUT``::

    sweep.toml, campaign.json          the sweep file and every point (id, controller, values)
    runs/<run_id>/                     the run directory (run.json, timeseries.parquet,
                                       scenario.toml) + task.json + metrics.json
    timeseries/run_id=<run_id>/part-0.parquet   hive-partitioned dataset of complete runs
                                       (hard links to the run's parquet file)
    summary.parquet, summary.csv       one row per run: parameters, controller, status,
                                       error, metrics, wall time (rewritten as runs finish)
    report/                            :func:`make_report` (orchestration.sweep_report)

Resume: a re-run of the same sweep skips every run whose ``metrics.json`` says
``complete`` or ``failed`` (the simulation reported an error: deterministic, it
would fail again) and runs the others (never run, ``interrupted``, ``crashed``,
or without ``metrics.json``). ``retry_failed=True`` (``--retry-failed``) also
re-runs the ``failed`` ones.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
import re
import subprocess
import sys
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .scenario import Scenario, ScenarioError, find_scenario, load_scenario, tomllib

_KEYS = {"name": str, "description": str, "base": str, "duration": (int, float), "scheme": str,
         "baseline": str, "timeout": (int, float), "controllers": dict, "grid": dict, "sample": dict}
_CONTROLLER_KEYS = {"scenario": str, "fmu": str, "parameters": dict}
_SAMPLE_KEYS = {"n": int, "seed": int, "params": dict}
DISTRIBUTIONS = ("uniform", "normal", "randint", "choice")
_LABEL = re.compile(r"^[A-Za-z0-9_-]+$")
SWEEP_DIR = Path(__file__).resolve().parent / "sweeps"  # shipped sweep files
DONE = ("complete", "failed")  # statuses a resume keeps (failed only without retry_failed)


class SweepError(ScenarioError):
    """An invalid sweep file; the message names the file and the key."""


@dataclass(frozen=True)
class ParamSpec:
    """One swept parameter: ``seed`` or ``instance.parameter``."""

    key: str
    values: tuple = ()                 # grid values
    distribution: str | None = None    # sample: uniform, normal, randint, choice
    args: tuple = ()
    scale: bool = False                # values are factors on the scenario's value


@dataclass(frozen=True)
class Controller:
    label: str
    scenario: str
    fmu: str | None = None
    parameters: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Sweep:
    name: str
    source: str
    base: str
    controllers: tuple[Controller, ...]
    grid: tuple[ParamSpec, ...] = ()
    sample: tuple[ParamSpec, ...] = ()
    n_sample: int = 0
    sample_seed: int = 0
    description: str = ""
    duration: float | None = None
    scheme: str | None = None
    baseline: str | None = None
    timeout: float | None = None
    text: str = ""

    @property
    def baseline_label(self) -> str:
        return self.baseline or self.controllers[0].label


@dataclass(frozen=True)
class Point:
    """One run of the campaign."""

    run_id: str
    point_id: str
    controller: str
    values: dict[str, Any]
    scenario: Scenario


# --------------------------------------------------------------------------- loading


def _type_ok(value, want) -> bool:
    if isinstance(value, bool) and want in (int, (int, float)):
        return False
    return isinstance(value, want)


def _check_table(where: str, prefix: str, data: dict, keys: dict) -> None:
    for key, value in data.items():
        if key not in keys:
            raise SweepError(f"{where}: unknown key {prefix}{key!r}; known keys: {', '.join(keys)}")
        if not _type_ok(value, keys[key]):
            raise SweepError(f"{where}: key {prefix}{key!r} has the wrong type "
                             f"({type(value).__name__}: {value!r})")


def _check_value(where: str, key: str, v: Any, seed: bool = False) -> None:
    """A parameter value: number, boolean, string or a non-empty list of numbers
    (``key`` is the label in the file; one ending in ``seed`` must be a seed)."""
    if seed or key == "seed" or key.endswith(".seed"):
        if not _type_ok(v, int) or not 0 <= v < 2 ** 31:
            raise SweepError(f"{where}: {key}: a seed must be an integer in [0, 2^31), got {v!r}")
        return
    if isinstance(v, list):
        if not v or not all(_type_ok(x, (int, float)) or isinstance(x, bool) for x in v):
            raise SweepError(f"{where}: {key}: a list value must be a non-empty list of numbers, got {v!r}")
    elif not isinstance(v, (int, float, bool, str)):
        raise SweepError(f"{where}: {key}: a value must be a number, a boolean, a string or a list, got {v!r}")


def _param_key(where: str, section: str, key: str) -> None:
    if key == "seed":
        return
    if "." not in key or not all(key.split(".", 1)):
        raise SweepError(f"{where}: {section}.{key!r}: expected 'seed' or 'instance.parameter'")


def _grid_spec(where: str, key: str, raw: Any) -> ParamSpec:
    _param_key(where, "grid", key)
    scale = False
    if isinstance(raw, dict):
        _check_table(where, f"grid.{key}.", raw, {"values": list, "scale": bool})
        if "values" not in raw:
            raise SweepError(f"{where}: grid.{key!r}: missing key 'values'")
        scale, raw = raw.get("scale", False), raw["values"]
    if not isinstance(raw, list) or not raw:
        raise SweepError(f"{where}: grid.{key!r} must be a non-empty list of values, got {raw!r}")
    for v in raw:
        _check_value(where, f"grid.{key}", v)
        if scale and not _type_ok(v, (int, float)):
            raise SweepError(f"{where}: grid.{key!r}: scale factors must be numbers, got {v!r}")
    if scale and key == "seed":
        raise SweepError(f"{where}: grid.{key!r}: a seed cannot be scaled")
    if len({json.dumps(v) for v in raw}) != len(raw):
        raise SweepError(f"{where}: grid.{key!r} has repeated values: {raw!r}")
    return ParamSpec(key, tuple(raw), scale=scale)


def _sample_spec(where: str, key: str, raw: Any) -> ParamSpec:
    _param_key(where, "sample.params", key)
    k = f"sample.params.{key}"
    if not isinstance(raw, dict):
        raise SweepError(f"{where}: {k!r} must be a table such as {{ uniform = [lo, hi] }}, got {raw!r}")
    _check_table(where, f"{k}.", raw, {**{d: list for d in DISTRIBUTIONS}, "scale": bool})
    dists = [d for d in DISTRIBUTIONS if d in raw]
    if len(dists) != 1:
        raise SweepError(f"{where}: {k!r} needs exactly one of {', '.join(DISTRIBUTIONS)}")
    dist, args, scale = dists[0], raw[dists[0]], raw.get("scale", False)
    if scale and (key == "seed" or dist == "randint"):
        raise SweepError(f"{where}: {k!r}: scale applies to real-valued parameters only")
    if dist == "choice":
        if not args:
            raise SweepError(f"{where}: {k}.choice must be a non-empty list")
        for v in args:
            _check_value(where, f"{k}.choice", v, seed=key == "seed")
    else:
        if len(args) != 2 or not all(_type_ok(a, (int, float)) for a in args):
            raise SweepError(f"{where}: {k}.{dist} must be two numbers, got {args!r}")
        a, b = args
        if not (math.isfinite(a) and math.isfinite(b)):
            raise SweepError(f"{where}: {k}.{dist}: bounds must be finite, got {args!r}")
        if dist == "uniform" and not a < b:
            raise SweepError(f"{where}: {k}.uniform needs lo < hi, got {args!r}")
        if dist == "normal" and not b > 0:
            raise SweepError(f"{where}: {k}.normal needs [mean, std] with std > 0, got {args!r}")
        if dist == "randint":
            if not all(isinstance(x, int) for x in args) or a > b:
                raise SweepError(f"{where}: {k}.randint needs integers lo <= hi, got {args!r}")
            if key == "seed" and not (0 <= a and b < 2 ** 31):
                raise SweepError(f"{where}: {k}.randint: seeds must lie in [0, 2^31), got {args!r}")
        elif key == "seed":
            raise SweepError(f"{where}: {k!r}: a seed needs randint or choice, not {dist}")
    return ParamSpec(key, distribution=dist, args=tuple(args), scale=scale)


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file (a path, or the name of a shipped one in
    orchestration/sweeps). Scenario names/paths are checked here, parameter names by
    :func:`check_parameters`."""
    path = Path(path)
    if not path.is_file() and (SWEEP_DIR / f"{path}.toml").is_file():
        path = SWEEP_DIR / f"{path}.toml"
    if not path.is_file():
        shipped = ", ".join(sorted(q.stem for q in SWEEP_DIR.glob("*.toml")))
        raise SweepError(f"{path}: no such sweep file (shipped: {shipped})")
    text = path.read_text()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path}: not valid TOML: {exc}") from None
    return sweep_from_dict(data, path, text)


def _scenario_ref(where: str, key: str, ref: str, base_dir: Path) -> str:
    cand = base_dir / ref
    if cand.is_file():
        return str(cand.resolve())
    try:
        return str(find_scenario(ref).resolve())
    except ScenarioError as exc:
        raise SweepError(f"{where}: {key}: {exc}") from None


def sweep_from_dict(data: dict[str, Any], path: Path, text: str = "") -> Sweep:
    where = str(path)
    _check_table(where, "", data, _KEYS)
    base_ref = data.get("base")
    ctrl_raw = data.get("controllers", {})
    if base_ref is None and not ctrl_raw:
        raise SweepError(f"{where}: missing key 'base' (or a [controllers.<label>] table with a scenario)")
    base = _scenario_ref(where, "base", base_ref, path.parent) if base_ref is not None else None
    controllers = []
    for label, spec in ctrl_raw.items():
        if not _LABEL.match(label):
            raise SweepError(f"{where}: controllers.{label!r}: a label may use letters, digits, '_' and '-' only")
        if not isinstance(spec, dict):
            raise SweepError(f"{where}: controllers.{label!r} must be a table (scenario, fmu, parameters)")
        _check_table(where, f"controllers.{label}.", spec, _CONTROLLER_KEYS)
        if "scenario" in spec:
            scen = _scenario_ref(where, f"controllers.{label}.scenario", spec["scenario"], path.parent)
        elif base is not None:
            scen = base
        else:
            raise SweepError(f"{where}: controllers.{label}: missing key 'scenario' (and no 'base')")
        params = spec.get("parameters", {})
        for k, v in params.items():
            _param_key(where, f"controllers.{label}.parameters", k)
            _check_value(where, f"controllers.{label}.parameters.{k}", v)
        if "fmu" in spec and not spec["fmu"].endswith(".fmu"):
            raise SweepError(f"{where}: controllers.{label}.fmu must name an .fmu file, got {spec['fmu']!r}")
        controllers.append(Controller(label, scen, spec.get("fmu"), dict(params)))
    if not controllers:
        controllers.append(Controller(Path(base).stem if _LABEL.match(Path(base).stem) else "base", base))
    labels = [c.label for c in controllers]

    grid = tuple(_grid_spec(where, k, v) for k, v in data.get("grid", {}).items())
    sample, n, sseed = (), 0, 0
    if "sample" in data:
        s = data["sample"]
        _check_table(where, "sample.", s, _SAMPLE_KEYS)
        if "n" not in s:
            raise SweepError(f"{where}: missing key 'sample.n'")
        n, sseed = s["n"], s.get("seed", 0)
        if n < 1:
            raise SweepError(f"{where}: sample.n must be >= 1, got {n!r}")
        if not 0 <= sseed < 2 ** 63:
            raise SweepError(f"{where}: sample.seed must be a non-negative integer, got {sseed!r}")
        if not s.get("params"):
            raise SweepError(f"{where}: missing or empty table 'sample.params' (the distributions)")
        sample = tuple(_sample_spec(where, k, v) for k, v in s["params"].items())
    both = {p.key for p in grid} & {p.key for p in sample}
    if both:
        raise SweepError(f"{where}: {sorted(both)} both in [grid] and in [sample.params]")
    swept = {p.key for p in grid} | {p.key for p in sample}
    for c in controllers:
        clash = swept & set(c.parameters)
        if clash:
            raise SweepError(f"{where}: controllers.{c.label}.parameters sets swept parameter(s) {sorted(clash)}")

    duration = data.get("duration")
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise SweepError(f"{where}: duration must be > 0 s, got {duration!r}")
    timeout = data.get("timeout")
    if timeout is not None and not timeout > 0:
        raise SweepError(f"{where}: timeout must be > 0 s, got {timeout!r}")
    if data.get("scheme") is not None:
        from .master import SCHEMES

        if data["scheme"] not in SCHEMES:
            raise SweepError(f"{where}: scheme must be one of {', '.join(SCHEMES)}, got {data['scheme']!r}")
    baseline = data.get("baseline")
    if baseline is not None and baseline not in labels:
        raise SweepError(f"{where}: baseline {baseline!r} is not a controller; controllers: {', '.join(labels)}")
    name = data.get("name", path.stem)
    if not _LABEL.match(name):
        raise SweepError(f"{where}: name {name!r}: letters, digits, '_' and '-' only")
    return Sweep(name=name, source=where, base=base or controllers[0].scenario,
                 controllers=tuple(controllers), grid=grid, sample=sample, n_sample=n, sample_seed=sseed,
                 description=data.get("description", ""),
                 duration=None if duration is None else float(duration), scheme=data.get("scheme"),
                 baseline=baseline, timeout=None if timeout is None else float(timeout), text=text)


# --------------------------------------------------------------------------- expansion


def _py(v):
    if isinstance(v, np.generic):
        return v.item()
    return v


def draw_sample(sweep: Sweep) -> list[dict[str, Any]]:
    """The ``n`` sample points: one RNG stream per parameter (prefix-stable in n)."""
    cols = {}
    for p in sweep.sample:
        rng = np.random.default_rng([sweep.sample_seed, zlib.crc32(p.key.encode())])
        n = sweep.n_sample
        if p.distribution == "uniform":
            vals = rng.uniform(p.args[0], p.args[1], n).tolist()
        elif p.distribution == "normal":
            vals = rng.normal(p.args[0], p.args[1], n).tolist()
        elif p.distribution == "randint":
            vals = rng.integers(p.args[0], p.args[1], n, endpoint=True).tolist()
        else:
            vals = [p.args[i] for i in rng.integers(0, len(p.args), n).tolist()]
        cols[p.key] = [_py(v) for v in vals]
    return [{k: cols[k][i] for k in cols} for i in range(sweep.n_sample)]


def value_points(sweep: Sweep) -> list[dict[str, Any]]:
    """Every combination of grid values and sample points (without the controller)."""
    grid = [dict(zip([p.key for p in sweep.grid], combo))
            for combo in itertools.product(*[p.values for p in sweep.grid])]
    sample = draw_sample(sweep) if sweep.sample else [{}]
    return [{**g, **s} for g in grid for s in sample]


def _toml_literal(v: Any) -> str:
    import tomli_w

    return tomli_w.dumps({"v": v}).split("=", 1)[1].strip()


def _scaled(scenario: Scenario, key: str, factor: float, where: str) -> Any:
    inst, pname = key.split(".", 1)
    params = scenario.parameters.get(inst, {})
    if pname in params and _type_ok(params[pname], (int, float)):
        return params[pname] * factor
    vec = sorted((int(k[len(pname) + 1:-1]), v) for k, v in params.items()
                 if k.startswith(pname + "[") and k.endswith("]") and k[len(pname) + 1:-1].isdigit())
    if vec:
        return [v * factor for _, v in vec]
    raise SweepError(f"{where}: {key}: scale = true needs a numeric value of {key} in the scenario "
                     f"{scenario.source}, which has none")


def _hash(obj: Any, n: int = 12) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:n]


def _fingerprint(s: Scenario) -> dict[str, Any]:
    d = s.to_toml_dict()
    for k in ("name", "description"):
        d.pop(k, None)
    d["system"] = {"file": Path(s.system).name, "sha256": hashlib.sha256(Path(s.system).read_bytes()).hexdigest()}
    return d


def resolve(sweep: Sweep, controller: Controller, values: dict[str, Any],
            cache: dict[str, Scenario] | None = None) -> Scenario:
    """The scenario of one run: the controller's scenario with its and the point's overrides."""
    cache = {} if cache is None else cache
    if controller.scenario not in cache:
        try:
            cache[controller.scenario] = load_scenario(controller.scenario)
        except ScenarioError as exc:
            raise SweepError(f"{sweep.source}: controllers.{controller.label}: {exc}") from None
    s = cache[controller.scenario]
    if controller.fmu:
        s = dataclasses.replace(s, components={**s.components, "controller": controller.fmu})
    specs = {p.key: p for p in (*sweep.grid, *sweep.sample)}
    sets = [f"{k}={_toml_literal(v)}" for k, v in controller.parameters.items() if k != "seed"]
    seed = controller.parameters.get("seed", s.seed)
    for k, v in values.items():
        if k == "seed":
            seed = v
            continue
        if specs[k].scale:
            v = _scaled(s, k, v, sweep.source)
        sets.append(f"{k}={_toml_literal(v)}")
    s = dataclasses.replace(s, seed=seed)
    try:
        return s.with_overrides(sweep.scheme, sets, sweep.duration)
    except ScenarioError as exc:
        raise SweepError(f"{sweep.source}: controller {controller.label}, point {values}: {exc}") from None


def expand(sweep: Sweep) -> list[Point]:
    """Every run of the campaign, in a deterministic order (point, then controller)."""
    cache: dict[str, Scenario] = {}
    points = []
    for values in value_points(sweep):
        pid = "pt-" + _hash(values)
        for c in sweep.controllers:
            s = resolve(sweep, c, values, cache)
            rid = f"{c.label}-{_hash({'controller': c.label, 'values': values, 'scenario': _fingerprint(s)})}"
            points.append(Point(rid, pid, c.label, values, dataclasses.replace(s, name=rid)))
    ids = [p.run_id for p in points]
    if len(set(ids)) != len(ids):  # only if two controllers resolve identically
        raise SweepError(f"{sweep.source}: two runs resolve to the same scenario and id")
    return points


def check_parameters(sweep: Sweep, points: list[Point]) -> None:
    """Every swept or overridden ``instance.parameter`` exists in its FMU (read from the FMU's
    modelDescription.xml, no library loaded). Skipped for FMUs not found here (a remote cluster
    may have its own); a bad *value* is the run's own failure, recorded in the summary."""
    from fmpy import read_model_description

    from .system import SystemError_, read_ssd

    mds: dict[str, Any] = {}
    seen = set()
    for p in points:
        key = (p.controller, tuple(p.values))
        if key in seen:
            continue
        seen.add(key)
        system = read_ssd(p.scenario.system)
        for inst, src in p.scenario.components.items():
            system = system.with_source(inst, src)
        ctrl = next(c for c in sweep.controllers if c.label == p.controller)
        keys = [(k, f"grid/sample {k}") for k in p.values if k != "seed"]
        keys += [(k, f"controllers.{ctrl.label}.parameters.{k}") for k in ctrl.parameters if k != "seed"]
        for k, label in keys:
            inst, pname = k.split(".", 1)
            if inst not in system.components:
                raise SweepError(f"{sweep.source}: {label}: unknown instance {inst!r}; "
                                 f"instances: {', '.join(system.components)}")
            try:
                fmu = system.fmu_path(inst)
            except SystemError_:
                continue
            if str(fmu) not in mds:
                mds[str(fmu)] = {v.name: v for v in read_model_description(str(fmu)).modelVariables}
            vs = mds[str(fmu)]
            v = vs.get(pname) or vs.get(f"{pname}[1]")
            if v is None:
                raise SweepError(f"{sweep.source}: {label}: FMU {fmu.name} ({p.controller}) has no "
                                 f"parameter {pname!r}")
            if v.causality not in ("parameter", "input"):
                raise SweepError(f"{sweep.source}: {label}: {inst}.{pname} has causality "
                                 f"{v.causality!r}; cannot be set")


# --------------------------------------------------------------------------- running one run


def _fmu_dir_env() -> dict[str, str]:
    return {"ODIN_COSIM_FMU_DIR": os.environ["ODIN_COSIM_FMU_DIR"]} if os.environ.get("ODIN_COSIM_FMU_DIR") else {}


#: Modules the fork server imports once, so that a run process starts in milliseconds
#: instead of paying Python's and these packages' import time (~0.6 s) every run.
FORKSERVER_PRELOAD = ["numpy", "pandas", "pyarrow.parquet", "fmpy", "orchestration.run",
                      "orchestration.sweep", "orchestration.paper"]
_FORK_CONTEXT = None


def _fork_context():
    """A multiprocessing forkserver context with :data:`FORKSERVER_PRELOAD`, or None.

    None where fork servers are unavailable (not POSIX) or where this process may not
    have children (a daemonic Dask worker): the run then starts with ``subprocess``.
    """
    global _FORK_CONTEXT
    import multiprocessing as mp

    if mp.current_process().daemon or "forkserver" not in mp.get_all_start_methods():
        return None
    if _FORK_CONTEXT is None:
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(FORKSERVER_PRELOAD)
        _FORK_CONTEXT = ctx
    return _FORK_CONTEXT


def _forked_run(task_path: str, log_path: str, env: dict[str, str]) -> None:
    """Body of a forked run process: stderr to the run's log, run, leave with os._exit."""
    from . import sweep_worker

    os.environ.update(env)
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(fd, 2)
    code = 1
    try:
        code = sweep_worker.main([task_path])
    finally:
        sys.stderr.flush()
        os._exit(code)


def _launch(task_path: Path, timeout: float | None, env: dict[str, str]) -> tuple[int | None, str]:
    """Run one task in a process of its own; (exit code or None on timeout, error text)."""
    ctx = _fork_context()
    if ctx is None:
        cmd = [sys.executable, "-m", "orchestration.sweep_worker", str(task_path)]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                                  env={**os.environ, **env})
            return proc.returncode, proc.stderr
        except subprocess.TimeoutExpired as exc:
            return None, f"timeout: still running after {timeout:g} s\n{exc.stderr or ''}"
        except OSError as exc:
            return None, f"could not start the run process: {exc}"
    log = task_path.parent / "worker.log"
    proc = ctx.Process(target=_forked_run, args=(str(task_path), str(log), env), daemon=False)
    proc.start()
    proc.join(timeout)
    if proc.is_alive():  # SIGTERM stops the run between two steps ("interrupted")
        proc.terminate()
        proc.join(10)
        if proc.is_alive():
            proc.kill()
            proc.join()
        text = log.read_text(errors="replace") if log.is_file() else ""
        return None, f"timeout: still running after {timeout:g} s\n{text}"
    text = log.read_text(errors="replace") if log.is_file() else ""
    return proc.exitcode, text


def execute_task(task_path: str, timeout: float | None = None, env: dict[str, str] | None = None) -> dict:
    """Run one task in a process of its own (the Dask task). Always returns the run's metrics row.

    The run process is forked from a fork server that has the heavy modules imported
    (:data:`FORKSERVER_PRELOAD`); each run still gets a fresh process, so the FMUs'
    libraries and any crash stay in it. Without a fork server it is a new interpreter.
    """
    from .results import write_json_atomic

    task_path = Path(task_path)
    run_dir = task_path.parent
    task = json.loads(task_path.read_text())
    metrics_path = run_dir / "metrics.json"
    metrics_path.unlink(missing_ok=True)
    t0 = time.time()
    rc, err = _launch(task_path, timeout, dict(env or {}))
    row = None
    if metrics_path.is_file():
        try:
            row = json.loads(metrics_path.read_text())
        except ValueError:
            row = None
    if row is None or row.get("attempt") != task["attempt"]:
        tail = "\n".join((err or "").strip().splitlines()[-15:])
        row = _base_row(task)
        row.update(status="crashed", error=(f"run process exited with code {rc}" if rc is not None else "")
                   + (f": {tail}" if tail else ""), started=t0, finished=time.time())
        write_json_atomic(metrics_path, row)
    row["wall_time_s"] = time.time() - t0
    write_json_atomic(metrics_path, row)
    return row


def _base_row(task: dict) -> dict:
    import socket

    return {"run_id": task["run_id"], "point_id": task["point_id"], "controller": task["controller"],
            "campaign": task["campaign"], "attempt": task["attempt"], "status": None, "error": None,
            "values": task["values"], "host": socket.gethostname()}


METRIC_COLUMNS = ["inside_percent", "inside_s", "max_excursion_m", "rms_excursion_m", "thrust_energy_N2s",
                  "vertical_thrust_energy_N2s", "rms_position_error_m", "max_position_error_m",
                  "table1_total_N", "table1_rms_total_N", "table1_thruster5_N", "table1_thruster6_N",
                  "table1_thruster7_N", "table1_thruster8_N", "samples", "duration_s"]


def run_metrics(run_dir: Path) -> dict[str, Any]:
    """Metrics of one complete run directory (the functions of :mod:`orchestration.paper`)."""
    from .paper import VERTICAL, thruster_norms, tracking_metrics
    from .results import read_run

    meta, df = read_run(run_dir)
    m = tracking_metrics(meta, df)
    t = thruster_norms(df)
    out = {k: m[k] for k in METRIC_COLUMNS if k in m}
    out.update(table1_total_N=t["total"], table1_rms_total_N=t["rms_total"], samples=t["samples"])
    for i, v in zip(VERTICAL, t["norms"]):
        out[f"table1_thruster{i}_N"] = v
    return out


def run_task(task_path: Path) -> dict:
    """Body of the run process (orchestration.sweep_worker): run, metrics, dataset link."""
    from .results import write_json_atomic
    from .run import run_scenario
    from .scenario import scenario_from_dict

    task_path = Path(task_path)
    run_dir = task_path.parent
    task = json.loads(task_path.read_text())
    row = _base_row(task)
    row["started"] = time.time()
    part = Path(task["timeseries_dir"]) / f"run_id={task['run_id']}" / "part-0.parquet"
    part.unlink(missing_ok=True)
    for stale in ("run.json", "timeseries.parquet"):
        (run_dir / stale).unlink(missing_ok=True)
    try:
        scenario = scenario_from_dict(task["scenario"], Path(task["scenario_source"]))
        scenario = dataclasses.replace(scenario, name=task["run_id"])
        res = run_scenario(scenario, run_dir, csv=False, progress=False)
        row.update(status=res.status, error=res.error, steps=res.steps, end_time=res.end_time,
                   sim_wall_time_s=res.wall_time)
    except Exception as exc:  # set-up failed before run_scenario wrote anything
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}")
        if not (run_dir / "run.json").is_file():
            write_json_atomic(run_dir / "run.json", {"scenario": task["run_id"], "status": "failed",
                                                     "error": row["error"]})
    if row["status"] == "complete":
        try:
            row.update(run_metrics(run_dir))
        except Exception as exc:
            row["metrics_error"] = f"{type(exc).__name__}: {exc}"
        part.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(run_dir / "timeseries.parquet", part)
        except OSError:
            import shutil

            shutil.copyfile(run_dir / "timeseries.parquet", part)
    row["finished"] = time.time()
    write_json_atomic(run_dir / "metrics.json", row)
    return row


# --------------------------------------------------------------------------- the campaign


@dataclass
class SweepResult:
    out: Path
    points: list[Point]
    executed: list[str]
    skipped: list[str]
    rows: dict[str, dict]
    wall_time: float

    @property
    def failed(self) -> list[str]:
        return [rid for rid, r in self.rows.items() if r.get("status") != "complete"]


def default_out(sweep: Sweep) -> Path:
    from fmus import PROJECT_ROOT

    return Path(PROJECT_ROOT) / "results" / "sweeps" / sweep.name


def read_row(out: Path, run_id: str) -> dict | None:
    p = Path(out) / "runs" / run_id / "metrics.json"
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except ValueError:
        return None


def plan(sweep: Sweep, out: Path, retry_failed: bool = False) -> tuple[list[Point], list[Point], list[Point]]:
    """(all points, points to run, points kept from an earlier invocation)."""
    points = expand(sweep)
    keep = ("complete",) if retry_failed else DONE
    todo, kept = [], []
    for p in points:
        row = read_row(out, p.run_id)
        (kept if row is not None and row.get("status") in keep else todo).append(p)
    return points, todo, kept


def summary_frame(sweep: Sweep, points: list[Point], out: Path):
    """One row per point: parameters, controller, status (``pending`` if never run), metrics."""
    import pandas as pd

    rows = []
    for p in points:
        r = read_row(out, p.run_id) or {"status": "pending"}
        row = {"run_id": p.run_id, "point_id": p.point_id, "controller": p.controller,
               "status": r.get("status"), "error": r.get("error")}
        for k, v in p.values.items():
            row[f"param.{k}"] = json.dumps(v) if isinstance(v, list) else v
        row["seed"] = p.scenario.seed
        row["duration"] = p.scenario.duration
        for k in METRIC_COLUMNS:
            row[k] = r.get(k, float("nan"))
        for k in ("steps", "end_time", "sim_wall_time_s", "wall_time_s", "host", "metrics_error"):
            row[k] = r.get(k)
        row["started"] = pd.to_datetime(r["started"], unit="s", utc=True) if r.get("started") else pd.NaT
        row["finished"] = pd.to_datetime(r["finished"], unit="s", utc=True) if r.get("finished") else pd.NaT
        rows.append(row)
    df = pd.DataFrame(rows)
    for k in ("steps",):
        df[k] = pd.to_numeric(df[k], errors="coerce").astype("Int64")
    for k in ("end_time", "sim_wall_time_s", "wall_time_s", *METRIC_COLUMNS):
        df[k] = pd.to_numeric(df[k], errors="coerce")
    for k in ("error", "host", "metrics_error"):
        df[k] = df[k].astype("string")
    return df


def write_summary(sweep: Sweep, points: list[Point], out: Path):
    """``summary.parquet`` and ``summary.csv`` (each replaced atomically)."""
    out = Path(out)
    df = summary_frame(sweep, points, out)
    tmp = out / "summary.parquet.tmp"
    df.to_parquet(tmp, index=False)
    os.replace(tmp, out / "summary.parquet")
    tmp = out / "summary.csv.tmp"
    df.to_csv(tmp, index=False)
    os.replace(tmp, out / "summary.csv")
    return df


def _write_campaign(sweep: Sweep, points: list[Point], out: Path) -> None:
    from .results import write_json_atomic

    (out / "sweep.toml").write_text(sweep.text or "")
    write_json_atomic(out / "campaign.json", {
        "name": sweep.name, "source": sweep.source, "description": sweep.description,
        "baseline": sweep.baseline_label, "controllers": [dataclasses.asdict(c) for c in sweep.controllers],
        "swept": [p.key for p in (*sweep.grid, *sweep.sample)],
        "points": [{"run_id": p.run_id, "point_id": p.point_id, "controller": p.controller,
                    "values": p.values} for p in points]})


def _task(sweep: Sweep, p: Point, out: Path) -> Path:
    from .results import write_json_atomic

    run_dir = out / "runs" / p.run_id
    run_dir.mkdir(parents=True, exist_ok=True)
    task = {"run_id": p.run_id, "point_id": p.point_id, "controller": p.controller, "values": p.values,
            "campaign": sweep.name, "attempt": f"{time.time():.6f}-{os.getpid()}",
            "scenario": p.scenario.to_toml_dict(), "scenario_source": p.scenario.source,
            "timeseries_dir": str((out / "timeseries").resolve())}
    write_json_atomic(run_dir / "task.json", task)
    return run_dir / "task.json"


def start_client(workers: int | None = None, scheduler: str | None = None):
    """(client, cluster or None): an existing scheduler, or a LocalCluster of processes."""
    import logging

    from dask.distributed import Client, LocalCluster

    for name in ("distributed", "distributed.worker", "distributed.nanny", "distributed.scheduler"):
        logging.getLogger(name).setLevel(logging.ERROR)
    if scheduler:
        return Client(scheduler), None
    n = workers or os.cpu_count() or 1
    import dask

    # Non-daemonic workers may fork their run processes from a fork server (_launch).
    dask.config.set({"distributed.worker.daemon": False})
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run_sweep(sweep: Sweep | str | Path, out: str | Path | None = None, workers: int | None = None,
              scheduler: str | None = None, client=None, retry_failed: bool = False,
              progress: bool = True, report: bool = True, summary_every: float = 10.0) -> SweepResult:
    """Run (or resume) a campaign into ``out``; see the module docstring."""
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    out = Path(out) if out is not None else default_out(sweep)
    t0 = time.perf_counter()
    points, todo, kept = plan(sweep, out, retry_failed)
    check_parameters(sweep, points)
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    (out / "timeseries").mkdir(exist_ok=True)
    _write_campaign(sweep, points, out)
    rows: dict[str, dict] = {p.run_id: read_row(out, p.run_id) for p in kept}
    executed: list[str] = []
    if todo:
        own = client is None
        cluster = None
        if own:
            client, cluster = start_client(workers, scheduler)
        bar = None
        futures = []
        try:
            from dask.distributed import as_completed

            env = _fmu_dir_env()
            by_key = {}
            for p in todo:
                f = client.submit(execute_task, str(_task(sweep, p, out).resolve()), sweep.timeout, env,
                                  key=f"odin-run-{p.run_id}-{time.time_ns()}", pure=False, retries=0)
                by_key[f.key] = p
                futures.append(f)
            if progress:
                from tqdm import tqdm

                bar = tqdm(total=len(points), initial=len(kept), unit="run", desc=sweep.name, file=sys.stderr)
            last = time.monotonic()
            n_bad = sum(1 for r in rows.values() if r.get("status") != "complete")
            for fut in as_completed(futures):
                p = by_key[fut.key]
                try:
                    row = fut.result()
                except Exception as exc:  # the task itself died (worker lost...): record it
                    from .results import write_json_atomic

                    row = {"run_id": p.run_id, "point_id": p.point_id, "controller": p.controller,
                           "status": "crashed", "error": f"dask task failed: {type(exc).__name__}: {exc}",
                           "values": p.values, "finished": time.time()}
                    write_json_atomic(out / "runs" / p.run_id / "metrics.json", row)
                rows[p.run_id] = row
                executed.append(p.run_id)
                if row.get("status") != "complete":
                    n_bad += 1
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(failed=n_bad, refresh=False)
                if time.monotonic() - last > summary_every:
                    write_summary(sweep, points, out)
                    last = time.monotonic()
        except BaseException:
            for f in futures:
                f.cancel()
            raise
        finally:
            if bar is not None:
                bar.close()
            write_summary(sweep, points, out)
            if own:
                client.close()
                if cluster is not None:
                    cluster.close()
    else:
        write_summary(sweep, points, out)
    result = SweepResult(out, points, executed, [p.run_id for p in kept], rows, time.perf_counter() - t0)
    if report:
        from .sweep_report import make_report

        make_report(out)
    return result
