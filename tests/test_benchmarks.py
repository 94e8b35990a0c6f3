"""benchmarks/targets.py, the table of issue 5's targets, on synthetic benchmark outputs (no timing here)."""

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _targets():
    spec = importlib.util.spec_from_file_location("targets", ROOT / "benchmarks" / "targets.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _bench(n, dim, prec, gs, us, ke=1e-6):
    return {"N": n, "dim": dim, "precision": prec, "features": "hertz_mindlin+history+rotation", "scheme": "two_pass",
            "grain_steps_per_s": gs, "us_per_step": us, "ke_over_mgd": ke}


def test_targets_table_meets_a_target_only_when_the_figure_reaches_the_goal(tmp_path):
    card = {"device": "card", "date": "2026-12-14"}
    (tmp_path / "bench2d.json").write_text(json.dumps({**card, "rows": [
        _bench(1_000_000, 2, "mixed", 6e9, 160.0),
        _bench(1_000_000, 2, "mixed", 9e9, 110.0, ke=0.5),  # not settled: does not count
        _bench(10_000, 2, "mixed", 9e9, 1.0)]}))  # too small: does not count
    (tmp_path / "bench_prec.json").write_text(json.dumps({**card, "rows": [
        _bench(1_000_000, 3, "float32", 1.9e9, 500.0), _bench(1_000_000, 3, "float64", 1e9, 1000.0)]}))
    (tmp_path / "vs_warp.json").write_text(json.dumps({**card, "rows": [
        {"code": "warp example_dem", "N": 65536, "grain_steps_per_s": 1e8},
        {"code": "warpgran", "N": 69000, "grain_steps_per_s": 8e8},
        {"code": "warp example_dem", "N": 589824, "grain_steps_per_s": 2e8},
        {"code": "warpgran", "N": 600000, "grain_steps_per_s": 9e8}]}))  # 4.5x: the worst size decides
    (tmp_path / "latency_probe.json").write_text(json.dumps({**card, "rows": [
        {"name": "drift kernel, graph", "us": 2.0},  # not a whole step: does not count
        {"name": "Solver.step per step, segment 1024, per_contact", "us": 6.7},
        {"name": "Solver.step per step, segment 64, two_pass", "us": 11.0}]}))
    (tmp_path / "headline_mixed.json").write_text(json.dumps({**card, "steps": 36625674, "wall_s": 288.8,
                                                              "precision": "mixed", "scheme": "per_contact",
                                                              "v_final": 8.97}))
    (tmp_path / "headline.json").write_text(json.dumps({**card, "steps": 36625674, "wall_s": 328.2,
                                                        "precision": "float64", "scheme": "per_contact",
                                                        "v_final": 9.05}))
    (tmp_path / "headline_f32.json").write_text(json.dumps({**card, "steps": 36625674, "wall_s": 250.0,
                                                            "precision": "float32", "scheme": "per_contact",
                                                            "v_final": 9.5}))  # biased velocities: not counted
    (tmp_path / "headline_short.json").write_text(json.dumps({**card, "steps": 1000, "wall_s": 1.0,
                                                              "scheme": "two_pass", "v_final": 0.1}))
    (tmp_path / "vs_lammps.json").write_text(json.dumps({**card, "lammps": {"grain_steps_per_s": 1e7},
                                                         "warpgran": {"grain_steps_per_s": 1.05e7,
                                                                      "mobile_grain_steps_per_s": 0.98e7}}))
    other = tmp_path / "other_card"  # a float32 row on another card must not pair with this card's float64
    other.mkdir()
    (other / "bench_prec.json").write_text(json.dumps({"device": "other", "date": "2026-12-14", "rows": [
        _bench(1_000_000, 3, "float32", 4e9, 250.0)]}))
    t12, t13, t2, t3, t4, t5, t6 = _targets().target_rows([tmp_path, other])  # in the order
    assert t12["met"] is True and t12["value"] == 6e9
    assert t2["met"] is False and abs(t2["value"] - 4.5) < 1e-12
    assert t3["met"] is False and t3["value"] == 6.7
    assert t4["met"] is True and t4["value"] == 288.8
    assert t5["met"] is False and abs(t5["value"] - 0.98) < 1e-12  # mobile grains only
    assert abs(t6["value"] - 2.0) < 1e-12 and "other" not in t6["source"]
    assert t6["met"] is None and t6["reported"]  # a cost without a goal is reported, never "met"
    assert not any(t["reported"] for t in (t12, t13, t2, t3, t4, t5))
    assert t13["value"] == 4e9 and t13["met"] is True  # the other card's 3D bed counts for target 1


def test_dask_check_bound_is_the_longest_first_schedule_and_bits_are_compared_exactly(tmp_path):
    import numpy as np

    spec = importlib.util.spec_from_file_location("dask_check", ROOT / "benchmarks" / "dask_check.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    times = [2.56] * 4 + [1.66] * 4  # the batches of studies/specs/dask_gpu.toml, in 1e6 steps
    assert mod.greedy_makespan(times, 1) == sum(times)
    assert mod.greedy_makespan(times, 4) == 2.56 + 1.66  # one of each per worker: the speed-up bound is 4
    assert mod.greedy_makespan(times, 8) == 2.56  # the longest batch bounds 8 workers: 16.88 / 2.56 = 6.6
    assert mod.greedy_makespan([3.0, 3.0, 2.0, 2.0, 2.0], 2) == 7.0  # longest first, not the optimum (6)
    v = np.linspace(0.0, 1.0, 11)
    for name, vb in (("a", v), ("b", v.copy()), ("c", np.nextafter(v, 2.0))):
        (tmp_path / name).mkdir()
        np.savez(tmp_path / name / "vbar.npz", times=v, vbar=vb)
    assert mod.vbar_same_bits(tmp_path / "a", tmp_path / "b")
    assert not mod.vbar_same_bits(tmp_path / "a", tmp_path / "c")  # one ulp apart: not the same bits


def test_every_mutation_of_the_mutation_check_applies_to_the_tree_once():
    """benchmarks/mutate.py: each mutation's text occurs exactly once in its file (a refactor that moves or
    rewrites a formula must move its mutation too, or the check silently reports it 'not applied')."""
    spec = importlib.util.spec_from_file_location("mutate", ROOT / "benchmarks" / "mutate.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    counts = {name: (ROOT / rel).read_text().count(old) for name, rel, old, _, _ in mod.MUTATIONS}
    assert {k: n for k, n in counts.items() if n != 1} == {}


def test_trade_archive_packs_the_finished_variants_with_the_later_folder_winning(tmp_path):
    """benchmarks/trade_archive.py: a fresh GPU machine gets the committed rows (it skips those variants); a variant
    rerun later replaces the earlier rows, one whose rows failed runs again, set-aside rows stay out."""
    import tarfile

    spec = importlib.util.spec_from_file_location("trade_archive", ROOT / "benchmarks" / "trade_archive.py")
    ta = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ta)
    old, new = tmp_path / "old", tmp_path / "new"
    old.mkdir()
    new.mkdir()
    done = lambda tag: json.dumps([{"status": "done", "tag": tag}])  # noqa: E731
    (old / "reference.json").write_text(done("old"))
    (old / "dt0.3.json").write_text(done("old"))
    (old / "viscous.json").write_text(json.dumps([{"status": "failed"}]))
    (new / "reference.json").write_text(done("new"))
    (new / "reference_before_rerun.json").write_text(done("old"))
    (new / "dt0.3.json").write_text(json.dumps([{"status": "incomplete"}]))
    out = tmp_path / "a.tgz"
    assert ta.main([str(old), str(new), "--out", str(out)]) == 0
    with tarfile.open(out) as tar:
        names = sorted(tar.getnames())
        ref = json.load(tar.extractfile("./h24_th20/reference/rows.json"))
    assert names == ["./h24_th20/reference/rows.json"] and ref[0]["tag"] == "new"
