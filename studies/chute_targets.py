"""Targets of issue 4 on the DEM: Parez, Aharonov & Toussaint (PRE 93, 042902, 2016), h = 96 d, theta = 17 deg.

Each sub-command runs one part and updates ``OUT/results.json`` and ``OUT/results.md`` (a table of
measured value, paper target, tolerance, pass); state passes between parts through files in OUT
(``prepared_s<seed>.npz``, ``steady_s<seed>.npz``, ``accel_s<seed>.h5``), so that each part fits in
one 10-minute GPU call::

    python -m warpgran.studies.chute_targets --device cuda:0 --youngs-modulus 1e8 --out OUT prepare
    python -m warpgran.studies.chute_targets --device cuda:0 --youngs-modulus 1e8 --out OUT rest
    python -m warpgran.studies.chute_targets --device cuda:0 --youngs-modulus 1e8 --out OUT accel
    python -m warpgran.studies.chute_targets --device cuda:0 --youngs-modulus 1e8 --out OUT decel
    python -m warpgran.studies.chute_targets --device cuda:0 --youngs-modulus 1e8 --out OUT repose
    python -m warpgran.studies.chute_targets --device cuda:0 --youngs-modulus 1e8 --out OUT --seed 2 prepare  # and accel, seed 3
    python -m warpgran.studies.chute_targets --youngs-modulus 1e8 --out OUT --seeds 1,2,3 ensemble       # mean +/- sem
    python -m warpgran.studies.chute_targets --small all           # CPU smoke check (all but base), < 1 min
    python -m warpgran.studies.chute_targets --small base          # base roughness sweep (slip), ~40 s CPU

Parts: ``prepare`` (sediment, npz), ``rest`` (N vs lithostatic at rest, solid fraction),
``accel`` (from rest at theta until steady: steady I and mu, base slip, mu(I) fit of the transient
(Fig. 3b), Bagnold profile, N vs lithostatic in flow, solid fraction in time), ``decel`` (from the
steady state on a flat plane: per-depth stop times, bottom-up), ``repose`` (tilt protocol: theta_sr,
theta_r), ``base`` (slip for several base settings), ``all`` (prepare to repose), ``accel_report``
(re-analyse the saved accel profiles), ``ensemble`` (mean +/- standard error over ``--seeds`` of the steady
and mu(I) targets, from each seed's accel profiles), ``report``
(rewrite results.md).

Speed for accuracy: the paper's quartz (E = 1.31e10 Pa) needs dt = 0.1 d sqrt(rho/E) = 4.4e-6 s,
i.e. 3.7e7 steps for 160 s of flow. ``--youngs-modulus`` softens the grains (dt grows as E^-1/2:
E = 1e8 Pa is 11x fewer steps, overlaps ~ (N/E)^(2/3) ~ 0.7% of d at the base of a 9.6 m layer);
the results record E and dt. ``--small`` runs scenes/chute_small.toml (h = 12 d, E = 1e7 Pa,
22 deg) with short durations: a smoke check of the pipeline, whose numbers are not the paper's
targets (thin layers have larger angles of repose) and are marked so in the table.
"""

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from warpgran.scene import SCENES_DIR as SCENES  # noqa: E402 (the packaged scenes; no warp import)
from warpgran.paths import atomic_file, write_json  # noqa: E402 (no warp import)


# ----------------------------------------------------------------------------- setup


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def make_scene(args, name: str | None = None):
    from warpgran import scene as sc

    name = name or ("chute_small" if args.small else "paper_fig4_accel")
    s = sc.load(SCENES / f"{name}.toml")
    over = {"scene": {"seed": args.seed}}
    if args.youngs_modulus is not None:
        over["material"] = {"youngs_modulus": float(args.youngs_modulus)}
    if args.theta is not None:
        over["gravity"] = {"theta": float(args.theta)}
    if args.precision is not None:
        over["scene"]["precision"] = args.precision
    if args.height is not None:
        over["packing"] = {"height": float(args.height)}
    if args.length is not None:
        over["box"] = {"length": float(args.length)}
    return s.replace(**over)


def defaults(args, scene) -> dict:
    """Durations and sampling: paper size from T1 (Eq. 13, paper rheology), small fixed."""
    from warpgran import chute

    theta = scene.gravity.theta
    T1 = chute.t1_estimate(scene, theta)
    if args.small:
        return dict(T1=T1, window=3.0, tol=0.03, every=0.1, max_time=20.0, dy=1.0, smooth=5, decel_every=0.02,
                    decel_max=3.0, repose_rate=2.0, repose_start=16.0, repose_hold=1.0, base_time=4.0)
    return dict(T1=T1, window=T1, tol=0.02, every=T1 / 40.0, max_time=6.0 * T1, dy=2.0, smooth=4, decel_every=0.1,
                decel_max=15.0, repose_rate=0.05, repose_start=14.0, repose_hold=5.0, base_time=2.0 * T1)


def paths(args):
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    s = args.seed
    tag = "" if s == 1 else f"_s{s}"  # one table per seed (seed 1: results.json)
    return dict(out=out, prepared=out / f"prepared_s{s}.npz", steady=out / f"steady_s{s}.npz",
                accel=out / f"accel_s{s}.h5", decel=out / f"decel_s{s}.h5", results=out / f"results{tag}.json",
                md=out / f"results{tag}.md")


# ----------------------------------------------------------------------------- results table


def load_results(p) -> dict:
    if p["results"].exists():
        return json.loads(p["results"].read_text())
    return {"config": {}, "targets": {}, "details": {}}


def save_results(p, res) -> None:
    """The table as JSON (atomically; a NaN is written as null, which ``row`` and ``_fmt`` read as "no value")
    and as markdown."""
    write_json(p["results"], res)
    with atomic_file(p["md"]) as fh:
        fh.write(markdown(res).encode())


def row(res, key, *, measured, paper, tol=None, unit="", err=None, passed=None, note="", small=False):
    """One target: ``passed`` is |measured - paper| <= tol unless given."""
    if passed is None and tol is not None and paper is not None and measured is not None and np.isfinite(measured):
        passed = bool(abs(measured - paper) <= tol)
    res["targets"][key] = dict(measured=measured, err=err, paper=paper, tol=tol, unit=unit, passed=passed,
                               note=note, applies=not small)


def _fmt(x, nd=4):
    if x is None:
        return "-"
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, (int, float, np.floating)):
        return "nan" if not np.isfinite(x) else f"{x:.{nd}g}"
    return str(x)


def markdown(res) -> str:
    c = res.get("config", {})
    lines = ["# Chute-flow targets (issue 4; Parez et al. 2016, h = 96 d, theta = 17 deg)", ""]
    lines.append(", ".join(f"{k} = {_fmt(v)}" for k, v in c.items()))
    lines += ["", "| target | measured | +/- | paper | tol | unit | pass | note |", "|---|---|---|---|---|---|---|---|"]
    for k, r in res["targets"].items():
        ok = r["passed"]
        status = "-" if ok is None else ("pass" if ok else "FAIL")
        if not r.get("applies", True):
            status += " (small: not the paper's system)"
        lines.append(f"| {k} | {_fmt(r['measured'])} | {_fmt(r['err'])} | {_fmt(r['paper'])} | {_fmt(r['tol'])} | "
                     f"{r['unit']} | {status} | {r['note']} |")
    return "\n".join(lines) + "\n"


def record_config(res, args, scene, dflt) -> None:
    if args.command not in ("report", "accel_report") or "device" not in res["config"]:
        res["config"]["device"] = args.device  # where the runs ran (a report keeps it)
    res["config"].update(scene=scene.scene.name, small=bool(args.small),
                         youngs_modulus=scene.material.youngs_modulus, dt=scene.dt, h_d=scene.packing.height,
                         length_d=scene.box.length, theta=scene.gravity.theta, precision=scene.scene.precision,
                         base=f"spacing {scene.base.spacing}, jitter {scene.base.jitter}, layers {scene.base.layers}",
                         T1_paper_rheology=dflt["T1"])


# ----------------------------------------------------------------------------- parts


def cmd_prepare(args, scene, dflt, p, res):
    from warpgran import chute

    t = time.perf_counter()
    prep = chute.prepare(scene, device=args.device, path=p["prepared"], drag_rate=args.drag_rate,
                         progress=args.verbose, use_graph=_graph(args))
    wall = time.perf_counter() - t
    log(f"prepare: {prep.sim.model.n} grains, {prep.steps} steps ({prep.time:.2f} s) in {wall:.1f} s wall; "
        f"K = {prep.ke_ratio:.2e}, h = {prep.thickness / scene.diameter:.2f} d, s = {prep.solid_fraction:.3f}")
    res["details"]["prepare"] = dict(grains=prep.sim.model.n, steps=prep.steps, sim_time=prep.time, wall=wall,
                                     ke_ratio=prep.ke_ratio, ke_tol=prep.ke_tol,
                                     thickness_d=prep.thickness / scene.diameter, solid_fraction=prep.solid_fraction)
    row(res, "prepare: at rest, KE/(N m g d)", measured=prep.ke_ratio, paper=None, passed=prep.ke_ratio < prep.ke_tol,
        note=f"criterion < {prep.ke_tol:g}, reached without drag", small=args.small)
    return prep


def _save_profiles(path, profiles, profiler, sim):
    """HDF5 profiles (the layout of warpgran.profiles)."""
    from warpgran import measure as ms

    ms.save_profiles(path, profiles, profiler=profiler, sim=sim)


def _graph(args):
    return False if args.no_graph else None


def _need(path, what):
    if not Path(path).exists():
        sys.exit(f"chute_targets: {path} missing: run '{what}' first (same --out, --seed, --small, --youngs-modulus)")


def _bulk(prof, d, bottom=3.0, top=2.0):
    return (prof.depth > top * d) & (prof.depth < prof.thickness - bottom * d)


def _weight_above(prof, scene, theta) -> np.ndarray:
    """measure.weight_above of a profile with the scene's density and gravity."""
    from warpgran import measure as ms

    return ms.weight_above(prof.depth, prof.solid_fraction, rho=scene.grains.density, g=scene.gravity.g,
                           theta_deg=theta)


def cmd_rest(args, scene, dflt, p, res):
    from warpgran import chute
    from warpgran import measure as ms

    _need(p["prepared"], "prepare")
    sim = chute.from_prepared(p["prepared"], chute.rest_scene(scene), device=args.device, use_graph=_graph(args))
    pr = ms.SlabProfiler(sim, dy=dflt["dy"] * scene.diameter)
    prof = pr.profile()
    d = scene.diameter
    bulk = _bulk(prof, d, bottom=2.0)
    s_b = float(np.mean(prof.solid_fraction[bulk]))
    lit = ms.lithostatic(prof.depth, s_b, rho=scene.grains.density, g=scene.gravity.g, theta_deg=0.0)
    ratio = float(np.mean(prof.normal_stress[bulk]) / np.mean(lit[bulk]))
    worst = float(np.max(np.abs(prof.normal_stress[bulk] / lit[bulk] - 1)))
    log(f"rest: depth-averaged N / (s rho g y) = {ratio:.4f} (worst bin {worst:.3f}), s = {s_b:.3f}")
    row(res, "rest: depth-averaged N / lithostatic", measured=ratio, paper=1.0, tol=0.02,
        note=f"worst bin {worst:.3f}; s rho g y with the bulk s", small=args.small)
    w_ratio = float(np.mean(prof.normal_stress[bulk]) / np.mean(_weight_above(prof, scene, 0.0)[bulk]))
    row(res, "rest: depth-averaged N / weight above", measured=w_ratio, paper=1.0, tol=0.02,
        note="rho g int_0^y s dy' with the measured s(y)", small=args.small)
    row(res, "rest: solid fraction (bulk)", measured=s_b, err=float(np.std(prof.solid_fraction[bulk])), paper=0.80,
        tol=0.02, note="+/-: std over depth", small=args.small)
    res["details"]["rest"] = dict(depth=prof.depth.tolist(), N=prof.normal_stress.tolist(), lithostatic=lit.tolist(),
                                  s=prof.solid_fraction.tolist())


def cmd_accel(args, scene, dflt, p, res):
    from warpgran import chute
    from warpgran import measure as ms

    _need(p["prepared"], "prepare")
    d, theta = scene.diameter, scene.gravity.theta
    sim = chute.from_prepared(p["prepared"], scene, device=args.device, use_graph=_graph(args))
    pr = ms.SlabProfiler(sim, dy=dflt["dy"] * scene.diameter)
    window = args.window or dflt["window"]
    tol = args.tol or dflt["tol"]
    every = args.every or dflt["every"]
    max_time = args.max_time or dflt["max_time"]
    log(f"accel: theta = {theta} deg, window {window:.3g} s, every {every:.3g} s, up to {max_time:.3g} s "
        f"({int(max_time / scene.dt):,} steps of {scene.dt:.3g} s)")
    t0 = time.perf_counter()
    state = {"last": t0}

    def progress(s, prof):
        if time.perf_counter() - state["last"] > 20:
            state["last"] = time.perf_counter()
            log(f"  t = {s.time:.2f} s  vbar = {chute.mean_velocity(s):.3f} m/s  "
                f"({s.step_count / (time.perf_counter() - t0):,.0f} steps/s)")
        if args.wall and time.perf_counter() - t0 > args.wall:
            log("  wall-clock limit reached: stopping (results are partial)")
            return True
        return False

    ts, vs = [0.0], [0.0]
    found = {"t": None}

    def cb(s, prof):
        ts.append(s.time)
        vs.append(chute.mean_velocity(s))
        if found["t"] is None and chute.is_steady(ts, vs, window, tol, 0.05 * math.sqrt(9.81 * d)):
            found["t"] = s.time
            # one more window of steady data for the averages
            state["stop_at"] = s.time + window
        if "stop_at" in state and s.time >= state["stop_at"]:
            return True
        return progress(s, prof)

    profiles = chute.record(sim, max_time, every, profiler=pr, callback=cb)
    wall = time.perf_counter() - t0
    steps = sim.step_count
    log(f"accel: {steps:,} steps in {wall:.1f} s ({steps / wall:,.0f} steps/s, "
        f"{steps * sim.model.n / wall:.3g} grain-steps/s); steady at {found['t']}")
    _save_profiles(p["accel"], profiles, pr, sim)
    chute.save_prepared(sim, p["steady"], time=sim.time, theta=theta)
    res["details"]["accel"] = dict(steps=steps, wall=wall, steps_per_s=steps / wall, t_steady=found["t"],
                                   times=list(ts), mean_velocity=list(vs))
    analyse_accel(args, scene, dflt, res, profiles)


def cmd_accel_report(args, scene, dflt, p, res):
    """Re-analyse the profiles of an earlier ``accel`` part (its HDF5 file and results.json)."""
    from warpgran import measure as ms

    _need(p["accel"], "accel")
    if "accel" not in res["details"]:
        sys.exit(f"chute_targets: no accel details in {p['results']}")
    analyse_accel(args, scene, dflt, res, ms.load_profiles(p["accel"]))


def steady_stats(profiles, scene, window: float):
    """Steady-flow measures of a run from rest: the time average over the last ``window`` [s] of the record
    (the steady-state detector found the window before it steady already), its bulk mask, and a dict with
    I, mu = tau/N, s (bulk means), slip (chute.base_slip), N / lithostatic (bulk s), N / weight above,
    steady_from [s] and n_profiles."""
    from warpgran import chute
    from warpgran import measure as ms

    theta = scene.gravity.theta
    t_end = profiles[-1].time
    st = ms.time_average(profiles, t_end - window, t_end)
    bulk = _bulk(st, scene.diameter)
    s_b = float(np.mean(st.solid_fraction[bulk]))
    lit = ms.lithostatic(st.depth, s_b, rho=scene.grains.density, g=scene.gravity.g, theta_deg=theta)
    n_bulk = float(np.mean(st.normal_stress[bulk]))
    return st, bulk, dict(I=float(np.mean(st.inertial_number[bulk])),
                          mu=float(np.sum(st.shear_stress[bulk]) / np.sum(st.normal_stress[bulk])), s=s_b,
                          slip=chute.base_slip(st), n_lit=n_bulk / float(np.mean(lit[bulk])),
                          n_weight=n_bulk / float(np.mean(_weight_above(st, scene, theta)[bulk])),
                          steady_from=t_end - window,
                          n_profiles=sum(1 for q in profiles if t_end - window <= q.time <= t_end))


def transient_fit(profiles, t_steady, every: float, smooth: int):
    """mu(I) fit of Eq. 4 over the acceleration (Fig. 3b): profiles from the first sample with flow to the
    steady time (the end of the record if none); raises ValueError without enough points."""
    from warpgran import chute

    t_to = t_steady if t_steady is not None else profiles[-1].time
    flowing = [q for q in profiles if every <= q.time <= t_to]
    return chute.fit_mu_of_I_profiles(flowing, mode="per_depth", smooth=smooth, I_min=1e-4)


def pooled_fit(profiles, t_steady, every: float, smooth: int):
    """The pooled estimator (all (I, mu) points of all depths and instants) over the same transient."""
    from warpgran import chute

    t_to = t_steady if t_steady is not None else profiles[-1].time
    flowing = [q for q in profiles if every <= q.time <= t_to]
    return chute.fit_mu_of_I_profiles(flowing, mode="pooled", smooth=smooth, I_min=1e-4)


def analyse_accel(args, scene, dflt, res, profiles):
    """The accel targets from the profiles of a run from rest at theta (and res["details"]["accel"])."""
    from warpgran import chute

    det = res["details"]["accel"]
    d, theta = scene.diameter, scene.gravity.theta
    window = args.window or dflt["window"]
    tol = args.tol or dflt["tol"]
    every = args.every or dflt["every"]
    steps, wall, t_st, ts, vs = det["steps"], det["wall"], det["t_steady"], det["times"], det["mean_velocity"]
    t_end = profiles[-1].time
    st, bulk, m = steady_stats(profiles, scene, window)
    steady_from, n_avg = m["steady_from"], m["n_profiles"]
    I_inf, mu_inf, s_b, slip, n_ratio, w_ratio = m["I"], m["mu"], m["s"], m["slip"], m["n_lit"], m["n_weight"]
    try:
        fit = transient_fit(profiles, t_st, every, args.smooth or dflt["smooth"])
        pooled = pooled_fit(profiles, t_st, every, args.smooth or dflt["smooth"])
    except ValueError as e:
        fit = pooled = None
        log(f"accel: mu(I) fit failed: {e}")
    small = args.small
    row(res, "accel: steady state reached", measured=t_st, paper=None, passed=t_st is not None, unit="s",
        note=f"means over consecutive {window:.3g} s windows differ < {tol:g}", small=small)
    row(res, "accel: steady I_inf (bulk)", measured=I_inf, err=float(np.std(st.inertial_number[bulk])), paper=0.041,
        tol=0.008, note="+/-: std over depth", small=small)
    row(res, "accel: steady mu_inf = tau/N (bulk)", measured=mu_inf, paper=round(math.tan(math.radians(theta)), 4),
        tol=0.01, note="momentum balance: tan(theta)", small=small)
    row(res, "accel: base slip v(base + d/2)/v_surface", measured=slip["slip"], paper=0.02, tol=None,
        passed=slip["slip"] < 0.02, note=f"target < 2%; no-slip Bagnold value {slip['bagnold_no_slip']:.4f}",
        small=small)
    row(res, "accel: steady depth-averaged N / lithostatic", measured=n_ratio, paper=1.0, tol=0.02,
        note=f"s rho g cos(theta) y, bulk s; mean of {n_avg} profiles over the last {window:.3g} s", small=small)
    # momentum balance: N(y) = rho g cos(theta) int_0^y s dy' (the weight of the grains above, measured s)
    row(res, "accel: steady depth-averaged N / weight above", measured=w_ratio, paper=1.0, tol=0.02,
        note="rho g cos(theta) int_0^y s dy' with the measured s(y)", small=small)
    if fit is not None:
        row(res, "accel: tan(theta_r) from mu(I) fit", measured=fit.tan_theta_r, err=fit.tan_theta_r_err, paper=0.26,
            tol=0.01, note=f"{fit.n_depths} depths, {fit.n_points} points; +/- std over depths (sem "
                           f"{fit.tan_theta_r_sem:.3g}); pooled estimator {pooled.tan_theta_r:.3f}", small=small)
        row(res, "accel: beta from mu(I) fit", measured=fit.beta, err=fit.beta_err, paper=1.35, tol=0.08,
            note=f"sem {fit.beta_sem:.3g}; pooled estimator {pooled.beta:.3f}", small=small)
    # the steady profile against Bagnold: v = A (H^alpha - y^alpha), H (no-slip depth) and alpha free
    try:
        bf = chute.bagnold_fit(st)
    except (ValueError, RuntimeError) as e:
        bf = None
        log(f"accel: Bagnold fit failed: {e}")
    if bf is not None:
        row(res, "accel: steady Bagnold exponent alpha (H, alpha free)", measured=bf["alpha"], err=bf["alpha_err"],
            paper=1.5, tol=0.1, note=f"v = A (H^alpha - y^alpha) over {bf['bulk'][0]:.3g}-{bf['bulk'][1]:.3g} m; "
                                     f"H = {bf['H']:.3g} +/- {bf['H_err']:.2g} m", small=small)
        row(res, "accel: steady rms(v - Bagnold fit) / v_surface (bulk)", measured=bf["rms_dev"], paper=0.0,
            tol=0.02, note=f"top {bf['bulk'][0]:.3g} m and lowest 2 d excluded; bulk I = {bf['I_mean']:.4f} +/- "
                           f"{bf['I_std']:.4f} "
                           "(std over depth)", small=small)
    # solid fraction in time: at flow onset, mid-acceleration, steady
    marks = {"onset": every, "mid": 0.5 * (t_st or t_end), "steady": t_end}
    sf = {}
    for k, tm in marks.items():
        q = min(profiles, key=lambda q: abs(q.time - tm))
        b = _bulk(q, d)
        sf[k] = (float(q.time), float(np.mean(q.solid_fraction[b])), float(np.std(q.solid_fraction[b])))
    spread = max(v[1] for v in sf.values()) - min(v[1] for v in sf.values())
    row(res, "accel: solid fraction constant in time (max - min)", measured=spread, paper=0.0, tol=0.02,
        note="; ".join(f"{k} t={v[0]:.3g}: {v[1]:.3f}+/-{v[2]:.3f}" for k, v in sf.items()), small=small)
    row(res, "accel: steady solid fraction (bulk)", measured=s_b, err=float(np.std(st.solid_fraction[bulk])),
        paper=0.80, tol=0.02, note="+/-: std over depth", small=small)
    res["details"]["accel"] = dict(steps=steps, wall=wall, steps_per_s=steps / wall, t_steady=t_st, t_end=t_end,
                                   steady_from=steady_from, n_steady_profiles=n_avg,
                                   fit=fit.as_dict() if fit else None,
                                   pooled_fit=pooled.as_dict() if pooled else None, bagnold=bf, slip=slip,
                                   solid_fraction=sf,
                                   times=list(ts), mean_velocity=list(vs), steady_depth=st.depth.tolist(),
                                   steady_velocity=st.velocity.tolist(), steady_I=st.inertial_number.tolist(),
                                   steady_mu=st.friction.tolist())
    log(f"accel: I_inf = {I_inf:.4f}, mu_inf = {mu_inf:.4f}, slip = {slip['slip']:.4f}, N/lit = {n_ratio:.4f}, "
        + (f"tan(theta_r) = {fit.tan_theta_r:.4f} +/- {fit.tan_theta_r_err:.4f}, beta = {fit.beta:.3f} +/- "
           f"{fit.beta_err:.3f}" if fit else "no fit"))


def cmd_ensemble(args, scene, dflt, p, res):
    """Mean and standard error over seeds (``--seeds``) of the steady-flow and mu(I) targets, from each seed's
    saved accel profiles (run ``prepare`` and ``accel`` with ``--seed`` for each first)."""
    from warpgran import measure as ms

    seeds = [int(x) for x in str(args.seeds).split(",") if x]
    theta = scene.gravity.theta
    window = args.window or dflt["window"]
    every = args.every or dflt["every"]
    per = []
    for sd in seeds:
        ps = paths(argparse.Namespace(out=args.out, seed=sd))
        _need(ps["accel"], f"accel --seed {sd}")
        profiles = ms.load_profiles(ps["accel"])
        rs = load_results(ps)
        t_st = rs["details"].get("accel", {}).get("t_steady")
        _, _, m = steady_stats(profiles, scene, window)
        fit = transient_fit(profiles, t_st, every, args.smooth or dflt["smooth"])
        per.append(dict(seed=sd, I=m["I"], mu=m["mu"], s=m["s"], slip=m["slip"]["slip"], n_weight=m["n_weight"],
                        tan_theta_r=fit.tan_theta_r, beta=fit.beta))
        log(f"ensemble: seed {sd}: " + ", ".join(f"{k} = {v:.4g}" for k, v in per[-1].items() if k != "seed"))
    n = len(per)
    targets = [("I", "steady I_inf (bulk)", 0.041, 0.008), ("mu", "steady mu_inf = tau/N", math.tan(math.radians(theta)), 0.01),
               ("n_weight", "steady N / weight above", 1.0, 0.02), ("s", "steady solid fraction", 0.80, 0.02),
               ("tan_theta_r", "tan(theta_r), mu(I) fit", 0.26, 0.01), ("beta", "beta, mu(I) fit", 1.35, 0.08),
               ("slip", "base slip", 0.02, None)]
    for key, name, paper, tol in targets:
        vals = np.array([q[key] for q in per])
        sem = float(np.std(vals, ddof=1) / math.sqrt(n)) if n > 1 else None
        passed = bool(vals.mean() < paper) if key == "slip" else None
        row(res, f"ensemble ({n} seeds): {name}", measured=float(vals.mean()), err=sem, paper=round(paper, 4), tol=tol,
            passed=passed, note="+/-: standard error over seeds " + str(seeds), small=args.small)
    res["details"]["ensemble"] = per


def cmd_decel(args, scene, dflt, p, res):
    from warpgran import chute
    from warpgran import measure as ms

    _need(p["steady"], "accel")
    d = scene.diameter
    dscene = scene.replace(gravity={"theta": 0.0, "schedule": "constant"})
    sim = chute.from_prepared(p["steady"], dscene, device=args.device, use_graph=_graph(args))
    pr = ms.SlabProfiler(sim, dy=dflt["dy"] * d)
    t0 = time.perf_counter()
    run = chute.run_until_stopped(sim, every=dflt["decel_every"], max_time=dflt["decel_max"], profiler=pr)
    wall = time.perf_counter() - t0
    _save_profiles(p["decel"], run.profiles, pr, sim)
    ts = chute.stop_times(run.profiles)
    p0 = run.profiles[0]
    inside = (p0.depth > 0) & (p0.depth < p0.thickness - 0.5 * d) & np.isfinite(ts)
    depth, tstop = p0.depth[inside], ts[inside]
    rank = float(np.corrcoef(np.argsort(np.argsort(depth)), np.argsort(np.argsort(tstop)))[0, 1]) if len(depth) > 2 \
        else float("nan")
    mid = run.profiles[len(run.profiles) // 2]
    b = _bulk(mid, d)
    log(f"decel: stopped at {run.t_event} s ({wall:.1f} s wall); rank corr(depth, stop time) = {rank:.3f}")
    row(res, "decel: every depth stops", measured=run.t_event, paper=None, passed=run.t_event is not None, unit="s",
        note=f"|v| < {chute.default_v_stop(p0, sim):.3g} m/s (5% of the initial surface velocity)", small=args.small)
    row(res, "decel: stops from the bottom up, rank corr(depth, t_stop)", measured=rank, paper=-1.0, tol=0.3,
        note="Fig. 4b: deeper layers stop first", small=args.small)
    row(res, "decel: solid fraction mid-deceleration (bulk)", measured=float(np.mean(mid.solid_fraction[b])),
        err=float(np.std(mid.solid_fraction[b])), paper=0.80, tol=0.02, note=f"t = {mid.time:.3g} s",
        small=args.small)
    res["details"]["decel"] = dict(wall=wall, t_stop=run.t_event, depth=depth.tolist(), stop_time=tstop.tolist())


def cmd_repose(args, scene, dflt, p, res):
    from warpgran import chute

    _need(p["prepared"], "prepare")
    sim = chute.from_prepared(p["prepared"], chute.rest_scene(scene), device=args.device, use_graph=_graph(args))
    rate = args.rate or dflt["repose_rate"]
    t0 = time.perf_counter()
    r = chute.angle_of_repose(sim, theta_start=dflt["repose_start"], rate=rate, hold_time=dflt["repose_hold"])
    wall = time.perf_counter() - t0
    log(f"repose: theta_sr = {r.theta_static}, theta_r = {r.theta_dynamic} ({rate} deg/s, {wall:.1f} s wall)")
    row(res, "repose: static angle theta_sr", measured=r.theta_static, paper=17.0, tol=1.0, unit="deg",
        note=f"raise at {rate} deg/s until vbar > 0.1 sqrt(g d) for 10 sqrt(d/g)", small=args.small)
    row(res, "repose: dynamic angle theta_r", measured=r.theta_dynamic, paper=14.0, tol=1.0, unit="deg",
        note=f"lower at {rate} deg/s until vbar < 0.01 sqrt(g d); lags by ~ rate x T1", small=args.small)
    res["details"]["repose"] = dict(wall=wall, rate=rate, times=r.times.tolist()[::10], slopes=r.slopes.tolist()[::10],
                                    mean_velocity=r.mean_velocity.tolist()[::10])


BASES = ((1.0, 0.1, 1), (1.2, 0.2, 1), (1.5, 0.3, 1), (1.0, 0.5, 2))


def cmd_base(args, scene, dflt, p, res):
    from warpgran import chute
    from warpgran import measure as ms

    out = []
    for spacing, jitter, layers in BASES:
        sc_b = scene.replace(base={"spacing": spacing, "jitter": jitter, "layers": layers})
        t0 = time.perf_counter()
        prep = chute.prepare(sc_b, device=args.device, drag_rate=args.drag_rate, use_graph=_graph(args))
        path = p["out"] / f"base_{spacing}_{jitter}_{layers}.npz"
        chute.save_prepared(prep.sim, path)
        sim = chute.from_prepared(path, sc_b, device=args.device, use_graph=_graph(args))
        pr = ms.SlabProfiler(sim, dy=dflt["dy"] * scene.diameter)
        T = dflt["base_time"]
        profs = chute.record(sim, T, dflt["every"], profiler=pr)
        st = ms.time_average(profs, 0.5 * T, T)
        sl = chute.base_slip(st)
        out.append(dict(spacing=spacing, jitter=jitter, layers=layers, **sl, wall=time.perf_counter() - t0))
        log(f"base spacing {spacing} jitter {jitter} layers {layers}: slip {sl['slip']:.4f} "
            f"(no-slip Bagnold {sl['bagnold_no_slip']:.4f}), v_surface {sl['v_surface']:.3f} m/s")
        path.unlink()
    res["details"]["base"] = out
    for o in out:
        row(res, f"base: slip, spacing {o['spacing']} jitter {o['jitter']} layers {o['layers']}", measured=o["slip"],
            paper=0.02, tol=None, passed=o["excess"] < 0.02,
            note=f"excess over no-slip Bagnold {o['excess']:+.4f}; v_surface {o['v_surface']:.3g} m/s after "
                 f"{dflt['base_time']:.3g} s", small=args.small)


PARTS = {"prepare": cmd_prepare, "rest": cmd_rest, "accel": cmd_accel, "accel_report": cmd_accel_report,
         "decel": cmd_decel, "repose": cmd_repose, "base": cmd_base, "ensemble": cmd_ensemble}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("command", choices=list(PARTS) + ["all", "report"])
    ap.add_argument("--small", action="store_true", help="chute_small scene, short runs (CPU smoke check)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", default=None, help="output folder (default: <tmp>/warpgran_chute_targets[_small])")
    ap.add_argument("--youngs-modulus", type=float, default=None, help="soften the grains [Pa] (speed for accuracy)")
    ap.add_argument("--theta", type=float, default=None, help="slope [deg] (default: the scene's)")
    ap.add_argument("--precision", choices=("float32", "mixed", "float64"), default=None)
    ap.add_argument("--seed", type=int, default=1, help="initial configuration (seed 1 writes results.json, "
                                                       "seed k results_s<k>.json)")
    ap.add_argument("--seeds", default="1,2,3", help="ensemble: the seeds to average")
    ap.add_argument("--height", type=float, default=None, help="layer thickness h [d] (default: the scene's)")
    ap.add_argument("--length", type=float, default=None, help="periodic length [d] (default: the scene's)")
    ap.add_argument("--drag-rate", type=float, default=1.0, help="prepare: drag in units of sqrt(g/d)")
    ap.add_argument("--window", type=float, default=None, help="accel: steady-state window [s]")
    ap.add_argument("--tol", type=float, default=None, help="accel: steady-state tolerance (0.02; small 0.03)")
    ap.add_argument("--every", type=float, default=None, help="accel: profile interval [s]")
    ap.add_argument("--max-time", type=float, default=None, help="accel: longest run [s]")
    ap.add_argument("--smooth", type=int, default=None, help="accel: profiles averaged per mu(I) point")
    ap.add_argument("--rate", type=float, default=None, help="repose: tilt rate [deg/s]")
    ap.add_argument("--wall", type=float, default=None, help="accel: wall-clock limit [s] (partial results)")
    ap.add_argument("--no-graph", action="store_true",
                    help="step without CUDA graphs (the solver's graph failed to instantiate on an H100 here)")
    ap.add_argument("--verbose", action="store_true")
    args = ap.parse_args(argv)
    if args.verbose:  # warpgran.chute.prepare's progress lines are log records
        import logging

        logging.basicConfig(level=logging.INFO, format="%(message)s")
    name = "warpgran_chute_targets" + ("_small" if args.small else "")
    args.out = args.out or str(Path(tempfile.gettempdir()) / name)

    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no init banner or module-load lines on stdout
    wp.init()
    scene = make_scene(args)
    dflt = defaults(args, scene)
    p = paths(args)
    if args.command == "ensemble":  # its own table
        p["results"], p["md"] = p["out"] / "results_ensemble.json", p["out"] / "results_ensemble.md"
    res = load_results(p)
    record_config(res, args, scene, dflt)
    if args.command == "report":
        save_results(p, res)
        print(markdown(res))
        return 0
    todo = ["prepare", "rest", "accel", "decel", "repose"] if args.command == "all" else [args.command]
    t0 = time.perf_counter()
    for part in todo:
        log(f"== {part}")
        PARTS[part](args, scene, dflt, p, res)
        save_results(p, res)
    log(f"done in {time.perf_counter() - t0:.1f} s; results in {p['md']}")
    print(markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
