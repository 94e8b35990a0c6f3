"""Neighbour rebuilds in a steady chute flow (benchmark, not a test): the rebuild test relative to the mean
flow (``Solver.shear_reference``, default) against the classic max-displacement test.

    python benchmarks/rebuild_criterion.py --steady OUT/steady_s1.npz --scene paper_fig4_accel \
        --youngs-modulus 1e8 --steps 6000 [--device cuda:0]

``--steady``: the steady state that ``studies/chute_targets.py accel`` saves (``steady_s<seed>.npz``) for the
same scene and stiffness. Each criterion (and the shear-referenced one without ``Solver.backoff``) starts from it
with its velocities, runs 200 steps (graph captures), then ``--steps`` timed steps; rebuilds, undone launches and
the fraction of steps computed twice (redone) are counted. Trajectories are identical either way
(tests/test_run.py); only the cost differs.
"""

from __future__ import annotations

import argparse
import datetime
import time

import warp as wp

from common import ROOT, start


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steady", required=True)
    p.add_argument("--scene", default="paper_fig4_accel")
    p.add_argument("--youngs-modulus", type=float, default=None)
    p.add_argument("--steps", type=int, default=6000)
    p.add_argument("--device", default="cpu")
    a = p.parse_args(argv)
    dev, card = start(a.device)
    from warpgran import chute
    from warpgran import scene as sc

    scene = sc.load(ROOT / "warpgran" / "scenes" / f"{a.scene}.toml")
    if a.youngs_modulus is not None:
        scene = scene.replace(material={"youngs_modulus": a.youngs_modulus})
    z = chute.load_prepared(a.steady)
    rows = []
    for shear, backoff in ((True, True), (True, False), (False, True)):
        sim = chute.from_prepared(a.steady, scene, device=a.device, velocity=z["velocity"])
        sim.solver.shear_reference = shear
        sim.solver.backoff = backoff
        sim.run(200, output_every=200)
        r0, u0, s0 = sim.solver.rebuilds, sim.solver.redone_launches, sim.solver.redone_steps
        wp.synchronize_device(dev)
        t0 = time.perf_counter()
        sim.run(a.steps, output_every=a.steps)
        wp.synchronize_device(dev)
        t = time.perf_counter() - t0
        rows.append((shear, backoff, a.steps / max(1, sim.solver.rebuilds - r0), sim.solver.redone_launches - u0,
                     (sim.solver.redone_steps - s0) / a.steps, t / a.steps * 1e6, chute.mean_velocity(sim), sim.model.n))
    print(f"\n{card}, {datetime.date.today().isoformat()}, warp {wp.__version__}; {a.scene}, {rows[0][7]} grains, "
          f"E = {scene.material.youngs_modulus:g} Pa, {a.steps} steps")
    print(f"{'criterion':>22} {'backoff':>7} {'steps/rebuild':>13} {'undone':>6} {'redone':>7} {'us/step':>9} "
          f"{'vbar [m/s]':>10}")
    for shear, backoff, spr, und, red, us, vb in (r[:7] for r in rows):
        name = "relative to mean flow" if shear else "classic"
        print(f"{name:>22} {str(backoff):>7} {spr:>13.1f} {und:>6} {red:>7.1%} {us:>9.1f} {vb:>10.2f}")


if __name__ == "__main__":
    main()
