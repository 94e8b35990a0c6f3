"""Per-frame data beyond the grain state, computed on the device: periodic image counts and the
list of contacts with their forces.

Periodic images (:class:`ImageTracker`): positions are wrapped into the periodic box (x, and z in
3D) at every step. The tracker keeps, per grain and axis, the signed number of times it has crossed
the box (LAMMPS' image flags ``ix iy iz``): after every chunk of steps (``Simulation.chunk_hooks``) a
kernel compares each position with the one after the previous chunk, and a jump by more than half the
box length counts one crossing. Exact as long as no grain travels half the box in one chunk of
``time.check_every`` steps (10^4 grain diameters per 200 steps of 0.1 d sqrt(rho/E) would take
~5 km/s with quartz). The unwrapped position is ``x + image * box_length``; y is never wrapped.

Contacts (:func:`contact_list`): every touching pair once, as (i, j) with i < j, from the neighbour
lists of the mobile grains (glued-glued pairs are not listed), with the forces of the last step
(``pair_force`` with dt = 0, as ``measure_kernels.contact_stress`` and ``measure``): the normal force
magnitude F_n >= 0 [N] (repulsive, along n), the tangential force vector F_t [N] on grain i from j,
and the unit normal n from j to i (minimum image). The force on i is F_n n + F_t, on j its opposite.
"""



import functools

import numpy as np
import warp as wp

from .kernels import build_kernels, feature_module
from .writers import FileExtra

wp.set_module_options({"enable_backward": False})


@functools.lru_cache(maxsize=None)
def _kernels(features):
    kernel, _ = feature_module("warpgran.frame_data", features)
    k = build_kernels(features)
    F, vec, vel, ang, hist = k.F, k.vec, k.vel, k.ang, k.hist
    DIM = features.dim
    contact_on = k.contact_on
    pair_scale = k.pair_scale
    Grains, Lists, ContactParams = k.Grains, k.Lists, k.ContactParams
    coefficients = k.coefficients

    @kernel
    def image_update(x: wp.array(dtype=vec), prev: wp.array(dtype=vec), box: vec, image: wp.array2d(dtype=wp.int32)):
        i = wp.tid()
        xi = x[i]
        d0 = xi[0] - prev[i][0]
        if d0 < -F(0.5) * box[0]:
            image[i, 0] = image[i, 0] + 1
        elif d0 > F(0.5) * box[0]:
            image[i, 0] = image[i, 0] - 1
        if wp.static(DIM == 3):
            d2 = xi[2] - prev[i][2]
            if d2 < -F(0.5) * box[2]:
                image[i, 2] = image[i, 2] + 1
            elif d2 > F(0.5) * box[2]:
                image[i, 2] = image[i, 2] - 1
        prev[i] = xi

    @kernel
    def contacts(grains: Grains, lists: Lists, box: vec, cp: ContactParams, partner: wp.array2d(dtype=wp.int32),
                 fn_out: wp.array2d(dtype=F), ft_out: wp.array2d(dtype=vec), n_out: wp.array2d(dtype=vec)):
        """Slot (s, i): partner j (or -1: no contact, or the pair is listed from its other grain), F_n, F_t on
        i and n from j to i."""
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
        for s in range(nbr_index.shape[0]):
            partner[s, i] = -1
        if imi == F(0.0):
            return
        for s in range(nbr_count[i]):
            j = nbr_index[s, i]
            imj = inv_mass[j]
            if j < i and imj != F(0.0):
                continue  # a mobile-mobile pair is listed from its lower index
            m_eff = F(1.0) / (imi + imj)
            ksc = pair_scale(imi, imj)
            fo, to, s_new, fn, ov, dx = contact_on(i, j, x[i], x[j], x_lo[i], x_lo[j], v_half[i], v_half[j],
                                                   w_half[i], w_half[j], radius[i], radius[j], m_eff, nbr_hist[s, i],
                                                   F(0.0), kn * ksc, kt * ksc, cn, mu, ct, box)
            if ov > F(0.0):
                n = dx / wp.length(dx)
                partner[s, i] = j
                fn_out[s, i] = fn
                ft_out[s, i] = fo - fn * n
                n_out[s, i] = n

    return image_update, contacts


class ImageTracker:
    """Periodic image counts of the grains of a Simulation (see the module docstring), counted from the
    state at construction (or from ``image``). Registers itself in ``sim.chunk_hooks`` and as
    ``sim.image_tracker``; ``numpy()`` gives (N, dim) int32 counts (0 along y)."""

    def __init__(self, sim, *, image: np.ndarray | None = None):
        md = sim.model
        self.model = md
        self._update, _ = _kernels(md.features)
        self.prev = wp.clone(sim.state.position)
        self.image = wp.zeros((md.n, 3), dtype=wp.int32, device=md.device)
        if image is not None:
            img = np.zeros((md.n, 3), np.int32)
            img[:, : md.dim] = np.asarray(image, np.int32).reshape(md.n, md.dim)
            self.image.assign(img)
        self._box = md.kernels.vec(*md.box)
        sim.chunk_hooks.append(self)
        sim.image_tracker = self  # checkpoint.write_checkpoint saves the counts, checkpoint.resume restores them

    def __call__(self, sim) -> None:
        wp.launch(self._update, self.model.n, inputs=[sim.state.position, self.prev, self._box, self.image],
                  device=self.model.device)

    def numpy(self) -> np.ndarray:
        return self.image.numpy()[:, : self.model.dim]


def contact_list(sim, state=None) -> dict:
    """The contacts of ``state`` (default: the simulation's), each pair once with i < j: ``pairs`` (M, 2)
    int32, ``normal_force`` (M,) [N], ``tangential_force`` (M, dim) [N] on grain i, ``normal`` (M, dim) unit
    vector from j to i (see the module docstring)."""
    md, sol = sim.model, sim.solver
    state = state or sim.state
    _, kern = _kernels(md.features)
    m, n, dev = md.max_neighbors, md.n, md.device
    k = md.kernels
    partner = wp.empty((m, n), dtype=wp.int32, device=dev)
    fn = wp.zeros((m, n), dtype=k.F, device=dev)
    ft = wp.zeros((m, n), dtype=k.vec, device=dev)
    nrm = wp.zeros((m, n), dtype=k.vec, device=dev)
    wp.launch(kern, n, inputs=[sol.grains(state), sol.lists(state), sol.box, sol.contact_params, partner, fn, ft, nrm],
              device=dev)
    j = partner.numpy()
    s, i = np.nonzero(j >= 0)
    jj = j[s, i]
    fn_, ft_, n_ = fn.numpy()[s, i].astype(np.float64), ft.numpy()[s, i].astype(np.float64), nrm.numpy()[s, i]
    flip = jj < i  # a mobile grain listing a glued partner of lower index: report (j, i), forces on j
    ft_[flip] *= -1.0
    n_ = n_.astype(np.float64)
    n_[flip] *= -1.0
    pairs = np.stack([np.where(flip, jj, i), np.where(flip, i, jj)], 1).astype(np.int32)
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    return {"pairs": pairs[order], "normal_force": fn_[order], "tangential_force": ft_[order], "normal": n_[order]}


class ContactsOutput(FileExtra):
    """The ``/contacts`` group of a run file (layout in :mod:`warpgran.io`): the :func:`contact_list` of every
    frame appended to ragged datasets, indexed by ``start`` and ``count`` per frame. An ``extras`` member of
    :class:`warpgran.io.H5Writer` (``H5Writer(..., contacts=True)``)."""

    def create(self, f, sim) -> None:
        dim = sim.model.dim
        fdt = np.float32 if sim.model.features.precision == "float32" else np.float64
        g = f.create_group("contacts")
        g.attrs["description"] = ("contacts of frame t: rows start[t] .. start[t] + count[t] - 1; pairs (i < j), "
                                  "normal_force F_n >= 0, tangential_force on i, normal from j to i")
        for name, shape, dtype, unit, chunk in (("start", (), np.int64, "1", 1024), ("count", (), np.int64, "1", 1024),
                                                ("pairs", (2,), np.int32, "1", 4096),
                                                ("normal_force", (), fdt, "N", 4096),
                                                ("tangential_force", (dim,), fdt, "N", 4096),
                                                ("normal", (dim,), fdt, "1", 4096)):
            ds = g.create_dataset(name, shape=(0,) + shape, maxshape=(None,) + shape, dtype=dtype,
                                  chunks=(chunk,) + shape)
            ds.attrs["unit"] = unit

    def reopen(self, f, sim) -> None:
        """Keep the contacts of the frames that the run file keeps (those up to the simulation's step)."""
        g = f["contacts"]
        keep = int(np.searchsorted(f["frames/step"][()], sim.step_count, side="right"))
        keep = min(keep, g["start"].shape[0])
        rows = int(g["start"][keep - 1] + g["count"][keep - 1]) if keep > 0 else 0
        for name in ("start", "count"):
            g[name].resize(keep, axis=0)
        for name in ("pairs", "normal_force", "tangential_force", "normal"):
            g[name].resize(rows, axis=0)

    def write_frame(self, f, sim) -> None:
        c = contact_list(sim)
        g = f["contacts"]
        t = g["start"].shape[0]
        rows = g["pairs"].shape[0]
        m = len(c["pairs"])
        for name in ("pairs", "normal_force", "tangential_force", "normal"):
            ds = g[name]
            ds.resize(rows + m, axis=0)
            if m:
                ds[rows:rows + m] = c[name]
            ds.flush()
        for name, v in (("start", rows), ("count", m)):
            ds = g[name]
            ds.resize(t + 1, axis=0)
            ds[t] = v
            ds.flush()
