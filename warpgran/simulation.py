"""Simulation: a Model, a State, a Control and a Solver, with writers called at output steps.

The notebook-level API::

    import warpgran as wg
    sim = wg.Simulation(wg.scene.load("warpgran/scenes/demo.toml"), device="cpu")
    sim.run(2000)
    x = sim.numpy()["position"]        # (N, dim) numpy array [m]

Runs advance in chunks of ``time.check_every`` steps (one CUDA graph launch each
on a GPU); after each chunk the device status is read once: a blow-up stops
the run within that many steps, with the message of ``SimulationError``, and
writers receive the last good state (kept on the device, copied at each check).
"""

from __future__ import annotations

import uuid

import numpy as np
import warp as wp

from .build import build
from .escape import escape_kernel
from .graphs import state_copy
from .model import Control, Model, State, make_control
from .solver import SimulationError, Solver, SolverOptions



class Interrupted(RuntimeError):
    """The run stopped on request (SIGINT/SIGTERM); a checkpoint and the outputs were written."""


class Simulation:
    """A scene on a device: ``run(steps)`` advances it; writers see frames every ``output_every`` steps."""

    def __init__(self, scene, *, device: str = "cpu", model: Model | None = None, state: State | None = None,
                 keep_last_good: bool = True, initialize: bool = True, solver_options: SolverOptions | None = None):
        """``initialize=False`` takes ``state`` as complete (forces, half-step velocities and neighbour
        list included), as a checkpoint restores it; otherwise neighbours and forces are computed.
        ``solver_options``: how the solver steps (``warpgran.solver.SolverOptions``; default: its defaults)."""
        self.scene = scene
        if model is None:
            model, state = build(scene, device=device)
        self.model, self.state = model, state
        self.control: Control = make_control(model)
        self.slope = float(scene.gravity.theta)
        self.slope_override: float | None = None
        top = float(np.max(state.position.numpy()[:, 1] + model.radius_np)) if model.n else 1.0
        self.solver = Solver(model, height_hint=1.2 * top + 4.0 * model.r_max, options=solver_options)
        if initialize:
            self.solver.initialize(state, self.control)
        self.solver.check(state)
        self.writers: list = []  # warpgran.writers.Writer objects (frames, profiles, checkpoints, recordings)
        self.run_id = uuid.uuid4().hex  # written to the run file and the checkpoints (resume() sets the original)
        self._written: dict = {}  # id(writer) -> step of its last write (a writer writes a step once)
        self.chunk_hooks: list = []  # hook(sim) after every chunk that passed the checks (e.g. io.ImageTracker)
        self.stop_requested: str | None = None  # set (e.g. by a signal handler) to stop between chunks
        self._init_escape_check()
        self.last_good: State | None = state.clone() if keep_last_good else None
        self._save_good = state_copy(self.last_good, state, device=model.device) if keep_last_good else None
        self._step = int(state.step.numpy()[0])
        self.last_good_step = self._step
        self._frame_cache = None

    # ---------------------------------------------------------------- clock
    @property
    def step_count(self) -> int:
        """Steps taken (host mirror of the device counter; exact between chunks)."""
        return self._step

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self._step * self.model.dt

    # ------------------------------------------------------------------ run
    def run(self, steps: int, *, output_every: int | None = None, progress: bool = False, callback=None) -> None:
        """Advance ``steps`` steps. Writers (``warpgran.writers.Writer``) are called every ``output_every``
        steps and at the end (a writer with ``every_steps`` > 0 keeps its own interval instead: checkpoints are
        ``checkpoint.CheckpointWriter``); ``callback(sim)`` every ``output_every`` steps; ``chunk_hooks``
        (callables ``hook(sim)``) run after every chunk of steps that passed the checks. ``progress``: a bar
        (``warpgran.progress``: tqdm on a terminal, log lines elsewhere).

        Raises SimulationError on a failure (writers get ``failure``), and Interrupted when
        ``stop_requested`` is set (after every writer has seen the current state: a checkpoint writer then
        writes it)."""
        every = output_every if output_every is not None else (self.scene.time.output_every or max(1, steps // 20))
        check = self.scene.time.check_every
        end = self._step + steps
        s0 = self._step
        bar = None
        if progress:
            from .progress import progress_bar

            bar = progress_bar(steps, desc=self.scene.scene.name, unit="steps")
        try:
            while self._step < end:
                n = min(check, every - (self._step % every), end - self._step)
                for e in self._writer_intervals():
                    n = min(n, e - (self._step % e))
                self._apply_schedule()
                try:  # the step itself raises SimulationError too (e.g. a neighbour overflow at a rebuild)
                    self.solver.step(self.state, self.control, n)
                    self._launch_escape_check()
                    self.solver.check(self.state)  # synchronises: the escape flags are on the host after it
                    self._check_escape()
                except SimulationError as err:
                    self._fail(err)
                    raise
                self._step += n
                for hook in self.chunk_hooks:
                    hook(self)
                if self.last_good is not None:
                    self._save_good()
                    self.last_good_step = self._step
                stop = self.stop_requested  # read once, before the writers: a stop that arrives while they
                # write is handled after the next chunk, so the writers that see this stop all see it set
                self.output(every=every)
                if self._step % every == 0 and callback is not None:
                    callback(self)
                if stop:
                    self.output(every=every, final=True)
                    raise Interrupted(f"{stop} at step {self._step} (t = {self.time:.6g} s)")
                if bar is not None:
                    bar.update(n)
            if steps > 0:
                self.output(every=every, final=True)  # the final state is always a frame
        finally:
            if bar is not None:
                if self._step > s0:
                    bar.set_postfix_str(f"{(self._step - s0) * self.model.n:.3g} grain-steps")
                bar.close()

    def _writer_intervals(self) -> list[int]:
        return [int(w.every_steps) for w in self.writers if w.every_steps]

    # ------------------------------------------------------- box escapes
    def _init_escape_check(self) -> None:
        """Bounds of the box in y: below the bottom of the glued grains (without any: -safety.max_height d), above
        safety.max_height d."""
        md = self.model
        d = self.scene.diameter
        h = float(self.scene.safety.max_height) * d
        base = md.fixed_np & np.isfinite(md.radius_np)
        self._has_base = bool(base.any())
        if self._has_base:
            y = self.state.position.numpy()[base, 1].astype(np.float64)
            self._y_lo = float(np.min(y - md.radius_np[base]))
        else:
            self._y_lo = -h
        self._y_hi = h
        dev = md.device
        self._escape = wp.zeros(2, dtype=wp.int32, device=dev)
        self._escape_host = wp.zeros(2, dtype=wp.int32, device="cpu", pinned=wp.get_device(dev).is_cuda)
        self._escape_fn = escape_kernel(md.features)

    def _launch_escape_check(self) -> None:
        md = self.model
        self._escape.fill_(md.n)
        F = md.kernels.F
        wp.launch(self._escape_fn, md.n, inputs=[self.state.position, md.inv_mass, F(self._y_lo), F(self._y_hi),
                                                 self._escape], device=md.device)
        wp.copy(self._escape_host, self._escape)

    def _check_escape(self) -> None:
        below, above = (int(v) for v in self._escape_host.numpy())
        n = self.model.n
        if below == n and above == n:
            return
        i = min(below, above)
        x = self.state.position.numpy()[i]
        v = self.state.velocity.numpy()[i]
        step = int(self.state.step.numpy()[0])
        where = (f"grain {i} at x = {np.array2string(x, precision=4)} m (velocity {np.array2string(v, precision=3)} "
                 f"m/s) left the box at or before step {step} (t = {step * self.model.dt:.6g} s): ")
        if i == below:
            why = (f"it is below the bottom of the glued base (y < {self._y_lo:.4g} m): it fell through a gap "
                   "(base.spacing > 1 leaves gaps) or was pushed through (lower time.dt_factor or raise "
                   "material.youngs_modulus)" if self._has_base else
                   f"it fell below -safety.max_height = {-self.scene.safety.max_height:g} d ({self._y_lo:.4g} m)")
        else:
            why = (f"it rose above safety.max_height = {self.scene.safety.max_height:g} d ({self._y_hi:.4g} m): it "
                   "was flung out (a blow-up, or raise safety.max_height if such flights are meant)")
        raise SimulationError(where + why)

    def _apply_schedule(self) -> None:
        """Set gravity from the scene's slope schedule at the current time (between chunks: the slope
        is piecewise constant over ``time.check_every`` steps), unless ``set_slope`` overrode it."""
        if self.slope_override is None:
            theta = self.scene.slope_at(self.time)
            if theta != self.slope:
                self.set_slope(theta, override=False)

    def _fail(self, err: Exception) -> None:
        """Writers record the failure (and the last good state); one writer's own failure stops no other."""
        for w in self.writers:
            try:
                w.failure(self, str(err))
            except OSError:  # e.g. a full disk: the run's own error is the one to report
                pass

    def output(self, *, every: int | None = None, final: bool = False) -> None:
        """Call the writers that are due at this step: all of them without ``every``; else those whose
        interval (``every_steps``, or ``every``) divides the step, or, with ``final``, every writer that
        has not written this step yet."""
        for w in self.writers:
            e = w.every_steps or every
            if e is not None and not final and self._step % e != 0:
                continue
            if self._written.get(id(w)) == self._step:
                continue
            w.write(self)
            self._written[id(w)] = self._step

    # ------------------------------------------------------------- readback
    def numpy(self) -> dict:
        """Host copies: position, velocity, angular_velocity (one synchronisation)."""
        return self.state.numpy()

    def frame(self) -> dict:
        """Host arrays of the current state (position, velocity, angular_velocity, contact_pressure,
        coordination), read back once per step however many writers ask for them."""
        if self._frame_cache is None or self._frame_cache[0] != self._step:
            f = self.numpy()
            f["contact_pressure"], f["coordination"] = self.contact_pressure()
            self._frame_cache = (self._step, f)
        return self._frame_cache[1]

    def contact_pressure(self, state: State | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Per-grain contact pressure [Pa] and contact count, computed on the device."""
        state = state or self.state
        from .measure_kernels import build as measure_kernels

        md, k, sol = self.model, self.model.kernels, self.solver
        p = wp.zeros(md.n, dtype=k.F, device=md.device)
        c = wp.zeros(md.n, dtype=wp.int32, device=md.device)
        wp.launch(measure_kernels(md.features).contact_stress, md.n,
                  inputs=[sol.grains(state), md.volume, sol.lists(state), sol.box, sol.contact_params, p, c],
                  device=md.device)
        return p.numpy(), c.numpy()

    def kinetic_energy(self) -> float:
        """Translational + rotational kinetic energy of the mobile grains [J] (``contact.kinetic_energy``)."""
        from .contact import kinetic_energy

        s = self.numpy()
        md = self.model
        mob = ~md.fixed_np
        inertia = w = None
        if md.features.rotation:
            inertia = 1.0 / np.maximum(md.inv_inertia.numpy()[mob].astype(np.float64), 1e-300)
            w = s["angular_velocity"][mob]
        return kinetic_energy(md.mass_np[mob], s["velocity"][mob], inertia=inertia, angular_velocity=w)

    def set_slope(self, theta_deg: float, *, override: bool = True) -> None:
        """Tilt gravity to theta [deg] from the base normal (takes effect at the next step).
        A user call overrides the scene's schedule from then on (``clear_slope_override`` to return to it)."""
        self.control.set_gravity(self.scene.gravity.g, theta_deg, self.model.dim)
        self.slope = float(theta_deg)
        if override:
            self.slope_override = float(theta_deg)

    def clear_slope_override(self) -> None:
        self.slope_override = None


__all__ = ["Interrupted", "Simulation", "SimulationError", "SolverOptions"]
