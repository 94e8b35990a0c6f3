"""The spatial sorter (``warpgran.sorter``, ``SolverOptions(sort_every=...)``): grains in cell order inside a step,
contacts and shear springs carried through the permutation, every output in the original grain order, resumed runs
bit-identical, nothing changed with sorting off (tests/test_golden.py holds the bits of the unsorted engine).

Tolerance. A sort changes the order of each grain's sum of contact forces (its row is sorted by slot) and which
grain of a pair is "a" in the canonical evaluation, so the first step after a sort differs from the unsorted one in
the last bit of some forces (~1e-16 relative); a dense flow then amplifies that round-off by about e every ~300
steps (the chaos of a granular flow, not an error of the sort). Observed on the CPU in float64 after 4000 steps
(sort_every = 300): the demo chute (2D, 531 grains, 20 deg, up to 3 m/s) max |dx| = 5.4e-11 d, max |dv| = 4.8e-10
sqrt(g d); the small 3D chute of benchmarks/golden.py (139 spheres, 24 deg) 9.7e-12 d and 1.0e-10 sqrt(g d); both
exactly 0 until the grains first touch. The tests assert 1e-8 of d and of sqrt(g d) (20x to 1000x margin); a lost
or mis-turned shear spring shows at once far above it (with the 3D history not turned, the 3D flow test fails).
Sorts fall on fixed steps (every sort_every from the first), so sorted runs are bit-identical among themselves
however they are split (chunks, launches, segments, a checkpoint and resume).
"""

import argparse
import re
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from warpgran import scene as sc
from warpgran.checkpoint import CheckpointWriter, resume
from warpgran.simulation import Simulation, SimulationError
from warpgran.solver import SolverOptions
from warpgran.sorter import Sorter

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "warpgran" / "scenes" / "demo.toml"
TOL = 1e-8  # of d (positions) and of sqrt(g d) (velocities), see the module docstring


def _demo(**over):
    return sc.load(DEMO).replace(scene={"precision": "float64"}, **over)


def _scene3d():
    return sc.load(ROOT / "warpgran" / "scenes" / "paper3d_h24_w16.toml").replace(
        scene={"seed": 2, "precision": "float64"}, box={"length": 6.0, "width": 5.0}, packing={"height": 3.0},
        material={"youngs_modulus": 1.0e7}, gravity={"theta": 24.0, "schedule": "constant"})


def _host(sim) -> dict:
    return {k: v.copy() for k, v in sim.numpy().items()}


def _max_diffs(scene, a: dict, b: dict) -> tuple[float, float]:
    d = scene.diameter
    vs = np.sqrt(scene.gravity.g * d)
    dx = np.abs(a["position"] - b["position"]).max() / d
    dv = np.abs(a["velocity"] - b["velocity"]).max() / vs
    return float(dx), float(dv)


def _moved(sim) -> float:
    """Fraction of the grains whose slot inside a step is not their id."""
    order = sim.solver.sorter.order_numpy()
    return float(np.mean(order != np.arange(len(order))))


@pytest.mark.parametrize("dim, steps", [(2, 4000), (3, 4000)])
def test_sorted_flow_agrees_with_the_unsorted_one_to_round_off(dim, steps, device):
    scene = _demo() if dim == 2 else _scene3d()
    plain = Simulation(scene, device=device, keep_last_good=False)
    srt = Simulation(scene, device=device, keep_last_good=False, solver_options=SolverOptions(sort_every=300))
    for _ in range(steps // 400):
        plain.run(400, output_every=400)
        srt.run(400, output_every=400)
    a, b = _host(plain), _host(srt)
    assert srt.solver.sorter.sorts >= steps // 400  # sorted all along, into a new order
    assert _moved(srt) > 0.3
    assert np.abs(a["velocity"]).max() > 0.5 * np.sqrt(scene.gravity.g * scene.diameter)  # it flows
    dx, dv = _max_diffs(scene, a, b)
    assert dx < TOL and dv < TOL, (dx, dv)


def _contact_rows(state) -> dict:
    """{(i, j): history} of every listed pair (i's row, partner j), in the state's own slots."""
    cnt, idx, hist = state.nbr_count.numpy(), state.nbr_index.numpy(), state.nbr_hist.numpy()
    return {(i, int(idx[k, i])): hist[k, i].copy() for i in range(len(cnt)) for k in range(cnt[i])}


@pytest.mark.parametrize("dim, precision", [(2, "float64"), (3, "float64"), (2, "float32"), (3, "mixed")])
def test_a_sort_carries_every_contact_and_its_shear_spring(dim, precision, device):
    scene = (_demo() if dim == 2 else _scene3d()).replace(scene={"precision": precision})
    sim = Simulation(scene, device=device, keep_last_good=False)
    sim.run(1600 if dim == 2 else 1200, output_every=400)
    st, sol = sim.state, sim.solver
    before = {k: v.numpy().copy() for k, v in vars(st).items()}
    radius0 = sim.model.radius.numpy().copy()
    rows0 = _contact_rows(st)
    springs = [h for h in rows0.values() if np.any(h != 0)]
    assert len(springs) > max(20, 0.2 * len(rows0))  # many loaded shear springs
    sorter = Sorter(sim.model, sol.neighbors, sol.status, every=1)
    sorter.sort(st, sim.control)  # the arrays now in the sorted order (as inside a step)
    order = sorter.order_numpy()
    inv = np.argsort(order)
    assert np.mean(order != np.arange(len(order))) > 0.3
    np.testing.assert_array_equal(st.position.numpy(), before["position"][order])
    for k in ("position_lo", "velocity_half", "angular_velocity", "force"):
        np.testing.assert_array_equal(getattr(st, k).numpy(), before[k][order], err_msg=k)
    np.testing.assert_array_equal(sim.model.radius.numpy(), radius0[order])
    idx, cnt = st.nbr_index.numpy(), st.nbr_count.numpy()
    for s in range(len(cnt)):
        assert np.all(np.diff(idx[: cnt[s], s]) > 0)  # rows sorted by partner (the rebuild's merge walk)
    rows = _contact_rows(st)
    assert len(rows) == len(rows0)
    for (i, j), h in rows0.items():
        h_new = rows[(int(inv[i]), int(inv[j]))]
        turned = (i < j) != (inv[i] < inv[j])  # the pair's lower index changed: its "a" grain
        # the spring kept in the orientation of the lower index: the 3D vector turns with it, the 2D scalar
        # (along t = z x n, n and the relative velocity both turn) does not
        np.testing.assert_array_equal(h_new, -h if (turned and dim == 3) else h)
    sorter.leave(st, sim.control)  # back into the grain order: every bit as before
    for k in ("position", "position_lo", "velocity", "angular_velocity", "force", "torque", "velocity_half",
              "angular_velocity_half", "x_build", "nbr_count"):
        np.testing.assert_array_equal(getattr(st, k).numpy(), before[k], err_msg=k)
    assert _contact_rows(st).keys() == rows0.keys()
    for key, h in _contact_rows(st).items():
        np.testing.assert_array_equal(h, rows0[key])
    np.testing.assert_array_equal(sim.model.radius.numpy(), radius0)


def test_the_forces_after_a_sort_are_those_of_the_unsorted_step():
    """One step after a sort: the same contact forces (shear springs included) to the last bits of a sum."""
    scene = _demo()
    a = Simulation(scene, keep_last_good=False)
    a.run(1600, output_every=400)
    hist = a.state.nbr_hist.numpy()
    assert np.count_nonzero(hist) > 100
    b = Simulation(scene, model=a.model, state=a.state.clone(), initialize=False, keep_last_good=False,
                   solver_options=SolverOptions(sort_every=1))
    a.run(1, output_every=1)
    b.run(1, output_every=1)
    assert b.solver.sorter.sorts == 1 and _moved(b) > 0.3
    fa, fb = a.state.force.numpy(), b.state.force.numpy()
    scale = np.abs(fa).max()
    assert np.abs(fa - fb).max() < 1e-13 * scale
    ra, rb = _contact_rows(a.state), _contact_rows(b.state)  # the listed slots (the sorter zeroes unused ones)
    assert ra.keys() == rb.keys()
    assert max(float(np.abs(ra[k] - rb[k]).max()) for k in ra) < 1e-13 * np.abs(hist).max()


def test_outputs_are_in_the_original_grain_order(tmp_path):
    """The run file's grain k is grain k with and without sorting (frames, contacts' pressure, checkpoints)."""
    from warpgran.io import H5Writer

    scene = _demo()
    out = {}
    for se in (0, 250):
        sim = Simulation(scene, solver_options=SolverOptions(sort_every=se))
        w = H5Writer(tmp_path / f"run{se}.h5", sim)
        sim.writers.append(w)
        ck = CheckpointWriter(tmp_path / f"run{se}.ckpt.h5", every_steps=2000)
        sim.writers.append(ck)
        sim.run(2000, output_every=500)
        w.close("complete")
        out[se] = sim
    assert _moved(out[250]) > 0.3
    with h5py.File(tmp_path / "run0.h5") as f0, h5py.File(tmp_path / "run250.h5") as f1:
        assert f0["frames/step"][()].tolist() == f1["frames/step"][()].tolist() == [500, 1000, 1500, 2000]
        for key in ("position", "velocity", "angular_velocity"):
            a, b = f0["frames"][key][()], f1["frames"][key][()]
            scale = scene.diameter if key == "position" else np.sqrt(scene.gravity.g * scene.diameter)
            assert np.abs(a - b).max() < TOL * scale * (1 if key != "angular_velocity" else 1 / scene.diameter), key
        np.testing.assert_array_equal(f0["frames/coordination"][()], f1["frames/coordination"][()])
        p0, p1 = f0["frames/contact_pressure"][()], f1["frames/contact_pressure"][()]
        assert np.abs(p0 - p1).max() < 1e-6 * np.abs(p0).max()
    with h5py.File(tmp_path / "run0.ckpt.h5") as f0, h5py.File(tmp_path / "run250.ckpt.h5") as f1:
        assert np.abs(f0["state/position"][()] - f1["state/position"][()]).max() < TOL * scene.diameter
        np.testing.assert_array_equal(f0["state/nbr_count"][()], f1["state/nbr_count"][()])
        assert "solver/sort_order" in f1 and "solver/sort_order" not in f0


def test_resume_with_sorting_is_bit_identical_to_the_uninterrupted_sorted_run(tmp_path, device):
    scene = _demo()
    opts = SolverOptions(sort_every=700)  # sorts fall inside chunks, not on their boundaries
    ref = Simulation(scene, device=device, solver_options=opts)
    ref.writers.append(CheckpointWriter(tmp_path / "ref.ckpt.h5", every_steps=1500))
    ref.run(1500, output_every=500)
    shutil.copy(tmp_path / "ref.ckpt.h5", tmp_path / "mid.ckpt.h5")
    ref.run(1500, output_every=500)
    with h5py.File(tmp_path / "mid.ckpt.h5") as f:
        assert int(f.attrs["step"]) == 1500
        since = int(f.attrs["solver_sort_since"])
        assert 0 < since < 700
        assert np.mean(f["solver/sort_order"][()] != np.arange(ref.model.n)) > 0.3
    sim = resume(tmp_path / "mid.ckpt.h5", device=device, solver_options=opts)
    assert sim.solver.sorter.since == since and not sim.solver.sorter.identity
    sim.run(1500, output_every=500)
    assert sim.step_count == ref.step_count == 3000
    assert sim.solver.sorter.sorts >= 2
    for k, v in vars(ref.state).items():
        np.testing.assert_array_equal(getattr(sim.state, k).numpy(), v.numpy(), err_msg=k)


def test_a_sorted_run_is_bit_identical_to_itself_split_differently():
    """Sorts fall every sort_every steps exactly, whatever the chunks, launches and segments: on the CPU (where
    segment lengths change no bit) a sorted run split otherwise has the same bits."""
    opts = dict(sort_every=300)
    a = Simulation(_demo(), keep_last_good=False, solver_options=SolverOptions(**opts))
    b = Simulation(_demo(time={"check_every": 70}), keep_last_good=False,
                   solver_options=SolverOptions(**opts, launch_steps=32, max_segment=64))
    a.run(2000, output_every=500)
    b.run(2000, output_every=130)
    assert a.solver.sorter.sorts == b.solver.sorter.sorts == 7  # steps 0, 300, ..., 1800
    for k in ("position", "velocity", "angular_velocity", "force", "torque"):  # (the lists depend on the rebuilds)
        np.testing.assert_array_equal(getattr(a.state, k).numpy(), getattr(b.state, k).numpy(), err_msg=k)


def test_a_failure_names_the_original_grains(device):
    """The status's grain indices come back in the original order (an overlap: both grains of the pair)."""
    scene = _demo()
    sim = Simulation(scene, device=device, solver_options=SolverOptions(sort_every=100))
    sim.run(600, output_every=600)
    inv = sim.solver.sorter.inverse.numpy()
    mobile = np.flatnonzero((inv != np.arange(len(inv))) & ~sim.model.fixed_np)  # their slots are not their ids
    g, p = int(mobile[0]), int(mobile[-1])
    x = sim.state.position.numpy()
    x[p] = x[g] + np.array([0.01 * scene.diameter, 0.0])  # p almost on top of g
    sim.state.position.assign(x)
    sim.solver.step(sim.state, sim.control, 1)
    with pytest.raises(SimulationError, match="overlap") as e:
        sim.solver.check(sim.state)
    i, j = (int(v) for v in re.search(r"grain (\d+) at x = .* with grain (\d+)", str(e.value)).groups())
    # (on a GPU the two threads of the pair may interleave their writes of the status: either grain, twice)
    assert {i, j} <= {g, p} and (device != "cpu" or {i, j} == {g, p}), str(e.value)


def test_a_batch_sorts_each_scene_within_its_own_block():
    from warpgran.batch import Batch

    base = {"scene": {"seed": 3, "precision": "float64"}, "box": {"length": 12.0}, "packing": {"height": 5.0},
            "material": {"youngs_modulus": 1.0e7}, "gravity": {"theta": 26.0, "schedule": "constant"}}
    a = sc.load(ROOT / "warpgran" / "scenes" / "chute_small.toml").replace(**base)
    b = a.replace(scene={"seed": 4}, packing={"height": 4.0}, gravity={"theta": 18.0})
    runs = {}
    for se in (0, 200):
        bt = Batch.from_scenes([a, b], durations=[1600 * a.dt] * 2, every=[100 * a.dt] * 2,
                               solver_options=SolverOptions(sort_every=se))
        bt.run()
        runs[se] = bt
    plain, srt = runs[0], runs[200]
    order = srt.solver.sort_order()
    assert np.mean(order != np.arange(len(order))) > 0.3
    for m in srt.members:  # each scene's slots hold its own grains
        assert sorted(order[m.start:m.stop]) == list(range(m.start, m.stop))
    for mp, ms in zip(plain.members, srt.members):
        assert mp.status == ms.status == "done"
        assert np.abs(np.array(mp.vbar) - np.array(ms.vbar)).max() < TOL * np.sqrt(a.gravity.g * a.diameter)
    assert np.abs(plain.state.position.numpy() - srt.state.position.numpy()).max() < TOL * a.diameter


def test_a_sorted_batch_resumed_from_its_checkpoint_is_bit_identical(tmp_path):
    from warpgran.batch import Batch

    a = sc.load(ROOT / "warpgran" / "scenes" / "chute_small.toml").replace(
        scene={"seed": 5, "precision": "float64"}, box={"length": 12.0}, packing={"height": 5.0},
        material={"youngs_modulus": 1.0e7}, gravity={"theta": 24.0, "schedule": "constant"})
    b = a.replace(scene={"seed": 6}, packing={"height": 6.0}, gravity={"theta": 20.0})
    kw = dict(durations=[2000 * a.dt] * 2, every=[100 * a.dt] * 2, solver_options=SolverOptions(sort_every=150))
    full = Batch.from_scenes([a, b], **kw)
    full.run()
    part = Batch.from_scenes([a, b], **kw)
    part.run(max_steps=1000)  # the grains in contact since ~400 steps
    ck = part.write_checkpoint(tmp_path / "b.ckpt.npz")
    with np.load(ck) as z:
        assert np.mean(z["sort_order"] != np.arange(len(z["sort_order"]))) > 0.3
    again = Batch.from_scenes([a, b], **kw)
    again.restore(ck)
    again.run()
    for k, v in vars(full.state).items():
        np.testing.assert_array_equal(getattr(again.state, k).numpy(), v.numpy(), err_msg=k)
    for m1, m2 in zip(full.members, again.members):
        assert m1.times == m2.times and m1.vbar == m2.vbar


def test_sorting_is_off_by_default_and_its_options_are_checked():
    assert SolverOptions().sort_every == 0
    sim = Simulation(_demo(), keep_last_good=False)
    assert sim.solver.sorter is None and sim.solver.options.sort_every == 0
    with pytest.raises(ValueError, match="sort_every"):
        SolverOptions(sort_every=-1)
    with pytest.raises(ValueError, match="sort_key"):
        SolverOptions(sort_every=10, sort_key="hilbert")
    with pytest.raises(ValueError, match="sort_every"):
        sim.solver.sort_every = 2.5
    sim.solver.sort_every = 50
    assert sim.solver.options.sort_every == 50 and sim.solver.options.sort_key == "morton"
    sim.solver.sort_every = 0
    assert sim.solver.sorter is None
    # one check for every entry point, each error naming its own key
    from warpgran.cli_common import solver_options
    from warpgran.sorter import Sorter
    with pytest.raises(ValueError, match="--sort-every"):
        solver_options(argparse.Namespace(sort_every=-3), environ={})
    with pytest.raises(ValueError, match=r"Sorter\(every=\) = 0"):
        Sorter(sim.model, sim.solver.neighbors, sim.solver.status, every=0)


def test_cell_and_morton_keys_order_the_grains_by_cell():
    scene = _demo()
    for key in ("cell", "morton"):
        sim = Simulation(scene, keep_last_good=False, solver_options=SolverOptions(sort_every=1, sort_key=key))
        sim.run(1, output_every=1)
        sol = sim.solver
        order = sol.sorter.order_numpy()
        x = sim.numpy()["position"][order]  # positions in the sorted slots at the sort (one step ago: same cells
        # but for grains that crossed a cell edge in that step)
        nb = sol.neighbors
        nx, ny, _ = nb.grid_dims
        cx = np.mod(np.floor(x[:, 0] / nb.cell).astype(int), nx)
        cy = np.clip(np.floor(x[:, 1] / nb.cell).astype(int), 0, ny - 1)
        if key == "cell":
            c = cy * nx + cx
        else:
            bits = int(np.ceil(np.log2(max(nx, ny))))
            c = np.zeros(len(x), dtype=np.int64)
            for b in range(bits):
                c |= ((cx >> b) & 1).astype(np.int64) << (2 * b)
                c |= ((cy >> b) & 1).astype(np.int64) << (2 * b + 1)
        assert np.mean(np.diff(c) >= 0) > 0.97, key
