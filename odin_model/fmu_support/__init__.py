"""The thin adapter between the model's pure functions and pythonfmu (FMI 2.0) or pythonfmu3 (FMI 3.0).

Every FMU of the project derives from :class:`OdinSlave` (:mod:`.slave`). The adapter's
parts, one concern each:

* :mod:`.binding`: FMI 2.0 or 3.0 (pythonfmu's classes, the names of the calls) and the
  shared constants (the states, the kinds of variables);
* :mod:`.registry`: the variables a slave declares, their value references, dependencies,
  units and start values;
* :mod:`.store`: the values and every Get and Set;
* :mod:`.lifecycle`: the FMI state machine, logging, the lazy output evaluation;
* :mod:`.state`: the FMU state (get, set, serialize);
* :mod:`.native`: the handshake with the loader shim (fmus/native).

This package (with control_fmu.py, its controller part) is the only part of ``odin_model``
that knows about FMI; the physics modules never import it.
"""

from .binding import DefaultExperiment
from .lifecycle import InputError
from .registry import Slot
from .slave import OdinSlave

__all__ = ["DefaultExperiment", "InputError", "OdinSlave", "Slot"]
