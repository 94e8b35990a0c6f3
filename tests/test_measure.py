"""Coarse-grained depth profiles (warpgran.measure): physical facts on small CPU layers."""

import math
from pathlib import Path

import h5py
import numpy as np
import pytest

from warpgran import chute
from warpgran import measure as ms
from warpgran import scene as sc
from warpgran.build import from_grains
from warpgran.simulation import Simulation

SMALL = Path(__file__).resolve().parents[1] / "warpgran" / "scenes" / "chute_small.toml"


@pytest.fixture(scope="module")
def small_scene():
    return sc.load(SMALL)


@pytest.fixture(scope="module")
def prepared(chute_small_rest, small_scene):
    """small_scene at rest: sedimented once per session (conftest.chute_small_rest, shared with test_chute.py)."""
    assert chute_small_rest.sim.scene.to_dict() == chute.rest_scene(small_scene).to_dict()
    return chute_small_rest


@pytest.fixture(scope="module")
def flowing(prepared, small_scene):
    """The prepared layer 1 s after tilting to 24 degrees: moving, with contacts at all depths."""
    sim = chute.from_prepared(prepared.path, small_scene.replace(gravity={"theta": 24.0}))
    sim.run(chute._steps(sim, 1.0))
    return sim


def test_coarse_grained_normal_stress_at_rest_is_lithostatic(prepared):
    sim = prepared.sim
    pr = ms.SlabProfiler(sim)
    p = pr.profile()
    d = sim.scene.diameter
    bulk = (p.depth > 2 * d) & (p.depth < p.thickness - 2 * d)
    s_bulk = float(np.mean(p.solid_fraction[bulk]))
    lit = ms.lithostatic(p.depth, s_bulk, rho=sim.scene.grains.density, g=sim.scene.gravity.g, theta_deg=0.0)
    ratio = p.normal_stress[bulk] / lit[bulk]
    # N = s rho g cos(theta) y (Sec. II) within a few % at every depth, 2% depth-averaged
    assert np.all(np.abs(ratio - 1.0) < 0.05), ratio
    assert abs(np.mean(p.normal_stress[bulk]) / np.mean(lit[bulk]) - 1.0) < 0.02
    # and (to the 1-2% of the mid-slab approximation of the weight) the weight of the grains above each
    # slab centre: the Irving-Kirkwood contact stress balances gravity
    weight = sim.scene.gravity.g * (np.cumsum(p.mass) - 0.5 * p.mass) / pr.stress_cross
    assert np.all(np.abs(p.normal_stress[bulk] / weight[bulk] - 1.0) < 0.02)
    assert abs(np.mean(p.normal_stress[bulk]) / np.mean(weight[bulk]) - 1.0) < 0.005
    # at rest on a flat base: no shear stress, no kinetic stress, a random packing s ~ 0.8 (Fig. 2)
    assert np.all(np.abs(p.shear_stress[bulk]) < 0.01 * p.normal_stress[bulk])
    assert np.all(np.abs(p.normal_stress_kinetic[bulk]) < 1e-4 * p.normal_stress[bulk])
    assert 0.76 < s_bulk < 0.86
    assert abs(p.thickness / d - sim.scene.packing.height) < 1.0


def test_coarse_graining_conserves_mass_and_momentum(flowing):
    sim = flowing
    pr = ms.SlabProfiler(sim)
    md = sim.model
    mob = ~md.fixed_np
    x = sim.numpy()["position"].astype(np.float64)
    v = sim.state.velocity.numpy().astype(np.float64)
    r = md.radius_np
    m = md.mass_np[mob]
    y_hi = float((x[mob, 1] + r[mob]).max()) + 0.3 * md.radius_np.max()
    dy = 0.37 * sim.scene.diameter  # bins not aligned with anything
    nb = int(math.ceil(y_hi / dy)) + 2
    acc = pr.sums(sim.state, y_hi, dy, nb)
    # sum over slabs == direct sum over grains (the area of each disk is split exactly)
    assert acc[:, ms.C_MASS].sum() == pytest.approx(m.sum(), rel=1e-12)
    assert acc[:, ms.C_PX].sum() == pytest.approx(np.sum(m * v[mob, 0]), rel=1e-9)
    assert acc[:, ms.C_PY].sum() == pytest.approx(np.sum(m * v[mob, 1]), abs=1e-9 * np.sum(m * np.abs(v[mob, 1])))
    assert acc[:, ms.C_MEASURE].sum() == pytest.approx(np.sum(math.pi * r[mob] ** 2), rel=1e-12)
    assert acc[:, ms.C_COUNT].sum() == pytest.approx(mob.sum(), rel=1e-12)
    assert acc[:, ms.C_KXX].sum() == pytest.approx(np.sum(m * v[mob, 0] ** 2), rel=1e-9)
    # the Irving-Kirkwood split of each contact's f (x) l over the slabs its branch crosses sums to the whole
    one = pr.sums(sim.state, y_hi, y_hi + 1.0, 1)
    for c in (ms.C_CXX, ms.C_CXY, ms.C_CYX, ms.C_CYY):
        assert acc[:, c].sum() == pytest.approx(one[0, c], rel=1e-9, abs=1e-12 * abs(one[0, ms.C_CYY]))
    assert one[0, ms.C_CYY] > 0.0  # compressive contacts: positive N
    # the mass-weighted slab velocity of a flow down the slope is positive, and its shear stress too
    p = pr.profile()
    inside = (p.depth > 1 * sim.scene.diameter) & (p.depth < p.thickness - 2 * sim.scene.diameter)
    assert np.all(p.velocity[inside] > 0) and np.mean(p.shear_stress[inside]) > 0


def test_solid_fraction_of_one_disk_is_split_exactly_across_slabs():
    scene = sc.from_dict({"scene": {"dim": 2, "precision": "float64"}, "grains": {"diameter": 1.0},
                          "material": {"youngs_modulus": 1e7}, "box": {"length": 10.0}, "base": {"enabled": False},
                          "packing": {"height": 0.0}, "gravity": {"g": 0.0}})
    R, yc = 0.5, 2.3
    model, state = from_grains(scene, position=[[5.0, yc]], radius=[R], velocity=[[1.5, -0.25]])
    sim = Simulation(scene, model=model, state=state, keep_last_good=False)
    pr = ms.SlabProfiler(sim, n_bins=8)
    dy, y_hi = 0.3, 3.0
    acc = pr.sums(state, y_hi, dy, 10)

    def below(u):  # area of the disk below the line at height u above the centre
        u = np.clip(u, -R, R)
        return u * np.sqrt(R * R - u * u) + R * R * (np.arcsin(u / R) + math.pi / 2)

    tops = y_hi - np.arange(10) * dy
    exact = below(tops - yc) - below(tops - dy - yc)
    assert np.allclose(acc[:, ms.C_MEASURE], exact, rtol=1e-12, atol=1e-15)
    # a single grain: velocity exactly its own; no fluctuation, no kinetic stress
    p = pr.profile()
    has = np.isfinite(p.velocity)
    assert np.allclose(p.velocity[has], 1.5) and np.allclose(p.normal_stress_kinetic[has], 0.0, atol=1e-9)


def test_free_surface_is_where_solid_fraction_reaches_half_its_bulk_value():
    dy = 0.025
    y = 2.0 - (np.arange(80) + 0.5) * dy  # bins from y_top = 2.0 down
    s = np.where(y < 1.234, 0.8, 0.0)
    # a linear interface 0.1 m wide centred on 1.234: the half crossing is at its centre
    s = 0.8 * np.clip((1.234 + 0.05 - y) / 0.1, 0, 1)
    assert ms.surface_from_fraction(s, 2.0, dy) == pytest.approx(1.234, abs=1e-9)


def test_profile_writer_appends_profiles_with_documented_layout(flowing, tmp_path):
    sim = flowing
    w = ms.ProfileWriter(tmp_path / "prof.h5")
    sim.writers.append(w)
    try:
        sim.run(3 * 200, output_every=200)
    finally:
        sim.writers.remove(w)
        w.close()
    out = ms.read_profiles(tmp_path / "prof.h5")
    T, B = len(out["time"]), len(out["depth"])
    assert T == 3 and out["attrs"]["format"] == ms.FORMAT
    for f in ms.FIELDS:
        assert out[f].shape == (T, B)
    with h5py.File(tmp_path / "prof.h5") as f:
        g = f["profiles"]
        assert g["normal_stress"].attrs["unit"] == "Pa" and g["velocity"].attrs["unit"] == "m/s"
        assert g["depth"].attrs["unit"] == "m" and g["time"].attrs["unit"] == "s"
    assert np.all(np.diff(out["time"]) > 0)
    assert w.profiles[-1].velocity == pytest.approx(out["velocity"][-1], nan_ok=True)
    back = ms.load_profiles(tmp_path / "prof.h5")  # round trip into Profile objects
    assert len(back) == 3 and back[1].time == w.profiles[1].time
    assert back[2].normal_stress == pytest.approx(w.profiles[2].normal_stress)
    with pytest.raises(FileExistsError):
        ms.ProfileWriter(tmp_path / "prof.h5").write(sim)


def test_time_and_ensemble_averages_report_standard_errors():
    rng = np.random.default_rng(0)
    depth = (np.arange(10) + 0.5) * 0.1
    d, rho = 0.1, 2500.0

    def prof(t, noise):
        v = 2.0 - depth + noise * rng.normal(size=10)
        N = 1e4 * depth
        tau = 0.3 * N + noise * 100 * rng.normal(size=10)
        zero = np.zeros(10)
        return ms.Profile(time=t, step=0, slope=20.0, surface=1.0, base_level=0.0, depth=depth, velocity=v,
                          solid_fraction=np.full(10, 0.8), normal_stress=N, shear_stress=tau,
                          normal_stress_kinetic=zero, shear_stress_kinetic=zero, mass=zero, d=d, rho=rho,
                          **ms.derived_fields(depth, v, N, tau, d=d, rho=rho))

    runs = [ms.time_average([prof(t, 0.02) for t in np.arange(0, 2, 0.1)], 0.5, 1.5) for _ in range(8)]
    assert runs[0].n == 11
    ens = ms.ensemble_average(runs)
    assert ens.n == 8
    # the standard error of the ensemble mean of v ~ 0.05 / sqrt(11 * 8)
    assert np.median(ens.err["velocity"]) == pytest.approx(0.02 / math.sqrt(88), rel=0.5)
    assert np.allclose(ens.velocity, 2.0 - depth, atol=0.03)
    assert np.allclose(ens.shear_rate, 1.0, atol=0.1)  # gdot = -dv/dy
    assert np.allclose(ens.friction, 0.3, atol=0.02)


def _depth_averaged_N(p):
    d = p.d
    return ms.depth_average(p, "normal_stress", top=2 * d, bottom=p.thickness - 2 * d)


def test_time_averaged_profiles_remove_the_breathing_noise_of_the_depth_averaged_normal_stress(prepared, small_scene):
    """The tilted soft layer breathes (depth-averaged N swings by ~20 % over ~0.2 s): the mean of 100 samples
    over each 0.5 s interval scatters much less from interval to interval than one snapshot per interval."""
    sim = chute.from_prepared(prepared.path, small_scene.replace(gravity={"theta": 24.0}))
    sim.run(chute._steps(sim, 1.0))
    pr = ms.SlabProfiler(sim)
    every, n_int = 44, 100  # 100 samples 44 steps apart: 4400 steps = 0.49 s per interval
    snap, avg = [], []
    for _ in range(6):
        for _ in range(n_int):
            sim.run(every, output_every=every)
            pr.accumulate(sim)
        avg.append(pr.flush())
        snap.append(pr.profile())  # the snapshot at the same instant, the interval's end
    assert all(p.n_samples == n_int and p.sample_every == every for p in avg)
    assert all(a.time == s.time and a.step == s.step for a, s in zip(avg, snap))
    n_snap = np.array([_depth_averaged_N(p) for p in snap])
    n_avg = np.array([_depth_averaged_N(p) for p in avg])
    cv_snap, cv_avg = n_snap.std(ddof=1) / n_snap.mean(), n_avg.std(ddof=1) / n_avg.mean()
    assert cv_snap > 0.05  # the breathing is there in snapshots
    assert cv_avg < 0.7 * cv_snap, (cv_snap, cv_avg)
    # the time average still balances the weight of the layer (the breathing averages out)
    assert np.mean(n_avg) == pytest.approx(np.mean(n_snap), rel=0.15)
    with pytest.raises(ValueError, match="accumulate"):
        pr.flush()


def test_a_time_averaged_profile_dates_from_the_mean_time_of_its_samples_not_the_end_of_its_interval(
        prepared, small_scene):
    """A profile averaged over an interval is the field's mean over it: compared with an instantaneous value (the
    theory of Figs. 4-5, a stop time) it belongs half an interval before its stored time (the interval's end). On a
    running simulation, ``Profile.sample_time`` is the mean of the times at which the samples were taken; a snapshot
    keeps its time; and a uniformly decelerating velocity averaged over the interval equals its value then."""
    from warpgran.profiles import sample_mean_time

    sim = chute.from_prepared(prepared.path, small_scene.replace(gravity={"theta": 24.0}))
    sim.run(chute._steps(sim, 0.2))
    pr = ms.SlabProfiler(sim)
    every, n = 20, 5
    times = []
    for _ in range(n):
        sim.run(every, output_every=every)
        pr.accumulate(sim)
        times.append(sim.time)
    avg = pr.flush()
    assert avg.time == pytest.approx(times[-1])
    assert avg.sample_time == pytest.approx(np.mean(times), rel=1e-12)
    assert avg.sample_time < avg.time - 0.4 * (times[-1] - times[0])
    assert pr.profile().sample_time == pr.profile().time  # a snapshot
    # v = v0 - a t, sampled every k steps of dt over the interval ending at t_end: the mean is v(sample time)
    dt, k, m, t_end = 1e-3, 7, 11, 2.0
    ts = t_end - dt * k * np.arange(m)[::-1]
    v0, a = 5.0, 3.0
    t_mid = sample_mean_time(t_end, round(t_end / dt), m, k)
    assert np.mean(v0 - a * ts) == pytest.approx(v0 - a * t_mid, rel=1e-12)
    assert sample_mean_time([1.0, 2.0], [1000, 2000], [-1, 1], [200, 0]).tolist() == [1.0, 2.0]  # unknown, snapshot


def test_one_sample_per_interval_equals_the_snapshot_profiles(prepared, small_scene, tmp_path):
    scene = small_scene.replace(gravity={"theta": 24.0})
    a, b = (chute.from_prepared(prepared.path, scene) for _ in range(2))  # bit-identical runs on the CPU
    n = chute._steps(a, 0.05)
    snap = chute.record(a, 0.15, 0.05)
    one = chute.record(b, 0.15, 0.05, sample_every=n)
    assert len(snap) == len(one) >= 4
    for p, q in zip(snap[1:], one[1:]):
        assert q.n_samples == 1 and q.time == p.time
        for f in ms.FIELDS:
            np.testing.assert_allclose(getattr(q, f), getattr(p, f), rtol=1e-11, atol=1e-9, equal_nan=True)
    with pytest.raises(ValueError, match="divide"):
        chute.record(b, 0.05, 0.05, sample_every=n + 1)
    # the writer's averaging mode: a profile every 3 writes, the count recorded in the file and read back
    w = ms.ProfileWriter(tmp_path / "avg.h5", average=3)
    b.writers.append(w)
    try:
        b.run(7 * 50, output_every=50)
    finally:
        b.writers.remove(w)
        w.close()
    back = ms.load_profiles(tmp_path / "avg.h5")
    assert [p.n_samples for p in back] == [3, 3, 1]  # the last, incomplete interval written at close
    assert [p.sample_every for p in back] == [50, 50, 0]
    assert back[1].step - back[0].step == 150
