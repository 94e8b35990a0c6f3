"""Figures 2-6 of Parez, Aharonov & Toussaint, PRE 93, 042902 (2016) from warpgran run files.

Input: HDF5 run files (``warpgran run --out``) holding coarse-grained profiles in ``/profiles``
(written by :mod:`warpgran.measure`)::

    /profiles/time             (T,)    s
    /profiles/depth            (B,)    m, below the free surface (0 = surface, h = base)
    /profiles/<field>          (T, B)  velocity [m/s], solid_fraction [-], normal_stress [Pa],
                                       shear_stress [Pa], shear_rate [1/s], inertial_number [-],
                                       friction [-]
    /profiles/<field>_err      (T, B)  optional: standard uncertainty of <field> (``_std`` also read)
    /profiles/surface          (T,)    optional: free-surface height [m] (with attrs base_level [m])
    /profiles attrs            optional: h [m] (flowing-layer thickness), base_level [m], d [m],
                               rho [kg/m^3], scene (JSON)

(the layout of :class:`warpgran.measure.ProfileWriter`; bins above the surface have depth < 0),
plus the scene JSON (root attribute ``scene``, else ``/profiles`` attribute ``scene``), from
which the slope schedule, d, rho and g are read.
A figure needs only the fields it draws; a missing group or dataset raises :class:`VizError`
naming it.  Several run files of the same scene (different initial configurations, the paper's
error bars) are averaged: the curve is the mean over runs, the error bars are the standard
deviation across runs (for a single run, the ``<field>_err`` datasets if present).

Conventions
-----------
* Depth y is measured from the free surface down (the paper's y); depth axes are drawn with the
  surface on top.
* h: ``/profiles`` attribute ``h`` if present, else the mean of ``surface - base_level`` over
  the frames (warpgran.measure), else ``packing.height * grains.diameter`` of the scene.  s: mean solid fraction over the core of the layer (0.1 h <= y <= 0.9 h) and all times.
* Phases: from the scene's gravity schedule.  ``constant``: one phase at ``theta``; ``step``:
  ``theta`` on [0, t_switch), ``theta_end`` after; ``ramp`` is treated as one phase at the
  initial ``theta`` (the figures assume piecewise-constant slopes).  A phase accelerates if
  theta > theta_r.
* theta_r and beta: given, or fitted to Eq. (4), mu = tan(theta_r) + beta I, by
  :func:`warpgran.analysis.fit_mu_of_I` with the estimator "depth_averaged": one point per instant of
  the first phase from 0.1 T1 on (:func:`mu_t_range`: the start-up instants, at rest or not yet in the
  liquid regime, left out as in :func:`warpgran.analysis.summarize_run`), mu and I averaged over the
  core of the layer (what Fig. 3b draws); the fit
  uncertainty is the standard error from the residuals of those points.  The paper's numbers
  (0.26 +/- 0.01, 1.35 +/- 0.08, with a spread "among values for different y") are those of the
  "per_depth" estimator (see :mod:`warpgran.analysis`), which ``fit_mu_of_i(..., mode=...)`` also gives.
* Theory: :func:`warpgran.theory.solve` (truncation tol 1e-3) with the measured DEM profile at the
  start of each phase as v0 (none, i.e. rest, if it is zero), so that the deceleration starts
  from the DEM's flow.
* Default instants: Fig. 2 the flow start (first profile with v > 5 % of the phase's peak), mid
  acceleration, end of the first phase and mid deceleration (halfway to the stop: max v < 2 %
  of its value at the switch); Fig. 4 0.3, 0.8, 1.6 T1 into an acceleration and 4 instants from
  the switch to the stop in a deceleration; Fig. 5 depths 0.03, 0.34, 0.59, 0.84, 0.97 h.
* Fig. 6: T1 measured by fitting v(y, t) = v(y, inf) + A(y) exp(-t/T1)
  (:func:`warpgran.theory.fit_exponential_t1`) on the core depths over the acceleration phase,
  v(y, inf) free (one per depth), over the window 0.25 T1(predicted) <= t <= end of the phase; predicted
  T1 from Eq. (13) (:func:`warpgran.theory.t1`) with the fitted beta (error bar from beta's).
  Study tables (``.json``, ``.csv`` or ``.h5``) can add points: rows/columns ``t1_measured``,
  ``t1_predicted`` and optionally ``t1_measured_err``, ``t1_predicted_err``, ``group`` (JSON: a list of
  objects, or ``{"runs": [...]}`` / ``{"rows": [...]}``; HDF5: one 1D dataset per column, ``group`` as
  bytes). Rows with ``fitted`` false are left out; a JSON row with a list ``groups`` is drawn once per
  group (``studies/t1_analysis.py`` writes such tables: ``t1_study.json``).

Every ``fig*`` function returns the :class:`matplotlib.figure.Figure` (built without pyplot, Agg
canvas) and writes it as PNG to ``out`` when given.  matplotlib is imported on first use.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import warnings
from pathlib import Path

import h5py
import numpy as np

__all__ = [
    "VizError",
    "RunProfiles",
    "Phase",
    "load_run",
    "combine",
    "phases",
    "fit_mu_of_i",
    "mu_t_range",
    "flow_params",
    "PhasedTheory",
    "measured_t1",
    "fig2_solid_fraction",
    "fig3_stress",
    "fig4_velocity_profiles",
    "fig5_velocity_time",
    "fig6_t1",
    "FIGURES",
    "make_figure",
]

PROFILE_FIELDS = ("velocity", "solid_fraction", "normal_stress", "shear_stress", "shear_rate",
                  "inertial_number", "friction")
CORE = (0.1, 0.9)  # depth range (fractions of h) of the "core" of the layer


class VizError(ValueError):
    """Missing or unusable input for a figure or recording (one-line message naming what)."""


# --------------------------------------------------------------------------------------------
# Scenes and phases
# --------------------------------------------------------------------------------------------
def scene_dict(scene) -> dict:
    """A scene as a nested dict, from a :class:`warpgran.scene.Scene`, its JSON or a dict."""
    if scene is None:
        return {}
    if isinstance(scene, dict):
        return scene
    if isinstance(scene, (str, bytes)):
        return json.loads(scene)
    if hasattr(scene, "to_dict"):
        return scene.to_dict()
    raise TypeError(f"scene: a Scene, JSON or dict; got {type(scene).__name__}")


def _sc(scene: dict, section: str, key: str, default=None):
    return scene.get(section, {}).get(key, default)


@dataclasses.dataclass(frozen=True)
class Phase:
    """A time interval [t0, t1] [s] at a constant slope theta [deg] (index: 0, 1 in the schedule)."""

    index: int
    t0: float
    t1: float
    theta: float

    def kind(self, theta_r_deg: float) -> str:
        return "acceleration" if self.theta > theta_r_deg else "deceleration"


def phases(scene, t_end: float) -> list[Phase]:
    """Constant-slope phases of a scene's gravity schedule up to t_end [s]
    (:func:`warpgran.scene.slope_phases`, the one definition of the schedule)."""
    from warpgran.scene import slope_phases

    return [Phase(i, t0, t1, th) for i, (t0, t1, th) in enumerate(slope_phases(scene_dict(scene).get("gravity", {}),
                                                                                t_end))]


# --------------------------------------------------------------------------------------------
# Profiles
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass
class RunProfiles:
    """Coarse-grained profiles of one run (or the mean of several: ``n_runs > 1``)."""

    path: str
    time: np.ndarray
    depth: np.ndarray
    fields: dict
    errors: dict
    scene: dict
    h: float
    n_runs: int = 1

    @property
    def d(self) -> float:
        d = _sc(self.scene, "grains", "diameter")
        if d is None:
            raise VizError(f"{self.path}: the scene attribute (grains.diameter) is missing")
        return float(d)

    @property
    def rho(self) -> float:
        return float(_sc(self.scene, "grains", "density", 2500.0))

    @property
    def g(self) -> float:
        return float(_sc(self.scene, "gravity", "g", 9.81))

    @property
    def t_end(self) -> float:
        return float(self.time[-1]) if self.time.size else 0.0

    def has(self, name: str) -> bool:
        return name in self.fields

    def field(self, name: str) -> np.ndarray:
        if name not in self.fields:
            have = ", ".join(sorted(self.fields)) or "none"
            raise VizError(f"{self.path}: /profiles/{name} is missing (present: {have})")
        return self.fields[name]

    def error(self, name: str):
        return self.errors.get(name)

    def mask(self, lo: float = 0.0, hi: float = 1.0) -> np.ndarray:
        """Depth bins with lo*h <= depth <= hi*h."""
        return (self.depth >= lo * self.h - 1e-12) & (self.depth <= hi * self.h + 1e-12)

    def depth_average(self, name: str, lo: float = 0.0, hi: float = 1.0):
        """(mean over depth bins in [lo h, hi h], its uncertainty or None), each (T,)."""
        m = self.mask(lo, hi)
        if not m.any():
            raise VizError(f"{self.path}: no depth bin in [{lo:g} h, {hi:g} h] (h = {self.h:g} m)")
        x = self.field(name)[:, m]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(x, axis=1)
            e = self.error(name)
            err = None
            if e is not None:
                n = np.sum(np.isfinite(x), axis=1)
                err = np.sqrt(np.nansum(e[:, m] ** 2, axis=1)) / np.maximum(n, 1)
        return mean, err

    def index(self, t: float) -> int:
        """Index of the profile time nearest t [s]."""
        return int(np.argmin(np.abs(self.time - t)))

    def index_after(self, t: float) -> int:
        """Index of the first profile time >= t [s] (the last one if none)."""
        i = int(np.searchsorted(self.time, t - 1e-12 * max(abs(t), 1.0)))
        return min(i, self.time.size - 1)

    def depth_index(self, y: float) -> int:
        return int(np.argmin(np.abs(self.depth - y)))


def _open(path):
    from warpgran.profiles import ProfilesError, _open as open_h5

    try:
        return open_h5(path)
    except ProfilesError as e:
        raise VizError(str(e)) from None


def load_run(path, *, label: str | None = None) -> RunProfiles:
    """``/profiles`` and the scene of a run file as :class:`RunProfiles`, read by
    :func:`warpgran.profiles.read_profiles` (the one reader); :class:`VizError` if it has none. ``time`` is each
    profile's sample-mean time (:func:`warpgran.profiles.sample_mean_time`): a profile time-averaged over the
    interval that ends at its stored time is drawn, and compared with the theory, half an interval earlier (0.5 s
    for the 1 s averages of the paper-flow runs; a snapshot keeps its time)."""
    from warpgran.profiles import ProfilesError, read_profiles, sample_mean_time, thickness

    path = str(path)
    try:
        r = read_profiles(path)
    except ProfilesError as e:
        raise VizError(str(e)) from None
    time, depth = r["time"], r["depth"]
    if "step" in r:
        time = np.asarray(sample_mean_time(time, r["step"], r["n_samples"], r["sample_every"]), float).ravel()
    fields, errors = {}, {}
    for k in PROFILE_FIELDS:
        if k in r:
            a = np.asarray(r[k], dtype=float)
            if a.shape != (time.size, depth.size):
                raise VizError(f"{path}: /profiles/{k} has shape {a.shape}, expected "
                               f"(T, B) = ({time.size}, {depth.size})")
            fields[k] = a
            for suf in ("_err", "_std"):
                if k + suf in r:
                    errors[k] = np.asarray(r[k + suf], dtype=float).reshape(a.shape)
                    break
    scene, attrs = r["scene"], r["attrs"]
    if "d" in attrs and "diameter" not in scene.get("grains", {}):
        scene = {**scene, "grains": {**scene.get("grains", {}), "diameter": float(attrs["d"])}}
    if "rho" in attrs and "density" not in scene.get("grains", {}):
        scene = {**scene, "grains": {**scene.get("grains", {}), "density": float(attrs["rho"])}}
    h = thickness(r)
    if h is None:
        hh, dd = _sc(scene, "packing", "height"), _sc(scene, "grains", "diameter")
        h = hh * dd if hh and dd else (float(depth.max()) if depth.size else 1.0)
    return RunProfiles(path=path, time=time, depth=depth, fields=fields, errors=errors, scene=scene, h=float(h))


def _as_runs(runs) -> list[RunProfiles]:
    if isinstance(runs, (str, Path, RunProfiles)):
        runs = [runs]
    out = [r if isinstance(r, RunProfiles) else load_run(r) for r in runs]
    if not out:
        raise VizError("no run file given (--run RUN.h5)")
    return out


def combine(runs) -> RunProfiles:
    """Mean of several runs' profiles on the first run's (time, depth) grid; ``errors`` become the
    standard deviation across runs.  A single run is returned as it is."""
    runs = _as_runs(runs)
    if len(runs) == 1:
        return runs[0]
    ref = runs[0]
    for r in runs[1:]:
        if r.depth.shape != ref.depth.shape or not np.allclose(r.depth, ref.depth, rtol=1e-6, atol=1e-9):
            raise VizError(f"{r.path}: depth bins differ from {ref.path}'s; runs can be averaged only "
                           f"on the same bins")
    names = [k for k in ref.fields if all(k in r.fields for r in runs)]
    t = ref.time
    t = t[(t >= max(r.time.min() for r in runs)) & (t <= min(r.time.max() for r in runs))]
    fields, errors = {}, {}
    for k in names:
        stack = []
        for r in runs:
            a = r.fields[k]
            stack.append(np.stack([np.interp(t, r.time, a[:, b]) for b in range(a.shape[1])], axis=1))
        stack = np.array(stack)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            fields[k] = np.nanmean(stack, axis=0)
            errors[k] = np.nanstd(stack, axis=0, ddof=1)
    return RunProfiles(path=" + ".join(r.path for r in runs), time=t, depth=ref.depth, fields=fields,
                       errors=errors, scene=ref.scene, h=ref.h, n_runs=len(runs))


# --------------------------------------------------------------------------------------------
# Rheology fit and theory
# --------------------------------------------------------------------------------------------
def _friction(run: RunProfiles) -> np.ndarray:
    """mu (T, B): /profiles/friction, else tau/N of the shear and normal stress fields."""
    if run.has("friction"):
        return run.field("friction")
    with np.errstate(invalid="ignore", divide="ignore"):
        return run.field("shear_stress") / run.field("normal_stress")


def fit_mu_of_i(run, *, t_range=None, depth_range=CORE, mode: str = "depth_averaged"):
    """Fit Eq. (4) by :func:`warpgran.analysis.fit_mu_of_I` (the one mu(I) fit) with the estimator ``mode``
    (default "depth_averaged": one point per instant, mu and I averaged over ``depth_range`` x h; its errors
    from the residuals), for t in t_range; a :class:`warpgran.analysis.MuIFit`."""
    from warpgran.analysis import fit_mu_of_I

    run = combine(run)
    lo, hi = depth_range
    t0, t1 = t_range if t_range is not None else (-math.inf, math.inf)
    try:
        return fit_mu_of_I(run.field("inertial_number"), _friction(run), run.depth, mode=mode, time=run.time,
                           depth_range=(lo * run.h - 1e-12, hi * run.h + 1e-12), t_min=t0, t_max=t1)
    except ValueError as e:
        raise VizError(f"{run.path}: fit of Eq. (4): {e}; give theta_r and beta (--theta-r, --beta)") from None


def mu_t_range(run, ph: Phase) -> tuple:
    """(t_min, t_max) [s] of the instants of phase ``ph`` that the fit of Eq. (4) uses: from
    ph.t0 + 0.1 T1, T1 of the depth-averaged v(t) of the phase (:func:`warpgran.analysis.fit_t1_two_pass`),
    to the phase end; the whole phase where no T1 can be fitted or fewer than 3 instants would be left.
    The first instants (the layer at rest at the switch, the switch-on transient) are not in the liquid
    regime and would pull the line (the same rule as :func:`warpgran.analysis.summarize_run`)."""
    from warpgran.analysis import MU_T_MIN, fit_t1_two_pass

    run = combine(run)
    whole = (ph.t0, ph.t1)
    sel = (run.time >= ph.t0) & (run.time <= ph.t1)
    if not run.has("velocity") or sel.sum() < 5:
        return whole
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        v, _ = run.depth_average("velocity")
        t = run.time[sel] - ph.t0
        ok = np.isfinite(v[sel])
        try:
            t1 = float(fit_t1_two_pass(t[ok], v[sel][ok], t_end=float(t[ok][-1]))["t1"])
        except (ValueError, RuntimeError, FloatingPointError, IndexError, np.linalg.LinAlgError):
            return whole
    t_min = ph.t0 + MU_T_MIN * t1
    if not (math.isfinite(t1) and t1 > 0) or np.sum(sel & (run.time >= t_min)) < 3:
        return whole
    return (t_min, ph.t1)


def _solid_fraction(run: RunProfiles) -> float:
    if run.has("solid_fraction"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            s = float(np.nanmean(run.field("solid_fraction")[:, run.mask(*CORE)]))
        if 0 < s < 1:
            return s
    s = _sc(run.scene, "packing", "fraction")
    if s is None:
        raise VizError(f"{run.path}: no solid fraction (/profiles/solid_fraction or scene packing.fraction)")
    return float(s)


def flow_params(run, theta_deg: float, *, theta_r=None, beta=None, s=None, h=None, mu_fit=None):
    """:class:`warpgran.theory.FlowParams` of a run at slope theta [deg]; theta_r [deg] and beta
    given or from ``mu_fit`` (a :class:`warpgran.analysis.MuIFit`, fitted on the first phase if None)."""
    from warpgran.theory import FlowParams

    run = combine(run)
    if theta_r is None or beta is None:
        if mu_fit is None:
            ph = phases(run.scene, run.t_end)[0]
            mu_fit = fit_mu_of_i(run, t_range=mu_t_range(run, ph))
        if theta_r is None:
            if not mu_fit.tan_theta_r > 0:
                raise VizError(f"{run.path}: the fit of Eq. (4) gives tan(theta_r) = "
                               f"{mu_fit.tan_theta_r:.3g} <= 0; give --theta-r")
            theta_r = mu_fit.theta_r_deg
        if beta is None:
            if not mu_fit.beta > 0:
                raise VizError(f"{run.path}: the fit of Eq. (4) gives beta = {mu_fit.beta:.3g} <= 0; "
                               f"give --beta")
            beta = mu_fit.beta
    try:
        return FlowParams.from_degrees(h=run.h if h is None else h, d=run.d, theta=theta_deg,
                                       theta_r=theta_r, beta=beta,
                                       s=_solid_fraction(run) if s is None else s, rho=run.rho, g=run.g)
    except ValueError as e:
        raise VizError(f"{run.path}: theory parameters: {e}") from None


def _dem_v0(run: RunProfiles, t0: float, h: float):
    """DEM velocity profile at t0 as (depth, v) samples for theory.solve (None if at rest): the last profile
    dated at or before t0 (its sample-mean time), so that a time average whose interval reaches into the new phase
    (the first after the switch) is not taken as the state at the switch."""
    i = max(0, int(np.searchsorted(run.time, t0 + 1e-12 * max(abs(t0), 1.0), side="right")) - 1)
    v = run.field("velocity")[i]
    y = run.depth
    ok = np.isfinite(v) & (y >= 0) & (y < h * (1 - 1e-9))
    if ok.sum() < 2 or np.nanmax(np.abs(v[ok])) < 1e-9:
        return None
    return y[ok], v[ok]


def _solve(params, v0, t_min=0.0):
    from warpgran.theory import solve

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return solve(params, v0, tol=1e-3, t_min=t_min, n_max=512)


class PhasedTheory:
    """v(y, t) of Eq. (11) over a scene's slope schedule: phase 0 from rest at t = 0 (or from the
    given ``v0``), each later phase from the previous phase's profile at its start (or from the
    ``(depth, v)`` samples in ``v0_phases[i]``).  ``velocity(depth, t)``: depth [m] below the free
    surface, t [s] simulation time; ``h``, ``t1`` [s] of the first phase, ``params`` per phase."""

    def __init__(self, scene, *, theta_r: float, beta: float, h: float, s: float, t_end: float = math.inf,
                 v0=None, v0_phases: dict | None = None, d=None, rho=None, g=None):
        from warpgran.theory import FlowParams, t1

        sc = scene_dict(scene)
        self.h = float(h)
        self.phases = phases(sc, t_end if math.isfinite(t_end) else 1e300)
        d = float(d if d is not None else _sc(sc, "grains", "diameter"))
        rho = float(rho if rho is not None else _sc(sc, "grains", "density", 2500.0))
        g = float(g if g is not None else _sc(sc, "gravity", "g", 9.81))
        try:
            self.params = [FlowParams.from_degrees(h=self.h, d=d, theta=p.theta, theta_r=theta_r, beta=beta,
                                                   s=s, rho=rho, g=g) for p in self.phases]
        except ValueError as e:
            raise VizError(f"theory parameters: {e}") from None
        self.t1 = t1(self.params[0])
        self._v0 = {0: v0, **(v0_phases or {})}
        self._sol: dict = {}

    def solution(self, i: int):
        if i not in self._sol:
            v0 = self._v0.get(i)
            if v0 is None and i > 0:
                prev, ts = self.solution(i - 1), self.phases[i].t0 - self.phases[i - 1].t0
                v0 = (lambda y, _s=prev, _t=ts: _s.velocity(np.clip(y, 0.0, self.h), _t))
            self._sol[i] = _solve(self.params[i], v0)
        return self._sol[i]

    def phase_index(self, t: float) -> int:
        i = 0
        for k, p in enumerate(self.phases):
            if t >= p.t0:
                i = k
        return i

    def velocity(self, depth, t: float) -> np.ndarray:
        """v [m/s] at depths [m] (any shape) at one time t [s]."""
        i = self.phase_index(float(t))
        y = np.clip(np.asarray(depth, dtype=float), 0.0, self.h)
        return self.solution(i).velocity(y, max(float(t) - self.phases[i].t0, 0.0))

    def _series(self, what: str, depths, times) -> np.ndarray:
        y = np.clip(np.atleast_1d(np.asarray(depths, dtype=float)), 0.0, self.h)
        t = np.atleast_1d(np.asarray(times, dtype=float))
        out = np.zeros((t.size, y.size))
        for i, p in enumerate(self.phases):
            nxt = self.phases[i + 1].t0 if i + 1 < len(self.phases) else np.inf
            sel = (t >= (p.t0 if i else -np.inf)) & (t < nxt)
            if sel.any():
                f = getattr(self.solution(i), what)
                out[sel] = f(y[None, :], np.maximum(t[sel] - p.t0, 0.0)[:, None])
        return out

    def velocity_series(self, depths, times) -> np.ndarray:
        """v [m/s], shape (len(times), len(depths))."""
        return self._series("velocity", depths, times)

    def shear_rate_series(self, depths, times) -> np.ndarray:
        """gdot = -dv/dy [1/s], shape (len(times), len(depths))."""
        return self._series("shear_rate", depths, times)


def _run_theory(run: RunProfiles, *, theta_r=None, beta=None, s=None, h=None):
    """(PhasedTheory with DEM initial profiles per phase, MuIFit or None, theta_r [deg])."""
    ph = phases(run.scene, run.t_end)
    fit = None
    if theta_r is None or beta is None:
        fit = fit_mu_of_i(run, t_range=mu_t_range(run, ph[0]))
    p = flow_params(run, ph[0].theta, theta_r=theta_r, beta=beta, s=s, h=h, mu_fit=fit)
    thr = math.degrees(p.theta_r)
    v0s = {i: _dem_v0(run, q.t0, p.h) for i, q in enumerate(ph)}
    th = PhasedTheory(run.scene, theta_r=thr, beta=p.beta, h=p.h, s=p.s, t_end=run.t_end, d=p.d,
                      rho=p.rho, g=p.g, v0=v0s.pop(0), v0_phases={k: v for k, v in v0s.items() if v is not None})
    return th, fit, thr


# --------------------------------------------------------------------------------------------
# Plot helpers
# --------------------------------------------------------------------------------------------
def _figure(ncols=1, nrows=1, size=None):
    from matplotlib.figure import Figure

    fig = Figure(figsize=size or (5.0 * ncols, 4.0 * nrows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    return fig, list(axes)


def _save(fig, out):
    if out is not None:
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, format="png", dpi=120)
    return fig


def _depth_axis(ax):
    ax.set_ylabel("depth y below the free surface [m]")
    if not ax.yaxis_inverted():
        ax.invert_yaxis()


def _default_times(run, ph: Phase, n=4):
    sel = run.time[(run.time >= ph.t0) & (run.time <= ph.t1)]
    if sel.size == 0:
        return []
    idx = np.unique(np.linspace(0, sel.size - 1, n).round().astype(int))
    return [float(sel[i]) for i in idx]


def _stop_time(run: RunProfiles, ph: Phase) -> float:
    """First profile time in the phase when max_y v < 2 % of its value at the phase start (the
    phase end if the flow does not stop)."""
    if not run.has("velocity"):
        return ph.t1
    sel = np.nonzero((run.time >= ph.t0) & (run.time <= ph.t1))[0]
    if sel.size < 2:
        return ph.t1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        vmax = np.nanmax(np.abs(run.field("velocity")[sel]), axis=1)
    stopped = np.nonzero(vmax < 0.02 * vmax[0])[0]
    return float(run.time[sel[stopped[0]]]) if stopped.size and vmax[0] > 0 else ph.t1


def _decel_times(run: RunProfiles, ph: Phase, n=4):
    """n instants from the phase start to the stop (Fig. 4b), snapped to profile times."""
    ts = np.linspace(ph.t0, _stop_time(run, ph), n)
    return sorted({float(run.time[max(run.index(t), run.index_after(ph.t0))]) for t in ts})


def _phase_label(ph: Phase, theta_r: float | None) -> str:
    if theta_r is None:
        return f"theta = {ph.theta:g} deg"
    rel = ">" if ph.theta > theta_r else "<="
    return f"theta = {ph.theta:g} deg {rel} theta_r = {theta_r:.3g} deg"


# --------------------------------------------------------------------------------------------
# Fig. 2: solid fraction profiles
# --------------------------------------------------------------------------------------------
def fig2_solid_fraction(runs, *, times=None, out=None):
    """Fig. 2: solid fraction s(y) at several instants (default: flow start, mid acceleration,
    end of the first phase, mid second phase for a step schedule; else 4 instants)."""
    run = combine(runs)
    s = run.field("solid_fraction")
    err = run.error("solid_fraction")
    ph = phases(run.scene, run.t_end)
    labels = None
    if times is None:
        if len(ph) > 1:
            p0, p1 = ph[0], ph[1]
            start = p0.t0
            if run.has("velocity"):
                vmax = np.nanmax(np.abs(run.field("velocity")), axis=1)
                in0 = (run.time >= p0.t0) & (run.time < p0.t1)
                peak = np.nanmax(vmax[in0]) if in0.any() else 0.0
                moving = np.nonzero(in0 & (vmax > 0.05 * peak))[0]
                start = float(run.time[moving[0]]) if moving.size else p0.t0
            times = [start, 0.5 * (start + p0.t1), p0.t1, 0.5 * (p1.t0 + _stop_time(run, p1))]
            labels = ["flow starts", "mid acceleration", "steady flow", "mid deceleration"]
        else:
            times = _default_times(run, ph[0])
    if not times:
        raise VizError(f"{run.path}: no profile time to plot")
    fig, (ax,) = _figure(size=(5, 5))
    styles = ["-", ":", "--", "-."]
    for k, t in enumerate(times):
        i = run.index(t)
        lab = f"t = {run.time[i]:.3g} s" + (f" ({labels[k]})" if labels else "")
        ls = styles[k % len(styles)]
        if err is not None:
            ax.errorbar(s[i], run.depth, xerr=err[i], ls=ls, color="k", lw=1.2, elinewidth=0.6, capsize=1.5,
                        label=lab)
        else:
            ax.plot(s[i], run.depth, ls=ls, color="k", lw=1.2, label=lab)
    ax.set_xlabel("solid fraction s [-]")
    _depth_axis(ax)
    ax.set_title("Solid fraction profiles")
    ax.legend(fontsize="small")
    return _save(fig, out)


# --------------------------------------------------------------------------------------------
# Fig. 3: stresses against time, mu(I)
# --------------------------------------------------------------------------------------------
def fig3_stress(runs, *, out=None):
    """Fig. 3: (a) depth-averaged tau and N tan(theta) against t; (b) mu against I (depth-averaged
    over the core of the layer, first phase) with the fit of Eq. (4)."""
    run = combine(runs)
    ph = phases(run.scene, run.t_end)
    tau, tau_e = run.depth_average("shear_stress")
    n, n_e = run.depth_average("normal_stress")
    th = math.radians(ph[0].theta)
    fig, (a, b) = _figure(2, 1, size=(10, 4.2))
    t = run.time
    if tau_e is not None:
        a.errorbar(t, tau, yerr=tau_e, color="C3", lw=1.2, capsize=2, label="shear stress tau")
    else:
        a.plot(t, tau, color="C3", lw=1.2, label="shear stress tau")
    tn = math.tan(th)
    lab = f"normal stress N x tan(theta) = {tn:.2f} N" if tn > 0 else "normal stress N"
    fac = tn if tn > 0 else 1.0
    if n_e is not None:
        a.errorbar(t, fac * n, yerr=fac * n_e, color="C0", ls="--", lw=1.2, capsize=2, label=lab)
    else:
        a.plot(t, fac * n, color="C0", ls="--", lw=1.2, label=lab)
    for p in ph[1:]:
        a.axvline(p.t0, color="0.5", lw=0.8, ls=":")
    a.set_xlabel("t [s]")
    a.set_ylabel("depth-averaged stress [Pa]")
    a.set_title("(a) depth-averaged stresses")
    a.legend(fontsize="small")

    fit = fit_mu_of_i(run, t_range=mu_t_range(run, ph[0]))
    sc = b.scatter(fit.inertial_number, fit.friction, c=fit.t, cmap="viridis", s=14, label="DEM")
    fig.colorbar(sc, ax=b, label="t [s]")
    xs = np.linspace(0.0, float(np.max(fit.inertial_number)) * 1.05, 50)
    b.plot(xs, fit.tan_theta_r + fit.beta * xs, "k-",
           label=(f"Eq. (4), depth-averaged fit, t >= {fit.t_min:.3g} s:\ntan theta_r = {fit.tan_theta_r:.3g} +/- "
                  f"{fit.tan_theta_r_err:.2g}, beta = {fit.beta:.3g} +/- {fit.beta_err:.2g}"))
    if fit.t.size >= 2:
        i0, i1 = int(np.argmin(fit.t)), int(np.argmax(fit.t))
        b.annotate("", xy=(fit.inertial_number[i1], fit.friction[i1]),
                   xytext=(fit.inertial_number[i0], fit.friction[i0]),
                   arrowprops=dict(arrowstyle="->", color="0.4", lw=1.0))
    b.set_xlabel("inertial number I [-]")
    b.set_ylabel("friction coefficient mu = tau/N [-]")
    b.set_title(f"(b) mu(I), {ph[0].theta:g} deg, {CORE[0]:g}h <= y <= {CORE[1]:g}h")
    b.legend(fontsize="small")
    fig.fit = fit
    return _save(fig, out)


# --------------------------------------------------------------------------------------------
# Fig. 4: velocity profiles, DEM vs theory
# --------------------------------------------------------------------------------------------
def _theory_t1_times(th: PhasedTheory, ph: Phase, run: RunProfiles):
    """Fig. 4(a)-like times: 0.3, 0.8, 1.6 T1 after the phase start (those within the data)."""
    out = [ph.t0 + f * th.t1 for f in (0.3, 0.8, 1.6)]
    out = [t for t in out if t <= min(ph.t1, run.t_end)]
    return out or _default_times(run, ph)


def fig4_velocity_profiles(runs, *, times=None, theta_r=None, beta=None, s=None, h=None, out=None):
    """Fig. 4: v(y) at several times, DEM (solid, error bars) vs Eq. (11) (dashed), one panel per
    phase (acceleration, deceleration).  ``times``: absolute times [s] (default: 0.3, 0.8, 1.6 T1
    into an acceleration; 4 instants from the start of a deceleration to the stop); the steady
    (Bagnold) profile is added to an acceleration panel."""
    run = combine(runs)
    v = run.field("velocity")
    err = run.error("velocity")
    th, fit, thr = _run_theory(run, theta_r=theta_r, beta=beta, s=s, h=h)
    ph = [p for p in th.phases if p.t0 < run.t_end]
    fig, axes = _figure(len(ph), 1, size=(5.2 * len(ph), 4.6))
    yy = np.linspace(0.0, th.h, 200)
    for k, (ax, p) in enumerate(zip(axes, ph)):
        ts = [t for t in times if p.t0 <= t <= p.t1] if times is not None else (
            _theory_t1_times(th, p, run) if p.kind(thr) == "acceleration" else _decel_times(run, p))
        for j, t in enumerate(ts):
            i = run.index(t)
            tt = float(run.time[i])
            col = f"C{j}"
            lw = 0.8 + 0.6 * j
            dt_ = round(tt - p.t0, 9) + 0.0  # no "3.55e-15 s" from rounding, no "-0"
            lab = f"t - t0 = {dt_:.3g} s = {dt_ / th.t1:.2g} T1"
            if err is not None:
                ax.errorbar(v[i], run.depth, xerr=err[i], color=col, lw=lw, elinewidth=0.6, capsize=1.5,
                            label=f"DEM {lab}")
            else:
                ax.plot(v[i], run.depth, color=col, lw=lw, label=f"DEM {lab}")
            ax.plot(th.velocity(yy, tt), yy, color=col, lw=lw, ls="--")
        if p.kind(thr) == "acceleration":
            from warpgran.theory import steady_velocity

            ax.plot(steady_velocity(th.params[p.index], yy), yy, color="m", lw=1.5, label="steady state (Eq. 11a)")
        ax.plot([], [], "k--", label="theory, Eq. (11)")
        ax.set_xlabel("v [m s$^{-1}$]")
        _depth_axis(ax)
        ax.set_title(f"({'ab'[k] if k < 2 else k}) {p.kind(thr)}: {_phase_label(p, thr)}", fontsize="medium")
        ax.legend(fontsize="x-small")
    fig.theory = th
    return _save(fig, out)


# --------------------------------------------------------------------------------------------
# Fig. 5: velocity at several depths against time
# --------------------------------------------------------------------------------------------
def fig5_velocity_time(runs, *, depths=None, theta_r=None, beta=None, s=None, h=None, out=None):
    """Fig. 5: v(t) at several depths (default 0.03, 0.34, 0.59, 0.84, 0.97 h, as the paper's
    0.3 ... 9.3 m of 9.6 m), DEM (solid, error bars) vs Eq. (11) (dashed), one panel per phase;
    time is counted from the start of each phase."""
    run = combine(runs)
    v = run.field("velocity")
    err = run.error("velocity")
    th, fit, thr = _run_theory(run, theta_r=theta_r, beta=beta, s=s, h=h)
    if depths is None:
        depths = [f * th.h for f in (0.03, 0.34, 0.59, 0.84, 0.97)]
    ph = [p for p in th.phases if p.t0 < run.t_end]
    fig, axes = _figure(len(ph), 1, size=(5.2 * len(ph), 4.4))
    for k, (ax, p) in enumerate(zip(axes, ph)):
        sel = (run.time >= p.t0) & (run.time <= p.t1)
        t = run.time[sel]
        t_hi = min(p.t1, run.t_end)  # the phase's own theory up to (not at) its end: t1 starts the next phase
        tt = np.linspace(p.t0, t_hi - 1e-9 * max(abs(t_hi), 1.0), 200)
        every = max(1, t.size // 15)
        for j, y in enumerate(depths):
            b = run.depth_index(y)
            col = f"C{j}"
            lab = f"y = {run.depth[b]:.3g} m"
            if err is not None:
                ax.errorbar(t - p.t0, v[sel, b], yerr=err[sel, b], errorevery=every, color=col, lw=1.2,
                            capsize=2, label=lab)
            else:
                ax.plot(t - p.t0, v[sel, b], color=col, lw=1.2, label=lab)
            ax.plot(tt - p.t0, th.velocity_series([run.depth[b]], tt)[:, 0], color=col, ls="--", lw=1.0)
        ax.plot([], [], "k--", label="theory, Eq. (11)")
        ax.set_xlabel(f"t - t0 [s] (t0 = {p.t0:.3g} s)")
        ax.set_ylabel("v [m s$^{-1}$]")
        ax.set_title(f"({'ab'[k] if k < 2 else k}) {p.kind(thr)}: {_phase_label(p, thr)}", fontsize="medium")
        ax.legend(fontsize="x-small")
    fig.theory = th
    return _save(fig, out)


# --------------------------------------------------------------------------------------------
# Fig. 6: T1 measured vs predicted
# --------------------------------------------------------------------------------------------
def measured_t1(run, *, theta_r=None, beta=None, s=None, h=None) -> dict:
    """T1 of a run's acceleration phase: measured (exponential fit) and predicted (Eq. 13), see
    the module doc.  Returns dict(t1_measured, t1_measured_err, t1_predicted, t1_predicted_err,
    theta, h, d, beta, path)."""
    from warpgran.theory import fit_exponential_t1, t1 as t1_of

    run = combine(run)
    ph = phases(run.scene, run.t_end)[0]
    fit = None
    if theta_r is None or beta is None:
        fit = fit_mu_of_i(run, t_range=mu_t_range(run, ph))
    p = flow_params(run, ph.theta, theta_r=theta_r, beta=beta, s=s, h=h, mu_fit=fit)
    if not p.accelerating:
        raise VizError(f"{run.path}: the first phase (theta = {ph.theta:g} deg) does not accelerate "
                       f"(theta_r = {math.degrees(p.theta_r):.3g} deg): no T1 to measure")
    pred = t1_of(p)
    beta_err = fit.beta_err if (fit is not None and beta is None) else 0.0
    sel = (run.time >= ph.t0) & (run.time <= ph.t1)
    t = run.time[sel] - ph.t0
    cols = run.mask(*CORE)
    v = run.field("velocity")[sel][:, cols]
    ok = np.all(np.isfinite(v), axis=0)
    v = v[:, ok]
    if v.shape[1] == 0 or t.size < 5:
        raise VizError(f"{run.path}: too few velocity samples in the acceleration phase to fit T1")
    try:
        ef = fit_exponential_t1(t, v, None, t_min=0.25 * pred, t_max=float(t[-1]))
    except ValueError as e:
        raise VizError(f"{run.path}: T1 fit: {e}") from None
    return dict(t1_measured=float(ef.t1), t1_measured_err=float(ef.t1_err), t1_window=(ef.t_min, ef.t_max),
                t1_predicted=float(pred),
                t1_predicted_err=float(pred * beta_err / p.beta), theta=ph.theta, h=p.h, d=p.d, beta=p.beta,
                path=run.path)


def read_study(path) -> list[dict]:
    """Rows of a study table (.json, .csv or .h5; see the module doc)."""
    path = Path(path)
    if not path.exists():
        raise VizError(f"{path}: no such study file")
    suf = path.suffix.lower()
    if suf == ".json":
        data = json.loads(path.read_text())
        rows = data.get("runs", data.get("rows")) if isinstance(data, dict) else data
        if not isinstance(rows, list):
            raise VizError(f"{path}: a JSON list of rows, or {{\"runs\": [...]}}, expected")
    elif suf == ".csv":
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    elif suf in (".h5", ".hdf5"):
        with _open(path) as f:
            g = f["study"] if "study" in f else f
            cols = {k: g[k][()] for k in g if isinstance(g[k], h5py.Dataset)}
        n = len(next(iter(cols.values()))) if cols else 0
        rows = [{k: (c[i].decode() if isinstance(c[i], bytes) else c[i]) for k, c in cols.items()} for i in range(n)]
    else:
        raise VizError(f"{path}: study tables are .json, .csv or .h5")
    out = []
    for r in rows:
        if r.get("fitted") in (False, "False", "false", 0):  # a run a study did not fit (not steady, failed)
            continue
        for req in ("t1_measured", "t1_predicted"):
            if req not in r or r[req] in ("", None):
                raise VizError(f"{path}: column {req} is missing")
        groups = r.get("groups") if isinstance(r.get("groups"), list) and r.get("groups") else [r.get("group")]
        for g in groups:  # a run in several groups of a study (e.g. variable h and variable d) is drawn in each
            out.append(dict(t1_measured=float(r["t1_measured"]), t1_predicted=float(r["t1_predicted"]),
                            t1_measured_err=float(r.get("t1_measured_err") or 0.0),
                            t1_predicted_err=float(r.get("t1_predicted_err") or 0.0),
                            group=str(g or path.stem)))
    return out


def fig6_t1(runs=(), *, studies=(), theta_r=None, beta=None, out=None):
    """Fig. 6: T1 measured against T1 predicted by Eq. (13), from run files (one point each; those
    without /profiles or without an acceleration phase are skipped with a warning) and study
    tables; the line is measured = predicted."""
    if isinstance(runs, (str, Path, RunProfiles)):
        runs = [runs]
    if isinstance(studies, (str, Path)):
        studies = [studies]
    points, skipped = [], []
    for r in runs:
        try:
            row = measured_t1(r, theta_r=theta_r, beta=beta)
        except VizError as e:
            skipped.append(str(e))
            warnings.warn(f"Fig. 6: skipped: {e}", RuntimeWarning, stacklevel=2)
            continue
        row["group"] = "simulation (runs)"
        points.append(row)
    for sp in studies:
        points.extend(read_study(sp))
    if not points:
        raise VizError("Fig. 6: no T1 point: " + ("; ".join(skipped) if skipped else
                                                 "give --run RUN.h5 and/or --study TABLE"))
    fig, (ax,) = _figure(size=(5, 5))
    groups = list(dict.fromkeys(p["group"] for p in points))
    markers = "osv^Dp*"
    # the paper's symbols: squares variable h, circles variable d, triangles variable theta
    paper = {"variable h": "s", "variable d": "o", "variable theta": "^"}
    for k, gname in enumerate(groups):
        ps = [p for p in points if p["group"] == gname]
        mk = next((m for key, m in paper.items() if key in gname.lower()), markers[k % len(markers)])
        ax.errorbar([p["t1_predicted"] for p in ps], [p["t1_measured"] for p in ps],
                    xerr=[p["t1_predicted_err"] for p in ps], yerr=[p["t1_measured_err"] for p in ps],
                    ls="none", marker=mk, mfc="none", capsize=2, label=gname)
    hi = 1.1 * max(max(p["t1_predicted"] + p["t1_predicted_err"], p["t1_measured"] + p["t1_measured_err"])
                   for p in points)
    ax.plot([0, hi], [0, hi], "k-", lw=1.0, label="prediction, Eq. (13)")
    ax.set_xlim(0, hi)
    ax.set_ylim(0, hi)
    ax.set_xlabel("T1 predicted by Eq. (13) [s]")
    ax.set_ylabel("T1 measured [s]")
    ax.set_title("Scaling of T1")
    ax.legend(fontsize="small")
    fig.points = points
    return _save(fig, out)


FIGURES = {
    "2": fig2_solid_fraction,
    "3": fig3_stress,
    "4": fig4_velocity_profiles,
    "5": fig5_velocity_time,
    "6": fig6_t1,
}


def make_figure(name, runs=(), *, out=None, studies=(), **kw):
    """Figure ``name`` ("2".."6", or "fig2" ...) from run files (and, for 6, study tables)."""
    key = str(name).lower().removeprefix("fig").removeprefix(".")
    if key not in FIGURES:
        raise VizError(f"figure {name!r}: one of " + ", ".join(FIGURES))
    kw = {k: v for k, v in kw.items() if v is not None}
    if key == "6":
        return fig6_t1(runs, studies=studies, out=out, **{k: kw[k] for k in ("theta_r", "beta") if k in kw})
    allowed = {"2": ("times",), "3": (), "4": ("times", "theta_r", "beta", "s", "h"),
               "5": ("depths", "theta_r", "beta", "s", "h")}[key]
    extra = set(kw) - set(allowed)
    if extra:
        raise VizError(f"figure {key}: option(s) {', '.join(sorted(extra))} do not apply")
    if "times" in kw or "depths" in kw:
        runs = combine(runs)
        check_in_run(runs, times=kw.get("times"), depths=kw.get("depths"))
    return FIGURES[key](runs, out=out, **kw)


def check_in_run(run: RunProfiles, *, times=None, depths=None) -> None:
    """VizError naming the first of ``times`` [s] outside the run's profile times, or of ``depths`` [m] outside
    [0, h] (the layer below the free surface)."""
    t0, t1 = (float(run.time[0]), float(run.time[-1])) if run.time.size else (0.0, 0.0)
    tol = 1e-9 * max(abs(t1), 1.0)
    for t in times or ():
        if not (t0 - tol <= t <= t1 + tol):
            raise VizError(f"--times {t:g}: outside the run's profiles ({t0:.6g} .. {t1:.6g} s in {run.path})")
    for y in depths or ():
        if not (0.0 <= y <= run.h):
            raise VizError(f"--depths {y:g}: outside the layer (0 .. h = {run.h:.6g} m below the free surface "
                           f"in {run.path})")
