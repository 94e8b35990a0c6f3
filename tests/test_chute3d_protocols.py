"""The chute protocols and profiles in 3D (warpgran.chute, warpgran.measure), on a tiny CPU layer: 8 d x 4 d
periodic, h = 4 d, E = 2e7 Pa (chute_small's grains; a base lattice 1.1 d apart); and a 3D restart from a checkpoint, bit-identical
to the uninterrupted run."""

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
