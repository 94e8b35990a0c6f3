"""The flow-level trade study of studies/speed_accuracy.py (issue 16): its case lists, and its analysis (errors
against the reference with the seed spread as noise floor, Pareto front, tables, figure) on synthetic rows."""

import importlib
import math

import numpy as np
import pytest


@pytest.fixture(scope="module")
def study():
    return importlib.import_module("warpgran.studies.speed_accuracy")


def test_variants_cover_every_knob_value_of_the_issue_one_knob_at_a_time(study):
    variants = study.knob_variants()
    names = [v["variant"] for v in variants]
    assert len(set(names)) == len(names) and names[0] == "reference"
    seen = {}
    for v in variants:
        for k, val in v["knobs"].items():
            seen.setdefault(k, set()).add(val)
        changed = {k for k in v["knobs"] if v["knobs"][k] != study.REFERENCE[k]}
        assert changed <= set(v["changed"]) and (changed or v["variant"] == "reference")
        # one knob at a time, except E with its damping rule, and the scene presets (several knobs, as shipped)
        if v["variant"].startswith("preset_"):
            from warpgran import scene as sc

            keys = sc.preset(v["variant"][len("preset_"):])
            assert {v["knobs"][k] for k in changed} <= {x for kv in keys.values() for x in kv.values()} and changed
            continue
        assert len(changed) <= 1 or changed == {"youngs_modulus", "damping_rule"}
    assert seen["youngs_modulus"] == {1e7, 2e7, 1e8, 1e9, 1.31e10}  # the issue's, and chute_small's 2e7
    replica = next(v for v in variants if v["variant"] == study.REPLICA)  # the reference again, chaos apart
    assert replica["changed"] == {"dt_factor": pytest.approx(0.1 * (1 + 1e-6), rel=1e-12)}
    assert replica["prepare_knobs"] == study.REFERENCE  # paired with the reference: the same layers
    assert {f for f in seen["dt_factor"] if abs(f / 0.1 - 1) > 1e-5} | {0.1} == {0.05, 0.1, 0.2, 0.3}
    assert seen["precision"] == {"float32", "mixed", "float64"}
    assert seen["damping_rule"] == {"fixed", "restitution"}
    assert seen["tangential"] == {"history", "viscous"} and seen["tangential_stiffness"] == {"paper", "mindlin"}
    assert seen["rotation"] == {True, False} and seen["inertia"] == {"sphere", "disk"}
    assert seen["base_spacing"] == {1.0, 1.5, 1.6} and seen["base_jitter"] == {0.0, 0.3, 0.6}
    softened = {(v["knobs"]["youngs_modulus"], v["knobs"]["damping_rule"]) for v in variants}
    assert {(E, r) for E in (1e7, 1e8, 1e9) for r in ("fixed", "restitution")} <= softened


@pytest.mark.parametrize("scene_key", ["h96_th17", "h24_th20", "h12_th22"])
def test_every_case_is_a_valid_scene_with_its_knobs(study, scene_key, tmp_path):
    from warpgran.batch import case_scene

    cases = study.knob_cases(scene_key, tmp_path, seeds=(1, 2))
    assert len(cases) == 2 * len(study.knob_variants())
    assert len({str(c["run_dir"]) for c in cases}) == len(cases)
    for c in cases:
        s = case_scene(c)
        for knob, (sec, key) in study.KNOB_KEYS.items():
            want = {**study.REFERENCE, **c["changed"]}[knob]
            assert getattr(getattr(s, sec), key) == want
        assert s.packing.height == study.SCENES[scene_key]["h"] and s.gravity.theta == study.SCENES[scene_key]["theta"]
        assert s.box.length == study.SCENES[scene_key].get("box_length", 96.0)
    # seeds of one variant share a batch; variants with another dt or contact law do not
    groups = study.batch_groups(cases)
    assert all(len({c["variant"] for c in g}) >= 1 and len(g) % 2 == 0 for g in groups)
    assert len(groups) >= len(study.knob_variants()) - 2


def _synthetic_rows(rng):
    """reference: T1 10 s with 2 % seed spread; 'soft': T1 +10 %, 4x cheaper; 'same': within the noise, 2x cheaper."""
    rows = []
    truth = {"reference": (10.0, 0.2, 1.0, 8.0), "soft": (11.0, 0.25, 0.25, 9.0), "same": (10.05, 0.2, 0.5, 8.0)}
    for variant, (t1, i_inf, cost, vs) in truth.items():
        for k in range(3):
            rows.append({"scene_key": "h96_th17", "variant": variant, "changed": {} if variant == "reference" else
                         {"knob": variant}, "T1": t1 * (1 + 0.02 * (k - 1)), "I_inf": i_inf * (1 + 0.01 * (k - 1)),
                         "v_surface": vs, "wall_per_sim_s": cost, "steps_per_sim_s": 1 / cost})
    return rows


def test_errors_against_the_reference_with_its_seed_spread_as_noise_floor(study):
    errors = {r["variant"]: r for r in study.errors_against_reference(study.summarize(_synthetic_rows(None)))}
    assert errors["soft"]["T1"]["error"] == pytest.approx(0.1)
    assert errors["soft"]["speedup"] == pytest.approx(4.0)
    floor = np.std([9.8, 10.0, 10.2], ddof=1) / 10.0
    assert errors["soft"]["T1"]["noise_floor"] == pytest.approx(floor)
    assert errors["soft"]["T1"]["resolved"] and not errors["same"]["T1"]["resolved"]
    assert errors["soft"]["T1"]["uncertainty"] == pytest.approx(math.hypot(0.22 / math.sqrt(3), 0.2 / math.sqrt(3)) / 10)
    assert errors["reference"]["T1"]["error"] == 0.0
    with pytest.raises(KeyError, match="no reference"):
        study.errors_against_reference(study.summarize([r for r in _synthetic_rows(None) if r["variant"] != "reference"]))


def test_pareto_front_keeps_the_points_nothing_beats_in_cost_and_error(study):
    pts = [(1.0, 0.0), (0.5, 0.01), (0.25, 0.1), (0.5, 0.2), (2.0, 0.05), (0.25, -0.05)]
    assert study.pareto_front(pts) == [5, 1, 0]


def test_tables_name_the_cheapest_variant_within_each_tolerance(study):
    errors = study.errors_against_reference(study.summarize(_synthetic_rows(None)))
    table = study.markdown_table(errors)
    assert table.count("\n") == 2 + 3 and "+10.0 ±" in table and "(noise)" in table
    assert study.cheapest_within(errors, "T1", 0.05, scene="h96_th17")["variant"] == "same"
    assert study.cheapest_within(errors, "T1", 0.15, scene="h96_th17")["variant"] == "soft"
    assert study.cheapest_within(errors, "T1", 0.001, scene="h96_th17")["variant"] == "reference"
    # a mean inside the band is not enough: 'soft' (+10 % +- 1.6 %) is not within 11 % at one standard error
    soft = next(r for r in errors if r["variant"] == "soft")["T1"]
    assert abs(soft["error"]) < 0.11 < abs(soft["error"]) + soft["uncertainty"]
    assert study.cheapest_within(errors, "T1", 0.11, scene="h96_th17")["variant"] == "same"
    values = study.values_table(study.summarize(_synthetic_rows(None)), metrics=("T1",)).splitlines()
    assert values[2].startswith("| h96_th17 | reference | 3 | 10 ± 0.2 |") and len(values) == 2 + 3
    within = study.within_table(errors, tolerances=(0.05, 0.15))
    assert "| h96_th17 | 5 % | same |" in within and "| h96_th17 | 15 % | soft |" in within


def test_pareto_figure_is_written(study, tmp_path):
    pytest.importorskip("matplotlib")
    errors = study.errors_against_reference(study.summarize(_synthetic_rows(None)))
    path = study.pareto_figure(errors, tmp_path / "pareto.png")
    assert path.stat().st_size > 1000


def test_measure_run_recovers_t1_of_an_exponential_approach(study):
    t = np.linspace(0.0, 50.0, 126)
    v = 9.0 * (1.0 - np.exp(-t / 10.0))
    m = study.measure_run({"times": t.tolist(), "vbar": v.tolist(), "duration": 50.0, "dt": 1e-5, "wall_s": 100.0})
    assert m["T1"] == pytest.approx(10.0, rel=1e-3)  # v_inf free: the tail mean of v alone is 1.4 % short of it
    assert m["steps_per_sim_s"] == pytest.approx(1e5) and m["wall_per_sim_s"] == pytest.approx(2.0)
    assert math.isnan(m["I_inf"])  # no profiles file


def test_measure_run_gives_the_rheology_and_steady_state_of_the_theorys_own_flow(study, tmp_path):
    """On the series solution of Eqs. (9)-(14) written as a run (the T1 study's synthetic run: mu = tan(theta_r)
    + beta I exactly, beta = 0.8, theta_r = 15 deg, s = 0.8, 6 T1 long), the trade study's measures are the
    theory's: T1 of Eq. 13, beta, tan(theta_r), s, and a steady last fifth; cut at 2 T1 it is not steady."""
    from test_t1_analysis import _theory_run

    run, T1 = _theory_run(tmp_path)
    with np.load(run / "vbar.npz") as z:
        t, v = z["times"], z["vbar"]
    row = {"times": t.tolist(), "vbar": v.tolist(), "duration": float(t[-1]), "dt": 1e-4, "wall_s": 1.0,
           "run_dir": str(run), "t1_paper": T1}
    m = study.measure_run(row)
    assert m["T1"] == pytest.approx(T1, rel=0.03)
    assert m["beta"] == pytest.approx(0.8, rel=0.02)
    assert m["tan_theta_r"] == pytest.approx(math.tan(math.radians(15.0)), rel=0.02)
    assert m["s"] == pytest.approx(0.8)
    I_inf = (math.tan(math.radians(22.0)) - math.tan(math.radians(15.0))) / 0.8
    assert m["I_inf"] == pytest.approx(I_inf, rel=0.1)  # depth average of the discrete profile
    assert abs(m["v_rise"]) < 0.02
    short = t <= 2.0 * T1
    cut = study.measure_run(dict(row, times=t[short].tolist(), vbar=v[short].tolist(), duration=2.0 * T1))
    assert cut["v_rise"] > 0.02  # still accelerating over its last fifth


def test_a_variant_that_cannot_prepare_is_a_failed_row_named_in_the_table_and_the_study_goes_on(study, tmp_path,
                                                                                                 monkeypatch):
    """On an H100 (2026-12-22) the float32 variant's layers did not settle (prepare_batch's RuntimeError) and the
    whole trade study stopped with it; now the variant's rows say failed, with the engine's message."""
    import json

    import warpgran.batch as wb

    pick = [v for v in study.knob_variants() if v["variant"] in ("reference", "E1e7_fixed", "precision_float32")]
    cases = study.knob_cases("h24_th20", tmp_path, seeds=(1, 2), variants=pick)
    prepared_as = []

    def fake_run_batch(group, **kw):
        if group[0]["variant"] == "E1e7_fixed":
            raise wb.PreparationError("prepare_batch: not at rest after 29.1 s: the drag brings K to ...")
        return [dict(status="done", message="", times=[0.0], vbar=[0.0], wall_s=1.0) for _ in group]

    monkeypatch.setattr(wb, "run_batch", fake_run_batch)
    def fake_prepare_as(group, **kw):
        import time

        prepared_as.append(group[0]["variant"])
        time.sleep(0.05)
        return 0.05

    monkeypatch.setattr(study, "prepare_as", fake_prepare_as)
    rows = study.run_knobs(cases, device="cpu", out=tmp_path)
    status = {(r["variant"], r["seed"]): r["status"] for r in rows}
    assert status == {("reference", 1): "done", ("reference", 2): "done", ("E1e7_fixed", 1): "failed",
                      ("E1e7_fixed", 2): "failed", ("precision_float32", 1): "done", ("precision_float32", 2): "done"}
    assert prepared_as == ["precision_float32"]  # only the knobs of the flow start from the reference's layers
    wall = {(r["variant"], r["seed"]): r["wall_s"] for r in rows}
    assert wall[("precision_float32", 1)] >= 1.05 and wall[("reference", 1)] == 1.0  # preparation counted
    saved = json.loads((tmp_path / "h24_th20" / "E1e7_fixed" / "rows.json").read_text())
    assert all(r["status"] == "failed" and "not at rest" in r["message"] for r in saved)
    table = study.failed_table([r for r in rows if r["status"] == "failed"])
    assert "E1e7_fixed" in table and "1,2" in table and "not at rest" in table and "reference" not in table
    assert study.failed_table([]) == ""


def test_a_precision_variant_starts_from_layers_prepared_in_the_reference_precision(study, tmp_path):
    from warpgran.batch import run_batch
    from warpgran.chute import load_prepared

    cases = [dict(h=4, d=0.1, theta=22, seed=s, youngs_modulus=2.0e7, precision="float32", duration=0.1,
                  every=0.05, box_length=12, run_dir=tmp_path / f"r{s}", prepare_overrides={},
                  prepare_precision="float64") for s in (1, 2)]
    study.prepare_as(cases, device="cpu")
    for c in cases:
        z = load_prepared(c["run_dir"] / "prepared.npz")
        assert z["scene"]["scene"]["precision"] == "float64" and z["meta"]["prepared_as"] == "reference"
        assert z["meta"]["ke_ratio"] < 1e-6
    rows = run_batch(cases, device="cpu", workdir=tmp_path / "w")  # finds them: no preparation of its own
    assert [r["status"] for r in rows] == ["done", "done"] and rows[0]["vbar"][-1] > 0.0


def test_a_variant_started_from_the_references_layers_is_compared_seed_by_seed(study):
    """The seeds' realisations cancel in paired differences: a +3 % shift under a 10 % seed spread is resolved when
    the variant started from the reference's layers, and lost in the noise when it sedimented its own."""
    ref_t1 = {1: 9.0, 2: 10.0, 3: 11.0}
    rows = []
    for seed, t1 in ref_t1.items():
        base = {"scene_key": "h24_th20", "seed": seed, "I_inf": 0.1, "wall_per_sim_s": 1.0, "steps_per_sim_s": 1.0}
        rows.append({**base, "variant": "reference", "changed": {}, "T1": t1})
        shift = 1.03 + 0.002 * (seed - 2)
        rows.append({**base, "variant": "dt0.3", "changed": {"dt_factor": 0.3}, "T1": t1 * shift,
                     "prepare_overrides": {}})
        rows.append({**base, "variant": "own_layers", "changed": {"x": 1}, "T1": t1 * shift})
    errors = {e["variant"]: e for e in study.errors_against_reference(study.summarize(rows), metrics=("T1",))}
    paired, own = errors["dt0.3"]["T1"], errors["own_layers"]["T1"]
    assert paired["paired"] and not own["paired"] and not errors["reference"]["T1"]["paired"]
    assert paired["error"] == pytest.approx(0.03, abs=1e-3) and own["error"] == pytest.approx(0.03, abs=1e-3)
    assert paired["uncertainty"] < 0.004 < 0.05 < own["uncertainty"]
    assert paired["resolved"] and not own["resolved"]
    assert "(paired)" in study.markdown_table(list(errors.values()), metrics=("T1",))


def test_flow_knobs_start_from_the_references_layers_and_layer_knobs_prepare_their_own(study, tmp_path):
    cases = study.knob_cases("h24_th20", tmp_path, seeds=(1,))
    by = {c["variant"]: c for c in cases}
    for v in ("dt0.05", "dt0.3", "precision_float32", "preset_balanced", "tangential_viscous", study.REPLICA):
        assert by[v]["prepare_overrides"] == study.overrides_of(study.REFERENCE)
        assert by[v]["prepare_precision"] == study.REFERENCE["precision"]
    for v in ("reference", "E1e8_fixed", "inertia_disk", "kt_mindlin", "preset_fast"):
        assert "prepare_overrides" not in by[v]


def test_the_command_line_runs_only_the_variants_named_and_the_reference(study, tmp_path, monkeypatch, capsys):
    seen = []
    monkeypatch.setattr(study, "run_knobs", lambda cases, **kw: seen.extend(cases) or [])
    study.main(["--knobs", "h96_th17", "--variants", "dt0.3,preset_balanced", "--seeds", "1,2", "--out",
                str(tmp_path)])
    assert sorted({c["variant"] for c in seen}) == ["dt0.3", "preset_balanced", "reference"] and len(seen) == 6
    with pytest.raises(SystemExit):
        study.main(["--knobs", "h96_th17", "--variants", "dt0.4", "--out", str(tmp_path)])
    assert "unknown ['dt0.4']" in capsys.readouterr().err


def test_flow_knob_variants_copy_the_references_prepared_layers_where_they_exist(study, tmp_path):
    """Not sedimented again: the reference's own files (the same layers), with the preparation time they cost."""
    def cases(variant, precision):
        return [dict(h=4, d=0.1, theta=22, seed=s, youngs_modulus=2.0e7, precision=precision, duration=0.1,
                     every=0.05, box_length=12, run_dir=tmp_path / "h4" / variant / f"r{s}", prepare_overrides={},
                     prepare_precision="float64") for s in (1, 2)]

    first = study.prepare_as(cases("reference", "float64"), device="cpu")  # sediments
    assert first > 0.0
    again = study.prepare_as(cases("precision_float32", "float32"), device="cpu")  # copies
    assert again == pytest.approx(first)
    for s in (1, 2):
        ref = (tmp_path / "h4" / "reference" / f"r{s}" / "prepared.npz").read_bytes()
        assert (tmp_path / "h4" / "precision_float32" / f"r{s}" / "prepared.npz").read_bytes() == ref
    assert study.prepare_as(cases("precision_float32", "float32"), device="cpu") == 0.0  # already there


def _paired_rows(ref_t1: dict, diffs: dict) -> list[dict]:
    """Rows of a reference and of paired variants (started from its layers) whose T1 differs from the reference's
    by ``diffs[variant][seed]`` (relative to the reference mean)."""
    mu0 = float(np.mean(list(ref_t1.values())))
    base = {"scene_key": "h24_th20", "wall_per_sim_s": 1.0, "steps_per_sim_s": 1.0}
    rows = [{**base, "variant": "reference", "changed": {}, "seed": k, "T1": t} for k, t in ref_t1.items()]
    for variant, dv in diffs.items():
        rows += [{**base, "variant": variant, "changed": {"dt_factor": 0.3}, "seed": k, "prepare_overrides": {},
                  "T1": ref_t1[k] + dv[k] * mu0} for k in ref_t1]
    return rows


def test_a_paired_variant_whose_three_seeds_happen_to_agree_gets_the_scenes_pooled_trajectory_noise(study):
    """With 3 seeds a variant's own spread of paired differences has 2 degrees of freedom: 'lucky' differs from the
    reference by +5 % on every seed (sd 0) while 'spread' scatters by 10 %; the trajectory noise is one property of
    the scene, estimated from both (4 degrees of freedom), so +5 % is not a resolved error."""
    rows = _paired_rows({1: 10.0, 2: 10.5, 3: 9.5}, {"lucky": {1: 0.05, 2: 0.05, 3: 0.05},
                                                      "spread": {1: -0.1, 2: 0.0, 3: 0.1}})
    summary = study.summarize(rows, metrics=("T1",))
    assert study.pooled_paired_spread(summary, metrics=("T1",))[("h24_th20", "T1")] == pytest.approx(
        (math.sqrt(0.02 / 4), 4))
    errors = {e["variant"]: e["T1"] for e in study.errors_against_reference(summary, metrics=("T1",))}
    lucky = errors["lucky"]
    assert lucky["paired"] and lucky["error"] == pytest.approx(0.05) and lucky["dof"] == 4
    assert lucky["noise_floor"] == pytest.approx(math.sqrt(0.005))
    assert lucky["uncertainty"] == pytest.approx(math.sqrt(0.005 / 3))
    assert not lucky["resolved"]  # its own sd (0) would have called +5 % +- 0 % a measured error
    assert errors["spread"]["uncertainty"] == pytest.approx(lucky["uncertainty"])


def test_a_layer_that_does_not_flow_has_no_t1_and_the_tables_say_at_rest(study):
    """Rotation off at 20 deg on the card: the layer slipped for an instant and stayed at rest; an exponential fitted
    to that gave "T1 = 1.1 s, beta = 3.3". A run at rest has no transient to fit: T1 and the rheology are NaN,
    I_inf = 0 stays a measurement, and the tables say "at rest"."""
    t = np.linspace(0.0, 20.0, 121)
    still = np.where((t > 1.0) & (t < 2.0), 0.3, 0.0)
    moving = 2.7 * (1.0 - np.exp(-t / 5.0))
    rows = []
    for variant, v in (("reference", moving), ("rotation_off", still)):
        for seed in (1, 2, 3):
            m = study.measure_run({"times": t.tolist(), "vbar": (v * (1 + 0.01 * seed)).tolist(), "d": 0.1,
                                   "duration": 20.0, "dt": 1e-5, "wall_s": 10.0})
            rows.append({"scene_key": "h24_th20", "variant": variant, "seed": seed,
                         "changed": {} if variant == "reference" else {"rotation": False}, **m})
    by = {(r["variant"], r["seed"]): r for r in rows}
    assert by[("reference", 1)]["flowing"] and by[("reference", 1)]["T1"] == pytest.approx(5.0, rel=1e-3)
    assert not by[("rotation_off", 1)]["flowing"] and math.isnan(by[("rotation_off", 1)]["T1"])
    summary = study.summarize(rows, metrics=("T1",))
    errors = study.errors_against_reference(summary, metrics=("T1",))
    off = next(e for e in errors if e["variant"] == "rotation_off")["T1"]
    assert off["at_rest"] and math.isnan(off["error"])
    assert "| rotation_off | rotation=False | 0.5 | 1.00 | at rest |" in study.markdown_table(errors, metrics=("T1",))
    assert "| h24_th20 | rotation_off | 3 | at rest |" in study.values_table(summary, metrics=("T1",))


def test_a_rerun_reports_whether_it_reproduced_the_runs_it_replaced(study, tmp_path, capsys):
    """TRADE_RERUN=reference on the card sets the old rows aside: the same layers on a deterministic card and the
    same code give the same v(t) bit for bit, and a change shows as the first sample that differs."""
    import json

    t = np.linspace(0.0, 20.0, 41)
    v = 2.7 * (1.0 - np.exp(-t / 5.0))
    w = tmp_path / "h24_th20" / "reference"
    w.mkdir(parents=True)
    row = lambda seed, vb: {"status": "done", "seed": seed, "times": t.tolist(), "vbar": vb.tolist(), "d": 0.1}
    w.joinpath("rows_before_rerun.json").write_text(json.dumps([row(1, v), row(2, v), row(3, v)]))
    changed = v.copy()
    changed[7:] *= 1.01
    atomics = v + 4e-15 * np.sign(np.sin(7 * t))  # a sum in another order: round-off, not bit for bit
    w.joinpath("rows.json").write_text(json.dumps([row(1, v), row(2, changed), row(3, atomics)]))
    got = {r["seed"]: r for r in study.rerun_agreement(tmp_path)}
    assert got[1]["identical"] and got[1]["first_difference"] is None and got[1]["max_abs_difference"] == 0.0
    assert not got[2]["identical"] and got[2]["first_difference"] == 7 and not got[2]["equal_to_roundoff"]
    assert got[1]["equal_to_roundoff"] and got[3]["equal_to_roundoff"] and not got[3]["identical"]
    assert got[2]["first_difference_t"] == pytest.approx(t[7])
    study.main(["--compare-rerun", str(tmp_path)])
    out = capsys.readouterr().out
    assert "reference seed 1: identical" in out and "reference seed 2: differ from sample 7" in out


def test_the_replicas_whole_difference_is_noise_its_mean_included(study):
    """The replica is the reference again (its time step changed by 1 ppm): on the CPU at 12 d its four seeds all
    came out below the reference's T1 (-8 to -36 %). Its spread about its own mean would call that -27 % a measured
    error; its true difference is zero, so its differences count whole (mean included) in the noise floor."""
    diffs = {1: -0.29, 2: -0.08, 3: -0.36, 4: -0.35}
    rows = _paired_rows({1: 2.64, 2: 1.93, 3: 4.22, 4: 2.73}, {study.REPLICA: diffs})
    summary = study.summarize(rows, metrics=("T1",))
    sd, dof = study.pooled_paired_spread(summary, metrics=("T1",))[("h24_th20", "T1")]
    assert dof == 4 and sd == pytest.approx(math.sqrt(sum(d * d for d in diffs.values()) / 4))
    replica = next(e for e in study.errors_against_reference(summary, metrics=("T1",))
                   if e["variant"] == study.REPLICA)["T1"]
    assert replica["error"] == pytest.approx(np.mean(list(diffs.values())))
    assert not replica["resolved"]  # about its mean the spread is 0.13: -0.27 would have been "resolved"
    assert np.std(list(diffs.values()), ddof=1) < abs(replica["error"])
    # beside variants whose differences are small, the pooled floor drops below the replica's mean (as on the
    # card: -16 % against 13 %): still not a resolved error, and the table says why
    rows = _paired_rows({1: 2.64, 2: 1.93, 3: 4.22, 4: 2.73},
                        {study.REPLICA: diffs, **{f"v{k}": {1: 0.01, 2: -0.01, 3: 0.0, 4: 0.01} for k in range(4)}})
    errs = study.errors_against_reference(study.summarize(rows, metrics=("T1",)), metrics=("T1",))
    rep = next(e for e in errs if e["variant"] == study.REPLICA)["T1"]
    assert abs(rep["error"]) > rep["noise_floor"] and not rep["resolved"] and rep["replica"]
    assert "(replica: chaos only)" in study.markdown_table(errs, metrics=("T1",))


def test_a_t1_fit_the_record_does_not_constrain_is_not_a_measurement(study):
    """On the CPU at 12 d one run plateaued and then rose again late in its record; v_inf free, the fit said
    T1 = 343 +- 1779 s, and that one number put the variant's T1 error at +3036 %. A fit whose own standard error
    exceeds half of T1 gives NaN; a record that does approach its plateau keeps its T1."""
    t = np.linspace(0.0, 20.4, 351)
    late_rise = (1.0 - np.exp(-t / 1.5)) + np.where(t > 13.0, 0.06 * (t - 13.0), 0.0)
    row = {"times": t.tolist(), "vbar": late_rise.tolist(), "d": 0.1, "duration": 20.4, "dt": 1e-5, "wall_s": 1.0}
    assert math.isnan(study.measure_run(row)["T1"])
    steady = 1.3 * (1.0 - np.exp(-t / 3.0))
    assert study.measure_run({**row, "vbar": steady.tolist()})["T1"] == pytest.approx(3.0, rel=1e-3)


def test_rows_whose_profiles_stayed_on_another_machine_take_their_profile_metrics_from_the_earlier_runs_file(
        study, tmp_path):
    """A card run's HDF5 profiles may not come back (only its rows and runs.json are committed): analysing those rows
    beside new runs takes I_inf, v_surface, s, beta and tan(theta_r) from the earlier runs file, says so per run,
    and still fits T1 from the row's own v(t); a row with profiles or with no earlier entry is not touched."""
    import json

    t = np.linspace(0.0, 20.0, 81)
    v = 2.7 * (1.0 - np.exp(-t / 4.0))
    row = lambda variant, seed: {"status": "done", "seed": seed, "times": t.tolist(), "vbar": v.tolist(), "d": 0.1,
                                 "duration": 20.0, "dt": 1e-5, "wall_s": 40.0, "scene_key": "h24_th20",
                                 "variant": variant, "changed": {}, "run_dir": str(tmp_path / "gone" / f"{variant}_{seed}")}
    for variant in ("reference", "dt0.3"):
        w = tmp_path / "h24_th20" / variant
        w.mkdir(parents=True)
        w.joinpath("rows.json").write_text(json.dumps([row(variant, 1), row(variant, 2)]))
    before = tmp_path / "runs_before.json"
    before.write_text(json.dumps({"runs": [
        {"scene_key": "h24_th20", "variant": "reference", "seed": 1, "status": "done", "I_inf": 0.05,
         "v_surface": 3.0, "s": 0.8, "beta": 1.2, "tan_theta_r": 0.26, "T1": 999.0},
        {"scene_key": "h24_th20", "variant": "reference", "seed": 2, "status": "done", "I_inf": 0.04,
         "v_surface": 2.0, "s": 0.8, "beta": None, "tan_theta_r": None},  # a NaN written as null (at rest)
        {"scene_key": "h24_th20", "variant": "dt0.3", "seed": 1, "status": "failed", "I_inf": 0.07}]}))
    runs = tmp_path / "runs.json"
    study.analyze(tmp_path, runs=runs, measured_before=before)
    got = {(r["variant"], r["seed"]): r for r in json.loads(runs.read_text())["runs"]}
    ref1 = got[("reference", 1)]
    assert ref1["I_inf"] == 0.05 and ref1["beta"] == 1.2 and ref1["profile_metrics_from"] == str(before)
    assert ref1["T1"] == pytest.approx(4.0, rel=1e-3)  # from its own v(t), not the earlier file's 999
    ref2 = got[("reference", 2)]  # null read back as NaN: the summary's means skip it
    assert ref2["I_inf"] == 0.04 and ref2["beta"] is None
    for key in (("dt0.3", 1), ("dt0.3", 2)):  # no earlier done entry: NaN, not borrowed
        assert got[key]["I_inf"] is None and "profile_metrics_from" not in got[key]  # NaN is written as null
