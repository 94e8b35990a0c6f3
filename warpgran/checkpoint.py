"""Checkpoints: the complete state of a run, written atomically; bit-identical restart.

A checkpoint (HDF5) holds every array of :class:`~warpgran.model.State` — positions,
velocities (full and half step), angular velocities, forces and torques of the last
step, the neighbour list with the per-contact shear history and the positions of the
last neighbour build — plus the model's radii and glued flags, the step counter,
the time, the resolved scene (JSON), the code version and the seed (the run itself
draws no random numbers after the build). With the spatial sorter on (``SolverOptions.sort_every``), the
state is still in the original grain order (the sorted order lives inside ``Solver.step``); the sorter's
order (``solver/sort_order``) and the steps since its last sort (``solver_sort_since``) are saved with it.

Restart does not recompute anything: the arrays are loaded as they were and
stepping continues with the same kernels in the same order, so an interrupted and
resumed run is bit-identical to an uninterrupted one on the same device.

A run writes checkpoints through a writer, ``sim.writers.append(CheckpointWriter(path, every_steps=n))``: every
n steps and when the run is stopped (``Simulation.stop_requested``); :func:`resume` makes the Simulation that
continues one. The Simulation knows nothing of checkpoints (this module imports it, not the reverse).

Atomicity: the file is written to a fresh temporary file beside it (``.NAME.XXXXXXXX.tmp``,
``O_EXCL``: a planted link is never followed; :func:`warpgran.paths.atomic_file`), flushed and
fsync'ed, then renamed over ``<path>`` (``os.replace``): the previous checkpoint stays complete
until the new one is.

Integrity and identity (format ``warpgran-checkpoint/2``): the attribute ``sha256`` is a digest of
every other attribute and every array (name, dtype, shape, bytes), checked on reading, so a changed
byte is refused instead of resuming into another trajectory; ``run_id`` and ``scene_sha256`` are those
of the run file the checkpoint belongs to. :func:`read_checkpoint` is the one place that opens
checkpoints: every way one can be unreadable ends in :class:`CheckpointError` (one line).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from . import scene as sc
from .model import make_model
from .writers import Writer

FORMAT = "warpgran-checkpoint/2"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used (missing, not HDF5, truncated, corrupt, another scene's); one line."""


STATE_FIELDS = ("position", "position_lo", "velocity", "angular_velocity", "force", "torque", "velocity_half",
                "angular_velocity_half", "x_build", "nbr_count", "nbr_index", "nbr_hist", "step")


def digest(attrs: dict, arrays: dict) -> str:
    """sha256 (hex) of the attributes (but 'sha256') and the arrays (name, dtype, shape, bytes), in a canonical
    order: the one integrity digest of warpgran's files (checkpoints, prepared states, batch checkpoints)."""
    h = hashlib.sha256()
    for k in sorted(attrs):
        if k != "sha256":
            h.update(repr((k, np.asarray(attrs[k]).tolist())).encode())
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(repr((k, a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def write_checkpoint(path: str | Path, sim) -> Path:
    """Write the complete state of ``sim`` to ``path`` atomically. Returns the path."""
    from .io import fixed_strings, scene_sha256
    from .paths import atomic_file

    path = Path(path)
    attrs = dict(format=FORMAT, code_version=__version__, scene=sim.scene.to_json(), step=sim.step_count,
                 time=sim.time, seed=sim.scene.scene.seed, device=str(sim.model.device), slope=sim.slope,
                 slope_override=np.nan if sim.slope_override is None else sim.slope_override,
                 run_id=sim.run_id, scene_sha256=scene_sha256(sim.scene),
                 **{f"solver_{k}": v for k, v in sim.solver.segment_state().items()})
    attrs = fixed_strings(attrs)  # no variable-length string: see io.fixed_strings
    arrays = {f"state/{name}": getattr(sim.state, name).numpy() for name in STATE_FIELDS}
    arrays.update({"model/radius": sim.model.radius_np, "model/fixed": sim.model.fixed_np})
    if getattr(sim, "image_tracker", None) is not None:  # periodic image counts (frame_data.ImageTracker)
        arrays["image"] = sim.image_tracker.numpy()
    order = sim.solver.sort_order()
    if order is not None:  # the spatial sorter's order (warpgran.sorter; the state itself is in grain order)
        arrays["solver/sort_order"] = order
    attrs["sha256"] = fixed_strings({"s": digest(attrs, arrays)})["s"]
    with atomic_file(path) as fh, h5py.File(fh, "w", libver="latest") as f:
        f.attrs.update(attrs)
        for name, a in arrays.items():
            f.create_dataset(name, data=a)
    return path


class CheckpointWriter(Writer):
    """A ``writers.Writer`` that writes the checkpoint ``path`` every ``every_steps`` steps (the run's chunks end
    at their multiples; 0: never on a schedule) and at the step where a run is stopped
    (``Simulation.stop_requested``, e.g. on SIGINT/SIGTERM: always, so that a stopped run can be resumed); not at
    the plain end of a run. The file is written atomically (``write_checkpoint``); an OSError (a full disk)
    propagates, the previous checkpoint staying whole."""

    def __init__(self, path: str | Path, *, every_steps: int = 0):
        if not isinstance(every_steps, int) or isinstance(every_steps, bool) or every_steps < 0:
            raise ValueError(f"CheckpointWriter every_steps = {every_steps!r}: a whole number of steps >= 1 "
                             f"(0: only when the run is stopped)")
        self.path = Path(path)
        self.every_steps = every_steps

    def write(self, sim) -> None:
        if (self.every_steps and sim.step_count % self.every_steps == 0) or sim.stop_requested:
            write_checkpoint(self.path, sim)


def read_checkpoint(path: str | Path) -> dict:
    """The checkpoint's arrays and attributes as a dict (host), its integrity checked.
    Raises CheckpointError (one line) for every checkpoint that cannot be used."""
    from .io import hdf5_truncation, text

    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint {path}: no such file")
    why = hdf5_truncation(path)
    if why:
        raise CheckpointError(f"checkpoint {why}")
    try:
        with h5py.File(path, "r") as f:
            fmt = text(f.attrs.get("format"))
            if fmt != FORMAT:
                old = isinstance(fmt, str) and fmt.startswith("warpgran-checkpoint/")
                raise CheckpointError(f"{path} is not a {FORMAT} checkpoint"
                                      + (f" (it is {fmt}, written by an older warpgran without an integrity "
                                         f"digest: restart the run)" if old else ""))
            attrs = dict(f.attrs)
            arrays = {f"state/{k}": f["state"][k][()] for k in STATE_FIELDS}
            arrays.update({"model/radius": f["model/radius"][()], "model/fixed": f["model/fixed"][()]})
            if "image" in f:  # periodic image counts (frame_data.ImageTracker), where the run tracks them
                arrays["image"] = f["image"][()]
            if "solver/sort_order" in f:  # the spatial sorter's order, where the run sorts
                arrays["solver/sort_order"] = f["solver/sort_order"][()]
    except CheckpointError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as e:
        first = (str(e).splitlines() or [type(e).__name__])[0][:200]
        raise CheckpointError(f"checkpoint {path} is unreadable ({first}): it is damaged or not a checkpoint") from None
    if text(attrs.get("sha256")) != digest(attrs, arrays):
        raise CheckpointError(f"checkpoint {path} is corrupt: the sha256 digest of its arrays and attributes "
                              f"does not match (a changed byte); it cannot be resumed from")
    attrs = {k: text(v) if isinstance(v, (bytes, np.bytes_)) else v for k, v in attrs.items()}
    out = {"attrs": attrs, "state": {k.split("/", 1)[1]: v for k, v in arrays.items() if k.startswith("state/")},
           "radius": arrays["model/radius"], "fixed": arrays["model/fixed"], "image": arrays.get("image"),
           "sort_order": arrays.get("solver/sort_order")}
    try:
        out["scene"] = sc.from_dict(json.loads(attrs["scene"]))
    except (ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"checkpoint {path}: its scene is invalid ({str(e)[:200]})") from None
    return out


def resume(path: str | Path, *, device: str = "cpu", scene=None, solver_options=None):
    """A Simulation continuing exactly from the checkpoint at ``path``.

    ``scene`` defaults to the checkpoint's own; a different scene must describe the same grains.
    ``solver_options``: how the solver steps (``warpgran.solver.SolverOptions``)."""
    from .simulation import Simulation

    ck = read_checkpoint(path)
    if scene is not None and scene != ck["scene"]:
        raise CheckpointError(f"checkpoint {path} was written for a different scene (give the scene file and --set "
                              f"options of the run that wrote it)")
    scene = scene or ck["scene"]
    if len(ck["radius"]) != len(ck["fixed"]):
        raise CheckpointError(f"checkpoint {path}: model/radius and model/fixed differ in length")
    model = make_model(scene, radius=ck["radius"], fixed=ck["fixed"], device=device)
    from .model import make_state

    state = make_state(model, position=ck["state"]["position"])
    for name in STATE_FIELDS:
        arr = getattr(state, name)
        data = ck["state"][name]
        if tuple(arr.shape) != tuple(data.shape[: arr.ndim]):
            raise CheckpointError(f"checkpoint array {name} has shape {data.shape}, the scene needs {arr.shape}")
        arr.assign(data)
    sim = Simulation(scene, device=device, model=model, state=state, initialize=False,
                     solver_options=solver_options)
    if ck["image"] is not None:
        from .frame_data import ImageTracker

        ImageTracker(sim, image=ck["image"])
    a = ck["attrs"]
    sim.run_id = str(a["run_id"])
    sim.set_slope(float(a["slope"]), override=False)
    if not np.isnan(a["slope_override"]):
        sim.slope_override = float(a["slope_override"])
    # the segment lengths to come (they change no bit of the trajectory on the CPU, but they decide when lists
    # are rebuilt, hence x_build and the unused slots, and on CUDA the fused/per_contact schemes' bits)
    seg = {k[len("solver_"):]: int(v) for k, v in a.items() if k.startswith("solver_")}
    if seg:
        sim.solver.set_segment_state(seg)
    # the spatial sorter's order and steps since its last sort (segment_state's sort_since): the same slots in
    # the steps to come, so the same sums; a run resumed with another sort_every continues correctly, not bit
    # for bit
    if ck["sort_order"] is not None:
        if len(ck["sort_order"]) != model.n:
            raise CheckpointError(f"checkpoint {path}: solver/sort_order has {len(ck['sort_order'])} grains, the "
                                  f"model {model.n}")
        try:
            sim.solver.set_sort_order(ck["sort_order"])
        except ValueError as e:
            raise CheckpointError(f"checkpoint {path}: {e}") from None
    return sim
