"""Independent finite-volume (method of lines) solution of Eq. (1) with the mu(I) law.

This module deliberately shares nothing with the Bessel-series code except the parameter
container: it integrates the momentum balance for v itself,

    Eq. (1)  s rho dv/dt = s rho g sin(theta) - d tau/dy,

with the stress taken straight from the friction law, Eqs. (2)-(4):

    N = s rho g cos(theta) y,  I = gdot d / sqrt(N/rho),  gdot = -dv/dy,
    tau = mu N = (tan(theta_r) + beta I) N = tan(theta_r) N + beta d sqrt(rho N) gdot   (= Eq. 5),

and the boundary conditions tau(0, t) = 0 (free surface, Eq. 7a) and v(h, t) = 0 (Eq. 7b).

Discretisation.  Nodes y_j = j dy (j = 0..n, dy = h/n), v_n = 0.  Node j owns the control
volume [y_j - dy/2, y_j + dy/2] clipped to [0, h] (width dy/2 for the surface node), and the
stress is evaluated at the faces y_{j+1/2} with gdot = (v_j - v_{j+1})/dy; the surface face
carries tau = 0.  This is second-order in space.  Time stepping is TR-BDF2 (trapezoid to
t + g dt, then BDF2; g = 2 - sqrt(2)): one-step, second-order and L-stable, so it needs no
start-up and damps the kinks created when layers lock.

Locking (theta <= theta_r by default): a node whose velocity reaches v <= 0 at the end of a
step is clamped to v = 0 and held there for the rest of the run (treated as a Dirichlet node).
This is the simplest rule consistent with a static friction threshold: a layer at rest on a
slope below the angle of repose has no net driving to set it moving again.

With no slip at the base this differs from the paper's construction (Eq. 11b clipped at zero,
whose base moves at -a t before clipping) near the base; see the caveat in
:mod:`warpgran.theory.solution`.  ``base_velocity`` lets one reproduce the unclipped Eq. (11b).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.linalg import solve_banded

from .solution import FlowParams

__all__ = ["FDResult", "solve_fd"]


@dataclasses.dataclass(frozen=True)
class FDResult:
    """Finite-volume solution: ``y`` [m] nodes (n+1), ``t`` [s] output times, ``v`` [m/s] of
    shape (len(t), n+1), ``lock_time`` [s] per node (inf if never locked)."""

    y: np.ndarray
    t: np.ndarray
    v: np.ndarray
    lock_time: np.ndarray

    def velocity_at(self, y) -> np.ndarray:
        """Linear interpolation of v at depths y [m]; shape (len(t),) + np.shape(y)."""
        y = np.asarray(y, dtype=float)
        return np.stack([np.interp(y, self.y, row) for row in self.v])


def solve_fd(params: FlowParams, v0=None, *, t_eval, n_cells: int = 400, dt: float | None = None,
             lock: bool | None = None, base_velocity=None) -> FDResult:
    """Integrate Eq. (1) + Eq. (5) from v(y, 0) = v0(y).

    params: FlowParams.  v0: None (rest) or a vectorised callable v0(y) [m/s].
    t_eval: increasing output times [s] (>= 0).  n_cells: number of cells across h.
    dt: maximum time step [s]; default min(t_D, max(t_eval))/4000 where
        t_D = h^1.5 sqrt(s) / (beta d sqrt(g cos(theta))) is the diffusion time of Eq. (6).
    lock: clamp layers that reach v <= 0 (default: theta <= theta_r).
    base_velocity: callable t -> v(h, t) [m/s] replacing the no-slip condition v(h, t) = 0 of
        Eq. (7b) (default None = no slip).  Only used to check the series formula (11b), which
        satisfies v(h, t) = -g cos(theta)(tan(theta_r) - tan(theta)) t rather than (7b).
    """
    p = params
    t_eval = np.atleast_1d(np.asarray(t_eval, dtype=float))
    if t_eval.ndim != 1 or np.any(np.diff(t_eval) < 0) or np.any(t_eval < 0):
        raise ValueError("t_eval must be a 1-D non-decreasing array of times >= 0 s")
    n = int(n_cells)
    if n < 4:
        raise ValueError(f"n_cells must satisfy n_cells >= 4; got n_cells={n_cells!r}")
    if lock is None:
        lock = p.theta <= p.theta_r
    h, s, rho, g = p.h, p.s, p.rho, p.g
    cos_t, sin_t = math.cos(p.theta), math.sin(p.theta)

    dy = h / n
    y = np.linspace(0.0, h, n + 1)
    yf = (np.arange(n) + 0.5) * dy  # faces j+1/2, j = 0..n-1
    N_f = s * rho * g * cos_t * yf  # lithostatic normal stress at faces
    tau_static = math.tan(p.theta_r) * N_f  # rate-independent part of mu N
    eta = p.beta * p.d * np.sqrt(rho * N_f)  # beta I N = eta * gdot   (Eqs. 2, 4)
    width = np.full(n, dy)
    width[0] = 0.5 * dy  # surface half cell
    mass = s * rho * width  # per unit area

    # dv_j/dt = F_j + (L v)_j for unknown nodes j = 0..n-1 (v_n = 0)
    #   F_j = g sin(theta) - (tau_static_{j+1/2} - tau_static_{j-1/2}) / (s rho w_j)
    #   (L v)_j = [eta_{j+1/2} (v_{j+1} - v_j) - eta_{j-1/2} (v_j - v_{j-1})] / (dy s rho w_j)
    tau_s_left = np.r_[0.0, tau_static[:-1]]  # tau(0) = 0 at the free surface (Eq. 7a)
    F = g * sin_t - (tau_static - tau_s_left) / mass
    k_right = eta / dy / mass  # coupling to j+1 through face j+1/2
    k_left = np.r_[0.0, eta[:-1]] / dy / mass  # coupling to j-1 through face j-1/2

    def forcing(t):
        """F plus the Dirichlet base contribution k_right[n-1] v(h, t)."""
        if base_velocity is None:
            return F
        f = F.copy()
        f[-1] += k_right[-1] * float(base_velocity(t))
        return f

    def L_apply(v):
        vr = np.r_[v[1:], 0.0]  # v_n = 0 (Eq. 7b); a prescribed base velocity enters forcing()
        vl = np.r_[0.0, v[:-1]]  # unused for j = 0 (k_left[0] = 0)
        return k_right * (vr - v) - k_left * (v - vl)

    def banded(c, locked):
        """(I - c L) in LAPACK banded storage, identity rows for locked nodes."""
        ab = np.zeros((3, n))
        # LAPACK layout: ab[1 + i - j, j] = A[i, j]
        ab[1] = 1.0 + c * (k_right + k_left)  # A[j, j]
        ab[0, 1:] = -c * k_right[:-1]  # A[j-1, j]: row j-1 couples to v_j through its right face
        ab[2, :-1] = -c * k_left[1:]  # A[j+1, j]: row j+1 couples to v_j through its left face
        if np.any(locked):
            idx = np.nonzero(locked)[0]
            ab[1, idx] = 1.0
            ab[0, idx[idx + 1 < n] + 1] = 0.0  # A[idx, idx+1]
            ab[2, idx[idx - 1 >= 0] - 1] = 0.0  # A[idx, idx-1]
        return ab

    v = np.zeros(n) if v0 is None else np.asarray(v0(y[:-1]), dtype=float).copy()
    v = np.broadcast_to(v, (n,)).astype(float)
    locked = np.zeros(n, dtype=bool)
    lock_time = np.full(n + 1, np.inf)
    lock_time[n] = 0.0
    if lock:
        newly = v <= 0.0
        locked |= newly
        v[locked] = 0.0
        lock_time[:-1][newly] = 0.0

    if dt is None:
        t_D = h ** 1.5 * math.sqrt(s) / (p.beta * p.d * math.sqrt(g * cos_t))
        dt = min(t_D, float(t_eval.max()) if t_eval.max() > 0 else t_D) / 4000.0
    dt = float(dt)
    if not dt > 0:
        raise ValueError(f"dt must satisfy dt > 0 s; got dt={dt!r}")

    gam = 2.0 - math.sqrt(2.0)
    c2 = (1.0 - gam) / (2.0 - gam)
    w_star = 1.0 / (gam * (2.0 - gam))
    w_old = (1.0 - gam) ** 2 / (gam * (2.0 - gam))
    cache = {}

    def step(v, t, tau_step, locked):
        key = (tau_step, locked.tobytes())
        if key not in cache:
            cache.clear()
            cache[key] = (banded(0.5 * gam * tau_step, locked), banded(c2 * tau_step, locked))
        A1, A2 = cache[key]
        # stage 1 (trapezoid to t + gam dt)
        rhs = (v + 0.5 * gam * tau_step * (L_apply(v) + forcing(t) + forcing(t + gam * tau_step)))
        rhs[locked] = 0.0
        vs = solve_banded((1, 1), A1, rhs)
        # stage 2 (BDF2 on t, t + gam dt, t + dt)
        rhs = w_star * vs - w_old * v + c2 * tau_step * forcing(t + tau_step)
        rhs[locked] = 0.0
        vn = solve_banded((1, 1), A2, rhs)
        vn[locked] = 0.0
        return vn

    out = np.zeros((t_eval.size, n + 1))
    t_now = 0.0
    for i, te in enumerate(t_eval):
        span = te - t_now
        if span > 0:
            m = max(1, int(math.ceil(span / dt - 1e-9)))
            hstep = span / m
            for _ in range(m):
                v = step(v, t_now, hstep, locked)
                t_now += hstep
                if lock:
                    newly = (v <= 0.0) & ~locked
                    if np.any(newly):
                        locked |= newly
                        v[newly] = 0.0
                        lock_time[:-1][newly] = t_now
            t_now = te
        out[i, :-1] = v
        out[i, -1] = 0.0 if base_velocity is None else float(base_velocity(te))
    return FDResult(y=y, t=t_eval, v=out, lock_time=lock_time)
