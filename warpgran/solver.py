"""The time stepper: velocity Verlet steps (split into kernels per ``Solver.scheme``) between neighbour
rebuilds (``warpgran.neighbors.NeighborList``), captured as a CUDA graph on GPUs.

``Solver.step(state, control, steps)`` advances a state in place in segments
(a neighbour rebuild, then ``Solver.segment`` steps), several segments per graph
launch; after each launch one two-integer flag is read back to adapt the segment
length or undo the launch (see ``step``). Failures are flagged in a device ``status`` array that the caller
reads when it wants (``Solver.check``, ``Solver.read_status``).

Speed knobs (none changes the physics; measured in docs/benchmarks.md) are the fields of ``SolverOptions``,
passed as ``Simulation(..., solver_options=...)``: ``scheme``, ``cell_list``, ``use_graph``, ``shear_reference``
(the rebuild test), ``backoff`` (segment lengths), ``max_segment``, ``launch_steps``, and ``sort_every`` /
``sort_key`` (the spatial sorter, ``warpgran.sorter``: the grains in cell order inside ``Solver.step``, in the
original order outside; it changes the summation order, so the last bits); each is also an attribute of
``Solver`` that may be changed between runs. The library reads no environment variable: the command line maps its
flags and the environment onto the options (``cli.solver_options``).
"""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import warp as wp

from .kernels import STATUS_NAN, STATUS_NEIGHBOR_OVERFLOW, STATUS_OK, STATUS_OVERLAP
from .model import Control, Model, State
from .neighbors import NeighborList
from .sorter import SORT_KEYS, Sorter, check_sort_every

wp.set_module_options({"enable_backward": False})  # nothing here is differentiated: no adjoint code


SCHEMES = ("two_pass", "fused", "per_contact", "tiled")
# quiet segments at the backoff ceiling before twice the length is tried again (Solver.backoff)
PROBE_SEGMENTS = 256


class SimulationError(RuntimeError):
    """A run stopped on a failure (blow-up, neighbour overflow); the message says when, where and why."""


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """How the solver steps (speed and debugging, not physics: on the CPU none changes a bit of the trajectory;
    measured costs in docs/benchmarks.md). Passed as ``Simulation(..., solver_options=...)`` or ``Batch``; the
    command line builds one from ``--scheme``, ``--cell-list`` / ``--no-cell-list``, ``--no-graph``.

    - ``scheme``: how a step is split into kernels, one of ``SCHEMES`` (None: ``"two_pass"``; ``Solver.scheme``).
    - ``cell_list``: neighbour search by the counting-sort cell list (True) or Warp's hash grid (False); None:
      the cell list up to ``neighbors.CELL_LIST_MAX_GRAINS`` grains (``NeighborList.cell_list``).
    - ``use_graph``: capture the step loop as a graph (False: launch kernels one by one, for debugging).
    - ``shear_reference``: the rebuild test measures displacements from the mean flow (``Solver.step``).
    - ``backoff``: after an undo, hold segments at half its length for a while (``Solver.step``).
    - ``max_segment``: longest segment [steps] between rebuilds (an undo discards at most this many steps).
    - ``launch_steps``: steps (whole segments) per graph launch, one host synchronisation each (None:
      ``LAUNCH_STEPS`` by device: 256 on a GPU, 1 on the CPU, where a graph of one segment replayed again and
      again runs faster than one of many segments; docs/benchmarks.md, "Graph launches on the CPU").
    - ``sort_every``: steps between spatial sorts of the grains (``warpgran.sorter``; 0: off, the default),
      counted from the first step the solver takes with it (a sort then, and every ``sort_every`` steps, a
      launch ending there). It changes the summation order of the forces, so a sorted run agrees with an
      unsorted one to round-off, not bit for bit (and is bit-identical to itself, however split or resumed).
    - ``sort_key``: the order of the sort, ``"morton"`` (Z-order of the neighbour cells, default) or
      ``"cell"`` (the cell list's row-major order); see ``warpgran.sorter.SORT_KEYS``.
    """

    scheme: str | None = None
    cell_list: bool | None = None
    use_graph: bool = True
    shear_reference: bool = True
    backoff: bool = True
    max_segment: int = 1024
    launch_steps: int | None = None
    sort_every: int = 0
    sort_key: str = "morton"

    def __post_init__(self):
        if self.scheme is not None and self.scheme not in SCHEMES:
            raise ValueError(f"SolverOptions.scheme = {self.scheme!r}: expected one of {', '.join(SCHEMES)} or None")
        for name in ("cell_list", "use_graph", "shear_reference", "backoff"):
            v = getattr(self, name)
            if not isinstance(v, bool) and not (v is None and name == "cell_list"):
                raise ValueError(f"SolverOptions.{name} = {v!r}: expected True or False"
                                 + (" (or None: by size)" if name == "cell_list" else ""))
        for name in ("max_segment", "launch_steps"):
            v = getattr(self, name)
            if v is None and name == "launch_steps":
                continue
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"SolverOptions.{name} = {v!r}: a whole number of steps >= 1")
        check_sort_every(self.sort_every, name="SolverOptions.sort_every")
        if self.sort_key not in SORT_KEYS:
            raise ValueError(f"SolverOptions.sort_key = {self.sort_key!r}: expected one of {', '.join(SORT_KEYS)}")


# Steps per graph launch when SolverOptions.launch_steps is None. On the card, long launches keep the host out of
# the way (one synchronisation each). On the CPU (Warp 1.19), a captured graph of many segments replays slower per
# step than a graph of one segment replayed many times, and slower than direct launches; one segment per launch
# is the fastest of the three (docs/benchmarks.md, CPU, 2026-12-24).
LAUNCH_STEPS = {"cuda": 256, "cpu": 1}


class Solver:
    """Neighbour lists and velocity Verlet for one Model on its device."""

    def __init__(self, model: Model, *, height_hint: float | None = None, options: SolverOptions | None = None):
        self.model = model
        k = model.kernels
        self.k = k
        dev = model.device
        opts = options or SolverOptions()
        self.status = wp.zeros(4, dtype=wp.int32, device=dev)
        # neighbour search: Warp's HashGrid (radix sort) or our counting-sort cell list over the same cells (same
        # rows bit for bit), the reference flow of the rebuild test
        self.neighbors = NeighborList(model, self.status, height_hint=height_hint, cell_list=opts.cell_list,
                                      shear_reference=opts.shear_reference)
        self.rebuild_flag = wp.zeros(2, dtype=wp.int32, device=dev)  # [moved > skin/4, moved > skin/2]
        # an undo discards at most max_segment steps; a rebuild per 1024 steps is ~0.1 us/step
        self.max_segment = opts.max_segment
        self.segment = min(16, self.max_segment)  # steps between rebuilds: quartered on an undo, doubled when quiet
        # after an undo at length L, segments stay <= L/2 until PROBE_SEGMENTS quiet segments at that ceiling (in a
        # flow, rare grains cross the allowance of long segments: without it the length cycles L/4 .. L and every
        # return to L risks another undo; docs/benchmarks.md, "Segment backoff")
        self.backoff = opts.backoff
        self._ceiling, self._quiet = self.max_segment, 0
        # whole segments per graph launch (one host synchronisation each)
        self.launch_steps = (opts.launch_steps if opts.launch_steps is not None
                             else LAUNCH_STEPS["cuda" if wp.get_device(dev).is_cuda else "cpu"])
        self.max_graphs = 16  # captured graphs kept (least recently used dropped)
        self.redone_launches = 0  # launches undone because a grain moved past skin/2
        self.redone_steps = 0  # the steps of those launches (computed twice)
        self.rebuilds = 0  # neighbour rebuilds in launches that were kept
        self._backup = None
        self._backup_of = None
        # page-locked host mirrors: a read-back is one small copy and a wait, no allocation
        pinned = wp.get_device(dev).is_cuda
        self._flag_host = wp.zeros(2, dtype=wp.int32, device="cpu", pinned=pinned)
        self._status_host = wp.zeros(4, dtype=wp.int32, device="cpu", pinned=pinned)
        self._graphs: dict = {}
        self._launched_once: set = set()  # CPU graph keys launched once without a capture (``_segments``)
        # the step loop is captured as a graph on every device (CUDA graphs; Warp's CPU graphs cut the
        # per-launch Python overhead); False launches kernels one by one (debugging)
        self.use_graph = bool(opts.use_graph)
        self.scheme = opts.scheme  # how a step is split into kernels (SCHEMES, see Solver.scheme)
        self._slots = None  # per-contact force and torque slots [padded slot, grain] (per_contact only)
        self._pong = None
        self._pong_of = None
        F = k.F
        self.box = model.box_vec  # periodic lengths [m] as the kernels' vector
        fill = k.fill
        per_scene = {}
        if model.features.scene_material:  # each scene's coefficients, through the grain's scene index (sorted too)
            coef = np.asarray(model.scene_coefficients, dtype=np.float64)  # [scene, (kn, kt, cn, mu, ct)]
            per_scene = {f"{c}_scene": wp.array(coef[:, j].astype(wp.dtype_to_numpy(F)), dtype=F, device=dev)
                         for j, c in enumerate(("kn", "kt", "cn", "mu", "ct"))}
            per_scene["scene"] = self.neighbors.scene_index
        self.contact_params = fill(k.ContactParams, kn=F(model.kn), kt=F(model.kt), cn=F(model.cn), mu=F(model.mu),
                                   ct=F(model.ct), max_overlap=F(model.max_overlap), **per_scene)
        self.step_params = fill(k.StepParams, box=self.box, dt=F(model.dt), skin=F(model.skin),
                                reach=F(2.0 * model.r_max))
        self._step_params_0 = fill(k.StepParams, box=self.box, dt=F(0.0), skin=F(model.skin),
                                   reach=F(2.0 * model.r_max))  # forces without motion (initialize)
        # the spatial sorter (None: off); it keeps the grains in cell order inside step() only
        self.sorter: Sorter | None = None
        self._sort_key = opts.sort_key
        self.sort_every = opts.sort_every
        self._bundles_cache: dict = {}  # id(state) -> (state, its bundles)
        self._grains_cache: dict = {}  # (id of x, x_lo, v_half, w_half) -> (arrays, Grains)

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
        - ``"tiled"``: fused's one launch per step, with a block of threads per grain (one per neighbour slot) and
          the slot forces summed in list order from a tile (``kernels/tiled.py``; issue 19). Bit-identical to the
          others on the CPU (tests/test_tiled.py); its speed on a card is in docs/benchmarks.md once measured.

        Not the default on GPUs: there nvcc contracts a*b + c into FMAs per kernel, so fused and per_contact
        differ from two_pass in the last bits, and as their segment ends run other kernels, a run is then not
        guaranteed to be bit-identical to itself when split differently (resume from a checkpoint). two_pass
        runs the same kernels at every step."""
        return self._scheme or "two_pass"

    @scheme.setter
    def scheme(self, name: str | None) -> None:
        if name is not None and name not in SCHEMES:
            raise ValueError(f"scheme {name!r} (Solver.scheme, SolverOptions.scheme, --scheme): expected one of "
                             f"{', '.join(SCHEMES)} or None")
        self._scheme = name

    @property
    def options(self) -> SolverOptions:
        """The options in force now (the attributes below may have been changed since construction)."""
        return SolverOptions(scheme=self.scheme, cell_list=self.cell_list, use_graph=self.use_graph,
                             shear_reference=self.shear_reference, backoff=self.backoff,
                             max_segment=int(self.max_segment), launch_steps=int(self.launch_steps),
                             sort_every=self.sort_every, sort_key=self.sort_key)

    @property
    def sort_every(self) -> int:
        """Steps between spatial sorts of the grains (``self.sorter``, ``warpgran.sorter``); 0: off. Set between
        runs: 0 drops the sorter (the arrays are in the original order outside a step), another value keeps its
        order or starts one (sorting at the next launch)."""
        return 0 if self.sorter is None else self.sorter.every

    @sort_every.setter
    def sort_every(self, steps: int) -> None:
        check_sort_every(steps, name="Solver.sort_every")
        if steps == 0:
            self.sorter = None
        elif self.sorter is not None:
            self.sorter.every = steps
        else:
            self.sorter = Sorter(self.model, self.neighbors, self.status, every=steps, key=self._sort_key)

    @property
    def sort_key(self) -> str:
        """The order of the spatial sort (``warpgran.sorter.SORT_KEYS``); changing it starts a new sorter."""
        return self._sort_key

    @sort_key.setter
    def sort_key(self, key: str) -> None:
        if key not in SORT_KEYS:
            raise ValueError(f"sort_key = {key!r} (Solver.sort_key, SolverOptions.sort_key): expected one of "
                             f"{', '.join(SORT_KEYS)}")
        if key != self._sort_key:
            self._sort_key = key
            if self.sorter is not None:
                self.sorter = Sorter(self.model, self.neighbors, self.status, every=self.sorter.every, key=key)

    @property
    def cell_list(self) -> bool:
        """The neighbour search (``NeighborList.cell_list``): the counting-sort cell list (True) or Warp's hash
        grid (False); the same rows bit for bit. None: the default by size."""
        return self.neighbors.cell_list

    @cell_list.setter
    def cell_list(self, on: bool | None) -> None:
        self.neighbors.cell_list = on  # captured graphs are keyed by it

    @property
    def shear_reference(self) -> bool:
        """The rebuild test's reference (``NeighborList.shear_reference``): the mean flow profile v_x(y) of the
        last rebuild (True, default) or rest (False: the classic max displacement < skin/2)."""
        return self.neighbors.shear_reference

    @shear_reference.setter
    def shear_reference(self, on: bool) -> None:
        self.neighbors.shear_reference = on
        self._graphs.clear()

    @property
    def rebuild_count(self) -> wp.array:
        """Neighbour builds counted on the device (one int32; graphs included)."""
        return self.neighbors.rebuild_count

    # --------------------------------------------------------------- bundles

    def grains(self, state: State, buf=None):
        """The ``Grains`` bundle of ``state`` (or of the buffers ``buf`` = (x, x_lo, v_half, w_half)) with the
        model's radius, inverse mass and inverse inertia; made once per set of arrays."""
        x, lo, vh, wh = buf or (state.position, state.position_lo, state.velocity_half, state.angular_velocity_half)
        key = (id(x), id(lo), id(vh), id(wh))
        hit = self._grains_cache.get(key)
        if hit is None or hit[0][0] is not x or hit[0][1] is not lo or hit[0][2] is not vh or hit[0][3] is not wh:
            md = self.model
            g = self.k.fill(self.k.Grains, x=x, x_lo=lo, v_half=vh, w_half=wh, radius=md.radius, inv_mass=md.inv_mass,
                            inv_inertia=md.inv_inertia)
            if len(self._grains_cache) >= 16:
                self._grains_cache.pop(next(iter(self._grains_cache)))
            hit = self._grains_cache[key] = ((x, lo, vh, wh), g)
        return hit[1]

    def lists(self, state: State):
        """The ``Lists`` bundle (count, index, shear history) of ``state``'s neighbour lists."""
        return self._bundles(state).lists

    def _bundles(self, state: State) -> SimpleNamespace:
        """The bundles of ``state`` that the step kernels take (made once per state)."""
        hit = self._bundles_cache.get(id(state))
        if hit is None or hit[0] is not state:
            k, fill = self.k, self.k.fill
            b = SimpleNamespace(
                grains=self.grains(state),
                kick=fill(k.Kicked, f=state.force, tq=state.torque, v=state.velocity, w=state.angular_velocity),
                lists=fill(k.Lists, count=state.nbr_count, index=state.nbr_index, hist=state.nbr_hist),
                ref=fill(k.Reference, x_build=state.x_build, u_ref=self.neighbors.u_ref, ref_g=self.neighbors.ref_g),
                flags=fill(k.Flags, rebuild=self.rebuild_flag, status=self.status, step=state.step),
            )
            if len(self._bundles_cache) >= 8:
                self._bundles_cache.pop(next(iter(self._bundles_cache)))
            hit = self._bundles_cache[id(state)] = (state, b)
        return hit[1]

    # ------------------------------------------------------------ neighbours

    def rebuild(self, state: State) -> None:
        """Rebuild the neighbour list from the current positions, keeping the shear history of listed pairs."""
        b = self._bundles(state)
        self.neighbors.rebuild(state, b.grains, b.lists)

    # ------------------------------------------------------------------ step

    def initialize(self, state: State, control: Control) -> None:
        """Build the neighbour list and compute the forces of the initial positions (no motion)."""
        wp.copy(state.velocity_half, state.velocity)
        wp.copy(state.angular_velocity_half, state.angular_velocity)
        self.rebuild(state)
        self._force_kick(state, control, self._step_params_0)

    def _force_kick(self, state: State, control: Control, sp, buf=None) -> None:
        """Forces at the positions of ``buf`` (default: the state's (x, x_lo, v_half, w_half)) and the kick, with the
        time step of ``sp`` (a StepParams bundle: dt, or 0 for the forces without motion)."""
        k, md = self.k, self.model
        b = self._bundles(state)
        wp.launch(k.force_kick, md.n, inputs=[self.grains(state, buf), b.lists, control.gravity, sp,
                                              self.contact_params, b.kick, b.flags], device=md.device)

    def _drift(self, state: State, control: Control, nth: int) -> None:
        """Half kick and drift of the ``nth`` step after the last rebuild."""
        k, md = self.k, self.model
        b = self._bundles(state)
        wp.launch(k.drift, md.n, inputs=[b.grains, b.kick, control.gravity, self.step_params, b.ref,
                                         k.F(nth * md.dt), b.flags], device=md.device)

    def _step_once(self, state: State, control: Control, nth: int) -> None:
        self._drift(state, control, nth)
        self._force_kick(state, control, self.step_params)

    def _fused(self, state: State, control: Control, src, dst, nth: int) -> None:
        """force_kick of one step and the drift of the next, the ``nth`` after the last rebuild."""
        k, md = self.k, self.model
        b = self._bundles(state)
        wp.launch(k.step_fused, md.n, inputs=[self.grains(state, src), b.lists, control.gravity, self.step_params,
                                              self.contact_params, b.kick, b.ref, k.F(nth * md.dt),
                                              self.grains(state, dst), b.flags], device=md.device)

    def _tiled(self, state: State, control: Control, src, dst, nth: int) -> None:
        """``_fused`` in the tiled scheme's kernel (``kernels/tiled.py``): a block of threads per few grains."""
        from .kernels.tiled import tiled_kernels

        k, md = self.k, self.model
        tk = tiled_kernels(md.features)
        per_block, block = tk.block_shape(md.max_neighbors)
        b = self._bundles(state)
        wp.launch_tiled(tk.step_tiled, dim=[(md.n + per_block - 1) // per_block],
                        inputs=[self.grains(state, src), b.lists, control.gravity, self.step_params,
                                self.contact_params, b.kick, b.ref, k.F(nth * md.dt), self.grains(state, dst),
                                b.flags, per_block], block_dim=block, device=md.device)

    def _per_contact(self, state: State, control: Control, drift_nth: int) -> None:
        """Contact forces one thread per listed contact, then per grain: sum, kick and (``drift_nth`` > 0) the drift
        of the ``drift_nth`` step after the last rebuild."""
        k, md = self.k, self.model
        sf, st = self.slots()
        b = self._bundles(state)
        wp.launch(k.contact_forces, (md.max_neighbors, md.n),
                  inputs=[b.grains, b.lists, self.step_params, self.contact_params, sf, st, b.flags], device=md.device)
        wp.launch(k.kick_drift, md.n,
                  inputs=[sf, st, b.lists, b.grains, control.gravity, self.step_params, b.kick, int(drift_nth > 0),
                          b.ref, k.F(max(drift_nth, 0) * md.dt), b.flags], device=md.device)

    def slots(self) -> tuple:
        """The per-contact force and torque slots [padded slot, grain] of the per_contact scheme (made once)."""
        if self._slots is None:
            k, md = self.k, self.model
            rows = 8 * ((md.max_neighbors + 7) // 8)
            self._slots = (wp.zeros((rows, md.n), dtype=k.vec, device=md.device),
                           wp.zeros((rows, md.n) if md.features.rotation else (1, 1), dtype=k.ang, device=md.device))
        return self._slots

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
                self._per_contact(state, control, nth + 1 if nth < steps else 0)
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
        one = self._tiled if scheme == "tiled" else self._fused
        for nth in range(2, steps + 1):
            one(state, control, cur, nxt, nth)
            cur, nxt = nxt, cur
        self._force_kick(state, control, self.step_params, buf=cur)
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

        if not dev.is_cuda:
            self._backup.assign(state)  # on the CPU the undo copy is made outside any graph, before the launch
        if not self.use_graph:
            body()
            return
        key = (id(state), id(control), steps, count, self.scheme, self.cell_list)
        entry = self._graphs.pop(key, None)
        if entry is None and not dev.is_cuda and key not in self._launched_once:
            # on the CPU a graph pays only when replayed: its first use launches directly, its second captures it
            # (a one-shot call, e.g. verify's impacts, never pays for a capture; docs/benchmarks.md)
            self._launched_once.add(key)
            body()
            return
        if entry is None:
            with wp.ScopedCapture(device=dev) as cap:
                body()
            entry = (cap.graph, state, control)  # keep the arrays alive with the graph
            while len(self._graphs) >= self.max_graphs:
                self._graphs.pop(next(iter(self._graphs)))  # least recently used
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
        the allowance of a segment twice as long. Results do not depend on when lists are rebuilt
        (unlisted pairs are out of contact; sums run in the sorted list order), so the segment length
        changes no bit of the trajectory.

        The allowance. Classic (``shear_reference = False``): every displacement below skin/2, so no
        pair closes by more than the skin. Relative to the mean flow (default): at each rebuild the
        mean v_x(y) of the grains in bins one cell high is interpolated linearly (Lipschitz constant
        G) and each grain's displacement is measured against u_i tau e_x, u_i the profile at its
        build height, tau the time since the rebuild. A pair listed neither way closes by at most
        |d_i| + |d_j| + G tau (2 r_max + |d_i| + |d_j|) (their build heights differ by at most that
        bracket when they touch), so every |d| < (skin - 2 r_max G tau) / (2 (1 + G tau)) is safe: in
        a shear flow, where grains 20 m/s apart in absolute terms barely move relative to their
        neighbours, rebuilds are 3-4x rarer (docs/benchmarks.md); at rest it is the classic test.

        With a ``sorter`` (``SolverOptions.sort_every``), the call first puts the arrays into the sorted order,
        sorts every ``sort_every`` steps exactly (a launch ends there; the next starts with a rebuild), and ends
        (also on an error) by putting every array, and the status's grain indices, back into the original grain
        order (``warpgran.sorter``). The sorts fall on the same steps however the run is split into calls,
        launches and segments, so a sorted run too is bit-identical to itself split differently (on the CPU).
        """
        srt = self.sorter
        if srt is None or steps < 1:
            self._steps(state, control, steps)
            return
        srt.enter(state, control)
        try:
            self._steps(state, control, steps)
        finally:
            srt.leave(state, control)

    def _steps(self, state: State, control: Control, steps: int) -> None:
        """The launches of ``step`` (the arrays in the sorter's order, if any)."""
        srt = self.sorter
        done = 0
        while done < steps:
            left = steps - done
            if srt is not None:
                if srt.due():
                    srt.sort(state, control)  # a launch boundary: the launch starts with a neighbour rebuild
                left = min(left, srt.every - srt.since)  # the launch ends where the next sort is due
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
            if srt is not None:
                srt.advance(seg * count)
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
        lists at the same steps as an uninterrupted one); with a sorter, ``sort_since``, the steps since its last
        sort (its order is ``sort_order``)."""
        d = {"segment": int(self.segment), "ceiling": int(self._ceiling), "quiet": int(self._quiet)}
        if self.sorter is not None:
            d["sort_since"] = int(self.sorter.since)
        return d

    def set_segment_state(self, d: dict) -> None:
        self.segment = int(d.get("segment", self.segment))
        self._ceiling = int(d.get("ceiling", self._ceiling))
        self._quiet = int(d.get("quiet", self._quiet))
        if self.sorter is not None and "sort_since" in d:
            self.sorter.since = int(d["sort_since"])

    def sort_order(self) -> np.ndarray | None:
        """The sorter's order (slot inside a step -> original grain id) on the host, None without a sorter (for
        checkpoints: with ``segment_state``'s ``sort_since``, what a bit-identical continuation needs)."""
        return None if self.sorter is None else self.sorter.order_numpy()

    def set_sort_order(self, order) -> None:
        """Continue with a checkpoint's sort order (``sort_order``); ignored without a sorter (the arrays are in
        the original order either way: an unsorted continuation is correct, not bit-identical)."""
        if self.sorter is not None and order is not None:
            self.sorter.set_order(order)

    # ---------------------------------------------------------------- checks

    def read_status(self) -> np.ndarray:
        """The device status (code, grain, grain, 0; ``warpgran.kernels.STATUS_*``) as numpy: one small copy and
        a wait for the device."""
        return self._read(self.status, self._status_host)

    def _read(self, src: wp.array, host: wp.array) -> np.ndarray:
        """A small device array as numpy, through its page-locked host mirror (waits for the device)."""
        wp.copy(host, src)
        wp.synchronize_device(self.model.device)
        return host.numpy().copy()

    def check(self, state: State) -> None:
        """Read the device status (one synchronisation) and raise SimulationError on a failure."""
        s = self.read_status()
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
                   f"{where} with grain {j}{pair}: {self._overlap_diagnosis(x, i, j)}")
        elif s[0] == STATUS_NEIGHBOR_OVERFLOW:
            msg = (f"more than {self.model.max_neighbors} neighbours for {where} at step {step}: "
                   f"raise neighbors.max_neighbors or lower neighbors.skin")
        else:
            msg = f"unknown failure code {int(s[0])} at step {step}"
        raise SimulationError(msg)

    def _overlap_diagnosis(self, x, i: int, j: int) -> str:
        """Why a contact reached the overlap cap, from the grain-grain law at the cap (Eq. 16: F = k_n sqrt(R_ij xi)
        xi, ``contact.harmonic_mean_radius``; linear: k_n xi): the force it carries there in weights of its lighter
        grain, against the depth of grain i below the top of its layer (a contact at depth D grains carries some D
        grain weights at rest, more along force chains). Soft grains under their own layer, or an impact or a time
        step too large: each with its key."""
        from .contact import harmonic_mean_radius

        md = self.model
        fix = "raise material.youngs_modulus or lower time.dt_factor"
        unknown = f"the time step ({md.dt:.3g} s) is too large or the contacts too soft for the load ({fix})"
        if not (0 <= i < md.n and 0 <= j < md.n):
            return unknown
        masses = [float(m) for m in (md.mass_np[i], md.mass_np[j]) if np.isfinite(m)]
        g = float(md.scene.gravity.g)
        if not masses or g <= 0.0:
            return unknown
        ri, rj = float(md.radius_np[i]), float(md.radius_np[j])
        kn = float(md.kn if md.scene_coefficients is None else md.scene_coefficients[md.scene_index_np[i], 0])
        xi = md.max_overlap * min(ri, rj)
        f_cap = kn * math.sqrt(harmonic_mean_radius(ri, rj) * xi) * xi if md.features.law == "hertz_mindlin" else kn * xi
        n_w = f_cap / (min(masses) * g)
        mob = ~md.fixed_np
        if md.scene_index_np is not None:
            mob = mob & (md.scene_index_np == md.scene_index_np[i])
        top = float(np.max(x[mob, 1] + md.radius_np[mob])) if mob.any() else float(x[i][1])
        depth = max(0.0, (top - float(x[i][1])) / md.scene.diameter)
        at_cap = (f"at the cap a contact carries about {n_w:.3g} grain weights, and grain {i} lies {depth:.3g} d "
                  "below the top of its layer")
        if n_w < 3.0 * max(depth, 1.0):
            return f"{at_cap}: the grains are too soft for the weight of their layer (raise material.youngs_modulus)"
        return (f"{at_cap}, far more than the weight above: an impact (a fall, a release) or a time step "
                f"({md.dt:.3g} s) too large for it ({fix})")

    def neighbor_pairs(self, state: State) -> set[tuple[int, int]]:
        """The listed pairs (i, j), i < j, as a host set (for tests and diagnostics)."""
        return self.neighbors.pairs(state)


@wp.kernel
def _clear_flag(flag: wp.array(dtype=wp.int32)):
    flag[0] = 0
    flag[1] = 0
