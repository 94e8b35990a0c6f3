"""Per-seed T1 (and the steady outputs) of the reference, its replica and the paired variants of the 24 d card
study, from this folder's runs.json (the merged analysis of 2026-12-23), and what each part contributes to the
pooled paired spread of T1.

    python docs/results/speed_accuracy_h24_h100_2026-12-23/t1_by_seed.py

A paired variant starts from the reference's layers (speed_accuracy.PREPARE_AS_REFERENCE), so its difference
from the reference, seed by seed, removes the layer; the replica (dt x (1 + 1e-6)) has no physical difference,
so its differences are the trajectory noise alone (counted whole, mean included, as pooled_paired_spread does).
"""

import json
import math
from pathlib import Path

import numpy as np

RUNS = Path(__file__).with_name("runs.json")
PAIRED = ("reference_replica", "dt0.05", "dt0.2", "dt0.3", "precision_float32", "precision_mixed",
          "preset_balanced", "tangential_viscous")  # started from the reference's layers
SEEDS = (1, 2, 3)


def main():
    runs = [r for r in json.loads(RUNS.read_text())["runs"] if r["status"] == "done"]
    by = {}
    for r in runs:
        by.setdefault(r["variant"], {})[r["seed"]] = r
    ref = by["reference"]
    for m in ("T1", "I_inf", "v_surface", "beta"):
        mu0 = np.mean([ref[s][m] for s in SEEDS])
        print(f"\n{m}: per seed, and (variant - reference) / reference mean [%] seed by seed")
        print("| variant | " + " | ".join(f"seed {s}" for s in SEEDS) + " | "
              + " | ".join(f"diff {s}" for s in SEEDS) + " | mean diff |")
        print("|---" * (2 * len(SEEDS) + 2) + "|")
        print("| reference | " + " | ".join(f"{ref[s][m]:.4g}" for s in SEEDS) + " |" + " |" * (len(SEEDS) + 1))
        for v in PAIRED:
            d = [100 * (by[v][s][m] - ref[s][m]) / abs(mu0) for s in SEEDS]
            print(f"| {v} | " + " | ".join(f"{by[v][s][m]:.4g}" for s in SEEDS) + " | "
                  + " | ".join(f"{x:+.1f}" for x in d) + f" | {np.mean(d):+.1f} |")
    print("\nT1 per seed: the reference against the other paired runs (mean +- sd over them; the reference's rank, "
          "1 = highest, among all)")
    for s in SEEDS:
        others = np.array([by[v][s]["T1"] for v in PAIRED])
        rank = 1 + int(np.sum(others > ref[s]["T1"]))
        print(f"seed {s}: reference {ref[s]['T1']:.3f} s, the {len(others)} others {others.mean():.3f} +- "
              f"{others.std(ddof=1):.3f} s, rank {rank} of {len(others) + 1}")
    mu0 = np.mean([ref[s]["T1"] for s in SEEDS])
    print("\npooled paired spread of T1 (sum of squares [%^2], dof):")
    tot_ss = tot_dof = 0.0
    for v in PAIRED:
        d = np.array([100 * (by[v][s]["T1"] - ref[s]["T1"]) / abs(mu0) for s in SEEDS])
        ss, dof = (float(np.sum(d ** 2)), d.size) if v == "reference_replica" else \
            (float(np.sum((d - d.mean()) ** 2)), d.size - 1)
        tot_ss, tot_dof = tot_ss + ss, tot_dof + dof
        print(f"  {v}: {ss:.0f}, {dof} (sd {math.sqrt(ss / dof):.1f} %)")
    print(f"  pooled: sd {math.sqrt(tot_ss / tot_dof):.1f} % ({tot_dof:.0f} dof)")


if __name__ == "__main__":
    main()
