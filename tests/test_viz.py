"""Tests of viz: the Rerun writer (read back), headless rendering, the figures and the CLI.

Fast (< 60 s on one CPU core): one small 2D demo run (2000 steps), synthetic /profiles files
made from the analytic solution, and two headless viewer screenshots (skipped when the viewer
cannot render here: no rerun binary or no Vulkan driver, e.g. Mesa's lavapipe).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from argparse import Namespace
from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

rr = pytest.importorskip("rerun", reason="rerun-sdk not installed (pip install 'rerun-sdk>=0.41,<0.42')")
pytest.importorskip("matplotlib", reason="matplotlib not installed")

from warpgran.viz import figures as F  # noqa: E402
from warpgran.viz import rerun_writer as RW  # noqa: E402
from warpgran.viz.figures import VizError  # noqa: E402

THETA_R, BETA, S = 14.0, 1.35, 0.8


# ------------------------------------------------------------------------------------ helpers
class FakeModel:
    def __init__(self, n_mob=40, n_fix=10, dim=2, seed=0):
        rng = np.random.default_rng(seed)
        self.n, self.dim = n_mob + n_fix, dim
        self.radius_np = rng.uniform(0.04, 0.06, self.n)
        self.fixed_np = np.r_[np.ones(n_fix, bool), np.zeros(n_mob, bool)]
        self.mass_np = 4 / 3 * np.pi * self.radius_np ** 3 * 2500
        self.box = np.array([1.0, 1.0] if dim == 2 else [1.0, 1.0, 0.5])
        self.dt = 1e-4
        self.features = Namespace(rotation=False)


class FakeSim:
    """What RerunWriter uses of a Simulation, in numpy (counts device reads)."""

    def __init__(self, dim=2, seed=0):
        self.model = md = FakeModel(dim=dim, seed=seed)
        rng = np.random.default_rng(seed)
        x = rng.uniform(0, 1, (md.n, dim))
        x[md.fixed_np, 1] = 0.05
        x[~md.fixed_np, 1] = rng.uniform(0.15, 0.6, (~md.fixed_np).sum())
        self.x, self.v = x, np.zeros((md.n, dim))
        self.state = Namespace(position=Namespace(numpy=lambda: self.x.copy()))
        self.scene = {"scene": {"name": "fake", "dim": dim}, "grains": {"diameter": 0.1, "density": 2500.0},
                      "packing": {"height": 5.0, "fraction": 0.8}, "gravity": {"g": 9.81, "theta": 20.0}}
        self.step_count, self.reads, self.slope, self.writers = 0, 0, 20.0, []

    @property
    def time(self):
        return self.step_count * self.model.dt

    def advance(self, n=10):
        self.step_count += n
        self.v[~self.model.fixed_np, 0] += 0.1
        self.x[~self.model.fixed_np, 0] = (self.x[~self.model.fixed_np, 0] + 0.01) % 1.0

    def numpy(self):
        self.reads += 1
        return {"position": self.x.copy(), "velocity": self.v.copy(),
                "angular_velocity": np.zeros(self.model.n if self.model.dim == 2 else (self.model.n, 3))}

    def contact_pressure(self, state=None):
        return np.linspace(0, 3e4, self.model.n), np.zeros(self.model.n, np.int32)


def write_profiles(f, *, h=1.0, d=0.1, theta=20.0, theta_end=0.0, t_switch=4.0, t_end=6.0, nt=81, nb=20,
                   noise=0.0, seed=0):
    """A synthetic /profiles group from the analytic solution (step schedule theta -> theta_end)."""
    rng = np.random.default_rng(seed)
    scene = {"scene": {"name": "synthetic", "dim": 2}, "grains": {"diameter": d, "density": 2500.0},
             "packing": {"height": h / d, "fraction": S},
             "gravity": {"g": 9.81, "theta": theta, "schedule": "step", "theta_end": theta_end,
                         "t_switch": t_switch}}
    th = F.PhasedTheory(scene, theta_r=THETA_R, beta=BETA, h=h, s=S, t_end=t_end)
    t = np.linspace(0.0, t_end, nt)
    y = (np.arange(nb) + 0.5) * h / nb
    v = th.velocity_series(y, t)
    gd = th.shear_rate_series(y, t)
    cos = np.cos(np.radians(np.where(t < t_switch, theta, theta_end)))[:, None]
    rho, g = 2500.0, 9.81
    N = S * rho * g * cos * y[None, :]
    tau = np.tan(np.radians(THETA_R)) * N + rho * BETA * d * np.sqrt(S * g * cos * y[None, :]) * gd
    I = gd * d / np.sqrt(N / rho)
    sf = S + 0.01 * rng.standard_normal((nt, nb))
    v = v + noise * rng.standard_normal(v.shape)
    f.attrs["scene"] = json.dumps(scene)
    gp = f.create_group("profiles")
    for k, a in dict(time=t, depth=y, velocity=v, solid_fraction=sf, normal_stress=N, shear_stress=tau,
                     shear_rate=gd, inertial_number=I, friction=tau / N).items():
        gp.create_dataset(k, data=a)
    return th


def synthetic_run(path, **kw):
    with h5py.File(path, "w") as f:
        write_profiles(f, **kw)
    return str(path)


# ------------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """A 2000-step demo run recorded to HDF5 (every output frame) and to three .rrd files."""
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no init banner or module-load lines on stdout
    from warpgran import scene as sc
    from warpgran.io import H5Writer
    from warpgran.simulation import Simulation

    tmp = tmp_path_factory.mktemp("demo")
    sim = Simulation(sc.load(ROOT / "warpgran/scenes/demo.toml"), device="cpu")
    h5 = H5Writer(tmp / "run.h5", sim)
    w2 = RW.RerunWriter(tmp / "every2.rrd", sim, every=2, theta_r=THETA_R, beta=BETA)
    w3 = RW.RerunWriter(tmp / "every3.rrd", sim, every=3)
    L = float(sim.model.box[0])
    bounds = ((-0.1, L + 0.1), (-1.6, 0.1))  # display coordinates (x, -y) [m]
    bp = RW.screenshot_blueprint(*bounds)
    ws = RW.RerunWriter(tmp / "shot.rrd", sim, every=1000, blueprint=bp)  # initial + final frames
    for w in (h5, w2, w3, ws):
        sim.writers.append(w)
        w.write(sim)
    t0 = time.perf_counter()
    sim.run(2000, output_every=250)
    run_s = time.perf_counter() - t0
    for w in (h5, w2, w3, ws):
        w.close("complete")
    return Namespace(sim=sim, tmp=tmp, h5=tmp / "run.h5", w2=w2, w3=w3, ws=ws, run_s=run_s, bounds=bounds)


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("synth")
    return Namespace(tmp=tmp, a=synthetic_run(tmp / "a.h5", noise=0.005, seed=1),
                     b=synthetic_run(tmp / "b.h5", noise=0.005, seed=2))


# ------------------------------------------------------------------------------------ recording
def test_recording_entities_frames_and_values(demo):
    from warpgran.io import read_frames

    fr = read_frames(demo.h5)
    md = demo.sim.model
    mob = ~md.fixed_np
    rec = RW.read_rrd(demo.w2.path)
    ents = rec["entities"]
    for e in ("/grains/mobile", "/grains/base", "/grains/velocity", "/overlay/dem", "/overlay/theory",
              "/profile/dem", "/profile/theory", "/series/energy/kinetic", "/series/slope", "/log"):
        assert e in ents, e
    assert rec["blueprints"] >= 1
    # every=2: write calls at steps 0, 250, ..., 2000 -> logged 0, 500, 1000, 1500, 2000
    m = ents["/grains/mobile"]
    assert list(m["step"]) == [0, 500, 1000, 1500, 2000]
    assert demo.w2.readbacks == 5 and demo.w2.calls == 9
    np.testing.assert_allclose(m["time"], m["step"] * md.dt, rtol=0, atol=1e-9)  # ns resolution
    np.testing.assert_allclose(m["static"]["Points2D:radii"], md.radius_np[mob], rtol=1e-6)
    base = ents["/grains/base"]["static"]
    np.testing.assert_allclose(base["Points2D:positions"][:, 1], -fr["position"][0][md.fixed_np, 1], rtol=1e-6)
    for k, step in enumerate(m["step"]):
        j = int(np.nonzero(fr["step"] == step)[0][0])
        x = fr["position"][j][mob]
        np.testing.assert_allclose(m["Points2D:positions"][k], np.c_[x[:, 0], -x[:, 1]], rtol=1e-6, atol=1e-7)
        col = RW.stress_colors(fr["contact_pressure"][j][mob], demo.w2.stress_scale)
        rgba = (col[:, 0].astype(np.uint32) << 24 | col[:, 1].astype(np.uint32) << 16
                | col[:, 2].astype(np.uint32) << 8 | col[:, 3])
        np.testing.assert_array_equal(m["Points2D:colors"][k], rgba)
        v = fr["velocity"][j][mob].astype(np.float64)
        ke = 0.5 * np.sum(md.mass_np[mob] * np.sum(v * v, axis=1))
        inv = md.inv_inertia.numpy()[mob].astype(np.float64)
        ke += 0.5 * np.sum(fr["angular_velocity"][j][mob].astype(np.float64) ** 2 / inv)
        np.testing.assert_allclose(ents["/series/energy/kinetic"]["Scalars:scalars"][k], ke, rtol=1e-5)
        arr = ents["/grains/velocity"]
        np.testing.assert_allclose(arr["Arrows2D:vectors"][k],
                                   np.c_[v[:, 0], -v[:, 1]] * demo.w2._rec.grain_arrow_scale, rtol=1e-5, atol=1e-7)
    # the Eq. (11) envelope: the theory's surface velocity at the last frame
    strip = ents["/profile/theory"]["LineStrips2D:strips"][-1][0]  # row -> strips -> points
    vt = demo.w2._rec.theory.velocity(np.array([0.0]), 2000 * md.dt)[0]
    assert strip[0, 1] == 0.0 and strip[0, 0] == pytest.approx(vt, rel=1e-5)
    props = rec["properties"]["warpgran"]
    assert json.loads(props["scene"]) == demo.sim.scene.to_dict()
    assert props["code_version"].startswith("0.")
    assert props["status"] == "complete" and props["stress_scale"] == pytest.approx(2500 * 9.81 * 1.0)
    # every=3: logged calls 0, 3, 6 and the final state at close
    assert list(RW.read_rrd(demo.w3.path)["entities"]["/grains/mobile"]["step"]) == [0, 750, 1500, 2000]


def test_readable_while_written_and_after_kill(tmp_path):
    """The file is readable while the run goes and keeps every flushed frame after a SIGKILL."""
    out = tmp_path / "live.rrd"
    code = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(ROOT / 'tests')!r})
        from test_viz import FakeSim
        from warpgran.viz.rerun_writer import RerunWriter
        sim = FakeSim()
        w = RerunWriter({str(out)!r}, sim)
        for i in range(1000):
            w.write(sim)
            print(i, flush=True)
            sim.advance()
            time.sleep(0.05)
    """)
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        for _ in range(4):
            last = int(p.stdout.readline())
        mid = RW.read_rrd(out)["entities"]["/grains/mobile"]
        assert len(mid["step"]) >= 4
        for _ in range(3):
            last = int(p.stdout.readline())
        os.kill(p.pid, signal.SIGKILL)
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
    rec = RW.read_rrd(out)
    steps = rec["entities"]["/grains/mobile"]["step"]
    assert len(steps) >= last + 1 and list(steps[: last + 1]) == [10 * i for i in range(last + 1)]
    assert rec["properties"]["warpgran"]["status"] == "running"


def test_failure_3d_and_options(tmp_path):
    sim = FakeSim(dim=3)
    w = RW.RerunWriter(tmp_path / "f.rrd", sim, every=1)
    w.write(sim)
    sim.advance()
    w.write(sim)
    w.failure(sim, "overlap 0.3 > 0.25")
    w.close("failed")
    rec = RW.read_rrd(tmp_path / "f.rrd")
    e = rec["entities"]
    assert e["/grains/mobile"]["Points3D:positions"][-1].shape == (40, 3)
    np.testing.assert_allclose(e["/grains/mobile"]["Points3D:positions"][-1], sim.x[~sim.model.fixed_np], rtol=1e-6)
    assert rec["properties"]["warpgran"]["status"] == "failed"
    assert any("overlap" in str(t) for t in e["/log"]["TextLog:text"])
    with pytest.raises(VizError, match="exists"):
        RW.RerunWriter(tmp_path / "f.rrd", sim)
    with pytest.raises(VizError, match="every"):
        RW.RerunWriter(tmp_path / "g.rrd", sim, every=0)


def _rgba(col):
    return (col[:, 0].astype(np.uint32) << 24 | col[:, 1].astype(np.uint32) << 16
            | col[:, 2].astype(np.uint32) << 8 | col[:, 3])


def test_3d_run_recorded_as_a_slice_holds_the_slab_spheres_shaded_by_contact_stress(tmp_path):
    """A tiny 3D run (a few hundred softened spheres falling onto the rough base and colliding, 300 steps) recorded
    with a slice |z - z0| < w straddling the periodic face z = 0: every logged frame holds exactly the mobile
    spheres of the slab (minimum image across the width), in 3D and seen along z as (x, -y), with their radii and
    their contact-stress colours; the glued spheres of the slab are static; the file names the slice."""
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from warpgran import measure
    from warpgran import scene as sc
    from warpgran.simulation import Simulation

    scene = sc.load(ROOT / "warpgran/scenes/paper3d_h24_w16.toml").replace(
        box={"length": 6.0, "width": 4.0}, packing={"height": 3.0}, material={"youngs_modulus": 3.0e6},
        gravity={"theta": 25.0})
    sim = Simulation(scene, device="cpu")
    z0, w = 0.0, 0.08  # m: the slab -0.08 < z < 0.08 across the periodic face z = 0 (= 0.4 m, the width)
    rec = RW.RerunWriter(tmp_path / "slice.rrd", sim, every=1, slice_half_width=w, slice_z=z0,
                         profiles=measure.SlabProfiler(sim), theta_r=20.0, beta=0.9)
    frames = {}

    from warpgran.writers import Writer

    class Keep(Writer):  # the frames the writer saw, as the run saw them
        def write(self, s):
            frames[s.step_count] = {k: v.copy() for k, v in s.frame().items()}

    sim.writers += [rec, Keep()]
    for x in sim.writers:
        x.write(sim)
    sim.run(300, output_every=100)
    rec.close("complete")
    out = RW.read_rrd(tmp_path / "slice.rrd")
    e = out["entities"]
    md = sim.model
    W = md.box[2]

    def in_slab(x):
        dz = x[:, 2] - z0
        return np.abs(dz - W * np.round(dz / W)) < w

    m = e["/grains/mobile"]
    assert list(m["step"]) == [0, 100, 200, 300]
    for k, step in enumerate(m["step"]):
        fr = frames[int(step)]
        sel = ~md.fixed_np & in_slab(fr["position"])
        x = fr["position"][sel]
        assert 10 < sel.sum() < (~md.fixed_np).sum() and (x[:, 2] < 0.1).any() and (x[:, 2] > 0.3).any()
        np.testing.assert_allclose(m["Points3D:positions"][k], x, rtol=1e-6)
        np.testing.assert_allclose(m["Points3D:radii"][k], md.radius_np[sel], rtol=1e-6)
        col = _rgba(RW.stress_colors(fr["contact_pressure"][sel], rec.stress_scale))
        np.testing.assert_array_equal(m["Points3D:colors"][k], col)
        flat = e["/slice/mobile"]
        np.testing.assert_allclose(flat["Points2D:positions"][k], np.c_[x[:, 0], -x[:, 1]], rtol=1e-6, atol=1e-7)
        np.testing.assert_array_equal(flat["Points2D:colors"][k], col)
    assert len(np.unique(m["Points3D:colors"][-1])) > 3  # contacts by the end: several shades, not all sand
    x0 = frames[0]["position"]
    base = md.fixed_np & in_slab(x0)
    np.testing.assert_allclose(e["/grains/base"]["static"]["Points3D:positions"], x0[base], rtol=1e-6)
    np.testing.assert_allclose(e["/slice/base"]["static"]["Points2D:positions"], np.c_[x0[base, 0], -x0[base, 1]],
                               rtol=1e-6)
    for ent in RW.SLICE_ENTITIES:
        assert ent in e, ent
    props = out["properties"]["warpgran"]
    assert props["slice_z"] == pytest.approx(z0) and props["slice_half_width"] == pytest.approx(w)
    with pytest.raises(VizError, match="3D"):
        RW.RerunWriter(tmp_path / "two.rrd", FakeSim(dim=2), slice_half_width=0.1)


def test_rrd3d_records_a_tiny_sedimented_3d_flow_slice(tmp_path):
    """studies/rrd3d.py: sediment a tiny 3D layer (E = 3e6 Pa), flow it 0.3 s at 25 deg and record the slab
    |z - z0| < 1 d every 0.05 s with its depth profiles (N, tau series) and the Eq. (11) curve."""
    import importlib

    mod = importlib.import_module("warpgran.studies.rrd3d")
    out = tmp_path / "flow3d.rrd"
    assert mod.main(["--youngs-modulus", "3e6", "--length", "8", "--width", "4", "--h", "5", "--theta", "25",
                     "--time", "0.3", "--every", "0.05", "--theta-r", "20", "--beta", "0.9", "--out", str(out)]) == 0
    rec = RW.read_rrd(out)
    e = rec["entities"]
    assert len(e["/slice/mobile"]["step"]) >= 6 and len(e["/series/stress/N"]["step"]) >= 6
    z = np.concatenate(e["/grains/mobile"]["Points3D:positions"])[:, 2]
    assert np.all(np.abs(z - 0.2) < 0.1) and rec["properties"]["warpgran"]["status"] == "complete"
    assert np.concatenate(e["/series/stress/N"]["Scalars:scalars"]).min() > 0  # a layer under its weight
    assert "/slice/overlay/theory" in e


def test_profiles_callable_gives_series(tmp_path):
    sim = FakeSim()
    y = np.linspace(0.0125, 0.4875, 20)
    prof = lambda s: {"depth": y, "velocity": 1 - y, "normal_stress": 1e4 * y, "shear_stress": 3e3 * y,  # noqa: E731
                      "friction": np.full_like(y, 0.3), "inertial_number": np.full_like(y, 0.02)}
    w = RW.RerunWriter(tmp_path / "p.rrd", sim, profiles=prof)
    for _ in range(3):
        w.write(sim)
        sim.advance()
    w.close("interrupted")
    e = RW.read_rrd(tmp_path / "p.rrd")["entities"]
    core = (y >= 0.1 * w.h) & (y <= 0.9 * w.h)
    np.testing.assert_allclose(np.concatenate(e["/series/stress/N"]["Scalars:scalars"]), np.mean(1e4 * y[core]))
    np.testing.assert_allclose(np.concatenate(e["/series/friction/mu"]["Scalars:scalars"]), 0.3)
    np.testing.assert_allclose(e["/profile/dem"]["LineStrips2D:strips"][0][0], np.c_[1 - y, y], rtol=1e-6)
    assert len(e["/grains/mobile"]["step"]) == 3  # "interrupted": the final state is not logged again


def test_rrd_from_run_with_profiles(demo, tmp_path, capsys):
    import shutil

    h5 = tmp_path / "run.h5"
    shutil.copy(demo.h5, h5)
    with h5py.File(h5, "r") as f:
        times = f["frames/time"][()]
    with h5py.File(h5, "a") as f:  # synthetic profiles on the frame times
        nb = 8
        y = (np.arange(nb) + 0.5) / nb
        g = f.create_group("profiles")
        g["time"], g["depth"] = times, y
        g["velocity"] = np.outer(times, 1 - y)
        g["normal_stress"] = np.outer(np.ones_like(times), 1e4 * y)
        g["shear_stress"] = np.outer(1 + times, 3e3 * y)
        g["friction"] = g["shear_stress"][()] / g["normal_stress"][()]
    out = RW.rrd_from_run(h5, tmp_path / "run.rrd", theta_r=THETA_R, beta=BETA)
    e = RW.read_rrd(out)["entities"]
    assert len(e["/grains/mobile"]["step"]) == len(times)
    core = (y >= 0.1) & (y <= 0.9)
    np.testing.assert_allclose(np.concatenate(e["/series/stress/N"]["Scalars:scalars"]), np.mean(1e4 * y[core]), rtol=1e-9)
    np.testing.assert_allclose(np.concatenate(e["/series/stress/tau"]["Scalars:scalars"]), (1 + times) * np.mean(3e3 * y[core]),
                               rtol=1e-9)
    np.testing.assert_allclose(e["/profile/dem"]["LineStrips2D:strips"][-1][0], np.c_[times[-1] * (1 - y), y], rtol=1e-6)
    assert "/overlay/theory" in e
    with pytest.raises(VizError, match="no such run file"):
        RW.rrd_from_run(tmp_path / "missing.h5", tmp_path / "x.rrd")
    from warpgran.viz import cli

    assert cli.main(["rrd", str(h5), "--out", str(tmp_path / "c.rrd"), "--every", "4"]) == 0
    assert list(RW.read_rrd(tmp_path / "c.rrd")["entities"]["/grains/mobile"]["step"]) == [0, 1000, 2000]
    assert cli.main(["rrd", str(h5), "--out", str(tmp_path / "d.rrd"), "--fit-theory"]) == 2
    assert "/profiles/inertial_number is missing" in capsys.readouterr().err


# ------------------------------------------------------------------------------------ rendering
def _png_rgb(path):
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB")).astype(np.int32)


def _render_or_skip(*args, **kw):
    """render_png, skipped only where the viewer is absent (no binary, no Vulkan device to start on): a viewer that
    starts and gives no picture raises RenderFailed, which fails the test, as does a blank picture."""
    try:
        return RW.render_png(*args, **kw)
    except RW.RendererUnavailable as e:
        pytest.skip(f"headless rerun viewer absent here: {e}")


def test_screenshot_shows_grains_where_they_are(demo, tmp_path):
    """Render the last frame headlessly; grains must appear where the run has them, surface on top."""
    png = _render_or_skip(demo.ws.path, tmp_path / "grains.png", view="grains")
    img = _png_rgb(png)
    H, W, _ = img.shape
    assert img.std() > 20, "blank picture"
    keep = np.arange(H)[:, None] >= 0.15 * H  # the top rows may hold the viewer's notification toasts
    grain = ~np.all(img > 235, axis=2) & keep
    blue = (img[:, :, 2] - img[:, :, 0] > 60) & keep
    assert 0.1 < grain.mean() < 0.9
    # predicted picture of the last frame: discs at (x, -y) [m] mapped by the view's fixed visual
    # bounds (fitted into the view, aspect ratio kept, centred)
    (bx0, bx1), (by0, by1) = demo.bounds
    s = min(W / (bx1 - bx0), H / (by1 - by0))
    md = demo.sim.model
    x = demo.sim.numpy()["position"].astype(np.float64)
    X = (x[:, 0] - 0.5 * (bx0 + bx1)) * s + 0.5 * W
    Y = (-x[:, 1] - 0.5 * (by0 + by1)) * s + 0.5 * H
    R = md.radius_np * s
    jj, ii = np.meshgrid(np.arange(W), np.arange(H))
    pred = np.zeros((H, W), bool)
    for Xi, Yi, Ri in zip(X, Y, R):
        c0, c1, r0, r1 = int(max(Xi - Ri - 2, 0)), int(Xi + Ri + 3), int(max(Yi - Ri - 2, 0)), int(Yi + Ri + 3)
        pred[r0:r1, c0:c1] |= (jj[r0:r1, c0:c1] - Xi) ** 2 + (ii[r0:r1, c0:c1] - Yi) ** 2 <= Ri * Ri
    pred &= keep
    iou = (pred & grain).sum() / (pred | grain).sum()
    assert iou > 0.8, f"drawn grains do not match the run (IoU {iou:.2f})"
    # glued base (blue) below the mobile grains: the free surface is on top
    rows = np.nonzero(grain)[0]
    assert np.nonzero(blue)[0].mean() > np.nonzero(grain & ~blue)[0].mean() + 0.2 * (rows.max() - rows.min())


def test_screenshot_default_layout_not_blank(demo, tmp_path):
    png = _render_or_skip(demo.w2.path, tmp_path / "full.png")
    img = _png_rgb(png)
    white = np.all(img > 235, axis=2).mean()
    sand = (np.abs(img - RW.LIGHT[None, None, :].astype(int)).sum(axis=2) < 40).mean()
    assert img.std() > 20 and white > 0.05 and sand > 0.001


def test_viewer_that_starts_but_gives_no_picture_is_a_failure_not_a_skip(demo, tmp_path, monkeypatch):
    """Only an absent viewer skips the screenshot tests: one that starts and answers no screenshot raises
    RenderFailed (not RendererUnavailable)."""
    import rerun.experimental as rx

    class Silent:
        def __init__(self, *a, **k):
            pass

        @classmethod
        def spawn(cls, **kw):
            return cls()

        def open(self, paths):
            pass

        def set_time(self, *a, **k):
            pass

        def take_screenshot(self, view_id):
            raise RuntimeError("nothing drawn")

        def quit(self):
            pass

    monkeypatch.setattr(rx, "ViewerClient", Silent)
    monkeypatch.setattr(RW, "rerun_binary", lambda: "/bin/true")
    with pytest.raises(RW.RenderFailed, match="no screenshot"):
        RW.render_png(demo.w2.path, tmp_path / "none.png", max_shots=3)
    assert not issubclass(RW.RenderFailed, RW.RendererUnavailable)


# ------------------------------------------------------------------------------------ figures
def _labels(fig):
    return [(a.get_xlabel(), a.get_ylabel()) for a in fig.axes if a.get_xlabel() or a.get_ylabel()]


def _png_ok(path):
    b = Path(path).read_bytes()
    assert b[:8] == b"\x89PNG\r\n\x1a\n" and len(b) > 5000


def test_fig2_solid_fraction(synth, tmp_path):
    fig = F.fig2_solid_fraction([synth.a, synth.b], out=tmp_path / "f2.png")
    _png_ok(tmp_path / "f2.png")
    (xl, yl), = _labels(fig)
    assert "solid fraction" in xl and "depth" in yl and "[m]" in yl
    ax = fig.axes[0]
    assert len(ax.get_legend().get_texts()) == 4 and ax.yaxis_inverted()
    assert ax.containers, "two runs: error bars expected"


def test_fig3_stress_and_mu_of_i(synth, tmp_path):
    fig = F.fig3_stress(synth.a, out=tmp_path / "f3.png")
    _png_ok(tmp_path / "f3.png")
    labs = _labels(fig)
    assert ("t [s]", "depth-averaged stress [Pa]") in labs
    assert any("inertial number I" in x and "mu" in y for x, y in labs)
    assert fig.fit.tan_theta_r == pytest.approx(math.tan(math.radians(THETA_R)), rel=0.02)
    assert fig.fit.beta == pytest.approx(BETA, rel=0.05)


def test_fit_of_eq4_leaves_out_the_start_up_instants(tmp_path):
    """Time-averaged device profiles start with the layer at rest (tau ~ 0 at the switch: mu ~ 0 at I ~ 0)
    and a first interval that averages the switch-on transient: the fit of Eq. (4) (Fig. 3b, the theory of
    Figs. 4 and 5) starts at 0.1 T1, as warpgran.analysis.summarize_run's, and recovers theta_r and beta."""
    path = synthetic_run(tmp_path / "startup.h5", noise=0.005, seed=3)
    with h5py.File(path, "r+") as f:
        g = f["profiles"]
        mu, I = g["friction"][()], g["inertial_number"][()]
        mu[0], I[0] = 1e-4, 1e-7      # at rest before the tilt: tau ~ 0
        mu[1] *= 0.6                  # the switch-on interval
        g["friction"][...], g["inertial_number"][...] = mu, I
    run = F.load_run(path)
    ph = F.phases(run.scene, run.t_end)[0]
    t_min, t_max = F.mu_t_range(run, ph)
    assert run.time[1] < t_min < run.time[4] and t_max == ph.t1
    whole = F.fit_mu_of_i(run, t_range=(ph.t0, ph.t1))  # what the figures fitted before: pulled off
    assert abs(whole.beta - BETA) > 0.1 * BETA
    fig = F.fig3_stress(path, out=tmp_path / "f3.png")
    assert fig.fit.t_min == pytest.approx(t_min)
    assert fig.fit.tan_theta_r == pytest.approx(math.tan(math.radians(THETA_R)), rel=0.02)
    assert fig.fit.beta == pytest.approx(BETA, rel=0.05)
    th, fit, thr = F._run_theory(run)
    assert th.params[0].beta == pytest.approx(BETA, rel=0.05) and thr == pytest.approx(THETA_R, abs=0.3)


def test_fig4_profiles_dem_vs_theory(synth, tmp_path):
    fig = F.fig4_velocity_profiles([synth.a, synth.b], out=tmp_path / "f4.png")
    _png_ok(tmp_path / "f4.png")
    axes = [a for a in fig.axes if a.get_xlabel()]
    assert len(axes) == 2  # acceleration, deceleration
    for a in axes:
        assert a.get_xlabel() == "v [m s$^{-1}$]" and "depth" in a.get_ylabel() and a.get_legend()
        assert a.containers
    assert "acceleration" in axes[0].get_title() and "deceleration" in axes[1].get_title()
    th = fig.theory  # fitted from the data: T1 and the steady profile as the generating theory
    assert th.params[0].beta == pytest.approx(BETA, rel=0.05)


def test_fig5_velocity_time(synth, tmp_path):
    fig = F.fig5_velocity_time(synth.a, out=tmp_path / "f5.png", theta_r=THETA_R, beta=BETA, s=S)
    _png_ok(tmp_path / "f5.png")
    axes = [a for a in fig.axes if a.get_xlabel()]
    assert len(axes) == 2 and all(a.get_ylabel() == "v [m s$^{-1}$]" for a in axes)
    assert all(a.get_xlabel().startswith("t - t0 [s]") for a in axes)
    assert len(axes[0].get_legend().get_texts()) == 6  # 5 depths + theory
    # DEM (solid) and theory (dashed) agree on synthetic data made from the theory
    solid = [ln for ln in axes[0].get_lines() if ln.get_linestyle() == "-"]
    dashed = [ln for ln in axes[0].get_lines() if ln.get_linestyle() == "--" and len(ln.get_xdata())]
    vmax = max(np.max(np.abs(b.get_ydata())) for b in dashed)
    for a, b in zip(solid, dashed):  # noise sd 0.005 m/s
        vt = np.interp(a.get_xdata(), b.get_xdata(), b.get_ydata())
        assert np.max(np.abs(a.get_ydata() - vt)) < 0.02 * vmax + 0.025


def test_fig6_t1(synth, tmp_path):
    runs = [synthetic_run(tmp_path / f"h{h}.h5", h=h, t_switch=6.0 * h ** 1.5, t_end=7.0 * h ** 1.5, nt=121)
            for h in (0.6, 1.0, 1.5)]
    study = tmp_path / "study.json"
    study.write_text(json.dumps({"runs": [{"t1_measured": 2.0, "t1_measured_err": 0.1, "t1_predicted": 2.1,
                                           "group": "paper"}]}))
    with pytest.warns(RuntimeWarning, match="no /profiles"):
        fig = F.fig6_t1(runs + [_no_profiles(tmp_path)], studies=[study], out=tmp_path / "f6.png")
    _png_ok(tmp_path / "f6.png")
    assert _labels(fig) == [("T1 predicted by Eq. (13) [s]", "T1 measured [s]")]
    pts = fig.points
    assert len(pts) == 4 and pts[-1]["group"] == "paper"
    for p in pts[:3]:
        assert p["t1_measured"] == pytest.approx(p["t1_predicted"], rel=0.1)
    assert pts[2]["t1_predicted"] / pts[0]["t1_predicted"] == pytest.approx(2.5 ** 1.5, rel=0.02)


def _no_profiles(tmp_path):
    p = tmp_path / "noprof.h5"
    with h5py.File(p, "w") as f:
        f.attrs["scene"] = "{}"
        f.create_group("frames")
    return str(p)


def test_missing_profiles_errors_name_what_is_missing(demo, synth, tmp_path):
    with pytest.raises(VizError, match=r"no /profiles group"):
        F.fig2_solid_fraction(demo.h5)
    p = tmp_path / "partial.h5"
    with h5py.File(p, "w") as f:
        g = f.create_group("profiles")
        g["time"], g["depth"] = np.arange(3.0), np.arange(4.0)
        g["velocity"] = np.zeros((3, 4))
    with pytest.raises(VizError, match=r"/profiles/solid_fraction is missing"):
        F.fig2_solid_fraction(p)
    with pytest.raises(VizError, match=r"/profiles/shear_stress is missing"):
        F.fig3_stress(p)
    with pytest.raises(VizError, match="no such run file"):
        F.load_run(tmp_path / "nope.h5")


# ------------------------------------------------------------------------------------ CLI
def test_cli_plot_and_attach(synth, demo, tmp_path, capsys):
    from warpgran.viz import cli

    out = tmp_path / "c3.png"
    assert cli.main(["plot", "3", "--run", synth.a, "--out", str(out)]) == 0
    _png_ok(out)
    assert cli.main(["plot", "4", "--run", str(demo.h5), "--out", str(tmp_path / "x.png")]) == 2
    assert "no /profiles group" in capsys.readouterr().err
    assert cli.main(["plot", "5", "--run", synth.a, "--depths", "0.1,0.5", "--theta-r", "14", "--beta", "1.35",
                     "--out", str(tmp_path / "c5.png")]) == 0
    sim = FakeSim()
    args = Namespace(rrd=str(tmp_path / "a.rrd"), rrd_every=2, rrd_theta_r=None, rrd_beta=None, force=False)
    w = cli.attach_rrd(sim, args)
    assert w in sim.writers and w.frames == 1
    w.close("complete")
    with pytest.raises(VizError, match="exists"):
        cli.attach_rrd(FakeSim(), args)
    with pytest.raises(VizError, match="both"):
        cli.attach_rrd(sim, Namespace(rrd=str(tmp_path / "b.rrd"), rrd_every=1, rrd_theta_r=14.0, rrd_beta=None))
    assert cli.attach_rrd(sim, Namespace(rrd=None)) is None


def test_imports_are_lazy_and_missing_rerun_is_a_clear_error():
    code = textwrap.dedent("""
        import sys
        import warpgran.viz, warpgran.viz.cli, warpgran.viz.figures, warpgran.viz.rerun_writer
        assert not any(m in sys.modules for m in ("rerun", "matplotlib", "warp")), "eager import"
        sys.modules["rerun"] = None  # as on a machine without rerun-sdk
        from argparse import Namespace
        try:
            warpgran.viz.cli.attach_rrd(object(), Namespace(rrd="x.rrd", rrd_every=1, rrd_theta_r=None, rrd_beta=None))
        except warpgran.viz.VizError as e:
            print(e)
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert "rerun-sdk is not installed: pip install" in res.stdout


def test_with_warpgran_measure_profiles(tmp_path):
    """Integration with warpgran.measure: a SlabProfiler feeds the writer's series; its
    ProfileWriter file feeds the figures (h from surface - base_level)."""
    measure = pytest.importorskip("warpgran.measure")
    from warpgran import scene as sc
    from warpgran.simulation import Simulation

    sim = Simulation(sc.load(ROOT / "warpgran/scenes/demo.toml"), device="cpu")
    prof = measure.SlabProfiler(sim)
    pw = measure.ProfileWriter(tmp_path / "prof.h5", profiler=prof)
    w = RW.RerunWriter(tmp_path / "m.rrd", sim, profiles=prof)
    sim.writers += [pw, w]
    for x in sim.writers:
        x.write(sim)
    sim.run(1500, output_every=250)
    for x in sim.writers:
        x.close("complete")
    e = RW.read_rrd(tmp_path / "m.rrd")["entities"]
    assert len(e["/series/stress/N"]["step"]) == 7 and len(e["/series/stress/tau"]["step"]) == 7
    assert np.concatenate(e["/series/stress/N"]["Scalars:scalars"])[-1] > 1e3  # settled by then
    run = F.load_run(tmp_path / "prof.h5")
    with h5py.File(tmp_path / "prof.h5", "r") as f:
        h = np.mean(f["profiles/surface"][()] - f["profiles"].attrs["base_level"])
    assert run.h == pytest.approx(h) and run.d == pytest.approx(0.1)
    fig = F.fig2_solid_fraction(tmp_path / "prof.h5", out=tmp_path / "f2.png")
    _png_ok(tmp_path / "f2.png")
    assert fig.axes[0].get_xlabel() == "solid fraction s [-]"
