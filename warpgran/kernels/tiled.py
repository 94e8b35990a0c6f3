"""The tiled scheme (``Solver.scheme = "tiled"``, issue 19 item 2): one launch per step, a block of threads per
few grains, one thread per neighbour slot.

A small system's step is bound by memory latency: in ``step_fused`` one thread per grain walks its neighbour slots
one after another (one dependent load each, software-pipelined), in ``contact_forces`` + ``kick_drift`` a thread
per slot waits for one load but the step takes two launches. Here a block of ``G * S`` threads (``S`` =
``max_neighbors`` slots, ``G`` grains per block) evaluates every slot of its grains at once, as
``contact_forces`` does; the slot forces go into a tile (shared memory), and every thread of a grain sums that
grain's slots in list order from it, so the sum is the one of ``force_sum``, bit for bit. One thread per grain
then kicks and drifts it, as ``step_fused`` does (ping-pong buffers: no grain reads a neighbour already moved).
The arithmetic is that of ``step_fused``: the scheme is bit-identical to the others.

On a CPU without cooperative blocks (``wp.config.enable_cpu_blocks`` False: a block is one thread) each block's
single thread does its ``G`` grains one after another with ``force_sum``, which is ``step_fused`` itself; with
cooperative blocks the tile path runs on the CPU too (``tests/test_tiled.py`` tests both against ``fused``).

A Warp module of its own (``feature_module``): it compiles only when the scheme is used, and its block size
does not make the step's module compile twice.
"""

import functools
import math
from types import SimpleNamespace

import warp as wp

from . import build_kernels
from .features import Features, feature_module

WARP_LANES = 32


def block_shape(max_neighbors: int) -> tuple[int, int]:
    """(grains per block G, threads per block): G = max(1, 32 // S) grains of S = ``max_neighbors`` slots, the
    block rounded up to whole warps of 32 (lanes past G * S idle)."""
    s = int(max_neighbors)
    g = max(1, WARP_LANES // s)
    return g, WARP_LANES * int(math.ceil(g * s / WARP_LANES))


@functools.lru_cache(maxsize=None)
def tiled_kernels(features: Features) -> SimpleNamespace:
    """``step_tiled`` for ``features`` (cached): force_kick of step n and drift of step n + 1, as ``step_fused``."""
    ns = build_kernels(features)
    F, vec, ang = ns.F, ns.vec, ns.ang
    COMP, ROTATION, FIXED, TANGENTIAL = ns.COMP, ns.ROTATION, ns.FIXED, ns.TANGENTIAL
    ang_zero, contact_on, pair_scale, force_sum = ns.ang_zero, ns.contact_on, ns.pair_scale, ns.force_sum
    flag_overlap, coefficients = ns.flag_overlap, ns.coefficients
    carry_glued, finish_step = ns.carry_glued, ns.finish_step
    Grains, Kicked, Lists, ContactParams = ns.Grains, ns.Kicked, ns.Lists, ns.ContactParams
    StepParams, Reference, Flags = ns.StepParams, ns.Reference, ns.Flags
    kernel, func = feature_module("warpgran.kernels.tiled", features)

    @func
    def slot_contact(i: int, k: int, grains: Grains, lists: Lists, sp: StepParams, cp: ContactParams,
                     flags: Flags):
        """Force and torque on grain i from its k-th listed neighbour (k < its count), history updated: the
        arithmetic of one slot of ``force_sum`` (and of ``contact_forces``)."""
        x = grains.x
        v_half = grains.v_half
        w_half = grains.w_half
        radius = grains.radius
        inv_mass = grains.inv_mass
        j = lists.index[k, i]
        kn, kt, cn, mu, ct = coefficients(cp, i)
        xi_ = x[i]
        loi = vec()
        loj = vec()
        wi = ang_zero()
        wj = ang_zero()
        if wp.static(COMP):
            loi = grains.x_lo[i]
            loj = grains.x_lo[j]
        if wp.static(ROTATION):
            wi = w_half[i]
            wj = w_half[j]
        ri = radius[i]
        rj = radius[j]
        im = inv_mass[i]
        imj = inv_mass[j]
        m_eff = F(1.0) / (im + imj)
        ksc = pair_scale(im, imj)
        fo, to, s_new, fn, xi, dx = contact_on(i, j, xi_, x[j], loi, loj, v_half[i], v_half[j], wi, wj, ri, rj,
                                               m_eff, lists.hist[k, i], sp.dt, kn * ksc, kt * ksc, cn, mu, ct,
                                               sp.box)
        if wp.static(TANGENTIAL == "history"):
            lists.hist[k, i] = s_new
        flag_overlap(i, j, xi, ri, rj, cp.max_overlap, flags.status)
        return fo, to

    @func
    def kick_and_drift(i: int, fsum: vec, tsum: ang, grains: Grains, gravity: wp.array(dtype=vec),
                       sp: StepParams, kick: Kicked, ref: Reference, tau: F, out: Grains, flags: Flags):
        """The rest of ``step_fused`` for grain i once its contact sums are known (a glued grain is copied)."""
        im = grains.inv_mass[i]
        if wp.static(FIXED):
            if im == F(0.0):
                carry_glued(i, grains, out)
                return
        wi = ang_zero()
        if wp.static(ROTATION):
            wi = grains.w_half[i]
        finish_step(i, im, fsum, tsum, grains.v_half[i], wi, grains, gravity, sp, kick, ref, tau, out, flags)

    @kernel
    def step_tiled(grains: Grains, lists: Lists, gravity: wp.array(dtype=vec), sp: StepParams, cp: ContactParams,
                   kick: Kicked, ref: Reference, tau: F, out: Grains, flags: Flags, per_block: int):
        """Launched as ``wp.launch_tiled(dim=[ceil(n / per_block)], block_dim=block_shape(S)[1])``: block b holds
        grains b * per_block .. (module docstring)."""
        blk, lane = wp.tid()
        n = grains.x.shape[0]
        S = lists.index.shape[0]
        B = wp.block_dim()
        if blk == 0 and lane == 0:
            flags.step[0] = flags.step[0] + wp.int64(1)
        if B < per_block * S:  # a CPU block of one thread: its grains one after another, as step_fused
            for g in range(per_block):
                i = blk * per_block + g
                if i < n:
                    fsum, tsum, vi, wi = force_sum(i, grains, lists, sp, cp, flags)
                    kick_and_drift(i, fsum, tsum, grains, gravity, sp, kick, ref, tau, out, flags)
            return
        gi = lane // S  # this thread's grain in the block, and its slot
        k = lane - gi * S
        i = blk * per_block + gi
        cnt = int(0)
        if gi < per_block and i < n:
            cnt = lists.count[i]  # 0 for glued grains
        fo = vec()
        to = ang_zero()
        if k < cnt:
            fo, to = slot_contact(i, k, grains, lists, sp, cp, flags)
        tf = wp.tile(fo, preserve_type=True)
        fsum = vec()
        tsum = ang_zero()
        for s in range(S):  # every thread the same extracts (no divergent tile access); sums in slot order
            e = wp.min(gi * S + s, B - 1)
            fsum = wp.where(s < cnt, fsum + wp.tile_extract(tf, e), fsum)
        if wp.static(ROTATION):
            tt = wp.tile(to, preserve_type=True)
            for s in range(S):
                e = wp.min(gi * S + s, B - 1)
                tsum = wp.where(s < cnt, tsum + wp.tile_extract(tt, e), tsum)
        if k == 0 and gi < per_block and i < n:
            kick_and_drift(i, fsum, tsum, grains, gravity, sp, kick, ref, tau, out, flags)

    return SimpleNamespace(step_tiled=step_tiled, block_shape=block_shape)
