"""Checkpoints: the complete state of a run, written atomically; bit-identical restart.

A checkpoint (HDF5) holds every array of :class:`~warpgran.model.State` — positions,
velocities (full and half step), angular velocities, forces and torques of the last
step, the neighbour list with the per-contact shear history and the positions of the
last neighbour build — plus the model's radii and glued flags, the step counter,
the time, the resolved scene (JSON), the code version and the seed (the run itself
draws no random numbers after the build).

Restart does not recompute anything: the arrays are loaded as they were and
stepping continues with the same kernels in the same order, so an interrupted and
resumed run is bit-identical to an uninterrupted one on the same device.

A run writes checkpoints through a writer, ``sim.writers.append(CheckpointWriter(path, every_steps=n))``: every
n steps and when the run is stopped (``Simulation.stop_requested``); :func:`resume` makes the Simulation that
continues one. The Simulation knows nothing of checkpoints (this module imports it, not the reverse).

Atomicity: the file is written to ``<path>.tmp``, flushed and fsync'ed, then renamed
over ``<path>`` (``os.replace``): the previous checkpoint stays complete until the
new one is.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from . import scene as sc
from .model import make_model
from .writers import Writer

FORMAT = "warpgran-checkpoint/1"
STATE_FIELDS = ("position", "position_lo", "velocity", "angular_velocity", "force", "torque", "velocity_half",
                "angular_velocity_half", "x_build", "nbr_count", "nbr_index", "nbr_hist", "step")


def write_checkpoint(path: str | Path, sim) -> Path:
    """Write the complete state of ``sim`` to ``path`` atomically. Returns the path."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs.update(format=FORMAT, code_version=__version__, scene=sim.scene.to_json(),
                           step=sim.step_count, time=sim.time, seed=sim.scene.scene.seed,
                           device=str(sim.model.device), slope=sim.slope,
                           slope_override=np.nan if sim.slope_override is None else sim.slope_override,
                           **{f"solver_{k}": v for k, v in sim.solver.segment_state().items()})
            g = f.create_group("state")
            for name in STATE_FIELDS:
                g.create_dataset(name, data=getattr(sim.state, name).numpy())
            if getattr(sim, "image_tracker", None) is not None:  # periodic image counts (frame_data.ImageTracker)
                f.create_dataset("image", data=sim.image_tracker.numpy())
            m = f.create_group("model")
            m.create_dataset("radius", data=sim.model.radius_np)
            m.create_dataset("fixed", data=sim.model.fixed_np)
            f.flush()
            os.fsync(f.id.get_vfd_handle())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


class CheckpointWriter(Writer):
    """A ``writers.Writer`` that writes the checkpoint ``path`` every ``every_steps`` steps (the run's chunks end
    at their multiples) and at the step where a run is stopped (``Simulation.stop_requested``, e.g. on SIGTERM);
    not at the plain end of a run."""

    def __init__(self, path: str | Path, *, every_steps: int):
        if not isinstance(every_steps, int) or isinstance(every_steps, bool) or every_steps < 1:
            raise ValueError(f"CheckpointWriter every_steps = {every_steps!r}: a whole number of steps >= 1")
        self.path = Path(path)
        self.every_steps = every_steps

    def write(self, sim) -> None:
        if sim.step_count % self.every_steps == 0 or sim.stop_requested:
            write_checkpoint(self.path, sim)


def read_checkpoint(path: str | Path) -> dict:
    """The checkpoint's arrays and attributes as a dict (host)."""
    with h5py.File(path, "r") as f:
        if f.attrs.get("format") != FORMAT:
            raise ValueError(f"{path} is not a warpgran checkpoint")
        out = {"attrs": dict(f.attrs), "state": {k: f["state"][k][()] for k in f["state"]},
               "radius": f["model/radius"][()], "fixed": f["model/fixed"][()]}
        out["image"] = f["image"][()] if "image" in f else None
    out["scene"] = sc.from_dict(json.loads(out["attrs"]["scene"]))
    return out


def resume(path: str | Path, *, device: str = "cpu", scene=None, solver_options=None):
    """A Simulation continuing exactly from the checkpoint at ``path``.

    ``scene`` defaults to the checkpoint's own; a different scene must describe the same grains.
    ``solver_options``: how the solver steps (``warpgran.solver.SolverOptions``)."""
    from .simulation import Simulation

    ck = read_checkpoint(path)
    scene = scene or ck["scene"]
    model = make_model(scene, radius=ck["radius"], fixed=ck["fixed"], device=device)
    from .model import make_state

    state = make_state(model, position=ck["state"]["position"])
    for name in STATE_FIELDS:
        arr = getattr(state, name)
        data = ck["state"][name]
        if tuple(arr.shape) != tuple(data.shape[: arr.ndim]):
            raise ValueError(f"checkpoint array {name} has shape {data.shape}, the scene needs {arr.shape}")
        arr.assign(data)
    sim = Simulation(scene, device=device, model=model, state=state, initialize=False,
                     solver_options=solver_options)
    if ck["image"] is not None:
        from .frame_data import ImageTracker

        ImageTracker(sim, image=ck["image"])
    a = ck["attrs"]
    sim.set_slope(float(a["slope"]), override=False)
    if not np.isnan(a["slope_override"]):
        sim.slope_override = float(a["slope_override"])
    # the segment lengths to come (they change no bit of the trajectory on the CPU, but they decide when lists
    # are rebuilt, hence x_build and the unused slots, and on CUDA the fused/per_contact schemes' bits)
    seg = {k[len("solver_"):]: int(v) for k, v in a.items() if k.startswith("solver_")}
    if seg:
        sim.solver.set_segment_state(seg)
    return sim
