"""The build vendors the whole model package into every FMU, or fails loudly.

Expected values: the file list of the package on disk (fmus.build.package_files), so a
subpackage or a data file added to odin_model can never be left out of an FMU silently.
"""

from __future__ import annotations

import zipfile

import pytest

from fmus import FMUS, build
from fmus.build import BuildError, copy_package, package_files


@pytest.mark.parametrize("model", list(FMUS))
def test_every_fmu_holds_the_whole_model_package(fmu_paths, model):
    with zipfile.ZipFile(fmu_paths[model]) as z:
        names = z.namelist()
    prefix = next(n.split("/")[1] for n in names
                  if n.startswith("resources/odin_model_") and n.count("/") >= 2)
    vendored = sorted(n[len(f"resources/{prefix}/"):] for n in names
                      if n.startswith(f"resources/{prefix}/") and not n.endswith("/")
                      and "__pycache__" not in n)
    assert vendored == [p.as_posix() for p in package_files()]


def _fake_package(root, subpackage_source):
    pkg = root / "odin_model"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text('"""fake"""\n')
    (pkg / "core.py").write_text("from .sub import x\n")
    (pkg / "sub" / "__init__.py").write_text(subpackage_source)
    (pkg / "sub" / "table.csv").write_text("a,b\n1,2\n")
    (pkg / "__pycache__").mkdir()
    (pkg / "__pycache__" / "core.cpython-311.pyc").write_bytes(b"\0")
    return pkg


def test_subpackages_and_data_files_are_copied(tmp_path, monkeypatch):
    pkg = _fake_package(tmp_path / "src", "x = 1\n")
    monkeypatch.setattr(build, "PACKAGE_DIR", pkg)
    assert [p.as_posix() for p in package_files()] == [
        "__init__.py", "core.py", "sub/__init__.py", "sub/table.csv"]
    dest = tmp_path / "vendored"
    dest.mkdir()
    copy_package(dest)
    assert (dest / "sub" / "table.csv").read_text() == "a,b\n1,2\n"
    assert not (dest / "__pycache__").exists()


def test_an_absolute_self_import_fails_the_build(tmp_path, monkeypatch):
    pkg = _fake_package(tmp_path / "src", "from odin_model.core import y\n")
    monkeypatch.setattr(build, "PACKAGE_DIR", pkg)
    with pytest.raises(BuildError, match=r"odin_model/sub/__init__.py: imports odin_model"):
        copy_package(tmp_path / "vendored")
