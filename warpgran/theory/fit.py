"""Inverse problem: measure T1 (and beta, theta_r) from velocity data v(y, t).

Two estimators:

* :func:`fit_t1` fits the full series solution Eqs. (9)-(14) (or the first-order form, Eq. 15)
  to v(y, t) with ``scipy.optimize.least_squares``.
* :func:`fit_exponential_t1` fits v(t) - v_inf ~ A exp(-t/T1), as done for Fig. 6 of the paper, with v_inf
  given or a free parameter (``v_inf=None``), over a stated window t_min <= t <= t_max;
  :func:`fit_exponential_t1_per_depth` does it for each depth separately (T1(y)).
* :func:`fit_exponential_t1_free` fits v(t) = v_inf - A exp(-t/T1) with v_inf a free parameter
  (fixing v_inf at a late mean of a record that has not quite converged biases T1 low); it is the one
  implementation of the free fit (``fit_exponential_t1(v_inf=None)`` returns its result).

Uncertainties are standard errors from the least-squares Jacobian J at the optimum:
cov = (J^T J)^-1 * chi2/(m - p) (scaled by the residual variance, as scipy's curve_fit does with
absolute_sigma=False), or (J^T J)^-1 when ``absolute_sigma=True`` and ``sigma`` is the true noise.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.optimize import least_squares

from .solution import FlowParams, solve, t1 as _t1_of, velocity_first_order

__all__ = ["T1Fit", "ExponentialFit", "ExponentialFreeFit", "fit_t1", "fit_exponential_t1",
           "fit_exponential_t1_per_depth", "fit_exponential_t1_free"]


@dataclasses.dataclass(frozen=True)
class T1Fit:
    """Result of :func:`fit_t1`.

    t1, t1_err: fitted T1 and its standard uncertainty [s].
    beta, beta_err / theta_r, theta_r_err [rad]: fitted values and uncertainties, or None when
    not fitted.  params: params_guess with the fitted beta/theta_r.  names, covariance: the
    fitted parameter vector (in order) and its covariance, in the units above.
    residual_rms [m/s] (unweighted), dof, success, message, nfev, model, n_modes (series terms).
    """

    t1: float
    t1_err: float
    beta: float | None
    beta_err: float | None
    theta_r: float | None
    theta_r_err: float | None
    params: FlowParams
    names: tuple
    covariance: np.ndarray
    residual_rms: float
    dof: int
    success: bool
    message: str
    nfev: int
    model: str
    n_modes: int | None


@dataclasses.dataclass(frozen=True)
class ExponentialFit:
    """Result of :func:`fit_exponential_t1`: t1, t1_err [s]; amplitude(_err) [m/s] (one per
    column of v, at t = 0: v - v_inf = A exp(-t/T1), negative for an acceleration); residual_rms [m/s];
    dof; covariance of (t1, amplitudes..., v_inf...);
    v_inf, v_inf_err [m/s] (the given value with error 0, or the fitted one); the window
    [t_min, t_max] [s] of the data used and n_samples (times in it)."""

    t1: float
    t1_err: float
    amplitude: np.ndarray
    amplitude_err: np.ndarray
    residual_rms: float
    dof: int
    covariance: np.ndarray
    success: bool
    v_inf: np.ndarray = dataclasses.field(default_factory=lambda: np.array(np.nan))
    v_inf_err: np.ndarray = dataclasses.field(default_factory=lambda: np.array(0.0))
    v_inf_free: bool = False
    t_min: float = float("nan")
    t_max: float = float("nan")
    n_samples: int = 0


def _covariance(res, dof: int, absolute_sigma: bool) -> np.ndarray:
    J = res.jac
    cov = np.linalg.pinv(J.T @ J)
    if not absolute_sigma:
        cov = cov * (2.0 * res.cost / max(dof, 1))
    return cov


def _data(y, t, v, sigma):
    """Flatten the data; drop non-finite samples; returns y, t, v, weights 1/sigma."""
    y = np.asarray(y, dtype=float)
    t = np.asarray(t, dtype=float)
    v = np.asarray(v, dtype=float)
    if y.ndim == 1 and t.ndim == 1 and v.ndim == 2 and v.shape == (t.size, y.size):
        y, t = y[None, :], t[:, None]  # grid given as y (ny,), t (nt,), v (nt, ny)
    sig = np.ones(()) if sigma is None else np.asarray(sigma, dtype=float)
    y, t, v, sig = (a.ravel() for a in np.broadcast_arrays(y, t, v, sig))
    good = np.isfinite(y) & np.isfinite(t) & np.isfinite(v)
    if np.any(~(sig[good] > 0)):
        raise ValueError("sigma must be > 0")
    return y[good], t[good], v[good], 1.0 / sig[good]


def fit_t1(y, t, v, *, params_guess: FlowParams, fit_beta: bool = False,
           fit_theta_r: bool = False, v0=None, model: str = "series", t1_guess: float | None = None,
           sigma=None, absolute_sigma: bool = False, tol: float = 1e-4,
           n_modes: int | None = None) -> T1Fit:
    """Fit the unsteady solution to measured velocities v [m/s] at depths y [m] and times t [s].

    y, t, v: broadcastable arrays, or a grid y (ny,), t (nt,), v (nt, ny).
    params_guess: FlowParams with the known h, d, theta, s, rho, g and first guesses of beta and
        theta_r.  v0: the initial profile (None = from rest), as for :func:`solve`.
    Free parameters:
      * fit_beta=False: T1 itself (T_n = T1 kappa_1^2/kappa_n^2, i.e. the universal ratios of
        Eq. 13 are kept but not the absolute value), plus theta_r if fit_theta_r.  beta enters only
        through b* (Eq. 12).  This measures T1 independently of Eq. (13), as in Fig. 6.
      * fit_beta=True: beta (T1 then follows from Eq. 13, T1 ~ 1/beta, and t1_err = T1 beta_err/beta),
        plus theta_r if fit_theta_r.  Accelerating from rest, v is proportional to b*, so beta and
        theta_r are separately identifiable only through this tie of T1 to beta.
      theta_r is kept on the side of theta it starts on (the branch of Eq. 11 does not change).
    model: "series" (Eqs. 9-14 with n_modes chosen once from tol at the initial guess for
        t >= min(t), then fixed) or "first_order" (Eq. 15).
    sigma: measurement standard deviation(s) [m/s] (scalar or broadcastable to v) for weighting.
    """
    if model not in ("series", "first_order"):
        raise ValueError(f"model must be 'series' or 'first_order'; got model={model!r}")
    yd, td, vd, w = _data(y, t, v, sigma)
    if vd.size < 2:
        raise ValueError("need at least 2 finite data points")
    p0 = params_guess
    T1_0 = float(t1_guess) if t1_guess is not None else _t1_of(p0)

    names = ["beta" if fit_beta else "t1"] + (["theta_r"] if fit_theta_r else [])
    scale = [p0.beta if fit_beta else T1_0] + ([1.0] if fit_theta_r else [])
    x0 = np.array([1.0] + ([p0.theta_r] if fit_theta_r else []))
    lo = [1e-6] + ([1e-9 if p0.accelerating else p0.theta] if fit_theta_r else [])
    hi = [np.inf] + ([p0.theta if p0.accelerating else math.pi / 2 - 1e-9] if fit_theta_r else [])
    if fit_theta_r:  # strict inequality for the accelerating side
        if p0.accelerating:
            hi[1] = math.nextafter(p0.theta, 0.0)
        x0[1] = min(max(x0[1], lo[1]), hi[1])

    n_fixed = n_modes
    if model == "series" and n_fixed is None:
        n_fixed = solve(p0, v0, tol=tol, t_min=float(td.min()) if td.size else 0.0,
                        t1=None if fit_beta else T1_0).n_modes

    def unpack(x):
        kw = {}
        if fit_beta:
            kw["beta"] = x[0] * scale[0]
        if fit_theta_r:
            kw["theta_r"] = x[1]
        p = dataclasses.replace(p0, **kw) if kw else p0
        T1 = _t1_of(p) if fit_beta else x[0] * scale[0]
        return p, T1

    def predict(x):
        p, T1 = unpack(x)
        if model == "series":
            sol = solve(p, v0, n_modes=n_fixed, t1=None if fit_beta else T1)
            return sol.velocity(yd, td)
        return velocity_first_order(p, yd, td, v0, t1=T1)

    def resid(x):
        return (predict(x) - vd) * w

    res = least_squares(resid, x0, bounds=(lo, hi), x_scale="jac", method="trf",
                        xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
    dof = vd.size - res.x.size
    cov_x = _covariance(res, dof, absolute_sigma)
    # back to physical units
    S = np.diag(scale)
    cov = S @ cov_x @ S
    err = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    p_fit, T1 = unpack(res.x)
    if fit_beta:
        beta, beta_err = p_fit.beta, float(err[0])
        t1_err = T1 * beta_err / beta  # Eq. (13): T1 ~ 1/beta
    else:
        beta = beta_err = None
        t1_err = float(err[0])
    theta_r = theta_r_err = None
    if fit_theta_r:
        theta_r, theta_r_err = p_fit.theta_r, float(err[1])
    rms = float(np.sqrt(np.mean((predict(res.x) - vd) ** 2))) if vd.size else float("nan")
    return T1Fit(t1=float(T1), t1_err=float(t1_err), beta=beta, beta_err=beta_err,
                 theta_r=theta_r, theta_r_err=theta_r_err, params=p_fit, names=tuple(names),
                 covariance=cov, residual_rms=rms, dof=int(dof), success=bool(res.success),
                 message=str(res.message), nfev=int(res.nfev), model=model,
                 n_modes=n_fixed if model == "series" else None)


def fit_exponential_t1(t, v, v_inf=None, *, t_min: float = 0.0, t_max: float = math.inf,
                       t1_guess: float | None = None) -> ExponentialFit:
    """Fit v(t) = v_inf + A exp(-t/T1) (one T1 shared by all columns) and return T1 [s].

    t: times [s] (nt,).  v: velocities [m/s], (nt,) or (nt, m) for m depths.  v_inf: the final (steady)
    velocity, scalar or (m,), or None: a free parameter per column (:func:`fit_exponential_t1_free`; its error
    is in ``v_inf_err``). Only t_min <= t <= t_max is used (skip the early stage where the faster modes n > 1
    matter: t_min ~ 0.25 T1; stop at the end of the acceleration phase). Uncertainties from the Jacobian
    scaled by the residual variance (samples assumed independent: for correlated samples they are lower
    bounds).
    """
    if v_inf is None:  # one estimator of the free fit: fit_exponential_t1_free, in this result's conventions
        return _as_exponential_fit(fit_exponential_t1_free(t, v, t_min=t_min, t_max=t_max, t1_guess=t1_guess))
    t = np.asarray(t, dtype=float).ravel()
    v = np.asarray(v, dtype=float)
    one_d = v.ndim == 1
    v = v.reshape(t.size, -1)
    m = v.shape[1]
    keep = (t >= t_min) & (t <= t_max) & np.all(np.isfinite(v), axis=1)
    t, v = t[keep], v[keep]
    if t.size < 3:
        raise ValueError(f"need at least 3 samples with t_min <= t <= t_max "
                         f"(t_min = {t_min:g} s, t_max = {t_max:g} s); got {t.size}")
    vinf0 = np.broadcast_to(np.asarray(v_inf, dtype=float), (m,)).astype(float)
    dv = v - vinf0[None, :]
    if t1_guess is None:  # log-linear regression on the strongest column
        j = int(np.argmax(np.abs(dv).max(axis=0)))
        good = np.abs(dv[:, j]) > 1e-3 * np.abs(dv[:, j]).max()
        if good.sum() >= 2:
            slope = np.polyfit(t[good], np.log(np.abs(dv[good, j])), 1)[0]
            t1_guess = -1.0 / slope if slope < 0 else (t.max() - t.min())
        else:
            t1_guess = t.max() - t.min()
    t1_guess = float(t1_guess) if t1_guess > 0 else 1.0
    tref = t.min()
    a_guess = dv[np.argmin(t)]
    npar = 1 + m

    def unpack(x):
        return x[0] * t1_guess, x[1:1 + m], vinf0

    def model(x):
        T1, A, vi = unpack(x)
        return vi[None, :] + A[None, :] * np.exp(-(t[:, None] - tref) / T1)

    def resid(x):
        return (model(x) - v).ravel()

    def jac(x):
        T1, A, _ = unpack(x)
        e = np.broadcast_to(np.exp(-(t[:, None] - tref) / T1), (t.size, m))
        J = np.zeros((t.size, m, npar))
        J[:, :, 0] = A[None, :] * e * (t[:, None] - tref) / T1 ** 2 * t1_guess
        for k in range(m):
            J[:, k, 1 + k] = e[:, k]
        return J.reshape(t.size * m, npar)

    x0 = np.r_[1.0, a_guess]
    res = least_squares(resid, x0, jac=jac, x_scale="jac", xtol=1e-14, ftol=1e-14, gtol=1e-14)
    dof = v.size - res.x.size
    cov_x = _covariance(res, dof, absolute_sigma=False)
    T1, A, vi = unpack(res.x)
    # to physical units; amplitudes refer to t = tref: A0 = A exp(tref/T1) at t = 0
    fac = np.exp(tref / T1)
    G = np.zeros((npar, npar))
    G[0, 0] = t1_guess
    G[1:1 + m, 0] = -A * fac * tref / T1 ** 2 * t1_guess
    G[1:1 + m, 1:1 + m] = np.eye(m) * fac
    cov = G @ cov_x @ G.T
    err = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    rms = float(np.sqrt(np.mean(res.fun ** 2)))
    amp, amp_err = A * fac, err[1:1 + m]
    vi_err = np.zeros(m)
    if one_d:
        amp, amp_err, vi, vi_err = (a.reshape(()) for a in (amp, amp_err, vi, vi_err))
    return ExponentialFit(t1=float(T1), t1_err=float(err[0]), amplitude=np.asarray(amp),
                          amplitude_err=np.asarray(amp_err), residual_rms=rms, dof=int(dof),
                          covariance=cov, success=bool(res.success), v_inf=np.asarray(vi),
                          v_inf_err=np.asarray(vi_err), v_inf_free=False, t_min=float(t.min()),
                          t_max=float(t.max()), n_samples=int(t.size))


def _as_exponential_fit(f: "ExponentialFreeFit") -> ExponentialFit:
    """A free fit as an ExponentialFit: v - v_inf = A exp(-t/T1) (A = -A_free), covariance of
    (t1, amplitudes..., v_inf...)."""
    m = np.asarray(f.v_inf).size
    order = np.r_[0, 1 + m + np.arange(m), 1 + np.arange(m)]
    sign = np.r_[1.0, -np.ones(m), np.ones(m)]
    cov = f.covariance[np.ix_(order, order)] * np.outer(sign, sign)
    return ExponentialFit(t1=f.t1, t1_err=f.t1_err, amplitude=-np.asarray(f.amplitude),
                          amplitude_err=np.asarray(f.amplitude_err), residual_rms=f.residual_rms, dof=f.dof,
                          covariance=cov, success=f.success, v_inf=np.asarray(f.v_inf),
                          v_inf_err=np.asarray(f.v_inf_err), v_inf_free=True, t_min=f.t_min, t_max=f.t_max,
                          n_samples=f.n_samples)


def fit_exponential_t1_per_depth(t, v, v_inf=None, *, t_min: float = 0.0, t_max: float = math.inf,
                                 t1_guess: float | None = None) -> dict:
    """T1(y): :func:`fit_exponential_t1` on each column of v (nt, m) separately (v_inf given per column, or
    free). Returns dict(t1, t1_err, v_inf, v_inf_err) of (m,) arrays (NaN where a column's fit failed)."""
    v = np.asarray(v, dtype=float)
    m = v.shape[1]
    vi = [None] * m if v_inf is None else list(np.broadcast_to(np.asarray(v_inf, float), (m,)))
    out = {k: np.full(m, np.nan) for k in ("t1", "t1_err", "v_inf", "v_inf_err")}
    for j in range(m):
        try:
            f = fit_exponential_t1(t, v[:, j], vi[j], t_min=t_min, t_max=t_max, t1_guess=t1_guess)
        except (ValueError, np.linalg.LinAlgError):
            continue
        if f.success and f.t1 > 0:
            out["t1"][j], out["t1_err"][j] = f.t1, f.t1_err
            out["v_inf"][j], out["v_inf_err"][j] = float(f.v_inf), float(f.v_inf_err)
    return out


@dataclasses.dataclass(frozen=True)
class ExponentialFreeFit:
    """Result of :func:`fit_exponential_t1_free`: t1, t1_err [s]; v_inf, v_inf_err [m/s] and
    amplitude, amplitude_err [m/s] (A at t = 0; one per column of v, scalars for a 1-D v);
    residual_rms [m/s]; dof; covariance of (t1, v_inf..., amplitude...) [SI]; t_min, t_max [s]: the
    fit window actually used (first and last sample); n_samples: times in it."""

    t1: float
    t1_err: float
    v_inf: np.ndarray
    v_inf_err: np.ndarray
    amplitude: np.ndarray
    amplitude_err: np.ndarray
    residual_rms: float
    dof: int
    covariance: np.ndarray
    success: bool
    t_min: float
    t_max: float
    n_samples: int


def fit_exponential_t1_free(t, v, *, t_min: float = 0.0, t_max: float = np.inf, t1_guess: float | None = None
                            ) -> ExponentialFreeFit:
    """Fit v(t) = v_inf - A exp(-t/T1) with T1 [s] shared by all columns and v_inf, A [m/s] free per column.

    t: times [s] (nt,).  v: velocities [m/s], (nt,) or (nt, m) for m depths; non-finite samples are
    dropped.  Only t_min <= t <= t_max is used (skip the early stage where the faster modes n > 1
    matter).  For a fixed T1 the model is linear in (v_inf, A) (variable projection): T1 minimises the
    residual of that linear fit, found by a scan over a logarithmic grid (from 1/4 of the smallest sample
    spacing to 20 times the window; ``t1_guess`` [s] adds a point) refined by a bounded scalar search
    between the grid neighbours of the best point.  Uncertainties from the Jacobian of all parameters at
    the optimum, scaled by the residual variance (white-noise errors: for autocorrelated fluctuations
    they are lower bounds).  Raises ValueError with fewer than 4 samples per column in the window.
    """
    from scipy.optimize import minimize_scalar

    t = np.asarray(t, dtype=float).ravel()
    v = np.asarray(v, dtype=float)
    one_d = v.ndim == 1
    v = v.reshape(t.size, -1)
    keep = (t >= t_min) & (t <= t_max) & np.isfinite(t)
    t, v = t[keep], v[keep]
    good = np.isfinite(v)
    m = v.shape[1]
    if t.size < 4 or m == 0 or np.any(good.sum(axis=0) < 4):
        raise ValueError(f"fit_exponential_t1_free: need at least 4 finite samples per column with "
                         f"{t_min:g} <= t <= {t_max:g} s; got {int(good.sum(axis=0).min()) if m and t.size else 0}")
    tref = float(t.min())
    span = float(t.max() - tref)
    if span <= 0:
        raise ValueError("fit_exponential_t1_free: all samples at one time")
    full = np.all(good, axis=0)  # columns without a missing sample: one least-squares solve for all

    def linear(T1):
        """Best (v_inf, A) per column for this T1 (A referred to t = tref), and the residual sum of squares."""
        e = np.exp(-(t - tref) / T1)
        X = np.stack([np.ones(t.size), -e], 1)
        coef = np.zeros((m, 2))
        ss = 0.0
        if full.any():
            c, *_ = np.linalg.lstsq(X, v[:, full], rcond=None)
            coef[full] = c.T
            ss += float(np.sum((X @ c - v[:, full]) ** 2))
        for k in np.flatnonzero(~full):
            g = good[:, k]
            c, *_ = np.linalg.lstsq(X[g], v[g, k], rcond=None)
            coef[k] = c
            ss += float(np.sum((X[g] @ c - v[g, k]) ** 2))
        return coef, ss

    dts = np.diff(np.unique(t))
    grid = np.geomspace(max(0.25 * float(dts.min()), 1e-12), 20.0 * span, 121)
    if t1_guess is not None and t1_guess > 0:
        grid = np.unique(np.r_[grid, float(t1_guess)])
    ss = np.array([linear(T)[1] for T in grid])
    j = int(np.argmin(ss))
    lo, hi = math.log(grid[max(j - 1, 0)]), math.log(grid[min(j + 1, grid.size - 1)])
    if hi > lo:
        opt = minimize_scalar(lambda x: linear(math.exp(x))[1], bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-10})
        T1 = math.exp(opt.x) if opt.fun <= ss[j] else float(grid[j])
        success = bool(opt.success) and 0 < j < grid.size - 1
    else:
        T1, success = float(grid[j]), False
    coef, rss = linear(T1)
    vi, A = coef[:, 0], coef[:, 1]
    # Jacobian of the residuals in (T1, v_inf_1..m, A_1..m) at the optimum
    e = np.exp(-(t - tref) / T1)
    J = np.zeros((t.size, m, 1 + 2 * m))
    J[:, :, 0] = -A[None, :] * (e * (t - tref) / T1 ** 2)[:, None]
    for k in range(m):
        J[:, k, 1 + k] = 1.0
        J[:, k, 1 + m + k] = -e
    J = J[good]
    n_data = int(good.sum())
    dof = n_data - (1 + 2 * m)
    cov_t = np.linalg.pinv(J.T @ J) * (rss / max(dof, 1))
    # A(0) = A(tref) exp(tref / T1)
    fac = math.exp(tref / T1)
    G = np.eye(1 + 2 * m)
    G[1 + m:, 0] = -A * fac * tref / T1 ** 2
    G[1 + m:, 1 + m:] *= fac
    cov = G @ cov_t @ G.T
    err = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    shape = (lambda a: np.asarray(a).reshape(())) if one_d else np.asarray
    return ExponentialFreeFit(t1=float(T1), t1_err=float(err[0]), v_inf=shape(vi.copy()),
                              v_inf_err=shape(err[1:1 + m]), amplitude=shape(A * fac),
                              amplitude_err=shape(err[1 + m:]), residual_rms=float(math.sqrt(rss / n_data)),
                              dof=int(dof), covariance=cov, success=success, t_min=tref, t_max=float(t.max()),
                              n_samples=int(t.size))
