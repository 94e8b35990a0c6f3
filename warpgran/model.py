"""Model (static: grains' sizes and masses, box, contact coefficients), State
(time-varying device arrays) and Control (what the user drives: gravity).

Following Newton's split: a ``Model`` never changes during a run, a ``State``
holds everything that does (including the neighbour list and the per-contact
shear history, which are part of the dynamics), and a ``Control`` holds the
inputs a schedule changes between steps.

Conventions
-----------
* Axes: x along the flow (periodic), y normal to the base (up, open top),
  z across the flow (3D only, periodic).
* 2D grains are balls confined to the x-y plane: sphere mass and inertia by
  default, or (``grains.inertia = "disk"``) cylinders of length d. Solid
  fraction in 2D is the area fraction sum(pi r^2)/area. Stresses in 2D are a
  force per unit length divided by the effective thickness
  ``thickness_2d = sum(m) / (rho sum(pi r^2))`` (2/3 of the diameter for
  spheres, d for disks), which makes the lithostatic stress exactly
  s rho g cos(theta) y with s the area fraction, as in the paper.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from .contact import contact_coefficients, grain_mass, tangential_coefficient
from .kernels import Features, build_kernels


def gravity_vector(g: float, theta_deg: float, dim: int) -> np.ndarray:
    """Gravity [m/s^2] at angle theta to the base normal: (g sin(theta), -g cos(theta)[, 0])."""
    t = math.radians(theta_deg)
    out = np.zeros(dim)
    out[0], out[1] = g * math.sin(t), -g * math.cos(t)
    return out


@dataclass
class Model:
    """Static description of a system on one device. Arrays are Warp arrays of length ``n``."""

    scene: object
    features: Features
    device: str
    n: int
    n_fixed: int
    radius: wp.array
    inv_mass: wp.array
    inv_inertia: wp.array
    volume: wp.array
    box: np.ndarray  # (dim,) periodic lengths [m]; box[1] is unused (open top)
    dt: float
    skin: float
    r_max: float
    max_neighbors: int
    max_overlap: float
    kn: float
    kt: float
    cn: float
    mu: float
    ct: float
    thickness_2d: float
    # host copies, for measures and writers
    radius_np: np.ndarray = field(repr=False)
    mass_np: np.ndarray = field(repr=False)
    fixed_np: np.ndarray = field(repr=False)
    # a batch of independent scenes (warpgran.batch): scene index per grain and each scene's first grain
    n_scenes: int = 1
    scene_index_np: np.ndarray | None = field(default=None, repr=False)
    scene_start: tuple = ()
    # per scene of a batch (rows k_n, k_t, c_n, mu, c_t; Features.scene_material when the rows differ); None: one set
    scene_coefficients: np.ndarray | None = field(default=None, repr=False)

    @property
    def dim(self) -> int:
        return self.features.dim

    @property
    def kernels(self):
        return build_kernels(self.features)

    @property
    def box_vec(self):
        return self.kernels.vec(*[float(b) for b in self.box])


@dataclass
class State:
    """Time-varying device arrays. ``step`` lives on the device (a one-element int64 array)."""

    position: wp.array  # (the high part, with "mixed" precision)
    position_lo: wp.array  # low part of compensated positions ("mixed"), zeros otherwise
    velocity: wp.array
    angular_velocity: wp.array
    force: wp.array
    torque: wp.array
    velocity_half: wp.array
    angular_velocity_half: wp.array
    x_build: wp.array
    nbr_count: wp.array
    nbr_index: wp.array  # [slot, grain]
    nbr_hist: wp.array  # [slot, grain]
    step: wp.array

    def numpy(self) -> dict:
        """Host copies of the grain arrays (one synchronisation)."""
        pos = self.position.numpy()
        lo = self.position_lo.numpy()
        if lo.dtype == np.float32 and np.any(lo):
            pos = pos.astype(np.float64) + lo  # compensated positions: hi + lo in float64
        return {
            "position": pos,
            "velocity": self.velocity.numpy(),
            "angular_velocity": self.angular_velocity.numpy(),
        }

    def clone(self) -> "State":
        return State(**{k: wp.clone(v) for k, v in self.__dict__.items()})

    def assign(self, other: "State") -> None:
        """Copy every array of ``other`` into this state (same shapes)."""
        for k, v in self.__dict__.items():
            wp.copy(v, getattr(other, k))


@dataclass
class Control:
    """Inputs changed between steps: the gravity vector on the device (one element; in a batch of scenes one per
    grain, set scene by scene with ``set_scene_gravity``)."""

    gravity: wp.array
    scene_start: tuple = ()  # a batch: first grain of each scene, and the grain count at the end

    def set_gravity(self, g: float, theta_deg: float, dim: int) -> None:
        """Gravity [m/s^2] of every row, filled on the device (a copy from pageable host memory would wait for
        the stream: a ramped slope sets it every chunk)."""
        self.gravity.fill_(self.gravity.dtype(*gravity_vector(g, theta_deg, dim)))

    def set_scene_gravity(self, scene: int, g: float, theta_deg: float, dim: int) -> None:
        """Gravity [m/s^2] of one scene of a batch (its grains' rows), filled on the device: a copy of the array
        to the host and back would synchronise every chunk of a ramped slope (docs/results/paper_flow_quartz.md,
        2026-12-24)."""
        a, b = self.scene_start[scene], self.scene_start[scene + 1]
        if b > a:
            self.gravity[a:b].fill_(self.gravity.dtype(*gravity_vector(g, theta_deg, dim)))


def make_model(scene, *, radius, fixed, device: str = "cpu", scene_index=None, scenes=None) -> Model:
    """A Model from a scene and per-grain radii [m] and glued flags. ``scene_index`` (per grain, 0..K-1,
    contiguous and ascending) makes it a batch of K scenes that share ``scene``'s kernels, box and time step
    (``warpgran.batch``); ``scenes`` (K of them, ``scene`` first) gives each its own grain density and inertia
    rule and contact coefficients (k_n, k_t, c_n, mu, c_t: ``Features.scene_material`` where they differ)."""
    features = Features.from_scene(scene)
    if not features.fixed and np.any(fixed):
        features = Features(**{**features.__dict__, "fixed": True})
    batch = {}
    if scene_index is not None:
        idx = np.asarray(scene_index, dtype=np.int64)
        if len(idx) != len(radius) or (len(idx) and (idx[0] != 0 or np.any(np.diff(idx) < 0) or np.any(np.diff(idx) > 1))):
            raise ValueError("scene_index: one index per grain, 0, 1, ... K-1 in ascending contiguous runs")
        k_scenes = int(idx[-1]) + 1 if len(idx) else 0
        starts = tuple(int(a) for a in np.searchsorted(idx, np.arange(k_scenes))) + (len(idx),)
        batch = dict(n_scenes=k_scenes, scene_index_np=idx, scene_start=starts)
        features = Features(**{**features.__dict__, "batched": True})
    k = build_kernels(features)
    F = np.float64 if features.precision == "float64" else np.float32
    if features.precision == "float32":
        # a float32 velocity v moves in steps of up to v 2^-23: a kick g_c dt/2 of a component g_c of gravity is
        # resolved to 1 % only below v_1 = 0.01 (g_c dt/2) 2^24 (tests/test_verification.py: 6.5 % too fast at
        # 9 m/s down 17 deg with the paper's dt); the smaller component of the scene's initial slope decides
        th = math.radians(scene.gravity.theta)
        comps = [c for c in (abs(math.sin(th)), abs(math.cos(th))) if c > 1e-12]
        v_1 = 0.01 * 0.5 * scene.gravity.g * min(comps) * scene.dt * 2.0**24
        if 0.0 < v_1 < 10.0 * math.sqrt(scene.gravity.g * scene.diameter):
            warnings.warn(f"precision = 'float32' with dt = {scene.dt:.3g} s: velocities above {v_1:.3g} m/s take "
                          "the gravity kick with over 1 % rounding bias (use 'mixed' or 'float64')", stacklevel=2)
    radius = np.asarray(radius, dtype=np.float64)
    fixed = np.asarray(fixed, dtype=bool)
    g = scene.grains
    density = np.full(len(radius), float(g.density))
    if scenes is not None and scene_index is not None and len(scenes) > 1:
        if len(scenes) != batch["n_scenes"]:
            raise ValueError(f"scenes: {len(scenes)} given for {batch['n_scenes']} scenes of scene_index")
        idx = batch["scene_index_np"]
        mass, inertia = np.empty(len(radius)), np.empty(len(radius))
        for k_s, sc_k in enumerate(scenes):  # each scene's density and inertia rule (mass, inertia per grain)
            sel = idx == k_s
            gk = sc_k.grains
            mass[sel], inertia[sel] = grain_mass(radius[sel], gk.density, dim=scene.dim, inertia=gk.inertia,
                                                 thickness=gk.diameter)
            density[sel] = float(gk.density)
        coef = np.array([(*contact_coefficients(sc_k), tangential_coefficient(sc_k)) for sc_k in scenes])
        if np.any(coef != coef[0]):
            batch["scene_coefficients"] = coef
            features = Features(**{**features.__dict__, "scene_material": True})
            k = build_kernels(features)
    else:
        mass, inertia = grain_mass(radius, g.density, dim=scene.dim, inertia=g.inertia, thickness=g.diameter)
    inv_mass = np.where(fixed, 0.0, 1.0 / mass)
    inv_inertia = np.where(fixed, 0.0, 1.0 / inertia)
    finite = np.isfinite(radius)
    kn, kt, cn, mu = contact_coefficients(scene)
    box = np.zeros(scene.dim)
    box[0] = scene.box.length * g.diameter
    box[1] = 1.0
    if scene.dim == 3:
        box[2] = scene.box.width * g.diameter
    mobile = ~fixed
    area = math.pi * np.sum(radius[mobile] ** 2) if mobile.any() else 1.0
    if np.all(density == g.density):
        thickness = float(np.sum(mass[mobile]) / (g.density * area)) if mobile.any() else g.diameter
    else:  # scenes of other densities: sum(m) / sum(rho pi r^2)
        thickness = float(np.sum(mass[mobile]) / np.sum(density[mobile] * math.pi * radius[mobile] ** 2))
    return Model(
        scene=scene, features=features, device=device, n=len(radius), n_fixed=int(fixed.sum()),
        radius=wp.array(radius.astype(F), dtype=k.F, device=device),
        inv_mass=wp.array(inv_mass.astype(F), dtype=k.F, device=device),
        inv_inertia=wp.array(inv_inertia.astype(F), dtype=k.F, device=device),
        volume=wp.array((mass / density).astype(F), dtype=k.F, device=device),
        box=box, dt=scene.dt, skin=scene.neighbors.skin * g.diameter,
        r_max=float(radius[finite].max()) if finite.any() else 0.0,
        max_neighbors=scene.max_neighbors, max_overlap=scene.safety.max_overlap,
        kn=kn, kt=kt, cn=cn, mu=mu, ct=tangential_coefficient(scene),
        thickness_2d=thickness,
        radius_np=radius, mass_np=np.where(fixed, np.inf, mass), fixed_np=fixed, **batch,
    )


def make_state(model: Model, *, position, velocity=None, angular_velocity=None) -> State:
    k = model.kernels
    F = wp.dtype_to_numpy(k.F)
    n, dim, dev = model.n, model.dim, model.device
    pos = np.asarray(position, dtype=np.float64).reshape(n, dim)
    vel = np.zeros((n, dim)) if velocity is None else np.asarray(velocity, dtype=np.float64).reshape(n, dim)
    vel[model.fixed_np] = 0.0
    ang_shape = (n,) if dim == 2 else (n, 3)
    ang = np.zeros(ang_shape) if angular_velocity is None else np.asarray(angular_velocity, dtype=np.float64).reshape(ang_shape)
    ang[model.fixed_np] = 0.0
    pos = pos.copy()
    pos[:, 0] = np.mod(pos[:, 0], model.box[0])
    if dim == 3:
        pos[:, 2] = np.mod(pos[:, 2], model.box[2])

    def arr(a, dtype, np_dtype=F):
        return wp.array(np.ascontiguousarray(a, dtype=np_dtype), dtype=dtype, device=dev)

    V = wp.dtype_to_numpy(k.V)  # velocities are float64 in "mixed" too (kernels/features.py)

    m = model.max_neighbors
    hi = pos.astype(F)
    lo = (pos - hi.astype(np.float64)).astype(F) if model.features.precision == "mixed" else np.zeros_like(hi)
    return State(
        position=arr(hi, k.vec), position_lo=arr(lo, k.vec), velocity=arr(vel, k.vel, V), angular_velocity=arr(ang, k.ang),
        force=wp.zeros(n, dtype=k.vec, device=dev), torque=wp.zeros(n, dtype=k.ang, device=dev),
        velocity_half=arr(vel, k.vel, V), angular_velocity_half=arr(ang, k.ang),
        x_build=arr(pos, k.vec),
        nbr_count=wp.zeros(n, dtype=wp.int32, device=dev),
        nbr_index=wp.zeros((m, n), dtype=wp.int32, device=dev),
        nbr_hist=wp.zeros((m, n), dtype=k.hist, device=dev),
        step=wp.zeros(1, dtype=wp.int64, device=dev),
    )


def make_control(model: Model) -> Control:
    rows = model.n if model.features.batched else 1
    c = Control(gravity=wp.zeros(rows, dtype=model.kernels.vec, device=model.device), scene_start=model.scene_start)
    g = model.scene.gravity
    c.set_gravity(g.g, g.theta, model.dim)
    return c
