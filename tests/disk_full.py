"""Full and read-only disks on demand, for the tests of docs/guarantees.md: the n-th call
of a function of ``orchestration.core.results`` failing with ENOSPC as ``write`` does on a
full disk (:func:`enospc_at`), and a real small or read-only tmpfs (:func:`tmpfs`)."""

from __future__ import annotations

import contextlib
import errno
import os
import subprocess
from pathlib import Path
from typing import Iterator

import pytest

from orchestration.core import results


def enospc_at(n: int, monkeypatch, target: str = "write_part") -> None:
    """Make the n-th and every later call of ``results.<target>`` fail as a full disk does."""
    real = getattr(results, target)
    calls = [0]

    def full(*args, **kwargs):
        calls[0] += 1
        if calls[0] >= n:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(*args, **kwargs)

    monkeypatch.setattr(results, target, full)


@contextlib.contextmanager
def tmpfs(folder: Path, size: str, read_only: bool = False) -> Iterator[Path]:
    """A tmpfs of ``size`` (``"150k"``, ``"16m"``) mounted at the new folder ``folder``,
    read-only if asked (root may write any folder it can reach otherwise, so a mode of
    0555 would prove nothing), unmounted afterwards. Skips the test where it cannot mount
    (not root, no tmpfs)."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    folder = Path(folder)
    folder.mkdir()
    options = f"size={size}" + (",ro" if read_only else "")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], capture_output=True)
