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


# ------------------------------------------------------------- the platforms an FMU claims
#: ELF e_machine of x86-64 (the System V ABI): what a linux64 / x86_64-linux binary must be.
EM_X86_64 = 62


def _binaries(names: list[str]) -> dict[str, list[str]]:
    """binaries/<platform>/<file> entries of a zip, by platform."""
    out: dict[str, list[str]] = {}
    for n in names:
        parts = n.split("/")
        if parts[0] == "binaries" and len(parts) > 2 and parts[2]:
            out.setdefault(parts[1], []).append(n)
    return out


def _assert_claims_only_the_tested_platform(z: zipfile.ZipFile, fmi_version: str, where: str):
    platform = build.supported_platform(fmi_version)
    binaries = _binaries(z.namelist())
    assert set(binaries) == {platform}, (where, sorted(binaries))
    for name in binaries[platform]:
        head = z.read(name)[:20]
        # a 64-bit little-endian ELF for x86-64: what the shim is compiled and tested as
        assert head[:4] == b"\x7fELF" and head[4] == 2 and head[5] == 1, (where, name)
        assert int.from_bytes(head[18:20], "little") == EM_X86_64, (where, name)


@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_built_fmus_carry_only_the_platform_the_shim_is_tested_on(fmu_dir, fmi_version,
                                                                   request):
    # Expected: the platform of fmus.native's FmiSpec (linux64 / x86_64-linux, the one the
    # loader is compiled for and tested on), cross-checked against the ELF header of every
    # binary; pythonfmu's stock binaries/win64 (FMI 3: x86_64-windows) must be gone, and
    # fmpy validate still finds nothing.
    from fmpy.validation import validate_fmu

    assert build.supported_platform("2") == "linux64"
    assert build.supported_platform("3") == "x86_64-linux"
    folder = fmu_dir if fmi_version == "2" else request.getfixturevalue("fmu3_dir")
    for model in FMUS:
        path = folder / f"{model}.fmu"
        with zipfile.ZipFile(path) as z:
            _assert_claims_only_the_tested_platform(z, fmi_version, path.name)
        assert validate_fmu(str(path)) == [], model


def test_exported_ssp_and_proxies_carry_only_the_tested_platform(tmp_path):
    # Everything that copies FMUs: export-ssp puts them in the archive, a proxy FMU has its
    # own binary and (own backend) a copy of the original in its resources.
    import io

    from orchestration.core.scenario import load_scenario
    from orchestration.interop.ssp import export_ssp
    from orchestration.remote.scenarios import with_proxies

    sc = load_scenario("lawnmower-hinf").with_overrides(duration=0.1)
    ssp = export_ssp(with_proxies(sc, ["controller"], tmp_path / "p"), tmp_path / "s.ssp")
    seen = 0
    with zipfile.ZipFile(ssp) as archive:
        for member in archive.namelist():
            if not member.endswith(".fmu"):
                continue
            with zipfile.ZipFile(io.BytesIO(archive.read(member))) as fmu:
                _assert_claims_only_the_tested_platform(fmu, "2", member)
                seen += 1
                for inner in (n for n in fmu.namelist() if n.endswith(".fmu")):  # the backend
                    with zipfile.ZipFile(io.BytesIO(fmu.read(inner))) as original:
                        _assert_claims_only_the_tested_platform(original, "2", inner)
                        seen += 1
    assert seen == 5  # reference, current, plant, the controller's proxy and its original
