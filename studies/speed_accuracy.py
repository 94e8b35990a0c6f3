"""Speed against accuracy: what each knob costs and buys (a study, not a test).

    python -m warpgran.studies.speed_accuracy [--device cpu] [--json out.json]

Contact level (the default command). Knobs, each varied alone around the paper's defaults:
* time.dt_factor (dt in units of d sqrt(rho/E)): error of a head-on Hertz impact (max overlap and contact
  duration against Hertz theory, restitution of the paper's damping at 1 m/s against the finest dt), and the
  steps one simulated second costs;
* material.youngs_modulus (softened grains): overlap of a settled 12 d layer (max xi/d) and steps per simulated
  second at the paper's dt_factor;
* neighbors.skin: neighbour rebuilds and grain-steps/s on the demo flow;
* scene.precision: velocity gained in free flight down a 17 deg slope at the paper's dt against g sin(theta) t, at
  1 and 9 m/s (the rounding bias of float32 velocities), and grain-steps/s on the demo flow. Settling to rest in
  each precision: benchmarks/precision_settle.py.

Flow level (issue 16, the trade study; runs on a GPU):

    python -m warpgran.studies.speed_accuracy --knobs h96_th17 --device cuda:0 --out results/sa [--wall 500] [--seeds 1,2,3]
        [--variants dt0.3,E1e9_fixed,preset_balanced]
    python -m warpgran.studies.speed_accuracy --analyze results/sa [--figure pareto.png] [--table table.md] [--runs runs.json]

``knob_variants()`` lists the variants, each changing one knob (E with both damping rules together) from the
reference: quartz E = 1.31e10 Pa, damping rule fixed, dt factor 0.1, float64, history friction, paper k_t,
rotation on, sphere inertia. E in {1e7, 2e7, 1e8, 1e9, 1.31e10} Pa x {fixed, restitution}; dt factor in {0.05, 0.1,
0.2, 0.3}; precision float32 / mixed / float64; tangential history / viscous; tangential_stiffness paper / mindlin;
rotation on / off; 2D inertia sphere / disk; base spacing 1.5 / 1.0 / 1.6 d and jitter 0.3 / 0 / 0.6 d. ``knob_cases`` makes the runs of one scene (``SCENES``: h = 96 d at
17 deg, h = 24 d at 20 deg, on the paper's 96 d box; h = 12 d at 22 deg on chute_small's 32 d box) for each variant and seed; ``run_knobs`` runs them in batches
(``warpgran.batch.run_batch``: one batch per batch key, i.e. the seeds of a variant together), resumable.
``measure_run`` turns a run into T1 (v_inf free, from 0.25 T1), beta and tan(theta_r) (depth-averaged mu(I) from
0.1 T1), I_inf, v_surface and s (profiles of the last fifth), and whether it was steady there;
``errors_against_reference`` gives each variant's relative error against the reference's seed mean, with the
reference's seed-to-seed spread as noise floor; ``pareto_front``, ``pareto_figure``, ``markdown_table`` and
``cheapest_within`` present them.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import warp as wp

from warpgran.chute import V_STOP_FLOOR
from warpgran.paths import write_json



def dt_rows(device):
    from warpgran import contact as ct
    from warpgran import verify

    mat = dict(youngs_modulus=1.31e10, poisson_ratio=0.235, density=2500.0)
    R, v = 0.05, 1.0
    m = 4 / 3 * math.pi * R**3 * mat["density"]
    estar = ct.effective_modulus(mat["youngs_modulus"], mat["poisson_ratio"])
    ref = ct.hertz_impact(m_eff=m / 2, r_eff=R / 2, e_eff=estar, v=v)
    unit = 2 * R * math.sqrt(mat["density"] / mat["youngs_modulus"])
    rows, e_ref = [], None
    for f in (0.0125, 0.05, 0.1, 0.2, 0.4):
        dt = f * unit
        steps = int(2.5 * ref["duration"] / dt) + 10
        out = {}
        for damping in (0.0, 0.8):
            scene = verify.impact_scene(mat, radius=R, dt=dt, damping=damping)
            res = verify.run_pair(scene, position=[[0, 0, 0], [2 * R + 1e-9, 0, 0]], radius=[R, R],
                                  velocity=[[v / 2, 0, 0], [-v / 2, 0, 0]], steps=steps, device=device)
            vel = res["state"].velocity.numpy()
            out[damping] = (res, float((vel[1, 0] - vel[0, 0]) / v))
        res0 = out[0.0][0]
        e = out[0.8][1]
        e_ref = e if e_ref is None else e_ref
        rows.append({"dt_factor": f, "dt_s": dt, "steps_per_contact": ref["duration"] / dt,
                     "max_overlap_err": abs(res0["overlap"].max() / ref["max_overlap"] - 1),
                     "duration_err": abs(np.count_nonzero(res0["overlap"] > 0) * dt / ref["duration"] - 1),
                     "restitution_paper_damping": e, "restitution_err_vs_finest": abs(e / e_ref - 1),
                     "steps_per_simulated_s": 1.0 / dt})
    return rows


def stiffness_rows(device):
    from warpgran import scene as sc
    from warpgran.simulation import Simulation
    from warpgran.verify import max_overlap

    rows = []
    for E in (1e7, 1e8, 1e9):
        s = sc.from_dict({"scene": {"seed": 2}, "material": {"youngs_modulus": E}, "box": {"length": 24.0},
                          "packing": {"height": 12.0, "loose_spacing": 1.2}, "time": {"check_every": 1000}})
        sim = Simulation(s, device=device, keep_last_good=False)
        steps = int(1.5 / s.dt)  # 1.5 s of settling
        t0 = time.perf_counter()
        sim.run(steps, output_every=steps)
        wall = time.perf_counter() - t0
        md = sim.model
        xi_max = max_overlap(md, sim.numpy()["position"])
        m = md.mass_np[~md.fixed_np].sum()
        rows.append({"youngs_modulus": E, "dt_s": s.dt, "steps_per_simulated_s": 1 / s.dt,
                     "max_overlap_over_d": xi_max / s.diameter,
                     "expected_scale_(rho g h/E)^(2/3)": (2500 * 9.81 * 1.2 / E) ** (2 / 3),
                     "ke_over_mgd_after_1.5s": sim.kinetic_energy() / (m * 9.81 * s.diameter),
                     "wall_s_per_simulated_s": wall / 1.5})
    return rows


def skin_rows(device):
    from warpgran import scene as sc
    from warpgran.simulation import Simulation

    rows = []
    for skin in (0.05, 0.1, 0.2, 0.4):
        s = sc.load("demo").replace(neighbors={"skin": skin},
                                                                          time={"check_every": 1000})
        sim = Simulation(s, device=device, keep_last_good=False)
        sim.run(1000, output_every=1000)
        r0 = int(sim.solver.rebuild_count.numpy()[0])
        t0 = time.perf_counter()
        sim.run(5000, output_every=5000)
        wall = time.perf_counter() - t0
        rows.append({"skin_d": skin, "rebuilds_per_1000_steps": (int(sim.solver.rebuild_count.numpy()[0]) - r0) / 5,
                     "redone_launches": sim.solver.redone_launches, "rebuilds": sim.solver.rebuilds, "mean_neighbors": float(sim.state.nbr_count.numpy().mean()),
                     "grain_steps_per_s": sim.model.n * 5000 / wall})
    return rows


def precision_rows(device):
    from warpgran import scene as sc
    from warpgran import verify
    from warpgran.simulation import Simulation

    rows = []
    for prec in ("float32", "mixed", "float64"):
        row = {"precision": prec}
        for v0 in (1.0, 9.0):
            gain, exact = verify.free_flight(prec, v0=v0, device=device)
            row[f"free_flight_error_at_{v0:g}_m_s"] = gain / exact - 1.0
        s = sc.load("demo").replace(scene={"precision": prec},
                                                                          time={"check_every": 1000})
        sim = Simulation(s, device=device, keep_last_good=False)
        sim.run(1000, output_every=1000)
        t0 = time.perf_counter()
        sim.run(5000, output_every=5000)
        row["grain_steps_per_s"] = sim.model.n * 5000 / (time.perf_counter() - t0)
        rows.append(row)
    return rows


# =============================================================================================== flow-level study

REFERENCE = {"youngs_modulus": 1.31e10, "damping_rule": "fixed", "dt_factor": 0.1, "precision": "float64",
             "tangential": "history", "tangential_stiffness": "paper", "rotation": True, "inertia": "sphere",
             "base_spacing": 1.5, "base_jitter": 0.3}  # the base: paper_fig2.toml's (spacing [d], jitter [d])
KNOB_KEYS = {"youngs_modulus": ("material", "youngs_modulus"), "damping_rule": ("material", "damping_rule"),
             "dt_factor": ("time", "dt_factor"), "precision": ("scene", "precision"),
             "tangential": ("contact", "tangential"), "tangential_stiffness": ("contact", "tangential_stiffness"),
             "rotation": ("contact", "rotation"), "inertia": ("grains", "inertia"),
             "base_spacing": ("base", "spacing"), "base_jitter": ("base", "jitter")}
SCENES = {"h96_th17": dict(h=96.0, theta=17.0), "h24_th20": dict(h=24.0, theta=20.0),
          # the layer of the shipped chute_small scenes (12 d on a 32 d box at 22 deg): a CPU-sized trade scene
          # (its measured T1, ~3 s with the thin layer's beta ~0.6, is twice Eq. 13's with the paper's 1.35; 5 of the
          # latter ended at 2.3 measured T1 with v still rising by 9 % on the CPU: 14 of them, 20.4 s)
          "h12_th22": dict(h=12.0, theta=22.0, box_length=32.0, t1_multiple=14.0)}
METRICS = ("T1", "beta", "tan_theta_r", "I_inf", "v_surface", "s")


REPLICA = "reference_replica"  # knob_variants: the reference run again, chaos its only difference
REPLICA_DT = 1e-6  # the replica's relative change of the time step
T1_MAX_REL_ERR = 0.5  # a T1 fit whose own standard error exceeds half of T1 is not a measurement: v(t) did not
# approach a plateau in the record (on the CPU at 12 d, one thin layer plateaued, then rose again: T1 = 343 +- 1779 s)
FLOW_MIN = V_STOP_FLOOR  # [sqrt(g d)]: a run whose mean velocity over its last fifth is below this is at rest (no
# flow: no T1, beta or tan(theta_r) to fit)
PRESETS = ("fast", "balanced")  # scene.preset (warpgran/scenes/presets/): several knobs at once; "paper" is REFERENCE


def preset_knobs(name: str) -> dict:
    """The knobs a scene preset sets ({knob: value}, ``KNOB_KEYS`` names), from warpgran/scenes/presets/NAME.toml."""
    from warpgran import scene as sc

    keys = sc.preset(name)
    by_key = {v: k for k, v in KNOB_KEYS.items()}
    return {by_key[(sec, key)]: value for sec, kv in keys.items() for key, value in kv.items()}


def knob_variants() -> list[dict]:
    """The variants of the trade study: {"variant": name, "changed": {knob: value}, "knobs": all knobs}."""
    # the reference again, its time step changed by REPLICA_DT (a physically identical run whose trajectory
    # decorrelates within milliseconds): its paired difference from the reference is the trajectory noise alone
    changes = [("reference", {}), (REPLICA, {"dt_factor": REFERENCE["dt_factor"] * (1.0 + REPLICA_DT)})]
    for E in (1e7, 2e7, 1e8, 1e9, 1.31e10):  # 1e7: demo.toml's, 2e7: chute_small's, 1e8: chute_medium's
        for rule in ("fixed", "restitution"):
            if E == REFERENCE["youngs_modulus"]:
                continue  # both rules are the reference at the reference modulus (factor (E/E_ref)^0.1 = 1)
            changes.append((f"E{E:.0e}".replace("e+0", "e") + f"_{rule}", {"youngs_modulus": E, "damping_rule": rule}))
    changes += [(f"dt{f:g}", {"dt_factor": f}) for f in (0.05, 0.2, 0.3)]
    changes += [(f"precision_{p}", {"precision": p}) for p in ("float32", "mixed")]
    changes += [("tangential_viscous", {"tangential": "viscous"}), ("kt_mindlin", {"tangential_stiffness": "mindlin"}),
                ("rotation_off", {"rotation": False}), ("inertia_disk", {"inertia": "disk"})]
    # the base's roughness (it decides how much a flow slips): gaps closed or wider, a flat or a rougher row
    changes += [(f"base_spacing{x:g}", {"base_spacing": x}) for x in (1.0, 1.6)]  # 1.6: the widest gap (0.8 d) a
    # smallest grain (0.8 d) cannot pass between two smallest base grains
    changes += [(f"base_jitter{x:g}", {"base_jitter": x}) for x in (0.0, 0.6)]
    changes[1:1] = [(f"preset_{name}", {k: v for k, v in preset_knobs(name).items() if REFERENCE[k] != v})
                    for name in PRESETS]  # measured first (their headers); changed: what differs from the reference
    out = [{"variant": name, "changed": kv, "knobs": {**REFERENCE, **kv}} for name, kv in changes]
    for v in out:  # knobs of the flow: their layers are prepared as the reference's (PREPARE_AS_REFERENCE)
        if set(v["changed"]) <= PREPARE_AS_REFERENCE and v["changed"]:
            v["prepare_knobs"] = dict(REFERENCE)
    return out


# Knobs of the flow, not of the layer at rest: their variants start from layers prepared with the reference's
# knobs, the same layers as the reference's own (the preparation is deterministic), so that their errors are paired
# differences seed by seed (errors_against_reference) and the layer's realisation cancels. For precision it is
# also necessary: a float32 layer at quartz stiffness does not settle below K = KE/(M g d) = 1e-6 (its rounding
# floor; docs/benchmarks.md), so preparing it in its own precision measures the preparation, not the flow. Knobs
# that change the layer at rest (E, damping, inertia, the contact model) prepare their own, except the viscous
# tangential law: without static friction its layer creeps instead of settling (on the card at quartz stiffness,
# 24 d: K = 0.5-1.3e-6 after the 29 s the preparation allows; on the CPU at E = 2e7 Pa, 6 d: K falls by ~1/3 per
# second under a drag that damps free motion by e^-20 per second), so it starts from the reference's layers and
# measures the flow's tangential law.
PREPARE_AS_REFERENCE = {"precision", "dt_factor", "tangential"}


def overrides_of(knobs: dict) -> dict:
    """Scene overrides {section: {key: value}} of a full knob set."""
    out: dict = {}
    for knob, value in knobs.items():
        sec, key = KNOB_KEYS[knob]
        out.setdefault(sec, {})[key] = value
    return out


def knob_cases(scene_key: str, out: Path, *, seeds=(1, 2, 3), multiple: float | None = None,
               variants=None) -> list[dict]:
    """One ``warpgran.batch`` case per variant and seed on scene ``SCENES[scene_key]`` (d = 0.1 m, the paper's
    96 d box), run for ``multiple`` T1 of Eq. 13 with the paper's rheology (default the scene's ``t1_multiple``,
    else 5); run_dir OUT/SCENE/VARIANT/NAME."""
    from warpgran.batch import case_name

    from warpgran.studies.sweep import nominal_t1

    sc_ = SCENES[scene_key]
    multiple = float(sc_.get("t1_multiple", 5.0)) if multiple is None else multiple
    T1 = nominal_t1(sc_["h"], 0.1, sc_["theta"])
    cases = []
    for v in variants or knob_variants():
        for seed in seeds:
            c = dict(h=sc_["h"], d=0.1, theta=sc_["theta"], seed=int(seed), duration=multiple * T1,
                     **({"box_length": sc_["box_length"]} if "box_length" in sc_ else {}),
                     every=min(1.0, T1 / 25.0), t1_paper=T1, precision=v["knobs"]["precision"],
                     overrides=overrides_of(v["knobs"]), variant=v["variant"], changed=v["changed"], scene_key=scene_key)
            if "prepare_knobs" in v:
                c["prepare_overrides"] = overrides_of(v["prepare_knobs"])
                c["prepare_precision"] = v["prepare_knobs"]["precision"]
            c["run_dir"] = Path(out) / scene_key / v["variant"] / case_name(c)
            cases.append(c)
    return cases


def batch_groups(cases) -> list[list[dict]]:
    """Cases grouped by variant and ``warpgran.batch.batch_key`` of their scenes (what one batch must share): the
    seeds of a variant together, variants apart even where the engine could batch them (per-scene material), so
    that each variant's cost is that of its own batch."""
    from warpgran.batch import batch_key, case_scene

    groups: dict = {}
    for c in cases:
        groups.setdefault((c["variant"], batch_key(case_scene(c))), []).append(c)
    return list(groups.values())


def run_knobs(cases, *, device: str, out: Path, wall: float | None = None, progress=None) -> list[dict]:
    """Run the cases batch by batch (resumable: a batch whose rows.json says done is skipped); each batch's rows in
    OUT/SCENE/VARIANT/rows.json. Returns all rows (with the case keys)."""
    from warpgran.batch import PreparationError, run_batch

    t0 = time.perf_counter()
    rows = []
    for group in batch_groups(cases):
        workdir = Path(group[0]["run_dir"]).parent
        done = workdir / "rows.json"
        if done.exists():
            got = json.loads(done.read_text())
            same = sorted(str(r.get("run_dir")) for r in got) == sorted(str(c["run_dir"]) for c in group)
            if same and all(r["status"] != "incomplete" for r in got):
                rows += got
                continue
        left = None if wall is None else wall - (time.perf_counter() - t0)
        if left is not None and left <= 0:
            break
        workdir.mkdir(parents=True, exist_ok=True)
        try:
            prep_s = 0.0
            if "prepare_overrides" in group[0]:
                t_prep = time.perf_counter()
                prep_s = prepare_as(group, device=device, progress=progress)
                left = None if left is None else max(0.0, left - (time.perf_counter() - t_prep))
            got = run_batch(group, device=device, workdir=workdir, progress=progress, wall_limit=left)
            for r in got:  # the cost of a run includes its layers' preparation, wherever it ran
                r["wall_s"] = float(r.get("wall_s", 0.0)) + prep_s
                r["prepare_wall_s"] = float(r.get("prepare_wall_s", 0.0)) + prep_s
        except PreparationError as e:  # the variant's layers cannot be prepared: a result, recorded (anything else
            # - a device error, a damaged checkpoint - propagates: recorded as failed it would never run again)
            msg = (str(e).splitlines() or [type(e).__name__])[0][:300]
            got = [dict(status="failed", message=msg, times=[], vbar=[], wall_s=float("nan")) for _ in group]
        for c, r in zip(group, got):
            r.update({k: (str(v) if isinstance(v, Path) else v) for k, v in c.items()})
        write_json(done, got)
        rows += got
    return rows


def prepare_as(group, *, device: str, progress=None) -> float:
    """Write each case's ``run_dir/prepared.npz`` from layers sedimented with the case's ``prepare_overrides`` and
    ``prepare_precision`` (the reference's knobs) instead of its own, unless all exist; ``run_batch`` then starts
    the flows from them. Where the reference variant's own files exist (``knob_cases``' layout:
    OUT/SCENE/reference/NAME/prepared.npz) they are copied: the preparation is deterministic and a scene in a batch
    is the scene alone, so they are the same layers, without sedimenting them again. Returns the preparation's wall
    time [s] (of the copied files' batch, from their ``prepare_wall_s``; 0 where nothing was done)."""
    from warpgran.batch import case_scene, prepare_batch
    from warpgran.chute import load_prepared, write_prepared
    from warpgran.paths import atomic_file

    paths = [Path(c["run_dir"]) / "prepared.npz" for c in group]
    if all(p.exists() for p in paths):
        return 0.0
    refs = [Path(c["run_dir"]).parent.parent / "reference" / Path(c["run_dir"]).name / "prepared.npz" for c in group]
    if all(r.exists() for r in refs):
        for p, r in zip(paths, refs):
            p.parent.mkdir(parents=True, exist_ok=True)
            with atomic_file(p) as fh:
                fh.write(r.read_bytes())
        return float(load_prepared(refs[0])["meta"].get("prepare_wall_s", 0.0))
    t0 = time.perf_counter()
    scenes = [case_scene({**c, "overrides": c["prepare_overrides"], "precision": c["prepare_precision"]})
              for c in group]
    prepared = prepare_batch(scenes, device=device, progress=progress)
    wall = time.perf_counter() - t0
    for p, s, g in zip(paths, scenes, prepared):
        p.parent.mkdir(parents=True, exist_ok=True)
        write_prepared(p, scene=s, arrays=g, device=device, meta=dict(
            ke_ratio=g["ke_ratio"], sediment_time=g["sediment_time"], prepared_as="reference", prepare_wall_s=wall))
    return wall


def flows(t, v, d: float, *, tail: float = 0.2, g: float = 9.81) -> bool:
    """Whether a run flowed: its mean |v| [m/s] over the last ``tail`` of the record is at least ``FLOW_MIN``
    sqrt(g d) (d [m]); unknown d (0): True."""
    t, v = np.asarray(t, float), np.asarray(v, float)
    return not (d > 0 and np.mean(np.abs(v[t >= (1.0 - tail) * t[-1]])) < FLOW_MIN * math.sqrt(g * d))


def run_t1(t, v, *, t1_start: float = 0.25) -> float:
    """T1 [s] of a v(t) record: ``warpgran.analysis.fit_t1_two_pass``, v_inf free, from ``t1_start`` T1 to the end;
    NaN where the fit fails or its own standard error exceeds ``T1_MAX_REL_ERR`` T1 (the record does not constrain
    it)."""
    from warpgran import analysis as an

    t, v = np.asarray(t, float), np.asarray(v, float)
    try:
        fit = an.fit_t1_two_pass(t, v, t_end=float(t[-1]), start_fraction=t1_start)
    except (RuntimeError, ValueError, np.linalg.LinAlgError):
        return float("nan")
    ok = np.isfinite(fit["t1_err"]) and fit["t1_err"] <= T1_MAX_REL_ERR * abs(fit["t1"])
    return float(fit["t1"]) if ok else float("nan")


def measure_run(row: dict, *, tail: float = 0.2, t1_start: float = 0.25, mu_t_min: float | None = None) -> dict:
    """The science outputs of one run, by the estimators of the T1 study and of the paper-flow summary:

    * ``T1`` [s]: ``warpgran.analysis.fit_t1_two_pass`` of the depth-averaged v(t), v_inf free, over
      [``t1_start`` T1, end] (the faster modes have decayed; fixing v_inf at a late mean biases T1); NaN where
      the fit's own standard error exceeds ``T1_MAX_REL_ERR`` T1 (the record does not constrain it);
    * ``beta``, ``tan_theta_r``: the depth-averaged mu(I) fit (``chute.fit_mu_of_I_profiles``, mode
      "depth_averaged") over t >= ``mu_t_min`` T1: on the paper's scene at quartz stiffness this is the estimator
      whose Eq. 13 reproduces the measured T1 (docs/results/t1_study.md), the first instants after release and
      the per-depth fit's noise in I biasing beta otherwise;
    * over the profiles of the last ``tail`` of the run: ``I_inf`` (depth-averaged inertial number),
      ``v_surface`` [m/s] (surface bin), ``s`` (mean solid fraction 2 d below the surface to 2 d above the base),
      and ``v_rise``, the relative change of v over that window (straight-line fit): a run whose |v_rise| is
      ``warpgran.analysis.STEADY_RISE`` (2 %) or more has not reached its steady state, and its I_inf, v_surface are lower bounds;
    * ``flowing``: False when the mean |v| over that window is below ``FLOW_MIN`` sqrt(g d) (a layer that did not
      flow or stopped): its T1, beta and tan(theta_r) are not fitted (NaN; the tables say "at rest");
    * the cost: steps and wall seconds per simulated second, preparation included (``wall_per_sim_s``) and of the
      flow alone (``flow_wall_per_sim_s``, from the rows' ``prepare_wall_s``).
    Missing inputs (no profiles file, too few points) give NaN."""
    from warpgran import analysis as an

    mu_t_min = an.MU_T_MIN if mu_t_min is None else mu_t_min
    t, v = np.asarray(row["times"], float), np.asarray(row["vbar"], float)
    nan = float("nan")
    out = {"T1": nan, "beta": nan, "tan_theta_r": nan, "I_inf": nan, "v_surface": nan, "s": nan, "v_rise": nan,
           "flowing": True}
    if t.size >= 5:
        t_end = float(t[-1])
        # at rest: I_inf, v_surface, s are measured (I = 0); T1 and the rheology are not
        out["flowing"] = flows(t, v, float(row.get("d") or 0.0), tail=tail)
        if out["flowing"]:
            out["T1"] = run_t1(t, v, t1_start=t1_start)
        rise = an.velocity_rise(t, v, (1.0 - tail) * t_end, t_end)
        out["v_rise"] = nan if rise is None else rise
        prof = Path(row.get("run_dir", "")) / "profiles.h5"
        if prof.exists():
            from warpgran import chute
            from warpgran import measure as ms

            allp = ms.load_profiles(prof)
            profiles = [p for p in allp if p.time >= (1.0 - tail) * t_end]
            if profiles:
                avg = ms.average(profiles)
                out["I_inf"] = ms.depth_average(avg, "inertial_number")
                out["v_surface"] = float(np.mean([chute.surface_velocity(p) for p in profiles]))
                bulk = an.bulk_mask(avg.depth, avg.thickness, profiles[0].d)
                if bulk.any():
                    out["s"] = float(np.nanmean(avg.solid_fraction[bulk]))
            T1 = out["T1"] if math.isfinite(out["T1"]) else float(row.get("t1_paper") or nan)
            if math.isfinite(T1) and out["flowing"]:
                try:
                    fit = chute.fit_mu_of_I_profiles(allp, mode="depth_averaged", t_range=(mu_t_min * T1, t_end),
                                                     I_min=1e-4)
                    out["beta"], out["tan_theta_r"] = float(fit.beta), float(fit.tan_theta_r)
                except (ValueError, IndexError):
                    pass
    sim_t = float(row.get("duration") or (t[-1] if t.size else nan))
    dt = float(row.get("dt", nan))
    out["steps_per_sim_s"] = 1.0 / dt if dt > 0 else nan
    out["wall_per_sim_s"] = float(row.get("wall_s", nan)) / sim_t if sim_t > 0 else nan
    # the flow alone: a paired variant's layers were prepared with the reference's (costlier) knobs, where a user of
    # the variant would prepare with its own; rows of before this field: NaN
    flow_s = float(row.get("wall_s", nan)) - float(row.get("prepare_wall_s", nan))
    out["flow_wall_per_sim_s"] = flow_s / sim_t if sim_t > 0 else nan
    return out


def summarize(rows, metrics=METRICS) -> dict:
    """{(scene_key, variant): {"n", "changed", metric: (mean, std over seeds), "wall_per_sim_s", "steps_per_sim_s"}}
    from rows that carry the metrics (``measure_run``) and scene_key, variant, changed."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["scene_key"], r["variant"]), []).append(r)
    out = {}
    for key, rs in groups.items():
        e = {"n": len(rs), "changed": rs[0].get("changed", {}),
             "at_rest": all(not r.get("flowing", True) for r in rs),  # no run of it flowed (measure_run)
             # started from the reference's layers (PREPARE_AS_REFERENCE): its seeds pair with the reference's
             "paired": all("prepare_overrides" in r for r in rs) and all("seed" in r for r in rs),
             "by_seed": {m: {int(r["seed"]): float(r[m]) for r in rs if "seed" in r and m in r} for m in metrics}}
        for m in (*metrics, "wall_per_sim_s", "steps_per_sim_s"):
            vals = np.array([r[m] for r in rs if m in r and np.isfinite(r[m])], float)
            mean = float(vals.mean()) if vals.size else float("nan")
            std = float(vals.std(ddof=1)) if vals.size > 1 else float("nan")
            e[m] = (mean, std) if m in metrics else mean
        out[key] = e
    return out


def _paired_differences(e: dict, ref: dict, m: str, mu0: float) -> list[float]:
    """(variant - reference)/|reference mean| of metric ``m``, seed by seed, over the seeds both have finite."""
    a, b = e.get("by_seed", {}).get(m, {}), ref.get("by_seed", {}).get(m, {})
    return [(a[k] - b[k]) / abs(mu0) for k in sorted(set(a) & set(b)) if np.isfinite(a[k]) and np.isfinite(b[k])]


def pooled_paired_spread(summary: dict, *, reference: str = "reference", metrics=METRICS) -> dict:
    """{(scene, metric): (sd, dof)}: the standard deviation of one paired difference (variant - reference, seed by
    seed, relative to the reference mean), pooled over every paired variant of the scene: each variant's own mean
    is removed, sd^2 = sum over variants and seeds of (d - mean_variant)^2 / sum of (n - 1). Started from the same
    layers, a paired difference is the knob's effect plus the chaos of two trajectories; with 3 seeds a variant's
    own sd has 2 degrees of freedom (a factor ~3 either way by chance: on the 24 d scene at quartz stiffness it
    ranged 4-13 % for T1), while the trajectory noise is one property of the scene, so it is estimated once from
    all paired variants. The replica (``REPLICA``) measures it alone: its true difference is zero, so its
    differences count whole, mean included (sum of d^2, n degrees of freedom); on the CPU at 12 d its four seeds
    all came out 8-36 % below the reference's T1, a mean that its own spread about the mean would have called
    resolved."""
    acc: dict = {}
    for (scene_key, variant), e in summary.items():
        ref = summary.get((scene_key, reference))
        if variant == reference or ref is None or not e.get("paired"):
            continue
        for m in metrics:
            mu0 = ref[m][0]
            diffs = np.array(_paired_differences(e, ref, m, mu0)) if np.isfinite(mu0) and mu0 else np.array([])
            if diffs.size >= 2:
                ss, dof = acc.get((scene_key, m), (0.0, 0))
                if variant == REPLICA:  # chaos alone: the mean is noise too
                    acc[(scene_key, m)] = (ss + float(np.sum(diffs ** 2)), dof + diffs.size)
                else:
                    acc[(scene_key, m)] = (ss + float(np.sum((diffs - diffs.mean()) ** 2)), dof + diffs.size - 1)
    return {k: (math.sqrt(ss / dof), dof) for k, (ss, dof) in acc.items() if dof > 0}


def errors_against_reference(summary: dict, *, reference: str = "reference", metrics=METRICS) -> list[dict]:
    """Per scene and variant: cost (wall s and steps per simulated second, speedup against the reference) and for
    each metric the relative error (mean - ref)/ref with its uncertainty (one standard error) and noise floor,
    ``resolved`` when |error| > noise floor, ``at_rest`` when every run of the variant did not flow:

    * a variant that sedimented its own layers: uncertainty from both seed spreads (std/sqrt(n) each); noise
      floor the reference's relative seed-to-seed spread std_ref/|ref|;
    * a ``paired`` variant (started from the reference's layers, ``PREPARE_AS_REFERENCE``): the mean over the
      shared seeds of (variant - reference)/|ref|; noise floor the sd of one paired difference pooled over the
      scene's paired variants (``pooled_paired_spread``, ``dof`` its degrees of freedom), uncertainty that sd /
      sqrt(n). The paired variants share the reference's runs: their errors are correlated (coefficient ~1/2), and
      a common offset of all of them is a fluctuation of the reference until the replica (``REPLICA``) shows it;
    * the replica itself is never ``resolved`` (``replica`` True): its difference is the trajectory noise, whatever
      its size (on the card at 24 d its three T1 came out 8-25 % below the reference's)."""
    pooled = pooled_paired_spread(summary, reference=reference, metrics=metrics)
    out = []
    for (scene_key, variant), e in sorted(summary.items()):
        ref = summary.get((scene_key, reference))
        if ref is None:
            raise KeyError(f"no reference rows for scene {scene_key!r} (variant {reference!r})")
        row = {"scene": scene_key, "variant": variant, "changed": e["changed"], "n": e["n"],
               "wall_per_sim_s": e["wall_per_sim_s"], "steps_per_sim_s": e["steps_per_sim_s"],
               "speedup": ref["wall_per_sim_s"] / e["wall_per_sim_s"] if e["wall_per_sim_s"] else float("nan")}
        at_rest = bool(e.get("at_rest"))
        for m in metrics:
            (mu, sd), (mu0, sd0) = e[m], ref[m]
            pairs = _paired_differences(e, ref, m, mu0) if np.isfinite(mu0) and mu0 else []
            paired = bool(e.get("paired")) and variant != reference and len(pairs) >= 2
            dof = None
            if paired:  # then pooled_paired_spread counted these pairs
                err = float(np.mean(pairs))
                floor, dof = pooled[(scene_key, m)]
                unc = floor / math.sqrt(len(pairs))
            else:
                err = (mu - mu0) / mu0
                unc = math.hypot(sd / math.sqrt(e["n"]) if np.isfinite(sd) else 0.0,
                                 sd0 / math.sqrt(ref["n"]) if np.isfinite(sd0) else 0.0) / abs(mu0)
                floor = sd0 / abs(mu0) if np.isfinite(sd0) else float("nan")
            replica = variant == REPLICA  # the reference again: its difference is chaos by construction
            row[m] = {"error": err, "uncertainty": unc, "noise_floor": floor, "paired": paired, "dof": dof,
                      "resolved": bool(np.isfinite(floor) and abs(err) > floor) and not replica,
                      "at_rest": at_rest, "replica": replica}
        out.append(row)
    return out


def pareto_front(points) -> list[int]:
    """Indices of the (cost, error) points no other point beats in both (lower cost and lower |error|), by cost."""
    pts = [(float(c), abs(float(e))) for c, e in points]
    keep = [i for i, (c, e) in enumerate(pts)
            if not any((c2 <= c and e2 <= e) and (c2 < c or e2 < e) for j, (c2, e2) in enumerate(pts) if j != i)]
    return sorted(keep, key=lambda i: pts[i][0])


def pareto_figure(errors: list[dict], path, *, metrics=("T1", "I_inf"), scene: str | None = None,
                  reference: str = "reference") -> Path:
    """Cost (wall seconds per simulated second) against |relative error| of each metric, one panel per metric, with
    the error's uncertainty from both seed spreads, the Pareto front of the variants joined, the reference's cost
    dotted and its noise floor (seed-to-seed spread) dashed; errors below 1e-3 are drawn at 1e-3."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in errors if scene is None or r["scene"] == scene]
    fig, axes = plt.subplots(1, len(metrics), figsize=(5.5 * len(metrics), 4.2), squeeze=False)
    for ax, m in zip(axes[0], metrics):
        pts = [(r["wall_per_sim_s"], r[m]["error"]) for r in rows]
        ok = [i for i, (c, e) in enumerate(pts) if np.isfinite(c) and np.isfinite(e) and c > 0]
        ref = [i for i in ok if rows[i]["variant"] == reference]
        ok = [i for i in ok if i not in ref]  # the reference's error is 0 by definition: a line at its cost
        floor = 1e-3
        for i in ok:
            c, e = pts[i]
            u = rows[i][m]["uncertainty"]
            y = max(abs(e), floor)
            ax.errorbar(c, y, yerr=[[min(u, y - 0.5 * floor)], [u]] if np.isfinite(u) else None, fmt="o", ms=4,
                        capsize=2, lw=0.8)
            ax.annotate(rows[i]["variant"], (c, y), fontsize=6, xytext=(3, 2), textcoords="offset points")
        for i in ref:
            ax.axvline(pts[i][0], ls=":", color="k", lw=0.8, label=f"{reference} (cost)")
        front = [ok[i] for i in pareto_front([pts[i] for i in ok])]
        ax.plot([pts[i][0] for i in front], [max(abs(pts[i][1]), floor) for i in front], "k-", lw=0.8,
                label="Pareto front")
        floors = [r[m]["noise_floor"] for r in rows if np.isfinite(r[m]["noise_floor"])]
        if floors:
            ax.axhline(floors[0], ls="--", color="grey", lw=0.8, label="reference seed spread")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("cost: wall s per simulated s")
        ax.set_ylabel(f"|relative error of {m}|")
        ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def _fmt_err(x: dict) -> str:
    if not np.isfinite(x["error"]):
        return "at rest" if x.get("at_rest") else "n/a"
    mark = (" (replica: chaos only)" if x.get("replica") else "" if x["resolved"] else " (noise)") + (
        " (paired)" if x.get("paired") else "")
    return f"{100 * x['error']:+.1f} ± {100 * x['uncertainty']:.1f} %{mark}"


def markdown_table(errors: list[dict], *, metrics=METRICS) -> str:
    """One row per scene and variant: what changed, cost, speedup and the error of each metric (± from the seed
    spreads; "(noise)" when within the reference's seed spread)."""
    head = ["scene", "variant", "changed", "wall s / sim s", "speedup", *(f"error {m}" for m in metrics),
            "noise floor " + metrics[0]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in errors:
        changed = ", ".join(f"{k}={v}" for k, v in r["changed"].items()) or "(reference)"
        floor = r[metrics[0]]["noise_floor"]
        lines.append("| " + " | ".join([r["scene"], r["variant"], changed, f"{r['wall_per_sim_s']:.3g}",
                                         f"{r['speedup']:.2f}", *(_fmt_err(r[m]) for m in metrics),
                                         f"{100 * floor:.1f} %" if np.isfinite(floor) else "n/a"]) + " |")
    return "\n".join(lines) + "\n"


def cheapest_within(errors: list[dict], metric: str, tolerance: float, *, scene: str,
                    reference: str = "reference") -> dict | None:
    """The cheapest variant of ``scene`` whose relative error of ``metric`` is within ``tolerance`` at one standard
    error: |error| + uncertainty <= tolerance (a mean inside the band is not enough when the seeds cannot tell); the
    reference qualifies by definition. None if none does."""
    def within(r):
        e = r[metric]
        return r["variant"] == reference or (np.isfinite(e["error"]) and np.isfinite(e["uncertainty"])
                                             and abs(e["error"]) + e["uncertainty"] <= tolerance)

    ok = [r for r in errors if r["scene"] == scene and within(r)]
    return min(ok, key=lambda r: r["wall_per_sim_s"]) if ok else None


def within_table(errors: list[dict], *, metric: str = "T1", tolerances=(0.01, 0.02, 0.05, 0.1)) -> str:
    """Markdown: "for METRIC within X % (at one standard error, ``cheapest_within``), use at least ..." per scene."""
    lines = [f"| scene | {metric} within (error + 1 s.e.) | cheapest variant | changed | wall s / sim s |",
             "|---|---|---|---|---|"]
    for scene in sorted({r["scene"] for r in errors}):
        for tol in tolerances:
            r = cheapest_within(errors, metric, tol, scene=scene)
            if r is None:
                lines.append(f"| {scene} | {100 * tol:g} % | none measured | | |")
            else:
                changed = ", ".join(f"{k}={v}" for k, v in r["changed"].items()) or "(reference)"
                lines.append(f"| {scene} | {100 * tol:g} % | {r['variant']} | {changed} | {r['wall_per_sim_s']:.3g} |")
    return "\n".join(lines) + "\n"


def values_table(summary: dict, *, metrics=(*METRICS, "v_rise")) -> str:
    """Markdown: per scene and variant, each metric's mean ± standard deviation over the seeds (``summarize``) and the
    wall seconds per simulated second; the reference first."""
    units = {"T1": " [s]", "v_surface": " [m/s]"}
    head = ["scene", "variant", "seeds", *(f"{m}{units.get(m, '')}" for m in metrics), "wall s / sim s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    order = sorted(summary, key=lambda k: (k[0], k[1] != "reference", k[1]))
    for key in order:
        e = summary[key]
        cells = []
        for m in metrics:
            mu, sd = e.get(m, (float("nan"), float("nan")))
            empty = "at rest" if e.get("at_rest") else "n/a"
            cells.append(empty if not np.isfinite(mu) else f"{mu:.4g}" + (f" ± {sd:.2g}" if np.isfinite(sd) else ""))
        lines.append("| " + " | ".join([key[0], key[1], str(e["n"]), *cells, f"{e['wall_per_sim_s']:.3g}"]) + " |")
    return "\n".join(lines) + "\n"


def failed_table(rows) -> str:
    """Markdown: the variants whose runs failed (the engine's stop: overlap, blow-up, a layer that cannot settle),
    per scene and variant the seeds that failed and the first message; empty when none failed."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r.get("scene_key", "?"), r.get("variant", "?")), []).append(r)
    if not groups:
        return ""
    lines = ["Variants that failed (the engine stopped them; no science outputs):", "",
             "| scene | variant | changed | seeds failed | first message |", "|---|---|---|---|---|"]
    for (scene, variant), rs in sorted(groups.items()):
        changed = ", ".join(f"{k}={v}" for k, v in (rs[0].get("changed") or {}).items())
        seeds = ",".join(str(r.get("seed", "?")) for r in rs)
        msg = str(rs[0].get("message", "")).replace("|", "/")
        lines.append(f"| {scene} | {variant} | {changed} | {seeds} | {msg} |")
    return "\n".join(lines) + "\n"


WITHIN_METRICS = ("T1", "beta", "I_inf", "v_surface")  # the "cheapest within X %" tables of analyze
MEASURED = (*METRICS, "v_rise", "flowing", "steps_per_sim_s", "wall_per_sim_s", "flow_wall_per_sim_s")  # what measure_run gives
RUN_KEYS = ("scene_key", "variant", "seed", "status", "message", "n_grains", "steps", "wall_s", "dt", "device",
            "batch_size")


VBAR_METRICS = ("T1",)  # of METRICS, what measure_run fits to the v(t) record (vbar.npz), not to profiles.h5
PROFILE_METRICS = tuple(m for m in METRICS if m not in VBAR_METRICS)  # what measure_run reads from profiles.h5


def profile_metrics_from(runs_file) -> dict:
    """{(scene_key, variant, seed): {metric: value}} of the profile-based metrics (``PROFILE_METRICS``) in an earlier
    ``--runs`` file, for rows whose profiles are no longer on disk (``analyze(measured_before=...)``)."""
    got = {}
    for r in json.loads(Path(runs_file).read_text())["runs"]:
        if r.get("status") == "done":
            # NaN is written as null (write_json): read back as NaN
            got[(r["scene_key"], r["variant"], r.get("seed"))] = {
                m: float("nan") if r[m] is None else r[m] for m in PROFILE_METRICS if m in r}
    return got


def analyze(out: Path, *, figure=None, table=None, runs=None, measured_before=None) -> list[dict]:
    """Read every OUT/*/*/rows.json, measure the runs, and write the error table / Pareto figure; ``runs``: a JSON
    file of every run's measured outputs (``measure_run``) and identity (``RUN_KEYS``), failed runs included.

    ``measured_before``: an earlier ``runs`` file (e.g. the committed ``runs.json`` of a study whose HDF5 profiles
    stayed on another machine). A row whose ``profiles.h5`` is missing takes its profile-based metrics
    (``PROFILE_METRICS``) from there, and says so (``profile_metrics_from``); T1, v_rise, flowing and the cost are
    always measured again from the row's own v(t) record. A row found in neither keeps NaN."""
    before = profile_metrics_from(measured_before) if measured_before else {}
    rows, failed = [], []
    for f in sorted(Path(out).glob("*/*/rows.json")):
        for r in json.loads(f.read_text()):
            if r.get("status") == "done":
                m = measure_run(r)
                prev = before.get((r.get("scene_key"), r.get("variant"), r.get("seed")))
                if prev and not (Path(r.get("run_dir", "")) / "profiles.h5").exists():
                    m.update(prev)
                    m["profile_metrics_from"] = str(measured_before)
                rows.append({**r, **m})
            elif r.get("status") == "failed":
                failed.append(r)
    summary = summarize(rows, metrics=(*METRICS, "v_rise"))
    errors = errors_against_reference(summary)
    if table:
        within = "\n".join(within_table(errors, metric=m) for m in WITHIN_METRICS)
        Path(table).write_text(values_table(summary) + "\n" + markdown_table(errors) + "\n" + within + "\n"
                               + failed_table(failed))
    if figure:
        pareto_figure(errors, figure)
    if runs:
        keep = [{**{k: r.get(k) for k in RUN_KEYS}, **{m: r[m] for m in (*MEASURED, "profile_metrics_from") if m in r}}
                for r in rows + failed]
        write_json(runs, {"runs": keep, "errors": errors})
    return errors


ROUNDOFF = 1e-12  # rerun_agreement: |v - v_before| <= ROUNDOFF max|v| is "equal to round-off"


def rerun_agreement(out: Path) -> list[dict]:
    """Per variant rerun with ``TRADE_RERUN`` (benchmarks/gpu_suite.sh sets the earlier rows aside as
    OUT/SCENE/VARIANT/rows_before_rerun.json): per seed whether the two records of v(t) are identical (a
    deterministic card and unchanged code reproduce a run bit for bit from the same layers) or how far apart they
    are: the first sample where they differ, the largest |difference| [m/s], and both runs' T1 (measure_run)."""
    rows = []
    for before in sorted(Path(out).glob("*/*/rows_before_rerun.json")):
        now = before.with_name("rows.json")
        if not now.exists():
            continue
        old = {r.get("seed"): r for r in json.loads(before.read_text()) if r.get("status") == "done"}
        for r in json.loads(now.read_text()):
            o = old.get(r.get("seed"))
            if o is None or r.get("status") != "done":
                continue
            a, b = np.asarray(o["vbar"], float), np.asarray(r["vbar"], float)
            n = min(a.size, b.size)
            diff = np.nonzero(a[:n] != b[:n])[0]
            dmax = float(np.max(np.abs(a[:n] - b[:n]))) if n else float("nan")
            scale = float(np.max(np.abs(a[:n]))) if n else 0.0
            rows.append({"scene": before.parent.parent.name, "variant": before.parent.name, "seed": r["seed"],
                         "identical": bool(a.size == b.size and diff.size == 0),
                         # a sum over the grains by atomics may change its order from run to run: the same
                         # trajectories give v(t) equal to round-off, not bit for bit
                         "equal_to_roundoff": bool(a.size == b.size and n and dmax <= ROUNDOFF * max(scale, 1e-300)),
                         "first_difference": None if diff.size == 0 else int(diff[0]),
                         "first_difference_t": None if diff.size == 0 else float(r["times"][diff[0]]),
                         "max_abs_difference": dmax,
                         "T1_before": run_t1(o["times"], o["vbar"]), "T1_now": run_t1(r["times"], r["vbar"])})
    return rows


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--device", default="cpu")
    p.add_argument("--json")
    p.add_argument("--knobs", choices=sorted(SCENES), help="run the flow-level trade study on this scene")
    p.add_argument("--out", type=Path, default=Path("results/speed_accuracy"))
    p.add_argument("--wall", type=float, default=None)
    p.add_argument("--seeds", default="1,2,3")
    p.add_argument("--variants", help="with --knobs: only these variants (comma-separated names of knob_variants; "
                                      "the reference is always run)")
    p.add_argument("--analyze", type=Path, help="measure and tabulate the runs under this directory")
    p.add_argument("--figure")
    p.add_argument("--table")
    p.add_argument("--runs", help="with --analyze: a JSON file of every run's measured outputs")
    p.add_argument("--measured-before", help="with --analyze: an earlier --runs file; rows whose profiles.h5 is gone "
                                             "take their profile-based metrics from it")
    p.add_argument("--compare-rerun", type=Path, help="compare the rows of rerun variants with the rows they replaced "
                                                      "(rows_before_rerun.json) under this directory")
    a = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    if a.knobs:
        chosen = None
        if a.variants:
            names = {v["variant"] for v in knob_variants()}
            want = {"reference", *(x.strip() for x in a.variants.split(",") if x.strip())}
            unknown = sorted(want - names)
            if unknown:
                p.error(f"--variants: unknown {unknown}; variants are {sorted(names)}")
            chosen = [v for v in knob_variants() if v["variant"] in want]
        cases = knob_cases(a.knobs, a.out, seeds=[int(s) for s in a.seeds.split(",")], variants=chosen)
        rows = run_knobs(cases, device=a.device, out=a.out, wall=a.wall, progress=lambda x: None)
        print(f"{len(rows)} runs; " + ", ".join(f"{k}: {sum(r['status'] == k for r in rows)}"
                                                 for k in ("done", "incomplete", "failed")))
        return
    if a.compare_rerun:
        for r in rerun_agreement(a.compare_rerun):
            same = "identical" if r["identical"] else (f"differ from sample {r['first_difference']} (t = "
                                                       f"{r['first_difference_t']:.3g} s), max |dv| "
                                                       f"{r['max_abs_difference']:.3g} m/s"
                                                       + (" (round-off)" if r["equal_to_roundoff"] else ""))
            print(f"{r['scene']} {r['variant']} seed {r['seed']}: {same}; T1 {r['T1_before']:.4g} -> {r['T1_now']:.4g} s")
        return
    if a.analyze:
        errors = analyze(a.analyze, figure=a.figure, table=a.table, runs=a.runs, measured_before=a.measured_before)
        print(markdown_table(errors))
        return
    out = {"dt_factor": dt_rows(a.device), "youngs_modulus": stiffness_rows(a.device), "skin": skin_rows(a.device),
           "precision": precision_rows(a.device)}
    for name, rows in out.items():
        print(f"\n{name}")
        keys = list(rows[0])
        print(" | ".join(keys))
        for r in rows:
            print(" | ".join(f"{r[k]:.3g}" if isinstance(r[k], float) else str(r[k]) for k in keys))
    if a.json:
        write_json(a.json, out)


if __name__ == "__main__":
    main()
