"""Warp kernels of one time step, specialised at compile time for a scene's features.

``build_kernels(features)`` returns a namespace of kernels generated for one
combination of (dimension, precision, contact law, tangential model, rotation,
fixed grains). Choices are made in Python before code generation (closures and
``wp.static``), so a feature that is off costs nothing at run time. Kernels are
cached per combination.

Layout: grain arrays are structure-of-arrays of length N; per-contact arrays
(neighbour index, tangential history) are 2D ``[slot, grain]`` so that a warp
of consecutive grains reads consecutive addresses.

A step (velocity Verlet, Sec. III of the paper) is two kernels:

1. ``drift``:  v_h = v + dt/2 a,  x <- x + dt v_h  (wrapped into the periodic box),
   and flags when a grain's displacement since the last neighbour build (relative to the
   reference shear flow, see ``Solver.step``) nears or exceeds its allowance (the list may
   miss a contact).
2. ``force_kick``: per grain, gather the contact forces of its listed
   neighbours (each pair evaluated identically from both sides, so
   F_ij = -F_ji bit for bit and the sum order is fixed: deterministic, no
   atomics), update the tangential history of its own slots, then
   v = v_h + dt/2 a.

Two other splittings of the same arithmetic (``Solver.scheme``, bit-identical): ``step_fused``
(force_kick of step n and drift of step n + 1 in one launch, ping-pong buffers) and ``contact_forces``
+ ``kick_drift`` (one thread per listed contact writes its force to a slot; one thread per grain sums
its slots in list order, kicks and drifts the next step), whose kernels each wait for one or two memory
latencies instead of one per neighbour: the fast choice for small systems on GPUs.
"""


import dataclasses
import functools
from dataclasses import dataclass
from types import SimpleNamespace

import warp as wp

# overlap-check and error codes written to the ``status`` array
STATUS_OK = 0
STATUS_NAN = 1
STATUS_OVERLAP = 2
STATUS_NEIGHBOR_OVERFLOW = 3


@dataclass(frozen=True)
class Features:
    """What the kernels model. Everything here is a compile-time constant."""

    dim: int = 2
    precision: str = "float32"  # "float32" | "float64" | "mixed" (float32, compensated positions, float64 velocities)
    law: str = "hertz_mindlin"  # or "linear"
    tangential: str = "history"  # "history" | "viscous" | "none"
    rotation: bool = True
    fixed: bool = True  # some grains are glued (infinite mass)
    # several independent scenes in one model (warpgran.batch): gravity per grain (each scene its own slope) and
    # grid points offset in y by scene (neighbour search never pairs grains of different scenes)
    batched: bool = False
    wall: str = "grain"  # glued grains' material in contacts with mobile ones: "grain" or "rigid" (contact.py)
    damping: str = "eq16"  # normal dashpot law: "eq16" | "viscoelastic" | "tsuji" (contact.py)
    tangential_damping: bool = False  # dashpot on the history shear spring (eta_t = c_t eta_n)

    @classmethod
    def from_scene(cls, scene) -> "Features":
        c = scene.contact
        tangential = c.tangential if scene.material.friction > 0.0 else "none"
        return cls(
            dim=scene.dim,
            precision=scene.scene.precision,
            law=c.law,
            tangential=tangential,
            rotation=bool(c.rotation) and tangential != "none",
            fixed=bool(scene.base.enabled),
            wall=scene.base.wall,
            damping=c.damping_law if c.law == "hertz_mindlin" else "eq16",
            tangential_damping=tangential == "history" and c.tangential_damping > 0.0,
        )


def types_for(features: Features):
    """(scalar, vector, angular, history) Warp types for the features."""
    F = wp.float64 if features.precision == "float64" else wp.float32
    vec = wp.types.vector(length=features.dim, dtype=F)
    vec3 = wp.types.vector(length=3, dtype=F)
    ang = F if features.dim == 2 else vec3  # angular velocity / torque: scalar about z in 2D
    hist = F if features.dim == 2 else vec3  # shear displacement: along the tangent in 2D
    return F, vec, vec3, ang, hist


def feature_module(prefix: str, features: Features):
    """(kernel, func) decorators that register into a Warp module of its own for this feature set: a process that
    uses several feature sets (tests, studies) then compiles each once, where one shared module would recompile
    all earlier sets at every new one. No adjoint code (nothing here is differentiated); lean launches."""
    module = prefix + "." + "_".join(str(v) for v in dataclasses.astuple(features))
    wp.set_module_options({"enable_backward": False, "default_grid_stride": False}, module=module)
    return functools.partial(wp.kernel, module=module), functools.partial(wp.func, module=module)


@functools.lru_cache(maxsize=None)
def build_kernels(features: Features) -> SimpleNamespace:
    F, vec, vec3, ang, hist = types_for(features)
    DIM = features.dim
    HERTZ = features.law == "hertz_mindlin"
    TANGENTIAL = features.tangential
    ROTATION = features.rotation
    FIXED = features.fixed
    BATCHED = features.batched
    DAMPING = features.damping
    TDAMP = features.tangential_damping
    # "mixed": positions are carried as float32 pairs hi + lo (compensated summation), so that a
    # position of 10 m keeps ~1e-12 m resolution and float32 overlaps of 1e-4 d stay exact
    COMP = features.precision == "mixed"
    # velocities (and their arrays) are float64 in "mixed" too: a float32 velocity of 9 m/s moves in steps of
    # 9.5e-7 m/s, and the half kick g sin(17 deg) dt/2 of the paper's dt (6.3e-6 m/s) rounds to a whole number
    # of them, a bias of up to ~7 % on the acceleration of a grain (verify.free_flight,
    # tests/test_verification.py); forces stay float32
    V = wp.float64 if features.precision in ("float64", "mixed") else F
    RIGID = features.wall == "rigid"
    from .contact import RIGID_WALL_FACTOR  # E* and G* of a grain on a rigid wall over those of two grains
    vel = wp.types.vector(length=DIM, dtype=V)
    kernel, func = feature_module("warpgran.kernels", features)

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

    # ------------------------------------------------------- tangential force

    if DIM == 2:

        @func
        def tangent_spring(s: F, n: vec, vt: vec, dt: F, kt: F, fmax: F):
            """Shear spring on the scalar displacement along t = z x n; capped at mu F_n (sliding)."""
            t = vec(-n[1], n[0])
            s_new = s + wp.dot(vt, t) * dt
            ft = -kt * s_new
            if wp.abs(ft) > fmax:
                ft = wp.sign(ft) * fmax
                s_new = -ft / kt
            return ft * t, s_new

    else:

        @func
        def tangent_spring(s: vec3, n: vec, vt: vec, dt: F, kt: F, fmax: F):
            """Shear spring on the displacement vector, kept in the current tangent plane
            (projected, with its length preserved, as the contact rotates); capped at mu F_n."""
            s_old = wp.length(s)
            s_t = s - wp.dot(s, n) * n
            s_tl = wp.length(s_t)
            if s_tl > F(0.0):
                s_t = s_t * (s_old / s_tl)
            s_new = s_t + vt * dt
            ft = -kt * s_new
            fl = wp.length(ft)
            if fl > fmax:
                ft = ft * (fmax / fl)
                s_new = ft * (F(-1.0) / kt)
            return ft, s_new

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

    # ------------------------------------------------------------- pair force

    # the normal dashpot eta_n [N s/m] of F_n = F_ne + eta_n dxi/dt (contact.normal_dashpot; a = sqrt(R xi), or 1
    # for the linear law; cn as contact.normal_damping_coefficient)
    if DAMPING == "viscoelastic":

        @func
        def normal_dashpot(a: F, kn: F, cn: F, m_eff: F):
            return cn * a * m_eff  # eta_n0 a_LAMMPS m_eff, cn = eta_n0 / sqrt(2), a_LAMMPS = a / sqrt(2)

    elif DAMPING == "tsuji":

        @func
        def normal_dashpot(a: F, kn: F, cn: F, m_eff: F):
            return cn * wp.sqrt(m_eff * kn * a)  # alpha(e) sqrt(m_eff F_ne / xi), cn = alpha(e)

    else:

        @func
        def normal_dashpot(a: F, kn: F, cn: F, m_eff: F):
            return cn * a  # Eq. 16: gamma_SI sqrt(R xi)

    if DIM == 2:

        @func
        def damped_tangent_spring(s: F, n: vec, vt: vec, dt: F, kt: F, fmax: F, eta: F):
            """tangent_spring with a dashpot: F_t = -k_t s - eta v_t, capped at mu F_n; when capped, s is reset so
            that -k_t s - eta v_t is the capped force (Luding 2008 Eq. 20, LAMMPS linear_history)."""
            t = vec(-n[1], n[0])
            u = wp.dot(vt, t)
            s_new = s + u * dt
            ft = -kt * s_new - eta * u
            if wp.abs(ft) > fmax:
                ft = wp.sign(ft) * fmax
                s_new = -(ft + eta * u) / kt
            return ft * t, s_new

    else:

        @func
        def damped_tangent_spring(s: vec3, n: vec, vt: vec, dt: F, kt: F, fmax: F, eta: F):
            """The 3D tangent_spring (history kept in the tangent plane) with the dashpot of the 2D one."""
            s_old = wp.length(s)
            s_t = s - wp.dot(s, n) * n
            s_tl = wp.length(s_t)
            if s_tl > F(0.0):
                s_t = s_t * (s_old / s_tl)
            s_new = s_t + vt * dt
            ft = -kt * s_new - eta * vt
            fl = wp.length(ft)
            if fl > fmax:
                ft = ft * (fmax / fl)
                s_new = (ft + eta * vt) * (F(-1.0) / kt)
            return ft, s_new

    @func
    def pair_force(
        dx: vec,  # x_a - x_b (minimum image)
        dv: vec,  # v_a - v_b
        wa: ang,
        wb: ang,
        ra: F,
        rb: F,
        m_eff: F,
        s: hist,
        dt: F,
        kn: F,
        kt: F,
        cn: F,
        mu: F,
        ct: F,
    ):
        """Force on a, torques on a and b, new shear history, F_n and overlap for the pair (a, b).

        Eq. 16 (see contact.py for the reading): F_n = k_n sqrt(R xi) xi + c_n sqrt(R xi) dxi/dt,
        clamped >= 0; F_t = shear spring capped at mu F_n. Contact point at the middle of the
        overlap (lever arms r - xi/2, which sum to the centre distance: angular momentum is conserved).
        """
        dist2 = wp.dot(dx, dx)
        rsum = ra + rb
        if dist2 >= rsum * rsum:
            return vec(), ang_zero(), ang_zero(), hist_zero(), F(0.0), F(0.0)
        dist = wp.sqrt(dist2)
        n = dx / dist  # from b to a
        xi = rsum - dist
        la = ra - F(0.5) * xi
        lb = rb - F(0.5) * xi
        vc = dv
        if wp.static(ROTATION):
            vc = dv - w_cross_n(la * wa + lb * wb, n)
        vn = wp.dot(vc, n)  # = -dxi/dt
        if wp.static(HERTZ):
            a = wp.sqrt(F(2.0) * ra * rb / rsum * xi)  # sqrt(R_ij xi), R_ij harmonic mean
            if wp.static(DAMPING == "eq16"):
                fn = a * (kn * xi - cn * vn)
            else:
                fn = a * kn * xi - normal_dashpot(a, kn, cn, m_eff) * vn
            kt_eff = kt * a
        else:
            a = F(1.0)
            fn = kn * xi - cn * vn
            kt_eff = kt
        fn = wp.max(fn, F(0.0))
        force = fn * n
        ta = ang_zero()
        tb = ang_zero()
        s_new = hist_zero()
        if wp.static(TANGENTIAL != "none"):
            vt = vc - vn * n
            if wp.static(TANGENTIAL == "history" and TDAMP):
                ft, s_new = damped_tangent_spring(s, n, vt, dt, kt_eff, mu * fn, ct * normal_dashpot(a, kn, cn, m_eff))
            elif wp.static(TANGENTIAL == "history"):
                ft, s_new = tangent_spring(s, n, vt, dt, kt_eff, mu * fn)
            else:
                # viscous Coulomb: F_t = -min(mu F_n, c_t |v_t|) v_t/|v_t|; c_t <= 0: critical damping of k_t
                c = ct
                if c <= F(0.0):
                    c = F(2.0) * wp.sqrt(kt_eff * m_eff)
                vtl = wp.length(vt)
                ft = vec()
                if vtl > F(0.0):
                    ft = vt * (-wp.min(mu * fn, c * vtl) / vtl)
            force = force + ft
            if wp.static(ROTATION):
                nf = n_cross_f(n, ft)
                ta = -la * nf
                tb = -lb * nf
        return force, ta, tb, s_new, fn, xi

    @func
    def contact_on(i: int, j: int, xi: vec, xj: vec, loi: vec, loj: vec, vi: vel, vj: vel, wi: ang, wj: ang,
                   ri: F, rj: F, m_eff: F, s: hist, dt: F, kn: F, kt: F, cn: F, mu: F, ct: F, box: vec):
        """The contact of grain i with grain j, evaluated in canonical order (lower index = a), so that
        both grains compute bitwise the same pair (F_ij = -F_ji exactly); operands are selected, not
        branched (no warp divergence). Returns the force and torque on i, the new shear history (kept
        in (a, b) orientation in both grains' slots), F_n, the overlap and the branch x_i - x_j."""
        swap = j < i
        sgn = wp.where(swap, F(-1.0), F(1.0))
        dab = separation(wp.where(swap, xj, xi), wp.where(swap, xi, xj), wp.where(swap, loj, loi),
                         wp.where(swap, loi, loj), box)
        fo, ta, tb, s_new, fn, ov = pair_force(
            dab, sgn * vec(vi - vj), wp.where(swap, wj, wi), wp.where(swap, wi, wj), wp.where(swap, rj, ri),
            wp.where(swap, ri, rj), m_eff, s, dt, kn, kt, cn, mu, ct)
        return sgn * fo, wp.where(swap, tb, ta), s_new, fn, ov, sgn * dab

    @func
    def pair_scale(im_a: F, im_b: F):
        """Factor on k_n and k_t of a pair: RIGID_WALL_FACTOR where a glued grain (inverse mass 0) touches a
        grain and the scene's walls are rigid (base.wall), else 1 (compiled out)."""
        if wp.static(RIGID):
            if im_a == F(0.0) or im_b == F(0.0):
                return F(RIGID_WALL_FACTOR)
        return F(1.0)

    # --------------------------------------------------------------- kernels

    @func
    def half_kick(fsum: vec, tsum: ang, vi: vel, wi: ang, im: F, ii: F, g: vec, dt: F):
        """A half kick of velocity Verlet: v + dt/2 (F/m + g), omega + dt/2 T/I (the first, to v_half, in the
        drift; the second, from v_half, after the forces)."""
        h = F(0.5) * dt
        vn = vi + vel(h * (fsum * im + g))
        wn = wi
        if wp.static(ROTATION):
            wn = wi + h * ii * tsum
        return vn, wn

    @func
    def store_kick(i: int, fsum: vec, tsum: ang, vn: vel, wn: ang, f: wp.array(dtype=vec), tq: wp.array(dtype=ang),
                   v: wp.array(dtype=vel), w: wp.array(dtype=ang)):
        f[i] = fsum
        v[i] = vn
        if wp.static(ROTATION):
            tq[i] = tsum
            w[i] = wn

    @func
    def gravity_of(gravity: wp.array(dtype=vec), i: int):
        """Gravity on grain i [m/s^2]: one vector for the model, or one per grain in a batch of scenes."""
        if wp.static(BATCHED):
            return gravity[i]
        return gravity[0]

    @func
    def allowance(tau_g: F, skin: F, reach: F):
        """Largest safe displacement relative to the reference flow after a time tau whose profile shear times tau
        is tau_g: (skin - 2 r_max G tau) / (2 (1 + G tau)) (derivation in Solver.step); skin/2 at rest."""
        return (skin - reach * tau_g) / (F(2.0) * (F(1.0) + tau_g))

    @func
    def drift_inputs(i: int, x: wp.array(dtype=vec), x_lo: wp.array(dtype=vec), inv_mass: wp.array(dtype=F),
                     inv_inertia: wp.array(dtype=F), gravity: wp.array(dtype=vec), x_build: wp.array(dtype=vec),
                     u_ref: wp.array(dtype=F), ref_g: wp.array(dtype=F)):
        """What the drift of grain i reads besides its velocity, force, spin and torque: 1/m, x, x_lo, x at the
        last rebuild, reference flow u, 1/I, g, profile shear G. Loaded together (one memory latency)."""
        lo = vec()
        if wp.static(COMP):
            lo = x_lo[i]
        ii = F(0.0)
        if wp.static(ROTATION):
            ii = inv_inertia[i]
        return inv_mass[i], x[i], lo, x_build[i], u_ref[i], ii, gravity_of(gravity, i), ref_g[0]

    @func
    def drift_apply(
        i: int,
        vi: vel,
        fi: vec,
        wi: ang,
        ti: ang,
        im: F,
        xo: vec,
        lo: vec,
        xb: vec,
        ui: F,
        ii: F,
        g: vec,
        ref_g: F,
        box: vec,
        dt: F,
        tau: F,
        reach: F,
        skin: F,
        x_out: wp.array(dtype=vec),
        x_lo_out: wp.array(dtype=vec),
        v_half: wp.array(dtype=vel),
        w_half: wp.array(dtype=ang),
        rebuild: wp.array(dtype=wp.int32),
        status: wp.array(dtype=wp.int32),
    ):
        """Half kick and drift of grain i from its velocity vi, force fi, spin wi, torque ti and ``drift_inputs``:
        v_half = v + dt/2 a, x_out = x + dt v_half; flags a displacement near or past its allowance."""
        vh, wh = half_kick(fi, ti, vi, wi, im, ii, g, dt)
        if wp.static(COMP):
            inc = dt * vec(vh) + lo
            xn = wrap(xo + inc, box)
            for ax in range(DIM):
                # hi + lo = xo + inc exactly; the periodic shift (a multiple of L) is exact in hi
                s_hi, e1 = two_sum(xo[ax], inc[ax])
                shift = xn[ax] - s_hi
                s2, e2 = two_sum(s_hi, shift)
                xn[ax] = s2
                lo[ax] = e1 + e2
        else:
            xn = wrap(xo + dt * vec(vh), box)
        # displacement since the rebuild relative to the reference shear flow u(y_build) tau e_x (see solver.py):
        # no unlisted pair can touch while |d| < lim(tau) for every grain
        flow = vec()
        flow[0] = ui * tau
        disp = min_image(xn - xb - flow, box)
        d2 = wp.dot(disp, disp)
        tg = tau * ref_g
        lim = allowance(tg, skin, reach)
        lim2 = allowance(F(2.0) * tg, skin, reach)  # the allowance of a segment twice as long
        if wp.static(COMP):
            x_lo_out[i] = lo
        x_out[i] = xn
        v_half[i] = vh
        if wp.static(ROTATION):
            w_half[i] = wh
        if lim2 <= F(0.0) or d2 > F(0.25) * lim2 * lim2:
            rebuild[0] = 1  # twice this segment would use more than half its allowance: do not lengthen it
        if lim <= F(0.0) or d2 > lim * lim:
            rebuild[0] = 1
            rebuild[1] = 1  # a pair may have come into contact unlisted: undo the launch
        if not (d2 < F(1.0e30)):  # NaN or inf
            status[0] = STATUS_NAN
            status[1] = i

    @func
    def drift_grain(
        i: int,
        vi: vel,
        fi: vec,
        wi: ang,
        ti: ang,
        x: wp.array(dtype=vec),
        x_lo: wp.array(dtype=vec),
        inv_mass: wp.array(dtype=F),
        inv_inertia: wp.array(dtype=F),
        gravity: wp.array(dtype=vec),
        box: vec,
        dt: F,
        x_build: wp.array(dtype=vec),
        u_ref: wp.array(dtype=F),
        tau: F,
        ref_g: wp.array(dtype=F),
        reach: F,
        skin: F,
        x_out: wp.array(dtype=vec),
        x_lo_out: wp.array(dtype=vec),
        v_half: wp.array(dtype=vel),
        w_half: wp.array(dtype=ang),
        rebuild: wp.array(dtype=wp.int32),
        status: wp.array(dtype=wp.int32),
    ):
        """Half kick and drift of grain i (x_out may be x): every load before the first store."""
        im, xo, lo, xb, ui, ii, g, gref = drift_inputs(i, x, x_lo, inv_mass, inv_inertia, gravity, x_build, u_ref, ref_g)
        drift_apply(i, vi, fi, wi, ti, im, xo, lo, xb, ui, ii, g, gref, box, dt, tau, reach, skin, x_out, x_lo_out,
                    v_half, w_half, rebuild, status)

    @func
    def flag_overlap(i: int, j: int, xi: F, ri: F, rj: F, max_overlap: F, status: wp.array(dtype=wp.int32)):
        """Flag an overlap above max_overlap of the smaller radius (the run stops at its next check)."""
        if xi > max_overlap * wp.min(ri, rj):
            status[0] = STATUS_OVERLAP
            status[1] = i
            status[2] = j

    @func
    def force_sum(
        i: int,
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
        dt: F,
        kn: F,
        kt: F,
        cn: F,
        mu: F,
        ct: F,
        max_overlap: F,
        status: wp.array(dtype=wp.int32),
    ):
        """Contact force and torque on grain i from its listed neighbours (history updated), and v_half, w_half of i."""
        im = inv_mass[i]
        xi_ = x[i]
        loi = vec()
        if wp.static(COMP):
            loi = x_lo[i]
        vi = v_half[i]
        ri = radius[i]
        wi = ang_zero()
        if wp.static(ROTATION):
            wi = w_half[i]
        fsum = vec()
        tsum = ang_zero()
        # Software pipelined over the neighbour slots (a small system's step is bound by memory latency,
        # not bandwidth): the data of slot k+1 and the index of slot k+2 are loaded before slot k is
        # computed, so loads overlap the arithmetic. Same sums in the same order as a plain loop.
        cnt = nbr_count[i]
        j = int(0)
        j1 = int(0)
        if cnt > 0:
            j = nbr_index[0, i]
        if cnt > 1:
            j1 = nbr_index[1, i]
        xj = vec()
        loj = vec()
        vj = vel()
        wj = ang_zero()
        rj = F(0.0)
        imj = F(0.0)
        sj = hist_zero()
        if cnt > 0:
            xj = x[j]
            if wp.static(COMP):
                loj = x_lo[j]
            vj = v_half[j]
            if wp.static(ROTATION):
                wj = w_half[j]
            rj = radius[j]
            imj = inv_mass[j]
            sj = nbr_hist[0, i]
        for k in range(cnt):
            # prefetch slot k + 1 (its index is known) and the index of slot k + 2
            xn = xj
            lon = loj
            vn = vj
            wn = wj
            rn = rj
            imn = imj
            sn = sj
            if k + 1 < cnt:
                xn = x[j1]
                if wp.static(COMP):
                    lon = x_lo[j1]
                vn = v_half[j1]
                if wp.static(ROTATION):
                    wn = w_half[j1]
                rn = radius[j1]
                imn = inv_mass[j1]
                sn = nbr_hist[k + 1, i]
            j2 = j1
            if k + 2 < cnt:
                j2 = nbr_index[k + 2, i]
            m_eff = F(1.0) / (im + imj)
            ksc = pair_scale(im, imj)
            fo, to, s_new, fn, xi, dx = contact_on(i, j, xi_, xj, loi, loj, vi, vj, wi, wj, ri, rj, m_eff,
                                                   sj, dt, kn * ksc, kt * ksc, cn, mu, ct, box)
            fsum = fsum + fo
            tsum = tsum + to
            if wp.static(TANGENTIAL == "history"):
                nbr_hist[k, i] = s_new
            flag_overlap(i, j, xi, ri, rj, max_overlap, status)
            j = j1
            j1 = j2
            xj = xn
            loj = lon
            vj = vn
            wj = wn
            rj = rn
            imj = imn
            sj = sn
        return fsum, tsum, vi, wi

    @kernel
    def drift(
        x: wp.array(dtype=vec),
        x_lo: wp.array(dtype=vec),
        v: wp.array(dtype=vel),
        f: wp.array(dtype=vec),
        w: wp.array(dtype=ang),
        tq: wp.array(dtype=ang),
        inv_mass: wp.array(dtype=F),
        inv_inertia: wp.array(dtype=F),
        gravity: wp.array(dtype=vec),
        box: vec,
        dt: F,
        x_build: wp.array(dtype=vec),
        u_ref: wp.array(dtype=F),
        tau: F,
        ref_g: wp.array(dtype=F),
        reach: F,
        skin: F,
        v_half: wp.array(dtype=vel),
        w_half: wp.array(dtype=ang),
        rebuild: wp.array(dtype=wp.int32),
        status: wp.array(dtype=wp.int32),
        step: wp.array(dtype=wp.int64),
    ):
        i = wp.tid()
        if i == 0:
            step[0] = step[0] + wp.int64(1)
        if wp.static(FIXED):
            if inv_mass[i] == F(0.0):
                return
        wi = ang_zero()
        ti = ang_zero()
        if wp.static(ROTATION):
            wi = w[i]
            ti = tq[i]
        drift_grain(i, v[i], f[i], wi, ti, x, x_lo, inv_mass, inv_inertia, gravity, box, dt, x_build, u_ref, tau, ref_g,
                    reach, skin, x, x_lo, v_half, w_half, rebuild, status)

    @kernel
    def force_kick(
        x: wp.array(dtype=vec),
        x_lo: wp.array(dtype=vec),
        v_half: wp.array(dtype=vel),
        w_half: wp.array(dtype=ang),
        radius: wp.array(dtype=F),
        inv_mass: wp.array(dtype=F),
        inv_inertia: wp.array(dtype=F),
        nbr_count: wp.array(dtype=wp.int32),
        nbr_index: wp.array2d(dtype=wp.int32),
        nbr_hist: wp.array2d(dtype=hist),
        gravity: wp.array(dtype=vec),
        box: vec,
        dt: F,
        kn: F,
        kt: F,
        cn: F,
        mu: F,
        ct: F,
        max_overlap: F,
        f: wp.array(dtype=vec),
        tq: wp.array(dtype=ang),
        v: wp.array(dtype=vel),
        w: wp.array(dtype=ang),
        status: wp.array(dtype=wp.int32),
    ):
        i = wp.tid()
        im = inv_mass[i]
        if wp.static(FIXED):
            if im == F(0.0):
                return
        ii = F(0.0)
        if wp.static(ROTATION):
            ii = inv_inertia[i]
        g = gravity_of(gravity, i)
        fsum, tsum, vi, wi = force_sum(i, x, x_lo, v_half, w_half, radius, inv_mass, nbr_count, nbr_index, nbr_hist,
                                       box, dt, kn, kt, cn, mu, ct, max_overlap, status)
        vn, wn = half_kick(fsum, tsum, vi, wi, im, ii, g, dt)
        store_kick(i, fsum, tsum, vn, wn, f, tq, v, w)

    @kernel
    def step_fused(
        x: wp.array(dtype=vec),
        x_lo: wp.array(dtype=vec),
        v_half: wp.array(dtype=vel),
        w_half: wp.array(dtype=ang),
        radius: wp.array(dtype=F),
        inv_mass: wp.array(dtype=F),
        inv_inertia: wp.array(dtype=F),
        nbr_count: wp.array(dtype=wp.int32),
        nbr_index: wp.array2d(dtype=wp.int32),
        nbr_hist: wp.array2d(dtype=hist),
        gravity: wp.array(dtype=vec),
        box: vec,
        dt: F,
        kn: F,
        kt: F,
        cn: F,
        mu: F,
        ct: F,
        max_overlap: F,
        f: wp.array(dtype=vec),
        tq: wp.array(dtype=ang),
        v: wp.array(dtype=vel),
        w: wp.array(dtype=ang),
        x_build: wp.array(dtype=vec),
        u_ref: wp.array(dtype=F),
        tau: F,
        ref_g: wp.array(dtype=F),
        reach: F,
        skin: F,
        x_out: wp.array(dtype=vec),
        x_lo_out: wp.array(dtype=vec),
        v_half_out: wp.array(dtype=vel),
        w_half_out: wp.array(dtype=ang),
        rebuild: wp.array(dtype=wp.int32),
        status: wp.array(dtype=wp.int32),
        step: wp.array(dtype=wp.int64),
    ):
        """force_kick of step n and drift of step n + 1 in one launch: neighbours are read from (x, x_lo, v_half,
        w_half), the drifted grain is written to the *_out buffers (ping-pong; the caller swaps them), so no grain
        reads a neighbour that was already moved. Same arithmetic as drift after force_kick, bit for bit."""
        i = wp.tid()
        if i == 0:
            step[0] = step[0] + wp.int64(1)
        im = inv_mass[i]
        if wp.static(FIXED):
            if im == F(0.0):
                x_out[i] = x[i]
                if wp.static(COMP):
                    x_lo_out[i] = x_lo[i]
                v_half_out[i] = v_half[i]
                if wp.static(ROTATION):
                    w_half_out[i] = w_half[i]
                return
        ii = F(0.0)
        if wp.static(ROTATION):
            ii = inv_inertia[i]
        g = gravity_of(gravity, i)
        fsum, tsum, vi, wi = force_sum(i, x, x_lo, v_half, w_half, radius, inv_mass, nbr_count, nbr_index, nbr_hist,
                                       box, dt, kn, kt, cn, mu, ct, max_overlap, status)
        vn, wn = half_kick(fsum, tsum, vi, wi, im, ii, g, dt)
        drift_grain(i, vn, fsum, wn, tsum, x, x_lo, inv_mass, inv_inertia, gravity, box, dt, x_build, u_ref, tau, ref_g,
                    reach, skin, x_out, x_lo_out, v_half_out, w_half_out, rebuild, status)
        store_kick(i, fsum, tsum, vn, wn, f, tq, v, w)

    # Per contact (small systems, where a step is bound by memory latency): one thread per listed contact
    # evaluates it (one dependent load, not one per neighbour), then one thread per grain sums its slots in list
    # order (the same sums as force_sum, bit for bit), kicks and drifts the next step. Two launches per step.

    @kernel
    def contact_forces(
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
        dt: F,
        kn: F,
        kt: F,
        cn: F,
        mu: F,
        ct: F,
        max_overlap: F,
        slot_force: wp.array2d(dtype=vec),
        slot_torque: wp.array2d(dtype=ang),
        status: wp.array(dtype=wp.int32),
    ):
        """Force and torque on grain i from its k-th listed neighbour into slot (k, i); history updated."""
        k, i = wp.tid()
        # two memory latencies: the count with the index (in bounds for any k, used only if k < count), then the
        # data of both grains together (most threads of the launch have no contact and load nothing else)
        cnt = nbr_count[i]  # 0 for glued grains
        j = nbr_index[k, i]
        if k >= cnt:
            return
        xi_ = x[i]
        loi = vec()
        wi = ang_zero()
        if wp.static(COMP):
            loi = x_lo[i]
        if wp.static(ROTATION):
            wi = w_half[i]
        vi = v_half[i]
        ri = radius[i]
        imi = inv_mass[i]
        s = nbr_hist[k, i]
        xj = x[j]
        loj = vec()
        wj = ang_zero()
        if wp.static(COMP):
            loj = x_lo[j]
        if wp.static(ROTATION):
            wj = w_half[j]
        rj = radius[j]
        m_eff = F(1.0) / (imi + inv_mass[j])
        ksc = pair_scale(imi, inv_mass[j])
        fo, to, s_new, fn, xi, dx = contact_on(i, j, xi_, xj, loi, loj, vi, v_half[j], wi, wj, ri, rj, m_eff,
                                               s, dt, kn * ksc, kt * ksc, cn, mu, ct, box)
        slot_force[k, i] = fo
        if wp.static(ROTATION):
            slot_torque[k, i] = to
        if wp.static(TANGENTIAL == "history"):
            nbr_hist[k, i] = s_new
        flag_overlap(i, j, xi, ri, rj, max_overlap, status)

    @func
    def add_slots(fsum: vec, tsum: ang, b: int, cnt: int, i: int, slot_force: wp.array2d(dtype=vec),
                  slot_torque: wp.array2d(dtype=ang)):
        """fsum, tsum plus grain i's slots 8b .. 8b + 7 that are below its count, in slot order: the 8 loads are
        issued together and selected, not branched (no dependent load per slot)."""
        fs = fsum
        ts = tsum
        for u in range(8):
            kk = b * 8 + u
            on = kk < cnt
            fs = wp.where(on, fs + slot_force[kk, i], fs)
            if wp.static(ROTATION):
                ts = wp.where(on, ts + slot_torque[kk, i], ts)
        return fs, ts

    @kernel
    def kick_drift(
        slot_force: wp.array2d(dtype=vec),
        slot_torque: wp.array2d(dtype=ang),
        nbr_count: wp.array(dtype=wp.int32),
        inv_mass: wp.array(dtype=F),
        inv_inertia: wp.array(dtype=F),
        gravity: wp.array(dtype=vec),
        dt: F,
        f: wp.array(dtype=vec),
        tq: wp.array(dtype=ang),
        v: wp.array(dtype=vel),
        w: wp.array(dtype=ang),
        drift_next: int,
        x: wp.array(dtype=vec),
        x_lo: wp.array(dtype=vec),
        box: vec,
        x_build: wp.array(dtype=vec),
        u_ref: wp.array(dtype=F),
        tau: F,
        ref_g: wp.array(dtype=F),
        reach: F,
        skin: F,
        v_half: wp.array(dtype=vel),
        w_half: wp.array(dtype=ang),
        rebuild: wp.array(dtype=wp.int32),
        status: wp.array(dtype=wp.int32),
        step: wp.array(dtype=wp.int64),
    ):
        """Sum of grain i's slots (list order), second half kick, and if drift_next the half kick and drift of the
        next step (in place: no other thread reads grain i here). Slot rows are padded to a multiple of 8, which
        are loaded together and selected (no dependent load per slot)."""
        i = wp.tid()
        if drift_next != 0 and i == 0:
            step[0] = step[0] + wp.int64(1)
        # every load that does not depend on another first, before any branch: one memory latency, not four
        cnt = nbr_count[i]
        vi = v_half[i]
        wi = ang_zero()
        if wp.static(ROTATION):
            wi = w_half[i]
        im, xo, lo, xb, ui, ii, g, gref = drift_inputs(i, x, x_lo, inv_mass, inv_inertia, gravity, x_build, u_ref, ref_g)
        fsum, tsum = add_slots(vec(), ang_zero(), 0, cnt, i, slot_force, slot_torque)  # rows padded to 8k
        if wp.static(FIXED):
            if im == F(0.0):
                return
        for b in range(1, (cnt + 7) // 8):
            fsum, tsum = add_slots(fsum, tsum, b, cnt, i, slot_force, slot_torque)
        vn, wn = half_kick(fsum, tsum, vi, wi, im, ii, g, dt)
        if drift_next != 0:
            drift_apply(i, vn, fsum, wn, tsum, im, xo, lo, xb, ui, ii, g, gref, box, dt, tau, reach, skin, x, x_lo,
                        v_half, w_half, rebuild, status)
        store_kick(i, fsum, tsum, vn, wn, f, tq, v, w)

    # ------------------------------------------------------------ neighbours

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

    @func
    def list_candidate(i: int, j: int, xi_: vec, ri: F, x: wp.array(dtype=vec), radius: wp.array(dtype=F), skin: F,
                       box: vec, new_index: wp.array2d(dtype=wp.int32), n: int):
        """Insert j into grain i's sorted row of n entries if |x_i - x_j| < r_i + r_j + skin (minimum image).
        Returns the new count and 1 if the row was full."""
        d = min_image(xi_ - x[j], box)
        cut = ri + radius[j] + skin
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
    def finish_row(i: int, n: int, overflow: int, old_count: wp.array(dtype=wp.int32),
                   old_index: wp.array2d(dtype=wp.int32), old_hist: wp.array2d(dtype=hist),
                   new_count: wp.array(dtype=wp.int32), new_index: wp.array2d(dtype=wp.int32),
                   new_hist: wp.array2d(dtype=hist), status: wp.array(dtype=wp.int32)):
        """Store the count, flag an overflow, and carry the shear history of pairs already listed (both rows are
        sorted by j: a merge walk)."""
        new_count[i] = n
        if overflow == 1:
            status[0] = STATUS_NEIGHBOR_OVERFLOW
            status[1] = i
        m = int(0)
        m_end = old_count[i]
        for k in range(n):
            jk = new_index[k, i]
            while m < m_end and old_index[m, i] < jk:
                m += 1
            s = hist_zero()
            if m < m_end:
                if old_index[m, i] == jk:
                    s = old_hist[m, i]
            new_hist[k, i] = s

    @kernel
    def build_neighbors(
        grid: wp.uint64,
        points: wp.array(dtype=vec3),
        x: wp.array(dtype=vec),
        radius: wp.array(dtype=F),
        inv_mass: wp.array(dtype=F),
        r_max: F,
        skin: F,
        z_scale: F,
        box: vec,
        old_count: wp.array(dtype=wp.int32),
        old_index: wp.array2d(dtype=wp.int32),
        old_hist: wp.array2d(dtype=hist),
        new_count: wp.array(dtype=wp.int32),
        new_index: wp.array2d(dtype=wp.int32),
        new_hist: wp.array2d(dtype=hist),
        status: wp.array(dtype=wp.int32),
    ):
        """List j with |x_i - x_j| < r_i + r_j + skin (minimum image), sorted by j, from Warp's hash grid; carry
        the shear history of pairs that were already listed. Glued grains get no list."""
        i = wp.tid()
        if wp.static(FIXED):
            if inv_mass[i] == F(0.0):
                new_count[i] = 0
                return
        xi_ = x[i]
        ri = radius[i]
        n = int(0)
        overflow = int(0)
        # a sphere of radius R in space spans R * z_scale in grid z: enlarge the query when z_scale > 1
        query = wp.hash_grid_query(grid, points[i], (ri + r_max + skin) * wp.max(z_scale, F(1.0)))
        j = int(0)
        while wp.hash_grid_query_next(query, j):
            if j == i:
                continue
            n, over = list_candidate(i, j, xi_, ri, x, radius, skin, box, new_index, n)
            overflow = wp.max(overflow, over)
        finish_row(i, n, overflow, old_count, old_index, old_hist, new_count, new_index, new_hist, status)

    # Cell list by counting sort (``Solver.cell_list``): the same rows as the hash grid's (rows are sorted by j),
    # in a memset and three short launches instead of Warp's radix sort. Cells: nx x ny (x nz) of the grid's
    # width; x (and z) periodic, y clamped into [0, ny) (monotone, so grains less than a cell apart stay in adjacent cells).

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
    def cell_bin(points: wp.array(dtype=vec3), inv_cell: F, nx: int, ny: int, nz: int,
                 cell_count: wp.array(dtype=wp.int32), grain_cell: wp.array(dtype=wp.int32),
                 grain_rank: wp.array(dtype=wp.int32)):
        i = wp.tid()
        cx, cy, cz = cell_of(points[i], inv_cell, nx, ny, nz)
        c = (cz * ny + cy) * nx + cx
        grain_cell[i] = c
        grain_rank[i] = wp.atomic_add(cell_count, c, 1)

    @kernel
    def cell_fill(grain_cell: wp.array(dtype=wp.int32), grain_rank: wp.array(dtype=wp.int32),
                  cell_start: wp.array(dtype=wp.int32), cell_grains: wp.array(dtype=wp.int32)):
        i = wp.tid()
        cell_grains[cell_start[grain_cell[i]] + grain_rank[i]] = i

    @kernel
    def build_neighbors_cells(
        points: wp.array(dtype=vec3),
        inv_cell: F,
        nx: int,
        ny: int,
        nz: int,
        cell_start: wp.array(dtype=wp.int32),
        cell_count: wp.array(dtype=wp.int32),
        cell_grains: wp.array(dtype=wp.int32),
        x: wp.array(dtype=vec),
        radius: wp.array(dtype=F),
        inv_mass: wp.array(dtype=F),
        skin: F,
        box: vec,
        old_count: wp.array(dtype=wp.int32),
        old_index: wp.array2d(dtype=wp.int32),
        old_hist: wp.array2d(dtype=hist),
        new_count: wp.array(dtype=wp.int32),
        new_index: wp.array2d(dtype=wp.int32),
        new_hist: wp.array2d(dtype=hist),
        status: wp.array(dtype=wp.int32),
    ):
        """build_neighbors from the cell list: candidates in the 3 x 3 (x 3) cells around grain i's (each cell
        once when an axis has fewer than 3)."""
        i = wp.tid()
        if wp.static(FIXED):
            if inv_mass[i] == F(0.0):
                new_count[i] = 0
                return
        xi_ = x[i]
        ri = radius[i]
        cx, cy, cz = cell_of(points[i], inv_cell, nx, ny, nz)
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
                                n, over = list_candidate(i, j, xi_, ri, x, radius, skin, box, new_index, n)
                                overflow = wp.max(overflow, over)
        finish_row(i, n, overflow, old_count, old_index, old_hist, new_count, new_index, new_hist, status)

    @kernel
    def copy_neighbors(
        src_count: wp.array(dtype=wp.int32),
        src_index: wp.array2d(dtype=wp.int32),
        src_hist: wp.array2d(dtype=hist),
        dst_count: wp.array(dtype=wp.int32),
        dst_index: wp.array2d(dtype=wp.int32),
        dst_hist: wp.array2d(dtype=hist),
    ):
        i = wp.tid()
        n = src_count[i]
        dst_count[i] = n
        for k in range(n):
            dst_index[k, i] = src_index[k, i]
            dst_hist[k, i] = src_hist[k, i]

    # ----------------------------------------------------------- measurements

    @kernel
    def contact_stress(
        x: wp.array(dtype=vec),
        x_lo: wp.array(dtype=vec),
        v_half: wp.array(dtype=vel),
        w_half: wp.array(dtype=ang),
        radius: wp.array(dtype=F),
        inv_mass: wp.array(dtype=F),
        volume: wp.array(dtype=F),
        nbr_count: wp.array(dtype=wp.int32),
        nbr_index: wp.array2d(dtype=wp.int32),
        nbr_hist: wp.array2d(dtype=hist),
        box: vec,
        kn: F,
        kt: F,
        cn: F,
        mu: F,
        ct: F,
        pressure: wp.array(dtype=F),
        coordination: wp.array(dtype=wp.int32),
    ):
        """Per-grain contact pressure p_i = sum_c l_c (F_c . n_c) / (dim V_i) [Pa]
        (minus the trace of the grain's mean stress over dim; positive in compression),
        from the forces of the last step (history not advanced), and the contact count."""
        i = wp.tid()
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

    return SimpleNamespace(
        F=F, vec=vec, vel=vel, V=V, vec3=vec3, ang=ang, hist=hist,
        drift=drift, force_kick=force_kick, step_fused=step_fused, contact_forces=contact_forces,
        kick_drift=kick_drift, grid_points=grid_points,
        ref_accumulate=ref_accumulate, ref_finalize=ref_finalize, ref_assign=ref_assign,
        build_neighbors=build_neighbors, copy_neighbors=copy_neighbors, cell_bin=cell_bin,
        cell_fill=cell_fill, build_neighbors_cells=build_neighbors_cells,
        contact_stress=contact_stress, pair_force=pair_force, contact_on=contact_on, pair_scale=pair_scale,
        separation=separation,
    )
