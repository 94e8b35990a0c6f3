"""The T1 scaling study at the paper's stiffness (issue 13 item 4), batched on one GPU, resumable across calls.

Usage::

    python studies/t1_quartz.py --group d0.1_short --device cuda:0 --out results/t1q --wall 500

Groups (the paper's set of its Fig. 6 caption, 96 d periodic box, quartz E = 1.31e10 Pa, mixed precision, runs of
``--t1-multiple`` (default 5) T1 of Eq. 13 with the paper's rheology (theta_r = 14 deg, beta = 1.35, s = 0.8)):

* ``d0.1_short``: h in {12, 16, 24, 32, 48} d at 17 deg and h = 48 d at 18, 20, 22, 25 deg, d = 0.1 m, 3 seeds
* ``d0.1_long``:  h in {64, 70, 96} d at 17 deg, d = 0.1 m, 3 seeds
* ``d0.3``:       h in {48, 70, 96} d at 17 deg, d = 0.3 m, 3 seeds
* ``d1``:         h in {48, 70, 96} d at 17 deg and h = 48 d at 18, 20, 22, 25 deg, d = 1 m, 3 seeds

Each group is one batch (``warpgran.batch.run_batch``): sedimented together, flowed together; a call that reaches
``--wall`` seconds checkpoints and a rerun of the same command continues. Per run: ``OUT/GROUP/NAME/`` holds
prepared.npz, vbar.npz, profiles.h5; ``OUT/GROUP/rows.json`` the rows (status, v(t), sizes, timings).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

PAPER = dict(theta_r=14.0, beta=1.35, s=0.8)
SEEDS = (1, 2, 3)


def groups() -> dict:
    g = {
        "d0.1_short": [(h, 0.1, 17.0) for h in (12, 16, 24, 32, 48)] + [(48, 0.1, t) for t in (18.0, 20.0, 22.0, 25.0)],
        "d0.1_long": [(h, 0.1, 17.0) for h in (64, 70, 96)],
        "d0.3": [(h, 0.3, 17.0) for h in (48, 70, 96)],
        "d1": [(h, 1.0, 17.0) for h in (48, 70, 96)] + [(48, 1.0, t) for t in (18.0, 20.0, 22.0, 25.0)],
        "tiny": [(4, 0.1, 22.0), (5, 0.1, 20.0)],
    }
    return g


def t1_paper(h_d: float, d: float, theta: float) -> float:
    """T1 [s] of Eq. 13 (warpgran.theory.t1) with the paper's rheology, h = h_d d."""
    from warpgran.theory import FlowParams, t1

    return t1(FlowParams(h=h_d * d, d=d, theta=math.radians(theta), theta_r=math.radians(PAPER["theta_r"]),
                         beta=PAPER["beta"], s=PAPER["s"]))


def cases_of(group: str, out: Path, *, multiple: float, seeds, youngs_modulus=None, box_length=None,
             precision="mixed") -> list[dict]:
    cases = []
    for h, d, theta in groups()[group]:
        T1 = t1_paper(h, d, theta)
        for seed in seeds:
            c = dict(h=h, d=d, theta=theta, seed=seed, youngs_modulus=youngs_modulus, precision=precision,
                     duration=multiple * T1, every=min(1.0, T1 / 25.0), t1_paper=T1, box_length=box_length)
            from warpgran.batch import case_name

            c["run_dir"] = out / group / case_name(c)
            cases.append(c)
    return cases


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--group", required=True, choices=sorted(groups()))
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--wall", type=float, default=None, help="stop (checkpointed) after this many wall seconds")
    ap.add_argument("--t1-multiple", type=float, default=5.0)
    ap.add_argument("--seeds", default=",".join(map(str, SEEDS)))
    ap.add_argument("--youngs-modulus", type=float, default=None, help="Pa (default: the scene's quartz 1.31e10)")
    ap.add_argument("--box-length", type=float, default=None, help="periodic length [d] (default 96)")
    ap.add_argument("--precision", default="mixed")
    a = ap.parse_args(argv)
    import warp as wp

    wp.config.quiet = True
    from warpgran.batch import run_batch

    seeds = [int(s) for s in a.seeds.split(",")]
    cases = cases_of(a.group, a.out, multiple=a.t1_multiple, seeds=seeds, youngs_modulus=a.youngs_modulus,
                     box_length=a.box_length, precision=a.precision)
    t0 = time.perf_counter()
    last = [t0]

    def progress(x):
        now = time.perf_counter()
        if isinstance(x, str):
            print(f"[{now - t0:7.1f} s] {x}", flush=True)
        elif now - last[0] > 20.0:
            last[0] = now
            run = len(x.running)
            print(f"[{now - t0:7.1f} s] t = {x.time:8.3f} s  step {x.step_count}  running {run}/{len(x.members)}",
                  flush=True)

    rows = run_batch(cases, device=a.device, workdir=a.out / a.group, progress=progress, wall_limit=a.wall)
    wall = time.perf_counter() - t0
    for c, r in zip(cases, rows):
        r.update({k: (str(v) if isinstance(v, Path) else v) for k, v in c.items()})
    (a.out / a.group / "rows.json").write_text(json.dumps(rows, indent=1))
    print(f"{'run':<22} {'status':<10} {'grains':>7} {'T1_paper':>8} {'t_end':>7} {'vbar_end':>8}")
    for r in rows:
        print(f"{r['name']:<22} {r['status']:<10} {r['n_grains']:>7} {r['t1_paper']:8.2f} "
              f"{(r['times'][-1] if r['times'] else 0):7.2f} {(r['vbar'][-1] if r['vbar'] else float('nan')):8.3f}")
    print(f"group {a.group}: {len(rows)} runs, {rows[0]['batch_grains']} grains, steps {rows[0]['steps']}, "
          f"wall {wall:.1f} s this call, device {a.device}")
    return 0 if all(r["status"] != "failed" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
