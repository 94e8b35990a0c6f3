"""A Rerun recording of a 3D chute flow (issue 20): a slice of the layer shaded by contact stress, as Fig. 1 of the
paper shows its 2D layer.

Usage::

    python -m warpgran.studies.rrd3d --device cuda:0 --time 10 --out flow3d.rrd            # paper3d_h24_w16, quartz
    python -m warpgran.studies.rrd3d --youngs-modulus 3e6 --length 8 --width 4 --h 5 --time 0.5 --every 0.05 --out t.rrd

The scene (``--scene``, default ``warpgran/scenes/paper3d_h24_w16.toml``; ``--h``, ``--length``, ``--width`` [d],
``--theta`` [deg], ``--youngs-modulus`` [Pa] override it) is sedimented (``chute.prepare``) and flowed from rest for
``--time`` s; a frame every ``--every`` s is recorded by ``warpgran.viz.rerun_writer.RerunWriter`` with the slab
|z - z0| < ``--slice`` d (z0 the middle of the width), depth profiles from ``measure.SlabProfiler`` and, with
``--theta-r`` and ``--beta``, the Eq. (11) curve. Open it with ``rerun OUT.rrd``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="paper3d_h24_w16", help="scene TOML file or packaged scene name")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--h", type=float, help="layer thickness [d]")
    ap.add_argument("--length", type=float, help="flow length [d]")
    ap.add_argument("--width", type=float, help="lateral width [d]")
    ap.add_argument("--theta", type=float, default=24.0, help="slope [deg]")
    ap.add_argument("--youngs-modulus", type=float, help="Pa (default: the scene's)")
    ap.add_argument("--time", type=float, default=10.0, help="flow time [s]")
    ap.add_argument("--every", type=float, default=0.1, help="s between recorded frames")
    ap.add_argument("--slice", type=float, default=1.0, help="half width w [d] of the recorded slab |z - z0| < w")
    ap.add_argument("--theta-r", type=float, help="Eq. (11) curve: angle of repose [deg] (with --beta)")
    ap.add_argument("--beta", type=float, help="Eq. (11) curve: beta")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--force", action="store_true")
    a = ap.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    from warpgran.viz.rerun_writer import RerunWriter
    from warpgran import chute
    from warpgran import measure as ms
    from warpgran import scene as sc

    over = {"gravity": {"theta": a.theta, "schedule": "constant"}}
    if a.h is not None:
        over["packing"] = {"height": a.h}
    box = {k: v for k, v in (("length", a.length), ("width", a.width)) if v is not None}
    if box:
        over["box"] = box
    if a.youngs_modulus is not None:
        over["material"] = {"youngs_modulus": a.youngs_modulus}
    scene = sc.load(a.scene).replace(**over)
    if scene.dim != 3:
        print(f"rrd3d: {a.scene} is a {scene.dim}D scene (scene.dim = 3 needed)", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        prep = chute.prepare(scene, device=a.device, path=Path(tmp) / "rest.npz")
        sim = chute.from_prepared(prep.path, scene, device=a.device)
    t_prep = time.perf_counter() - t0
    w = RerunWriter(a.out, sim, slice_half_width=a.slice * scene.diameter, profiles=ms.SlabProfiler(sim),
                    theta_r=a.theta_r, beta=a.beta, force=a.force)
    sim.writers.append(w)
    w.write(sim)
    n = chute._steps(sim, a.every)
    status = "complete"
    try:
        sim.run(chute._steps(sim, a.time), output_every=n)
    except Exception as e:  # noqa: BLE001 - recorded, then re-raised
        status = "failed"
        w.failure(sim, str(e))
        raise
    finally:
        w.close(status)
    print(f"rrd3d: wrote {a.out}: {w.frames} frames of the slab |z - z0| < {a.slice:g} d, {sim.model.n} grains, "
          f"prepare {t_prep:.1f} s + flow {time.perf_counter() - t0 - t_prep:.1f} s wall, {a.device}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
