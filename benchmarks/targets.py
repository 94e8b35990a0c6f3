"""Issue 5's targets against the benchmark outputs in one or more folders (not a test): one row per target with the
goal, the figure reached, the file it comes from (card and date inside) and whether it is met.

    python benchmarks/targets.py $OUT [docs/results/lease_.../ ...]

Reads what the suite's parts write (``bash benchmarks/gpu_suite.sh``): bench2d/bench3d/bench_prec.json
(``bench.py --json``), vs_warp.json, latency_probe.json, headline*.json and vs_lammps.json (the CPU script). Where
a target has figures in several files, the best one counts; a target without a file is "not measured".
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

# KE/(M g d) below which a bed counts as settled (target 1 asks for a settled dense bed); a float32 bed of 1M grains
# stays at its rounding floor (~2.5e-2 in bench.py's bed, chute.float32_ke_floor) and does not count
SETTLED = 1e-3


def _load(folders):
    """{file name: [(path, data), ...]} over the folders."""
    found = {}
    for folder in folders:
        for path in sorted(Path(folder).glob("*.json")):
            try:
                found.setdefault(path.name, []).append((path, json.loads(path.read_text())))
            except (OSError, json.JSONDecodeError):
                continue
    return found


def _src(path, data):
    return f"{path} ({data.get('device', '?')}, {data.get('date', '?')})" if isinstance(data, dict) else str(path)


def _bench_rows(found):
    for name in ("bench2d.json", "bench3d.json", "bench_prec.json", "bench_schemes.json"):
        for path, data in found.get(name, []):
            for r in data.get("rows", []):
                yield path, data, r


def target_rows(folders) -> list[dict]:
    """The table's rows: target, goal, figure (text), value, source, met (True, False or None: not measured)."""
    found = _load(folders)
    rows = []

    def add(target, goal, best, fmt, ok):
        """ok: the goal as a test of the value, or None for a figure that is only reported (met is None)."""
        if best is None:
            rows.append({"target": target, "goal": goal, "figure": "not measured", "value": None, "source": "",
                         "met": None, "reported": ok is None})
        else:
            value, path, data, extra = best
            rows.append({"target": target, "goal": goal, "figure": fmt(value, extra), "value": value,
                         "source": _src(path, data), "met": None if ok is None else bool(ok(value)),
                         "reported": ok is None})

    def best_of(cands, key=max):
        cands = list(cands)
        return key(cands, key=lambda c: c[0]) if cands else None

    for dim, goal in ((2, 5e9), (3, 2e9)):
        b = best_of((r["grain_steps_per_s"], p, d, r) for p, d, r in _bench_rows(found)
                    if r["dim"] == dim and r["N"] >= 1_000_000 and "history" in r.get("features", "")
                    and r.get("ke_over_mgd", 1.0) < SETTLED)
        add(f"1. {dim}D Hertz-Mindlin + history, settled bed >= 1M grains", f">= {goal:.0e} grain-steps/s", b,
            lambda v, r: f"{v:.3g} grain-steps/s ({r['N']} grains, {r['precision']}, {r['scheme']})",
            lambda v, goal=goal: v >= goal)

    ratios = []
    for path, data in found.get("vs_warp.json", []):
        rs = data if isinstance(data, list) else data.get("rows", [])
        for ex, wg in zip(rs[0::2], rs[1::2]):
            if ex.get("code", "").startswith("warp") and wg.get("code") == "warpgran":
                ratios.append((wg["grain_steps_per_s"] / ex["grain_steps_per_s"], path, data, ex["N"]))
    # the target holds at every size compared: the worst ratio counts
    add("2. Warp's DEM example, same work and card", ">= 5x its grain-steps/s", best_of(ratios, key=min),
        lambda v, n: f"{v:.2f}x (worst size; example at {n} grains)", lambda v: v >= 5.0)

    steps = []
    for path, data in found.get("latency_probe.json", []):
        for r in data.get("rows", []):
            if r["name"].startswith("Solver.step per step"):
                name = r["name"].replace("Solver.step per step, ", "")
                steps.append((r["us"], path, data, f"{data.get('grains', '?')} grains, {data.get('precision', '?')}, {name}"))
    add("3. 10^4-grain 2D layer (the paper's 96 d)", "<= 4 us/step", best_of(steps, key=min),
        lambda v, name: f"{v:.2f} us/step ({name})", lambda v: v <= 4.0)

    runs = []
    for name, items in found.items():
        if name.startswith("headline"):
            for path, data in items:
                # float32 velocities bias this run's flow (README, "Precision"): not a figure for the target
                if data.get("steps", 0) >= 3.6e7 and data.get("precision") != "float32":
                    runs.append((data["wall_s"], path, data, data))
    add("4. the paper's headline run (160 s, 3.7e7 steps)", "<= 300 s", best_of(runs, key=min),
        lambda v, d: f"{v:.1f} s ({d.get('precision', 'float64')}, {d['scheme']}, v_inf = {d['v_final']:.2f} m/s)",
        lambda v: v <= 300.0)

    cpu = []
    for path, data in found.get("vs_lammps.json", []):
        lam, wg = data.get("lammps", {}), data.get("warpgran", {})
        if "grain_steps_per_s" in lam and "grain_steps_per_s" in wg:
            # warpgran's mobile grains only (its 40 glued base grains stand for LAMMPS's wall)
            mine = wg.get("mobile_grain_steps_per_s", wg["grain_steps_per_s"])
            cpu.append((mine / lam["grain_steps_per_s"], path, data, (mine, lam["grain_steps_per_s"])))
    add("5. CPU, one core, against LAMMPS on its settled bed", ">= 1x LAMMPS", best_of(cpu),
        lambda v, x: f"{v:.2f}x ({x[0]:.3g} mobile-grain-steps/s against {x[1]:.3g})", lambda v: v >= 1.0)

    cost = []  # float64 against float32 within one file (one card, one run), the same bed and scheme
    for name in ("bench2d.json", "bench3d.json", "bench_prec.json", "bench_schemes.json"):
        for path, data in found.get(name, []):
            by = {}
            for r in data.get("rows", []):
                by.setdefault((r["N"], r["dim"], r["scheme"]), {})[r["precision"]] = r["us_per_step"]
            for (n, dim, _), us in by.items():
                if "float64" in us and "float32" in us:
                    cost.append((us["float64"] / us["float32"], path, data, (n, dim)))
    largest = max(cost, key=lambda c: c[3][0]) if cost else None  # the largest bed measured in both
    add("6. float64 against float32 on the GPU", "reported (no goal)", largest,
        lambda v, n: f"{v:.2f}x the time ({n[0]} grains, {n[1]}D)", None)
    return rows


def main(argv=None):
    folders = (argv if argv is not None else sys.argv[1:]) or ["."]
    rows = target_rows(folders)
    w = max(len(r["target"]) for r in rows)
    print(f"{'target':<{w}}  {'goal':<26} {'met':<5} figure  [source]")
    for r in rows:
        met = "rep." if r["reported"] else {True: "yes", False: "NO", None: "-"}[r["met"]]
        print(f"{r['target']:<{w}}  {r['goal']:<26} {met:<5} {r['figure']}  [{r['source']}]")


if __name__ == "__main__":
    main()
