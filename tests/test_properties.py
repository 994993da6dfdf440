"""Property-based tests (hypothesis): hostile input gets a clean result or a named error.

Expected values: the contract of the error boundary (orchestration/cli.py,
orchestration/errors.py) and of the FMU adapter (odin_model/fmu_support): every
outcome of a generated scenario, ``--set`` value or FMU input vector is either a valid
result or an error of the project's own kind naming what was wrong (exit code 2, status
fmi2Error) — never another exception, a traceback, a fatal status or a hang.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from orchestration import cli  # noqa: E402
from orchestration.core.scenario import parse_set, scenario_from_dict  # noqa: E402
from orchestration.errors import OdinCosimError  # noqa: E402
from tests.fmi_helpers import DirectFmu  # noqa: E402

KEYS = ["name", "description", "system", "duration", "step", "start_time", "scheme", "seed",
        "record", "record_every", "components", "parameters", "allow_unconnected_inputs",
        "extends", "bogus"]
non_null = st.one_of(st.booleans(), st.integers(-10 ** 20, 10 ** 20),
                     st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12))
values = st.recursive(non_null,
                      lambda inner: st.one_of(st.lists(inner, max_size=4),
                                              st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                      max_leaves=8)
plausible = {
    "system": st.sampled_from(["closed_loop", "plant_only", "nowhere", "../x"]),
    "duration": st.one_of(st.floats(-1, 5), st.integers(-2, 5)),
    "step": st.one_of(st.floats(-0.1, 0.5), st.sampled_from([0.01, 0.1, 0.0])),
    "scheme": st.sampled_from(["gauss-seidel", "jacobi", "euler"]),
    "name": st.text(max_size=10),
}


@st.composite
def scenario_dicts(draw):
    keys = draw(st.lists(st.sampled_from(KEYS), unique=True, max_size=8))
    out = {}
    for k in keys:
        out[k] = draw(plausible[k]) if k in plausible and draw(st.booleans()) else draw(values)
    return out


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenario_dicts())
def test_any_scenario_table_is_a_scenario_or_a_named_error(data):
    try:
        s = scenario_from_dict(data, Path("generated.toml"))
    except OdinCosimError as exc:
        assert str(exc).startswith("generated.toml") or "system" in str(exc) or "scenario" in str(exc)
        return
    assert s.duration > 0 and s.step > 0 and s.n_steps >= 1


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=40))
def test_any_set_string_is_parsed_or_named(item):
    from orchestration.core.scenario import load_scenario

    try:
        inst, pname, value = parse_set(item)
        load_scenario("open-loop").with_overrides(sets=[item])
    except OdinCosimError as exc:
        assert item in str(exc) or "--set" in str(exc) or "command line" in str(exc)


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(st.lists(st.text(alphabet="abcdefgKnu[]=.,0123456789-_ \"'", max_size=30), max_size=3))
def test_any_set_on_the_command_line_exits_0_or_2(tmp_path, fmu_dir, sets):
    args = ["run", "open-loop", "--duration", "0.02", "--quiet", "--out", str(tmp_path / "r")]
    for s in sets:
        args += ["--set", s]
    # argparse itself rejects a value that looks like an option ("-=") with SystemExit(2),
    # the documented usage-error exit of every argparse CLI; anything else must return 0 or 2.
    try:
        code = cli.main(args)
    except SystemExit as e:
        code = e.code
    assert code in (0, 2)


finite_or_not = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                          st.sampled_from([1e308, -1e308, 5e-324, 0.0, -0.0, 1e6, math.pi / 2]))


@pytest.fixture(scope="module")
def controller(fmu_paths):
    f = DirectFmu(fmu_paths["RegionHinfController"])
    f.init()
    yield f
    f.close()


INPUTS = [f"{v}[{i}]" for v in ("eta", "nu", "eta_d", "eta_d_dot", "eta_d_ddot", "region_scale")
          for i in range(1, 7)]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(finite_or_not, min_size=36, max_size=36))
def test_any_input_vector_gives_ok_or_error_and_the_fmu_stays_usable(controller, xs):
    f = controller
    vrs = [f.vr[n] for n in INPUTS]
    set_status = f.raw_set("Real", vrs, xs)
    assert set_status in (0, 3)
    assert (set_status == 3) == any(not math.isfinite(x) for x in xs)
    outs = [v.valueReference for v in f.md.modelVariables if v.causality == "output" and v.type == "Real"]
    status, values = f.raw_get("Real", outs)
    assert status in (0, 3)
    if status == 0:
        assert all(math.isfinite(v) for v in values)
    # usable afterwards: a sane input set and a read succeed
    assert f.raw_set("Real", vrs, [0.0] * 30 + [1.0] * 6) == 0
    assert f.raw_get("Real", outs)[0] == 0
