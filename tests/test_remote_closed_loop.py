"""The closed loop with the controller behind a proxy, in our master: bit for bit the same.

Expected values: the same scenario run in-process (the reference), compared with
scripts/scenario_digests.py's digest (every column's float64 bytes) and message by message
(every record the master logged: instance, status, category, text). The proxy moves Reals
as their IEEE-754 bytes and forwards every call in the host's order, so nothing may differ.
The remote variants: the controller's own backend (a process per instance), a server on a
Unix socket, a server on TCP loopback; a master checkpoint taken through the proxy resumes
in-process (same GUID, same state bytes).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd
import pytest

from orchestration.core.run import build_master, run_scenario
from orchestration.core.scenario import list_scenarios, load_scenario
from orchestration.core.ssp import read_ssd
from orchestration.remote.launcher import start_backend
from orchestration.remote.scenarios import component_fmu, with_proxies

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
from scenario_digests import digest  # noqa: E402


def _run(scenario, out: Path):
    log = []
    res = run_scenario(scenario, out, progress=False,
                       on_message=lambda r: log.append((r.instance, r.status, r.category, r.message)))
    assert res.status == "complete", res.error
    return digest(pd.read_parquet(out / "timeseries.parquet")), log


@pytest.fixture(scope="module")
def short():
    return load_scenario("lawnmower-hinf").with_overrides(duration=1.5)


@pytest.fixture(scope="module")
def reference(short, tmp_path_factory):
    return _run(short, tmp_path_factory.mktemp("ref") / "run")


def test_controller_in_its_own_process_is_bit_identical(short, reference, tmp_path):
    remote = with_proxies(short, ["controller"], tmp_path / "proxies")
    assert remote.components["controller"].endswith("proxies/controller/RegionHinfController.fmu")
    assert _run(remote, tmp_path / "run") == reference


@pytest.mark.parametrize("listen", ["unix", "tcp://127.0.0.1:0"])
def test_controller_on_a_server_is_bit_identical(short, reference, tmp_path, listen):
    fmu = component_fmu(short, "controller")
    with start_backend(fmu, None if listen == "unix" else listen) as server:
        remote = with_proxies(short, ["controller"], tmp_path / "p", {"controller": server.address})
        assert _run(remote, tmp_path / "run") == reference


def test_every_component_in_its_own_process(short, reference, tmp_path):
    remote = with_proxies(short, ["reference", "current", "plant", "controller"], tmp_path / "p")
    assert _run(remote, tmp_path / "run") == reference


def test_a_checkpoint_through_the_proxy_resumes_in_process(short, tmp_path):
    # GUID and state bytes are the original's: a checkpoint taken with the controller
    # remote restores into an all-in-process master and continues exactly as the remote
    # run does.
    remote = with_proxies(short, ["controller"], tmp_path / "p")
    a, b = build_master(remote), build_master(short)
    try:
        a.setup()
        b.setup()
        for _ in range(40):
            a.step()
        cp = a.checkpoint()
        b.restore(cp)
        for _ in range(40):
            a.step()
            b.step()
            assert (a.values == b.values).all()
    finally:
        a.close()
        b.close()


CONTROLLED = [n for n in list_scenarios() if "controller" in read_ssd(load_scenario(n).system).components]


@pytest.mark.slow
@pytest.mark.parametrize("name", CONTROLLED)
def test_every_shipped_scenario_with_a_controller_is_bit_identical(name, tmp_path):
    scenario = load_scenario(name).with_overrides(duration=10.0)
    want = _run(scenario, tmp_path / "ref")
    assert _run(with_proxies(scenario, ["controller"], tmp_path / "p"), tmp_path / "own") == want
    with start_backend(component_fmu(scenario, "controller"), "tcp://127.0.0.1:0") as server:
        remote = with_proxies(scenario, ["controller"], tmp_path / "t", {"controller": server.address})
        assert _run(remote, tmp_path / "tcp") == want


def test_every_project_fmus_proxy_passes_fmpys_and_our_checks(fmu_paths, tmp_path):
    # odin-cosim validate: fmpy's validation and the project's own checks (units, model
    # structure, the registry's interface) find nothing in a proxy of any of our FMUs
    from orchestration.core.checks import check_fmu
    from orchestration.remote.proxy import build_proxy

    for name, fmu in fmu_paths.items():
        proxy = build_proxy(fmu, tmp_path / name / fmu.name).path
        assert check_fmu(proxy) == [], name


def test_odin_cosim_proxy_will_not_write_over_a_project_fmu(fmu_paths, capsys):
    from orchestration import cli

    target = fmu_paths["OdinPlant"]
    before = target.read_bytes()
    assert cli.main(["proxy", "OdinPlant", "--out", str(target.parent / "OdinPlant.fmu")]) == 2
    assert "is the project's FMU" in capsys.readouterr().err
    assert target.read_bytes() == before
