"""Batched scenes against one scene at a time (issue 13's batching targets).

    python benchmarks/batch_bench.py --device cuda:0 [--steps 4000] [--copies 64] [--small 256] [--serial 8]

On the paper's grains at quartz stiffness (scenes/paper_fig2.toml, mixed precision, constant 17 deg slope),
each from its loose initial lattice, timed over the same ``--steps`` steps after ``--warm`` steps (the layer falls
and starts to flow; rebuilds included):

1. the 96 d layer alone (``Simulation``) and as a batch of one (``Batch``): us/step (and again in each scheme of
   ``--schemes``);
2. ``--copies`` seeds of the 96 d layer in one batch: aggregate grain-steps/s;
3. ``--small`` scenes of h = 12 d in one batch against ``--serial`` of them run one after another (each its own
   Simulation), grain-steps/s and the ratio (``--small 0``: skipped);
4. the batch of item 2 again with ``--materials`` frictions spread over its scenes (0.4 to 0.6: per-scene contact
   coefficients, ``Features.scene_material``), the cost of the per-scene lookup (``--materials 0``: skipped);
5. the cost of the time-averaged profiles the study records (a sample of every scene's slab sums after every
   chunk of ``time.check_every`` steps): the batch of item 3 stepped chunk by chunk with no sample, with every
   scene sampled in one launch per kernel (``measure.ProfilerGroup``, what ``Batch`` does), and with each scene's
   own profiler (``SlabProfiler.accumulate``, a launch over the whole batch per scene: what ``Batch`` did before
   2026-12-24) (``--profiles 0``: skipped).
Prints a table last; ``--json PATH`` writes the numbers.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--warm", type=int, default=1000)
    ap.add_argument("--copies", type=int, default=64)
    ap.add_argument("--small", type=int, default=256)
    ap.add_argument("--serial", type=int, default=8)
    ap.add_argument("--materials", type=int, default=3)
    ap.add_argument("--profiles", type=int, default=1)
    ap.add_argument("--schemes", default="", help="also time the 96 d layer alone and as a batch of one in these "
                    "Solver.scheme values, e.g. fused,tiled,per_contact (item 1 per scheme)")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    from warpgran import scene as sc
    from warpgran.batch import Batch
    from warpgran.simulation import Simulation
    from warpgran.solver import SolverOptions

    base = sc.load(ROOT / "warpgran/scenes/paper_fig2.toml").replace(
        scene={"precision": "mixed"}, gravity={"theta": 17.0, "schedule": "constant"})

    def scene(h, seed, friction=None):
        over = {} if friction is None else {"material": {"friction": float(friction)}}
        return base.replace(scene={"seed": seed}, packing={"height": float(h)}, **over)

    def timed(step):
        step(a.warm)
        wp.synchronize_device(a.device)
        t = time.perf_counter()
        step(a.steps)
        wp.synchronize_device(a.device)
        return time.perf_counter() - t

    def batch_rate(scenes, *, per_scene_material=False, scheme=None):
        dt = scenes[0].dt
        b = Batch.from_scenes(scenes, device=a.device, durations=[1e9 * dt] * len(scenes),
                              every=[1e8 * dt] * len(scenes), solver_options=SolverOptions(scheme=scheme))
        assert b.model.features.scene_material == per_scene_material
        s = timed(lambda n: b.run(max_steps=n))
        assert all(m.status == "running" for m in b.members), [m.message for m in b.members if m.message]
        return s, b.model.n

    def alone(sc_, scheme=None):
        sim = Simulation(sc_, device=a.device, keep_last_good=False, solver_options=SolverOptions(scheme=scheme))
        return timed(lambda n: sim.run(n, output_every=n)), sim.model.n

    out = {"device": a.device, "steps": a.steps, "warm": a.warm, "date": time.strftime("%Y-%m-%d")}
    if a.device.startswith("cuda"):
        out["card"] = wp.get_device(a.device).name
    s1, n1 = alone(scene(96, 1))
    sb, nb = batch_rate([scene(96, 1)])
    out["single_us_per_step"] = 1e6 * s1 / a.steps
    out["batch_of_one_us_per_step"] = 1e6 * sb / a.steps
    out["grains_96d"] = n1
    for scheme in [x for x in a.schemes.split(",") if x]:
        s_alone, _ = alone(scene(96, 1), scheme)
        s_one, _ = batch_rate([scene(96, 1)], scheme=scheme)
        out[f"single_us_per_step_{scheme}"] = 1e6 * s_alone / a.steps
        out[f"batch_of_one_us_per_step_{scheme}"] = 1e6 * s_one / a.steps
    sc_, nc = batch_rate([scene(96, 1 + k) for k in range(a.copies)])
    out.update(copies=a.copies, copies_grains=nc, copies_us_per_step=1e6 * sc_ / a.steps,
               copies_grain_steps_per_s=nc * a.steps / sc_)
    if a.materials > 1:
        mus = [0.4 + 0.2 * (k % a.materials) / (a.materials - 1) for k in range(a.copies)]
        sm, nm = batch_rate([scene(96, 1 + k, friction=mu) for k, mu in enumerate(mus)], per_scene_material=True)
        out.update(materials=a.materials, materials_grain_steps_per_s=nm * a.steps / sm,
                   materials_us_per_step=1e6 * sm / a.steps)
        out["materials_cost"] = sm / sc_  # time per step with per-scene coefficients over one material's
    if a.small > 0:
        ss, ns = batch_rate([scene(12, 1 + k) for k in range(a.small)])
        serial_t, serial_n = 0.0, 0
        for k in range(a.serial):
            t, n = alone(scene(12, 1 + k))
            serial_t += t
            serial_n += n
        out.update(small=a.small, small_grains=ns, small_batch_grain_steps_per_s=ns * a.steps / ss,
                   serial_runs=a.serial, serial_grain_steps_per_s=serial_n * a.steps / serial_t)
        out["small_speedup"] = out["small_batch_grain_steps_per_s"] / out["serial_grain_steps_per_s"]
    if a.profiles and a.small > 0:
        from warpgran import measure as ms

        scenes = [scene(12, 1 + k) for k in range(a.small)]
        dt = scenes[0].dt
        b = Batch.from_scenes(scenes, device=a.device, durations=[1e9 * dt] * len(scenes),
                              every=[1e8 * dt] * len(scenes))
        chunk = scenes[0].time.check_every
        own = [b.profiler(k) for k in range(len(scenes))]
        group = ms.ProfilerGroup(own)
        every = list(range(len(scenes)))

        def chunks(sample):
            def go(n):
                for _ in range(max(1, n // chunk)):
                    b.run(max_steps=chunk)
                    sample()
            return go

        def by_group():
            group.accumulate(b.state, step=b.step_count, groups=every)

        def by_own():
            for p in own:
                p.accumulate(state=b.state, step=b.step_count)

        t_none = timed(chunks(lambda: None))
        t_group = timed(chunks(by_group))
        t_own = timed(chunks(by_own))
        out.update(profiles_scenes=len(scenes), profiles_chunk=chunk,
                   profiles_none_us_per_step=1e6 * t_none / a.steps, profiles_group_us_per_step=1e6 * t_group / a.steps,
                   profiles_own_us_per_step=1e6 * t_own / a.steps)
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(out, indent=1))
    print(f"| measure | value |\n|---|---|")
    print(f"| 96 d layer alone ({n1} grains) | {out['single_us_per_step']:.2f} us/step |")
    print(f"| 96 d layer as a batch of one | {out['batch_of_one_us_per_step']:.2f} us/step |")
    for scheme in [x for x in a.schemes.split(",") if x]:
        print(f"| 96 d layer alone / as a batch of one, scheme {scheme} | {out[f'single_us_per_step_{scheme}']:.2f} / "
              f"{out[f'batch_of_one_us_per_step_{scheme}']:.2f} us/step |")
    print(f"| {a.copies} x 96 d ({nc} grains) | {out['copies_grain_steps_per_s']:.3g} grain-steps/s "
          f"({out['copies_us_per_step']:.1f} us/step) |")
    if "materials_cost" in out:
        print(f"| {a.copies} x 96 d, {a.materials} frictions (per-scene coefficients) | "
              f"{out['materials_grain_steps_per_s']:.3g} grain-steps/s ({out['materials_us_per_step']:.1f} us/step, "
              f"{out['materials_cost']:.3f}x the time of one material) |")
    if a.small > 0:
        print(f"| {a.small} x 12 d ({ns} grains) batched | {out['small_batch_grain_steps_per_s']:.3g} grain-steps/s |")
        print(f"| {a.serial} x 12 d one after another | {out['serial_grain_steps_per_s']:.3g} grain-steps/s |")
        print(f"| speed-up of the batch | {out['small_speedup']:.1f}x |")
    if "profiles_own_us_per_step" in out:
        n0 = out["profiles_none_us_per_step"]
        print(f"| {a.small} x 12 d, no profile sample | {n0:.1f} us/step |")
        for key, what in (("group", "all scenes sampled in one launch (ProfilerGroup)"),
                          ("own", "each scene's own profiler (before)")):
            v = out[f"profiles_{key}_us_per_step"]
            print(f"| {a.small} x 12 d, a sample every {out['profiles_chunk']} steps, {what} | {v:.1f} us/step "
                  f"(+{100 * (v / n0 - 1):.0f} %) |")
    print(f"{out.get('card', 'cpu')} {out['date']}")


if __name__ == "__main__":
    main()
