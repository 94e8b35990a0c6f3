"""T1 scaling study (Parez, Aharonov & Toussaint, PRE 93, 042902, 2016, Sec. IV.D and Fig. 6).

Usage::

    python studies/t1_scaling.py --h 12,16 --theta 22 --seeds 1,2 [--d 0.1] [--youngs-modulus 2e7] \
        [--device cpu|cuda:0] [--workers 2] [--dask SCHEDULER_ADDRESS] [--max-time S] --out study.json
    warpgran plot 6 --study study.json --out fig6.png       # Fig. 6 (viz.figures.fig6_t1)

Each case (h [d], d [m], theta [deg], seed) is one 2D chute flow built from
``warpgran/scenes/chute_small.toml`` (paper grains and contacts, rough base; softened grains:
Young's modulus ``--youngs-modulus`` [Pa], default 2e7, so dt = 0.1 d sqrt(rho/E) [s]; periodic length
32 d) with ``packing.height = h``, ``grains.diameter = d``, ``gravity.theta = theta``, ``scene.seed = seed``
(softness limit: at 22 deg, E = 2e7 Pa runs h = 12 d and 16 d, but h = 24 d stops with an overlap
above 0.25 r after ~11 s of flow; use ``--youngs-modulus 1e8`` there, dt = 5e-5 s):

1. ``chute.prepare``: sedimentation at rest under vertical gravity.
2. ``chute.from_prepared`` at slope theta: acceleration from rest, a depth profile
   (``measure.SlabProfiler``, bins 1 d high) every ``every`` s, until the depth-averaged velocity is
   steady (means over two consecutive windows of W s differ by < ``--tol``, as ``chute.is_steady``;
   W = max(T1_guess, 3 s)) and then one more window W, or until the time cap ``--max-time`` s
   (default 10 T1_guess; T1_guess from ``chute.t1_estimate`` with theta_r = 16 deg, beta = 0.7,
   s = 0.8, the rheology of the thin soft layers).
3. mu(I) over the transient (paper Fig. 3b): ``chute.fit_mu_of_I_profiles`` of the profiles from the
   first sample to the steady time (averages of ``--smooth`` consecutive profiles, depths 2 d below the
   surface to 3 d above the base) -> beta [-] and tan(theta_r) [-], uncertainty the standard deviation
   over depths.
4. Predicted T1 [s]: Eq. (13), ``theory.t1(FlowParams(h, d, theta, theta_r, beta, s))``, with h [m] the
   measured thickness (free surface - base level, mean over the profiles), s [-] the measured solid
   fraction (core 0.1 h-0.9 h, mean over the run) and the fitted beta; ``t1_predicted_err`` =
   T1 beta_err / beta (T1 ~ 1/beta).
5. Measured T1 [s] (``t1_measured``): ``theory.fit_exponential_t1`` of the DEPTH-AVERAGED velocity
   vbar(t) = sum(m v_x) / sum(m) [m/s] of all mobile grains (on the device, every sample),
   vbar(t) - vbar_inf ~ A exp(-t/T1), vbar_inf the mean over the last two windows (the steady state;
   without one, the last 20 % of the record, and ``steady`` is false), only t >= 0.25 T1_predicted
   used (the faster modes n > 1 have decayed; Table I: T2 = T1/6.6). Also reported:
   ``t1_measured_core`` (+ ``_err``), the paper's form: one T1 shared by v(y, t) - v(y, inf) at the
   core depths 0.1 h-0.9 h (as ``viz.figures.measured_t1``).

Output ``--out`` (.json): a list of rows, one per case, with h [d], d [m], theta [deg], seed, n_grains,
t1_measured, t1_measured_err, t1_predicted, t1_predicted_err [s], beta, beta_err, tan_theta_r,
tan_theta_r_err [-], theta_r [deg], s [-], h_measured [m], v_inf [m/s], t_steady [s] (null if not
reached), t_end [s], steady, steps (of the flow run), dt [s], youngs_modulus [Pa], wall_s (prepare +
flow) [s], device, group; readable by ``viz.figures.fig6_t1(studies=[out])``. Failed cases are
reported on stderr and left out (exit status 1). Cases run in parallel: a local process pool
(``--workers``, spawned processes) or a Dask cluster (``--dask ADDRESS``; needs the ``dask`` extra,
``pip install warpgran[dask]``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SCENE = ROOT / "warpgran" / "scenes" / "chute_small.toml"

# rheology of the thin softened layers (docs/figures/README.md: tan theta_r ~ 0.29, beta ~ 0.65-0.84),
# only to size the windows and the time cap
GUESS = dict(theta_r=16.0, beta=0.7, s=0.8)


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def make_scene(h: float, d: float, theta: float, seed: int, youngs_modulus: float | None):
    from warpgran import scene as sc

    s = sc.load(SCENE)
    over = {"scene": {"seed": int(seed)}, "grains": {"diameter": float(d)}, "packing": {"height": float(h)},
            "gravity": {"theta": float(theta), "schedule": "constant"}}
    if youngs_modulus is not None:
        over["material"] = {"youngs_modulus": float(youngs_modulus)}
    return s.replace(**over)


def _init_warp():
    os.environ.setdefault("WARP_CACHE_PATH", os.path.join(os.path.expanduser("~"), ".cache", "warp-warpgran"))
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.config.quiet = True
    wp.init()


def measure_t1(t, v, v_inf, t1_predicted: float):
    """The study's measured T1: ``theory.fit_exponential_t1`` of v(t) - v_inf ~ A exp(-t/T1) [v in m/s, t in s] on
    t >= 0.25 T1_predicted only, where the faster modes have decayed (Table I: T2 = T1/6.6, so mode 2 is down by
    e^-1.65 relative to its start and its weight is 0.23 of mode 1's). v: (nt,) or (nt, m depths)."""
    from warpgran.theory import fit_exponential_t1

    return fit_exponential_t1(t, v, v_inf, t_min=0.25 * t1_predicted)


def run_case(case: dict) -> dict:
    """Run one case (dict with h [d], d [m], theta [deg], seed, and optional youngs_modulus [Pa],
    device, max_time [s], window [s], tol, every [s], smooth, workdir) and return its row (module doc)."""
    _init_warp()
    import numpy as np

    from warpgran import chute
    from warpgran import measure as ms
    from warpgran.theory import FlowParams, t1 as t1_eq13

    h, d, theta, seed = float(case["h"]), float(case.get("d", 0.1)), float(case["theta"]), int(case["seed"])
    device = case.get("device", "cpu")
    scene = make_scene(h, d, theta, seed, case.get("youngs_modulus"))
    g = scene.gravity.g
    T1g = chute.t1_estimate(scene, theta, **GUESS)
    window = float(case.get("window") or max(T1g, 3.0))
    tol = float(case.get("tol") or 0.03)
    max_time = float(case.get("max_time") or 10.0 * T1g)
    every = float(case.get("every") or min(0.2, max(0.05, T1g / 30.0)))
    smooth = int(case.get("smooth") or 5)
    tag = f"h{h:g}_d{d:g}_th{theta:g}_s{seed}"
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=case.get("workdir")) as tmp:
        prep_path = Path(tmp) / f"prepared_{tag}.npz"
        prep = chute.prepare(scene, device=device, path=prep_path)
        t_prep = time.perf_counter() - t_start
        sim = chute.from_prepared(prep_path, scene, device=device)
    pr = ms.SlabProfiler(sim, dy=d)
    v_min = 0.05 * math.sqrt(g * d)
    ts, vs = [sim.time], [chute.mean_velocity(sim)]
    st = {"t": None, "stop_at": None}

    def cb(s, p):
        ts.append(s.time)
        vs.append(chute.mean_velocity(s))
        if st["t"] is None and chute.is_steady(ts, vs, window, tol, v_min):
            st["t"] = s.time
            st["stop_at"] = s.time + window  # one more window of steady data for v_inf
        return st["stop_at"] is not None and s.time >= st["stop_at"] - 1e-9

    t0 = time.perf_counter()
    profiles = chute.record(sim, max_time, every, profiler=pr, callback=cb)
    t_run = time.perf_counter() - t0
    t = np.array(ts)
    vbar = np.array(vs)
    t_end = float(t[-1])
    t_st = st["t"]
    # steady state: the last two windows (or, without one, the last 20 % of the record)
    tail = t >= (t_st - window if t_st is not None else t[0] + 0.8 * (t_end - t[0]))
    v_inf = float(vbar[tail].mean())
    # thickness and solid fraction (core 0.1 h-0.9 h)
    h_m = float(np.mean([p.thickness for p in profiles[1:]]))
    core = (profiles[0].depth >= 0.1 * h_m) & (profiles[0].depth <= 0.9 * h_m)
    sf = np.stack([p.solid_fraction for p in profiles[1:]])[:, core]
    s_meas = float(np.nanmean(sf))
    # mu(I) over the transient
    flowing = [q for q in profiles if q.time >= every - 1e-12 and q.time <= (t_st if t_st is not None else t_end)]
    fit = chute.fit_mu_of_I_profiles(flowing, mode="per_depth", smooth=smooth, I_min=1e-4)
    beta, beta_err = float(fit.beta), float(fit.beta_err)
    if not (beta > 0 and 0 < fit.tan_theta_r):
        raise RuntimeError(f"{tag}: mu(I) fit gives beta = {beta:.3g}, tan(theta_r) = {fit.tan_theta_r:.3g}")
    params = FlowParams.from_degrees(h=h_m, d=d, theta=theta, theta_r=fit.theta_r, beta=beta, s=s_meas,
                                     rho=scene.grains.density, g=g)
    pred = t1_eq13(params)
    pred_err = pred * beta_err / beta if math.isfinite(beta_err) else float("nan")
    # measured T1: depth-averaged velocity
    ef = measure_t1(t, vbar, v_inf, pred)
    # the paper's form: v(y, t) at the core depths, one shared T1
    tp = np.array([p.time for p in profiles])
    vy = np.stack([p.velocity for p in profiles])[:, core]
    vy = vy[:, np.all(np.isfinite(vy), axis=0)]
    tail_p = tp >= (t_st - window if t_st is not None else tp[0] + 0.8 * (tp[-1] - tp[0]))
    try:
        ec = measure_t1(tp, vy, vy[tail_p].mean(axis=0), pred)
        t1c, t1c_err = float(ec.t1), float(ec.t1_err)
    except ValueError:
        t1c = t1c_err = float("nan")
    wall = time.perf_counter() - t_start

    def f(x):
        x = float(x)
        return x if math.isfinite(x) else None

    return dict(h=h, d=d, theta=theta, seed=seed, n_grains=int(sim.model.n), t1_measured=f(ef.t1),
                t1_measured_err=f(ef.t1_err), t1_predicted=f(pred), t1_predicted_err=f(pred_err), beta=f(beta),
                beta_err=f(beta_err), tan_theta_r=f(fit.tan_theta_r), tan_theta_r_err=f(fit.tan_theta_r_err),
                theta_r=f(fit.theta_r), s=f(s_meas), h_measured=f(h_m), v_inf=f(v_inf), t1_measured_core=f(t1c),
                t1_measured_core_err=f(t1c_err), t1_method="depth-averaged velocity (momentum / mass)",
                t_steady=t_st, t_end=t_end, steady=t_st is not None, window=window, max_time=max_time,
                every=every, steps=int(sim.step_count), dt=float(sim.model.dt),
                youngs_modulus=float(scene.material.youngs_modulus), prepare_steps=int(prep.steps),
                prepare_wall_s=t_prep, run_wall_s=t_run, wall_s=wall, device=device,
                group=f"warpgran d = {d:g} m, theta = {theta:g} deg")


def _safe(case: dict) -> dict:
    """run_case, returning {"case": ..., "error": ...} instead of raising (pool/Dask workers)."""
    try:
        return run_case(case)
    except Exception as e:  # noqa: BLE001 - reported per case
        return {"case": case, "error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}


def cases_of(args) -> list[dict]:
    hs = [float(x) for x in str(args.h).split(",") if x]
    ds = [float(x) for x in str(args.d).split(",") if x]
    ths = [float(x) for x in str(args.theta).split(",") if x]
    seeds = [int(x) for x in str(args.seeds).split(",") if x]
    extra = dict(youngs_modulus=args.youngs_modulus, device=args.device, max_time=args.max_time,
                 window=args.window, tol=args.tol, every=args.every, smooth=args.smooth)
    return [dict(h=h, d=d, theta=th, seed=s, **extra) for h in hs for d in ds for th in ths for s in seeds]


def run_cases(cases, *, workers: int = 1, dask: str | None = None) -> tuple[list, list]:
    """Run cases in parallel; (rows in case order, failures)."""
    results = [None] * len(cases)

    def done(i, r):
        results[i] = r
        c = cases[i]
        what = (f"FAILED: {r['error']}" if "error" in r else
                f"T1 measured {r['t1_measured']:.3g} s, predicted {r['t1_predicted']:.3g} s, "
                f"{r['steps']:,} steps, {r['wall_s']:.0f} s wall")
        log(f"case h = {c['h']:g} d, d = {c['d']:g} m, theta = {c['theta']:g}, seed {c['seed']}: {what}")

    if dask:
        try:
            from dask.distributed import Client, as_completed
        except ImportError:
            print("t1_scaling: --dask needs dask.distributed: pip install 'warpgran[dask]' (the dask extra)",
                  file=sys.stderr)
            sys.exit(2)
        with Client(dask) as client:
            futs = {client.submit(_safe, c, pure=False): i for i, c in enumerate(cases)}
            for fut in as_completed(list(futs)):
                done(futs[fut], fut.result())
    elif workers <= 1 or len(cases) == 1:
        for i, c in enumerate(cases):
            done(i, _safe(c))
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed as cf_completed

        with ProcessPoolExecutor(max_workers=min(workers, len(cases)), mp_context=mp.get_context("spawn")) as ex:
            futs = {ex.submit(_safe, c): i for i, c in enumerate(cases)}
            for fut in cf_completed(futs):
                done(futs[fut], fut.result())
    rows = [r for r in results if "error" not in r]
    bad = [r for r in results if "error" in r]
    return rows, bad


def table(rows) -> str:
    head = (f"{'h/d':>5} {'d[m]':>5} {'th':>5} {'seed':>4} {'N':>5} {'T1 meas [s]':>14} {'T1 pred [s]':>14} "
            f"{'ratio':>6} {'T1 core [s]':>12} {'beta':>11} {'tan th_r':>8} {'s':>5} {'steady':>7} "
            f"{'steps':>8} {'wall[s]':>7}")
    lines = [head]
    for r in rows:
        def pm(a, b, w):
            return f"{a:.3g}+/-{b:.2g}".rjust(w) if b is not None else f"{a:.3g}".rjust(w)
        ts = f"{r['t_steady']:.1f}" if r["t_steady"] is not None else "no"
        core = f"{r['t1_measured_core']:.3g}" if r["t1_measured_core"] is not None else "nan"
        lines.append(f"{r['h']:5g} {r['d']:5g} {r['theta']:5g} {r['seed']:4d} {r['n_grains']:5d} "
                     f"{pm(r['t1_measured'], r['t1_measured_err'], 14)} "
                     f"{pm(r['t1_predicted'], r['t1_predicted_err'], 14)} "
                     f"{r['t1_measured'] / r['t1_predicted']:6.3f} {core:>12} {pm(r['beta'], r['beta_err'], 11)} "
                     f"{r['tan_theta_r']:8.4f} {r['s']:5.3f} {ts:>7} {r['steps']:8d} {r['wall_s']:7.1f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--h", default="12,16,24", help="layer thicknesses [d], comma-separated")
    ap.add_argument("--d", default="0.1", help="grain diameters [m], comma-separated")
    ap.add_argument("--theta", default="22", help="slopes [deg], comma-separated")
    ap.add_argument("--seeds", default="1", help="seeds, comma-separated")
    ap.add_argument("--youngs-modulus", type=float, default=2e7, help="Young's modulus [Pa] (default 2e7)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--workers", type=int, default=2, help="local worker processes")
    ap.add_argument("--dask", default=None, metavar="SCHEDULER_ADDRESS", help="run cases on a Dask cluster")
    ap.add_argument("--max-time", type=float, default=None, help="time cap of a flow run [s] (default 10 T1_guess)")
    ap.add_argument("--window", type=float, default=None, help="steady-state window [s] (default max(T1_guess, 3))")
    ap.add_argument("--tol", type=float, default=None, help="steady-state tolerance (default 0.03)")
    ap.add_argument("--every", type=float, default=None, help="profile interval [s]")
    ap.add_argument("--smooth", type=int, default=None, help="profiles averaged per mu(I) point (default 5)")
    ap.add_argument("--out", required=True, help="study table (.json)")
    a = ap.parse_args(argv)
    if a.dask:
        try:
            import dask.distributed  # noqa: F401
        except ImportError:
            print("t1_scaling: --dask needs dask.distributed: pip install 'warpgran[dask]' (the dask extra)",
                  file=sys.stderr)
            return 2
    cases = cases_of(a)
    log(f"{len(cases)} case(s) on {a.device}, " + (f"Dask {a.dask}" if a.dask else f"{a.workers} worker(s)"))
    t0 = time.perf_counter()
    rows, bad = run_cases(cases, workers=a.workers, dask=a.dask)
    wall = time.perf_counter() - t0
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))
    for b in bad:
        print(f"t1_scaling: case {b['case']} failed: {b['error']}\n{b['traceback']}", file=sys.stderr)
    log(f"wrote {out}: {len(rows)} row(s), {len(bad)} failed; {wall:.1f} s wall")
    if rows:
        print(table(rows))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
