"""CPU, one core: warpgran against LAMMPS on the same settled 2D bed (not a test).

    python benchmarks/vs_lammps.py [--nrun 200000 --ntime 50000]

LAMMPS (Debian's `lammps`, `apt-get install lammps`) runs benchmarks/peers/in.settle2d.lmp: 544 polydisperse
disks (diameters uniform in 0.8-1.2 mm), Hertz (hertz/material E = 1e7 Pa, nu = 0.3) + Tsuji damping (e = 0.7) +
Mindlin tangential (mu = 0.5), dt = 5e-6 s, periodic in x, a flat frictional wall, settled for `nrun` steps and
timed over `ntime` more. warpgran runs the closest scene it has: the same grains (uniform sizes, disk mass
rho*d0*pi r^2, disk inertia), E, nu, mu, dt, textbook Mindlin k_t, its own Kuwabara-Kono damping (gamma chosen
for e ~ 0.7 at 0.1 m/s), and a glued-grain base instead of the flat wall (40 more, fixed grains).
Both are timed on the settled bed; warpgran's figure is the same single-threaded CPU kernels as everything else.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import re
import shutil
import subprocess
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def run_lammps(nrun: int, ntime: int) -> dict:
    lmp = shutil.which("lmp") or shutil.which("lmp_serial")
    if lmp is None:
        return {"error": "LAMMPS not installed (apt-get install lammps)"}
    r = subprocess.run([lmp, "-in", str(HERE / "peers" / "in.settle2d.lmp"), "-var", "nrun", str(nrun),
                        "-var", "ntime", str(ntime), "-log", "none"], capture_output=True, text=True,
                       cwd="/tmp", env={"OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})
    loops = re.findall(r"Loop time of ([\d.e+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", r.stdout)
    if not loops:
        return {"error": r.stdout[-2000:] + r.stderr[-2000:]}
    t, procs, steps, atoms = loops[-1]
    return {"seconds": float(t), "steps": int(steps), "grains": int(atoms), "procs": int(procs),
            "grain_steps_per_s": int(atoms) * int(steps) / float(t)}


def run_warpgran(nrun: int, ntime: int) -> dict:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no init banner or module-load lines on stdout
    from warpgran import scene as sc
    from warpgran.simulation import Simulation

    scene = sc.from_dict({
        "scene": {"dim": 2, "seed": 1, "precision": "float32"},
        "grains": {"diameter": 1e-3, "size_sigma": 100.0, "size_min": 0.8, "size_max": 1.2, "density": 2500.0,
                   "inertia": "disk"},
        "material": {"youngs_modulus": 1e7, "poisson_ratio": 0.3, "friction": 0.5, "damping": 0.35},
        "contact": {"tangential_stiffness": "mindlin"},
        "box": {"length": 40.0}, "base": {"spacing": 1.0},
        "packing": {"count": 544, "loose_spacing": 1.2},
        "time": {"dt": 5e-6, "check_every": 5000},
        "neighbors": {"skin": 0.2},
    })
    sim = Simulation(scene, keep_last_good=False)
    sim.run(nrun, output_every=nrun)
    sim.solver.step(sim.state, sim.control, 5000)  # capture the timed graph
    t0 = time.perf_counter()
    sim.run(ntime, output_every=ntime)
    t = time.perf_counter() - t0
    return {"seconds": t, "steps": ntime, "grains": sim.model.n, "mobile": sim.model.n - sim.model.n_fixed,
            "grain_steps_per_s": sim.model.n * ntime / t,
            "mobile_grain_steps_per_s": (sim.model.n - sim.model.n_fixed) * ntime / t,
            "rebuilds": int(sim.solver.rebuild_count.numpy()[0])}


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--nrun", type=int, default=200000)
    p.add_argument("--ntime", type=int, default=50000)
    p.add_argument("--json", help="write both results (and the CPU, date) here")
    a = p.parse_args(argv)
    lam = run_lammps(a.nrun, a.ntime)
    wg = run_warpgran(a.nrun, a.ntime)
    print(f"CPU: {platform.processor() or platform.machine()}, one core, {datetime.date.today().isoformat()}")
    print(f"{'code':<10} {'grains':>7} {'steps':>7} {'seconds':>8} {'grain-steps/s':>14}")
    for name, r in (("LAMMPS", lam), ("warpgran", wg)):
        if "error" in r:
            print(f"{name:<10} error: {r['error'][:300]}")
        else:
            print(f"{name:<10} {r['grains']:>7} {r['steps']:>7} {r['seconds']:>8.2f} {r['grain_steps_per_s']:>14.3e}")
    if "error" not in wg:
        print(f"warpgran mobile grains only: {wg['mobile_grain_steps_per_s']:.3e} grain-steps/s, "
              f"{wg['rebuilds']} neighbour rebuilds")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"device": platform.processor() or platform.machine(), "date": datetime.date.today().isoformat(),
                       "lammps": lam, "warpgran": wg}, fh, indent=1)


if __name__ == "__main__":
    main()
