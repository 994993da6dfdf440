"""The co-simulation master: fixed-step Gauss-Seidel or Jacobi over fmpy's FMU2Slave.

The algorithm, in full::

    setup:   check the wiring; instantiate every FMU; apply parameters;
             for c in order: set c's inputs from initialized sources, exit c's
             initialization mode, read c's outputs;
             finally set every input from its source (initial value propagation).
    step k:  t_k = t0 + k h
             gauss-seidel: for c in order: c.doStep(t_k, h); read c; set c's consumers
             jacobi:       for c: c.doStep(t_k, h);  for c: read c;  set every input

**The order.** Component B comes after component A when a connection A.o -> B.i
feeds an output of B that depends directly on i (``ModelStructure/Outputs``
dependencies) and that output is itself connected. So a controller, whose thrust
depends directly on the measured pose, steps after the plant, and the loop plant
-> controller -> plant is broken at the plant, whose connected outputs (eta, nu)
are states. Ties keep the order of the system file. A cycle left after that is a
true algebraic loop and an error.

**Gauss-Seidel** gives the classical sampled-data loop: the plant integrates
[t_k, t_k+1] with the thrust computed from eta(t_k), and the controller then
sees eta(t_k+1). **Jacobi** lets every component step on the values of t_k (as
libcosim and Ecos do), which delays the controller's answer by one step; the
two agree as h -> 0.

pythonfmu 0.7 reports a failed ``exitInitializationMode`` only through an error
log message (odin_model/fmu_support.py), so any message of status fmi2Error or
worse logged during a call makes that call fail here.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2Real, fmi2ValueReference

from ..errors import MasterError
from .fmi import logging_callbacks
from .system import System, check_connections
from .validate import FMI_EXPECTED, SCHEMES, fits_fmi_type

__all__ = ["FmiCallLogger", "LogRecord", "Master", "MasterError", "SCHEMES"]

_STATUS = ["ok", "warning", "discard", "error", "fatal", "pending"]

#: ``logger(instance, function, seconds)``: called after each hot-path FMI call
#: (fmi2DoStep, fmi2GetReal, fmi2SetReal) with the time it took, when given to the master.
FmiCallLogger = Callable[[str, str, float], None]


@dataclass
class LogRecord:
    instance: str
    status: int
    category: str
    message: str


@dataclass
class _Instance:
    name: str
    md: Any
    unzip_dir: str
    slave: FMU2Slave | None = None
    variables: dict[str, Any] = field(default_factory=dict)
    # outputs, split by type: (value references, slice of the master's value array)
    out_names: list[str] = field(default_factory=list)
    out_real: list[int] = field(default_factory=list)
    out_int: list[int] = field(default_factory=list)
    out_bool: list[int] = field(default_factory=list)
    offset: int = 0
    fatal: bool = False
    # the C functions of the hot path, called without fmpy's wrappers (set in setup)
    do_step: Callable | None = None
    get_real: Callable | None = None
    set_real: Callable | None = None

    @property
    def n_out(self) -> int:
        return len(self.out_names)


class _RealBuffer:
    """Value references and values for one fmi2GetReal/fmi2SetReal call, allocated once.

    Calling the C functions with these ctypes arrays (and a numpy view of the
    values) skips fmpy's per-call list conversions on the hot path.
    """

    def __init__(self, vrs: list[int]):
        self.n = len(vrs)
        self.vr = (fmi2ValueReference * self.n)(*vrs)
        self.raw = (fmi2Real * self.n)()
        self.view = np.ctypeslib.as_array(self.raw)


@dataclass
class _Link:
    """Inputs of one destination fed by one source: set in one FMI call per type."""

    dst: int
    kind: str  # "Real" | "Integer" | "Boolean"
    vrs: list[int]
    src_index: np.ndarray  # indices into the master's value array
    buf: _RealBuffer | None = None


class Master:
    """Run a :class:`~orchestration.core.system.System` on a fixed communication grid.

    Parameters
    ----------
    system : System
        Components, FMU sources and connections.
    step : float
        Communication step h [s], > 0.
    start_time : float
        t0 [s].
    scheme : {"gauss-seidel", "jacobi"}
        Coupling scheme (see the module docstring).
    parameters : dict, optional
        ``{instance: {variable: value}}`` applied after the system file's own.
    allow_unconnected : bool
        Let unconnected inputs keep their start values instead of failing.
    fmi_call_logger : callable, optional
        ``logger(instance, function, seconds)``, called after every fmi2DoStep,
        fmi2GetReal and fmi2SetReal of the step loop with its duration (in the
        spirit of fmpy's ``fmi_call_logger``; ``odin-cosim bench`` uses it). Without
        it the loop calls the C functions directly, with nothing in between.
    """

    def __init__(
        self,
        system: System,
        step: float,
        start_time: float = 0.0,
        scheme: str = "gauss-seidel",
        parameters: dict[str, dict[str, Any]] | None = None,
        allow_unconnected: bool = False,
        fmi_call_logger: FmiCallLogger | None = None,
    ):
        if scheme not in SCHEMES:
            raise MasterError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
        if not (np.isfinite(step) and step > 0):
            raise MasterError(f"step must be finite and > 0, got {step!r}")
        self.system = system
        self.h = float(step)
        self.t0 = float(start_time)
        self.scheme = scheme
        self.parameters = {n: dict(c.parameters) for n, c in system.components.items()}
        for inst, values in (parameters or {}).items():
            if inst not in self.parameters:
                raise MasterError(f"parameters for unknown instance {inst!r}; instances: {list(self.parameters)}")
            self.parameters[inst].update(values)
        self.log: list[LogRecord] = []
        self._pending_errors: list[LogRecord] = []
        self._instances: list[_Instance] = []
        self.k = 0
        self._running = False
        self._callbacks = self._make_callbacks()
        self._fmi_call_logger = fmi_call_logger

        mds = {}
        for name in system.components:
            path = system.fmu_path(name)
            mds[name] = read_model_description(str(path))
        self._mds = mds
        problems = check_connections(system, mds, self.parameters, allow_unconnected)
        problems += self._check_parameter_types()
        if problems:
            raise MasterError(f"the system is not valid ({len(problems)} problem(s)): " + "; ".join(problems))
        self.order = self._derive_order()

    # ------------------------------------------------------------------ order
    def _derive_order(self) -> list[str]:
        names = list(self.system.components)
        deps = {}
        for name, md in self._mds.items():
            deps[name] = {u.variable.name: {d.name for d in (u.dependencies or [])}
                          if u.dependencies is not None else None for u in md.outputs}
        connected_outputs = {(c.start, c.start_var) for c in self.system.connections}
        after: dict[str, set[str]] = {n: set() for n in names}
        for con in self.system.connections:
            for (inst, out) in connected_outputs:
                if inst != con.end:
                    continue
                d = deps[inst].get(out)
                if d is None or con.end_var in d:  # no dependency info: assume feedthrough
                    after[con.end].add(con.start)
        order: list[str] = []
        remaining = list(names)
        while remaining:
            ready = [n for n in remaining if after[n] <= set(order) | {n}]
            if not ready:
                raise MasterError(
                    "algebraic loop: the outputs of " + ", ".join(remaining)
                    + " depend directly on each other's inputs"
                )
            order.append(ready[0])
            remaining.remove(ready[0])
        return order

    # ------------------------------------------------------------- FMI plumbing
    def _make_callbacks(self):
        def on_message(instance, status, category, message):
            rec = LogRecord(instance, status, category, message)
            self.log.append(rec)
            if rec.status >= 3:
                self._pending_errors.append(rec)

        return logging_callbacks(on_message)

    def _call(self, inst: _Instance, what: str, fn: Callable, *args):
        """Call an FMI function; fail on a non-OK status or a logged error."""
        self._pending_errors.clear()
        try:
            result = fn(*args)
        except Exception as exc:
            status = getattr(exc, "status", None)
            if status == 4:
                inst.fatal = True
            raise MasterError(self._failure_text(inst, what, str(exc))) from None
        if self._pending_errors:
            raise MasterError(self._failure_text(inst, what, "the FMU logged an error"))
        return result

    def _failure_text(self, inst: _Instance, what: str, reason: str) -> str:
        msgs = [r.message for r in self._pending_errors if r.instance in (inst.name, "")]
        msgs = msgs or [r.message for r in self._pending_errors]
        where = f"t = {self.time:g} s" if self._running else "initialization"
        detail = ("; " + " | ".join(msgs)) if msgs else ""
        return f"{inst.name}: {what} failed at {where}: {reason}{detail}"

    @property
    def time(self) -> float:
        """Current communication point t_k = t0 + k h."""
        return self.t0 + self.k * self.h

    # ------------------------------------------------------------------- setup
    def setup(self) -> None:
        """Instantiate, parameterize and initialize every FMU; propagate initial values."""
        index = {}
        offset = 0
        for name in self.order:
            md = self._mds[name]
            inst = _Instance(name, md, extract(str(self.system.fmu_path(name))))
            inst.variables = {v.name: v for v in md.modelVariables}
            lists = {"Real": inst.out_real, "Integer": inst.out_int,
                     "Enumeration": inst.out_int, "Boolean": inst.out_bool}
            by_vr = {}
            for v in md.modelVariables:
                if v.causality == "output" and v.type in lists:
                    lists[v.type].append(v.valueReference)
                    by_vr[v.valueReference] = v.name
            # the value array holds each instance's outputs as Real | Integer | Boolean
            inst.out_names = [by_vr[vr] for vr in inst.out_real + inst.out_int + inst.out_bool]
            inst.offset = offset
            offset += inst.n_out
            index[name] = len(self._instances)
            self._instances.append(inst)
        self.values = np.zeros(offset)
        self._pos = {(inst.name, n): inst.offset + i
                     for inst in self._instances for i, n in enumerate(inst.out_names)}
        self._index = index
        self._links_from: dict[int, list[_Link]] = {i: [] for i in range(len(self._instances))}
        groups: dict[tuple[int, int, str], tuple[list[int], list[int]]] = {}
        for con in self.system.connections:
            src, dst = index[con.start], index[con.end]
            var = self._instances[dst].variables[con.end_var]
            vrs, srcs = groups.setdefault((src, dst, var.type), ([], []))
            vrs.append(var.valueReference)
            srcs.append(self._pos[(con.start, con.start_var)])
        for (src, dst, kind), (vrs, srcs) in groups.items():
            buf = _RealBuffer(vrs) if kind == "Real" else None
            self._links_from[src].append(_Link(dst, kind, vrs, np.array(srcs, dtype=int), buf))
        self._real_out = [_RealBuffer(inst.out_real) for inst in self._instances]

        for inst in self._instances:
            md = inst.md
            inst.slave = FMU2Slave(guid=md.guid, unzipDirectory=inst.unzip_dir,
                                   modelIdentifier=md.coSimulation.modelIdentifier, instanceName=inst.name)
            self._call(inst, "instantiate", inst.slave.instantiate, False, self._callbacks, True)
            self._call(inst, "setupExperiment", inst.slave.setupExperiment, None, self.t0)
            self._call(inst, "enterInitializationMode", inst.slave.enterInitializationMode)
            self._apply_parameters(inst)
            dll = inst.slave.dll
            inst.do_step, inst.get_real, inst.set_real = (
                self._timed(inst.name, name, getattr(dll, name))
                for name in ("fmi2DoStep", "fmi2GetReal", "fmi2SetReal"))
        initialized: set[int] = set()
        for i, inst in enumerate(self._instances):
            for src in initialized:
                self._push(src, only_dst=i)
            self._call(inst, "exitInitializationMode", inst.slave.exitInitializationMode)
            self._read(i)
            initialized.add(i)
        self._push_all()
        for i in range(len(self._instances)):
            self._read(i)
        self._running = True

    def _timed(self, instance: str, function: str, fn: Callable) -> Callable:
        """``fn`` itself, or ``fn`` timed for the ``fmi_call_logger`` if there is one."""
        logger = self._fmi_call_logger
        if logger is None:
            return fn
        clock = time.perf_counter

        def timed(*args):
            t = clock()
            try:
                return fn(*args)
            finally:
                logger(instance, function, clock() - t)
        return timed

    def _apply_parameters(self, inst: _Instance) -> None:
        setters = {"Real": inst.slave.setReal, "Integer": inst.slave.setInteger,
                   "Enumeration": inst.slave.setInteger, "Boolean": inst.slave.setBoolean,
                   "String": inst.slave.setString}
        for pname, value in self.parameters[inst.name].items():
            v = inst.variables[pname]
            value = float(value) if v.type == "Real" else value
            self._call(inst, f"setting {pname}", setters[v.type], [v.valueReference], [value])

    # ------------------------------------------------------------ validation
    def _check_parameter_types(self) -> list[str]:
        """Every parameter value whose type does not fit its FMU variable (before any run)."""
        problems = []
        for inst, values in self.parameters.items():
            variables = {v.name: v for v in self._mds[inst].modelVariables}
            for pname, value in values.items():
                v = variables.get(pname)
                if v is not None and not fits_fmi_type(v.type, value):
                    problems.append(f"parameter {inst}.{pname} is {v.type}: expected "
                                    f"{FMI_EXPECTED.get(v.type, v.type)}, got {value!r}")
        return problems

    # ------------------------------------------------------------- data moves
    def _read(self, i: int) -> None:
        inst = self._instances[i]
        o = inst.offset
        buf = self._real_out[i]
        if buf.n:
            if inst.get_real(inst.slave.component, buf.vr, buf.n, buf.raw) > 1 or self._pending_errors:
                raise MasterError(self._failure_text(inst, "fmi2GetReal", "the FMU reported an error"))
            self.values[o:o + buf.n] = buf.view
            o += buf.n
        if inst.out_int:
            self.values[o:o + len(inst.out_int)] = self._call(
                inst, "fmi2GetInteger", inst.slave.getInteger, inst.out_int)
            o += len(inst.out_int)
        if inst.out_bool:
            self.values[o:o + len(inst.out_bool)] = self._call(
                inst, "fmi2GetBoolean", inst.slave.getBoolean, inst.out_bool)

    def _push(self, src: int, only_dst: int | None = None) -> None:
        for link in self._links_from[src]:
            if only_dst is not None and link.dst != only_dst:
                continue
            slave = self._instances[link.dst].slave
            vals = self.values[link.src_index]
            dst = self._instances[link.dst]
            if link.kind == "Real":
                link.buf.view[:] = vals
                if dst.set_real(slave.component, link.buf.vr, link.buf.n, link.buf.raw) > 1 \
                        or self._pending_errors:
                    raise MasterError(self._failure_text(dst, "fmi2SetReal", "the FMU reported an error"))
            elif link.kind == "Boolean":
                self._call(dst, "fmi2SetBoolean", slave.setBoolean, link.vrs, [bool(x) for x in vals])
            else:
                self._call(dst, "fmi2SetInteger", slave.setInteger, link.vrs, [int(x) for x in vals])

    def _push_all(self) -> None:
        for src in range(len(self._instances)):
            self._push(src)

    # ------------------------------------------------------------------- steps
    def step(self) -> float:
        """Advance every FMU from t_k to t_k+1 = t0 + (k+1) h; returns t_k+1."""
        t, h = self.time, self.h
        if self.scheme == "gauss-seidel":
            for i, inst in enumerate(self._instances):
                self._do_step(inst, t, h)
                self._read(i)
                self._push(i)
        else:
            for inst in self._instances:
                self._do_step(inst, t, h)
            for i in range(len(self._instances)):
                self._read(i)
            self._push_all()
        self.k += 1
        return self.time

    def _do_step(self, inst: _Instance, t: float, h: float) -> None:
        status = inst.do_step(inst.slave.component, t, h, 1)  # noSetFMUStatePriorToCurrentPoint
        if status > 1 or self._pending_errors:  # warnings pass, as in _call
            if status == 4:
                inst.fatal = True
            label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
            raise MasterError(self._failure_text(inst, "doStep", f"fmi2DoStep returned {label}"))

    # ----------------------------------------------------------------- access
    @property
    def output_names(self) -> list[str]:
        """``instance.variable`` of every output, in the layout of :attr:`values`."""
        return [f"{inst.name}.{n}" for inst in self._instances for n in inst.out_names]

    def output_types(self) -> list[str]:
        return [inst.variables[n].type for inst in self._instances for n in inst.out_names]

    def value(self, instance: str, variable: str) -> float:
        return float(self.values[self._pos[(instance, variable)]])

    @property
    def model_descriptions(self) -> dict[str, Any]:
        """Instance name -> fmpy ``ModelDescription`` of its FMU (read-only use)."""
        return dict(self._mds)

    def fmu_path(self, instance: str) -> Path:
        """The FMU file instance ``instance`` runs."""
        return self.system.fmu_path(instance)

    def guids(self) -> dict[str, str]:
        return {n: md.guid for n, md in self._mds.items()}

    def close(self) -> None:
        """Terminate and free every instance.

        The shared libraries stay loaded: unloading a pythonfmu library leaves
        objects behind that crash Python's garbage collector. An instance that
        returned fmi2Fatal is not called again (FMI 2.0, section 2.1.3).
        """
        for inst in self._instances:
            if inst.slave is None or inst.fatal:
                continue
            try:
                inst.slave.terminate()
            except Exception:
                pass
            try:
                inst.slave.fmi2FreeInstance(inst.slave.component)
            except Exception:
                pass
            inst.slave = None
        for inst in self._instances:
            shutil.rmtree(inst.unzip_dir, ignore_errors=True)

    def __enter__(self) -> "Master":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
