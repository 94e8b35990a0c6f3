"""Fixed device work replayed as one CUDA graph: the copies and launches that run after every chunk of steps.

Between two chunks a run does the same small device work each time (the copy of the state that a failed chunk
restarts from, the time-averaged profile sample). Issued as host calls, each ``wp.copy`` or ``wp.launch`` costs the
host 5-15 us, and the card waits for them: the chunk before has just synchronised (its status was read). Captured
once and replayed, the whole sequence costs the host one ``wp.capture_launch``.

A :class:`Replay` captures its ``body`` on its first call on a CUDA device and replays that graph from then on:
the body must do the same thing every time, on arrays that live as long as the Replay (their values may change;
the arrays may not be reallocated), and must neither allocate nor read back. On the CPU the body runs directly:
the same work in the same order, so results are bit-identical with and without a graph.

The step itself has its own graphs (``warpgran.solver.Solver``: one per segment layout, with its undo copy inside).
"""

from __future__ import annotations

import warp as wp


class Replay:
    """``body()`` (device work only, the same every call: module docstring) captured as a CUDA graph on the first
    call and launched as that graph on every call; on the CPU, ``body()`` itself."""

    def __init__(self, body, *, device):
        self.body = body
        self.device = wp.get_device(device)
        self.graph = None
        self.replays = 0  # graph launches (CUDA)

    def __call__(self) -> None:
        if not self.device.is_cuda:
            self.body()
            return
        if self.graph is None:
            with wp.ScopedCapture(device=self.device) as cap:
                self.body()
            self.graph = cap.graph
        wp.capture_launch(self.graph)
        self.replays += 1


def state_copy(dst, src, *, device) -> Replay:
    """``dst.assign(src)`` (``warpgran.model.State``: every array copied) as a Replay."""
    return Replay(lambda: dst.assign(src), device=device)
