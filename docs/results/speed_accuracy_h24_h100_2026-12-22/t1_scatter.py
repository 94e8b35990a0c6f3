"""Where the T1 scatter of the trade study's runs comes from (docs/results/speed_accuracy.md): the T1 and v_inf fitted
to each run's v(t) (warpgran.analysis.fit_t1_two_pass, v_inf free, from 0.25 T1, the trade study's estimator),
normalised by their variant's mean, and their correlation over all finished runs.

    python docs/results/speed_accuracy_h24_h100_2026-12-22/t1_scatter.py
"""

import json
from pathlib import Path

import numpy as np

from warpgran import analysis as an
from warpgran.studies import speed_accuracy as sa

HERE = Path(__file__).resolve().parent


def main():
    dt1, dv, fit_err, per_fit = [], [], [], []
    for f in sorted((HERE / "rows").glob("*.json")):
        fits = []
        for r in json.loads(f.read_text()):
            if r["status"] != "done":
                continue
            t, v = np.asarray(r["times"]), np.asarray(r["vbar"])
            if not sa.flows(t, v, r["d"]):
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


def paired_noise():
    """The study's own estimators (``speed_accuracy.run_t1``, ``summarize``, ``pooled_paired_spread``) on T1 alone."""
    rows = []
    for f in sorted((HERE / "rows").glob("*.json")):
        for r in json.loads(f.read_text()):
            if r["status"] == "done":
                rows.append({**{k: r[k] for k in ("scene_key", "variant", "seed", "changed") if k in r},
                             **({"prepare_overrides": r["prepare_overrides"]} if "prepare_overrides" in r else {}),
                             "T1": sa.run_t1(r["times"], r["vbar"])})
    summary = sa.summarize(rows, metrics=("T1",))
    (scene, _), ref = next((k, e) for k, e in summary.items() if k[1] == "reference")
    by_ref, mu0 = ref["by_seed"]["T1"], ref["T1"][0]
    print(f"paired variants (started from the reference's layers), T1 - T1_ref per seed / {mu0:.3f} s:")
    per_seed = {k: [] for k in by_ref}
    for (sc, variant), e in sorted(summary.items()):
        if sc != scene or variant == "reference" or not e["paired"]:
            continue
        d = np.array([(e["by_seed"]["T1"][k] - by_ref[k]) / mu0 for k in sorted(by_ref)])
        for k in by_ref:
            per_seed[k].append(e["by_seed"]["T1"][k])
        print(f"  {variant}: " + ", ".join(f"{100 * x:+.1f} %" for x in d) + f"; own sd {100 * d.std(ddof=1):.1f} %")
    sd, dof = sa.pooled_paired_spread(summary, metrics=("T1",))[(scene, "T1")]
    print(f"pooled sd of one paired difference {100 * sd:.1f} % ({dof} dof): trajectory noise of one run "
          f"{100 * sd / np.sqrt(2):.1f} %")
    for k, vals in per_seed.items():
        print(f"  seed {k}: reference {by_ref[k]:.2f} s, the paired variants {np.mean(vals):.2f} +- "
              f"{np.std(vals, ddof=1):.2f} s (mean +- sd over {len(vals)})")


if __name__ == "__main__":
    main()
