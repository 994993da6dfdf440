"""Run ``odin-cosim`` in a process that stops itself (SIGSTOP) after a given step.

Tests of concurrency and of faults need a run process in a known state: holding its run
directory's lock, with a known number of steps computed, parts flushed or a checkpoint
written. Waiting a while and hoping it is there yet (and not finished already) is a race;
this module removes it. The child runs::

    python -m tests.held_run STEP odin-cosim-arguments...

which is ``odin-cosim`` with ``Master.step`` wrapped: right after step ``STEP`` completes
(and what the run loop does after that step: recording, a flush, a checkpoint), the
process sends itself SIGSTOP. :func:`start_held` starts such a process and returns once it
is stopped (``os.waitpid`` with ``WUNTRACED``: no polling, no timing); the test then does
what it needs and sends SIGCONT, SIGKILL or a stop signal followed by SIGCONT.

The stop happens at the start of step ``STEP + 1``, i.e. after the run loop handled step
``STEP`` completely; a run shorter than ``STEP`` steps never stops (and the test's wait
fails loudly on its exit).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _main(argv: list[str]) -> int:
    stop_after = int(argv[0])
    from orchestration import cli
    from orchestration.core import results
    from orchestration.core.master import Master

    if argv[1].startswith("--block-rows="):  # rows per part, for tests that count parts
        results.BLOCK_BYTES, results.MIN_BLOCK_ROWS = 0, int(argv.pop(1).split("=", 1)[1])

    real_step = Master.step

    def step(self):
        if self.k == stop_after:  # step `stop_after` and everything after it is done
            os.kill(os.getpid(), signal.SIGSTOP)
        return real_step(self)

    Master.step = step
    return cli.main(argv[1:])


def start_held(stop_after: int, args: list[str], cwd: Path = ROOT,
               block_rows: int | None = None) -> subprocess.Popen:
    """Start ``odin-cosim ARGS`` in a process that stops itself after step ``stop_after``;
    return it once it is stopped (AssertionError with its output if it exited instead).
    ``block_rows``: the recorder's rows per part (default: its own, by memory)."""
    block = [f"--block-rows={block_rows}"] if block_rows else []
    proc = subprocess.Popen([sys.executable, "-m", "tests.held_run", str(stop_after), *block, *args],
                            cwd=str(cwd), env=dict(os.environ), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    _, status = os.waitpid(proc.pid, os.WUNTRACED)
    if not os.WIFSTOPPED(status):
        # it ended before reaching the step: collect the status for Popen, report why
        proc.returncode = os.waitstatus_to_exitcode(status)
        out, err = proc.stdout.read(), proc.stderr.read()
        raise AssertionError(f"the run ended (exit {proc.returncode}) before step {stop_after}: "
                             f"{out}{err}")
    return proc


def resume_held(proc: subprocess.Popen) -> None:
    """Let a held process go on (SIGCONT)."""
    os.kill(proc.pid, signal.SIGCONT)


if __name__ == "__main__":
    from orchestration.procs import run_and_exit

    run_and_exit(lambda: _main(sys.argv[1:]))
