"""Analytic series solution of Parez, Aharonov & Toussaint, PRE 93, 042902 (2016).

Geometry and notation (SI units throughout)
-------------------------------------------
* ``y`` [m] is the depth below the free surface (pointing down), ``0 <= y <= h``.
* ``v(y, t)`` [m/s] is the velocity along the slope, ``t`` [s] the time.
* ``s`` is the solid fraction, ``rho`` [kg/m^3] the grain density, ``d`` [m] the grain
  size, ``beta`` and ``theta_r`` the parameters of the linear mu(I) law, Eq. (4).

Equations (the numbers are those of the paper)
----------------------------------------------
Eq. (1)  s rho dv/dt = s rho g sin(theta) - d tau/dy
Eq. (2)  I = gdot d / sqrt(N/rho),  N = s rho g cos(theta) y   (lithostatic)
Eq. (3)  gdot = -dv/dy
Eq. (4)  mu = tau/N = tan(theta_r) + beta I
Eq. (5)  tau = tan(theta_r) s rho g cos(theta) y + rho beta d sqrt(s g cos(theta) y) gdot
         (from (2),(4): beta I N = beta d gdot N / sqrt(N/rho) = beta d gdot sqrt(rho N))
Eq. (6)  d gdot/dt = D d^2(sqrt(y) gdot)/dy^2,   D = beta d sqrt(g cos(theta)/s)  [m^1.5/s]
         (-d/dy of (1) with (5); the sin(theta) and tan(theta_r) terms are uniform in y.)

Separation of variables, gdot = p(t) q(y) with p ~ exp(-t/T), gives
d^2(sqrt(y) q)/dy^2 = -q/(D T); with u = sqrt(y) q this is u'' + (1/(D T)) y^(-1/2) u = 0,
whose solution regular at the surface is u = sqrt(y) J_{2/3}(kappa (y/h)^{3/4}) with

Eq. (10) kappa = (4/3) (s h^3 / (T^2 beta^2 d^2 g cos(theta)))^(1/4)
         (equivalently T = (16/(9 kappa^2)) h^1.5 / D, which is Eq. (13) below).

Velocity modes.  With z = kappa (y/h)^{3/4} and d/dz[z^nu J_nu(z)] = z^nu J_{nu-1}(z):

    d/dy[ sqrt(y) J_{2/3}(z) ] = (3 / (4 sqrt(h))) kappa^(2/3) * z^(1/3) J_{-1/3}(z).   (*)

Hence Eq. (11), v = (2/3) b* (h^1.5 - y^1.5) + (16/9) h^2 sum b_n/kappa_n^2 d/dy[...] e^(-t/T_n),
is evaluated here as

    v = v_inf(y) + sum_n (4/3) h^1.5 b_n kappa_n^(-4/3) P(z_n) e^(-t/T_n),  P(z) = z^(1/3) J_{-1/3}(z),

and the base condition v(h, t) = 0 (Eq. 7b, first half of Eq. 13) becomes J_{-1/3}(kappa_n) = 0.

NOTE on Eq. (13) (text vs derivation): the paper's sentence "kappa_n are points where the
function sqrt(z) J_{2/3}(z) has an extreme value" is not what Eq. (13) itself says.  The
condition d/dy[sqrt(y) J_{2/3}(kappa (y/h)^{3/4})] = 0 at y = h is, by (*), J_{-1/3}(kappa) = 0,
i.e. kappa_n are the extrema of z^(2/3) J_{2/3}(z) (not of sqrt(z) J_{2/3}(z)).  The zeros of
J_{-1/3} are 1.8664, 4.9879, 8.1243, ..., which reproduce Table I (1.87, 4.99, 8.12); the extrema
of sqrt(z) J_{2/3}(z) are 1.7717, 4.9542, 8.1037 and do not.  We follow the derivation.

Orthogonality (Appendix, Eq. A6), with x = y/h:
    int_0^1 sqrt(x) J_{2/3}(kappa_n x^.75) J_{2/3}(kappa_m x^.75) dx = delta_nm (2/3) J_{2/3}(kappa_n)^2
(the closed-form norm follows from int_0^a z J_nu^2 dz = a^2/2 [J_nu'^2 + (1 - nu^2/a^2) J_nu^2] at
a zero of J_{nu-1}).

Weights, Eq. (14), integrated by parts so that v0 need not be differentiated (uses v0(h) = 0):
    b_n = [ int_0^h v0(y) phi_n(y) dy - b* int_0^h y q_n dy ] / ( sqrt(h) int_0^h q_n^2 sqrt(y) dy )
with phi_n = d/dy[sqrt(y) q_n], q_n = J_{2/3}(kappa_n (y/h)^{3/4}); the b* term is absent for
theta <= theta_r (Eq. 14b).  Closed forms: int_0^h y q_n dy = (4/3) h^2 J_{5/3}(kappa_n)/kappa_n and
sqrt(h) int_0^h q_n^2 sqrt(y) dy = (2/3) h^2 J_{2/3}(kappa_n)^2.

Normalisation of Table I.  Because Eq. (9) carries a factor sqrt(h) in front of the sum, b_n has the
same units as b* (m^-1/2 s^-1) and b_n/b* is a pure number independent of h, d, theta, s, beta:
    b^a_n / b* = -2 J_{5/3}(kappa_n) / (kappa_n J_{2/3}(kappa_n)^2) = -8/(3 kappa_n^2 J_{2/3}(kappa_n))
(v0 = 0, the last form uses J_{-1/3}(kappa_n) = 0) = -1.3008, +0.2996, -0.1443, ... and
b^d_n = -b^a_n, where for b^d the "b*" is the one of the initial steady profile
v0 = (2/3) b* (h^1.5 - y^1.5) (the decelerating slope itself has no steady state).  This is
exactly Table I, so "b_n/b*" in the table is b_n divided by b* with the sqrt(h) of Eq. (9) kept
outside the sum.

Time constants, Eq. (13): T_n = (16 sqrt(s) / (9 kappa_n^2)) h^1.5 / (beta d sqrt(g cos(theta))).
16/(9 kappa_1^2) = 0.5104; the Conclusion's "T1 = 0.5 s h^3/2/(beta d sqrt(g cos theta))" is this
with the prefactor rounded to 0.5 and the square root on s lost in the text copy (T1 ~ sqrt(s)).

Branches.  theta > theta_r: Eq. (11a), no locking.  theta <= theta_r: Eq. (11b),
v = -a t + series with a = g cos(theta) (tan(theta_r) - tan(theta)) >= 0, valid while v > 0; a
layer locks (v = 0 for ever after) at the first time its velocity reaches zero.  At
theta == theta_r exactly b* = 0 and a = 0, both formulae coincide, and branch (b) (with locking)
is used; no division by (theta - theta_r) occurs anywhere.

Caveat on Eq. (11b) + locking (checked against :mod:`warpgran.theory.fd`).  Every series term
vanishes at y = h but the -a t term does not: Eq. (11b) as printed solves Eqs. (1), (5) with the
base moving at v(h, t) = -a t, not with the no-slip condition (7b) (the finite-volume solver with
that base motion reproduces it to 3e-5).  The paper restores v = 0 by clipping wherever (11b) is
negative.  The clipped profile has a kink at the lock front (the locked layer must carry
tau = tan(theta_r) N + rho beta d sqrt(s g cos(theta) y) gdot_f, more than the dynamic threshold) and
its front leaves the base at t = 0+.  Integrating Eqs. (1), (5) with no slip and the rule "a layer
whose velocity reaches 0 stays at rest" gives a different, grid-converged answer: a diffusive
boundary layer first forms at the base, the deep layers stop later and run faster meanwhile (for
the 9.6 m chute of Fig. 4b decelerating on theta = 0: by up to 6.2% of the initial surface speed,
near y = 7.4 m at t = 2.6 s; lock time at y = 8.64 m 2.77 s instead of 1.20 s), while the upper
layers and the stopping time of the surface (7.64 s vs 7.60 s) agree.  This module implements
the paper's rule; :func:`warpgran.theory.fd.solve_fd` gives the no-slip one.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from typing import Callable

import numpy as np
from scipy.optimize import brentq
from scipy.special import gamma, jv, roots_legendre

__all__ = [
    "FlowParams",
    "kappa",
    "time_constants",
    "t1",
    "t1_prefactor",
    "b_star",
    "deceleration",
    "steady_velocity",
    "mode_weights",
    "table_one",
    "Solution",
    "solve",
    "velocity_first_order",
]

NU = 2.0 / 3.0  # order of the Bessel function of Eq. (9)
#: max_z |z^(1/3) J_{-1/3}(z)|, attained at z = 0; bounds every velocity mode shape.
P_MAX = 2.0 ** (1.0 / 3.0) / gamma(2.0 / 3.0)


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------
def _check(name: str, value, ok: Callable[[float], bool], rng: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number with {rng}; got {name}={value!r}") from None
    if not ok(x):  # NaN fails every comparison and lands here too
        raise ValueError(f"{name} must satisfy {rng}; got {name}={x!r}")
    return x


@dataclasses.dataclass(frozen=True)
class FlowParams:
    """Parameters of the uniform chute flow (SI units, angles in radians).

    h        flow thickness [m], h > 0
    d        grain size [m], d > 0
    theta    slope angle [rad], 0 <= theta < pi/2
    theta_r  dynamic angle of repose of Eq. (4) [rad], 0 < theta_r < pi/2
    beta     slope of the linear mu(I) law, Eq. (4) [-], beta > 0
    s        solid fraction [-], 0 < s < 1
    rho      grain density [kg/m^3], rho > 0 (only the stresses depend on it)
    g        gravitational acceleration [m/s^2], g > 0 (default 9.81; the paper uses 9.8 in
             Sec. IV.C, which changes T1 by 0.05%)
    """

    h: float
    d: float
    theta: float
    theta_r: float
    beta: float
    s: float
    rho: float = 2500.0
    g: float = 9.81

    def __post_init__(self):
        half_pi = math.pi / 2
        checks = {
            "h": (lambda x: x > 0 and math.isfinite(x), "h > 0 [m]"),
            "d": (lambda x: x > 0 and math.isfinite(x), "d > 0 [m]"),
            "theta": (lambda x: 0 <= x < half_pi, "0 <= theta < pi/2 [rad]"),
            "theta_r": (lambda x: 0 < x < half_pi, "0 < theta_r < pi/2 [rad]"),
            "beta": (lambda x: x > 0 and math.isfinite(x), "beta > 0"),
            "s": (lambda x: 0 < x < 1, "0 < s < 1"),
            "rho": (lambda x: x > 0 and math.isfinite(x), "rho > 0 [kg/m^3]"),
            "g": (lambda x: x > 0 and math.isfinite(x), "g > 0 [m/s^2]"),
        }
        for name, (ok, rng) in checks.items():
            object.__setattr__(self, name, _check(name, getattr(self, name), ok, rng))

    @classmethod
    def from_degrees(cls, h, d, theta, theta_r, beta, s, rho=2500.0, g=9.81) -> "FlowParams":
        """Same as the constructor but with ``theta`` and ``theta_r`` in degrees."""
        th = _check("theta", theta, lambda x: 0 <= x < 90, "0 <= theta < 90 [deg]")
        thr = _check("theta_r", theta_r, lambda x: 0 < x < 90, "0 < theta_r < 90 [deg]")
        return cls(h=h, d=d, theta=math.radians(th), theta_r=math.radians(thr), beta=beta, s=s,
                   rho=rho, g=g)

    @property
    def accelerating(self) -> bool:
        """True for branch (a) of Eqs. (9), (11), (14) (theta > theta_r); theta == theta_r is (b)."""
        return self.theta > self.theta_r


# --------------------------------------------------------------------------------------------
# Eigenvalues, time constants, b*
# --------------------------------------------------------------------------------------------
def _j_m13(z):
    return jv(-1.0 / 3.0, z)


@functools.lru_cache(maxsize=16)
def _kappa_cached(n_modes: int) -> tuple:
    # Eq. (13): kappa_n are the zeros of J_{-1/3} (see the module docstring).  Consecutive zeros
    # are ~pi apart (McMahon: kappa_n ~ (n - 5/12) pi), so a scan with step 0.05 brackets each
    # one exactly once; brentq refines to machine precision.
    z = np.arange(0.5, (n_modes + 1.5) * math.pi, 0.05)
    f = _j_m13(z)
    idx = np.nonzero(np.signbit(f[:-1]) != np.signbit(f[1:]))[0][:n_modes]
    roots = tuple(brentq(_j_m13, z[i], z[i + 1], xtol=1e-15, rtol=8.9e-16, maxiter=200)
                  for i in idx)
    if len(roots) != n_modes:  # pragma: no cover - the scan range always suffices
        raise RuntimeError("root bracketing failed")
    return roots


def kappa(n_modes: int) -> np.ndarray:
    """First ``n_modes`` eigenvalues kappa_n of Eq. (13) (dimensionless), to ~1e-15.

    kappa_n is the n-th positive zero of J_{-1/3}, i.e. d/dy[sqrt(y) J_{2/3}(kappa (y/h)^(3/4))] = 0
    at y = h.  Table I: 1.87, 4.99, 8.12.
    """
    n = int(n_modes)
    if n < 1:
        raise ValueError(f"n_modes must satisfy n_modes >= 1; got n_modes={n_modes!r}")
    return np.array(_kappa_cached(n))


def t1_prefactor() -> float:
    """16/(9 kappa_1^2) = 0.51038 of Eq. (13); the Conclusion rounds it to 0.5."""
    return 16.0 / (9.0 * kappa(1)[0] ** 2)


def _diffusivity(p: FlowParams) -> float:
    """D = beta d sqrt(g cos(theta)/s) [m^1.5/s] of Eq. (6)."""
    return p.beta * p.d * math.sqrt(p.g * math.cos(p.theta) / p.s)


def time_constants(params: FlowParams, n_modes: int) -> np.ndarray:
    """T_n [s], Eq. (13): T_n = 16 sqrt(s) h^1.5 / (9 kappa_n^2 beta d sqrt(g cos(theta)))."""
    k = kappa(n_modes)
    return 16.0 / (9.0 * k ** 2) * params.h ** 1.5 / _diffusivity(params)


def t1(params: FlowParams) -> float:
    """T1 [s], the longest time constant of Eq. (13) (~0.51 sqrt(s) h^1.5/(beta d sqrt(g cos)))."""
    return float(time_constants(params, 1)[0])


def b_star(params: FlowParams) -> float:
    """b* [m^-1/2 s^-1] of Eq. (12): sqrt(s g cos(theta)) (tan(theta) - tan(theta_r)) / (beta d).

    Steady shear rate gdot = b* sqrt(y).  Returned as given by Eq. (12) for any angle: it is 0 at
    theta == theta_r and negative (physically unused: no steady flow) for theta < theta_r.
    """
    p = params
    return math.sqrt(p.s * p.g * math.cos(p.theta)) * (math.tan(p.theta) - math.tan(p.theta_r)) / (
        p.beta * p.d)


def deceleration(params: FlowParams) -> float:
    """a = g cos(theta) (tan(theta_r) - tan(theta)) [m/s^2], the uniform deceleration of Eq. (11b).

    Returns 0 for theta >= theta_r (branch (a) has no such term; at theta == theta_r it vanishes).
    """
    p = params
    if p.theta >= p.theta_r:
        return 0.0
    return p.g * math.cos(p.theta) * (math.tan(p.theta_r) - math.tan(p.theta))


def steady_velocity(params: FlowParams, y) -> np.ndarray:
    """Bagnold profile v_inf = (2/3) b* (h^1.5 - y^1.5) [m/s] (first term of Eq. 11a).

    Zero for theta <= theta_r (the flow comes to rest).
    """
    y = np.asarray(y, dtype=float)
    if not params.accelerating:
        return np.zeros_like(y)
    return (2.0 / 3.0) * b_star(params) * (params.h ** 1.5 - np.clip(y, 0.0, None) ** 1.5)


# --------------------------------------------------------------------------------------------
# Regular Bessel combinations
# --------------------------------------------------------------------------------------------
def _zmnu_jnu(nu: float, z):
    """z^(-nu) J_nu(z), regular at z = 0 (power series below z = 2, scipy above)."""
    z = np.asarray(z, dtype=float)
    out = np.empty_like(z)
    small = z < 2.0
    if np.any(small):
        zz = -(z[small] ** 2) / 4.0
        term = np.full_like(zz, 2.0 ** (-nu) / gamma(nu + 1.0))
        acc = term.copy()
        for k in range(1, 30):
            term = term * zz / (k * (k + nu))
            acc += term
        out[small] = acc
    big = ~small
    if np.any(big):
        out[big] = z[big] ** (-nu) * jv(nu, z[big])
    return out


def _P(z):
    """P(z) = z^(1/3) J_{-1/3}(z): velocity mode shape; |P| <= P(0) = P_MAX."""
    return _zmnu_jnu(-1.0 / 3.0, z)


def _Q(z):
    """Q(z) = z^(-2/3) J_{2/3}(z): shear-rate mode shape divided by sqrt(y) (up to constants)."""
    return _zmnu_jnu(NU, z)


# --------------------------------------------------------------------------------------------
# Initial profile and the projection of Eq. (14)
# --------------------------------------------------------------------------------------------
class _V0:
    """Normalised initial profile: a vectorised callable on [0, h] plus quadrature breakpoints."""

    def __init__(self, params: FlowParams, v0):
        h = params.h
        self.breaks = None
        if v0 is None:
            self.f = lambda y: np.zeros_like(np.asarray(y, dtype=float))
            self.is_zero = True
        elif callable(v0):
            def f(y, _v0=v0):
                y = np.asarray(y, dtype=float)
                out = np.asarray(_v0(y), dtype=float)
                return np.broadcast_to(out, y.shape).astype(float)
            self.f = f
            self.is_zero = False
        else:
            try:
                ys, vs = v0
                ys = np.asarray(ys, dtype=float).ravel()
                vs = np.asarray(vs, dtype=float).ravel()
            except (TypeError, ValueError):
                raise ValueError("v0 must be None, a callable v0(y) or a pair (y, v) of arrays"
                                 ) from None
            if ys.size != vs.size or ys.size < 2:
                raise ValueError(f"v0 samples must be two arrays of equal length >= 2; got "
                                 f"{ys.size} depths and {vs.size} velocities")
            if not (np.all(np.isfinite(ys)) and np.all(np.isfinite(vs))):
                raise ValueError("v0 samples must be finite")
            order = np.argsort(ys)
            ys, vs = ys[order], vs[order]
            if np.any(np.diff(ys) <= 0):
                raise ValueError("v0 sample depths must be distinct")
            if ys[0] < -1e-12 * h or ys[-1] > h * (1 + 1e-12):
                raise ValueError(f"v0 sample depths must lie in [0, h] = [0, {h}] m; got "
                                 f"[{ys[0]}, {ys[-1]}]")
            ys = np.clip(ys, 0.0, h)
            if ys[-1] < h:  # append the no-slip base point of Eq. (7b)
                ys, vs = np.append(ys, h), np.append(vs, 0.0)
            # piecewise linear; constant extrapolation between y = 0 and the first sample
            self.f = lambda y, _y=ys, _v=vs: np.interp(np.asarray(y, dtype=float), _y, _v)
            self.breaks = ys
            self.is_zero = bool(np.all(vs == 0))
        yy = np.linspace(0.0, h, 2001)
        vals = self.f(yy)
        if not np.all(np.isfinite(vals)):
            raise ValueError("v0(y) must be finite on [0, h]")
        self.vmax = float(np.max(np.abs(vals)))
        vh = float(self.f(np.array([h]))[0])
        if abs(vh) > 1e-6 * self.vmax + 1e-300:
            raise ValueError(f"v0 must vanish at the base (Eq. 7b, v(h)=0); got v0(h)={vh!r} m/s")


@functools.lru_cache(maxsize=64)
def _gauss_legendre(m: int):
    return roots_legendre(m)


def _quadrature(breaks_u, n_base: int):
    """Composite Gauss-Legendre nodes/weights on u in [0, 1] (u = sqrt(y/h))."""
    edges = np.array([0.0, 1.0]) if breaks_u is None else np.unique(np.r_[0.0, breaks_u, 1.0])
    us, ws = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        if b <= a:
            continue
        m = max(8, int(math.ceil(n_base * (b - a))) + 8)
        xg, wg = _gauss_legendre(m)
        us.append(0.5 * (b - a) * xg + 0.5 * (a + b))
        ws.append(0.5 * (b - a) * wg)
    return np.concatenate(us), np.concatenate(ws)


def _project(h: float, kap: np.ndarray, v0: _V0, bstar: float) -> np.ndarray:
    """b_n of Eq. (14) (by parts, see module docstring) for the given kappa_n [m^-1/2 s^-1]."""
    # Closed forms: int_0^h y q_n dy = (4/3) h^2 J_{5/3}(k)/k ; denominator (2/3) h^2 J_{2/3}(k)^2.
    denom = (2.0 / 3.0) * h ** 2 * jv(NU, kap) ** 2
    num = -bstar * (4.0 / 3.0) * h ** 2 * jv(5.0 / 3.0, kap) / kap if bstar != 0.0 else 0.0 * kap
    if not v0.is_zero:
        # int_0^h v0 phi_n dy = (3/4) sqrt(h) kappa^(2/3) int_0^1 v0(h x) P(kappa x^.75) dx,
        # with x = u^2 (dx = 2u du) so that every integrand is smooth in u.
        bu = None if v0.breaks is None else np.sqrt(v0.breaks / h)
        u, w = _quadrature(bu, 48 + int(math.ceil(1.5 * kap[-1])))
        x = u * u
        wv = w * 2.0 * u * v0.f(h * x)
        x34 = x ** 0.75
        integ = np.empty_like(kap)
        for i0 in range(0, kap.size, 128):  # chunk over modes to bound memory
            kk = kap[i0:i0 + 128]
            integ[i0:i0 + 128] = wv @ _P(x34[:, None] * kk[None, :])
        num = num + 0.75 * math.sqrt(h) * kap ** (2.0 / 3.0) * integ
    return num / denom


def mode_weights(params: FlowParams, v0=None, n_modes: int = 3) -> np.ndarray:
    """Weights b_n [m^-1/2 s^-1] of Eq. (9)/(11), from Eq. (14), for the first n_modes modes.

    v0: initial velocity [m/s]: None (rest), a vectorised callable v0(y) on [0, h], or sampled
    data ``(y_samples, v_samples)`` (piecewise-linear interpolation; the base point (h, 0) is
    appended if missing, constant extrapolation above the shallowest sample).  v0(h) must be 0.
    Branch (14a) (with the b* term) for theta > theta_r, (14b) otherwise.
    """
    p = params
    bs = b_star(p) if p.accelerating else 0.0
    return _project(p.h, kappa(n_modes), _V0(p, v0), bs)


def table_one(n_modes: int = 3) -> dict:
    """Universal numbers of Table I for the first n_modes modes.

    Returns a dict of arrays: ``kappa``, ``T_ratio`` (T_n/T1 = kappa_1^2/kappa_n^2),
    ``b_a`` (b_n/b* for v0 = 0, accelerating) and ``b_d`` (b_n/b* for v0 = (2/3) b* (h^1.5 - y^1.5),
    decelerating, b* being that of the initial steady profile).  The weights are computed by the
    same projection as :func:`mode_weights`, on h = 1 with b* = 1.
    """
    k = kappa(n_modes)
    unit = FlowParams(h=1.0, d=1.0, theta=0.5, theta_r=0.25, beta=1.0, s=0.5)
    b_a = _project(1.0, k, _V0(unit, None), 1.0)
    b_d = _project(1.0, k, _V0(unit, lambda y: (2.0 / 3.0) * (1.0 - y ** 1.5)), 0.0)
    return {"kappa": k, "T_ratio": k[0] ** 2 / k ** 2, "b_a": b_a, "b_d": b_d}


# --------------------------------------------------------------------------------------------
# The solution object
# --------------------------------------------------------------------------------------------
def _as_yt(params: FlowParams, y, t):
    y, t = np.broadcast_arrays(np.asarray(y, dtype=float), np.asarray(t, dtype=float))
    h = params.h
    if np.any(~np.isfinite(y)) or np.any(y < -1e-12 * h) or np.any(y > h * (1 + 1e-12)):
        raise ValueError(f"y must lie in [0, h] = [0, {h}] m")
    if np.any(~np.isfinite(t)) or np.any(t < 0):
        raise ValueError("t must be finite and >= 0 s")
    return np.clip(y, 0.0, h), t


class Solution:
    """Series solution Eqs. (9)-(14) for one set of parameters and one initial profile.

    Attributes: ``params``, ``n_modes`` (number of series terms used), ``kappa``, ``T`` (T_n [s]),
    ``b`` (b_n [m^-1/2 s^-1]), ``b_star``, ``deceleration`` (a [m/s^2], Eq. 11b), ``accelerating``,
    ``tol``, ``t_min``, ``v_ref`` (velocity scale [m/s]) and ``tail_bound`` (estimated bound on the
    truncation error of v [m/s] for t >= t_min).  Build it with :func:`solve`.
    """

    def __init__(self, params: FlowParams, v0, *, n_modes: int, b: np.ndarray, tol, t_min,
                 v_ref: float, tail_bound: float, t1_override=None):
        self.params = params
        self.n_modes = int(n_modes)
        self.kappa = kappa(self.n_modes)
        if t1_override is None:
            self.T = time_constants(params, self.n_modes)
        else:  # T1 treated as a free parameter (fitting); ratios T_n/T1 of Eq. (13) are universal
            self.T = float(t1_override) * self.kappa[0] ** 2 / self.kappa ** 2
        self.b = np.asarray(b, dtype=float)[: self.n_modes]
        self.accelerating = params.accelerating
        self.b_star = b_star(params) if self.accelerating else 0.0
        self.deceleration = deceleration(params)
        self.tol, self.t_min, self.v_ref, self.tail_bound = tol, t_min, v_ref, tail_bound
        self._v0 = v0
        self._lock_cache = None
        # velocity-mode amplitudes: v_n = c_n P(z_n) e^{-t/T_n}, c_n = (4/3) h^1.5 b_n kappa^-4/3
        self._c = (4.0 / 3.0) * params.h ** 1.5 * self.b * self.kappa ** (-4.0 / 3.0)

    # -- helpers ------------------------------------------------------------------------------
    def _z(self, y):
        return self.kappa[None, :] * (np.asarray(y, dtype=float)[:, None] / self.params.h) ** 0.75

    def _modal_sum(self, y, t, shape_fn, coef):
        """sum_n coef_n shape_fn(z_n(y)) exp(-t/T_n) for flat arrays y, t of equal size."""
        out = np.zeros(y.size)
        if y.size == 0 or not np.any(coef):
            return out
        yu, iy = np.unique(y, return_inverse=True)
        tu, it = np.unique(t, return_inverse=True)
        S = shape_fn(self._z(yu)) * coef[None, :]  # (n_y, n_modes)
        E = np.exp(-tu[:, None] / self.T[None, :])  # (n_t, n_modes)
        if yu.size * tu.size <= 4 * y.size:  # (nearly) a grid: one matrix product
            return (E @ S.T)[it, iy]
        chunk = max(1, 2 ** 20 // self.n_modes)
        for i0 in range(0, y.size, chunk):
            sl = slice(i0, i0 + chunk)
            out[sl] = np.einsum("ij,ij->i", S[iy[sl]], E[it[sl]])
        return out

    def _series_v(self, y, t):
        """Unlocked Eq. (11) for flat arrays."""
        base = steady_velocity(self.params, y) if self.accelerating else -self.deceleration * t
        return base + self._modal_sum(y, t, _P, self._c)

    def lock_time(self, y) -> np.ndarray:
        """First time [s] at which the layer at depth y reaches v = 0 (branch b); inf if never.

        For theta > theta_r every entry is inf.  Found by scanning a time grid geometric in t
        (2% steps from min(T_n)/20) for the first sign change of Eq. (11b), then bisection.
        At theta == theta_r (a = 0) layers not stopped by 40 T1 are reported as never locking.
        """
        y = np.asarray(y, dtype=float)
        shape = y.shape
        y, _ = _as_yt(self.params, y, 0.0)
        y = y.ravel()
        out = np.full(y.size, np.inf)
        if self.accelerating or y.size == 0:
            return out.reshape(shape)
        yu, iy = np.unique(y, return_inverse=True)
        key = yu.tobytes()
        if self._lock_cache is not None and self._lock_cache[0] == key:
            return self._lock_cache[1][iy].reshape(shape)
        S = _P(self._z(yu)) * self._c[None, :]
        a = self.deceleration

        s_max = float(np.sum(np.abs(self._c))) * P_MAX
        t_end = (1.0001 * s_max / a + 1e-300) if a > 0 else 40.0 * self.T[0]
        t_end = max(t_end, 1e-12)
        t_lo = min(self.T[-1] / 20.0, t_end / 10.0)
        tg = np.r_[0.0, np.geomspace(t_lo, t_end, int(np.log(t_end / t_lo) / 0.02) + 2)]
        V = -a * tg[:, None] + np.exp(-tg[:, None] / self.T[None, :]) @ S.T  # (n_t, n_y)
        # a layer at rest at t = 0 (v0 = 0 up to round-off, e.g. the base) is locked from t = 0
        V[0] = np.where(V[0] <= 1e-12 * max(self.v_ref, 1e-300), 0.0, V[0])
        neg = V <= 0.0
        has = neg.any(axis=0)
        k = np.argmax(neg, axis=0)
        tl = np.full(yu.size, np.inf)
        tl[has & (k == 0)] = 0.0
        todo = np.nonzero(has & (k > 0))[0]
        if todo.size:
            lo, hi = tg[k[todo] - 1].copy(), tg[k[todo]].copy()
            Ss = S[todo]
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                vm = -a * mid + np.einsum("ij,ij->i", np.exp(-mid[:, None] / self.T[None, :]), Ss)
                pos = vm > 0.0
                lo = np.where(pos, mid, lo)
                hi = np.where(pos, hi, mid)
            tl[todo] = hi
        self._lock_cache = (key, tl)  # velocity(), shear_rate() at other t reuse it
        out = tl[iy]
        return out.reshape(shape)

    # -- public fields --------------------------------------------------------------------------
    def velocity(self, y, t) -> np.ndarray:
        """v(y, t) [m/s], Eq. (11a) or (11b) with locking; broadcasts y [m] against t [s]."""
        y, t = _as_yt(self.params, y, t)
        shape = y.shape
        yf, tf = y.ravel(), t.ravel()
        v = self._series_v(yf, tf)
        if not self.accelerating:
            v = np.where(tf < self.lock_time(yf), v, 0.0)
            v = np.maximum(v, 0.0)  # guards round-off at the lock instant
        return v.reshape(shape)

    def velocity_unlocked(self, y, t) -> np.ndarray:
        """Eq. (11) as printed, without the locking rule [m/s].

        For theta <= theta_r this is negative below the lock front (and equals -a t at y = h, so
        it does not satisfy the no-slip condition (7b) there); it is what the locking rule clips.
        """
        y, t = _as_yt(self.params, y, t)
        return self._series_v(y.ravel(), t.ravel()).reshape(y.shape)

    def shear_rate(self, y, t) -> np.ndarray:
        """gdot(y, t) = -dv/dy [1/s], Eq. (9); zero in locked layers."""
        y, t = _as_yt(self.params, y, t)
        return (np.sqrt(y) * self._gdot_over_sqrt_y(y, t)).reshape(y.shape)

    def _gdot_over_sqrt_y(self, y, t):
        # Eq. (9): gdot = b* sqrt(y) + sqrt(h) sum b_n J_{2/3}(z_n) e^{-t/T_n}
        #              = sqrt(y) [ b* + sum b_n kappa_n^(2/3) Q(z_n) e^{-t/T_n} ]
        yf, tf = y.ravel(), t.ravel()
        g = self.b_star + self._modal_sum(yf, tf, _Q, self.b * self.kappa ** (2.0 / 3.0))
        if not self.accelerating:
            g = np.where(tf < self.lock_time(yf), g, 0.0)
        return g.reshape(y.shape)

    def normal_stress(self, y) -> np.ndarray:
        """N(y) = s rho g cos(theta) y [Pa] (lithostatic)."""
        p = self.params
        return p.s * p.rho * p.g * math.cos(p.theta) * np.asarray(y, dtype=float)

    def shear_stress(self, y, t) -> np.ndarray:
        """tau(y, t) [Pa], Eq. (5).  In locked layers gdot = 0 and the rate-independent part
        tan(theta_r) N is returned (the static stress there is not set by the rheology)."""
        y, t = _as_yt(self.params, y, t)
        p = self.params
        gdot = self.shear_rate(y, t)
        return (math.tan(p.theta_r) * self.normal_stress(y)
                + p.rho * p.beta * p.d * np.sqrt(p.s * p.g * math.cos(p.theta) * y) * gdot)

    def inertial_number(self, y, t) -> np.ndarray:
        """I(y, t) = gdot d / sqrt(N/rho) [-], Eq. (2); finite at the free surface."""
        y, t = _as_yt(self.params, y, t)
        p = self.params
        return p.d / math.sqrt(p.s * p.g * math.cos(p.theta)) * self._gdot_over_sqrt_y(y, t)

    def steady_velocity(self, y) -> np.ndarray:
        """Bagnold profile (Eq. 11a first term) [m/s]; zero for theta <= theta_r."""
        return steady_velocity(self.params, y)

    def __repr__(self):
        return (f"Solution(branch={'a' if self.accelerating else 'b'}, n_modes={self.n_modes}, "
                f"T1={self.T[0]:.6g} s, tail_bound={self.tail_bound:.3g} m/s)")


def solve(params: FlowParams, v0=None, *, tol: float = 1e-4, t_min: float = 0.0,
          n_modes: int | None = None, n_max: int = 1024, t1: float | None = None) -> Solution:
    """Build the series solution for ``params`` from the initial profile ``v0`` [m/s].

    v0: None (start from rest), a vectorised callable v0(y), or samples ``(y, v)``
        (see :func:`mode_weights`).
    tol: requested relative accuracy on v for all y and all t >= t_min [s].
    n_modes: use exactly this many terms instead (then tol only sets ``tail_bound``'s meaning).
    t1: treat T1 [s] as a free parameter (T_n = t1 kappa_1^2/kappa_n^2) instead of Eq. (13);
        used by the fits.

    Truncation criterion.  Term n of Eq. (11) is bounded for every y by
    A_n = |c_n| P_MAX exp(-t_min/T_n), c_n = (4/3) h^1.5 b_n kappa_n^(-4/3), because
    |z^(1/3) J_{-1/3}(z)| <= P_MAX.  Modes are computed in doubling blocks M = 32, 64, ...; the
    part of the tail beyond M is estimated by the last half-block sum_{M/2 < n <= M} A_n (an
    over-estimate for A_n decaying faster than 1/n, as here: A_n ~ n^(-17/6) for smooth v0 at
    t_min = 0, exponentially small for t_min > 0).  n_modes is the smallest N with
    sum_{N < n <= M} A_n + (estimate beyond M) <= tol * v_ref, where v_ref = max over y of
    |v_inf| and |v0|.  Near t = 0 many more modes are needed than at t ~ T1.  If n_max modes do
    not suffice a RuntimeWarning is issued and n_max modes are used.
    """
    p = params
    tol = _check("tol", tol, lambda x: x > 0, "tol > 0")
    t_min = _check("t_min", t_min, lambda x: x >= 0 and math.isfinite(x), "t_min >= 0 [s]")
    if t1 is not None:
        t1 = _check("t1", t1, lambda x: x > 0 and math.isfinite(x), "t1 > 0 [s]")
    v0s = _V0(p, v0)
    bs = b_star(p) if p.accelerating else 0.0
    v_ref = max(abs(2.0 / 3.0 * bs) * p.h ** 1.5, v0s.vmax)

    def amplitudes(b, nm):
        k = kappa(nm)
        T = (time_constants(p, nm) if t1 is None else t1 * k[0] ** 2 / k ** 2)
        return np.abs((4.0 / 3.0) * p.h ** 1.5 * b * k ** (-4.0 / 3.0)) * P_MAX * np.exp(-t_min / T)

    if n_modes is not None:
        n = int(n_modes)
        if n < 1:
            raise ValueError(f"n_modes must satisfy n_modes >= 1; got n_modes={n_modes!r}")
        b = _project(p.h, kappa(n), v0s, bs)
        A = amplitudes(b, n)
        tail = float(A[n // 2:].sum())  # same estimate of the neglected tail as below
        return Solution(p, v0, n_modes=n, b=b, tol=tol, t_min=t_min, v_ref=v_ref,
                        tail_bound=tail, t1_override=t1)

    if v_ref == 0.0:  # at rest and no driving: v == 0 identically
        return Solution(p, v0, n_modes=1, b=np.zeros(1), tol=tol, t_min=t_min, v_ref=0.0,
                        tail_bound=0.0, t1_override=t1)
    target = tol * v_ref
    M = 32
    while True:
        b = _project(p.h, kappa(M), v0s, bs)
        A = amplitudes(b, M)
        beyond = float(A[M // 2:].sum())
        # tails[N] = sum_{N < n <= M} A_n  for N = 0..M
        tails = np.r_[np.cumsum(A[::-1])[::-1], 0.0] + beyond
        ok = np.nonzero(tails <= target)[0]
        if ok.size and ok[0] < M:
            n = max(1, int(ok[0]))
            return Solution(p, v0, n_modes=n, b=b[:n], tol=tol, t_min=t_min, v_ref=v_ref,
                            tail_bound=float(tails[n]), t1_override=t1)
        if M >= n_max:
            warnings.warn(f"series truncation: {M} modes give an estimated error "
                          f"{tails[M]:.3g} m/s > tol*v_ref = {target:.3g} m/s; increase t_min "
                          f"or n_max", RuntimeWarning, stacklevel=2)
            return Solution(p, v0, n_modes=M, b=b, tol=tol, t_min=t_min, v_ref=v_ref,
                            tail_bound=float(tails[M]), t1_override=t1)
        M = min(2 * M, int(n_max))


# --------------------------------------------------------------------------------------------
# First-order approximation, Eq. (15)
# --------------------------------------------------------------------------------------------
def velocity_first_order(params: FlowParams, y, t, v0=None, *, t1: float | None = None
                         ) -> np.ndarray:
    """First-order (n = 1) velocity [m/s], Eq. (15); broadcasts y [m] against t [s].

    theta > theta_r (15a): v = v_inf(y) + (v0(y) - v_inf(y)) e^{-t/T1}, which is
        (2/3) b* (h^1.5 - y^1.5)(1 - e^{-t/T1}) for v0 = 0 as printed.
    theta <= theta_r (15b): v = max(v0(y) e^{-t/T1} - a t, 0), a = g cos(theta)(tan(theta_r) -
        tan(theta)); for v0 >= 0 this is monotone in t, so the max() is the locking rule.
    t1 overrides Eq. (13) for T1 [s] (used by the fits).
    """
    p = params
    y, t = _as_yt(p, y, t)
    T1 = float(t1) if t1 is not None else float(time_constants(p, 1)[0])
    v0v = _V0(p, v0).f(y)
    e = np.exp(-t / T1)
    if p.accelerating:
        vinf = steady_velocity(p, y)
        return vinf + (v0v - vinf) * e
    return np.maximum(v0v * e - deceleration(p) * t, 0.0)
