"""The paper's flow (Parez et al. 2016, h = 96 d, 17 deg) in numbers: summaries of run files, seed averages and
the table of every paper number against the measured one (warpgran.analysis; CPU, seconds).

    # one run (profiles file of make_small_figures.py run / chute.record + its .json with v(t)):
    python -m warpgran.studies.paper_flow summarize RUN.h5 --out RUN.summary.json [--label seed1]
    # several seeds: mean +/- std over seeds
    python -m warpgran.studies.paper_flow combine S1.json S2.json S3.json S4.json --out combined.json
    # the table (markdown), with the steady flows at several slopes and the tilt protocol if measured
    python -m warpgran.studies.paper_flow table combined.json [--steady ST17.json ST18.json ST19.json ST20.json]
                                                      [--repose repose.json] --out table.md

``summarize`` reads the profiles with ``warpgran.profiles.load_profiles`` and, where ``RUN.json`` beside the
file holds ``times`` and ``mean_velocity`` (written by ``docs/figures/make_small_figures.py run``), uses that
v(t) for T1; else the mass-weighted mean of the profiles. ``--steady`` summaries are of runs from rest at one
slope each (their steady I_inf, the "steady" mu(I) estimator); ``--repose`` a JSON with theta_static and
theta_dynamic [deg] (``chute.angle_of_repose``).
"""

import argparse
import json
import sys
from pathlib import Path


def cmd_summarize(a) -> int:
    from warpgran import analysis as an
    from warpgran import profiles as pf

    r = pf.read_profiles(a.run)
    profiles = pf.profiles_from_arrays(r)
    info = Path(a.run).with_suffix(".json")
    kw = {}
    if info.exists():
        meta = json.loads(info.read_text())
        if "times" in meta and "mean_velocity" in meta:
            kw = dict(times=meta["times"], mean_velocity_series=meta["mean_velocity"])
    g = float(r["scene"].get("gravity", {}).get("g", 9.81))
    sm = an.summarize_run(profiles, g=g, label=a.label or Path(a.run).stem, **kw)
    sm["source"] = {"profiles": str(a.run), "mean_velocity": str(info) if kw else "profiles (mass-weighted)"}
    an.write_summary(a.out, sm)
    print(f"paper_flow: wrote {a.out}")
    return 0


def cmd_combine(a) -> int:
    from warpgran import analysis as an

    sums = [json.loads(Path(p).read_text()) for p in a.summaries]
    an.write_summary(a.out, an.combine_seeds(sums))
    print(f"paper_flow: wrote {a.out} ({len(sums)} seeds)")
    return 0


def cmd_table(a) -> int:
    from warpgran import analysis as an

    summary = json.loads(Path(a.summary).read_text())
    steady = an.steady_estimator([json.loads(Path(p).read_text()) for p in a.steady]) if a.steady else None
    repose = json.loads(Path(a.repose).read_text()) if a.repose else None
    table = an.paper_table(summary, steady=steady, repose=repose)
    if a.out:
        Path(a.out).write_text(table)
        print(f"paper_flow: wrote {a.out}")
    else:
        print(table, end="")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("summarize", help="one run's profiles -> summary JSON")
    s.add_argument("run")
    s.add_argument("--out", required=True)
    s.add_argument("--label", default=None)
    s.set_defaults(fn=cmd_summarize)
    c = sub.add_parser("combine", help="summaries of several seeds -> mean +/- std over seeds")
    c.add_argument("summaries", nargs="+")
    c.add_argument("--out", required=True)
    c.set_defaults(fn=cmd_combine)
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
