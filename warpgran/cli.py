"""Command line: ``warpgran prepare | run | plot | export | verify | theory | scene-doc | rrd | study``.

Exit status (``EXIT_CODES``; also in ``warpgran --help`` and the README): every failure is one line on stderr
starting with ``warpgran:``. New commands live in their own modules: ``prepare`` and ``run --from`` in
warpgran/workflow.py, ``export`` in warpgran/export.py, ``plot``/``rrd`` in warpgran.viz.cli (viz/cli.py), ``study``
in warpgran.studies.sweep (studies/sweep.py); every file they write is planned by warpgran/paths.py. What they share
(the one-line error, --set, the scene argument, the memory check, the solver's options from flags and the
environment) is in warpgran/cli_common.py, which imports none of them.

Layers: this module imports nothing of ``warpgran.viz`` or ``warpgran.studies`` up front. The commands and options
that live there are named in ``EXTENSIONS`` (module, hook, one-line help) and imported only when used: ``warpgran
plot`` and ``warpgran rrd`` load ``warpgran.viz.cli`` when they are the command; ``warpgran run`` loads its
``--rrd`` options only when an argument names one of them (or asks for --help); ``warpgran study`` imports
``warpgran.studies.sweep`` in its handler. A ``warpgran run`` without --rrd never imports ``warpgran.viz`` (nor
rerun-sdk or matplotlib, which need not be installed).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import shutil
import signal
import sys
from typing import NamedTuple

# shared with workflow.py and export.py, which import them from cli_common (no cli <-> workflow/export cycle)
from .cli_common import (SOLVER_ENVIRONMENT, _check_memory, _err, _load_scene, exit_epilog,  # noqa: F401 (re-exported)
                         add_solver_arguments, parse_overrides, scene_path, solver_options)

EXIT_CODES = {
    0: "success (a run: every requested step done, the run file marked complete)",
    1: "verify: a case missed its tolerance; rrd --screenshot: no renderer; study: a run failed, or the analysis "
       "found nothing to analyse",
    2: "invalid input, nothing written: scene, flags, paths (collisions, links, existing files without --force), "
       "unreadable/corrupt/foreign checkpoint, run file or prepared state (--resume, --from, export, plot, rrd; "
       "study: a batch checkpoint or prepared state, named: delete it to restart that batch)",
    3: "the simulation failed (blow-up, neighbour overflow, also at step 0): the run file is marked failed, "
       "its last good state is in OUT.lastgood.h5; prepare: not at rest in --max-time; study: runs left "
       "incomplete by --wall-limit (run it again to continue)",
    4: "another warpgran process is writing the same output (run, prepare, export, or study directory; its pid is "
       "named); nothing written",
    5: "not enough memory (refused before allocating) or disk space / an I/O error while writing: the run file "
       "is marked failed where it could be, no temporary file is left",
    70: "internal error (a bug: please report it; WARPGRAN_TRACEBACK=1 shows the traceback)",
    130: "interrupted by SIGINT (Ctrl-C): the run file is marked interrupted; with --out a checkpoint was "
         "written: continue with --resume (a study: run it again)",
    141: "the reader of stdout went away (warpgran scene-doc | head): nothing more is printed",
    143: "terminated by SIGTERM: as 130",
}
MAX_STEPS = 2**62  # the device step counter is an int64


def _exit_epilog() -> str:
    return exit_epilog(EXIT_CODES)


class Extension(NamedTuple):
    """A command, or options of an engine command, defined in a layer above the engine (``module``, imported only
    when used): ``hook(parser)`` adds the arguments (and, for a command, ``func``) to the command's parser."""

    module: str
    hook: str
    help: str | None = None  # a command's one-line help in ``warpgran --help`` (without importing ``module``)
    options: tuple = ()  # options of an engine command: loaded when an argument names one (or asks for --help)


EXTENSIONS = {
    "plot": Extension("warpgran.viz.cli", "add_plot_arguments",
                      help="figures 2-6 of Parez et al. (2016) from run files with /profiles"),
    "rrd": Extension("warpgran.viz.cli", "add_rrd_command_arguments",
                     help="write a Rerun recording (.rrd) of a run file"),
    "run --rrd": Extension("warpgran.viz.cli", "add_rrd_arguments",
                           options=("--rrd", "--rrd-every", "--rrd-theta-r", "--rrd-beta", "--rrd-slice",
                                    "--rrd-slice-z")),
}


def _names_option(args, options) -> bool:
    """True if a command's arguments ``args`` give one of ``options``, or an abbreviation argparse may take for
    one (``--rrd-ev``), or ask for --help (``-h``, ``--he``)."""
    for a in args:
        if a == "--":
            return False
        opt = a.split("=", 1)[0]
        if opt == "-h" or (len(opt) > 2 and opt.startswith("--") and any(o.startswith(opt) for o in
                                                                          (*options, "--help"))):
            return True
    return False


class _Parser(argparse.ArgumentParser):
    """One-line errors (exit 2); ``extensions``: the ``Extension``s of this (sub)command, loaded on use."""

    def __init__(self, *args, extensions=(), **kwargs):
        super().__init__(*args, **kwargs)
        self.extensions = list(extensions)

    def error(self, message):  # one line, exit 2
        self.exit(2, f"warpgran: {message}\n")

    def load_extensions(self, args) -> None:
        """Import the extensions that this command's arguments ``args`` use (a command's own: always) and let each
        add its arguments; each is loaded once."""
        for ext in list(self.extensions):
            if ext.options and not _names_option(args, ext.options):
                continue
            self.extensions.remove(ext)
            try:
                hook = getattr(importlib.import_module(ext.module), ext.hook)
            except (ImportError, AttributeError) as e:
                self.error(f"{self.prog}: needs {ext.module}.{ext.hook}, which cannot be imported here ({e})")
            hook(self)


class _Subcommands(argparse._SubParsersAction):
    """argparse's subcommands, which load the chosen command's extensions (``_Parser.load_extensions``) before
    it parses its arguments."""

    def __call__(self, parser, namespace, values, option_string=None):
        chosen = self._name_parser_map.get(values[0])
        if isinstance(chosen, _Parser):
            chosen.load_extensions(values[1:])
        super().__call__(parser, namespace, values, option_string)


def _estimate_output_bytes(scene, steps: int, n: int) -> int:
    every = scene.time.output_every or max(1, steps // 20)
    frames = steps // every + 2
    fb = 4 if scene.scene.precision == "float32" else 8  # mixed writes float64
    per_grain = fb * (2 * scene.dim + (1 if scene.dim == 2 else 3) + 1) + 4
    return frames * n * per_grain


def _total_steps(args, scene) -> int:
    """Steps the run ends at; raises ValueError (one line) for flags out of range."""
    if args.steps is not None and args.time is not None:
        raise ValueError("give --steps or --time, not both")
    if args.steps is not None and not 0 <= args.steps <= MAX_STEPS:
        raise ValueError(f"--steps = {args.steps}: a number of steps from 0 to {MAX_STEPS}")
    if args.time is not None and not (math.isfinite(args.time) and args.time >= 0):
        raise ValueError(f"--time = {args.time}: a finite number >= 0 [s]")
    if args.checkpoint_every is not None and not 0 < args.checkpoint_every <= MAX_STEPS:
        raise ValueError(f"--checkpoint-every = {args.checkpoint_every}: a number of steps > 0")
    total = args.steps if args.steps is not None else (
        int(round(args.time / scene.dt)) if args.time is not None else scene.time.steps)
    if total > MAX_STEPS:
        raise ValueError(f"--time = {args.time} s is {total:.3g} steps of {scene.dt:.3g} s: more than the "
                         f"{MAX_STEPS} a run can count")
    return total


def cmd_run(args) -> int:
    from . import scene as sc
    from .checkpoint import CheckpointError
    from .io import RunFileError
    from .paths import LockedError, PathError, RunLock, plan_run

    try:
        scene = _load_scene(args)
        total = _total_steps(args, scene)
        options = solver_options(args)  # --scheme/--cell-list/--no-graph over WARPGRAN_* (ValueError naming it)
        if args.resume and args.from_:
            raise ValueError("give --resume or --from, not both (a resumed run continues from its checkpoint)")
        plan = plan_run(scene=scene_path(args.scene), out=args.out, checkpoint=args.checkpoint,
                        rrd=getattr(args, "rrd", None), checkpoint_every=args.checkpoint_every, resume=args.resume,
                        force=args.force, inputs={"the prepared state (--from)": args.from_} if args.from_ else None)
        if getattr(args, "rrd", None):  # the --rrd options were loaded (EXTENSIONS["run --rrd"])
            from .viz import cli as viz_cli  # the Rerun writer needs the viz extra (rerun-sdk)

            viz_cli.check_rrd_arguments(args)
    except (sc.SceneError, ValueError) as e:  # PathError and viz's VizError are ValueErrors
        return _err(str(e))
    if not args.device.startswith("cpu"):
        import warp as wp

        wp.config.log_level = wp.LOG_WARNING
        try:
            wp.get_device(args.device)
        except Exception:
            return _err(f"--device = {args.device!r}: not available here (devices: "
                        + ", ".join(str(d) for d in wp.get_devices()) + ")")
    elif args.device != "cpu":
        return _err(f"--device = {args.device!r}: cpu or cuda:N")
    try:
        need, free = _check_memory(scene, args.device)
    except MemoryError as e:
        return _err(str(e), 5)
    if args.resume:
        from .checkpoint import read_checkpoint

        try:
            ck = read_checkpoint(plan.checkpoint)
            if ck["scene"] != scene:
                raise CheckpointError(f"--resume: checkpoint {plan.checkpoint} was written for a different scene "
                                      f"(give the scene file and --set options of the run that wrote it)")
            step0 = int(ck["attrs"]["step"])
            from types import SimpleNamespace

            from .workflow import check_end

            if (msg := check_end(total, SimpleNamespace(step_count=step0, time=float(ck["attrs"]["time"])),
                                 scene)) is not None:
                raise CheckpointError(f"{msg} (checkpoint {plan.checkpoint})")
            if plan.out is not None and plan.out.exists():
                from .io import check_resume_target

                check_resume_target(plan.out, run_id=str(ck["attrs"]["run_id"]), scene=scene, step=step0)
        except (CheckpointError, RunFileError) as e:
            return _err(str(e))
        del ck
    if args.dry_run:
        from .build import base_count, mobile_count

        try:
            with RunLock(plan.locks):
                pass
        except LockedError as e:
            return _err(str(e), 4)
        except PathError as e:
            return _err(str(e))
        mem = f"memory about {need / 1e6:.3g} MB" + (f" of {free / 1e9:.3g} GB available" if free else "")
        print(f"warpgran: {args.scene}: valid; about {mobile_count(scene)} mobile and {base_count(scene)} glued "
              f"grains, {total} steps, dt {scene.dt:.4g} s, {mem}; writes {plan.describe()}")
        return 0
    try:
        with RunLock(plan.locks):
            return _run(args, scene, plan, total, options)
    except LockedError as e:
        return _err(str(e), 4)
    except PathError as e:
        return _err(str(e))


def _run(args, scene, plan, total: int, options) -> int:
    """The run itself, under the writer lock (see cmd_run); ``options``: the ``SolverOptions`` of the command."""
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no init banner or module-load lines on stdout
    from . import workflow
    from .checkpoint import CheckpointError, CheckpointWriter
    from .io import RunFileError
    from .simulation import Interrupted, SimulationError
    from .writers import close_all

    out, ckpt = plan.out, plan.checkpoint
    viz_errors: tuple = ()
    if getattr(args, "rrd", None):
        from .viz.figures import VizError

        viz_errors = (VizError,)
    caught: list[str] = []
    sim = None

    def on_signal(signum, frame):
        caught.append(signal.Signals(signum).name)
        if sim is not None:
            sim.stop_requested = caught[0]

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            if args.resume:
                from .checkpoint import resume

                sim = resume(ckpt, device=args.device, scene=scene, solver_options=options)
            else:
                sim = workflow.make_simulation(scene, device=args.device, from_=args.from_, solver_options=options)
        except (CheckpointError, RunFileError, ValueError) as e:  # ValueError: --from, naming the file
            return _err(str(e))
        except SimulationError as e:
            return _err(f"run failed at its start, nothing written: {e}", 3)
        except MemoryError:
            return _err(f"out of memory building {scene.scene.name} on {args.device}", 5)
        if caught:
            sim.stop_requested = caught[0]
        if (msg := workflow.check_end(total, sim, scene)) is not None:
            return _err(msg)
        if out is not None:
            need = _estimate_output_bytes(scene, total, sim.model.n)
            free = shutil.disk_usage(out.resolve().parent).free
            if need > free:
                return _err(f"output needs about {need / 1e9:.3g} GB, {free / 1e9:.3g} GB free on "
                            f"{out.resolve().parent}", 5)
        steps = max(0, total - sim.step_count)
        writer = None  # the run file's writer (io.H5Writer)
        try:
            if out is not None:
                writer = workflow.run_writer(out, sim, force=args.force, append=args.resume, contacts=args.contacts)
                if writer.frames == 0:  # a new file (also one resumed into): it starts with the current state
                    sim.output()  # the first frame (and profile)
            if getattr(args, "rrd", None):
                from .viz import cli as viz_cli

                viz_cli.attach_rrd(sim, args, force=args.force)
        except (RunFileError, *viz_errors) as e:
            _close(sim, "failed", str(e))
            return _err(str(e))
        except OSError as e:
            _close(sim, "failed", f"could not write the outputs: {e}")
            return _err(f"could not write the outputs: {_oserror(e)}", 5)
        if ckpt is not None:  # a checkpoint every --checkpoint-every steps, and always on SIGINT/SIGTERM
            sim.writers.append(CheckpointWriter(ckpt, every_steps=args.checkpoint_every or 0))
        print(f"warpgran: {scene.scene.name}: {sim.model.n} grains ({sim.model.n_fixed} glued), dim {scene.dim}, "
              f"dt {scene.dt:.4g} s, steps {sim.step_count} -> {total} ({total * scene.dt:.4g} s) on {args.device}",
              file=sys.stderr)
        try:
            sim.run(steps, progress=not args.quiet)
        except (SimulationError, FloatingPointError) as e:
            _close(sim, "failed")
            where = ""
            if writer is not None:
                where = f"; frames so far are in {out}"
                if writer.lastgood_path is not None:
                    where += f", the last good state (step {sim.last_good_step}) in {writer.lastgood_path}"
            return _err(f"run failed: {e}{where}", 3)
        except Interrupted as e:
            done = ckpt is not None and ckpt.exists()
            msg = (f"interrupted: {e}; " + (f"continue with --resume (checkpoint {ckpt})" if done else
                                             "no checkpoint was written (give --out to be able to resume)"))
            _close(sim, "interrupted", msg)
            return _err(msg, 130 if "SIGINT" in str(e) else 143)
        except OSError as e:
            msg = f"could not write the outputs at step {sim.step_count}: {_oserror(e)}"
            _close(sim, "failed", msg)
            return _err(msg + ("; the run file is marked failed" if out is not None else ""), 5)
        try:
            close_all(sim.writers, "complete")  # an OSError here: the run file is not marked complete
        except OSError as e:
            _close(sim, "failed", f"could not finish the outputs: {e}")
            return _err(f"could not finish the outputs: {_oserror(e)}", 5)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    ke = sim.kinetic_energy()
    print(f"warpgran: done: t = {sim.time:.6g} s, kinetic energy {ke:.6g} J" + (f", wrote {out}" if out else ""),
          file=sys.stderr)
    return 0


def _oserror(e: OSError) -> str:
    return e.strerror + (f": {e.filename}" if e.filename else "") if e.strerror else str(e).splitlines()[0][:300]


def _close(sim, status: str, message: str | None = None) -> None:
    """Close every writer (``writers.Writer.close``) with ``status`` and ``message``, best effort: a writer that
    cannot be closed is skipped, so that a full disk or a broken file hides neither the first error nor the
    other writers."""
    for w in sim.writers:
        try:
            w.close(status, message)
        except Exception:  # noqa: BLE001 - the first error is the one to report
            pass


def cmd_verify(args) -> int:
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no init banner or module-load lines on stdout
    from .verify import CASES, run_all

    if args.only is not None and not any(args.only in name for name in CASES):
        return _err(f"verify --only {args.only!r}: no case name contains it; the cases are " + ", ".join(CASES))
    try:
        wp.get_device(args.device)
    except Exception:
        return _err(f"--device = {args.device!r}: not available here")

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


def _cmd_study(args) -> int:
    """``warpgran study``: its own parser and command in warpgran.studies.sweep, imported here only."""
    from .studies import sweep

    return sweep.main(args.args)


def make_parser() -> argparse.ArgumentParser:
    from . import __version__, export, workflow

    p = _Parser(prog="warpgran", description="Granular-flow DEM in NVIDIA Warp (Parez et al. 2016 chute flows)",
                epilog=_exit_epilog(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"warpgran {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser, action=_Subcommands)
    workflow.register(sub)

    r = sub.add_parser("run", help="run a scene", epilog=_exit_epilog(),
                       formatter_class=argparse.RawDescriptionHelpFormatter, extensions=[EXTENSIONS["run --rrd"]])
    r.add_argument("scene", help="scene TOML file or packaged scene name (e.g. paper_fig2)")
    r.add_argument("--device", default="cpu", help="cpu or cuda:0")
    r.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a scene key (TOML value), e.g. --set material.youngs_modulus=1e8 (repeatable)")
    r.add_argument("--steps", type=int, help="steps to run (default: time.steps of the scene)")
    r.add_argument("--time", type=float, help="simulated time to run [s]")
    r.add_argument("--out", help="HDF5 output file")
    r.add_argument("--force", action="store_true",
                   help="overwrite existing output files (the run file, its .xdmf/.lastgood.h5/.ckpt.h5, --rrd)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--checkpoint", help="checkpoint file (default: OUT with suffix .ckpt.h5)")
    r.add_argument("--checkpoint-every", type=int, help="steps between checkpoints (needs --out or --checkpoint)")
    r.add_argument("--resume", action="store_true", help="continue from the checkpoint, appending to --out")
    r.add_argument("--dry-run", action="store_true",
                   help="validate the scene, the paths, the memory and (with --resume) the checkpoint; run nothing")
    workflow.add_run_arguments(r)
    add_solver_arguments(r)  # and --rrd ... when used (EXTENSIONS)
    r.set_defaults(func=cmd_run)

    v = sub.add_parser("verify", help="run the verification cases against analytic results")
    v.add_argument("--json", action="store_true")
    v.add_argument("--device", default="cpu")
    v.add_argument("--only", help="substring of the case names to run")
    v.set_defaults(func=cmd_verify)

    d = sub.add_parser("scene-doc", help="print the scene reference (every key, default, unit, range)")
    d.set_defaults(func=cmd_scene_doc)

    st = sub.add_parser("study", add_help=False, prefix_chars="+",  # its options: warpgran.studies.sweep (on use)
                        help="run a sweep of chute flows from a TOML spec and analyse it (warpgran study --help)")
    st.add_argument("args", nargs="*")
    st.set_defaults(func=_cmd_study)

    from .theory import cli as theory_cli

    theory_cli.register(sub)
    for name in ("plot", "rrd"):  # warpgran.viz.cli, imported when the command is used (EXTENSIONS)
        sub.add_parser(name, help=EXTENSIONS[name].help, extensions=[EXTENSIONS[name]])
    export.register(sub)
    return p


def main(argv=None) -> int:
    """Run a command; returns its exit status (``EXIT_CODES``): errors are one line on stderr, never a traceback
    (but with WARPGRAN_TRACEBACK=1, for an internal error); a reader that closed the pipe ends it with 141."""
    from .workflow import call_guarded, configure_logging

    try:
        args = make_parser().parse_args(argv)
    except SystemExit as e:  # --help, --version, or an argument error (already printed, one line)
        return e.code if isinstance(e.code, int) else 2
    configure_logging(quiet=bool(getattr(args, "quiet", False)))
    try:
        return call_guarded(args.func, args)
    except KeyboardInterrupt:
        return _err("interrupted (SIGINT) before any output was written: nothing to resume", 130)
    except Exception as e:  # noqa: BLE001 - the last resort: one line, a documented status
        if os.environ.get("WARPGRAN_TRACEBACK") == "1":
            raise
        first = (str(e).splitlines() or [""])[0][:300]
        return _err(f"internal error: {type(e).__name__}: {first} (a bug: please report it; WARPGRAN_TRACEBACK=1 "
                    f"shows the traceback)", 70)


if __name__ == "__main__":
    sys.exit(main())
