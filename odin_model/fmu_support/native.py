"""The handshake with the loader shim's direct path (fmus/native/shim_fast.h).

The shim that is instantiating an FMU in this thread waits for the slave object under this
thread's ident in ``sys._odin_cosim_claims``; :func:`offer_to_shim` appends the new object
there (exactly one object must claim, or the instance keeps pythonfmu's path).
"""

from __future__ import annotations

import sys
import threading


def offer_to_shim(slave) -> None:
    """Offer ``slave`` to the shim instantiating it in this thread, if one waits."""
    claims = getattr(sys, "_odin_cosim_claims", None)
    if claims:
        waiting = claims.get(threading.get_ident())
        if waiting is not None:
            waiting.append(slave)
