"""How the solver's launches cost on the CPU: chute_small (407 grains, mixed precision) stepped as one long call
(4000 steps) and as 400 calls of 10 steps, with captured graphs of one segment per launch (``launch_steps=1``, the
CPU default since 2026-12-24), with graphs of up to 256 steps per launch (the GPU default), and without graphs.
Prints us/step per repeat (CPU timings on a shared machine scatter: compare within one run).

    python benchmarks/cpu_launch.py [--repeat 2]
"""

import argparse
import time

import warp as wp

wp.config.quiet = True

from warpgran import scene as sc  # noqa: E402
from warpgran.simulation import Simulation  # noqa: E402
from warpgran.solver import SolverOptions  # noqa: E402

OPTIONS = {"graph, 1 segment per launch": dict(use_graph=True, launch_steps=1),
           "graph, <= 256 steps per launch": dict(use_graph=True, launch_steps=256),
           "no graph": dict(use_graph=False)}
PATTERNS = {"one call of 4000": (4000, 1), "400 calls of 10": (10, 400)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args(argv)
    base = sc.load("warpgran/scenes/chute_small.toml")
    res = {}
    for _ in range(a.repeat):
        for name, o in OPTIONS.items():
            for pattern, (chunk, n) in PATTERNS.items():
                sim = Simulation(base, device="cpu", solver_options=SolverOptions(**o))
                sim.run(300)
                t = time.perf_counter()
                for _ in range(n):
                    sim.run(chunk)
                res.setdefault((name, pattern), []).append((time.perf_counter() - t) / (chunk * n) * 1e6)
    for (name, pattern), v in res.items():
        print(f"{name:32s} {pattern:18s} " + " ".join(f"{x:7.1f}" for x in v) + "  us/step")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
