"""Warp kernels of one time step, specialised at compile time for a scene's features.

The package is split by concern; each part is a function ``build(features, ns)`` that adds its ``@wp.func``s and
kernels, generated for one feature set, to the namespace ``ns``, reading what earlier parts added:

* ``features``: ``Features``, the Warp types of a feature set, its Warp module, the ``STATUS_*`` codes;
* ``bundles``: the kernels' argument bundles (Warp structs: ``Grains``, ``Lists``, ``ContactParams``, ...);
* ``geometry``: minimum image, compensated separation, wrapping, grid coordinates, cross products;
* ``contact_law``: the force laws (Eq. 16, the linear law, dashpots, tangential spring) and a pair's contact;
* ``integrator``: half kicks, drift (with the rebuild trigger), force gather, the kernels of each scheme;
* ``neighbors``: grid points, reference shear flow, Verlet lists (hash grid, cell list), their copy.

The contact stress of a grain (a measurement) is in ``warpgran.measure_kernels``.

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

import functools
from types import SimpleNamespace

from . import bundles, contact_law, geometry, integrator, neighbors
from .features import (STATUS_NAN, STATUS_NEIGHBOR_OVERFLOW, STATUS_OK, STATUS_OVERLAP, Features,  # noqa: F401
                       base_namespace, feature_module, types_for)

PARTS = (bundles, geometry, contact_law, integrator, neighbors)  # in order: each part uses what the earlier ones added


@functools.lru_cache(maxsize=None)
def build_kernels(features: Features) -> SimpleNamespace:
    """The funcs and kernels of ``features`` (cached per feature set): the types (F, vec, vel, V, vec3, ang, hist),
    the compile-time switches, and every part's funcs and kernels by name (e.g. ``drift``, ``force_kick``,
    ``build_neighbors``, ``contact_on``)."""
    ns = base_namespace(features)
    for part in PARTS:
        part.build(features, ns)
    return ns
