"""The co-simulation master: fixed-step Gauss-Seidel or Jacobi over FMI 2.0 and 3.0 FMUs.

The algorithm, in full::

    setup:   check the wiring; instantiate every FMU; apply parameters;
             for c in order: set c's inputs from initialized sources, exit c's
             initialization mode, read c's outputs;
             finally set every input from its source (initial value propagation).
    step k:  t_k = t0 + k h
             gauss-seidel: for c in order: set c's inputs from the latest values read;
                                           c.doStep(t_k, h); read c
             jacobi:       for c: c.doStep(t_k, h);  for c: read c;  set every input

(Setting c's inputs just before c steps is setting them right after each source was read:
between the two, nothing reads c.)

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

**The value store.** Every Real the master moves lives in one ctypes array. Each
instance's outputs that feed a connection are read, in the order of the inputs they
feed, into a block of their own, followed by the outputs that are only recorded; so a
step is one fmi2GetReal per instance straight into the store and one fmi2SetReal per
(source, destination) pair straight out of it, with nothing allocated, sliced or
converted in between (:mod:`orchestration.core.fmi`). Where an instance is fed by two
others, their blocks are placed side by side (the first source's block ending its region,
the second's starting the next: :meth:`Master._chains`); an instance's incoming blocks
that lie side by side are one SetReal of one run of the store (the closed loop: one SetReal each for the plant and the controller,
11 FMI calls per step instead of 13). Outputs that are neither connected nor recorded are
not read at all. Integer and Boolean outputs are read the
same way, one fmi2GetInteger / fmi2GetBoolean per instance and kind straight into a
ctypes buffer of their own (the recorder copies from those buffers too); connections
of Integers and Booleans (none in the shipped systems) take the ordinary path.

**The step loop** is one flat list of prepared calls (per instance: the SetReal of its
inputs, DoStep, the reads), each a ``functools.partial`` of the C function (no Python frame
in between; the communication point is one ctypes double set once per step) whose status
is compared with fmi2Warning; nothing is allocated, imported or looked up by name in the
loop.

**Errors.** A status worse than fmi2Warning fails the call with the instance, the
function, the time and the FMU's messages; so does a message of status fmi2Error or worse
logged during the call (an FMU that cannot return the status it means, such as a
pythonfmu FMU without the project's loader, still logs it). An instance that returned
fmi2Fatal is never called again.

**Checkpoints.** :meth:`Master.checkpoint` returns every instance's serialized FMU state
with the step count and the value store; :meth:`Master.restore` puts them back, so a run
continues from there bit for bit (the FMUs must declare canGetAndSetFMUstate and
canSerializeFMUstate).
"""

from __future__ import annotations

import ctypes
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..errors import MasterError
from .fmi import (
    FmuInstance,
    open_instance,
    read_model_description,
    status_label,
    unpack,
)
from .check import check_connections
from .ssp import System
from .validate import SCHEMES, fmi_type_problem

__all__ = ["FmiCallLogger", "LogRecord", "Master", "MasterError", "SCHEMES"]

#: ``logger(instance, function, seconds)``: called after each hot-path FMI call
#: (DoStep, GetReal, SetReal, GetInteger, GetBoolean) with the time it took, when given
#: to the master.
FmiCallLogger = Callable[[str, str, float], None]

#: Format tag of a master checkpoint (a dict of JSON types and bytes).
CHECKPOINT_FORMAT = "odin-cosim checkpoint 1"


@dataclass
class LogRecord:
    instance: str
    status: int
    category: str
    message: str


@dataclass
class _Link:
    """The Real inputs of ``dst`` fed by ``src``: one SetReal from one block of the store."""

    src: int
    dst: int
    vrs: list[int]             # destination value references
    offset: int = 0            # start of the block in the store
    write: Callable[[], int] | None = None


@dataclass
class _Slow:
    """Integer/Boolean inputs of ``dst`` fed by ``src`` (ordinary fmpy calls)."""

    src: int
    dst: int
    kind: str
    vrs: list[int]
    positions: list[int]       # index in the aux array of each source value


@dataclass
class _Node:
    """One component in the step order, with what the loop calls for it."""

    inst: FmuInstance
    real_vrs: list[int] = field(default_factory=list)   # read into store[offset:...]
    offset: int = 0
    aux: list[tuple[str, list[int], int]] = field(default_factory=list)  # (kind, vrs, aux start)
    aux_reads: list = field(default_factory=list)      # (kind, read, buffer view, aux start)
    links: list[_Link] = field(default_factory=list)
    slow: list[_Slow] = field(default_factory=list)
    do_step: Callable[[], int] | None = None  # from Master._t_arg over Master._h_arg
    read: Callable[[], int] | None = None
    #: what the step loop calls after DoStep: (call, instance it addresses, function name)
    calls: list = field(default_factory=list)
    #: its Real inputs as contiguous runs of the store: (destination vrs, store offset)
    input_runs: list = field(default_factory=list)
    #: what sets this instance's Real inputs before it steps (Gauss-Seidel): one per run
    set_inputs: list = field(default_factory=list)
    #: a Gauss-Seidel step of this instance with Integer/Boolean links: DoStep, the reads,
    #: the SetReal of each outgoing link (then the slow links)
    step_then_push: list = field(default_factory=list)


class Master:
    """Run a :class:`~orchestration.core.ssp.model.System` on a fixed communication grid.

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
        ``logger(instance, function, seconds)``, called after every DoStep, GetReal,
        SetReal, GetInteger and GetBoolean of the step loop with its duration (in the
        spirit of fmpy's ``fmi_call_logger``; ``odin-cosim bench`` uses it). Without it
        the loop calls the C functions directly, with nothing in between.
    fmi_call_clock : callable, optional
        The clock the logger's durations are read from (default ``time.perf_counter``, in
        seconds); e.g. ``time.thread_time_ns`` for CPU time that other processes do not
        inflate (the logger then gets nanoseconds).
    record : list of str, optional
        The outputs ``instance.variable`` to make available in :attr:`values` (and to
        read every step); default every output.
    on_message : callable, optional
        ``on_message(record)`` for every message an FMU logs (e.g. to print it). The FMUs
        are instantiated with logging on: pythonfmu 0.7 drops even error messages
        otherwise, and the master needs them.
    inputs : InputTable, optional
        An input file (:mod:`orchestration.core.inputs`): its columns drive unconnected Real
        inputs, set at every communication point before the FMUs step.
    unzip_dirs : dict, optional
        ``{FMU file: folder}``: FMUs already unzipped by the caller (a campaign's shared,
        read-only copies), used as they are and never removed. Any other FMU is unzipped by
        :func:`orchestration.core.fmi.unpack` (once per FMU content, kept between runs).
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
        record: list[str] | None = None,
        on_message: Callable[[LogRecord], None] | None = None,
        inputs: Any = None,
        unzip_dirs: dict[str, str] | None = None,
        fmi_call_clock: Callable[[], float] | None = None,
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
        self._on_message = on_message
        self._pending_errors: list[LogRecord] = []
        self._nodes: list[_Node] = []
        self.k = 0
        self._running = False
        self._fmi_call_logger = fmi_call_logger
        self._fmi_call_clock = fmi_call_clock or time.perf_counter
        self._unzip_dirs = {os.path.realpath(k): str(v) for k, v in (unzip_dirs or {}).items()}
        self._owned_dirs: list[str] = []

        self._mds = {name: read_model_description(system.fmu_path(name))
                     for name in system.components}
        self.inputs = inputs
        problems = check_connections(system, self._mds, self.parameters, allow_unconnected=True)
        problems += self._check_inputs(allow_unconnected)
        problems += self._check_parameter_types()
        if problems:
            raise MasterError(f"the system is not valid ({len(problems)} problem(s)): " + "; ".join(problems))
        self.order = self._derive_order()
        # per instance in step order: Reals, then Integers, then Booleans (model description
        # order within each); Strings are not values of the store
        groups = (("Real",), ("Integer", "Enumeration", "Int32"), ("Boolean",))
        all_outputs = [f"{n}.{v.name}" for n in self.order for g in groups
                       for v in self._mds[n].modelVariables
                       if v.causality == "output" and (v.type in g or _kind(v.type) == g[0])]
        if record is None:
            self.output_names = all_outputs
        else:
            unknown = sorted(set(record) - set(all_outputs))
            if unknown:
                raise MasterError(f"cannot record {unknown}: not outputs of the system")
            wanted = set(record)
            self.output_names = [n for n in all_outputs if n in wanted]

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

    # ------------------------------------------------------------------ calls
    def _message(self, instance: str, status: int, category: str, message: str) -> None:
        rec = LogRecord(instance, status, category, message)
        self.log.append(rec)
        if rec.status >= 3:
            self._pending_errors.append(rec)
        if self._on_message is not None:
            self._on_message(rec)

    def _call(self, node: _Node, what: str, fn: Callable, *args):
        """A cold-path call through fmpy; fail on an exception or a logged error."""
        self._pending_errors.clear()
        try:
            result = fn(*args)
        except Exception as exc:
            if getattr(exc, "status", None) == 4:
                node.inst.fatal = True
            raise MasterError(self._failure_text(node, what, str(exc))) from None
        if self._pending_errors:
            raise MasterError(self._failure_text(node, what, "the FMU logged an error"))
        return result

    def _check(self, status: int, node: _Node, what: str) -> None:
        """After a hot-path call: fail on a status worse than warning or a logged error."""
        if status > 1 or self._pending_errors:
            if status == 4:
                node.inst.fatal = True
            raise MasterError(self._failure_text(
                node, what, f"it returned {status_label(status)}" if status > 1
                else "the FMU logged an error"))

    def _failure_text(self, node: _Node, what: str, reason: str) -> str:
        name = node.inst.name
        msgs = [r.message for r in self._pending_errors if r.instance in (name, "")]
        msgs = msgs or [r.message for r in self._pending_errors]
        where = f"t = {self.time:g} s" if self._running else "initialization"
        detail = ("; " + " | ".join(msgs)) if msgs else ""
        return f"{name}: {what} failed at {where}: {reason}{detail}"

    def timed_call(self, instance: str, function: str, fn: Callable) -> Callable:
        """``fn`` itself, or ``fn`` timed for the ``fmi_call_logger`` if there is one (on
        ``fmi_call_clock``): how every call of the step loop is wrapped."""
        logger = self._fmi_call_logger
        if logger is None:
            return fn
        clock = self._fmi_call_clock

        def timed(*args):
            t = clock()
            try:
                return fn(*args)
            finally:
                logger(instance, function, clock() - t)
        return timed

    @property
    def time(self) -> float:
        """Current communication point t_k = t0 + k h."""
        return self.t0 + self.k * self.h

    # ------------------------------------------------------------------- setup
    def _layout(self) -> None:
        """Place every needed output in the store; plan every transfer (module docstring)."""
        index = {name: i for i, name in enumerate(self.order)}
        recorded = {tuple(n.split(".", 1)) for n in self.output_names}
        real_links: dict[tuple[int, int], list[tuple[int, int, str]]] = {}
        slow_links: dict[tuple[int, int, str], list[tuple[str, int]]] = {}
        for con in self.system.connections:
            src, dst = index[con.start], index[con.end]
            sinst, dinst = self._nodes[src].inst, self._nodes[dst].inst
            dvr = dinst.variables[con.end_var].valueReference
            kind = dinst.kind(con.end_var)
            if kind == "Real":
                real_links.setdefault((src, dst), []).append(
                    (dvr, sinst.variables[con.start_var].valueReference, con.start_var))
            else:
                slow_links.setdefault((src, dst, kind), []).append((con.start_var, dvr))
        real_links = {key: sorted(pairs) for key, pairs in sorted(real_links.items())}
        head, tail, succ = self._chains(real_links)
        self._real_pos: dict[tuple[str, str], int] = {}
        self._aux_pos: dict[tuple[str, str], int] = {}
        offset = n_aux = 0
        for i in self._region_order(succ):
            node = self._nodes[i]
            inst, node.offset = node.inst, offset
            # the block this region starts with (a merged input block's second half), the
            # other outgoing Real connection groups (ascending destination order), the
            # recorded outputs not read yet, the block it ends with (a first half)
            mine = [(dst, pairs) for (src, dst), pairs in real_links.items() if src == i]
            first = [b for b in mine if b[0] == head.get(i)]
            last = [b for b in mine if b[0] == tail.get(i)]
            middle = [b for b in mine if b[0] not in (head.get(i), tail.get(i))]

            def add_block(dst, pairs):
                link = _Link(i, dst, [d for d, _, _ in pairs], offset + len(node.real_vrs))
                for j, (_, svr, svar) in enumerate(pairs):
                    self._real_pos.setdefault((inst.name, svar), link.offset + j)
                node.real_vrs.extend(svr for _, svr, _ in pairs)
                node.links.append(link)

            for dst, pairs in first + middle:
                add_block(dst, pairs)
            feeds = {svar for (src, _, _), pairs in slow_links.items() if src == i
                     for svar, _ in pairs}
            discrete: dict[str, list] = {"Integer": [], "Boolean": []}
            later = {svar for _, pairs in last for _, _, svar in pairs}
            for v in inst.md.modelVariables:
                if v.causality != "output" or ((inst.name, v.name) not in recorded
                                               and v.name not in feeds):
                    continue
                kind = inst.kind(v.name)
                if kind == "Real" and (inst.name, v.name) not in self._real_pos \
                        and v.name not in later:
                    self._real_pos[(inst.name, v.name)] = offset + len(node.real_vrs)
                    node.real_vrs.append(v.valueReference)
                elif kind in discrete:
                    discrete[kind].append(v)
            for dst, pairs in last:
                add_block(dst, pairs)
            node.links.sort(key=lambda link: link.dst)
            for kind, variables in discrete.items():  # one contiguous aux block per kind
                if variables:
                    node.aux.append((kind, [v.valueReference for v in variables], n_aux))
                    for v in variables:
                        self._aux_pos[(inst.name, v.name)] = n_aux
                        n_aux += 1
            offset += len(node.real_vrs)
        for (src, dst, kind), pairs in slow_links.items():
            positions = [self._aux_pos[(self._nodes[src].inst.name, svar)] for svar, _ in pairs]
            self._nodes[dst].slow.append(_Slow(src, dst, kind, [vr for _, vr in pairs], positions))
        self._has_slow = any(node.slow for node in self._nodes)
        self._store = (ctypes.c_double * max(offset, 1))()
        # the communication point and step of every DoStep (set once per step)
        self._t_arg, self._h_arg = ctypes.c_double(self.t0), ctypes.c_double(self.h)
        self._real = np.ctypeslib.as_array(self._store)[:offset]
        self._n_aux = n_aux
        self._aux_blocks: list[tuple[np.ndarray, int]] = []  # (view of a buffer, aux start)
        for node in self._nodes:
            for link in node.links:
                dst = self._nodes[link.dst].inst
                link.write = self.timed_call(dst.name, "SetReal",
                                         dst.real_writer(link.vrs, self._store, link.offset))
        # per destination, what sets its Real inputs before it steps (Gauss-Seidel): its
        # incoming blocks joined where they lie side by side in the store, one SetReal each
        for d, node in enumerate(self._nodes):
            incoming = sorted((link for src in self._nodes for link in src.links if link.dst == d),
                              key=lambda link: link.offset)
            runs: list[tuple[list[int], int]] = []
            for link in incoming:
                if runs and runs[-1][1] + len(runs[-1][0]) == link.offset:
                    runs[-1] = (runs[-1][0] + link.vrs, runs[-1][1])
                else:
                    runs.append((list(link.vrs), link.offset))
            node.input_runs = runs
            node.set_inputs = [(self.timed_call(node.inst.name, "SetReal", node.inst.real_writer(
                vrs, self._store, at)), node, "SetReal") for vrs, at in runs]
        # the recorded outputs, in output_names order: positions in [store | aux]
        self._record_select = np.array(
            [self._real_pos[key] if key in self._real_pos else offset + self._aux_pos[key]
             for key in (tuple(n.split(".", 1)) for n in self.output_names)], dtype=int)

    @staticmethod
    def _chains(real_links: dict) -> tuple[dict, dict, dict]:
        """Which destinations get one SetReal of two sources' adjacent blocks.

        A destination fed by exactly two instances a and b, whose inputs from a all precede
        those from b, can be set in one call if a's block to it ends a's region of the store
        and b's block starts b's, and b's region follows a's. Each region has at most one
        successor and one predecessor, and one block at each end; candidates are taken in
        order while they fit (no cycle). Returns (head, tail, succ): region -> the
        destination whose block starts it / ends it, region -> the region after it.
        """
        sources: dict[int, list[int]] = {}
        for (src, dst) in real_links:
            sources.setdefault(dst, []).append(src)
        head: dict[int, int] = {}
        tail: dict[int, int] = {}
        succ: dict[int, int] = {}
        pred: dict[int, int] = {}
        for dst, srcs in sorted(sources.items()):
            if len(srcs) != 2:
                continue
            a, b = sorted(srcs, key=lambda s: real_links[(s, dst)][0][0])
            if max(d for d, _, _ in real_links[(a, dst)]) > min(d for d, _, _ in real_links[(b, dst)]):
                continue  # interleaved references: no single ascending run
            if a in succ or b in pred or a in tail or b in head or a == b:
                continue
            x = b  # no cycle: following b's successors must not lead back to a
            while x in succ and x != a:
                x = succ[x]
            if x == a:
                continue
            succ[a], pred[b], tail[a], head[b] = b, a, dst, dst
        return head, tail, succ

    def _region_order(self, succ: dict) -> list[int]:
        """Instances in step order, each chain (a -> succ[a] -> ...) kept together."""
        preds = set(succ.values())
        order, seen = [], set()
        for i in range(len(self._nodes)):
            if i in seen or i in preds:
                continue
            while True:
                order.append(i)
                seen.add(i)
                if i not in succ:
                    break
                i = succ[i]
        order += [i for i in range(len(self._nodes)) if i not in seen]  # (cycles: refused above)
        return order

    def setup(self) -> None:
        """Instantiate, parameterize and initialize every FMU; propagate initial values."""
        for name in self.order:
            md = self._mds[name]
            inst = open_instance(name, md, self._unzipped(self.system.fmu_path(name)),
                                 self._message, logging_on=True)
            self._nodes.append(_Node(inst))
        for node in self._nodes:
            self._call(node, "instantiate", node.inst.instantiate)
            self._call(node, "enterInitializationMode", node.inst.enter_initialization, self.t0)
            self._apply_parameters(node)
        self._layout()
        self._plan_inputs()
        self._set_inputs(self.t0)
        for node in self._nodes:
            inst = node.inst
            node.do_step = self.timed_call(inst.name, "DoStep", inst.stepper(self._t_arg, self._h_arg))
            if node.real_vrs:
                node.read = self.timed_call(inst.name, "GetReal",
                                        inst.real_reader(node.real_vrs, self._store, node.offset))
            node.aux_reads = []
            for kind, vrs, start in node.aux:
                read, view = inst.discrete_reader(kind, vrs)
                node.aux_reads.append((kind, self.timed_call(inst.name, f"Get{kind}", read), view, start))
                self._aux_blocks.append((view, start))
            node.calls = ([(node.read, node, "GetReal")] if node.read is not None else []) \
                + [(read, node, f"Get{kind}") for kind, read, _, _ in node.aux_reads]
        self._aux_blocks.sort(key=lambda block: block[1])
        # Gauss-Seidel in one flat list: per instance in order, the SetReal of its inputs
        # (from the latest values read), DoStep, the reads
        self._sequence = [entry for node in self._nodes for entry in
                          [*node.set_inputs, (node.do_step, node, "DoStep"), *node.calls]]
        for node in self._nodes:
            node.step_then_push = [(node.do_step, node, "DoStep"), *node.calls,
                                   *((link.write, self._nodes[link.dst], "SetReal")
                                     for link in node.links)]
        initialized: set[int] = set()
        for i, node in enumerate(self._nodes):
            for src in sorted(initialized):
                self._push(src, only_dst=i)
            self._call(node, "exitInitializationMode", node.inst.exit_initialization)
            self._read(i)
            initialized.add(i)
        self._push_all()
        for i in range(len(self._nodes)):
            self._read(i)
        self._running = True

    def _unzipped(self, fmu: Path) -> str:
        """The folder an FMU runs from: the caller's (``unzip_dirs``) or :func:`unpack`'s."""
        given = self._unzip_dirs.get(os.path.realpath(fmu))
        if given is not None:
            return given
        folder, owned = unpack(fmu)
        if owned:
            self._owned_dirs.append(folder)
        return folder

    def _plan_inputs(self) -> None:
        """Per instance: the driven inputs, a buffer in the store's type, the raw writer."""
        self._input_plan = []
        if self.inputs is None:
            return
        col = {c: j for j, c in enumerate(self.inputs.columns)}
        for node in self._nodes:
            mine = [(v.valueReference, col[f"{node.inst.name}.{v.name}"])
                    for v in node.inst.md.modelVariables
                    if (node.inst.name, v.name) in self._driven]
            if not mine:
                continue
            buf = (ctypes.c_double * len(mine))()
            write = node.inst.real_writer([vr for vr, _ in mine], buf, 0)
            self._input_plan.append((node, np.ctypeslib.as_array(buf),
                                     np.array([j for _, j in mine]), write))

    def _set_inputs(self, t: float) -> None:
        for node, view, cols, write in self._input_plan:
            view[:] = self.inputs.at(t)[cols]
            self._check(write(), node, "SetReal (input file)")

    def _apply_parameters(self, node: _Node) -> None:
        inst = node.inst
        for pname, value in self.parameters[inst.name].items():
            v = inst.variables[pname]
            kind = inst.kind(pname)
            value = float(value) if kind == "Real" else value
            self._call(node, f"setting {pname}", inst.set, kind, [v.valueReference], [value])

    # ------------------------------------------------------------ validation
    def _check_inputs(self, allow_unconnected: bool) -> list[str]:
        """Input-file columns that are not unconnected Real inputs; inputs left undriven."""
        problems = []
        connected = {(c.end, c.end_var) for c in self.system.connections}
        driven = set()
        for col in (self.inputs.columns if self.inputs is not None else []):
            inst, _, var = col.partition(".")
            v = next((x for x in self._mds[inst].modelVariables if x.name == var), None) \
                if inst in self._mds else None
            where = f"input file {self.inputs.path}: column {col}"
            if v is None:
                problems.append(f"{where}: no such variable")
            elif v.causality != "input" or _kind(v.type) != "Real":
                problems.append(f"{where}: not a Real input (causality {v.causality}, {v.type})")
            elif (inst, var) in connected:
                problems.append(f"{where}: the input is connected; an input file drives "
                                f"unconnected inputs only")
            else:
                driven.add((inst, var))
        self._driven = driven
        if not allow_unconnected:
            for inst, md in self._mds.items():
                for v in md.modelVariables:
                    if v.causality == "input" and (inst, v.name) not in connected | driven:
                        problems.append(f"input {inst}.{v.name} is not connected")
        return problems

    def _check_parameter_types(self) -> list[str]:
        """Every parameter value whose type does not fit its FMU variable (before any run)."""
        problems = []
        for inst, values in self.parameters.items():
            variables = {v.name: v for v in self._mds[inst].modelVariables}
            for pname, value in values.items():
                v = variables.get(pname)
                problem = None if v is None else fmi_type_problem(_kind(v.type), value)
                if problem:
                    problems.append(f"parameter {inst}.{pname} is {v.type}: {problem}")
        return problems

    # ------------------------------------------------------------- data moves
    def _read(self, i: int) -> None:
        node = self._nodes[i]
        if node.read is not None:
            self._check(node.read(), node, "GetReal")
        if node.aux_reads:
            self._read_aux(node)

    def _read_aux(self, node: _Node) -> None:
        for kind, read, _, _ in node.aux_reads:
            self._check(read(), node, f"Get{kind}")

    def _aux_values(self) -> np.ndarray:
        """The Integer and Boolean outputs read, as floats, in aux order."""
        if not self._aux_blocks:
            return np.zeros(self._n_aux)
        return np.concatenate([view for view, _ in self._aux_blocks]).astype(float)

    def _push(self, src: int, only_dst: int | None = None) -> None:
        for link in self._nodes[src].links:
            if only_dst is None or link.dst == only_dst:
                self._check(link.write(), self._nodes[link.dst], "SetReal")
        if self._has_slow:
            self._push_slow(src, only_dst)

    def _push_slow(self, src: int, only_dst: int | None = None) -> None:
        aux = None  # the Integer/Boolean values read, gathered once per call
        for j, node in enumerate(self._nodes):
            if only_dst is not None and j != only_dst:
                continue
            for s in node.slow:
                if s.src == src:
                    if aux is None:
                        aux = self._aux_values()
                    values = [aux[k] for k in s.positions]
                    values = ([bool(x) for x in values] if s.kind == "Boolean"
                              else [int(x) for x in values])
                    self._call(node, f"Set{s.kind}", node.inst.set, s.kind, s.vrs, values)

    def _push_all(self) -> None:
        for src in range(len(self._nodes)):
            self._push(src)

    # ------------------------------------------------------------------- steps
    def step(self) -> float:
        """Advance every FMU from t_k to t_k+1 = t0 + (k+1) h; returns t_k+1."""
        t = self.t0 + self.k * self.h
        nodes = self._nodes
        if self._input_plan:
            self._set_inputs(t)
        self._t_arg.value = t
        pending = self._pending_errors  # messages of status Error or worse (self._message)
        if self.scheme == "jacobi":
            for node in nodes:
                status = node.do_step()
                if status > 1 or pending:
                    self._check(status, node, "DoStep")
            for i in range(len(nodes)):
                self._read(i)
            self._push_all()
        elif self._has_slow:  # Integer/Boolean connections: per instance, then its slow links
            for i, node in enumerate(nodes):
                for call, target, what in node.step_then_push:
                    status = call()
                    if status > 1 or pending:
                        self._check(status, target, what)
                self._push_slow(i)
        else:
            for call, target, what in self._sequence:
                status = call()
                if status > 1 or pending:
                    self._check(status, target, what)
        self.k += 1
        return self.t0 + self.k * self.h

    # ----------------------------------------------------------- checkpoints
    def checkpoint(self) -> dict[str, Any]:
        """Every instance's serialized FMU state, the step count and the value store."""
        states = {}
        for node in self._nodes:
            if not node.inst.can_save_state:
                raise MasterError(f"{node.inst.name}: its FMU cannot save its state "
                                  f"(canGetAndSetFMUstate/canSerializeFMUstate false)")
            states[node.inst.name] = self._call(node, "GetFMUstate", node.inst.save_state)
        return {"format": CHECKPOINT_FORMAT, "k": self.k, "t0": self.t0, "h": self.h,
                "states": states, "real": self._real.tolist(), "aux": self._aux_values().tolist(),
                "guids": self.guids()}

    def restore(self, cp: dict[str, Any]) -> None:
        """Return to a :meth:`checkpoint` of a master of the same system, step and FMUs."""
        if cp.get("format") != CHECKPOINT_FORMAT:
            raise MasterError(f"not a checkpoint of this master (format {cp.get('format')!r})")
        if cp["t0"] != self.t0 or cp["h"] != self.h:
            raise MasterError(f"the checkpoint is of a run with t0 = {cp['t0']} s, h = {cp['h']} s; "
                              f"this one has t0 = {self.t0} s, h = {self.h} s")
        if cp["guids"] != self.guids():
            changed = sorted(k for k in self.guids() if cp["guids"].get(k) != self.guids()[k])
            raise MasterError(f"the checkpoint was made with other FMUs ({', '.join(changed)} differ)")
        for node in self._nodes:
            self._call(node, "SetFMUstate", node.inst.restore_state, cp["states"][node.inst.name])
        self._real[:] = cp["real"]
        for view, start in self._aux_blocks:
            view[:] = cp["aux"][start:start + len(view)]
        self.k = int(cp["k"])

    # ----------------------------------------------------------------- access
    @property
    def values(self) -> np.ndarray:
        """The recorded outputs now, in :attr:`output_names` order (a new array)."""
        return np.concatenate([self._real, self._aux_values()])[self._record_select]

    def record_layout(self) -> tuple[list[np.ndarray], np.ndarray]:
        """(sources, select): the live arrays [store, Integer/Boolean buffers...] and, for
        each of :attr:`output_names`, its index in their concatenation. A recorder copies
        the sources each step (no allocation; the buffers are cast to float) and selects
        the columns when it writes."""
        return [self._real, *(view for view, _ in self._aux_blocks)], self._record_select

    def output_types(self) -> list[str]:
        types = {n: {v.name: _kind(v.type) for v in md.modelVariables} for n, md in self._mds.items()}
        return [types[inst][var] for inst, var in (n.split(".", 1) for n in self.output_names)]

    def value(self, instance: str, variable: str) -> float:
        key = (instance, variable)
        if key in self._real_pos:
            return float(self._real[self._real_pos[key]])
        if key in self._aux_pos:
            return float(self._aux_values()[self._aux_pos[key]])
        raise KeyError(f"{instance}.{variable} is not read by this master (not recorded or connected)")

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
        for node in self._nodes:
            inst = node.inst
            if inst.slave is None or inst.fatal:
                continue
            try:
                inst.terminate()
            except Exception:
                pass
            try:
                inst.free()
            except Exception:
                pass
            inst.slave = None
        for folder in self._owned_dirs:  # temporary unzipped folders (not the cache's)
            shutil.rmtree(folder, ignore_errors=True)
        self._owned_dirs = []

    def __enter__(self) -> "Master":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _kind(fmpy_type: str) -> str:
    from .fmi import TYPE_OF

    return TYPE_OF.get(fmpy_type, fmpy_type)
