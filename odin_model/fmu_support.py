"""The thin adapter between the pure model functions and pythonfmu (FMI 2.0) or pythonfmu3 (FMI 3.0).

Every FMU of the project derives from :class:`OdinSlave`. A slave script registers its
variables in ``__init__`` (:meth:`OdinSlave.add_vector`, :meth:`~OdinSlave.add_parameter`,
:meth:`~OdinSlave.add_output`, ...) and implements the hooks :meth:`~OdinSlave.configure`,
:meth:`~OdinSlave.initialize_state`, :meth:`~OdinSlave.step`,
:meth:`~OdinSlave.compute_outputs` and, if it has state beyond its variables,
:meth:`~OdinSlave.hidden_state` / :meth:`~OdinSlave.restore_hidden_state`. Everything an
importer can see is implemented once, here:

**Value store.** All values live in two flat Python lists indexed by value reference
(``_real`` for Reals, ``_other`` for Integers, Booleans and Strings; ``None`` where the
reference is of the other kind), so ``fmi2GetReal``/``fmi2SetReal`` are a slice each
(pythonfmu's own bodies look up and call one getter per variable). A request seen before
(a master repeats the same few every step) is recognized by one list comparison and
served from the plan made the first time, after every check of the references was done
then; the checks that depend on the call (the state, the values being finite, their
number) are made on every call. A vector ``eta[1..6]`` is a :class:`Slot` of consecutive
references; hooks read it with :meth:`~OdinSlave.get` and write it with
:meth:`~OdinSlave.put`, on Python floats.

**The FMI state machine** (FMI 2.0 section 4.2.4; the same states serve FMI 3.0's
Co-Simulation without event mode):

=================  ===========================================================
state              entered by
=================  ===========================================================
INSTANTIATED       instantiation (and fmi2Reset, which makes a new instance)
INITIALIZATION     EnterInitializationMode
STEP_COMPLETE      ExitInitializationMode; a successful DoStep
STEP_FAILED        a DoStep that returned Discard (the state was kept)
TERMINATED         Terminate
ERROR              an unexpected failure inside a model hook (a bug)
=================  ===========================================================

Allowed calls (as the Modelica Association's Reference FMUs): SetupExperiment and
EnterInitializationMode in INSTANTIATED; ExitInitializationMode in INITIALIZATION; DoStep
in STEP_COMPLETE; Terminate in STEP_COMPLETE and STEP_FAILED; Get* in every state but
INSTANTIATED; Set* in INSTANTIATED, INITIALIZATION and STEP_COMPLETE; the FMU-state
functions in every state. Parameters are ``fixed``: they may be set before
ExitInitializationMode only. Inputs may be set in all three.

**Statuses.** A call the FMU cannot honour logs a message naming the variable and the rule,
with status fmi2Error (fmi2Discard where the standard says so: a DoStep that cannot be
completed, whose state is then kept), and changes nothing. pythonfmu returns fmi2OK from
every call but DoStep; the project's loader shim in front of it (``fmus/native``) returns
the worst status logged during a call, so the importer *receives* fmi2Error. The rules:

* unknown value references, or references of another type, in any Get*/Set*;
* a call in a state where it is not allowed, a parameter set after initialization, an
  output set at all;
* a non-finite Real for an input or parameter (the value is not applied);
* a DoStep whose ``currentCommunicationPoint`` is not the end of the previous step (or the
  start time) — gaps and rewinds are refused; after SetFMUstate the restored point counts;
* a non-positive or non-finite step size;
* outputs that would not be finite (the previous values are kept and Get* returns Error);
* parameters that are not physical: ExitInitializationMode logs which and stays in
  INITIALIZATION, so the parameter can be corrected.

No Python exception ever reaches pythonfmu (it would turn it into fmi2Fatal and can
corrupt the host's heap): every entry point is defined here, guarded, and may not be
overridden (subclasses implement the hooks; ``__init_subclass__`` refuses an override).

**FMU state.** ``canGetAndSetFMUstate`` and ``canSerializeFMUstate`` are true: a state is a
snapshot of both value lists, the state-machine state, the expected communication point and
:meth:`~OdinSlave.hidden_state` (integrator state, integrals, random generators). Setting
it restores all of that and rebuilds the model objects from the restored parameters
(:meth:`~OdinSlave.configure`), so a rollback reproduces the continuation bit for bit.
Serialized states are JSON (floats as ``repr``, exact; never pickle).

**Outputs are evaluated lazily**: :meth:`~OdinSlave.compute_outputs` runs when an output is
read after an input, a parameter or the state changed, so an output that depends on an
input has true direct feedthrough, as ``ModelStructure`` declares. It returns the values
of every Real output at once, flat, in the order of their value references; Boolean
outputs come from their getters (:meth:`~OdinSlave.add_boolean_output`).

This is the only module of ``odin_model`` (with control_fmu.py, its controller part) that
knows about FMI; the physics modules never import it.
"""

from __future__ import annotations

import json
import math
import sys
import threading
from typing import Any, Callable, Iterable, Sequence

from . import __version__
from ._target import FMI_VERSION
from .names import Vector

if FMI_VERSION == 3:
    from pythonfmu3 import Fmi3Slave as _PySlave
    from pythonfmu3.default_experiment import DefaultExperiment
    from pythonfmu3.enums import Fmi3Causality as _Causality
    from pythonfmu3.enums import Fmi3Initial as _Initial
    from pythonfmu3.enums import Fmi3Status as _Status
    from pythonfmu3.enums import Fmi3Variability as _Variability
    from pythonfmu3.fmi3slave import Fmi3StepResult
    from pythonfmu3.variables import Boolean as _Boolean
    from pythonfmu3.variables import Float64 as _Real
    from pythonfmu3.variables import Int32 as _Integer
    from pythonfmu3.variables import String as _String

    _CALL = {"real_get": "fmi3GetFloat64", "real_set": "fmi3SetFloat64",
             "integer_get": "fmi3GetInt32", "integer_set": "fmi3SetInt32",
             "boolean_get": "fmi3GetBoolean", "boolean_set": "fmi3SetBoolean",
             "string_get": "fmi3GetString", "string_set": "fmi3SetString",
             "do_step": "fmi3DoStep", "enter": "fmi3EnterInitializationMode",
             "exit": "fmi3ExitInitializationMode", "setup": "fmi3EnterInitializationMode",
             "terminate": "fmi3Terminate", "get_state": "fmi3GetFMUState",
             "set_state": "fmi3SetFMUState"}
    _GET_SET = {"real": ("get_float64", "set_float64"), "integer": ("get_int32", "set_int32"),
                "boolean": ("get_boolean", "set_boolean"), "string": ("get_string", "set_string")}
else:
    from pythonfmu import Fmi2Slave as _PySlave
    from pythonfmu.default_experiment import DefaultExperiment
    from pythonfmu.enums import Fmi2Causality as _Causality
    from pythonfmu.enums import Fmi2Initial as _Initial
    from pythonfmu.enums import Fmi2Status as _Status
    from pythonfmu.enums import Fmi2Variability as _Variability
    from pythonfmu.variables import Boolean as _Boolean
    from pythonfmu.variables import Integer as _Integer
    from pythonfmu.variables import Real as _Real
    from pythonfmu.variables import String as _String

    _CALL = {"real_get": "fmi2GetReal", "real_set": "fmi2SetReal",
             "integer_get": "fmi2GetInteger", "integer_set": "fmi2SetInteger",
             "boolean_get": "fmi2GetBoolean", "boolean_set": "fmi2SetBoolean",
             "string_get": "fmi2GetString", "string_set": "fmi2SetString",
             "do_step": "fmi2DoStep", "enter": "fmi2EnterInitializationMode",
             "exit": "fmi2ExitInitializationMode", "setup": "fmi2SetupExperiment",
             "terminate": "fmi2Terminate", "get_state": "fmi2GetFMUstate",
             "set_state": "fmi2SetFMUstate"}
    _GET_SET = {"real": ("get_real", "set_real"), "integer": ("get_integer", "set_integer"),
                "boolean": ("get_boolean", "set_boolean"), "string": ("get_string", "set_string")}

# --------------------------------------------------------------------------- states
__all__ = ["DefaultExperiment", "InputError", "OdinSlave", "Slot"]


class InputError(ValueError):
    """Raised by :meth:`OdinSlave.step` for inputs it cannot work with: DoStep returns Error,
    names the input, and leaves state and state machine as they were."""


INSTANTIATED, INITIALIZATION, STEP_COMPLETE, STEP_FAILED, TERMINATED, ERROR = 1, 2, 4, 8, 16, 32
STATE_NAMES = {INSTANTIATED: "Instantiated", INITIALIZATION: "InitializationMode",
               STEP_COMPLETE: "StepComplete", STEP_FAILED: "StepFailed",
               TERMINATED: "Terminated", ERROR: "Error"}
_READABLE = INITIALIZATION | STEP_COMPLETE | STEP_FAILED | TERMINATED | ERROR
_SETTABLE = INSTANTIATED | INITIALIZATION | STEP_COMPLETE
#: In which states a variable may be set, by causality (parameters are fixed).
_SETTABLE_BY_CAUSALITY = {"parameter": INSTANTIATED | INITIALIZATION, "input": _SETTABLE,
                          "output": 0, "independent": 0}

#: Kinds of variables and the Python type of their values.
_KINDS = {"real": float, "integer": int, "boolean": bool, "string": str}
_KIND_LABEL = {"real": "Real" if FMI_VERSION == 2 else "Float64",
               "integer": "Integer" if FMI_VERSION == 2 else "Int32",
               "boolean": "Boolean", "string": "String", "int64": "Int64", "uint64": "UInt64"}
_PY_VARIABLE = {"real": _Real, "integer": _Integer, "boolean": _Boolean, "string": _String}
_PY_CAUSALITY = {"parameter": _Causality.parameter, "input": _Causality.input,
                 "output": _Causality.output,
                 **({"independent": _Causality.independent} if FMI_VERSION == 3 else {})}
#: FMI_INT range: a value that does not fit is refused, never wrapped.
INT32_MIN, INT32_MAX = -(2 ** 31), 2 ** 31 - 1
#: A communication point may differ from the expected one by rounding only:
#: |t - expected| <= COMM_POINT_RTOL * max(1, |t|) + COMM_POINT_HTOL * h.
COMM_POINT_RTOL, COMM_POINT_HTOL = 1e-12, 1e-9

#: Real requests (Get and Set each) an instance remembers; a master repeats a few every step.
_RECENT = 8


def _remember(recent: list, entry: tuple) -> None:
    """Append ``entry`` to a list of at most :data:`_RECENT`, dropping the oldest."""
    if len(recent) >= _RECENT:
        del recent[0]
    recent.append(entry)

#: Format tag of serialized FMU states.
STATE_FORMAT = "odin-cosim FMU state"
STATE_FORMAT_VERSION = 1


class Slot:
    """Consecutive value references of one vector variable: ``start`` .. ``stop - 1``."""

    __slots__ = ("name", "start", "stop")

    def __init__(self, name: str, start: int, stop: int):
        self.name, self.start, self.stop = name, start, stop

    @property
    def size(self) -> int:
        return self.stop - self.start

    def __repr__(self) -> str:
        return f"Slot({self.name!r}, {self.start}, {self.stop})"


#: Direct dependencies of one output: input vectors (all their elements) and/or names.
Dependencies = Iterable["Vector | str"]


def _dependency_names(items: Dependencies) -> list[str]:
    """Input vectors and element names -> element names, in order, without repeats."""
    if isinstance(items, (str, Vector)):
        items = [items]
    out: list[str] = []
    for d in items:
        for name in (d.elements() if isinstance(d, Vector) else [d]):
            if not isinstance(name, str):
                raise TypeError(f"a dependency must be a Vector or a name, got {name!r}")
            if name not in out:
                out.append(name)
    return out


def _per_element_dependencies(vec: Vector, depends_on) -> list[list[str]]:
    """The three forms of ``OdinSlave.add_vector(depends_on=...)`` -> one name list per element."""
    if callable(depends_on):
        return [_dependency_names(depends_on(i)) for i in range(vec.size)]
    items = [depends_on] if isinstance(depends_on, (str, Vector)) else list(depends_on)
    if items and all(not isinstance(d, (str, Vector)) for d in items):
        if len(items) != vec.size:
            raise ValueError(
                f"depends_on of {vec.name}: {len(items)} per-element lists for {vec.size} elements"
            )
        return [_dependency_names(d) for d in items]
    same = _dependency_names(items)
    return [list(same) for _ in range(vec.size)]


def _finite(x: float) -> bool:
    return x - x == 0.0  # False for nan and +-inf, faster than math.isfinite on floats


#: The methods pythonfmu(3) calls; OdinSlave guards each of them (none may raise).
_ENTRY_POINTS = (
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step",
    "terminate", "_get_fmu_state", "_set_fmu_state", "_fmu_state_to_bytes",
    "_fmu_state_from_bytes", *(name for pair in _GET_SET.values() for name in pair),
    *(("get_int64", "set_int64", "get_uint64", "set_uint64") if FMI_VERSION == 3 else ()),
)


class OdinSlave(_PySlave):
    """Base class of the project's FMUs (see the module docstring)."""

    #: The FMU's ``version`` attribute: the project version (odin_model.__version__).
    model_version: str = __version__

    def __init_subclass__(cls, **kwargs):
        # The entry points are guarded here; an override could let an exception reach
        # pythonfmu. Subclasses implement the hooks instead.
        super().__init_subclass__(**kwargs)
        overridden = sorted(n for n in _ENTRY_POINTS if n in vars(cls))
        if overridden:
            raise TypeError(
                f"{cls.__name__} overrides the guarded FMI entry point(s) {overridden}; "
                "implement the hooks (on_setup_experiment, configure, initialize_state, step, "
                "compute_outputs, hidden_state, restore_hidden_state, on_terminate) instead"
            )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        # Offer this object to the loader shim's direct path (fmus/native/shim_fast.h): the
        # shim that is instantiating this FMU in this thread waits for it under this name.
        claims = getattr(sys, "_odin_cosim_claims", None)
        if claims:
            waiting = claims.get(threading.get_ident())
            if waiting is not None:
                waiting.append(self)
        self.author = "odin-cosim contributors"
        self.license = "MIT"
        self.version = self.model_version
        # value store and variable table, all indexed by value reference
        self._real: list[float | None] = []
        self._other: list[Any] = []
        self._kind: list[str] = []
        self._names: list[str] = []
        self._causality: list[str] = []
        self._settable_in: list[int] = []
        self._vr_by_name: dict[str, int] = {}
        self._units: dict[str, str] = {}
        self._dependencies: dict[str, list[str]] = {}
        self._slices: dict[tuple, tuple[int, int]] = {}
        self._read_plans: dict[tuple, list] = {}
        self._recent_gets: list[tuple] = []   # (vrs, start, stop, runs) of real requests
        self._recent_sets: list[tuple] = []   # (vrs, start, stop, states) of real writes
        self._boolean_outputs: list[tuple[int, Callable[[], Any]]] = []
        self._out_runs: list[tuple[int, int, int]] | None = None
        self._choices: dict[str, tuple[str, ...]] = {}
        #: incremented by every Set* that changed a value and by SetFMUstate: hooks may
        #: cache what they computed from the inputs while it is unchanged
        self.input_version = 0
        # life cycle
        self._state = INSTANTIATED
        self._reading_start_values = False
        self.start_time = 0.0
        self.stop_time: float | None = None
        self._next_time = 0.0
        self._configured = False
        self._dirty = True
        self._message_prefix = f"{self.modelName} '{self.instance_name}'"
        if FMI_VERSION == 3:  # FMI 3.0 asks for exactly one independent variable: time
            self._time_vr = self._register("time", "real", "independent", 0.0, "s",
                                           "simulation time [s]")
        else:
            self._time_vr = None

    # ------------------------------------------------------------------ registry
    def _register(self, name: str, kind: str, causality: str, value, unit: str | None,
                  description: str) -> int:
        variability = {"parameter": _Variability.fixed,
                       "input": _Variability.continuous if kind == "real" else _Variability.discrete,
                       "output": _Variability.continuous if kind == "real" else _Variability.discrete,
                       "independent": _Variability.continuous,
                       }[causality]
        initial = _Initial.calculated if causality == "output" else None
        vr = len(self._real)
        kwargs = dict(causality=_PY_CAUSALITY[causality], variability=variability,
                      initial=initial, description=description)
        if FMI_VERSION == 3 and kind == "real" and unit:
            kwargs["unit"] = unit
        var = _PY_VARIABLE[kind](name, **kwargs)
        self.register_variable(var)
        self._out_runs = None
        if var.value_reference != vr:  # pragma: no cover - pythonfmu numbers variables 0, 1, ...
            raise RuntimeError(f"{name}: value reference {var.value_reference}, expected {vr}")
        self._real.append(float(value) if kind == "real" else None)
        self._other.append(None if kind == "real" else _KINDS[kind](value))
        self._kind.append(kind)
        self._names.append(name)
        self._causality.append(causality)
        self._settable_in.append(_SETTABLE_BY_CAUSALITY[causality])
        self._vr_by_name[name] = vr
        if unit is not None:
            self._units[name] = unit
        return vr

    def add_vector(
        self,
        vec: Vector,
        causality: str,
        start: Sequence[float] | None = None,
        depends_on: Dependencies | Sequence[Dependencies] | Callable[[int], Dependencies] = (),
        description: str | None = None,
    ) -> Slot:
        """Register the Reals ``vec.name[1..n]`` and return their :class:`Slot`.

        ``depends_on`` (outputs only) gives the inputs an output depends on directly, in
        one of three forms: the same for every element (an iterable of input
        :class:`Vector` s and/or element names such as ``"thrust[3]"``); per element, as a
        sequence of ``vec.size`` such iterables; or per element as a callable
        ``i -> iterable`` (i 0-based).
        """
        values = [0.0] * vec.size if start is None else [float(x) for x in start]
        if len(values) != vec.size:
            raise ValueError(f"start of {vec.name} must have {vec.size} elements")
        per_element = _per_element_dependencies(vec, depends_on)
        first = len(self._real)
        for i in range(vec.size):
            name = vec.element(i)
            desc = description.format(i=i + 1) if description else vec.description(i)
            self._register(name, "real", causality, values[i], vec.units[i], desc)
            if causality == "output":
                self._dependencies[name] = per_element[i]
        return Slot(vec.name, first, first + vec.size)

    def add_parameter(self, name: str, value: float, unit: str, description: str) -> int:
        """Register a fixed Real parameter; returns its value reference."""
        return self._register(name, "real", "parameter", value, unit, f"{description} [{unit}]")

    def add_integer_parameter(self, name: str, value: int, description: str) -> int:
        """Register a fixed Integer parameter (32-bit); returns its value reference."""
        return self._register(name, "integer", "parameter", int(value), None, description)

    def add_boolean_parameter(self, name: str, value: bool, description: str) -> int:
        """Register a fixed Boolean parameter; returns its value reference."""
        return self._register(name, "boolean", "parameter", bool(value), None, description)

    def add_string_parameter(self, name: str, value: str, description: str,
                             choices: Sequence[str] | None = None) -> int:
        """Register a fixed String parameter; ``choices``: the values it may take."""
        if choices is not None:
            description = f"{description} (one of: {', '.join(choices)})"
            self._choices[name] = tuple(choices)
        return self._register(name, "string", "parameter", str(value), None, description)

    def add_output(self, name: str, unit: str, description: str,
                   depends_on: Dependencies = ()) -> int:
        """Register a scalar Real output (its value is in the list :meth:`compute_outputs`
        returns, at its place in the order of registration).

        ``depends_on``: the inputs it depends on directly (input :class:`Vector` s and/or
        element names).
        """
        vr = self._register(name, "real", "output", 0.0, unit, f"{description} [{unit}]")
        self._units[name] = unit
        self._dependencies[name] = _dependency_names(depends_on)
        return vr

    def add_boolean_output(self, name: str, getter: Callable[[], bool], description: str,
                           depends_on: Dependencies = ()) -> int:
        """Register a Boolean output whose value ``getter()`` gives after
        :meth:`compute_outputs`; ``depends_on`` as for :meth:`add_output`."""
        vr = self._register(name, "boolean", "output", False, None, description)
        self._boolean_outputs.append((vr, getter))
        self._dependencies[name] = _dependency_names(depends_on)
        return vr

    def _output_runs(self) -> list[tuple[int, int, int]]:
        """Runs (start, stop, position in compute_outputs' list) of consecutive value
        references of the Real outputs (one run when nothing else is registered between)."""
        runs: list[list[int]] = []
        n = 0
        for vr, (k, c) in enumerate(zip(self._kind, self._causality)):
            if k == "real" and c == "output":
                if runs and runs[-1][1] == vr:
                    runs[-1][1] = vr + 1
                else:
                    runs.append([vr, vr + 1, n])
                n += 1
        self._out_runs = [tuple(r) for r in runs]
        self._n_real_outputs = n
        return self._out_runs

    # ------------------------------------------------------- access for the hooks
    def get(self, slot: Slot) -> list[float]:
        """The values of a vector (a new list of floats)."""
        return self._real[slot.start:slot.stop]

    def put(self, slot: Slot, values: Sequence[float]) -> None:
        """Write the values of a vector (a state kept in outputs: from initialize_state or step)."""
        self._real[slot.start:slot.stop] = values

    def parameter_values(self) -> dict[str, Any]:
        """Every parameter by name (vectors element by element: ``K[1]`` ...)."""
        return {n: (self._real[vr] if k == "real" else self._other[vr])
                for vr, (n, k, c) in enumerate(zip(self._names, self._kind, self._causality))
                if c == "parameter"}

    def parameter_vector(self, slot: Slot) -> tuple[float, ...]:
        """A vector parameter as a tuple."""
        return tuple(self._real[slot.start:slot.stop])

    # ------------------------------------------------------------------ logging
    def fail(self, message: str, status=None) -> bool:
        """Log ``message`` with status fmi2Error (or ``status``) and return False."""
        try:
            self.log(f"{self._message_prefix}: {message}",
                     status=_Status.error if status is None else status)
        except Exception:  # pragma: no cover - never raise into pythonfmu
            pass
        return False

    def warn(self, message: str) -> None:
        """Log a warning (fmi2Warning) naming this instance."""
        self.fail(message, status=_Status.warning)

    def _refuse(self, call: str, allowed: int) -> bool:
        """Log that ``call`` is not allowed in the present state; False."""
        states = ", ".join(name for bit, name in STATE_NAMES.items() if allowed & bit)
        return self.fail(f"{call} is not allowed in state {STATE_NAMES[self._state]} "
                         f"(allowed in: {states}); nothing done")

    def _bug(self, call: str, exc: Exception) -> bool:
        """An exception inside a model hook: a bug. Log it, enter ERROR; False."""
        self._state = ERROR
        return self.fail(f"{call} failed: {type(exc).__name__}: {exc}; the instance is in "
                         f"state Error (only Get*, SetFMUstate, Reset and FreeInstance remain)")

    # ------------------------------------------------------------- Get and Set
    # Every entry point pythonfmu calls is defined here and never raises.
    def _read(self, call: str, vrs, kind: str, store: list, bad_value):
        """The values of ``vrs`` (of ``kind``), or ``bad_value`` for each and an error logged.

        The runs of consecutive references of a request are looked up once and cached (a
        master asks for the same references every step), so a repeated request is a few
        list slices.
        """
        try:
            if not (self._state & _READABLE or self._reading_start_values):
                self._refuse(call, _READABLE)
                return [bad_value] * len(vrs)
            if self._dirty and self._configured:
                self._refresh()
            key = (kind, *vrs)
            runs = self._read_plans.get(key)
            if runs is None:
                runs = self._read_plan(kind, vrs)
                if runs is False:
                    self._reference_error(call, vrs, kind)
                    return [bad_value] * len(vrs)
            if kind == "real" and isinstance(vrs, list) and \
                    not any(entry[0] == vrs for entry in self._recent_gets):
                # (a plan still in _read_plans but no longer among the recent: back in)
                single = runs[0] if len(runs) == 1 else (-1, -1)
                _remember(self._recent_gets, (list(vrs), single[0], single[1], runs))
            if self._nonfinite_outputs:
                self.fail(f"{call}: output {self._nonfinite_outputs} would not be finite; "
                          f"the values of the last finite evaluation are returned")
            if len(runs) == 1:
                a, b = runs[0]
                return store[a:b]
            out = []
            for a, b in runs:
                out += store[a:b]
            return out
        except Exception as exc:  # pragma: no cover - last resort
            self.fail(f"{call} failed: {type(exc).__name__}: {exc}")
            return [bad_value] * len(vrs)

    def _read_plan(self, kind: str, vrs) -> list | bool:
        """Runs (a, b) of consecutive references of ``kind`` covering ``vrs``, or False."""
        n, kinds = len(self._kind), self._kind
        if not all(isinstance(vr, int) and 0 <= vr < n and kinds[vr] == kind for vr in vrs):
            return False
        runs: list[list[int]] = []
        for vr in vrs:
            if runs and runs[-1][1] == vr:
                runs[-1][1] = vr + 1
            else:
                runs.append([vr, vr + 1])
        plan = [tuple(r) for r in runs] or [(0, 0)]
        if len(self._read_plans) < 256:
            self._read_plans[(kind, *vrs)] = plan
        return plan

    def _reference_error(self, call: str, vrs, kind: str, settable: bool = False) -> None:
        """Log an error naming the first value reference that is not a (settable) ``kind``."""
        n = len(self._kind)
        for vr in vrs:
            if not isinstance(vr, int) or not 0 <= vr < n:
                reason = "is not a variable of this FMU"
            elif self._kind[vr] != kind:
                reason = (f"is {self._names[vr]} ({_KIND_LABEL[self._kind[vr]]}), "
                          f"not a {_KIND_LABEL[kind]}")
            elif settable and not self._settable_in[vr] & self._state:
                c = self._causality[vr]
                if c == "output":
                    reason = f"is {self._names[vr]}, an output, which cannot be set"
                else:
                    reason = (f"is {self._names[vr]}, a fixed parameter, which cannot be set in "
                              f"state {STATE_NAMES[self._state]} (only before "
                              f"ExitInitializationMode)")
            else:
                continue
            break
        else:  # pragma: no cover - called only when one reference is bad
            return
        result = "no value set" if settable else "no value returned"
        self.fail(f"{call}: value reference {vr!r} {reason}; {result}")

    def _write(self, call: str, vrs, values, kind: str) -> None:
        """Set ``vrs`` to ``values`` (of ``kind``): all of them, or none and an error logged."""
        try:
            if not self._state & _SETTABLE:
                self._refuse(call, _SETTABLE)
                return
            state, settable = self._state, self._settable_in
            n = len(settable)
            kinds = self._kind
            for vr in vrs:
                if not (isinstance(vr, int) and 0 <= vr < n and kinds[vr] == kind
                        and settable[vr] & state):
                    self._reference_error(call, vrs, kind, settable=True)
                    return
            if len(values) != len(vrs):
                self.fail(f"{call}: {len(vrs)} value references but {len(values)} values; "
                          f"no value set")
                return
            if kind == "real":
                store = self._real
                for vr, x in zip(vrs, values):
                    if not _finite(x):
                        self.fail(f"{call}: {self._names[vr]} must be finite, got {float(x)!r}; "
                                  f"no value set")
                        return
            elif kind == "integer":
                store = self._other
                for vr, x in zip(vrs, values):
                    if not INT32_MIN <= int(x) <= INT32_MAX:
                        self.fail(f"{call}: {self._names[vr]} = {int(x)} is outside the 32-bit "
                                  f"integer range; no value set")
                        return
                values = [int(x) for x in values]
            elif kind == "boolean":
                store = self._other
                values = [bool(x) for x in values]
            else:
                store = self._other
                values = [str(x) for x in values]
                for vr, x in zip(vrs, values):
                    allowed = self._choices.get(self._names[vr])
                    if allowed is not None and x not in allowed:
                        self.fail(f"{call}: {self._names[vr]} = {x!r} is not one of "
                                  f"{', '.join(map(repr, allowed))}; no value set")
                        return
            for vr, x in zip(vrs, values):
                store[vr] = x
            self._dirty = True
            self.input_version += 1
        except Exception as exc:  # pragma: no cover - last resort
            self.fail(f"{call} failed: {type(exc).__name__}: {exc}")

    def _get_real(self, vrs) -> list:
        """fmi2GetReal (fmi3GetFloat64): a request seen before is one list comparison and a
        slice or two (:attr:`_recent_gets`, filled by :meth:`_read` after its checks); all
        else, and any call that must log an error, takes :meth:`_read`."""
        try:
            if self._state & _READABLE:
                for cached, a, b, runs in self._recent_gets:
                    if cached == vrs:
                        if self._dirty and self._configured:
                            self._refresh()
                        if self._nonfinite_outputs:
                            break
                        real = self._real
                        if a >= 0:
                            return real[a:b]
                        out = []
                        for a, b in runs:
                            out += real[a:b]
                        return out
        except Exception:  # anything unexpected: the full path says what is wrong
            pass
        return self._read(_CALL["real_get"], vrs, "real", self._real, math.nan)

    def _set_real(self, vrs, values) -> None:
        """fmi2SetReal (fmi3SetFloat64) on the hot path: a request seen before for
        consecutive inputs, in a state where they may be set, all values finite and as many
        as references: one slice. Anything else takes :meth:`_write` (every check, the error
        messages)."""
        try:
            for cached, a, b, states in self._recent_sets:
                if cached == vrs:
                    break
            else:
                key = tuple(vrs)
                span = self._slices.get(key)
                if span is None:
                    span = self._span(key)
                if not span:
                    return self._write(_CALL["real_set"], vrs, values, "real")
                a, b, states = span
                if isinstance(vrs, list):
                    _remember(self._recent_sets, (list(vrs), a, b, states))
            total = sum(values)
            if self._state & states and total - total == 0.0 and len(values) == b - a:
                self._real[a:b] = values
                self._dirty = True
                self.input_version += 1
                return
        except Exception:  # anything unexpected: the full path says what is wrong
            pass
        self._write(_CALL["real_set"], vrs, values, "real")

    def _span(self, key: tuple) -> tuple | None:
        """(start, stop, states in which all may be set) if ``key`` is consecutive Reals."""
        span = None
        n = len(self._kind)
        if key and all(isinstance(v, int) and 0 <= v < n for v in key) and \
                list(key) == list(range(key[0], key[0] + len(key))) and \
                all(self._kind[v] == "real" for v in key):
            states = _SETTABLE
            for v in key:
                states &= self._settable_in[v]
            if states:
                span = (key[0], key[0] + len(key), states)
        if len(self._slices) < 64:
            self._slices[key] = span
        return span

    if FMI_VERSION == 3:
        # the hot path is the entry point itself (one Python call per FMI call)
        get_float64 = _get_real
        set_float64 = _set_real

        def get_int32(self, vrs):
            return self._read(_CALL["integer_get"], vrs, "integer", self._other, 0)

        def set_int32(self, vrs, values):
            self._write(_CALL["integer_set"], vrs, values, "integer")

        # The FMUs have no variables of these types: every reference is an error.
        def get_int64(self, vrs):
            return self._read("fmi3GetInt64", vrs, "int64", self._other, 0)

        def set_int64(self, vrs, values):
            self._write("fmi3SetInt64", vrs, values, "int64")

        def get_uint64(self, vrs):
            return self._read("fmi3GetUInt64", vrs, "uint64", self._other, 0)

        def set_uint64(self, vrs, values):
            self._write("fmi3SetUInt64", vrs, values, "uint64")
    else:
        # the hot path is the entry point itself (one Python call per FMI call)
        get_real = _get_real
        set_real = _set_real

        def get_integer(self, vrs):
            return self._read(_CALL["integer_get"], vrs, "integer", self._other, 0)

        def set_integer(self, vrs, values):
            self._write(_CALL["integer_set"], vrs, values, "integer")

    def get_boolean(self, vrs):
        return self._read(_CALL["boolean_get"], vrs, "boolean", self._other, False)

    def set_boolean(self, vrs, values):
        self._write(_CALL["boolean_set"], vrs, values, "boolean")

    def get_string(self, vrs):
        return self._read(_CALL["string_get"], vrs, "string", self._other, "")

    def set_string(self, vrs, values):
        self._write(_CALL["string_set"], vrs, values, "string")

    # -------------------------------------------------------------- outputs
    _nonfinite_outputs: str = ""

    def _refresh(self) -> None:
        """Evaluate the outputs (after an input, parameter or state change).

        The values :meth:`compute_outputs` returns are committed to the store if there are
        as many as Real outputs and every one is finite, else the previous outputs stay and
        the next Get* returns Error naming the culprits.
        """
        self._dirty = False
        runs = self._out_runs or self._output_runs()
        try:
            values = self.compute_outputs()
            if self._boolean_outputs:
                flags = [getter() for _, getter in self._boolean_outputs]
            if len(values) != self._n_real_outputs:
                raise ValueError(f"compute_outputs returned {len(values)} values for "
                                 f"{self._n_real_outputs} Real outputs")
        except Exception as exc:  # keep the previous outputs, say why
            self.fail(f"outputs not updated: {type(exc).__name__}: {exc}")
            return
        total = sum(values)
        if total - total != 0.0:
            names = [self._names[vr] for a, b, _ in runs for vr in range(a, b)]
            bad = [names[i] for i, x in enumerate(values) if not _finite(x)]
            if bad:
                self._nonfinite_outputs = ", ".join(bad)
                return
        if len(runs) == 1:
            a, b, _ = runs[0]
            self._real[a:b] = values
        else:
            real = self._real
            for a, b, i in runs:
                real[a:b] = values[i:i + b - a]
        if self._boolean_outputs:
            for (vr, _), x in zip(self._boolean_outputs, flags):
                self._other[vr] = bool(x)
        self._nonfinite_outputs = ""

    # ------------------------------------------------------------ life cycle
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        try:
            if self._state != INSTANTIATED:
                return self._refuse(_CALL["setup"], INSTANTIATED)
            if not _finite(float(start_time)):
                return self.fail(f"{_CALL['setup']}: start time {start_time!r} is not finite")
            self.start_time = float(start_time)
            self.stop_time = None if stop_time is None else float(stop_time)
            self._next_time = self.start_time
            self.on_setup_experiment(self.start_time, self.stop_time, tolerance)
        except Exception as exc:
            self._bug(_CALL["setup"], exc)

    def enter_initialization_mode(self):
        try:
            if self._state != INSTANTIATED:
                return self._refuse(_CALL["enter"], INSTANTIATED)
            self.on_enter_initialization_mode()
            self._state = INITIALIZATION
        except Exception as exc:
            self._bug(_CALL["enter"], exc)

    def exit_initialization_mode(self):
        call = _CALL["exit"]
        try:
            if self._state != INITIALIZATION:
                return self._refuse(call, INITIALIZATION)
            try:
                self.configure()
                self.initialize_state()
            except ValueError as exc:
                self._configured = False
                return self.fail(f"initialization failed: {exc}; still in InitializationMode, "
                                 f"correct the parameter and call {call} again")
            self._configured = True
            self._dirty = True
            self._next_time = self.start_time
            if self._time_vr is not None:
                self._real[self._time_vr] = self.start_time
            self._state = STEP_COMPLETE
            self._refresh()
            if self._nonfinite_outputs:
                self.fail(f"initialization: output {self._nonfinite_outputs} would not be finite")
        except Exception as exc:
            self._bug(call, exc)

    def do_step(self, current_time, step_size):
        try:
            t, h = float(current_time), float(step_size)
            ok = False
            if self._state != STEP_COMPLETE:
                self._refuse(_CALL["do_step"], STEP_COMPLETE)
            elif not (h - h == 0.0 and h > 0.0):  # finite and positive
                self.fail(f"{_CALL['do_step']}: communication step size must be finite and > 0, "
                          f"got {h!r}")
            else:
                # |t - expected| <= COMM_POINT_RTOL max(1, |t|) + COMM_POINT_HTOL h, finite t
                tol = COMM_POINT_RTOL * (t if t > 1.0 else (-t if t < -1.0 else 1.0)) \
                    + COMM_POINT_HTOL * h
                if not (t - t == 0.0 and -tol <= t - self._next_time <= tol):
                    self.fail(f"{_CALL['do_step']}: currentCommunicationPoint = {t!r} s is not "
                              f"the end of the previous step ({self._next_time!r} s); gaps and "
                              f"rewinds are refused (restore an FMU state to go back)")
                else:
                    ok = self._step_checked(t, h)
        except Exception as exc:
            self._bug(_CALL["do_step"], exc)
            ok = False
        if FMI_VERSION == 3:
            return Fmi3StepResult(status=_Status.ok if ok else (
                _Status.discard if self._state == STEP_FAILED else _Status.error))
        return ok  # pythonfmu: False is Discard; the shim returns the Error logged, if any

    def _step_checked(self, t: float, h: float) -> bool:
        """DoStep after its checks: the hook :meth:`step`, then the state machine."""
        try:
            reason = self.step(t, h)
        except InputError as exc:
            return self.fail(f"{_CALL['do_step']} at t = {t:g} s refused: {exc}")
        if reason is not None:
            self._state = STEP_FAILED
            self.fail(f"{_CALL['do_step']}: the step [{t:g}, {t + h:g}] s could not be "
                      f"completed: {reason}; the state is that of t = {t:g} s (StepFailed: "
                      f"restore an FMU state, or terminate)", status=_Status.discard)
            return False
        self._next_time = t + h
        if self._time_vr is not None:
            self._real[self._time_vr] = t + h
        self._dirty = True
        return True

    def terminate(self):
        try:
            if not self._state & (STEP_COMPLETE | STEP_FAILED):
                return self._refuse(_CALL["terminate"], STEP_COMPLETE | STEP_FAILED)
            self.on_terminate()
            self._state = TERMINATED
        except Exception as exc:
            self._bug(_CALL["terminate"], exc)

    # ------------------------------------------------------------- FMU state
    def _get_fmu_state(self):
        try:
            return {
                "format": STATE_FORMAT, "version": STATE_FORMAT_VERSION,
                "model": self.modelName, "variables": len(self._real),
                "real": list(self._real), "other": list(self._other),
                "state": self._state, "start_time": self.start_time,
                "stop_time": self.stop_time, "next_time": self._next_time,
                "configured": self._configured,
                "hidden": self.hidden_state() if self._configured else {},
            }
        except Exception as exc:
            self._bug(_CALL["get_state"], exc)
            return {"invalid": f"{type(exc).__name__}: {exc}"}

    def _set_fmu_state(self, state):
        call = _CALL["set_state"]
        try:
            problem = self._state_problem(state)
            if problem:
                return self.fail(f"{call}: {problem}; the state was not changed")
            self._real[:] = state["real"]
            self._other[:] = state["other"]
            self.start_time, self.stop_time = state["start_time"], state["stop_time"]
            self._next_time = state["next_time"]
            self._configured = state["configured"]
            if self._configured:
                self.configure()
                self.restore_hidden_state(state["hidden"])
            self._state = state["state"]
            self._dirty = True
            self.input_version += 1
            self._nonfinite_outputs = ""
        except Exception as exc:
            self._bug(call, exc)

    def _state_problem(self, state) -> str:
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            reason = state.get("invalid") if isinstance(state, dict) else None
            return f"not an FMU state of odin-cosim ({reason or 'unknown format'})"
        if state.get("version") != STATE_FORMAT_VERSION:
            return f"FMU state format version {state.get('version')!r}, expected {STATE_FORMAT_VERSION}"
        if state.get("model") != self.modelName or state.get("variables") != len(self._real):
            return (f"the state belongs to {state.get('model')!r} with {state.get('variables')} "
                    f"variables, not to {self.modelName} with {len(self._real)}")
        return ""

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        try:
            return json.dumps(state, separators=(",", ":")).encode("utf-8")
        except Exception as exc:  # pragma: no cover - the state holds only JSON types
            return json.dumps({"invalid": f"not serializable: {exc}"}).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(data) -> dict:
        try:
            state = json.loads(bytes(data).decode("utf-8"))
            return state if isinstance(state, dict) else {"invalid": "not a JSON object"}
        except Exception as exc:
            return {"invalid": f"not a serialized FMU state: {type(exc).__name__}: {exc}"}

    # ------------------------------------------------------------- build support
    def to_xml(self, *args, **kwargs):
        """pythonfmu's modelDescription; start values are read from the store."""
        self._reading_start_values = True
        try:
            return super().to_xml(*args, **kwargs)
        finally:
            self._reading_start_values = False

    def model_structure(self) -> dict[str, list[str]]:
        """Output name -> names of the inputs it depends on directly."""
        return dict(self._dependencies)

    def variable_units(self) -> dict[str, str]:
        """Variable name -> unit, for ``<UnitDefinitions>`` (fmus/build.py)."""
        return dict(self._units)

    def start_values(self) -> dict[str, Any]:
        """Variable name -> start value, for the exact start attributes (fmus/build.py)."""
        return {n: (self._real[vr] if k == "real" else self._other[vr])
                for vr, (n, k) in enumerate(zip(self._names, self._kind))}

    # ------------------------------------------------------- for the subclasses
    def on_setup_experiment(self, start_time: float, stop_time: float | None, tolerance) -> None:
        """fmi2SetupExperiment (FMI 3: the start time of fmi3EnterInitializationMode)."""

    def on_enter_initialization_mode(self) -> None:
        """fmi2EnterInitializationMode."""

    def on_terminate(self) -> None:
        """fmi2Terminate."""

    def configure(self) -> None:
        """Build the model objects from the parameters; raise ``ValueError`` naming a bad one.

        Must not touch the dynamic state: it also runs when an FMU state is restored.
        """

    def initialize_state(self) -> None:
        """Set the initial dynamic state (after :meth:`configure`, at ExitInitializationMode)."""

    def step(self, t: float, h: float) -> str | None:  # pragma: no cover - abstract
        """Advance from t to t + h with the inputs held.

        Returns None, or the reason why the step cannot be completed (then the state must be
        unchanged: DoStep returns Discard and the instance is in StepFailed). Raises
        :class:`InputError` for inputs it cannot work with (DoStep returns Error).
        """
        raise NotImplementedError

    def compute_outputs(self) -> Sequence[float]:
        """The values of every Real output, from inputs, parameters and state: one flat
        sequence in the order of their value references (the order of registration).
        Boolean outputs are read from their getters afterwards."""
        return []

    def hidden_state(self) -> dict[str, Any]:
        """State that is not in a variable (integrals, random generators), as JSON types."""
        return {}

    def restore_hidden_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`hidden_state` returned (after :meth:`configure`)."""
