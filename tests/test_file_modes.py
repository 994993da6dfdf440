"""Every file the tool writes has the mode ``open()`` gives a new file: ``0o666 & ~umask``.

Expected values: POSIX ``open(2)`` and ``mkdir(2)``, which create a file with the requested
mode (0666 for files, 0777 for folders) minus the process's umask; so 0644 / 0755 under
the usual umask 022, 0640 / 0750 under 027. A result written through
``tempfile.mkstemp`` (0600) and renamed into place would be private whatever the umask
(``export-ssp`` wrote its archive so); one chmod-ed to a fixed 0644 ignores the umask
(the proxy FMU did). Each command runs in a child process started with the umask under
test, and every file and folder it leaves in its output folder is checked.
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from tests.sweep_helpers import PAIR, write


def _cli(umask: int, *args: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "orchestration.cli", *args], capture_output=True,
                          text=True, timeout=900, preexec_fn=lambda: os.umask(umask))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]


def _wrong_modes(root: Path, umask: int) -> list[str]:
    """Entries under ``root`` whose mode is not that of open()/mkdir() under ``umask``."""
    wrong = []
    for entry in [root, *root.rglob("*")]:
        st = entry.lstat()
        if stat.S_ISDIR(st.st_mode):
            want = 0o777 & ~umask
        elif stat.S_ISREG(st.st_mode):
            want = 0o666 & ~umask
        else:
            wrong.append(f"{entry}: not a file or folder")
            continue
        if stat.S_IMODE(st.st_mode) != want:
            wrong.append(f"{entry.relative_to(root.parent)}: {stat.S_IMODE(st.st_mode):04o}, "
                         f"expected {want:04o}")
    return wrong


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_export_ssp_writes_an_archive_others_may_read(tmp_path, umask):
    out = tmp_path / "ssp"
    _cli(umask, "export-ssp", "lawnmower-hinf", "--duration", "0.2", "--out", str(out / "s.ssp"))
    assert _wrong_modes(out, umask) == []
    if umask == 0o022:
        assert stat.S_IMODE((out / "s.ssp").stat().st_mode) == 0o644  # the case


def test_build_run_and_proxy_files_follow_the_umask(tmp_path):
    # Not the usual umask: a mode fixed at 0644, or 0644 & ~umask, gives 0644 where open()
    # gives 0664 (folders.py created its files with 0644 & ~umask until this test said so).
    umask = 0o002
    fmus = tmp_path / "fmus"
    _cli(umask, "build", "OdinPlant", "--out", str(fmus))
    _cli(umask, "proxy", str(fmus / "OdinPlant.fmu"), "--out", str(tmp_path / "proxy" / "OdinPlant.fmu"))
    _cli(umask, "run", "lawnmower-hinf", "--duration", "0.5", "--csv", "--checkpoint-every", "0.001",
         "--quiet", "--out", str(tmp_path / "run"))
    written = {p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*") if p.is_file()}
    assert {"fmus/OdinPlant.fmu", "fmus/OdinPlant_OspModelDescription.xml",
            "proxy/OdinPlant.fmu", "proxy/OdinPlant_OspModelDescription.xml",
            "run/run.json", "run/timeseries.parquet", "run/timeseries.csv",
            "run/scenario.toml"} <= written
    for folder in ("fmus", "proxy", "run"):
        assert _wrong_modes(tmp_path / folder, umask) == [], folder


@pytest.mark.slow
def test_campaign_report_and_plot_files_follow_the_umask(tmp_path):
    umask = 0o002  # as above
    p = write(tmp_path, "duration = 0.5\n" + PAIR + "[grid]\nseed = [11]\n")
    out = tmp_path / "sweep"
    _cli(umask, "sweep", str(p), "--out", str(out), "--workers", "1", "--quiet")
    _cli(umask, "sweep-report", str(out))
    run = next((out / "runs").iterdir())
    _cli(umask, "plot", str(run), "--kind", "path", "--out", str(out / "plot.png"))
    assert (out / "summary.parquet").is_file() and (out / "report" / "report.md").is_file()
    assert (out / "plot.png").is_file()
    assert _wrong_modes(out, umask) == []
