"""Command line: ``warpgran prepare | run | plot | export | verify | theory | scene-doc | rrd | study``.

Exit status: 0 success, 2 invalid input (scene, arguments, existing output),
3 the simulation failed (blow-up, neighbour overflow), 130 interrupted, 141 the reader of stdout went away
(``warpgran scene-doc | head``). New commands live in their own modules: ``prepare`` and ``run --from`` in
warpgran/workflow.py, ``export`` in warpgran/export.py, ``plot``/``rrd`` in viz/cli.py.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
from pathlib import Path

from .cli_common import (SOLVER_ENVIRONMENT, _err, add_solver_arguments, parse_overrides,  # noqa: F401 (re-exported)
                         solver_options)




class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2
        self.exit(2, f"warpgran: {message}\n")


def _estimate_output_bytes(scene, steps: int, n: int) -> int:
    every = scene.time.output_every or max(1, steps // 20)
    frames = steps // every + 2
    fb = 4 if scene.scene.precision == "float32" else 8  # mixed writes float64
    per_grain = fb * (2 * scene.dim + (1 if scene.dim == 2 else 3) + 1) + 4
    return frames * n * per_grain


def cmd_run(args) -> int:
    from . import scene as sc

    from .build import check_buildable

    try:
        scene = sc.load(args.scene)
        if args.set:
            scene = scene.replace(**parse_overrides(args.set))
        check_buildable(scene)
    except sc.SceneError as e:
        return _err(str(e))
    except ValueError as e:
        return _err(f"--set: {e}")
    if args.steps is not None and args.time is not None:
        return _err("give --steps or --time, not both")
    if args.steps is not None and args.steps < 0:
        return _err(f"--steps = {args.steps}: a number >= 0")
    if args.time is not None and not (args.time >= 0):
        return _err(f"--time = {args.time}: a number >= 0 [s]")
    if args.checkpoint_every is not None and args.checkpoint_every <= 0:
        return _err(f"--checkpoint-every = {args.checkpoint_every}: a number of steps > 0")
    out = Path(args.out) if args.out else None
    ckpt = Path(args.checkpoint) if args.checkpoint else (out.with_suffix(".ckpt.h5") if out else None)
    if args.resume and args.from_:
        return _err("give --resume or --from, not both (a resumed run continues from its checkpoint)")
    if args.resume:
        if ckpt is None or not ckpt.exists():
            return _err(f"--resume: no checkpoint {ckpt or '(give --out or --checkpoint)'}")
    elif out is not None and out.exists() and not args.force:
        return _err(f"output file {out} exists (use --force to overwrite, --resume to continue)")
    total = args.steps if args.steps is not None else (
        int(round(args.time / scene.dt)) if args.time is not None else scene.time.steps)
    for p in [x for x in (out, ckpt) if x is not None]:
        parent = p.resolve().parent
        if not parent.exists() or not os.access(parent, os.W_OK):
            return _err(f"output directory {parent} does not exist or is not writable")
    if args.dry_run:
        from .build import mobile_count

        print(f"warpgran: {args.scene}: valid; about {mobile_count(scene)} mobile grains, {total} steps, "
              f"dt {scene.dt:.4g} s")
        return 0

    import warp as wp

    from . import workflow
    from .simulation import Interrupted, SimulationError

    try:
        wp.get_device(args.device)
    except Exception:
        return _err(f"--device = {args.device!r}: not available here (devices: "
                    + ", ".join(str(d) for d in wp.get_devices()) + ")")
    try:
        options = solver_options(args)
    except ValueError as e:
        return _err(str(e))
    if args.resume:
        from .checkpoint import read_checkpoint, resume

        if read_checkpoint(ckpt)["scene"] != scene:
            return _err(f"--resume: checkpoint {ckpt} was written for a different scene")
        sim = resume(ckpt, device=args.device, scene=scene, solver_options=options)
    else:
        try:
            sim = workflow.make_simulation(scene, device=args.device, from_=args.from_, solver_options=options)
        except ValueError as e:
            return _err(str(e))  # names the file and what is wrong with it
    if (msg := workflow.check_end(total, sim, scene)) is not None:
        return _err(msg)
    if out is not None:
        need = _estimate_output_bytes(scene, total, sim.model.n)
        free = shutil.disk_usage(out.resolve().parent).free
        if need > free:
            return _err(f"output needs about {need / 1e9:.3g} GB, {free / 1e9:.3g} GB free on {out.resolve().parent}")
    steps = max(0, total - sim.step_count)
    writer = None
    if out is not None:
        writer = workflow.run_writer(out, sim, force=args.force, append=args.resume, contacts=args.contacts)
        if not args.resume:
            sim.output()  # the first frame (and profile)
    if getattr(args, "rrd", None):
        from viz import cli as viz_cli  # the Rerun writer needs the viz extra (rerun-sdk)

        try:
            viz_cli.attach_rrd(sim, args, force=args.force)
        except viz_cli.VizError as e:
            _close(sim, "failed")
            return _err(str(e))
    if ckpt is not None and args.checkpoint_every:
        from .checkpoint import CheckpointWriter

        sim.writers.append(CheckpointWriter(ckpt, every_steps=args.checkpoint_every))
    print(f"warpgran: {scene.scene.name}: {sim.model.n} grains ({sim.model.n_fixed} glued), dim {scene.dim}, "
          f"dt {scene.dt:.4g} s, steps {sim.step_count} -> {total} ({total * scene.dt:.4g} s) on {args.device}",
          file=sys.stderr)

    def on_signal(signum, frame):
        sim.stop_requested = signal.Signals(signum).name

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        sim.run(steps, progress=not args.quiet)
    except SimulationError as e:
        _close(sim, "failed")
        return _err(f"run failed: {e}" + (f"; frames so far are in {out}, the last good state in "
                                          f"{out.with_suffix('.lastgood.h5')}" if out else ""), 3)
    except Interrupted as e:
        _close(sim, "interrupted")
        return _err(f"interrupted: {e}; continue with --resume", 130 if "SIGINT" in str(e) else 143)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    _close(sim, "complete")
    ke = sim.kinetic_energy()
    print(f"warpgran: done: t = {sim.time:.6g} s, kinetic energy {ke:.6g} J" + (f", wrote {out}" if out else ""),
          file=sys.stderr)
    return 0


def _close(sim, status: str) -> None:
    from .writers import close_all

    close_all(sim.writers, status)


def cmd_verify(args) -> int:
    from .verify import run_all

    rows = run_all(device=args.device, only=args.only, progress=True)
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        checked = [r for r in rows if not r.get("reported")]
        w = max(len(r["case"]) for r in rows)
        print(f"{'case':<{w}}  {'simulated':>13}  {'analytic':>13}  {'rel.err':>9}  {'tol':>7}  ok")
        for r in checked:
            print(f"{r['case']:<{w}}  {r['simulated']:>13.6g}  {r['analytic']:>13.6g}  {r['rel_error']:>9.2e}  "
                  f"{r['tolerance']:>7.1e}  {'yes' if r['passed'] else 'NO'}")
        reported = [r for r in rows if r.get("reported")]
        if reported:
            print("\nreported (no independent reference; not counted as verified):")
            for r in reported:
                print(f"{r['case']:<{w}}  {r['simulated']:>13.6g}  {r['note']}")
    return 0 if all(r["passed"] for r in rows if not r.get("reported")) else 1


def cmd_scene_doc(args) -> int:
    from .scene import schema_markdown

    print(schema_markdown())
    return 0


def make_parser() -> argparse.ArgumentParser:
    from . import __version__, export, workflow

    p = _Parser(prog="warpgran", description="Granular-flow DEM in NVIDIA Warp (Parez et al. 2016 chute flows)")
    p.add_argument("--version", action="version", version=f"warpgran {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    workflow.register(sub)

    r = sub.add_parser("run", help="run a scene")
    r.add_argument("scene", help="scene TOML file or packaged scene name (e.g. paper_fig2)")
    r.add_argument("--device", default="cpu", help="cpu or cuda:0")
    r.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a scene key (TOML value), e.g. --set material.youngs_modulus=1e8 (repeatable)")
    r.add_argument("--steps", type=int, help="steps to run (default: time.steps of the scene)")
    r.add_argument("--time", type=float, help="simulated time to run [s]")
    r.add_argument("--out", help="HDF5 output file")
    r.add_argument("--force", action="store_true", help="overwrite an existing output file")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--checkpoint", help="checkpoint file (default: OUT with suffix .ckpt.h5)")
    r.add_argument("--checkpoint-every", type=int, help="steps between checkpoints")
    r.add_argument("--resume", action="store_true", help="continue from the checkpoint, appending to --out")
    r.add_argument("--dry-run", action="store_true", help="validate the scene and the paths, run nothing")
    workflow.add_run_arguments(r)
    add_solver_arguments(r)
    try:
        from viz import cli as viz_cli  # light: imports neither rerun nor matplotlib

        viz_cli.add_rrd_arguments(r)
    except ImportError:
        viz_cli = None
    r.set_defaults(func=cmd_run)

    v = sub.add_parser("verify", help="run the verification cases against analytic results")
    v.add_argument("--json", action="store_true")
    v.add_argument("--device", default="cpu")
    v.add_argument("--only", help="substring of the case names to run")
    v.set_defaults(func=cmd_verify)

    d = sub.add_parser("scene-doc", help="print the scene reference (every key, default, unit, range)")
    d.set_defaults(func=cmd_scene_doc)

    st = sub.add_parser("study", add_help=False, prefix_chars="+",  # its options: studies.sweep (imported on use)
                        help="run a sweep of chute flows from a TOML spec and analyse it (warpgran study --help)")
    st.add_argument("args", nargs="*")
    st.set_defaults(func=lambda a: __import__("studies.sweep", fromlist=["main"]).main(a.args))

    from .theory import cli as theory_cli

    theory_cli.register(sub)
    if viz_cli is not None:
        viz_cli.register(sub)
    export.register(sub)
    return p


def main(argv=None) -> int:
    from .workflow import call_guarded, configure_logging

    args = make_parser().parse_args(argv)
    configure_logging(quiet=bool(getattr(args, "quiet", False)))
    return call_guarded(args.func, args)


if __name__ == "__main__":
    sys.exit(main())
