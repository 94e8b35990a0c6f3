"""Figs. 2-6 of Parez et al. (PRE 93, 042902, 2016) from runs of the shipped chute scenes.

The small scenes run on the CPU (chute_small: h = 12 d, E = 2e7 Pa, 22 deg; chute_medium: h = 24 d,
E = 1e8 Pa, 20 deg); the paper's h = 96 d scene on a GPU (``--scene paper_fig2 --device cuda:0
--youngs-modulus 1e8 --t-accel 160 --t-decel 15 --every 1 --dy 2``). Each is sedimented at rest, then one run with a step slope schedule: theta from rest for
``--t-accel`` s (acceleration to the steady state), then 0 deg for ``--t-decel`` s (deceleration
to a stop), profiles every ``--every`` s (snapshots, or with ``--sample-every K`` the mean of samples every K steps over
each interval), written to one HDF5 file with a /profiles group
(warpgran.profiles layout, scene JSON with the step schedule, so warpgran.viz.figures sees two phases), and the
device's mean velocity at each profile to ``<h5>.json`` (``times``, ``mean_velocity``, for
``studies/paper_flow.py summarize``).

    python docs/figures/make_small_figures.py run --scene chute_small --t-accel 12 --t-decel 3 \
        --h5 /tmp/wg_small.h5
    python docs/figures/make_small_figures.py plot --run /tmp/wg_small.h5 --tag small
    python docs/figures/make_small_figures.py fig6 --run /tmp/wg_small.h5 --run /tmp/wg_medium.h5

Figures go to docs/figures/fig<N>_<tag>.png (warpgran.viz.figures.make_figure, as `warpgran plot`).
"""

import argparse
import json
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
HERE = Path(__file__).resolve().parent


def log(msg):
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def cmd_run(a):
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no init banner or module-load lines on stdout
    wp.init()
    from warpgran import chute, scene as sc
    from warpgran import measure as ms

    s = sc.load(ROOT / "warpgran" / "scenes" / f"{a.scene}.toml")
    if a.seed is not None:
        s = s.replace(scene={"seed": a.seed})
    if a.youngs_modulus is not None:
        s = s.replace(material={"youngs_modulus": a.youngs_modulus})
    if a.precision is not None:
        s = s.replace(scene={"precision": a.precision})
    theta = s.gravity.theta
    prep_path = Path(a.h5).with_suffix(".prepared.npz")
    t0 = time.perf_counter()
    prep = chute.prepare(s, device=a.device, path=prep_path)
    t_prep = time.perf_counter() - t0
    log(f"prepare {a.scene}: {prep.sim.model.n} grains, {prep.steps} steps, h = {prep.thickness / s.diameter:.2f} d, "
        f"s = {prep.solid_fraction:.3f}, K = {prep.ke_ratio:.2e}; {t_prep:.1f} s wall")
    step = s.replace(gravity={"theta": theta, "schedule": "step", "t_switch": float(a.t_accel), "theta_end": 0.0})
    sim = chute.from_prepared(prep_path, step, device=a.device)
    pr = ms.SlabProfiler(sim, dy=a.dy * s.diameter)
    t0 = time.perf_counter()
    last = {"t": t0}
    series = {"times": [sim.time], "mean_velocity": [chute.mean_velocity(sim)]}

    def cb(sm, p):
        series["times"].append(sm.time)
        series["mean_velocity"].append(chute.mean_velocity(sm))
        if time.perf_counter() - last["t"] > 20:
            last["t"] = time.perf_counter()
            log(f"  t = {sm.time:.2f} s, slope {sm.slope:g} deg, vbar = {chute.mean_velocity(sm):.3f} m/s")
        return False

    profiles = chute.record(sim, a.t_accel + a.t_decel, a.every, profiler=pr, callback=cb,
                            sample_every=a.sample_every)
    t_run = time.perf_counter() - t0
    out = Path(a.h5)
    if out.exists():
        out.unlink()
    ms.save_profiles(out, profiles, profiler=pr, sim=sim)
    info = dict(scene=a.scene, device=a.device, card=wp.get_device(a.device).name, precision=s.scene.precision, grains=sim.model.n, dt=s.dt, E=s.material.youngs_modulus, h_d=s.packing.height,
                theta=theta, t_accel=a.t_accel, t_decel=a.t_decel, every=a.every, dy_d=a.dy, steps=sim.step_count,
                prepare_wall_s=t_prep, run_wall_s=t_run, n_profiles=len(profiles), sample_every=a.sample_every,
                **series)
    Path(a.h5).with_suffix(".json").write_text(json.dumps(info, indent=1))
    log(f"run: {sim.step_count:,} steps ({sim.time:.2f} s) in {t_run:.1f} s wall -> {out}; {info}")


def _fig(name, runs, out, **kw):
    from warpgran.viz.figures import make_figure

    t0 = time.perf_counter()
    try:
        fig = make_figure(name, runs, out=str(out), **kw)
    except Exception:
        log(f"fig {name}: FAILED")
        traceback.print_exc()
        return None
    extra = ""
    if getattr(fig, "fit", None) is not None:
        f = fig.fit
        extra = f" fit tan(theta_r) = {f.tan_theta_r:.4f} +/- {f.tan_theta_r_err:.2g}, beta = {f.beta:.3f} +/- {f.beta_err:.2g}"
    if getattr(fig, "theory", None) is not None:
        extra += f" theory T1 = {fig.theory.t1:.3g} s"
    if getattr(fig, "points", None) is not None:
        extra += " points " + "; ".join(f"{p.get('path', p['group'])}: T1 meas {p['t1_measured']:.3g} +/- "
                                        f"{p['t1_measured_err']:.2g}, pred {p['t1_predicted']:.3g} +/- "
                                        f"{p['t1_predicted_err']:.2g}" for p in fig.points)
    log(f"fig {name}: wrote {out} ({time.perf_counter() - t0:.1f} s){extra}")
    return fig


def cmd_plot(a):
    for n in a.figs.split(","):
        _fig(n, a.run, HERE / f"fig{n}_{a.tag}.png")


def cmd_fig6(a):
    _fig("6", a.run, HERE / f"fig6_{a.tag}.png")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--scene", default="chute_small")
    r.add_argument("--seed", type=int, default=None)
    r.add_argument("--sample-every", type=int, default=None,
                   help="steps between samples of a time-averaged profile (default: snapshots); must divide the "
                        "steps of --every")
    r.add_argument("--t-accel", type=float, default=12.0)
    r.add_argument("--t-decel", type=float, default=3.0)
    r.add_argument("--every", type=float, default=0.1)
    r.add_argument("--dy", type=float, default=1.0, help="bin height [d]")
    r.add_argument("--h5", required=True)
    r.add_argument("--device", default="cpu")
    r.add_argument("--youngs-modulus", type=float, default=None, help="soften the grains [Pa]")
    r.add_argument("--precision", choices=("float32", "mixed", "float64"), default=None)
    r.set_defaults(func=cmd_run)
    p = sub.add_parser("plot")
    p.add_argument("--run", action="append", required=True)
    p.add_argument("--tag", required=True)
    p.add_argument("--figs", default="2,3,4,5")
    p.set_defaults(func=cmd_plot)
    f = sub.add_parser("fig6")
    f.add_argument("--run", action="append", required=True)
    f.add_argument("--tag", default="small_medium")
    f.set_defaults(func=cmd_fig6)
    a = ap.parse_args()
    a.func(a)


if __name__ == "__main__":
    main()
