"""Spatial sorting of the grains, as HOOMD-blue's particle sorter does: grains that are close in space are put
close in memory, so that a grain's neighbours are read from a few cache lines instead of scattered ones (the
bandwidth of a 10^6-grain step, issue 19). ``SolverOptions(sort_every=N)`` turns it on (off by default).

What a sort does. Every ``sort_every`` steps exactly, at a launch boundary of ``Solver.step`` (a launch is cut
there; every launch starts with a neighbour rebuild), each grain gets a key from the cell of the neighbour grid
that holds it (``sort_key``: the Morton (Z-order) index of the cell, or the cell list's row-major index; in a
batch the scene is the most significant part of the key, so scene k's grains stay in one block). A stable radix
sort of the keys gives the permutation ``perm`` (new slot s <- old slot perm[s]; ties keep their order, so the
permutation is deterministic on every device), and every per-grain array the step reads is gathered through it:
all arrays of the ``State`` (positions and their low parts, velocities and spins, full and half step, forces,
torques, positions of the last build), the model's radius, inverse mass and inverse inertia, per grain in a
batch the gravity, the scene index and the lifted grid offset, and the rebuild test's reference flow. The Verlet
lists move with their grains: each row is gathered, its partners renamed through the inverse permutation, and
sorted again by partner (the rebuild's merge walk needs sorted rows). The shear history is kept in the
orientation of the pair's lower index (``kernels.contact_law.contact_on``): where a pair's lower index changes,
the 3D history vector changes sign (the 2D scalar along t = z x n does not: n and the relative velocity both
turn), so every contact continues with the same spring. The device status's grain indices are renamed too.

Where the order shows. The sorted order lives only inside ``Solver.step``: the call ends by putting every array
back into the original grain order (``leave``) and the next call puts them back into the current order
(``enter``). Outside a step every array, host copy, output, checkpoint, batch member slice and failure message is
in the original order, with no reader to adapt; the cost is two permutations per ``Solver.step`` call (one
chunk of ``time.check_every`` steps in a ``Simulation``), a few steps' worth of memory traffic. ``order``
(current slot -> original grain id) and ``since`` (steps since the last sort) are all a continuation needs:
checkpoints hold them, so a resumed sorted run is bit-identical to the uninterrupted one.

Sorting changes the order of each grain's sum of contact forces (rows are sorted by slot) and the pair's
canonical orientation, so a sorted run differs from the unsorted one in the last bits, then by the growth of
round-off in a flow (tests/test_sorter.py states the tolerance); with sorting off nothing here runs.

No ``from __future__ import annotations`` here: Warp reads the kernels' annotations as objects.
"""

import functools
import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import warp as wp

from .kernels import STATUS_OK, Features, build_kernels, feature_module

SORT_KEYS = ("morton", "cell")


def check_sort_every(value, *, name: str = "sort_every", off_allowed: bool = True) -> int:
    """``value`` as the steps between sorts, or a ValueError naming ``name`` (the one check of
    ``SolverOptions.sort_every``, ``Solver.sort_every``, ``Sorter(every=)`` and ``--sort-every``): a whole number
    >= 1, or 0 (off) where ``off_allowed``."""
    lo = 0 if off_allowed else 1
    if not isinstance(value, int) or isinstance(value, bool) or value < lo:
        raise ValueError(f"{name} = {value!r}: a whole number of steps >= 1 between spatial sorts"
                         + (", or 0 (off)" if off_allowed else ""))
    return value


@functools.lru_cache(maxsize=None)
def sorter_kernels(features: Features) -> SimpleNamespace:
    """The sorter's kernels for ``features`` (a Warp module of their own: compiled only when sorting is on)."""
    ns = build_kernels(features)  # the step's types (velocities are float64 in "mixed")
    F, vec, vec3, vel, ang, hist = ns.F, ns.vec, ns.vec3, ns.vel, ns.ang, ns.hist
    hist_zero = ns.hist_zero  # kernels/geometry.py
    DIM = features.dim
    kernel, func = feature_module("warpgran.sorter", features)
    i64 = wp.int64

    @func
    def spread(v: int, bits: int, stride: int):
        """The bits of v placed every ``stride`` bits (the Morton interleave of one axis)."""
        out = i64(0)
        for b in range(bits):
            out = out | (i64((v >> b) & 1) << i64(stride * b))
        return out

    @kernel
    def sort_keys(x: wp.array(dtype=vec), scene: wp.array(dtype=wp.int32), batched: int, z_scale: F, inv_cell: F,
                  dims: wp.vec3i, morton: int, bits: int, cell_bits: int, keys: wp.array(dtype=i64),
                  values: wp.array(dtype=wp.int32)):
        """Key of grain i: (scene, cell) with the cell's Morton index (``morton``, ``bits`` per axis) or its
        row-major index (cz ny + cy) nx + cx, ``dims`` = (nx, ny, nz) cells; x (and z) periodic, y clamped into
        the grid (one scene's rows)."""
        i = wp.tid()
        nx, ny, nz = dims[0], dims[1], dims[2]
        p = x[i]
        cx = int(wp.floor(p[0] * inv_cell))
        cx = ((cx % nx) + nx) % nx
        cy = wp.clamp(int(wp.floor(p[1] * inv_cell)), 0, ny - 1)
        cz = int(0)
        if wp.static(DIM == 3):
            cz = int(wp.floor(p[2] * z_scale * inv_cell))
            cz = ((cz % nz) + nz) % nz
        c = i64(0)
        if morton != 0:
            c = spread(cx, bits, DIM) | (spread(cy, bits, DIM) << i64(1))
            if wp.static(DIM == 3):
                c = c | (spread(cz, bits, DIM) << i64(2))
        else:
            c = (i64(cz) * i64(ny) + i64(cy)) * i64(nx) + i64(cx)
        if batched != 0:
            c = c | (i64(scene[i]) << i64(cell_bits))
        keys[i] = c
        values[i] = i

    @kernel
    def invert(perm: wp.array(dtype=wp.int32), inv: wp.array(dtype=wp.int32)):
        s = wp.tid()
        inv[perm[s]] = s

    @kernel
    def compose(order: wp.array(dtype=wp.int32), perm: wp.array(dtype=wp.int32), new_order: wp.array(dtype=wp.int32),
                new_inverse: wp.array(dtype=wp.int32)):
        """The order after a sort: slot s now holds the grain of old slot perm[s], original id order[perm[s]]."""
        s = wp.tid()
        g = order[perm[s]]
        new_order[s] = g
        new_inverse[g] = s

    @kernel
    def permute_lists(perm: wp.array(dtype=wp.int32), inv: wp.array(dtype=wp.int32),
                      count: wp.array(dtype=wp.int32), index: wp.array2d(dtype=wp.int32),
                      hists: wp.array2d(dtype=hist), new_count: wp.array(dtype=wp.int32),
                      new_index: wp.array2d(dtype=wp.int32), new_hist: wp.array2d(dtype=hist)):
        """Row s of the new lists: the row of old slot perm[s], partners renamed (inv), sorted by partner (an
        insertion sort), the history turned where the pair's lower index changes (3D); unused slots zero."""
        s = wp.tid()
        src = perm[s]
        cnt = count[src]
        new_count[s] = cnt
        for k in range(cnt):
            j = index[k, src]
            jn = inv[j]
            h = hists[k, src]
            if wp.static(DIM == 3):
                if (src < j and s > jn) or (src > j and s < jn):
                    h = -h
            q = k
            while q > 0 and new_index[q - 1, s] > jn:
                new_index[q, s] = new_index[q - 1, s]
                new_hist[q, s] = new_hist[q - 1, s]
                q -= 1
            new_index[q, s] = jn
            new_hist[q, s] = h
        for k in range(cnt, new_index.shape[0]):
            new_index[k, s] = 0
            new_hist[k, s] = hist_zero()

    @kernel
    def remap_status(status: wp.array(dtype=wp.int32), inv: wp.array(dtype=wp.int32), n: int):
        """The grain indices of a failure (status[1], status[2]) renamed into the new order."""
        if status[0] != STATUS_OK:
            for q in range(1, 3):
                v = status[q]
                if v >= 0 and v < n:
                    status[q] = inv[v]

    @kernel
    def gather(src: wp.array(dtype=Any), perm: wp.array(dtype=wp.int32), dst: wp.array(dtype=Any)):
        """dst[s] = src[perm[s]] (generic: one overload per element type, made at its first launch)."""
        s = wp.tid()
        dst[s] = src[perm[s]]

    return SimpleNamespace(sort_keys=sort_keys, invert=invert, compose=compose, permute_lists=permute_lists,
                           remap_status=remap_status, vec=vec, vel=vel, ang=ang, F=F, gather=gather)


class Sorter:
    """The spatial sorter of one ``Solver`` (module docstring). ``every``: steps between sorts (>= 1); ``key``:
    ``"morton"`` or ``"cell"`` (``SORT_KEYS``). Built by ``Solver`` from ``SolverOptions(sort_every, sort_key)``.

    ``order`` (device, int32): current slot -> original grain id inside ``Solver.step`` (outside a step the
    arrays are in the original order); ``since``: steps since the last sort (the first launch sorts);
    ``sorts``: sorts done; ``permutations``: array permutations done (sorts, enters and leaves)."""

    def __init__(self, model, neighbors, status: wp.array, *, every: int, key: str = "morton"):
        check_sort_every(every, name="Sorter(every=)", off_allowed=False)
        if key not in SORT_KEYS:
            raise ValueError(f"Sorter key = {key!r}: expected one of {', '.join(SORT_KEYS)}")
        self.model, self.neighbors, self.status = model, neighbors, status
        self.every, self.key = every, key
        self.k = sorter_kernels(model.features)
        n, dev = model.n, model.device
        self.n = n
        ident = np.arange(n, dtype=np.int32)
        self.order = wp.array(ident, dtype=wp.int32, device=dev)
        self.inverse = wp.array(ident, dtype=wp.int32, device=dev)
        self.identity = True  # order is the identity: enter and leave have nothing to do
        self.since = every
        self.sorts = 0
        self.permutations = 0
        z = lambda dtype, m=n: wp.zeros(m, dtype=dtype, device=dev)  # noqa: E731
        self._keys, self._values = z(wp.int64, 2 * n), z(wp.int32, 2 * n)
        self._perm, self._inv = z(wp.int32), z(wp.int32)
        self._new_order, self._new_inverse = z(wp.int32), z(wp.int32)
        k = self.k
        self._scratch = {"vec": z(k.vec), "vel": z(k.vel), "ang": z(k.ang), "F": z(k.F), "i32": z(wp.int32)}
        # the cells of the key: the neighbour grid's, y counted within one scene (ref_bins rows in a batch)
        nb = neighbors
        nx, ny, nz = nb.grid_dims
        self._ny = nb.ref_bins if model.features.batched else ny
        self._dims = (nx, self._ny, nz)
        dim = model.dim
        axes = (nx, self._ny) + ((nz,) if dim == 3 else ())
        self._bits = max(int(math.ceil(math.log2(max(d, 2)))) for d in axes)  # Morton bits per axis
        if key == "morton":
            self._cell_bits = dim * self._bits
        else:
            self._cell_bits = max(1, int(math.ceil(math.log2(max(nx * self._ny * nz, 2)))))
        scene_bits = int(math.ceil(math.log2(max(int(model.n_scenes), 2)))) if model.features.batched else 0
        self._end_bit = self._cell_bits + scene_bits
        if self._end_bit > 63:
            raise ValueError(f"SolverOptions.sort_key = {key!r}: the sort key of {self._dims} cells"
                             f"{f' in {model.n_scenes} scenes' if scene_bits else ''} needs {self._end_bit} bits "
                             "(> 63): use sort_key='cell' or a smaller batch")

    # ------------------------------------------------------------------ schedule

    def due(self) -> bool:
        """A sort is due now (``every`` steps since the last one; ``Solver.step`` ends its launches there)."""
        return self.since >= self.every

    def advance(self, steps: int) -> None:
        """Count ``steps`` steps taken (kept, not undone) since the last sort."""
        self.since += int(steps)

    # ------------------------------------------------------------------ order

    def enter(self, state, control) -> None:
        """At the start of ``Solver.step``: every array from the original order into the current one."""
        if not self.identity:
            self._permute(state, control, self.order, self.inverse)

    def leave(self, state, control) -> None:
        """At the end of ``Solver.step``: every array back into the original grain order."""
        if not self.identity:
            self._permute(state, control, self.inverse, self.order)

    def sort(self, state, control) -> None:
        """Sort the grains by the key of their cells now (arrays in the current order) and update ``order``."""
        k, md, nb = self.k, self.model, self.neighbors
        n, dev = self.n, md.device
        nx, ny, nz = self._dims
        batched = md.features.batched
        wp.launch(k.sort_keys, n, inputs=[state.position, nb.scene_index, int(batched), k.F(nb.z_scale),
                                          k.F(1.0 / nb.cell), wp.vec3i(nx, ny, nz), int(self.key == "morton"), self._bits,
                                          self._cell_bits, self._keys, self._values], device=dev)
        wp.utils.radix_sort_pairs(self._keys, self._values, n, end_bit=self._end_bit)
        wp.copy(self._perm, self._values, count=n)
        wp.launch(k.invert, n, inputs=[self._perm, self._inv], device=dev)
        self._permute(state, control, self._perm, self._inv)
        wp.launch(k.compose, n, inputs=[self.order, self._perm, self._new_order, self._new_inverse], device=dev)
        wp.copy(self.order, self._new_order)
        wp.copy(self.inverse, self._new_inverse)
        self.identity = False
        self.since = 0
        self.sorts += 1

    def order_numpy(self) -> np.ndarray:
        """``order`` on the host (for checkpoints)."""
        return self.order.numpy().copy()

    def set_order(self, order, *, since: int | None = None) -> None:
        """Continue with the order ``order`` (a permutation of 0 .. n-1, as ``order_numpy`` returns) and, if
        given, ``since`` steps since the last sort (a checkpoint's)."""
        a = np.asarray(order)
        if a.shape != (self.n,) or not np.array_equal(np.sort(a), np.arange(self.n)):
            raise ValueError(f"sort order: a permutation of 0 .. {self.n - 1} expected (shape {a.shape})")
        a = a.astype(np.int32)
        inv = np.empty_like(a)
        inv[a] = np.arange(self.n, dtype=np.int32)
        self.order.assign(a)
        self.inverse.assign(inv)
        self.identity = bool(np.array_equal(a, np.arange(self.n)))
        if since is not None:
            self.since = int(since)

    # ------------------------------------------------------------------ permutation

    def arrays(self, state, control) -> list:
        """(array, element kind) of every per-grain array the step reads, but the lists."""
        md, nb = self.model, self.neighbors
        out = [(state.position, "vec"), (state.position_lo, "vec"), (state.velocity, "vel"),
               (state.angular_velocity, "ang"), (state.force, "vec"), (state.torque, "ang"),
               (state.velocity_half, "vel"), (state.angular_velocity_half, "ang"), (state.x_build, "vec"),
               (md.radius, "F"), (md.inv_mass, "F"), (md.inv_inertia, "F"), (nb.u_ref, "F")]
        if md.features.batched:
            out += [(control.gravity, "vec"), (nb.grid_offset, "F"), (nb.scene_index, "i32")]
        return out

    def _permute(self, state, control, perm: wp.array, inv: wp.array) -> None:
        """Every per-grain array: new slot s <- old slot perm[s]; list partners and status renamed by ``inv``
        (old slot -> new slot). The lists are gathered into the neighbour build's buffers (free between
        rebuilds) and copied back, so every array keeps its address (captured graphs stay valid)."""
        k, md, nb = self.k, self.model, self.neighbors
        n, dev = self.n, md.device
        wp.launch(k.permute_lists, n, inputs=[perm, inv, state.nbr_count, state.nbr_index, state.nbr_hist,
                                              nb.new_count, nb.new_index, nb.new_hist], device=dev)
        wp.copy(state.nbr_count, nb.new_count)
        wp.copy(state.nbr_index, nb.new_index)
        wp.copy(state.nbr_hist, nb.new_hist)
        for arr, kind in self.arrays(state, control):
            if arr.shape[0] != n:
                raise ValueError(f"Sorter: a per-grain array of shape {arr.shape} for {n} grains")
            tmp = self._scratch[kind]
            wp.launch(k.gather, n, inputs=[arr, perm, tmp], device=dev)
            wp.copy(arr, tmp)
        wp.launch(k.remap_status, 1, inputs=[self.status, inv, n], device=dev)
        self.permutations += 1
