"""The RegionHinfController, RegionTrackingController and LawnmowerReference FMUs through
fmpy (tests/fmi_helpers.DirectFmu), against the pure functions they wrap and against
closed forms of the paper's equations.
"""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import read_model_description

from odin_model import names
from odin_model.control import (
    RegionHinfGains,
    RegionTrackingGains,
    region_hinf_control,
    region_tracking_control,
)
from odin_model.params import (
    ODIN_PARAMETER_TABLE,
    PAPER_ETA0,
    THRUSTER_PARAMETER_TABLE,
    OdinParameters,
    ThrusterParameters,
)
from odin_model.reference import LawnmowerParameters, reference
from odin_model.thrusters import thruster_matrix
from tests.fmi_helpers import DirectFmu

P = OdinParameters()
TP = ThrusterParameters()
T = thruster_matrix(TP.d_h, TP.d_v)
ETA0 = np.array(PAPER_ETA0)
CONTROLLERS = ("RegionHinfController", "RegionTrackingController")
INPUT_VECTORS = (names.ETA, names.NU, names.ETA_D, names.ETA_D_DOT, names.ETA_D_DDOT, names.REGION_SCALE)
RNG = np.random.default_rng(4)


def _open(fmu_paths, model, **params):
    f = DirectFmu(fmu_paths[model])
    f.set(**params)
    return f


def _set_inputs(f, eta, nu, eta_d, eta_d_dot, eta_d_ddot, s=np.ones(6)):
    for vec, values in zip(INPUT_VECTORS, (eta, nu, eta_d, eta_d_dot, eta_d_ddot, s)):
        f.set_vector(vec.name, values)


def _outputs(f):
    return {
        "tau": f.vector("tau", 6), "thrust": f.vector("thrust", 8), "e_B": f.vector("e_B", 6),
        "r": f.vector("r", 6), "f": f.get("region_f"), "inside": f.get("inside_region"),
        "P": f.get("potential"),
    }


def _law(model, inputs, **gains):
    if model == "RegionHinfController":
        return region_hinf_control(*inputs, np.ones(6), np.zeros(6), RegionHinfGains(**gains), P)
    return region_tracking_control(*inputs, np.ones(6), RegionTrackingGains(**gains), P)


INSIDE = (
    ETA0 + np.array([0.1, -0.1, 0.05, 0.02, 0.01, -0.05]),
    np.array([0.1, 0.05, -0.02, 0.01, 0.02, -0.03]),
    ETA0,
    np.array([0.1, 0.2, 0.0, 0.0, 0.0, 0.0]),
    np.array([0.01, -0.02, 0.0, 0.0, 0.0, 0.0]),
)


@pytest.mark.parametrize("model", CONTROLLERS)
def test_inside_the_region_outputs_have_no_region_terms(fmu_paths, model):
    # f <= 0 => e_B = 0 (8): the outputs do not depend on alpha, beta, k_p, and tau equals
    # the pure law (odin_model.control), whose inside value is checked term by term in
    # tests/test_region_control.py.
    variants = [{}, {"alpha": 5.0, "k_p": 3.0}, {"alpha": 0.1, "k_p": 1e4}]
    if model == "RegionHinfController":
        variants = [dict(v, beta=b) for v, b in zip(variants, (0.2, 3.0, 0.001))]
    taus = []
    for v in variants:
        f = _open(fmu_paths, model, **v)
        try:
            _set_inputs(f, *INSIDE)
            f.init()
            out = _outputs(f)
        finally:
            f.close()
        assert out["inside"] and out["f"] < 0.0 and out["P"] == 0.0
        np.testing.assert_array_equal(out["e_B"], np.zeros(6))
        taus.append(out["tau"])
    for tau in taus[1:]:
        np.testing.assert_array_equal(tau, taus[0])
    np.testing.assert_allclose(taus[0], _law(model, INSIDE).tau, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("model", CONTROLLERS)
def test_hover_thrust_is_exactly_the_nominal_net_weight_on_the_verticals(fmu_paths, model):
    # eta = eta_d, nu = 0, eta_d_dot = eta_d_ddot = 0: tau = g^(eta) = [0, 0, -(W^ - B^), 0, 0, 0]
    # (A.3), split equally by the minimum-norm allocation over thrusters 5-8 (rows Z, K, M of T).
    f = _open(fmu_paths, model, nominal_m=126.0)
    try:
        _set_inputs(f, ETA0, np.zeros(6), ETA0, np.zeros(6), np.zeros(6))
        f.init()
        out = _outputs(f)
    finally:
        f.close()
    nominal = P.with_changes(m=126.0)
    wb = nominal.weight - nominal.buoyancy  # 11.887 N
    np.testing.assert_allclose(out["tau"], [0, 0, -wb, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(out["thrust"][:4], 0.0, atol=1e-12)
    np.testing.assert_allclose(out["thrust"][4:], wb / 4, rtol=1e-12)
    assert out["thrust"][4:].sum() == pytest.approx(wb, rel=1e-12)


@pytest.mark.parametrize("model", CONTROLLERS)
def test_outputs_equal_the_pure_law_and_allocation_reproduces_tau(fmu_paths, model):
    # Random states outside the region: tau equals the pure law; T thrust = tau when no
    # thruster is at its limit; |thrust_i| <= max_thrust always (also for huge errors).
    f = _open(fmu_paths, model)
    try:
        f.init()
        unsat = 0
        for k in range(40):
            scale = 0.25 if k < 30 else 10.0
            inputs = (
                ETA0 + scale * RNG.standard_normal(6) * [1, 1, 1, 0.2, 0.2, 1],
                0.2 * scale * RNG.standard_normal(6), ETA0, 0.2 * scale * RNG.standard_normal(6),
                0.05 * scale * RNG.standard_normal(6),
            )
            _set_inputs(f, *inputs)
            out = _outputs(f)
            np.testing.assert_allclose(out["tau"], _law(model, inputs).tau, rtol=1e-12, atol=1e-10)
            assert np.all(np.abs(out["thrust"]) <= TP.max_thrust)
            if np.all(np.abs(out["thrust"]) < TP.max_thrust - 1e-9):
                unsat += 1
                np.testing.assert_allclose(T @ out["thrust"], out["tau"], atol=1e-9)
        assert unsat >= 5
    finally:
        f.close()


TERMS = ("feedback", "inertia", "coriolis", "damping", "restoring")


@pytest.mark.parametrize("model", CONTROLLERS)
@pytest.mark.parametrize("inside", [False, True], ids=["outside", "inside"])
def test_restoring_compensation_changes_exactly_its_rows(fmu_paths, model, inside):
    # Expected: g(eta) of the nominal model (odin_model.dynamics.g_vec, eq. A.3) at a tilted
    # state. "full": tau_restoring = g^ (all six rows); "forces": its rows 1-3, rows 4-6 zero;
    # "none": zero. Every other term and the other outputs are the same under all three, and
    # tau is the sum of the five terms (issue 12: tau_* outputs add up to tau exactly).
    from odin_model.dynamics import g_vec

    nominal = P.with_changes(m=125.5, z_G=0.045)
    eta = ETA0 + (np.array([0.01, 0.0, 0.0, 0.02, -0.03, 0.0]) if inside
                  else np.array([0.4, -0.2, 0.1, 0.15, -0.2, 0.3]))
    inputs = (eta, np.array([0.05, -0.02, 0.01, 0.02, -0.01, 0.03]), ETA0,
              np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]), np.zeros(6))
    g = g_vec(eta, nominal)
    assert np.all(np.abs(g[:5]) > 1e-3) and g[5] == 0.0  # rows 1-5 matter here (no yaw moment: x_G = y_G = 0)
    expected = {"full": g, "forces": np.r_[g[:3], 0.0, 0.0, 0.0], "none": np.zeros(6)}
    got = {}
    for mode in ("full", "forces", "none"):
        f = _open(fmu_paths, model, restoring_compensation=mode, nominal_m=125.5, nominal_z_G=0.045)
        try:
            _set_inputs(f, *inputs)
            f.init()
            got[mode] = {t: f.vector(f"tau_{t}", 6) for t in TERMS}
            got[mode]["tau"] = f.vector("tau", 6)
            got[mode]["inside"] = f.get("inside_region")
        finally:
            f.close()
        assert bool(got[mode]["inside"]) == inside
        np.testing.assert_allclose(got[mode]["restoring"], expected[mode], rtol=1e-12, atol=1e-12)
        total = sum(got[mode][t] for t in TERMS)
        np.testing.assert_allclose(got[mode]["tau"], total, rtol=1e-12, atol=1e-12)
    for mode in ("forces", "none"):
        for t in TERMS[:-1]:
            np.testing.assert_array_equal(got[mode][t], got["full"][t], err_msg=f"{mode}: {t}")
        np.testing.assert_allclose(got[mode]["tau"] - got["full"]["tau"], expected[mode] - g,
                                   rtol=1e-12, atol=1e-12)


def test_inside_region_control_off_zeroes_tau_inside_only(fmu_paths):
    # The paper's text: "as long as the AUV is inside the desired region, the control input
    # is turned off": every term 0 while f <= 0; outside, the law as printed (same tau).
    def outputs(inputs, mode):
        f = _open(fmu_paths, "RegionHinfController", inside_region_control=mode)
        try:
            _set_inputs(f, *inputs)
            f.init()
            return f.vector("tau", 6), {t: f.vector(f"tau_{t}", 6) for t in TERMS}, f.get("inside_region")
        finally:
            f.close()

    outside = (ETA0 + np.array([0.4, 0.2, -0.1, 0, 0, 0.1]),) + INSIDE[1:]
    tau_in, terms_in, flag = outputs(INSIDE, "off")
    assert flag and not np.any(tau_in) and not any(np.any(v) for v in terms_in.values())
    assert np.any(outputs(INSIDE, "law")[0])
    tau_out, _, flag = outputs(outside, "off")
    assert not flag
    np.testing.assert_array_equal(tau_out, outputs(outside, "law")[0])


def test_hinf_integral_of_the_region_error_advances_once_per_step(fmu_paths):
    # Held inputs outside the region: after n steps of h the integral in (9) is n h e_B,
    # and tau equals the pure law with that integral.
    f = _open(fmu_paths, "RegionHinfController")
    inputs = (ETA0 + np.array([0.4, 0.2, -0.1, 0, 0, 0.1]), np.zeros(6), ETA0, np.zeros(6), np.zeros(6))
    try:
        _set_inputs(f, *inputs)
        f.init()
        e_B = f.vector("e_B", 6)
        f.run(1.0, 0.1)
        tau = f.vector("tau", 6)
    finally:
        f.close()
    expected = region_hinf_control(*inputs, np.ones(6), 10 * 0.1 * e_B, RegionHinfGains(), P)
    np.testing.assert_allclose(tau, expected.tau, rtol=1e-12, atol=1e-12)


def test_remark1_violation_is_a_warning_not_an_error(fmu_paths):
    f = _open(fmu_paths, "RegionHinfController", alpha=1.0, beta=0.6)
    try:
        f.init()
        assert any(s == 1 and "Remark 1" in m for s, m in f.messages), f.messages
        assert not any(s >= 3 for s, _ in f.messages)
        f.run(0.1, 0.05)  # steps fine
    finally:
        f.close()


@pytest.mark.parametrize(
    "model, name, value",
    [("RegionHinfController", "alpha", 0.0), ("RegionHinfController", "beta", -1.0),
     ("RegionHinfController", "K[2]", 0.0), ("RegionHinfController", "kappa", 0.0),
     ("RegionHinfController", "k_p", -1.0), ("RegionHinfController", "kappa_r", -0.1),
     ("RegionHinfController", "nominal_m", -1.0), ("RegionHinfController", "nominal_d_r2", 5.0),
     ("RegionHinfController", "max_thrust", 0.0), ("RegionHinfController", "region_scale[3]", 0.0),
     ("RegionHinfController", "allocation_weights[4]", 0.0),
     ("RegionTrackingController", "alpha", -1.0), ("RegionTrackingController", "K[6]", -3.0),
     ("RegionTrackingController", "k_p", 0.0), ("RegionTrackingController", "kappa_r", -1.0),
     ("RegionTrackingController", "region_scale[5]", -1.0),
     ("LawnmowerReference", "corner_radius", 0.6), ("LawnmowerReference", "spacing", 0.0),
     ("LawnmowerReference", "n_legs", 0), ("LawnmowerReference", "s[2]", 0.0),
     ("LawnmowerReference", "speed", -0.1), ("LawnmowerReference", "scale_amplitude", 1.5),
     ("LawnmowerReference", "ramp_time", 1e4)],
)
def test_bad_parameter_is_an_fmi_error_naming_it(fmu_paths, model, name, value):
    # odin_model/fmu_support: exitInitializationMode returns fmi2Error naming the
    # parameter; the instance stays in InitializationMode, so doStep is refused (Error).
    f = _open(fmu_paths, model, **{name: value})
    try:
        assert f.raw_init() == 3
        assert f.errors() and name in f.errors()[0], f.messages
        assert f.raw_step(0.0, 0.1) == 3
    finally:
        f.close()


def test_non_positive_region_scale_during_the_run_is_refused(fmu_paths):
    f = _open(fmu_paths, "RegionTrackingController")
    try:
        f.init()
        f.run(0.2, 0.1)
        f.set(**{"region_scale[4]": 0.0})
        assert f.raw_step(0.2, 0.1) == 3  # an input it cannot work with: Error
        assert any(s == 3 and "region_scale[4]" in m for s, m in f.messages), f.messages
    finally:
        f.close()


@pytest.mark.parametrize("model", CONTROLLERS + ("LawnmowerReference",))
def test_model_structure_and_default_experiment(fmu_paths, model):
    # Direct dependencies, read off the laws (control.py, region.py; the probe in
    # tests/test_model_structure.py checks the FMUs behave so); the reference has no inputs.
    md = read_model_description(str(fmu_paths[model]))
    assert md.defaultExperiment is not None and float(md.defaultExperiment.stepSize) > 0
    inputs = {v for v in md.modelVariables if v.causality == "input"}
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    if model == "LawnmowerReference":
        assert not inputs
        assert all(not u.dependencies for u in md.outputs)
        return
    assert {v.name for v in inputs} == {e for vec in INPUT_VECTORS for e in vec.elements()}
    assert any(v.name == "inside_region" and v.type == "Boolean" for v in outputs)
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}

    def el(vec, *idx):  # 1-based elements of an input vector
        return {f"{vec}[{i}]" for i in (idx or range(1, 7))}

    # f (22), e_B = f grad f (8), P (6): the pose error and the scaling only.
    region = el("eta") | el("eta_d") | el("region_scale")
    for name in ("region_f", "inside_region", "potential", *names.E_B.elements()):
        assert deps[name] == region, name
    # r = nu - J^-1(eta) (eta_d_dot - alpha e_B [- beta int e_B]) (9)-(10): nu_i only;
    # J1^T is full, J2^-1 = [[1, 0, -s_th], [0, c_phi, c_th s_phi], [0, -s_phi, c_th c_phi]].
    rate_deps = {1: (1, 2, 3), 2: (1, 2, 3), 3: (1, 2, 3), 4: (4, 6), 5: (5, 6), 6: (5, 6)}
    for i, js in rate_deps.items():
        assert deps[f"r[{i}]"] == region | el("nu", i) | el("eta_d_dot", *js), i
    # tau (11): everything but the eta_d_ddot[j] with (M^ J^-1)[i, j] = 0 (M^ couples
    # X-pitch and Y-roll through z_G, nothing else).
    acc_deps = {1: (1, 2, 3, 5, 6), 2: (1, 2, 3, 4, 6), 3: (1, 2, 3), 4: (1, 2, 3, 4, 6),
                5: (1, 2, 3, 5, 6), 6: (5, 6)}
    for i, js in acc_deps.items():
        assert deps[f"tau[{i}]"] == region | el("nu") | el("eta_d_dot") | el("eta_d_ddot", *js), i
    # thrust: the allocation mixes X, Y, N (thrusters 1-4) and Z, K, M (5-8), whose
    # eta_d_ddot sets are complete: every input.
    for k in range(1, 9):
        assert deps[f"thrust[{k}]"] == {v.name for v in inputs}, k


@pytest.mark.parametrize("model", CONTROLLERS)
def test_parameter_defaults_are_the_laws_and_the_models_defaults(fmu_paths, model):
    # alpha, K, k_p, kappa_r (and beta, kappa) default to the gains dataclass of the law,
    # nominal_* to OdinParameters, the allocation geometry to ThrusterParameters.
    md = read_model_description(str(fmu_paths[model]))
    start = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
    gains = RegionHinfGains() if model == "RegionHinfController" else RegionTrackingGains()
    expected = {"alpha": gains.alpha, "k_p": gains.k_p, "kappa_r": gains.kappa_r,
                **{f"K[{i + 1}]": k for i, k in enumerate(gains.K)},
                **{f"nominal_{f}": getattr(P, f) for f, _, _ in ODIN_PARAMETER_TABLE},
                **{f: getattr(TP, f) for f, _, _ in THRUSTER_PARAMETER_TABLE}}
    if model == "RegionHinfController":
        expected.update(beta=gains.beta, kappa=gains.kappa)
    assert {n: float(start[n]) for n in expected} == expected


def test_reference_fmu_outputs_the_pure_reference_at_t_plus_h(fmu_paths):
    # After init: the values at t0 = 0; after doStep(t_k, h): the values at t_k + h.
    params = dict(leg_length=3.0, spacing=0.8, n_legs=3, speed=0.25, corner_radius=0.3, ramp_time=4.0,
                  scale_amplitude=0.3, scale_period=20.0)
    f = _open(fmu_paths, "LawnmowerReference", **params)
    lp = LawnmowerParameters(**params)
    h = 0.25
    try:
        f.init()
        np.testing.assert_array_equal(f.vector("eta_d", 6), [1.5, 0.0, -1.2, 0.0, 0.0, 0.0])
        for k in range(200):
            f.slave.doStep(k * h, h)
            t = k * h + h
            ref = reference(t, lp)
            np.testing.assert_allclose(f.vector("eta_d", 6), ref.eta_d, rtol=0, atol=1e-14)
            np.testing.assert_allclose(f.vector("eta_d_dot", 6), ref.eta_d_dot, rtol=0, atol=1e-14)
            np.testing.assert_allclose(f.vector("eta_d_ddot", 6), ref.eta_d_ddot, rtol=0, atol=1e-14)
            s = 1.0 + 0.3 * np.sin(2 * np.pi * t / 20.0)
            np.testing.assert_allclose(f.vector("region_scale", 6), s * np.ones(6), rtol=1e-14)
    finally:
        f.close()


def test_closed_loop_through_the_fmus_stays_near_the_path(fmu_paths):
    # reference -> controller -> plant (no current) on the grid t_k = k h, plain Jacobi
    # with the plant's outputs from the previous step; exact nominal model. The vehicle
    # starts on eta_d(0), so with the default gains it should stay inside the region
    # kappa_r = 0.25 m (measured: ~0.013 m with the pure-function loop).
    ref = DirectFmu(fmu_paths["LawnmowerReference"], "ref")
    ctl = DirectFmu(fmu_paths["RegionHinfController"], "ctl")
    plant = DirectFmu(fmu_paths["OdinPlant"], "plant")
    h = 0.05
    try:
        for f in (ref, ctl, plant):
            f.init()
        worst = 0.0
        for k in range(int(60.0 / h)):
            eta, nu = plant.vector("eta", 6), plant.vector("nu", 6)
            _set_inputs(ctl, eta, nu, ref.vector("eta_d", 6), ref.vector("eta_d_dot", 6),
                        ref.vector("eta_d_ddot", 6), ref.vector("region_scale", 6))
            plant.set_vector("thrust", ctl.vector("thrust", 8))
            worst = max(worst, np.linalg.norm(eta[:3] - ref.vector("eta_d", 6)[:3]))
            for f in (ref, ctl, plant):
                f.slave.doStep(k * h, h)
        assert worst < 0.25
        assert ctl.get("inside_region")
    finally:
        for f in (ref, ctl, plant):
            f.close()
