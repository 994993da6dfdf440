"""The error boundary's holes of issue 20 (item 8): each case is one line, exit 2, naming the
file (or option) and what was expected; never a traceback (exit 1).

Expected values: the contract of orchestration/cli.py (an OdinCosimError is printed as one
line, exit code 2). The cases of run folders (a damaged run.json or scenario.toml, a
truncated part, a checkpoint with ``"k": "abc"``, a 12 KB disk) are in
tests/test_run_metadata.py and tests/test_checkpoints.py; an ``.ssp`` whose FMU member is
no zip in tests/test_unpack.py.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest

from orchestration import cli
from tests.disk_full import tmpfs
from tests.sweep_helpers import write


def run(capsys, *argv) -> str:
    """``odin-cosim ARGV``: exit 2 and one line on stderr, which is returned."""
    code = cli.main(list(argv))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, (code, err)
    assert len(err) == 1 and "internal error" not in err[0], err
    return err[0]


@pytest.fixture
def bad_fmus(tmp_path) -> dict[str, Path]:
    """Files that are not FMUs, each in its own way."""
    out = {}
    (tmp_path / "nozip.fmu").write_bytes(b"junk")
    out["nozip"] = tmp_path / "nozip.fmu"
    for name, files in {"nomd": {"x.txt": "a"},
                        "badxml": {"modelDescription.xml": "<fmiModelDescription"},
                        "invalid": {"modelDescription.xml": '<fmiModelDescription fmiVersion="2.0" '
                                                            'guid="x" modelName="m"/>'},
                        "odd": {"modelDescription.xml": "<foo/>"}}.items():
        with zipfile.ZipFile(tmp_path / f"{name}.fmu", "w") as z:
            for member, text in files.items():
                z.writestr(member, text)
        out[name] = tmp_path / f"{name}.fmu"
    return out


@pytest.mark.parametrize("kind, says", [("nozip", "not an FMU"), ("nomd", "modelDescription.xml"),
                                        ("badxml", "not an FMU"),
                                        ("invalid", "not a valid FMU model description (ValidationError"),
                                        ("odd", "not a valid FMU model description")])
def test_component_that_is_no_fmu(bad_fmus, tmp_path, capsys, fmu_dir, kind, says):
    f = bad_fmus[kind]
    line = run(capsys, "run", "lawnmower-hinf", "--duration", "0.2", "--quiet", "--out",
               str(tmp_path / "r"), "--component", f"controller={f}")
    assert "component 'controller'" in line and str(f) in line and says in line, line


@pytest.mark.parametrize("kind", ["nozip", "nomd", "badxml", "invalid", "odd"])
def test_info_and_validate_of_a_file_that_is_no_fmu(bad_fmus, capsys, kind):
    f = bad_fmus[kind]
    assert str(f) in run(capsys, "info", str(f))
    code = cli.main(["validate", str(f)])
    out, err = capsys.readouterr()
    assert code == 2 and err.strip() == "odin-cosim validate: 1 file(s) with problems"
    assert str(f) in out and "Traceback" not in out


def test_sweep_out_a_file(tmp_path, capsys):
    p = write(tmp_path, "base = 'station-hinf'\nduration = 0.1\n[grid]\nseed = [1]\n")
    f = tmp_path / "afile"
    f.write_text("x")
    assert "--out" in run(capsys, "sweep", str(p), "--out", str(f), "--quiet", "--workers", "1")
    assert "exists and is not a folder" in run(capsys, "sweep", str(p), "--out", str(f), "--dry-run")
    assert f.read_text() == "x"


def test_export_ssp_out_a_folder_or_under_a_file(tmp_path, capsys, fmu_dir):
    (tmp_path / "d").mkdir()
    assert "is a folder, expected the .ssp file" in run(capsys, "export-ssp", "lawnmower-hinf", "--out",
                                                        str(tmp_path / "d"))
    (tmp_path / "f").write_text("x")
    assert f"{tmp_path / 'f'} is not a folder" in run(capsys, "export-ssp", "lawnmower-hinf", "--out",
                                                     str(tmp_path / "f" / "x.ssp"))


@pytest.fixture
def read_only(tmp_path):
    """A read-only file system (a tmpfs mounted ro). Root only."""
    with tmpfs(tmp_path / "ro", "1m", read_only=True) as d:
        yield d


def test_outs_on_a_read_only_file_system(read_only, tmp_path, capsys, fmu_dir):
    p = write(tmp_path, "base = 'station-hinf'\nduration = 0.1\n[grid]\nseed = [1]\n")
    assert "Read-only file system" in run(capsys, "sweep", str(p), "--out", str(read_only / "c"),
                                          "--quiet", "--workers", "1")
    assert "Read-only file system" in run(capsys, "sweep", str(p), "--out", str(read_only), "--quiet",
                                          "--workers", "1")
    assert "not writable" in run(capsys, "export-ssp", "lawnmower-hinf", "--out", str(read_only / "x.ssp"))
    assert "not writable" in run(capsys, "run", "open-loop", "--duration", "0.1", "--quiet", "--out",
                                 str(read_only))
