"""Measurement kernels, specialised per feature set as the step's kernels (``warpgran.kernels``): the per-slab sums
of the depth profiles (``warpgran.measure``; the method is in its docstring) and the per-grain contact pressure
(``Simulation.contact_pressure``). Forces are those of the last step: the contact law with dt = 0 (the shear
history is not advanced).

No ``from __future__ import annotations`` here: Warp reads the kernels' annotations as objects.
"""

import functools
from types import SimpleNamespace

import warp as wp

from .kernels import build_kernels, feature_module
from .kernels.features import keyed_as_build


@wp.struct
class Slabs:
    """Where each grain's slab sums go: grain i belongs to group ``group[i]`` (a scene of a batch; 0 for a lone
    profiler), whose slabs are rows ``row0[g] .. row0[g] + n_rows[g] - 1`` of the accumulator, slab k spanning
    heights [y_hi[g] - (k+1) dy, y_hi[g] - k dy] [m]; ``row0[g] < 0``: group g is not summed by this launch.
    One launch of ``grain_slabs`` or ``contact_slabs`` thus samples every scene of a batch
    (``warpgran.measure.ProfilerGroup``)."""

    group: wp.array(dtype=wp.int32)
    row0: wp.array(dtype=wp.int32)
    n_rows: wp.array(dtype=wp.int32)
    y_hi: wp.array(dtype=wp.float64)


@functools.lru_cache(maxsize=None)
def build(features) -> SimpleNamespace:
    """The measurement kernels of ``features`` (cached per feature set): ``grain_slabs``, ``contact_slabs``,
    ``top_of_grains``, ``fold_sample`` (``warpgran.measure.SlabProfiler``) and ``contact_stress``
    (``Simulation.contact_pressure``)."""
    # the step's namespace (types, switches, funcs) with the decorators of this module of its own
    ns = SimpleNamespace(**vars(build_kernels(features)))
    ns.kernel, ns.func = (keyed_as_build(d) for d in feature_module("warpgran.measure", features))
    ns.f64 = wp.float64
    ns.Slabs = Slabs
    _grain_slabs(features, ns)
    _contact_slabs(features, ns)
    _contact_stress(features, ns)
    return SimpleNamespace(grain_slabs=ns.grain_slabs, contact_slabs=ns.contact_slabs, top_of_grains=ns.top_of_grains,
                           fold_sample=ns.fold_sample, contact_stress=ns.contact_stress)


def _grain_slabs(features, ns) -> None:
    """``below`` (the part of a grain below a plane) and ``grain_slabs``: a grain's volume, mass and momentum by
    slab."""
    vec, vel, f64 = ns.vec, ns.vel, ns.f64
    DIM, Slabs = ns.DIM, ns.Slabs
    kernel, func = ns.kernel, ns.func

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
        slabs: Slabs,
        dy: wp.float64,
        acc: wp.array2d(dtype=wp.float64),
    ):
        i = wp.tid()
        m = mass[i]
        if m == f64(0.0):
            return
        g = slabs.group[i]
        r0 = slabs.row0[g]
        if r0 < 0:
            return  # a group not sampled by this launch
        y_hi = slabs.y_hi[g]
        nb = slabs.n_rows[g]
        r = radius[i]
        y = f64(x[i][1]) + f64(x_lo[i][1])
        vi = v[i]
        vx = f64(vi[0])
        vy = f64(vi[1])
        vz = f64(0.0)
        if wp.static(DIM == 3):
            vz = f64(vi[2])
        total = below(r, r)
        k0 = wp.max(int(wp.floor((y_hi - (y + r)) / dy)), 0)
        k1 = wp.min(int(wp.floor((y_hi - (y - r)) / dy)), nb - 1)
        for kk in range(k0, k1 + 1):
            top = y_hi - f64(kk) * dy
            part = below(top - y, r) - below(top - dy - y, r)
            if part > f64(0.0):
                w = part / total
                mw = m * w
                wp.atomic_add(acc, r0 + kk, 0, part)
                wp.atomic_add(acc, r0 + kk, 1, mw)
                wp.atomic_add(acc, r0 + kk, 2, mw * vx)
                wp.atomic_add(acc, r0 + kk, 3, mw * vy)
                wp.atomic_add(acc, r0 + kk, 4, mw * vz)
                wp.atomic_add(acc, r0 + kk, 5, mw * vx * vx)
                wp.atomic_add(acc, r0 + kk, 6, mw * vx * vy)
                wp.atomic_add(acc, r0 + kk, 7, mw * vy * vy)
                wp.atomic_add(acc, r0 + kk, 12, w)

    vars(ns).update(below=below, grain_slabs=grain_slabs)


def _contact_slabs(features, ns) -> None:
    """``contact_slabs`` (the contact stress by slab), ``top_of_grains`` (the top of the measured grains) and
    ``fold_sample`` (one sample added to the totals)."""
    F, vec, f64 = ns.F, ns.vec, ns.f64
    kernel = ns.kernel
    contact_on, pair_scale = ns.contact_on, ns.pair_scale
    Grains, Lists, ContactParams, Slabs = ns.Grains, ns.Lists, ns.ContactParams, ns.Slabs
    coefficients = ns.coefficients

    @kernel
    def contact_slabs(grains: Grains, lists: Lists, box: vec, cp: ContactParams,
                      mass: wp.array(dtype=wp.float64),  # the profiler's: 0 for glued grains and grains not measured
                      slabs: Slabs, dy: wp.float64, acc: wp.array2d(dtype=wp.float64)):
        i = wp.tid()
        x = grains.x
        x_lo = grains.x_lo
        v_half = grains.v_half
        w_half = grains.w_half
        radius = grains.radius
        inv_mass = grains.inv_mass
        nbr_count = lists.count
        nbr_index = lists.index
        nbr_hist = lists.hist
        kn, kt, cn, mu, ct = coefficients(cp, i)
        imi = inv_mass[i]
        if imi == F(0.0) or mass[i] == f64(0.0):
            return  # glued grains have no list; their contacts are in the mobile partner's list
        g = slabs.group[i]
        r0 = slabs.row0[g]
        if r0 < 0:
            return
        y_hi = slabs.y_hi[g]
        nb = slabs.n_rows[g]
        xi_ = x[i]
        ri = radius[i]
        wi = w_half[i]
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
                        wp.atomic_add(acc, r0 + kk, 8, fx * lx)
                        wp.atomic_add(acc, r0 + kk, 9, fx * ly)
                        wp.atomic_add(acc, r0 + kk, 10, fy * lx)
                        wp.atomic_add(acc, r0 + kk, 11, fy * ly)
                else:
                    k0 = wp.max(int(wp.floor((y_hi - hi) / dy)), 0)
                    k1 = wp.min(int(wp.floor((y_hi - lo) / dy)), nb - 1)
                    for kk in range(k0, k1 + 1):
                        top = y_hi - f64(kk) * dy
                        inside = wp.min(hi, top) - wp.max(lo, top - dy)
                        if inside > f64(0.0):
                            phi = inside / span
                            wp.atomic_add(acc, r0 + kk, 8, phi * fx * lx)
                            wp.atomic_add(acc, r0 + kk, 9, phi * fx * ly)
                            wp.atomic_add(acc, r0 + kk, 10, phi * fy * lx)
                            wp.atomic_add(acc, r0 + kk, 11, phi * fy * ly)

    @kernel
    def top_of_grains(x: wp.array(dtype=vec), x_lo: wp.array(dtype=vec), radius: wp.array(dtype=wp.float64),
                      mass: wp.array(dtype=wp.float64), group: wp.array(dtype=wp.int32),
                      out: wp.array(dtype=wp.float64)):
        """out[g] = max(out[g], the top y + r of each measured grain of group g) [m]."""
        i = wp.tid()
        if mass[i] > f64(0.0):
            wp.atomic_max(out, group[i], f64(x[i][1]) + f64(x_lo[i][1]) + radius[i])

    @kernel
    def fold_sample(sample: wp.array2d(dtype=wp.float64), total: wp.array2d(dtype=wp.float64)):
        """total += one sample's per-slab sums, with the kinetic columns taken about that sample's slab
        velocity: sum m v'_a v'_b = sum m v_a v_b - P_a P_b / M (one thread per slab)."""
        k = wp.tid()
        M = sample[k, 1]
        for c in range(13):
            val = sample[k, c]
            if M > f64(0.0):
                if c == 5:
                    val = val - sample[k, 2] * sample[k, 2] / M
                elif c == 6:
                    val = val - sample[k, 2] * sample[k, 3] / M
                elif c == 7:
                    val = val - sample[k, 3] * sample[k, 3] / M
            total[k, c] = total[k, c] + val

    vars(ns).update(contact_slabs=contact_slabs, top_of_grains=top_of_grains, fold_sample=fold_sample)


def _contact_stress(features, ns) -> None:
    """``contact_stress``: the contact pressure and the coordination of each grain."""
    F, vec = ns.F, ns.vec
    DIM, FIXED, ROTATION, COMP = ns.DIM, ns.FIXED, ns.ROTATION, ns.COMP
    kernel = ns.kernel
    contact_on, pair_scale, ang_zero = ns.contact_on, ns.pair_scale, ns.ang_zero
    Grains, Lists, ContactParams = ns.Grains, ns.Lists, ns.ContactParams
    coefficients = ns.coefficients

    @kernel
    def contact_stress(grains: Grains, volume: wp.array(dtype=F), lists: Lists, box: vec, cp: ContactParams,
                       pressure: wp.array(dtype=F), coordination: wp.array(dtype=wp.int32)):
        """Per-grain contact pressure p_i = sum_c l_c (F_c . n_c) / (dim V_i) [Pa]
        (minus the trace of the grain's mean stress over dim; positive in compression),
        from the forces of the last step (history not advanced), and the contact count."""
        i = wp.tid()
        x = grains.x
        x_lo = grains.x_lo
        v_half = grains.v_half
        w_half = grains.w_half
        radius = grains.radius
        inv_mass = grains.inv_mass
        nbr_count = lists.count
        nbr_index = lists.index
        nbr_hist = lists.hist
        kn, kt, cn, mu, ct = coefficients(cp, i)
        if wp.static(FIXED):
            if inv_mass[i] == F(0.0):
                pressure[i] = F(0.0)
                coordination[i] = 0
                return
        xi_ = x[i]
        ri = radius[i]
        wi = ang_zero()
        if wp.static(ROTATION):
            wi = w_half[i]
        p = F(0.0)
        nc = int(0)
        for k in range(nbr_count[i]):
            j = nbr_index[k, i]
            wj = ang_zero()
            if wp.static(ROTATION):
                wj = w_half[j]
            m_eff = F(1.0) / (inv_mass[i] + inv_mass[j])
            ksc = pair_scale(inv_mass[i], inv_mass[j])
            loi = vec()
            loj = vec()
            if wp.static(COMP):
                loi = x_lo[i]
                loj = x_lo[j]
            fo, to, s_new, fn, xi, d = contact_on(i, j, xi_, x[j], loi, loj, v_half[i], v_half[j], wi, wj, ri,
                                                  radius[j], m_eff, nbr_hist[k, i], F(0.0), kn * ksc, kt * ksc, cn, mu,
                                                  ct, box)
            if xi > F(0.0):
                dist = wp.length(d)
                p = p + (ri - F(0.5) * xi) * wp.dot(fo, d) / dist
                nc += 1
        pressure[i] = p / (F(float(DIM)) * volume[i])
        coordination[i] = nc

    vars(ns).update(contact_stress=contact_stress)
