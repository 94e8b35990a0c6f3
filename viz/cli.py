"""``warpgran plot`` and ``warpgran rrd`` subcommands, and the ``--rrd`` options of ``warpgran run``.

Wiring: the engine's command line (warpgran/cli.py) imports nothing of ``warpgran.viz``: it names the hooks of
this module in ``warpgran.cli.EXTENSIONS`` and imports it only when they are used::

    add_plot_arguments(parser)      # "warpgran plot ...": its arguments and func (cmd_plot)
    add_rrd_command_arguments(parser)  # "warpgran rrd ...": cmd_rrd
    add_rrd_arguments(run_parser)   # "warpgran run ... --rrd PATH" (or run --help): --rrd, --rrd-every, ...

and ``warpgran run`` then calls ``check_rrd_arguments(args)`` before writing anything and
``attach_rrd(sim, args)`` (a ``RerunWriter`` appended to ``sim.writers``, closed with the run's status as the
H5 writer). ``register(subparsers)`` adds both subcommands at once (``main``: ``python -m warpgran.viz.cli``).

Exit status of the subcommands: 0 success, 2 invalid input (missing file, group or dataset,
bad option), as warpgran's other commands.
"""

from __future__ import annotations

import argparse
import sys

from .figures import VizError

__all__ = ["register", "add_plot_arguments", "add_rrd_command_arguments", "add_rrd_arguments", "check_rrd_arguments",
           "attach_rrd", "cmd_plot", "cmd_rrd", "VizError", "main"]


def _err(msg: str, code: int = 2) -> int:
    print(f"warpgran: {msg}", file=sys.stderr)
    return code


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a comma-separated list of numbers") from None


def cmd_plot(args) -> int:
    from .figures import make_figure

    import os

    fig = str(args.figure).lower().removeprefix("fig")
    out = args.out or f"fig{fig}.png"
    if os.path.islink(out) or os.path.isdir(out):
        return _err(f"plot --out {out}: is a symbolic link or a directory; give a file name")
    for src in (args.run or []) + (args.study or []):
        if os.path.exists(out) and os.path.exists(src) and os.path.samefile(out, src):
            return _err(f"plot --out {out}: is the input {src}; give another path")
    if fig != "6" and not args.run:
        return _err("plot: give --run RUN.h5 (one or more)")
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return _err("matplotlib is not installed: pip install matplotlib (the warpgran 'viz' extra)")
    try:
        make_figure(fig, args.run or [], out=out, studies=args.study or [], times=args.times, depths=args.depths,
                    theta_r=args.theta_r, beta=args.beta, s=args.s, h=args.h)
    except VizError as e:
        return _err(str(e))
    print(f"warpgran: wrote {out}", file=sys.stderr)
    return 0


def cmd_rrd(args) -> int:
    from .rerun_writer import RendererUnavailable, RenderFailed, render_png, rrd_from_run

    import os

    out = args.out or str(args.run).rsplit(".", 1)[0] + ".rrd"
    if (args.theta_r is None) != (args.beta is None):
        return _err("rrd: give both --theta-r and --beta (or --fit-theory)")
    if os.path.islink(out):
        return _err(f"rrd --out {out}: is a symbolic link; warpgran writes no file through a link")
    if os.path.exists(out) and os.path.exists(args.run) and os.path.samefile(out, args.run):
        return _err(f"rrd --out {out}: is the run file it reads; give another path")
    if os.path.isdir(out):
        return _err(f"rrd --out {out}: is a directory; give a file name")
    if args.every is not None and args.every < 1:
        return _err(f"rrd --every = {args.every}: an integer >= 1")
    try:
        rrd_from_run(args.run, out, every=args.every, force=args.force,
                     theta_r="fit" if args.fit_theory else args.theta_r,
                     beta="fit" if args.fit_theory else args.beta, **_slice_options(args, lambda: _run_diameter(args.run)))
        print(f"warpgran: wrote {out}", file=sys.stderr)
        if args.screenshot:
            render_png(out, args.screenshot, view=args.view)
            print(f"warpgran: wrote {args.screenshot}", file=sys.stderr)
    except VizError as e:
        return _err(str(e))
    except (RendererUnavailable, RenderFailed) as e:
        return _err(f"screenshot: {e}", 1)
    return 0


def register(subparsers) -> None:
    """Add ``plot`` (Figs. 2-6) and ``rrd`` (run file -> Rerun recording) to argparse subparsers;
    ``args.func(args)`` runs them and returns the exit status."""
    from warpgran.cli import EXTENSIONS  # their one-line help (warpgran --help shows it without importing this)

    add_plot_arguments(subparsers.add_parser("plot", help=EXTENSIONS["plot"].help))
    add_rrd_command_arguments(subparsers.add_parser("rrd", help=EXTENSIONS["rrd"].help))


def add_plot_arguments(p) -> None:
    """The arguments of ``warpgran plot`` (Figs. 2-6 of the paper) on its parser ``p``; ``func``: cmd_plot."""
    p.description = ("Fig. 2: solid fraction profiles; 3: depth-averaged N, tau against t and mu(I); "
                     "4: velocity profiles, DEM vs Eq. (11); 5: velocity at several depths against t; "
                     "6: T1 measured vs Eq. (13). Several --run files are averaged (error bars: spread).")
    p.add_argument("figure", choices=["2", "3", "4", "5", "6", "fig2", "fig3", "fig4", "fig5", "fig6"],
                   help="figure number")
    p.add_argument("--run", action="append", metavar="RUN.h5", help="run file with /profiles (repeatable)")
    p.add_argument("--study", action="append", metavar="TABLE", help="Fig. 6: study table .json/.csv/.h5 (repeatable)")
    p.add_argument("--out", help="output PNG (default figN.png)")
    p.add_argument("--times", type=_floats, help="Figs. 2, 4: times [s], comma-separated")
    p.add_argument("--depths", type=_floats, help="Fig. 5: depths below the surface [m], comma-separated")
    p.add_argument("--theta-r", type=float, help="angle of repose of Eq. (4) [deg] (default: fitted)")
    p.add_argument("--beta", type=float, help="beta of Eq. (4) (default: fitted)")
    p.add_argument("--s", type=float, help="solid fraction for the theory (default: measured)")
    p.add_argument("--h", type=float, help="layer thickness for the theory [m] (default: /profiles attr h or the scene)")
    p.set_defaults(func=cmd_plot)


def add_rrd_command_arguments(r) -> None:
    """The arguments of ``warpgran rrd`` (run file -> Rerun recording) on its parser ``r``; ``func``: cmd_rrd."""
    r.description = ("Replay an HDF5 run file (frames, and /profiles if present) into "
                     "a Rerun recording with the layout of `warpgran run --rrd`.")
    r.add_argument("run", help="HDF5 run file")
    r.add_argument("--out", help="output .rrd (default: the run file's name with .rrd)")
    r.add_argument("--every", type=int, default=1, help="record every K-th frame (default 1)")
    r.add_argument("--theta-r", type=float, help="draw Eq. (11) with this angle of repose [deg] (and --beta)")
    r.add_argument("--beta", type=float, help="beta of Eq. (4) for the Eq. (11) curve")
    r.add_argument("--fit-theory", action="store_true", help="fit theta_r and beta to the run's /profiles")
    r.add_argument("--screenshot", metavar="PNG", help="also render a headless screenshot of the last frame")
    r.add_argument("--view", help="screenshot only the view whose name contains this")
    r.add_argument("--force", action="store_true", help="overwrite an existing output file")
    _add_slice_arguments(r, "--")
    r.set_defaults(func=cmd_rrd)


def _add_slice_arguments(group, prefix: str) -> None:
    group.add_argument(f"{prefix}slice", type=float, metavar="W", dest="rrd_slice",
                       help="3D runs: record only the grains of the slab |z - z0| < W [d] (Fig. 1's view of a layer)")
    group.add_argument(f"{prefix}slice-z", type=float, metavar="Z0", dest="rrd_slice_z",
                       help="centre z0 of the slab [d] (default: the middle of the width)")


def _slice_options(args, diameter) -> dict:
    """RerunWriter/rrd_from_run slice options [m] from --slice/--slice-z [d]; ``diameter()`` gives d [m]."""
    w, z0 = getattr(args, "rrd_slice", None), getattr(args, "rrd_slice_z", None)
    if w is None and z0 is not None:
        raise VizError("--slice-z needs --slice (the slab half width [d])")
    if w is None:
        return {}
    d = diameter()
    return {"slice_half_width": w * d, "slice_z": None if z0 is None else z0 * d}


def _run_diameter(run_path) -> float:
    """Mean grain diameter d [m] of a run file's scene (the scene default 0.1 m if unreadable: rrd_from_run
    then reports what is wrong with the file)."""
    import json

    from .figures import _open

    try:
        with _open(run_path) as f:
            return float(json.loads(f.attrs["scene"]).get("grains", {}).get("diameter", 0.1))
    except (VizError, KeyError, ValueError):
        return 0.1


def add_rrd_arguments(parser) -> None:
    """Add ``--rrd PATH``, ``--rrd-every K``, ``--rrd-theta-r DEG``, ``--rrd-beta B``, ``--rrd-slice W``,
    ``--rrd-slice-z Z0`` to ``warpgran run``."""
    g = parser.add_argument_group("Rerun recording")
    g.add_argument("--rrd", metavar="PATH", help="also record the run to a Rerun .rrd file (needs rerun-sdk)")
    g.add_argument("--rrd-every", type=int, default=1, metavar="K",
                   help="record every K-th output frame (output frames come every time.output_every steps)")
    g.add_argument("--rrd-theta-r", type=float, metavar="DEG", help="draw the Eq. (11) envelope with this theta_r")
    g.add_argument("--rrd-beta", type=float, metavar="B", help="beta for the Eq. (11) envelope")
    _add_slice_arguments(g, "--rrd-")


def check_rrd_arguments(args) -> None:
    """Raise :class:`VizError` (one line) for bad ``--rrd*`` options or a missing rerun-sdk, before a run
    writes anything."""
    if not getattr(args, "rrd", None):
        return
    every = getattr(args, "rrd_every", 1)
    if every is None or int(every) < 1:
        raise VizError(f"--rrd-every = {every}: an integer >= 1")
    thr, beta = getattr(args, "rrd_theta_r", None), getattr(args, "rrd_beta", None)
    if (thr is None) != (beta is None):
        raise VizError("give both --rrd-theta-r and --rrd-beta for the Eq. (11) envelope")
    from .rerun_writer import require_rerun

    require_rerun()


def attach_rrd(sim, args, *, force: bool | None = None):
    """If ``args.rrd``: create a :class:`warpgran.viz.rerun_writer.RerunWriter`, append it to
    ``sim.writers``, log the initial frame and return it (close it with the run's status, as the
    H5 writer).  None without --rrd.  Raises :class:`VizError` (one line) on bad options, an
    existing file without --force, or a missing rerun-sdk."""
    path = getattr(args, "rrd", None)
    if not path:
        return None
    check_rrd_arguments(args)
    every = getattr(args, "rrd_every", 1)
    thr, beta = getattr(args, "rrd_theta_r", None), getattr(args, "rrd_beta", None)
    from .rerun_writer import RerunWriter
    w = RerunWriter(path, sim, every=int(every), theta_r=thr, beta=beta,
                    force=bool(getattr(args, "force", False) if force is None else force),
                    **_slice_options(args, lambda: sim.scene.diameter))
    sim.writers.append(w)
    w.write(sim)
    return w


def main(argv=None) -> int:
    """Stand-alone entry point: ``python -m warpgran.viz.cli plot 3 --run run.h5``."""
    p = argparse.ArgumentParser(prog="warpgran")
    sub = p.add_subparsers(dest="command", required=True)
    register(sub)
    args = p.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
