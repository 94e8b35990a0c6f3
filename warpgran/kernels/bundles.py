"""Argument bundles of the kernels: Warp structs of named members, made per feature set (Warp structs need
concrete dtypes, so each class is built here for the feature set's types and registered in its Warp module).

A kernel takes a few bundles instead of a long positional list: adding a field is one member here and one
line where the bundle is filled (``fill``, which refuses a missing or unknown member), and ``kn`` and ``kt``
cannot trade places. Members are read inside the kernels as ``grains.x[i]``, ``cp.kn``: the same loads as
separate parameters (a struct parameter lives in the kernel's parameter space, as the parameters did).

* ``Grains``: per grain, the half-step state (x, x_lo, v_half, w_half) and the static properties (radius,
  inv_mass, inv_inertia). The fused scheme's ping-pong buffers are a second ``Grains`` over the same properties.
* ``Kicked``: per grain, the end of a step: force f, torque tq, velocity v, spin w.
* ``Lists``: the Verlet lists: count per grain, index and shear history [slot, grain].
* ``ContactParams``: the contact law's coefficients k_n, k_t, c_n, mu, c_t (``warpgran.contact``) and the overlap
  that stops a run (max_overlap, of the smaller radius); with ``Features.scene_material`` also the coefficients of
  each scene of a batch (``kn_scene``, ...) and each grain's scene (``scene``), read by ``coefficients(cp, i)``.
* ``StepParams``: periodic box [m], time step dt [s], Verlet skin [m], reach 2 r_max [m].
* ``Reference``: what the rebuild test measures displacements against: x at the last rebuild, the reference
  flow u per grain [m/s] and its largest shear G [1/s] (``Solver.step``).
* ``Flags``: the rebuild flags, the status (``STATUS_*``) and the device step counter.
* ``Cells``: the counting-sort cell list (``Solver.cell_list``): 1 / cell width, cells per axis, and the
  per-cell count and start, the grains sorted by cell and each grain's cell and rank in it.
"""

import warp as wp


def _struct(ns, name: str, doc: str, members: dict):
    cls = type(name, (), {"__annotations__": dict(members), "__doc__": doc, "__module__": __name__,
                          "__qualname__": name})
    return wp.struct(cls, module=ns.module)


def fill(struct_type, **members):
    """An instance of ``struct_type`` with every member given by name (a missing or unknown one is an error)."""
    names = set(struct_type.vars)
    if set(members) != names:
        missing, unknown = sorted(names - set(members)), sorted(set(members) - names)
        raise TypeError(f"{struct_type.key}: missing members {missing}, unknown {unknown}")
    s = struct_type()
    for k, v in members.items():
        setattr(s, k, v)
    return s


def build(features, ns) -> None:
    """Add the bundle types of ``features`` to ``ns``."""
    F, vec, vel, ang, hist = ns.F, ns.vec, ns.vel, ns.ang, ns.hist
    i32 = wp.int32
    ns.Grains = _struct(ns, "Grains", "Half-step state and properties of the grains.", {
        "x": wp.array(dtype=vec), "x_lo": wp.array(dtype=vec), "v_half": wp.array(dtype=vel),
        "w_half": wp.array(dtype=ang), "radius": wp.array(dtype=F), "inv_mass": wp.array(dtype=F),
        "inv_inertia": wp.array(dtype=F)})
    ns.Kicked = _struct(ns, "Kicked", "Force, torque, velocity and spin at the end of a step.", {
        "f": wp.array(dtype=vec), "tq": wp.array(dtype=ang), "v": wp.array(dtype=vel), "w": wp.array(dtype=ang)})
    ns.Lists = _struct(ns, "Lists", "Verlet lists [slot, grain] with their shear history.", {
        "count": wp.array(dtype=i32), "index": wp.array2d(dtype=i32), "hist": wp.array2d(dtype=hist)})
    params = {"kn": F, "kt": F, "cn": F, "mu": F, "ct": F, "max_overlap": F}
    if features.scene_material:  # per scene of a batch: the coefficients [scene] and each grain's scene
        params.update({f"{c}_scene": wp.array(dtype=F) for c in ("kn", "kt", "cn", "mu", "ct")})
        params["scene"] = wp.array(dtype=i32)
    ns.ContactParams = _struct(ns, "ContactParams", "Contact-law coefficients and the overlap limit.", params)
    ns.StepParams = _struct(ns, "StepParams", "Box, time step, skin and reach of a step.", {
        "box": vec, "dt": F, "skin": F, "reach": F})
    ns.Reference = _struct(ns, "Reference", "Reference of the rebuild test.", {
        "x_build": wp.array(dtype=vec), "u_ref": wp.array(dtype=F), "ref_g": wp.array(dtype=F)})
    ns.Flags = _struct(ns, "Flags", "Rebuild flags, status and step counter.", {
        "rebuild": wp.array(dtype=i32), "status": wp.array(dtype=i32), "step": wp.array(dtype=wp.int64)})
    ns.Cells = _struct(ns, "Cells", "Counting-sort cell list.", {
        "inv_cell": F, "nx": int, "ny": int, "nz": int, "count": wp.array(dtype=i32), "start": wp.array(dtype=i32),
        "grains": wp.array(dtype=i32), "grain_cell": wp.array(dtype=i32), "grain_rank": wp.array(dtype=i32)})
    ns.fill = fill
