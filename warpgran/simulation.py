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

import sys
import time as _time
import uuid

import numpy as np
import warp as wp

from .build import build
from .model import Control, Model, State, make_control
from .solver import SimulationError, Solver


class Interrupted(RuntimeError):
    """The run stopped on request (SIGINT/SIGTERM); a checkpoint and the outputs were written."""


class Simulation:
    """A scene on a device: ``run(steps)`` advances it; writers see frames every ``output_every`` steps."""

    def __init__(self, scene, *, device: str = "cpu", model: Model | None = None, state: State | None = None,
                 keep_last_good: bool = True, initialize: bool = True):
        """``initialize=False`` takes ``state`` as complete (forces, half-step velocities and neighbour
        list included), as a checkpoint restores it; otherwise neighbours and forces are computed."""
        self.scene = scene
        if model is None:
            model, state = build(scene, device=device)
        self.model, self.state = model, state
        self.control: Control = make_control(model)
        self.slope = float(scene.gravity.theta)
        self.slope_override: float | None = None
        top = float(np.max(state.position.numpy()[:, 1] + model.radius_np)) if model.n else 1.0
        self.solver = Solver(model, height_hint=1.2 * top + 4.0 * model.r_max)
        if initialize:
            self.solver.initialize(state, self.control)
        self.solver.check(state)
        self.writers: list = []
        self.run_id = uuid.uuid4().hex  # written to the run file and the checkpoints (resume() sets the original)
        self.checkpoint_path = None
        self.checkpoint_every = 0
        self.stop_requested: str | None = None  # set (e.g. by a signal handler) to stop between chunks
        self.last_good: State | None = state.clone() if keep_last_good else None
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
        """Advance ``steps`` steps. Writers are called every ``output_every`` steps and at the end;
        ``callback(sim)`` every ``output_every`` steps; a checkpoint is written every
        ``checkpoint_every`` steps when ``checkpoint_path`` is set.

        Raises SimulationError on a failure (writers get ``failure``), and Interrupted when
        ``stop_requested`` is set (after writing a checkpoint and the current frame)."""
        every = output_every if output_every is not None else (self.scene.time.output_every or max(1, steps // 20))
        ck = self.checkpoint_every if self.checkpoint_path else 0
        check = self.scene.time.check_every
        end = self._step + steps
        t0, s0 = _time.perf_counter(), self._step
        last_print = t0
        while self._step < end:
            n = min(check, every - (self._step % every), end - self._step)
            if ck:
                n = min(n, ck - (self._step % ck))
            self._apply_schedule()
            try:
                self.solver.step(self.state, self.control, n)
                self.solver.check(self.state)
            except SimulationError as err:
                self._fail(err)
                raise
            self._step += n
            if self.last_good is not None:
                self.last_good.assign(self.state)
                self.last_good_step = self._step
            if self._step % every == 0:
                self.output()
                if callback is not None:
                    callback(self)
            if ck and self._step % ck == 0:
                self.write_checkpoint()
            if self.stop_requested:
                if self._step % every != 0:
                    self.output()
                if self.checkpoint_path:
                    self.write_checkpoint()
                raise Interrupted(f"{self.stop_requested} at step {self._step} (t = {self.time:.6g} s)"
                                  + (f"; checkpoint {self.checkpoint_path}" if self.checkpoint_path else ""))
            if progress:
                now = _time.perf_counter()
                if now - last_print > 0.5 or self._step >= end:
                    last_print = now
                    rate = (self._step - s0) / max(now - t0, 1e-9)
                    eta = (end - self._step) / max(rate, 1e-9)
                    frac = (self._step - s0) / max(steps, 1)
                    bar = "#" * int(30 * frac)
                    sys.stderr.write(f"\r[{bar:<30}] {self._step - s0}/{steps} steps  {rate:,.0f} steps/s  "
                                     f"{rate * self.model.n:.3g} grain-steps/s  ETA {eta:,.1f} s ")
                    sys.stderr.flush()
        if steps > 0 and self._step % every != 0:
            self.output()  # the final state is always a frame
        if progress:
            sys.stderr.write("\n")

    def write_checkpoint(self) -> None:
        from .checkpoint import write_checkpoint

        write_checkpoint(self.checkpoint_path, self)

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
            if hasattr(w, "failure"):
                try:
                    w.failure(self, str(err))
                except OSError:
                    pass

    def output(self) -> None:
        for w in self.writers:
            w.write(self)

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
        md, k, sol = self.model, self.model.kernels, self.solver
        p = wp.zeros(md.n, dtype=k.F, device=md.device)
        c = wp.zeros(md.n, dtype=wp.int32, device=md.device)
        wp.launch(k.contact_stress, md.n,
                  inputs=[state.position, state.position_lo, state.velocity_half, state.angular_velocity_half, md.radius, md.inv_mass,
                          md.volume, state.nbr_count, state.nbr_index, state.nbr_hist, sol._box, *sol._coef, p, c],
                  device=md.device)
        return p.numpy(), c.numpy()

    def kinetic_energy(self) -> float:
        """Translational + rotational kinetic energy of the mobile grains [J]."""
        s = self.numpy()
        md = self.model
        mob = ~md.fixed_np
        m = md.mass_np[mob]
        ke = 0.5 * float(np.sum(m * np.sum(s["velocity"][mob] ** 2, axis=1)))
        if md.features.rotation:
            inertia = 1.0 / np.maximum(md.inv_inertia.numpy()[mob].astype(np.float64), 1e-300)
            w = s["angular_velocity"][mob]
            w2 = w**2 if w.ndim == 1 else np.sum(w**2, axis=1)
            ke += 0.5 * float(np.sum(inertia * w2))
        return ke

    def set_slope(self, theta_deg: float, *, override: bool = True) -> None:
        """Tilt gravity to theta [deg] from the base normal (takes effect at the next step).
        A user call overrides the scene's schedule from then on (``clear_slope_override`` to return to it)."""
        self.control.set_gravity(self.scene.gravity.g, theta_deg, self.model.dim)
        self.slope = float(theta_deg)
        if override:
            self.slope_override = float(theta_deg)

    def clear_slope_override(self) -> None:
        self.slope_override = None


__all__ = ["Interrupted", "Simulation", "SimulationError"]
