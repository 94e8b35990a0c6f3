"""Verlet neighbour lists of one Model: the search grid (Warp's ``wp.HashGrid`` or our counting-sort cell list
over the same cells), the buffers of the lists being built, the reference shear flow of the rebuild test, and
the rebuild itself. ``Solver`` composes one ``NeighborList``; the kernels are in ``warpgran.kernels.neighbors``.

Periodicity with the hash grid: ``wp.HashGrid`` wraps cell indices with a modulo, so it is periodic along an
axis only if (cells x cell width) equals the box length exactly. The cell width is chosen as
L_x / floor(L_x / cutoff); in 3D the z coordinate handed to the grid is rescaled by (cell width)/(L_z/n_z) so
that z tiles exactly too (queries use a radius enlarged by that factor). The cell list bins the same grid
points into the same cells (x and z periodic, y clamped). Distances are always minimum-image distances in
physical space.

A batch of scenes (``warpgran.batch``): scene k's grid points are lifted by k * span + 2 cells, span a whole
number of cells above the tallest scene plus two cutoffs, so that cells never hold two scenes' grains (grains
flying above their scene's span only cost search time: their physical distance keeps them unlisted); the
reference flow has ``ref_bins`` bins per scene.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from .model import Model, State

# neighbour search by our counting-sort cell list instead of Warp's HashGrid (NeighborList.cell_list) by default up
# to this many grains (measured faster at 9328 grains on an H100 and on the CPU; larger sizes not measured)
CELL_LIST_MAX_GRAINS = 16384


class NeighborList:
    """The neighbour search of one Model (module docstring). ``status``: the device status array the build
    flags a neighbour overflow in (the solver's). ``cell_list``: None (the default by size, see
    ``cell_list``), True or False. ``shear_reference``: the rebuild test's reference (see ``shear_reference``)."""

    def __init__(self, model: Model, status: wp.array, *, height_hint: float | None = None,
                 cell_list: bool | None = None, shear_reference: bool = True):
        self.model = model
        k = self.k = model.kernels
        dev = model.device
        n, m = model.n, model.max_neighbors
        self.status = status
        self.cutoff = 2.0 * model.r_max + model.skin
        self._init_grid(height_hint)
        self.cell_list = cell_list
        self._cells = None  # the Cells bundle of the cell list (made at its first use)
        self.points = wp.zeros(n, dtype=k.vec3, device=dev)
        self.new_count = wp.zeros(n, dtype=wp.int32, device=dev)
        self.new_index = wp.zeros((m, n), dtype=wp.int32, device=dev)
        self.new_hist = wp.zeros((m, n), dtype=k.hist, device=dev)
        self.new_lists = k.fill(k.Lists, count=self.new_count, index=self.new_index, hist=self.new_hist)
        self.rebuild_count = wp.zeros(1, dtype=wp.int32, device=dev)  # builds on the device, graphs included
        # reference shear flow for the rebuild criterion: mean v_x in bins of one cell height, set at each rebuild
        F = k.F
        nb = self.ref_bins * self.n_scenes
        self._ref_sum = wp.zeros(nb, dtype=F, device=dev)
        self._ref_count = wp.zeros(nb, dtype=F, device=dev)
        self._ref_v = wp.zeros(nb, dtype=F, device=dev)
        self.ref_g = wp.zeros(1, dtype=F, device=dev)  # the profile's largest shear G [1/s]
        self.u_ref = wp.zeros(n, dtype=F, device=dev)  # the profile at each grain's build height [m/s]
        self.shear_reference = shear_reference

    def _init_grid(self, height_hint: float | None) -> None:
        """Cells of one cutoff or more that tile the periodic lengths exactly; the grid offsets of a batch."""
        md, k = self.model, self.k
        Lx = md.box[0]
        nx = max(1, int(Lx // self.cutoff))
        self.cell = Lx / nx  # cell width [m]
        nz, self.z_scale = 1, 1.0
        if md.dim == 3:
            Lz = md.box[2]
            nz = max(1, int(Lz // self.cutoff))
            self.z_scale = self.cell / (Lz / nz)
        height = height_hint if height_hint is not None else 1.5 * Lx
        ny = max(1, min(int(math.ceil(height / self.cell)), max(1, 2**26 // (nx * nz))))
        self.n_scenes = int(md.n_scenes)
        self.ref_bins = ny
        offset = np.zeros(1)
        if md.features.batched:
            self.ref_bins = int(math.ceil(height / self.cell)) + 4
            self.scene_span = self.ref_bins * self.cell
            ny = self.n_scenes * self.ref_bins
            if nx * ny * nz > 2**28:
                raise ValueError(f"a batch of {self.n_scenes} scenes needs {nx * ny * nz} neighbour cells (> 2^28): "
                                 "split it into smaller batches")
            offset = md.scene_index_np * self.scene_span + 2.0 * self.cell
        self.grid = wp.HashGrid(nx, ny, nz, device=md.device, dtype=k.F)
        self.grid.reserve(md.n)
        self.grid_dims = (nx, ny, nz)
        self.grid_offset = wp.array(offset.astype(wp.dtype_to_numpy(k.F)), dtype=k.F, device=md.device)
        index = md.scene_index_np if md.features.batched else np.zeros(1)
        self.scene_index = wp.array(np.asarray(index, dtype=np.int32), dtype=wp.int32, device=md.device)

    @property
    def cell_list(self) -> bool:
        """Find neighbours in a counting-sort cell list (a memset of the counts, then three short launches: bin
        with an atomic rank, exclusive scan, fill) instead of Warp's ``HashGrid.build`` (a radix sort): the same
        neighbour rows, so the same trajectory bit for bit (also on an H100). Default (None): on up to
        ``CELL_LIST_MAX_GRAINS`` grains, where it was measured faster (H100, benchmarks/latency_probe.py,
        2026-12-14: rebuild 65 against 116 µs at 9328 grains; docs/benchmarks.md); larger systems keep the hash
        grid of the measured throughput figures."""
        if self._cell_list is None:
            return self.model.n <= CELL_LIST_MAX_GRAINS
        return self._cell_list

    @cell_list.setter
    def cell_list(self, on: bool | None) -> None:
        self._cell_list = None if on is None else bool(on)

    @property
    def shear_reference(self) -> bool:
        """Measure displacements for the rebuild criterion relative to the mean flow profile v_x(y) of the last
        rebuild (True, default) or to rest (False: the classic max displacement < skin/2)."""
        return self._shear_reference

    @shear_reference.setter
    def shear_reference(self, on: bool) -> None:
        self._shear_reference = bool(on)
        if not on:
            self.u_ref.zero_()
            self.ref_g.zero_()

    def rebuild(self, state: State, grains, lists) -> None:
        """Rebuild ``state``'s lists from its positions (``grains``, ``lists``: its Grains and Lists bundles),
        keeping the shear history of listed pairs; set the reference flow of the rebuild test."""
        k, md = self.k, self.model
        n = md.n
        wp.launch(k.grid_points, n, inputs=[state.position, k.F(self.z_scale), self.grid_offset, self.points,
                                            state.x_build, self.rebuild_count], device=md.device)
        cells = self.cell_list
        if cells:
            self.bin_cells()
        else:
            self.grid.build(self.points, self.cell)
        if self.shear_reference:
            self._reference_flow(state)
        new = self.new_lists
        if cells:
            wp.launch(k.build_neighbors_cells, n,
                      inputs=[self.points, self._cells, grains, k.F(md.skin), md.box_vec, lists, new, self.status],
                      device=md.device)
        else:
            wp.launch(k.build_neighbors, n,
                      inputs=[self.grid.id, self.points, grains, k.F(md.r_max), k.F(md.skin), k.F(self.z_scale),
                              md.box_vec, lists, new, self.status],
                      device=md.device)
        wp.launch(k.copy_neighbors, n, inputs=[new, lists], device=md.device)

    def _reference_flow(self, state: State) -> None:
        """Mean v_x per bin of one cell height (per scene), its largest shear, and each grain's u_ref."""
        k, md = self.k, self.model
        n = md.n
        cell = k.F(self.cell)
        nb = self.ref_bins
        wp.launch(k.ref_accumulate, n, inputs=[state.position, state.velocity, md.inv_mass, self.scene_index, cell,
                                               nb, self._ref_sum, self._ref_count], device=md.device)
        if md.features.batched:
            self.ref_g.zero_()
        wp.launch(k.ref_finalize, self.n_scenes, inputs=[self._ref_sum, self._ref_count, cell, nb, self._ref_v,
                                                         self.ref_g], device=md.device)
        wp.launch(k.ref_assign, n, inputs=[state.x_build, self.scene_index, self._ref_v, cell, nb, self.u_ref],
                  device=md.device)

    def bin_cells(self) -> None:
        """The cell list of ``self.points``: count per cell (atomic ranks), exclusive scan, fill."""
        k, md = self.k, self.model
        nx, ny, nz = self.grid_dims
        if self._cells is None:
            nc, n = nx * ny * nz, md.n
            z = lambda m: wp.zeros(m, dtype=wp.int32, device=md.device)  # noqa: E731
            self._cells = k.fill(k.Cells, inv_cell=k.F(1.0 / self.cell), nx=nx, ny=ny, nz=nz, count=z(nc),
                                 start=z(nc), grains=z(n), grain_cell=z(n), grain_rank=z(n))
        c = self._cells
        c.count.zero_()
        wp.launch(k.cell_bin, md.n, inputs=[self.points, c], device=md.device)
        wp.utils.array_scan(c.count, c.start, inclusive=False)
        wp.launch(k.cell_fill, md.n, inputs=[c], device=md.device)

    @staticmethod
    def pairs(state: State) -> set[tuple[int, int]]:
        """The listed pairs (i, j), i < j, of ``state`` as a host set (for tests and diagnostics)."""
        cnt = state.nbr_count.numpy()
        idx = state.nbr_index.numpy()
        out = set()
        for i in np.nonzero(cnt)[0]:
            for j in idx[: cnt[i], i]:
                out.add((min(i, int(j)), max(i, int(j))))
        return out
