"""One run of a campaign, in a process of its own: ``python -m orchestration.sweep_worker TASK.json``.

Started by :func:`orchestration.sweep.execute_task` (the Dask task). Runs the
scenario of ``TASK.json`` into the task's directory, writes ``metrics.json`` and
the dataset link, then leaves with ``os._exit``: pythonfmu 0.7's native
libraries can corrupt the heap at interpreter teardown, which must not turn a
finished run into a crash. If the parent (the Dask worker) dies, the kernel
sends this process SIGTERM (Linux ``PR_SET_PDEATHSIG``); the run then stops
between two steps and is recorded as ``interrupted``, so a resume re-runs it.
"""

from __future__ import annotations

import os
import signal
import sys
import traceback


def _die_with_parent() -> None:
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() == 1:  # the parent is already gone
            os.kill(os.getpid(), signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python -m orchestration.sweep_worker TASK.json", file=sys.stderr)
        return 2
    _die_with_parent()
    from orchestration.sweep import run_task

    try:
        row = run_task(argv[0])
    except BaseException:
        traceback.print_exc()
        return 1
    return 0 if row.get("status") in ("complete", "failed", "interrupted") else 1


if __name__ == "__main__":  # pragma: no cover
    code = main(sys.argv[1:])
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
