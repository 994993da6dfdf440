"""The float kernels (odin_model/kernels) against the matrix forms they write out.

Expected values: the readable reference of each equation, computed with numpy in
odin_model.dynamics, .region, .control, .thrusters, .reference and .current, over many
states: random, large angles (|theta| up to 1.5 rad), angles beyond +-pi (wrapped), inside
and outside the region (both signs of f), saturated thrusters, every option of the laws.
Agreement to rounding: relative 1e-12 of the largest magnitude involved.
"""

from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np
import pytest

from odin_model import control as ref_control
from odin_model.current import (
    CurrentParameters,
    NormalStream,
    OceanGenerator,
    bounded_gauss_markov,
    gauss_markov_coefficients,
    low_pass_coefficients,
    low_pass_noise,
)
from odin_model.dynamics import PlantModel, plant_derivative, rk4_step
from odin_model.kernels import control as kc
from odin_model.kernels import plant as kp
from odin_model.kernels import reference as kr
from odin_model.params import OdinParameters
from odin_model.reference import Lawnmower, LawnmowerParameters, region_scale
from odin_model.region import region_error
from odin_model.thrusters import allocate, saturate, thruster_matrix, weighted_pinv

RNG = np.random.default_rng(20261213)
N = 300


def _close(a, b, rtol=1e-12):
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = max(1.0, float(np.max(np.abs(b))) if b.size else 1.0)
    np.testing.assert_allclose(a, b, rtol=0, atol=rtol * scale)


def _state(large=False):
    eta = RNG.normal(0, 1, 6)
    eta[3:] = RNG.uniform(-4.0, 4.0, 3) if large else RNG.normal(0, 0.3, 3)
    eta[4] = RNG.uniform(-1.5, 1.5) if large else eta[4]  # away from gimbal lock
    nu = RNG.normal(0, 0.5, 6)
    return eta, nu


MODELS = [PlantModel.from_params(OdinParameters()),
          PlantModel.from_params(OdinParameters(added_mass_coriolis="fossen")),
          PlantModel.from_params(OdinParameters(m=127.0, z_G=0.07), restoring=False)]


@pytest.mark.parametrize("model", MODELS, ids=["paper", "fossen", "no-restoring"])
def test_plant_derivative_and_rk4_equal_the_matrix_form(model):
    c = kp.PlantConstants.from_model(model)
    for k in range(N):
        eta, nu = _state(large=k % 2 == 0)
        tau, dist = RNG.normal(0, 20, 6), RNG.normal(0, 2, 6)
        vc = RNG.normal(0, 0.2, 3)
        e_dot, n_dot = plant_derivative(eta, nu, tau, model, vc, dist)
        got = kp.derivative(list(eta) + list(nu), list(tau), list(vc), list(dist), c)
        _close(got, np.concatenate([e_dot, n_dot]))
        e1, n1 = rk4_step(eta, nu, 0.01, tau, model, vc, dist)
        got = kp.rk4_step(list(eta) + list(nu), 0.01, list(tau), list(vc), list(dist), c)
        _close(got, np.concatenate([e1, n1]))


@pytest.mark.parametrize("restoring", [True, False])
def test_locked_rk4_equals_the_matrix_form(restoring):
    model = PlantModel.from_params(OdinParameters(), restoring=restoring, attitude_locked=True)
    for k in range(N):
        eta, nu = _state(large=k % 2 == 0)
        nu[3:] = 0.0  # the locked plant has no rotation
        tau, dist = RNG.normal(0, 20, 6), RNG.normal(0, 2, 6)
        vc = RNG.normal(0, 0.2, 3)
        c = kp.LockedConstants.from_model(model, list(eta[3:]))
        e1, n1 = rk4_step(eta, nu, 0.01, tau, model, vc, dist)
        got = kp.rk4_step_locked(list(eta) + list(nu), 0.01, list(tau), list(vc), list(dist), c)
        _close(got, np.concatenate([e1, n1]))
        assert got[3:6] == list(eta[3:]) and got[9:] == [0.0, 0.0, 0.0]  # held exactly


def test_applied_tau_is_T_times_the_saturated_thrust():
    T = thruster_matrix(0.31, 0.4)
    for _ in range(N):
        thrust = RNG.normal(0, 40, 8)
        sat, tau = kp.ThrusterMap(T, 50.0)(list(thrust))
        _close(sat, saturate(thrust, 50.0))
        _close(tau, T @ saturate(thrust, 50.0))


def test_derivative_refuses_gimbal_lock():
    c = kp.PlantConstants.from_model(MODELS[0])
    with pytest.raises(ValueError, match="singular"):
        kp.derivative([0, 0, 0, 0, math.pi / 2, 0] + [0.0] * 6, [0.0] * 6, [0.0] * 3, [0.0] * 6, c)


def _reference_inputs(inside: bool, scale):
    eta, nu = _state(large=RNG.random() < 0.3)
    d = RNG.normal(0, 1, 6)
    d /= math.sqrt(float(scale @ (d * d)))
    radius = 0.25 * (RNG.uniform(0.2, 0.95) if inside else RNG.uniform(1.05, 3.0))
    eta_d = eta - radius * d
    if RNG.random() < 0.3:  # angles of eta_d beyond +-pi: the error must be wrapped
        eta_d[3:] += 2 * math.pi * RNG.integers(-2, 3, 3)
    return eta, nu, eta_d, RNG.normal(0, 0.2, 6), RNG.normal(0, 0.05, 6)


OPTIONS = [dict(damping_compensation=d, restoring_compensation=r, inside_region_control=i)
           for d in (True, False) for r in ref_control.RESTORING_COMPENSATION
           for i in ref_control.INSIDE_REGION_CONTROL]


@pytest.mark.parametrize("opts", OPTIONS, ids=lambda o: "-".join(str(v) for v in o.values()))
@pytest.mark.parametrize("law", ["hinf", "hinf-setpoint", "region", "setpoint"])
def test_control_laws_equal_the_matrix_form(law, opts):
    nominal = PlantModel.from_params(OdinParameters(m=125.25, z_G=0.045, d_t1=-198.4))
    consts = kc.NominalConstants.from_model(nominal)
    hinf_gains = ref_control.RegionHinfGains(alpha=1.3, beta=0.4, K=(200, 150, 120, 20, 15, 12),
                                             kappa=0.7, k_p=50.0, kappa_r=0.25,
                                             setpoint_mode=law == "hinf-setpoint")
    track_gains = ref_control.RegionTrackingGains(alpha=1.3, K=(200, 150, 120, 20, 15, 12),
                                                  k_p=50.0, kappa_r=0.25,
                                                  setpoint_mode=law == "setpoint")
    for k in range(N // 3):
        s = RNG.uniform(0.5, 2.0, 6)
        inputs = _reference_inputs(inside=k % 2 == 0, scale=s)
        integral = RNG.normal(0, 0.1, 6)
        if law.startswith("hinf"):
            ref = ref_control.region_hinf_control(*inputs, s, integral, hinf_gains, nominal, **opts)
            args = dict(alpha=1.3, beta=0.4, K_fb=list(hinf_gains.K_v.diagonal()), k_p=50.0,
                        kappa_r=0.25, hinf=True, setpoint=law == "hinf-setpoint")
        else:
            ref = ref_control.region_tracking_control(*inputs, s, track_gains, nominal, **opts)
            args = dict(alpha=1.3, beta=0.0, K_fb=[200, 150, 120, 20, 15, 12], k_p=50.0,
                        kappa_r=0.25, hinf=False, setpoint=law == "setpoint")
        got = kc.law(*[list(x) for x in inputs], list(s), list(integral), kc.LawConfig(
            nominal=consts, damping=opts["damping_compensation"],
            restoring=opts["restoring_compensation"],
            off_inside=opts["inside_region_control"] == "off", **args))
        assert got.region.inside == ref.inside == (k % 2 == 0)  # both signs of f, by construction
        _close([got.region.f], [ref.f])
        _close([got.region.P], [ref.P])
        _close(got.region.e, ref.e_B)
        _close(got.r, ref.r)
        _close(got.tau, ref.tau)
        for mine, theirs in zip(got.terms, ref.terms):
            _close(mine, theirs)
        # tau is the sum of its terms, in their order, exactly
        assert got.tau == [a + b + c + d + e for a, b, c, d, e in zip(*got.terms)]


def test_region_error_equals_the_matrix_form():
    for k in range(N):
        s = RNG.uniform(0.5, 2.0, 6)
        eta, _, eta_d, _, _ = _reference_inputs(inside=k % 2 == 0, scale=s)
        _close(kc.region_error(list(eta), list(eta_d), list(s), 0.25),
               region_error(eta, eta_d, s, 0.25))


@pytest.mark.parametrize("weights", [np.ones(8), np.array([1, 1.5, 2, 0.8, 1.2, 0.7, 1.4, 0.9])])
def test_allocation_equals_the_redistributed_pseudo_inverse(weights):
    T = thruster_matrix(0.31, 0.31)
    pinv = weighted_pinv(T, weights)
    alloc = kc.Allocation(T, pinv, 50.0, weights)
    saturated = 0
    for k in range(N):
        tau = RNG.normal(0, 10 if k % 3 else 120, 6)
        expected = allocate(tau, T, 50.0, weights, pinv)
        saturated += bool(np.any(np.abs(pinv @ tau) > 50.0))
        _close(alloc(list(tau)), expected)
    assert saturated > 20  # the redistribution was exercised


def test_reference_samples_equal_the_matrix_form():
    params = LawnmowerParameters(n_legs=3, leg_length=3.0, spacing=1.2, corner_radius=0.4,
                                 scale_amplitude=0.3, s=(1, 2, 3, 1, 1, 1))
    path = Lawnmower.from_params(params)
    for t in np.linspace(-1.0, path.duration + 5.0, 2000):
        ref = path.sample(float(t))
        got = kr.sample(path, float(t))
        for a, b in zip(got, ref):
            _close(a, b)
        _close(kr.region_scale(float(t), params), region_scale(float(t), params))


def test_the_sampler_picks_the_segment_the_path_picks_at_every_boundary():
    # Sampler finds the segment by a binary search over the segment ends; the path walks
    # them (Lawnmower.point). At an end, just before and just after it, they must agree.
    params = LawnmowerParameters(n_legs=4, leg_length=4.0, spacing=1.0, corner_radius=0.5)
    path = Lawnmower.from_params(params)
    sampler = kr.Sampler(path)
    for sg in path.segments:
        for p in (sg.p_start, sg.p_start + sg.length):
            for q in (np.nextafter(p, -np.inf), p, np.nextafter(p, np.inf)):
                q = min(max(float(q), 0.0), path.length)
                i = min(bisect_right(sampler.ends, q), len(path.segments) - 1)
                walked = next((g for g in path.segments if q < g.p_start + g.length),
                              path.segments[-1])
                assert path.segments[i] == walked
    # and every sample equals the one of sample(): the same function
    for t in np.linspace(-1.0, path.duration + 5.0, 3001):
        assert sampler(float(t)) == kr.sample(path, float(t))


def test_normal_stream_gives_the_generators_own_draws_and_restores_exactly():
    a = NormalStream(np.random.default_rng(5), block=7)
    direct = np.random.default_rng(5).standard_normal(40).tolist()
    got = [a.next() for _ in range(3)] + a.take(20)
    snapshot = a.state()
    rest = a.take(17)
    assert got + rest == direct
    b = NormalStream(np.random.default_rng(99), block=3)
    b.restore(snapshot)
    assert b.take(17) == rest


@pytest.mark.parametrize("tf", [0.0, 1.0])
def test_ocean_generator_equals_the_reference_recursions(tf):
    p = CurrentParameters(seed=3, dt=0.05, disturbance_time_constant=tf,
                          speed_noise_intensity=5e-3, speed_min=0.05, speed_max=0.15)
    gen = OceanGenerator(p)
    d0, v0 = np.array(gen.disturbance), gen.speed
    n = 500
    speeds, dists = [], []
    for _ in range(n):
        gen.advance(1)
        speeds.append(gen.speed)
        dists.append(gen.disturbance)
    # the same draws, through the numpy reference functions
    cs, ds = np.random.SeedSequence(3).spawn(2)
    rc, rd = np.random.Generator(np.random.PCG64(cs)), np.random.Generator(np.random.PCG64(ds))
    d_first = np.asarray(p.disturbance_std) * rd.standard_normal(6)
    np.testing.assert_array_equal(d0, d_first)
    phi, sd = gauss_markov_coefficients(p.mu, p.speed_noise_intensity, p.dt)
    expected_v = bounded_gauss_markov(v0, rc.standard_normal(n), phi, sd, p.speed_mean,
                                      p.speed_min, p.speed_max)
    phi_d, s_d = low_pass_coefficients(np.asarray(p.disturbance_std), tf, p.dt)
    expected_d = low_pass_noise(d_first, rd.standard_normal((n, 6)), phi_d, s_d)
    np.testing.assert_array_equal(speeds, expected_v)
    np.testing.assert_array_equal(dists, expected_d)
    assert 0 < sum(1 for a, b in zip(speeds, speeds[1:]) if a == b) < n  # bounds were hit
