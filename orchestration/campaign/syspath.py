"""A run process imports from the ``sys.path`` of the Dask worker that starts it.

multiprocessing (3.10, 3.11) starts a fork server with ``python -c``, which puts the
working folder (``''``) first on ``sys.path``, and does not give it the parent's path;
the fallback ``python -c``/``-m`` run process does the same. A folder in the working folder
named like one of the project's packages (``fmus/``, a common name for a folder of FMUs)
then shadows that package in every run: every run crashes on its first import. The Dask
worker puts its ``sys.path`` into :data:`ENV` (:func:`export`); importing this module,
the first thing a fork server or a fallback run process does, applies it (:func:`apply`).
"""

from __future__ import annotations

import json
import os
import sys

#: the parent's ``sys.path``, as a JSON list of strings
ENV = "ODIN_COSIM_SYS_PATH"


def export(env: dict | None = None) -> None:
    """Put this process's ``sys.path`` into ``env`` (default: ``os.environ``)."""
    (os.environ if env is None else env)[ENV] = json.dumps(sys.path)


def apply() -> None:
    """Replace ``sys.path`` by the one in :data:`ENV`, if there is a valid one."""
    try:
        path = json.loads(os.environ.get(ENV) or "null")
    except ValueError:
        return
    if isinstance(path, list) and path and all(isinstance(p, str) for p in path):
        sys.path[:] = path


apply()
