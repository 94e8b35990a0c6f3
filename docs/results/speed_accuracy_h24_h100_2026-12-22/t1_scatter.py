"""Where the T1 scatter of the trade study's runs comes from (docs/results/speed_accuracy.md): the T1 and v_inf fitted
to each run's v(t) (warpgran.analysis.fit_t1_two_pass, v_inf free, from 0.25 T1, the trade study's estimator),
normalised by their variant's mean, and their correlation over all finished runs.

    python docs/results/speed_accuracy_h24_h100_2026-12-22/t1_scatter.py
"""

import json
from pathlib import Path

import numpy as np

from warpgran import analysis as an

HERE = Path(__file__).resolve().parent


def main():
    dt1, dv, fit_err, per_fit = [], [], [], []
    for f in sorted((HERE / "rows").glob("*.json")):
        fits = []
        for r in json.loads(f.read_text()):
            if r["status"] != "done":
                continue
            t, v = np.asarray(r["times"]), np.asarray(r["vbar"])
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


if __name__ == "__main__":
    main()
