"""Hostile use of ``warpgran run`` and friends on the CPU: colliding paths, resumes into the wrong files, two
writers, hangs, full disks, misleading messages, planted links, meaningless values (issue 17).

The last part fuzzes flags and file states together (hypothesis); every case must end in a correct run or a one-line
error with a documented exit status: no traceback, no hang (a watchdog ends the process), no file marked complete
that is not, no byte of a pre-existing file changed unless --force or --resume names it as the run's output.
Cases run in-process (``warpgran.cli.main``) on a scene of 18 grains and a few steps.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import faulthandler
import hashlib
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from unittest import mock

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from warpgran import cli
from warpgran import scene as sc
from warpgran.build import draw_diameters
from warpgran.io import FRAME_FIELDS, H5Writer, open_run, read_frames
from warpgran.paths import RunLock, lock_path

TINY = """\
[scene]
name = "tiny"
seed = 1
[material]
youngs_modulus = 1.0e7
[box]
length = 6.0
[packing]
height = 2.0
[time]
steps = 6
output_every = 2
check_every = 2
"""
SCENE_STEPS = 6
CASE_TIMEOUT_S = 60  # a case that takes longer is a hang: the watchdog dumps the stacks and ends the process
OUTCOMES: collections.Counter = collections.Counter()


def _call(*argv) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``warpgran ARGV`` run in this process, under the hang watchdog."""
    out, err = io.StringIO(), io.StringIO()
    faulthandler.dump_traceback_later(CASE_TIMEOUT_S, exit=True)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = cli.main([str(a) for a in argv])
    finally:
        faulthandler.cancel_dump_traceback_later()
    return code, out.getvalue(), err.getvalue()


def _one_line_error(code: int, err: str) -> None:
    """A documented status; on failure a last line 'warpgran: ...'; never a traceback."""
    assert code in cli.EXIT_CODES and code != 70, (code, err)
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert all(ln.startswith("warpgran: ") for ln in lines), err
    if code != 0:
        assert lines, "an error must say why"


def _snapshot(*dirs: Path) -> dict:
    """Path -> ('link', target) | ('dir',) | ('file', sha256, mode) of everything under dirs."""
    snap = {}
    for d in dirs:
        for root, subdirs, files in os.walk(d):
            for name in subdirs + files:
                p = Path(root) / name
                if p.is_symlink():
                    snap[p] = ("link", os.readlink(p))
                elif p.is_dir():
                    snap[p] = ("dir",)
                else:
                    snap[p] = ("file", hashlib.sha256(p.read_bytes()).hexdigest())
    return snap


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    """Files of real runs to plant: own (run + checkpoint at step 4), twin (the same scene, another run) and
    foreign (another scene)."""
    d = tmp_path_factory.mktemp("assets")
    scene = d / "tiny.toml"
    scene.write_text(TINY)
    files = {}
    for tag, extra in (("own", []), ("twin", []), ("foreign", ["--set", "scene.seed=7"])):
        out = d / f"{tag}.h5"
        code, _, err = _call("run", scene, "--out", out, "--steps", 4, "--checkpoint-every", 2, "--quiet", *extra)
        assert code == 0, err
        files[tag] = out.read_bytes()
        files[tag + ".ckpt"] = out.with_suffix(".ckpt.h5").read_bytes()
    files["scene"] = TINY
    return _Files(files)


class _Files(dict):
    def __repr__(self):  # hypothesis prints the fixtures of a failing case: not 100 kB of HDF5 bytes
        return f"<{len(self)} planted files>"


@pytest.fixture
def wd(tmp_path):
    (tmp_path / "tiny.toml").write_text(TINY)
    return tmp_path


def _status(path) -> str:
    return read_frames(path)["status"]


# ------------------------------------------------------------------------------------------------ 1. paths
@pytest.mark.parametrize("argv", [
    ["--out", "run.xdmf"],                                    # the run file would be its own XDMF sidecar
    ["--out", "run.h5", "--checkpoint", "run.h5"],            # checkpoint = run file
    ["--out", "tiny.toml", "--force"],                        # the scene file, even with --force
    ["--out", "run.h5", "--checkpoint", "tiny.toml", "--force"],
    ["--out", "run.h5", "--rrd", "run.h5"],
    ["--out", "run.h5", "--rrd", "run.xdmf"],
    ["--out", "run.h5", "--checkpoint", "run.lastgood.h5"],
    ["--out", "run.h5", "--checkpoint", "x.h5", "--rrd", "x.h5"],
    ["--out", "sub"],                                         # an existing directory
    ["--out", "sub/"],
    ["--out", "hard.h5", "--force"],                          # a hard link to the scene file
    ["--out", "missing/run.h5"],
])
def test_colliding_or_unusable_output_paths_are_refused_before_anything_is_written(wd, argv):
    (wd / "sub").mkdir()
    os.link(wd / "tiny.toml", wd / "hard.h5")
    before = _snapshot(wd)
    code, _, err = _call("run", wd / "tiny.toml", "--steps", 2, "--quiet", *[a if a.startswith("--") else str(wd / a)
                                                                          for a in argv])
    assert code == 2 and err.count("\n") == 1, err
    assert _snapshot(wd) == before


def test_existing_sidecars_need_force_and_dry_run_lists_every_file(wd):
    (wd / "run.xdmf").write_text("mine")
    code, _, err = _call("run", wd / "tiny.toml", "--out", wd / "run.h5", "--steps", 2, "--quiet")
    assert code == 2 and "run.xdmf exists" in err and (wd / "run.xdmf").read_text() == "mine"
    code, out, _ = _call("run", wd / "tiny.toml", "--out", wd / "run.h5", "--dry-run", "--force")
    assert code == 0
    for name in ("run.h5", "run.xdmf", "run.lastgood.h5", "run.ckpt.h5"):
        assert name in out
    assert not (wd / "run.h5").exists()


# ------------------------------------------------------------------------------------------------ 2. resume
def _plant(wd, assets, run=None, ckpt=None):
    if run is not None:
        (wd / "run.h5").write_bytes(run)
    if ckpt is not None:
        (wd / "run.ckpt.h5").write_bytes(ckpt)


def _resume(wd, steps=8, *extra):
    return _call("run", wd / "tiny.toml", "--out", wd / "run.h5", "--steps", steps, "--resume", "--quiet", *extra)


def test_resume_into_a_truncated_run_file_is_refused_and_a_new_one_is_written_once_it_is_moved(wd, assets):
    own = assets["own"]
    _plant(wd, assets, run=own[: len(own) * 2 // 3], ckpt=assets["own.ckpt"])
    before = _snapshot(wd)
    t0 = time.perf_counter()
    code, _, err = _resume(wd)
    assert code == 2 and "truncated" in err and time.perf_counter() - t0 < 10
    assert _snapshot(wd) == before
    (wd / "run.h5").rename(wd / "cut.h5")
    code, _, err = _resume(wd)
    assert code == 0, err
    d = read_frames(wd / "run.h5")
    assert d["status"] == "complete" and d["step"][0] == 4 and d["step"][-1] == 8
    assert np.all(np.any(d["position"] != 0, axis=(1, 2)))  # no zero-filled frame


@pytest.mark.parametrize("run,ckpt,needle", [
    ("twin", "own.ckpt", "another run"),        # another run of the same scene
    ("foreign", "own.ckpt", "another run"),     # another scene's run file
    ("own", "foreign.ckpt", "different scene"),  # the checkpoint of another scene
])
def test_resume_refuses_a_run_file_and_checkpoint_that_do_not_belong_together(wd, assets, run, ckpt, needle):
    _plant(wd, assets, run=assets[run], ckpt=assets[ckpt])
    before = _snapshot(wd)
    code, _, err = _resume(wd)
    assert code == 2 and needle in err, err
    assert _snapshot(wd) == before


def test_resume_refuses_an_older_copy_of_the_run_file_missing_frames_before_the_checkpoint(wd, assets):
    _plant(wd, assets, run=assets["own"], ckpt=assets["own.ckpt"])
    with h5py.File(wd / "run.h5", "r+") as f:  # the frames up to step 0 only: a copy taken before step 2
        for ds in f["frames"].values():
            ds.resize(1, axis=0)
    before = _snapshot(wd)
    code, _, err = _resume(wd)
    assert code == 2 and "older copy" in err, err
    assert _snapshot(wd) == before


def test_a_changed_byte_in_a_checkpoint_is_refused_not_resumed(wd, assets):
    ck = assets["own.ckpt"]
    with h5py.File(io.BytesIO(ck), "r") as f:  # a byte inside the positions
        off = f["state/position"].id.get_offset()
    bad = bytearray(ck)
    bad[off + 3] ^= 0x10
    _plant(wd, assets, run=assets["own"], ckpt=bytes(bad))
    before = _snapshot(wd)
    code, _, err = _resume(wd)
    assert code == 2 and "corrupt" in err and "sha256" in err, err
    assert _snapshot(wd) == before
    _plant(wd, assets, ckpt=assets["own.ckpt"])  # the intact one resumes
    code, _, err = _resume(wd)
    assert code == 0 and _status(wd / "run.h5") == "complete", err


# ------------------------------------------------------------------------------------------------ 3. one writer
def test_a_second_writer_of_the_same_output_is_refused_with_the_first_writers_pid(wd):
    slow = wd / "slow.toml"
    slow.write_text(TINY.replace("steps = 6", "steps = 100000000").replace("output_every = 2", "output_every = 1000"))
    out = wd / "run.h5"
    p = subprocess.Popen([sys.executable, "-m", "warpgran.cli", "run", str(slow), "--out", str(out), "--quiet"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.time()
        while not (lock_path(out).exists() and out.exists()) and time.time() - t0 < 120:
            assert p.poll() is None, p.communicate()
            time.sleep(0.05)
        time.sleep(0.3)
        code, _, err = _call("run", wd / "tiny.toml", "--out", out, "--force", "--steps", 2, "--quiet")
        assert code == 4 and f"pid={p.pid}" in err and err.count("\n") == 1, err
        code, _, err = _call("run", slow, "--out", out, "--resume", "--steps", 2, "--quiet")
        assert code in (2, 4), err  # no checkpoint yet (2) or the lock (4): never a second writer
    finally:
        p.send_signal(signal.SIGINT)
        p.communicate(timeout=120)
    assert p.returncode == 130  # the first writer was not disturbed: it ends on our signal, its file readable
    assert _status(out) == "interrupted" and not lock_path(out).exists()


def test_a_stale_lock_file_of_a_killed_writer_is_taken_over(wd):
    out = wd / "run.h5"
    lock_path(out).write_text("warpgran-lock/1 pid=999999 host=gone\n")  # nobody holds it
    code, _, err = _call("run", wd / "tiny.toml", "--out", out, "--steps", 2, "--quiet")
    assert code == 0, err
    assert not lock_path(out).exists()


# ------------------------------------------------------------------------------------------------ 4. hangs
@pytest.mark.parametrize("sigma,lo,hi", [(1.0, 1.0, 1.0), (1e300, 0.8, 1.2), (100.0, 0.8, 1.2), (1e-300, 0.8, 1.2),
                                         (30.0, 0.999, 1.001), (1.0, 0.8, 1.2)])
def test_diameter_sampler_ends_for_any_width_and_keeps_the_cut(sigma, lo, hi):
    t0 = time.perf_counter()
    x = draw_diameters(np.random.default_rng(0), 100000, d=0.1, sigma=sigma, lo=lo, hi=hi)
    assert time.perf_counter() - t0 < 5
    assert x.shape == (100000,) and np.all((x >= lo * 0.1 * (1 - 1e-12)) & (x <= hi * 0.1 * (1 + 1e-12)))
    if sigma >= 100:  # a wide Gaussian on a narrow cut is flat there: mean at the middle, uniform spread
        assert abs(x.mean() / 0.1 - 0.5 * (lo + hi)) < 2e-3 and abs(x.std() / 0.1 - (hi - lo) / 12**0.5) < 2e-3


@pytest.mark.parametrize("sets", [["grains.size_min=1.0", "grains.size_max=1.0"], ["grains.size_sigma=1e300"]])
def test_monodisperse_and_absurd_size_sigma_scenes_run(wd, sets):
    argv = [a for s in sets for a in ("--set", s)]
    code, out, err = _call("run", wd / "tiny.toml", "--dry-run", *argv)
    assert code == 0 and "valid" in out, err
    code, _, err = _call("run", wd / "tiny.toml", "--out", wd / "m.h5", "--quiet", *argv)
    assert code == 0 and _status(wd / "m.h5") == "complete", err


def test_rrd_of_a_truncated_run_file_fails_at_once(wd, assets):
    own = assets["own"]
    (wd / "cut.h5").write_bytes(own[: len(own) // 2])
    t0 = time.perf_counter()
    code, _, err = _call("rrd", wd / "cut.h5", "--out", wd / "cut.rrd")
    assert code == 2 and "truncated" in err and time.perf_counter() - t0 < 10, err
    bad = bytearray(own)
    bad[21] ^= 0x5A  # inside the superblock: HDF5's SWMR reader used to retry this for minutes
    (wd / "bad.h5").write_bytes(bytes(bad))
    t0 = time.perf_counter()
    code, _, err = _call("rrd", wd / "bad.h5", "--out", wd / "bad.rrd")
    assert code == 2 and time.perf_counter() - t0 < 10, err


@pytest.mark.parametrize("argv", [["rrd", "run.h5", "--out", "run.h5", "--force"],
                                  ["rrd", "run.h5", "--out", "hard.h5", "--force"],
                                  ["rrd", "run.h5", "--out", "link.rrd", "--force"],
                                  ["rrd", "run.h5", "--every", "0"],
                                  ["plot", "4", "--run", "run.h5", "--out", "run.h5"]])
def test_rrd_and_plot_never_write_over_the_run_file_they_read(wd, assets, argv):
    (wd / "run.h5").write_bytes(assets["own"])
    os.link(wd / "run.h5", wd / "hard.h5")
    (wd / "link.rrd").symlink_to(wd / "run.h5")
    before = _snapshot(wd)
    code, _, err = _call(*[str(wd / a) if a.endswith((".h5", ".rrd")) else a for a in argv])
    assert code == 2 and err.count("\n") == 1, err
    assert _snapshot(wd) == before


# ------------------------------------------------------------------------------------------------ 5. fatal errors
@pytest.mark.parametrize("ckpt", [b"", b"not hdf5 at all" * 100, "truncated", "no-digest"])
def test_every_unreadable_checkpoint_on_resume_is_one_line_exit_2(wd, assets, ckpt):
    if ckpt == "truncated":
        ckpt = assets["own.ckpt"][:3000]
    elif ckpt == "no-digest":
        buf = io.BytesIO(assets["own.ckpt"])
        with h5py.File(buf, "r+") as f:
            del f.attrs["sha256"]
        ckpt = buf.getvalue()
    _plant(wd, assets, run=assets["own"], ckpt=ckpt)
    before = _snapshot(wd)
    code, _, err = _resume(wd)
    assert code == 2 and err.count("\n") == 1 and "checkpoint" in err, err
    assert _snapshot(wd) == before


def test_neighbour_overflow_at_step_0_is_exit_3_and_writes_nothing(wd):
    code, _, err = _call("run", wd / "tiny.toml", "--out", wd / "run.h5", "--set", "neighbors.max_neighbors=1",
                         "--quiet")
    assert code == 3 and "max_neighbors" in err and err.count("\n") == 1, err
    assert sorted(p.name for p in wd.iterdir()) == ["tiny.toml"]


def _enospc(*a, **k):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_a_full_disk_while_writing_frames_is_exit_5_the_file_failed_no_partial_frame(wd):
    calls = collections.Counter()
    orig = h5py.Dataset.__setitem__

    def setitem(self, key, value):
        if self.name.startswith("/frames/"):
            calls["n"] += 1
            if calls["n"] > len(FRAME_FIELDS) * 2:  # the third frame
                _enospc()
        return orig(self, key, value)

    with mock.patch.object(h5py.Dataset, "__setitem__", setitem):
        code, _, err = _call("run", wd / "tiny.toml", "--out", wd / "run.h5", "--checkpoint-every", 2, "--quiet")
    assert code == 5 and "No space left on device" in err, err
    d = read_frames(wd / "run.h5")
    assert d["status"] == "failed" and "No space left" in d["message"]
    assert list(d["step"]) == [0, 2] and len(d["position"]) == 2
    assert not [p for p in wd.iterdir() if p.name.endswith((".tmp", ".lock", ".recover"))]


def test_a_full_disk_while_writing_a_checkpoint_keeps_the_previous_one_and_no_temporary_file(wd):
    from warpgran import checkpoint

    orig = checkpoint.write_checkpoint
    calls = collections.Counter()

    def write(path, sim):
        calls["n"] += 1
        if calls["n"] == 2:
            with mock.patch("os.fsync", _enospc):
                return orig(path, sim)
        return orig(path, sim)

    with mock.patch.object(checkpoint, "write_checkpoint", write):
        code, _, err = _call("run", wd / "tiny.toml", "--out", wd / "run.h5", "--checkpoint-every", 2, "--quiet")
    assert code == 5 and "step 4" in err, err
    assert _status(wd / "run.h5") == "failed"
    with h5py.File(wd / "run.ckpt.h5") as f:
        assert int(f.attrs["step"]) == 2
    assert not [p for p in wd.iterdir() if p.name.endswith((".tmp", ".lock"))]


@pytest.mark.parametrize("fail_at", ["create", "frame", "close"])
def test_a_run_whose_xdmf_sidecar_cannot_be_written_is_not_marked_complete(wd, fail_at):
    from warpgran import io as wio

    orig, calls, closing = wio._replace_text, collections.Counter(), []
    orig_close = wio.H5Writer.close

    def replace_text(path, text):  # the live XDMF: at creation, after each frame, at close
        calls["n"] += 1
        if {"create": calls["n"] == 1, "frame": calls["n"] == 3, "close": bool(closing)}[fail_at]:
            _enospc()
        return orig(path, text)

    def close(self, *a, **k):
        closing.append(1)
        return orig_close(self, *a, **k)

    with mock.patch.object(wio, "_replace_text", replace_text), mock.patch.object(wio.H5Writer, "close", close):
        code, _, err = _call("run", wd / "tiny.toml", "--out", wd / "run.h5", "--quiet")
    assert code == 5 and "No space left" in err.strip().splitlines()[-1], err
    _one_line_error(code, err)
    assert _status(wd / "run.h5") == "failed"
    assert not [p for p in wd.iterdir() if p.name.endswith((".tmp", ".lock"))]


@pytest.mark.parametrize("argv,needle", [
    (["--time", "inf"], "--time"), (["--time", "nan"], "--time"), (["--steps", str(2**63)], "--steps"),
    (["--set", "scene.seed=1180591620717411303424"], "scene.seed"), (["--checkpoint-every", "0"], "checkpoint"),
    (["--set", "packing.count=100000000000"], "packing.count"),
])
def test_flag_and_value_errors_are_one_line_exit_2(wd, argv, needle):
    code, _, err = _call("run", wd / "tiny.toml", "--out", wd / "run.h5", *argv)
    assert code == 2 and needle in err and err.count("\n") == 1, err
    assert not (wd / "run.h5").exists()


def test_a_count_that_cannot_fit_in_memory_is_refused_before_allocating_and_dry_run_reports_memory(wd):
    code, _, err = _call("run", wd / "tiny.toml", "--set", "packing.count=2000000000", "--out", wd / "run.h5")
    assert code == 5 and "memory" in err and err.count("\n") == 1, err
    assert not (wd / "run.h5").exists()
    code, out, _ = _call("run", wd / "tiny.toml", "--dry-run")
    assert code == 0 and re.search(r"memory about [0-9.]+ MB", out)


def test_verify_only_with_an_unknown_name_lists_the_cases():
    code, _, err = _call("verify", "--only", "no-such-case")
    assert code == 2 and "free-flight" in err and err.count("\n") == 1, err


# ------------------------------------------------------------------------------------------------ 6. messages
def test_a_blow_up_caught_by_the_skin_check_writes_the_last_good_state_it_promises(tmp_path):
    from warpgran.build import from_grains
    from warpgran.simulation import Simulation, SimulationError

    scene = sc.from_dict({"material": {"youngs_modulus": 1e7}, "box": {"length": 6.0}, "time": {"check_every": 2}})
    model, state = from_grains(scene, position=[[0.1, 0.05], [0.3, 0.5]], radius=[0.05, 0.05],
                               fixed=[True, False], velocity=[[0, 0], [500.0, 0]])
    sim = Simulation(scene, model=model, state=state)
    w = H5Writer(tmp_path / "run.h5", sim)
    sim.writers.append(w)
    with pytest.raises(SimulationError, match="half the Verlet skin"):
        sim.run(10, output_every=2)
    w.close("failed")
    d = read_frames(tmp_path / "run.h5")
    assert d["status"] == "failed" and "Verlet skin" in d["message"]
    assert w.lastgood_path is not None and str(w.lastgood_path) in d["message"]
    with h5py.File(w.lastgood_path) as f:
        assert np.all(np.isfinite(f["position"][()]))


def test_a_binary_scene_file_is_reported_as_a_scene_file_error_not_a_set_error(wd):
    (wd / "bin.toml").write_bytes(bytes(range(256)) * 4)
    code, _, err = _call("run", wd / "bin.toml", "--dry-run")
    assert code == 2 and "<file>" in err and "UTF-8" in err and "--set" not in err, err


def test_checkpoint_every_without_an_output_is_refused(wd):
    code, _, err = _call("run", wd / "tiny.toml", "--checkpoint-every", 2)
    assert code == 2 and "--checkpoint-every needs --out" in err, err


class _SigintAtFirstChunk:
    """Send SIGINT to this process when the run starts stepping (as Ctrl-C would)."""

    def __enter__(self):
        from warpgran.simulation import Simulation

        orig, fired = Simulation._apply_schedule, []

        def hook(sim):
            if not fired:
                fired.append(1)
                os.kill(os.getpid(), signal.SIGINT)
            return orig(sim)

        self._p = mock.patch.object(Simulation, "_apply_schedule", hook)
        self._p.start()
        return self

    def __exit__(self, *exc):
        self._p.stop()


def test_ctrl_c_offers_resume_only_where_a_checkpoint_was_written(wd):
    with _SigintAtFirstChunk():
        code, _, err = _call("run", wd / "tiny.toml", "--quiet")
    assert code == 130 and "no checkpoint" in err and "continue with --resume" not in err, err
    with _SigintAtFirstChunk():
        code, _, err = _call("run", wd / "tiny.toml", "--out", wd / "run.h5", "--quiet")  # no --checkpoint-every
    assert code == 130 and "continue with --resume" in err, err
    assert _status(wd / "run.h5") == "interrupted"
    code, _, err = _resume(wd, SCENE_STEPS)
    assert code == 0 and _status(wd / "run.h5") == "complete", err


# ------------------------------------------------------------------------------------------------ 7. links
def test_links_planted_at_temporary_or_output_names_are_never_followed(wd, tmp_path_factory):
    victim = tmp_path_factory.mktemp("victim") / "precious.txt"
    victim.write_text("keep me")
    for name in (".run.h5.tmp", "run.ckpt.h5.tmp", "run.h5.recover", ".run.xdmf.tmp", "run.xdmf.tmp"):
        (wd / name).symlink_to(victim)
    code, _, err = _call("run", wd / "tiny.toml", "--out", wd / "run.h5", "--checkpoint-every", 2, "--quiet")
    assert code == 0, err
    assert victim.read_text() == "keep me"
    (wd / "link.h5").symlink_to(victim)
    code, _, err = _call("run", wd / "tiny.toml", "--out", wd / "link.h5", "--force", "--quiet")
    assert code == 2 and "symbolic link" in err
    (wd / "run.ckpt.h5").unlink()
    (wd / "run.ckpt.h5").symlink_to(victim)
    code, _, err = _call("run", wd / "tiny.toml", "--out", wd / "run.h5", "--force", "--quiet")
    assert code == 2 and "symbolic link" in err
    assert victim.read_text() == "keep me"


# ------------------------------------------------------------------------------------------------ 8. values
@pytest.mark.parametrize("sets,needle", [
    (["material.youngs_modulus=1e300"], "time step"), (["box.length=1.5"], "periodic"),
    (["time.dt=1e-20"], "time step"), (["gravity.g=0", "material.youngs_modulus=1e300"], "precision 'mixed'"),
    # masses or stiffnesses beyond float64 (no stability bound): the key furthest from the paper's value is named
    (["material.youngs_modulus=1e308"], "material.youngs_modulus"), (["grains.density=1e-300"], "grains.density"),
    (["grains.density=1e300"], "grains.density"), (["grains.diameter=1e-160"], "grains.diameter"),
    (["grains.diameter=1e150", "scene.precision=float64"], "grains.diameter"),
    (["contact.law=linear", "contact.linear_stiffness=1e308"], "contact.linear_stiffness"),
])
def test_values_that_make_a_run_meaningless_are_refused(wd, sets, needle):
    code, _, err = _call("run", wd / "tiny.toml", "--dry-run", *[a for s in sets for a in ("--set", s)])
    assert code == 2 and needle in err and err.count("\n") == 1, err


# ------------------------------------------------------------------------------------------------ 9. other writers
@pytest.fixture(scope="module")
def bed(tmp_path_factory):
    """A prepared state of the tiny scene (warpgran-prepared/1, HDF5 with its digest), as bytes."""
    from warpgran.chute import save_prepared
    from warpgran.simulation import Simulation

    d = tmp_path_factory.mktemp("bed")
    save_prepared(Simulation(sc.from_dict(__import__("tomllib").loads(TINY))), d / "bed.h5", ke_ratio=0.0)
    return _Bytes((d / "bed.h5").read_bytes())


class _Bytes(bytes):
    def __repr__(self):  # hypothesis prints the fixtures of a failing case
        return f"<{len(self)} bytes>"


@pytest.mark.parametrize("argv", [
    ["prepare", "tiny.toml", "--out", "tiny.toml", "--force"],       # the scene file
    ["prepare", "tiny.toml", "--out", "hard.h5", "--force"],         # a hard link to it
    ["prepare", "tiny.toml", "--out", "link.h5", "--force"],         # a symbolic link
    ["prepare", "tiny.toml", "--out", "sub"],                        # a directory
    ["prepare", "tiny.toml", "--out", "bed.h5"],                     # exists, no --force
    ["prepare", "tiny.toml", "--out", "missing/bed.h5"],
    ["run", "tiny.toml", "--from", "bed.h5", "--out", "bed.h5", "--force"],  # the prepared state it reads
    ["run", "tiny.toml", "--from", "bed.h5", "--out", "run.h5", "--checkpoint", "bed.h5", "--force"],
    ["run", "tiny.toml", "--from", "bed.h5", "--out", "run.h5", "--resume"],  # both
    ["export", "run.h5", "--format", "lammps", "--out", "run.h5", "--force"],  # the run file it reads
    ["export", "run.h5", "--format", "extxyz", "--out", "hard-run.h5", "--force"],
    ["export", "run.h5", "--format", "lammps", "--out", "link.h5", "--force"],
    ["export", "run.h5", "--format", "lammps", "--out", "sub"],
    ["export", "run.h5", "--format", "lammps", "--out", "x.dump"],  # exists, no --force
])
def test_prepare_run_from_and_export_never_write_over_their_inputs_or_through_links(wd, assets, bed, argv):
    (wd / "sub").mkdir()
    (wd / "bed.h5").write_bytes(bed)
    (wd / "run.h5").write_bytes(assets["own"])
    (wd / "x.dump").write_text("mine")
    os.link(wd / "tiny.toml", wd / "hard.h5")
    os.link(wd / "run.h5", wd / "hard-run.h5")
    (wd / "link.h5").symlink_to(wd / "x.dump")
    before = _snapshot(wd)
    code, _, err = _call(*[str(wd / a) if "." in a or a in ("sub",) else a for a in argv])
    assert code == 2 and err.count("\n") == 1, err
    assert _snapshot(wd) == before


@pytest.mark.parametrize("state,needle", [("truncated", "truncated"), ("flipped", "corrupt"), ("garbage", "not a"),
                                          ("empty", "not a"), ("directory", "directory"), ("absent", "no such")])
def test_run_from_an_unusable_prepared_state_is_one_line_exit_2_and_writes_nothing(wd, bed, state, needle):
    p = wd / "bed.h5"
    if state == "truncated":
        p.write_bytes(bed[: len(bed) * 2 // 3])
    elif state == "flipped":
        with h5py.File(io.BytesIO(bed), "r") as f:
            off = f["position"].id.get_offset()
        b = bytearray(bed)
        b[off + 5] ^= 0x04
        p.write_bytes(bytes(b))
    elif state == "garbage":
        p.write_bytes(np.random.default_rng(0).bytes(3000))
    elif state == "empty":
        p.write_bytes(b"")
    elif state == "directory":
        p.mkdir()
    before = _snapshot(wd)
    code, _, err = _call("run", wd / "tiny.toml", "--from", p, "--out", wd / "run.h5", "--quiet")
    assert code == 2 and needle in err and err.count("\n") == 1, err
    assert _snapshot(wd) == before


def test_run_from_an_intact_prepared_state_runs(wd, bed):
    (wd / "bed.h5").write_bytes(bed)
    code, _, err = _call("run", wd / "tiny.toml", "--from", wd / "bed.h5", "--out", wd / "run.h5", "--quiet")
    assert code == 0 and _status(wd / "run.h5") == "complete", err


def test_a_prepared_state_from_before_the_digest_is_accepted_with_a_warning_naming_it(wd, bed, caplog):
    """HDF5 (``warpgran prepare``) and npz (a study's prepared.npz) files written before the sha256 digest load as
    they are, with a logging warning naming the file (the library prints nothing); the command shows it as a
    ``warpgran:`` line and runs."""
    import logging

    from warpgran.chute import load_prepared

    (wd / "bed.h5").write_bytes(bed)
    with h5py.File(wd / "bed.h5", "r") as f:
        members = {k: f.attrs[k] for k in ("format", "scene", "meta")}
        members.update({k: f[k][()] for k in f})
    with h5py.File(wd / "old.h5", "w") as f:  # as written before the digest: no sha256 attribute
        f.attrs.update({k: members[k] for k in ("format", "scene", "meta")})
        for k, v in members.items():
            if k not in ("format", "scene", "meta"):
                f.create_dataset(k, data=v)
    np.savez_compressed(wd / "old.npz", **{k: (v.decode() if isinstance(v, bytes) else v) for k, v in members.items()})
    for path in (wd / "bed.h5",):
        with caplog.at_level(logging.WARNING, logger="warpgran"):
            caplog.clear()
            load_prepared(path)
        assert not caplog.records  # a file with its digest: no warning
    for path in (wd / "old.h5", wd / "old.npz"):
        with caplog.at_level(logging.WARNING, logger="warpgran"):
            caplog.clear()
            z = load_prepared(path)
        np.testing.assert_array_equal(z["position"], members["position"])
        (rec,) = caplog.records
        assert rec.levelno == logging.WARNING and rec.name == "warpgran.chute"
        assert str(path) in rec.getMessage() and "without a sha256 digest" in rec.getMessage()
    r = subprocess.run([sys.executable, "-m", "warpgran.cli", "run", str(wd / "tiny.toml"), "--from", str(wd / "old.h5"),
                        "--out", str(wd / "run.h5"), "--quiet"], capture_output=True, text=True, timeout=CASE_TIMEOUT_S)
    assert r.returncode == 0, r.stderr
    assert f"warpgran: {wd / 'old.h5'}: a prepared file without a sha256 digest" in r.stderr, r.stderr


def test_export_of_a_damaged_run_file_is_exit_2_and_a_full_disk_exit_5_leaving_no_file(wd, assets):
    own = assets["own"]
    (wd / "cut.h5").write_bytes(own[: len(own) // 2])
    code, _, err = _call("export", wd / "cut.h5", "--format", "lammps", "--out", wd / "cut.dump")
    assert code == 2 and "truncated" in err and err.count("\n") == 1, err
    (wd / "run.h5").write_bytes(own)
    with mock.patch("os.fsync", _enospc):
        code, _, err = _call("export", wd / "run.h5", "--format", "extxyz", "--out", wd / "run.xyz")
    assert code == 5 and "No space left" in err and err.count("\n") == 1, err
    assert sorted(p.name for p in wd.iterdir()) == ["cut.h5", "run.h5", "tiny.toml"]
    code, _, err = _call("export", wd / "run.h5", "--format", "extxyz", "--out", wd / "run.xyz")
    assert code == 0 and (wd / "run.xyz").read_text().count("Properties=") == 3, err


@pytest.mark.parametrize("command", ["prepare", "export", "study"])
def test_a_second_writer_of_a_prepared_state_export_or_study_directory_is_exit_4(wd, assets, command):
    (wd / "run.h5").write_bytes(assets["own"])
    target = {"prepare": wd / "bed.h5", "export": wd / "run.dump", "study": wd / "study" / "study"}[command]
    target.parent.mkdir(exist_ok=True)
    argv = {"prepare": ["prepare", wd / "tiny.toml", "--out", target, "--quiet"],
            "export": ["export", wd / "run.h5", "--format", "lammps", "--out", target],
            "study": ["study", Path(__file__).resolve().parents[1] / "studies/specs/tiny_cpu.toml", "--out",
                      target.parent, "--quiet"]}[command]
    before = _snapshot(wd)
    held = RunLock([lock_path(target)])  # as a running writer holds it
    held.acquire()
    try:
        code, _, err = _call(*argv)
    finally:
        held.release()
    assert code == 4 and f"pid={os.getpid()}" in err and err.count("\n") == 1, err
    assert _snapshot(wd) == before


def test_study_out_that_is_a_file_or_link_is_refused(wd):
    spec = Path(__file__).resolve().parents[1] / "studies/specs/tiny_cpu.toml"
    (wd / "f").write_text("mine")
    (wd / "l").symlink_to(wd / "f")
    for out in ("f", "l"):
        before = _snapshot(wd)
        code, _, err = _call("study", spec, "--out", wd / out, "--quiet")
        assert code == 2 and err.count("\n") == 1 and "give a directory" in err, err
        assert _snapshot(wd) == before


# ------------------------------------------------------------------------------------------------ docs
def test_every_exit_status_is_documented_in_help_and_readme():
    code, out, _ = _call("--help")
    assert code == 0
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    table = {int(m) for m in re.findall(r"^\| (\d+) \|", readme, flags=re.M)}
    assert table == set(cli.EXIT_CODES)
    for k in cli.EXIT_CODES:
        assert re.search(rf"^\s+{k}\s+\S", out, flags=re.M), k


def test_study_exit_statuses_are_warpgrans_and_documented_in_its_help_and_the_readme():
    """``warpgran study --help`` lists its statuses (``STUDY_EXIT_CODES``); each is one of warpgran's, and where the
    study gives it its own meaning (1 a run failed or nothing to analyse, 2 an unusable batch checkpoint, 3 runs
    left by --wall-limit, 4 another study writes OUT, 130) the README row and ``warpgran --help`` say so."""
    from warpgran.studies import sweep

    code, out, _ = _call("study", "--help")
    assert code == 0 and "exit status:" in out
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    rows = {int(m.group(1)): m.group(0) for m in re.finditer(r"^\| (\d+) \|.*$", readme, flags=re.M)}
    assert set(sweep.STUDY_EXIT_CODES) <= set(cli.EXIT_CODES)
    for k in sweep.STUDY_EXIT_CODES:
        assert re.search(rf"^\s+{k}\s+\S", out, flags=re.M), k
    for k in (1, 2, 3, 4, 130):
        assert "study" in cli.EXIT_CODES[k] and "`study`" in rows[k], k
    assert "wall-limit" in sweep.STUDY_EXIT_CODES[3] and "wall-limit" in rows[3] and "wall-limit" in cli.EXIT_CODES[3]
    assert "nothing to analyse" in sweep.STUDY_EXIT_CODES[1] and "nothing to analyse" in rows[1]
    code, _, err = _call("study", "--bogus-flag")
    assert code == 2 and err.startswith("warpgran: study: ") and err.count("\n") == 1, err


# ------------------------------------------------------------------------------------------------ the fuzz
STATES = ["absent", "own", "twin", "foreign", "truncated", "flipped", "garbage", "empty", "readonly", "directory",
          "symlink", "running", "locked"]
SETS = ["time.output_every=1", "scene.seed=3", "grains.size_min=1.0", "grains.size_max=1.0",
        "grains.size_sigma=1e300", "material.youngs_modulus=1e300", "box.length=1.5",
        "scene.seed=1180591620717411303424", "packing.count=100000000000", "packing.count=2000000000",
        "neighbors.max_neighbors=1", "bogus.key=1", "time.check_every=1", "material.youngs_modulus=oops"]

def _often(common, *rare, weight: int = 3):
    """common (a list of values drawn ``weight`` times as often as each rare one) or one of rare."""
    return st.sampled_from(list(common) * weight + list(rare))


_hostile = {
    "out": _often(["run.h5"], None, "run.xdmf", "tiny.toml", ".", "nodir/run.h5", "run", "run.lastgood.h5",
                  weight=12),
    "out_state": _often(["absent", "own"], *STATES, weight=6),
    "ckpt": _often([None], "same", "c.h5", "tiny.toml", weight=8),
    "ckpt_state": _often(["absent", "own"], *STATES, weight=6),
    "sidecar": _often([None], "xdmf", "links", weight=6),
    "steps": _often([None, 2, 4, 6, 8], 0, -1, 2**63, weight=6),
    "time": _often([None], 3.2e-4, float("inf"), float("nan"), -1.0, 1e300, weight=40),
    "every": _often([None, 2], 1, 0, -2, weight=6),
    "resume": _often([False], True, weight=3),
    "force": st.booleans(),
    "dry_run": _often([False], True, weight=6),
    "sets": st.one_of(st.just([]), st.lists(st.sampled_from(SETS), max_size=2, unique=True)),
    "rrd": _often([None], "r.rrd", "same", weight=15),
    "device": _often(["cpu"], "cuda:9", weight=30),
    "junk": _often([None], ["--steps", "x"], ["--bogus"], weight=30),
    "from_": _often([None], "bed", "bed-flipped", "bed-truncated", "run", "out", weight=20),  # run --from FILE
    "contacts": _often([False], True, weight=8),
    "fault": _often([None], "frame-enospc", "fsync-enospc", "sigint", weight=5),
    "fault_at": st.integers(0, 30),
    "flip_at": st.integers(0, 10**6),
}
# flags a user would give, on files in any state: most of these cases run
_plausible = {**_hostile,
              "out": _often(["run.h5"], None),
              "out_state": st.sampled_from(["absent", "absent", "own", "twin", "locked", "running", "truncated",
                                            "flipped", "readonly"]),
              "ckpt": st.just(None),
              "ckpt_state": st.sampled_from(["absent", "own", "own", "twin", "foreign", "flipped", "truncated"]),
              "sidecar": _often([None], "xdmf", "links"),
              "steps": st.sampled_from([None, 2, 4, 6, 8]),
              "time": st.just(None),
              "every": st.sampled_from([None, 1, 2, 3]),
              "sets": st.sampled_from([[], [], ["time.output_every=1"], ["scene.seed=3"], ["time.check_every=1"]]),
              "rrd": _often([None], "r.rrd", weight=10),
              "device": st.just("cpu"),
              "junk": st.just(None),
              "from_": _often([None], "bed", weight=6)}
cases = st.one_of(st.fixed_dictionaries(_hostile), st.fixed_dictionaries(_plausible))


def _put(path: Path, state: str, kind: str, assets, victim: Path, flip_at: int) -> None:
    """Plant a file state at path (kind: 'run' or 'ckpt')."""
    own = assets["own" if kind == "run" else "own.ckpt"]
    if state == "absent":
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    if state in ("own", "twin", "foreign"):
        path.write_bytes(assets[state if kind == "run" else state + ".ckpt"])
    elif state == "truncated":
        path.write_bytes(own[: 1 + flip_at % (len(own) - 1)])
    elif state == "flipped":
        b = bytearray(own)
        b[flip_at % len(b)] ^= 1 << (flip_at % 8)
        path.write_bytes(bytes(b))
    elif state == "garbage":
        path.write_bytes(np.random.default_rng(flip_at).bytes(4096))
    elif state == "empty":
        path.write_bytes(b"")
    elif state == "readonly":
        path.write_bytes(own)
        path.chmod(0o444)
    elif state == "directory":
        path.mkdir()
    elif state == "symlink":
        path.symlink_to(victim)
    elif state == "running":  # a run file left "running" (e.g. by a killed writer) with frames
        path.write_bytes(own)
        if kind == "run":
            with h5py.File(path, "r+") as f:
                f["status"][0] = b"running"
    elif state == "locked":
        path.write_bytes(own)


def _expected_total(c) -> int | None:
    if c["steps"] is not None:
        return c["steps"]
    if c["time"] is not None:
        return None  # computed from dt: checked by the run's own frames
    return SCENE_STEPS


@settings(max_examples=int(os.environ.get("WARPGRAN_HOSTILE_EXAMPLES", "400")), deadline=None, database=None,
          derandomize=os.environ.get("WARPGRAN_HOSTILE_RANDOM") != "1",
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(c=cases)
def test_hostile_flags_and_file_states_end_in_a_correct_run_or_a_one_line_documented_error(assets, bed, tmp_path_factory,
                                                                                           c):
    base = tmp_path_factory.mktemp("h")
    wd, vd = base / "wd", base / "victim"
    wd.mkdir()
    vd.mkdir()
    victim = vd / "precious.txt"
    victim.write_text("keep me")
    (wd / "tiny.toml").write_text(TINY)
    out = wd / c["out"] if c["out"] is not None else None
    ckpt = {None: (out.with_suffix(".ckpt.h5") if out is not None and c["out"] != "." else None),
            "same": out, "c.h5": wd / "c.h5", "tiny.toml": wd / "tiny.toml"}[c["ckpt"]]
    if out is not None and c["out"] not in (".", "tiny.toml"):
        _put(out, c["out_state"], "run", assets, victim, c["flip_at"])
    if ckpt is not None and ckpt != out and ckpt.name != "tiny.toml":
        _put(ckpt, c["ckpt_state"], "ckpt", assets, victim, c["flip_at"] // 7)
    if c["sidecar"] == "xdmf" and out is not None and c["out"] not in (".", "tiny.toml") and out.parent.is_dir() \
            and not out.with_suffix(".xdmf").is_dir():
        out.with_suffix(".xdmf").write_text("user data")
    if c["sidecar"] == "links":
        for name in (".run.h5.tmp", "run.ckpt.h5.tmp", "run.h5.recover", "run.h5.lock"):
            if not os.path.lexists(wd / name) and not (name.endswith(".lock") and c["out_state"] == "locked"):
                (wd / name).symlink_to(victim)
    argv = ["run", wd / "tiny.toml", "--quiet", "--device", c["device"]]
    if out is not None:
        argv += ["--out", out]
    if c["ckpt"] is not None and ckpt is not None:  # ("same" without --out: no flag; never the string "None")
        argv += ["--checkpoint", ckpt]
    for flag, key in (("--steps", "steps"), ("--time", "time"), ("--checkpoint-every", "every")):
        if c[key] is not None:
            argv += [flag, c[key]]
    argv += ["--resume"] * c["resume"] + ["--force"] * c["force"] + ["--dry-run"] * c["dry_run"]
    for s in c["sets"]:
        argv += ["--set", s]
    if c["rrd"] is not None:
        argv += ["--rrd", out if c["rrd"] == "same" and out is not None else wd / "r.rrd"]
    if c["from_"] is not None:  # a prepared state: intact, changed, cut, a run file, or the output itself
        src = out if c["from_"] == "out" and out is not None else wd / "bed.h5"
        if c["from_"] != "out":
            b = bytearray(assets["own"] if c["from_"] == "run" else bed)
            if c["from_"] == "bed-flipped":
                b[len(b) // 2 + c["flip_at"] % (len(b) // 2)] ^= 1 << (c["flip_at"] % 8)
            elif c["from_"] == "bed-truncated":
                b = b[: 1 + c["flip_at"] % (len(b) - 1)]
            src.write_bytes(bytes(b))
        argv += ["--from", src]
    argv += ["--contacts"] * c["contacts"]
    argv += c["junk"] or []

    before = _snapshot(wd, vd)
    held = None
    if c["out_state"] == "locked" and out is not None and c["out"] not in (".", "tiny.toml"):
        held = RunLock([lock_path(out)])
        held.acquire()
    fault = contextlib.nullcontext()
    if c["fault"] == "frame-enospc":
        orig, n = h5py.Dataset.__setitem__, collections.Counter()

        def setitem(self, key, value):
            if self.name.startswith("/frames/"):
                n["k"] += 1
                if n["k"] > c["fault_at"]:
                    _enospc()
            return orig(self, key, value)

        fault = mock.patch.object(h5py.Dataset, "__setitem__", setitem)
    elif c["fault"] == "fsync-enospc":
        fault = mock.patch("os.fsync", _enospc)
    elif c["fault"] == "sigint":
        fault = _SigintAtFirstChunk()
    t0 = time.perf_counter()
    try:
        with fault, contextlib.chdir(wd):  # a relative path the run writes lands in wd, where it is checked
            code, stdout, err = _call(*argv)
    finally:
        if held is not None:
            held.release()
    OUTCOMES[code] += 1
    OUTCOMES["cases"] += 1
    if os.environ.get("WARPGRAN_HOSTILE_LOG"):
        with open(os.environ["WARPGRAN_HOSTILE_LOG"], "a") as fh:
            fh.write(f"{code}\t{(err.strip().splitlines() or [''])[-1][:150]}\n")
    OUTCOMES["seconds"] += time.perf_counter() - t0

    _one_line_error(code, err)
    after = _snapshot(wd, vd)
    assert victim.read_text() == "keep me"
    # no byte of a pre-existing file changed, unless --force or --resume names it as the run's output
    named = set()
    if c["force"] or c["resume"]:
        if out is not None:
            named |= {out, out.with_suffix(".xdmf"), out.with_suffix(".lastgood.h5")}
        if ckpt is not None:
            named.add(ckpt)
        if c["rrd"] is not None and c["force"]:
            named.add(wd / "r.rrd" if c["rrd"] != "same" or out is None else out)
    for p, sig in before.items():
        if p not in named:
            assert after.get(p) == sig, (p, code, err)
    # nothing left behind: temporary files, lock files
    left = [p for p in after if p not in before and p.name.endswith((".tmp", ".recover", ".lock"))]
    assert not left, left
    # every run file this case wrote that reads "complete" is complete
    for p, sig in after.items():
        if sig[0] != "file" or before.get(p) == sig or p.suffix in (".xdmf", ".rrd", ".toml") or p == ckpt:
            continue
        try:
            f = open_run(p)
        except Exception:  # noqa: BLE001 - not a run file (e.g. a checkpoint at a sidecar name): nothing to check
            continue
        with f:
            if "status" not in f or f["status"][0] != b"complete":
                continue
            assert code == 0, (p, code, err)
            steps = f["frames/step"][()]
            assert np.all(np.diff(steps) > 0)
            total = _expected_total(c)
            if total is not None:
                assert steps[-1] == total, (steps, total)
            pos = f["frames/position"][()]
            assert np.all(np.isfinite(pos)) and np.all(np.any(pos != 0, axis=(1, 2)))
    if code == 0 and out is not None and not c["dry_run"] and not c["junk"]:
        assert _status(out) == "complete"


def test_hostile_suite_ran_at_least_200_cases():
    """Counts of the fuzz above by exit status (run after it, in the same session)."""
    n = OUTCOMES["cases"]
    if n == 0:
        pytest.skip("the hostile fuzz did not run in this session")
    summary = {k: v for k, v in sorted(OUTCOMES.items(), key=lambda kv: str(kv[0])) if k != "seconds"}
    print(f"\nhostile suite: {n} fuzz cases in {OUTCOMES['seconds']:.1f} s; by exit status: {summary}")
    if os.environ.get("WARPGRAN_HOSTILE_REPORT"):
        Path(os.environ["WARPGRAN_HOSTILE_REPORT"]).write_text(json.dumps(
            {str(k): v for k, v in OUTCOMES.items()}, indent=1))
    assert n >= int(os.environ.get("WARPGRAN_HOSTILE_EXAMPLES", "400")) or n >= 200
