"""The paper's workflow from the command line: ``prepare`` -> ``run`` -> ``plot``.

::

    warpgran prepare paper_fig2 --out bed.h5            # sedimentation at rest (warpgran.chute.prepare)
    warpgran run paper_fig2 --from bed.h5 --out run.h5  # the flow, with the [profiles] of the scene
    warpgran plot 4 --run run.h5 --out fig4.png         # the paper's Fig. 4 from /profiles

``prepare`` sediments the scene's loose layer under vertical gravity with the criterion of
:func:`warpgran.chute.prepare` (kinetic energy per mobile grain below ``--ke-tol`` m g d, with a
temporary drag and then again after a relaxation without it) and writes a prepared state file
(``warpgran-prepared/1``; HDF5 for ``.h5``, see :func:`warpgran.chute.save_prepared`).
``run --from FILE`` starts the scene (its slope, schedule, time step) at t = 0 from that state.

The scene's ``[profiles]`` section (``every`` [s], ``bin_height`` [d], ``fields``) makes ``run``
record the coarse-grained depth profiles of :mod:`warpgran.measure` (the studies' SlabProfiler)
into the run file's ``/profiles`` group (:class:`RunProfiles`), which ``warpgran plot 2..6`` reads.

This module also holds the command-line conventions shared by the subcommands: logging to
stderr (:func:`configure_logging`) and a quiet exit on a closed pipe (:func:`call_guarded`).
"""

from __future__ import annotations

import logging
import os
import sys
import warnings
from pathlib import Path

import numpy as np

from . import profiles as pf
from .writers import FileExtra, Writer

log = logging.getLogger("warpgran")


# ----------------------------------------------------------------------------- conventions


def configure_logging(*, quiet: bool = False) -> None:
    """Log records of the ``warpgran`` loggers (progress lines included) and Python warnings go to
    stderr as ``warpgran: ...`` lines; ``quiet`` keeps warnings and errors only."""
    root = logging.getLogger("warpgran")
    if not any(getattr(h, "_warpgran", False) for h in root.handlers):
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter("warpgran: %(message)s"))
        h._warpgran = True
        root.addHandler(h)
        root.propagate = False
    root.setLevel(logging.WARNING if quiet else logging.INFO)

    def show(message, category, filename, lineno, file=None, line=None):
        root.warning(f"warning: {message}")

    warnings.showwarning = show


def call_guarded(func, args) -> int:
    """``func(args)`` as an exit status; a reader that closed the pipe (``warpgran scene-doc | head``)
    ends the command quietly with status 141 (128 + SIGPIPE, as a killed writer's shell reports)."""
    try:
        rc = int(func(args) or 0)
        sys.stdout.flush()
        return rc
    except BrokenPipeError:
        try:  # nothing more goes to the closed pipe, not even the interpreter's flush at exit
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 141


# ----------------------------------------------------------------------------- profiles in run files


class RunProfiles(Writer, FileExtra):
    """Coarse-grained depth profiles of a run, written into the run file's ``/profiles`` group every
    ``every_steps`` steps (a Simulation writer with its own interval, and an ``extras`` member of
    :class:`warpgran.io.H5Writer`, which creates the group before the file goes into SWMR mode).
    Layout: :mod:`warpgran.measure` (``ProfileWriter``), with the datasets of ``fields`` only."""

    def __init__(self, *, every_steps: int, dy: float, fields=None):
        from . import measure as ms

        self.every_steps = int(every_steps)
        self.dy = float(dy)
        self.fields = tuple(fields) if fields is not None else ms.FIELDS
        self.profiler = None
        self.group = None

    @classmethod
    def from_scene(cls, scene) -> "RunProfiles | None":
        """From the scene's [profiles] section (None when ``every`` is 0)."""
        p = scene.profiles
        if not p.every:
            return None
        return cls(every_steps=max(1, int(round(p.every / scene.dt))), dy=p.bin_height * scene.diameter,
                   fields=p.fields)

    def create(self, f, sim) -> None:
        from . import measure as ms

        self.profiler = ms.SlabProfiler(sim, dy=self.dy)
        self.group = pf.create_group(f, "profiles", depth=self.profiler.depth, attrs=ms.profile_attrs(self.profiler, sim),
                                      fields=self.fields)
        self.group.attrs.update(every_steps=self.every_steps, fields=",".join(self.fields))

    def reopen(self, f, sim) -> None:
        """After a restart: the bins of the file, and its profiles up to the simulation's step."""
        from . import measure as ms

        if "profiles" not in f:
            raise ValueError("the run file has no /profiles group to continue (it was written without [profiles])")
        g = f["profiles"]
        self.profiler = ms.SlabProfiler(sim, dy=float(g.attrs["dy"]), n_above=int(g.attrs["n_above"]),
                                        n_bins=len(g["depth"]))
        keep = int(np.searchsorted(g["step"][()], sim.step_count, side="right"))
        for k in g:
            if k != "depth":
                g[k].resize(keep, axis=0)
        self.group = g

    def write(self, sim) -> None:
        if self.group is not None:
            pf.append(self.group, self.profiler.profile(sim.state))

    def close(self, status: str = "complete", message: str | None = None) -> None:
        self.group = None


def run_writer(out, sim, *, force: bool = False, append: bool = False, contacts: bool = False):
    """The HDF5 writer of ``warpgran run`` (frames, /contacts with ``contacts``, /profiles from the scene's
    [profiles] section), appended to ``sim.writers`` with the profile writer. Nothing is written yet:
    ``sim.output()`` writes the first frame and profile."""
    from .io import H5Writer

    rp = RunProfiles.from_scene(sim.scene)
    w = H5Writer(out, sim, force=force, append=append, contacts=contacts, extras=[rp] if rp else [])
    sim.writers.append(w)
    if rp is not None:
        sim.writers.append(rp)
    return w


# ----------------------------------------------------------------------------- run --from


def add_run_arguments(parser) -> None:
    """``--from BED.h5`` and ``--contacts`` of ``warpgran run``."""
    parser.add_argument("--from", dest="from_", metavar="BED.h5",
                        help="start at t = 0 from a prepared state (warpgran prepare) instead of the loose lattice")
    parser.add_argument("--contacts", action="store_true",
                        help="also write every frame's contacts (pairs i < j, normal and tangential force) to "
                             "/contacts of the run file")


def make_simulation(scene, *, device: str = "cpu", from_=None, solver_options=None):
    """The Simulation of ``warpgran run``: from the scene's loose lattice, or from a prepared file ``from_``
    (ValueError naming the problem if it is not one, or does not fit the scene); ``solver_options``: how the
    solver steps (``warpgran.solver.SolverOptions``)."""
    from .simulation import Simulation

    if not from_:
        return Simulation(scene, device=device, solver_options=solver_options)
    from . import chute

    path = Path(from_)
    if not path.exists():
        raise ValueError(f"--from {path}: no such file (make one with: warpgran prepare SCENE --out {path})")
    return chute.from_prepared(path, scene, device=device, keep_last_good=True, solver_options=solver_options)


def check_end(total: int, sim, scene) -> str | None:
    """An error message when the run's end (``total`` steps) lies before the simulation's step (a resumed
    checkpoint), else None."""
    if total < sim.step_count:
        return (f"--steps/--time: the run would end at step {total} (t = {total * scene.dt:.6g} s), before the "
                f"checkpoint's step {sim.step_count} (t = {sim.time:.6g} s): give a later end")
    return None


# ----------------------------------------------------------------------------- prepare


def cmd_prepare(args) -> int:
    from . import scene as sc
    from .cli_common import _check_memory, _err, _load_scene, scene_path, solver_options
    from .paths import LockedError, PathError, RunLock, plan_outputs

    try:
        scene = _load_scene(args)  # the scene with --set (one-line errors naming the key)
        options = solver_options(args)  # flags over the environment (cli_common reads it)
    except (sc.SceneError, ValueError) as e:
        return _err(str(e))
    out = Path(args.out)
    try:  # not the scene file, no link or directory, exists only with --force (warpgran/paths.py)
        locks = plan_outputs({"the prepared state (--out)": out}, inputs={"the scene file": scene_path(args.scene)},
                             force=args.force)
    except PathError as e:
        return _err(str(e))
    for name in ("ke_tol", "max_time", "relax_time"):
        v = getattr(args, name)
        if v is not None and not v > 0:
            return _err(f"--{name.replace('_', '-')} = {v}: a number > 0")
    import warp as wp

    try:
        wp.get_device(args.device)
    except Exception:
        return _err(f"--device = {args.device!r}: not available here (devices: "
                    + ", ".join(str(d) for d in wp.get_devices()) + ")")
    try:
        _check_memory(scene, args.device)
    except MemoryError as e:
        return _err(str(e), 5)
    try:
        with RunLock(locks):  # one writer of --out (exit 4 names the other)
            return _prepare(args, scene, out, options)
    except LockedError as e:
        return _err(str(e), 4)
    except PathError as e:
        return _err(str(e))


def _prepare(args, scene, out: Path, options) -> int:
    """The preparation itself, under the writer lock of ``out`` (see cmd_prepare); ``options``: the
    ``SolverOptions`` of the command."""
    from . import chute
    from .cli_common import _done, _err
    from .simulation import SimulationError

    kw = {k: getattr(args, k) for k in ("ke_tol", "max_time", "relax_time") if getattr(args, k) is not None}
    log.info(f"{scene.scene.name}: sedimentation under vertical gravity until at rest "
             f"(K = KE / (N m g d) < {kw.get('ke_tol', 1e-6):g}, with drag, then after a relaxation without) "
             f"on {args.device}")
    try:
        prep = chute.prepare(scene, device=args.device, path=out, progress=not args.quiet,
                             solver_options=options, **kw)
    except SimulationError as e:
        return _err(f"prepare failed: {e}", 3)
    except RuntimeError as e:
        return _err(f"{e} (raise --max-time, or --ke-tol)", 3)
    except OSError as e:  # the state could not be written (a full disk...): no partial file is left
        return _err(f"could not write {out}: {e.strerror or e}", 5)
    d = scene.diameter
    return _done(f"prepared {prep.sim.model.n} grains ({prep.sim.model.n_fixed} glued) in {prep.time:.4g} s "
                 f"({prep.steps} steps): K = {prep.ke_ratio:.3g} < {prep.ke_tol:g}, layer h = {prep.thickness / d:.4g} "
                 f"d, solid fraction {prep.solid_fraction:.3f}; wrote {out}")


def register(sub) -> None:
    """Add ``prepare`` to the argparse subparsers of ``warpgran``."""
    p = sub.add_parser("prepare", help="sediment a scene's layer at rest and write a prepared state file",
                       description="Sediment the scene's loose layer on its rough base under vertical gravity "
                                   "until at rest (warpgran.chute.prepare's criterion) and write the state to "
                                   "--out, for `warpgran run SCENE --from FILE`.")
    p.add_argument("scene", help="scene TOML file or packaged scene name (e.g. paper_fig2)")
    p.add_argument("--out", required=True, help="prepared state file (.h5: HDF5; .npz: numpy)")
    p.add_argument("--device", default="cpu", help="cpu or cuda:0")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a scene key (repeatable)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    p.add_argument("--ke-tol", type=float, help="at rest when KE / (N m g d) is below this (default 1e-6)")
    p.add_argument("--max-time", type=float, help="give up after this much sedimentation [s] (default "
                                                  "200 sqrt(d/g) + 10 sqrt(3.2 h/g))")
    p.add_argument("--relax-time", type=float, help="relaxation without drag before the second check [s] "
                                                    "(default 20 sqrt(d/g))")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    from .cli_common import add_solver_arguments

    add_solver_arguments(p)
    p.set_defaults(func=cmd_prepare)
