"""Speed against accuracy: does a pile of stiff (paper quartz) grains settle in each precision? (not a test)

    python benchmarks/precision_settle.py [--device cpu] [--chunks 15]

A 2D layer, h = 10 d, 24 d long, d = 0.1 m, E = 1.31e10 Pa, dt = 0.1 d sqrt(rho/E), sediments from the loose
lattice; prints KE / (M g d) every 20000 steps and the wall time, for float32, mixed and float64.
In float32 a position of ~1 m carries ~1e-7 m of rounding per step, a few % of the overlaps (~7e-5 m), and the
pile keeps "breathing"; compensated positions (mixed: float32 forces, float64 velocities) remove that noise at
close to float32 cost.
"""

import argparse
import time

import warp as wp


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--device", default="cpu")
    p.add_argument("--chunks", type=int, default=15)
    a = p.parse_args(argv)
    wp.config.log_level = wp.LOG_WARNING  # no init banner or module-load lines on stdout
    from warpgran import scene as sc
    from warpgran.simulation import Simulation

    for prec in ("float32", "mixed", "float64"):
        s = sc.from_dict({"scene": {"precision": prec, "seed": 3}, "box": {"length": 24.0},
                          "packing": {"height": 10.0}, "time": {"check_every": 2000}})
        sim = Simulation(s, device=a.device, keep_last_good=False)
        m = sim.model.mass_np[~sim.model.fixed_np].sum()
        t0 = time.time()
        out = []
        for _ in range(a.chunks):
            sim.run(20000, output_every=20000)
            out.append(sim.kinetic_energy() / (m * 9.81 * 0.1))
        print(f"{prec:<8} {time.time() - t0:6.1f} s  KE/(Mgd): " + " ".join(f"{x:.1e}" for x in out), flush=True)


if __name__ == "__main__":
    main()
