"""Throughput benchmark (not a test): grain-steps per second of settled beds, 2D and 3D.

    python benchmarks/bench.py --device cuda:0 --sizes 10000,100000,1000000 --json out.json

Each bed is a polydisperse layer (paper's size distribution, Hertz-Mindlin with
history, friction 0.5, paper damping) on a glued base, settled under gravity and a drag with
softened grains (E = 1e8 Pa: the contact network, and so the work per step, is that
of a settled bed; the stiffness only sets dt) before timing. Timing: ``Solver.step`` of
``--chunk`` steps, called ``--repeat`` times after three warm-up calls (graph captures), synchronised
at both ends. Also prints the bytes a step must move at least (state read/written once,
the neighbour list and history read once) against the copy bandwidth.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import platform
import time

import numpy as np
import warp as wp


def bed_scene(*, dim: int, n_target: int, precision: str = "mixed", **over):
    from warpgran import scene as sc

    # a bed of aspect ~ length : height = 64 : 1 (2D: 124 d high at 1M grains, soft grains bear its weight) or a square slab 1 : 1 : 0.25 (3D)
    frac = 0.8 if dim == 2 else 0.6
    if dim == 2:
        h = math.sqrt(n_target / frac * math.pi / 4 / 64.0)
        L, W = 64.0 * h, 8.0
    else:
        h = (n_target / frac * math.pi / 6 / 16.0) ** (1 / 3)
        L, W = 4.0 * h, 4.0 * h
    data = {"scene": {"dim": dim, "precision": precision, "seed": 1},
            "material": {"youngs_modulus": 1e8}, "box": {"length": round(L), "width": round(W)},
            "packing": {"count": n_target, "loose_spacing": 1.2}, "time": {"check_every": 1000}}
    for sec, kv in over.items():
        data.setdefault(sec, {}).update(kv)
    return sc.from_dict(data)


def settle(sim, steps: int) -> float:
    """Sediment under a drag of rate 0.3 sqrt(g/d) (chute.apply_drag every 500 steps); KE / (M g d) after."""
    from warpgran import chute

    factor = math.exp(-0.3 * math.sqrt(sim.scene.gravity.g / sim.scene.diameter) * 500 * sim.model.dt)
    for _ in range(max(1, steps // 500)):
        sim.run(500, output_every=500)
        chute.apply_drag(sim, factor)
    md = sim.model
    m = float(md.mass_np[~md.fixed_np].sum())
    return sim.kinetic_energy() / (m * sim.scene.gravity.g * sim.scene.diameter)


def time_steps(sim, chunk: int, repeat: int) -> float:
    """Seconds per step: `repeat` launches of a `chunk`-step graph after one warm-up launch."""
    sol, st, ct = sim.solver, sim.state, sim.control
    for _ in range(3):  # until the segment length has settled and its graphs are captured
        sol.step(st, ct, chunk)
    wp.synchronize_device(sim.model.device)
    t0 = time.perf_counter()
    for _ in range(repeat):
        sol.step(st, ct, chunk)
    wp.synchronize_device(sim.model.device)
    dt = (time.perf_counter() - t0) / (chunk * repeat)
    sol.check(st)
    return dt


def min_bytes_per_grain(sim) -> float:
    """Lower bound of the bytes one step moves per grain: read x, v, f, w, tau, 1/m, 1/I, r once, write x, v_h,
    w_h, f, v, w, tau once, read the grain's neighbour list (index + history) once and write the history."""
    md = sim.model
    fb = 8 if md.features.precision == "float64" else 4
    d = md.dim
    a = 1 if d == 2 else 3
    per = fb * (d * 3 + a * 2 + 3) + fb * (d * 3 + a * 3)
    nb = float(sim.state.nbr_count.numpy().mean())
    per += nb * (4 + 2 * fb * (1 if d == 2 else 3))
    if md.features.precision == "mixed":  # low parts of positions: read + write once, read per neighbour
        per += 2 * fb * d + nb * fb * d
        per += 4 * 3 * d  # velocities are float64 in mixed: v read, v_h and v written at 8 B, not 4
    return per


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--sizes", default="2000,10000")
    p.add_argument("--dims", default="2,3")
    p.add_argument("--precision", default="mixed", help="comma-separated: float32, mixed, float64")
    p.add_argument("--settle", type=int, default=4000, help="settling steps before timing")
    p.add_argument("--chunk", type=int, default=100)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--schemes", default="", help="comma-separated Solver.scheme values timed on each bed (default: "
                                                 "the solver's choice)")
    p.add_argument("--copy-bandwidth", type=float, default=0.0, help="measured copy bandwidth [B/s] (0: measure)")
    p.add_argument("--json")
    a = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING  # no init banner or module-load lines on stdout
    wp.init()
    from warpgran.simulation import Simulation

    dev = wp.get_device(a.device)
    card = dev.name if dev.is_cuda else platform.processor() or platform.machine()
    bw = a.copy_bandwidth or measure_copy_bandwidth(a.device)
    rows = []
    for dim in [int(x) for x in a.dims.split(",")]:
        for n in [int(x) for x in a.sizes.split(",")]:
            for prec in a.precision.split(","):
                scene = bed_scene(dim=dim, n_target=n, precision=prec)
                t0 = time.perf_counter()
                sim = Simulation(scene, device=a.device, keep_last_good=False)
                ke = settle(sim, a.settle)
                t_settle = time.perf_counter() - t0
                for scheme in a.schemes.split(",") if a.schemes else [None]:
                    sim.solver.scheme = scheme or None
                    sec = time_steps(sim, a.chunk, a.repeat)
                    nb = min_bytes_per_grain(sim)
                    row = {"N": sim.model.n, "dim": dim, "precision": prec,
                           "features": "hertz_mindlin+history+rotation", "scheme": sim.solver.scheme,
                           "grain_steps_per_s": sim.model.n / sec, "us_per_step": sec * 1e6,
                           "bytes_per_s_min": nb * sim.model.n / sec, "copy_bandwidth": bw, "ke_over_mgd": ke,
                           "settle_s": t_settle, "mean_neighbors": float(sim.state.nbr_count.numpy().mean()),
                           "device": card}
                    rows.append(row)
                    print(json.dumps(row), flush=True)
    date = datetime.date.today().isoformat()
    print(f"\n{card}, {date}, warp {wp.__version__}")
    print(f"{'N':>9} {'dim':>3} {'prec':>7} {'scheme':>11} {'grain-steps/s':>14} {'us/step':>9} {'>=B/s':>9} {'of copy':>7} {'KE/Mgd':>8}")
    for r in rows:
        print(f"{r['N']:>9} {r['dim']:>3} {r['precision']:>7} {r['scheme']:>11} {r['grain_steps_per_s']:>14.3e} {r['us_per_step']:>9.2f} "
              f"{r['bytes_per_s_min']:>9.2e} {r['bytes_per_s_min'] / bw:>7.1%} {r['ke_over_mgd']:>8.1e}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"device": card, "date": date, "rows": rows}, fh, indent=1)


def measure_copy_bandwidth(device: str) -> float:
    n = 1 << 26 if wp.get_device(device).is_cuda else 1 << 22
    src = wp.zeros(n, dtype=wp.float32, device=device)
    dst = wp.zeros_like(src)
    wp.copy(dst, src)
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for _ in range(10):
        wp.copy(dst, src)
    wp.synchronize_device(device)
    return 2 * 4 * n * 10 / (time.perf_counter() - t0)


if __name__ == "__main__":
    main()
_ = np
