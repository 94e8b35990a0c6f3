"""The paper's workflow from the command line (prepare -> run -> plot) and the conventions of the commands."""

import math
import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from warpgran import scene as sc
from warpgran.io import text  # string attributes are fixed-length bytes (warpgran.io.fixed_strings)

ROOT = Path(__file__).resolve().parents[1]

# chute_small-like, smaller: ~200 grains, 24 d long, 8 d thick, softened grains, 24 deg; profiles every 0.02 s
TINY = """
[scene]
name = "tiny"
dim = 2
seed = 1
[grains]
diameter = 0.1
[material]
youngs_modulus = 1.0e7
[box]
length = 24.0
[base]
spacing = 1.5
jitter = 0.3
[packing]
height = 8.0
[gravity]
theta = 24.0
[time]
steps = 1900
output_every = 380
[profiles]
every = 0.02
bin_height = 1.0
"""


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "warpgran.cli", *map(str, args)], capture_output=True, text=True,
                          **kw)


@pytest.fixture(scope="module")
def workflow(tmp_path_factory):
    """prepare -> run --from -> (plots in the tests), with the commands' stderr."""
    d = tmp_path_factory.mktemp("workflow")
    scene = d / "tiny.toml"
    scene.write_text(TINY)
    prep = _cli("prepare", scene, "--out", d / "bed.h5")
    assert prep.returncode == 0, prep.stderr
    run = _cli("run", scene, "--from", d / "bed.h5", "--out", d / "run.h5", "--contacts")
    assert run.returncode == 0, run.stderr
    return {"dir": d, "scene": scene, "bed": d / "bed.h5", "run": d / "run.h5", "prepare_err": prep.stderr,
            "run_err": run.stderr}


def test_profile_fields_of_the_scene_are_those_measure_records():
    from warpgran import measure

    assert tuple(sc.PROFILE_FIELDS) == tuple(measure.FIELDS)
    assert sc.default().profiles.every == 0.0  # no profiles unless asked for


@pytest.mark.parametrize("data, key", [
    ({"profiles": {"every": -0.1}}, "profiles.every"),
    ({"profiles": {"bin_height": 0.0}}, "profiles.bin_height"),
    ({"profiles": {"bin_height": 50.0}}, "profiles.bin_height"),
    ({"profiles": {"fields": ["velocity", "speed"]}}, "profiles.fields"),
    ({"profiles": {"fields": []}}, "profiles.fields"),
    ({"profiles": {"fields": ["velocity", "velocity"]}}, "profiles.fields"),
    ({"profiles": {"fields": "velocity"}}, "profiles.fields"),
    ({"profiles": {"dy": 1.0}}, "profiles.dy"),
    ({"base": {"wall": "steel"}}, "base.wall"),
])
def test_profiles_and_wall_keys_are_validated_naming_the_key(data, key):
    with pytest.raises(sc.SceneError) as e:
        sc.from_dict(data)
    assert e.value.key == key and key in str(e.value)


def test_scene_reference_lists_profiles_and_is_the_committed_docs():
    doc = sc.schema_markdown()
    assert "## [profiles]" in doc and "`bin_height`" in doc and "`wall`" in doc
    assert (ROOT / "docs" / "scene.md").read_text().strip() == doc.strip()


def test_packaged_scene_is_found_by_name():
    assert sc.load("paper_fig2") == sc.load(ROOT / "warpgran" / "scenes" / "paper_fig2.toml")
    assert sc.load("paper_fig2.toml") == sc.load("paper_fig2")
    assert "paper_fig2" in sc.packaged_scenes()
    with pytest.raises(sc.SceneError, match="packaged scene name.*paper_fig2"):
        sc.load("no_such_scene")
    r = _cli("run", "paper_fig2", "--dry-run")
    assert r.returncode == 0 and "valid" in r.stdout, r.stderr


def test_prepare_writes_a_state_at_rest_by_the_documented_criterion(workflow):
    from warpgran.chute import PREPARED_FORMAT, load_prepared

    z = load_prepared(workflow["bed"])
    assert z["format"] == PREPARED_FORMAT
    with h5py.File(workflow["bed"]) as f:
        assert text(f.attrs["format"]) == PREPARED_FORMAT and f["position"].attrs["unit"] == "m"
    meta = z["meta"]
    assert meta["ke_ratio"] < meta["ke_tol"] == 1e-6  # K = KE / (N m g d) below the tolerance, after the relaxation
    assert z["scene"]["gravity"]["theta"] == 0.0  # sedimented under vertical gravity
    assert "K = " in workflow["prepare_err"] and "wrote" in workflow["prepare_err"]


def test_run_from_prepared_starts_at_its_state_and_records_the_scenes_profiles(workflow):
    from warpgran.chute import load_prepared
    from warpgran.measure import load_profiles

    z = load_prepared(workflow["bed"])
    scene = sc.load(workflow["scene"])
    with h5py.File(workflow["run"]) as f:
        assert f["status"][0] == b"complete"
        assert np.array_equal(f["frames/position"][0], z["position"])  # t = 0 is the prepared bed
        g = f["profiles"]
        t = g["time"][()]
        assert set(scene.profiles.fields) <= set(g)
        assert g.attrs["dy"] == pytest.approx(scene.profiles.bin_height * scene.diameter)
    steps_per = round(scene.profiles.every / scene.dt)
    # one profile every [profiles].every, and one of the final state (as the frames)
    assert np.allclose(np.diff(t)[:-1], steps_per * scene.dt) and np.diff(t)[-1] <= steps_per * scene.dt * 1.000001
    assert t[0] == 0.0 and t[-1] == pytest.approx(scene.time.steps * scene.dt)
    profiles = load_profiles(workflow["run"])
    last = profiles[-1]
    inside = (last.depth > 0.5 * scene.diameter) & (last.depth < last.thickness - 2 * scene.diameter)
    assert np.all(last.velocity[inside] > 0.0)  # the layer flows down the 24 degree slope
    assert abs(last.thickness / scene.diameter - 8.0) < 1.5


@pytest.mark.parametrize("fig", ["2", "4"])
def test_plot_draws_the_papers_figures_from_the_run_file(workflow, fig):
    out = workflow["dir"] / f"fig{fig}.png"
    r = _cli("plot", fig, "--run", workflow["run"], "--out", out)
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 10000


def test_plot_refuses_times_and_depths_outside_the_run(workflow):
    r = _cli("plot", "4", "--run", workflow["run"], "--times", "0.1,50")
    assert r.returncode == 2 and "--times 50" in r.stderr and "outside" in r.stderr
    r = _cli("plot", "5", "--run", workflow["run"], "--depths", "-0.5")
    assert r.returncode == 2 and "--depths -0.5" in r.stderr


def test_progress_in_a_redirected_log_is_lines_without_carriage_returns(workflow):
    err = workflow["run_err"]
    assert "\r" not in err and "\r" not in workflow["prepare_err"]
    assert "1900/1900 steps (100 %)" in err


def test_run_from_refuses_a_missing_or_foreign_file_and_resume(workflow):
    r = _cli("run", workflow["scene"], "--from", workflow["dir"] / "nope.h5", "--steps", "10")
    assert r.returncode == 2 and "nope.h5" in r.stderr and "warpgran prepare" in r.stderr
    r = _cli("run", workflow["scene"], "--from", workflow["run"], "--steps", "10")
    assert r.returncode == 2 and "warpgran-prepared/1" in r.stderr and "Traceback" not in r.stderr
    r = _cli("run", workflow["scene"], "--from", workflow["bed"], "--resume", "--out", workflow["run"])
    assert r.returncode == 2 and "--resume or --from" in r.stderr


def test_contacts_of_each_frame_are_pairs_whose_forces_sum_to_the_grain_forces():
    """The per-contact dataset, checked against the engine's own per-grain force sums (a different kernel)."""
    from warpgran.frame_data import contact_list
    from warpgran.simulation import Simulation

    scene = sc.from_dict(sc.load(ROOT / "warpgran" / "scenes" / "demo.toml").to_dict()).replace(
        scene={"precision": "float64"}, box={"length": 16.0}, packing={"height": 5.0})
    sim = Simulation(scene)
    sim.run(1200, output_every=1200)
    c = contact_list(sim)
    i, j = c["pairs"][:, 0], c["pairs"][:, 1]
    assert len(i) > sim.model.n // 2 and np.all(i < j)
    assert len({(a, b) for a, b in zip(i, j)}) == len(i)  # each pair once
    assert np.all(c["normal_force"] >= 0) and np.allclose(np.linalg.norm(c["normal"], axis=1), 1.0)
    assert np.allclose(np.sum(c["tangential_force"] * c["normal"], axis=1), 0.0, atol=1e-9)
    f = c["normal_force"][:, None] * c["normal"] + c["tangential_force"]  # on i, from j
    total = np.zeros((sim.model.n, 2))
    np.add.at(total, i, f)
    np.add.at(total, j, -f)
    mob = ~sim.model.fixed_np
    ref = sim.state.force.numpy()[mob]
    assert np.allclose(total[mob], ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_run_file_records_box_images_device_version_and_coordination(tmp_path):
    """A grain in free flight through the periodic box: the image count and the wrapped position give back the
    straight-line unwrapped position; box, device, code version and glued flags are in the file."""
    import warpgran
    from warpgran import verify
    from warpgran.build import from_grains
    from warpgran.io import H5Writer
    from warpgran.simulation import Simulation

    R, v = 0.05, 3.0
    scene = verify.impact_scene(verify.GLASS, radius=R, dim=2, dt=4e-5).replace(box={"length": 4.0},
                                                                                   time={"check_every": 50})
    model, state = from_grains(scene, position=[[0.1, 1.0], [0.2, 0.5]], radius=[R, R], velocity=[[v, 0.0], [0, 0]],
                               fixed=[False, True])
    sim = Simulation(scene, model=model, state=state)
    w = H5Writer(tmp_path / "fly.h5", sim)
    sim.writers.append(w)
    sim.output()
    sim.run(7500, output_every=1250)  # 0.3 s at 3 m/s = 0.9 m: 2 crossings of the 0.4 m box
    w.close()
    L = 4.0 * 2 * R
    with h5py.File(tmp_path / "fly.h5") as f:
        assert np.allclose(f.attrs["box_length"], [L, 0.0]) and list(f.attrs["periodic"]) == [True, False]
        assert text(f.attrs["code_version"]) == warpgran.__version__ and text(f.attrs["device"]) == "cpu"
        assert list(f["grains/glued"][()]) == [0, 1]
        x, img, t = f["frames/position"][()], f["frames/image"][()], f["frames/time"][()]
        assert f["frames/mean_coordination"].shape == t.shape and f["frames/image"].attrs["unit"] == "1"
    unwrapped = x[:, 0, 0] + img[:, 0, 0] * L
    assert np.allclose(unwrapped, 0.1 + v * t, rtol=0, atol=1e-9)
    assert img[-1, 0, 0] == 2 and np.all(img[:, :, 1] == 0)


def test_xdmf_exists_from_the_start_and_stays_valid_after_a_kill(tmp_path):
    """The sidecar is written when the run file is created and rewritten as frames come; after SIGKILL every
    HDF5 slab it names is inside the datasets of the (SWMR-readable) run file, and its times are the file's."""
    import signal
    import time
    import xml.etree.ElementTree as ET

    scene = tmp_path / "s.toml"
    scene.write_text(TINY.replace("output_every = 380", "output_every = 20").replace("steps = 1900", "steps = 400000"))
    out = tmp_path / "live.h5"
    xdmf = out.with_suffix(".xdmf")
    p = subprocess.Popen([sys.executable, "-m", "warpgran.cli", "run", str(scene), "--out", str(out), "--quiet"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    grids = []
    while time.time() - t0 < 120:
        assert p.poll() is None, p.communicate()
        if xdmf.exists():
            grids = ET.parse(xdmf).getroot().findall(".//Grid[@GridType='Uniform']")
            if len(grids) >= 4:
                break
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait()
    root = ET.parse(xdmf).getroot()  # well-formed after the kill
    grids = root.findall(".//Grid[@GridType='Uniform']")
    assert len(grids) >= 4
    with h5py.File(out, "r", swmr=True) as f:
        times = f["frames/time"][()]
        assert len(times) >= len(grids)
        for t, grid in enumerate(grids):
            assert float(grid.find("Time").get("Value")) == pytest.approx(times[t], rel=1e-8)
            for slab in grid.iter("DataItem"):
                if slab.get("ItemType") != "HyperSlab":
                    continue
                sel, src = list(slab)
                fname, ds = src.text.split(":")
                assert fname == out.name
                data = f[ds]
                start, stride, count = np.array(sel.text.split(), int).reshape(3, -1)
                assert len(start) == data.ndim
                assert np.all(start + (count - 1) * stride < np.array(data.shape))
                block = data[tuple(slice(a, a + c * s, s) for a, c, s in zip(start, count, stride))]
                assert np.all(np.isfinite(block))


def test_export_lammps_and_extxyz_are_read_back_by_ase(workflow, tmp_path):
    ase_io = pytest.importorskip("ase.io")
    from ase.calculators.lammps import convert

    with h5py.File(workflow["run"]) as f:
        x, v, img = f["frames/position"][()], f["frames/velocity"][()], f["frames/image"][()]
        steps, times, radius = f["frames/step"][()], f["frames/time"][()], f["grains/radius"][()]
        glued = f["grains/fixed"][()]
        L = float(f.attrs["box_length"][0])
    T, N, _ = x.shape
    dump = tmp_path / "run.dump"
    r = _cli("export", workflow["run"], "--format", "lammps", "--out", dump)
    assert r.returncode == 0, r.stderr
    frames = ase_io.read(dump, format="lammps-dump-text", index=":", units="si")
    assert len(frames) == T
    for t, a in enumerate(frames):
        assert a.info["timestep"] == steps[t] and len(a) == N
        assert np.allclose(convert(a.positions, "distance", "ASE", "si")[:, :2], x[t], rtol=1e-12, atol=1e-15)
        assert np.allclose(convert(a.get_velocities(), "velocity", "ASE", "si")[:, :2], v[t], rtol=1e-9, atol=1e-12)
        assert list(a.pbc) == [True, False, True]
        assert convert(a.cell[0, 0], "distance", "ASE", "si") == pytest.approx(L)
        assert np.array_equal(a.arrays["type"], np.where(glued, 2, 1))
    # the columns ase does not interpret, by the dump format itself: ITEM: ATOMS names the columns
    lines = dump.read_text().splitlines()
    head = [k for k, s in enumerate(lines) if s.startswith("ITEM: ATOMS")][-1]
    cols = lines[head].split()[2:]
    rows = np.array([s.split() for s in lines[head + 1:head + 1 + N]], float)
    assert np.array_equal(rows[:, cols.index("ix")], img[-1, :, 0])
    assert np.allclose(rows[:, cols.index("radius")], radius, rtol=1e-15)
    assert lines[lines.index("ITEM: TIME") + 1] == "0"

    xyz = tmp_path / "run.xyz"
    r = _cli("export", workflow["run"], "--format", "extxyz", "--out", xyz, "--frames", "1::2")
    assert r.returncode == 0, r.stderr
    frames = ase_io.read(xyz, format="extxyz", index=":")
    sel = list(range(T))[1::2]
    assert len(frames) == len(sel)
    for t, a in zip(sel, frames):
        assert a.info["Step"] == steps[t] and a.info["Time"] == pytest.approx(times[t], rel=1e-15)
        assert np.allclose(a.positions[:, :2], x[t], rtol=1e-12, atol=1e-15)
        assert np.allclose(a.arrays["velo"][:, :2], v[t], rtol=1e-12, atol=1e-15)
        assert np.array_equal(a.arrays["image"][:, :2], img[t]) and np.array_equal(a.arrays["glued"], glued)
        assert list(a.pbc) == [True, False, True] and a.cell[0, 0] == pytest.approx(L)
    r = _cli("export", workflow["run"], "--format", "extxyz", "--out", xyz, "--frames", "1::2")
    assert r.returncode == 2 and "exists" in r.stderr
    r = _cli("export", workflow["run"], "--format", "extxyz", "--out", tmp_path / "b.xyz", "--frames", "50:60")
    assert r.returncode == 2 and "selects no frame" in r.stderr


def test_version_flag_prints_the_package_version():
    import warpgran

    r = _cli("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"warpgran {warpgran.__version__}"


def test_closed_pipe_ends_a_command_quietly():
    """``warpgran scene-doc | head``: the reader has gone before the output is written."""
    p = subprocess.Popen([sys.executable, "-m", "warpgran.cli", "scene-doc"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait() == 141 and err == ""


def test_library_start_up_prints_no_warp_banner_nor_cuda_warning():
    code = ("import warpgran as wg; sim = wg.Simulation(wg.scene.load('demo')); sim.run(5)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout == "" and "Warp CUDA warning" not in r.stderr and "initialized" not in r.stderr


def test_verify_shows_progress_per_case():
    r = _cli("verify", "--only", "neighbours")
    assert r.returncode == 0, r.stderr
    assert "verify: 1/1 cases (100 %)" in r.stderr and "\r" not in r.stderr


def test_run_end_before_the_checkpoint_is_refused(tmp_path):
    demo = ROOT / "warpgran" / "scenes" / "demo.toml"
    out = tmp_path / "r.h5"
    r = _cli("run", demo, "--steps", "400", "--out", out, "--checkpoint-every", "200", "--quiet")
    assert r.returncode == 0, r.stderr
    r = _cli("run", demo, "--steps", "100", "--out", out, "--resume")
    assert r.returncode == 2 and "before the checkpoint's step 400" in r.stderr
    dt = sc.load(demo).dt
    r = _cli("run", demo, "--time", f"{100 * dt}", "--out", out, "--resume")
    assert r.returncode == 2 and "before the checkpoint" in r.stderr


def test_rigid_wall_doubles_the_stiffness_of_grain_wall_contacts_only():
    """base.wall = "rigid": E* (and G*) of a contact with a glued grain from the mobile grain alone,
    1/E* = (1 - nu^2)/E, twice the grain-grain value; grain-grain contacts keep theirs."""
    from warpgran import contact as ct
    from warpgran import verify
    from warpgran.build import from_grains
    from warpgran.simulation import Simulation

    for nu in (0.0, 0.235, 0.45):
        assert ct.effective_modulus(1e9, nu, math.inf) / ct.effective_modulus(1e9, nu, 1e9, nu) == pytest.approx(
            ct.RIGID_WALL_FACTOR, rel=1e-14)
        assert ct.effective_shear_modulus(1e9, nu, math.inf) / ct.effective_shear_modulus(1e9, nu, 1e9, nu) == pytest.approx(
            ct.RIGID_WALL_FACTOR, rel=1e-14)
    R, xi_w, xi_g = 0.01, 1e-5, 2e-5
    # glued grain 0 at the origin; grain 1 on it (overlap xi_w); grain 2 on grain 1 (overlap xi_g), off grain 0
    pos = [[0.0, 0.0, 0.0], [0.0, 2 * R - xi_w, 0.0], [0.0, 4 * R - xi_w - xi_g, 0.0]]
    f = {}
    for wall in ("grain", "rigid"):
        scene = verify.impact_scene(verify.GLASS, radius=R, dt=1e-8, wall=wall)
        model, state = from_grains(scene, position=pos, radius=[R, R, R], fixed=[True, False, False])
        f[wall] = Simulation(scene, model=model, state=state).state.force.numpy()[:, 1]
    kn = ct.hertz_normal_coefficient(verify.GLASS["youngs_modulus"], verify.GLASS["poisson_ratio"])
    hertz = lambda xi: kn * np.sqrt(R * xi) * xi  # Eq. 16, R = harmonic mean of two radii R
    assert f["rigid"][2] == f["grain"][2] == pytest.approx(hertz(xi_g), rel=1e-9)  # grain-grain unchanged (pushed up)
    assert f["grain"][1] + f["grain"][2] == pytest.approx(hertz(xi_w), rel=1e-9)
    assert f["rigid"][1] + f["rigid"][2] == pytest.approx(ct.RIGID_WALL_FACTOR * hertz(xi_w), rel=1e-9)
    # the stiffer wall contact lowers the stable time step of a scene with a glued base
    assert ct.stable_dt(sc.default().replace(base={"wall": "rigid"})) < ct.stable_dt(sc.default())


def test_profiles_of_a_resumed_run_are_those_of_the_uninterrupted_run(tmp_path):
    """/profiles continues across a checkpoint restart: the resumed file's profiles (and image counts) equal,
    bit for bit on the CPU, those of a run that was never interrupted."""
    import tomllib

    from warpgran import checkpoint, workflow
    from warpgran.simulation import Simulation

    scene = sc.from_dict(tomllib.loads(TINY))
    steps, half = 760, 380

    def close(sim):
        for x in sim.writers:
            x.close()

    ref = Simulation(scene)
    workflow.run_writer(tmp_path / "ref.h5", ref)
    ref.output()
    ref.run(steps)
    close(ref)
    sim = Simulation(scene)
    workflow.run_writer(tmp_path / "cut.h5", sim)
    sim.output()
    sim.writers.append(checkpoint.CheckpointWriter(tmp_path / "c.h5", every_steps=half))
    sim.run(half + 200)  # on past the checkpoint (frames and profiles that the restart drops), then stopped
    close(sim)
    sim = checkpoint.resume(tmp_path / "c.h5")
    workflow.run_writer(tmp_path / "cut.h5", sim, append=True)
    sim.run(steps - half)
    close(sim)
    with h5py.File(tmp_path / "ref.h5") as a, h5py.File(tmp_path / "cut.h5") as b:
        assert len(a["profiles/time"]) > 4
        for k in ("time", "step", "velocity", "normal_stress", "surface"):
            assert np.array_equal(a["profiles"][k][()], b["profiles"][k][()], equal_nan=True), k
        for k in ("step", "position", "image"):
            assert np.array_equal(a["frames"][k][()], b["frames"][k][()]), k


def test_progress_is_a_bar_on_a_terminal_and_log_lines_elsewhere(caplog):
    import io
    import logging

    from tqdm import tqdm

    from warpgran.progress import LogProgress, progress_bar

    class Tty(io.StringIO):
        def isatty(self):
            return True

    term = Tty()
    bar = progress_bar(10, desc="x", unit="steps", file=term)
    assert isinstance(bar, tqdm)
    bar.update(10)
    bar.close()
    assert "100%" in term.getvalue() and "\r" in term.getvalue()  # redrawn in place on a terminal
    with caplog.at_level(logging.INFO, logger="warpgran.progress"):
        bar = progress_bar(10, desc="run", unit="steps", file=io.StringIO(), log_every=0.0)
        assert isinstance(bar, LogProgress)
        for _ in range(10):
            bar.update(1)
        bar.close()
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 10 and lines[-1].startswith("run: 10/10 steps (100 %)")
    assert not any("\r" in m for m in lines)
