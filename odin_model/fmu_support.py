"""Thin adapter layer between the pure model functions and pythonfmu.

Every FMU of the project derives from :class:`OdinSlave`. It registers vector
variables (``eta[1..6]``) backed by numpy arrays, records units and output
dependencies for the build step (pythonfmu 0.7 writes neither units nor
dependencies), checks parameters at the end of initialization and inputs before
each step, and turns model errors into FMI statuses:

* no Python exception ever reaches pythonfmu: pythonfmu 0.7 turns one into
  ``fmi2Fatal`` and then corrupts the heap of the host process (seen here:
  "corrupted double-linked list" at exit);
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
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from .names import Vector

_CAUSALITY = {
    "parameter": Fmi2Causality.parameter,
    "input": Fmi2Causality.input,
    "output": Fmi2Causality.output,
}


class OdinSlave(Fmi2Slave):
    """Base class of the project's FMUs (see the module docstring).

    Subclasses register their variables in ``__init__`` with :meth:`add_vector`,
    :meth:`add_parameter` and :meth:`add_output`, then implement
    :meth:`configure` (parameters -> model objects, raising ``ValueError``
    naming the parameter), :meth:`step` and :meth:`compute_outputs`.
    """

    #: Written into the FMU by the build step (fmus/build.py).
    model_version: str = "0.1.0"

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
        self._raw_getters: dict[int, Callable[[], float]] = {}

    # ------------------------------------------------------------------ registry
    def add_vector(
        self,
        vec: Vector,
        causality: str,
        start: Sequence[float] | None = None,
        depends_on: Iterable[Vector] = (),
        description: str | None = None,
    ) -> np.ndarray:
        """Register ``vec.name[1..n]`` and return the numpy array behind it.

        ``depends_on`` lists the input vectors an output depends on directly.
        """
        values = np.zeros(vec.size) if start is None else np.array(start, dtype=float)
        if values.shape != (vec.size,):
            raise ValueError(f"start of {vec.name} must have {vec.size} elements")
        deps = [e for d in depends_on for e in d.elements()]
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
                self._dependencies[name] = deps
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
        depends_on: Iterable[Vector] = (),
        boolean: bool = False,
    ) -> None:
        """Register a scalar output computed by ``getter`` (after a refresh)."""
        deps = [e for d in depends_on for e in d.elements()]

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

    def get_real(self, vrs):
        """fmi2GetReal: one refresh of the outputs, then the values (pythonfmu's hot path).

        pythonfmu's own version refreshes nothing and checks types variable by
        variable; this one refreshes the lazy outputs once per call. A value
        reference that is not one of our Reals falls back to pythonfmu's checks.
        """
        self._refresh()
        raw = self._raw_getters
        try:
            return [raw[vr]() for vr in vrs]
        except KeyError:
            return super().get_real(vrs)

    def set_real(self, vrs, values):
        """fmi2SetReal without pythonfmu's per-variable type checks (the hot path)."""
        raw = self._raw_setters
        try:
            for vr, value in zip(vrs, values):
                raw[vr](value)
        except KeyError:
            super().set_real(vrs, values)

    # ------------------------------------------------------------- build support
    def model_structure(self) -> dict[str, list[str]]:
        """Output name -> names of the inputs it depends on directly."""
        return dict(self._dependencies)

    def units(self) -> dict[str, str]:
        """Variable name -> unit, for ``<UnitDefinitions>`` (fmus/build.py)."""
        return dict(self._units)

    # ------------------------------------------------------------ FMI life cycle
    def exit_initialization_mode(self):
        self._init_error = None
        try:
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
        if self._init_error is not None:
            return self.fail(self._init_error)
        if self._nonfinite_inputs:
            bad = [name for name, _ in self._inputs if name in self._nonfinite_inputs]
            return self.fail(
                f"input {', '.join(bad)} is not finite at t = {current_time:g} s; step refused"
            )
        if not (math.isfinite(step_size) and step_size > 0.0):
            return self.fail(f"communication step size must be finite and > 0, got {float(step_size)!r}")
        try:
            ok = bool(self.step(current_time, step_size))
        except Exception as exc:  # never let an exception reach pythonfmu
            return self.fail(f"step at t = {current_time:g} s failed: {type(exc).__name__}: {exc}")
        self._dirty = True
        return ok

    def fail(self, message: str) -> bool:
        """Log an error and return False (pythonfmu reports fmi2Discard)."""
        self.log(f"{self.modelName} '{self.instance_name}': {message}", status=Fmi2Status.error)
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
    def configure(self) -> None:
        """Build the model objects from the parameters; raise ``ValueError`` naming a bad one."""

    def step(self, t: float, h: float) -> bool:  # pragma: no cover - abstract
        raise NotImplementedError

    def compute_outputs(self) -> None:
        """Fill the output arrays from inputs, parameters and state."""
