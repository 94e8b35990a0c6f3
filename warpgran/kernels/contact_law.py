"""The contact law: pure ``@wp.func`` force laws (Eq. 16 of Parez et al. 2016 and the linear law, the normal dashpot
laws, the tangential spring with its Coulomb cap, the rigid-wall factor) and the canonical-order evaluation of a
pair. Their reading of the paper is documented in ``warpgran.contact``."""

import warp as wp

from ..contact import RIGID_WALL_FACTOR  # E* and G* of a grain on a rigid wall over those of two grains


def build(features, ns) -> None:
    """Add this part's funcs and kernels for ``features`` to ``ns`` (``warpgran.kernels.build_kernels``): the spring and
    dashpot laws, then the pair force and the canonical-order contact that use them."""
    _coefficients(features, ns)
    _spring_laws(features, ns)
    _pair_contact(features, ns)


def _coefficients(features, ns) -> None:
    """``coefficients(cp, i)``: (k_n, k_t, c_n, mu, c_t) of grain i's contacts: the batch's one set, or with
    ``Features.scene_material`` that of grain i's scene (a contact's two grains are of one scene)."""
    ContactParams, func = ns.ContactParams, ns.func

    if features.scene_material:

        @func
        def coefficients(cp: ContactParams, i: int):
            s = cp.scene[i]
            return cp.kn_scene[s], cp.kt_scene[s], cp.cn_scene[s], cp.mu_scene[s], cp.ct_scene[s]

    else:

        @func
        def coefficients(cp: ContactParams, i: int):
            return cp.kn, cp.kt, cp.cn, cp.mu, cp.ct

    vars(ns).update(coefficients=coefficients)


def _spring_laws(features, ns) -> None:
    """``tangent_spring``, ``normal_dashpot``, ``damped_tangent_spring``: the laws of one feature set."""
    F, vec, vec3, DIM, DAMPING = ns.F, ns.vec, ns.vec3, ns.DIM, ns.DAMPING
    func = ns.func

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


    # --------------------------------------------------------- normal dashpot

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

    vars(ns).update(tangent_spring=tangent_spring, normal_dashpot=normal_dashpot,
                    damped_tangent_spring=damped_tangent_spring)


def _pair_contact(features, ns) -> None:
    """``pair_force`` (a pair in (a, b) order), ``contact_on`` (a grain's contact, canonical order), ``pair_scale``."""
    F, vec, vel, ang, hist = ns.F, ns.vec, ns.vel, ns.ang, ns.hist
    HERTZ, TANGENTIAL, ROTATION = ns.HERTZ, ns.TANGENTIAL, ns.ROTATION
    DAMPING, TDAMP, RIGID = ns.DAMPING, ns.TDAMP, ns.RIGID
    func = ns.func
    separation, w_cross_n, n_cross_f = ns.separation, ns.w_cross_n, ns.n_cross_f
    hist_zero, ang_zero = ns.hist_zero, ns.ang_zero
    tangent_spring, damped_tangent_spring = ns.tangent_spring, ns.damped_tangent_spring
    normal_dashpot = ns.normal_dashpot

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
            a = wp.sqrt(F(2.0) * ra * rb / rsum * xi)  # sqrt(R_ij xi), R_ij harmonic mean (Eq. 16)
            if wp.static(DAMPING == "eq16"):
                fn = a * (kn * xi - cn * vn)  # Eq. 16: k_n sqrt(R xi) xi + gamma sqrt(R xi) dxi/dt
            else:
                fn = a * kn * xi - normal_dashpot(a, kn, cn, m_eff) * vn  # Eq. 16's spring, another dashpot
            kt_eff = kt * a  # Eq. 16: k_t sqrt(R xi)
        else:
            a = F(1.0)
            fn = kn * xi - cn * vn  # linear law: k_n xi + c_n dxi/dt
            kt_eff = kt
        fn = wp.max(fn, F(0.0))  # no attraction
        force = fn * n
        ta = ang_zero()
        tb = ang_zero()
        s_new = hist_zero()
        if wp.static(TANGENTIAL != "none"):
            vt = vc - vn * n
            if wp.static(TANGENTIAL == "history" and TDAMP):
                ft, s_new = damped_tangent_spring(s, n, vt, dt, kt_eff, mu * fn, ct * normal_dashpot(a, kn, cn, m_eff))
            elif wp.static(TANGENTIAL == "history"):
                ft, s_new = tangent_spring(s, n, vt, dt, kt_eff, mu * fn)  # Eq. 16: |F_t| <= mu F_n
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

    vars(ns).update(pair_force=pair_force, contact_on=contact_on, pair_scale=pair_scale)
