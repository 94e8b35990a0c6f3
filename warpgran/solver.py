"""The time stepper: neighbour lists with a Verlet skin (Warp's ``wp.HashGrid`` or our counting-sort cell
list over the same cells, ``Solver.cell_list``), and velocity Verlet steps (split into kernels per
``Solver.scheme``), captured as a CUDA graph on GPUs.

``Solver.step(state, control, steps)`` advances a state in place in segments
(a neighbour rebuild, then ``Solver.segment`` steps), several segments per graph
launch; after each launch one two-integer flag is read back to adapt the segment
length or undo the launch (see ``step``). Failures are flagged in a device ``status`` array that the caller
reads when it wants (``Solver.check``).

Periodicity with the hash grid: ``wp.HashGrid`` wraps cell indices with a
modulo, so it is periodic along an axis only if (cells x cell width) equals
the box length exactly. The cell width is chosen as L_x / floor(L_x / cutoff);
in 3D the z coordinate handed to the grid is rescaled by (cell width)/(L_z/n_z)
so that z tiles exactly too (queries use a radius enlarged by that factor).
The cell list bins the same grid points into the same cells (x and z periodic,
y clamped). Distances are always minimum-image distances in physical space.

Speed knobs (none changes the physics; measured in docs/benchmarks.md): ``scheme``,
``cell_list``, ``shear_reference`` (the rebuild test), ``backoff`` (segment lengths),
``max_segment``, ``launch_steps``.
"""

from __future__ import annotations

import math
import os
from types import SimpleNamespace

import numpy as np
import warp as wp

from .kernels import STATUS_NAN, STATUS_NEIGHBOR_OVERFLOW, STATUS_OK, STATUS_OVERLAP
from .model import Control, Model, State

wp.set_module_options({"enable_backward": False})  # nothing here is differentiated: no adjoint code


SCHEMES = ("two_pass", "fused", "per_contact")
# quiet segments at the backoff ceiling before twice the length is tried again (Solver.backoff)
PROBE_SEGMENTS = 256
# neighbour search by our counting-sort cell list instead of Warp's HashGrid (Solver.cell_list) by default up to
# this many grains (measured faster at 9328 grains on an H100 and on the CPU; larger sizes not measured)
CELL_LIST_MAX_GRAINS = 16384


class SimulationError(RuntimeError):
    """A run stopped on a failure (blow-up, neighbour overflow); the message says when, where and why."""


class Solver:
    """Neighbour lists and velocity Verlet for one Model on its device."""

    def __init__(self, model: Model, *, height_hint: float | None = None, use_graph: bool = True):
        self.model = model
        k = model.kernels
        self.k = k
        dev = model.device
        n, m = model.n, model.max_neighbors
        self.cutoff = 2.0 * model.r_max + model.skin
        Lx = model.box[0]
        nx = max(1, int(Lx // self.cutoff))
        self.cell = Lx / nx
        nz, self.z_scale = 1, 1.0
        if model.dim == 3:
            Lz = model.box[2]
            nz = max(1, int(Lz // self.cutoff))
            self.z_scale = self.cell / (Lz / nz)
        height = height_hint if height_hint is not None else 1.5 * Lx
        ny = max(1, min(int(math.ceil(height / self.cell)), max(1, 2**26 // (nx * nz))))
        # a batch of scenes (warpgran.batch): scene k's grid points are lifted by k * span + 2 cells, span a whole
        # number of cells above the tallest scene plus two cutoffs, so that cells never hold two scenes' grains
        # (grains flying above their scene's span only cost search time: their physical distance keeps them
        # unlisted); the reference flow has ``ref_bins`` bins per scene
        self.n_scenes = int(getattr(model, "n_scenes", 1))
        self.ref_bins = ny
        offset = np.zeros(1)
        if model.features.batched:
            self.ref_bins = int(math.ceil(height / self.cell)) + 4
            self.scene_span = self.ref_bins * self.cell
            ny = self.n_scenes * self.ref_bins
            if nx * ny * nz > 2**28:
                raise ValueError(f"a batch of {self.n_scenes} scenes needs {nx * ny * nz} neighbour cells (> 2^28): "
                                 "split it into smaller batches")
            offset = model.scene_index_np * self.scene_span + 2.0 * self.cell
        self.grid = wp.HashGrid(nx, ny, nz, device=dev, dtype=k.F)
        self.grid.reserve(n)
        self.grid_dims = (nx, ny, nz)
        # neighbour search: Warp's HashGrid (radix sort) or our counting-sort cell list over the same cells
        # (same rows bit for bit; WARPGRAN_CELL_LIST=1|0 overrides the default, see Solver.cell_list)
        env = os.environ.get("WARPGRAN_CELL_LIST")
        self._cell_list = None if env is None else env == "1"
        self._cells = None
        self.points = wp.zeros(n, dtype=k.vec3, device=dev)
        self.grid_offset = wp.array(offset.astype(wp.dtype_to_numpy(k.F)), dtype=k.F, device=dev)
        index = model.scene_index_np if model.features.batched else np.zeros(1)
        self.scene_index = wp.array(np.asarray(index, dtype=np.int32), dtype=wp.int32, device=dev)
        self.new_count = wp.zeros(n, dtype=wp.int32, device=dev)
        self.new_index = wp.zeros((m, n), dtype=wp.int32, device=dev)
        self.new_hist = wp.zeros((m, n), dtype=k.hist, device=dev)
        self.rebuild_flag = wp.zeros(2, dtype=wp.int32, device=dev)  # [moved > skin/4, moved > skin/2]
        self.segment = 16  # steps between neighbour rebuilds: quartered on an undo, doubled when quiet
        self.max_segment = 1024  # an undo discards at most this many steps; a rebuild per 1024 steps is ~0.1 us/step
        # after an undo at length L, segments stay <= L/2 until PROBE_SEGMENTS quiet segments at that ceiling (in a
        # flow, rare grains cross the allowance of long segments: without it the length cycles L/4 .. L and every
        # return to L risks another undo; docs/benchmarks.md, "Segment backoff")
        self.backoff = True
        self._ceiling, self._quiet = self.max_segment, 0
        self.launch_steps = 256  # whole segments per graph launch (one host synchronisation each)
        self.max_graphs = 16  # captured graphs kept (least recently used dropped)
        self.redone_launches = 0  # launches undone because a grain moved past skin/2
        self.redone_steps = 0  # the steps of those launches (computed twice)
        self.rebuilds = 0  # neighbour rebuilds in launches that were kept
        self._backup = None
        self._backup_of = None
        self.status = wp.zeros(4, dtype=wp.int32, device=dev)
        # page-locked host mirrors: a read-back is one small copy and a wait, no allocation
        pinned = wp.get_device(dev).is_cuda
        self._flag_host = wp.zeros(2, dtype=wp.int32, device="cpu", pinned=pinned)
        self._status_host = wp.zeros(4, dtype=wp.int32, device="cpu", pinned=pinned)
        self.rebuild_count = wp.zeros(1, dtype=wp.int32, device=dev)
        self._graphs: dict = {}
        # the step loop is captured as a graph on every device (CUDA graphs; Warp's CPU graphs cut the
        # per-launch Python overhead); set False to launch kernels one by one (debugging)
        self.use_graph = use_graph and os.environ.get("WARPGRAN_GRAPH", "1") != "0"
        # how a step is split into kernels (SCHEMES, see Solver.scheme): WARPGRAN_SCHEME=two_pass|fused|per_contact
        self.scheme = os.environ.get("WARPGRAN_SCHEME") or None
        self._slots = None  # per-contact force and torque slots [padded slot, grain] (per_contact only)
        self._pong = None
        self._pong_of = None
        F = k.F
        self._dt = F(model.dt)
        self._skin = F(model.skin)
        self._reach = F(2.0 * model.r_max)
        # reference shear flow for the rebuild criterion: mean v_x in bins of one cell height, set at each rebuild
        nb = self.ref_bins * self.n_scenes
        self._ref_sum = wp.zeros(nb, dtype=F, device=dev)
        self._ref_count = wp.zeros(nb, dtype=F, device=dev)
        self._ref_v = wp.zeros(nb, dtype=F, device=dev)
        self._ref_g = wp.zeros(1, dtype=F, device=dev)
        self.u_ref = wp.zeros(n, dtype=F, device=dev)
        self._shear_reference = True
        self._box = model.box_vec
        self._coef = (F(model.kn), F(model.kt), F(model.cn), F(model.mu), F(model.ct))

    @property
    def scheme(self) -> str:
        """How a step is split into kernels (the same arithmetic; on the CPU the same trajectory bit for bit):

        - ``"two_pass"`` (default): drift, then force_kick (one thread per grain gathers its neighbours): 2
          launches per step, the least memory traffic.
        - ``"fused"``: force_kick of step n and drift of step n + 1 in one launch (ping-pong buffers).
        - ``"per_contact"``: one thread per listed contact writes its force to a slot, then one thread per grain
          sums its slots, kicks and drifts the next step: 2 launches, each with one or two dependent memory
          loads instead of one per neighbour. On an H100, 25 % faster than two_pass for the paper's 9328-grain
          layer (benchmarks/flow_latency.py and latency_probe.py, 2026-12-14; docs/benchmarks.md): choose it
          for small systems on GPUs.

        Not the default on GPUs: there nvcc contracts a*b + c into FMAs per kernel, so fused and per_contact
        differ from two_pass in the last bits, and as their segment ends run other kernels, a run is then not
        guaranteed to be bit-identical to itself when split differently (resume from a checkpoint). two_pass
        runs the same kernels at every step."""
        return self._scheme or "two_pass"

    @scheme.setter
    def scheme(self, name: str | None) -> None:
        if name is not None and name not in SCHEMES:
            raise ValueError(f"scheme {name!r} (Solver.scheme, WARPGRAN_SCHEME): expected one of "
                             f"{', '.join(SCHEMES)} or None")
        self._scheme = name

    @property
    def cell_list(self) -> bool:
        """Find neighbours in a counting-sort cell list (a memset of the counts, then three short launches: bin
        with an atomic rank, exclusive scan, fill) instead of Warp's ``HashGrid.build`` (a radix sort): the same
        neighbour rows, so the same trajectory bit for bit (also on an H100). Default (None): on up to
        ``CELL_LIST_MAX_GRAINS`` grains, where it was measured faster (H100, benchmarks/latency_probe.py,
        2026-12-14: rebuild 65 against 116 µs at 9328 grains; docs/benchmarks.md); larger systems keep the hash
        grid of the measured throughput figures."""
        if self._cell_list is None:
            return self.model.n <= CELL_LIST_MAX_GRAINS
        return self._cell_list

    @cell_list.setter
    def cell_list(self, on: bool | None) -> None:
        self._cell_list = None if on is None else bool(on)  # captured graphs are keyed by it

    @property
    def shear_reference(self) -> bool:
        """Measure displacements for the rebuild criterion relative to the mean flow profile v_x(y) of the last
        rebuild (True, default) or to rest (False: the classic max displacement < skin/2)."""
        return self._shear_reference

    @shear_reference.setter
    def shear_reference(self, on: bool) -> None:
        self._shear_reference = bool(on)
        if not on:
            self.u_ref.zero_()
            self._ref_g.zero_()
        self._graphs.clear()

    # ------------------------------------------------------------ neighbours

    def rebuild(self, state: State) -> None:
        """Rebuild the neighbour list from the current positions, keeping the shear history of listed pairs."""
        k, md = self.k, self.model
        n = md.n
        wp.launch(k.grid_points, n, inputs=[state.position, k.F(self.z_scale), self.grid_offset, self.points,
                                            state.x_build, self.rebuild_count], device=md.device)
        cells = self.cell_list
        if cells:
            self._bin_cells()
        else:
            self.grid.build(self.points, self.cell)
        if self.shear_reference:
            cell = k.F(self.cell)
            nb = self.ref_bins
            wp.launch(k.ref_accumulate, n, inputs=[state.position, state.velocity, md.inv_mass, self.scene_index, cell,
                                                   nb, self._ref_sum, self._ref_count], device=md.device)
            if md.features.batched:
                self._ref_g.zero_()
            wp.launch(k.ref_finalize, self.n_scenes, inputs=[self._ref_sum, self._ref_count, cell, nb, self._ref_v,
                                                             self._ref_g], device=md.device)
            wp.launch(k.ref_assign, n, inputs=[state.x_build, self.scene_index, self._ref_v, cell, nb, self.u_ref],
                      device=md.device)
        rows = [state.nbr_count, state.nbr_index, state.nbr_hist, self.new_count, self.new_index, self.new_hist,
                self.status]
        if cells:
            c = self._cells
            wp.launch(k.build_neighbors_cells, n,
                      inputs=[self.points, k.F(1.0 / self.cell), *self.grid_dims, c.start, c.count, c.grains,
                              state.position, md.radius, md.inv_mass, k.F(md.skin), self._box, *rows],
                      device=md.device)
        else:
            wp.launch(k.build_neighbors, n,
                      inputs=[self.grid.id, self.points, state.position, md.radius, md.inv_mass, k.F(md.r_max), k.F(md.skin),
                              k.F(self.z_scale), self._box, *rows],
                      device=md.device)
        wp.launch(k.copy_neighbors, n, inputs=[self.new_count, self.new_index, self.new_hist,
                                               state.nbr_count, state.nbr_index, state.nbr_hist], device=md.device)

    def _bin_cells(self) -> None:
        """The cell list of ``self.points``: count per cell (atomic ranks), exclusive scan, fill."""
        k, md = self.k, self.model
        nx, ny, nz = self.grid_dims
        if self._cells is None:
            nc, n = nx * ny * nz, md.n
            z = lambda m: wp.zeros(m, dtype=wp.int32, device=md.device)  # noqa: E731
            self._cells = SimpleNamespace(count=z(nc), start=z(nc), grain_cell=z(n), grain_rank=z(n), grains=z(n))
        c = self._cells
        c.count.zero_()
        wp.launch(k.cell_bin, md.n, inputs=[self.points, k.F(1.0 / self.cell), nx, ny, nz, c.count, c.grain_cell,
                                            c.grain_rank], device=md.device)
        wp.utils.array_scan(c.count, c.start, inclusive=False)
        wp.launch(k.cell_fill, md.n, inputs=[c.grain_cell, c.grain_rank, c.start, c.grains], device=md.device)

    # ------------------------------------------------------------------ step

    def initialize(self, state: State, control: Control) -> None:
        """Build the neighbour list and compute the forces of the initial positions (no motion)."""
        wp.copy(state.velocity_half, state.velocity)
        wp.copy(state.angular_velocity_half, state.angular_velocity)
        self.rebuild(state)
        self._force_kick(state, control, self.k.F(0.0))

    def _force_kick(self, state: State, control: Control, dt, buf=None) -> None:
        """Forces at the positions of ``buf`` (default: the state's (x, x_lo, v_half, w_half)) and the kick."""
        k, md = self.k, self.model
        x, lo, vh, wh = buf or (state.position, state.position_lo, state.velocity_half, state.angular_velocity_half)
        wp.launch(
            k.force_kick, md.n,
            inputs=[x, lo, vh, wh, md.radius, md.inv_mass, md.inv_inertia, state.nbr_count, state.nbr_index,
                    state.nbr_hist, control.gravity, self._box, dt, *self._coef, k.F(md.max_overlap), state.force,
                    state.torque, state.velocity, state.angular_velocity, self.status],
            device=md.device,
        )

    def _drift(self, state: State, control: Control, nth: int) -> None:
        """Half kick and drift of the ``nth`` step after the last rebuild."""
        k, md = self.k, self.model
        wp.launch(
            k.drift, md.n,
            inputs=[state.position, state.position_lo, state.velocity, state.force, state.angular_velocity,
                    state.torque, md.inv_mass, md.inv_inertia, control.gravity, self._box, self._dt, state.x_build,
                    self.u_ref, k.F(nth * md.dt), self._ref_g, self._reach, self._skin, state.velocity_half,
                    state.angular_velocity_half, self.rebuild_flag, self.status, state.step],
            device=md.device,
        )

    def _step_once(self, state: State, control: Control, nth: int) -> None:
        self._drift(state, control, nth)
        self._force_kick(state, control, self._dt)

    def _fused(self, state: State, control: Control, src, dst, nth: int) -> None:
        """force_kick of one step and the drift of the next, the ``nth`` after the last rebuild."""
        k, md = self.k, self.model
        wp.launch(
            k.step_fused, md.n,
            inputs=[*src, md.radius, md.inv_mass, md.inv_inertia, state.nbr_count, state.nbr_index, state.nbr_hist,
                    control.gravity, self._box, self._dt, *self._coef, k.F(md.max_overlap), state.force, state.torque,
                    state.velocity, state.angular_velocity, state.x_build, self.u_ref, k.F(nth * md.dt), self._ref_g,
                    self._reach, self._skin, *dst,
                    self.rebuild_flag, self.status, state.step],
            device=md.device,
        )

    def _per_contact(self, state: State, control: Control, dt, drift_nth: int) -> None:
        """Contact forces one thread per listed contact, then per grain: sum, kick and (``drift_nth`` > 0) the drift
        of the ``drift_nth`` step after the last rebuild."""
        k, md = self.k, self.model
        if self._slots is None:
            rows = 8 * ((md.max_neighbors + 7) // 8)
            self._slots = (wp.zeros((rows, md.n), dtype=k.vec, device=md.device),
                           wp.zeros((rows, md.n) if md.features.rotation else (1, 1), dtype=k.ang, device=md.device))
        sf, st = self._slots
        wp.launch(
            k.contact_forces, (md.max_neighbors, md.n),
            inputs=[state.position, state.position_lo, state.velocity_half, state.angular_velocity_half, md.radius,
                    md.inv_mass, state.nbr_count, state.nbr_index, state.nbr_hist, self._box, dt, *self._coef,
                    k.F(md.max_overlap), sf, st, self.status],
            device=md.device,
        )
        wp.launch(
            k.kick_drift, md.n,
            inputs=[sf, st, state.nbr_count, md.inv_mass, md.inv_inertia, control.gravity, dt, state.force,
                    state.torque, state.velocity, state.angular_velocity, int(drift_nth > 0), state.position,
                    state.position_lo, self._box, state.x_build, self.u_ref, k.F(max(drift_nth, 0) * md.dt),
                    self._ref_g, self._reach, self._skin, state.velocity_half, state.angular_velocity_half,
                    self.rebuild_flag, self.status, state.step],
            device=md.device,
        )

    def _segment(self, state: State, control: Control, steps: int) -> None:
        """A neighbour rebuild, then ``steps`` velocity-Verlet steps in the kernels of ``self.scheme``.
        fused: drift, then steps - 1 launches of step_fused (force_kick of step n with the drift of step n + 1)
        that alternate between the state's (x, x_lo, v_half, w_half) and a second set of buffers, then
        force_kick. per_contact: drift, then per step contact_forces and kick_drift (with the next drift but the
        last)."""
        self.rebuild(state)
        scheme = self.scheme
        if scheme == "per_contact":
            self._drift(state, control, 1)
            for nth in range(1, steps + 1):
                self._per_contact(state, control, self._dt, nth + 1 if nth < steps else 0)
            return
        if scheme == "two_pass" or steps < 2:
            for nth in range(1, steps + 1):
                self._step_once(state, control, nth)
            return
        own = (state.position, state.position_lo, state.velocity_half, state.angular_velocity_half)
        if self._pong is None or self._pong_of is not state:
            self._pong, self._pong_of = tuple(wp.zeros_like(a) for a in own), state  # x_lo stays 0 unless "mixed"
        self._drift(state, control, 1)
        cur, nxt = own, self._pong
        for nth in range(2, steps + 1):
            self._fused(state, control, cur, nxt, nth)
            cur, nxt = nxt, cur
        self._force_kick(state, control, self._dt, buf=cur)
        if cur is not own:
            for a, b in zip(own, cur):
                wp.copy(a, b)

    def _segments(self, state: State, control: Control, steps: int, count: int) -> None:
        """``count`` segments of (neighbour rebuild, ``steps`` steps), after clearing the flags and
        saving the state to the undo copy: one graph launch (captured once per (steps, count))."""
        if self._backup is None or self._backup_of is not state:
            self._backup, self._backup_of = state.clone(), state  # device copy to undo a launch
        dev = wp.get_device(self.model.device)

        def body():
            wp.launch(_clear_flag, 1, inputs=[self.rebuild_flag], device=dev)  # a kernel node, not a memset
            if dev.is_cuda:
                self._backup.assign(state)  # copy nodes inside the CUDA graph
            for _ in range(count):
                self._segment(state, control, steps)

        if not self.use_graph:
            if not dev.is_cuda:
                self._backup.assign(state)
            body()
            return
        key = (id(state), id(control), steps, count, self.scheme, self.cell_list)
        entry = self._graphs.pop(key, None)
        if entry is None:
            if not dev.is_cuda:
                self._backup.assign(state)
            with wp.ScopedCapture(device=dev) as cap:
                body()
            entry = (cap.graph, state, control)  # keep the arrays alive with the graph
            while len(self._graphs) >= self.max_graphs:
                self._graphs.pop(next(iter(self._graphs)))  # least recently used
        elif not dev.is_cuda:
            self._backup.assign(state)
        self._graphs[key] = entry
        wp.capture_launch(entry[0])

    def step(self, state: State, control: Control, steps: int = 1) -> None:
        """Advance ``state`` by ``steps`` time steps in place.

        The steps run in segments of ``segment`` steps, each starting with a neighbour rebuild,
        ``launch_steps`` or more steps (whole segments) per graph launch, with no host
        synchronisation inside a launch. The drift kernel flags a grain whose displacement since its
        segment's rebuild exceeds the allowance (a contact may have been missed): then the launch is
        undone from a device copy and retried with segments four times shorter; segments double (up
        to ``max_segment``, and with ``backoff`` to half the length of the last undo until
        ``PROBE_SEGMENTS`` quiet segments at that ceiling) after a launch in which no grain used half
        the allowance of a segment twice as long. Results do not depend on when lists are rebuilt (unlisted pairs are out of
        contact; sums run in the sorted list order), so the segment length changes no bit of the
        trajectory.

        The allowance. Classic (``shear_reference = False``): every displacement below skin/2, so no
        pair closes by more than the skin. Relative to the mean flow (default): at each rebuild the
        mean v_x(y) of the grains in bins one cell high is interpolated linearly (Lipschitz constant
        G) and each grain's displacement is measured against u_i tau e_x, u_i the profile at its
        build height, tau the time since the rebuild. A pair listed neither way closes by at most
        |d_i| + |d_j| + G tau (2 r_max + |d_i| + |d_j|) (their build heights differ by at most that
        bracket when they touch), so every |d| < (skin - 2 r_max G tau) / (2 (1 + G tau)) is safe: in
        a shear flow, where grains 20 m/s apart in absolute terms barely move relative to their
        neighbours, rebuilds are 3-4x rarer (docs/benchmarks.md); at rest it is the classic test.
        """
        done = 0
        while done < steps:
            left = steps - done
            seg = min(self.segment, left)
            count = 1
            while 2 * count * seg <= min(left, max(self.launch_steps, seg)):
                count *= 2
            self._segments(state, control, seg, count)
            flags = self._read(self.rebuild_flag, self._flag_host)  # the one synchronisation per launch
            if flags[1]:
                # a grain moved past skin/2 within a segment: undo the launch, retry with shorter segments
                state.assign(self._backup)
                self.redone_launches += 1
                self.redone_steps += seg * count
                if seg == 1:
                    raise SimulationError(
                        f"a grain moved more than half the Verlet skin ({0.5 * self.model.skin:.3g} m) in one "
                        f"step after step {int(state.step.numpy()[0])}: the time step is too large for the "
                        f"velocities (or raise neighbors.skin)")
                self.segment = max(1, seg // 4)
                if self.backoff:
                    self._ceiling, self._quiet = max(1, seg // 2), 0
                continue
            done += seg * count
            self.rebuilds += count
            if not flags[0] and seg == self.segment:
                top = min(self._ceiling, self.max_segment) if self.backoff else self.max_segment
                if 2 * seg <= top:
                    self.segment = 2 * seg
                elif seg < self.max_segment:
                    # at the ceiling an undo left: probe twice the length again after PROBE_SEGMENTS quiet ones
                    self._quiet += count
                    if self._quiet >= PROBE_SEGMENTS:
                        self._ceiling, self._quiet = 2 * seg, 0

    def segment_state(self) -> dict:
        """The adaptive segment length and its backoff ceiling (for checkpoints: a resumed run then rebuilds its
        lists at the same steps as an uninterrupted one)."""
        return {"segment": int(self.segment), "ceiling": int(self._ceiling), "quiet": int(self._quiet)}

    def set_segment_state(self, d: dict) -> None:
        self.segment = int(d.get("segment", self.segment))
        self._ceiling = int(d.get("ceiling", self._ceiling))
        self._quiet = int(d.get("quiet", self._quiet))

    # ---------------------------------------------------------------- checks

    def _read(self, src: wp.array, host: wp.array) -> np.ndarray:
        """A small device array as numpy, through its page-locked host mirror (waits for the device)."""
        wp.copy(host, src)
        wp.synchronize_device(self.model.device)
        return host.numpy().copy()

    def check(self, state: State) -> None:
        """Read the device status (one synchronisation) and raise SimulationError on a failure."""
        s = self._read(self.status, self._status_host)
        if s[0] == STATUS_OK:
            return
        step = int(state.step.numpy()[0])
        t = step * self.model.dt
        x = state.position.numpy()
        i = int(s[1])
        where = f"grain {i} at x = {np.array2string(x[i], precision=4)} m" if 0 <= i < len(x) else f"grain {i}"
        if s[0] == STATUS_NAN:
            msg = (f"non-finite position at or before step {step} (t = {t:.6g} s), {where}: "
                   f"the time step ({self.model.dt:.3g} s) is probably too large for the contact stiffness")
        elif s[0] == STATUS_OVERLAP:
            j = int(s[2])
            pair = ""
            if 0 <= i < len(x) and 0 <= j < len(x):
                v = state.velocity.numpy()
                pair = (f" (at {np.array2string(x[j], precision=4)} m; radii {self.model.radius_np[i]:.4g}, "
                        f"{self.model.radius_np[j]:.4g} m; velocities {np.array2string(v[i], precision=3)}, "
                        f"{np.array2string(v[j], precision=3)} m/s)")
            msg = (f"overlap above {self.model.max_overlap:g} of the radius at or before step {step} (t = {t:.6g} s), "
                   f"{where} with grain {j}{pair}: the time step ({self.model.dt:.3g} s) is too large or the "
                   f"contacts too soft for the load (raise material.youngs_modulus or lower time.dt_factor)")
        elif s[0] == STATUS_NEIGHBOR_OVERFLOW:
            msg = (f"more than {self.model.max_neighbors} neighbours for {where} at step {step}: "
                   f"raise neighbors.max_neighbors or lower neighbors.skin")
        else:
            msg = f"unknown failure code {int(s[0])} at step {step}"
        raise SimulationError(msg)

    def neighbor_pairs(self, state: State) -> set[tuple[int, int]]:
        """The listed pairs (i, j), i < j, as a host set (for tests and diagnostics)."""
        cnt = state.nbr_count.numpy()
        idx = state.nbr_index.numpy()
        out = set()
        for i in np.nonzero(cnt)[0]:
            for j in idx[: cnt[i], i]:
                out.add((min(i, int(j)), max(i, int(j))))
        return out




@wp.kernel
def _clear_flag(flag: wp.array(dtype=wp.int32)):
    flag[0] = 0
    flag[1] = 0
