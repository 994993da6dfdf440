"""Small helpers to drive one FMU directly through fmpy's FMU2Slave (independent of our master)."""

from __future__ import annotations

import shutil

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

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
