"""Throughput benchmark (not a test): grain-steps per second of settled beds, 2D and 3D.

    python benchmarks/bench.py --device cuda:0 --sizes 10000,100000,1000000 --json out.json

Each bed is a polydisperse layer (paper's size distribution, Hertz-Mindlin with
history, friction 0.5, paper damping) on a glued base, settled under gravity and a drag with
softened grains (E = 1e8 Pa: the contact network, and so the work per step, is that
of a settled bed; the stiffness only sets dt) before timing. Timing: ``Solver.step`` of
``--chunk`` steps, called ``--repeat`` times after three warm-up calls (graph captures), synchronised
at both ends. Also prints the bytes a step must move at least (state read/written once,
the neighbour list and history read once) against the copy bandwidth, and the bytes it moves if no neighbour's
data were found in a cache (each listed neighbour's position, velocity, spin, radius and inverse mass read from
memory): the measured rate between the two says how much of the neighbour gather the caches absorb.

Spatial sorting (issue 19, ``warpgran.sorter``): ``--sort-every 0,500`` times each value on the same settled bed
(0: unsorted, the baseline), ``--sort-key`` the order, ``--shuffle`` builds the bed in a random grain order (the
memory order of a long-mixed flow; the lattice order of a fresh bed is already nearly spatial). A sorted timing
includes the sorter's two permutations per ``Solver.step`` call (use a long ``--chunk``); their own cost is
reported (``permute_us``: one permutation of every array, measured; ``permute_bytes_per_grain``: what it moves).
"""

from __future__ import annotations

import argparse
import datetime
import itertools
import json
import math
import platform
import time

import numpy as np
import warp as wp


def shuffled(sim, seed: int = 0):
    """The same bed with its grains in a random memory order (a new Simulation; velocities and lists rebuilt)."""
    from warpgran.model import make_model, make_state
    from warpgran.simulation import Simulation

    md = sim.model
    perm = np.random.default_rng(seed).permutation(md.n)
    h = sim.numpy()
    model = make_model(sim.scene, radius=md.radius_np[perm], fixed=md.fixed_np[perm], device=md.device)
    state = make_state(model, position=h["position"][perm], velocity=h["velocity"][perm],
                       angular_velocity=h["angular_velocity"][perm])
    return Simulation(sim.scene, device=md.device, model=model, state=state, keep_last_good=False)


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


def no_reuse_bytes_per_grain(sim) -> float:
    """``min_bytes_per_grain`` plus, per listed neighbour, the neighbour data the force gather reads (x, its low
    part with "mixed", v_half, w_half, radius, 1/m) as if none came from a cache: an upper bound of the traffic."""
    md = sim.model
    fb = 8 if md.features.precision == "float64" else 4
    vb = 4 if md.features.precision == "float32" else 8  # velocities are float64 in "mixed"
    d = md.dim
    a = 1 if d == 2 else 3
    per_nb = fb * d + vb * d + fb * a + 2 * fb
    if md.features.precision == "mixed":
        per_nb += fb * d
    nb = float(sim.state.nbr_count.numpy().mean())
    return min_bytes_per_grain(sim) + nb * per_nb


def permute_bytes_per_grain(sim) -> float:
    """Bytes one permutation of the sorter moves per grain: each per-grain array gathered into a buffer and
    copied back (4 passes of its size), the lists likewise (``warpgran.sorter.Sorter._permute``)."""
    srt = sim.solver.sorter
    st = sim.state
    arrays = [a for a, _ in srt.arrays(st, sim.control)] + [st.nbr_count, st.nbr_index, st.nbr_hist]
    return 4.0 * sum(a.capacity for a in arrays) / sim.model.n


def time_permutation(sim, repeat: int = 3) -> float:
    """Seconds of one permutation of every array (an enter + leave pair of the sorter, halved)."""
    srt, st, ct = sim.solver.sorter, sim.state, sim.control
    if srt.identity:
        return float("nan")
    wp.synchronize_device(sim.model.device)
    t0 = time.perf_counter()
    for _ in range(repeat):
        srt.enter(st, ct)
        srt.leave(st, ct)
    wp.synchronize_device(sim.model.device)
    return (time.perf_counter() - t0) / (2 * repeat)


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
    p.add_argument("--sort-every", default="0", help="comma-separated Solver.sort_every values timed on each bed "
                                                     "(steps between spatial sorts; 0: unsorted)")
    p.add_argument("--sort-key", default="morton", help="Solver.sort_key: morton or cell")
    p.add_argument("--shuffle", action="store_true", help="time the settled bed in a random grain order")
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
                if a.shuffle:
                    sim = shuffled(sim)
                schemes = a.schemes.split(",") if a.schemes else [None]
                for scheme, sort_every in itertools.product(schemes, [int(x) for x in a.sort_every.split(",")]):
                    sim.solver.scheme = scheme or None
                    sim.solver.sort_key = a.sort_key
                    sim.solver.sort_every = sort_every  # 0 drops the sorter: the grains in their own order
                    sec = time_steps(sim, a.chunk, a.repeat)
                    nb = min_bytes_per_grain(sim)
                    row = {"N": sim.model.n, "dim": dim, "precision": prec,
                           "features": "hertz_mindlin+history+rotation", "scheme": sim.solver.scheme,
                           "sort_every": sort_every, "sort_key": a.sort_key if sort_every else None,
                           "shuffled": bool(a.shuffle), "chunk": a.chunk,
                           "grain_steps_per_s": sim.model.n / sec, "us_per_step": sec * 1e6,
                           "bytes_per_grain_min": nb, "bytes_per_grain_no_reuse": no_reuse_bytes_per_grain(sim),
                           "bytes_per_s_min": nb * sim.model.n / sec,
                           "bytes_per_s_no_reuse": no_reuse_bytes_per_grain(sim) * sim.model.n / sec,
                           "copy_bandwidth": bw, "ke_over_mgd": ke,
                           "settle_s": t_settle, "mean_neighbors": float(sim.state.nbr_count.numpy().mean()),
                           "device": card}
                    if sort_every:
                        row.update(sorts=sim.solver.sorter.sorts, permute_us=time_permutation(sim) * 1e6,
                                   permute_bytes_per_grain=permute_bytes_per_grain(sim))
                    rows.append(row)
                    print(json.dumps(row), flush=True)
    date = datetime.date.today().isoformat()
    print(f"\n{card}, {date}, warp {wp.__version__}")
    print(f"{'N':>9} {'dim':>3} {'prec':>7} {'scheme':>11} {'sort':>5} {'grain-steps/s':>14} {'us/step':>9} {'>=B/s':>9} "
          f"{'of copy':>7} {'no-reuse':>8} {'perm us':>8} {'KE/Mgd':>8}")
    for r in rows:
        print(f"{r['N']:>9} {r['dim']:>3} {r['precision']:>7} {r['scheme']:>11} {r['sort_every']:>5} "
              f"{r['grain_steps_per_s']:>14.3e} {r['us_per_step']:>9.2f} {r['bytes_per_s_min']:>9.2e} "
              f"{r['bytes_per_s_min'] / bw:>7.1%} {r['bytes_per_s_no_reuse'] / bw:>8.1%} "
              f"{r.get('permute_us', float('nan')):>8.1f} {r['ke_over_mgd']:>8.1e}")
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
