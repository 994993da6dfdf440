"""Interoperability: the exported .ssp runs in our master, libcosim and Ecos with the same results.

Measured (lawnmower-hinf, 20 s at 0.01 s, 2001 communication points; docs/interop.md):

* **libcosim** agrees with our master (Jacobi) to at most 5.3e-15 m in position
  (``plant.eta``) and 4.8e-13 in every output group at every point after t0. At t0
  only ``plant.tau`` and ``plant.thrust_applied`` differ (4.53 N, 1.13 N): libcosim
  shows the plant's outputs of ``fmi2ExitInitializationMode`` (thrust input still 0),
  our master reads them again after the initial value propagation (the controller's
  initial thrust). Initialization observation only: the states at t0 are identical.
* **Ecos** agrees to 4.8e-14 m in position, 2.5e-14 in ``plant.nu``, 6.5e-14 in the
  reference; the time column is a running sum (3.3e-13 s off at 20 s), which is the
  step the FMUs are handed differing in the last bit. Ecos reads outputs *after* it
  has set the inputs of the same communication point, so outputs that depend directly
  on inputs (``plant.tau``, ``plant.thrust_applied``, ``controller.*``) are the values
  one exchange later: ``plant.tau`` and ``plant.thrust_applied`` of Ecos at point k
  equal ours at point k + 1 to 3.3e-12. Those groups are bounded, not compared.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import zipfile

import numpy as np
import pandas as pd
import pytest

from orchestration.core.scenario import load_scenario
from orchestration.core.ssp import read_ssd
from orchestration.interop.crosscheck import crosscheck
from orchestration.interop.external import run_ecos
from orchestration.interop.ssp import export_ssp, run_ssp, swap_source

pytestmark = [pytest.mark.interop, pytest.mark.slow]

DURATION = 20.0
POSITION_TOL = 1e-9  # m, the acceptance criterion
STATES = ("plant.eta", "plant.nu", "reference.eta_d", "reference.eta_d_dot",
          "reference.eta_d_ddot", "reference.region_scale", "current.current_ned",
          "current.disturbance")
# Outputs depending directly on inputs, which Ecos observes after the input exchange.
ECOS_FEEDTHROUGH_BOUND = {"controller.tau": 5.0, "controller.thrust": 2.0, "plant.tau": 5.0,
                          "plant.thrust_applied": 2.0, "controller.r": 1e-2,
                          "controller.e_B": 1e-2, "controller.region_f": 1e-2,
                          "controller.potential": 1e-2}


@pytest.fixture(scope="module")
def paper_ssp(tmp_path_factory):
    scenario = load_scenario("lawnmower-hinf").with_overrides(duration=DURATION)
    return export_ssp(scenario, tmp_path_factory.mktemp("ssp") / "lawnmower-hinf.ssp")


def _check_agreement(result):
    assert result["errors"] == {}
    assert result["points"] == int(round(DURATION / 0.01)) + 1
    lib, ecos = result["differences"]["libcosim"], result["differences"]["ecos"]
    # position (and every state) at every communication point, t0 included
    for tool in (lib, ecos):
        for group in STATES:
            assert tool[group] < POSITION_TOL, (group, tool[group])
    # libcosim: every output group after t0
    for group, d in result["differences_after_init"]["libcosim"].items():
        assert d < 1e-9, (group, d)
    # the communication times themselves: the last bits of t0 + k h
    assert lib["time"] < 1e-12 and ecos["time"] < 1e-11
    for group, bound in ECOS_FEEDTHROUGH_BOUND.items():
        assert ecos[group] < bound, (group, ecos[group])


def test_export_ssp_contents(paper_ssp):
    with zipfile.ZipFile(paper_ssp) as z:
        names = set(z.namelist())
    assert "SystemStructure.ssd" in names
    assert {f"resources/{m}.fmu" for m in ("OdinPlant", "RegionHinfController",
                                           "LawnmowerReference", "OceanCurrent")} <= names
    system = read_ssd(paper_ssp)
    assert system.step == 0.01 and system.start_time == 0.0 and system.stop_time == DURATION
    assert system.components["current"].parameters["seed"] == 2013
    assert system.components["controller"].parameters["kappa_r"] == 0.25
    assert system.components["current"].parameters["disturbance_std[1]"] == 2.0
    assert system.components["reference"].parameters["leg_length"] == 4.0
    assert all(c.source.startswith("resources/") for c in system.components.values())


def test_scenario_runs_an_ssp_file(paper_ssp, tmp_path):
    """``system = "x.ssp"`` in a scenario: the master runs the archive itself."""
    from orchestration.core.run import run_scenario

    toml = tmp_path / "from-ssp.toml"
    toml.write_text(f'name = "from-ssp"\nsystem = "{paper_ssp}"\nduration = 0.5\nstep = 0.01\n'
                    f'scheme = "jacobi"\n')
    result = run_scenario(load_scenario(toml), tmp_path / "run", progress=False)
    assert result.status == "complete", result.error
    ours = run_ssp(paper_ssp, 0.5)
    ts = pd.read_parquet(next((tmp_path / "run").glob("*.parquet")))
    assert np.array_equal(ts["plant.eta[1]"].to_numpy(), ours["plant.eta[1]"].to_numpy())


# libcosimpy has no wheel for Python 3.10 (pyproject.toml): there the comparisons with it skip.
needs_libcosim = pytest.mark.skipif(importlib.util.find_spec("libcosimpy") is None,
                                    reason="libcosimpy not installed (no wheel for Python 3.10)")


@needs_libcosim
def test_paper_scenario_agrees_in_libcosim_and_ecos(paper_ssp):
    result = crosscheck(None, tools=("libcosim", "ecos"), ssp=paper_ssp)
    _check_agreement(result)
    lib = result["differences"]["libcosim"]
    # at t0 only the plant's feedthrough outputs differ (initialization observation)
    assert lib["plant.tau"] < 5.0 and lib["plant.thrust_applied"] < 2.0


def test_ecos_feedthrough_outputs_are_one_exchange_later(paper_ssp):
    cols = [f"plant.tau[{i}]" for i in range(1, 7)] + [f"plant.thrust_applied[{i}]"
                                                        for i in range(1, 9)]
    ours = run_ssp(paper_ssp, 5.0)[cols].to_numpy()
    ecos = run_ecos(paper_ssp, 5.0, 0.01, variables=cols)[cols].to_numpy()
    assert np.abs(ecos[:-1] - ours[1:]).max() < 1e-10


@needs_libcosim
def test_second_controller_swapped_into_the_ssp(paper_ssp, tmp_path, fmu_paths):
    swapped = tmp_path / "region-tracking.ssp"
    info = swap_source(paper_ssp, "controller", fmu_paths["RegionTrackingController"], swapped)
    assert info["source"] == "resources/RegionTrackingController.fmu"
    assert set(info["dropped"]) == {"beta", "kappa"}  # the H-infinity law's own parameters
    result = crosscheck(None, tools=("libcosim", "ecos"), ssp=swapped)
    _check_agreement(result)
    # and it is a different controller: the trajectory differs from the H-infinity one
    a = run_ssp(paper_ssp, 10.0)["plant.eta[1]"].to_numpy()
    b = run_ssp(swapped, 10.0)["plant.eta[1]"].to_numpy()
    assert np.abs(a - b).max() > 1e-6


def test_fmpy_validate_reports_no_problem(fmu_paths):
    from fmpy.validation import validate_fmu

    for name, path in fmu_paths.items():
        assert validate_fmu(str(path)) == [], name
    proc = subprocess.run([sys.executable, "-m", "orchestration.cli", "validate",
                           *map(str, fmu_paths.values())], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.mark.parametrize("model", ["OdinPlant", "LawnmowerReference", "RegionHinfController",
                                   "RegionTrackingController", "OceanCurrent"])
def test_fmpy_simulate_standalone(model, fmu_paths, tmp_path):
    from fmpy import read_model_description

    fmu = fmu_paths[model]
    out = tmp_path / f"{model}.csv"
    proc = subprocess.run([sys.executable, "-m", "fmpy", "simulate", str(fmu), "--output-file", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    df = pd.read_csv(out)
    de = read_model_description(str(fmu)).defaultExperiment
    assert df["time"].iloc[0] == pytest.approx(float(de.startTime or 0.0))
    assert df["time"].iloc[-1] == pytest.approx(float(de.stopTime))
    assert len(df) > 10
    values = df.drop(columns="time").select_dtypes("number").to_numpy(float)
    assert values.size and np.isfinite(values).all()
