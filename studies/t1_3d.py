"""The unsteady-flow study for 3D spheres at quartz stiffness (issue 20), batched on one GPU, resumable across calls.

Usage::

    python -m warpgran.studies.t1_3d --group width --device cuda:0 --out results/t1_3d --wall 500
    python -m warpgran.studies.t1_3d --group h_series --width 16 --device cuda:0 --out results/t1_3d --wall 500
    python -m warpgran.studies.t1_3d --summary --out results/t1_3d             # tables and fits from the groups' rows.json
    python -m warpgran.studies.t1_3d --group tiny --device cpu --out /tmp/t1_3d  # CPU smoke run of the pipeline
    python -m warpgran.studies.t1_3d --group repose --width 16 --device cuda:0 --out results/t1_3d --wall 500
    python -m warpgran.studies.t1_3d --group decel --width 16 --device cuda:0 --out results/t1_3d --wall 500
    python -m warpgran.studies.t1_3d --group repose_tiny --device cpu --out /tmp/t1_3d --youngs-modulus 1e7 \
        --box-length 8 --seeds 1                                               # CPU smoke run of the tilt protocol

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

Protocol groups (``PROTOCOLS``; 3 seeds, h = 24 d, d = 0.1 m, width ``--width``), one ``Simulation`` per seed
(:func:`run_protocol_group`), started from layers sedimented together (``batch.prepare_batch``) into
``OUT/rest/`` (shared by both groups):

* ``repose``: the tilt protocol (``chute.angle_of_repose``): from rest, tilted to 18 deg (``--repose-start``) at
  5 deg/s, raised at 0.2 deg/s (``--repose-rate``) until the layer flows (theta_sr), held 50 sqrt(d/g) 1 deg
  higher, lowered at the same rate until it stops (theta_r); ``--summary``: theta_sr, theta_r and their
  difference, mean +/- standard deviation over seeds;
* ``decel``: from rest at 24 deg (``--decel-theta``) until steady (``chute.run_until_steady``, two windows of the
  guessed T1 within 3 %) or ``--t1-multiple`` guessed T1, then on a flat base until every depth bin is at rest
  (``chute.run_until_stopped``, at most 15 s: ``--decel-max``; bins ``--bin-height`` d); per bin its stop time
  (``chute.stop_times``); ``--summary``: the time to rest, the rank correlation of stop time with depth (< 0:
  deeper bins stop first) and the stop front (stop time per depth, over seeds);
* ``repose_tiny``, ``decel_tiny``: h = 6 d, 4 d wide, for the CPU test (with ``--youngs-modulus 1e7 --box-length 8
  --seeds 1``; decel_tiny also ``--t1-multiple 3 --bin-height 0.5``): raised from 15 deg at 2 deg/s, held 1 s
  0.5 deg higher; accelerated at 28 deg, decelerated for at most 3 s.

They resume between stages, not within one: the sedimentation, then per seed ``repose`` (one stage) or ``accel``
and ``decel`` (two), each writing ``OUT/GROUP/NAME/STAGE.json`` (and ``flowing.npz``, ``decel_profiles.h5``) when
it ends. A stage keeps its state in the call (``chute.angle_of_repose`` and ``run_until_stopped`` do not
checkpoint), so a call killed during one redoes it: ``--wall`` is checked between stages (the first stage of a
call always starts, a later one only while the wall left exceeds what the same stage of an earlier seed took),
and one stage must fit one call (the tilt protocol's simulated time grows as 1 / ``--repose-rate``). A stage file
is reused only with the settings it was written with (else the call stops, exit 2, naming it); a stage that fails
leaves ``STAGE.failed.json`` (not retried until deleted).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from warpgran.paths import write_json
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
    h (each d, theta, width) and of d (each h, theta, width) in T1 measured and T1 predicted. The rows of the
    protocol groups (``PROTOCOLS``) go to ``repose`` and ``decel`` instead (:func:`protocol_summary`)."""
    import numpy as np

    protocol_rows = [r for r in rows if r.get("protocol")]
    rows = [r for r in rows if not r.get("protocol")]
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
    return dict(table=table, lateral=lateral, exponents=exps, **protocol_summary(protocol_rows))


def _mean_std(vals) -> dict:
    """n, mean and standard deviation (ddof = 1; None below 2 values) of the values that are not None."""
    import numpy as np

    v = np.array([x for x in vals if x is not None], float)
    return dict(n=int(len(v)), mean=_f(v.mean()) if len(v) else None, std=_f(v.std(ddof=1)) if len(v) > 1 else None)


def protocol_summary(rows) -> dict:
    """The protocol groups' rows (status "done") per (group, h, d, width [, theta]): ``repose``: theta_sr, theta_r
    and theta_sr - theta_r [deg] as n, mean and standard deviation over seeds, the avalanches, the seeds at rest at
    the end; ``decel``: the time to rest t_stop [s] and the rank correlation of stop time with depth (mean, std),
    the seeds stopped and all at rest, and the stop front: per depth bin [d] the stop time [s] over seeds."""
    import numpy as np

    out = dict(repose=[], decel=[])
    cells: dict = {}
    for r in rows:
        if r.get("status") == "done":
            key = (r["protocol"], r.get("group"), float(r["h"]), float(r["d"]), float(r["width"]))
            if r["protocol"] == "decel":
                key += (float(r["theta"]),)
            cells.setdefault(key, []).append(r)
    for key, rs in sorted(cells.items(), key=lambda kv: tuple(str(x) for x in kv[0])):
        e = dict(group=key[1], h=key[2], d=key[3], width=key[4], seeds=[int(r["seed"]) for r in rs])
        if key[0] == "repose":
            e.update(theta_sr=_mean_std([r.get("theta_static") for r in rs]),
                     theta_r=_mean_std([r.get("theta_dynamic") for r in rs]),
                     hysteresis=_mean_std([r.get("hysteresis") for r in rs]), rate=rs[0].get("rate"),
                     avalanches=[r.get("avalanches", []) for r in rs],
                     at_rest_end=sum(bool(r.get("at_rest_end")) for r in rs))
            out["repose"].append(e)
            continue
        front: dict = {}
        for r in rs:
            for y, t in zip(r.get("stop_depth") or [], r.get("stop_time") or []):
                front.setdefault(round(float(y), 6), []).append(t)
        e.update(theta=key[5], t_stop=_mean_std([r.get("t_stop") for r in rs]),
                 rank_depth_stop=_mean_std([r.get("rank_depth_stop") for r in rs]),
                 v_surface_start=_mean_std([r.get("v_surface_start") for r in rs]),
                 stopped=sum(bool(r.get("stopped")) for r in rs),
                 all_at_rest=sum(bool(r.get("all_at_rest")) for r in rs),
                 steady=sum(bool(r.get("steady")) for r in rs),
                 stop_front=[dict(depth=y, **_mean_std(ts)) for y, ts in sorted(front.items())])
        rank = np.array([r["rank_depth_stop"] for r in rs if r.get("rank_depth_stop") is not None])
        e["bottom_up"] = bool(len(rank) and np.all(rank < 0))
        out["decel"].append(e)
    return out


def format_summary(s: dict) -> str:
    lines = [f"{'group':<9} {'h':>4} {'d':>5} {'th':>4} {'W':>4} {'n':>2} {'v_inf':>7} {'s':>6} {'beta':>6} "
             f"{'th_r':>5} {'T1_meas':>8} {'T1_eq13':>8} {'ratio':>6}"]

    def v(x, fmt):
        return format(x, fmt) if x is not None else "-"

    if not s["table"]:
        lines = []
    for e in s["table"]:
        lines.append(f"{str(e['group']):<9} {e['h']:>4g} {e['d']:>5g} {e['theta']:>4g} {e['width']:>4g} {e['n']:>2} "
                     f"{v(e['v_inf'], '7.3f')} {v(e['s'], '6.3f')} {v(e['beta'], '6.3f')} {v(e['theta_r'], '5.1f')} "
                     f"{v(e['t1_measured'], '8.3f')} {v(e['t1_predicted'], '8.3f')} {v(e['t1_ratio'], '6.3f')}")
    for lat in s["lateral"]:
        dev = ", ".join(f"{k} {v(x, '.3f')}" for k, x in lat["max_rel_dev_from_widest"].items())
        lines.append(f"lateral size at h = {lat['h']:g} d, d = {lat['d']:g} m, {lat['theta']:g} deg, widths "
                     f"{lat['widths']}: max |x / x_widest - 1|: {dev}")

    def mean_std(x, fmt):
        return f"{v(x['mean'], fmt)} +/- {v(x['std'], fmt)} (n = {x['n']})"

    for e in s.get("repose", []):
        lines.append(f"tilt protocol {e['group']} (h = {e['h']:g} d, d = {e['d']:g} m, W = {e['width']:g} d, "
                     f"{v(e['rate'], 'g')} deg/s, seeds {e['seeds']}): theta_sr = "
                     f"{mean_std(e['theta_sr'], '.2f')} deg, theta_r = {mean_std(e['theta_r'], '.2f')} deg, "
                     f"theta_sr - theta_r = {mean_std(e['hysteresis'], '.2f')} deg; at rest at the end: "
                     f"{e['at_rest_end']}/{len(e['seeds'])}; avalanches {e['avalanches']}")
    for e in s.get("decel", []):
        lines.append(f"deceleration {e['group']} (h = {e['h']:g} d, d = {e['d']:g} m, W = {e['width']:g} d, from "
                     f"{e['theta']:g} deg, steady {e['steady']}/{len(e['seeds'])}, seeds {e['seeds']}): v_surface "
                     f"{mean_std(e['v_surface_start'], '.3f')} m/s, stopped {e['stopped']}/{len(e['seeds'])}, all bins "
                     f"at rest {e['all_at_rest']}/{len(e['seeds'])}, t_stop = {mean_std(e['t_stop'], '.3f')} s, rank "
                     f"corr(depth, t_stop) = {mean_std(e['rank_depth_stop'], '.3f')} "
                     f"({'deeper bins stop first' if e['bottom_up'] else 'NOT from the bottom up'})")
        lines.append("  stop front, depth [d]: t_stop [s] mean +/- std: " + ", ".join(
            f"{f['depth']:g}: {v(f['mean'], '.3f')} +/- {v(f['std'], '.3f')}" for f in e["stop_front"]))
    for x in s["exponents"]:
        fixed = ", ".join(f"{k} {x[k]:g}" for k in ("h", "d", "theta", "width") if k in x)
        lines.append(f"{x['of']} ~ {x['variable']}^a ({fixed}): a = {x['exponent']:.3f} +/- {x['exponent_err']:.3f}, "
                     f"{100 * x['level']:.0f} % CI [{x['ci'][0]:.3f}, {x['ci'][1]:.3f}], n = {x['n']}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- tilt protocol, deceleration

# Groups that drive chute.angle_of_repose (kind "repose") and chute.run_until_stopped after an acceleration (kind
# "decel") on one Simulation per seed; width None takes --width. GPU groups: the study's scene at h = 24 d; tiny:
# h = 6 d, 4 d wide, for the CPU test (with --youngs-modulus 1e7 --box-length 8 --seeds 1 --t1-multiple 3).
PROTOCOLS = {
    # tilted to 18 deg at 5 deg/s, then raised at 0.2 deg/s (theta_r lags by ~ rate x T1 ~ 1 deg at the guessed
    # T1 ~ 5.4 s: --repose-rate trades it against the stage's length), held 50 sqrt(d/g) at theta_sr + 1 deg, raised
    # at most to 30 deg; the slope changes every 0.1 s
    "repose": dict(kind="repose", h=24, d=0.1, width=None, theta_start=18.0, rate=0.2, fast_rate=5.0, hold_time=None,
                   overshoot=1.0, theta_max=30.0, sample=0.1),
    # from rest at 24 deg (a flowing state: the slopes group's middle slope) until steady (two windows of the
    # guessed T1 within 3 %) or --t1-multiple guessed T1, then flat until every depth is at rest (at most 15 s)
    "decel": dict(kind="decel", h=24, d=0.1, width=None, theta=24.0, every=0.05, max_time=15.0),
    "repose_tiny": dict(kind="repose", h=6, d=0.1, width=4.0, theta_start=15.0, rate=2.0, fast_rate=None,
                        hold_time=1.0, overshoot=0.5, theta_max=40.0, sample=None),
    "decel_tiny": dict(kind="decel", h=6, d=0.1, width=4.0, theta=28.0, every=0.02, max_time=3.0),
}
PROTOCOL_STAGES = {"repose": ("repose",), "decel": ("accel", "decel")}


def rest_key(case: dict) -> str:
    """Name of a case's sedimented layer, shared by the protocol groups (``OUT/rest/KEY.npz``): h, d, seed, width
    and a digest of the rest scene (every section but the name and gravity: E, box, base, precision...)."""
    import hashlib

    from warpgran.batch import case_scene

    sd = case_scene(case).to_dict()
    sd["scene"].pop("name", None)
    sd.pop("gravity", None)
    sha = hashlib.sha256(json.dumps(sd, sort_keys=True).encode()).hexdigest()[:10]
    return f"h{float(case['h']):g}_d{float(case['d']):g}_s{int(case['seed'])}_w{float(case['width']):g}_{sha}"


def protocol_cases(group: str, out: Path, *, seeds, width: float = WIDTH, youngs_modulus=None, box_length=None,
                   precision="mixed", multiple: float = 5.0, **over) -> list[dict]:
    """The cases of a protocol group (``PROTOCOLS``), one per seed; ``over``: protocol keys to override (None
    keeps the group's). A case's ``theta`` is the start of the raise (repose) or the slope of the acceleration
    (decel)."""
    from warpgran.batch import case_name

    spec = dict(PROTOCOLS[group])
    spec.update({k: v for k, v in over.items() if v is not None and k in spec})
    kind, h, d = spec.pop("kind"), spec.pop("h"), spec.pop("d")
    w = float(spec.pop("width") or width)
    theta = spec["theta_start"] if kind == "repose" else spec.pop("theta")
    cases = []
    for seed in seeds:
        c = dict(h=h, d=d, theta=theta, seed=seed, dim=3, width=w, scene=str(SCENE), youngs_modulus=youngs_modulus,
                 precision=precision, box_length=box_length, protocol=kind, t1_guess=t1_guess(h, d, max(theta, 1.0)),
                 t1_multiple=multiple, **spec)
        c["run_dir"] = out / group / case_name(c)
        c["rest"] = out / "rest" / f"{rest_key(c)}.npz"
        cases.append(c)
    return cases


def rank_correlation(x, y):
    """Spearman rank correlation of x and y (ties averaged); None with fewer than 3 points."""
    import numpy as np
    from scipy import stats

    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    return _f(stats.spearmanr(x, y)[0])


def stage_repose(c: dict, *, device: str, bin_height: float) -> dict:
    """The tilt protocol (``chute.angle_of_repose``) from the case's sedimented layer: theta_sr, theta_r [deg],
    the avalanches, the trace (t [s], slope [deg], vbar [m/s]) and whether the layer is at rest at its end."""
    from warpgran import chute
    from warpgran.batch import case_scene

    sim = chute.from_prepared(c["rest"], case_scene({**c, "theta": 0.0}), device=device)
    r = chute.angle_of_repose(sim, theta_start=c["theta_start"], rate=c["rate"], fast_rate=c["fast_rate"],
                              hold_time=c["hold_time"], overshoot=c["overshoot"], theta_max=c["theta_max"],
                              sample=c["sample"])
    v_stop = chute.V_STOP_FLOOR * math.sqrt(sim.scene.gravity.g * sim.scene.diameter)  # angle_of_repose's default
    return dict(theta_static=_f(r.theta_static), theta_dynamic=_f(r.theta_dynamic), avalanches=list(r.avalanches),
                hysteresis=_f(r.theta_static - r.theta_dynamic) if r.theta_dynamic is not None else None,
                at_rest_end=bool(len(r.mean_velocity) and abs(r.mean_velocity[-1]) < v_stop), steps=sim.step_count,
                sim_time=sim.time, times=r.times.tolist(), slopes=r.slopes.tolist(),
                mean_velocity=r.mean_velocity.tolist())


def stage_accel(c: dict, *, device: str, bin_height: float) -> dict:
    """From the sedimented layer at the case's slope until steady (``chute.run_until_steady``: two windows of the
    guessed T1 within 3 %) or ``t1_multiple`` guessed T1; the flowing state is saved to ``run_dir/flowing.npz``."""
    from warpgran import chute
    from warpgran import measure as ms
    from warpgran.batch import case_scene

    T1 = float(c["t1_guess"])
    sim = chute.from_prepared(c["rest"], case_scene(c), device=device)
    pr = ms.SlabProfiler(sim, dy=bin_height * float(c["d"]))
    run = chute.run_until_steady(sim, window=T1, tol=0.03, every=min(1.0, T1 / 10.0),
                                 max_time=float(c["t1_multiple"]) * T1, profiler=pr)
    chute.save_prepared(sim, Path(c["run_dir"]) / "flowing.npz", flow_time=sim.time, theta=float(c["theta"]))
    return dict(t_steady=_f(run.t_event), steady=run.t_event is not None, v_end=_f(run.mean_velocity[-1]),
                v_surface_end=_f(chute.surface_velocity(run.profiles[-1])), steps=sim.step_count, sim_time=sim.time,
                times=run.times.tolist(), vbar=run.mean_velocity.tolist())


def stage_decel(c: dict, *, device: str, bin_height: float) -> dict:
    """The flowing state of ``stage_accel`` on a flat base until every depth bin is at rest
    (``chute.run_until_stopped``, v_stop: 5 % of the initial surface velocity), profiles in
    ``run_dir/decel_profiles.h5``; per depth bin (from the surface to half a diameter above the base) the stop time
    (``chute.stop_times``) and the rank correlation of stop time with depth (< 0: deeper bins stop first)."""
    import numpy as np

    from warpgran import chute
    from warpgran import measure as ms
    from warpgran.batch import case_scene

    d = float(c["d"])
    sim = chute.from_prepared(Path(c["run_dir"]) / "flowing.npz", case_scene({**c, "theta": 0.0}), device=device)
    pr = ms.SlabProfiler(sim, dy=bin_height * d)
    run = chute.run_until_stopped(sim, every=float(c["every"]), max_time=float(c["max_time"]), profiler=pr)
    ms.save_profiles(Path(c["run_dir"]) / "decel_profiles.h5", run.profiles, profiler=pr, sim=sim)
    p0, last = run.profiles[0], run.profiles[-1]
    v_stop = chute.default_v_stop(p0, sim)
    depth, ts = chute.stop_front(run.profiles, d=d, v_stop=v_stop)
    inside = (last.depth > 0) & np.isfinite(last.velocity)
    return dict(t_stop=_f(run.t_event), stopped=run.t_event is not None, v_stop=_f(v_stop), vbar_start=_f(
        run.mean_velocity[0]), v_surface_start=_f(chute.surface_velocity(p0)), thickness=_f(p0.thickness),
                all_at_rest=bool(np.all(np.abs(last.velocity[inside]) < v_stop)),
                stop_depth=(depth / d).tolist(), stop_time=ts.tolist(),
                rank_depth_stop=rank_correlation(depth, ts), steps=sim.step_count, sim_time=sim.time,
                times=run.times.tolist(), vbar=run.mean_velocity.tolist())


STAGES = {"repose": stage_repose, "accel": stage_accel, "decel": stage_decel}
TRACES = ("times", "slopes", "mean_velocity", "vbar", "params")  # kept in the stage files, not in rows.json
STAGE_KEYS = {"repose": ("theta_start", "rate", "fast_rate", "hold_time", "overshoot", "theta_max", "sample"),
              "accel": ("theta", "t1_guess", "t1_multiple"), "decel": ("every", "max_time")}


class StageMismatch(ValueError):
    """A stage file of another protocol setting than the call's (``run_protocol_group``)."""


def stage_params(c: dict, stage: str, bin_height: float) -> dict:
    """What a stage's result depends on beyond its layer (``rest``, named by the scene's digest): the protocol's
    keys of the case (``STAGE_KEYS``) and the profile bins; kept in ``STAGE.json`` and checked when it is reused."""
    out = {k: c[k] for k in STAGE_KEYS[stage]}
    if stage == "decel":
        out["bin_height"] = float(bin_height)
    return json.loads(json.dumps(out))


def _prepare_rest(cases, *, device: str, progress=None) -> None:
    """Sediment the cases' layers together (``batch.prepare_batch``) into their ``rest`` files."""
    from warpgran.batch import case_scene, prepare_batch
    from warpgran.chute import rest_scene, write_prepared

    scenes = [rest_scene(case_scene(c)) for c in cases]
    for c, s, g in zip(cases, scenes, prepare_batch(scenes, device=device, progress=progress)):
        Path(c["rest"]).parent.mkdir(parents=True, exist_ok=True)
        write_prepared(c["rest"], scene=s, arrays=g, meta=dict(ke_ratio=g["ke_ratio"],
                                                               sediment_time=g["sediment_time"]), device=device)


def run_protocol_group(cases, *, device: str, progress=None, wall: float | None = None,
                       bin_height: float = 1.0) -> list[dict]:
    """Run a protocol group's cases stage by stage, resumable: the sedimentation (the seeds together, into
    ``OUT/rest/``, shared by the protocol groups), then per seed the stages of its kind (``PROTOCOL_STAGES``),
    each writing ``run_dir/STAGE.json`` when it ends; a rerun skips the stages done. A stage cannot checkpoint
    mid-protocol (``chute.angle_of_repose`` and ``run_until_stopped`` keep their state in the call): a call killed
    during a stage redoes it. ``wall`` [s]: the first stage of a call always starts; a later one only while wall
    time is left and the same stage of an earlier seed took less than what is left. A stage that fails
    (``SimulationError``) writes ``run_dir/STAGE.failed.json`` (delete it to retry). Returns one row per case:
    status ("done" | "incomplete" | "failed"), message, the stages' results (traces left in their files), wall_s.
    A stage file written with other protocol settings (``stage_params``) raises StageMismatch naming it."""
    from warpgran.batch import case_name
    from warpgran.solver import SimulationError

    say = progress or (lambda msg: None)
    t0 = time.perf_counter()
    ran = [False]

    def may_start(estimate: float) -> bool:
        if wall is None or not ran[0]:
            return True
        left = wall - (time.perf_counter() - t0)
        return left > 0 and left > estimate

    missing = [c for c in cases if not Path(c["rest"]).exists()]
    if missing:
        say(f"sedimenting {len(missing)} layer(s) into {Path(missing[0]['rest']).parent}")
        _prepare_rest(missing, device=device, progress=say)
        ran[0] = True
    took: dict = {}  # stage -> wall [s] of the longest finished one (this call or earlier)
    for c in cases:
        for st in PROTOCOL_STAGES[c["protocol"]]:
            f = Path(c["run_dir"]) / f"{st}.json"
            if f.exists():
                took[st] = max(took.get(st, 0.0), float(json.loads(f.read_text()).get("wall_s", 0.0)))
    rows = []
    for c in cases:
        run_dir = Path(c["run_dir"])
        run_dir.mkdir(parents=True, exist_ok=True)
        row = dict(status="done", message="", name=case_name(c), device=device, wall_s=0.0)
        for st in PROTOCOL_STAGES[c["protocol"]]:
            done, failed = run_dir / f"{st}.json", run_dir / f"{st}.failed.json"
            if failed.exists():
                row.update(status="failed", message=json.loads(failed.read_text())["message"])
                break
            if not done.exists():
                if not may_start(took.get(st, 0.0)):
                    row.update(status="incomplete", message=f"wall budget spent before stage {st}: rerun to continue")
                    break
                say(f"{row['name']}: {st}")
                ts = time.perf_counter()
                try:
                    res = STAGES[st](c, device=device, bin_height=bin_height)
                except SimulationError as e:
                    write_json(failed, dict(message=f"{st}: {e}"))
                    row.update(status="failed", message=f"{st}: {e}")
                    ran[0] = True
                    break
                res["wall_s"] = time.perf_counter() - ts
                res["params"] = stage_params(c, st, bin_height)
                write_json(done, res)
                took[st] = max(took.get(st, 0.0), res["wall_s"])
                ran[0] = True
            res = json.loads(done.read_text())
            if res.get("params") != stage_params(c, st, bin_height):
                raise StageMismatch(f"{done} was written with {res.get('params')}, this call asks for "
                                 f"{stage_params(c, st, bin_height)}: delete it and the stages after it "
                                 f"({', '.join(PROTOCOL_STAGES[c['protocol']])}), or give another --out")
            row.update({(f"{st}_{k}" if k in ("steps", "sim_time", "wall_s") else k): v for k, v in res.items()
                        if k not in TRACES})
            row["wall_s"] += res["wall_s"]
        rows.append(row)
    return rows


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
    ap.add_argument("--group", choices=sorted(groups()) + sorted(PROTOCOLS))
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
    ap.add_argument("--repose-start", type=float, default=None, help="repose: slope [deg] the raise starts from")
    ap.add_argument("--repose-rate", type=float, default=None, help="repose: tilt rate [deg/s] up and down")
    ap.add_argument("--repose-hold", type=float, default=None, help="repose: hold [s] at theta_sr + overshoot")
    ap.add_argument("--repose-max", type=float, default=None, help="repose: highest slope [deg] of the raise")
    ap.add_argument("--decel-theta", type=float, default=None, help="decel: slope [deg] of the acceleration")
    ap.add_argument("--decel-max", type=float, default=None, help="decel: longest deceleration [s] on the flat")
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
        write_json(a.out / "summary.json", s)
        print(format_summary(s))
        return 0
    if a.group is None:
        ap.error("give --group GROUP (or --summary)")
    import warp as wp

    wp.config.quiet = True
    seeds = [int(s) for s in a.seeds.split(",")]
    if a.group in PROTOCOLS:
        return _main_protocol(a, seeds)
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
    write_json(a.out / a.group / "rows.json", rows)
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


def _progress():
    t0 = time.perf_counter()
    last = [-1e30]

    def say(x):
        now = time.perf_counter()
        if isinstance(x, str) and (not x.startswith("prepare:") or now - last[0] > 20.0 or "drag off" in x):
            last[0] = now if x.startswith("prepare:") else last[0]
            print(f"[{now - t0:7.1f} s] {x}", flush=True)

    return say


def _main_protocol(a, seeds) -> int:
    """``--group`` of ``PROTOCOLS``: run it (:func:`run_protocol_group`), write OUT/GROUP/rows.json, print it."""
    cases = protocol_cases(a.group, a.out, seeds=seeds, width=a.width, youngs_modulus=a.youngs_modulus,
                           box_length=a.box_length, precision=a.precision, multiple=a.t1_multiple,
                           theta_start=a.repose_start, rate=a.repose_rate, hold_time=a.repose_hold,
                           theta_max=a.repose_max, theta=a.decel_theta, max_time=a.decel_max)
    t0 = time.perf_counter()
    try:
        rows = run_protocol_group(cases, device=a.device, progress=_progress(), wall=a.wall, bin_height=a.bin_height)
    except StageMismatch as e:
        print(f"t1_3d: {e}", file=sys.stderr)
        return 2
    for c, r in zip(cases, rows):
        r.update({k: (str(v) if isinstance(v, Path) else v) for k, v in c.items()})
        r["group"] = a.group
    (a.out / a.group).mkdir(parents=True, exist_ok=True)
    write_json(a.out / a.group / "rows.json", rows)

    def v(x, fmt):
        return format(x, fmt) if x is not None else "-"

    if cases[0]["protocol"] == "repose":
        print(f"{'run':<26} {'status':<10} {'theta_sr':>8} {'theta_r':>8} {'wall':>7}")
        for r in rows:
            print(f"{r['name']:<26} {r['status']:<10} {v(r.get('theta_static'), '8.2f')} "
                  f"{v(r.get('theta_dynamic'), '8.2f')} {r['wall_s']:7.1f}")
    else:
        print(f"{'run':<26} {'status':<10} {'v_surf':>7} {'t_stop':>7} {'rank':>6} {'wall':>7}")
        for r in rows:
            print(f"{r['name']:<26} {r['status']:<10} {v(r.get('v_surface_start'), '7.3f')} "
                  f"{v(r.get('t_stop'), '7.3f')} {v(r.get('rank_depth_stop'), '6.3f')} {r['wall_s']:7.1f}")
    for r in rows:
        if r["message"]:
            print(f"{r['name']}: {r['message']}")
    print(f"group {a.group}: {len(rows)} runs, wall {time.perf_counter() - t0:.1f} s this call, device {a.device}")
    return 0 if all(r["status"] != "failed" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
