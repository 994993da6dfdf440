"""Small helpers to drive one FMU directly through fmpy's FMU2Slave (independent of our master).

``DirectFmu.set``/``get``/``init``/``run`` go through fmpy's wrappers, which raise
``FMICallException`` on a status worse than warning. The ``raw_*`` methods call the C
functions themselves and return the status the FMU returned (0 ok, 1 warning, 2 discard,
3 error, 4 fatal): the tests of the FMI rules assert that status, not the log.
"""

from __future__ import annotations

import shutil

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2Boolean,
    fmi2Integer,
    fmi2Real,
    fmi2String,
    fmi2ValueReference,
)

from orchestration.core.fmi import logging_callbacks


class DirectFmu:
    """One FMU instance with name-based get/set and captured log messages."""

    def __init__(self, path, instance="test"):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.type = {v.name: v.type for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []

        cb = logging_callbacks(lambda inst, status, cat, msg: self.messages.append((status, msg)))
        self._cb = cb
        self.slave = FMU2Slave(
            guid=self.md.guid, unzipDirectory=self.dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance,
        )
        self.slave.instantiate(callbacks=cb, loggingOn=True)
        self.slave.setupExperiment(startTime=0.0)
        self.slave.enterInitializationMode()

    def set(self, **values):
        for name, value in values.items():
            self._set(name, value)

    def _set(self, name, value):
        t = self.type[name]
        if t == "Real":
            self.slave.setReal([self.vr[name]], [float(value)])
        elif t == "Integer":
            self.slave.setInteger([self.vr[name]], [int(value)])
        elif t == "Boolean":
            self.slave.setBoolean([self.vr[name]], [bool(value)])
        elif t == "String":
            self.slave.setString([self.vr[name]], [str(value)])
        else:  # pragma: no cover - the FMUs have no other types
            raise TypeError(f"{name}: cannot set a {t}")

    def set_vector(self, name, values):
        for i, v in enumerate(values):
            self._set(f"{name}[{i + 1}]", v)

    def get(self, name):
        t = self.type[name]
        if t == "String":
            return self.slave.getString([self.vr[name]])[0]
        if t == "Boolean":
            return self.slave.getBoolean([self.vr[name]])[0]
        if t == "Integer":
            return self.slave.getInteger([self.vr[name]])[0]
        return self.slave.getReal([self.vr[name]])[0]

    def vector(self, name, n):
        return np.array(self.slave.getReal([self.vr[f"{name}[{i + 1}]"] for i in range(n)]))

    def init(self):
        try:
            self.slave.exitInitializationMode()
        except Exception as exc:
            if getattr(exc, "status", None) == 4:
                self.fatal = True  # FMI 2.0: after fmi2Fatal no further call is allowed
            raise

    def run(self, stop, step, record=None):
        """Step on the grid t_k = k * step; record named vectors/scalars at every point."""
        n = int(round(stop / step))
        rows = []
        for k in range(n):
            self.slave.doStep(k * step, step)
            if record:
                rows.append(np.concatenate([np.atleast_1d(record(self))]))
        return np.array(rows)

    # ------------------------------------------------------- raw calls: the status
    _RAW = {"Real": ("fmi2SetReal", "fmi2GetReal", fmi2Real),
            "Integer": ("fmi2SetInteger", "fmi2GetInteger", fmi2Integer),
            "Boolean": ("fmi2SetBoolean", "fmi2GetBoolean", fmi2Boolean),
            "String": ("fmi2SetString", "fmi2GetString", fmi2String)}

    def raw_set(self, kind, vrs, values) -> int:
        """fmi2Set<kind>(vrs, values): the returned status."""
        name, _, ctype = self._RAW[kind]
        n = len(vrs)
        if kind == "String":
            values = [v.encode() for v in values]
        return getattr(self.slave.dll, name)(self.slave.component, (fmi2ValueReference * n)(*vrs),
                                             n, (ctype * n)(*values))

    def raw_get(self, kind, vrs) -> tuple[int, list]:
        """fmi2Get<kind>(vrs): (the returned status, the values)."""
        _, name, ctype = self._RAW[kind]
        n = len(vrs)
        out = (ctype * n)()
        status = getattr(self.slave.dll, name)(self.slave.component, (fmi2ValueReference * n)(*vrs),
                                               n, out)
        return status, list(out)

    def raw_set_named(self, **values) -> int:
        """Set variables by name, each in its own call; the worst status."""
        worst = 0
        for name, value in values.items():
            worst = max(worst, self.raw_set(self.type[name], [self.vr[name]], [value]))
        return worst

    def raw_init(self) -> int:
        return self.slave.dll.fmi2ExitInitializationMode(self.slave.component)

    def raw_step(self, t, h) -> int:
        return self.slave.dll.fmi2DoStep(self.slave.component, t, h, 1)

    def raw_terminate(self) -> int:
        return self.slave.dll.fmi2Terminate(self.slave.component)

    def errors(self) -> list[str]:
        """The messages of status fmi2Error or worse logged so far."""
        return [m for status, m in self.messages if status >= 3]

    fatal = False

    def close(self):
        if self.fatal:
            return
        try:
            self.slave.terminate()
        except Exception:
            pass
        # Free the instance but keep the shared library loaded: unloading a pythonfmu
        # library leaves objects behind that crash Python's garbage collector later.
        self.slave.fmi2FreeInstance(self.slave.component)
        shutil.rmtree(self.dir, ignore_errors=True)
