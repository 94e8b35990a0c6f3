"""Where the T1 scatter of the trade study's runs comes from (docs/results/speed_accuracy.md): the T1 and v_inf fitted
to each run's v(t) (warpgran.analysis.fit_t1_two_pass, v_inf free, from 0.25 T1, the trade study's estimator),
normalised by their variant's mean, and their correlation over all finished runs.

    python docs/results/speed_accuracy_h24_h100_2026-12-22/t1_scatter.py
"""

import json
from pathlib import Path

import numpy as np

from warpgran import analysis as an
from warpgran.studies.speed_accuracy import FLOW_MIN

HERE = Path(__file__).resolve().parent


def main():
    dt1, dv, fit_err, per_fit = [], [], [], []
    for f in sorted((HERE / "rows").glob("*.json")):
        fits = []
        for r in json.loads(f.read_text()):
            if r["status"] != "done":
                continue
            t, v = np.asarray(r["times"]), np.asarray(r["vbar"])
            if np.mean(np.abs(v[t >= 0.8 * t[-1]])) < FLOW_MIN * np.sqrt(9.81 * r["d"]):
                continue  # at rest: no transient to fit
            fit = an.fit_t1_two_pass(t, v, t_end=t[-1], start_fraction=0.25)
            fits.append((fit["t1"], fit["v_inf"], fit["t1_err"]))
        if len(fits) < 2:
            continue
        a = np.array(fits)
        dt1 += list(a[:, 0] / a[:, 0].mean() - 1)
        dv += list(a[:, 1] / a[:, 1].mean() - 1)
        fit_err += list(a[:, 2])
        per_fit.append((f.stem, a[:, 0].std(ddof=1), a[:, 2].mean()))
    dt1, dv = np.array(dt1), np.array(dv)
    print(f"{len(dt1)} runs: corr(T1, v_inf) within variants = {np.corrcoef(dt1, dv)[0, 1]:.2f}, "
          f"dT1/T1 = {np.polyfit(dv, dt1, 1)[0]:.1f} dv/v; rms dT1/T1 = {dt1.std():.3f}, rms dv/v = {dv.std():.3f}")
    print(f"each fit's standard error of T1: {min(fit_err):.2f}-{max(fit_err):.2f} s")
    for name, spread, err in per_fit:
        print(f"  {name}: seed spread of T1 {spread:.2f} s, mean fit error {err:.2f} s ({spread / err:.1f}x)")
    paired_noise()


def _t1_by_seed(path: Path) -> dict:
    rows = [r for r in json.loads(path.read_text()) if r["status"] == "done"]
    return {r["seed"]: an.fit_t1_two_pass(np.asarray(r["times"]), np.asarray(r["vbar"]), t_end=r["times"][-1],
                                          start_fraction=0.25)["t1"] for r in rows}, rows


def paired_noise():
    ref, _ = _t1_by_seed(HERE / "rows" / "reference.json")
    mu0 = np.mean(list(ref.values()))
    ss, dof, per_seed = 0.0, 0, {k: [] for k in ref}
    print(f"paired variants (started from the reference's layers), T1 - T1_ref per seed / {mu0:.3f} s:")
    for f in sorted((HERE / "rows").glob("*.json")):
        t1, rows = _t1_by_seed(f)
        if not rows or "prepare_overrides" not in rows[0] or f.stem == "reference":
            continue
        d = np.array([(t1[k] - ref[k]) / mu0 for k in sorted(ref) if k in t1])
        ss, dof = ss + float(np.sum((d - d.mean()) ** 2)), dof + d.size - 1
        for k in ref:
            per_seed[k].append(t1[k])
        print(f"  {f.stem}: " + ", ".join(f"{100 * x:+.1f} %" for x in d) + f"; own sd {100 * d.std(ddof=1):.1f} %")
    sd = np.sqrt(ss / dof)
    print(f"pooled sd of one paired difference {100 * sd:.1f} % ({dof} dof): trajectory noise of one run "
          f"{100 * sd / np.sqrt(2):.1f} %")
    for k, vals in per_seed.items():
        print(f"  seed {k}: reference {ref[k]:.2f} s, the paired variants {np.mean(vals):.2f} +- "
              f"{np.std(vals, ddof=1):.2f} s (mean +- sd over {len(vals)})")


if __name__ == "__main__":
    main()
