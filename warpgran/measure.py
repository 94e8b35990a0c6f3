"""Coarse-grained depth profiles of a chute flow, computed on the device.

Fields are averaged over horizontal slabs (the whole periodic length, and width in 3D) and
reported as functions of the depth ``y`` below the free surface, as in Parez et al. (2016),
where y points down from the surface. Two Warp kernels accumulate per-slab sums with atomic
adds into a small ``(n_bins, NF)`` float64 array; only that array comes back to the host.

What is summed (mobile grains only for mass and velocity; glued base grains carry no mass
here, but their contacts with mobile grains are included in the stress):

* grain shape measure split exactly across slabs: the area of a disk (2D) or the volume of a
  ball (3D) lying between two horizontal planes (closed-form circular/spherical segments), so
  the solid fraction is exact, not a centre-binning approximation. Each grain's mass and
  momentum are split across slabs with the same weights (mass-weighted velocity).
* kinetic stress sigma_kin = -(1/V) sum m v' v' with v' = v - u_slab: accumulated in one pass as
  sum m v v, then sum m v' v' = sum m v v - M u u exactly (float64 accumulators).
* contact stress (Irving-Kirkwood): for each contact (counted once), f (x) l with f the force on
  grain i from grain j and l = x_i - x_j the branch vector (minimum image); it is split across
  the slabs the branch crosses in proportion to the length inside each slab (for a straight
  branch, its y-extent; a horizontal branch goes whole to the slab of its height). Forces are
  those of the last step (``pair_force`` with dt = 0, as ``kernels.contact_stress``), with the
  compensated separation of "mixed" precision; heights are read as x + x_lo.

Sign conventions (the paper's): N = -sigma_yy > 0 in compression, tau = sigma_xy > 0 in a flow
down the slope (+x), with sigma the tension-positive Cauchy stress:

    N   = (1/V) [ sum m v'_y v'_y + sum_c f_y l_y ]
    tau = -(1/V) [ sum m v'_x v'_y + sum_c f_x l_y ]

V is the slab volume: L dy thickness_2d in 2D (the 2D convention of ``model.py``: line stresses
divided by ``model.thickness_2d``, so lithostatic N = s rho g cos(theta) y with s the area
fraction), L W dy in 3D. Solid fraction s is the area (2D) or volume (3D) fraction.

Derived (host, from the profile): shear rate gdot = -dv/dy (Eq. 3; y the depth, central
differences), inertial number I = gdot d / sqrt(N / rho) (Eq. 2), friction mu = tau / N (Eq. 4).

Free surface (documented definition): the height y_s where the solid fraction, scanned from
the top down on fine bins (d/4), first reaches half its bulk value; the bulk value is the mean
solid fraction over the middle half of the mass (fine bins between 25% and 75% of the
cumulative mobile area from the top); linear interpolation between the two bins bracketing
the crossing. For a symmetric interface this is the Gibbs dividing surface, which makes the
weight above depth y equal to s_bulk rho g y. Base level: mean top (y + r) of the glued grains
of the top base layer (those within 0.5 d of the highest top). Flow thickness h = y_s - base.

Depth bins: bin k spans depths [(k - n_above) dy, (k + 1 - n_above) dy] below the surface of
the frame (the first ``n_above`` bins lie above the surface and hold the dilute top).

HDF5 layout written by :class:`ProfileWriter` and :func:`save_profiles` (group ``/profiles`` of its
own file, or of an open ``h5py`` file/group given to it; every dataset has a ``unit`` attribute).
The run file of :class:`warpgran.io.H5Writer` is in SWMR mode, where no group can be added while
it is open: give the writer its own path beside it (e.g. ``run.profiles.h5``), or let ``warpgran run``
record them into the run file itself (a scene's ``[profiles]`` section: :class:`warpgran.workflow.RunProfiles`
creates the group before SWMR mode, with the section's fields only)::

    /profiles               attrs: format "warpgran-profiles/1", dy [m], n_above, d [m], rho [kg/m^3],
                                   dim, thickness_2d [m], base_level [m], scene (JSON)
    /profiles/depth         (B,)    m     depth of the bin centres below the free surface
    /profiles/time          (T,)    s
    /profiles/step          (T,)    1
    /profiles/surface       (T,)    m     free-surface height y_s above y = 0
    /profiles/slope         (T,)    deg   slope at the frame
    /profiles/velocity      (T, B)  m/s   mass-weighted v_x (NaN in slabs without mobile grains)
    /profiles/solid_fraction (T, B) 1
    /profiles/normal_stress (T, B)  Pa    N = -sigma_yy (kinetic + contact)
    /profiles/shear_stress  (T, B)  Pa    tau = sigma_xy (kinetic + contact)
    /profiles/normal_stress_kinetic, shear_stress_kinetic (T, B)  Pa  (kinetic parts alone)
    /profiles/shear_rate    (T, B)  1/s   -dv/dy
    /profiles/inertial_number (T, B) 1
    /profiles/friction      (T, B)  1     tau / N
    /profiles/mass          (T, B)  kg    mobile mass in the slab (2D: of the spheres)

Averages: :func:`time_average` (frames of one run in a time window) and
:func:`ensemble_average` (runs / seeds); both return the mean profile and the standard error
of each field (std / sqrt(n), ddof = 1). Frames of one run are correlated, so the standard
error of a time average is a lower bound; the ensemble error over independent seeds is the
honest one.
"""

import dataclasses
import functools
import json
import math
from pathlib import Path

import numpy as np
import warp as wp

from .kernels import build_kernels, feature_module

wp.set_module_options({"enable_backward": False})  # nothing here is differentiated: no adjoint code

FORMAT = "warpgran-profiles/1"

# columns of the per-slab accumulator
C_MEASURE, C_MASS, C_PX, C_PY, C_PZ, C_KXX, C_KXY, C_KYY, C_CXX, C_CXY, C_CYX, C_CYY, C_COUNT = range(13)
NF = 13

PRIMARY = ("velocity", "solid_fraction", "normal_stress", "shear_stress", "normal_stress_kinetic",
           "shear_stress_kinetic")
DERIVED = ("shear_rate", "inertial_number", "friction")
FIELDS = PRIMARY + DERIVED
UNITS = {"velocity": "m/s", "solid_fraction": "1", "normal_stress": "Pa", "shear_stress": "Pa",
         "normal_stress_kinetic": "Pa", "shear_stress_kinetic": "Pa", "shear_rate": "1/s",
         "inertial_number": "1", "friction": "1"}


# ----------------------------------------------------------------------------- kernels


@functools.lru_cache(maxsize=None)
def _measure_kernels(features):
    kernel, func = feature_module("warpgran.measure", features)
    k = build_kernels(features)
    F, vec, vel = k.F, k.vec, k.vel
    ang, hist = k.ang, k.hist
    DIM = features.dim
    contact_on = k.contact_on
    pair_scale = k.pair_scale
    f64 = wp.float64

    @func
    def below(u: wp.float64, r: wp.float64):
        """Area (2D) or volume (3D) of the disk/ball of radius r below the plane u above its centre."""
        c = wp.clamp(u, -r, r)
        # pi/2 as asin(1): a Python float constant in a kernel passes through float32 (Warp 1.19)
        half_pi = wp.asin(f64(1.0))
        if wp.static(DIM == 2):
            # circular segment: c sqrt(r^2 - c^2) + r^2 (asin(c/r) + pi/2)
            return c * wp.sqrt(wp.max(r * r - c * c, f64(0.0))) + r * r * (wp.asin(c / r) + half_pi)
        else:
            # spherical cap: pi (r^2 c - c^3/3 + 2 r^3/3)
            return f64(2.0) * half_pi * (r * r * c - c * c * c / f64(3.0) + f64(2.0) * r * r * r / f64(3.0))

    @kernel
    def grain_slabs(
        x: wp.array(dtype=vec),
        x_lo: wp.array(dtype=vec),
        v: wp.array(dtype=vel),
        radius: wp.array(dtype=wp.float64),
        mass: wp.array(dtype=wp.float64),  # 0 for glued grains
        y_hi: wp.float64,
        dy: wp.float64,
        acc: wp.array2d(dtype=wp.float64),
    ):
        i = wp.tid()
        m = mass[i]
        if m == f64(0.0):
            return
        r = radius[i]
        y = f64(x[i][1]) + f64(x_lo[i][1])
        vi = v[i]
        vx = f64(vi[0])
        vy = f64(vi[1])
        vz = f64(0.0)
        if wp.static(DIM == 3):
            vz = f64(vi[2])
        total = below(r, r)
        nb = acc.shape[0]
        k0 = wp.max(int(wp.floor((y_hi - (y + r)) / dy)), 0)
        k1 = wp.min(int(wp.floor((y_hi - (y - r)) / dy)), nb - 1)
        for kk in range(k0, k1 + 1):
            top = y_hi - f64(kk) * dy
            part = below(top - y, r) - below(top - dy - y, r)
            if part > f64(0.0):
                w = part / total
                mw = m * w
                wp.atomic_add(acc, kk, 0, part)
                wp.atomic_add(acc, kk, 1, mw)
                wp.atomic_add(acc, kk, 2, mw * vx)
                wp.atomic_add(acc, kk, 3, mw * vy)
                wp.atomic_add(acc, kk, 4, mw * vz)
                wp.atomic_add(acc, kk, 5, mw * vx * vx)
                wp.atomic_add(acc, kk, 6, mw * vx * vy)
                wp.atomic_add(acc, kk, 7, mw * vy * vy)
                wp.atomic_add(acc, kk, 12, w)

    @kernel
    def contact_slabs(
        x: wp.array(dtype=vec),
        x_lo: wp.array(dtype=vec),
        v_half: wp.array(dtype=vel),
        w_half: wp.array(dtype=ang),
        radius: wp.array(dtype=F),
        inv_mass: wp.array(dtype=F),
        nbr_count: wp.array(dtype=wp.int32),
        nbr_index: wp.array2d(dtype=wp.int32),
        nbr_hist: wp.array2d(dtype=hist),
        box: vec,
        kn: F,
        kt: F,
        cn: F,
        mu: F,
        ct: F,
        y_hi: wp.float64,
        dy: wp.float64,
        acc: wp.array2d(dtype=wp.float64),
    ):
        i = wp.tid()
        imi = inv_mass[i]
        if imi == F(0.0):
            return  # glued grains have no list; their contacts are in the mobile partner's list
        xi_ = x[i]
        ri = radius[i]
        wi = w_half[i]
        nb = acc.shape[0]
        for s in range(nbr_count[i]):
            j = nbr_index[s, i]
            imj = inv_mass[j]
            if j < i and imj != F(0.0):
                continue  # a mobile-mobile pair is counted from its lower index
            wj = w_half[j]
            rj = radius[j]
            m_eff = F(1.0) / (imi + imj)
            ksc = pair_scale(imi, imj)
            loi = x_lo[i]
            # force on i from j and the branch vector dx = x_i - x_j, as in force_kick
            fo, to, s_new, fn, ov, dx = contact_on(i, j, xi_, x[j], loi, x_lo[j], v_half[i], v_half[j], wi, wj, ri, rj,
                                                   m_eff, nbr_hist[s, i], F(0.0), kn * ksc, kt * ksc, cn, mu, ct, box)
            if ov > F(0.0):
                fx = f64(fo[0])
                fy = f64(fo[1])
                lx = f64(dx[0])
                ly = f64(dx[1])
                yi = f64(xi_[1]) + f64(loi[1])
                yj = yi - ly
                lo = wp.min(yi, yj)
                hi = wp.max(yi, yj)
                span = hi - lo
                if span <= f64(1.0e-9) * dy:
                    kk = int(wp.floor((y_hi - yi) / dy))
                    if kk >= 0 and kk < nb:
                        wp.atomic_add(acc, kk, 8, fx * lx)
                        wp.atomic_add(acc, kk, 9, fx * ly)
                        wp.atomic_add(acc, kk, 10, fy * lx)
                        wp.atomic_add(acc, kk, 11, fy * ly)
                else:
                    k0 = wp.max(int(wp.floor((y_hi - hi) / dy)), 0)
                    k1 = wp.min(int(wp.floor((y_hi - lo) / dy)), nb - 1)
                    for kk in range(k0, k1 + 1):
                        top = y_hi - f64(kk) * dy
                        inside = wp.min(hi, top) - wp.max(lo, top - dy)
                        if inside > f64(0.0):
                            phi = inside / span
                            wp.atomic_add(acc, kk, 8, phi * fx * lx)
                            wp.atomic_add(acc, kk, 9, phi * fx * ly)
                            wp.atomic_add(acc, kk, 10, phi * fy * lx)
                            wp.atomic_add(acc, kk, 11, phi * fy * ly)

    @kernel
    def top_of_grains(x: wp.array(dtype=vec), x_lo: wp.array(dtype=vec), radius: wp.array(dtype=wp.float64),
                      mass: wp.array(dtype=wp.float64), out: wp.array(dtype=wp.float64)):
        i = wp.tid()
        if mass[i] > f64(0.0):
            wp.atomic_max(out, 0, f64(x[i][1]) + f64(x_lo[i][1]) + radius[i])

    return grain_slabs, contact_slabs, top_of_grains


# ----------------------------------------------------------------------------- profiles


@dataclasses.dataclass
class Profile:
    """One depth profile (SI units). Arrays have one value per depth bin (B,)."""

    time: float  # s
    step: int
    slope: float  # deg
    surface: float  # m, free-surface height y_s
    base_level: float  # m
    depth: np.ndarray  # m, bin centres below the free surface
    velocity: np.ndarray  # m/s
    solid_fraction: np.ndarray
    normal_stress: np.ndarray  # Pa
    shear_stress: np.ndarray  # Pa
    normal_stress_kinetic: np.ndarray  # Pa
    shear_stress_kinetic: np.ndarray  # Pa
    shear_rate: np.ndarray  # 1/s
    inertial_number: np.ndarray
    friction: np.ndarray
    mass: np.ndarray  # kg per bin (2D: mass of the spheres)
    d: float = 0.1
    rho: float = 2500.0

    @property
    def thickness(self) -> float:
        """Flow thickness h = y_s - base level [m]."""
        return self.surface - self.base_level

    def at_height(self, field: str, height_above_base: float) -> float:
        """Linear interpolation of a field at a height [m] above the base level."""
        depth = self.thickness - height_above_base
        val = getattr(self, field)
        ok = np.isfinite(val)
        return float(np.interp(depth, self.depth[ok], val[ok]))


def derived_fields(depth, velocity, normal_stress, shear_stress, *, d: float, rho: float) -> dict:
    """gdot = -dv/dy (Eq. 3, y the depth), I = gdot d / sqrt(N/rho) (Eq. 2), mu = tau/N (Eq. 4)."""
    v = np.asarray(velocity, float)
    gdot = np.full_like(v, np.nan)
    ok = np.isfinite(v)
    if ok.sum() >= 2:
        gdot[ok] = -np.gradient(v[ok], np.asarray(depth, float)[ok])
    N = np.asarray(normal_stress, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        I = np.where(N > 0.0, gdot * d / np.sqrt(np.abs(N) / rho), np.nan)
        mu = np.where(N > 0.0, np.asarray(shear_stress, float) / N, np.nan)
    return {"shear_rate": gdot, "inertial_number": I, "friction": mu}


class SlabProfiler:
    """Device coarse-graining of one Simulation into depth slabs (see the module docstring).

    ``dy`` bin width [m] (default d), ``n_above`` bins above the surface, ``n_bins`` total bins
    (default: from the surface of the state at construction down to y = 0, plus 2 d).
    ``fine`` is the bin width of the free-surface pass (default d/4).
    """

    def __init__(self, sim, *, dy: float | None = None, n_above: int | None = None, n_bins: int | None = None,
                 fine: float | None = None):
        self.sim = sim
        md = sim.model
        self.model = md
        self.d = sim.scene.diameter
        self.rho = float(sim.scene.grains.density)
        self.dim = md.dim
        self.dy = float(dy if dy is not None else self.d)
        self.fine = float(fine if fine is not None else 0.25 * self.d)
        self.n_above = int(n_above if n_above is not None else math.ceil(3.0 * self.d / self.dy))
        self._grain, self._contact, self._top = _measure_kernels(md.features)
        dev = md.device
        self._radius = wp.array(md.radius_np.astype(np.float64), dtype=wp.float64, device=dev)
        self.mass_np = np.where(md.fixed_np, 0.0, md.mass_np)
        self._mass = wp.array(self.mass_np, dtype=wp.float64, device=dev)
        self._top_buf = wp.zeros(1, dtype=wp.float64, device=dev)
        self._acc: dict[int, wp.array] = {}
        # slab "area" (2D: L * 1, for the area fraction) and stress volume per unit height
        L = float(md.box[0])
        self.cross = L if self.dim == 2 else L * float(md.box[2])  # m (2D) or m^2 (3D)
        self.stress_cross = L * md.thickness_2d if self.dim == 2 else self.cross  # m^2
        pos = sim.state.numpy()["position"].astype(np.float64)  # hi + lo with "mixed" precision
        if md.fixed_np.any():
            tops = pos[md.fixed_np, 1] + md.radius_np[md.fixed_np]
            self.base_level = float(np.mean(tops[tops >= tops.max() - 0.5 * self.d]))
        else:
            self.base_level = 0.0
        if n_bins is None:
            ys = self.surface(sim.state)
            n_bins = self.n_above + int(math.ceil((ys + 2.0 * self.d) / self.dy))
        self.n_bins = int(n_bins)
        self.depth = (np.arange(self.n_bins) + 0.5 - self.n_above) * self.dy

    # --- raw sums
    def _buffer(self, n: int) -> wp.array:
        if n not in self._acc:
            self._acc[n] = wp.zeros((n, NF), dtype=wp.float64, device=self.model.device)
        a = self._acc[n]
        a.zero_()
        return a

    def sums(self, state, y_hi: float, dy: float, n_bins: int, *, contacts: bool = True) -> np.ndarray:
        """Per-slab sums (n_bins, NF) [SI] for slabs [y_hi - (k+1) dy, y_hi - k dy], k = 0..n_bins-1."""
        md = self.model
        acc = self._buffer(int(n_bins))
        y_hi, dy = wp.float64(y_hi), wp.float64(dy)
        wp.launch(self._grain, md.n, inputs=[state.position, state.position_lo, state.velocity, self._radius,
                                             self._mass, y_hi, dy, acc], device=md.device)
        if contacts:
            sol = self.sim.solver
            wp.launch(self._contact, md.n,
                      inputs=[state.position, state.position_lo, state.velocity_half, state.angular_velocity_half,
                              md.radius,
                              md.inv_mass, state.nbr_count, state.nbr_index, state.nbr_hist, sol._box, *sol._coef,
                              y_hi, dy, acc], device=md.device)
        return acc.numpy()

    def top(self, state) -> float:
        """Highest top (y + r) of a mobile grain [m]."""
        self._top_buf.fill_(-1.0e30)
        wp.launch(self._top, self.model.n, inputs=[state.position, state.position_lo, self._radius, self._mass,
                                                   self._top_buf], device=self.model.device)
        return float(self._top_buf.numpy()[0])

    # --- free surface
    def surface(self, state) -> float:
        """Free-surface height y_s [m] (half-bulk solid-fraction crossing, see the module docstring)."""
        y_top = self.top(state) + self.fine
        nb = min(int(math.ceil(max(y_top, self.fine) / self.fine)) + 1, 200000)
        s = self.sums(state, y_top, self.fine, nb, contacts=False)[:, C_MEASURE] / self._slab_measure(self.fine)
        return surface_from_fraction(s, y_top, self.fine)

    def _slab_measure(self, dy: float) -> float:
        return self.cross * dy  # m^2 (2D) or m^3 (3D)

    # --- profile
    def profile(self, state=None, *, time: float | None = None, step: int | None = None,
                slope: float | None = None) -> Profile:
        """Depth profile of ``state`` (default: the simulation's current state)."""
        sim = self.sim
        state = state or sim.state
        ys = self.surface(state)
        y_hi = ys + self.n_above * self.dy
        acc = self.sums(state, y_hi, self.dy, self.n_bins)
        return self._profile_from_sums(acc, ys, time=sim.time if time is None else time,
                                       step=sim.step_count if step is None else step,
                                       slope=sim.slope if slope is None else slope)

    def _profile_from_sums(self, acc, ys, *, time, step, slope) -> Profile:
        M = acc[:, C_MASS]
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.stack([acc[:, C_PX], acc[:, C_PY], acc[:, C_PZ]], 1) / M[:, None]
        u0 = np.where(M[:, None] > 0, u, 0.0)
        V = self.stress_cross * self.dy
        kxy = acc[:, C_KXY] - M * u0[:, 0] * u0[:, 1]
        kyy = acc[:, C_KYY] - M * u0[:, 1] ** 2
        N_kin = kyy / V
        tau_kin = -kxy / V
        N = N_kin + acc[:, C_CYY] / V
        tau = tau_kin - acc[:, C_CXY] / V
        s = acc[:, C_MEASURE] / self._slab_measure(self.dy)
        v = np.where(M > 0, u[:, 0], np.nan)
        der = derived_fields(self.depth, v, N, tau, d=self.d, rho=self.rho)
        return Profile(time=float(time), step=int(step), slope=float(slope), surface=float(ys),
                       base_level=self.base_level, depth=self.depth.copy(), velocity=v, solid_fraction=s,
                       normal_stress=N, shear_stress=tau, normal_stress_kinetic=N_kin, shear_stress_kinetic=tau_kin,
                       mass=M, d=self.d, rho=self.rho, **der)


def surface_from_fraction(s: np.ndarray, y_top: float, dy: float) -> float:
    """Free-surface height [m] from a solid-fraction profile on bins [y_top - (k+1) dy, y_top - k dy]:
    first crossing of half the bulk value scanning down (bulk: middle half of the mass)."""
    s = np.asarray(s, float)
    if s.sum() <= 0:
        return 0.0
    yc = y_top - (np.arange(len(s)) + 0.5) * dy
    c = np.cumsum(s) / s.sum()
    bulk = (c >= 0.25) & (c <= 0.75)
    s_bulk = float(s[bulk].mean()) if bulk.any() else float(s.max())
    half = 0.5 * s_bulk
    k = int(np.argmax(s >= half))
    if k == 0:
        return float(yc[0])
    return float(yc[k - 1] + (half - s[k - 1]) / (s[k] - s[k - 1]) * (yc[k] - yc[k - 1]))


# ----------------------------------------------------------------------------- averages


@dataclasses.dataclass
class Averaged:
    """Mean profile and standard errors (``err[field]``) over n profiles."""

    depth: np.ndarray
    mean: dict
    err: dict
    n: int
    surface: float
    base_level: float
    d: float
    rho: float
    times: tuple = ()

    @property
    def thickness(self) -> float:
        return self.surface - self.base_level

    def __getattr__(self, name):
        if name in FIELDS:
            return self.mean[name]
        raise AttributeError(name)


def _sem(stack: np.ndarray) -> np.ndarray:
    n = np.sum(np.isfinite(stack), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        sd = np.nanstd(stack, axis=0, ddof=1) if stack.shape[0] > 1 else np.full(stack.shape[1:], np.nan)
        return sd / np.sqrt(np.maximum(n, 1))


def average(profiles) -> Averaged:
    """Mean and standard error of each field over profiles on the same depth bins. Primary fields are
    averaged; derived fields (gdot, I, mu) are recomputed from the mean v, N, tau (their errors are the
    standard errors of the per-profile derived values)."""
    profiles = list(profiles)
    if not profiles:
        raise ValueError("no profiles to average")
    p0 = profiles[0]
    if any(p.depth.shape != p0.depth.shape or not np.allclose(p.depth, p0.depth) for p in profiles):
        raise ValueError("average: profiles on different depth bins (use one SlabProfiler for a run)")
    mean, err = {}, {}
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for f in FIELDS:
            st = np.stack([getattr(p, f) if isinstance(p, Profile) else p.mean[f] for p in profiles])
            mean[f] = np.nanmean(st, axis=0)
            err[f] = _sem(st)
    mean.update(derived_fields(p0.depth, mean["velocity"], mean["normal_stress"], mean["shear_stress"], d=p0.d,
                               rho=p0.rho))
    times = tuple(getattr(p, "time", np.nan) for p in profiles)
    return Averaged(depth=p0.depth.copy(), mean=mean, err=err, n=len(profiles),
                    surface=float(np.mean([p.surface for p in profiles])),
                    base_level=float(np.mean([p.base_level for p in profiles])), d=p0.d, rho=p0.rho, times=times)


def time_average(profiles, t0: float = -np.inf, t1: float = np.inf) -> Averaged:
    """Average of the profiles of one run with t0 <= time <= t1 [s]."""
    sel = [p for p in profiles if t0 <= p.time <= t1]
    return average(sel)


def ensemble_average(runs) -> Averaged:
    """Average over runs (seeds): each element is an :class:`Averaged` or a :class:`Profile`;
    the standard error is over the runs."""
    return average(list(runs))


def depth_average(profile, field: str, *, top: float = 0.0, bottom: float | None = None) -> float:
    """Mean of a field over bins with top <= depth <= bottom [m] (default bottom: the base level)."""
    bottom = profile.thickness if bottom is None else bottom
    val = profile.mean[field] if isinstance(profile, Averaged) else getattr(profile, field)
    sel = (profile.depth >= top) & (profile.depth <= bottom) & np.isfinite(val)
    return float(np.mean(val[sel])) if sel.any() else float("nan")


def lithostatic(depth, solid_fraction: float, *, rho: float, g: float, theta_deg: float) -> np.ndarray:
    """N = s rho g cos(theta) y [Pa] (Sec. II), y the depth [m]."""
    return solid_fraction * rho * g * math.cos(math.radians(theta_deg)) * np.asarray(depth, float)


def weight_above(depth, solid_fraction, *, rho: float, g: float, theta_deg: float) -> np.ndarray:
    """rho g cos(theta) int_0^y s(y') dy' [Pa] at the bin centres ``depth`` (uniform bins), with the measured
    solid-fraction profile s: the weight of the grains above each depth, which N equals at rest and in steady
    flow (momentum balance, Sec. II); :func:`lithostatic` is its constant-s form."""
    depth = np.asarray(depth, float)
    s = np.asarray(solid_fraction, float)
    dy = float(np.mean(np.diff(depth))) if len(depth) > 1 else 0.0
    return rho * g * math.cos(math.radians(theta_deg)) * (np.cumsum(s) - 0.5 * s) * dy


# ----------------------------------------------------------------------------- writer


_SCALARS = (("time", "s", np.float64), ("step", "1", np.int64), ("surface", "m", np.float64),
            ("slope", "deg", np.float64))


def _create_group(parent, name: str, *, depth, attrs: dict, fields=FIELDS):
    g = parent.create_group(name)
    g.attrs.update(format=FORMAT, **attrs)
    ds = g.create_dataset("depth", data=np.asarray(depth, float))
    ds.attrs["unit"] = "m"
    B = len(depth)
    for n, unit, dtype in _SCALARS:
        ds = g.create_dataset(n, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(256,))
        ds.attrs["unit"] = unit
    for f in tuple(fields) + ("mass",):
        ds = g.create_dataset(f, shape=(0, B), maxshape=(None, B), dtype=np.float64, chunks=(16, B))
        ds.attrs["unit"] = UNITS.get(f, "kg")
    return g


def _append(g, p: "Profile") -> None:
    """Append a profile to the datasets of group ``g`` (those it has: a run's [profiles] fields may be fewer)."""
    t = g["time"].shape[0]
    for n in [n for n, _, _ in _SCALARS] + [f for f in FIELDS + ("mass",) if f in g]:
        g[n].resize(t + 1, axis=0)
        g[n][t] = getattr(p, n)
        g[n].flush()


def _attrs(profiler: "SlabProfiler", sim) -> dict:
    return dict(dy=profiler.dy, n_above=profiler.n_above, d=profiler.d, rho=profiler.rho, dim=profiler.dim,
                thickness_2d=sim.model.thickness_2d, base_level=profiler.base_level, scene=sim.scene.to_json())


class ProfileWriter:
    """Writer (``write(sim)``, ``close()``): a profile per call, kept in ``self.profiles`` and, if a
    target is given, appended to HDF5 group ``/profiles`` (layout in the module docstring).

    ``target``: a path (a new file; refuses to overwrite unless ``force``), an open ``h5py.File`` or
    ``h5py.Group`` (not in SWMR mode), or None (memory only). ``profiler``: an existing
    :class:`SlabProfiler` of the simulation (else one is made at the first write with ``dy``,
    ``n_above``, ``n_bins``)."""

    def __init__(self, target=None, *, dy: float | None = None, n_above: int | None = None,
                 n_bins: int | None = None, force: bool = False, group: str = "profiles", profiler=None):
        self.target, self.dy, self.n_above, self.n_bins = target, dy, n_above, n_bins
        self.force, self.group_name = force, group
        self.profiler: SlabProfiler | None = profiler
        self.profiles: list[Profile] = []
        self._file = None
        self._group = None
        self._opened = False

    def _open(self, sim) -> None:
        import h5py

        self._opened = True
        self.profiler = self.profiler or SlabProfiler(sim, dy=self.dy, n_above=self.n_above, n_bins=self.n_bins)
        if self.target is None:
            return
        if isinstance(self.target, (str, Path)):
            path = Path(self.target)
            if path.exists() and not self.force:
                from .io import OutputExistsError

                raise OutputExistsError(f"output file {path} exists (use force=True to overwrite)")
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = h5py.File(path, "w")
            parent = self._file
        else:
            parent = self.target
        self._group = _create_group(parent, self.group_name, depth=self.profiler.depth,
                                    attrs=_attrs(self.profiler, sim))

    def write(self, sim) -> None:
        if not self._opened:
            self._open(sim)
        p = self.profiler.profile(sim.state)
        self.profiles.append(p)
        if self._group is not None:
            _append(self._group, p)
            (self._file or self._group.file).flush()

    def close(self, status: str = "complete") -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def save_profiles(path, profiles, *, profiler: "SlabProfiler", sim, group: str = "profiles") -> Path:
    """Write a list of profiles (one run, one profiler) to a new HDF5 file in the layout above."""
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        g = _create_group(f, group, depth=profiler.depth, attrs=_attrs(profiler, sim))
        for p in profiles:
            _append(g, p)
    return path


def read_profiles(path, group: str = "profiles") -> dict:
    """The datasets and attributes of a profiles group as numpy arrays / a dict."""
    import h5py

    try:  # a run file being written (or left by a killed writer) opens in SWMR mode only
        f = h5py.File(path, "r", swmr=True)
    except (OSError, ValueError):
        f = h5py.File(path, "r")
    with f:
        g = f[group]
        out = {k: g[k][()] for k in g}
        out["attrs"] = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in g.attrs.items()}
        out["scene"] = json.loads(out["attrs"]["scene"])
    return out


def load_profiles(path, group: str = "profiles") -> list:
    """The profiles of a file written by :class:`ProfileWriter` or :func:`save_profiles`, as Profile objects."""
    r = read_profiles(path, group)
    a = r["attrs"]
    out = []
    nan = np.full(len(r["depth"]), np.nan)
    for t in range(len(r["time"])):
        fields = {f: r[f][t] if f in r else nan for f in FIELDS}  # a run may record some fields only
        out.append(Profile(time=float(r["time"][t]), step=int(r["step"][t]), slope=float(r["slope"][t]),
                           surface=float(r["surface"][t]), base_level=float(a["base_level"]), depth=r["depth"],
                           mass=r["mass"][t] if "mass" in r else np.full(len(r["depth"]), np.nan),
                           d=float(a["d"]), rho=float(a["rho"]), **fields))
    return out


__all__ = ["SlabProfiler", "Profile", "Averaged", "ProfileWriter", "average", "time_average", "ensemble_average",
           "depth_average", "lithostatic", "weight_above", "derived_fields", "surface_from_fraction", "read_profiles",
           "save_profiles", "load_profiles", "FIELDS"]
