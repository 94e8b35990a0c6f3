"""Analysis of a T1 sweep (``studies/sweep.py``): T1 per run, the collapse on Eq. (13), a free power law, Fig. 6.

Per run (:func:`analyse_run`, from the run's ``summary.json``, ``vbar.npz`` and ``profiles.h5``; options in
``DEFAULTS``, set in the spec's [analysis] table; T1_nom: the run's nominal T1, Eq. (13) with the paper's
rheology, which sized the run):

1. Steady state: ``chute.is_steady`` of the depth-averaged velocity vbar(t) over the whole record: the means
   over the last two windows of W = ``steady_window`` T1_nom differ by less than ``steady_tol`` (relative) and
   exceed 0.05 sqrt(g d); ``t_steady`` the first time that holds (``chute.steady_time``). A run that is not
   steady at its end is reported as such (``steady`` false, ``fitted`` false) and its T1 is not fitted; one
   whose |vbar| averages below 0.05 sqrt(g d) over the last window came to rest (``arrested``: a layer thinner
   than h_stop(theta) stops, which the local mu(I) of Eq. 13 does not describe) and is reported so.
2. h: the no-slip level of the steady profile (:func:`no_slip_level`): the time average of the profiles of
   the last window W fitted with v(y) = A (H^1.5 - y^1.5) (the Bagnold profile, Eq. 11a's first term), A and
   H free, over depths ``noslip_top`` d below the free surface to ``noslip_bottom`` d above the top of the
   glued grains; h = H, the depth below the free surface where the fitted profile vanishes. Reported beside
   it: h_glued, free surface minus the top of the glued grains (mean over the profiles).
3. s: the mean solid fraction at depths ``core`` (fractions of h) over the profiles of the flow (t > 0).
4. beta, tan(theta_r) from the transient: ``chute.fit_mu_of_I_profiles`` of the profiles with
   ``mu_t_min`` T1_nom <= t <= t_steady (the whole record if not steady), ``mu_smooth`` consecutive profiles
   averaged, I > ``mu_I_min``, its default depths (2 d below the surface to 3 d above the base), by two
   estimators: ``per_depth`` (the paper's Fig. 3b: one line per depth bin; uncertainty the standard deviation over
   depths) gives ``beta``, ``tan_theta_r``; ``depth_averaged`` (depth-averaged mu(t) against depth-averaged I(t))
   gives ``beta_depth_averaged``. Why both, and why the first instants are left out: on the paper's scene at quartz
   stiffness (h = 96 d, 4 seeds, H100, 2026-12-22; docs/results/t1_study.md) the profiles of t < 0.05 T1 raise
   either beta by 15-20 %, and noise in I lowers the per-depth slope (regression dilution: 1.18 unsmoothed,
   1.29 with 5 profiles averaged), while the depth-averaged beta (1.34) is the one whose Eq. 13 reproduces the
   measured T1.
5. T1 measured: ``warpgran.theory.fit_exponential_t1_free`` of vbar(t) = v_inf - A exp(-t/T1), v_inf free,
   over the window t_min <= t <= t_end with t_min = ``fit_t_min`` T1 (the faster modes n > 1 have decayed:
   Table I, T2 = T1/6.6): a first fit from t_min = fit_t_min T1_nom, then again from fit_t_min times the
   T1 it found. The window is reported (``fit_t_min_s``, ``fit_t_max_s``, ``fit_n``). Also per depth: each
   depth bin at ``core`` depths fitted alone (``t1_depth``: depth [m], T1 [s], T1_err [s], v_inf [m/s]) and
   all of them with one shared T1 (``t1_core``, the paper's form: v(y, t) - v(y, inf) ~ exp(-t/T1)).
   Errors: the fits' standard errors (white noise: lower bounds for a record's correlated fluctuations).
6. T1 predicted: Eq. (13), ``warpgran.theory.t1``, with the run's h (no-slip level), s, beta (and theta_r);
   ``t1_predicted_err`` = T1 beta_err / beta; ``ratio`` = measured / predicted. ``t1_predicted_glued``: the
   same with h_glued, for the size of that choice.

Study (:func:`analyse_study`): the rows of every run in OUT/runs; the collapse (ratio statistics over the
fitted runs, and the share within 15 % of Eq. 13); the power law T1 = C h^a d^b (cos theta)^c fitted to
the measured T1 of the fitted runs, h [m] the no-slip level (:func:`fit_power_law`: least squares in logs,
``ci`` confidence intervals from the covariance and Student's t; an exponent whose variable does not vary
over the runs is not fitted). Outputs (:func:`write_results`): ``t1_study.json`` ({name, options, rows,
collapse, power_law}; its rows are what ``warpgran.viz.figures.fig6_t1(studies=[...])`` reads), ``t1_study.md``
(:func:`markdown`, for docs/results/t1_study.md) and ``fig6.png`` (``warpgran.viz.figures.fig6_t1``, with matplotlib).
"""

from __future__ import annotations

import datetime
import json
import math
from pathlib import Path

import numpy as np

from warpgran.analysis import MU_T_MIN
from warpgran.paths import write_json

DEFAULTS = dict(
    steady_window=1.0,  # [T1_nom] window of the steady-state test
    steady_tol=0.03,  # relative difference of the two window means
    fit_t_min=0.25,  # [T1] start of the T1 fit window
    core=[0.1, 0.9],  # [h] depths of the per-depth fits and of s
    mu_smooth=5,  # profiles averaged per mu(I) point
    mu_t_min=MU_T_MIN,  # [T1_nom] start of the mu(I) window: the first instants after release are left out
    mu_I_min=1e-4,  # smallest I in the mu(I) fit
    noslip_top=2.0,  # [d] excluded below the free surface in the no-slip fit
    noslip_bottom=1.0,  # [d] excluded above the top of the glued grains in the no-slip fit
    ci=0.95,  # confidence level of the power-law exponents
)
WITHIN = 0.15  # the collapse target: measured T1 within 15 % of Eq. (13)


def check_options(opts: dict) -> dict:
    """DEFAULTS updated with ``opts``; raises ValueError "KEY = VALUE: expected ..." for a bad or unknown key."""
    out = dict(DEFAULTS)
    for k, v in opts.items():
        if k not in DEFAULTS:
            raise ValueError(f"{k}: unknown key; [analysis] has " + ", ".join(DEFAULTS))
        if k == "core":
            ok = (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)
                  and 0 <= v[0] < v[1] <= 1)
            want = "[lo, hi] with 0 <= lo < hi <= 1 [h]"
        elif k == "mu_smooth":
            ok, want = isinstance(v, int) and not isinstance(v, bool) and v >= 1, "an integer >= 1"
        elif k == "ci":
            ok, want = isinstance(v, (int, float)) and 0 < v < 1, "a number in (0, 1)"
        else:
            ok, want = isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0, "a number >= 0"
        if not ok:
            raise ValueError(f"{k} = {v!r}: expected {want}")
        out[k] = v
    return out


def _f(x):
    """A JSON number or None."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


# ----------------------------------------------------------------------------- fits


def no_slip_level(depth, velocity, *, d: float, thickness: float, top: float = 2.0, bottom: float = 1.0) -> dict:
    """Fit v(y) = A (H^1.5 - min(y, H)^1.5) to a steady profile, A [m^-1/2 s^-1] and H [m] free.

    depth [m] below the free surface, velocity [m/s] (NaN where empty); thickness [m]: free surface minus the
    top of the glued grains; used: depths in [top d, thickness - bottom d]. Returns {h: H [m], h_err, A,
    A_err, rms [m/s], n, depth_range [m]}; raises ValueError with fewer than 4 usable bins."""
    from scipy.optimize import least_squares

    y, v = np.asarray(depth, float), np.asarray(velocity, float)
    lo, hi = top * d, thickness - bottom * d
    sel = (y >= lo) & (y <= hi) & np.isfinite(v)
    y, v = y[sel], v[sel]
    if y.size < 4:
        raise ValueError(f"no-slip fit: {y.size} depth bins between {lo:.3g} and {hi:.3g} m (need 4)")
    shape0 = thickness ** 1.5 - y ** 1.5
    A0 = float(np.sum(shape0 * v) / np.sum(shape0 ** 2))

    def model(x):
        A, H = x
        return A * (H ** 1.5 - np.minimum(y, H) ** 1.5)

    res = least_squares(lambda x: model(x) - v, [A0, thickness], bounds=([-np.inf, max(lo, 1e-9)], [np.inf, np.inf]),
                        x_scale="jac", xtol=1e-14, ftol=1e-14, gtol=1e-14)
    dof = max(y.size - 2, 1)
    J = res.jac
    cov = np.linalg.pinv(J.T @ J) * (2.0 * res.cost / dof)
    err = np.sqrt(np.clip(np.diag(cov), 0, None))
    return dict(h=float(res.x[1]), h_err=float(err[1]), A=float(res.x[0]), A_err=float(err[0]),
                rms=float(np.sqrt(np.mean(res.fun ** 2))), n=int(y.size), depth_range=[float(lo), float(hi)])


def fit_power_law(t1, h, d, cos_theta, *, level: float = 0.95) -> dict:
    """Fit log T1 = log C + a log h + b log d + c log cos(theta) by least squares (SI: T1 [s], h, d [m]).

    An exponent whose variable does not vary over the points is left out (None). Returns {exponents: {a, b, c},
    stderr, ci: {name: [lo, hi]} (``level`` intervals: estimate -/+ t_{dof} stderr, the covariance
    s^2 (X^T X)^-1 with s^2 the residual variance), prefactor C, n, dof, rms_log, level, fitted: names}."""
    from scipy.stats import t as student_t

    t1, h, d, c = (np.asarray(x, float) for x in (t1, h, d, cos_theta))
    logs = {"a": np.log(h), "b": np.log(d), "c": np.log(c)}
    names = [k for k, x in logs.items() if np.ptp(x) > 1e-9]
    n = t1.size
    X = np.stack([np.ones(n)] + [logs[k] for k in names], 1)
    yv = np.log(t1)
    p = X.shape[1]
    if n < p:
        raise ValueError(f"power-law fit: {n} points for {p} parameters ({', '.join(['log C'] + names)})")
    coef, *_ = np.linalg.lstsq(X, yv, rcond=None)
    r = yv - X @ coef
    dof = n - p
    if dof > 0:
        s2 = float(r @ r) / dof
        cov = s2 * np.linalg.pinv(X.T @ X)
        se = np.sqrt(np.clip(np.diag(cov), 0, None))
        tq = float(student_t.ppf(0.5 + level / 2, dof))
    else:
        cov = np.full((p, p), np.nan)
        se = np.full(p, np.nan)
        tq = float("nan")
    exps = {k: None for k in logs}
    errs = {k: None for k in logs}
    ci = {k: None for k in logs}
    for i, k in enumerate(names, start=1):
        exps[k], errs[k] = float(coef[i]), _f(se[i])
        ci[k] = [_f(coef[i] - tq * se[i]), _f(coef[i] + tq * se[i])]
    return dict(exponents=exps, stderr=errs, ci=ci, prefactor=float(math.exp(coef[0])), n=int(n), dof=int(dof),
                rms_log=float(np.sqrt(np.mean(r ** 2))), level=float(level), fitted=names,
                covariance=np.asarray(cov).tolist())


# ----------------------------------------------------------------------------- per run


def analyse_run(run_dir, *, options: dict | None = None) -> dict:
    """The row of one run (module docstring). A run that is not done gives a row with its status only."""
    from warpgran import chute
    from warpgran import measure as ms
    from warpgran.theory import FlowParams, fit_exponential_t1_free, t1 as t1_eq13

    from .sweep import read_summary

    o = check_options(options or {})
    rd = Path(run_dir)
    s = read_summary(rd)
    if s is None:
        raise ValueError(f"{rd}: no summary.json (not a run of a sweep, or not finished)")
    c = s["case"]["identity"]
    row = dict(run_id=s["run_id"], groups=s["case"].get("groups", []), h_d=c["h"], d=c["d"], theta=c["theta"],
               seed=c["seed"], youngs_modulus=c["youngs_modulus"], precision=c["precision"],
               friction=c.get("friction"), t1_nominal=s["case"].get("t1_nominal"), duration=c["duration"], status=s["status"],
               message=s.get("message", ""), n_grains=s.get("n_grains"), steps=s.get("steps"), dt=s.get("dt"),
               wall_s=s.get("wall_s"), device=s.get("device"), device_name=s.get("device_name"),
               steady=False, fitted=False, t1_measured=None, t1_predicted=None)
    row["group"] = row["groups"][0] if row["groups"] else "runs"
    if s["status"] != "done":
        return row
    with np.load(rd / "vbar.npz") as z:
        t, v = np.asarray(z["times"], float), np.asarray(z["vbar"], float)
    info = ms.read_profiles(rd / "profiles.h5")
    profiles = ms.load_profiles(rd / "profiles.h5")
    scene = info["scene"]
    g, rho = float(scene["gravity"]["g"]), float(info["attrs"]["rho"])
    d, theta = float(c["d"]), float(c["theta"])
    if row["youngs_modulus"] is None:
        row["youngs_modulus"] = float(scene["material"]["youngs_modulus"])
    T1n = float(row["t1_nominal"])
    W = o["steady_window"] * T1n
    v_min = 0.05 * math.sqrt(g * d)
    steady = bool(chute.is_steady(t, v, W, o["steady_tol"], v_min))
    t_st = chute.steady_time(t, v, W, o["steady_tol"], v_min) if steady else None
    t_end = float(t[-1])
    # at rest: vbar over the last window below v_min (a layer thinner than h_stop at this slope stops)
    last_w = t >= t_end - W - 1e-12
    arrested = bool(np.mean(np.abs(v[last_w])) < v_min) if last_w.any() else False
    row.update(steady=steady, t_steady=_f(t_st), t_end=t_end, steady_window_s=W, v_end=float(v[-1]),
               arrested=arrested)
    # thickness: no-slip level of the steady (last-window) profile
    h_base = float(np.mean([p.thickness for p in profiles[1:]])) if len(profiles) > 1 else profiles[0].thickness
    row["h_glued"] = h_base
    last = [p for p in profiles if p.time >= t_end - W - 1e-12]
    avg = ms.average(last)
    try:
        ns = no_slip_level(avg.depth, avg.mean["velocity"], d=d, thickness=h_base, top=o["noslip_top"],
                           bottom=o["noslip_bottom"])
        h = ns["h"]
        row.update(h_noslip=h, h_noslip_err=ns["h_err"], noslip_rms=ns["rms"], noslip_depths=ns["depth_range"])
    except ValueError as e:
        h = h_base
        row.update(h_noslip=None, noslip_message=str(e))
    row["h"] = h
    row["h_offset_d"] = (h - h_base) / d
    flow = [p for p in profiles if p.time > 0]
    depth = profiles[0].depth
    core = (depth >= o["core"][0] * h) & (depth <= o["core"][1] * h)
    sf = np.stack([p.solid_fraction for p in flow])[:, core] if flow and core.any() else np.full((1, 1), np.nan)
    s_meas = float(np.nanmean(sf)) if np.isfinite(sf).any() else float("nan")
    row["s"] = _f(s_meas)
    # mu(I) over the transient
    t_tr = t_st if t_st is not None else t_end
    trans = [p for p in flow if o["mu_t_min"] * T1n - 1e-12 <= p.time <= t_tr + 1e-12]
    beta = beta_err = tan_r = tan_r_err = None
    try:
        # per_depth: the paper's Fig. 3b estimator (warpgran.analysis), one line per depth over the transient
        mf = chute.fit_mu_of_I_profiles(trans, mode="per_depth", smooth=o["mu_smooth"], I_min=o["mu_I_min"])
        beta, beta_err, tan_r, tan_r_err = mf.beta, mf.beta_err, mf.tan_theta_r, mf.tan_theta_r_err
        row.update(mu_n_depths=mf.n_depths, mu_t_range=[float(trans[0].time), float(trans[-1].time)])
    except (ValueError, IndexError) as e:
        row["mu_message"] = f"mu(I) fit: {e}"
    beta_da = None
    try:
        mfa = chute.fit_mu_of_I_profiles(trans, mode="depth_averaged", smooth=o["mu_smooth"], I_min=o["mu_I_min"])
        beta_da = mfa.beta
        row.update(beta_depth_averaged=_f(mfa.beta), beta_depth_averaged_err=_f(mfa.beta_err),
                   tan_theta_r_depth_averaged=_f(mfa.tan_theta_r))
    except (ValueError, IndexError) as e:
        row["mu_message_depth_averaged"] = f"mu(I) fit (depth_averaged): {e}"
    row.update(beta=_f(beta), beta_err=_f(beta_err), tan_theta_r=_f(tan_r), tan_theta_r_err=_f(tan_r_err),
               theta_r=_f(math.degrees(math.atan(tan_r))) if tan_r is not None else None)
    # predicted T1 (Eq. 13) with the run's beta, s, h
    if beta is not None and beta > 0 and row["s"] is not None and 0 < s_meas < 1:
        thr = row["theta_r"] if row["theta_r"] is not None and 0 < row["theta_r"] < 90 else 14.0

        def pred(hh, b=beta):
            return t1_eq13(FlowParams.from_degrees(h=hh, d=d, theta=theta, theta_r=thr, beta=b, s=s_meas,
                                                   rho=rho, g=g))

        p1 = pred(h)
        row.update(t1_predicted=p1, t1_predicted_glued=pred(h_base),
                   t1_predicted_err=_f(p1 * beta_err / beta) if beta_err is not None else None)
        if beta_da is not None and beta_da > 0:
            row["t1_predicted_depth_averaged"] = pred(h, beta_da)
    if arrested:
        row["message"] = (f"at rest by t = {t_end:.4g} s (|vbar| over the last window of {W:.3g} s below "
                          f"0.05 sqrt(g d) = {v_min:.3g} m/s: thinner than h_stop at {theta:g} deg?): "
                          "T1 not fitted")
        return row
    if not steady:
        row["message"] = (f"not steady by t = {t_end:.4g} s (vbar means over the last two windows of "
                          f"{W:.3g} s differ by more than {100 * o['steady_tol']:g} %): T1 not fitted")
        return row
    # measured T1 of vbar(t), v_inf free, two passes for the window
    try:
        f1 = fit_exponential_t1_free(t, v, t_min=o["fit_t_min"] * T1n, t1_guess=T1n)
        f2 = fit_exponential_t1_free(t, v, t_min=o["fit_t_min"] * f1.t1, t1_guess=f1.t1)
    except ValueError as e:
        row["message"] = f"T1 fit: {e}"
        return row
    row.update(t1_measured=f2.t1, t1_measured_err=_f(f2.t1_err), v_inf=float(f2.v_inf), v_inf_err=_f(f2.v_inf_err),
               fit_t_min_s=f2.t_min, fit_t_max_s=f2.t_max, fit_n=f2.n_samples, fit_rms=f2.residual_rms,
               fitted=row["t1_predicted"] is not None)
    if row["t1_predicted"] is not None:
        row["ratio"] = f2.t1 / row["t1_predicted"]
    if row.get("t1_predicted_depth_averaged"):
        row["ratio_depth_averaged"] = f2.t1 / row["t1_predicted_depth_averaged"]
    # per depth (core depths), and one T1 shared by them
    tp = np.array([p.time for p in profiles])
    V = np.stack([p.velocity for p in profiles])[:, core]
    dep = depth[core]
    per = []
    for k in range(V.shape[1]):
        try:
            fk = fit_exponential_t1_free(tp, V[:, k], t_min=f2.t_min, t1_guess=f2.t1)
            per.append([float(dep[k]), fk.t1, _f(fk.t1_err), float(fk.v_inf)])
        except ValueError:
            continue
    row["t1_depth"] = per
    ok = np.all(np.isfinite(V), axis=0)
    if ok.any():
        try:
            fc = fit_exponential_t1_free(tp, V[:, ok], t_min=f2.t_min, t1_guess=f2.t1)
            row.update(t1_core=fc.t1, t1_core_err=_f(fc.t1_err))
        except ValueError:
            pass
    return row


# ----------------------------------------------------------------------------- study


def run_dirs(out) -> list[Path]:
    """The run directories of a study folder (those with a summary.json), in name order."""
    return sorted(p.parent for p in (Path(out) / "runs").glob("*/summary.json"))


def analyse_study(out, *, options: dict | None = None) -> dict:
    """Rows of every run under ``out/runs``, the collapse and the power law (module docstring)."""
    out = Path(out)
    o = check_options(options or {})
    dirs = run_dirs(out)
    if not dirs:
        raise ValueError(f"{out}: no run with a summary.json under {out / 'runs'}")
    rows = []
    for rd in dirs:
        try:
            rows.append(analyse_run(rd, options=o))
        except (OSError, KeyError, ValueError) as e:
            rows.append(dict(run_id=rd.name, status="unreadable", message=f"{type(e).__name__}: {e}", fitted=False,
                             steady=False, t1_measured=None, t1_predicted=None, groups=[], group="runs"))
    name = None
    try:
        name = json.loads((out / "sweep.json").read_text()).get("name")
    except (OSError, ValueError):
        pass
    return summarise(rows, options=o, name=name or out.name)


def _collapse(ratio) -> dict | None:
    """Statistics of measured / predicted T1, and the share within ``WITHIN`` of 1."""
    if not ratio:
        return None
    r = np.asarray(ratio, float)
    return dict(n=len(r), mean=float(r.mean()), std=float(r.std(ddof=1)) if len(r) > 1 else None,
                min=float(r.min()), max=float(r.max()), within=float(np.mean(np.abs(r - 1) <= WITHIN)), target=WITHIN)


def h_stop_brackets(rows: list[dict]) -> list[dict]:
    """Per grain size and slope with at least one layer at rest: the runs at rest of each thickness, and the
    bracket of h_stop(theta) [d] they give: above the thickest h whose every run came to rest, at or below the
    thinnest h (thicker than that) with no run at rest (None when not measured)."""
    groups: dict = {}
    for r in rows:
        if r.get("status") == "done" and "arrested" in r:
            groups.setdefault((r["d"], r["theta"]), {}).setdefault(r["h_d"], []).append(bool(r["arrested"]))
    out = []
    for (d, theta), by_h in sorted(groups.items()):
        if not any(any(v) for v in by_h.values()):
            continue
        hs = sorted(by_h)
        all_rest = [h for h in hs if all(by_h[h])]
        lower = max(all_rest) if all_rest else None
        upper = next((h for h in hs if (lower is None or h > lower) and not any(by_h[h])), None)
        out.append(dict(d=d, theta=theta, at_rest={f"{h:g}": [sum(by_h[h]), len(by_h[h])] for h in hs},
                        h_stop_above=lower, h_stop_at_most=upper))
    return out


def h_stop_markdown(brackets: list[dict]) -> list[str]:
    """Lines of the "Layers at rest" section of :func:`markdown` (none without a layer at rest)."""
    if not brackets:
        return []
    L = ["", "## Layers at rest: h_stop", "",
         "Runs whose layer came to rest (|vbar| over the last window below 0.05 √(g d)), per thickness "
         "(at rest / runs), and the bracket of h_stop they give: the local μ(I) of Eq. 13 has no such "
         "thickness, so the theory applies above it only.", "",
         "| d [m] | θ [°] | at rest / runs, by h/d | h_stop/d |", "|---|---|---|---|"]
    for b in brackets:
        cnt = ", ".join(f"{h}: {k}/{n}" for h, (k, n) in b["at_rest"].items())
        lo, hi = b["h_stop_above"], b["h_stop_at_most"]
        br = ("> " + format(lo, "g") if lo is not None else "—") + (", ≤ " + format(hi, "g") if hi is not None else "")
        L.append(f"| {b['d']:g} | {b['theta']:g} | {cnt} | {br} |")
    return L


def summarise(rows: list[dict], *, options: dict, name: str) -> dict:
    """The study of these rows (:func:`analyse_run`'s): the collapse on Eq. (13) and the power law over the
    fitted ones, with the counts."""
    o = check_options(options)
    fit = [r for r in rows if r.get("fitted")]
    collapse = _collapse([r["ratio"] for r in fit])
    collapse_da = _collapse([r["ratio_depth_averaged"] for r in fit if r.get("ratio_depth_averaged") is not None])
    power = None
    if fit:
        try:
            power = fit_power_law([r["t1_measured"] for r in fit], [r["h"] for r in fit], [r["d"] for r in fit],
                                  [math.cos(math.radians(r["theta"])) for r in fit], level=o["ci"])
        except ValueError as e:
            power = dict(message=str(e))
    return dict(format="warpgran-t1-study/1", name=name, options=o, rows=rows, collapse=collapse,
                collapse_depth_averaged=collapse_da,
                power_law=power, n_runs=len(rows), n_done=sum(r["status"] == "done" for r in rows),
                n_steady=sum(bool(r.get("steady")) for r in rows),
                n_arrested=sum(bool(r.get("arrested")) for r in rows), n_fitted=len(fit),
                h_stop=h_stop_brackets(rows))


def _g(x, fmt=".3g"):
    return "—" if x is None else format(x, fmt)


def _pm(x, e, fmt=".3g"):
    if x is None:
        return "—"
    return f"{x:{fmt}}" + (f" ± {e:.2g}" if e is not None else "")


def markdown(study: dict, *, command: str | None = None, device: str | None = None, date: str | None = None) -> str:
    """The study as markdown (for docs/results/t1_study.md): how it was run, the per-run table, the
    collapse on Eq. (13), the power law, the runs not fitted and why."""
    date = date or datetime.date.today().isoformat()
    rows = study["rows"]
    names = sorted({r.get("device_name") or r.get("device") or "?" for r in rows if r.get("status") == "done"})
    o = study["options"]
    L = [f"# T1 study: {study['name']}", ""]
    if command:
        L += [f"Command: `{command}`" + (f" (device `{device}`)" if device else "") + f", {date}.", ""]
    L += [f"Card(s): {', '.join(names) or '—'}. Runs: {study['n_runs']}, done {study['n_done']}, steady "
          f"{study['n_steady']}, at rest {study.get('n_arrested', 0)}, fitted {study['n_fitted']}. "
          f"Grain-steps: {sum((r.get('n_grains') or 0) * (r.get('steps') or 0) for r in rows):.3g}; "
          f"wall time of the runs: {sum(r.get('wall_s') or 0 for r in rows):.4g} s.", "",
          "Method (`studies/t1_analysis.py`): T1 measured by fitting vbar(t) = v_inf − A exp(−t/T1) to the "
          f"depth-averaged velocity with v_inf free, over t ≥ {o['fit_t_min']:g} T1 to the end of the run "
          "(the window per run in the table); h is the no-slip level of a Bagnold fit to the steady profile "
          f"(depths {o['noslip_top']:g} d below the surface to {o['noslip_bottom']:g} d above the glued grains); "
          f"β and tan θr from μ(I) over the transient from t = {o['mu_t_min']:g} T1_nom; s the mean solid fraction at depths "
          f"{o['core'][0]:g}–{o['core'][1]:g} h; T1 predicted by Eq. (13) with each run's h, s, β. Steady: "
          f"the means of vbar over the last two windows of {o['steady_window']:g} T1_nom (Eq. 13, paper β) "
          f"differ by < {100 * o['steady_tol']:g} %; runs not steady by their end are not fitted.", ""]
    c = study.get("collapse")
    if c:
        L += ["## Collapse on Eq. (13)", "",
              f"T1 measured / predicted over {c['n']} fitted runs: mean {c['mean']:.3f}"
              + (f", std {c['std']:.3f}" if c.get("std") is not None else "")
              + f", range {c['min']:.3f}–{c['max']:.3f}; within ±{100 * c['target']:g} %: {100 * c['within']:.0f} % "
              "(β per depth, the paper's Fig. 3b estimator).", ""]
        ca = study.get("collapse_depth_averaged")
        if ca:
            L += [f"With β of the depth-averaged μ(I) instead ({ca['n']} runs): mean {ca['mean']:.3f}"
                  + (f", std {ca['std']:.3f}" if ca.get("std") is not None else "")
                  + f", range {ca['min']:.3f}–{ca['max']:.3f}; within ±{100 * ca['target']:g} %: "
                  f"{100 * ca['within']:.0f} %.", ""]
    pw = study.get("power_law")
    if pw and "exponents" in pw:
        lvl = f"{100 * pw['level']:g} %"
        L += ["## Power law T1 = C h^a d^b (cos θ)^c (h, d in m)", "",
              f"| exponent | value | std. error | {lvl} CI | Eq. (13) at fixed β, s |", "|---|---|---|---|---|"]
        theory = {"a": "1.5", "b": "−1", "c": "−0.5 (β varies with θ)"}
        for k, var in (("a", "h"), ("b", "d"), ("c", "cos θ")):
            if pw["exponents"][k] is None:
                L.append(f"| {k} ({var}) | not varied | | | {theory[k]} |")
            else:
                lo, hi = pw["ci"][k]
                L.append(f"| {k} ({var}) | {pw['exponents'][k]:.3f} | {_g(pw['stderr'][k])} | "
                         f"[{_g(lo, '.3f')}, {_g(hi, '.3f')}] | {theory[k]} |")
        L += ["", f"C = {pw['prefactor']:.4g} (SI), {pw['n']} runs, {pw['dof']} degrees of freedom, rms of "
              f"log T1 residuals {pw['rms_log']:.3f}.", ""]
    elif pw:
        L += ["## Power law", "", pw.get("message", ""), ""]
    L += ["## Runs", "",
          "| set | h/d | d [m] | θ [°] | seed | N | steady at [s] | fit window [s] | T1 meas. [s] | v∞ [m/s] | "
          "T1 core [s] | T1 Eq. 13 [s] | meas./Eq. 13 | β | tan θr | s | h/d no-slip | h/d glued | steps | wall [s] |",
          "|" + "---|" * 20]
    for r in rows:
        if r.get("status") != "done":
            continue
        win = (f"{r['fit_t_min_s']:.3g}–{r['fit_t_max_s']:.3g}" if r.get("fit_t_min_s") is not None else "—")
        st = (_g(r.get("t_steady"), ".3g") if r.get("steady")
              else "at rest" if r.get("arrested") else "not steady")
        d = r["d"]
        grp = ", ".join(r.get("groups") or ([r["group"]] if r.get("group") else [])) or "—"
        if r.get("friction") is not None:
            grp += f" (μ = {r['friction']:g})"
        L.append(f"| {grp} | {r['h_d']:g} | {d:g} | {r['theta']:g} | {r['seed']} | {r.get('n_grains') or '—'} | {st} | {win} | "
                 f"{_pm(r.get('t1_measured'), r.get('t1_measured_err'))} | {_g(r.get('v_inf'))} | "
                 f"{_pm(r.get('t1_core'), r.get('t1_core_err'))} | "
                 f"{_pm(r.get('t1_predicted'), r.get('t1_predicted_err'))} | {_g(r.get('ratio'), '.3f')} | "
                 f"{_pm(r.get('beta'), r.get('beta_err'))} | {_g(r.get('tan_theta_r'))} | {_g(r.get('s'))} | "
                 f"{_g(r['h'] / d if r.get('h_noslip') is not None else None, '.2f')} | {_g(r['h_glued'] / d, '.2f')} | "
                 f"{r.get('steps') or '—'} | {_g(r.get('wall_s'), '.4g')} |")
    L += h_stop_markdown(study.get("h_stop") or [])
    other = [r for r in rows if not r.get("fitted")]
    if other:
        L += ["", "## Not fitted", ""]
        for r in other:
            L.append(f"- {r['run_id']}: {r['status']}: {r.get('message') or r.get('mu_message') or 'no prediction'}")
    return "\n".join(L) + "\n"


def summary_text(study: dict) -> str:
    """A few lines for the terminal."""
    L = [f"{study['name']}: {study['n_runs']} runs, {study['n_done']} done, {study['n_steady']} steady, "
         f"{study.get('n_arrested', 0)} at rest, "
         f"{study['n_fitted']} fitted"]
    c = study.get("collapse")
    if c:
        L.append(f"T1 measured / Eq. (13): mean {c['mean']:.3f}, range {c['min']:.3f}-{c['max']:.3f}, "
                 f"{100 * c['within']:.0f} % within {100 * c['target']:g} % (beta per depth)")
    ca = study.get("collapse_depth_averaged")
    if ca:
        L.append(f"  with the depth-averaged beta: mean {ca['mean']:.3f}, range {ca['min']:.3f}-{ca['max']:.3f}, "
                 f"{100 * ca['within']:.0f} % within {100 * ca['target']:g} %")
    pw = study.get("power_law")
    if pw and "exponents" in pw:
        parts = []
        for k, var in (("a", "h"), ("b", "d"), ("c", "cos")):
            e = pw["exponents"][k]
            if e is not None:
                lo, hi = pw["ci"][k]
                parts.append(f"{var}^{e:.3f} [{_g(lo, '.3f')}, {_g(hi, '.3f')}]")
        L.append("T1 ~ " + " ".join(parts) + f" ({100 * pw['level']:g} % CI)")
    return "\n".join(L)


def write_results(study: dict, out, *, command: str | None = None, device: str | None = None,
                  figure: bool = True) -> dict:
    """Write ``t1_study.json``, ``t1_study.md`` and (with matplotlib, and fitted runs) ``fig6.png`` into ``out``;
    returns {name: path}."""
    out = Path(out)
    paths = {"json": out / "t1_study.json", "md": out / "t1_study.md"}
    write_json(paths["json"], study)
    paths["md"].write_text(markdown(study, command=command, device=device))
    if figure and study["n_fitted"]:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            return paths
        from warpgran.viz import figures

        figures.fig6_t1(studies=[paths["json"]], out=str(out / "fig6.png"))
        paths["fig6"] = out / "fig6.png"
    return paths


def merge_studies(paths, *, name: str) -> dict:
    """One study from the rows of several ``t1_study.json`` files (e.g. the parts of one spec run in different
    sessions): the collapse and the power law refitted over all of their fitted runs. The files must share their
    analysis options (else the rows were measured differently: ValueError naming the file); a run present in
    more than one file is an error too."""
    rows, options, seen = [], None, {}
    for p in paths:
        st = json.loads(Path(p).read_text())
        if st.get("format") != "warpgran-t1-study/1":
            raise ValueError(f"{p}: not a t1_study.json (format {st.get('format')!r})")
        # files written before mu_t_min existed fitted mu(I) from t = 0
        o = check_options({"mu_t_min": 0.0, **(st.get("options") or {})})
        if options is None:
            options = o
        elif o != options:
            diff = sorted(k for k in o if o[k] != options.get(k))
            raise ValueError(f"{p}: analysis options differ from {paths[0]} ({', '.join(diff)}): "
                             "reanalyse with the same [analysis] table before merging")
        for r in st["rows"]:
            if r["run_id"] in seen:
                raise ValueError(f"{p}: run {r['run_id']} is also in {seen[r['run_id']]}")
            seen[r["run_id"]] = p
            rows.append(r)
    if options is None:
        raise ValueError("merge_studies: no file given")
    return summarise(rows, options=options, name=name)


def main(argv=None) -> int:
    """``python -m warpgran.studies.t1_analysis merge A/t1_study.json B/t1_study.json --out DIR --name NAME``:
    the merged study's t1_study.json, t1_study.md and fig6.png in DIR."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m warpgran.studies.t1_analysis", description=main.__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("merge", help="one study from several t1_study.json files")
    m.add_argument("studies", nargs="+", help="t1_study.json files")
    m.add_argument("--out", required=True, help="output directory")
    m.add_argument("--name", required=True, help="the merged study's name")
    m.add_argument("--command", help="the command(s) that produced the parts, for the Markdown")
    m.add_argument("--device", help="the card(s), for the Markdown")
    a = p.parse_args(argv)
    try:
        study = merge_studies(a.studies, name=a.name)
    except (OSError, ValueError) as e:
        p.exit(2, f"t1_analysis merge: {e}\n")
    Path(a.out).mkdir(parents=True, exist_ok=True)
    cmd = a.command or "python -m warpgran.studies.t1_analysis merge " + " ".join(a.studies)
    for path in write_results(study, a.out, command=cmd, device=a.device).values():
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
