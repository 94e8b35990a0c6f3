"""Neighbour search: grid points (lifted per scene in a batch), the reference shear flow of the rebuild test, Verlet
lists from Warp's hash grid or from a counting-sort cell list (rows sorted by j, shear history carried), and
the copy of the new lists into the state."""

import warp as wp

from .features import STATUS_NEIGHBOR_OVERFLOW


def build(features, ns) -> None:
    """Add this part's funcs and kernels for ``features`` to ``ns`` (``warpgran.kernels.build_kernels``)."""
    _grid_and_reference(features, ns)
    _hash_grid_lists(features, ns)
    _cell_lists(features, ns)


def _grid_and_reference(features, ns) -> None:
    """``grid_points`` (the points of the search grid, lifted per scene in a batch) and the reference shear flow of
    the rebuild test: ``ref_accumulate``, ``ref_finalize``, ``ref_assign``."""
    F, vec, vec3, vel = ns.F, ns.vec, ns.vec3, ns.vel
    BATCHED = ns.BATCHED
    kernel = ns.kernel
    to_grid_point = ns.to_grid_point

    @kernel
    def grid_points(x: wp.array(dtype=vec), z_scale: F, grid_offset: wp.array(dtype=F), points: wp.array(dtype=vec3),
                    x_build: wp.array(dtype=vec), rebuild_count: wp.array(dtype=wp.int32)):
        """Grid points of the neighbour search; in a batch, scene k's grains are lifted by k times the scene span
        (``grid_offset``, a whole number of cells above twice the cutoff), so no cell or query mixes scenes."""
        i = wp.tid()
        if i == 0:
            rebuild_count[0] = rebuild_count[0] + 1
        p = to_grid_point(x[i], z_scale)
        if wp.static(BATCHED):
            p[1] = p[1] + grid_offset[i]
        points[i] = p
        x_build[i] = x[i]

    @kernel
    def ref_accumulate(x: wp.array(dtype=vec), v: wp.array(dtype=vel), inv_mass: wp.array(dtype=F),
                       scene: wp.array(dtype=wp.int32), cell: F, nb: int, sum_v: wp.array(dtype=F),
                       count: wp.array(dtype=F)):
        """Sums of v_x and of mobile grains per horizontal bin (height ``cell``) for the reference flow: ``nb``
        bins per scene (a batch: scene k's bins from k nb)."""
        i = wp.tid()
        if inv_mass[i] == F(0.0):
            return
        k = int(0)
        if wp.static(BATCHED):
            k = scene[i]
        b = k * nb + wp.clamp(int(wp.floor(x[i][1] / cell)), 0, nb - 1)
        wp.atomic_add(sum_v, b, F(v[i][0]))
        wp.atomic_add(count, b, F(1.0))

    @kernel
    def ref_finalize(sum_v: wp.array(dtype=F), count: wp.array(dtype=F), cell: F, nb: int, ref_v: wp.array(dtype=F),
                     ref_g: wp.array(dtype=F)):
        """Mean v_x per bin (an empty bin takes the value below it) and the largest slope between bin centres
        (the Lipschitz constant of the piecewise-linear profile); clears the sums. One thread per scene; in a
        batch G is the largest over scenes (``ref_g`` zeroed before)."""
        s = wp.tid()
        prev = F(0.0)
        g = F(0.0)
        for b in range(s * nb, (s + 1) * nb):
            m = prev
            if count[b] > F(0.0):
                m = sum_v[b] / count[b]
            if b > s * nb:
                g = wp.max(g, wp.abs(m - prev) / cell)
            ref_v[b] = m
            prev = m
            sum_v[b] = F(0.0)
            count[b] = F(0.0)
        if wp.static(BATCHED):
            wp.atomic_max(ref_g, 0, g)
        else:
            ref_g[0] = g

    @kernel
    def ref_assign(x_build: wp.array(dtype=vec), scene: wp.array(dtype=wp.int32), ref_v: wp.array(dtype=F), cell: F,
                   nb: int, u_ref: wp.array(dtype=F)):
        """u_ref[i]: the reference profile of the grain's scene, interpolated linearly between bin centres, at the
        grain's height at the rebuild."""
        i = wp.tid()
        y = x_build[i][1]
        k = int(0)
        if wp.static(BATCHED):
            k = scene[i]
        if nb < 2:
            u_ref[i] = ref_v[k * nb]
            return
        t = wp.clamp(y / cell - F(0.5), F(0.0), F(nb - 1))
        b = wp.min(int(wp.floor(t)), nb - 2)
        a = t - F(b)
        u_ref[i] = (F(1.0) - a) * ref_v[k * nb + b] + a * ref_v[k * nb + b + 1]

    vars(ns).update(grid_points=grid_points, ref_accumulate=ref_accumulate, ref_finalize=ref_finalize,
                    ref_assign=ref_assign)


def _hash_grid_lists(features, ns) -> None:
    """``list_candidate``, ``finish_row`` (a row sorted by partner, its shear history carried) and
    ``build_neighbors``: the Verlet lists from Warp's hash grid."""
    F, vec, vec3 = ns.F, ns.vec, ns.vec3
    FIXED = ns.FIXED
    kernel, func = ns.kernel, ns.func
    min_image, hist_zero = ns.min_image, ns.hist_zero
    Grains, Lists = ns.Grains, ns.Lists

    @func
    def list_candidate(i: int, j: int, xi_: vec, ri: F, grains: Grains, skin: F, box: vec,
                       new_index: wp.array2d(dtype=wp.int32), n: int):
        """Insert j into grain i's sorted row of n entries if |x_i - x_j| < r_i + r_j + skin (minimum image).
        Returns the new count and 1 if the row was full."""
        d = min_image(xi_ - grains.x[j], box)
        cut = ri + grains.radius[j] + skin
        if wp.dot(d, d) < cut * cut:
            if n < new_index.shape[0]:
                k = n
                while k > 0 and new_index[k - 1, i] > j:
                    new_index[k, i] = new_index[k - 1, i]
                    k -= 1
                new_index[k, i] = j
                return n + 1, 0
            return n, 1
        return n, 0

    @func
    def finish_row(i: int, n: int, overflow: int, old_lists: Lists, new_lists: Lists, status: wp.array(dtype=wp.int32)):
        """Store the count, flag an overflow, and carry the shear history of pairs already listed (both rows are
        sorted by j: a merge walk)."""
        new_lists.count[i] = n
        if overflow == 1:
            status[0] = STATUS_NEIGHBOR_OVERFLOW
            status[1] = i
        m = int(0)
        m_end = old_lists.count[i]
        for k in range(n):
            jk = new_lists.index[k, i]
            while m < m_end and old_lists.index[m, i] < jk:
                m += 1
            s = hist_zero()
            if m < m_end:
                if old_lists.index[m, i] == jk:
                    s = old_lists.hist[m, i]
            new_lists.hist[k, i] = s

    @kernel
    def build_neighbors(grid: wp.uint64, points: wp.array(dtype=vec3), grains: Grains, r_max: F, skin: F, z_scale: F,
                        box: vec, old_lists: Lists, new_lists: Lists, status: wp.array(dtype=wp.int32)):
        """List j with |x_i - x_j| < r_i + r_j + skin (minimum image), sorted by j, from Warp's hash grid, into
        ``new_lists``; carry the shear history of pairs that were already listed in ``old_lists``. Glued grains get no list."""
        i = wp.tid()
        if wp.static(FIXED):
            if grains.inv_mass[i] == F(0.0):
                new_lists.count[i] = 0
                return
        xi_ = grains.x[i]
        ri = grains.radius[i]
        n = int(0)
        overflow = int(0)
        # a sphere of radius R in space spans R * z_scale in grid z: enlarge the query when z_scale > 1
        query = wp.hash_grid_query(grid, points[i], (ri + r_max + skin) * wp.max(z_scale, F(1.0)))
        j = int(0)
        while wp.hash_grid_query_next(query, j):
            if j == i:
                continue
            n, over = list_candidate(i, j, xi_, ri, grains, skin, box, new_lists.index, n)
            overflow = wp.max(overflow, over)
        finish_row(i, n, overflow, old_lists, new_lists, status)

    vars(ns).update(list_candidate=list_candidate, finish_row=finish_row, build_neighbors=build_neighbors)


def _cell_lists(features, ns) -> None:
    """The Verlet lists from a counting-sort cell list: ``cell_of``, ``cell_bin``, ``cell_fill``,
    ``build_neighbors_cells``; and ``copy_neighbors``, the copy of the new lists into the state."""
    F, vec, vec3 = ns.F, ns.vec, ns.vec3
    DIM, FIXED = ns.DIM, ns.FIXED
    kernel, func = ns.kernel, ns.func
    list_candidate, finish_row = ns.list_candidate, ns.finish_row
    Grains, Lists, Cells = ns.Grains, ns.Lists, ns.Cells

    # Cell list by counting sort (``Solver.cell_list``): the same rows as the hash grid's (rows are sorted by j),
    # in a memset and three short launches instead of Warp's radix sort. Cells: nx x ny (x nz) of the grid's
    # width; x (and z) periodic, y clamped into [0, ny) (monotone, so grains less than a cell apart stay in
    # adjacent cells).

    @func
    def cell_of(p: vec3, inv_cell: F, nx: int, ny: int, nz: int):
        cx = int(wp.floor(p[0] * inv_cell))
        cx = ((cx % nx) + nx) % nx
        cy = wp.clamp(int(wp.floor(p[1] * inv_cell)), 0, ny - 1)
        cz = int(0)
        if wp.static(DIM == 3):
            cz = int(wp.floor(p[2] * inv_cell))
            cz = ((cz % nz) + nz) % nz
        return cx, cy, cz

    @kernel
    def cell_bin(points: wp.array(dtype=vec3), cells: Cells):
        """Each grain's cell and its rank there (an atomic count per cell)."""
        i = wp.tid()
        cx, cy, cz = cell_of(points[i], cells.inv_cell, cells.nx, cells.ny, cells.nz)
        c = (cz * cells.ny + cy) * cells.nx + cx
        cells.grain_cell[i] = c
        cells.grain_rank[i] = wp.atomic_add(cells.count, c, 1)

    @kernel
    def cell_fill(cells: Cells):
        """The grains sorted by cell, from the exclusive scan of the counts (``start``) and the ranks."""
        i = wp.tid()
        cells.grains[cells.start[cells.grain_cell[i]] + cells.grain_rank[i]] = i

    @kernel
    def build_neighbors_cells(points: wp.array(dtype=vec3), cells: Cells, grains: Grains, skin: F, box: vec, old_lists: Lists,
                              new_lists: Lists, status: wp.array(dtype=wp.int32)):
        """build_neighbors from the cell list: candidates in the 3 x 3 (x 3) cells around grain i's (each cell
        once when an axis has fewer than 3)."""
        i = wp.tid()
        if wp.static(FIXED):
            if grains.inv_mass[i] == F(0.0):
                new_lists.count[i] = 0
                return
        nx = cells.nx
        ny = cells.ny
        nz = cells.nz
        cell_start = cells.start
        cell_count = cells.count
        cell_grains = cells.grains
        xi_ = grains.x[i]
        ri = grains.radius[i]
        cx, cy, cz = cell_of(points[i], cells.inv_cell, nx, ny, nz)
        n = int(0)
        overflow = int(0)
        kx = wp.min(nx, 3)
        kz = int(1)
        if wp.static(DIM == 3):
            kz = wp.min(nz, 3)
        for oz in range(kz):
            qz = int(0)
            if wp.static(DIM == 3):
                qz = oz
                if nz >= 3:
                    qz = (cz + oz - 1 + nz) % nz
            for oy in range(3):
                qy = cy + oy - 1
                if qy >= 0 and qy < ny:
                    for ox in range(kx):
                        qx = ox
                        if nx >= 3:
                            qx = (cx + ox - 1 + nx) % nx
                        c = (qz * ny + qy) * nx + qx
                        start = cell_start[c]
                        for t in range(start, start + cell_count[c]):
                            j = cell_grains[t]
                            if j != i:
                                n, over = list_candidate(i, j, xi_, ri, grains, skin, box, new_lists.index, n)
                                overflow = wp.max(overflow, over)
        finish_row(i, n, overflow, old_lists, new_lists, status)

    @kernel
    def copy_neighbors(src: Lists, dst: Lists):
        i = wp.tid()
        n = src.count[i]
        dst.count[i] = n
        for k in range(n):
            dst.index[k, i] = src.index[k, i]
            dst.hist[k, i] = src.hist[k, i]

    vars(ns).update(cell_of=cell_of, cell_bin=cell_bin, cell_fill=cell_fill,
                    build_neighbors_cells=build_neighbors_cells, copy_neighbors=copy_neighbors)
