"""3D chute flows of spheres on the CPU (issue 20): the paper3d scene files; a tiny 3D chute (a few hundred spheres,
softened grains E = 3e6 Pa so that dt = 2.9e-4 s) sedimented, flowed for a short while with depth profiles, and
analysed (mu(I) fit, T1 of Eq. 13 and measured, Bagnold fit); a bit-identical resume from a checkpoint in 3D."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from warpgran import chute
from warpgran import measure as ms
from warpgran import scene as sc
from warpgran.build import make_base, mobile_count
from warpgran.checkpoint import resume, write_checkpoint
from warpgran.theory import FlowParams, fit_exponential_t1, t1

SCENES = Path(__file__).resolve().parents[1] / "warpgran" / "scenes"
PAPER3D = sorted(SCENES.glob("paper3d_*.toml"))
TINY = dict(box={"length": 8.0, "width": 4.0}, packing={"height": 5.0}, material={"youngs_modulus": 3.0e6},
            gravity={"theta": 25.0, "schedule": "constant"})


def test_paper3d_scenes_are_quartz_spheres_on_a_base_that_holds_them_with_the_grain_count_of_their_header():
    assert len(PAPER3D) >= 5
    widths, heights = set(), set()
    for path in PAPER3D:
        s = sc.load(path)
        assert s.dim == 3 and s.material.youngs_modulus == 1.31e10 and s.grains.diameter == 0.1, path.name
        assert s.box.length >= 48 and s.base.enabled, path.name
        widths.add(s.box.width)
        heights.add(s.packing.height)
        # one glued layer is a square lattice: a grain of radius r falls through the hole at a square's centre
        # unless spacing/sqrt(2) - r_base < r, for the smallest grains and base grains (radius size_min d / 2)
        r_min = 0.5 * s.grains.size_min
        assert s.base.layers >= 2 or s.base.spacing / math.sqrt(2.0) - r_min < r_min, path.name
        head = path.read_text().split("[scene]")[0]
        m = re.search(r"([\d,]+) grains \(([\d,]+) mobile, ([\d,]+) glued\)", head)
        assert m, f"{path.name}: the header states no grain count"
        total, mobile, glued = (int(x.replace(",", "")) for x in m.groups())
        n_base = len(make_base(np.random.default_rng(s.scene.seed), s)[1])
        assert (mobile, glued) == (mobile_count(s), n_base), path.name
        assert total == mobile + glued
    assert {8.0, 16.0, 32.0} <= widths and min(heights) == 12.0 and max(heights) >= 48.0


@pytest.fixture(scope="module")
def tiny():
    return sc.load(SCENES / "paper3d_h24_w16.toml").replace(**TINY)


@pytest.fixture(scope="module")
def prepared(tiny, tmp_path_factory):
    return chute.prepare(tiny, path=tmp_path_factory.mktemp("chute3d") / "rest.npz", ke_tol=1e-5, relax_time=0.3)


@pytest.fixture(scope="module")
def flow(prepared, tiny):
    """0.5 s of flow at 25 degrees from rest, a profile every 0.05 s."""
    sim = chute.from_prepared(prepared.path, tiny)
    pr = ms.SlabProfiler(sim, dy=0.5 * tiny.diameter)
    ts, vs = [], []

    def cb(s, p):
        ts.append(s.time)
        vs.append(chute.mean_velocity(s))

    profiles = chute.record(sim, 0.5, 0.05, profiler=pr, callback=cb)
    return sim, pr, profiles, np.array([0.0] + ts), np.array([0.0] + vs)


def test_tiny_3d_layer_sediments_to_rest_with_a_3d_packing_under_its_own_weight(prepared, tiny):
    assert prepared.ke_ratio < prepared.ke_tol
    d = tiny.diameter
    assert abs(prepared.thickness / d - tiny.packing.height) < 1.0
    p = ms.SlabProfiler(prepared.sim).profile()
    bulk = (p.depth > 1 * d) & (p.depth < p.thickness - 1.5 * d)
    assert 0.55 < np.mean(p.solid_fraction[bulk]) < 0.66  # a random packing of spheres (2D: ~0.8)
    # N = the weight of the grains above per unit area L W (the 3D stress volume), to the mid-slab approximation
    weight = tiny.gravity.g * (np.cumsum(p.mass) - 0.5 * p.mass) / (tiny.box.length * tiny.box.width * d * d)
    assert bulk.sum() >= 1 and np.all(np.abs(p.normal_stress[bulk] / weight[bulk] - 1.0) < 0.05)


def test_tiny_3d_flow_accelerates_and_its_profiles_conserve_mass(flow):
    sim, pr, profiles, t, v = flow
    # a thin layer of a hundred spheres flows down the slope in bursts: faster in the second half of the run
    assert len(profiles) >= 10 and np.all(v[1:] > 0.05) and v[len(v) // 2:].mean() > 1.2 * v[1:len(v) // 2].mean()
    md = sim.model
    mob = ~md.fixed_np
    for p in profiles[1:]:
        assert p.mass.sum() == pytest.approx(md.mass_np[mob].sum(), rel=1e-9)  # every sphere split across slabs
    p = ms.average(profiles[-4:])
    d = sim.scene.diameter
    inside = (p.depth > 0.5 * d) & (p.depth < p.thickness - 1.5 * d)
    assert inside.sum() >= 2 and np.all(p.velocity[inside] > 0) and np.all(p.shear_stress[inside] > 0)
    assert np.all(p.normal_stress[inside] > 0) and np.all(np.diff(p.velocity[inside]) < 0)  # faster on top


def test_tiny_3d_flow_gives_finite_mu_of_I_T1_and_bagnold_numbers(flow, tiny):
    sim, pr, profiles, t, v = flow
    d, theta = tiny.diameter, tiny.gravity.theta
    fit = chute.fit_mu_of_I_profiles(profiles[1:], mode="per_depth", depth_range=(0.5 * d, profiles[1].thickness - 1.5 * d),
                                     I_min=1e-4)
    assert fit.n_depths >= 1 and math.isfinite(fit.beta) and math.isfinite(fit.tan_theta_r)
    h = float(np.mean([p.thickness for p in profiles[1:]]))
    core = (profiles[0].depth > 0.1 * h) & (profiles[0].depth < 0.9 * h)
    s = float(np.nanmean(np.stack([p.solid_fraction for p in profiles[1:]])[:, core]))
    assert 0.4 < s < 0.7
    # Eq. 13 with the 3D solid fraction (beta of the thin fast transient is not the paper's: only its finiteness
    # is checked here; the values are the GPU study's, studies/t1_3d.py)
    T1 = t1(FlowParams.from_degrees(h=h, d=d, theta=theta, theta_r=10.0, beta=max(abs(fit.beta), 0.1), s=s))
    assert math.isfinite(T1) and T1 > 0
    ef = fit_exponential_t1(t, v, v[-1] * 1.5, t_min=0.1)
    assert math.isfinite(ef.t1) and ef.t1 > 0
    bf = chute.bagnold_fit(ms.average(profiles[-3:]), exclude_bottom=1.5 * d)
    assert math.isfinite(bf["alpha"]) and bf["alpha"] > 0 and bf["v_surface"] > 0
    assert math.isfinite(chute.base_slip(profiles[-1])["slip"])


def test_3d_run_resumed_from_a_checkpoint_is_bit_identical(prepared, tiny, tmp_path):
    a = chute.from_prepared(prepared.path, tiny)
    a.run(150, output_every=150)
    ck = write_checkpoint(tmp_path / "flow.ckpt.h5", a)
    a.run(250, output_every=250)
    b = resume(ck)
    assert b.step_count == 150 and b.model.dim == 3
    b.run(250, output_every=250)
    for key in ("position", "position_lo", "velocity", "angular_velocity", "nbr_count", "nbr_index", "nbr_hist"):
        np.testing.assert_array_equal(getattr(b.state, key).numpy(), getattr(a.state, key).numpy(), err_msg=key)
    assert np.any(a.state.nbr_hist.numpy() != 0)  # 3D shear history carried across the restart
