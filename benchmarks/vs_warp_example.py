"""warpgran against Warp's own DEM example on the same card, in the same process (not a test).

    python benchmarks/vs_warp_example.py --sizes 32x64x32,72x128x64 --device cuda:0

Warp's example (`warp/examples/core/example_dem.py`, copied to benchmarks/peers/warp_example_dem.py, Apache-2.0):
3D spheres of one radius 0.1 m, linear spring k = 8000 N/m with approach-only damping and Coulomb-capped
viscous friction, no contact history, no rotation, hash grid rebuilt once per 64 substeps of 1/3840 s, queries of
radius 5 r. warpgran runs the same work through its scene features: dim 3, `contact.law = "linear"`
(k_n = 8000 N/m, c_n = 2 N s/m), `contact.tangential = "viscous"` (c_t = 1 N s/m, mu = 0.5), rotation off, one
radius, the same mass (1/64 kg) and dt, N grains settling on a glued base in a periodic box, Verlet lists with a
skin. Both are timed over whole graph launches with a device synchronisation at both ends.
"""

from __future__ import annotations

import argparse
import datetime
import importlib.util
import json
import math
import sys
import time
import types
from pathlib import Path

import numpy as np
import warp as wp

HERE = Path(__file__).resolve().parent


def load_example():
    if "warp.render" not in sys.modules:
        try:
            import warp.render  # noqa: F401
        except Exception:
            sys.modules["warp.render"] = types.ModuleType("warp.render")
    spec = importlib.util.spec_from_file_location("warp_example_dem", HERE / "peers" / "warp_example_dem.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def time_example(dims, device, frames):
    ex = load_example()
    with wp.ScopedDevice(device):
        e = ex.Example.__new__(ex.Example)
        e.frame_dt, e.sim_substeps = 1.0 / 60, 64
        e.sim_dt, e.sim_time = e.frame_dt / e.sim_substeps, 0.0
        e.point_radius, e.k_contact, e.k_damp, e.k_friction, e.k_mu, e.inv_mass = 0.1, 8000.0, 2.0, 1.0, 1e5, 64.0
        e.grid = wp.HashGrid(128, 128, 128)
        e.grid_cell_size = e.point_radius * 5.0
        pts = e.particle_grid(*dims, (0.0, 0.5, 0.0), e.point_radius, 0.1)
        e.x = wp.array(pts, dtype=wp.vec3)
        e.v = wp.array(np.ones([len(e.x), 3]) * np.array([0.0, 0.0, 15.0]), dtype=wp.vec3)
        e.f = wp.zeros_like(e.v)
        e.renderer = None
        e.use_graph_capture = wp.get_device(device).is_cuda
        if e.use_graph_capture:
            with wp.ScopedCapture() as cap:
                e.simulate()
            e.graph = cap.graph

        def frame():
            e.grid.build(e.x, e.grid_cell_size)
            if e.use_graph_capture:
                wp.capture_launch(e.graph)
            else:
                e.simulate()

        for _ in range(3):
            frame()
        wp.synchronize_device(device)
        t0 = time.perf_counter()
        for _ in range(frames):
            frame()
        wp.synchronize_device(device)
        sec = time.perf_counter() - t0
    n = len(pts)
    return {"code": "warp example_dem", "N": n, "grain_steps_per_s": n * 64 * frames / sec}


def time_warpgran(n, device, steps, settle):
    from warpgran import scene as sc
    from warpgran.simulation import Simulation

    r, m = 0.1, 1.0 / 64.0
    rho = m / (4.0 / 3.0 * math.pi * r**3)
    # a square periodic slab, about 16 grains deep at 0.55 solid fraction
    area = n * (4.0 / 3.0 * math.pi * r**3) / 0.55 / (16 * 2 * r)
    L = math.sqrt(area) / (2 * r)
    scene = sc.from_dict({
        "scene": {"dim": 3, "seed": 1}, "grains": {"diameter": 2 * r, "size_sigma": 0.0, "density": rho},
        "contact": {"law": "linear", "tangential": "viscous", "rotation": False, "linear_stiffness": 8000.0,
                    "linear_damping": 2.0, "viscous_friction": 1.0},
        "box": {"length": round(L), "width": round(L)}, "base": {"spacing": 1.0},
        "packing": {"count": n, "loose_spacing": 1.05}, "time": {"dt": 1.0 / 3840, "check_every": 1000},
        "gravity": {"g": 9.8}, "neighbors": {"skin": 0.3, "max_neighbors": 32},
    })
    sim = Simulation(scene, device=device, keep_last_good=False)
    sim.run(settle, output_every=settle)
    sol = sim.solver
    sol.step(sim.state, sim.control, 1000)
    wp.synchronize_device(device)
    t0 = time.perf_counter()
    for _ in range(steps // 1000):
        sol.step(sim.state, sim.control, 1000)
    wp.synchronize_device(device)
    sec = time.perf_counter() - t0
    sol.check(sim.state)
    return {"code": "warpgran", "N": sim.model.n, "grain_steps_per_s": sim.model.n * (steps // 1000) * 1000 / sec,
            "rebuilds": int(sol.rebuild_count.numpy()[0])}


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--sizes", default="32x64x32")
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--settle", type=int, default=3000)
    p.add_argument("--json")
    a = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING  # no init banner or module-load lines on stdout
    wp.init()
    dev = wp.get_device(a.device)
    rows = []
    for s in a.sizes.split(","):
        dims = tuple(int(x) for x in s.split("x"))
        ex = time_example(dims, a.device, a.frames)
        wg = time_warpgran(ex["N"], a.device, a.steps, a.settle)
        rows += [ex, wg]
        print(json.dumps([ex, wg]), flush=True)
    print(f"\n{dev.name}, {datetime.date.today().isoformat()}, warp {wp.__version__}")
    print(f"{'code':<18} {'N':>8} {'grain-steps/s':>14} {'ratio':>6}")
    for i in range(0, len(rows), 2):
        ex, wg = rows[i], rows[i + 1]
        print(f"{ex['code']:<18} {ex['N']:>8} {ex['grain_steps_per_s']:>14.3e}")
        print(f"{wg['code']:<18} {wg['N']:>8} {wg['grain_steps_per_s']:>14.3e} "
              f"{wg['grain_steps_per_s'] / ex['grain_steps_per_s']:>6.2f}")
    if a.json:
        Path(a.json).write_text(json.dumps({"device": dev.name, "date": datetime.date.today().isoformat(),
                                            "warp": wp.__version__, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
