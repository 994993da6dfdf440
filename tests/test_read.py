"""The read stage (orchestration/core/read.py) and the path of a run from the CLI to the master.

Expected values: the acceptance of issue 22 (the system file of a run is parsed once; from
the run command to ``Master.step`` the calls stay in the core), counted on a real
``odin-cosim run``; the rules of the module docstring of orchestration/core/read.py.
"""

from __future__ import annotations

import sys
from pathlib import Path

from orchestration import cli, config
from orchestration.core import master as master_module
from orchestration.core import run as run_module
from orchestration.core.read import read
from orchestration.core.scenario import load_scenario
from orchestration.core.ssp import reader


def test_read_applies_swaps_and_pins_and_names_unknown_instances(fmu_dir):
    s = load_scenario("lawnmower-hinf").with_overrides(
        components=["controller=RegionTrackingController.fmu", "ghost=X.fmu"])
    setup = read(s)
    with setup.system:
        assert setup.swapped == ("controller",) and setup.unknown == {"components": ("ghost",)}
        assert setup.fmus["controller"].name == "RegionTrackingController.fmu"
        assert setup.models["controller"].modelName == "RegionTrackingController"
        assert setup.identities["plant"].path == setup.fmus["plant"]
        assert setup.parameters["controller"]["beta"] == s.parameters["controller"]["beta"]
        assert setup.n_steps == s.n_steps and setup.where == s.source


def test_a_cli_run_parses_its_system_once_and_never_returns_into_the_cli(tmp_path, monkeypatch):
    parses: list[Path] = []
    real_read = reader._read

    def counting(ssd_file, *args, **kwargs):
        parses.append(Path(ssd_file))
        return real_read(ssd_file, *args, **kwargs)

    monkeypatch.setattr(reader, "_read", counting)
    cli_file = str(Path(cli.__file__).resolve())
    run_file = str(Path(run_module.__file__).resolve())
    master_file = str(Path(master_module.__file__).resolve())
    state = {"in_core": False, "stepped": False}
    back_in_cli: list[str] = []

    def profile(frame, event, arg):
        if event != "call" or state["stepped"]:
            return
        code = frame.f_code
        if code.co_name == "run_scenario" and code.co_filename == run_file:
            state["in_core"] = True
        elif code.co_name == "step" and code.co_filename == master_file:
            state["stepped"] = True
        elif state["in_core"] and code.co_filename == cli_file:
            back_in_cli.append(code.co_name)

    sys.setprofile(profile)
    try:
        code = cli.main(["run", "open-loop", "--duration", "0.05", "--quiet",
                         "--out", str(tmp_path / "run")])
    finally:
        sys.setprofile(None)
    assert code == 0
    # once, the scenario's system
    assert [p.resolve() for p in parses] == [(config.SYSTEM_DIR / "plant_only.ssd").resolve()]
    assert state["in_core"] and state["stepped"] and back_in_cli == []
