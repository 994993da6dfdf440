"""Thin adapter layer between the pure model functions and pythonfmu.

Every FMU of the project derives from :class:`OdinSlave`. It registers vector
variables (``eta[1..6]``) backed by numpy arrays, records units and output
dependencies for the build step (pythonfmu 0.7 writes neither units nor
dependencies), checks parameters at the end of initialization and inputs before
each step, and turns model errors into FMI statuses:

* no Python exception ever reaches pythonfmu: pythonfmu 0.7 turns one into
  ``fmi2Fatal`` and then corrupts the heap of the host process (seen here:
  "corrupted double-linked list" at exit). Every method pythonfmu calls
  (setupExperiment, enter/exitInitializationMode, doStep, terminate, get/set of
  Real, Integer, Boolean, String) is defined here, guarded, and may not be
  overridden (subclasses implement hooks). A value reference that is unknown or of
  the wrong type logs an ``fmi2Error`` naming it; a get then returns NaN (Real),
  0, false or '' for every requested value, a set applies none of the values;
* a bad parameter is reported in ``exitInitializationMode`` by a log message of
  status ``fmi2Error`` that names the parameter (pythonfmu 0.7 cannot return a
  status other than OK from that call); every later ``doStep`` repeats the message
  and returns ``fmi2Discard``. The project's master turns the logged error into a
  failed initialization;
* a non-finite input or state makes ``doStep`` log an error naming the variable
  and return ``fmi2Discard``; the state is left as it was before the step.

Outputs are evaluated lazily: :meth:`OdinSlave.compute_outputs` runs when an
output is read after an input, a parameter or the state has changed. An output
that depends on an input therefore has true direct feedthrough, and the
dependencies declared in ``ModelStructure`` say so.

This is the only module of ``odin_model`` that knows about FMI; the physics
modules never import it.
"""

from __future__ import annotations

import math
from typing import Callable, Iterable, Sequence

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from . import __version__
from .names import Vector

_CAUSALITY = {
    "parameter": Fmi2Causality.parameter,
    "input": Fmi2Causality.input,
    "output": Fmi2Causality.output,
}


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


#: The methods pythonfmu calls; OdinSlave guards each of them (none may raise).
_ENTRY_POINTS = (
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step",
    "terminate", "get_real", "get_integer", "get_boolean", "get_string", "set_real",
    "set_integer", "set_boolean", "set_string",
)


class OdinSlave(Fmi2Slave):
    """Base class of the project's FMUs (see the module docstring).

    Subclasses register their variables in ``__init__`` with :meth:`add_vector`,
    :meth:`add_parameter` and :meth:`add_output`, then implement
    :meth:`configure` (parameters -> model objects, raising ``ValueError``
    naming the parameter), :meth:`step` and :meth:`compute_outputs`.
    """

    #: The FMU's ``version`` attribute: the project version (odin_model.__version__).
    model_version: str = __version__

    def __init_subclass__(cls, **kwargs):
        # The entry points below are guarded here; an override could let an exception
        # reach pythonfmu. Subclasses implement the hooks (configure, step, on_*) instead.
        super().__init_subclass__(**kwargs)
        overridden = sorted(n for n in _ENTRY_POINTS if n in vars(cls))
        if overridden:
            raise TypeError(
                f"{cls.__name__} overrides the guarded FMI entry point(s) {overridden}; "
                "implement the hooks (on_setup_experiment, configure, step, compute_outputs, "
                "on_terminate) instead"
            )

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.author = "odin-cosim contributors"
        self.license = "MIT"
        self.version = self.model_version
        self._units: dict[str, str] = {}
        self._dependencies: dict[str, list[str]] = {}
        self._inputs: list[tuple[str, np.ndarray]] = []
        #: names of the inputs whose current value is not finite (kept by the setters)
        self._nonfinite_inputs: set[str] = set()
        self._raw_setters: dict[int, Callable[[float], None]] = {}
        self._real_params: list[str] = []
        self._dirty = True
        self._configured = False
        self._init_error: str | None = None
        #: error of setupExperiment / enterInitializationMode, reported again at exit
        self._setup_error: str | None = None
        self._raw_getters: dict[int, Callable[[], float]] = {}

    # ------------------------------------------------------------------ registry
    def add_vector(
        self,
        vec: Vector,
        causality: str,
        start: Sequence[float] | None = None,
        depends_on: Dependencies | Sequence[Dependencies] | Callable[[int], Dependencies] = (),
        description: str | None = None,
    ) -> np.ndarray:
        """Register ``vec.name[1..n]`` and return the numpy array behind it.

        ``depends_on`` gives the inputs an output depends on directly, in one of three
        forms: the same for every element (an iterable of input :class:`Vector` s
        and/or element names such as ``"thrust[3]"``); per element, as a sequence of
        ``vec.size`` such iterables; or per element as a callable ``i -> iterable``
        (i 0-based).
        """
        values = np.zeros(vec.size) if start is None else np.array(start, dtype=float)
        if values.shape != (vec.size,):
            raise ValueError(f"start of {vec.name} must have {vec.size} elements")
        per_element = _per_element_dependencies(vec, depends_on)
        for i in range(vec.size):
            name = vec.element(i)
            desc = description.format(i=i + 1) if description else vec.description(i)
            self._register_real(
                name, causality, f"{desc}", vec.units[i],
                getter=self._element_getter(values, i, causality),
                setter=None if causality == "output" else self._element_setter(
                    values, i, name if causality == "input" else None),
                raw_getter=lambda values=values, i=i: values[i],
            )
            if causality == "output":
                self._dependencies[name] = per_element[i]
            elif causality == "input":
                self._inputs.append((name, values[i : i + 1]))
            else:
                self._real_params.append(name)
        return values

    def add_parameter(self, name: str, value: float, unit: str, description: str) -> None:
        """Register a fixed Real parameter stored in attribute ``name``."""
        setattr(self, name, float(value))
        self._register_real(
            name, "parameter", f"{description} [{unit}]", unit,
            getter=lambda: getattr(self, name),
            setter=self._attr_setter(name),
        )
        self._real_params.append(name)

    def add_integer_parameter(self, name: str, value: int, description: str) -> None:
        """Register a fixed Integer parameter stored in attribute ``name``."""
        setattr(self, name, int(value))
        self.register_variable(
            Integer(
                name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                description=description, getter=lambda: getattr(self, name),
                setter=self._attr_setter(name, int),
            )
        )

    def add_boolean_parameter(self, name: str, value: bool, description: str) -> None:
        """Register a fixed Boolean parameter stored in attribute ``name``."""
        setattr(self, name, bool(value))
        self.register_variable(
            Boolean(
                name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                description=description, getter=lambda: getattr(self, name),
                setter=self._attr_setter(name, bool),
            )
        )

    def add_output(
        self,
        name: str,
        getter: Callable[[], float],
        unit: str,
        description: str,
        depends_on: Dependencies = (),
        boolean: bool = False,
    ) -> None:
        """Register a scalar output computed by ``getter`` (after a refresh).

        ``depends_on``: the inputs it depends on directly (input :class:`Vector` s
        and/or element names).
        """
        deps = _dependency_names(depends_on)

        def get():
            self._refresh()
            return getter()

        if boolean:
            self.register_variable(
                Boolean(name, causality=Fmi2Causality.output,
                        variability=Fmi2Variability.discrete,
                        initial=Fmi2Initial.calculated,
                        description=description, getter=get)
            )
        else:
            self._register_real(name, "output", f"{description} [{unit}]", unit, getter=get,
                                raw_getter=getter)
        self._dependencies[name] = deps

    def _register_real(self, name, causality, description, unit, getter, setter=None,
                       raw_getter=None):
        variability = {
            "parameter": Fmi2Variability.fixed,
            "input": Fmi2Variability.continuous,
            "output": Fmi2Variability.continuous,
        }[causality]
        initial = Fmi2Initial.calculated if causality == "output" else None
        self.register_variable(
            Real(name, causality=_CAUSALITY[causality], variability=variability,
                 initial=initial, description=description, getter=getter, setter=setter)
        )
        vr = self.vars[len(self.vars) - 1].value_reference
        self._raw_getters[vr] = raw_getter or getter
        if setter is not None:
            self._raw_setters[vr] = setter
        self._units[name] = unit

    def _element_getter(self, values: np.ndarray, i: int, causality: str):
        if causality == "output":
            def get():
                self._refresh()
                return values[i]
            return get
        return lambda: values[i]

    def _element_setter(self, values: np.ndarray, i: int, input_name: str | None = None):
        if input_name is None:
            def set_(v):
                values[i] = v
                self._dirty = True
            return set_
        bad = self._nonfinite_inputs

        def set_input(v):
            values[i] = v
            self._dirty = True
            if math.isfinite(v):
                bad.discard(input_name)
            else:
                bad.add(input_name)
        return set_input

    def _attr_setter(self, name: str, cast=float):
        def set_(v):
            setattr(self, name, cast(v))
            self._dirty = True
        return set_

    # ------------------------------------------------- FMI get/set entry points
    # Every entry point pythonfmu calls is defined here and never raises (see the
    # module docstring); subclasses implement the hooks instead (__init_subclass__).
    def get_real(self, vrs):
        """fmi2GetReal: one refresh of the outputs, then the values (pythonfmu's hot path).

        pythonfmu's own version refreshes nothing and checks types variable by
        variable; this one refreshes the lazy outputs once per call. If a value
        reference is not one of our Reals, an fmi2Error naming it is logged and every
        requested value is NaN.
        """
        try:
            self._refresh()
            raw = self._raw_getters
            return [raw[vr]() for vr in vrs]
        except Exception as exc:
            self._access_error("fmi2GetReal", vrs, Real, exc)
            return [math.nan] * len(vrs)

    def set_real(self, vrs, values):
        """fmi2SetReal without pythonfmu's per-variable type checks (the hot path).

        All value references are looked up before any value is applied: if one is not
        a settable Real of this FMU, an fmi2Error naming it is logged and none is set.
        """
        try:
            raw = self._raw_setters
            setters = [raw[vr] for vr in vrs]
        except Exception as exc:
            self._access_error("fmi2SetReal", vrs, Real, exc, settable=True)
            return
        try:
            for setter, value in zip(setters, values):
                setter(value)
        except Exception as exc:  # pragma: no cover - the setters only store floats
            self.fail(f"fmi2SetReal failed: {type(exc).__name__}: {exc}")

    def get_integer(self, vrs):
        return self._get_typed("fmi2GetInteger", vrs, Integer, int, 0)

    def get_boolean(self, vrs):
        return self._get_typed("fmi2GetBoolean", vrs, Boolean, bool, False)

    def get_string(self, vrs):
        return self._get_typed("fmi2GetString", vrs, String, str, "")

    def set_integer(self, vrs, values):
        self._set_typed("fmi2SetInteger", vrs, values, Integer)

    def set_boolean(self, vrs, values):
        self._set_typed("fmi2SetBoolean", vrs, values, Boolean)

    def set_string(self, vrs, values):
        self._set_typed("fmi2SetString", vrs, values, String)

    def _typed_vars(self, vrs, kind, settable=False):
        """The variables behind ``vrs``, or None if one is unknown or not of ``kind``."""
        out = []
        for vr in vrs:
            var = self.vars.get(vr) if isinstance(vr, int) else None
            if not isinstance(var, kind) or (settable and var.setter is None):
                return None
            out.append(var)
        return out

    def _get_typed(self, what, vrs, kind, cast, bad_value):
        try:
            variables = self._typed_vars(vrs, kind)
            if variables is None:
                self._access_error(what, vrs, kind)
                return [bad_value] * len(vrs)
            return [cast(var.getter()) for var in variables]
        except Exception as exc:
            self.fail(f"{what} failed: {type(exc).__name__}: {exc}")
            return [bad_value] * len(vrs)

    def _set_typed(self, what, vrs, values, kind):
        try:
            variables = self._typed_vars(vrs, kind, settable=True)
            if variables is None:
                self._access_error(what, vrs, kind, settable=True)
                return
            for var, value in zip(variables, values):
                var.setter(value)
        except Exception as exc:
            self.fail(f"{what} failed: {type(exc).__name__}: {exc}")

    def _access_error(self, what, vrs, kind, exc=None, settable=False) -> None:
        """Log an fmi2Error naming the first value reference that is not a (settable) ``kind``."""
        try:
            for vr in vrs:
                var = self.vars.get(vr) if isinstance(vr, int) else None
                if var is None:
                    reason = "is not a variable of this FMU"
                elif not isinstance(var, kind):
                    reason = f"is {var.name} ({type(var).__name__}), not a {kind.__name__}"
                elif settable and (vr not in self._raw_setters if kind is Real
                                   else var.setter is None):
                    reason = f"is {var.name}, which cannot be set"
                else:
                    continue
                break
            else:
                self.fail(f"{what} failed: {type(exc).__name__}: {exc}")
                return
            if what.startswith("fmi2Set"):
                result = "no value set"
            else:
                fill = {Real: "NaN", Integer: "0", Boolean: "false", String: "''"}[kind]
                result = f"every requested value returned as {fill}"
            self.fail(f"{what}: value reference {vr!r} {reason}; {result}")
        except Exception:  # pragma: no cover - last resort: never raise into pythonfmu
            pass

    # ------------------------------------------------------------- build support
    def model_structure(self) -> dict[str, list[str]]:
        """Output name -> names of the inputs it depends on directly."""
        return dict(self._dependencies)

    def units(self) -> dict[str, str]:
        """Variable name -> unit, for ``<UnitDefinitions>`` (fmus/build.py)."""
        return dict(self._units)

    # ------------------------------------------------------------ FMI life cycle
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        try:
            self.on_setup_experiment(start_time, stop_time, tolerance)
        except Exception as exc:  # never let an exception reach pythonfmu
            self._setup_error = f"setupExperiment failed: {type(exc).__name__}: {exc}"
            self.fail(self._setup_error)

    def enter_initialization_mode(self):
        try:
            self.on_enter_initialization_mode()
        except Exception as exc:  # never let an exception reach pythonfmu
            self._setup_error = f"enterInitializationMode failed: {type(exc).__name__}: {exc}"
            self.fail(self._setup_error)

    def exit_initialization_mode(self):
        self._init_error = None
        try:
            if self._setup_error is not None:
                raise RuntimeError(self._setup_error)
            for name in self._real_params:
                value = self.vars[self._vr(name)].getter()
                if not math.isfinite(value):
                    raise ValueError(f"parameter {name} must be finite, got {float(value)!r}")
            self.configure()
        except Exception as exc:  # never let an exception reach pythonfmu
            self._init_error = f"initialization failed: {exc}"
            self.fail(self._init_error)
            return
        self._configured = True
        self._dirty = True

    def _vr(self, name: str) -> int:
        for vr, var in self.vars.items():
            if var.name == name:
                return vr
        raise KeyError(name)

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            if self._init_error is not None:
                return self.fail(self._init_error)
            if self._nonfinite_inputs:
                bad = [name for name, _ in self._inputs if name in self._nonfinite_inputs]
                return self.fail(
                    f"input {', '.join(bad)} is not finite at t = {current_time:g} s; step refused"
                )
            if not (math.isfinite(step_size) and step_size > 0.0):
                return self.fail(
                    f"communication step size must be finite and > 0, got {float(step_size)!r}"
                )
            ok = bool(self.step(current_time, step_size))
        except Exception as exc:  # never let an exception reach pythonfmu
            return self.fail(f"step at t = {current_time:g} s failed: {type(exc).__name__}: {exc}")
        self._dirty = True
        return ok

    def terminate(self):
        try:
            self.on_terminate()
        except Exception as exc:  # never let an exception reach pythonfmu
            self.fail(f"terminate failed: {type(exc).__name__}: {exc}")

    def fail(self, message: str) -> bool:
        """Log an error and return False (pythonfmu reports fmi2Discard)."""
        try:
            self.log(f"{self.modelName} '{self.instance_name}': {message}", status=Fmi2Status.error)
        except Exception:  # pragma: no cover - never raise into pythonfmu
            pass
        return False

    def _refresh(self) -> None:
        if self._dirty:
            self._dirty = False
            if not self._nonfinite_inputs:
                try:
                    self.compute_outputs()
                except Exception as exc:  # keep the previous outputs, say why
                    self.fail(f"outputs not updated: {type(exc).__name__}: {exc}")

    # ------------------------------------------------------- for the subclasses
    def on_setup_experiment(self, start_time, stop_time, tolerance) -> None:
        """fmi2SetupExperiment (guarded: an exception is logged and fails the initialization)."""

    def on_enter_initialization_mode(self) -> None:
        """fmi2EnterInitializationMode (guarded like :meth:`on_setup_experiment`)."""

    def on_terminate(self) -> None:
        """fmi2Terminate (guarded: an exception is logged as an fmi2Error)."""

    def configure(self) -> None:
        """Build the model objects from the parameters; raise ``ValueError`` naming a bad one."""

    def step(self, t: float, h: float) -> bool:  # pragma: no cover - abstract
        raise NotImplementedError

    def compute_outputs(self) -> None:
        """Fill the output arrays from inputs, parameters and state."""
