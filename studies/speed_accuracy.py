"""Speed against accuracy: what each knob costs and buys (a study, not a test).

    python studies/speed_accuracy.py [--device cpu] [--json out.json]

Knobs, each varied alone around the paper's defaults:
* time.dt_factor (dt in units of d sqrt(rho/E)): error of a head-on Hertz impact (max overlap and contact
  duration against Hertz theory, restitution of the paper's damping at 1 m/s against the finest dt), and the
  steps one simulated second costs;
* material.youngs_modulus (softened grains): overlap of a settled 12 d layer (max xi/d) and steps per simulated
  second at the paper's dt_factor;
* neighbors.skin: neighbour rebuilds and grain-steps/s on the demo flow;
* scene.precision: velocity gained in free flight down a 17 deg slope at the paper's dt against g sin(theta) t, at
  1 and 9 m/s (the rounding bias of float32 velocities), and grain-steps/s on the demo flow. Settling to rest in
  each precision: benchmarks/precision_settle.py.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import warp as wp

ROOT = Path(__file__).resolve().parents[1]


def dt_rows(device):
    from warpgran import contact as ct
    from warpgran import verify

    mat = dict(youngs_modulus=1.31e10, poisson_ratio=0.235, density=2500.0)
    R, v = 0.05, 1.0
    m = 4 / 3 * math.pi * R**3 * mat["density"]
    estar = ct.effective_modulus(mat["youngs_modulus"], mat["poisson_ratio"])
    ref = ct.hertz_impact(m_eff=m / 2, r_eff=R / 2, e_eff=estar, v=v)
    unit = 2 * R * math.sqrt(mat["density"] / mat["youngs_modulus"])
    rows, e_ref = [], None
    for f in (0.0125, 0.05, 0.1, 0.2, 0.4):
        dt = f * unit
        steps = int(2.5 * ref["duration"] / dt) + 10
        out = {}
        for damping in (0.0, 0.8):
            scene = verify.impact_scene(mat, radius=R, dt=dt, damping=damping)
            res = verify.run_pair(scene, position=[[0, 0, 0], [2 * R + 1e-9, 0, 0]], radius=[R, R],
                                  velocity=[[v / 2, 0, 0], [-v / 2, 0, 0]], steps=steps, device=device)
            vel = res["state"].velocity.numpy()
            out[damping] = (res, float((vel[1, 0] - vel[0, 0]) / v))
        res0 = out[0.0][0]
        e = out[0.8][1]
        e_ref = e if e_ref is None else e_ref
        rows.append({"dt_factor": f, "dt_s": dt, "steps_per_contact": ref["duration"] / dt,
                     "max_overlap_err": abs(res0["overlap"].max() / ref["max_overlap"] - 1),
                     "duration_err": abs(np.count_nonzero(res0["overlap"] > 0) * dt / ref["duration"] - 1),
                     "restitution_paper_damping": e, "restitution_err_vs_finest": abs(e / e_ref - 1),
                     "steps_per_simulated_s": 1.0 / dt})
    return rows


def stiffness_rows(device):
    from warpgran import scene as sc
    from warpgran.simulation import Simulation
    from warpgran.verify import max_overlap

    rows = []
    for E in (1e7, 1e8, 1e9):
        s = sc.from_dict({"scene": {"seed": 2}, "material": {"youngs_modulus": E}, "box": {"length": 24.0},
                          "packing": {"height": 12.0, "loose_spacing": 1.2}, "time": {"check_every": 1000}})
        sim = Simulation(s, device=device, keep_last_good=False)
        steps = int(1.5 / s.dt)  # 1.5 s of settling
        t0 = time.perf_counter()
        sim.run(steps, output_every=steps)
        wall = time.perf_counter() - t0
        md = sim.model
        xi_max = max_overlap(md, sim.numpy()["position"])
        m = md.mass_np[~md.fixed_np].sum()
        rows.append({"youngs_modulus": E, "dt_s": s.dt, "steps_per_simulated_s": 1 / s.dt,
                     "max_overlap_over_d": xi_max / s.diameter,
                     "expected_scale_(rho g h/E)^(2/3)": (2500 * 9.81 * 1.2 / E) ** (2 / 3),
                     "ke_over_mgd_after_1.5s": sim.kinetic_energy() / (m * 9.81 * s.diameter),
                     "wall_s_per_simulated_s": wall / 1.5})
    return rows


def skin_rows(device):
    from warpgran import scene as sc
    from warpgran.simulation import Simulation

    rows = []
    for skin in (0.05, 0.1, 0.2, 0.4):
        s = sc.load(ROOT / "warpgran" / "scenes" / "demo.toml").replace(neighbors={"skin": skin},
                                                                          time={"check_every": 1000})
        sim = Simulation(s, device=device, keep_last_good=False)
        sim.run(1000, output_every=1000)
        r0 = int(sim.solver.rebuild_count.numpy()[0])
        t0 = time.perf_counter()
        sim.run(5000, output_every=5000)
        wall = time.perf_counter() - t0
        rows.append({"skin_d": skin, "rebuilds_per_1000_steps": (int(sim.solver.rebuild_count.numpy()[0]) - r0) / 5,
                     "redone_launches": sim.solver.redone_launches, "rebuilds": sim.solver.rebuilds, "mean_neighbors": float(sim.state.nbr_count.numpy().mean()),
                     "grain_steps_per_s": sim.model.n * 5000 / wall})
    return rows


def precision_rows(device):
    from warpgran import scene as sc
    from warpgran import verify
    from warpgran.simulation import Simulation

    rows = []
    for prec in ("float32", "mixed", "float64"):
        row = {"precision": prec}
        for v0 in (1.0, 9.0):
            gain, exact = verify.free_flight(prec, v0=v0, device=device)
            row[f"free_flight_error_at_{v0:g}_m_s"] = gain / exact - 1.0
        s = sc.load(ROOT / "warpgran" / "scenes" / "demo.toml").replace(scene={"precision": prec},
                                                                          time={"check_every": 1000})
        sim = Simulation(s, device=device, keep_last_good=False)
        sim.run(1000, output_every=1000)
        t0 = time.perf_counter()
        sim.run(5000, output_every=5000)
        row["grain_steps_per_s"] = sim.model.n * 5000 / (time.perf_counter() - t0)
        rows.append(row)
    return rows


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--device", default="cpu")
    p.add_argument("--json")
    a = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING
    out = {"dt_factor": dt_rows(a.device), "youngs_modulus": stiffness_rows(a.device), "skin": skin_rows(a.device),
           "precision": precision_rows(a.device)}
    for name, rows in out.items():
        print(f"\n{name}")
        keys = list(rows[0])
        print(" | ".join(keys))
        for r in rows:
            print(" | ".join(f"{r[k]:.3g}" if isinstance(r[k], float) else str(r[k]) for k in keys))
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
