"""FMI 2.0 callback functions for fmpy's FMU2Slave that deliver log messages to Python.

fmpy's logger proxy formats the FMU's printf-style message in C; ``on_message`` then
receives ``(instance_name, status, category, message)`` as Python strings and ints.
The returned structure must stay referenced for as long as any instance uses it.
"""

from __future__ import annotations

from ctypes import byref
from typing import Callable

from fmpy.fmi1 import calloc, free
from fmpy.fmi2 import (
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.logging import addLoggerProxy


def logging_callbacks(on_message: Callable[[str, int, str, str], None]) -> fmi2CallbackFunctions:
    """Callbacks whose logger calls ``on_message(instance, status, category, message)``."""

    def logger(env, instance_name, status, category, message):
        on_message(
            (instance_name or b"").decode(errors="replace"), int(status),
            (category or b"").decode(errors="replace"), (message or b"").decode(errors="replace"),
        )

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(byref(cb))
    return cb
