"""Estimators of the paper's rheology and flow numbers from depth profiles, and run summaries.

Parez, Aharonov & Toussaint, PRE 93, 042902 (2016). numpy/scipy only (no Warp): used by
:mod:`warpgran.chute`, :mod:`warpgran.viz.figures` and the studies on the files of runs. SI units; slopes in degrees.

Each estimator is named for what it computes.

mu(I) (Eq. 4, mu = tan(theta_r) + beta I): :func:`fit_mu_of_I` with ``mode``

* ``"per_depth"``: one straight line mu(t) vs I(t) per depth bin over the instants of the accelerating
  transient (instants before ``t_min``, default 0.1 T1 in :func:`summarize_run`, excluded: the first
  instants are not in the liquid regime); the result is the mean over depths, the spread the standard
  deviation over depths (``*_sem``: / sqrt(n_depths); neighbouring bins are correlated, so the standard
  deviation is the conservative choice). The slope and intercept of a line through a short range of I are
  anti-correlated: ``correlation`` is the correlation of (tan theta_r, beta) over the depths and
  ``covariance`` their covariance; ``fit_correlation`` the median of the per-line correlations from the
  residuals (-<I>/sqrt(<I^2>) for a line).
* ``"depth_averaged"``: one line through (depth-averaged I(t), depth-averaged mu(t)), one point per
  instant (what ``warpgran.viz.figures`` used to call a "pooled core-depth fit": it is not pooled); errors from the
  residuals of those points.
* ``"pooled"``: one line through all (I, mu) points of all depths and instants; errors from the residuals
  (the points are correlated in depth and time: a lower bound).
* ``"steady"``: one line through the steady (I_inf, tan(theta)) of flows at several slopes
  (:func:`fit_mu_of_I_steady`; one steady run is degenerate: mu = tan(theta) at every depth).

beta implied by a measured T1 (:func:`beta_from_t1`): Eq. 13 inverted, T1 is proportional to 1/beta, with
the flow thickness taken as the fitted no-slip depth H of :func:`bagnold_fit`.

**Which is the paper's Fig. 3b.** The caption reads: "Points are simulation data at a series of time instants
during the acceleration. The course of time is indicated by the arrow. The solid line is a fit to Eq. (4),
resulting in tan theta_r = 0.26 +/- 0.01 and beta = 1.35 +/- 0.08, where the uncertainty of the fit was
calculated based on the deviation among values for different y." An uncertainty from "the deviation among
values for different y" exists only if a value was fitted at each depth y: that is ``"per_depth"``, and the
text says why it is meaningful ("The rheological parameters theta_r and beta are independent of depth except
for close to the ground surface y = h, so Eq. (4) holds locally"). The points drawn, one per instant along
one arrow of time on an I axis of 0-0.04, look like depth-averaged values (``"depth_averaged"``), and the
figure's line may be that fit; the numbers with their +/- are those of ``"per_depth"``, which is therefore
the estimator compared with 0.26 +/- 0.01 and 1.35 +/- 0.08 (:data:`PAPER`).

Steady profile against Bagnold (:func:`bagnold_fit`): v = A (H^alpha - y^alpha) with y the depth below the
free surface, H the depth of the no-slip level and alpha free (Eq. 11a has alpha = 1.5), by
``scipy.optimize.curve_fit``; the rms deviation over the bulk (default: excluding the top 1 m, at most h/4,
and the lowest 2 d) normalised by the surface velocity. It replaces the maximum of |v/v_B - 1|, which diverges where
v_B -> 0 at the base.

T1 (:func:`fit_t1`): v(t) = v_inf + A exp(-t/T1) with v_inf free, over a stated window
(``warpgran.theory.fit_exponential_t1``), of the mean velocity and per depth.

Summaries: :func:`summarize_run` turns one run's profiles and v(t) into a JSON-able dict (estimators with
values and spreads, Bagnold alpha, N / weight above over whole breathing periods, s, I_inf, v_surface);
:func:`combine_seeds` gives mean +/- standard deviation over seeds; :func:`paper_table` a markdown table of
the paper's numbers against the measured ones.
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from pathlib import Path

import numpy as np

from . import profiles as pf

SUMMARY_FORMAT = "warpgran-summary/1"

#: The paper's numbers: value, uncertainty (None where the paper gives none), where they are stated.
PAPER = {
    "tan_theta_r": (0.26, 0.01, "Fig. 3b caption"),
    "beta": (1.35, 0.08, "Fig. 3b caption"),
    "I_inf": (0.041, None, "Sec. IV.B"),
    "s": (0.80, None, "Fig. 2 caption"),
    "T1": (33.0, None, "Sec. IV.C, h = 96 d, 17 deg"),
    "theta_sr": (17.0, None, "Sec. III, tilt"),
    "theta_r": (14.0, None, "Sec. III, tilt"),
}

MODES = ("per_depth", "depth_averaged", "pooled", "steady")

#: The bulk of a flowing layer: depths more than BULK_MARGIN grain diameters below the free surface and above the
#: base (the surface's dilute bins and the base's layering excluded); where s, I_inf and N are averaged.
BULK_MARGIN = 2.0


def _spread(x) -> float:
    """Sample standard deviation of the finite values of ``x`` (NaN, without a warning, for fewer than two)."""
    x = np.asarray(x, float)
    return float(np.nanstd(x, ddof=1)) if np.isfinite(x).sum() > 1 else float("nan")


def bulk_mask(depth, thickness: float, d: float, *, margin: float = BULK_MARGIN) -> np.ndarray:
    """The bins of ``depth`` [m] (below the surface) in the bulk of a layer ``thickness`` [m] thick of grains of
    diameter ``d`` [m]: margin d < depth < thickness - margin d."""
    depth = np.asarray(depth, float)
    return (depth > margin * d) & (depth < thickness - margin * d)


# ----------------------------------------------------------------------------- mu(I)


@dataclasses.dataclass
class MuIFit:
    """A fit of Eq. 4, mu = tan(theta_r) + beta I, by the estimator ``mode`` (module docstring).

    ``*_err``: the spread that mode reports (per_depth: standard deviation over depths; the others:
    standard error from the residuals); ``*_sem``: standard error of the mean (per_depth: / sqrt(n_depths)).
    ``covariance``: 2x2 of (tan theta_r, beta) (per_depth: over depths; others: of the fit);
    ``correlation``: its correlation coefficient. ``t``, ``inertial_number``, ``friction``: the points used
    (per instant for depth_averaged; all points for per_depth and pooled; per slope for steady)."""

    mode: str
    tan_theta_r: float
    beta: float
    tan_theta_r_err: float
    beta_err: float
    tan_theta_r_sem: float = float("nan")
    beta_sem: float = float("nan")
    n_depths: int = 0
    n_points: int = 0
    covariance: np.ndarray = dataclasses.field(default_factory=lambda: np.full((2, 2), np.nan))
    correlation: float = float("nan")
    fit_correlation: float = float("nan")
    per_depth: dict = dataclasses.field(default_factory=dict)  # depth [m] -> (tan theta_r, beta)
    t_min: float = -math.inf
    t_max: float = math.inf
    depth_range: tuple = (-math.inf, math.inf)
    t: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    inertial_number: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    friction: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))

    @property
    def theta_r(self) -> float:
        """Dynamic angle of repose [deg], atan(tan theta_r)."""
        return math.degrees(math.atan(self.tan_theta_r))

    theta_r_deg = theta_r

    def as_dict(self) -> dict:
        """JSON-able: values, spreads, counts, window (not the points)."""
        return {"mode": self.mode, "tan_theta_r": self.tan_theta_r, "tan_theta_r_err": self.tan_theta_r_err,
                "tan_theta_r_sem": self.tan_theta_r_sem, "beta": self.beta, "beta_err": self.beta_err,
                "beta_sem": self.beta_sem, "theta_r": self.theta_r, "n_depths": self.n_depths,
                "n_points": self.n_points, "covariance": np.asarray(self.covariance, float).tolist(),
                "correlation": self.correlation, "fit_correlation": self.fit_correlation,
                "t_min": _finite_or_none(self.t_min), "t_max": _finite_or_none(self.t_max),
                "depth_range": [_finite_or_none(x) for x in self.depth_range],
                "per_depth": {f"{k:.4g}": list(v) for k, v in self.per_depth.items()}}


def _finite_or_none(x):
    return float(x) if x is not None and math.isfinite(x) else None


def line_fit(x, y) -> tuple:
    """Least-squares line y = a + b x: (a, b, cov) with cov the 2x2 covariance from the residual variance
    (NaN with fewer than 3 points)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    A = np.stack([np.ones_like(x), x], 1)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    if x.size > 2:
        s2 = float(np.sum((y - A @ coef) ** 2)) / (x.size - 2)
        cov = s2 * np.linalg.pinv(A.T @ A)
    else:
        cov = np.full((2, 2), np.nan)
    return float(coef[0]), float(coef[1]), cov


def _corr(cov) -> float:
    c = np.asarray(cov, float)
    den = math.sqrt(c[0, 0] * c[1, 1]) if c[0, 0] > 0 and c[1, 1] > 0 else float("nan")
    return float(c[0, 1] / den) if math.isfinite(den) else float("nan")


def _sd(c) -> tuple:
    return tuple(math.sqrt(max(float(c[k, k]), 0.0)) if math.isfinite(c[k, k]) else float("nan") for k in (0, 1))


def fit_mu_of_I(I, mu, depth=None, *, mode: str, time=None, depth_range=None, t_min: float = -math.inf,
                t_max: float = math.inf, I_min: float = 0.0, min_points: int = 4) -> MuIFit:
    """Fit Eq. 4 by the estimator ``mode`` ("per_depth", "depth_averaged", "pooled", "steady"; module
    docstring). Transient modes: I, mu (T, B) arrays over instants ``time`` (T,) [s] and depth bins ``depth``
    (B,) [m]; bins outside ``depth_range`` = (top, bottom) [m] and instants outside [t_min, t_max] are left
    out, as are points with I <= I_min; per_depth skips bins with fewer than ``min_points`` points. "steady":
    I and mu (n,) of steady flows (mu = tan(theta) there)."""
    if mode not in MODES:
        raise ValueError(f"fit_mu_of_I: mode = {mode!r}: one of {', '.join(MODES)}")
    I, mu = np.asarray(I, float), np.asarray(mu, float)
    if mode == "steady":
        return _fit_steady(I.ravel(), mu.ravel())
    if I.ndim != 2 or I.shape != mu.shape:
        raise ValueError(f"fit_mu_of_I: I and mu must be (T, B) arrays of the same shape; got {I.shape}, {mu.shape}")
    T, B = I.shape
    depth = np.arange(B, dtype=float) if depth is None else np.asarray(depth, float)
    time = np.arange(T, dtype=float) if time is None else np.asarray(time, float)
    lo, hi = depth_range if depth_range is not None else (-math.inf, math.inf)
    cols = (depth >= lo) & (depth <= hi)
    rows = (time >= t_min) & (time <= t_max)
    common = dict(mode=mode, t_min=float(t_min), t_max=float(t_max), depth_range=(float(lo), float(hi)))
    if mode == "depth_averaged":
        if not cols.any():
            raise ValueError(f"fit_mu_of_I: no depth bin in depth_range = ({lo:g}, {hi:g}) m")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            Ib = np.nanmean(I[:, cols], axis=1)
            mb = np.nanmean(mu[:, cols], axis=1)
        keep = rows & np.isfinite(Ib) & np.isfinite(mb) & (Ib > I_min)
        if keep.sum() < 3:
            raise ValueError(f"fit_mu_of_I (depth_averaged): fewer than 3 instants with finite mu and I > {I_min:g} "
                             f"in t = [{t_min:g}, {t_max:g}] s")
        a, b, cov = line_fit(Ib[keep], mb[keep])
        ea, eb = _sd(cov)
        return MuIFit(tan_theta_r=a, beta=b, tan_theta_r_err=ea, beta_err=eb, tan_theta_r_sem=ea, beta_sem=eb,
                      n_depths=int(cols.sum()), n_points=int(keep.sum()), covariance=cov, correlation=_corr(cov),
                      fit_correlation=_corr(cov), t=time[keep], inertial_number=Ib[keep], friction=mb[keep],
                      **common)
    ok = np.isfinite(I) & np.isfinite(mu) & (I > I_min) & rows[:, None] & cols[None, :]
    tt = np.broadcast_to(time[:, None], I.shape)
    if mode == "pooled":
        if ok.sum() < 3:
            raise ValueError("fit_mu_of_I (pooled): fewer than 3 points")
        a, b, cov = line_fit(I[ok], mu[ok])
        ea, eb = _sd(cov)
        return MuIFit(tan_theta_r=a, beta=b, tan_theta_r_err=ea, beta_err=eb, tan_theta_r_sem=ea, beta_sem=eb,
                      n_depths=int(np.any(ok, axis=0).sum()), n_points=int(ok.sum()), covariance=cov,
                      correlation=_corr(cov), fit_correlation=_corr(cov), t=tt[ok], inertial_number=I[ok],
                      friction=mu[ok], **common)
    # per_depth
    per, fit_corrs = {}, []
    for k in np.nonzero(cols)[0]:
        sel = ok[:, k]
        if sel.sum() < min_points or np.ptp(I[sel, k]) <= 0:
            continue
        a, b, cov = line_fit(I[sel, k], mu[sel, k])
        per[float(depth[k])] = (a, b)
        fit_corrs.append(_corr(cov))
    if not per:
        raise ValueError("fit_mu_of_I (per_depth): no depth with enough points")
    a = np.array([v[0] for v in per.values()])
    b = np.array([v[1] for v in per.values()])
    n = len(per)
    cov = np.cov(np.stack([a, b])) if n > 1 else np.full((2, 2), np.nan)
    sa, sb = _sd(cov)
    used = ok & np.isin(depth, list(per))[None, :]
    return MuIFit(tan_theta_r=float(a.mean()), beta=float(b.mean()), tan_theta_r_err=sa, beta_err=sb,
                  tan_theta_r_sem=sa / math.sqrt(n), beta_sem=sb / math.sqrt(n), n_depths=n, n_points=int(used.sum()),
                  covariance=cov, correlation=_corr(cov), per_depth=per,
                  fit_correlation=float(np.nanmedian(fit_corrs)) if fit_corrs else float("nan"),
                  t=tt[used], inertial_number=I[used], friction=mu[used], **common)


def _fit_steady(I, mu) -> MuIFit:
    if I.size < 2:
        raise ValueError("fit_mu_of_I (steady): one steady run is degenerate (mu = tan(theta) at every depth); "
                         "give runs at two or more slopes")
    a, b, cov = line_fit(I, mu)
    ea, eb = _sd(cov)
    return MuIFit(mode="steady", tan_theta_r=a, beta=b, tan_theta_r_err=ea, beta_err=eb, tan_theta_r_sem=ea,
                  beta_sem=eb, n_points=int(I.size), covariance=cov, correlation=_corr(cov),
                  fit_correlation=_corr(cov), inertial_number=I, friction=mu)


def fit_mu_of_I_steady(theta_deg, I) -> MuIFit:
    """Mode "steady": tan(theta_j) = tan(theta_r) + beta I_j over steady flows at slopes theta_j [deg] (I_j the
    bulk steady inertial number). Errors from the residuals (NaN with 2 slopes)."""
    return fit_mu_of_I(np.asarray(I, float), np.tan(np.radians(np.asarray(theta_deg, float))), mode="steady")


def stack(profiles, field: str) -> np.ndarray:
    """(T, B) array of a field over a list of :class:`~warpgran.profiles.Profile` (or Averaged)."""
    return np.stack([p.mean[field] if isinstance(p, pf.Averaged) else getattr(p, field) for p in profiles])


def fit_mu_of_I_profiles(profiles, *, mode: str, depth_range=None, t_min: float = -math.inf,
                         t_max: float = math.inf, I_min: float = 0.0, min_points: int = 4) -> MuIFit:
    """:func:`fit_mu_of_I` on the profiles of one run (the acceleration transient). Default depth range: 2 d
    below the surface to 3 d above the base of the first profile (Eq. 4 holds "except for close to the
    ground surface y = h")."""
    p0 = profiles[0]
    if depth_range is None:
        depth_range = (2.0 * p0.d, p0.thickness - 3.0 * p0.d)
    t = np.array([getattr(p, "time", np.mean(getattr(p, "times", (np.nan,)))) for p in profiles], float)
    return fit_mu_of_I(stack(profiles, "inertial_number"), stack(profiles, "friction"), p0.depth, mode=mode,
                       time=t, depth_range=depth_range, t_min=t_min, t_max=t_max, I_min=I_min,
                       min_points=min_points)


def beta_from_t1(t1: float, *, h: float, d: float, theta: float, s: float, g: float = 9.81, t1_err: float = 0.0,
                 h_err: float = 0.0) -> dict:
    """beta [-] that makes Eq. 13 (``warpgran.theory.t1``) give the measured T1 [s] for a layer of thickness h
    [m] (the fitted no-slip depth), grains d [m], slope theta [deg], solid fraction s. T1 is proportional to
    h^1.5 / beta, so beta_err / beta = sqrt((t1_err/T1)^2 + (1.5 h_err/h)^2). theta_r does not enter T1."""
    from .theory import FlowParams, t1 as t1_eq13

    if not (t1 > 0 and h > 0):
        raise ValueError(f"beta_from_t1: T1 = {t1!r} s and h = {h!r} m must be > 0")
    p = FlowParams.from_degrees(h=h, d=d, theta=theta, theta_r=max(0.5 * theta, 1.0), beta=1.0, s=s, g=g)
    beta = t1_eq13(p) / t1
    rel = math.hypot(t1_err / t1, 1.5 * h_err / h)
    return {"beta": float(beta), "beta_err": float(beta * rel), "t1": float(t1), "t1_err": float(t1_err),
            "h": float(h), "h_err": float(h_err), "estimator": "Eq. 13 inverted with the measured T1 and the "
            "fitted no-slip depth H"}


# ----------------------------------------------------------------------------- Bagnold


def bagnold_shape(depth, H: float, alpha: float) -> np.ndarray:
    """H^alpha - y^alpha (y the depth below the free surface [m], clipped at 0)."""
    y = np.clip(np.asarray(depth, float), 0.0, None)
    return H ** alpha - y ** alpha


def surface_velocity(depth, velocity) -> float:
    """Velocity of the top bin below the free surface (the first bin with depth > 0) [m/s]."""
    depth, velocity = np.asarray(depth, float), np.asarray(velocity, float)
    return float(velocity[int(np.argmax(depth > 0))])


def bagnold_fit(depth, velocity, *, thickness: float, d: float, sigma=None, exclude_top: float | None = None,
                exclude_bottom: float | None = None, inertial_number=None) -> dict:
    """Fit v = A (H^alpha - y^alpha) (y the depth [m]; H the depth of the no-slip level; alpha, A free;
    Eq. 11a: alpha = 1.5, A = 2 b*/3) over the bulk exclude_top <= y <= thickness - exclude_bottom (default:
    the top 1 m (at most h/4, for thin layers) and the lowest 2 d left
    out) with ``scipy.optimize.curve_fit`` (``sigma``: per-bin
    uncertainties of v, else unweighted; errors scaled by the residuals). Returns alpha, H, A with errors,
    ``rms_dev`` = rms(v - fit) / v_surface over the same bulk (v_surface: the top bin below the surface), and
    I(depth) over the bulk (mean and std) when ``inertial_number`` is given."""
    from scipy.optimize import curve_fit

    y, v = np.asarray(depth, float), np.asarray(velocity, float)
    exclude_bottom = 2.0 * d if exclude_bottom is None else exclude_bottom
    exclude_top = min(1.0, 0.25 * thickness) if exclude_top is None else exclude_top
    sel = (y >= exclude_top) & (y <= thickness - exclude_bottom) & np.isfinite(v)
    if sigma is not None:
        sig = np.asarray(sigma, float)
        sel &= np.isfinite(sig) & (sig > 0)
    if sel.sum() < 4:
        raise ValueError(f"bagnold_fit: fewer than 4 bins in the bulk {exclude_top:g} m <= y <= "
                         f"{thickness - exclude_bottom:g} m")
    ys, vs = y[sel], v[sel]

    def model(yy, A, H, alpha):
        return A * (H ** alpha - np.clip(yy, 0.0, None) ** alpha)

    H0 = float(thickness)
    A0 = float(np.sum(bagnold_shape(ys, H0, 1.5) * vs) / np.sum(bagnold_shape(ys, H0, 1.5) ** 2))
    popt, pcov = curve_fit(model, ys, vs, p0=(A0, H0, 1.5), sigma=None if sigma is None else sig[sel],
                           absolute_sigma=False, bounds=([-np.inf, 1e-6 * H0, 0.05], [np.inf, 10.0 * H0, 10.0]),
                           maxfev=20000)
    err = np.sqrt(np.clip(np.diag(pcov), 0.0, None))
    A, H, alpha = (float(x) for x in popt)
    v_s = surface_velocity(y, v)
    fit = model(ys, *popt)
    rms = float(np.sqrt(np.mean((vs - fit) ** 2)))
    out = {"alpha": alpha, "alpha_err": float(err[2]), "H": H, "H_err": float(err[1]), "A": A, "A_err": float(err[0]),
           "v_surface": v_s, "rms_dev": rms / abs(v_s) if v_s != 0 else float("nan"), "rms": rms,
           "n_bins": int(sel.sum()), "bulk": [float(exclude_top), float(thickness - exclude_bottom)],
           "no_slip_height": float(thickness - H), "depth": ys.tolist(), "velocity": vs.tolist(),
           "model": fit.tolist()}
    if inertial_number is not None:
        Ib = np.asarray(inertial_number, float)[sel]
        out["I_depth"] = Ib.tolist()
        out["I_mean"] = float(np.nanmean(Ib))
        out["I_std"] = float(np.nanstd(Ib, ddof=1)) if np.isfinite(Ib).sum() > 1 else float("nan")
    return out


# ----------------------------------------------------------------------------- T1


def fit_t1(t, v, *, t_min: float, t_max: float, v_inf=None) -> dict:
    """T1 [s] of v(t) = v_inf + A exp(-t/T1) over the window t_min <= t <= t_max [s], v_inf free (default) or
    given: ``warpgran.theory.fit_exponential_t1``; v (T,) (the mean velocity) or (T, m) (one T1 shared)."""
    from .theory import fit_exponential_t1

    f = fit_exponential_t1(t, v, v_inf, t_min=t_min, t_max=t_max)
    vi, ve = np.asarray(f.v_inf, float), np.asarray(f.v_inf_err, float)
    return {"t1": f.t1, "t1_err": f.t1_err, "v_inf": vi.tolist() if vi.ndim else float(vi),
            "v_inf_err": ve.tolist() if ve.ndim else float(ve), "v_inf_free": f.v_inf_free, "t_min": f.t_min,
            "t_max": f.t_max, "n_samples": f.n_samples, "residual_rms": f.residual_rms}


def fit_t1_two_pass(t, v, *, t_end: float, start_fraction: float = 0.25) -> dict:
    """:func:`fit_t1` with the window [start_fraction T1, t_end]: T1 from a first fit over [0, t_end], then
    refitted from start_fraction x that T1 (the faster modes n > 1 of Eq. 11 have decayed by then:
    T2 = T1 / 7.1, Table I)."""
    first = fit_t1(t, v, t_min=0.0, t_max=t_end)
    out = fit_t1(t, v, t_min=start_fraction * first["t1"], t_max=t_end)
    out["window_rule"] = f"t >= {start_fraction:g} T1 (T1 of a first fit from t = 0), t <= end of the phase"
    return out


# ----------------------------------------------------------------------------- breathing


def breathing_period(t, x) -> float | None:
    """Period [s] of the strongest oscillation of a uniformly sampled series x(t) (linear trend removed), or
    None when there is none to resolve: no spectral peak 10 times above the median power (noise), the peak at
    the lowest non-zero frequency (no whole period in the record) or above 0.9 of the Nyquist frequency.
    An oscillation faster than the sampling is seen at its alias frequency: on snapshots this is the period
    of the alias (time-averaged profiles suppress it, their averaging being a low-pass filter)."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    ok = np.isfinite(x)
    t, x = t[ok], x[ok]
    if t.size < 8:
        return None
    dt = np.diff(t)
    if np.ptp(dt) > 0.01 * np.mean(dt):
        return None
    x = x - np.polyval(np.polyfit(t, x, 1), t)
    f = np.fft.rfftfreq(t.size, float(np.mean(dt)))
    p = np.abs(np.fft.rfft(x)) ** 2
    k = int(np.argmax(p[1:])) + 1
    if k <= 1 or f[k] > 0.9 * f[-1] or p[k] < 10.0 * np.median(p[1:]):
        return None
    return float(1.0 / f[k])


def whole_periods_window(t_start: float, t_end: float, period: float | None) -> tuple:
    """The window ending at t_end holding the largest whole number of periods within [t_start, t_end] (the
    whole window when the period is None or longer than it); (t0, t_end, n_periods or None)."""
    span = t_end - t_start
    if period is None or not period > 0 or period > span:
        return float(t_start), float(t_end), None
    n = int(math.floor(span / period + 1e-9))
    return float(t_end - n * period), float(t_end), n


# ----------------------------------------------------------------------------- summaries


def _phase_end(profiles) -> float:
    """End [s] of the first constant-slope phase of a record (the last profile at the first profile's slope)."""
    s0 = profiles[0].slope
    end = profiles[0].time
    for p in profiles:
        if abs(p.slope - s0) > 1e-9:
            break
        end = p.time
    return end


def mean_velocity(profiles) -> np.ndarray:
    """Mass-weighted mean velocity of each profile [m/s] (sum m v / sum m over the bins below the surface)."""
    out = []
    for p in profiles:
        ok = np.isfinite(p.velocity) & np.isfinite(p.mass) & (p.mass > 0)
        out.append(float(np.sum(p.mass[ok] * p.velocity[ok]) / np.sum(p.mass[ok])) if ok.any() else np.nan)
    return np.array(out)


def _safe(fn, *a, **k):
    try:
        return fn(*a, **k), None
    except (ValueError, RuntimeError, np.linalg.LinAlgError) as e:
        return None, str(e)


STEADY_RISE = 0.02  # a steady window: the mean velocity changes by less than 2 % over it
# The mu(I) fits of a transient start at MU_T_MIN T1: the first instants after release (the layer at rest at the
# switch, stresses not yet relaxed to the rheology) bias beta by 15-20 % on the paper's scene at quartz stiffness
# (docs/results/t1_study.md). Used here, by warpgran.viz.figures and by the studies (t1_analysis, speed_accuracy).
MU_T_MIN = 0.1


def velocity_rise(t, v, t0: float, t1: float) -> float | None:
    """Relative change of v over t0 <= t <= t1, from a straight-line fit: slope (t1 - t0) / mean(v) (None with
    fewer than 3 finite points or a zero mean). A steady window has |rise| < :data:`STEADY_RISE`."""
    t, v = np.asarray(t, float), np.asarray(v, float)
    tol = 1e-9 * max(1.0, abs(t0), abs(t1))
    sel = (t >= t0 - tol) & (t <= t1 + tol) & np.isfinite(v)
    if sel.sum() < 3 or not t1 > t0 or np.mean(v[sel]) == 0:
        return None
    return float(np.polyfit(t[sel], v[sel], 1)[0] * (t1 - t0) / np.mean(v[sel]))


def summarize_run(profiles, *, times=None, mean_velocity_series=None, g: float = 9.81, label: str = "",
                  steady_fraction: float = 0.25, t1_start_fraction: float = 0.25, mu_t_min_fraction: float = MU_T_MIN,
                  mu_t_max_t1: float = 4.0, exclude_top: float | None = None, t_switch: float | None = None) -> dict:
    """JSON-able summary of one run accelerating from rest at the slope of its first profile (the first
    constant-slope phase of the record is used; a later phase, e.g. the deceleration of paper_fig2, is ignored).

    * ``t1``: :func:`fit_t1_two_pass` of v(t) (``times``, ``mean_velocity_series`` [s, m/s], e.g. the device's
      depth-averaged velocity; default the mass-weighted mean of the profiles), v_inf free, window
      [t1_start_fraction T1, end of phase]; ``t1_per_depth``: the same window per bulk depth bin.
    * ``mu_of_I``: per_depth, depth_averaged, pooled (instants mu_t_min_fraction T1 <= t <= min(end,
      mu_t_max_t1 T1); depths 2 d to h - 3 d), and ``beta_from_t1`` (Eq. 13 with H of the Bagnold fit).
    * ``steady``: the time average over the last ``steady_fraction`` of the phase, trimmed to whole breathing
      periods of the depth-averaged N when the profile sampling resolves them (:func:`breathing_period`; else
      the whole window, each profile then being its own time average): I_inf and s (bulk means, +/- std over
      depth), v_surface, N / weight above (bulk N over rho g cos(theta) int s dy'), mu_inf = sum tau / sum N;
      ``v_rise``, the relative change of the mean velocity over the window (straight-line fit), and
      ``reached``, |v_rise| < :data:`STEADY_RISE`: a window that is not steady is said so in ``notes`` and in
      :func:`paper_table`, where its I_inf is a lower bound of the steady one.
    * ``bagnold``: :func:`bagnold_fit` of that steady profile (alpha, H, rms_dev, I(depth)).
    * ``deceleration`` (with ``t_switch`` [s], the time the slope was lowered, and profiles after it):
      :func:`deceleration_summary` with this run's T1 and the depth-averaged mu(I) fit's tan theta_r.
    """
    profiles = list(profiles)
    if len(profiles) < 5:
        raise ValueError(f"summarize_run: {len(profiles)} profiles; need at least 5")
    p0 = profiles[0]
    d, rho, theta = p0.d, p0.rho, float(p0.slope)
    t_end = _phase_end(profiles)
    acc = [p for p in profiles if p.time <= t_end]
    tp = np.array([p.time for p in acc])
    if times is None:
        ts, vs = tp, mean_velocity(acc)
    else:
        ts, vs = np.asarray(times, float), np.asarray(mean_velocity_series, float)
        keep = ts <= t_end
        ts, vs = ts[keep], vs[keep]
    notes = []
    n_samples = [int(getattr(p, "n_samples", 1)) for p in acc]
    out = {"format": SUMMARY_FORMAT, "label": label, "theta": theta, "d": d, "rho": rho, "g": g,
           "n_profiles": len(acc), "t_end": float(t_end),
           "sampling": {"interval": float(np.median(np.diff(tp))) if tp.size > 1 else float("nan"),
                        "n_samples": int(np.median(n_samples)),
                        "sample_every": int(np.median([getattr(p, "sample_every", 0) for p in acc]))}}
    # T1 of the mean velocity
    t1, err = _safe(fit_t1_two_pass, ts, vs, t_end=t_end, start_fraction=t1_start_fraction)
    if err:
        notes.append(f"T1 fit failed: {err}")
    out["t1"] = t1
    # steady window, breathing periods
    t_st0 = t_end - steady_fraction * (t_end - tp[0])
    win = [p for p in acc if p.time >= t_st0]
    Nt = np.array([np.nanmean(p.normal_stress[bulk_mask(p.depth, p.thickness, d)]) for p in win])
    period = breathing_period([p.time for p in win], Nt)
    w0, w1, n_per = whole_periods_window(win[0].time, win[-1].time, period)
    win = [p for p in win if p.time >= w0 - 1e-9 * max(1.0, abs(w0))]
    st = pf.average(win)
    h = st.thickness
    bulk = bulk_mask(st.depth, h, d)
    wa = pf.weight_above(st.depth, st.solid_fraction, rho=rho, g=g, theta_deg=theta)
    steady = {"window": [float(w0), float(w1)], "n_profiles": len(win), "breathing_period": period,
              "n_periods": n_per, "breathing_resolved": period is not None,
              "I_inf": float(np.nanmean(st.inertial_number[bulk])),
              "I_inf_spread": _spread(st.inertial_number[bulk]),
              "s": float(np.nanmean(st.solid_fraction[bulk])),
              "s_spread": _spread(st.solid_fraction[bulk]),
              "v_surface": surface_velocity(st.depth, st.velocity), "thickness": float(h),
              "N_over_weight": float(np.nanmean(st.normal_stress[bulk]) / np.nanmean(wa[bulk])),
              "mu_inf": float(np.nansum(st.shear_stress[bulk]) / np.nansum(st.normal_stress[bulk])),
              "N_std_over_mean": float(np.nanstd(Nt, ddof=1) / np.nanmean(Nt)) if len(Nt) > 1 else float("nan")}
    # is the window steady? the rise of the mean velocity over it
    rise = velocity_rise(ts, vs, w0, w1)
    if rise is not None:
        steady["v_rise"] = rise
        steady["reached"] = bool(abs(rise) < STEADY_RISE)
        if not steady["reached"]:
            notes.append(f"steady window {w0:.4g}-{w1:.4g} s not steady: the mean velocity changes by "
                         f"{100 * steady['v_rise']:+.1f} % over it (|rise| >= {100 * STEADY_RISE:g} %)")
    if period is None:
        steady["breathing_note"] = ("breathing not resolved by the profile sampling: the whole window is used; "
                                    f"each profile averages {out['sampling']['n_samples']} samples")
    out["steady"] = steady
    bag, err = _safe(bagnold_fit, st.depth, st.velocity, thickness=h, d=d, exclude_top=exclude_top,
                     inertial_number=st.inertial_number)
    if err:
        notes.append(f"Bagnold fit failed: {err}")
    out["bagnold"] = bag
    # T1 per depth
    if t1 is not None:  # (no per-depth fit converging, e.g. a record too short: the median is NaN, no warning)
        cols = bulk_mask(p0.depth, p0.thickness, d)
        V = stack(acc, "velocity")[:, cols]
        from .theory import fit_exponential_t1_per_depth

        per = fit_exponential_t1_per_depth(tp, V, None, t_min=t1["t_min"], t_max=t_end)
        out["t1_per_depth"] = {"depth": p0.depth[cols].tolist(), "t1": per["t1"].tolist(),
                               "t1_err": per["t1_err"].tolist(),
                               "median": float(np.nanmedian(per["t1"])) if np.isfinite(per["t1"]).any()
                               else float("nan"),
                               "spread": float(np.nanstd(per["t1"], ddof=1)) if np.isfinite(per["t1"]).sum() > 1
                               else float("nan"), "t_min": t1["t_min"], "t_max": float(t_end)}
    # mu(I) estimators
    T1v = t1["t1"] if t1 is not None else float("nan")
    tmin = mu_t_min_fraction * T1v if math.isfinite(T1v) else -math.inf
    tmax = min(t_end, mu_t_max_t1 * T1v) if math.isfinite(T1v) else t_end
    mus = {}
    for mode in ("per_depth", "depth_averaged", "pooled"):
        f, err = _safe(fit_mu_of_I_profiles, acc, mode=mode, t_min=tmin, t_max=tmax, I_min=1e-4)
        mus[mode] = f.as_dict() if f is not None else None
        if err:
            notes.append(f"mu(I) {mode}: {err}")
    if t1 is not None and bag is not None:
        b, err = _safe(beta_from_t1, t1["t1"], h=bag["H"], d=d, theta=theta, s=steady["s"], g=g,
                       t1_err=t1["t1_err"], h_err=bag["H_err"])
        mus["beta_from_t1"] = b
        if err:
            notes.append(f"beta from T1: {err}")
    out["mu_of_I"] = mus
    if t_switch is not None and any(p.sample_time > t_switch for p in profiles):
        tr = (mus.get("depth_averaged") or {}).get("tan_theta_r")
        dec, err = _safe(deceleration_summary, profiles, t_switch=t_switch, t1=T1v, tan_theta_r=tr,
                         times=times, mean_velocity_series=mean_velocity_series, g=g)
        out["deceleration"] = dec
        if err:
            notes.append(f"deceleration: {err}")
    out["notes"] = notes
    return out


V_STOP_FLOOR = 0.01  # [sqrt(g d)]: below this mean speed a layer counts as at rest (default_v_stop's floor)
DECEL_V_STOP = 0.05  # a depth has stopped below 5 % of the surface velocity at the start of the deceleration


def default_v_stop(depth, velocity, *, d: float, g: float = 9.81) -> float:
    """Stop threshold [m/s]: ``DECEL_V_STOP`` (5 %) of the surface velocity of the profile (depth, velocity) at the
    start of a deceleration, at least ``V_STOP_FLOOR`` sqrt(g d). Softened grains ring elastically when the flow
    locks (velocity amplitude ~ (tau h / G) (c_s / h), ~0.1 m/s for E = 1e7 Pa, h = 12 d): a lower threshold
    times the ringing, not the stop."""
    return max(V_STOP_FLOOR * math.sqrt(g * d), DECEL_V_STOP * abs(surface_velocity(depth, velocity)))


def stop_times(profiles, v_stop: float) -> np.ndarray:
    """Per depth bin, the first time [s] after which |v| < ``v_stop`` [m/s] for the rest of the record (NaN: never
    stops, or no grains there). Times are the profiles' sample-mean times (``Profile.sample_time``: a time-averaged
    profile dates from the middle of its interval), so the resolution is one profile interval."""
    t = np.array([p.sample_time for p in profiles])
    v = np.stack([p.velocity for p in profiles])  # (T, B)
    moving = ~(np.abs(v) < v_stop)  # NaN counts as not stopped
    out = np.full(v.shape[1], np.nan)
    for b in range(v.shape[1]):
        if not np.isfinite(v[:, b]).any():
            continue
        idx = np.nonzero(moving[:, b])[0]
        if len(idx) == 0:
            out[b] = t[0]
        elif idx[-1] < len(t) - 1:
            out[b] = t[idx[-1] + 1]
    return out


def _crossing_time(t, v, level: float, *, rising: bool = False, for_good: bool = False) -> float:
    """Time [s] at which the series v(t) falls to ``level`` (``rising``: rises above it), linearly interpolated
    between the samples around it: the first such crossing, or with ``for_good`` the last one, after which it stays
    past the level to the end of the record. NaN if it never crosses (for good); t[0] if it is past the level from
    the start."""
    t, v = np.asarray(t, float), np.asarray(v, float)
    past = v > level if rising else v <= level
    if for_good:
        if past.size == 0 or not past[-1]:
            return float("nan")
        before = np.nonzero(~past)[0]
        k = int(before[-1]) + 1 if before.size else 0
    else:
        hits = np.nonzero(past)[0]
        if hits.size == 0:
            return float("nan")
        k = int(hits[0])
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (t[k] - t[k - 1]) * (v[k - 1] - level) / (v[k - 1] - v[k]))


def deceleration_summary(profiles, *, t_switch: float, t1: float, tan_theta_r: float | None = None, times=None,
                         mean_velocity_series=None, g: float = 9.81, min_points: int = 3) -> dict:
    """The deceleration after the slope is lowered below theta_r at ``t_switch`` [s] (paper Sec. IV.C, Figs. 4b
    and 5b), from the profiles after it (dated at their sample-mean times: a profile whose averaging interval
    straddles the switch is neither the flow at the switch nor the deceleration, and is left out) and the mean
    velocity series (``times``, ``mean_velocity_series``; default the profiles' mass-weighted mean):

    * ``v0_mean`` [m/s], ``v0_surface`` [m/s]: the flow at the switch (the last sample / the last profile dated
      at or before it); ``t_stop_mean`` [s after the switch]: when the mean velocity falls to 1 % of v0_mean
      (linear between samples);
    * ``stop``: per depth bin, the stop time [s after the switch] (:func:`stop_times`, |v| below
      :func:`default_v_stop` of the profile at the switch for the rest of the record: a profile's time) and
      ``t_stop_interpolated`` (where the bin's v first falls to it, linear between its samples), the surface bin's
      of each, and the rank correlation of depth and stop time (``rank_corr``, of the interpolated times: -1 when
      the deeper bins stop first, "from the bottom upward", Sec. V (iv); ``rank_corr_profiles`` of the profile
      times, whose one-interval resolution ties neighbouring bins);
    * ``first_order``: Eq. 11b to first order, v(y, t) ~ v0(y) exp(-t/T1) - g cos(theta) (tan theta_r - tan theta)
      t (Sec. V): per depth bin still moving at ``min_points`` profiles or more, the deceleration a(y) [m/s^2]
      of a straight line through those profiles (and v0) and the tan theta_r it implies, tan theta +
      (a(y) - v0(y) / T1) / (g cos theta), with T1 [s] the acceleration's (``t1``); ``tan_theta_r``: their median
      over the bins fitted, and ``tan_theta_r_spread`` their standard deviation. This is an estimator of the
      rheology's yield value that does not go through mu(I) (mu = tau / N), the tilt or T1's beta;
    * ``predicted_t_stop`` [s after the switch]: per depth, the first-order time at which v falls to the stop
      threshold, v0(y) exp(-t/T1) - g cos(theta)(tan theta_r - tan theta) t = v_stop, with ``tan_theta_r`` given (e.g. the mu(I) fit's) or, if None, the
      first-order estimate above; ``stop_over_predicted``: the median ratio of measured (``t_stop_interpolated``:
      where the bin's v first falls to the threshold, linear between its samples) to predicted stop times over the
      bins that stopped.
    Raises ValueError when fewer than 2 profiles follow the switch or none precedes it."""
    profiles = list(profiles)
    tol = 1e-6 * max(1.0, abs(t_switch))
    before = [p for p in profiles if p.sample_time <= t_switch + tol]
    # a profile's samples span [2 sample_time - time, time]: the deceleration's profiles are sampled wholly after
    # the switch
    after = [p for p in profiles if 2.0 * p.sample_time - p.time >= t_switch - tol and p.sample_time > t_switch + tol]
    if not before or len(after) < 2:
        raise ValueError(f"deceleration_summary: {len(before)} profiles dated before the switch at {t_switch:g} s and "
                         f"{len(after)} sampled wholly after it; need at least 1 and 2")
    p0 = before[-1]
    d, theta = p0.d, float(after[0].slope)
    th = math.radians(theta)
    ca = math.cos(th)
    if times is None:
        ts = np.array([p.sample_time for p in profiles])
        vs = mean_velocity(profiles)
    else:
        ts, vs = np.asarray(times, float), np.asarray(mean_velocity_series, float)
    at_switch = np.nonzero(ts <= t_switch + tol)[0]
    if at_switch.size == 0:
        raise ValueError(f"deceleration_summary: no mean-velocity sample at or before the switch at {t_switch:g} s")
    k0 = int(at_switch[-1])
    v0_mean = float(vs[k0])
    t_stop_mean = _crossing_time(ts[k0:], vs[k0:], 0.01 * v0_mean) - t_switch
    depth, v0 = p0.depth, np.asarray(p0.velocity, float)
    v_stop = default_v_stop(depth, v0, d=d, g=g)
    ts_depth = stop_times([p0, *after], v_stop) - t_switch
    ts_depth[ts_depth <= 0.0] = np.nan  # at rest already at the switch (the base, the bins above the surface)
    inside = (depth > 0) & (depth < p0.thickness - 0.5 * d)
    ok = inside & np.isfinite(ts_depth)

    def rank_corr(times):  # Spearman's: -1 when the deeper bins stop first
        sel = ok & np.isfinite(times)
        if sel.sum() <= 2:
            return float("nan")
        return float(np.corrcoef(np.argsort(np.argsort(depth[sel])), np.argsort(np.argsort(times[sel])))[0, 1])
    ta = np.array([p.sample_time for p in after]) - t_switch
    V = np.stack([p.velocity for p in after])  # (T, B)
    a = np.full(depth.size, np.nan)
    tan_r = np.full(depth.size, np.nan)
    for b in np.nonzero(inside)[0]:
        mv = np.abs(V[:, b]) >= v_stop
        n = int(np.argmin(mv)) if not mv.all() else mv.size  # the profiles before this bin first stops
        if n < min_points or not np.isfinite(v0[b]):
            continue
        x = np.concatenate([[0.0], ta[:n]])
        y = np.concatenate([[v0[b]], V[:n, b]])
        slope = np.polyfit(x, y, 1)[0]
        a[b] = -slope
        tan_r[b] = math.tan(th) + (a[b] - v0[b] / t1) / (g * ca)
    fitted = np.isfinite(tan_r)
    tr_fo = float(np.median(tan_r[fitted])) if fitted.any() else float("nan")
    tr_use = tr_fo if tan_theta_r is None else float(tan_theta_r)
    decel = g * ca * (tr_use - math.tan(th))
    pred = np.full(depth.size, np.nan)
    if decel > 0 and math.isfinite(t1) and t1 > 0:
        from scipy.optimize import brentq

        for b in np.nonzero(inside & (v0 > v_stop))[0]:  # when v falls to the threshold the measurement uses
            f = lambda t, vb=v0[b]: vb * math.exp(-t / t1) - decel * t - v_stop  # noqa: E731
            pred[b] = brentq(f, 0.0, v0[b] / decel + 1e-12)
    # the stop per depth between samples: where the bin's v (v0 at the switch, then the profiles) first falls to
    # v_stop, linearly interpolated (stop_times gives the first profile below it: up to one interval late)
    t_cross = np.full(depth.size, np.nan)
    for b in np.nonzero(ok)[0]:
        t_cross[b] = _crossing_time(np.concatenate([[0.0], ta]), np.concatenate([[v0[b]], V[:, b]]), v_stop)
    both = ok & np.isfinite(pred) & (pred > 0) & np.isfinite(t_cross)
    rank, rank_profiles = rank_corr(t_cross), rank_corr(ts_depth)
    return {"t_switch": float(t_switch), "theta": theta, "t1": float(t1), "v_stop": float(v_stop),
            "v0_mean": v0_mean, "v0_surface": surface_velocity(depth, v0),
            "t_stop_mean": t_stop_mean,
            "stop": {"depth": depth[inside].tolist(), "t_stop": ts_depth[inside].tolist(),
                     "t_stop_interpolated": t_cross[inside].tolist(),
                     "t_stop_surface_interpolated": float(t_cross[int(np.argmax(depth > 0))]),
                     "t_stop_surface": float(ts_depth[int(np.argmax(depth > 0))]), "rank_corr": rank,
                     "rank_corr_profiles": rank_profiles,
                     "resolution": float(np.median(np.diff(ta))) if ta.size > 1 else float("nan")},
            "first_order": {"depth": depth[fitted].tolist(), "deceleration": a[fitted].tolist(),
                            "tan_theta_r_per_depth": tan_r[fitted].tolist(), "tan_theta_r": tr_fo,
                            "tan_theta_r_spread": float(np.std(tan_r[fitted], ddof=1)) if fitted.sum() > 1
                            else float("nan"), "n_depths": int(fitted.sum()), "min_points": int(min_points)},
            "predicted_t_stop": {"tan_theta_r": tr_use, "depth": depth[inside].tolist(),
                                 "t_stop": pred[inside].tolist(),
                                 "stop_over_predicted": float(np.median(t_cross[both] / pred[both]))
                                 if both.any() else float("nan")}}


V_FLOW = 0.1  # [sqrt(g d)]: a layer flows above this mean speed (the tilt protocol's threshold, chute.angle_of_repose)


def bagnold_mean_velocity(inertial_number, *, h: float, d: float, s: float, g: float = 9.81,
                          theta=0.0):
    """Depth-averaged velocity [m/s] of the steady flow of uniform inertial number I (the first term of Eq. 11a,
    v = 2/3 b* (h^1.5 - y^1.5), with b* of Eq. 12 written as I sqrt(s g cos theta) / d): (2/5) I sqrt(s g cos
    theta) h^1.5 / d. ``h`` thickness [m], ``d`` grain diameter [m], ``s`` solid fraction, ``theta`` [deg]."""
    c = np.cos(np.radians(np.asarray(theta, float)))
    return 0.4 * np.asarray(inertial_number, float) * np.sqrt(s * g * c) * h**1.5 / d


TILT_INERTIAL_LEVELS = (1e-3, 1e-2)  # the tilt's second set of thresholds: v-bar of a Bagnold flow at these I


def tilt_summary(times, mean_velocity_series, slopes, *, d: float, g: float = 9.81, t_ramp: float = 0.0,
                 h: float | None = None, s: float | None = None, inertial_levels=TILT_INERTIAL_LEVELS) -> dict:
    """The tilt protocol run as a fixed ramp of the slope (``gravity.schedule = "ramp"`` from ``t_ramp`` [s]), from
    the mean velocity v(t) [m/s] and the slope theta(t) [deg] at the same times [s]:

    * raised (the slopes rise after ``t_ramp``): ``theta_start`` [deg], the slope at which v rises through
      ``V_FLOW`` sqrt(g d) for the last time (above it for the rest of the record): the static angle of repose
      theta_sr;
    * lowered: ``theta_stop`` [deg], the slope at which v falls through ``V_STOP_FLOOR`` sqrt(g d) for the last time
      after ``t_ramp``: the dynamic angle theta_r;
    the crossing time linear between the samples, the slope there linear between theirs. None where the record
    never crosses for good (the layer never flowed, or never stopped: ``reached`` False). ``rate`` [deg/s]: the
    ramp's. Both angles lag the material's by about the rate times the flow's response time (T1 near theta_r, the
    stopping time near theta_sr): compare rates, or extrapolate to rate 0.

    A crossing within the first sample interval of the ramp (``at_start``: a layer that flows, or stops, as soon as
    the ramp begins) does not locate the angle: the ramp began past it. Then ``theta_start`` / ``theta_stop`` is
    None and ``theta_bound`` is the ramp's first slope, an upper bound of theta_sr (raised) or a lower bound of
    theta_r (lowered); start the ramp further from the angle.

    The threshold 0.1 sqrt(g d) is ``chute.angle_of_repose``'s, set for layers of ~12 d; in a thick layer it is a
    very slow flow (I ~ 3e-4 at h = 96 d, where mu exceeds tan theta_r by ~4e-4). With the thickness ``h`` [m] and
    solid fraction ``s`` given, ``by_inertial_number`` also gives, per level I of ``inertial_levels``, the slope at
    which v crosses (for good) the mean velocity of a Bagnold flow of that I at the current slope
    (:func:`bagnold_mean_velocity`): {"I": {"theta", "t_cross", "at_start"}}."""
    t, v, th = (np.asarray(x, float) for x in (times, mean_velocity_series, slopes))
    on = t >= t_ramp - 1e-9
    t, v, th = t[on], v[on], th[on]
    if t.size < 3:
        raise ValueError(f"tilt_summary: {t.size} samples on the ramp; need at least 3")
    rising = th[-1] > th[0]
    dth, dt = np.abs(np.diff(th)), np.diff(t)
    moving = (dth > 1e-12) & (dt > 0)  # the ramp's own rate (the slope holds at its end value after the ramp)
    rate = float(np.median(dth[moving] / dt[moving])) if moving.any() else float("nan")
    level = (V_FLOW if rising else V_STOP_FLOOR) * math.sqrt(g * d)
    # crossed for good, not already past the level when the ramp starts
    tc = _crossing_time(t, v if rising else np.abs(v), level, rising=rising, for_good=True)
    reached = bool(np.isfinite(tc) and tc > t[0])
    at_start = bool(reached and tc <= t[1])
    out = {"direction": "up" if rising else "down", "rate": rate, "threshold": float(level),
           "estimator": ("slope where the mean velocity rises above 0.1 sqrt(g d) for good" if rising else
                         "slope where the mean velocity falls below 0.01 sqrt(g d) for good"),
           "reached": reached, "at_start": at_start}
    if reached:
        out["t_cross"] = tc
    out["theta_start" if rising else "theta_stop"] = float(np.interp(tc, t, th)) if reached and not at_start else None
    if at_start:
        out["theta_bound"] = float(th[0])
    if h is not None and s is not None:
        out["h"], out["s"], out["by_inertial_number"] = float(h), float(s), {}
        for level_i in inertial_levels:
            ratio = (v if rising else np.abs(v)) / bagnold_mean_velocity(level_i, h=h, d=d, s=s, g=g, theta=th)
            tci = _crossing_time(t, ratio, 1.0, rising=rising, for_good=True)
            ok = bool(np.isfinite(tci) and tci > t[0])
            first = bool(ok and tci <= t[1])
            out["by_inertial_number"][f"{level_i:g}"] = {
                "theta": float(np.interp(tci, t, th)) if ok and not first else None,
                "t_cross": tci if ok else None, "at_start": first}
    return out


def repose_from_tilts(summaries) -> dict:
    """``paper_table``'s repose entry from :func:`tilt_summary` results (each with ``rate``): per direction the
    angle at every rate, and ``theta_static`` / ``theta_dynamic`` at the slowest rate run (the least lag)."""
    out = {"theta_static": None, "theta_dynamic": None, "by_rate": {"up": {}, "down": {}}}
    for key, direction, angle in (("theta_static", "up", "theta_start"), ("theta_dynamic", "down", "theta_stop")):
        runs = sorted((s for s in summaries if s.get("direction") == direction), key=lambda s: s["rate"])
        for s in runs:
            out["by_rate"][direction][f"{s['rate']:g}"] = s.get(angle)
        done = [s for s in runs if s.get(angle) is not None]
        if done:
            out[key] = done[0][angle]
            out[key + "_rate"] = done[0]["rate"]
        bounds = [s["theta_bound"] for s in runs if s.get("at_start")]
        if bounds and not done:  # every run crossed as its ramp began: the angle is past the ramp's first slope
            out[key + "_bound"] = min(bounds) if direction == "up" else max(bounds)
    return out


def steady_estimator(summaries) -> dict | None:
    """Mode "steady" over the summaries of steady runs at several slopes: (theta, steady I_inf) of each."""
    pts = [(s["theta"], s["steady"]["I_inf"]) for s in summaries if s.get("steady")]
    if len({p[0] for p in pts}) < 2:
        return None
    f = fit_mu_of_I_steady([p[0] for p in pts], [p[1] for p in pts])
    out = f.as_dict()
    out["slopes"] = [p[0] for p in pts]
    out["I_inf"] = [p[1] for p in pts]
    out["not_steady"] = [s["theta"] for s in summaries if s.get("steady") and s["steady"].get("reached") is False]
    return out


def _combine(values):
    """Mean/std/n over seeds of one leaf: numbers -> dict; equal-length numeric lists -> element-wise."""
    if all(isinstance(v, bool) for v in values) or any(v is None for v in values):
        return values[0] if len(set(map(repr, values))) == 1 else values
    if all(isinstance(v, (int, float)) for v in values):
        a = np.array(values, float)
        return {"mean": float(np.nanmean(a)), "std": float(np.nanstd(a, ddof=1)) if len(a) > 1 else float("nan"),
                "n": int(np.isfinite(a).sum()), "values": [float(x) for x in a]}
    if all(isinstance(v, list) for v in values) and len({len(v) for v in values}) == 1 and all(
            all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v) for v in values):
        a = np.array(values, float)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return {"mean": np.nanmean(a, 0).tolist(), "std": np.nanstd(a, 0, ddof=1).tolist(), "n": len(values)}
    return values[0] if len(set(map(repr, values))) == 1 else values


def combine_seeds(summaries) -> dict:
    """Mean +/- standard deviation over seeds of every number of :func:`summarize_run` summaries (same
    structure; each numeric leaf becomes {"mean", "std", "n", "values"}); ``n_seeds``."""
    summaries = list(summaries)
    if not summaries:
        raise ValueError("combine_seeds: no summary")

    def walk(items):
        if all(isinstance(x, dict) for x in items):
            keys = [k for k in items[0] if all(k in x for x in items)]
            return {k: walk([x[k] for x in items]) for k in keys}
        return _combine(items)

    out = walk(summaries)
    out["n_seeds"] = len(summaries)
    out["combined"] = True
    return out


def write_summary(path, summary: dict) -> Path:
    """Write a summary (or combined summary) as indented JSON, NaN written as null, atomically
    (:func:`warpgran.paths.write_json`: a reader never sees half a file)."""
    from .paths import write_json

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, summary)
    return path


# What :func:`compare_seed_sets` compares by default: the numbers users publish, each by its key path in a
# :func:`combine_seeds` summary, with the estimator named.
COMPARE_KEYS = (
    (("t1", "t1"), "T1 [s], v(t) fit with v_inf free"),
    (("t1", "v_inf"), "v_inf [m/s] of that fit"),
    (("steady", "I_inf"), "I_inf, steady window, depth-averaged"),
    (("steady", "s"), "s = v_mean / v_surface, steady window"),
    (("steady", "v_surface"), "v_surface [m/s], steady window"),
    (("mu_of_I", "per_depth", "tan_theta_r"), "tan theta_r, mu(I) fit per depth (Fig. 3b)"),
    (("mu_of_I", "per_depth", "beta"), "beta, mu(I) fit per depth (Fig. 3b)"),
    (("mu_of_I", "depth_averaged", "tan_theta_r"), "tan theta_r, mu(I) fit of depth averages"),
    (("mu_of_I", "depth_averaged", "beta"), "beta, mu(I) fit of depth averages"),
    (("mu_of_I", "beta_from_t1", "beta"), "beta implied by T1 through Eq. 13"),
    (("deceleration", "first_order", "tan_theta_r"), "tan theta_r, deceleration to first order (Eq. 11b)"),
    (("deceleration", "stop", "t_stop_surface_interpolated"), "surface stop time [s] after the switch"),
)


def compare_seed_sets(a: dict, b: dict, *, keys=COMPARE_KEYS) -> list[dict]:
    """The difference of two sets of seeds (``a`` - ``b``, both :func:`combine_seeds` summaries, e.g. float64
    against mixed precision) for each ``keys`` entry present in both: means, standard deviations over seeds, the
    difference of the means, its standard error sqrt(s_a^2/n_a + s_b^2/n_b) (Welch: the two sets' layers were
    sedimented apart, so their seeds are not paired), the difference in those standard errors (``z``) and relative
    to |b|. A key missing from either set is left out; ``z`` is NaN where both spreads are zero."""
    rows = []
    for path, what in keys:
        ea, eb = _get(a, *path), _get(b, *path)
        if not all(isinstance(e, dict) and isinstance(e.get("mean"), (int, float)) for e in (ea, eb)):
            continue
        ma, mb = float(ea["mean"]), float(eb["mean"])
        sa, sb = (float(e["std"]) if e.get("std") is not None else float("nan") for e in (ea, eb))
        na, nb = int(ea.get("n", 1)), int(eb.get("n", 1))
        se = math.sqrt(sa * sa / na + sb * sb / nb) if na and nb else float("nan")
        diff = ma - mb
        rows.append({"key": ".".join(path), "what": what, "a": ma, "a_std": sa, "n_a": na, "b": mb, "b_std": sb,
                     "n_b": nb, "diff": diff, "diff_se": se,
                     "z": diff / se if se > 0 else float("nan"),
                     "rel": diff / abs(mb) if mb else float("nan")})
    return rows


def compare_table(rows: list[dict], *, names=("a", "b")) -> str:
    """Markdown table of :func:`compare_seed_sets` rows (mean +/- std over seeds, the difference +/- its standard
    error, z and the relative difference)."""
    na, nb = names
    out = [f"| quantity | {na} | {nb} | {na} - {nb} | z | relative |", "|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['what']} | {r['a']:.4g} +/- {r['a_std']:.2g} ({r['n_a']}) | {r['b']:.4g} +/- "
                   f"{r['b_std']:.2g} ({r['n_b']}) | {r['diff']:+.3g} +/- {r['diff_se']:.2g} | {r['z']:+.1f} | "
                   f"{100 * r['rel']:+.2f} % |")
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------------------- the paper's table


def _get(summary, *keys):
    x = summary
    for k in keys:
        if not isinstance(x, dict) or x.get(k) is None:
            return None
        x = x[k]
    return x


def _value(summary, keys, spread_key=None, spread_label=""):
    """(value, spread, how the spread is taken) of a summary leaf; combined summaries: std over seeds."""
    x = _get(summary, *keys)
    if x is None:
        return None, None, ""
    if isinstance(x, dict) and "mean" in x:
        return x["mean"], x["std"], f"std over {x['n']} seeds"
    sp = _get(summary, *keys[:-1], spread_key) if spread_key else None
    if isinstance(sp, dict):
        sp = sp.get("mean")
    return x, sp, spread_label if sp is not None else ""


def _fmt(v, e=None, digits=3):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "not measured"
    s = f"{v:.{digits}g}"
    if e is not None and isinstance(e, (int, float)) and math.isfinite(e):
        s += f" +/- {e:.2g}"
    return s


def paper_table(summary: dict, *, steady: dict | None = None, repose: dict | None = None) -> str:
    """Markdown table of every paper number (:data:`PAPER`) against the measured one, with the estimator and its
    spread. ``summary``: :func:`summarize_run` or :func:`combine_seeds`; ``steady``: :func:`steady_estimator`;
    ``repose``: {"theta_static", "theta_dynamic"} [deg] of the tilt protocol (``chute.angle_of_repose``) or
    their combined form."""
    rows = []
    paper_est = {"per_depth": " (the paper's Fig. 3b estimator)"}

    def add(name, key, value, spread, how, estimator):
        pv, pe, where = PAPER[key] if key in PAPER else (None, None, "")
        paper = "-" if pv is None else (f"{pv:g}" + (f" +/- {pe:g}" if pe is not None else "")
                                         + (f" ({where})" if where else ""))
        delta = ""
        if pv is not None and value is not None and math.isfinite(value):
            delta = f"{value - pv:+.3g}"
            if pe is not None:
                delta += f" ({(value - pv) / pe:+.1f} paper sigma)"
        rows.append(f"| {name} | {paper} | {_fmt(value, spread)} | {delta} | {estimator} | {how} |")

    for mode in ("per_depth", "depth_averaged", "pooled"):
        how_self = "std over depths" if mode == "per_depth" else "standard error from the residuals"
        v, e, how = _value(summary, ("mu_of_I", mode, "tan_theta_r"), "tan_theta_r_err", how_self)
        add("tan theta_r", "tan_theta_r", v, e, how, f"mu(I) fit, {mode}{paper_est.get(mode, '')}")
    steady_note = ""
    if steady is not None and steady.get("not_steady"):
        steady_note = ("; NOT STEADY at " + ", ".join(f"{t:g}" for t in steady["not_steady"])
                       + " deg: those I_inf are lower bounds")
    if steady is not None:
        add("tan theta_r", "tan_theta_r", steady.get("tan_theta_r"), steady.get("tan_theta_r_err"),
            "standard error from the residuals",
            f"mu(I) fit, steady ({len(steady.get('slopes', []))} slopes){steady_note}")
    for mode in ("per_depth", "depth_averaged", "pooled"):
        how_self = "std over depths" if mode == "per_depth" else "standard error from the residuals"
        v, e, how = _value(summary, ("mu_of_I", mode, "beta"), "beta_err", how_self)
        add("beta", "beta", v, e, how, f"mu(I) fit, {mode}{paper_est.get(mode, '')}")
    if steady is not None:
        add("beta", "beta", steady.get("beta"), steady.get("beta_err"), "standard error from the residuals",
            f"mu(I) fit, steady ({len(steady.get('slopes', []))} slopes){steady_note}")
    v, e, how = _value(summary, ("mu_of_I", "beta_from_t1", "beta"), "beta_err", "from the errors of T1 and H")
    add("beta", "beta", v, e, how, "Eq. 13 inverted: measured T1, fitted no-slip depth H")
    rise = _get(summary, "steady", "v_rise")
    rise = rise.get("mean") if isinstance(rise, dict) else rise
    unsteady = ("" if rise is None or abs(rise) < STEADY_RISE else
                f"; NOT STEADY: the mean velocity changes by {100 * rise:+.1f} % over the window, so I_inf is "
                "a lower bound")
    v, e, how = _value(summary, ("steady", "I_inf"), "I_inf_spread", "std over depth")
    add("I_inf", "I_inf", v, e, how, "steady bulk mean of I (2 d below the surface to 2 d above the base)" + unsteady)
    v, e, how = _value(summary, ("steady", "s"), "s_spread", "std over depth")
    add("s", "s", v, e, how, "steady bulk mean solid fraction")
    v, e, how = _value(summary, ("t1", "t1"), "t1_err", "fit standard error")
    add("T1 [s]", "T1", v, e, how, "exponential fit of the mean velocity, v_inf free")
    v, e, how = _value(summary, ("t1_per_depth", "median"), "spread", "std over depths")
    add("T1 [s]", "T1", v, e, how, "exponential fit per depth bin, v_inf free (median)")
    v, e, how = _value(summary, ("deceleration", "first_order", "tan_theta_r"), "tan_theta_r_spread",
                       "std over depths")
    if v is not None:
        add("tan theta_r", "tan_theta_r", v, e, how, "deceleration at 0 deg, per depth: a(y) = -dv/dt before the "
            "bin stops, tan theta_r = (a - v0/T1)/g (Eq. 11b to first order, Sec. V), median over depths")
        v, e, how = _value(summary, ("deceleration", "t_stop_mean"))
        rows.append(f"| deceleration: mean velocity to 1 % of v0 [s] | - | {_fmt(v, e)} |  | after the switch, "
                    f"device v(t) | {how} |")
        v, e, how = _value(summary, ("deceleration", "stop", "t_stop_surface_interpolated"))
        rows.append(f"| deceleration: surface bin stops [s] | - | {_fmt(v, e)} |  | |v| < 5 % of v_surface at the "
                    f"switch, interpolated between profiles | {how} |")
        v, e, how = _value(summary, ("deceleration", "predicted_t_stop", "stop_over_predicted"))
        rows.append(f"| deceleration: stop time / first-order Eq. 11b | 1 | {_fmt(v, e)} |  | median over depths; "
                    f"tan theta_r of the depth-averaged mu(I) fit | {how} |")
        v, e, how = _value(summary, ("deceleration", "stop", "rank_corr"))
        rows.append(f"| deceleration: rank corr(depth, stop time) | -1 (Sec. V iv: from the bottom upward) | "
                    f"{_fmt(v, e)} |  | per depth bin, stop times interpolated between profiles | {how} |")
    for key, name, rk in (("theta_sr", "theta_sr [deg]", "theta_static"), ("theta_r", "theta_r [deg]",
                                                                            "theta_dynamic")):
        v, e, how = _value(repose or {}, (rk,))
        rate = (repose or {}).get(rk + "_rate")
        bound = (repose or {}).get(rk + "_bound")
        if v is None and bound is not None:  # every ramp began past the angle (tilt_summary's at_start)
            sign = "<=" if rk == "theta_static" else ">="
            pv, _, where = PAPER[key]
            rows.append(f"| {name} | {pv:g} ({where}) | {sign} {bound:.3g} |  | tilt as a fixed ramp: the layer "
                        f"crossed the threshold as the ramp began at {bound:.3g} deg, so the angle lies past the "
                        "ramp's first slope (analysis.tilt_summary at_start) |  |")
            continue
        add(name, key, v, e, how, "tilt protocol (chute.angle_of_repose)" if rate is None else
            f"tilt as a fixed ramp of the slope at {rate:g} deg/s, the slowest run (analysis.tilt_summary; "
            "lags the material's angle by about the rate times the response time)")
    v, e, how = _value(summary, ("bagnold", "alpha"), "alpha_err", "fit standard error")
    rows.append(f"| Bagnold exponent alpha | 1.5 (Eq. 11a) | {_fmt(v, e)} | "
                f"{'' if v is None else f'{v - 1.5:+.3g}'} | fit of A (H^alpha - y^alpha), H and alpha free | {how} |")
    v, e, how = _value(summary, ("bagnold", "rms_dev"))
    rows.append(f"| rms deviation from the Bagnold fit / v_surface | 0 | {_fmt(v, e)} |  | bulk: top 1 m (at most h/4) "
                f"and lowest 2 d excluded | {how} |")
    v, e, how = _value(summary, ("steady", "N_over_weight"))
    rows.append(f"| N / weight above (steady) | 1 (momentum balance) | {_fmt(v, e, 4)} | "
                f"{'' if v is None else f'{v - 1:+.3g}'} | bulk, over whole breathing periods where resolved | {how} |")
    head = ("| quantity | paper | measured | measured - paper | estimator | spread |\n"
            "|---|---|---|---|---|---|")
    return head + "\n" + "\n".join(rows) + "\n"


__all__ = ["PAPER", "MODES", "MuIFit", "line_fit", "fit_mu_of_I", "fit_mu_of_I_steady", "fit_mu_of_I_profiles",
           "stack", "beta_from_t1", "bagnold_shape", "bagnold_fit", "surface_velocity", "fit_t1", "fit_t1_two_pass",
           "breathing_period", "whole_periods_window", "mean_velocity", "summarize_run", "steady_estimator",
           "combine_seeds", "write_summary", "paper_table", "SUMMARY_FORMAT", "MU_T_MIN", "STEADY_RISE",
           "velocity_rise", "deceleration_summary", "tilt_summary", "repose_from_tilts", "bagnold_mean_velocity",
           "TILT_INERTIAL_LEVELS", "COMPARE_KEYS", "compare_seed_sets", "compare_table"]
