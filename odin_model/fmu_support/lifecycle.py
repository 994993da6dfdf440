"""The FMI state machine (FMI 2.0 section 4.2.4; FMI 3.0's Co-Simulation without event mode).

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
functions in every state. A call the FMU cannot honour logs a message naming the rule, with
status fmi2Error (fmi2Discard where the standard says so), and changes nothing; the loader
shim (fmus/native) returns the worst status logged during a call. Outputs are evaluated
lazily (:meth:`Lifecycle._refresh`), after an input, a parameter or the state changed.
"""

from __future__ import annotations

from .binding import (
    COMM_POINT_HTOL,
    COMM_POINT_RTOL,
    ERROR,
    FMI_VERSION,
    INITIALIZATION,
    INSTANTIATED,
    STATE_NAMES,
    STEP_COMPLETE,
    STEP_FAILED,
    TERMINATED,
    _CALL,
    _Status,
    _finite,
)

if FMI_VERSION == 3:
    from .binding import Fmi3StepResult

class InputError(ValueError):
    """Raised by :meth:`OdinSlave.step` for inputs it cannot work with: DoStep returns Error,
    names the input, and leaves state and state machine as they were."""


class Lifecycle:
    """Logging, the output refresh and the life-cycle entry points (a mixin of
    :class:`~.slave.OdinSlave`)."""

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

    # -------------------------------------------------------------- outputs
    _nonfinite_outputs: str = ""

    def _refresh(self) -> None:
        """Evaluate the outputs (after an input, parameter or state change).

        The values :meth:`compute_outputs` returns are committed to the store if there are
        as many as Real outputs and every one is finite, else the previous outputs stay and
        the next Get* returns Error naming the culprits. With a native store, the FMU's
        native outputs (``_native_outputs``, the same kernels in C writing the same values)
        go first; any code but 0 (a saturated allocation, a value that is not finite) takes
        the Python path, which computes the same values and says what is wrong.
        """
        self._dirty = False
        native = self._native_outputs
        if native is not None and native() == 0:
            if self._boolean_outputs:
                real, other = self._real, self._other
                for vr, _ in self._boolean_outputs:
                    other[vr] = real[vr] != 0.0
            self._nonfinite_outputs = ""
            return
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
            self.mirror_booleans()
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
        if self._block is not None:
            # the outputs now, so the Get after the step is served by the shim (the same
            # values a Get would compute: the inputs and the state are those of now)
            self._refresh()
        return True

    def terminate(self):
        try:
            if not self._state & (STEP_COMPLETE | STEP_FAILED):
                return self._refuse(_CALL["terminate"], STEP_COMPLETE | STEP_FAILED)
            self.on_terminate()
            self._state = TERMINATED
        except Exception as exc:
            self._bug(_CALL["terminate"], exc)
