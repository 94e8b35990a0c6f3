"""Checks behind the discussion in docs/results/paper_flow_quartz.md (issue 14), from the card's files.

    python docs/results/paper_flow_quartz_checks.py RUNS [SUMMARIES]

RUNS: the folder holding flow_h96_d0.1_th17_s{1..4}_mixed/ and steady_h96_d0.1_th{18,19,20}_s1_mixed/ (each with
profiles.h5 and vbar.npz: the unpacked paper.tgz of the GPU call); SUMMARIES: the folder of the *.summary.json and
combined.json (default docs/results/paper_flow_quartz_h100_2026-12-22). Prints, on the CPU in a few seconds:

1. the I_inf that each mu(I) estimator predicts at tan(17 deg), (tan(theta) - tan(theta_r)) / beta, against the
   measured one, and mu of each line at the measured I_inf against the measured mu_inf;
2. how steady the "steady" window is: the device's mean velocity at its start and end, and I_inf scaled by
   v_inf / <vbar>_window (v_inf of the exponential fit; a rough correction, exact only for a fixed profile shape);
3. the pooled fit split into its within-depth and between-depth parts (the pooled slope is their I-variance-weighted
   mean), and the pooled fit again without the top 1 m;
4. per_depth and depth_averaged fitted on the seed-averaged profiles against the mean of the per-seed fits, and
   the share of each bin's variance of I over time that is seed-to-seed scatter (the attenuation of a slope fitted
   on noisy I is 1 - that share, if mu does not follow the scatter);
5. the steady estimator (4 slopes) with tan(theta) against I_inf (the table's), with mu_inf instead of tan(theta),
   and with the scaled I_inf of 2.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from warpgran import analysis as an
from warpgran import profiles as pf

FLOW = [f"flow_h96_d0.1_th17_s{s}_mixed" for s in (1, 2, 3, 4)]
STEADY = [f"steady_h96_d0.1_th{t}_s1_mixed" for t in (18, 19, 20)]


def main(runs: Path, sums: Path) -> None:
    comb = json.loads((sums / "combined.json").read_text())
    summ = {n: json.loads((sums / f"{n}.summary.json").read_text()) for n in FLOW + STEADY}
    tan17 = float(np.tan(np.radians(17.0)))
    I_meas = np.array(comb["steady"]["I_inf"]["values"])
    mu_meas = comb["steady"]["mu_inf"]["mean"]
    print(f"1. tan(17) = {tan17:.4f}; measured I_inf = {I_meas.mean():.4f} +/- {I_meas.std(ddof=1):.4f}, "
          f"mu_inf = {mu_meas:.4f}")
    for m in ("per_depth", "depth_averaged", "pooled"):
        a = np.array(comb["mu_of_I"][m]["tan_theta_r"]["values"])
        b = np.array(comb["mu_of_I"][m]["beta"]["values"])
        ip, mu = (tan17 - a) / b, a + b * I_meas
        print(f"   {m:15s} I_inf predicted {ip.mean():.4f} +/- {ip.std(ddof=1):.4f}; mu(I_inf measured) "
              f"{mu.mean():.4f}")
    for lab, a, b in (("paper 0.26/1.35", 0.26, 1.35), ("paper theta_r 14 deg/1.35", np.tan(np.radians(14)), 1.35)):
        print(f"   {lab:26s} I_inf predicted {(tan17 - a) / b:.4f}")

    print("2. steady window: vbar at its start and end, I_inf and I_inf x v_inf / <vbar>")
    scaled = {}
    for n in FLOW + STEADY:
        s = summ[n]
        z = np.load(runs / n / "vbar.npz")
        t, vb = z["times"], z["vbar"]
        w0, w1 = s["steady"]["window"]
        sel = (t >= w0 - 1e-9) & (t <= w1 + 1e-9)
        f = s["t1"]["v_inf"] / vb[sel].mean()
        scaled[n] = s["steady"]["I_inf"] * f
        print(f"   {n}: {s['theta']:g} deg, window {w0:.1f}-{w1:.1f} s, vbar {vb[sel][0]:.3f} -> {vb[sel][-1]:.3f} "
              f"m/s (+{100 * (vb[sel][-1] / vb[sel][0] - 1):.1f} %), v_inf {s['t1']['v_inf']:.3f}, T1 "
              f"{s['t1']['t1']:.1f} s; mu_inf {s['steady']['mu_inf']:.4f} vs tan {np.tan(np.radians(s['theta'])):.4f}; "
              f"I_inf {s['steady']['I_inf']:.4f} -> {scaled[n]:.4f}")
    sc = np.array([scaled[n] for n in FLOW])
    print(f"   17 deg, 4 seeds: scaled I_inf {sc.mean():.4f} +/- {sc.std(ddof=1):.4f}")

    print("3. pooled fit: within-depth and between-depth slopes, and without the top 1 m")
    stacks = []
    for n in FLOW:
        r = pf.read_profiles(runs / n / "profiles.h5")
        fit = summ[n]["mu_of_I"]["pooled"]
        t, y = r["time"], r["depth"]
        I, mu = np.asarray(r["inertial_number"], float), np.asarray(r["friction"], float)
        stacks.append((t, y, I, mu, fit))
        lo, hi = fit["depth_range"]
        rows, cols = (t >= fit["t_min"]) & (t <= fit["t_max"]), (y >= lo) & (y <= hi)
        Ic, mc = I[rows][:, cols], mu[rows][:, cols]
        ok = np.isfinite(Ic) & np.isfinite(mc) & (Ic > 1e-4)
        Im = np.array([Ic[ok[:, k], k].mean() for k in range(Ic.shape[1])])
        mm = np.array([mc[ok[:, k], k].mean() for k in range(Ic.shape[1])])
        dI, dm = (Ic - Im)[ok], (mc - mm)[ok]
        b_within = float(np.sum(dI * dm) / np.sum(dI ** 2))
        _, b_between, _ = an.line_fit(Im, mm)
        n_k = ok.sum(axis=0)
        share = np.sum(n_k * (Im - Ic[ok].mean()) ** 2) / (np.sum(n_k * (Im - Ic[ok].mean()) ** 2) + np.sum(dI ** 2))
        top = an.fit_mu_of_I(I, mu, y, mode="pooled", time=t, depth_range=(1.0, hi), t_min=fit["t_min"],
                             t_max=fit["t_max"], I_min=1e-4)
        print(f"   {n}: pooled {fit['tan_theta_r']:.4f} + {fit['beta']:.3f} I; within-depth slope {b_within:.3f}, "
              f"between-depth slope {b_between:.3f}, between-depth share of the I variance {share:.2f}; "
              f"without the top 1 m: {top.tan_theta_r:.4f} + {top.beta:.3f} I")
    k0 = int(np.argmin(np.abs(stacks[0][1] - 0.3)))
    rows = stacks[0][0] >= stacks[0][4]["t_min"]
    print(f"   seed 1, bin at {stacks[0][1][k0]:.1f} m: I {np.nanmin(stacks[0][2][rows, k0]):.4f}-"
          f"{np.nanmax(stacks[0][2][rows, k0]):.4f}, mu {np.nanmin(stacks[0][3][rows, k0]):.3f}-"
          f"{np.nanmax(stacks[0][3][rows, k0]):.3f}")

    print("4. per_depth and depth_averaged: seed-averaged profiles against the mean of the per-seed fits")
    t, y, _, _, fit = stacks[0]
    lo, hi = fit["depth_range"]
    tmin = max(s[4]["t_min"] for s in stacks)
    I4 = np.array([s[2] for s in stacks])
    mu4 = np.array([s[3] for s in stacks])
    for m in ("per_depth", "depth_averaged"):
        f = an.fit_mu_of_I(I4.mean(0), mu4.mean(0), y, mode=m, time=t, depth_range=(lo, hi), t_min=tmin,
                           t_max=fit["t_max"], I_min=1e-4)
        per_seed = comb["mu_of_I"][m]["beta"]["mean"]
        print(f"   {m:15s} beta on the 4-seed mean {f.beta:.3f} (tan theta_r {f.tan_theta_r:.4f}); mean of the "
              f"per-seed fits {per_seed:.3f}")
    rows, cols = t >= tmin, (y >= lo) & (y <= hi)
    Ic = I4[:, rows][:, :, cols]
    scatter = ((Ic - Ic.mean(0)) ** 2).sum(0) / (Ic.shape[0] - 1)
    att = 1 - np.nanmean(scatter, axis=0) / np.nanmean(np.nanvar(Ic, axis=1), axis=0)
    print(f"   attenuation 1 - seed scatter / variance over time, per bin: median {np.nanmedian(att):.3f} "
          f"(range {np.nanmin(att):.3f}-{np.nanmax(att):.3f}) for one seed, "
          f"{np.nanmedian(1 - (1 - att) / Ic.shape[0]):.3f} for the 4-seed mean")

    print("5. steady estimator over 17-20 deg (seed 1 at 17 deg)")
    names = [FLOW[0]] + STEADY
    th = np.array([summ[n]["theta"] for n in names])
    I_ss = np.array([summ[n]["steady"]["I_inf"] for n in names])
    mu_ss = np.array([summ[n]["steady"]["mu_inf"] for n in names])
    I_sc = np.array([scaled[n] for n in names])
    for lab, x, yv in (("tan(theta) vs I_inf (the table's)", I_ss, np.tan(np.radians(th))),
                       ("mu_inf vs I_inf", I_ss, mu_ss), ("tan(theta) vs scaled I_inf", I_sc, np.tan(np.radians(th)))):
        a, b, _ = an.line_fit(x, yv)
        print(f"   {lab:34s} tan theta_r {a:.4f}, beta {b:.3f}")
    print("   slopes between neighbouring slopes (tan vs I_inf):",
          " ".join(f"{v:.3f}" for v in np.diff(np.tan(np.radians(th))) / np.diff(I_ss)))


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(Path(sys.argv[1]), Path(sys.argv[2]) if len(sys.argv) > 2 else
         Path(__file__).resolve().parent / "paper_flow_quartz_h100_2026-12-22")
