"""The FMU state: get, set and serialize every part of an instance.

``canGetAndSetFMUstate`` and ``canSerializeFMUstate`` are true: a state is a snapshot of
both value lists, the state-machine state, the expected communication point and the
slave's :meth:`~.slave.OdinSlave.hidden_state` (integrator state, integrals, random
generators). Setting it restores all of that and rebuilds the model objects from the
restored parameters (``configure``), so a rollback reproduces the continuation bit for bit.
Serialized states are JSON (floats as ``repr``, exact; never pickle).
"""

from __future__ import annotations

import json

from .binding import STATE_FORMAT, STATE_FORMAT_VERSION, _CALL


class FmuState:
    """The FMU-state entry points (a mixin of :class:`~.slave.OdinSlave`)."""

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
