"""Depth profiles of a chute flow as data: the :class:`Profile` record, the derived fields and the one
HDF5 reader/writer of the ``/profiles`` layout (numpy and h5py only: no Warp, so that ``viz`` and the
analysis read files without initialising a device).

:mod:`warpgran.measure` computes profiles on the device and writes them with these functions;
:mod:`warpgran.viz.figures` and :mod:`warpgran.analysis` read them with :func:`read_profiles`.

HDF5 layout (group ``/profiles`` of its own file, or of an open ``h5py`` file/group; every dataset has
a ``unit`` attribute)::

    /profiles               attrs: format "warpgran-profiles/1", dy [m], n_above, d [m], rho [kg/m^3],
                                   dim, thickness_2d [m], base_level [m], scene (JSON)
    /profiles/depth         (B,)    m     depth of the bin centres below the free surface
    /profiles/time          (T,)    s     time of the profile (the end of its averaging interval)
    /profiles/step          (T,)    1
    /profiles/surface       (T,)    m     free-surface height y_s above y = 0 (of the bins' frame)
    /profiles/slope         (T,)    deg   slope at the frame
    /profiles/n_samples     (T,)    1     samples averaged into the profile (1: a snapshot; -1: unknown, a
                                          profile restored from a batch checkpoint of before 2026-12-22)
    /profiles/sample_every  (T,)    1     steps between samples (0: a snapshot)
    /profiles/velocity      (T, B)  m/s   mass-weighted v_x (NaN in slabs without mobile grains)
    /profiles/solid_fraction (T, B) 1
    /profiles/normal_stress (T, B)  Pa    N = -sigma_yy (kinetic + contact)
    /profiles/shear_stress  (T, B)  Pa    tau = sigma_xy (kinetic + contact)
    /profiles/normal_stress_kinetic, shear_stress_kinetic (T, B)  Pa  (kinetic parts alone)
    /profiles/shear_rate    (T, B)  1/s   -dv/dy
    /profiles/inertial_number (T, B) 1
    /profiles/friction      (T, B)  1     tau / N
    /profiles/mass          (T, B)  kg    mobile mass in the slab (2D: of the spheres)

Optional datasets ``<field>_err`` or ``<field>_std`` (T, B) (an uncertainty of the field) and group
attribute ``h`` [m] (flow thickness) are read when present (files written by other tools). Files
written before ``n_samples`` / ``sample_every`` existed read as snapshots (1 and 0).
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from pathlib import Path

import numpy as np

FORMAT = "warpgran-profiles/1"

PRIMARY = ("velocity", "solid_fraction", "normal_stress", "shear_stress", "normal_stress_kinetic",
           "shear_stress_kinetic")
DERIVED = ("shear_rate", "inertial_number", "friction")
FIELDS = PRIMARY + DERIVED
UNITS = {"velocity": "m/s", "solid_fraction": "1", "normal_stress": "Pa", "shear_stress": "Pa",
         "normal_stress_kinetic": "Pa", "shear_stress_kinetic": "Pa", "shear_rate": "1/s",
         "inertial_number": "1", "friction": "1", "mass": "kg"}
SCALARS = (("time", "s", np.float64), ("step", "1", np.int64), ("surface", "m", np.float64),
           ("slope", "deg", np.float64), ("n_samples", "1", np.int64), ("sample_every", "1", np.int64))
SCALAR_DEFAULTS = {"n_samples": 1, "sample_every": 0}


class ProfilesError(ValueError):
    """A profiles file or group that cannot be read (one line naming the file and what is missing)."""


def sample_mean_time(time, step, n_samples, sample_every):
    """The mean time [s] of the samples averaged into each profile: a time-averaged profile (``n_samples`` > 1
    samples, one every ``sample_every`` steps, over the interval that ends at ``time``) is the mean of the field over
    that interval, which for a field that varies smoothly is its value half an interval before ``time``:
    ``time - (n_samples - 1) sample_every dt / 2``, with the run's (constant) time step dt = ``time / step``. Compare
    an average with an instantaneous prediction (the theory, Figs. 4-5) or date an event (a stop) at this time, not
    at ``time``. Snapshots (``n_samples`` <= 1, including -1: unknown) and profiles without a step count keep
    ``time``. Arrays or scalars (numpy broadcasting)."""
    time = np.asarray(time, float)
    step = np.asarray(step, float)
    n = np.asarray(n_samples, float)
    every = np.asarray(sample_every, float)
    averaged = (n > 1) & (every > 0) & (step > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        shift = np.where(averaged, 0.5 * (n - 1) * every * time / np.where(step > 0, step, 1.0), 0.0)
    out = time - shift
    return float(out) if out.ndim == 0 else out


@dataclasses.dataclass
class Profile:
    """One depth profile (SI units): a snapshot (``n_samples`` = 1) or the mean of ``n_samples`` samples
    taken every ``sample_every`` steps over the interval ending at ``time``. Arrays: one value per depth bin (B,)."""

    time: float  # s
    step: int
    slope: float  # deg
    surface: float  # m, free-surface height y_s
    base_level: float  # m
    depth: np.ndarray  # m, bin centres below the free surface
    velocity: np.ndarray  # m/s
    solid_fraction: np.ndarray
    normal_stress: np.ndarray  # Pa
    shear_stress: np.ndarray  # Pa
    normal_stress_kinetic: np.ndarray  # Pa
    shear_stress_kinetic: np.ndarray  # Pa
    shear_rate: np.ndarray  # 1/s
    inertial_number: np.ndarray
    friction: np.ndarray
    mass: np.ndarray  # kg per bin (2D: mass of the spheres)
    d: float = 0.1
    rho: float = 2500.0
    n_samples: int = 1
    sample_every: int = 0  # steps between samples (0: snapshot)

    @property
    def sample_time(self) -> float:
        """The mean time [s] of the samples averaged into this profile (:func:`sample_mean_time`): ``time`` for a
        snapshot, half the averaging interval before ``time`` for a time average."""
        return sample_mean_time(self.time, self.step, self.n_samples, self.sample_every)

    @property
    def thickness(self) -> float:
        """Flow thickness h = y_s - base level [m]."""
        return self.surface - self.base_level

    def at_height(self, field: str, height_above_base: float) -> float:
        """Linear interpolation of a field at a height [m] above the base level."""
        depth = self.thickness - height_above_base
        val = getattr(self, field)
        ok = np.isfinite(val)
        return float(np.interp(depth, self.depth[ok], val[ok]))


def derived_fields(depth, velocity, normal_stress, shear_stress, *, d: float, rho: float) -> dict:
    """gdot = -dv/dy (Eq. 3, y the depth), I = gdot d / sqrt(N/rho) (Eq. 2), mu = tau/N (Eq. 4)."""
    v = np.asarray(velocity, float)
    gdot = np.full_like(v, np.nan)
    ok = np.isfinite(v)
    if ok.sum() >= 2:
        gdot[ok] = -np.gradient(v[ok], np.asarray(depth, float)[ok])
    N = np.asarray(normal_stress, float)
    with np.errstate(invalid="ignore", divide="ignore"):
        I = np.where(N > 0.0, gdot * d / np.sqrt(np.abs(N) / rho), np.nan)
        mu = np.where(N > 0.0, np.asarray(shear_stress, float) / N, np.nan)
    return {"shear_rate": gdot, "inertial_number": I, "friction": mu}


# ----------------------------------------------------------------------------- averages


@dataclasses.dataclass
class Averaged:
    """Mean profile and standard errors (``err[field]``) over n profiles."""

    depth: np.ndarray
    mean: dict
    err: dict
    n: int
    surface: float
    base_level: float
    d: float
    rho: float
    times: tuple = ()

    @property
    def thickness(self) -> float:
        return self.surface - self.base_level

    def __getattr__(self, name):
        if name in FIELDS:
            return self.mean[name]
        raise AttributeError(name)


def _sem(stack: np.ndarray) -> np.ndarray:
    n = np.sum(np.isfinite(stack), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        sd = np.nanstd(stack, axis=0, ddof=1) if stack.shape[0] > 1 else np.full(stack.shape[1:], np.nan)
        return sd / np.sqrt(np.maximum(n, 1))


def average(profiles) -> Averaged:
    """Mean and standard error of each field over profiles on the same depth bins. Primary fields are
    averaged; derived fields (gdot, I, mu) are recomputed from the mean v, N, tau (their errors are the
    standard errors of the per-profile derived values)."""
    profiles = list(profiles)
    if not profiles:
        raise ValueError("no profiles to average")
    p0 = profiles[0]
    if any(p.depth.shape != p0.depth.shape or not np.allclose(p.depth, p0.depth) for p in profiles):
        raise ValueError("average: profiles on different depth bins (use one SlabProfiler for a run)")
    mean, err = {}, {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for f in FIELDS:
            st = np.stack([getattr(p, f) if isinstance(p, Profile) else p.mean[f] for p in profiles])
            mean[f] = np.nanmean(st, axis=0)
            err[f] = _sem(st)
    mean.update(derived_fields(p0.depth, mean["velocity"], mean["normal_stress"], mean["shear_stress"], d=p0.d,
                               rho=p0.rho))
    times = tuple(getattr(p, "time", np.nan) for p in profiles)
    return Averaged(depth=p0.depth.copy(), mean=mean, err=err, n=len(profiles),
                    surface=float(np.mean([p.surface for p in profiles])),
                    base_level=float(np.mean([p.base_level for p in profiles])), d=p0.d, rho=p0.rho, times=times)


def time_average(profiles, t0: float = -np.inf, t1: float = np.inf) -> Averaged:
    """Average of the profiles of one run with t0 <= time <= t1 [s]."""
    sel = [p for p in profiles if t0 <= p.time <= t1]
    return average(sel)


def ensemble_average(runs) -> Averaged:
    """Average over runs (seeds): each element is an :class:`Averaged` or a :class:`Profile`;
    the standard error is over the runs."""
    return average(list(runs))


def depth_average(profile, field: str, *, top: float = 0.0, bottom: float | None = None) -> float:
    """Mean of a field over bins with top <= depth <= bottom [m] (default bottom: the base level)."""
    bottom = profile.thickness if bottom is None else bottom
    val = profile.mean[field] if isinstance(profile, Averaged) else getattr(profile, field)
    sel = (profile.depth >= top) & (profile.depth <= bottom) & np.isfinite(val)
    return float(np.mean(val[sel])) if sel.any() else float("nan")


def lithostatic(depth, solid_fraction: float, *, rho: float, g: float, theta_deg: float) -> np.ndarray:
    """N = s rho g cos(theta) y [Pa] (Sec. II), y the depth [m]."""
    return solid_fraction * rho * g * math.cos(math.radians(theta_deg)) * np.asarray(depth, float)


def weight_above(depth, solid_fraction, *, rho: float, g: float, theta_deg: float) -> np.ndarray:
    """rho g cos(theta) int_0^y s(y') dy' [Pa] at the bin centres ``depth`` (uniform bins), with the measured
    solid-fraction profile s: the weight of the grains above each depth, which N equals at rest and in steady
    flow (momentum balance, Sec. II); :func:`lithostatic` is its constant-s form."""
    depth = np.asarray(depth, float)
    s = np.asarray(solid_fraction, float)
    dy = float(np.mean(np.diff(depth))) if len(depth) > 1 else 0.0
    return rho * g * math.cos(math.radians(theta_deg)) * (np.cumsum(s) - 0.5 * s) * dy


# ----------------------------------------------------------------------------- writer


def create_group(parent, name: str, *, depth, attrs: dict, fields=FIELDS):
    """A new, empty ``/profiles``-layout group ``name`` under an open h5py file or group, with datasets for
    ``fields`` (default all; a run's ``[profiles]`` section may record fewer) and the mass."""
    g = parent.create_group(name)
    g.attrs.update(format=FORMAT, **attrs)
    ds = g.create_dataset("depth", data=np.asarray(depth, float))
    ds.attrs["unit"] = "m"
    B = len(depth)
    for n, unit, dtype in SCALARS:
        ds = g.create_dataset(n, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(256,))
        ds.attrs["unit"] = unit
    for f in tuple(fields) + ("mass",):
        ds = g.create_dataset(f, shape=(0, B), maxshape=(None, B), dtype=np.float64, chunks=(16, B))
        ds.attrs["unit"] = UNITS[f]
    return g


def append(g, p: Profile) -> None:
    """Append one profile to a group made by :func:`create_group` (the fields it has), flushed for SWMR readers."""
    t = g["time"].shape[0]
    for n in [n for n, _, _ in SCALARS if n in g] + [f for f in FIELDS + ("mass",) if f in g]:
        g[n].resize(t + 1, axis=0)
        g[n][t] = getattr(p, n)
        g[n].flush()


def write_profiles(path, profiles, *, attrs: dict, group: str = "profiles", force: bool = False) -> Path:
    """Write a list of profiles (one run, one set of depth bins) to a new HDF5 file, atomically
    (:func:`warpgran.paths.atomic_file`); ``attrs`` are the group attributes of the layout (dy, n_above, d, rho,
    dim, thickness_2d, base_level, scene)."""
    import h5py

    path = Path(path)
    if path.exists() and not force:
        raise FileExistsError(f"output file {path} exists (use force=True to overwrite)")
    profiles = list(profiles)
    if not profiles:
        raise ProfilesError(f"{path}: no profiles to write")
    from .paths import atomic_file

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path) as fh, h5py.File(fh, "w") as f:  # a kill leaves no half-written file at path
        g = create_group(f, group, depth=profiles[0].depth, attrs=attrs)
        for p in profiles:
            append(g, p)
    return path


# ----------------------------------------------------------------------------- reader


def _open(path):
    """A run file for reading (:func:`warpgran.io.open_run`: also while its writer runs; a truncated or damaged
    file fails at once instead of keeping HDF5's SWMR reader retrying for minutes)."""
    from .io import RunFileError, open_run

    try:
        return open_run(path)
    except RunFileError as e:
        raise ProfilesError(str(e)) from None


def read_profiles(path, group: str = "profiles") -> dict:
    """The datasets (numpy arrays), ``attrs`` (dict) and ``scene`` (dict; the group's ``scene`` attribute,
    else the file's, else {}) of a profiles group. Opens files being written (SWMR) too. Missing
    ``n_samples`` / ``sample_every`` are filled as snapshots. Raises :class:`ProfilesError` naming what is
    missing."""
    path = str(path)
    if not Path(path).exists():
        raise ProfilesError(f"{path}: no such run file")
    try:
        return _read_profiles(path, group)
    except (OSError, KeyError, TypeError) as e:  # a damaged file (HDF5's checksums, missing objects)
        first = (str(e).splitlines() or [type(e).__name__])[0][:200]
        raise ProfilesError(f"{path}: /{group} cannot be read ({first}): the file is damaged") from None


def _read_profiles(path: str, group: str) -> dict:
    with _open(path) as f:
        if group not in f:
            raise ProfilesError(f"{path}: no /{group} group (coarse-grained profiles, written by "
                                f"warpgran.measure): the figures need /{group}/time, /{group}/depth and "
                                f"/{group}/<field> (T, B)")
        g = f[group]
        for req in ("time", "depth"):
            if req not in g:
                raise ProfilesError(f"{path}: /{group}/{req} is missing")
        import h5py

        out = {k: g[k][()] for k in g if isinstance(g[k], h5py.Dataset)}
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in g.attrs.items()}
        src = attrs.get("scene", f.attrs.get("scene"))
    out["time"] = np.asarray(out["time"], float).ravel()
    out["depth"] = np.asarray(out["depth"], float).ravel()
    T = out["time"].size
    for k, v in SCALAR_DEFAULTS.items():
        if k not in out:
            out[k] = np.full(T, v, dtype=np.int64)
    out["attrs"] = attrs
    if isinstance(src, bytes):
        src = src.decode()
    out["scene"] = json.loads(src) if src else {}
    return out


def profiles_from_arrays(r: dict) -> list:
    """The profiles of :func:`read_profiles`'s dict as :class:`Profile` objects (needs the warpgran layout:
    every field, ``surface``, ``step``, ``slope`` and the ``base_level``, ``d``, ``rho`` attributes)."""
    a = r["attrs"]
    for k in ("base_level", "d", "rho"):
        if k not in a:
            raise ProfilesError(f"profiles attribute {k!r} is missing (not written by warpgran.measure)")
    missing = [f for f in ("surface", "step", "slope") if f not in r]
    if missing:
        raise ProfilesError(f"profiles dataset(s) {', '.join(missing)} missing (not written by warpgran.measure)")
    B = len(r["depth"])
    nan = np.full(B, np.nan)
    out = []
    for t in range(len(r["time"])):
        fields = {f: np.asarray(r[f][t], float) if f in r else nan for f in FIELDS}  # a run may record fewer
        out.append(Profile(time=float(r["time"][t]), step=int(r["step"][t]), slope=float(r["slope"][t]),
                           surface=float(r["surface"][t]), base_level=float(a["base_level"]), depth=r["depth"],
                           mass=r["mass"][t] if "mass" in r else np.full(B, np.nan), d=float(a["d"]),
                           rho=float(a["rho"]), n_samples=int(r["n_samples"][t]),
                           sample_every=int(r["sample_every"][t]), **fields))
    return out


def load_profiles(path, group: str = "profiles") -> list:
    """The profiles of a file written by :class:`warpgran.measure.ProfileWriter` or :func:`write_profiles`,
    as :class:`Profile` objects."""
    return profiles_from_arrays(read_profiles(path, group))


def thickness(r: dict) -> float | None:
    """Flow thickness h [m] of a :func:`read_profiles` dict: attribute ``h``, else the mean of surface -
    base_level over the frames; None if neither is there."""
    a = r["attrs"]
    if "h" in a:
        return float(a["h"])
    if "surface" in r and "base_level" in a:
        with np.errstate(invalid="ignore"):
            s = np.asarray(r["surface"], float) - float(a["base_level"])
        s = s[np.isfinite(s)]
        h = float(s.mean()) if s.size else float("nan")
        return h if math.isfinite(h) and h > 0 else None
    return None


__all__ = ["FORMAT", "FIELDS", "PRIMARY", "DERIVED", "UNITS", "Profile", "ProfilesError", "derived_fields",
           "create_group", "append", "write_profiles", "read_profiles", "profiles_from_arrays", "load_profiles",
           "thickness", "Averaged", "average", "time_average", "ensemble_average", "depth_average", "lithostatic",
           "weight_above"]
