"""The unsteady-flow study for 3D spheres at quartz stiffness (issue 20), batched on one GPU, resumable across calls.

Usage::

    python -m warpgran.studies.t1_3d --group width --device cuda:0 --out results/t1_3d --wall 500
    python -m warpgran.studies.t1_3d --group h_series --width 16 --device cuda:0 --out results/t1_3d --wall 500
    python -m warpgran.studies.t1_3d --summary --out results/t1_3d             # tables and fits from the groups' rows.json
    python -m warpgran.studies.t1_3d --group tiny --device cpu --out /tmp/t1_3d  # CPU smoke run of the pipeline

Every case is a 3D chute flow from rest (``warpgran.batch.case_scene`` with ``dim = 3`` on the rough base and
box of ``warpgran/scenes/paper3d_h24_w16.toml``: quartz E = 1.31e10 Pa, the paper's grains, glued spheres, 48 d
along the flow, periodic along and across it; ``--box-length``, ``--youngs-modulus`` override), mixed precision,
run for ``--t1-multiple`` (default 5) times T1 of Eq. 13 with a guessed 3D rheology (``GUESS``: beta = 0.9,
s = 0.58, only to size the runs and the sampling; T1 does not depend on theta_r). Groups (3 seeds each, d = 0.1 m
unless named):

* ``width``:    lateral-size independence: h = 24 d at ``--theta`` (default 20 deg), widths 8, 16 and 32 d
* ``h_series``: h in {12, 16, 24, 32, 48} d at ``--theta``, width ``--width`` d (default 16; choose it from
  ``width``)
* ``slopes``:   h = 24 d at 22, 24 and 26 deg, width ``--width`` (with h_series' 20 deg: the steady mu(I))
* ``d0.3``, ``d1``: h in {12, 24, 48} d at ``--theta``, d = 0.3 m and 1 m, width ``--width`` (the exponent of d)
* ``tiny``:     h = 4 d at 25 deg, widths 4 and 5 d, for the CPU test (with ``--youngs-modulus 3e6
  --box-length 8 --t1-multiple 1 --seeds 1 --mu-depths 0.5,1.5``)

Each group runs as batches (``warpgran.batch.run_batch``: sedimented together, flowed together), one per width
and grain size (scenes of other periodic widths cannot share a batch: :func:`run_group`); a call that reaches
``--wall`` seconds checkpoints, and the same command again continues. Per run ``OUT/GROUP/NAME/`` holds
prepared.npz, vbar.npz, profiles.h5; ``OUT/GROUP/rows.json`` the rows: the batch's (status, v(t), sizes,
timings) and :func:`analyse`'s measures (s, h, the mu(I) fit of the transient, T1 measured and by Eq. 13, the
steady profile against Bagnold, base slip). ``--summary`` reads every group's rows.json and prints
:func:`summary` (means over seeds, lateral-size spread, fitted exponents of h and d with 95 % intervals).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from warpgran.scene import SCENES_DIR  # noqa: E402 (no warp import)

SCENE = SCENES_DIR / "paper3d_h24_w16.toml"
# Guessed 3D rheology, only to size the runs: the linearised mu(I) of Jop, Forterre & Pouliquen (Nature 441, 727,
# 2006; glass beads: (mu_2 - mu_s) / I_0 = (tan 32.76 - tan 20.9) / 0.279 = 0.93) and a dense-flow solid fraction
GUESS = dict(beta=0.9, s=0.58)
SEEDS = (1, 2, 3)
WIDTH = 16.0  # [d], the h series' default lateral width
THETA = 20.0  # [deg], the slope of the width, h and d series


def groups(width: float = WIDTH, theta: float = THETA) -> dict:
    """Group name -> list of (h [d], d [m], theta [deg], width [d]); ``width`` [d] and ``theta`` [deg] of the
    groups that do not vary them."""
    w, th = float(width), float(theta)
    return {
        "width": [(24, 0.1, th, ww) for ww in (8.0, 16.0, 32.0)],
        "h_series": [(h, 0.1, th, w) for h in (12, 16, 24, 32, 48)],
        "slopes": [(24, 0.1, t, w) for t in (22.0, 24.0, 26.0)],
        "d0.3": [(h, 0.3, th, w) for h in (12, 24, 48)],
        "d1": [(h, 1.0, th, w) for h in (12, 24, 48)],
        "tiny": [(4, 0.1, 25.0, 4.0), (4, 0.1, 25.0, 5.0)],
    }


def t1_guess(h_d: float, d: float, theta: float, g: float = 9.81) -> float:
    """T1 [s] of Eq. 13 (warpgran.theory.t1) with the guessed 3D rheology (GUESS), h = h_d d."""
    from warpgran.theory import FlowParams, t1

    # theta_r does not enter T1; any value below theta
    return t1(FlowParams.from_degrees(h=h_d * d, d=d, theta=theta, theta_r=0.5 * theta, beta=GUESS["beta"],
                                      s=GUESS["s"], g=g))


def cases_of(group: str, out: Path, *, multiple: float, seeds, width: float = WIDTH, theta: float = THETA,
             youngs_modulus=None, box_length=None, precision="mixed") -> list[dict]:
    from warpgran.batch import case_name

    cases = []
    for h, d, theta, w in groups(width, theta)[group]:
        T1 = t1_guess(h, d, theta)
        for seed in seeds:
            c = dict(h=h, d=d, theta=theta, seed=seed, dim=3, width=w, scene=str(SCENE),
                     youngs_modulus=youngs_modulus, precision=precision, duration=multiple * T1,
                     every=min(1.0, T1 / 25.0), t1_guess=T1, box_length=box_length)
            c["run_dir"] = out / group / case_name(c)
            cases.append(c)
    return cases


# ----------------------------------------------------------------------------- analysis of one run


def _f(x):
    """JSON-safe float: None for nan/inf."""
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def analyse(case: dict, row: dict, *, tol: float = 0.03, smooth: int = 3, mu_depths=(2.0, 3.0)) -> dict:
    """Measures of one run from its row (times [s], vbar [m/s]) and ``run_dir/profiles.h5``:

    * steady state: ``chute.steady_time`` of vbar (two windows of W = max(T1_guess, 5 samples), ``tol``
      relative); v_inf [m/s] the mean over the last W (or, never steady, the last 20 % of the record);
    * h_measured [m]: mean free surface - base level; s: core (0.1-0.9 h) solid fraction over the steady part;
    * mu(I) of the transient (paper Fig. 3b): ``chute.fit_mu_of_I_profiles`` of the profiles up to the steady
      time (``smooth`` consecutive profiles averaged) at depths from ``mu_depths[0]`` d below the surface to
      ``mu_depths[1]`` d above the base (default 2 and 3 d, the paper's), beta, tan_theta_r, theta_r with the
      spread over depths;
    * T1 predicted [s]: Eq. 13 (``theory.t1``) with h_measured, s and the fitted beta; T1 measured [s]:
      ``theory.fit_exponential_t1`` of vbar(t) - v_inf for t >= 0.25 T1 (predicted, else guessed);
    * steady profile: ``chute.bagnold_fit`` of the mean steady profile, v = A (H^alpha - y^alpha) with alpha free
      (Eq. 11a: alpha = 1.5), and its rms deviation / v_surface; the surface velocity measured against Eq. 11a's
      (2/3) b* H^1.5 with Eq. 12's b* of the fitted rheology and the fitted no-slip depth H; base slip
      (``chute.base_slip``);
      I_steady, the core-averaged inertial number of the mean steady profile.

    A quantity that cannot be measured (no profile, no depth with enough points, too short a record) is None."""
    import numpy as np

    from warpgran import chute
    from warpgran import measure as ms
    from warpgran.theory import FlowParams, b_star, fit_exponential_t1, t1 as t1_eq13

    d, theta = float(case["d"]), float(case["theta"])
    g = 9.81
    t = np.asarray(row.get("times") or [], float)
    vbar = np.asarray(row.get("vbar") or [], float)
    out = dict(t_steady=None, steady=False, v_inf=None, h_measured=None, s=None, beta=None, beta_err=None,
               tan_theta_r=None, tan_theta_r_err=None, theta_r=None, t1_predicted=None, t1_predicted_err=None,
               t1_measured=None, t1_measured_err=None, t1_ratio=None, bagnold_alpha=None,
               bagnold_alpha_err=None, bagnold_rms_dev=None, v_surface_measured=None, v_surface_eq11=None,
               b_star_predicted=None, base_slip=None, I_steady=None)
    if len(t) < 4:
        return out
    every = float(np.median(np.diff(t)))
    T1g = float(case.get("t1_guess") or t1_guess(float(case["h"]), d, theta))
    window = max(T1g, 5.0 * every)
    t_st = chute.steady_time(t, vbar, window, tol, v_min=0.05 * math.sqrt(g * d))
    tail = t >= (t_st - window if t_st is not None else t[0] + 0.8 * (t[-1] - t[0]))
    out.update(t_steady=t_st, steady=t_st is not None, v_inf=_f(vbar[tail].mean()))
    path = Path(case["run_dir"]) / "profiles.h5"
    if not path.exists():
        return out
    profiles = ms.load_profiles(path)
    if len(profiles) < 2:
        return out
    h_m = float(np.mean([p.thickness for p in profiles[1:]]))
    steady_p = [p for p in profiles if p.time >= t[tail][0] - 1e-12] or profiles[-1:]
    core = (profiles[0].depth >= 0.1 * h_m) & (profiles[0].depth <= 0.9 * h_m)
    s_meas = float(np.nanmean(np.stack([p.solid_fraction for p in steady_p])[:, core]))
    out.update(h_measured=_f(h_m), s=_f(s_meas))
    t_end = t_st if t_st is not None else float(t[-1])
    flowing = [p for p in profiles if every - 1e-12 <= p.time <= t_end + 1e-12]
    fit = None
    try:
        fit = chute.fit_mu_of_I_profiles(flowing, mode="per_depth", smooth=min(smooth, max(1, len(flowing) // 4)), I_min=1e-4,
                                         depth_range=(mu_depths[0] * d, h_m - mu_depths[1] * d))
    except (ValueError, IndexError):
        pass
    params = None
    if fit is not None:
        out.update(beta=_f(fit.beta), beta_err=_f(fit.beta_err), tan_theta_r=_f(fit.tan_theta_r),
                   tan_theta_r_err=_f(fit.tan_theta_r_err), theta_r=_f(fit.theta_r))
        if fit.beta > 0 and 0 < fit.tan_theta_r and 0 < s_meas < 1:
            params = FlowParams.from_degrees(h=h_m, d=d, theta=theta, theta_r=fit.theta_r, beta=fit.beta, s=s_meas,
                                             g=g)
            pred = t1_eq13(params)
            out.update(t1_predicted=_f(pred), b_star_predicted=_f(b_star(params)),
                       t1_predicted_err=_f(pred * fit.beta_err / fit.beta))
    ref = out["t1_predicted"] or T1g
    try:
        ef = fit_exponential_t1(t, vbar, float(vbar[tail].mean()), t_min=0.25 * ref)
        out.update(t1_measured=_f(ef.t1), t1_measured_err=_f(ef.t1_err))
    except (ValueError, np.linalg.LinAlgError):
        pass
    if out["t1_measured"] and out["t1_predicted"]:
        out["t1_ratio"] = _f(out["t1_measured"] / out["t1_predicted"])
    avg = ms.average(steady_p)
    try:
        bf = chute.bagnold_fit(avg, exclude_top=mu_depths[0] * d, exclude_bottom=mu_depths[1] * d)
        out.update(bagnold_alpha=_f(bf["alpha"]), bagnold_alpha_err=_f(bf["alpha_err"]),
                   bagnold_rms_dev=_f(bf["rms_dev"]), v_surface_measured=_f(bf["v_surface"]))
        if out["b_star_predicted"] and bf["H"] > 0:
            out["v_surface_eq11"] = _f(2.0 / 3.0 * out["b_star_predicted"] * bf["H"] ** 1.5)  # Eq. 11a at y = 0
    except (ValueError, ZeroDivisionError) as e:
        out["bagnold_error"] = str(e)
    out["base_slip"] = _f(chute.base_slip(avg)["slip"])
    out["I_steady"] = _f(ms.depth_average(avg, "inertial_number", top=0.1 * h_m, bottom=0.9 * h_m))
    return out


# ----------------------------------------------------------------------------- across runs


def fit_power_law(x, y, *, level: float = 0.95) -> dict:
    """Least-squares fit of log y = a log x + c: exponent a with its standard error and ``level`` confidence
    interval (Student t, n - 2 degrees of freedom), prefactor exp(c); needs >= 3 points with x, y > 0."""
    import numpy as np
    from scipy import stats

    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    x, y = x[ok], y[ok]
    if len(x) < 3 or np.ptp(np.log(x)) == 0:
        raise ValueError(f"fit_power_law: {len(x)} usable points over one x: need >= 3 over >= 2 values of x")
    (a, c), cov = np.polyfit(np.log(x), np.log(y), 1, cov="unscaled")
    res = np.log(y) - (a * np.log(x) + c)
    s2 = float(np.sum(res**2) / (len(x) - 2))
    err = math.sqrt(s2 * cov[0, 0])
    q = float(stats.t.ppf(0.5 + level / 2.0, len(x) - 2))
    return dict(exponent=float(a), exponent_err=err, ci=(float(a - q * err), float(a + q * err)), level=level,
                prefactor=float(math.exp(c)), n=int(len(x)))


def summary(rows) -> dict:
    """Across the runs of the study (rows of any groups): per (group, h, d, theta, width) the mean and standard
    error over seeds of v_inf, s, beta, theta_r, T1 measured and predicted and their ratio; the spread of those
    over widths at one (h, d, theta) (lateral-size independence: max |x_w / x_widest - 1|); and the exponents of
    h (each d, theta, width) and of d (each h, theta, width) in T1 measured and T1 predicted."""
    import numpy as np

    keys = ("v_inf", "s", "beta", "theta_r", "t1_measured", "t1_predicted", "t1_ratio", "base_slip", "I_steady")
    by = {}
    for r in rows:
        if r.get("status") != "done":
            continue
        by.setdefault((r.get("group"), float(r["h"]), float(r["d"]), float(r["theta"]), float(r["width"])),
                      []).append(r)
    table = []
    for (grp, h, d, theta, w), rs in sorted(by.items(), key=lambda kv: tuple(str(x) for x in kv[0])):
        e = dict(group=grp, h=h, d=d, theta=theta, width=w, n=len(rs))
        for k in keys:
            v = np.array([r[k] for r in rs if r.get(k) is not None], float)
            e[k] = _f(v.mean()) if len(v) else None
            e[k + "_sem"] = _f(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else None
        table.append(e)
    lateral = []
    cells = {}
    for e in table:
        cells.setdefault((e["h"], e["d"], e["theta"]), []).append(e)
    for (h, d, theta), es in sorted(cells.items()):
        ws = sorted({e["width"] for e in es})
        if len(ws) < 2:
            continue
        ref = max(es, key=lambda e: e["width"])
        spread = {}
        for k in ("v_inf", "s", "t1_measured", "beta"):
            vals = [e[k] for e in es if e[k] is not None and e is not ref]
            if ref[k]:
                spread[k] = _f(max(abs(v / ref[k] - 1.0) for v in vals)) if vals else None
        lateral.append(dict(h=h, d=d, theta=theta, widths=ws, max_rel_dev_from_widest=spread))
    exps = []
    for name, var, fixed in (("h", "h", ("d", "theta", "width")), ("d", "d", ("h", "theta", "width"))):
        sets = {}
        for r in rows:
            if r.get("status") == "done":
                sets.setdefault(tuple(float(r[k]) for k in fixed), []).append(r)
        for fx, rs in sorted(sets.items()):
            xs = [float(r[var]) * (float(r["d"]) if var == "h" else 1.0) for r in rs]  # h in metres
            if len(set(xs)) < 2:
                continue
            for which in ("t1_measured", "t1_predicted"):
                pts = [(x, r[which]) for x, r in zip(xs, rs) if r.get(which)]
                try:
                    fit = fit_power_law([p[0] for p in pts], [p[1] for p in pts])
                except ValueError:
                    continue
                exps.append(dict(variable=name, of=which, **dict(zip(fixed, fx)), **fit))
    return dict(table=table, lateral=lateral, exponents=exps)


def format_summary(s: dict) -> str:
    lines = [f"{'group':<9} {'h':>4} {'d':>5} {'th':>4} {'W':>4} {'n':>2} {'v_inf':>7} {'s':>6} {'beta':>6} "
             f"{'th_r':>5} {'T1_meas':>8} {'T1_eq13':>8} {'ratio':>6}"]

    def v(x, fmt):
        return format(x, fmt) if x is not None else "-"

    for e in s["table"]:
        lines.append(f"{str(e['group']):<9} {e['h']:>4g} {e['d']:>5g} {e['theta']:>4g} {e['width']:>4g} {e['n']:>2} "
                     f"{v(e['v_inf'], '7.3f')} {v(e['s'], '6.3f')} {v(e['beta'], '6.3f')} {v(e['theta_r'], '5.1f')} "
                     f"{v(e['t1_measured'], '8.3f')} {v(e['t1_predicted'], '8.3f')} {v(e['t1_ratio'], '6.3f')}")
    for lat in s["lateral"]:
        dev = ", ".join(f"{k} {v(x, '.3f')}" for k, x in lat["max_rel_dev_from_widest"].items())
        lines.append(f"lateral size at h = {lat['h']:g} d, d = {lat['d']:g} m, {lat['theta']:g} deg, widths "
                     f"{lat['widths']}: max |x / x_widest - 1|: {dev}")
    for x in s["exponents"]:
        fixed = ", ".join(f"{k} {x[k]:g}" for k in ("h", "d", "theta", "width") if k in x)
        lines.append(f"{x['of']} ~ {x['variable']}^a ({fixed}): a = {x['exponent']:.3f} +/- {x['exponent_err']:.3f}, "
                     f"{100 * x['level']:.0f} % CI [{x['ci'][0]:.3f}, {x['ci'][1]:.3f}], n = {x['n']}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- command


def run_group(cases, workdir: Path, *, device: str, progress=None, wall: float | None = None,
              bin_height: float = 1.0) -> list[dict]:
    """Run a group's cases with ``warpgran.batch.run_batch``, one batch per set of cases that can share one
    (``batch_key``: scenes of other widths or grain sizes cannot), one after the other, in ``workdir`` (one
    batch) or ``workdir/batch_w<width>_d<d>`` (several). ``wall`` [s] is the budget of the whole call: a batch
    that reaches it checkpoints; the batches after it are left for the next call (status "not started").
    ``bin_height`` [d]: height of the profile bins. Returns the rows in the order of ``cases``."""
    from warpgran.batch import batch_key, case_name, case_scene, run_batch

    t0 = time.perf_counter()
    parts: dict = {}
    for i, c in enumerate(cases):
        parts.setdefault(batch_key(case_scene(c)), []).append(i)
    rows: list = [None] * len(cases)
    for k, idx in enumerate(parts.values()):
        sub = [cases[i] for i in idx]
        left = None if wall is None else wall - (time.perf_counter() - t0)
        if left is not None and left <= 0 and k > 0:
            for i in idx:
                rows[i] = dict(status="not started", message="wall budget spent before this batch", name=case_name(
                    cases[i]), times=[], vbar=[], n_grains=0, steps=0, batch_grains=0, device=device)
            continue
        wd = workdir if len(parts) == 1 else workdir / f"batch_w{float(sub[0]['width']):g}_d{float(sub[0]['d']):g}"
        for i, r in zip(idx, run_batch(sub, device=device, workdir=wd, progress=progress, wall_limit=left,
                                           dy=bin_height * float(sub[0]["d"]))):
            rows[i] = r
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--group", choices=sorted(groups()))
    ap.add_argument("--summary", action="store_true", help="summarise every OUT/*/rows.json (no run)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--wall", type=float, default=None, help="stop (checkpointed) after this many wall seconds")
    ap.add_argument("--t1-multiple", type=float, default=5.0)
    ap.add_argument("--seeds", default=",".join(map(str, SEEDS)))
    ap.add_argument("--width", type=float, default=WIDTH, help="lateral width [d] of h_series, slopes, d0.3, d1")
    ap.add_argument("--theta", type=float, default=THETA, help="slope [deg] of width, h_series, d0.3, d1")
    ap.add_argument("--youngs-modulus", type=float, default=None, help="Pa (default: the scene's quartz 1.31e10)")
    ap.add_argument("--box-length", type=float, default=None, help="periodic length [d] (default 48)")
    ap.add_argument("--precision", default="mixed")
    ap.add_argument("--mu-depths", default="2,3", help="mu(I) fit from A d below the surface to B d above the base")
    ap.add_argument("--bin-height", type=float, default=1.0, help="height of the profile bins [d]")
    a = ap.parse_args(argv)
    mu_depths = tuple(float(x) for x in a.mu_depths.split(","))
    if a.summary:
        rows = []
        for p in sorted(a.out.glob("*/rows.json")):
            rows += json.loads(p.read_text())
        if not rows:
            print(f"t1_3d: no {a.out}/*/rows.json: run a group first", file=sys.stderr)
            return 2
        s = summary(rows)
        (a.out / "summary.json").write_text(json.dumps(s, indent=1))
        print(format_summary(s))
        return 0
    if a.group is None:
        ap.error("give --group GROUP (or --summary)")
    import warp as wp

    wp.config.quiet = True
    seeds = [int(s) for s in a.seeds.split(",")]
    cases = cases_of(a.group, a.out, multiple=a.t1_multiple, seeds=seeds, width=a.width, theta=a.theta,
                     youngs_modulus=a.youngs_modulus, box_length=a.box_length, precision=a.precision)
    t0 = time.perf_counter()
    last = [t0]

    def progress(x):
        now = time.perf_counter()
        if isinstance(x, str):
            print(f"[{now - t0:7.1f} s] {x}", flush=True)
        elif now - last[0] > 20.0:
            last[0] = now
            print(f"[{now - t0:7.1f} s] t = {x.time:8.3f} s  step {x.step_count}  running {len(x.running)}/"
                  f"{len(x.members)}", flush=True)

    rows = run_group(cases, a.out / a.group, device=a.device, progress=progress, wall=a.wall,
                     bin_height=a.bin_height)
    wall = time.perf_counter() - t0
    for c, r in zip(cases, rows):
        r.update({k: (str(v) if isinstance(v, Path) else v) for k, v in c.items()})
        r["group"] = a.group
        if r["status"] == "done":
            r.update(analyse(c, r, mu_depths=mu_depths))
    (a.out / a.group / "rows.json").write_text(json.dumps(rows, indent=1))
    print(f"{'run':<26} {'status':<10} {'grains':>7} {'t_end':>7} {'v_inf':>7} {'s':>6} {'beta':>6} "
          f"{'T1_meas':>8} {'T1_eq13':>8}")

    def v(x, fmt):
        return format(x, fmt) if x is not None else "-"

    for r in rows:
        print(f"{r['name']:<26} {r['status']:<10} {r['n_grains']:>7} {(r['times'][-1] if r['times'] else 0):7.2f} "
              f"{v(r.get('v_inf'), '7.3f')} {v(r.get('s'), '6.3f')} {v(r.get('beta'), '6.3f')} "
              f"{v(r.get('t1_measured'), '8.3f')} {v(r.get('t1_predicted'), '8.3f')}")
    sizes = sorted({(r["batch_grains"], r["steps"]) for r in rows if r["batch_grains"]})
    print(f"group {a.group}: {len(rows)} runs in {len(sizes)} batch(es) of (grains, steps) {sizes}, "
          f"wall {wall:.1f} s this call, device {a.device}")
    return 0 if all(r["status"] != "failed" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
