"""Geometry of the periodic box: minimum image, compensated separation, wrapping, grid coordinates, the 2D/3D
cross products and the zeros of the angular and history types."""

import warp as wp


def build(features, ns) -> None:
    """Add this part's funcs and kernels for ``features`` to ``ns`` (``warpgran.kernels.build_kernels``)."""
    F, vec, vec3, DIM, COMP = ns.F, ns.vec, ns.vec3, ns.DIM, ns.COMP
    func = ns.func

    # ---------------------------------------------------------------- geometry

    @func
    def min_image(dx: vec, box: vec):
        """Minimum-image separation: periodic along x (and z in 3D); box[1] is unused (open in y)."""
        r = dx
        r[0] = dx[0] - box[0] * wp.round(dx[0] / box[0])
        if wp.static(DIM == 3):
            r[2] = dx[2] - box[2] * wp.round(dx[2] / box[2])
        return r

    @func
    def separation(xa: vec, xb: vec, la: vec, lb: vec, box: vec):
        """x_a - x_b, minimum image; with compensated positions the image shift is applied to x_b first
        (exact by Sterbenz's lemma) and the low parts are added: resolution set by the separation, not by |x|."""
        if wp.static(COMP):
            d = xa - xb
            img = xb
            img[0] = xb[0] + box[0] * wp.round(d[0] / box[0])
            if wp.static(DIM == 3):
                img[2] = xb[2] + box[2] * wp.round(d[2] / box[2])
            return (xa - img) + (la - lb)
        else:
            return min_image(xa - xb, box)

    @func
    def two_sum(a: F, b: F):
        """s + e = a + b exactly (Knuth's TwoSum)."""
        s = a + b
        bb = s - a
        e = (a - (s - bb)) + (b - bb)
        return s, e

    @func
    def wrap(x: vec, box: vec):
        r = x
        r[0] = x[0] - box[0] * wp.floor(x[0] / box[0])
        if wp.static(DIM == 3):
            r[2] = x[2] - box[2] * wp.floor(x[2] / box[2])
        return r

    @func
    def to_grid_point(x: vec, z_scale: F):
        """Grid coordinates: z is rescaled so that the grid's cubic cells tile the periodic width exactly."""
        if wp.static(DIM == 2):
            return vec3(x[0], x[1], F(0.0))
        else:
            return vec3(x[0], x[1], x[2] * z_scale)

    # 2D: angular quantities are scalars about z; 3D: vectors.
    if DIM == 2:

        @func
        def w_cross_n(w: F, n: vec):  # omega x n
            return vec(-w * n[1], w * n[0])

        @func
        def n_cross_f(n: vec, f: vec):  # (n x f) . z
            return n[0] * f[1] - n[1] * f[0]

    else:

        @func
        def w_cross_n(w: vec3, n: vec):
            return wp.cross(w, n)

        @func
        def n_cross_f(n: vec, f: vec):
            return wp.cross(n, f)


    @func
    def hist_zero():
        if wp.static(DIM == 2):
            return F(0.0)
        else:
            return vec3(F(0.0), F(0.0), F(0.0))

    @func
    def ang_zero():
        if wp.static(DIM == 2):
            return F(0.0)
        else:
            return vec3(F(0.0), F(0.0), F(0.0))

    vars(ns).update(
        min_image=min_image, separation=separation, two_sum=two_sum, wrap=wrap, to_grid_point=to_grid_point,
        w_cross_n=w_cross_n, n_cross_f=n_cross_f, hist_zero=hist_zero, ang_zero=ang_zero,
    )
