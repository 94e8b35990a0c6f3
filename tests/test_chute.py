"""Chute-flow protocols (warpgran.chute): physical facts of Parez et al. (2016) on a small CPU layer
(chute_small: h = 12 d, 32 d long, E = 1e7 Pa)."""

import math
from pathlib import Path

import numpy as np
import pytest

from warpgran import chute
from warpgran import measure as ms
from warpgran import scene as sc

SCENES = Path(__file__).resolve().parents[1] / "warpgran" / "scenes"


@pytest.fixture(scope="module")
def small_scene():
    return sc.load(SCENES / "chute_small.toml")


@pytest.fixture(scope="module")
def prepared(chute_small_rest, small_scene):
    """small_scene at rest: sedimented once per session (conftest.chute_small_rest, shared with test_measure.py)."""
    assert chute_small_rest.sim.scene.to_dict() == chute.rest_scene(small_scene).to_dict()
    return chute_small_rest


@pytest.fixture(scope="module")
def steady(prepared, small_scene):
    """From rest on 22 degrees (above this layer's theta_r ~ 16 deg) until steady."""
    sim = chute.from_prepared(prepared.path, small_scene)
    # the thin layer's depth-averaged velocity fluctuates by ~10% over ~5 s even when steady: 3 s windows
    run = chute.run_until_steady(sim, window=3.0, tol=0.03, every=0.1, max_time=30.0)
    return sim, run


def test_prepared_layer_is_at_rest_and_reloads_identically(prepared, small_scene):
    assert prepared.ke_ratio < prepared.ke_tol  # criterion reached, drag off
    assert abs(prepared.thickness / small_scene.diameter - small_scene.packing.height) < 1.0
    assert 0.76 < prepared.solid_fraction < 0.86
    sim = chute.from_prepared(prepared.path, small_scene.replace(gravity={"theta": 0.0}))
    assert sim.time == 0.0
    np.testing.assert_allclose(sim.numpy()["position"], prepared.sim.numpy()["position"], rtol=0, atol=1e-12)
    sim.run(chute._steps(sim, 0.2))
    assert chute.ke_ratio(sim) < prepared.ke_tol  # still at rest: shear history restored


def test_layer_above_repose_angle_accelerates_to_steady_state(steady, small_scene):
    sim, run = steady
    assert run.t_event is not None and run.t_event < 30.0
    v = run.mean_velocity
    t = run.times
    early = v[(t > 0.2) & (t < 1.0)].mean()
    final = v[t > t[-1] - 3.0].mean()
    assert final > 1.3 * early > 0  # it accelerated
    # steady: another window changes the depth-averaged velocity by less than the detector's noise
    more = chute.record(sim, 3.0, 0.1, profiler=run.profiler)
    again = np.mean([ms.depth_average(p, "velocity", top=0.0) for p in more[1:]])
    assert abs(again / np.mean([ms.depth_average(p, "velocity", top=0.0) for p in run.profiles[-30:]]) - 1) < 0.12
    # momentum balance of steady uniform flow (Eq. 1, dv/dt = 0): mu = tau/N = tan(theta) in the bulk
    av = ms.time_average(run.profiles[-30:] + more[1:])
    d = small_scene.diameter
    bulk = (av.depth > 2 * d) & (av.depth < av.thickness - 2 * d)
    mu = np.sum(av.shear_stress[bulk]) / np.sum(av.normal_stress[bulk])
    assert mu == pytest.approx(math.tan(math.radians(small_scene.gravity.theta)), rel=0.08)
    # velocity decreases with depth, solid fraction stays ~0.8 (Fig. 2), the base does not slip
    assert np.all(np.diff(av.velocity[bulk]) < 0)
    assert np.all(np.abs(av.solid_fraction[bulk] - 0.8) < 0.06)
    slip = chute.base_slip(av)
    assert slip["slip"] < slip["bagnold_no_slip"] + 0.02


def test_layer_below_repose_angle_stops_from_the_bottom_up(steady, small_scene):
    sim, _ = steady
    sim.set_slope(0.0)  # the paper's Fig. 4b: deceleration on a flat plane
    t0 = sim.time
    run = chute.run_until_stopped(sim, every=0.02, max_time=5.0)
    assert run.t_event is not None
    # threshold: 5% of the initial surface velocity; interior bins only
    depth, ts = chute.stop_front(run.profiles, d=small_scene.diameter, t0=t0)
    assert len(depth) >= 8
    # deeper layers stop first: stop time decreases with depth
    rank = np.corrcoef(np.argsort(np.argsort(depth)), np.argsort(np.argsort(ts)))[0, 1]
    assert rank < -0.7, (depth, ts)
    third = len(depth) // 3
    assert np.median(ts[-third:]) < np.median(ts[:third])
    # deceleration is not the reverse of acceleration: stopping takes a fraction of the approach to steady
    assert run.t_event - t0 < 0.5 * steady[1].t_event


def test_tilted_layer_flows_above_static_angle_and_stops_below_it(prepared, small_scene):
    """Tilted to 14 deg at 10 deg/s, raised and lowered at 1.5 deg/s (8 s simulated here; 20 s at 1 deg/s), held 2 s
    at theta_sr + 1 deg. The thin 2D layer's angles scatter from one packing to the next (seeds 1-3, 2026-12-24:
    theta_sr 17.35, 22.55, 20.05 deg, theta_r 13.55, 10.25, 12.65 deg; at 1 deg/s seed 3 held until 24.65 deg)."""
    sim = chute.from_prepared(prepared.path, small_scene.replace(gravity={"theta": 0.0}))
    r = chute.angle_of_repose(sim, theta_start=14.0, rate=1.5, fast_rate=10.0, hold_time=2.0)
    assert r.theta_static is not None and r.theta_dynamic is not None
    # a thin layer (h = 12 d) holds a little above the paper's 17 / 14 degrees; hysteresis theta_r < theta_sr
    assert 15.0 < r.theta_static < 24.0
    assert 10.0 < r.theta_dynamic < r.theta_static


def _synthetic(tan_r, beta, *, n_depth=20, n_t=30, noise=0.01, seed=0):
    """mu(t, y) = tan_r + beta I(t, y) + noise, with I rising from 0 to ~0.05 along an acceleration."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.05, 3.0, n_t)[:, None]
    depth = np.linspace(0.2, 2.0, n_depth)
    I = 0.05 * (1 - np.exp(-t / 1.0)) * (1 + 0.1 * np.sin(depth))[None, :]
    mu = tan_r + beta * I + noise * rng.normal(size=I.shape)
    return I, mu, depth


def test_mu_I_fit_recovers_known_parameters_from_synthetic_data():
    fits = [chute.fit_mu_of_I(*_synthetic(0.26, 1.35, seed=k), mode="per_depth") for k in range(40)]
    f = fits[0]
    assert f.n_depths == 20 and f.n_points == 600
    assert f.tan_theta_r == pytest.approx(0.26, abs=3 * f.tan_theta_r_sem)
    assert f.beta == pytest.approx(1.35, abs=3 * f.beta_sem)
    assert f.theta_r == pytest.approx(math.degrees(math.atan(f.tan_theta_r)))
    # the quoted uncertainty is sensible: the standard error over depths matches the scatter of the estimate
    # over independent realisations, and the standard deviation over depths is the per-depth scatter
    est_b = np.array([x.beta for x in fits])
    assert np.mean([x.beta_sem for x in fits]) == pytest.approx(est_b.std(ddof=1), rel=0.35)
    assert f.beta_err == pytest.approx(f.beta_sem * math.sqrt(20))
    # more noise: a larger uncertainty that still covers the truth
    g = chute.fit_mu_of_I(*_synthetic(0.26, 1.35, noise=0.05, seed=1), mode="per_depth")
    assert g.beta_err > 3 * f.beta_err and abs(g.beta - 1.35) < 3 * g.beta_sem
    # a depth range selects bins
    h = chute.fit_mu_of_I(*_synthetic(0.26, 1.35), mode="per_depth", depth_range=(0.5, 1.5))
    assert 0 < h.n_depths < 20


def test_mu_I_from_one_steady_run_is_degenerate_but_several_slopes_fit():
    with pytest.raises(ValueError, match="degenerate"):
        chute.fit_mu_of_I_steady([17.0], [0.041])
    tan_r, beta = math.tan(math.radians(14.0)), 1.35
    theta = np.array([17.0, 19.0, 21.0, 23.0])
    rng = np.random.default_rng(2)
    I = (np.tan(np.radians(theta)) - tan_r) / beta + 0.0005 * rng.normal(size=4)
    f = chute.fit_mu_of_I_steady(theta, I)
    assert f.tan_theta_r == pytest.approx(tan_r, abs=max(3 * f.tan_theta_r_err, 1e-3))
    assert f.beta == pytest.approx(beta, abs=max(3 * f.beta_err, 0.02))
    assert f.theta_r == pytest.approx(14.0, abs=0.5)


def test_steady_state_detector_on_a_known_exponential_approach():
    t = np.arange(0.0, 20.0, 0.05)
    v = 2.0 * (1 - np.exp(-t / 2.0))  # T1 = 2 s (Eq. 15a)
    ts = chute.steady_time(t, v, window=2.0, tol=0.02)
    # means over consecutive windows W = T1 differ by (1 - 1/e)^2 e^2 e^{-t/T1} = 2.95 e^{-t/T1}: < 2% at t = 10 s
    assert ts is not None and 8.0 < ts < 14.0
    assert chute.steady_time(t, 0.1 * t, window=2.0, tol=0.02) is None  # uniform acceleration: never steady
