"""The chute protocols and profiles in 3D (warpgran.chute, warpgran.measure), on tiny CPU layers: 8 d x 4 d
periodic, h = 4 d, E = 2e7 Pa (chute_small's grains; a base lattice 1.1 d apart); a 3D restart from a checkpoint,
bit-identical to the uninterrupted run; and the tilt protocol (``chute.angle_of_repose``) and the deceleration on
the flat (``chute.run_until_stopped``, ``chute.stop_times``) on the 3D study's scene at tiny size (the rough base of
``paper3d_h24_w16``, h = 6 d, 8 d x 4 d, E = 1e7 Pa: softer grains overlap the small glued base grains by more
than the 0.25 r safety cap, at rest under 6 d at E = 3e6 Pa)."""

import math
from pathlib import Path

import numpy as np
import pytest

from warpgran import chute
from warpgran import measure as ms
from warpgran import scene as sc

SCENES = Path(__file__).resolve().parents[1] / "warpgran" / "scenes"


@pytest.fixture(scope="module")
def scene3d():
    # a square lattice of base grains 1.5 d apart (chute_small's 2D base) would let grains through in 3D: 1.1 d
    return sc.load(SCENES / "chute_small.toml").replace(scene={"dim": 3}, box={"length": 8.0, "width": 4.0},
                                                        base={"spacing": 1.1, "jitter": 0.2},
                                                        packing={"height": 4.0, "fraction": 0.6}, gravity={"theta": 26.0})


@pytest.fixture(scope="module")
def prepared3d(scene3d, tmp_path_factory):
    return chute.prepare(scene3d, path=tmp_path_factory.mktemp("chute3d") / "rest.npz")


def test_3d_layer_sediments_to_rest_with_lithostatic_normal_stress(prepared3d, scene3d):
    """prepare in 3D: at rest, about h thick, a random close packing (s ~ 0.55-0.65 by volume), and the
    coarse-grained normal stress balances the weight of the grains above each slab (3D stress volume L W dy)."""
    assert prepared3d.ke_ratio < prepared3d.ke_tol
    d = scene3d.diameter
    assert abs(prepared3d.thickness / d - scene3d.packing.height) < 1.5
    sim = prepared3d.sim
    pr = ms.SlabProfiler(sim)
    p = pr.profile()
    assert pr.cross == pytest.approx(sim.model.box[0] * sim.model.box[2])
    weight = sim.scene.gravity.g * (np.cumsum(p.mass) - 0.5 * p.mass) / pr.stress_cross
    bulk = (p.depth > 1 * d) & (p.depth < p.thickness - 1 * d)
    assert bulk.sum() >= 2
    assert np.mean(p.normal_stress[bulk]) / np.mean(weight[bulk]) == pytest.approx(1.0, abs=0.03)
    assert 0.5 < float(np.mean(p.solid_fraction[bulk])) < 0.7


def test_3d_layer_accelerates_down_the_slope_then_stops_on_a_flat(prepared3d, scene3d):
    """from_prepared at 26 deg: the depth-averaged velocity grows, the profile is faster at the top than at the
    base, the momentum of the slabs is the grains' momentum; then on a flat base (theta = 0) the layer stops
    (run_until_stopped) and its velocity profile decays everywhere."""
    sim = chute.from_prepared(prepared3d.path, scene3d)
    run = chute.run_until_steady(sim, window=0.5, tol=0.03, every=0.1, max_time=1.5)
    v = run.mean_velocity
    assert v[-1] > 1.5 * v[len(v) // 3] > 0  # accelerating (0.28 -> 0.52 m/s from 0.5 s to 1.5 s, 2026-12-18)
    p = run.profiles[-1]
    d = scene3d.diameter
    inside = (p.depth > 0.5 * d) & (p.depth < p.thickness - 0.5 * d)
    vel = p.velocity[inside]
    assert vel[0] > vel[-1] > 0  # surface (small depth) faster than the base
    m = sim.model.mass_np[~sim.model.fixed_np]
    vx = sim.state.velocity.numpy()[~sim.model.fixed_np, 0]
    assert np.nansum(p.mass * p.velocity) == pytest.approx(np.sum(m * vx), rel=1e-6)
    sim.set_slope(0.0)
    stop = chute.run_until_stopped(sim, every=0.05, max_time=3.0)
    assert stop.t_event is not None
    assert chute.mean_velocity(sim) < 0.05 * v[-1]


def test_3d_restart_from_a_checkpoint_is_bit_identical(prepared3d, scene3d, tmp_path):
    """A 3D flow checkpointed after 300 steps and resumed (warpgran.checkpoint) ends 300 steps later on the very
    bits of the uninterrupted run: positions, velocities, spins and the vector shear histories."""
    from warpgran import checkpoint

    ref = chute.from_prepared(prepared3d.path, scene3d)
    ref.run(600, output_every=600)
    sim = chute.from_prepared(prepared3d.path, scene3d)
    sim.run(300, output_every=300)
    path = checkpoint.write_checkpoint(tmp_path / "c3d.h5", sim)
    del sim
    back = checkpoint.resume(path, scene=scene3d)
    assert back.step_count == 300 and back.model.dim == 3
    back.run(300, output_every=300)
    for name in ("position", "velocity", "angular_velocity", "force", "torque"):
        a, b = getattr(ref.state, name).numpy(), getattr(back.state, name).numpy()
        assert np.array_equal(a, b), name
    # the lists may differ (rebuilt at other steps: the calls were split differently), the contacts may not
    hist = []
    for s in (ref.state, back.state):
        cnt, idx, h = s.nbr_count.numpy(), s.nbr_index.numpy(), s.nbr_hist.numpy()
        hist.append({(i, int(idx[k, i])): h[k, i] for i in range(len(cnt)) for k in range(cnt[i])})
    touching = {p for p, v in hist[0].items() if np.any(v != 0)}
    assert len(touching) > 20  # shear histories of real contacts, not all zero
    assert touching == {p for p, v in hist[1].items() if np.any(v != 0)}
    for p in touching:
        assert np.array_equal(hist[0][p], hist[1][p]), p
    assert math.isfinite(chute.mean_velocity(back)) and chute.mean_velocity(back) > 0


# ----------------------------------------------------------------------------- tilt protocol and deceleration


@pytest.fixture(scope="module")
def study3d(tmp_path_factory):
    """The 3D study's scene (``batch.case_scene`` with dim = 3: paper3d_h24_w16's two glued layers 1.3 d apart)
    at tiny size: h = 6 d, 8 d along and 4 d across the flow, E = 1e7 Pa (dt = 1.6e-4 s), 248 grains, at rest."""
    from warpgran.batch import case_scene

    scene = case_scene(dict(h=6, d=0.1, theta=0.0, seed=1, dim=3, width=4.0, box_length=8.0, youngs_modulus=1e7))
    prep = chute.prepare(scene, path=tmp_path_factory.mktemp("study3d") / "rest.npz")
    assert prep.sim.model.dim == 3 and prep.ke_ratio < prep.ke_tol
    return scene, prep


def test_3d_layer_tilted_up_flows_at_a_static_angle_and_stops_lower_on_the_way_down(study3d):
    """Tilt protocol in 3D (tilt to 18 deg at 30 deg/s, raise 3 deg/s, hold 1 s at theta_sr + 0.5 deg, lower
    3 deg/s): the layer holds until theta_sr, flows above it, and stops on the way down at theta_r below theta_sr
    (hysteresis). A thin layer of frictional spheres (mu = 0.5, h = 6 d) holds steeper than a thick one (glass
    beads: tan 20.9 deg): measured theta_sr 27.15, 25.75, 27.25 deg and theta_r 16.30, 16.85, 14.95 deg for seeds
    1-3 (2026-12-24; 10.5 s simulated for seed 1; at 2 deg/s from 15 deg, 2026-12-19: theta_sr 26.55, 25.70,
    25.05 deg, theta_r 16.85, 17.60, 17.70 deg)."""
    scene, prep = study3d
    sim = chute.from_prepared(prep.path, scene)
    r = chute.angle_of_repose(sim, theta_start=18.0, rate=3.0, hold_time=1.0, overshoot=0.5, theta_max=40.0)
    assert r.theta_static is not None and r.theta_dynamic is not None
    assert 20.0 < r.theta_static < 32.0
    assert 12.0 < r.theta_dynamic < r.theta_static - 2.0
    vg = math.sqrt(scene.gravity.g * scene.diameter)
    up = np.arange(len(r.slopes)) < int(np.argmax(r.slopes))
    # at rest (below v_flow = 0.1 sqrt(g d)) everywhere below theta_sr - 1 deg on the way up (no avalanche here)
    assert not r.avalanches
    assert np.all(r.mean_velocity[up & (r.slopes < r.theta_static - 1.0)] < 0.1 * vg)
    assert r.mean_velocity.max() > 5 * 0.1 * vg  # it flowed (~0.8 m/s)
    # and it is at rest again at the end (below v_stop = 0.01 sqrt(g d) from theta_r down)
    assert abs(r.mean_velocity[-1]) < 0.01 * vg and r.slopes[-1] <= r.theta_dynamic
    assert chute.ke_ratio(sim) < 1e-3


def test_3d_flow_decelerating_on_a_flat_stops_from_the_bottom_up_and_comes_to_rest(study3d):
    """A 3D flow (2 s at 28 deg from rest) put on a flat base: every depth bin (half a diameter high) comes to rest
    (|v| below v_stop, 5% of the initial surface velocity), deeper bins first (Sec. IV.C of the paper, in 3D): the
    stop time falls with depth. Measured for seeds 1-3 (2026-12-19): surface 1.69, 1.74, 1.99 m/s, all at rest
    0.60, 0.56, 0.56 s later, rank correlation of stop time with depth -0.97, -0.94, -0.99 (11-12 bins)."""
    scene, prep = study3d
    d = scene.diameter
    sim = chute.from_prepared(prep.path, scene.replace(gravity={"theta": 28.0}))
    pr = ms.SlabProfiler(sim, dy=0.5 * d)
    chute.record(sim, 2.0, 0.5, profiler=pr)
    assert chute.mean_velocity(sim) > 0.5
    sim.set_slope(0.0)
    t0 = sim.time
    run = chute.run_until_stopped(sim, every=0.02, max_time=3.0, profiler=pr)
    assert run.t_event is not None and run.t_event - t0 < 1.0
    p0, last = run.profiles[0], run.profiles[-1]
    v_stop = chute.default_v_stop(p0, sim)
    assert chute.surface_velocity(p0) > 1.0 and v_stop == pytest.approx(0.05 * chute.surface_velocity(p0))
    inside = (last.depth > 0) & np.isfinite(last.velocity)
    assert inside.sum() >= 10 and np.all(np.abs(last.velocity[inside]) < v_stop)
    assert abs(chute.mean_velocity(sim)) < v_stop
    depth, ts = chute.stop_front(run.profiles, d=d, t0=t0)
    assert len(depth) >= 10
    rank = np.corrcoef(np.argsort(np.argsort(depth)), np.argsort(np.argsort(ts)))[0, 1]
    assert rank < -0.8, (depth, ts)
    third = len(depth) // 3
    assert np.median(ts[-third:]) < np.median(ts[:third])
