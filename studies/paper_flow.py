"""The paper's flow (Parez et al. 2016, h = 96 d, 17 deg) in numbers: summaries of run files, seed averages and
the table of every paper number against the measured one (warpgran.analysis; CPU, seconds).

    # the runs, batched on one device (4 seeds of the paper's 17 -> 0 deg flow, steady flows at 18-20 deg):
    python -m warpgran.studies.paper_flow batch --device cuda:0 --out DIR [--seeds 1,2,3,4] [--steady 18,19,20]
                                                [--precision mixed] [--wall-limit S] [--scheme fused]
    # one run (profiles file of make_small_figures.py run / chute.record + its .json with v(t)):
    python -m warpgran.studies.paper_flow summarize RUN.h5 --out RUN.summary.json [--label seed1]
    # several seeds: mean +/- std over seeds
    python -m warpgran.studies.paper_flow combine S1.json S2.json S3.json S4.json --out combined.json
    # the tilt runs (batch --tilt-rates 0.1,0.2): their summaries -> theta_sr, theta_r for the table
    python -m warpgran.studies.paper_flow repose tiltup_*.summary.json tiltdown_*.summary.json --out repose.json
    # two sets of seeds (e.g. float64 against mixed): difference of the means in standard errors, per quantity
    python -m warpgran.studies.paper_flow compare f64/combined.json mixed/combined.json --names float64,mixed \
        --out compare.md
    # the table (markdown), with the steady flows at several slopes and the tilt protocol if measured
    python -m warpgran.studies.paper_flow table combined.json [--steady ST17.json ST18.json ST19.json ST20.json]
                                                      [--repose repose.json] --out table.md

``batch`` runs the paper's scene (``scenes/paper_fig2.toml``: h = 96 d, d = 0.1 m, E = 1.31e10 Pa, 17 deg for
``--t-accel`` s then 0 deg for ``--t-decel`` s) for each seed, and one run from rest at each ``--steady`` slope
(seed 1, constant slope, ``--t-accel`` s), per ``--tilt-rates`` rate the tilt protocol as two fixed ramps of the
slope (``TILT_UP``: from rest; ``TILT_DOWN``: lowered after ``--tilt-hold`` s of flow), all in one ``warpgran.batch`` (one launch per step for every scene),
profiles every ``--every`` s in bins of ``--dy`` d, each the time average of the samples taken every chunk of
the interval (not a snapshot). It writes ``DIR/<name>/profiles.h5``, ``DIR/<name>/vbar.npz`` (times,
vbar: the device's sum(m v_x)/sum(m) every ``--every`` s), ``DIR/<name>/profiles.json`` (the run's status, steps,
wall time) and
``DIR/batch.json``; a rerun continues from ``DIR/work/batch.ckpt.npz`` (``--wall-limit``). Exit status: 0 every
run done, 3 some failed or left incomplete, 2 a batch checkpoint or prepared state that cannot be used (named),
4 another ``batch`` writes DIR (``DIR/paper_flow.lock`` names it).

``summarize`` reads the profiles with ``warpgran.profiles.load_profiles`` and, where ``RUN.json`` beside the
file holds ``times`` and ``mean_velocity`` (written by ``docs/figures/make_small_figures.py run``), or else
``vbar.npz`` beside it (the batch route), uses that v(t) for T1; else the mass-weighted mean of the profiles. ``--steady`` summaries are of runs from rest at one
slope each (their steady I_inf, the "steady" mu(I) estimator); ``--repose`` a JSON with theta_static and
theta_dynamic [deg] (``chute.angle_of_repose``).
"""

import argparse
import json
import sys
from pathlib import Path


# The tilt protocol as fixed slope schedules (``gravity.schedule = "ramp"``), batched with the flows: a layer at rest
# raised from TILT_UP's first slope to its second (theta_sr: where it starts to flow), and a layer that flows at
# TILT_DOWN's first slope for ``tilt_hold`` s (about 3.6 T1 at h = 96 d: near its steady state), then lowered to its
# second (theta_r: where it stops). The paper's angles, 17 and 14 deg, lie inside both ranges. The raise starts at
# 10 deg: a layer released at 14 deg (the first card run, float64, 2026-12-24) crept at 0.1-0.7 m/s from its first
# second on, so a ramp from 14 deg only bounds theta_sr (analysis.tilt_summary ``at_start``); ``--tilt-up-start``
# sets the start (14 to continue that run's checkpoint).
TILT_UP = (10.0, 20.0)  # [deg]
TILT_DOWN = (17.0, 10.0)  # [deg]


def batch_cases(*, seeds, steady, out, h: float = 96.0, t_accel: float = 160.0, t_decel: float = 15.0,
                every: float = 1.0, precision: str = "mixed", youngs_modulus: float | None = None,
                tilt_rates=(), tilt_hold: float = 120.0, tilt_up_start: float = TILT_UP[0],
                tilt_directions=("up", "down")) -> list[dict]:
    """The cases of ``batch`` (``warpgran.batch.run_batch``): the paper's flow per seed (theta 17 deg for
    ``t_accel`` [s], then 0 deg for ``t_decel`` [s]), a constant-slope run per ``steady`` slope [deg], and per
    ``tilt_rates`` rate [deg/s] the two tilt runs (seed 1): ``tiltup`` from rest at ``tilt_up_start`` [deg] raised
    at that rate to TILT_UP[1], ``tiltdown`` at TILT_DOWN[0] for ``tilt_hold`` [s], then lowered at that rate to
    TILT_DOWN[1]; ``tilt_directions`` ("up", "down" or both) says which of the two."""
    bad = set(tilt_directions) - {"up", "down"}
    if bad:
        raise ValueError(f"batch_cases: tilt_directions {sorted(bad)}: the directions are 'up' and 'down'")
    out = Path(out)
    base = dict(h=float(h), d=0.1, youngs_modulus=youngs_modulus, precision=precision, every=float(every))
    seed1 = int(seeds[0]) if seeds else 1
    cases = []
    for sd in seeds:
        c = dict(base, theta=17.0, seed=int(sd), duration=float(t_accel + t_decel), kind="flow",
                 overrides={"gravity": {"schedule": "step", "theta_end": 0.0, "t_switch": float(t_accel)}})
        cases.append(c)
    for th in steady:
        cases.append(dict(base, theta=float(th), seed=seed1, duration=float(t_accel), kind="steady"))
    for r in tilt_rates:
        r = float(r)
        (u0, u1), (d0, d1) = (float(tilt_up_start), TILT_UP[1]), TILT_DOWN
        if "up" in tilt_directions:
            cases.append(dict(base, theta=u0, seed=seed1, duration=abs(u1 - u0) / r, kind="tiltup", rate=r,
                              overrides={"gravity": {"schedule": "ramp", "theta_end": u1, "t_switch": 0.0,
                                                     "ramp_rate": r}}))
        if "down" in tilt_directions:
            cases.append(dict(base, theta=d0, seed=seed1, duration=float(tilt_hold) + abs(d0 - d1) / r,
                              kind="tiltdown", rate=r, overrides={"gravity": {"schedule": "ramp", "theta_end": d1,
                                                                             "t_switch": float(tilt_hold),
                                                                             "ramp_rate": r}}))
    from warpgran.batch import case_name

    for c in cases:
        kind = c.pop("kind")
        rate = f"_r{c['rate']:g}" if "rate" in c else ""
        c.pop("rate", None)
        c["name"] = f"{kind}_{case_name(c)}{rate}_{precision}"
        c["run_dir"] = str(out / c["name"])
    return cases


def cmd_batch(a) -> int:
    import time

    from warpgran import cli_common
    from warpgran.batch import run_batch
    from warpgran.paths import write_json

    seeds = [int(x) for x in a.seeds.split(",") if x]
    steady = [float(x) for x in a.steady.split(",") if x]
    tilt = [float(x) for x in a.tilt_rates.split(",") if x]
    cases = batch_cases(seeds=seeds, steady=steady, out=a.out, h=a.h, t_accel=a.t_accel, t_decel=a.t_decel,
                        every=a.every, precision=a.precision, youngs_modulus=a.youngs_modulus, tilt_rates=tilt,
                        tilt_hold=a.tilt_hold, tilt_up_start=a.tilt_up_start,
                        tilt_directions=tuple(x for x in a.tilt_directions.split(",") if x))
    t0, last = time.perf_counter(), [0.0]

    def progress(b):
        if isinstance(b, str):
            print(f"paper_flow: {b}", file=sys.stderr)
            return
        now = time.perf_counter()
        if now - last[0] > 30.0:
            last[0] = now
            print(f"paper_flow: t = {b.time:.2f} s, {len(b.running)} running, {now - t0:.0f} s", file=sys.stderr)

    from warpgran.checkpoint import CheckpointError
    from warpgran.paths import LockedError, RunLock

    Path(a.out).mkdir(parents=True, exist_ok=True)
    lock = RunLock([Path(a.out) / "paper_flow.lock"])  # one writer of DIR at a time
    try:
        lock.acquire()
    except LockedError as e:
        print(f"paper_flow: {e}", file=sys.stderr)
        return 4
    try:
        rows = run_batch(cases, device=a.device, workdir=Path(a.out) / "work", progress=progress,
                         wall_limit=a.wall_limit, profile_every=1, dy=a.dy * cases[0]["d"],
                         solver_options=cli_common.solver_options(a))
    except CheckpointError as e:  # a corrupt or foreign batch checkpoint or prepared state: named, nothing run
        print(f"paper_flow: {e}", file=sys.stderr)
        return 2
    finally:
        lock.release()
    for c, r in zip(cases, rows):
        meta = {"mean_velocity_file": "vbar.npz", "mean_velocity_estimator":
                "sum(m v_x)/sum(m) over the scene's mobile grains, on the device, every sample",
                **{k: r[k] for k in ("status", "message", "n_grains", "n_mobile", "steps", "wall_s", "dt", "h_base",
                                     "device", "batch_size", "batch_grains")},
                "case": {k: v for k, v in c.items() if k != "run_dir"}}
        write_json(Path(c["run_dir"]) / "profiles.json", meta)
    table = [dict(name=c["name"], status=r["status"], message=r["message"], steps=r["steps"], wall_s=r["wall_s"])
             for c, r in zip(cases, rows)]
    write_json(Path(a.out) / "batch.json", table)
    for t in table:
        print(f"{t['name']:48s} {t['status']:10s} {t['steps']:>10d} steps {t['wall_s']:8.1f} s {t['message'] or ''}")
    return 0 if all(t["status"] == "done" for t in table) else 3


def cmd_summarize(a) -> int:
    from warpgran import analysis as an
    from warpgran import profiles as pf

    r = pf.read_profiles(a.run)
    profiles = pf.profiles_from_arrays(r)
    import numpy as np

    info = Path(a.run).with_suffix(".json")
    vbar = Path(a.run).parent / "vbar.npz"  # written by warpgran.batch.run_batch (the batch route)
    kw = {}
    if info.exists():
        meta = json.loads(info.read_text())
        if "times" in meta and "mean_velocity" in meta:
            kw = dict(times=meta["times"], mean_velocity_series=meta["mean_velocity"])
    if not kw and vbar.exists():
        with np.load(vbar) as z:
            kw = dict(times=z["times"].tolist(), mean_velocity_series=z["vbar"].tolist())
        info = vbar
    grav = r["scene"].get("gravity", {})
    g = float(grav.get("g", 9.81))
    if grav.get("schedule") == "ramp":  # a tilt run: the angle at which it starts or stops, not a transient
        from warpgran.scene import slope_at

        if "times" not in kw:
            raise SystemExit(f"paper_flow summarize: {a.run}: a tilt run needs its v(t) (vbar.npz beside it)")
        t = np.asarray(kw["times"], float)
        # the layer's thickness and bulk solid fraction, medians over the profiles: the inertial-number thresholds
        h = float(np.median([p.thickness for p in profiles]))
        bulk = [np.asarray(p.solid_fraction, float)[an.bulk_mask(p.depth, p.thickness, p.d)] for p in profiles]
        bulk = [float(np.mean(b[np.isfinite(b)])) for b in bulk if np.isfinite(b).any()]
        s = float(np.median(bulk)) if bulk else None  # None: no solid fraction, the velocity threshold alone
        tilt = an.tilt_summary(t, kw["mean_velocity_series"], [slope_at(grav, x) for x in t],
                               d=float(r["scene"]["grains"]["diameter"]), g=g, t_ramp=float(grav.get("t_switch", 0.0)),
                               h=h, s=s)
        an.write_summary(a.out, {"format": an.SUMMARY_FORMAT, "label": a.label or Path(a.run).stem, "tilt": tilt,
                                 "source": {"mean_velocity": str(info)}})
        print(f"paper_flow: wrote {a.out}")
        return 0
    if grav.get("schedule") == "step" and grav.get("t_switch") is not None:
        kw["t_switch"] = float(grav["t_switch"])  # the slope is lowered then: the deceleration is summarised too
    sm = an.summarize_run(profiles, g=g, label=a.label or Path(a.run).stem, **kw)
    sm["source"] = {"profiles": str(a.run), "mean_velocity": str(info) if kw else "profiles (mass-weighted)"}
    an.write_summary(a.out, sm)
    print(f"paper_flow: wrote {a.out}")
    return 0


def cmd_repose(a) -> int:
    """The tilt runs' summaries -> the table's --repose file (the angles at the slowest rate, all rates listed)."""
    from warpgran import analysis as an

    tilts = [json.loads(Path(p).read_text()).get("tilt") for p in a.summaries]
    an.write_summary(a.out, an.repose_from_tilts([t for t in tilts if t]))
    print(f"paper_flow: wrote {a.out}")
    return 0


def cmd_combine(a) -> int:
    from warpgran import analysis as an

    sums = [json.loads(Path(p).read_text()) for p in a.summaries]
    an.write_summary(a.out, an.combine_seeds(sums))
    print(f"paper_flow: wrote {a.out} ({len(sums)} seeds)")
    return 0


def cmd_compare(a) -> int:
    """Two combined summaries (e.g. float64 and mixed precision, four seeds each) -> the difference table."""
    from warpgran import analysis as an

    sets = [json.loads(Path(p).read_text()) for p in (a.a, a.b)]
    names = tuple(a.names.split(",")) if a.names else (Path(a.a).stem, Path(a.b).stem)
    if len(names) != 2:
        raise SystemExit(f"paper_flow compare: --names takes two names, got {a.names!r}")
    rows = an.compare_seed_sets(*sets)
    if not rows:
        raise SystemExit(f"paper_flow compare: {a.a} and {a.b} share no quantity of analysis.COMPARE_KEYS")
    table = an.compare_table(rows, names=names)
    if a.out:
        an.write_summary(Path(a.out).with_suffix(".json"), {"names": list(names), "rows": rows})
        _write_text(a.out, table)
        print(f"paper_flow: wrote {a.out}")
    else:
        print(table, end="")
    return 0


def cmd_table(a) -> int:
    from warpgran import analysis as an

    summary = json.loads(Path(a.summary).read_text())
    steady = an.steady_estimator([json.loads(Path(p).read_text()) for p in a.steady]) if a.steady else None
    repose = json.loads(Path(a.repose).read_text()) if a.repose else None
    table = an.paper_table(summary, steady=steady, repose=repose)
    if a.out:
        _write_text(a.out, table)
        print(f"paper_flow: wrote {a.out}")
    else:
        print(table, end="")
    return 0


def _write_text(path, text: str) -> None:
    """A table written atomically (``warpgran.paths.atomic_file``): a reader never sees half of it."""
    from warpgran.paths import atomic_file

    with atomic_file(path) as fh:
        fh.write(text.encode())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("batch", help="the paper's flow per seed and steady flows, batched on one device")
    b.add_argument("--out", required=True, type=Path)
    b.add_argument("--device", default="cpu")
    b.add_argument("--seeds", default="1,2,3,4")
    b.add_argument("--steady", default="18,19,20", help="slopes [deg] of the steady runs ('' for none)")
    b.add_argument("--h", type=float, default=96.0, help="layer thickness [d] (the paper: 96)")
    b.add_argument("--t-accel", type=float, default=160.0, help="[s] at 17 deg (the steady runs: their length)")
    b.add_argument("--t-decel", type=float, default=15.0, help="[s] at 0 deg after t-accel")
    b.add_argument("--tilt-rates", default="", help="tilt protocol rates [deg/s], e.g. 0.1,0.2: per rate a layer "
                                                    "raised from rest (theta_sr) and one lowered from a flow (theta_r)")
    b.add_argument("--tilt-hold", type=float, default=120.0, help="[s] of flow at 17 deg before the lowering")
    b.add_argument("--tilt-up-start", type=float, default=TILT_UP[0],
                   help=f"[deg] where the raise starts (default {TILT_UP[0]:g}; 14 continues the checkpoint of 2026-12-24)")
    b.add_argument("--tilt-directions", default="up,down",
                   help="which tilt runs per rate: up (raised from rest), down (lowered from a flow), or both")
    b.add_argument("--every", type=float, default=1.0, help="profile and v(t) interval [s]")
    b.add_argument("--dy", type=float, default=2.0, help="profile bin height [d]")
    b.add_argument("--precision", choices=("float32", "mixed", "float64"), default="mixed")
    b.add_argument("--youngs-modulus", type=float, default=None, help="[Pa] (default: the scene's, quartz)")
    b.add_argument("--wall-limit", type=float, default=None, help="[s]; a rerun continues")
    from warpgran import cli_common

    cli_common.add_solver_arguments(b)
    b.set_defaults(fn=cmd_batch)
    s = sub.add_parser("summarize", help="one run's profiles -> summary JSON")
    s.add_argument("run")
    s.add_argument("--out", required=True)
    s.add_argument("--label", default=None)
    s.set_defaults(fn=cmd_summarize)
    c = sub.add_parser("combine", help="summaries of several seeds -> mean +/- std over seeds")
    c.add_argument("summaries", nargs="+")
    c.add_argument("--out", required=True)
    c.set_defaults(fn=cmd_combine)
    rp = sub.add_parser("repose", help="tilt runs' summaries -> the table's --repose file (theta_sr, theta_r)")
    rp.add_argument("summaries", nargs="+")
    rp.add_argument("--out", required=True)
    rp.set_defaults(fn=cmd_repose)
    cp = sub.add_parser("compare", help="two combined summaries (e.g. float64, mixed) -> their difference table")
    cp.add_argument("a", help="combined summary A (paper_flow combine)")
    cp.add_argument("b", help="combined summary B")
    cp.add_argument("--names", default=None, help="A,B as the table names them (default: the file names)")
    cp.add_argument("--out", default=None, help="markdown table (and its rows as .json beside it)")
    cp.set_defaults(fn=cmd_compare)
    t = sub.add_parser("table", help="markdown table of the paper's numbers against the measured ones")
    t.add_argument("summary")
    t.add_argument("--steady", nargs="*", default=[])
    t.add_argument("--repose", default=None)
    t.add_argument("--out", default=None)
    t.set_defaults(fn=cmd_table)
    a = ap.parse_args(argv)
    return a.fn(a)


if __name__ == "__main__":
    sys.exit(main())
