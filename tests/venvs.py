"""A virtual environment without numpy: the host Python of issue 23, for the tests.

:func:`bare_venv` makes one from the project's base interpreter (``--without-pip``, no
system site-packages), with only the named packages copied in from the project's
environment, and checks that ``import numpy`` fails there. :func:`bare_env` is the
environment to run its Python in: none of the project's ``PYTHON*`` variables or its
virtual environment.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path


def bare_env() -> dict[str, str]:
    """The host's environment: no PYTHONPATH of ours, no virtual environment of ours."""
    return {k: v for k, v in os.environ.items() if not k.startswith("PYTHON") and k != "VIRTUAL_ENV"}


def bare_venv(folder: Path, packages: tuple[str, ...] = ()) -> Path:
    """A venv in ``folder`` with only ``packages`` (distribution names, e.g. ``libcosimpy``)
    copied from this environment; its ``python``. AssertionError if numpy imports there."""
    base = Path(sys.base_prefix) / "bin" / f"python{sys.version_info[0]}.{sys.version_info[1]}"
    subprocess.run([str(base if base.exists() else sys.executable), "-m", "venv", "--without-pip",
                    str(folder)], check=True, capture_output=True, timeout=300)
    python = folder / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()"
                                "['purelib'])"], check=True, capture_output=True, text=True)
                .stdout.strip())
    ours = Path(sysconfig.get_paths()["purelib"])
    for entry in ours.iterdir():
        if entry.name.split("-")[0].lower() in packages:
            (shutil.copytree if entry.is_dir() else shutil.copy2)(entry, site / entry.name)
    check = subprocess.run([str(python), "-c", "import numpy"], capture_output=True, env=bare_env())
    assert check.returncode != 0, "numpy imports in the bare venv"
    return python
