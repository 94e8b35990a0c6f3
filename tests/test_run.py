"""Runs, output files and failures."""

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from warpgran import scene as sc
from warpgran import verify
from warpgran.build import from_grains
from warpgran.io import H5Writer, read_frames
from warpgran.simulation import Simulation
from warpgran.solver import SCHEMES, SimulationError, SolverOptions

DEMO = Path(__file__).resolve().parents[1] / "warpgran" / "scenes" / "demo.toml"


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "warpgran.cli", *map(str, args)], capture_output=True, text=True)


def test_run_writes_documented_hdf5_layout_and_refuses_to_overwrite(tmp_path):
    out = tmp_path / "run.h5"
    r = _cli("run", DEMO, "--steps", "300", "--out", out, "--quiet")
    assert r.returncode == 0, r.stderr
    d = read_frames(out)
    assert d["status"] == "complete"
    n = len(d["radius"])
    assert d["position"].shape[1:] == (n, 2) and d["angular_velocity"].shape[1:] == (n,)
    assert d["time"][-1] == pytest.approx(300 * sc.load(DEMO).dt)
    assert np.all(np.isfinite(d["position"])) and np.all(np.isfinite(d["contact_pressure"]))
    with h5py.File(out) as f:
        assert f["frames/position"].attrs["unit"] == "m"
        assert sc.from_dict(__import__("json").loads(f.attrs["scene"])) == sc.load(DEMO)
    r = _cli("run", DEMO, "--steps", "10", "--out", out)
    assert r.returncode == 2 and "exists" in r.stderr
    r = _cli("run", DEMO, "--steps", "10", "--out", out, "--force", "--quiet")
    assert r.returncode == 0, r.stderr


def test_blow_up_stops_within_check_interval_and_keeps_last_good_state(tmp_path):
    R = 0.01
    scene = verify.impact_scene(verify.GLASS, radius=R, dt=1e-7, precision="float32").replace(
        time={"check_every": 50})
    # two grains meeting at 2 km/s: the overlap passes the safety limit within one collision
    model, state = from_grains(scene, position=[[0, 0, 0], [2 * R + 1e-3, 0, 0]], radius=[R, R],
                               velocity=[[1000.0, 0, 0], [-1000.0, 0, 0]])
    sim = Simulation(scene, model=model, state=state)
    w = H5Writer(tmp_path / "blow.h5", sim)
    sim.writers.append(w)
    with pytest.raises(SimulationError) as e:
        sim.run(100000, output_every=50)
    w.close("failed")
    msg = str(e.value)
    assert "overlap" in msg and "step" in msg and "time step" in msg
    # stopped within one check interval of the first bad step (contact at ~5 steps, limit soon after)
    assert sim.step_count <= 200
    d = read_frames(tmp_path / "blow.h5")
    assert d["status"] == "failed" and "overlap" in d["message"]
    assert np.all(np.isfinite(d["position"]))
    with h5py.File(tmp_path / "blow.lastgood.h5") as f:
        assert np.all(np.isfinite(f["position"][()]))


def test_neighbor_overflow_fails_loudly():
    scene = sc.from_dict({"grains": {"diameter": 1.0}, "material": {"youngs_modulus": 1e7},
                          "base": {"enabled": False}, "packing": {"height": 0.0}, "gravity": {"g": 0.0},
                          "neighbors": {"max_neighbors": 2}, "box": {"length": 10.0}})
    x = np.array([[5.0, 5.0], [5.9, 5.0], [4.1, 5.0], [5.0, 5.9], [5.0, 4.1]])
    model, state = from_grains(scene, position=x, radius=np.full(5, 0.5))
    with pytest.raises(SimulationError, match="max_neighbors"):
        Simulation(scene, model=model, state=state)


def test_run_by_simulated_time_reaches_that_time_and_device_errors(tmp_path):
    out = tmp_path / "t.h5"
    r = _cli("run", DEMO, "--time", "0.001", "--out", out, "--quiet")
    assert r.returncode == 0, r.stderr
    d = read_frames(out)
    dt = sc.load(DEMO).dt
    assert abs(float(d["time"][-1]) - 0.001) <= 0.5 * dt  # the nearest whole step
    assert int(d["step"][-1]) == round(0.001 / dt) and float(d["time"][-1]) == pytest.approx(d["step"][-1] * dt)
    r = _cli("run", DEMO, "--device", "cuda:7", "--steps", "1")
    assert r.returncode == 2 and "cuda:7" in r.stderr


def test_chunked_neighbour_updates_never_miss_a_contact_and_change_no_bit():
    """Two grains closing from beyond the list cutoff within one chunk still collide, and the trajectory
    equals the step-by-step one (rebuilt whenever needed) bit for bit. The gap (0.5 R) is wider than the skin
    (0.4 R); at 10 m/s the grains touch after 500 steps of 1 us and the glass contact lasts ~40 us (~40 steps):
    one chunk of 800 steps spans the approach, the impact and the rebound."""
    R = 0.01
    scene = verify.impact_scene(verify.GLASS, radius=R, dt=1e-6).replace(time={"check_every": 5000})
    out = []
    for chunk in (800, 1):
        model, state = from_grains(scene, position=[[0, 0, 0], [2 * R + 0.5 * R, 0, 0]], radius=[R, R],
                                   velocity=[[5.0, 0, 0], [-5.0, 0, 0]])
        sim = Simulation(scene, model=model, state=state, keep_last_good=False)
        assert 2 * R + sim.model.skin < 2.5 * R  # the pair starts outside the list cutoff
        sim.solver.segment = sim.solver.max_segment = chunk
        sim.run(800, output_every=800)
        v = sim.numpy()["velocity"]
        assert v[0, 0] < 0 < v[1, 0], "the grains must have bounced"
        out.append((sim.numpy()["position"], v, sim.solver.redone_launches))
    assert out[0][2] >= 1  # the big chunk was undone and redone
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])


def test_verify_json_prints_a_parsable_table_of_simulated_analytic_and_error():
    r = _cli("verify", "--json", "--only", "neighbours")
    assert r.returncode == 0, r.stderr
    rows = __import__("json").loads(r.stdout)
    assert rows and all({"case", "simulated", "analytic", "rel_error", "passed"} <= set(x) for x in rows)
    assert all(x["passed"] for x in rows)


def test_run_set_overrides_a_scene_key_and_rejects_unknown_keys(tmp_path):
    out = tmp_path / "run.h5"
    r = _cli("run", DEMO, "--steps", "20", "--out", out, "--quiet", "--set", "material.youngs_modulus=2e8",
             "--set", "scene.precision=float64")
    assert r.returncode == 0, r.stderr

    with h5py.File(out, "r") as f:
        scene = json.loads(f.attrs["scene"])
    assert scene["material"]["youngs_modulus"] == 2e8 and scene["scene"]["precision"] == "float64"
    r = _cli("run", DEMO, "--steps", "1", "--set", "material.bogus=2")
    assert r.returncode == 2 and "bogus" in r.stderr


@pytest.mark.parametrize("dim,precision", [(2, "mixed"), (2, "float64"), (3, "float32")])
def test_kernel_schemes_change_no_bit_of_the_trajectory(dim, precision, device):
    """The three ways of splitting a step into kernels (two_pass: drift + force_kick; fused: force_kick of step n
    with the drift of n+1, ping-pong buffers; per_contact: one thread per contact, then sum + kick + next drift)
    are the same arithmetic: on the CPU the same positions, velocities and spins bit for bit, whatever the segment
    lengths. On CUDA, nvcc contracts a*b + c into FMAs per kernel, so the schemes differ in the last bits there
    (measured on an H100, docs/benchmarks.md), and fused and per_contact, whose segment ends run other kernels,
    may depend on the segment lengths too: there two_pass is checked bit for bit (same kernels at every step) and
    the other two against it within a float tolerance."""
    scene = sc.load(DEMO).replace(scene={"dim": dim, "precision": precision})
    out = {}
    for scheme in SCHEMES:
        for split in ((7, 64, 229), (300,)):  # segments of odd and even length, one call
            sim = Simulation(scene, device=device, keep_last_good=False)
            sim.solver.scheme = scheme
            assert sim.solver.scheme == scheme
            for n in split:
                sim.run(n, output_every=n)
            fr = sim.numpy()
            out[scheme, split] = (fr["position"], fr["velocity"], fr["angular_velocity"])
            assert int(sim.state.step.numpy()[0]) == 300
    ref = out["two_pass", (300,)]
    d, v_scale = scene.diameter, (scene.gravity.g * scene.diameter) ** 0.5
    for (scheme, split), got in out.items():
        if device == "cpu" or scheme == "two_pass":
            for a, b in zip(ref, got):
                assert np.array_equal(a, b), (scheme, split)
        else:
            # on CUDA, fused and per_contact round differently in the last bits (FMA contraction per kernel), which
            # 300 steps of a settling layer amplify only a little: positions within 1e-3 d, velocities and spins
            # within 1e-2 sqrt(g d) (and / d) of two_pass; a wrong force or kick moves them by O(1) of those
            x, v, w = (np.asarray(q, np.float64) for q in got)
            x0, v0, w0 = (np.asarray(q, np.float64) for q in ref)
            assert np.abs(x - x0).max() < 1e-3 * d, (scheme, split)
            assert np.abs(v - v0).max() < 1e-2 * v_scale, (scheme, split)
            assert np.abs(w - w0).max() < 1e-2 * v_scale / d, (scheme, split)
    with pytest.raises(ValueError, match="two_pass"):
        sim.solver.scheme = "threaded"


def test_shear_referenced_rebuilds_are_fewer_in_a_shear_flow_and_miss_no_contact():
    """Displacements measured against the layer's mean flow v_x(y) (Solver.shear_reference) let a sheared
    layer go longer between neighbour rebuilds than the classic max-displacement test, and the trajectory
    equals the one rebuilt at every step, bit for bit (no contact is missed)."""
    scene = sc.load(DEMO).replace(time={"check_every": 100000})
    base = Simulation(scene, keep_last_good=False)
    base.run(1500, output_every=1500)  # a settled-ish layer
    fr = base.numpy()
    y = fr["position"][:, 1]
    vel = np.zeros_like(fr["position"])
    vel[:, 0] = np.where(base.model.fixed_np, 0.0, 4.0 * np.clip(y / y.max(), 0.0, 1.0))  # 4 m/s at the top
    out = []
    for mode in ("shear", "classic", "every_step"):
        model, state = from_grains(scene, position=fr["position"], radius=base.model.radius_np,
                                   fixed=base.model.fixed_np, velocity=vel)
        sim = Simulation(scene, model=model, state=state, keep_last_good=False)
        sim.solver.shear_reference = mode == "shear"
        if mode == "every_step":
            sim.solver.segment = sim.solver.max_segment = 1
        sim.run(1200, output_every=1200)
        out.append((sim.numpy()["position"], sim.numpy()["velocity"], sim.solver.rebuilds))
    assert out[0][2] < out[1][2] < out[2][2]
    for other in out[1:]:
        assert np.array_equal(out[0][0], other[0]) and np.array_equal(out[0][1], other[1])


@pytest.mark.parametrize("dim", [2, 3])
def test_cell_list_lists_the_same_neighbours_as_the_hash_grid(dim, device):
    """The counting-sort cell list (Solver.cell_list) and Warp's HashGrid give the same sorted neighbour rows
    (checked against all pairs within r_i + r_j + skin), hence the same trajectory bit for bit."""
    scene = sc.load(DEMO).replace(scene={"dim": dim})
    out = []
    for cells in (False, True):
        sim = Simulation(scene, device=device, keep_last_good=False)
        sim.solver.cell_list = cells
        steps = 3000 if dim == 2 else 1500  # until the bed is in contact (the 3D demo is too soft for longer)
        sim.run(steps, output_every=steps)
        sim.solver.rebuild(sim.state)
        sim.solver.check(sim.state)
        fr = sim.numpy()
        out.append((sim.state.nbr_count.numpy(), sim.state.nbr_index.numpy(), fr["position"], fr["velocity"]))
    cnt = out[0][0]
    assert cnt.sum() > 0.5 * sim.model.n  # a bed in contact, not an empty test
    assert np.array_equal(out[0][0], out[1][0])
    for i in range(len(cnt)):
        assert np.array_equal(out[0][1][: cnt[i], i], out[1][1][: cnt[i], i])
    for a, b in zip(out[0][2:], out[1][2:]):
        assert np.array_equal(a, b)
    # the rows are all pairs within the cutoff (brute force, minimum image along the periodic axes)
    md = sim.model
    x, r = out[1][2], md.radius_np
    box = np.asarray(md.box, float)
    mobile = ~md.fixed_np
    d = x[:, None, :] - x[None, :, :]
    for ax in [0] + ([2] if dim == 3 else []):
        d[..., ax] -= box[ax] * np.round(d[..., ax] / box[ax])
    close = (np.linalg.norm(d, axis=-1) < (r[:, None] + r[None, :] + md.skin)) & ~np.eye(len(r), dtype=bool)
    for i in np.nonzero(mobile)[0][:200]:
        assert set(out[1][1][: cnt[i], i].tolist()) == set(np.nonzero(close[i])[0].tolist())


def test_solver_options_set_every_knob_and_change_no_bit_of_the_trajectory():
    """``Simulation(solver_options=...)`` sets each knob of the solver (read back as ``Solver.options``); every
    choice of scheme, neighbour search, graph, rebuild test and segment lengths gives the trajectory of the
    defaults bit for bit (CPU); a bad value is refused, naming the option."""
    scene = sc.load(DEMO).replace(box={"length": 16.0}, packing={"height": 4.0})
    chosen = SolverOptions(scheme="per_contact", cell_list=False, use_graph=False, shear_reference=False,
                           backoff=False, max_segment=8, launch_steps=32)
    out = []
    for opts in (None, chosen):
        sim = Simulation(scene, keep_last_good=False, solver_options=opts)
        if opts is not None:
            assert sim.solver.options == opts
        sim.run(400, output_every=400)
        out.append(sim.numpy())
    # the defaults resolved: two_pass, the cell list for a small system, one segment per launch on the CPU
    from warpgran.solver import LAUNCH_STEPS

    assert Simulation(scene, keep_last_good=False).solver.options == SolverOptions(
        scheme="two_pass", cell_list=True, launch_steps=LAUNCH_STEPS["cpu"])
    for key in ("position", "velocity", "angular_velocity"):
        assert np.array_equal(out[0][key], out[1][key]), key
    for bad, match in (({"scheme": "threaded"}, "scheme"), ({"max_segment": 0}, "max_segment"),
                       ({"launch_steps": 1.5}, "launch_steps")):
        with pytest.raises(ValueError, match=match):
            SolverOptions(**bad)


def test_cli_solver_flags_override_the_environment_which_only_the_cli_reads():
    from warpgran.cli import make_parser, solver_options

    env = {"WARPGRAN_SCHEME": "fused", "WARPGRAN_CELL_LIST": "0", "WARPGRAN_GRAPH": "0"}
    assert solver_options(None, env) == SolverOptions(scheme="fused", cell_list=False, use_graph=False)
    assert solver_options(None, {"WARPGRAN_FUSED": "1"}).scheme == "fused"  # the old name
    args = make_parser().parse_args(["run", "demo", "--scheme", "per_contact", "--cell-list"])
    assert solver_options(args, env) == SolverOptions(scheme="per_contact", cell_list=True, use_graph=False)
    args = make_parser().parse_args(["run", "demo", "--no-cell-list", "--no-graph"])
    assert solver_options(args, {}) == SolverOptions(cell_list=False, use_graph=False)
    with pytest.raises(ValueError, match="WARPGRAN_CELL_LIST"):
        solver_options(None, {"WARPGRAN_CELL_LIST": "yes"})
    r = subprocess.run([sys.executable, "-m", "warpgran.cli", "run", DEMO, "--steps", "1", "--quiet"],
                       capture_output=True, text=True, env={**__import__("os").environ, "WARPGRAN_SCHEME": "bogus"})
    assert r.returncode == 2 and "WARPGRAN_SCHEME" in r.stderr


def test_only_the_cli_reads_environment_variables():
    """The library takes options (``SolverOptions``), not the environment: no module of warpgran/ but the
    command line's (cli.py, cli_common.py) names a WARPGRAN_ variable or reads os.environ / os.getenv."""
    root = Path(__file__).resolve().parents[1] / "warpgran"
    readers = [p.relative_to(root).as_posix() for p in root.rglob("*.py") if p.name not in ("cli.py", "cli_common.py")
               and any(s in p.read_text() for s in ("WARPGRAN_", "os.environ", "getenv"))]
    assert readers == []
