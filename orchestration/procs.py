"""Leaving a process that has loaded pythonfmu FMUs: flush, then a hard exit.

A pythonfmu FMU runs Python inside the host process, and its native library can
corrupt the heap while the interpreter tears down (seen here: "corrupted
double-linked list", exit code 134, after every piece of work had finished). A
process that has loaded FMUs therefore leaves with ``os._exit`` once its output is
flushed. Every such process of the project (the console script, the per-run
campaign process, the benchmark child, the libcosim and Ecos runners, the pytest
session) leaves through :func:`hard_exit` or :func:`run_and_exit`.
"""

from __future__ import annotations

import os
import sys
import traceback
from typing import Callable, NoReturn


def hard_exit(code: int) -> NoReturn:
    """Flush ``sys.stdout`` and ``sys.stderr``, then ``os._exit(code)`` (no teardown)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # a closed or broken stream must not change the exit code
            pass
    os._exit(code)


def run_and_exit(main: Callable[[], int | None]) -> NoReturn:
    """Run ``main()`` and leave with its return code (0 for None) through :func:`hard_exit`.

    An exception escaping ``main`` is printed to stderr and gives exit code 1.
    """
    code = 1
    try:
        result = main()
        code = 0 if result is None else int(result)
    except SystemExit as exc:  # argparse and friends
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        if exc.code is not None and not isinstance(exc.code, int):
            print(exc.code, file=sys.stderr)
    except BaseException:
        traceback.print_exc()
        code = 1
    hard_exit(code)
