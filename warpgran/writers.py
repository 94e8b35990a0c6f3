"""The protocol of the objects that a run hands its frames to (``Simulation.writers``), and of the groups that a
run file's writer adds to the file (``io.H5Writer(extras=...)``). Imports nothing of warpgran.

Writers: ``io.H5Writer`` (frames), ``measure.ProfileWriter`` and ``workflow.RunProfiles`` (depth profiles),
``checkpoint.CheckpointWriter`` (restart files), ``warpgran.viz.rerun_writer.RerunWriter`` (Rerun recordings).
File extras: ``frame_data.ContactsOutput`` (/contacts), ``workflow.RunProfiles`` (/profiles).
"""

from __future__ import annotations


class Writer:
    """What ``Simulation`` calls on a writer; subclasses override ``write`` and, where they need them, the rest.

    - ``every_steps``: > 0, the writer's own interval [steps] (the run's chunks end at its multiples); 0, the
      run's ``output_every``.
    - ``write(sim)``: at every output step (at most once per step), and at the end of a run or when it is
      stopped (``Simulation.output(final=True)``).
    - ``failure(sim, message)``: the run stopped on a ``SimulationError`` (before the error propagates). The
      Simulation catches an ``OSError`` of one writer's ``failure`` (a full disk...), so that it stops neither the
      other writers nor the run's own error.
    - ``close(status, message=None)``: the run is over: "complete", "failed" or "interrupted", with the line
      that says why where there is one (the command line calls it: strictly for "complete", where an ``OSError``
      means the outputs are not whole; best effort, every writer, for the others).
    """

    every_steps: int = 0

    def write(self, sim) -> None:
        raise NotImplementedError(f"{type(self).__name__}.write(sim)")

    def failure(self, sim, message: str) -> None:
        """Nothing by default."""

    def close(self, status: str = "complete", message: str | None = None) -> None:
        """Nothing by default."""


class FileExtra:
    """A group that ``io.H5Writer`` adds to its run file.

    - ``create(file, sim)``: make the group (before the file goes into SWMR mode, when no group can be added).
    - ``reopen(file, sim)``: on a restart (``H5Writer(append=True)``), drop what is later than the simulation's
      step.
    - ``write_frame(file, sim)``: with every frame (nothing by default: a group written on its own schedule, as
      a ``Writer`` too).
    """

    def create(self, f, sim) -> None:
        raise NotImplementedError(f"{type(self).__name__}.create(file, sim)")

    def reopen(self, f, sim) -> None:
        raise NotImplementedError(f"{type(self).__name__}.reopen(file, sim)")

    def write_frame(self, f, sim) -> None:
        """Nothing by default."""


def close_all(writers, status: str = "complete", message: str | None = None) -> None:
    """``close(status, message)`` on every writer, in order; the first exception propagates (the caller decides:
    ``warpgran.cli`` closes the rest as "failed", best effort)."""
    for w in writers:
        w.close(status, message)


__all__ = ["Writer", "FileExtra", "close_all"]
