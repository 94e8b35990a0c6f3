"""v(t) of the headline run (benchmarks/headline.py --json) with the exponential fit of its transient time T1,
and other runs (more JSON files, labelled by file name) overlaid for comparison.

    python docs/figures/plot_headline.py docs/results/lease_2026-12-14b_h100/headline_mixed.json \
        docs/figures/headline_vbar_h100.png docs/results/lease_2026-12-14b_h100/headline_float64.json \
        docs/results/lease_2026-12-14_h100/headline.json docs/results/lease_2026-12-14b_h100/superseded_headline_mixed_float32_velocities.json
"""

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from warpgran.theory.fit import fit_exponential_t1  # noqa: E402


def main(src: str, out: str, *others: str, t_min: float = 10.0) -> None:
    d = json.load(open(src))
    t, v = np.array(d["times"]), np.array(d["mean_velocity"])
    r = fit_exponential_t1(t, v, d["v_final"], t_min=t_min)  # v_final: mean over the last 20 % of the run
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(t, v, "k.", ms=3, label=f"DEM, depth-averaged velocity, {d.get('precision', 'float64')} "
                                    f"({d['device']}, {d['date']})")
    for o in others:
        e = json.load(open(o))
        ax.plot(e["times"], e["mean_velocity"], "-", lw=1,
                label=f"{Path(o).parent.name}/{Path(o).stem}: v_inf = {e['v_final']:.2f} m/s, {e['wall_s']:.0f} s")
    tt = np.linspace(0.0, t.max(), 400)
    ax.plot(tt, d["v_final"] + float(r.amplitude) * np.exp(-tt / r.t1), "r-",
            label=f"v_inf + A exp(-t/T1): T1 = {r.t1:.1f} ± {r.t1_err:.1f} s (fit t ≥ {t_min:g} s)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("mean velocity [m/s]")
    ax.set_ylim(bottom=-0.2)
    ax.set_title(f"Headline run: {d['grains']} grains, {d['steps']:.3g} steps in {d['wall_s']:.1f} s "
                 f"({d['scheme']}), v_inf = {d['v_final']:.2f} m/s", fontsize=8)
    ax.legend(fontsize=6 if others else 8, loc="lower right")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"T1 = {r.t1:.2f} +- {r.t1_err:.2f} s, v_inf = {d['v_final']:.3f} m/s -> {out}")


if __name__ == "__main__":
    main(*sys.argv[1:])
