"""The integrator: velocity Verlet half kicks and drift (with the rebuild trigger of the displacement allowance),
the force gather of a grain, and the kernels of the three schemes (``Solver.scheme``): drift + force_kick,
step_fused, contact_forces + kick_drift. Arguments come in the bundles of ``bundles.py``."""

import warp as wp

from .features import STATUS_NAN, STATUS_OVERLAP


def build(features, ns) -> None:
    """Add this part's funcs and kernels for ``features`` to ``ns`` (``warpgran.kernels.build_kernels``)."""
    _half_kicks(features, ns)
    _drift(features, ns)
    _force_gather(features, ns)
    _split_scheme(features, ns)
    _fused_scheme(features, ns)
    _slot_scheme(features, ns)


def _half_kicks(features, ns) -> None:
    """``half_kick``, ``store_kick``, ``gravity_of``: the kicks of velocity Verlet and the gravity they add."""
    F, vec, vel, ang = ns.F, ns.vec, ns.vel, ns.ang
    ROTATION, BATCHED = ns.ROTATION, ns.BATCHED
    func = ns.func
    Kicked = ns.Kicked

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
    def store_kick(i: int, fsum: vec, tsum: ang, vn: vel, wn: ang, kick: Kicked):
        kick.f[i] = fsum
        kick.v[i] = vn
        if wp.static(ROTATION):
            kick.tq[i] = tsum
            kick.w[i] = wn

    @func
    def gravity_of(gravity: wp.array(dtype=vec), i: int):
        """Gravity on grain i [m/s^2]: one vector for the model, or one per grain in a batch of scenes."""
        if wp.static(BATCHED):
            return gravity[i]
        return gravity[0]

    vars(ns).update(half_kick=half_kick, store_kick=store_kick, gravity_of=gravity_of)


def _drift(features, ns) -> None:
    """``allowance``, ``drift_inputs``, ``drift_apply``, ``drift_grain``: the drift of a grain and the rebuild
    trigger of its displacement allowance."""
    F, vec, vel, ang = ns.F, ns.vec, ns.vel, ns.ang
    DIM, COMP, ROTATION = ns.DIM, ns.COMP, ns.ROTATION
    func = ns.func
    min_image, two_sum, wrap, half_kick, gravity_of = ns.min_image, ns.two_sum, ns.wrap, ns.half_kick, ns.gravity_of
    Grains, StepParams, Reference, Flags = ns.Grains, ns.StepParams, ns.Reference, ns.Flags

    @func
    def allowance(tau_g: F, skin: F, reach: F):
        """Largest safe displacement relative to the reference flow after a time tau whose profile shear times tau
        is tau_g: (skin - 2 r_max G tau) / (2 (1 + G tau)) (derivation in Solver.step); skin/2 at rest."""
        return (skin - reach * tau_g) / (F(2.0) * (F(1.0) + tau_g))

    @func
    def drift_inputs(i: int, grains: Grains, gravity: wp.array(dtype=vec), ref: Reference):
        """What the drift of grain i reads besides its velocity, force, spin and torque: 1/m, x, x_lo, x at the
        last rebuild, reference flow u, 1/I, g, profile shear G. Loaded together (one memory latency)."""
        lo = vec()
        if wp.static(COMP):
            lo = grains.x_lo[i]
        ii = F(0.0)
        if wp.static(ROTATION):
            ii = grains.inv_inertia[i]
        return (grains.inv_mass[i], grains.x[i], lo, ref.x_build[i], ref.u_ref[i], ii, gravity_of(gravity, i),
                ref.ref_g[0])

    @func
    def drift_apply(i: int, vi: vel, fi: vec, wi: ang, ti: ang, im: F, xo: vec, lo: vec, xb: vec, ui: F, ii: F,
                    g: vec, ref_g: F, sp: StepParams, tau: F, out: Grains, flags: Flags):
        """Half kick and drift of grain i from its velocity vi, force fi, spin wi, torque ti and ``drift_inputs``:
        v_half = v + dt/2 a, x = x + dt v_half into ``out``; flags a displacement near or past its allowance."""
        box = sp.box
        dt = sp.dt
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
        lim = allowance(tg, sp.skin, sp.reach)
        lim2 = allowance(F(2.0) * tg, sp.skin, sp.reach)  # the allowance of a segment twice as long
        if wp.static(COMP):
            out.x_lo[i] = lo
        out.x[i] = xn
        out.v_half[i] = vh
        if wp.static(ROTATION):
            out.w_half[i] = wh
        if lim2 <= F(0.0) or d2 > F(0.25) * lim2 * lim2:
            flags.rebuild[0] = 1  # twice this segment would use more than half its allowance: do not lengthen it
        if lim <= F(0.0) or d2 > lim * lim:
            flags.rebuild[0] = 1
            flags.rebuild[1] = 1  # a pair may have come into contact unlisted: undo the launch
        if not (d2 < F(1.0e30)):  # NaN or inf
            flags.status[0] = STATUS_NAN
            flags.status[1] = i

    @func
    def drift_grain(i: int, vi: vel, fi: vec, wi: ang, ti: ang, grains: Grains, gravity: wp.array(dtype=vec),
                    sp: StepParams, ref: Reference, tau: F, out: Grains, flags: Flags):
        """Half kick and drift of grain i (``out`` may be ``grains``): every load before the first store."""
        im, xo, lo, xb, ui, ii, g, gref = drift_inputs(i, grains, gravity, ref)
        drift_apply(i, vi, fi, wi, ti, im, xo, lo, xb, ui, ii, g, gref, sp, tau, out, flags)

    vars(ns).update(allowance=allowance, drift_inputs=drift_inputs, drift_apply=drift_apply,
                    drift_grain=drift_grain)


def _force_gather(features, ns) -> None:
    """``flag_overlap``, ``force_sum``: the contact forces of a grain's listed neighbours, summed in list order."""
    F, vec, vel = ns.F, ns.vec, ns.vel
    COMP, ROTATION, TANGENTIAL = ns.COMP, ns.ROTATION, ns.TANGENTIAL
    func = ns.func
    ang_zero, hist_zero, contact_on, pair_scale = ns.ang_zero, ns.hist_zero, ns.contact_on, ns.pair_scale
    Grains, Lists, ContactParams, StepParams, Flags = ns.Grains, ns.Lists, ns.ContactParams, ns.StepParams, ns.Flags
    coefficients = ns.coefficients

    @func
    def flag_overlap(i: int, j: int, xi: F, ri: F, rj: F, max_overlap: F, status: wp.array(dtype=wp.int32)):
        """Flag an overlap above max_overlap of the smaller radius (the run stops at its next check)."""
        if xi > max_overlap * wp.min(ri, rj):
            status[0] = STATUS_OVERLAP
            status[1] = i
            status[2] = j

    @func
    def force_sum(i: int, grains: Grains, lists: Lists, sp: StepParams, cp: ContactParams, flags: Flags):
        """Contact force and torque on grain i from its listed neighbours (history updated), and v_half, w_half of i."""
        box = sp.box
        dt = sp.dt
        kn, kt, cn, mu, ct = coefficients(cp, i)
        x = grains.x
        x_lo = grains.x_lo
        v_half = grains.v_half
        w_half = grains.w_half
        radius = grains.radius
        inv_mass = grains.inv_mass
        nbr_index = lists.index
        nbr_hist = lists.hist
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
        cnt = lists.count[i]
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
            flag_overlap(i, j, xi, ri, rj, cp.max_overlap, flags.status)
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

    vars(ns).update(flag_overlap=flag_overlap, force_sum=force_sum)


def _split_scheme(features, ns) -> None:
    """The kernels of the default scheme: ``drift``, then ``force_kick``."""
    F, vec = ns.F, ns.vec
    ROTATION, FIXED = ns.ROTATION, ns.FIXED
    kernel = ns.kernel
    ang_zero, half_kick, store_kick, gravity_of = ns.ang_zero, ns.half_kick, ns.store_kick, ns.gravity_of
    drift_grain, force_sum = ns.drift_grain, ns.force_sum
    Grains, Kicked, Lists, ContactParams = ns.Grains, ns.Kicked, ns.Lists, ns.ContactParams
    StepParams, Reference, Flags = ns.StepParams, ns.Reference, ns.Flags

    @kernel
    def drift(grains: Grains, kick: Kicked, gravity: wp.array(dtype=vec), sp: StepParams, ref: Reference, tau: F,
              flags: Flags):
        """Half kick (from the velocity, force, spin and torque of ``kick``) and drift of every grain, in place."""
        i = wp.tid()
        if i == 0:
            flags.step[0] = flags.step[0] + wp.int64(1)
        if wp.static(FIXED):
            if grains.inv_mass[i] == F(0.0):
                return
        wi = ang_zero()
        ti = ang_zero()
        if wp.static(ROTATION):
            wi = kick.w[i]
            ti = kick.tq[i]
        drift_grain(i, kick.v[i], kick.f[i], wi, ti, grains, gravity, sp, ref, tau, grains, flags)

    @kernel
    def force_kick(grains: Grains, lists: Lists, gravity: wp.array(dtype=vec), sp: StepParams, cp: ContactParams,
                   kick: Kicked, flags: Flags):
        """Contact forces from the lists and the second half kick, into ``kick``."""
        i = wp.tid()
        im = grains.inv_mass[i]
        if wp.static(FIXED):
            if im == F(0.0):
                return
        ii = F(0.0)
        if wp.static(ROTATION):
            ii = grains.inv_inertia[i]
        g = gravity_of(gravity, i)
        fsum, tsum, vi, wi = force_sum(i, grains, lists, sp, cp, flags)
        vn, wn = half_kick(fsum, tsum, vi, wi, im, ii, g, sp.dt)
        store_kick(i, fsum, tsum, vn, wn, kick)

    vars(ns).update(drift=drift, force_kick=force_kick)


def _fused_scheme(features, ns) -> None:
    """The kernel of the fused scheme: ``step_fused`` (force_kick of step n and drift of step n + 1), and the
    per-grain ends it shares with the tiled scheme (``carry_glued``, ``finish_step``; ``kernels/tiled.py``)."""
    F, vec, vel, ang = ns.F, ns.vec, ns.vel, ns.ang
    COMP, ROTATION, FIXED = ns.COMP, ns.ROTATION, ns.FIXED
    kernel = ns.kernel
    half_kick, store_kick, gravity_of, drift_grain = ns.half_kick, ns.store_kick, ns.gravity_of, ns.drift_grain
    force_sum = ns.force_sum
    Grains, Kicked, Lists, ContactParams = ns.Grains, ns.Kicked, ns.Lists, ns.ContactParams
    StepParams, Reference, Flags = ns.StepParams, ns.Reference, ns.Flags
    func = ns.func

    @func
    def carry_glued(i: int, grains: Grains, out: Grains):
        """A glued grain of a ping-pong step: its position and velocities copied unchanged into ``out``."""
        out.x[i] = grains.x[i]
        if wp.static(COMP):
            out.x_lo[i] = grains.x_lo[i]
        out.v_half[i] = grains.v_half[i]
        if wp.static(ROTATION):
            out.w_half[i] = grains.w_half[i]

    @func
    def finish_step(i: int, im: F, fsum: vec, tsum: ang, vi: vel, wi: ang, grains: Grains,
                    gravity: wp.array(dtype=vec), sp: StepParams, kick: Kicked, ref: Reference, tau: F, out: Grains,
                    flags: Flags):
        """Grain i (mobile, inverse mass ``im``, half-step velocities vi, wi) once its contact sums are known: the
        second half kick, then the next step's half kick and drift into ``out``."""
        ii = F(0.0)
        if wp.static(ROTATION):
            ii = grains.inv_inertia[i]
        g = gravity_of(gravity, i)
        vn, wn = half_kick(fsum, tsum, vi, wi, im, ii, g, sp.dt)
        drift_grain(i, vn, fsum, wn, tsum, grains, gravity, sp, ref, tau, out, flags)
        store_kick(i, fsum, tsum, vn, wn, kick)

    @kernel
    def step_fused(grains: Grains, lists: Lists, gravity: wp.array(dtype=vec), sp: StepParams, cp: ContactParams,
                   kick: Kicked, ref: Reference, tau: F, out: Grains, flags: Flags):
        """force_kick of step n and drift of step n + 1 in one launch: neighbours are read from ``grains``, the
        drifted grain is written to ``out`` (ping-pong buffers over the same properties; the caller swaps them), so
        no grain reads a neighbour that was already moved. Same arithmetic as drift after force_kick, bit for bit."""
        i = wp.tid()
        if i == 0:
            flags.step[0] = flags.step[0] + wp.int64(1)
        im = grains.inv_mass[i]
        if wp.static(FIXED):
            if im == F(0.0):
                carry_glued(i, grains, out)
                return
        fsum, tsum, vi, wi = force_sum(i, grains, lists, sp, cp, flags)
        finish_step(i, im, fsum, tsum, vi, wi, grains, gravity, sp, kick, ref, tau, out, flags)

    vars(ns).update(carry_glued=carry_glued, finish_step=finish_step, step_fused=step_fused)


def _slot_scheme(features, ns) -> None:
    """The kernels of the slot scheme: ``contact_forces`` (a thread per listed contact), ``add_slots``,
    ``kick_drift``."""
    F, vec, ang = ns.F, ns.vec, ns.ang
    COMP, ROTATION, FIXED, TANGENTIAL = ns.COMP, ns.ROTATION, ns.FIXED, ns.TANGENTIAL
    kernel, func = ns.kernel, ns.func
    ang_zero, contact_on, pair_scale, half_kick = ns.ang_zero, ns.contact_on, ns.pair_scale, ns.half_kick
    store_kick, drift_inputs, drift_apply = ns.store_kick, ns.drift_inputs, ns.drift_apply
    flag_overlap = ns.flag_overlap
    Grains, Kicked, Lists, ContactParams = ns.Grains, ns.Kicked, ns.Lists, ns.ContactParams
    StepParams, Reference, Flags = ns.StepParams, ns.Reference, ns.Flags
    coefficients = ns.coefficients

    # Per contact (small systems, where a step is bound by memory latency): one thread per listed contact
    # evaluates it (one dependent load, not one per neighbour), then one thread per grain sums its slots in list
    # order (the same sums as force_sum, bit for bit), kicks and drifts the next step. Two launches per step.

    @kernel
    def contact_forces(grains: Grains, lists: Lists, sp: StepParams, cp: ContactParams,
                       slot_force: wp.array2d(dtype=vec), slot_torque: wp.array2d(dtype=ang), flags: Flags):
        """Force and torque on grain i from its k-th listed neighbour into slot (k, i); history updated."""
        k, i = wp.tid()
        x = grains.x
        x_lo = grains.x_lo
        v_half = grains.v_half
        w_half = grains.w_half
        radius = grains.radius
        inv_mass = grains.inv_mass
        nbr_count = lists.count
        nbr_index = lists.index
        nbr_hist = lists.hist
        box = sp.box
        dt = sp.dt
        max_overlap = cp.max_overlap
        status = flags.status
        # two memory latencies: the count with the index (in bounds for any k, used only if k < count), then the
        # data of both grains together (most threads of the launch have no contact and load nothing else)
        cnt = nbr_count[i]  # 0 for glued grains
        j = nbr_index[k, i]
        if k >= cnt:
            return
        kn, kt, cn, mu, ct = coefficients(cp, i)  # after the exit: most slots hold no contact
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
    def kick_drift(slot_force: wp.array2d(dtype=vec), slot_torque: wp.array2d(dtype=ang), lists: Lists,
                   grains: Grains, gravity: wp.array(dtype=vec), sp: StepParams, kick: Kicked, drift_next: int,
                   ref: Reference, tau: F, flags: Flags):
        """Sum of grain i's slots (list order), second half kick, and if drift_next the half kick and drift of the
        next step (in place: no other thread reads grain i here). Slot rows are padded to a multiple of 8, which
        are loaded together and selected (no dependent load per slot)."""
        i = wp.tid()
        if drift_next != 0 and i == 0:
            flags.step[0] = flags.step[0] + wp.int64(1)
        # every load that does not depend on another first, before any branch: one memory latency, not four
        cnt = lists.count[i]
        vi = grains.v_half[i]
        wi = ang_zero()
        if wp.static(ROTATION):
            wi = grains.w_half[i]
        im, xo, lo, xb, ui, ii, g, gref = drift_inputs(i, grains, gravity, ref)
        fsum, tsum = add_slots(vec(), ang_zero(), 0, cnt, i, slot_force, slot_torque)  # rows padded to 8k
        if wp.static(FIXED):
            if im == F(0.0):
                return
        for b in range(1, (cnt + 7) // 8):
            fsum, tsum = add_slots(fsum, tsum, b, cnt, i, slot_force, slot_torque)
        vn, wn = half_kick(fsum, tsum, vi, wi, im, ii, g, sp.dt)
        if drift_next != 0:
            drift_apply(i, vn, fsum, wn, tsum, im, xo, lo, xb, ui, ii, g, gref, sp, tau, grains, flags)
        store_kick(i, fsum, tsum, vn, wn, kick)

    vars(ns).update(contact_forces=contact_forces, add_slots=add_slots, kick_drift=kick_drift)
