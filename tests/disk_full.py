"""A full disk on demand: the n-th call of a function of ``orchestration.core.results``
fails with ENOSPC, as ``write`` does when the disk is full (the tests of
docs/guarantees.md, "After each kind of fault")."""

from __future__ import annotations

import errno
import os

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
