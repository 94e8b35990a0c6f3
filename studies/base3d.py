"""Rough base of glued spheres for the 3D chute scenes (issue 20): slip of the lowest mobile layer for several
base settings, on the CPU with softened grains (a check of the base, not a measurement of the paper's targets).

Usage::

    python -m warpgran.studies.base3d [--device cpu] [--youngs-modulus 1e7] [--theta 25] [--h 8] [--time 3]

All variants are one batch (``warpgran.batch``: same grains, box and time step, different bases): sedimented
together (``prepare_batch``), flowed together from rest at ``--theta`` deg for ``--time`` s, a depth profile
(``measure.SlabProfiler``, bins d) every 0.1 s; slip = ``chute.base_slip`` of the mean profile over the second
half of the flow (v half a diameter above the base over the surface velocity, with the no-slip Bagnold value
beside it). A base whose holes let a mobile grain through to y < 0 is reported as leaking. The box is
``--length`` x ``--width`` d, periodic along and across the flow.

In 3D a base layer is a square lattice (``build.make_base``): a grain of radius r falls through the hole at a
square's centre when spacing >= sqrt(2) (r + r_base) / d, i.e. 1.13 for the smallest grains (0.4 d) of the
paper's sizes. One layer must be closer than that; two layers (the second shifted by half a spacing in x and z)
plug each other's holes.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from warpgran.paths import write_json

BASES = ((1.0, 0.3, 1), (1.1, 0.3, 1), (1.3, 0.3, 2), (1.5, 0.3, 2))  # spacing [d], jitter [d], layers


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--youngs-modulus", type=float, default=1e7, help="Pa (softened grains)")
    ap.add_argument("--theta", type=float, default=25.0, help="slope [deg]")
    ap.add_argument("--h", type=float, default=8.0, help="layer thickness [d]")
    ap.add_argument("--length", type=float, default=12.0, help="flow length [d]")
    ap.add_argument("--width", type=float, default=6.0, help="lateral width [d]")
    ap.add_argument("--time", type=float, default=3.0, help="flow time [s]")
    ap.add_argument("--out", type=Path, default=None, help="JSON of the rows")
    a = ap.parse_args(argv)
    import numpy as np
    import warp as wp

    wp.config.quiet = True
    from warpgran import chute
    from warpgran import measure as ms
    from warpgran import scene as sc
    from warpgran.batch import Batch, prepare_batch

    base = sc.load("paper3d_h24_w16")
    scenes = [base.replace(scene={"name": f"base_{sp:g}_{ji:g}_{la}"}, box={"length": a.length, "width": a.width},
                           packing={"height": a.h}, material={"youngs_modulus": a.youngs_modulus},
                           gravity={"theta": a.theta, "schedule": "constant"},
                           base={"spacing": sp, "jitter": ji, "layers": la}) for sp, ji, la in BASES]
    t0 = time.perf_counter()
    grains = prepare_batch(scenes, device=a.device, progress=lambda m: print(m, flush=True))
    t_prep = time.perf_counter() - t0
    b = Batch(scenes, grains, device=a.device, names=[s.scene.name for s in scenes], durations=[a.time] * len(scenes),
              every=[0.1] * len(scenes), profile_every=1)
    b.run()
    rows = []
    for m, g in zip(b.members, grains):
        mob = ~np.asarray(g["fixed"])
        lost = int(np.sum(np.asarray(g["position"])[mob, 1] < 0.0))
        st = ms.time_average(m.profiles, 0.5 * a.time, a.time + 1.0)
        sl = chute.base_slip(st)
        sp, ji, la = m.scene.base.spacing, m.scene.base.jitter, m.scene.base.layers
        rows.append(dict(spacing=sp, jitter=ji, layers=la, n_grains=m.n, leaked=lost, status=m.status, **sl))
        print(f"base spacing {sp:g} d, jitter {ji:g} d, {la} layer(s): {m.n} grains, leaked {lost}, "
              f"slip {sl['slip']:.4f} (no-slip Bagnold {sl['bagnold_no_slip']:.4f}, excess {sl['excess']:+.4f}), "
              f"v_surface {sl['v_surface']:.3f} m/s, {m.status}")
    print(f"prepare {t_prep:.1f} s, flow {b.wall_s:.1f} s wall, {b.model.n} grains, dt {b.model.dt:.3g} s, "
          f"E {a.youngs_modulus:g} Pa, {a.theta:g} deg, h {a.h:g} d, box {a.length:g} x {a.width:g} d, {a.device}")
    if a.out:
        write_json(a.out, rows)
    return 0 if all(math.isfinite(r["slip"]) for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
