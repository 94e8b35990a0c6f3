"""Many independent scenes in one model, advanced by the same kernels in the same launches.

A 10^4-grain scene at the paper's stiffness is launch-bound on a GPU (a few µs per step whatever the card);
K such scenes in one model cost little more per step than one. ``Batch`` concatenates the grains of K scenes
(scene k's grains are a contiguous block, ``Model.scene_start``), and

* each grain takes its own scene's gravity (``Control.gravity`` has one row per grain in a batch), so every
  scene keeps its own slope and slope schedule;
* the neighbour search lifts scene k's grid points by k times a span (a whole number of cells taller than any
  scene plus two cutoffs): no cell holds grains of two scenes and no grain is ever listed with a grain of
  another scene, although the scenes overlap in space (``Solver``);
* the reference flow of the rebuild test has its own bins per scene.

Scenes in one batch share what one time step and one set of compiled kernels fix: dimension, precision,
contact law and tangential model, grain diameter, time step, box (periodic lengths), neighbour settings
(``batch_key``). They differ in packing height, base (seed), seed, slope and schedule, duration and sampling,
and in material: each scene's grains take its density and inertia rule, and where the scenes' contact
coefficients (k_n, k_t, c_n, mu, c_t: friction, damping, tangential stiffness) differ, the kernels are compiled
with ``Features.scene_material`` and read each grain's coefficients through its scene index (the index and five
coefficients from arrays of K entries, per grain, or per contact in the per-contact scheme; a batch of one
material compiles the lookup away; the cost on a card is not yet measured).

A scene run inside a batch follows the same trajectory, bit for bit, as the same scene run alone (float64 and
mixed on the CPU, tested: the same neighbour rows, sorted, and the same arithmetic per grain). A scene that
reaches its duration, or fails (non-finite position, overlap above the cap, neighbour overflow), leaves the
batch: its grains are frozen (glued, at rest, at their last good positions), so the kernels skip them, and
the failure is recorded with the scene's name; the others go on.

Per-scene measurement runs on the device: the depth-averaged velocity sum(m v_x)/sum(m) of each scene every
sample (one launch for all scenes), and depth profiles (``measure.SlabProfiler`` restricted to the scene's
grains) every ``profile_every`` samples.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time as _time
from pathlib import Path

import numpy as np
import warp as wp

from . import measure as ms
from . import profiles as _profiles
from .build import build
from .graphs import state_copy
from .kernels import STATUS_OK, Features, feature_module
from .model import Control, State, make_control, make_model, make_state
from .solver import SimulationError, Solver, SolverOptions

BATCH_FORMAT = "warpgran-batch-checkpoint/2"  # /2: a sha256 digest and the batch's identity (Batch.identity)
# what a checkpoint keeps of each member's profiles: the profiles file's per-bin fields and mass, and its scalars
PROFILE_FIELDS = (*_profiles.FIELDS, "mass")
PROFILE_SCALARS = tuple(name for name, _unit, _dtype in _profiles.SCALARS)


def batch_key(scene) -> tuple:
    """What scenes of one batch must share (one time step, one set of kernels, one box): two scenes with equal
    keys can be batched. Not in it, each scene's own: its grains' density and inertia rule and its contact
    coefficients (friction, damping, stiffness: ``Features.scene_material`` when they differ), its base, packing,
    seed and slope schedule."""
    g = scene.grains
    return (Features.from_scene(scene), round(scene.dt, 18), float(scene.box.length),
            float(getattr(scene.box, "width", 0.0)), float(g.diameter),
            json.dumps(dataclasses.asdict(scene.neighbors), sort_keys=True), int(scene.max_neighbors),
            float(scene.safety.max_overlap))


@dataclasses.dataclass
class Member:
    """One scene of a batch and what was measured on it."""

    name: str
    scene: object
    start: int  # first grain
    stop: int  # one past the last grain
    end_step: int  # the step at which it leaves the batch
    every: int  # steps between samples of v(t)
    profile_every: int  # samples between profiles (0: none)
    status: str = "running"  # "running" | "done" | "failed"
    message: str = ""
    times: list = dataclasses.field(default_factory=list)  # s
    vbar: list = dataclasses.field(default_factory=list)  # m/s, sum(m v_x) / sum(m) of its mobile grains
    profiles: list = dataclasses.field(default_factory=list)  # measure.Profile
    profiler: object = None
    slope: float = float("nan")

    @property
    def n(self) -> int:
        return self.stop - self.start


class _MemberView:
    """What ``measure.SlabProfiler`` reads of a simulation, for one member of a batch."""

    def __init__(self, batch: "Batch", member: Member):
        self._b, self._m = batch, member
        self.scene = member.scene
        self.model = batch.model
        self.solver = batch.solver

    @property
    def state(self):
        return self._b.state

    @property
    def time(self) -> float:
        return self._b.time

    @property
    def step_count(self) -> int:
        return self._b.step_count

    @property
    def slope(self) -> float:
        return self._m.slope


def _batch_kernels(features: Features):
    kernel, _ = feature_module("warpgran.batch", features)
    from .kernels import build_kernels

    k = build_kernels(features)

    @kernel
    def scene_momentum(v: wp.array(dtype=k.vel), inv_mass: wp.array(dtype=k.F), mass: wp.array(dtype=wp.float64),
                       scene: wp.array(dtype=wp.int32), out: wp.array2d(dtype=wp.float64)):
        """Per scene: sum of m v_x and of m over its mobile grains."""
        i = wp.tid()
        if inv_mass[i] == k.F(0.0):
            return
        m = mass[i]
        s = scene[i]
        wp.atomic_add(out, s, 0, m * wp.float64(v[i][0]))
        wp.atomic_add(out, s, 1, m)

    return scene_momentum


class Batch:
    """K scenes in one Model/State/Control/Solver on one device (module docstring).

    ``grains``: one dict per scene with ``position`` (N, dim) [m], ``radius`` (N,) [m], ``fixed`` (N,) bool and
    optionally ``velocity``, ``angular_velocity``, and the neighbour arrays of a prepared file (``nbr_count``,
    ``nbr_index``, ``nbr_hist``). ``durations`` [s] per scene (default: the scene's ``time.steps``), ``every``
    [s] between samples of v(t) per scene, ``profile_every`` samples between depth profiles (0: none),
    ``dy`` [m] profile bin height (default d), ``cell_list`` the neighbour search (``Solver.cell_list``; None
    keeps that of ``solver_options``, a ``warpgran.solver.SolverOptions``).
    ``average_profiles``: each profile is the mean of samples taken at every chunk (``time.check_every`` steps)
    since the previous profile (``SlabProfiler.accumulate``/``flush``), not a snapshot.
    """

    def __init__(self, scenes, grains, *, device: str = "cpu", names=None, durations=None, every=None,
                 profile_every: int = 0, dy: float | None = None, state: State | None = None,
                 cell_list: bool | None = None, average_profiles: bool = False,
                 solver_options: SolverOptions | None = None):
        scenes = list(scenes)
        if not scenes:
            raise ValueError("a batch needs at least one scene")
        keys = [batch_key(s) for s in scenes]
        for i, key in enumerate(keys):
            if key != keys[0]:
                raise ValueError(f"scene {i} ({names[i] if names else scenes[i].scene.name}) cannot share a batch "
                                 "with scene 0: batches share dimension, precision, contact law, grain diameter, "
                                 "time step, box and neighbour settings (warpgran.batch.batch_key)")
        self.device = device
        self.scenes = scenes
        ref = scenes[0]
        sizes = [len(g["radius"]) for g in grains]
        index = np.repeat(np.arange(len(scenes)), sizes)
        cat = lambda key: np.concatenate([np.asarray(g[key], dtype=np.float64) for g in grains])  # noqa: E731
        fixed = np.concatenate([np.asarray(g["fixed"], bool) for g in grains])
        self.model = make_model(ref, radius=cat("radius"), fixed=fixed, device=device, scene_index=index,
                                scenes=scenes)
        md = self.model
        dt = md.dt
        if state is None:
            vel = [g.get("velocity") for g in grains]
            ang = [g.get("angular_velocity") for g in grains]
            velocity = None if all(v is None for v in vel) else np.concatenate(
                [np.zeros((n, md.dim)) if v is None else np.asarray(v) for v, n in zip(vel, sizes)])
            shape = (lambda n: (n,)) if md.dim == 2 else (lambda n: (n, 3))
            angular = None if all(a is None for a in ang) else np.concatenate(
                [np.zeros(shape(n)) if a is None else np.asarray(a) for a, n in zip(ang, sizes)])
            state = make_state(md, position=cat("position"), velocity=velocity, angular_velocity=angular)
            self._restore_lists(state, grains, sizes)
            initialize = True
        else:
            initialize = False
        self.state = state
        self.control: Control = make_control(md)
        tops = [float(np.max(np.asarray(g["position"])[:, 1] + np.asarray(g["radius"]))) for g in grains]
        self.solver = Solver(md, height_hint=1.2 * max(tops) + 4.0 * md.r_max, options=solver_options)
        if cell_list is not None:
            self.solver.cell_list = cell_list
        durations = durations or [s.time.steps * dt for s in scenes]
        every = every or [max(dt, (s.time.output_every or max(1, s.time.steps // 20)) * dt) for s in scenes]
        self.members = []
        check = ref.time.check_every

        def whole(steps: float, up: bool = False) -> int:
            # sampling and ends on multiples of time.check_every where longer: chunks keep one length (one graph);
            # an end is rounded up (a run lasts at least its duration)
            n = max(1, int(round(steps)))
            if n <= check:
                return n
            return check * max(1, int(math.ceil(n / check)) if up else int(round(n / check)))

        for k, s in enumerate(scenes):
            name = names[k] if names else f"{k}:{s.scene.name}"
            m = Member(name=name, scene=s, start=md.scene_start[k], stop=md.scene_start[k + 1],
                       end_step=whole(durations[k] / dt, up=True), every=whole(every[k] / dt),
                       profile_every=int(profile_every))
            self.members.append(m)
        self._step = int(self.state.step.numpy()[0])
        for k, m in enumerate(self.members):
            self._set_slope(k, m.scene.slope_at(self.time))
        if initialize:
            self.solver.initialize(self.state, self.control)
        self._scene_idx = self.solver.neighbors.scene_index
        self._mass = wp.array(np.where(md.fixed_np, 0.0, md.mass_np), dtype=wp.float64, device=device)
        self._mom = wp.zeros((len(scenes), 2), dtype=wp.float64, device=device)
        self._momentum = _batch_kernels(md.features)
        self.last_good = self.state.clone()
        self._save_good = state_copy(self.last_good, self.state, device=device)  # after every good chunk
        self._dy = dy
        self.average_profiles = bool(average_profiles)
        self._group = None  # profile_group()
        self.wall_s = 0.0
        self.check()

    # ------------------------------------------------------------ set-up helpers
    def _restore_lists(self, state, grains, sizes) -> None:
        """Neighbour rows and shear history of prepared files (indices shifted to the batch's numbering)."""
        if not all("nbr_index" in g for g in grains):
            return
        m = self.model.max_neighbors
        cnt = state.nbr_count.numpy()
        idx = state.nbr_index.numpy()
        hist = state.nbr_hist.numpy()
        a = 0
        for g, n in zip(grains, sizes):
            gi = np.asarray(g["nbr_index"])
            if gi.shape != (m, n):
                return  # other neighbour settings: rebuilt from scratch
            cnt[a:a + n] = g["nbr_count"]
            idx[:, a:a + n] = gi + a
            hist[:, a:a + n] = np.asarray(g["nbr_hist"]).astype(hist.dtype)
            a += n
        state.nbr_count.assign(cnt)
        state.nbr_index.assign(idx)
        state.nbr_hist.assign(hist)

    @classmethod
    def from_scenes(cls, scenes, *, device: str = "cpu", **kw) -> "Batch":
        """A batch of the scenes' own initial grains (``build``: base and loose layer)."""
        grains = []
        for s in scenes:
            md, st = build(s, device="cpu")
            h = st.numpy()
            grains.append(dict(position=h["position"], radius=md.radius_np, fixed=md.fixed_np))
        return cls(scenes, grains, device=device, **kw)

    @classmethod
    def from_prepared(cls, paths, scenes, *, device: str = "cpu", **kw) -> "Batch":
        """A batch starting at rest from prepared files (``chute.prepare``/``save_prepared``), one per scene; a
        file that cannot be used (``chute.load_prepared``'s ValueError) raises CheckpointError (one line)."""
        from .checkpoint import CheckpointError
        from .chute import load_prepared

        grains = []
        for p in paths:
            try:
                z = load_prepared(p)
            except ValueError as e:
                raise CheckpointError(str(e)) from None
            grains.append({k: z[k] for k in ("position", "radius", "fixed", "velocity", "angular_velocity",
                                              "nbr_count", "nbr_index", "nbr_hist")})
        return cls(scenes, grains, device=device, **kw)

    # ------------------------------------------------------------------- clock
    @property
    def step_count(self) -> int:
        return self._step

    @property
    def time(self) -> float:
        return self._step * self.model.dt

    @property
    def running(self) -> list[int]:
        return [k for k, m in enumerate(self.members) if m.status == "running"]

    # ------------------------------------------------------------------ control
    def _set_slope(self, k: int, theta: float) -> None:
        m = self.members[k]
        if theta != m.slope:
            self.control.set_scene_gravity(k, m.scene.gravity.g, theta, self.model.dim)
            m.slope = float(theta)

    def _switch_steps(self, m: Member) -> list[int]:
        g = m.scene.gravity
        if g.schedule == "constant":
            return []
        return [int(math.ceil(g.t_switch / self.model.dt - 1e-9))]

    def _next_stop(self, check_every: int) -> int:
        """Steps to the next event: a sample, a member's end, a slope switch, or ``check_every``."""
        n = check_every
        s = self._step
        for k in self.running:
            m = self.members[k]
            n = min(n, m.every - (s % m.every), m.end_step - s)
            for t in self._switch_steps(m):
                if t > s:
                    n = min(n, t - s)
        return max(1, n)

    # --------------------------------------------------------------------- run
    def run(self, *, max_steps: int | None = None, wall_limit: float | None = None, progress=None,
            checkpoint=None, checkpoint_every: float = 60.0) -> None:
        """Advance until every member is done or failed (or ``max_steps`` more steps, or ``wall_limit`` [s]
        of wall time). ``progress(batch)`` after every chunk; ``checkpoint`` a path written every
        ``checkpoint_every`` s of wall time and at the end."""
        check = self.scenes[0].time.check_every
        t0 = _time.perf_counter()
        last_ck = t0
        stop_at = None if max_steps is None else self._step + int(max_steps)
        if self._step == 0:
            self._sample()
        while self.running:
            n = self._next_stop(check)
            if stop_at is not None:
                if self._step >= stop_at:
                    break
                n = min(n, stop_at - self._step)
            for k in self.running:
                self._set_slope(k, self.members[k].scene.slope_at(self.time))
            try:
                self.solver.step(self.state, self.control, n)
            except SimulationError as err:  # a grain moved past half the skin in one step: find its scene
                self._fail_fastest(str(err))
                continue
            self._step += n
            if not self.check():
                continue
            self._save_good()
            if self.average_profiles:
                grp, index = self.profile_group()
                if grp is not None:  # None: no member records profiles
                    grp.accumulate(self.state, step=self._step,
                                   groups=[index[k] for k in self.running if k in index])
            if any(self._step % self.members[k].every == 0 for k in self.running):
                self._sample()
            for k in self.running:
                m = self.members[k]
                if self._step >= m.end_step:
                    m.status = "done"
                    self._freeze(k)
            now = _time.perf_counter()
            if progress is not None:
                progress(self)
            if checkpoint is not None and now - last_ck > checkpoint_every:
                self.write_checkpoint(checkpoint)
                last_ck = now
            if wall_limit is not None and now - t0 > wall_limit:
                break
        wp.synchronize_device(self.device)
        self.wall_s += _time.perf_counter() - t0
        if checkpoint is not None:
            self.write_checkpoint(checkpoint)

    # ------------------------------------------------------------------ checks
    def member_of(self, grain: int) -> int:
        return int(np.searchsorted(np.asarray(self.model.scene_start), grain, side="right") - 1)

    def check(self) -> bool:
        """Read the device status; a failure freezes the failing scene at its last good state and records why.
        Returns True when nothing failed."""
        sol = self.solver
        s = sol.read_status()
        if s[0] == STATUS_OK:
            return True
        k = self.member_of(int(s[1]))
        try:
            sol.check(self.state)
        except SimulationError as err:
            msg = str(err)
        else:  # pragma: no cover - check() raises on every non-OK code
            msg = f"failure code {int(s[0])}"
        self._fail(k, msg)
        return False

    def _fail(self, k: int, msg: str) -> None:
        m = self.members[k]
        m.status, m.message = "failed", f"scene {m.name}: {msg}"
        # the others restart from their last good state too: the failed launch's steps are redone
        self.state.assign(self.last_good)
        self._step = int(self.state.step.numpy()[0])
        self._freeze(k)
        self.solver.status.zero_()

    def _fail_fastest(self, msg: str) -> None:
        v = self.state.velocity.numpy()
        speed = np.where(np.isfinite(v).all(axis=1), np.linalg.norm(v, axis=1), np.inf)
        run = self.running
        worst = max(run, key=lambda k: float(np.max(speed[self.members[k].start:self.members[k].stop], initial=0)))
        self._fail(worst, msg)

    def _freeze(self, k: int) -> None:
        """Glue scene k's grains where they are (infinite mass: the kernels skip them from now on); their
        velocities stay those of the scene's last step."""
        m, md = self.members[k], self.model
        a, b = m.start, m.stop
        for arr in (md.inv_mass, md.inv_inertia):
            h = arr.numpy()
            h[a:b] = 0.0
            arr.assign(h)
        self.last_good.assign(self.state)

    # ------------------------------------------------------------- measurement
    def scene_velocity(self) -> np.ndarray:
        """Depth-averaged velocity sum(m v_x)/sum(m) [m/s] of each scene's mobile grains (frozen scenes: nan)."""
        self._mom.zero_()
        wp.launch(self._momentum, self.model.n, inputs=[self.state.velocity, self.model.inv_mass, self._mass,
                                                        self._scene_idx, self._mom], device=self.device)
        s = self._mom.numpy()
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(s[:, 1] > 0, s[:, 0] / s[:, 1], np.nan)

    def profiler(self, k: int, *, n_bins: int | None = None):
        """Member ``k``'s SlabProfiler, made on first use; its bins reach from y = 0 to above the surface of the
        state it is made from, so :meth:`restore` passes the bin count of the checkpoint's profiles (``n_bins``):
        a layer that dilated while flowing would otherwise give the continuation more bins than the first part.
        Its contact stresses are those of a running member: a finished one is frozen (its grains' inverse masses
        zeroed), so profile it before it finishes (the batch's own profiles are)."""
        m = self.members[k]
        if m.profiler is None:
            mask = np.zeros(self.model.n, bool)
            mask[m.start:m.stop] = True
            m.profiler = ms.SlabProfiler(_MemberView(self, m), dy=self._dy, grains=mask, n_bins=n_bins)
        return m.profiler

    def profile_group(self):
        """The members' profilers sampled together (``measure.ProfilerGroup``; made on first use, after
        :meth:`restore` has made the profilers of a checkpoint) and the group index of each member with
        ``profile_every`` (member index -> group index)."""
        if self._group is None:
            ks = [k for k, m in enumerate(self.members) if m.profile_every]
            grp = ms.ProfilerGroup([self.profiler(k) for k in ks]) if ks else None
            self._group = (grp, {k: g for g, k in enumerate(ks)})
        return self._group

    def _sample(self) -> None:
        v = self.scene_velocity()
        grp, index = self.profile_group() if self.average_profiles else (None, {})
        for k in self.running:
            m = self.members[k]
            if self._step % m.every:
                continue
            m.times.append(self.time)
            m.vbar.append(float(v[k]))
            if m.profile_every and (len(m.times) - 1) % m.profile_every == 0:
                if grp is not None and grp.n_samples[index[k]] > 0:
                    m.profiles.append(grp.flush(index[k], time=self.time, step=self._step, slope=m.slope))
                else:
                    m.profiles.append(self.profiler(k).profile(self.state, time=self.time, step=self._step,
                                                               slope=m.slope))

    # -------------------------------------------------------------- checkpoints
    def identity(self) -> str:
        """sha256 of what makes this batch: its members' names, grain counts and scenes (seeds included), in
        order; a checkpoint holds it (``batch_sha256``) and :meth:`restore` refuses one of another batch."""
        import hashlib

        ids = [[m.name, m.n, s.to_json()] for m, s in zip(self.members, self.scenes)]
        return hashlib.sha256(json.dumps(ids).encode()).hexdigest()

    def write_checkpoint(self, path) -> Path:
        """Everything a bit-identical continuation needs (state, segment length, members' records), atomically,
        with the batch's identity (:meth:`identity`) and a sha256 digest of the metadata and every array
        (``warpgran.checkpoint.digest``; format warpgran-batch-checkpoint/2), checked by :meth:`restore`."""
        from .checkpoint import digest
        from .paths import atomic_file

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        st = self.last_good
        arrays = {f"state_{k}": v.numpy() for k, v in st.__dict__.items()}
        arrays["inv_mass"] = self.model.inv_mass.numpy()
        arrays["inv_inertia"] = self.model.inv_inertia.numpy()
        order = self.solver.sort_order()
        if order is not None:  # the spatial sorter's order (the state itself is in grain order)
            arrays["sort_order"] = order
        members = []
        for k, m in enumerate(self.members):
            members.append(dict(name=m.name, status=m.status, message=m.message, slope=m.slope,
                                times=m.times, vbar=m.vbar))
            if m.profiles:
                for f in PROFILE_FIELDS:
                    arrays[f"p{k}_{f}"] = np.stack([getattr(p, f) for p in m.profiles])
                for f in PROFILE_SCALARS:
                    arrays[f"p{k}_{f}"] = np.array([getattr(p, f) for p in m.profiles])
        meta = json.dumps(dict(format=BATCH_FORMAT, step=int(self._step), segment=self.solver.segment_state(),
                               members=members, scenes=[s.to_json() for s in self.scenes], wall_s=self.wall_s,
                               batch_sha256=self.identity()))
        sha = digest({"meta": meta}, arrays)
        with atomic_file(path) as fh:  # a fresh temporary file renamed over path: a kill leaves the previous one
            np.savez(fh, meta=meta, sha256=sha, **arrays)
        return path

    def read_checkpoint(self, path) -> tuple[dict, dict]:
        """(meta, arrays) of a checkpoint of this batch, its integrity and identity checked; CheckpointError
        (one line naming the file) for a file that is missing, truncated, damaged, changed (its digest), of an
        older format (no digest) or of another batch."""
        from .checkpoint import CheckpointError, digest

        path = Path(path)
        fix = "delete it to restart that batch from its prepared state"
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}  # every member read: zip's CRC32 and a truncation show here
            text = str(data.pop("meta"))
            meta = json.loads(text)
            fmt = meta.get("format")
        except Exception as e:  # noqa: BLE001 - zip's and json's errors (BadZipFile, zlib.error, EOFError, KeyError...)
            first = (str(e).splitlines() or [type(e).__name__])[0][:200]
            raise CheckpointError(f"batch checkpoint {path} is unreadable ({type(e).__name__}: {first}): it is "
                                  f"truncated, damaged or not a batch checkpoint; {fix}") from None
        if fmt != BATCH_FORMAT:
            old = isinstance(fmt, str) and fmt.startswith("warpgran-batch-checkpoint/")
            raise CheckpointError(f"batch checkpoint {path} is not a {BATCH_FORMAT} file"
                                  + (f" (it is {fmt}, written by an older warpgran without an integrity digest)"
                                     if old else f" (format {fmt!r})") + f": {fix}")
        sha = str(data.pop("sha256", ""))
        if sha != digest({"meta": text}, data):
            raise CheckpointError(f"batch checkpoint {path} is corrupt: the sha256 digest of its arrays and "
                                  f"metadata does not match (a changed byte); {fix}")
        if meta.get("batch_sha256") != self.identity():
            raise CheckpointError(f"batch checkpoint {path} belongs to another batch (other scenes, names or seeds); "
                                  f"{fix}")
        return meta, data

    def restore(self, path) -> None:
        """Continue from a checkpoint of this same batch (same scenes and grains): :meth:`read_checkpoint`,
        then every array put back; CheckpointError (one line) for a checkpoint that cannot be used."""
        from .checkpoint import CheckpointError

        meta, z = self.read_checkpoint(path)
        fix = "delete it to restart that batch from its prepared state"
        need = [f"state_{k}" for k in self.state.__dict__] + ["inv_mass", "inv_inertia"]
        for name in need:
            arr = getattr(self.state, name[6:], None) if name.startswith("state_") else getattr(self.model, name)
            if name not in z or tuple(z[name].shape[:len(arr.shape)]) != tuple(arr.shape):
                raise CheckpointError(f"batch checkpoint {path}: array {name} is "
                                      + (f"of shape {z[name].shape}, the batch's of {tuple(arr.shape)}"
                                         if name in z else "missing") + f"; {fix}")
        if len(meta.get("members", [])) != len(self.members):
            raise CheckpointError(f"batch checkpoint {path}: {len(meta.get('members', []))} members, the batch has "
                                  f"{len(self.members)}; {fix}")
        for k, v in self.state.__dict__.items():
            v.assign(z[f"state_{k}"])
        self.model.inv_mass.assign(z["inv_mass"])
        self.model.inv_inertia.assign(z["inv_inertia"])
        if "sort_order" in z:
            try:
                self.solver.set_sort_order(z["sort_order"])
            except ValueError as e:
                raise CheckpointError(f"batch checkpoint {path}: {e}; {fix}") from None
        for k, (m, d) in enumerate(zip(self.members, meta["members"])):
            m.status, m.message, m.times, m.vbar = d["status"], d["message"], list(d["times"]), list(d["vbar"])
            if d["slope"] == d["slope"]:
                self.control.set_scene_gravity(k, m.scene.gravity.g, d["slope"], self.model.dim)
                m.slope = float(d["slope"])
            m.profiles = []
            if f"p{k}_time" in z:
                pr = self.profiler(k, n_bins=z[f"p{k}_{PROFILE_FIELDS[0]}"].shape[1])
                for i in range(len(z[f"p{k}_time"])):
                    f = {f: z[f"p{k}_{f}"][i] for f in PROFILE_FIELDS}
                    # how each profile was sampled (time average of n_samples); checkpoints of before 2026-12-22
                    # lack it: -1, unknown (not the profiles file's default 1, which would call an average a
                    # snapshot)
                    sampling = {f: int(z[f"p{k}_{f}"][i]) if f"p{k}_{f}" in z else -1
                                for f in _profiles.SCALAR_DEFAULTS}
                    m.profiles.append(ms.Profile(time=float(z[f"p{k}_time"][i]), step=int(z[f"p{k}_step"][i]),
                                                 slope=float(z[f"p{k}_slope"][i]),
                                                 surface=float(z[f"p{k}_surface"][i]), base_level=pr.base_level,
                                                 depth=pr.depth.copy(), d=pr.d, rho=pr.rho, **sampling, **f))
        self._step = int(meta["step"])
        self.wall_s = float(meta.get("wall_s", 0.0))
        self.solver.set_segment_state(meta["segment"])
        self.last_good.assign(self.state)
        self._group = None  # remade from the profilers above, with no sample of an interval in it


__all__ = ["Batch", "Member", "PreparationError", "batch_key"]


# ----------------------------------------------------------------------------- batched chute runs

def _ke_per_scene(batch: "Batch") -> np.ndarray:
    """K = KE / (M g d) per scene (translational + rotational, mobile grains; ``contact.kinetic_energy`` with the
    masses and inertias of the kernels, 1 / inv_mass and 1 / inv_inertia, as ``chute.ke_ratio``), from one host
    copy. Kept on the host on purpose: the sum decides when preparation stops, and a device reduction by atomics
    sums in a different order each run on a GPU, so a K near ``ke_tol`` could stop one run a check earlier than
    another; the copy (~24 MB at 10^6 grains, once per 0.5 sqrt(d/g), ~10^4 steps) costs well under 1 % of the
    steps between checks."""
    from .contact import kinetic_energy

    md, st = batch.model, batch.state
    v = st.velocity.numpy()
    w = st.angular_velocity.numpy()
    im = md.inv_mass.numpy().astype(np.float64)
    ii = md.inv_inertia.numpy().astype(np.float64)
    out = np.zeros(len(batch.members))
    for k, mem in enumerate(batch.members):
        sl = slice(mem.start, mem.stop)
        mob = im[sl] > 0
        if not mob.any():
            continue
        m, iim = 1.0 / im[sl][mob], ii[sl][mob]
        inertia = np.where(iim > 0, 1.0 / np.where(iim > 0, iim, 1.0), 0.0)  # no spin energy where 1/I is 0
        ke = kinetic_energy(m, v[sl][mob], inertia=inertia, angular_velocity=w[sl][mob])
        out[k] = ke / (float(np.sum(m)) * mem.scene.gravity.g * mem.scene.diameter)
    return out


class PreparationError(RuntimeError):
    """The scenes' layers could not be prepared (not at rest within max_time, or a scene failed while
    sedimenting): a property of the scenes, not of the machine; one line."""


def _rest_key(rest) -> str:
    """What decides a sedimentation: the scene at rest (``chute.rest_scene``: vertical gravity, constant schedule)
    without the keys of the schedule it no longer follows."""
    d = rest.to_dict()
    for k in ("theta_end", "t_switch", "ramp_rate"):
        d["gravity"].pop(k, None)
    return json.dumps(d, sort_keys=True)


def prepare_batch(scenes, *, device: str = "cpu", ke_tol: float = 1e-6, drag_rate: float = 1.0,
                  relax_time: float | None = None, max_time: float | None = None, progress=None,
                  solver_options: SolverOptions | None = None) -> list[dict]:
    """Sediment the scenes' loose layers together under vertical gravity (``chute.prepare``'s criterion, met by
    every scene: a drag of rate ``drag_rate`` sqrt(g/d) on every grain until K = KE/(M g d) < ``ke_tol`` in
    every scene, then ``relax_time`` without drag, repeated until K < ``ke_tol`` after the relaxation).
    Returns per scene the grains dict of a prepared state (``Batch(grains=...)``) with ``ke_ratio`` and
    ``sediment_time`` [s].

    Scenes whose sedimentation is the same (the same scene at rest: they differ only in what happens after it, such
    as the slope or its schedule) are sedimented once and share the result: the same arrays, bit for bit, as each
    would get in the batch (scenes of a batch do not interact, and copies of one reach rest together)."""
    from .chute import _chute_kernels, rest_scene

    rest = [rest_scene(s) for s in scenes]
    keys = [_rest_key(r) for r in rest]
    first = {}
    for i, k in enumerate(keys):
        first.setdefault(k, i)
    if len(first) < len(scenes):  # prepare each distinct layer once
        unique = sorted(first.values())
        done = dict(zip(unique, prepare_batch([scenes[i] for i in unique], device=device, ke_tol=ke_tol,
                                              drag_rate=drag_rate, relax_time=relax_time, max_time=max_time,
                                              progress=progress, solver_options=solver_options)))
        return [dict(done[first[k]]) for k in keys]
    b = Batch.from_scenes(rest, device=device, durations=[1e30] * len(rest), every=[1e30] * len(rest),
                          solver_options=solver_options)
    s0 = scenes[0]
    g, d = s0.gravity.g, s0.diameter
    tg = math.sqrt(d / g)
    relax_time = 20.0 * tg if relax_time is None else relax_time
    h = max(s.packing.height for s in scenes) * d
    max_time = 200.0 * tg + 10.0 * math.sqrt(2.0 * 1.6 * h / g) if max_time is None else max_time
    dt = b.model.dt
    c = drag_rate * math.sqrt(g / d)
    chunk = max(1, min(s0.time.check_every, int(0.05 / max(c * dt, 1e-300))))
    factor = b.model.kernels.F(math.exp(-c * chunk * dt))
    per_check = max(1, int(round(0.5 * tg / dt)) // chunk)
    drag, _ = _chute_kernels(b.model.features)
    K = np.full(len(scenes), np.inf)
    while True:
        while b.time < max_time:
            for _ in range(per_check):
                b.run(max_steps=chunk)
                wp.launch(drag, b.model.n, inputs=[b.state.velocity, b.state.angular_velocity, b.model.inv_mass,
                                                   factor], device=device)
            K = _ke_per_scene(b)
            if progress:
                progress(f"prepare: t = {b.time:.3f} s, max K = {K.max():.3e} (drag on)")
            if np.all(K < ke_tol):
                break
        if not np.all(K < ke_tol):
            raise PreparationError(f"prepare_batch: not at rest after {b.time:.3g} s with the drag on (K = "
                               f"{np.array2string(K, precision=2)} > {ke_tol:g}); raise max_time")
        b.run(max_steps=max(1, int(round(relax_time / dt))))
        K_drag, K = K, _ke_per_scene(b)
        if progress:
            progress(f"prepare: t = {b.time:.3f} s, max K = {K.max():.3e} (drag off)")
        if np.all(K < ke_tol):
            break
        if b.time >= max_time:
            raise PreparationError(f"prepare_batch: not at rest after {b.time:.3g} s: the drag brings K to "
                               f"{np.array2string(K_drag, precision=2)}, but {relax_time:.3g} s without it K is "
                               f"{np.array2string(K, precision=2)} > {ke_tol:g} (a layer that cannot settle, e.g. "
                               f"the rounding floor of float32 at this stiffness: use 'mixed' or 'float64')")
    if any(m.status == "failed" for m in b.members):
        bad = [m.message for m in b.members if m.status == "failed"]
        raise PreparationError("prepare_batch: " + "; ".join(bad))
    st = b.state
    host = st.numpy()
    cnt, idx, hist = st.nbr_count.numpy(), st.nbr_index.numpy(), st.nbr_hist.numpy()
    out = []
    for k, m in enumerate(b.members):
        sl = slice(m.start, m.stop)
        out.append(dict(position=host["position"][sl], velocity=host["velocity"][sl],
                        angular_velocity=host["angular_velocity"][sl], radius=b.model.radius_np[sl],
                        fixed=b.model.fixed_np[sl], nbr_count=cnt[sl], nbr_index=idx[:, sl] - m.start,
                        nbr_hist=hist[:, sl], ke_ratio=float(K[k]), sediment_time=b.time))
    return out


CASE_SCENE = Path(__file__).resolve().parent / "scenes" / "paper_fig2.toml"
CASE_SCENE_3D = Path(__file__).resolve().parent / "scenes" / "paper3d_h24_w16.toml"


def case_scene(case: dict):
    """The scene of one study case: the paper's grains and 96 d periodic box (``scenes/paper_fig2.toml``) with
    ``packing.height = h`` [d], ``grains.diameter = d`` [m], a constant slope ``theta`` [deg], ``seed``, and
    optionally ``youngs_modulus`` [Pa] (default: quartz, 1.31e10), ``friction`` (material.friction, default the
    scene's), ``precision`` (default "mixed"),
    ``box_length`` [d], ``overrides`` ({section: {key: value}}, applied last). ``scene``: another base scene
    file; ``dim`` (2 or 3): 3 takes spheres, by default on the rough base and box of
    ``scenes/paper3d_h24_w16.toml``; ``width`` [d]: the periodic width across the flow (3D)."""
    from . import scene as sc

    dim = case.get("dim")
    s = sc.load(case.get("scene") or (CASE_SCENE_3D if dim == 3 else CASE_SCENE))
    over = {"scene": {"seed": int(case["seed"]), "precision": case.get("precision") or "mixed",
                      "name": case_name(case)},
            "grains": {"diameter": float(case.get("d", 0.1))}, "packing": {"height": float(case["h"])},
            "gravity": {"theta": float(case["theta"]), "schedule": "constant"}}
    if case.get("youngs_modulus"):
        over["material"] = {"youngs_modulus": float(case["youngs_modulus"])}
    if case.get("friction") is not None:
        over.setdefault("material", {})["friction"] = float(case["friction"])
    if case.get("box_length"):
        over["box"] = {"length": float(case["box_length"])}
    if dim:
        over["scene"]["dim"] = int(dim)
    if case.get("width"):
        over.setdefault("box", {})["width"] = float(case["width"])
    for sec, kv in (case.get("overrides") or {}).items():  # any other keys: {section: {key: value}}
        over.setdefault(sec, {}).update(kv)
    return s.replace(**over)


def case_name(case: dict) -> str:
    return (f"h{float(case['h']):g}_d{float(case.get('d', 0.1)):g}_th{float(case['theta']):g}"
            f"_s{int(case['seed'])}" + (f"_w{float(case['width']):g}" if case.get("width") else ""))


def run_batch(cases: list[dict], *, device: str = "cpu", workdir, progress=None, wall_limit: float | None = None,
              profile_every: int = 1, dy: float | None = None, average_profiles: bool = True,
              solver_options: SolverOptions | None = None) -> list[dict]:
    """Run study cases as one batch: sedimentation together (``prepare_batch``), then the flows together.

    Each case: h [d], d [m], theta [deg], seed, youngs_modulus [Pa] or None, precision, duration [s], every [s]
    (sampling of v(t); a profile every ``profile_every`` samples, bins ``dy`` [m], default d, averaged over the
    interval's chunks with ``average_profiles``), run_dir, and optionally scene, dim, width, box_length
    (``case_scene``). Writes
    per case ``run_dir/prepared.npz``, ``vbar.npz`` (times [s], vbar [m/s]), ``profiles.h5`` and returns one
    dict per case: status ("done" | "failed" | "incomplete": ``wall_limit`` [s] of the whole call, preparation and
    restore included, reached; rerun to continue from
    ``workdir/batch.ckpt.npz``), message, times, vbar, n_grains, steps, wall_s (preparation included),
    prepare_wall_s (the part before the flows: sedimentation or loading the prepared files), dt, h_base [m] (top of the glued
    base), surface [m] (last profile). ``solver_options``: how the solver steps (``warpgran.solver.SolverOptions``)."""
    from .checkpoint import CheckpointError
    from .chute import write_prepared  # the format of chute.prepare's files, with their digest
    from .paths import atomic_file

    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    scenes = [case_scene(c) for c in cases]
    dirs = [Path(c["run_dir"]) for c in cases]
    for p in dirs:
        p.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda msg: None)
    t0 = _time.perf_counter()
    prep_paths = [p / "prepared.npz" for p in dirs]
    if not all(p.exists() for p in prep_paths):
        prepared = prepare_batch(scenes, device=device, progress=say, solver_options=solver_options)
        prep_s = _time.perf_counter() - t0  # the batch's preparation [s] (a reuse of the files can count it)
        for p, s, g in zip(prep_paths, scenes, prepared):  # atomic: a half-written file would count as prepared
            write_prepared(p, scene=s, arrays=g, device=device, meta=dict(
                ke_ratio=g["ke_ratio"], sediment_time=g["sediment_time"], prepare_wall_s=prep_s))
    prep_wall = _time.perf_counter() - t0
    try:
        b = Batch.from_prepared(prep_paths, scenes, device=device, names=[case_name(c) for c in cases],
                                durations=[float(c["duration"]) for c in cases],
                                every=[float(c["every"]) for c in cases], profile_every=profile_every, dy=dy,
                                average_profiles=average_profiles, solver_options=solver_options)
    except CheckpointError as e:  # a prepared file that cannot be used: say how to start over
        raise CheckpointError(f"{e} (delete it: a rerun prepares that batch again)") from None
    ck = workdir / "batch.ckpt.npz"
    if ck.exists():
        b.restore(ck)
        say(f"resumed at t = {b.time:.4g} s")

    def report(batch):
        if progress is not None:
            progress(batch)

    if wall_limit is not None:  # the limit is of this call: preparation, compilation and restore count
        wall_limit = max(0.0, wall_limit - (_time.perf_counter() - t0))
    b.run(progress=report, checkpoint=ck, wall_limit=wall_limit)
    rows = []
    for c, m, p in zip(cases, b.members, dirs):
        status = m.status if m.status != "running" else "incomplete"
        with atomic_file(p / "vbar.npz") as fh:
            np.savez(fh, times=np.asarray(m.times), vbar=np.asarray(m.vbar))
        if m.profiles:
            ms.save_profiles(p / "profiles.h5", m.profiles, profiler=b.profiler(b.members.index(m)),
                             sim=_MemberView(b, m))
        pr = b.profiler(b.members.index(m))
        rows.append(dict(status=status, message=m.message, times=list(m.times), vbar=list(m.vbar), n_grains=m.n,
                         n_mobile=int(np.sum(~b.model.fixed_np[m.start:m.stop])), steps=int(b.step_count),
                         wall_s=float(b.wall_s + prep_wall), prepare_wall_s=float(prep_wall), dt=float(b.model.dt),
                         h_base=float(pr.base_level),
                         surface=float(m.profiles[-1].surface) if m.profiles else float("nan"), name=m.name,
                         device=device, batch_size=len(cases), batch_grains=int(b.model.n)))
    return rows
