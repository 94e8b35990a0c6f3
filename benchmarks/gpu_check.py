"""Same scene, CPU and CUDA: do the first steps agree to float32 precision?

    python benchmarks/gpu_check.py --steps 400

Runs the demo scene (2D) and a 3D variant on "cpu" and "cuda:0" in float32 and
float64 and prints max |x_cpu - x_cuda| / d after the given steps, next to the
float32-vs-float64 difference on the CPU (the scale of float32 rounding).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import warp as wp


def positions(scene, device, steps):
    from warpgran.simulation import Simulation

    sim = Simulation(scene, device=device, keep_last_good=False)
    sim.run(steps, output_every=steps)
    return sim.numpy()["position"].astype(np.float64), sim.solver.rebuild_count.numpy()[0]


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--json")
    p.add_argument("--devices", default="cpu,cuda:0", help="run on these; the GPU machine has no CPU compiler")
    p.add_argument("--save", help="npz of the final positions per (scene, precision, device)")
    p.add_argument("--compare", help="npz written by --save on another machine, compared with this run")
    a = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING  # no init banner or module-load lines on stdout
    from warpgran import scene as sc

    demo = sc.load(Path(__file__).resolve().parents[1] / "warpgran" / "scenes" / "demo.toml")
    scenes = {"2D demo": demo,
              "3D slab": demo.replace(scene={"dim": 3}, box={"length": 16.0, "width": 8.0}, packing={"height": 6.0})}
    rows = []
    saved = {}
    other = dict(np.load(a.compare)) if a.compare else {}
    devices = a.devices.split(",")
    for name, s in scenes.items():
        res = {}
        for prec in ("float32", "float64"):
            sp = s.replace(scene={"precision": prec})
            for dev in devices:
                res[prec, dev] = positions(sp, dev, a.steps)
                saved[f"{name}|{prec}|{dev}"] = res[prec, dev][0]
            for key, val in other.items():
                n2, p2, d2 = key.split("|")
                if n2 == name and p2 == prec:
                    res[prec, d2] = (val, -1)
        if not all(k in res for k in [("float32", "cpu"), ("float32", "cuda:0"), ("float64", "cpu"),
                                      ("float64", "cuda:0")]):
            continue
        d = s.diameter
        row = {"scene": name, "steps": a.steps,
               "cpu_vs_cuda_f32": float(np.abs(res["float32", "cpu"][0] - res["float32", "cuda:0"][0]).max() / d),
               "cpu_vs_cuda_f64": float(np.abs(res["float64", "cpu"][0] - res["float64", "cuda:0"][0]).max() / d),
               "f32_vs_f64_cpu": float(np.abs(res["float32", "cpu"][0] - res["float64", "cpu"][0]).max() / d),
               "rebuilds_cpu_cuda": [int(res["float32", "cpu"][1]), int(res["float32", "cuda:0"][1])]}
        rows.append(row)
        print(json.dumps(row), flush=True)
    if a.save:
        np.savez(a.save, **saved)
    print(f"\n{'scene':<10} {'steps':>6} {'cpu-cuda f32':>13} {'cpu-cuda f64':>13} {'f32-f64 cpu':>12}  (max |dx|/d)")
    for r in rows:
        print(f"{r['scene']:<10} {r['steps']:>6} {r['cpu_vs_cuda_f32']:>13.2e} {r['cpu_vs_cuda_f64']:>13.2e} "
              f"{r['f32_vs_f64_cpu']:>12.2e}")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
