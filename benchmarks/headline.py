"""The paper's headline run, timed (issue 5, target 4; not a test): the h = 96 d layer of
``scenes/paper_fig4_accel.toml`` (d = 0.1 m, 96 d periodic length, float64 unless ``--precision``) at the paper's stiffness
(E = 1.31e10 Pa, dt = 0.1 d sqrt(rho/E) = 4.37e-6 s) accelerating from rest on a 17 deg slope for 160 s
(3.66e7 steps).

    python benchmarks/headline.py --device cuda:0 [--prepared FILE.npz] [--duration 160] --json out.json

The layer is sedimented at E = 1e8 Pa (``chute.prepare``; or ``--prepared``, the file the latency benchmarks
write), re-equilibrated at the paper's stiffness with vertical gravity under a drag (``--rest`` s), then tilted.
Timed: the tilted run only, wall clock, synchronised at both ends, with the depth-averaged velocity read every
``--every`` s of simulated time (one small reduction and read-back each). Printed: the wall time, us/step, the
solver's kernel scheme, rebuild statistics, and v(t), with the steady velocity and the time to reach 1 - 1/e of it
(compare T1 ~ 33 s in the paper, Fig. 4a).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import time
import warnings

import numpy as np
import warp as wp

from common import paper_layer, paper_scene, start


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--prepared", help="a chute.prepare npz of paper_fig4_accel at E = 1e8 Pa (default: prepare one)")
    p.add_argument("--duration", type=float, default=160.0, help="simulated time on the slope [s]")
    p.add_argument("--every", type=float, default=1.0, help="[s] between velocity samples")
    p.add_argument("--rest", type=float, default=0.5, help="[s] at rest at the paper's stiffness before the tilt")
    p.add_argument("--theta", type=float, default=17.0)
    p.add_argument("--scheme", help="Solver.scheme (default: the solver's choice)")
    p.add_argument("--cell-list", type=int, choices=(0, 1), help="Solver.cell_list (default: the solver's choice)")
    p.add_argument("--shear", type=int, choices=(0, 1), default=1, help="Solver.shear_reference")
    p.add_argument("--precision", choices=("float64", "mixed", "float32"),
                   help="scene.precision (default: the scene file's, float64)")
    p.add_argument("--json")
    a = p.parse_args(argv)
    dev, card = start(a.device)
    from warpgran import chute

    scene = paper_scene(time={"check_every": 100000}, **({"scene": {"precision": a.precision}} if a.precision else {}))
    precision = scene.scene.precision
    t0 = time.perf_counter()
    path = paper_layer(a.device, a.prepared)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the stiffness differs from the prepared file's: re-equilibrated below
        sim = chute.from_prepared(path, chute.rest_scene(scene), device=a.device)
    g, d = scene.gravity.g, scene.diameter
    c = math.sqrt(g / d)
    chunk = 2000
    factor = math.exp(-c * chunk * sim.model.dt)
    for _ in range(max(1, round(a.rest / (chunk * sim.model.dt)))):
        sim.run(chunk, output_every=chunk)
        chute.apply_drag(sim, factor)
    sim.state.velocity.zero_()
    sim.state.angular_velocity.zero_()
    prep_s = time.perf_counter() - t0
    print(f"prepared and re-equilibrated in {prep_s:.1f} s; {sim.model.n} grains, dt = {sim.model.dt:.4g} s, "
          f"scheme {sim.solver.scheme}", flush=True)

    sim.set_slope(a.theta)
    sol = sim.solver
    if a.scheme:
        sol.scheme = a.scheme
    if a.cell_list is not None:
        sol.cell_list = bool(a.cell_list)
    sol.shear_reference = bool(a.shear)
    every = max(1, round(a.every / sim.model.dt))
    total = round(a.duration / sim.model.dt)
    times, vbar = [0.0], [chute.mean_velocity(sim)]
    r0, u0, step0 = sol.rebuilds, sol.redone_launches, sim.step_count
    wp.synchronize_device(sim.model.device)
    t1 = time.perf_counter()
    done = 0
    while done < total:
        n = min(every, total - done)
        sim.run(n, output_every=n)
        done += n
        times.append(done * sim.model.dt)
        vbar.append(chute.mean_velocity(sim))
        if len(times) % 10 == 1:
            el = time.perf_counter() - t1
            print(f"t = {times[-1]:7.2f} s  v = {vbar[-1]:7.3f} m/s  wall {el:7.1f} s  "
                  f"({el / done * 1e6:.2f} us/step)", flush=True)
    wp.synchronize_device(sim.model.device)
    wall = time.perf_counter() - t1
    sol.check(sim.state)
    steps = sim.step_count - step0
    times, vbar = np.array(times), np.array(vbar)
    v_end = float(np.mean(vbar[times >= times[-1] - 0.2 * a.duration]))
    reach = np.nonzero(vbar >= (1.0 - math.exp(-1.0)) * v_end)[0]
    t_e = float(times[reach[0]]) if len(reach) else float("nan")
    date = datetime.date.today().isoformat()
    row = {"device": card, "date": date, "warp": wp.__version__, "grains": sim.model.n, "dt": sim.model.dt,
           "precision": precision, "steps": steps, "wall_s": wall, "us_per_step": wall / steps * 1e6, "scheme": sol.scheme,
           "shear_reference": sol.shear_reference, "cell_list": sol.cell_list, "steps_per_rebuild": steps / max(1, sol.rebuilds - r0),
           "undone": sol.redone_launches - u0, "v_final": v_end, "t_1_minus_1_over_e": t_e,
           "times": times.tolist(), "mean_velocity": vbar.tolist(), "prepare_s": prep_s}
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(row, fh, indent=1)
    print(f"\n{card}, {date}, warp {wp.__version__}: headline run, {sim.model.n} grains, {precision}, E = "
          f"{scene.material.youngs_modulus:.3g} Pa, theta = {a.theta} deg")
    print(f"cell list {sol.cell_list}, shear-referenced rebuild test {sol.shear_reference}")
    print(f"{'steps':>10} {'wall [s]':>9} {'us/step':>8} {'scheme':>11} {'steps/rebuild':>13} {'undone':>6} "
          f"{'v_end [m/s]':>11} {'t(1-1/e) [s]':>12}")
    print(f"{steps:>10} {wall:>9.1f} {row['us_per_step']:>8.2f} {sol.scheme:>11} {row['steps_per_rebuild']:>13.1f} "
          f"{row['undone']:>6} {v_end:>11.3f} {t_e:>12.2f}")


if __name__ == "__main__":
    main()
