"""The sweep (studies/sweep.py, ``warpgran study``): spec checks, expansion in units of Eq. (13), packing into
batches, the local and Dask executors (same results), resume of an interrupted sweep without rerunning finished
runs (a fake runner that takes no time), and one tiny sweep end to end with the serial reference runner
(studies/serial_runner.py) through the command, including a run cut by its wall limit that resumes from its
checkpoint bit for bit."""

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from warpgran.studies import sweep
from warpgran.theory import FlowParams, t1

ROOT = Path(__file__).resolve().parents[1]


def fake_runner(cases, *, device, workdir, progress=None):
    """A runner that honours the contract in no time: v(t) from the case, a line in run_dir/calls.txt per run."""
    out = []
    for i, c in enumerate(cases):
        rd = Path(c["run_dir"])
        with open(rd / "calls.txt", "a") as fh:
            fh.write(f"{device}\n")
        t = np.arange(0.0, c["duration"] + 1e-9, c["every"])
        v = 0.1 * c["h"] * (1 + 0.01 * c["seed"]) * (1 - np.exp(-t / c["t1_nominal"]))
        np.savez(rd / "vbar.npz", times=t, vbar=v)
        if progress is not None:
            progress(i + 1, len(cases))
        failed = c.get("fail_h") == c["h"]
        out.append(dict(status="failed" if failed else "done", message="blew up" if failed else "", times=t, vbar=v,
                        n_grains=int(30 * c["h"]), steps=10 * len(t), wall_s=0.0, dt=1e-3, h_base=0.1,
                        surface=0.1 + c["h"] * c["d"]))
    return out


class Interrupting:
    """The fake runner, interrupted (KeyboardInterrupt) in the middle of its ``at``-th batch (0-based)."""

    def __init__(self, at: int):
        self.at, self.n = at, 0

    def __call__(self, cases, **kw):
        k, self.n = self.n, self.n + 1
        if k == self.at:
            fake_runner(cases[:1], **kw)
            raise KeyboardInterrupt
        return fake_runner(cases, **kw)


def small_spec(**study):
    data = {"study": {"name": "small", "scene": "chute_small", "youngs_modulus": 1e7, "precision": "float64",
                      "duration": 3.0, "every": 0.1, "seeds": [1, 2], **study},
            "batch": {"max_grains": 700},
            "sets": [{"group": "variable h", "h": [8, 10, 12], "d": [0.1], "theta": [22]},
                     {"group": "variable theta", "h": [8], "d": [0.1], "theta": [20, 22]}]}
    return sweep.spec_from_dict(data, base_dir=ROOT)


def calls(out) -> dict:
    return {p.parent.name: p.read_text().count("\n") for p in Path(out).glob("runs/*/calls.txt")}


def results(out) -> dict:
    """What a sweep produced, per run, without what differs between two executions (wall, host, time, batch)."""
    res = {}
    for rd in sorted(Path(out).glob("runs/*")):
        s = json.loads((rd / "summary.json").read_text())
        for k in ("wall_s", "host", "worker", "finished", "batch", "device_name", "runner"):
            s.pop(k, None)
        s["case"]["identity"]["scene"] = Path(s["case"]["identity"]["scene"]).name
        with np.load(rd / "vbar.npz") as z:
            s["vbar"] = z["vbar"].tolist()
        res[rd.name] = s
    return res


def test_spec_errors_name_the_key_and_what_is_expected(tmp_path):
    bad = {"study": {"name": "x", "precison": "mixed"}, "sets": [{"h": [8], "d": [0.1], "theta": [22]}]}
    with pytest.raises(sweep.SpecError, match="study.precison: unknown key"):
        sweep.spec_from_dict(bad)
    bad = {"study": {"name": "x"}, "sets": [{"h": [8], "d": [0.1], "theta": [95]}]}
    with pytest.raises(sweep.SpecError, match=r"sets\[0\].theta = \[95\]: expected .*\(0, 90\)"):
        sweep.spec_from_dict(bad)
    bad = {"study": {"name": "x", "scene": "no_such_scene"}, "sets": [{"h": [8], "d": [0.1], "theta": [22]}]}
    with pytest.raises(sweep.SpecError, match="scene = 'no_such_scene': no such scene"):
        sweep.spec_from_dict(bad)
    bad = {"study": {"name": "x"}, "sets": [{"h": [8], "d": [0.1], "theta": [22]}], "analysis": {"tol": 1}}
    with pytest.raises(sweep.SpecError, match="analysis.tol: unknown key"):
        sweep.spec_from_dict(bad)
    p = tmp_path / "s.toml"
    p.write_text("[study\nname = 1")
    with pytest.raises(sweep.SpecError, match="not valid TOML"):
        sweep.load_spec(p)


def test_paper_spec_expands_to_the_papers_set_once_each_in_units_of_eq13(tmp_path):
    spec = sweep.load_spec(ROOT / "studies" / "specs" / "paper_fig6.toml")
    cases = sweep.expand(spec, tmp_path)
    # 7 + 9 + 8 (h, d, theta) triples, two of them in two sets (h = 48 d and 96 d at d = 0.1 m, 17 deg); 3 seeds
    assert len(cases) == (7 + 9 + 8 - 2) * 3
    assert len({c["run_id"] for c in cases}) == len(cases)
    c = next(c for c in cases if (c["h"], c["d"], c["theta"], c["seed"]) == (48, 0.1, 17, 2))
    assert c["groups"] == ["simulation, variable h", "simulation, variable d"]
    T1 = t1(FlowParams.from_degrees(h=4.8, d=0.1, theta=17, theta_r=14, beta=1.35, s=0.8))
    assert c["duration"] == pytest.approx(5 * T1, rel=1e-12) and c["every"] == pytest.approx(0.02 * T1, rel=1e-12)
    assert c["youngs_modulus"] == 1.31e10 and c["precision"] == "mixed" and c["run_dir"].parent == tmp_path / "runs"
    assert sweep.case_scene(c).dt == pytest.approx(0.1 * 0.1 * math.sqrt(2500 / 1.31e10))
    for name in ("t1_beyond", "tiny_cpu", "friction_gpu", "variants_gpu"):
        assert sweep.expand(sweep.load_spec(ROOT / "studies" / "specs" / f"{name}.toml"), tmp_path)


def test_pack_keeps_d_youngs_modulus_and_precision_apart_and_fills_to_max_grains():
    base, dense = (str(ROOT / "studies" / "specs" / "variants" / f"{v}.toml") for v in ("baseline", "dense_base"))
    cases = []
    for i, (scene, d, E, prec) in enumerate([(base, 0.1, 1e7, "mixed")] * 4 + [(dense, 0.1, 1e7, "mixed")]
                                            + [(base, 0.3, 1e7, "mixed")] * 2 + [(base, 0.1, 2e7, "mixed")]
                                            + [(base, 0.1, 1e7, "float64")]):
        cases.append(dict(run_id=f"r{i}", scene=scene, h=12, d=d, theta=20, seed=1 + i, youngs_modulus=E,
                          precision=prec, duration=float(10 - i), n=400 if i != 2 else 2000))
    batches = sweep.pack(cases, max_grains=1000, max_scenes=2, grains=lambda c: c["n"])
    for b in batches:
        assert len({sweep.batch_key(c) for c in b}) == 1
        assert len(b) <= 2 and (sum(c["n"] for c in b) <= 1000 or len(b) == 1)
    assert sorted(c["run_id"] for b in batches for c in b) == sorted(c["run_id"] for c in cases)
    # another base (a per-scene difference) shares the batch; another d, E or precision does not
    first = [b for b in batches if sweep.batch_key(b[0]) == sweep.batch_key(cases[0])]
    assert [[c["run_id"] for c in b] for b in first] == [["r0", "r1"], ["r2"], ["r3", "r4"]]  # longest first
    assert len(batches) == 3 + 1 + 1 + 1


def test_local_and_dask_executors_give_the_same_results(tmp_path):
    distributed = pytest.importorskip("distributed")
    spec = small_spec()
    seen = []
    index = sweep.run_sweep(spec, out=tmp_path / "local", runner=fake_runner, progress=seen.append)
    assert all(r["status"] == "done" for r in index["runs"]) and len(index["runs"]) == 8
    assert {e["event"] for e in seen} == {"start", "advance", "end"}
    assert seen[-1]["event"] == "end" and seen[-1]["batch"] == seen[-1]["n_batches"] - 1 > 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        index_d = sweep.run_sweep(spec, out=tmp_path / "dask", runner=fake_runner, client=client)
    # both executors ran every run exactly once, with the same results
    assert calls(tmp_path / "local") == calls(tmp_path / "dask") == {r["run_id"]: 1 for r in index["runs"]}
    assert [r["status"] for r in index_d["runs"]] == [r["status"] for r in index["runs"]]
    a, b = results(tmp_path / "local"), results(tmp_path / "dask")
    assert a == b and len(a) == 8


def test_interrupted_sweep_resumes_without_rerunning_finished_runs(tmp_path):
    spec = small_spec()
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(spec, out=tmp_path / "s", runner=Interrupting(at=2))
    first = calls(tmp_path / "s")
    done = [c for c in sweep.expand(spec, tmp_path / "s") if sweep.is_done(c)]
    assert 0 < len(done) < 8
    index = sweep.run_sweep(spec, out=tmp_path / "s", runner=fake_runner)
    assert all(r["status"] == "done" for r in index["runs"])
    again = calls(tmp_path / "s")
    for c in done:  # finished before the interruption: not run again
        assert again[c["run_id"]] == first[c["run_id"]] == 1
    assert sum(again.values()) == 8 + sum(first.values()) - len(done)
    sweep.run_sweep(spec, out=tmp_path / "s", runner=fake_runner)  # all finished: nothing runs
    assert calls(tmp_path / "s") == again
    sweep.run_sweep(spec, out=tmp_path / "ref", runner=fake_runner)
    assert results(tmp_path / "s") == results(tmp_path / "ref")


def test_a_failed_run_is_reported_and_run_again(tmp_path):
    spec = small_spec()
    cases = sweep.expand(spec, tmp_path)

    def failing(cs, **kw):
        return fake_runner([dict(c, fail_h=10.0) for c in cs], **kw)

    index = sweep.run_sweep(spec, out=tmp_path, runner=failing)
    bad = [r for r in index["runs"] if r["status"] == "failed"]
    assert {r["run_id"] for r in bad} == {c["run_id"] for c in cases if c["h"] == 10}
    assert all(r["message"] == "blew up" for r in bad)
    sweep.run_sweep(spec, out=tmp_path, runner=fake_runner)
    n = calls(tmp_path)
    assert all(n[c["run_id"]] == (2 if c["h"] == 10 else 1) for c in cases)


def test_a_batch_executed_again_runs_only_its_unfinished_runs(tmp_path):
    # what a Dask task run a second time (its worker lost after it finished) must do: no finished run again
    spec = small_spec()
    cases = sweep.expand(spec, tmp_path)[:3]
    first = sweep.execute_batch(fake_runner, cases[:2], device="cpu", workdir=tmp_path / "work")
    again = sweep.execute_batch(fake_runner, cases, device="cpu", workdir=tmp_path / "work")
    assert calls(tmp_path) == {c["run_id"]: 1 for c in cases}
    assert [s["run_id"] for s in again] == [c["run_id"] for c in cases] and again[:2] == first
    assert all(s["status"] == "done" and s["worker"] is None for s in again)


TINY = """
[study]
name = "tiny"
scene = "chute_small"
precision = "float64"
youngs_modulus = 1.0e7
duration = 1.25
every = 0.05
seeds = [1]

[[sets]]
group = "tiny"
h = [8]
d = [0.1]
theta = [22]
"""


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    """The tiny spec run by the command (``warpgran study``) with the serial runner: ~1 s of a 278-grain flow."""
    from warpgran import cli

    tmp = tmp_path_factory.mktemp("tiny")
    spec = tmp / "tiny.toml"
    spec.write_text(TINY)
    out = tmp / "study"
    rc = cli.main(["study", str(spec), "--out", str(out), "--runner", "serial", "--quiet"])
    return spec, out, rc


def test_study_solver_flags_reach_the_runner_and_a_runner_without_them_is_refused(tmp_path, monkeypatch):
    """``warpgran study --scheme fused --no-cell-list --no-graph``: the runner is called with those
    ``solver_options`` (over the environment's, as ``warpgran run``) and the run's summary records them; a runner
    that takes no ``solver_options`` is refused before anything is written."""
    import dataclasses

    from warpgran import cli
    from warpgran.solver import SolverOptions

    got = []

    def recording_runner(cases, *, device, workdir, progress=None, solver_options=None):
        got.append(solver_options)
        return fake_runner(cases, device=device, workdir=workdir, progress=progress)

    monkeypatch.setattr(sweep, "_runner", lambda name: recording_runner)
    monkeypatch.setenv("WARPGRAN_CELL_LIST", "1")  # the flag wins over the environment
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    out = tmp_path / "study"
    rc = cli.main(["study", str(spec), "--out", str(out), "--scheme", "fused", "--no-cell-list", "--no-graph",
                   "--no-analysis", "--quiet"])
    assert rc == 0
    want = SolverOptions(scheme="fused", cell_list=False, use_graph=False)
    assert got == [want]
    (rd,) = sorted((out / "runs").iterdir())
    assert json.loads((rd / "summary.json").read_text())["solver"] == dataclasses.asdict(want)
    assert cli.main(["study", str(spec), "--scheme", "nope"]) == 2  # argparse's choices
    with pytest.raises(ValueError, match="takes no solver_options"):
        sweep.run_sweep(small_spec(), out=tmp_path / "refused", runner=fake_runner, solver_options=want)
    assert not (tmp_path / "refused").exists()


def test_study_command_end_to_end_with_the_serial_runner(tiny_study):
    from warpgran import measure as ms

    spec, out, rc = tiny_study
    assert rc == 0
    (rd,) = sorted((out / "runs").iterdir())
    s = json.loads((rd / "summary.json").read_text())
    assert s["status"] == "done" and s["runner"] == "warpgran.studies.serial_runner.run_batch_serial"
    assert s["n_grains"] > 200 and s["steps"] > 0 and 0 < s["h_base"] < s["surface"]
    T1n = s["case"]["t1_nominal"]
    assert s["t_end"] == pytest.approx(1.25 * T1n, abs=0.05 * T1n)
    with np.load(rd / "vbar.npz") as z:
        t, v = z["times"], z["vbar"]
    assert t[0] == 0 and abs(v[0]) < 0.01 and v[-1] > 0.1  # accelerating from rest (at rest: |v| << sqrt(g d))
    profiles = ms.load_profiles(rd / "profiles.h5")
    assert len(profiles) == len(t) and profiles[-1].time == pytest.approx(t[-1])
    assert not (rd / "flow.ckpt.h5").exists() and not (rd / "prepared.npz").exists()
    study = json.loads((out / "t1_study.json").read_text())
    (row,) = study["rows"]
    assert row["status"] == "done" and row["steady"] is False and row["fitted"] is False  # 1.25 T1: not steady
    assert row["t1_measured"] is None and "not steady" in row["message"]
    assert row["beta"] > 0 and 0 < row["s"] < 1 and row["h_noslip"] > 0
    assert "not steady" in (out / "t1_study.md").read_text()
    # a rerun runs nothing (the finished run keeps its summary) and analyses again
    assert sweep.main([str(spec), "--out", str(out), "--runner", "serial", "--quiet"]) == 0
    assert json.loads((rd / "summary.json").read_text())["finished"] == s["finished"]


def test_serial_runner_cut_by_its_wall_limit_resumes_bit_for_bit(tiny_study, tmp_path):
    from warpgran.studies.serial_runner import run_batch_serial

    spec, out, _ = tiny_study
    (ref,) = sorted((out / "runs").iterdir())
    (case,) = sweep.expand(sweep.load_spec(spec), tmp_path)
    first = run_batch_serial([case], device="cpu", workdir=tmp_path, wall_limit=0.0, checkpoint_wall_s=None)
    assert first[0]["status"] == "incomplete" and (case["run_dir"] / "flow.ckpt.h5").exists()
    assert len(first[0]["times"]) == 2  # stopped at its first sample after the limit
    second = run_batch_serial([case], device="cpu", workdir=tmp_path)
    assert second[0]["status"] == "done"
    with np.load(ref / "vbar.npz") as z:
        assert np.array_equal(second[0]["times"], z["times"]) and np.array_equal(second[0]["vbar"], z["vbar"])
    third = run_batch_serial([case], device="cpu", workdir=tmp_path)  # finished: the stored result
    assert third[0]["wall_s"] == 0.0 and np.array_equal(third[0]["vbar"], second[0]["vbar"])
    shutil.rmtree(case["run_dir"])


def _stderr_lines(capsys) -> list[str]:
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines and all(ln.startswith("warpgran: ") for ln in lines), lines  # as every other command's
    assert "Traceback" not in "\n".join(lines)
    return lines


def test_an_unusable_batch_checkpoint_ends_the_study_with_exit_2_and_its_one_line_message(tmp_path, monkeypatch,
                                                                                        capsys):
    """A runner that meets a checkpoint or prepared state that cannot be used (CheckpointError) ends the study:
    exit 2 with that message (``warpgran: study: ...``), not failed runs nor a traceback."""
    from warpgran import cli
    from warpgran.checkpoint import CheckpointError

    def meets_a_corrupt_checkpoint(cases, *, device, workdir, progress=None, solver_options=None):
        raise CheckpointError(f"batch checkpoint {workdir}/batch.ckpt.npz is corrupt: (test)")

    monkeypatch.setattr(sweep, "_runner", lambda name: meets_a_corrupt_checkpoint)
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    rc = cli.main(["study", str(spec), "--out", str(tmp_path / "study"), "--quiet"])
    assert rc == 2
    last = _stderr_lines(capsys)[-1]
    assert last.startswith("warpgran: study: batch checkpoint ") and "batch.ckpt.npz is corrupt" in last
    assert not list((tmp_path / "study" / "runs").glob("*/summary.json"))  # no run marked failed for it


BATCH_TINY = TINY.replace('youngs_modulus = 1.0e7', 'youngs_modulus = 2.0e7\nbox_length = 12').replace(
    "h = [8]", "h = [4]").replace("duration = 1.25", "duration = 0.5")


def test_study_with_the_batch_runner_exit_3_when_cut_2_for_a_damaged_batch_checkpoint_then_0(tmp_path, capsys):
    """``warpgran study --runner batch``: cut by --wall-limit its runs are incomplete (exit 3); a truncated or changed ``batch.ckpt.npz`` is refused (exit 2, one line naming the file
    and saying to delete it); deleted, the batch restarts from its prepared state and finishes (exit 0)."""
    from warpgran import cli

    spec = tmp_path / "tiny.toml"
    spec.write_text(BATCH_TINY)
    out = tmp_path / "study"
    argv = ["study", str(spec), "--out", str(out), "--runner", "batch", "--quiet"]
    assert cli.main([*argv, "--wall-limit", "0.001"]) == 3
    assert any(": incomplete" in ln for ln in _stderr_lines(capsys))
    (ck,) = out.glob("work/batch-*/batch.ckpt.npz")
    good = ck.read_bytes()
    mid = len(good) // 2
    for bad, needle in ((good[:mid], "is unreadable"), (good[:mid] + bytes([good[mid] ^ 1]) + good[mid + 1:], "")):
        ck.write_bytes(bad)
        assert cli.main([*argv, "--no-analysis"]) == 2
        last = _stderr_lines(capsys)[-1]
        assert last.startswith(f"warpgran: study: batch checkpoint {ck} ") and needle in last, last
        assert "delete it to restart that batch" in last
    ck.unlink()
    assert cli.main([*argv, "--no-analysis"]) == 0
    (rd,) = sorted((out / "runs").iterdir())
    assert json.loads((rd / "summary.json").read_text())["status"] == "done"


def test_a_friction_set_is_one_more_dimension_and_shares_one_batch(tmp_path):
    data = {"study": {"name": "mu", "scene": "chute_small", "youngs_modulus": 1e7, "precision": "float64",
                      "duration": 3.0, "every": 0.1, "seeds": [1, 2]},
            "sets": [{"group": "friction", "h": [8], "d": [0.1], "theta": [22], "friction": [0.3, 0.5, 0.8]},
                     {"group": "scene's friction", "h": [8], "d": [0.1], "theta": [22]}]}
    spec = sweep.spec_from_dict(data, base_dir=ROOT)
    cases = sweep.expand(spec, tmp_path)
    assert len(cases) == 2 * 3 + 2 and len({c["run_id"] for c in cases}) == len(cases)
    mus = sorted({c.get("friction") for c in cases if c.get("friction") is not None})
    assert mus == [0.3, 0.5, 0.8]
    plain = [c for c in cases if c.get("friction") is None]
    assert all("_mu" not in c["run_id"] and "friction" not in sweep.identity(c) for c in plain)
    for c in cases:  # each scene carries its friction (the scene file's 0.5 where the set gives none)
        assert sweep.case_scene(c).material.friction == (c.get("friction") or 0.5)
    (batch,) = sweep.pack(cases, max_grains=10**6)  # one time step and one set of kernels: one batch
    assert len(batch) == len(cases)
    with pytest.raises(sweep.SpecError, match=r"sets\[0\]\.friction"):
        sweep.spec_from_dict({**data, "sets": [{**data["sets"][0], "friction": [0.0]}]}, base_dir=ROOT)
