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
  those of the last step (``pair_force`` with dt = 0, as ``measure_kernels.contact_stress``), with the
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

Time-averaged profiles (as LAMMPS ``ave/chunk`` or MercuryCG): :meth:`SlabProfiler.accumulate` adds one
sample of the per-slab sums into a device array (no copy to the host), :meth:`SlabProfiler.flush` returns the
mean of the samples since the last flush as a :class:`Profile` with ``n_samples`` and ``sample_every``
recorded. The slabs of one interval are fixed in space: they are placed below the free surface found at the
interval's first sample (one small readback per interval). Over an interval the mean of each sum is taken:
velocity = sum(m v) / sum(m) over all samples (mass-weighted), solid fraction and contact stress the means of
the samples, and the kinetic stress the mean of each sample's sum m v' v' about that sample's slab
velocity (so a slab velocity varying in time does not count as kinetic stress). The derived fields (gdot, I,
mu) are those of the mean v, N and tau (ratios of means; the mean of per-sample ratios is not formed).
With one sample per interval (``sample_every`` = interval) the profile equals the snapshot :meth:`profile`.
``chute.record(..., sample_every=k)`` and ``ProfileWriter(average=n)`` use it.

HDF5 layout written by :class:`ProfileWriter` and :func:`save_profiles` (group ``/profiles`` of its
own file, or of an open ``h5py`` file/group given to it; every dataset has a ``unit`` attribute).
The run file of :class:`warpgran.io.H5Writer` is in SWMR mode, where no group can be added while
it is open: give the writer its own path beside it (e.g. ``run.profiles.h5``), or let ``warpgran run``
record them into the run file itself (a scene's ``[profiles]`` section: :class:`warpgran.workflow.RunProfiles`
creates the group before SWMR mode, with the section's fields only)::

HDF5 layout: :mod:`warpgran.profiles` (the one reader/writer of ``/profiles``), written here by
:class:`ProfileWriter` and :func:`save_profiles`. The run file of :class:`warpgran.io.H5Writer` is in SWMR
mode, where no group can be added while it is open: give the writer its own path beside it (e.g.
``run.profiles.h5``).

Averages: :func:`time_average` (frames of one run in a time window) and
:func:`ensemble_average` (runs / seeds); both return the mean profile and the standard error
of each field (std / sqrt(n), ddof = 1). Frames of one run are correlated, so the standard
error of a time average is a lower bound; the ensemble error over independent seeds is the
honest one.
"""

import math
from pathlib import Path

import numpy as np
import warp as wp

from . import profiles as _pf
from . import measure_kernels
from .graphs import Replay
from .writers import Writer
from .profiles import (DERIVED, FIELDS, FORMAT, PRIMARY, UNITS, Averaged, Profile, average, depth_average,  # noqa: F401
                       derived_fields, ensemble_average, lithostatic, load_profiles, read_profiles, time_average,
                       weight_above)

wp.set_module_options({"enable_backward": False})  # nothing here is differentiated: no adjoint code

# columns of the per-slab accumulator
C_MEASURE, C_MASS, C_PX, C_PY, C_PZ, C_KXX, C_KXY, C_KYY, C_CXX, C_CXY, C_CYX, C_CYY, C_COUNT = range(13)
NF = 13  # the kernels of the sums: warpgran.measure_kernels


# ----------------------------------------------------------------------------- profiles


class SlabProfiler:
    """Device coarse-graining of one Simulation into depth slabs (see the module docstring).

    ``dy`` bin width [m] (default d), ``n_above`` bins above the surface, ``n_bins`` total bins
    (default: from the surface of the state at construction down to y = 0, plus 2 d).
    ``fine`` is the bin width of the free-surface pass (default d/4).
    """

    def __init__(self, sim, *, dy: float | None = None, n_above: int | None = None, n_bins: int | None = None,
                 fine: float | None = None, grains=None):
        """``grains`` (bool per grain, default all): the grains measured, e.g. one scene of a batch
        (``warpgran.batch``); the base level and the 2D stress thickness are those of these grains."""
        self.sim = sim
        md = sim.model
        self.model = md
        self.d = sim.scene.diameter
        self.rho = float(sim.scene.grains.density)
        self.dim = md.dim
        self.dy = float(dy if dy is not None else self.d)
        self.fine = float(fine if fine is not None else 0.25 * self.d)
        self.n_above = int(n_above if n_above is not None else math.ceil(3.0 * self.d / self.dy))
        mk = measure_kernels.build(md.features)
        self._grain, self._contact = mk.grain_slabs, mk.contact_slabs
        self._top, self._fold = mk.top_of_grains, mk.fold_sample
        dev = md.device
        self._radius = wp.array(md.radius_np.astype(np.float64), dtype=wp.float64, device=dev)
        mask = np.ones(md.n, bool) if grains is None else np.asarray(grains, bool)
        self.mass_np = np.where(md.fixed_np | ~mask, 0.0, md.mass_np)
        self._mass = wp.array(self.mass_np, dtype=wp.float64, device=dev)
        self._top_buf = wp.zeros(1, dtype=wp.float64, device=dev)
        # one group (all grains): rows 0.. of the accumulator, the plane y_hi and row count set per launch
        self._slabs = _slabs(np.zeros(md.n, np.int32), [0], [0], [0.0], dev)
        self._acc: dict[int, wp.array] = {}
        # slab "area" (2D: L * 1, for the area fraction) and stress volume per unit height
        L = float(md.box[0])
        self.cross = L if self.dim == 2 else L * float(md.box[2])  # m (2D) or m^2 (3D)
        thickness = md.thickness_2d
        mob = mask & ~md.fixed_np
        if grains is not None and mob.any():
            thickness = float(np.sum(md.mass_np[mob]) / (self.rho * math.pi * np.sum(md.radius_np[mob] ** 2)))
        self.stress_cross = L * thickness if self.dim == 2 else self.cross  # m^2
        pos = sim.state.numpy()["position"].astype(np.float64)  # hi + lo with "mixed" precision
        glued = md.fixed_np & mask
        if glued.any():
            tops = pos[glued, 1] + md.radius_np[glued]
            self.base_level = float(np.mean(tops[tops >= tops.max() - 0.5 * self.d]))
        else:
            self.base_level = 0.0
        if n_bins is None:
            ys = self.surface(sim.state)
            n_bins = self.n_above + int(math.ceil((ys + 2.0 * self.d) / self.dy))
        self.n_bins = int(n_bins)
        self.depth = (np.arange(self.n_bins) + 0.5 - self.n_above) * self.dy
        self._average: ProfilerGroup | None = None  # time averaging (accumulate / flush), made on first use

    # --- raw sums
    def _buffer(self, n: int) -> wp.array:
        if n not in self._acc:
            self._acc[n] = wp.zeros((n, NF), dtype=wp.float64, device=self.model.device)
        a = self._acc[n]
        a.zero_()
        return a

    def sums(self, state, y_hi: float, dy: float, n_bins: int, *, contacts: bool = True) -> np.ndarray:
        """Per-slab sums (n_bins, NF) [SI] for slabs [y_hi - (k+1) dy, y_hi - k dy], k = 0..n_bins-1."""
        acc = self._buffer(int(n_bins))
        self._launch_sums(state, y_hi, dy, acc, contacts=contacts)
        return acc.numpy()

    def _launch_sums(self, state, y_hi: float, dy: float, acc, *, contacts: bool = True) -> None:
        """Add the per-slab sums of ``state`` into the device array ``acc`` (n_bins, NF) (no zeroing, no copy)."""
        self._slabs.y_hi.fill_(float(y_hi))
        self._slabs.n_rows.fill_(int(acc.shape[0]))
        launch_sums(self, state, self._slabs, dy, acc, mass=self._mass, contacts=contacts)

    def top(self, state) -> float:
        """Highest top (y + r) of a mobile grain [m]."""
        self._top_buf.fill_(-1.0e30)
        wp.launch(self._top, self.model.n, inputs=[state.position, state.position_lo, self._radius, self._mass,
                                                   self._slabs.group, self._top_buf], device=self.model.device)
        return float(self._top_buf.numpy()[0])

    # --- free surface
    def surface(self, state) -> float:
        """Free-surface height y_s [m] (half-bulk solid-fraction crossing, see the module docstring)."""
        return free_surfaces([self], state, group=self._slabs.group, mass=self._mass, tops=self._top_buf,
                             groups=[0])[0]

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

    # --- time averaging: a ProfilerGroup of this profiler alone
    @property
    def n_samples(self) -> int:
        """Samples in the running sums since the last flush."""
        return 0 if self._average is None else int(self._average.n_samples[0])

    def accumulate(self, sim=None, *, state=None, step: int | None = None) -> None:
        """Add one sample of the state to the running sums on the device (module docstring: time averaging).
        ``sim``: the Simulation (default: the profiler's); or give ``state`` (a State of the same model) and
        ``step``. The first sample after a flush places the interval's slabs below its free surface (one small
        readback); later samples are one graph launch on a GPU (:class:`ProfilerGroup`)."""
        src = sim if sim is not None else self.sim
        state = state if state is not None else src.state
        if self._average is None:
            self._average = ProfilerGroup([self])
        self._average.accumulate(state, step=int(src.step_count if step is None else step), groups=[0])

    def flush(self, time: float | None = None, *, step: int | None = None, slope: float | None = None) -> Profile:
        """The mean of the samples accumulated since the last flush, as a Profile (time, step, slope default to
        the simulation's now: the end of the interval); resets the running sums."""
        if self.n_samples == 0:
            raise ValueError("SlabProfiler.flush: no sample since the last flush (call accumulate(sim) first)")
        sim = self.sim
        return self._average.flush(0, time=sim.time if time is None else time,
                                   step=sim.step_count if step is None else step,
                                   slope=sim.slope if slope is None else slope)

    def _profile_from_sums(self, acc, ys, *, time, step, slope, about_slab_velocity: bool = False,
                           n_samples: int = 1, sample_every: int = 0) -> Profile:
        """Profile from per-slab sums; ``about_slab_velocity``: the kinetic columns are already sums of
        m v' v' (time averages: :meth:`flush`), else sums of m v v (one state)."""
        M = acc[:, C_MASS]
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.stack([acc[:, C_PX], acc[:, C_PY], acc[:, C_PZ]], 1) / M[:, None]
        u0 = np.where(M[:, None] > 0, u, 0.0)
        V = self.stress_cross * self.dy
        if about_slab_velocity:
            kxy, kyy = acc[:, C_KXY], acc[:, C_KYY]
        else:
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
                       mass=M, d=self.d, rho=self.rho, n_samples=int(n_samples), sample_every=int(sample_every),
                       **der)


def _slabs(group, row0, n_rows, y_hi, device) -> "measure_kernels.Slabs":
    """A ``measure_kernels.Slabs`` on ``device`` (``group`` a device array to share, or per-grain ints)."""
    sl = measure_kernels.Slabs()
    sl.group = group if isinstance(group, wp.array) else wp.array(np.asarray(group, np.int32), dtype=wp.int32,
                                                                   device=device)
    sl.row0 = wp.array(np.asarray(row0, np.int32), dtype=wp.int32, device=device)
    sl.n_rows = wp.array(np.asarray(n_rows, np.int32), dtype=wp.int32, device=device)
    sl.y_hi = wp.array(np.asarray(y_hi, np.float64), dtype=wp.float64, device=device)
    return sl


def launch_sums(profiler: "SlabProfiler", state, slabs, dy: float, acc, *, mass, contacts: bool = True) -> None:
    """Add the per-slab sums of ``state``'s grains with nonzero ``mass`` (a device array, per grain [kg]) into
    ``acc`` (rows, NF) at the rows ``slabs`` gives their group (``measure_kernels.Slabs``; no zeroing, no copy):
    the kernels of ``profiler`` (any profiler of the model), one launch each."""
    md = profiler.model
    dy = wp.float64(dy)
    wp.launch(profiler._grain, md.n, inputs=[state.position, state.position_lo, state.velocity, profiler._radius,
                                             mass, slabs, dy, acc], device=md.device)
    if contacts:
        sol = profiler.sim.solver
        wp.launch(profiler._contact, md.n,
                  inputs=[sol.grains(state), sol.lists(state), sol.box, sol.contact_params, mass, slabs, dy, acc],
                  device=md.device)


def free_surfaces(profilers, state, *, group, mass, tops, groups) -> np.ndarray:
    """Free-surface height y_s [m] (module docstring) of each group g in ``groups``: the grains with nonzero
    ``mass`` (device, per grain [kg]) and ``group`` (device, per grain) g, measured as ``profilers[g]`` (their
    kernels, fine bin height and slab measure are those of ``profilers[0]`` but the measure); ``tops`` a device
    array of one float64 per profiler. One launch of the top and of the fine slab sums for all groups, and two
    small readbacks."""
    p0 = profilers[0]
    md, fine = p0.model, p0.fine
    tops.fill_(-1.0e30)
    wp.launch(p0._top, md.n, inputs=[state.position, state.position_lo, p0._radius, mass, group, tops],
              device=md.device)
    top = tops.numpy()
    y_top = {g: float(top[g]) + fine for g in groups}
    nb = {g: min(int(math.ceil(max(y_top[g], fine) / fine)) + 1, 200000) for g in groups}
    row0 = np.full(len(profilers), -1, np.int64)
    n_rows = np.zeros(len(profilers), np.int64)
    y_hi = np.zeros(len(profilers))
    r = 0
    for g in groups:
        row0[g], n_rows[g], y_hi[g] = r, nb[g], y_top[g]
        r += nb[g]
    acc = wp.zeros((max(r, 1), NF), dtype=wp.float64, device=md.device)
    launch_sums(p0, state, _slabs(group, row0, n_rows, y_hi, md.device), fine, acc, mass=mass, contacts=False)
    a = acc.numpy()
    return np.array([surface_from_fraction(a[row0[g]:row0[g] + nb[g], C_MEASURE] / profilers[g]._slab_measure(fine),
                                           y_top[g], fine) for g in groups])


class ProfilerGroup:
    """The time averages of several profilers of one model (the scenes of a batch: ``warpgran.batch``),
    sampled together: each :meth:`accumulate` launches the slab kernels once for all of them, where each
    profiler's own :meth:`SlabProfiler.accumulate` launches them over every grain of the model for its own. For
    K scenes that is K times fewer launches and K times less work per sample; the sums, and so the profiles, are
    those of the profilers' own accumulate and flush (bit for bit on the CPU, where atomic adds run in grain
    order: ``tests/test_batch.py``).

    ``profilers``: SlabProfilers of one model with disjoint measured grains and the same ``dy``, ``fine`` and
    ``n_above``; group g's slabs are rows ``row0[g]`` .. of one device accumulator."""

    def __init__(self, profilers):
        self.profilers = ps = list(profilers)
        if not ps:
            raise ValueError("ProfilerGroup: no profiler")
        p0 = ps[0]
        md = p0.model
        for p in ps[1:]:
            if p.model is not md or (p.dy, p.fine, p.n_above) != (p0.dy, p0.fine, p0.n_above):
                raise ValueError("ProfilerGroup: the profilers must share one model, dy, fine and n_above")
        group = np.zeros(md.n, np.int32)
        mass = np.zeros(md.n)
        for g, p in enumerate(ps):
            sel = p.mass_np > 0
            if np.any(mass[sel] > 0):
                raise ValueError(f"ProfilerGroup: profiler {g} measures grains of another profiler")
            group[sel] = g
            mass[sel] = p.mass_np[sel]
        dev = md.device
        self.model, self._p0 = md, p0
        self.n_rows = np.array([p.n_bins for p in ps], np.int64)
        self.row0 = np.concatenate([[0], np.cumsum(self.n_rows)[:-1]]).astype(np.int64)
        rows = int(self.n_rows.sum())
        self._mass = wp.array(mass, dtype=wp.float64, device=dev)
        self._group = wp.array(group, dtype=wp.int32, device=dev)
        self._slabs = _slabs(self._group, self.row0, self.n_rows, np.zeros(len(ps)), dev)
        self._sampled = None  # (row0, y_hi) last given to the device
        self._replay, self._replay_of = None, None  # the device part of accumulate, for one state
        self._sample = wp.zeros((rows, NF), dtype=wp.float64, device=dev)
        self._total = wp.zeros((rows, NF), dtype=wp.float64, device=dev)
        self._top = wp.zeros(len(ps), dtype=wp.float64, device=dev)
        self._host = None  # the running sums on the host, until the next accumulate
        self.n_samples = np.zeros(len(ps), np.int64)
        self.frame_surface = np.full(len(ps), np.nan)
        self._steps: list[list[int]] = [[] for _ in ps]

    def surfaces(self, state, groups) -> np.ndarray:
        """The free surface [m] of each group in ``groups`` (:meth:`SlabProfiler.surface` for each, from one
        launch of each kernel and two small readbacks)."""
        return free_surfaces(self.profilers, state, group=self._group, mass=self._mass, tops=self._top,
                             groups=groups)

    def accumulate(self, state, *, step: int, groups) -> None:
        """One sample of ``state`` added to the running sums of each group in ``groups`` (the others unchanged):
        :meth:`SlabProfiler.accumulate` for each, in one launch per kernel."""
        groups = [int(g) for g in groups]
        if not groups:
            return
        fresh = [g for g in groups if self.n_samples[g] == 0]
        if fresh:  # an interval's first sample places its slabs below the free surface found now
            for g, ys in zip(fresh, self.surfaces(state, fresh)):
                self.frame_surface[g] = ys
                self._steps[g] = []
                a = int(self.row0[g])
                self._total[a:a + int(self.n_rows[g])].zero_()
        row0 = np.full(len(self.profilers), -1, np.int64)
        y_hi = np.zeros(len(self.profilers))
        for g in groups:
            p = self.profilers[g]
            row0[g] = self.row0[g]
            y_hi[g] = self.frame_surface[g] + p.n_above * p.dy
        key = (row0.tobytes(), y_hi.tobytes())
        if key != self._sampled:  # a small copy to the device only when the sampled groups or frames change
            self._slabs.row0.assign(row0.astype(np.int32))
            self._slabs.y_hi.assign(y_hi)
            self._sampled = key
        if self._replay is None or self._replay_of is not state:
            def body():
                self._sample.zero_()
                launch_sums(self._p0, state, self._slabs, self._p0.dy, self._sample, mass=self._mass)
                wp.launch(self._p0._fold, self._sample.shape[0], inputs=[self._sample, self._total],
                          device=self.model.device)
            self._replay, self._replay_of = Replay(body, device=self.model.device), state
        self._replay()  # one graph launch on a GPU (warpgran.graphs)
        self._host = None
        for g in groups:
            self.n_samples[g] += 1
            self._steps[g].append(int(step))

    def flush(self, g: int, *, time: float, step: int, slope: float) -> Profile:
        """Group g's mean since its last flush (:meth:`SlabProfiler.flush`); resets its running sums."""
        n = int(self.n_samples[g])
        if n == 0:
            raise ValueError(f"ProfilerGroup.flush: no sample of group {g} since its last flush")
        if self._host is None:
            self._host = self._total.numpy()
        a = int(self.row0[g])
        mean = self._host[a:a + int(self.n_rows[g])] / n
        steps = self._steps[g]
        every = int(round((steps[-1] - steps[0]) / (n - 1))) if n > 1 else 0
        self.n_samples[g] = 0
        return self.profilers[g]._profile_from_sums(mean, self.frame_surface[g], time=time, step=step, slope=slope,
                                                    about_slab_velocity=True, n_samples=n, sample_every=every)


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


# ----------------------------------------------------------------------------- writer


def profile_attrs(profiler: "SlabProfiler", sim) -> dict:
    """The attributes a profiles file keeps beside its bins (bin height, density, the scene...): what
    ``load_profiles`` needs to read it back as the profiler's ``Profile``s."""
    return dict(dy=profiler.dy, n_above=profiler.n_above, d=profiler.d, rho=profiler.rho, dim=profiler.dim,
                thickness_2d=sim.model.thickness_2d, base_level=profiler.base_level, scene=sim.scene.to_json())


class ProfileWriter(Writer):
    """A ``writers.Writer`` (``write(sim)``, ``close()``): a profile per ``average`` calls, kept in ``self.profiles`` and, if
    a target is given, appended to HDF5 group ``/profiles`` (layout in :mod:`warpgran.profiles`).

    ``average`` = 1 (default): each call writes a snapshot. ``average`` = n > 1: each call adds a sample
    (:meth:`SlabProfiler.accumulate`) and every n-th call writes their mean (:meth:`SlabProfiler.flush`); with
    ``sim.run(steps, output_every=k)`` that is a profile every n k steps averaged over samples every k steps.
    ``close`` writes the mean of a last, incomplete interval (its ``n_samples`` says so).

    ``target``: a path (a new file; refuses to overwrite unless ``force``), an open ``h5py.File`` or
    ``h5py.Group`` (not in SWMR mode), or None (memory only). ``profiler``: an existing
    :class:`SlabProfiler` of the simulation (else one is made at the first write with ``dy``,
    ``n_above``, ``n_bins``)."""

    def __init__(self, target=None, *, dy: float | None = None, n_above: int | None = None,
                 n_bins: int | None = None, force: bool = False, group: str = "profiles", profiler=None,
                 average: int = 1):
        if int(average) < 1:
            raise ValueError(f"ProfileWriter: average = {average!r}: the number of samples per profile is >= 1")
        self.target, self.dy, self.n_above, self.n_bins = target, dy, n_above, n_bins
        self.force, self.group_name, self.average = force, group, int(average)
        self.profiler: SlabProfiler | None = profiler
        self.profiles: list[Profile] = []
        self._file = None
        self._group = None
        self._opened = False
        self._sim = None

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
        self._group = _pf.create_group(parent, self.group_name, depth=self.profiler.depth,
                                       attrs=profile_attrs(self.profiler, sim))

    def _emit(self, p: Profile) -> None:
        self.profiles.append(p)
        if self._group is not None:
            _pf.append(self._group, p)
            (self._file or self._group.file).flush()

    def write(self, sim) -> None:
        if not self._opened:
            self._open(sim)
        self._sim = sim
        if self.average == 1:
            self._emit(self.profiler.profile(sim.state))
            return
        self.profiler.accumulate(sim)
        if self.profiler.n_samples >= self.average:
            self._emit(self.profiler.flush())

    def close(self, status: str = "complete", message: str | None = None) -> None:
        if self.profiler is not None and self.profiler.n_samples > 0 and self._sim is not None:
            self._emit(self.profiler.flush())
        if self._file is not None:
            self._file.close()
            self._file = None


def save_profiles(path, profiles, *, profiler: "SlabProfiler", sim, group: str = "profiles") -> Path:
    """Write a list of profiles (one run, one profiler) to a new HDF5 file in the layout of
    :mod:`warpgran.profiles` (overwrites)."""
    return _pf.write_profiles(path, profiles, attrs=profile_attrs(profiler, sim), group=group, force=True)


__all__ = ["SlabProfiler", "Profile", "Averaged", "ProfileWriter", "average", "time_average", "ensemble_average",
           "depth_average", "lithostatic", "weight_above", "derived_fields", "surface_from_fraction", "read_profiles",
           "save_profiles", "load_profiles", "FIELDS", "PRIMARY", "DERIVED", "UNITS", "FORMAT"]
