"""Grains that leave the box: a kernel flagging mobile grains outside [y_lo, y_hi] (``Simulation`` raises on it).

No ``from __future__ import annotations`` here: Warp reads the kernel's annotations as objects.
"""

import functools

import warp as wp

from .kernels import Features, feature_module, types_for


@functools.lru_cache(maxsize=None)
def escape_kernel(features: Features):
    """flag[0] = lowest index of a mobile grain (1/m > 0) below y_lo, flag[1] = lowest above y_hi (flags start at
    n: none)."""
    F, vec, _, _, _ = types_for(features)
    kernel, _ = feature_module("warpgran.escape", features)

    @kernel
    def escaped(x: wp.array(dtype=vec), inv_mass: wp.array(dtype=F), y_lo: F, y_hi: F,
                flag: wp.array(dtype=wp.int32)):
        i = wp.tid()
        if inv_mass[i] > F(0.0):
            y = x[i][1]
            if y < y_lo:
                wp.atomic_min(flag, 0, i)
            if y > y_hi:
                wp.atomic_min(flag, 1, i)

    return escaped
