"""Export a run file's frames to the formats of the field's viewers: ``warpgran export``.

``warpgran export run.h5 --format lammps --out run.dump`` (OVITO, LAMMPS tools, ase, MDAnalysis) or
``--format extxyz --out run.xyz`` (OVITO, ase); ``--frames START:STOP:STEP`` picks frames (Python
slice of the frame index; default all). SI units throughout (LAMMPS ``units si``: m, s, m/s, rad/s,
Pa). Frames of a run being written, or left by a killed run, are read too (SWMR).

LAMMPS text dump, one block per frame (the layout of ``dump custom`` with ``dump_modify time yes``)::

    ITEM: TIMESTEP / ITEM: TIME / ITEM: NUMBER OF ATOMS
    ITEM: BOX BOUNDS pp ss pp        x periodic [0, L); y open (shrink-wrapped to the grains' extent);
                                     z periodic [0, W) in 3D, [-d/2, d/2] in 2D (LAMMPS' 2D convention)
    ITEM: ATOMS id type x y z ix iy iz vx vy vz omegax omegay omegaz radius c_contact_pressure c_coordination

``id`` = grain index + 1; ``type`` 1 mobile, 2 glued; ``ix iy iz`` periodic image counts (unwrapped
x = x + ix L); 2D runs have z = vz = 0 and the spin in omegaz. The ``c_`` columns are per-grain
quantities named as LAMMPS names computes, so readers keep them as properties.

Extended XYZ, one block per frame::

    N
    Lattice="L 0 0 0 Ly 0 0 0 Lz" Origin="0 ylo zlo" pbc="T F T" Time=t Step=n Properties=species:S:1:
        pos:R:3:velo:R:3:omega:R:3:radius:R:1:glued:I:1:image:I:3:contact_pressure:R:1:coordination:I:1

with species ``X`` for every grain (a placeholder element: grains are no chemical species; ``glued``
tells the base apart), Ly the grains' vertical extent and Lz = W (3D) or d (2D).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

FORMATS = ("lammps", "extxyz")


class ExportError(ValueError):
    """Unusable input or options (one line naming it)."""


def parse_frames(spec: str | None, n: int) -> range:
    """Frame indices from ``START:STOP:STEP`` (Python slice), ``I`` (one frame, negative from the end) or None
    (all); ExportError when the selection is empty or outside the ``n`` frames."""
    if spec is None or spec in ("", "all", ":"):
        return range(n)
    try:
        if ":" in spec:
            parts = [int(x) if x.strip() else None for x in spec.split(":")]
            if len(parts) > 3:
                raise ValueError
            r = range(n)[slice(*parts)]
        else:
            i = int(spec)
            if not -n <= i < n:
                raise ExportError(f"--frames {spec}: the run file has frames 0 .. {n - 1}")
            r = range(n)[i:i + 1] if i >= 0 else range(n)[n + i:n + i + 1]
    except ValueError as e:
        if isinstance(e, ExportError):
            raise
        raise ExportError(f"--frames {spec!r}: START:STOP:STEP or a frame index") from None
    if len(r) == 0:
        raise ExportError(f"--frames {spec}: selects no frame of the {n} in the run file")
    return r


def _open(path):
    """A run file for reading (:func:`warpgran.io.open_run`, the one opener: also while its writer runs; a
    truncated or damaged file is refused at once)."""
    from .io import RunFileError, open_run

    try:
        return open_run(path)
    except RunFileError as e:
        raise ExportError(str(e)) from None


def _fmt(dtype) -> str:
    return "%.9g" if np.dtype(dtype).itemsize <= 4 else "%.17g"


def export_run(run, out, *, fmt: str, frames: str | None = None, force: bool = False) -> int:
    """Write the selected frames of run file ``run`` to ``out`` in format ``fmt`` (lammps | extxyz).
    Returns the number of frames written. ExportError on bad input (also a damaged run file), LockedError
    when another warpgran process writes ``out``, OSError when ``out`` cannot be written (nothing is left
    behind: the frames go to a temporary file renamed over ``out`` when complete)."""
    if fmt not in FORMATS:
        raise ExportError(f"--format {fmt!r}: one of {', '.join(FORMATS)}")
    run, out = Path(run), Path(out)
    if not run.exists():
        raise ExportError(f"{run}: no such run file")
    from .paths import PathError, RunLock, atomic_file, plan_outputs

    try:  # the output is not the run file (also through a link), no link, no directory; exists only with force
        locks = plan_outputs({"the export (--out)": out}, inputs={"the run file": run}, force=force)
    except PathError as e:
        raise ExportError(str(e)) from None

    def damaged(e: Exception) -> ExportError:
        first = (str(e).splitlines() or [type(e).__name__])[0][:200]
        return ExportError(f"{run} cannot be read ({first}): the file is damaged")

    with RunLock(locks), _open(run) as f:
        try:
            if "frames" not in f or "position" not in f["frames"]:
                raise ExportError(f"{run}: no /frames/position (not a warpgran run file)")
            fr = f["frames"]
            T, N, dim = fr["position"].shape
            sel = parse_frames(frames, T)
            scene = json.loads(f.attrs["scene"])
            d = float(scene["grains"]["diameter"])
            L = float(scene["box"]["length"]) * d
            W = float(scene["box"]["width"]) * d if dim == 3 else d
            radius = f["grains/radius"][()]
            glued = f["grains/fixed"][()].astype(bool)
            pfmt = _fmt(fr["position"].dtype)
            have = set(fr)
        except (OSError, KeyError, TypeError, ValueError) as e:
            if isinstance(e, ExportError):
                raise
            raise damaged(e) from None

        def frame(t):
            try:
                x = np.zeros((N, 3))
                x[:, :dim] = fr["position"][t]
                v = np.zeros((N, 3))
                v[:, :dim] = fr["velocity"][t]
                w = np.zeros((N, 3))
                wa = fr["angular_velocity"][t]
                if wa.ndim == 1:
                    w[:, 2] = wa
                else:
                    w[:] = wa
                img = np.zeros((N, 3), np.int64)
                if "image" in have:
                    img[:, :dim] = fr["image"][t]
                p = fr["contact_pressure"][t] if "contact_pressure" in have else np.zeros(N)
                c = fr["coordination"][t] if "coordination" in have else np.zeros(N, np.int64)
                return x, v, w, img, p, c, int(fr["step"][t]), float(fr["time"][t])
            except (OSError, KeyError, TypeError, ValueError) as e:  # HDF5's checksum of a damaged frame
                raise damaged(e) from None

        with atomic_file(out) as raw:
            fh = io.TextIOWrapper(raw, encoding="utf-8", newline="\n")
            for t in sel:
                x, v, w, img, p, c, step, time = frame(t)
                ylo, yhi = float(np.min(x[:, 1] - radius)), float(np.max(x[:, 1] + radius))
                zlo, zhi = (0.0, W) if dim == 3 else (-0.5 * W, 0.5 * W)
                if fmt == "lammps":
                    fh.write(f"ITEM: TIMESTEP\n{step}\nITEM: TIME\n{time:.17g}\nITEM: NUMBER OF ATOMS\n{N}\n"
                             f"ITEM: BOX BOUNDS pp ss pp\n0 {L:.17g}\n{ylo:.17g} {yhi:.17g}\n{zlo:.17g} {zhi:.17g}\n"
                             "ITEM: ATOMS id type x y z ix iy iz vx vy vz omegax omegay omegaz radius "
                             "c_contact_pressure c_coordination\n")
                    cols = np.column_stack([np.arange(1, N + 1), np.where(glued, 2, 1), x, img, v, w, radius, p, c])
                    np.savetxt(fh, cols, fmt=["%d", "%d"] + [pfmt] * 3 + ["%d"] * 3 + [pfmt] * 6
                               + ["%.17g", pfmt, "%d"])
                else:
                    props = ("species:S:1:pos:R:3:velo:R:3:omega:R:3:radius:R:1:glued:I:1:image:I:3:"
                             "contact_pressure:R:1:coordination:I:1")
                    pbc = "T F T"
                    fh.write(f"{N}\nLattice=\"{L:.17g} 0 0 0 {yhi - ylo:.17g} 0 0 0 {zhi - zlo:.17g}\" "
                             f"Origin=\"0 {ylo:.17g} {zlo:.17g}\" pbc=\"{pbc}\" Time={time:.17g} Step={step} "
                             f"Properties={props}\n")
                    body = np.column_stack([x, v, w, radius, glued, img, p, c])
                    np.savetxt(fh, body, fmt="X " + " ".join([pfmt] * 9 + ["%.17g"] + ["%d"] * 4 + [pfmt, "%d"]))
            fh.flush()
            fh.detach()  # atomic_file closes (fsyncs, renames) the binary file
    return len(sel)


def cmd_export(args) -> int:
    from .cli_common import _done, _err

    from .paths import LockedError

    try:
        n = export_run(args.run, args.out, fmt=args.format, frames=args.frames, force=args.force)
    except ExportError as e:
        return _err(str(e))
    except LockedError as e:
        return _err(str(e), 4)
    except OSError as e:  # writing the output (a full disk...): no partial file is left
        return _err(f"could not write {args.out}: {e.strerror or e}", 5)
    return _done(f"wrote {n} frames to {args.out} ({args.format})")


def register(sub) -> None:
    """Add ``export`` to the argparse subparsers of ``warpgran``."""
    p = sub.add_parser("export", help="export a run file's frames (LAMMPS dump, extended XYZ) for OVITO and others",
                       description="Write the frames of an HDF5 run file as a LAMMPS text dump (OVITO, LAMMPS "
                                   "tools, ase, MDAnalysis) or as extended XYZ (OVITO, ase); SI units.")
    p.add_argument("run", help="HDF5 run file (warpgran run --out)")
    p.add_argument("--format", required=True, choices=FORMATS, help="lammps: text dump; extxyz: extended XYZ")
    p.add_argument("--out", required=True, help="output file")
    p.add_argument("--frames", metavar="START:STOP:STEP", help="frames to write (Python slice or index; default all)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    p.set_defaults(func=cmd_export)
