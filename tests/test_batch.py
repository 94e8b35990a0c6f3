"""Batched scenes (warpgran.batch): a scene inside a batch is the same scene, bit for bit."""

import numpy as np
import pytest

from warpgran import scene as sc
from warpgran.batch import Batch
from warpgran.simulation import Simulation

SCENE = "warpgran/scenes/chute_small.toml"
SCENE3D = "warpgran/scenes/paper3d_h24_w16.toml"


def _scene(**over):
    base = {"scene": {"precision": "float64", "seed": 1}, "box": {"length": 12.0}, "packing": {"height": 5.0},
            "gravity": {"theta": 22.0, "schedule": "constant"}}
    for k, v in over.items():
        base.setdefault(k, {}).update(v)
    return sc.load(SCENE).replace(**base)


def _alone(scene, steps):
    sim = Simulation(scene, device="cpu")
    sim.run(steps, output_every=steps)
    return sim.numpy()


@pytest.mark.parametrize("precision", ["float64", "mixed"])
def test_scene_in_a_batch_follows_its_trajectory_alone_bit_for_bit(precision):
    a = _scene(scene={"precision": precision, "seed": 3}, gravity={"theta": 25.0})
    b = _scene(scene={"precision": precision, "seed": 4}, packing={"height": 8.0}, gravity={"theta": 18.0})
    steps = 1600  # a whole number of time.check_every (a batch's end is rounded up to one)
    dt = a.dt
    batch = Batch.from_scenes([a, b], device="cpu", durations=[steps * dt, steps * dt], every=[100 * dt] * 2)
    batch.run()
    assert [m.status for m in batch.members] == ["done", "done"]
    x = batch.state.numpy()
    for k, s in enumerate((a, b)):
        ref = _alone(s, steps)
        m = batch.members[k]
        for key in ("position", "velocity", "angular_velocity"):
            np.testing.assert_array_equal(x[key][m.start:m.stop], ref[key], err_msg=f"scene {k} {key}")


@pytest.mark.parametrize("material", ["shared", "per_scene"])
def test_3d_scene_in_a_batch_follows_its_trajectory_alone_bit_for_bit(material):
    """Spheres (scene.dim = 3, periodic in x and z): a few hundred softened grains falling onto the rough base and
    colliding (E = 1e7 Pa, dt = 1.6e-4 s: 1600 steps are 0.25 s, a fall of 3 d), two seeds and slopes, mixed precision
    (the 3D study's), hash grid and cell list."""
    def tiny(**over):
        base = {"scene": {"seed": 1}, "box": {"length": 8.0, "width": 6.0}, "packing": {"height": 3.0},
                "material": {"youngs_modulus": 1.0e7}, "gravity": {"theta": 25.0, "schedule": "constant"}}
        for k, v in over.items():
            base.setdefault(k, {}).update(v)
        return sc.load(SCENE3D).replace(**base)

    a = tiny(scene={"seed": 3})
    b = tiny(scene={"seed": 4}, packing={"height": 4.0}, gravity={"theta": 18.0},
             **({"material": {"friction": 0.3, "damping": 0.5}} if material == "per_scene" else {}))
    steps = 1600  # a whole number of time.check_every (a batch's end is rounded up to one)
    for cell_list in (True, False) if material == "shared" else (True,):
        batch = Batch.from_scenes([a, b], device="cpu", durations=[steps * a.dt] * 2, every=[100 * a.dt] * 2,
                                  cell_list=cell_list)
        batch.run()
        assert [m.status for m in batch.members] == ["done", "done"]
        assert batch.model.features.scene_material == (material == "per_scene")
        x = batch.state.numpy()
        for k, s in enumerate((a, b)):
            sim = Simulation(s, device="cpu")
            sim.solver.cell_list = cell_list
            sim.run(steps, output_every=steps)
            ref = sim.numpy()
            assert np.count_nonzero(sim.contact_pressure()[1]) > 0.3 * sim.model.n  # colliding, not in free fall
            m = batch.members[k]
            for key in ("position", "velocity", "angular_velocity"):
                np.testing.assert_array_equal(x[key][m.start:m.stop], ref[key], err_msg=f"scene {k} {key}")


@pytest.mark.parametrize("sort", [0, 64], ids=["unsorted", "sorted"])
def test_scenes_of_other_friction_damping_stiffness_and_inertia_share_a_batch_each_bit_for_bit_alone(sort):
    """Per-scene material (Features.scene_material): each scene's contact coefficients through its grains' scene
    index, carried through the spatial sorter's permutations; each scene's own grain masses and inertia."""
    from warpgran import measure as ms
    from warpgran.batch import batch_key
    from warpgran.solver import SolverOptions

    a = _scene(scene={"seed": 3}, gravity={"theta": 25.0})
    b = _scene(scene={"seed": 4}, material={"friction": 0.3, "damping": 0.4}, grains={"inertia": "disk"},
               contact={"tangential_stiffness": "mindlin"}, packing={"height": 6.0}, gravity={"theta": 22.0})
    c = _scene(scene={"seed": 5}, material={"friction": 0.8})
    assert batch_key(a) == batch_key(b) == batch_key(c)
    steps = 1600
    opts = SolverOptions(sort_every=sort)
    # still running at the comparison (a finished scene is frozen: its grains' inverse masses are zeroed)
    batch = Batch.from_scenes([a, b, c], device="cpu", durations=[2 * steps * a.dt] * 3, every=[100 * a.dt] * 3,
                              solver_options=opts)
    assert batch.model.features.scene_material
    batch.run(max_steps=steps)
    assert batch.step_count == steps
    x = batch.state.numpy()
    for k, s in enumerate((a, b, c)):
        sim = Simulation(s, device="cpu", solver_options=opts)
        sim.run(steps, output_every=steps)
        ref = sim.numpy()
        assert not sim.model.features.scene_material
        m = batch.members[k]
        for key in ("position", "velocity", "angular_velocity"):
            np.testing.assert_array_equal(x[key][m.start:m.stop], ref[key], err_msg=f"scene {k} {key}")
        # the contact stress of the measurement kernels reads each scene's coefficients too
        alone = ms.SlabProfiler(sim).profile()
        inside = batch.profiler(k).profile(batch.state, time=batch.time, step=batch.step_count, slope=m.slope)
        assert np.nanmax(alone.shear_stress) > 0.0
        for f in ("normal_stress", "shear_stress", "solid_fraction"):
            np.testing.assert_allclose(getattr(inside, f), getattr(alone, f), rtol=1e-12, atol=1e-12, err_msg=f)
    va, vc = batch.members[0].vbar[-1], batch.members[2].vbar[-1]
    assert va > 0.0 and vc != va  # the scenes flow, each by its own friction


def test_a_batch_of_one_material_compiles_no_per_scene_lookup():
    a, b = _scene(scene={"seed": 3}), _scene(scene={"seed": 4}, gravity={"theta": 18.0})
    batch = Batch.from_scenes([a, b], device="cpu", durations=[10 * a.dt] * 2, every=[5 * a.dt] * 2)
    assert not batch.model.features.scene_material and batch.model.scene_coefficients is None


@pytest.mark.parametrize("cell_list", [True, False], ids=["cell_list", "hash_grid"])
def test_two_scenes_of_different_size_and_slope_never_interact(cell_list):
    # the same seed: the two scenes' grains start at the same places, overlapping in space
    a = _scene(gravity={"theta": 30.0})
    b = _scene(packing={"height": 7.0}, gravity={"theta": 0.0})
    batch = Batch.from_scenes([a, b, a], device="cpu", durations=[300 * a.dt] * 3, every=[50 * a.dt] * 3,
                              cell_list=cell_list)
    batch.run()
    idx = batch.model.scene_index_np
    pairs = batch.solver.neighbor_pairs(batch.state)
    assert pairs and all(idx[i] == idx[j] for i, j in pairs)
    x = batch.state.numpy()["position"]
    m0, m2 = batch.members[0], batch.members[2]
    np.testing.assert_array_equal(x[m0.start:m0.stop], x[m2.start:m2.stop])  # copies of one scene stay copies
    v = batch.members
    assert v[0].vbar[-1] > 0.05 and abs(v[1].vbar[-1]) < 1e-3  # the tilted one flows, the flat one does not


def test_a_failing_scene_leaves_the_batch_named_and_the_others_go_on():
    a = _scene()
    bad = _scene(scene={"seed": 2, "name": "too_soft"}, material={"youngs_modulus": 2.0e7})
    batch = Batch.from_scenes([a, bad], device="cpu", durations=[400 * a.dt] * 2, every=[100 * a.dt] * 2,
                              names=["good", "too_soft"])
    # inject a blow-up into the second scene: a grain thrown into its neighbour at an absurd speed
    m = batch.members[1]
    v = batch.state.velocity.numpy()
    v[m.stop - 1] = [0.0, -1.0e6]
    batch.state.velocity.assign(v)
    batch.state.velocity_half.assign(v)
    batch.run()
    assert batch.members[0].status == "done"
    assert batch.members[1].status == "failed" and "too_soft" in batch.members[1].message
    ref = _alone(a, 400)
    np.testing.assert_array_equal(batch.state.numpy()["position"][:batch.members[0].stop], ref["position"])


def test_a_batch_resumed_from_its_checkpoint_is_bit_identical(tmp_path):
    a = _scene(scene={"seed": 5})
    b = _scene(scene={"seed": 6}, packing={"height": 6.0}, gravity={"theta": 20.0})
    kw = dict(device="cpu", durations=[500 * a.dt] * 2, every=[100 * a.dt] * 2, profile_every=1)
    full = Batch.from_scenes([a, b], **kw)
    full.run()
    part = Batch.from_scenes([a, b], **kw)
    part.run(max_steps=250)
    ck = part.write_checkpoint(tmp_path / "b.ckpt.npz")
    again = Batch.from_scenes([a, b], **kw)
    again.restore(ck)
    again.run()
    np.testing.assert_array_equal(again.state.numpy()["position"], full.state.numpy()["position"])
    for m1, m2 in zip(full.members, again.members):
        assert m1.times == m2.times and m1.vbar == m2.vbar
        assert len(m1.profiles) == len(m2.profiles) == m1.end_step // m1.every + 1


def test_a_batch_resumed_from_its_checkpoint_keeps_its_time_averaged_profiles_and_says_they_are_averages(tmp_path):
    """The paper's flow resumed on a card at t = 118.8 s: its summaries said that the profiles of 0-118 s were
    snapshots (n_samples 1, sample_every 0). Their values were averages, but the checkpoint kept only the arrays,
    not how they were sampled."""
    a = _scene(scene={"seed": 5}, time={"check_every": 50})  # 4 samples per profile interval
    kw = dict(device="cpu", durations=[600 * a.dt], every=[200 * a.dt], profile_every=1, average_profiles=True)
    full = Batch.from_scenes([a], **kw)
    full.run()
    part = Batch.from_scenes([a], **kw)
    part.run(max_steps=400)
    ck = part.write_checkpoint(tmp_path / "b.ckpt.npz")
    again = Batch.from_scenes([a], **kw)
    again.restore(ck)
    again.run()
    p_full, p_again = full.members[0].profiles, again.members[0].profiles
    assert len(p_full) == len(p_again) == 4 and {p.n_samples for p in p_full[1:]} == {4}
    for p1, p2 in zip(p_full, p_again):
        assert (p1.n_samples, p1.sample_every, p1.time) == (p2.n_samples, p2.sample_every, p2.time)
        np.testing.assert_array_equal(p1.velocity, p2.velocity)
        np.testing.assert_array_equal(p1.normal_stress, p2.normal_stress)


def test_a_batch_resumed_after_its_layer_dilated_keeps_the_bins_of_its_first_profiles(tmp_path):
    """The paper's 175 s flow stopped on a card with "all input arrays must have the same shape" at its first
    checkpoint after a resume: the continuation's profiler took its bins from the dilated layer it was restored
    to (more bins than the profiles recorded from the layer at rest)."""
    a = _scene(scene={"seed": 5})
    kw = dict(device="cpu", durations=[500 * a.dt], every=[100 * a.dt], profile_every=1)
    part = Batch.from_scenes([a], **kw)
    part.run(max_steps=250)
    bins = part.profiler(0).n_bins
    pos = part.last_good.position.numpy()
    pos[~part.model.fixed_np, 1] += 4.0 * a.diameter  # the layer 4 d higher than at rest: dilated
    part.last_good.position.assign(pos)
    ck = part.write_checkpoint(tmp_path / "b.ckpt.npz")
    fresh = Batch.from_scenes([a], **kw)
    assert fresh.profiler(0).n_bins == bins  # built from the layer at rest: the check below is not vacuous
    again = Batch.from_scenes([a], **kw)
    again.restore(ck)
    assert again.profiler(0).n_bins == bins
    again.run()
    again.write_checkpoint(tmp_path / "c.ckpt.npz")  # stacks the first part's profiles with the continuation's
    depth = {p.depth.shape for p in again.members[0].profiles}
    assert depth == {(bins,)}


def test_run_batch_prepares_runs_and_resumes_study_cases(tmp_path):
    from warpgran.batch import run_batch

    cases = [dict(h=4, d=0.1, theta=t, seed=s, youngs_modulus=2.0e7, precision="mixed", duration=0.3, every=0.05,
                  box_length=12, run_dir=tmp_path / f"r{t}_{s}") for t, s in ((22, 1), (18, 2))]
    rows = run_batch(cases, device="cpu", workdir=tmp_path / "w", wall_limit=0.0)
    assert [r["status"] for r in rows] == ["incomplete", "incomplete"]
    rows = run_batch(cases, device="cpu", workdir=tmp_path / "w")  # continues from its checkpoint
    assert [r["status"] for r in rows] == ["done", "done"]
    for r, c in zip(rows, cases):
        t = np.asarray(r["times"])  # samples on whole multiples of time.check_every steps, ~every apart
        assert t[0] == 0.0 and np.allclose(np.diff(t), t[1]) and abs(t[1] - 0.05) < 200 * r["dt"]
        assert c["duration"] <= t[-1] < c["duration"] + t[1]
        assert (c["run_dir"] / "profiles.h5").exists() and (c["run_dir"] / "vbar.npz").exists()
        assert r["vbar"][-1] > r["vbar"][1] > 0.0  # accelerating down the slope from rest
    assert rows[0]["vbar"][-1] > rows[1]["vbar"][-1]  # steeper is faster


def test_a_run_started_from_another_runs_prepared_files_follows_it_bit_for_bit(tmp_path):
    """What the trade study's paired variants rest on: a run that finds the reference's prepared layers (copied
    files) starts where the reference started, so a variant's difference from it is its knob and chaos, nothing
    of the preparation or of the path (sedimented in the same call, or read back)."""
    import shutil

    from warpgran.batch import run_batch

    def cases(tag):
        return [dict(h=4, d=0.1, theta=22, seed=s, youngs_modulus=2.0e7, precision="float64", duration=0.3,
                     every=0.05, box_length=12, run_dir=tmp_path / tag / f"r{s}") for s in (1, 2)]

    first = run_batch(cases("a"), device="cpu", workdir=tmp_path / "a")  # sediments, writes, reads back, flows
    for s in (1, 2):
        (tmp_path / "b" / f"r{s}").mkdir(parents=True)
        shutil.copy(tmp_path / "a" / f"r{s}" / "prepared.npz", tmp_path / "b" / f"r{s}" / "prepared.npz")
    again = run_batch(cases("b"), device="cpu", workdir=tmp_path / "b")  # finds them: no sedimentation
    assert again[0]["prepare_wall_s"] < first[0]["prepare_wall_s"]
    for r1, r2 in zip(first, again):
        assert r1["vbar"] == r2["vbar"] and r1["times"] == r2["times"] and r1["vbar"][-1] > 0.0


def _refused(batch, path, needle: str) -> str:
    """The one-line CheckpointError of ``batch.restore(path)``: it names the file and says ``needle``."""
    from warpgran.checkpoint import CheckpointError

    with pytest.raises(CheckpointError) as e:
        batch.restore(path)
    msg = str(e.value)
    assert str(path) in msg and "\n" not in msg and needle in msg, msg
    return msg


def test_a_batch_checkpoint_changed_truncated_old_or_of_another_batch_is_refused_in_one_line_naming_it(tmp_path):
    import json

    a, b = _scene(scene={"seed": 5}), _scene(scene={"seed": 6}, gravity={"theta": 20.0})
    kw = dict(device="cpu", durations=[400 * a.dt] * 2, every=[100 * a.dt] * 2, profile_every=1)
    part = Batch.from_scenes([a, b], **kw)
    part.run(max_steps=200)
    ck = part.write_checkpoint(tmp_path / "b.ckpt.npz")
    with np.load(ck) as z:
        members = {k: z[k] for k in z.files}

    def variant(name, drop=(), **change):  # a well-formed npz (valid zip CRCs) with some members changed
        p = tmp_path / name
        np.savez(p, **{k: v for k, v in {**members, **change}.items() if k not in drop})
        return p

    fresh = Batch.from_scenes([a, b], **kw)
    x = members["state_position"].copy()
    x.view(np.uint8).reshape(-1)[11] ^= 0x01  # one bit of one position
    _refused(fresh, variant("bit.npz", state_position=x), "corrupt: the sha256 digest")
    meta = json.loads(str(members["meta"]))
    _refused(fresh, variant("step.npz", meta=json.dumps({**meta, "step": meta["step"] + 100})), "corrupt")
    raw = bytearray(ck.read_bytes())
    raw[len(raw) // 2] ^= 0xFF  # a changed byte in the file itself: zip's CRC or the digest
    (tmp_path / "raw.npz").write_bytes(bytes(raw))
    _refused(fresh, tmp_path / "raw.npz", "delete it to restart that batch")
    (tmp_path / "cut.npz").write_bytes(ck.read_bytes()[: len(raw) // 2])
    _refused(fresh, tmp_path / "cut.npz", "unreadable")
    old = variant("old.npz", drop=("sha256",), meta=json.dumps({**meta, "format": "warpgran-batch-checkpoint/1"}))
    msg = _refused(fresh, old, "without an integrity digest")
    assert "delete it to restart that batch" in msg
    _refused(Batch.from_scenes([a, _scene(scene={"seed": 7})], **kw), ck, "another batch")  # another seed
    _refused(Batch.from_scenes([a, b], names=["x", "y"], **kw), ck, "another batch")  # other names
    _refused(Batch.from_scenes([b, a], **kw), ck, "another batch")  # another order
    fresh.restore(ck)  # after every refusal, the intact file continues the batch
    np.testing.assert_array_equal(fresh.state.numpy()["position"], part.last_good.numpy()["position"])
    assert fresh.step_count == part.step_count


def test_run_batch_refuses_a_damaged_batch_checkpoint_or_prepared_file_naming_it(tmp_path):
    from warpgran.batch import run_batch
    from warpgran.checkpoint import CheckpointError

    cases = [dict(h=4, d=0.1, theta=22, seed=1, youngs_modulus=2.0e7, precision="mixed", duration=0.3, every=0.05,
                  box_length=12, run_dir=tmp_path / "r")]
    rows = run_batch(cases, device="cpu", workdir=tmp_path / "w", wall_limit=0.0)
    assert rows[0]["status"] == "incomplete"
    ck, prep = tmp_path / "w" / "batch.ckpt.npz", tmp_path / "r" / "prepared.npz"
    good_ck, good_prep = ck.read_bytes(), prep.read_bytes()
    with np.load(prep) as z:  # the prepared file of a study carries its digest too
        assert "sha256" in z.files
    ck.write_bytes(good_ck[:-100])
    with pytest.raises(CheckpointError, match=f"batch checkpoint {ck} is unreadable.*delete it"):
        run_batch(cases, device="cpu", workdir=tmp_path / "w")
    ck.write_bytes(good_ck)
    with np.load(prep) as z:
        m = {k: z[k] for k in z.files}
    m["radius"] = m["radius"] * (1 + 1e-12)
    np.savez_compressed(prep, **m)
    with pytest.raises(CheckpointError, match=f"{prep} is corrupt.*delete it: a rerun prepares that batch again"):
        run_batch(cases, device="cpu", workdir=tmp_path / "w")
    prep.write_bytes(good_prep)
    assert run_batch(cases, device="cpu", workdir=tmp_path / "w")[0]["status"] == "done"


def test_time_averaged_batch_profiles_average_the_chunks_of_each_interval():
    a = _scene(gravity={"theta": 25.0})
    kw = dict(device="cpu", durations=[800 * a.dt], every=[400 * a.dt], profile_every=1)
    snap = Batch.from_scenes([a], **kw)
    snap.run()
    avg = Batch.from_scenes([a], average_profiles=True, **kw)
    avg.run()
    np.testing.assert_array_equal(avg.state.numpy()["position"], snap.state.numpy()["position"])
    ps, pa = snap.members[0].profiles, avg.members[0].profiles
    assert len(ps) == len(pa) == 3
    assert pa[1].n_samples == 2 and pa[2].n_samples == 2  # two chunks of 200 steps per 400-step interval
    # the averaged mass profile lies between those of the two sampled instants (bins fixed over an interval)
    assert np.nansum(pa[2].mass) == pytest.approx(np.nansum(ps[2].mass), rel=0.05)


def test_a_batch_asked_for_averaged_profiles_of_no_member_runs_and_records_none():
    a = _scene(gravity={"theta": 25.0})
    b = Batch.from_scenes([a], device="cpu", durations=[400 * a.dt], every=[200 * a.dt], profile_every=0,
                          average_profiles=True)
    b.run()
    assert b.members[0].status == "done" and b.members[0].profiles == [] and len(b.members[0].vbar) == 3


def test_prepare_batch_that_runs_out_of_time_says_which_phase_failed_and_the_fix():
    """Its message once printed K = [0. 0. 0.] > 1e-06: the drag had converged, the relaxation after it had not."""
    from warpgran.batch import prepare_batch

    a = _scene(scene={"seed": 7})
    with pytest.raises(RuntimeError) as e:
        prepare_batch([a], device="cpu", max_time=20 * a.dt)
    msg = str(e.value)
    assert "with the drag on" in msg and "raise max_time" in msg and "\n" not in msg, msg


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_setting_one_scenes_slope_changes_its_rows_alone_to_the_gravity_vector_rounded_as_numpy_rounds(dtype):
    """Control.set_scene_gravity fills the rows on the device (no host round trip per chunk of a ramp): scene 1's
    rows become (g sin theta, -g cos theta) in the array's precision, bit for bit as numpy casts them; the rows of
    scenes 0 and 2 keep their slope. set_gravity fills every row the same way."""
    import warp as wp

    from warpgran.model import Control, gravity_vector

    vec = {"float32": wp.vec2f, "float64": wp.vec2d}[dtype]
    start = (0, 3, 7, 10)
    g0 = np.repeat(gravity_vector(9.81, 17.0, 2)[None, :], 10, axis=0).astype(dtype)
    c = Control(gravity=wp.array(g0, dtype=vec, device="cpu"), scene_start=start)
    c.set_scene_gravity(1, 9.81, 14.123456789, 2)
    got = c.gravity.numpy()
    want = g0.copy()
    want[3:7] = gravity_vector(9.81, 14.123456789, 2).astype(dtype)[None, :]
    assert got.dtype == np.dtype(dtype) and np.array_equal(got, want)
    assert not np.array_equal(got[3], g0[3])
    c.set_gravity(9.81, 20.5, 2)  # every row (a single scene's ramp), also filled on the device
    assert np.array_equal(c.gravity.numpy(), np.repeat(gravity_vector(9.81, 20.5, 2).astype(dtype)[None, :], 10, 0))


def test_copies_of_one_layer_are_sedimented_once_and_get_the_arrays_they_would_get_in_the_batch(monkeypatch):
    """prepare_batch([a, b, a tilted later]) sediments a and b only: the third scene differs from a in its slope
    schedule alone (what follows the preparation), and its prepared arrays are a's, bit for bit, as in the batch
    of the two distinct layers; a different seed is not merged."""
    from warpgran.batch import prepare_batch

    a = _scene(scene={"seed": 3})
    b = _scene(scene={"seed": 4}, gravity={"theta": 17.0})
    a_tilt = a.replace(gravity={"theta": 14.0, "schedule": "ramp", "theta_end": 20.0, "ramp_rate": 0.2})
    sizes, made = [], Batch.from_scenes.__func__
    monkeypatch.setattr(Batch, "from_scenes", classmethod(lambda cls, sc_, **kw: sizes.append(len(sc_))
                                                          or made(cls, sc_, **kw)))
    three = prepare_batch([a, b, a_tilt], device="cpu")
    assert sizes == [2]  # one batch of the two distinct layers
    two = prepare_batch([a, b], device="cpu")
    for key in ("position", "velocity", "angular_velocity", "nbr_count", "nbr_index", "nbr_hist"):
        np.testing.assert_array_equal(three[0][key], two[0][key])
        np.testing.assert_array_equal(three[1][key], two[1][key])
        np.testing.assert_array_equal(three[2][key], two[0][key])
    assert three[2]["sediment_time"] == two[0]["sediment_time"] and three[2] is not three[0]
    assert not np.array_equal(three[1]["position"], three[0]["position"])


def test_profiles_sampled_for_all_scenes_in_one_launch_equal_each_scenes_own_profiler_bit_for_bit(device):
    """``measure.ProfilerGroup`` (one launch per kernel for every scene of a batch) against each member's own
    ``SlabProfiler.accumulate``/``flush`` (a launch over the whole batch per member): three scenes of other heights
    and slopes, an interval of three samples, then one in which scene 1 is not sampled (as a finished scene is not)
    and must keep its rows untouched while the others go on. On a GPU, where float atomic adds run in no fixed
    order, to round-off (and the group's sample is then a replayed CUDA graph: ``warpgran.graphs``)."""
    from warpgran import measure as ms

    exact = device == "cpu"

    def equal(p, q, msg):
        if exact:
            np.testing.assert_array_equal(p, q, err_msg=msg)
        else:
            np.testing.assert_allclose(p, q, rtol=1e-9, atol=1e-9 * np.nanmax(np.abs(q)), err_msg=msg)

    a = _scene(scene={"seed": 3}, gravity={"theta": 25.0})
    b = _scene(scene={"seed": 4}, packing={"height": 8.0}, gravity={"theta": 18.0})
    c = _scene(scene={"seed": 5}, packing={"height": 3.0}, gravity={"theta": 30.0})
    dt = a.dt
    batch = Batch.from_scenes([a, b, c], device=device, durations=[1e6 * dt] * 3, every=[1e5 * dt] * 3)
    batch.run(max_steps=600)
    own = [batch.profiler(k) for k in range(3)]
    group = ms.ProfilerGroup(own)
    assert list(group.row0) == [0, own[0].n_bins, own[0].n_bins + own[1].n_bins]

    def sample(groups):
        group.accumulate(batch.state, step=batch.step_count, groups=groups)
        for k in groups:
            own[k].accumulate(state=batch.state, step=batch.step_count)
        batch.run(max_steps=200)

    def same(k):
        kw = dict(time=batch.time, step=batch.step_count, slope=batch.members[k].slope)
        p, q = group.flush(k, **kw), own[k].flush(**kw)
        assert (p.n_samples, p.sample_every) == (q.n_samples, q.sample_every)
        equal(p.surface, q.surface, f"scene {k} surface")
        for f in ("velocity", "solid_fraction", "normal_stress", "shear_stress", "normal_stress_kinetic", "mass"):
            equal(getattr(p, f), getattr(q, f), f"scene {k} {f}")
        return p

    for _ in range(3):
        sample([0, 1, 2])
    assert [same(k).n_samples for k in range(3)] == [3, 3, 3]
    for _ in range(2):
        sample([0, 2])
    sample([0, 1, 2])
    assert [same(k).n_samples for k in range(3)] == [3, 1, 3]
    with pytest.raises(ValueError, match="measures grains of another profiler"):
        ms.ProfilerGroup([own[0], own[0]])


def test_the_last_good_copy_replayed_as_a_graph_copies_each_calls_values_not_those_of_its_capture(device):
    """``graphs.state_copy`` (the copy a failed chunk restarts from, after every chunk of a Batch or Simulation):
    on a GPU one CUDA graph captured on the first call; each replay must copy the state as it is then."""
    from warpgran.build import build
    from warpgran.graphs import state_copy

    _, st = build(_scene(), device=device)
    good = st.clone()
    save = state_copy(good, st, device=device)
    x0 = st.position.numpy().copy()  # on the CPU numpy() is a view of the array
    for k in range(3):
        st.position.assign(x0 + 0.25 * k)
        st.step.assign(np.array([17 * k], dtype=st.step.numpy().dtype))
        save()
        np.testing.assert_array_equal(good.position.numpy(), x0 + 0.25 * k)
        assert int(good.step.numpy()[0]) == 17 * k
    assert save.replays == (3 if device.startswith("cuda") else 0)
