"""Latency benchmark (not a test): microseconds per step of the paper's 96 d x 96 d layer (~9.3k grains),
at rest and flowing, for several stiffnesses and precisions.

    python benchmarks/flow_latency.py --device cuda:0 --json out.json

The layer (scenes/paper_fig4_accel.toml: h = 96 d, d = 0.1 m, 96 d periodic length, glued rough base)
is sedimented once at E = 1e8 Pa (``chute.prepare``, or ``--prepared`` FILE). Each variant (E, precision) then
starts from those grains twice: at rest on a flat base, and flowing down 17 deg with the Bagnold
velocity profile v(depth) = v_s (1 - (depth/h)^1.5) imposed (``--surface-velocity``, ~ the paper's
steady surface velocity), the regime of the paper's headline run where grains cross the Verlet skin
every few steps. Timing: ``Solver.step`` of ``--steps`` steps after a warm-up and one untimed call of
as many steps (graph captures), synchronised at both
ends; neighbour rebuilds and undone launches are counted.
"""

from __future__ import annotations

import argparse
import hashlib
import datetime
import json
import time

import numpy as np
import warp as wp

from common import paper_layer, paper_scene, start


def timed(sim, steps: int, warm: int) -> dict:
    sol = sim.solver
    sim.run(warm, output_every=warm)
    sol.step(sim.state, sim.control, steps)  # captures the graphs the timed call uses
    r0, u0 = sol.rebuilds, sol.redone_launches
    wp.synchronize_device(sim.model.device)
    t0 = time.perf_counter()
    sol.step(sim.state, sim.control, steps)
    wp.synchronize_device(sim.model.device)
    sec = (time.perf_counter() - t0) / steps
    sol.check(sim.state)
    return {"us_per_step": sec * 1e6, "grain_steps_per_s": sim.model.n / sec,
            "steps_per_rebuild": steps / max(1, sol.rebuilds - r0), "undone": sol.redone_launches - u0,
            "segment": sol.segment}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--prepared", help="a chute.prepare npz of the scene at E = 1e8 Pa (default: prepare it here)")
    p.add_argument("--steps", type=int, default=20000, help="timed steps per variant")
    p.add_argument("--warm", type=int, default=2000)
    p.add_argument("--youngs-modulus", default="1e8,1.31e10", help="comma-separated [Pa]")
    p.add_argument("--precision", default="mixed,float64")
    p.add_argument("--schemes", default="per_contact,fused,two_pass", help="comma-separated Solver.scheme values")
    p.add_argument("--shear", default="1,0", help="comma-separated: 1 rebuild test relative to the mean flow "
                                                  "(Solver.shear_reference), 0 the classic max displacement")
    p.add_argument("--cell-list", default="0,1", help="comma-separated: 1 Solver.cell_list, 0 Warp's HashGrid")
    p.add_argument("--surface-velocity", type=float, default=20.0, help="[m/s]")
    p.add_argument("--theta", type=float, default=17.0)
    p.add_argument("--json")
    a = p.parse_args(argv)
    dev, card = start(a.device)
    from warpgran import chute
    from warpgran.build import from_grains
    from warpgran.simulation import Simulation

    base = paper_scene()
    soft = base.replace(material={"youngs_modulus": 1e8}, scene={"precision": "mixed"}, time={"check_every": 1000})
    t0 = time.perf_counter()
    sim = chute.from_prepared(paper_layer(a.device, a.prepared), chute.rest_scene(soft), device=a.device)
    ke = chute.ke_ratio(sim)
    settle_s = time.perf_counter() - t0
    fr = sim.numpy()
    pos, rad, fixed = fr["position"], sim.model.radius_np, sim.model.fixed_np
    y = pos[:, 1]
    y_base, y_top = y[fixed].max(), (y + rad)[~fixed].max()
    h = y_top - y_base
    depth = np.clip(y_top - y, 0.0, h)
    flow_v = np.zeros_like(pos)
    flow_v[:, 0] = np.where(fixed, 0.0, a.surface_velocity * (1.0 - (depth / h) ** 1.5))
    print(json.dumps({"grains": sim.model.n, "prepare_s": settle_s,
                      "ke_over_mgd": ke}), flush=True)
    rows = []
    for E in [float(x) for x in a.youngs_modulus.split(",")]:
        for prec in a.precision.split(","):
            for regime, scheme, shear, cells in [(r, f, h, c) for r in ("rest", "flow") for f in a.schemes.split(",")
                                                 for h in a.shear.split(",") for c in a.cell_list.split(",")]:
                scene = base.replace(material={"youngs_modulus": E}, scene={"precision": prec},
                                     gravity={"theta": 0.0 if regime == "rest" else a.theta},
                                     time={"check_every": 100000})
                model, state = from_grains(scene, position=pos, radius=rad, fixed=fixed,
                                           velocity=None if regime == "rest" else flow_v, device=a.device)
                s = Simulation(scene, model=model, state=state, keep_last_good=False)
                s.solver.scheme = scheme
                s.solver.shear_reference = shear == "1"
                s.solver.cell_list = cells == "1"
                try:
                    r = timed(s, a.steps, a.warm)
                except Exception as e:  # noqa: BLE001 - report the variant and go on with the others
                    print(f"variant {E:g} {prec} {regime} {scheme} shear={shear} cells={cells} failed: "
                          f"{type(e).__name__}: {e}", flush=True)
                    continue
                # every variant of one (E, precision, regime) runs the same steps from the same grains: the kernel
                # scheme, rebuild test and neighbour search change no bit (checked below, on this device)
                r["state_hash"] = hashlib.sha1(s.numpy()["position"].tobytes()
                                               + s.state.velocity.numpy().tobytes()).hexdigest()[:12]
                r.update(N=model.n, E=E, dt=model.dt, precision=prec, regime=regime, scheme=scheme,
                         shear_reference=s.solver.shear_reference,
                         cell_list=s.solver.cell_list, device=card)
                rows.append(r)
                print(json.dumps(r), flush=True)
    date = datetime.date.today().isoformat()
    print(f"\n{card}, {date}, warp {wp.__version__}; paper layer h = 96 d, {rows[0]['N']} grains")
    print(f"{'E [Pa]':>9} {'prec':>7} {'regime':>6} {'scheme':>11} {'shear':>5} {'cells':>5} {'dt [s]':>9} {'us/step':>8} {'grain-steps/s':>14} "
          f"{'steps/rebuild':>13} {'undone':>6}")
    for r in rows:
        print(f"{r['E']:>9.3g} {r['precision']:>7} {r['regime']:>6} {r['scheme']:>11} {str(r['shear_reference']):>5} {str(r['cell_list']):>5} {r['dt']:>9.3g} {r['us_per_step']:>8.2f} "
              f"{r['grain_steps_per_s']:>14.3e} {r['steps_per_rebuild']:>13.1f} {r['undone']:>6}")
    groups = {}
    for r in rows:
        groups.setdefault((r["E"], r["precision"], r["regime"]), set()).add(r["state_hash"])
    for key, hashes in groups.items():
        print(f"bit-identical across the variants of E = {key[0]:.3g}, {key[1]}, {key[2]}: "
              f"{'yes' if len(hashes) == 1 else 'NO (' + str(len(hashes)) + ' different states)'}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"device": card, "date": date, "rows": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
