"""Runs that survive: kill/interrupt and resume bit for bit; readers see frames while a run goes on."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

DEMO = Path(__file__).resolve().parents[1] / "warpgran" / "scenes" / "demo.toml"
STEPS = 16000
# the GPU machine runs this file with WARPGRAN_TEST_DEVICE=cuda:0 (same comparison on the card)
DEVICE = os.environ.get("WARPGRAN_TEST_DEVICE", "cpu")


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("restart")
    p = d / "scene.toml"
    p.write_text(DEMO.read_text().replace("output_every = 500", "output_every = 1000"))
    return p


def _start(scene, out, *extra):
    return subprocess.Popen([sys.executable, "-m", "warpgran.cli", "run", str(scene), "--steps", str(STEPS),
                             "--out", str(out), "--quiet", "--device", DEVICE, *map(str, extra)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_checkpoint(path, min_step, proc, timeout=120):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if path.exists():
            try:
                with h5py.File(path, "r") as f:
                    if int(f.attrs["step"]) >= min_step:
                        return int(f.attrs["step"])
            except OSError:
                pass
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise TimeoutError("no checkpoint")


def _final(out):
    with h5py.File(out, "r") as f:
        fr = f["frames"]
        assert fr["step"][-1] == STEPS
        # image: the periodic image counts continue across a restart (saved in the checkpoint)
        return {k: fr[k][-1] for k in ("position", "velocity", "angular_velocity", "image")}


@pytest.fixture(scope="module")
def reference(scene_file):
    out = scene_file.parent / "ref.h5"
    p = _start(scene_file, out, "--checkpoint-every", 2000)
    assert p.wait() == 0, p.communicate()
    with h5py.File(out.with_suffix(".ckpt.h5")) as f:
        ck = {k: f["state"][k][()] for k in f["state"]}
    return _final(out), ck


@pytest.mark.device
def test_sigkill_then_resume_is_bit_identical_to_uninterrupted_run(scene_file, reference, tmp_path):
    out = tmp_path / "killed.h5"
    ckpt = out.with_suffix(".ckpt.h5")
    p = _start(scene_file, out, "--checkpoint-every", 2000)
    step = _wait_for_checkpoint(ckpt, 4000, p)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert step < STEPS
    # the killed run's file opens (as a SWMR file: swmr=True) and holds the frames flushed before the kill
    with h5py.File(out, "r", swmr=True) as f:
        assert f["frames/step"].shape[0] >= 1 and np.all(np.isfinite(f["frames/position"][()]))
    r = subprocess.run([sys.executable, "-m", "warpgran.cli", "run", str(scene_file), "--steps", str(STEPS),
                        "--out", str(out), "--checkpoint-every", "2000", "--resume", "--quiet", "--device", DEVICE],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    final, ck_ref = reference
    got = _final(out)
    for k in final:
        assert np.array_equal(final[k], got[k]), k
    with h5py.File(ckpt) as f:
        for k, v in ck_ref.items():
            assert np.array_equal(v, f["state"][k][()]), k
    with h5py.File(out) as f:  # frames continue without duplicates
        steps = f["frames/step"][()]
        assert np.all(np.diff(steps) > 0) and f["status"][0] == b"complete"


@pytest.mark.device
def test_sigint_writes_checkpoint_and_readable_outputs_then_resumes(scene_file, reference, tmp_path):
    out = tmp_path / "int.h5"
    ckpt = out.with_suffix(".ckpt.h5")
    p = _start(scene_file, out, "--checkpoint-every", 4000)
    _wait_for_checkpoint(ckpt, 4000, p)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert "interrupted" in err and "--resume" in err and "Traceback" not in err
    with h5py.File(out, "r") as f:
        assert f["status"][0] == b"interrupted"
        last = int(f["frames/step"][-1])
    with h5py.File(ckpt, "r") as f:
        assert int(f.attrs["step"]) == last  # checkpoint of the very state of the last frame
    assert out.with_suffix(".xdmf").exists()
    r = subprocess.run([sys.executable, "-m", "warpgran.cli", "run", str(scene_file), "--steps", str(STEPS),
                        "--out", str(out), "--resume", "--quiet", "--device", DEVICE],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    final, _ = reference
    got = _final(out)
    for k in final:
        assert np.array_equal(final[k], got[k]), k


@pytest.mark.device
def test_reader_sees_frames_while_writer_runs(scene_file, tmp_path):
    out = tmp_path / "live.h5"
    p = _start(scene_file, out)
    seen = []
    t0 = time.time()
    while p.poll() is None and time.time() - t0 < 120:
        if out.exists():
            try:
                with h5py.File(out, "r", swmr=True) as f:
                    ds = f["frames/step"]
                    ds.refresh()
                    if ds.shape[0]:
                        seen.append(int(ds[ds.shape[0] - 1]))
            except (OSError, KeyError):
                pass
        time.sleep(0.05)
    p.wait()
    assert p.returncode == 0
    assert len(set(seen)) >= 2, seen  # several distinct frames seen while running
    assert max(seen) < STEPS or len(set(seen)) > 2


def test_checkpoint_write_is_atomic_previous_kept_on_failure(tmp_path, monkeypatch):
    from warpgran import checkpoint, scene as sc
    from warpgran.simulation import Simulation

    s = sc.load(DEMO).replace(box={"length": 12.0}, packing={"height": 4.0})
    sim = Simulation(s)
    path = tmp_path / "c.h5"
    checkpoint.write_checkpoint(path, sim)
    before = path.read_bytes()
    sim.run(50, output_every=50)

    def boom(*a, **k):
        raise OSError(28, "No space left on device")

    from warpgran import paths

    monkeypatch.setattr(paths.os, "fsync", boom)
    with pytest.raises(OSError):
        checkpoint.write_checkpoint(path, sim)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["c.h5"]  # no .tmp left
