"""Build a system from a scene: grain sizes, the glued rough base and a loose layer.

All random draws come from one ``numpy.random.Generator`` seeded by
``scene.seed``, in a fixed order, so a scene always gives the same grains.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import warp_setup
from .model import Model, State, make_model, make_state

warp_setup.init()  # before the first device array: no Warp banner, no CUDA warning on a CPU-only machine


def draw_diameters(rng: np.random.Generator, n: int, *, d: float, sigma: float, lo: float, hi: float) -> np.ndarray:
    """n diameters [m] from a Gaussian of mean d and std sigma*d, truncated to [lo*d, hi*d].

    The paper (Sec. III): mean and standard deviation both equal to d, cut to 0.8d-1.2d. Where the cut keeps
    at least 5 % of the Gaussian (the paper's case keeps 16 %) draws outside are resampled; otherwise (a wide
    Gaussian on a narrow cut) the truncated distribution is sampled by its inverse CDF, or as uniform where it
    is flat to 1e-8 across the cut; ``lo == hi`` (or sigma = 0) gives equal grains. No case loops unboundedly.
    """
    if sigma == 0.0 or lo == hi:
        return np.full(n, d if sigma == 0.0 else lo * d)
    keep = 0.5 * (math.erf((hi - 1.0) / (sigma * math.sqrt(2.0))) - math.erf((lo - 1.0) / (sigma * math.sqrt(2.0))))
    if keep >= 0.05:
        out = np.empty(0)
        while out.size < n:
            x = rng.normal(1.0, sigma, size=max(2 * (n - out.size), 16))
            out = np.concatenate([out, x[(x >= lo) & (x <= hi)]])
        return out[:n] * d
    if max(hi - 1.0, 1.0 - lo) / sigma < 1e-4:  # exp(-z^2/2) = 1 - 5e-9 at the edges: flat
        return rng.uniform(lo, hi, n) * d
    from scipy.special import ndtr, ndtri

    a, b = ndtr((lo - 1.0) / sigma), ndtr((hi - 1.0) / sigma)
    x = 1.0 + sigma * ndtri(rng.uniform(a, b, n))
    return np.clip(x, lo, hi) * d


def _draw(rng, n, scene):
    g = scene.grains
    return draw_diameters(rng, n, d=g.diameter, sigma=g.size_sigma, lo=g.size_min, hi=g.size_max)


def _base_lattice(scene) -> tuple[int, int, float, float]:
    """(nx, nz, dx, dz) of the base layers: grains per row along x and z, and their spacings [m] (nz = 1 in 2D)."""
    b, d = scene.base, scene.grains.diameter
    a = b.spacing * d
    L = scene.box.length * d
    nx = max(1, int(round(L / a)))
    if scene.dim == 2:
        return nx, 1, L / nx, 0.0
    W = scene.box.width * d
    nz = max(1, int(round(W / a)))
    return nx, nz, L / nx, W / nz


def make_base(rng: np.random.Generator, scene) -> tuple[np.ndarray, np.ndarray]:
    """Glued base grains (positions [m], radii [m]) covering the periodic box at y >= 0.

    Each layer is a row (2D) or a square lattice (3D) of grains of the scene's size
    distribution, centre spacing ``base.spacing`` mean diameters (adjusted to tile the
    periodic length exactly), lifted by a random offset of up to ``base.jitter`` d.
    Successive layers are shifted by half a spacing and stacked one spacing apart.
    """
    b, d = scene.base, scene.grains.diameter
    a = b.spacing * d
    nx, nz, dx, dz = _base_lattice(scene)
    if scene.dim == 2:
        pos, rad = [], []
        for layer in range(b.layers):
            diam = _draw(rng, nx, scene)
            x = (np.arange(nx) + 0.5 * (layer % 2)) * dx
            y = 0.5 * d + layer * a * math.sqrt(0.75) + rng.uniform(0.0, b.jitter * d, nx)
            pos.append(np.stack([x, y], 1))
            rad.append(0.5 * diam)
        return np.concatenate(pos), np.concatenate(rad)
    pos, rad = [], []
    for layer in range(b.layers):
        diam = _draw(rng, nx * nz, scene)
        ix, iz = np.meshgrid(np.arange(nx), np.arange(nz), indexing="ij")
        x = (ix.ravel() + 0.5 * (layer % 2)) * dx
        z = (iz.ravel() + 0.5 * (layer % 2)) * dz
        y = 0.5 * d + layer * a * math.sqrt(0.5) + rng.uniform(0.0, b.jitter * d, nx * nz)
        pos.append(np.stack([x, y, z], 1))
        rad.append(0.5 * diam)
    return np.concatenate(pos), np.concatenate(rad)


def mobile_count(scene) -> int:
    """Mobile grains for a layer of thickness packing.height at solid fraction packing.fraction."""
    p, g = scene.packing, scene.grains
    if p.count > 0:
        return p.count
    d = g.diameter
    mean_d2, mean_d3 = _moments(scene)
    if scene.dim == 2:
        area = scene.box.length * p.height * d * d
        return int(round(p.fraction * area / (math.pi / 4.0 * mean_d2)))
    vol = scene.box.length * scene.box.width * p.height * d**3
    return int(round(p.fraction * vol / (math.pi / 6.0 * mean_d3)))


def _moments(scene):
    """<D^2>, <D^3> of the truncated Gaussian (numerically)."""
    g = scene.grains
    x = np.linspace(g.size_min, g.size_max, 2001)
    with np.errstate(over="ignore", under="ignore"):
        w = np.exp(-0.5 * ((x - 1.0) / g.size_sigma) ** 2) if g.size_sigma > 0 else None
    if w is None or not w.sum() > 0:  # no spread, or narrower than the grid: equal grains of diameter d
        return g.diameter**2, g.diameter**3
    w /= w.sum()
    return float((w * x**2).sum()) * g.diameter**2, float((w * x**3).sum()) * g.diameter**3


def make_loose_layer(rng: np.random.Generator, scene, n: int, y0: float) -> tuple[np.ndarray, np.ndarray]:
    """n grains on a loose lattice (spacing packing.loose_spacing d) starting at height y0, with a
    small random jitter so that they pack randomly when they sediment."""
    p, d = scene.packing, scene.grains.diameter
    a = p.loose_spacing * d
    L = scene.box.length * d
    nx = max(1, int(L // a))
    ax = L / nx
    diam = _draw(rng, n, scene)
    slack = 0.5 * (min(ax, a) - diam.max())
    if scene.dim == 2:
        per_layer = nx
        i = np.arange(n)
        x = (i % nx + 0.5) * ax
        y = y0 + (i // per_layer + 0.5) * a
        pos = np.stack([x, y], 1)
    else:
        W = scene.box.width * d
        nz = max(1, int(W // a))
        az = W / nz
        slack = 0.5 * (min(ax, az, a) - diam.max())
        per_layer = nx * nz
        i = np.arange(n)
        x = (i % nx + 0.5) * ax
        z = ((i // nx) % nz + 0.5) * az
        y = y0 + (i // per_layer + 0.5) * a
        pos = np.stack([x, y, z], 1)
    pos = pos + rng.uniform(-1.0, 1.0, pos.shape) * max(slack, 0.0)
    return pos, 0.5 * diam


def base_count(scene) -> int:
    """Glued base grains the scene builds (0 without a base)."""
    if not scene.base.enabled:
        return 0
    nx, nz, _, _ = _base_lattice(scene)
    return nx * nz * scene.base.layers


MAX_GRAINS = 2**31 - 1  # the kernels index grains with int32


def memory_estimate(scene, n: int | None = None) -> int:
    """Bytes a run of the scene needs (device arrays and host copies), within a factor of about 1.5.

    Per grain: the State (positions hi + lo, velocities full and half step, spins, forces, torques, the build
    positions, max_neighbors neighbour slots and shear histories) three times (the state, the last good copy,
    the solver's undo copy), the Model's four arrays, the neighbour search's points and counts, and the host
    arrays of the build and of one output frame (float64)."""
    n = base_count(scene) + mobile_count(scene) if n is None else n
    prec, dim, m = scene.scene.precision, scene.dim, scene.max_neighbors
    f = 8 if prec == "float64" else 4
    v = 4 if prec == "float32" else 8
    ang = 1 if dim == 2 else 3
    hist = (dim if dim == 3 else 1) * f
    state = f * 4 * dim + v * 2 * (dim + ang) + f * (dim + ang) + 4 + m * (4 + hist)
    per_grain = 3 * state + 4 * f + (3 * f + 16) + 8 * (4 * dim + 8)
    return int(n * per_grain) + (64 << 20)  # + Warp's and Python's own


def available_memory(device: str = "cpu") -> int | None:
    """Bytes free for a run on ``device`` (host: MemAvailable, within a cgroup limit; CUDA: free device memory),
    None if unknown."""
    if device.startswith("cuda"):
        try:
            import warp as wp

            return int(wp.get_device(device).free_memory)
        except Exception:
            return None
    free = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    free = int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    for limit, used in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                        ("/sys/fs/cgroup/memory/memory.limit_in_bytes", "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            cap = Path(limit).read_text().strip()
            if cap != "max" and int(cap) < 1 << 60:
                left = int(cap) - int(Path(used).read_text().strip())
                free = left if free is None else min(free, left)
            break
        except (OSError, ValueError):
            continue
    return free


def check_buildable(scene) -> None:
    """Refuse (SceneError) a scene file that would build no grains, or more than the kernels can index."""
    from .scene import SceneError

    n_mobile = mobile_count(scene)
    if not scene.base.enabled and n_mobile == 0:
        raise SceneError("packing.height", scene.packing.height,
                         "> 0 (or packing.count > 0, or base.enabled = true): the scene builds no grains")
    n = base_count(scene) + n_mobile
    if n > MAX_GRAINS:
        key = "packing.count" if scene.packing.count > 0 else ("box.length" if n_mobile < base_count(scene)
                                                               else "packing.height")
        raise SceneError(key, getattr(getattr(scene, key.split(".")[0]), key.split(".")[1]),
                         f"a value giving at most {MAX_GRAINS} grains (int32 indices); this one gives {n}")


def build(scene, *, device: str = "cpu") -> tuple[Model, State]:
    """Model and State of a scene: base (if enabled) then a loose layer of mobile grains."""
    check_buildable(scene)
    rng = np.random.default_rng(scene.scene.seed)
    d = scene.grains.diameter
    parts_pos, parts_rad, parts_fix = [], [], []
    top = 0.0
    if scene.base.enabled:
        bp, br = make_base(rng, scene)
        parts_pos.append(bp)
        parts_rad.append(br)
        parts_fix.append(np.ones(len(br), bool))
        top = float((bp[:, 1] + br).max())
    n = mobile_count(scene)
    if n > 0:
        mp, mr = make_loose_layer(rng, scene, n, top + 0.05 * d)
        parts_pos.append(mp)
        parts_rad.append(mr)
        parts_fix.append(np.zeros(n, bool))
    return from_grains(scene, position=np.concatenate(parts_pos), radius=np.concatenate(parts_rad),
                       fixed=np.concatenate(parts_fix), device=device)


def from_grains(scene, *, position, radius, fixed=None, velocity=None, angular_velocity=None, device: str = "cpu"):
    """Model and State from explicit grains (positions [m], radii [m], glued flags, velocities [m/s], [rad/s])."""
    radius = np.asarray(radius, dtype=np.float64)
    fixed = np.zeros(len(radius), bool) if fixed is None else np.asarray(fixed, bool)
    model = make_model(scene, radius=radius, fixed=fixed, device=device)
    state = make_state(model, position=position, velocity=velocity, angular_velocity=angular_velocity)
    return model, state
