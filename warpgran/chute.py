"""Chute-flow protocols of Parez, Aharonov & Toussaint (PRE 93, 042902, 2016), Sec. III-IV,
built on :class:`~warpgran.simulation.Simulation` and :mod:`warpgran.measure`.

Axes: x down the slope (periodic), y normal to the base (up); the paper's depth y (down from
the free surface) is ``Profile.depth``. SI units throughout; slopes in degrees.

Preparation (:func:`prepare`)
    The scene's loose lattice above the rough base sediments under vertical gravity
    (theta = 0). A temporary extra drag, applied between chunks of steps by scaling every
    mobile grain's velocity and spin by exp(-c n dt) (c = ``drag_rate`` sqrt(g/d), n dt the
    chunk duration, kept <= 0.05/c), removes the kinetic energy that the paper's
    velocity-dependent damping (restitution -> 1 at low speed) removes only slowly. The drag
    has no effect on a packing at rest. Criterion "at rest": the kinetic energy per mobile
    grain (translation + rotation) over the energy of a fall through one diameter,
    K = KE / (N m_mean g d), is below ``ke_tol`` (default 1e-6, i.e. rms speed ~ 1.4e-3 sqrt(g d)),
    first with the drag on, then again after ``relax_time`` (default 20 sqrt(d/g)) with the drag
    off; the returned ``Prepared.ke_ratio`` is the value reached without drag. Float32 floor:
    a float32 position y changes only if dt v exceeds half an ulp of y, so grains at rest keep
    |v| ~ ulp(y)/dt (K ~ 3e-8 for the 12 d CPU scenes, 2e-6 for a 24 d layer at dt = 5e-5 s, and
    ~0.1 m/s at y = 10 m with the paper's dt = 4.4e-6 s: use precision = "mixed" (compensated
    positions, the engine's default) or "float64"); with "float32", ``ke_tol`` is raised, with a
    warning, to :func:`float32_ke_floor`. The
    state is saved (:func:`save_prepared`, npz: positions, velocities, spins, radii, glued flags,
    neighbour lists with shear history, the scene) and reloaded with :func:`from_prepared`.

Flow runs
    :func:`record` samples :class:`~warpgran.measure.Profile` s; :func:`run_until_steady` stops
    when the depth-averaged velocity (total x momentum / mass, computed on the device) is steady:
    the means over the last two windows of length W differ by less than ``tol`` (relative) and
    exceed ``v_min``. For v = v_inf (1 - exp(-t/T1)) (Eq. 15a) and W = T1 the two means differ
    by 2.95 exp(-t/T1), so tol = 0.02 fires at t ~ 5 T1; a thin layer's slow fluctuations
    (~10% over ~5 s at h = 12 d) need W of a few seconds. :func:`run_until_stopped` runs a
    decelerating flow until every depth is at rest; :func:`stop_times` gives per depth the first
    time after which |v| < v_stop for the rest of the record (paper Sec. IV.C: deeper layers stop first). Default v_stop: 5% of the
    initial surface velocity (at least 0.01 sqrt(g d)), above the elastic ringing of softened
    grains when the flow locks (:func:`default_v_stop`).

Tilt protocol (:func:`angle_of_repose`)
    Raise the slope of a resting layer at ``rate`` deg/s until it flows: theta_sr is the slope
    when the depth-averaged velocity first exceeds ``v_flow`` (default 0.1 sqrt(g d)) for a
    sustained 10 sqrt(d/g), and still does after a hold of ``hold_time`` at that slope plus
    ``overshoot`` (else the flow was an avalanche that stopped, and the raise goes on). The
    slope is then lowered at ``rate`` until the depth-averaged velocity stays below ``v_stop``
    (default 0.01 sqrt(g d)): theta_r. Both angles lag the true ones, theta_r by ~ rate x T1
    (Eq. 13) plus the stopping time of the flow, so the rate must be slow against 1 deg / T1.

Base slip (:func:`base_slip`)
    v of the lowest mobile layer (interpolated at half a diameter above the base level) over
    the surface velocity (top bin below the surface). With no slip, the Bagnold profile
    (Eq. 11a, first term) itself gives 1 - (1 - d/(2h))^1.5 ~ 0.75 d/h at that height (6% at
    h = 12 d, 0.8% at h = 96 d), reported beside it; ``excess`` is the difference. Measured
    (``studies/chute_targets.py --small base``: chute_small, 22 deg, 4 s of flow): base spacing
    1.0 / jitter 0.1 d: slip 0.17 (excess +0.10); 1.2 / 0.2: 0.09 (+0.03); two layers 1.0 / 0.5:
    0.095 (+0.035); 1.5 / 0.3: 0.02 (-0.04, no slip; grains sit in the 0.5 d gaps). The paper
    and chute scenes use spacing 1.5, jitter 0.3, one layer (0.006 at h = 24 d, 17 deg).

mu(I) fits, Bagnold fit, T1 (Eq. 4, Eq. 11a, Eq. 13)
    The estimators live in :mod:`warpgran.analysis` (warp-free, shared with ``viz``): one
    :func:`~warpgran.analysis.fit_mu_of_I` with a ``mode`` ("per_depth", the paper's Fig. 3b; "depth_averaged";
    "pooled"; "steady"), :func:`~warpgran.analysis.bagnold_fit` (alpha and H free) and the T1 fits. Here
    :func:`fit_mu_of_I_profiles` (optionally smoothing consecutive profiles first) and :func:`bagnold_fit`
    apply them to the profiles of a run. One steady run alone is degenerate for mu(I): in steady uniform
    flow the momentum balance (Eq. 1 with dv/dt = 0) gives tau = s rho g sin(theta) y and
    N = s rho g cos(theta) y, so mu = tan(theta) at every depth, and the Bagnold profile makes I uniform in
    depth (I = (tan theta - tan theta_r)/beta): every depth gives the same single point (I_inf, tan theta).
"""

import dataclasses
import functools
import json
import logging
import math
import warnings
from pathlib import Path

import numpy as np
import warp as wp

from . import analysis as an
from . import measure as ms
from .analysis import MuIFit, fit_mu_of_I, fit_mu_of_I_steady  # noqa: F401  (the one mu(I) fit)
from .build import from_grains
from .simulation import Simulation

wp.set_module_options({"enable_backward": False})  # nothing here is differentiated: no adjoint code

PREPARED_FORMAT = "warpgran-prepared/1"
PREPARED_ARRAYS = ("position", "velocity", "angular_velocity", "radius", "fixed", "nbr_count", "nbr_index", "nbr_hist")

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------- device helpers


@functools.lru_cache(maxsize=None)
def _chute_kernels(features):
    from .kernels import build_kernels, feature_module

    kernel, _ = feature_module("warpgran.chute", features)

    k = build_kernels(features)
    F, V, vel, ang = k.F, k.V, k.vel, k.ang
    DIM = features.dim
    f64 = wp.float64

    @kernel
    def scale_velocity(v: wp.array(dtype=vel), w: wp.array(dtype=ang), inv_mass: wp.array(dtype=F), factor: F):
        i = wp.tid()
        if inv_mass[i] > F(0.0):
            v[i] = v[i] * V(factor)
            w[i] = w[i] * factor

    @kernel
    def sums(v: wp.array(dtype=vel), w: wp.array(dtype=ang), inv_mass: wp.array(dtype=F),
             inv_inertia: wp.array(dtype=F), out: wp.array(dtype=wp.float64)):
        """out[0] += KE (translation + rotation) [J], out[1] += m v_x [kg m/s], out[2] += m [kg]: the device twin
        of ``contact.kinetic_energy`` (which host code calls), with the kernels' 1 / inv_mass and 1 / inv_inertia."""
        i = wp.tid()
        im = inv_mass[i]
        if im == F(0.0):
            return
        m = f64(1.0) / f64(im)
        vi = v[i]
        ke = f64(0.5) * m * f64(wp.dot(vi, vi))
        ii = inv_inertia[i]
        if ii > F(0.0):
            wi = w[i]
            if wp.static(DIM == 2):
                ke = ke + f64(0.5) * f64(wi * wi) / f64(ii)
            else:
                ke = ke + f64(0.5) * f64(wp.dot(wi, wi)) / f64(ii)
        wp.atomic_add(out, 0, ke)
        wp.atomic_add(out, 1, m * f64(vi[0]))
        wp.atomic_add(out, 2, m)

    return scale_velocity, sums


def _sums(sim) -> np.ndarray:
    md = sim.model
    _, kern = _chute_kernels(md.features)
    out = wp.zeros(3, dtype=wp.float64, device=md.device)
    wp.launch(kern, md.n, inputs=[sim.state.velocity, sim.state.angular_velocity, md.inv_mass, md.inv_inertia, out],
              device=md.device)
    return out.numpy()


def ke_ratio(sim) -> float:
    """Kinetic energy per mobile grain over m_mean g d (on the device; one float64 triple comes back)."""
    ke, _, mass = _sums(sim)
    g, d = sim.scene.gravity.g, sim.scene.diameter
    return float(ke / (mass * g * d)) if mass > 0 else 0.0


def mean_velocity(sim) -> float:
    """Depth-averaged (mass-weighted) velocity along the flow [m/s] of the mobile grains."""
    _, px, mass = _sums(sim)
    return float(px / mass) if mass > 0 else 0.0


def apply_drag(sim, factor: float) -> None:
    """Multiply every mobile grain's velocity and spin by ``factor`` (the temporary drag of :func:`prepare`)."""
    md = sim.model
    kern, _ = _chute_kernels(md.features)
    wp.launch(kern, md.n, inputs=[sim.state.velocity, sim.state.angular_velocity, md.inv_mass, md.kernels.F(factor)],
              device=md.device)


def _steps(sim, seconds: float) -> int:
    """Steps in ``seconds``, rounded to a multiple of ``time.check_every`` when longer than it (so that
    chunks keep one size: one CUDA graph)."""
    n = max(1, int(round(seconds / sim.model.dt)))
    c = sim.scene.time.check_every
    return n if n < c else c * max(1, int(round(n / c)))


def _advance(sim, steps: int) -> None:
    """Run ``steps`` steps in chunks of ``time.check_every`` (writers, if any, see the end state)."""
    sim.run(int(steps), output_every=sim.scene.time.check_every)


# ----------------------------------------------------------------------------- preparation


@dataclasses.dataclass
class Prepared:
    """A sedimented layer: the simulation at rest, where it was saved, and how it got there."""

    sim: Simulation
    path: Path | None
    time: float  # s of sedimentation (drag on + relaxation)
    steps: int
    ke_ratio: float  # K = KE / (N m g d) after the relaxation without drag
    ke_tol: float
    thickness: float  # m, free surface - base level
    solid_fraction: float  # bulk solid fraction of the packing


def floor_height(sim) -> float:
    """Expected top of the sedimented layer [m]: base top + packing.height d (for the float32 floor)."""
    sc = sim.scene
    return float(sc.packing.height * sc.diameter + (sc.base.layers + sc.base.jitter) * sc.diameter)


def float32_ke_floor(sim) -> float:
    """K below which a float32 layer cannot be said to be at rest: a grain at height y moves only when
    dt |v| exceeds half an ulp of y, so resting grains keep |v| ~ ulp(y)/dt; measured K ~ 0.15
    (ulp/dt)^2 / (2 g d) (12-24 d layers); this returns 0.5 (ulp(y_top)/dt)^2 / (2 g d), 0 in float64."""
    if sim.model.features.precision != "float32":
        return 0.0
    y = max(floor_height(sim), 1e-30)
    ulp = 2.0 ** (math.floor(math.log2(y)) - 23)
    g, d = sim.scene.gravity.g, sim.scene.diameter
    return 0.5 * (ulp / sim.model.dt) ** 2 / (2.0 * g * d)


def rest_scene(scene):
    """The scene with vertical gravity (theta = 0, constant schedule), for sedimentation."""
    return scene.replace(gravity={"theta": 0.0, "schedule": "constant"})


def prepare(scene, *, device: str = "cpu", path=None, ke_tol: float = 1e-6, drag_rate: float = 1.0,
            relax_time: float | None = None, max_time: float | None = None, check_time: float | None = None,
            progress: bool = False, use_graph: bool | None = None, solver_options=None) -> Prepared:
    """Sediment the scene's loose layer on its rough base under vertical gravity until at rest
    (criterion in the module docstring), and save it to ``path`` (npz) if given. ``Prepared.ke_tol``
    is the tolerance used (``ke_tol``, or the float32 floor where that is larger).

    drag_rate: c in units of sqrt(g/d); relax_time [s] without drag (default 20 sqrt(d/g));
    max_time [s] (default 200 sqrt(d/g) + 10 sqrt(2 h/g)) raises RuntimeError if not at rest by then;
    check_time [s] between KE checks (default sqrt(d/g)/2); use_graph=False steps without CUDA graphs
    (``Solver.use_graph``; None keeps the solver's choice); ``solver_options``: ``warpgran.solver.SolverOptions``."""
    g, d = scene.gravity.g, scene.diameter
    tg = math.sqrt(d / g)
    relax_time = 20.0 * tg if relax_time is None else relax_time
    h = scene.packing.height * d
    max_time = 200.0 * tg + 10.0 * math.sqrt(2.0 * 1.6 * h / g) if max_time is None else max_time
    check_time = 0.5 * tg if check_time is None else check_time
    sim = Simulation(rest_scene(scene), device=device, keep_last_good=False, solver_options=solver_options)
    if use_graph is not None:
        sim.solver.use_graph = bool(use_graph)
    floor = float32_ke_floor(sim)
    if ke_tol < floor:
        warnings.warn(f"prepare: ke_tol = {ke_tol:g} is below the float32 floor ~{floor:.2g} of this scene "
                      f"(dt = {sim.model.dt:.3g} s, layer top ~{floor_height(sim):.3g} m); using {floor:.2g} "
                      "(precision = 'mixed' or 'float64' avoids it)")
        ke_tol = floor
    c = drag_rate * math.sqrt(g / d)
    chunk = max(1, min(scene.time.check_every, int(0.05 / max(c * sim.model.dt, 1e-300))))
    factor = math.exp(-c * chunk * sim.model.dt)
    per_check = max(1, _steps(sim, check_time) // chunk)
    K = float("inf")
    import time as _time

    last_log = _time.perf_counter()
    while True:
        # drag on until K < tol
        while sim.time < max_time:
            for _ in range(per_check):
                _advance(sim, chunk)
                apply_drag(sim, factor)
            K = ke_ratio(sim)
            if progress and (_time.perf_counter() - last_log > 5.0 or K < ke_tol):
                last_log = _time.perf_counter()
                log.info(f"prepare: t = {sim.time:.3f} s  K = {K:.3e} (drag on; at rest below {ke_tol:.3g})")
            if K < ke_tol:
                break
        if sim.time >= max_time:
            raise RuntimeError(f"prepare: not at rest after {sim.time:.3g} s (K = {K:.3g} > {ke_tol:g})")
        # drag off: still at rest?
        _advance(sim, _steps(sim, relax_time))
        K = ke_ratio(sim)
        if progress:
            log.info(f"prepare: t = {sim.time:.3f} s  K = {K:.3e} (drag off for {relax_time:.3g} s)")
        if K < ke_tol:
            break
    pr = ms.SlabProfiler(sim)
    p = pr.profile()
    bulk = an.bulk_mask(p.depth, p.thickness, d)
    out = Prepared(sim=sim, path=Path(path) if path is not None else None, time=sim.time, steps=sim.step_count,
                   ke_ratio=K, ke_tol=ke_tol, thickness=p.thickness,
                   solid_fraction=float(np.mean(p.solid_fraction[bulk])) if bulk.any() else float("nan"))
    if path is not None:
        save_prepared(sim, path, ke_ratio=K, sediment_time=sim.time, ke_tol=ke_tol, drag_rate=drag_rate,
                      relax_time=relax_time, steps=sim.step_count, thickness=out.thickness,
                      solid_fraction=out.solid_fraction)
    return out


def save_prepared(sim, path, **meta) -> Path:
    """Save the grains and neighbour lists of ``sim`` (format warpgran-prepared/1): positions, velocities,
    spins, radii, glued flags, neighbour lists with shear history, the scene (JSON) and ``meta``
    (:func:`write_prepared`). Positions are hi + lo in float64 with "mixed" precision (``State.numpy``)."""
    s, md = sim.state, sim.model
    arrays = dict(position=s.numpy()["position"], velocity=s.velocity.numpy(),
                  angular_velocity=s.angular_velocity.numpy(), radius=md.radius_np, fixed=md.fixed_np,
                  nbr_count=s.nbr_count.numpy(), nbr_index=s.nbr_index.numpy(), nbr_hist=s.nbr_hist.numpy())
    return write_prepared(path, scene=sim.scene, arrays=arrays, meta=meta, device=str(md.device))


def write_prepared(path, *, scene, arrays: dict, meta: dict, device: str = "cpu") -> Path:
    """Write a prepared file (format warpgran-prepared/1) of ``scene`` with the arrays ``PREPARED_ARRAYS`` and
    ``meta`` (a JSON-able dict). A path ending in ``.h5``/``.hdf5`` gets an HDF5 file (root attributes format,
    scene, meta, code_version, device and ``sha256``; one dataset per array, with a ``unit`` attribute), any
    other an npz file (at exactly ``path``; the same entries as members). ``sha256`` is a digest of every other
    attribute/member and the arrays (:func:`warpgran.checkpoint.digest`), checked by :func:`load_prepared`.
    Written atomically (a fresh temporary file renamed over ``path``: :func:`warpgran.paths.atomic_file`)."""
    from . import __version__
    from .checkpoint import digest
    from .io import fixed_strings
    from .paths import atomic_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    missing = [k for k in PREPARED_ARRAYS if k not in arrays]
    if missing:
        raise ValueError(f"write_prepared: arrays {missing} missing (a prepared file holds {list(PREPARED_ARRAYS)})")
    arrays = {k: np.asarray(arrays[k]) for k in PREPARED_ARRAYS}
    if path.suffix.lower() in (".h5", ".hdf5"):
        import h5py

        units = dict(position="m", velocity="m/s", angular_velocity="rad/s", radius="m", nbr_hist="m")
        attrs = fixed_strings(dict(format=PREPARED_FORMAT, scene=scene.to_json(), meta=json.dumps(meta),
                                   code_version=__version__, device=str(device)))
        attrs["sha256"] = fixed_strings({"s": digest(attrs, arrays)})["s"]
        with atomic_file(path) as fh, h5py.File(fh, "w") as f:
            f.attrs.update(attrs)
            for k, v in arrays.items():
                f.create_dataset(k, data=v).attrs["unit"] = units.get(k, "1")
        return path
    members = {k: np.asarray(v) for k, v in dict(format=PREPARED_FORMAT, scene=scene.to_json(),
                                                  meta=json.dumps(meta), code_version=__version__,
                                                  device=str(device)).items()}
    members.update(arrays)
    members["sha256"] = np.asarray(digest({}, members))  # npz: every member is an "array" of the digest
    with atomic_file(path) as fh:
        np.savez_compressed(fh, **members)
    return path


def load_prepared(path) -> dict:
    """The arrays and the scene dict of a prepared file (HDF5 or npz, see :func:`save_prepared`);
    ValueError (one line) if it is not one, or is truncated, damaged or changed (its digest)."""
    import h5py

    from .checkpoint import digest
    from .io import hdf5_truncation, text

    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, not a {PREPARED_FORMAT} file")
    if h5py.is_hdf5(path):
        why = hdf5_truncation(path)
        if why:
            raise ValueError(why)
        try:
            with h5py.File(path, "r") as f:
                fmt = text(f.attrs.get("format"))
                if fmt != PREPARED_FORMAT:
                    raise ValueError(f"{path}: not a {PREPARED_FORMAT} file (format {fmt!r})")
                attrs = dict(f.attrs)
                out = {k: f[k][()] for k in PREPARED_ARRAYS}
        except (OSError, KeyError, TypeError, RuntimeError) as e:
            first = (str(e).splitlines() or [type(e).__name__])[0][:200]
            raise ValueError(f"{path}: unreadable ({first}): it is damaged or not a {PREPARED_FORMAT} file") from None
        if "sha256" not in attrs:
            _no_digest(path)
        elif text(attrs["sha256"]) != digest(attrs, out):
            raise ValueError(f"{path} is corrupt: the sha256 digest of its arrays and attributes does not match "
                             f"(a changed byte); prepare it again")
        out.update(format=PREPARED_FORMAT, scene=text(attrs.get("scene")), meta=text(attrs.get("meta")))
    else:
        try:
            with np.load(path, allow_pickle=False) as z:
                out = {k: z[k] for k in z.files}
        except Exception as e:  # noqa: BLE001 - zip's errors (BadZipFile, zlib.error, EOFError...): not a prepared file
            first = (str(e).splitlines() or [type(e).__name__])[0][:200]
            raise ValueError(f"{path}: not a {PREPARED_FORMAT} file ({first})") from None
        if "sha256" not in out:
            if str(out.get("format")) == PREPARED_FORMAT:
                _no_digest(path)
        elif str(out.pop("sha256")) != digest({}, out):
            raise ValueError(f"{path} is corrupt: the sha256 digest of its members does not match (a changed "
                             f"byte); prepare it again")
    if str(out.get("format")) != PREPARED_FORMAT or any(k not in out for k in PREPARED_ARRAYS):
        raise ValueError(f"{path}: not a {PREPARED_FORMAT} file")
    try:
        out["scene"] = json.loads(str(out["scene"]))
        out["meta"] = json.loads(str(out["meta"]))
        int(out["scene"]["scene"]["dim"])
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{path}: its scene or meta attribute is damaged ({str(e)[:200]})") from None
    return out


def _no_digest(path) -> None:
    """A prepared file written before the digest: accepted, with a warning (logging; the CLI shows it)."""
    log.warning("%s: a prepared file without a sha256 digest (written by an older warpgran): its integrity cannot "
                "be checked; prepare it again to add one", path)


def from_prepared(path, scene, device: str = "cpu", *, velocity: np.ndarray | None = None,
                  use_graph: bool | None = None, keep_last_good: bool = False, solver_options=None) -> Simulation:
    """A Simulation of ``scene`` (its gravity, schedule, time step...) starting at t = 0 from the grains of
    a prepared file (at rest, or with ``velocity`` [m/s] (N, dim) given). Neighbour lists and shear
    history are restored when the scene's neighbour settings match; a scene whose grains, material or
    contact sections differ from the prepared one gets a warning (the packing re-equilibrates).
    ``solver_options``: how the solver steps (``warpgran.solver.SolverOptions``)."""
    z = load_prepared(path)
    prep = z["scene"]
    now = scene.to_dict()
    if prep["scene"]["dim"] != scene.dim:
        raise ValueError(f"{path}: prepared in {prep['scene']['dim']}D, scene is {scene.dim}D")
    for sec in ("grains", "material", "contact", "box", "base"):
        if prep[sec] != now[sec]:
            warnings.warn(f"from_prepared: [{sec}] differs from the prepared scene; the packing will re-equilibrate")
    vel = z["velocity"] if velocity is None else velocity
    model, state = from_grains(scene, position=z["position"], radius=z["radius"], fixed=z["fixed"], velocity=vel,
                               angular_velocity=z["angular_velocity"] if velocity is None else None, device=device)
    if z["nbr_index"].shape == tuple(state.nbr_index.shape):
        state.nbr_count.assign(z["nbr_count"])
        state.nbr_index.assign(z["nbr_index"])
        state.nbr_hist.assign(z["nbr_hist"].astype(state.nbr_hist.numpy().dtype))
    sim = Simulation(scene, model=model, state=state, keep_last_good=keep_last_good,
                     solver_options=solver_options)
    if use_graph is not None:
        sim.solver.use_graph = bool(use_graph)
    return sim


# ----------------------------------------------------------------------------- flow runs


@dataclasses.dataclass
class FlowRun:
    """Profiles of a run and what the detector found."""

    profiles: list
    times: np.ndarray  # s, samples of the depth-averaged velocity
    mean_velocity: np.ndarray  # m/s
    t_event: float | None  # steady-state time or full-stop time [s], None if not reached
    profiler: object = None  # the SlabProfiler of the profiles (reuse it to extend the record)


def record(sim, duration: float, every: float, *, profiler=None, profiles: list | None = None,
           callback=None, sample_every: int | None = None) -> list:
    """Run ``duration`` s and take a profile every ``every`` s (and a snapshot at t = now). ``callback(sim,
    profile)`` after each profile may return True to stop early.

    ``sample_every`` [steps]: None (default) takes snapshots; an integer k makes each profile the mean of
    the samples taken every k steps over its interval (:meth:`~warpgran.measure.SlabProfiler.accumulate`,
    ``flush``; LAMMPS ``ave/chunk``); k must divide the interval's steps (``every`` rounded by
    :func:`_steps`). k = the interval's steps gives one sample per interval: the snapshots."""
    profiler = profiler or ms.SlabProfiler(sim)
    profiles = [] if profiles is None else profiles
    n = _steps(sim, every)
    if sample_every is not None:
        k = int(sample_every)
        if k < 1 or n % k != 0:
            near = min((q for q in range(1, n + 1) if n % q == 0), key=lambda q: abs(q - k))
            raise ValueError(f"record: sample_every = {sample_every!r} steps must be >= 1 and divide the {n} steps "
                             f"of an output interval (every = {every:g} s); the nearest divisor is {near}")
    end = sim.step_count + _steps(sim, duration)
    if not profiles or profiles[-1].step != sim.step_count:
        profiles.append(profiler.profile())
    while sim.step_count < end:
        m = min(n, end - sim.step_count)
        if sample_every is None:
            _advance(sim, m)
            profiles.append(profiler.profile())
        else:
            while m > 0:
                _advance(sim, min(k, m))
                m -= min(k, m)
                profiler.accumulate(sim)
            profiles.append(profiler.flush())
        if callback is not None and callback(sim, profiles[-1]):
            break
    return profiles


def is_steady(times, vbar, window: float, tol: float, v_min: float = 0.0) -> bool:
    """The means of vbar over (t_end - 2W, t_end - W] and (t_end - W, t_end] differ by < tol relative."""
    t, v = np.asarray(times, float), np.asarray(vbar, float)
    if len(t) < 4 or t[-1] - t[0] < 2 * window:
        return False
    last = t > t[-1] - window
    prev = (t > t[-1] - 2 * window) & ~last
    if last.sum() < 1 or prev.sum() < 1:
        return False
    a, b = float(v[prev].mean()), float(v[last].mean())
    return b > v_min and abs(b - a) < tol * abs(b)


def steady_time(times, vbar, window: float, tol: float, v_min: float = 0.0) -> float | None:
    """First sample time at which :func:`is_steady` holds on the record up to it (None if never)."""
    t = np.asarray(times, float)
    for i in range(len(t)):
        if is_steady(t[: i + 1], vbar[: i + 1], window, tol, v_min):
            return float(t[i])
    return None


def run_until_steady(sim, *, window: float, tol: float = 0.02, every: float | None = None,
                     max_time: float = 1e9, v_min: float | None = None, profiler=None,
                     sample_every: int | None = None) -> FlowRun:
    """Run an accelerating flow, a profile every ``every`` s (default window/10; time-averaged over samples
    every ``sample_every`` steps if given, see :func:`record`), until steady (:func:`is_steady` of the
    depth-averaged velocity) or ``max_time`` s of run."""
    every = window / 10.0 if every is None else every
    v_min = 0.05 * math.sqrt(sim.scene.gravity.g * sim.scene.diameter) if v_min is None else v_min
    ts, vs = [sim.time], [mean_velocity(sim)]
    t_end = sim.time + max_time
    found = {"t": None}

    def cb(s, p):
        ts.append(s.time)
        vs.append(mean_velocity(s))
        if is_steady(ts, vs, window, tol, v_min):
            found["t"] = s.time
            return True
        return s.time >= t_end

    profiler = profiler or ms.SlabProfiler(sim)
    profiles = record(sim, max_time, every, profiler=profiler, callback=cb, sample_every=sample_every)
    return FlowRun(profiles=profiles, times=np.array(ts), mean_velocity=np.array(vs), t_event=found["t"],
                   profiler=profiler)


def surface_velocity(profile) -> float:
    """Velocity [m/s] of the top bin below the free surface."""
    return an.surface_velocity(profile.depth, profile.velocity)


V_STOP_FLOOR = an.V_STOP_FLOOR  # [sqrt(g d)]: below this mean speed a layer counts as at rest


def default_v_stop(profile, sim=None) -> float:
    """Stop threshold [m/s] (:func:`warpgran.analysis.default_v_stop`): 5% of the surface velocity of ``profile``
    (the start of the deceleration), at least 0.01 sqrt(g d); g and d of ``sim``'s scene where given."""
    if sim is None:
        return an.default_v_stop(profile.depth, profile.velocity, d=profile.d)
    return an.default_v_stop(profile.depth, profile.velocity, d=sim.scene.diameter, g=sim.scene.gravity.g)


def run_until_stopped(sim, *, v_stop: float | None = None, every: float = 0.05, max_time: float = 1e9,
                      hold: int = 3, profiler=None) -> FlowRun:
    """Run a decelerating flow until every depth bin below the surface has |v| < v_stop (default
    :func:`default_v_stop` of the first profile) for ``hold`` consecutive samples, or ``max_time`` s."""
    profiler = profiler or ms.SlabProfiler(sim)
    first = profiler.profile()
    v_stop = default_v_stop(first, sim) if v_stop is None else v_stop
    ts, vs = [sim.time], [mean_velocity(sim)]
    found = {"t": None, "count": 0}

    def cb(s, p):
        ts.append(s.time)
        vs.append(mean_velocity(s))
        inside = (p.depth > 0) & np.isfinite(p.velocity)
        if np.all(np.abs(p.velocity[inside]) < v_stop):
            found["count"] += 1
            if found["count"] >= hold:
                found["t"] = s.time
                return True
        else:
            found["count"] = 0
        return False

    profiles = record(sim, max_time, every, profiler=profiler, profiles=[first], callback=cb)
    return FlowRun(profiles=profiles, times=np.array(ts), mean_velocity=np.array(vs), t_event=found["t"],
                   profiler=profiler)


def stop_times(profiles, v_stop: float | None = None) -> np.ndarray:
    """Per depth bin, the first time [s] after which |v| < v_stop (default :func:`default_v_stop` of the
    first profile) for the rest of the record (NaN: never stops, or no grains there); the profiles' sample-mean
    times (:func:`warpgran.analysis.stop_times`)."""
    return an.stop_times(profiles, default_v_stop(profiles[0]) if v_stop is None else v_stop)


def stop_front(profiles, *, d: float, v_stop: float | None = None, t0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The stop front of a decelerating flow: the depths [m] of the interior bins of the first profile (below the
    free surface, at least d/2 above the base, with a stop time) and their :func:`stop_times` [s] minus ``t0``."""
    p0 = profiles[0]
    ts = stop_times(profiles, v_stop) - t0
    keep = (p0.depth > 0) & (p0.depth < p0.thickness - 0.5 * d) & np.isfinite(ts)
    return p0.depth[keep], ts[keep]


# ----------------------------------------------------------------------------- base slip, Bagnold


def base_slip(profile) -> dict:
    """Slip of the lowest mobile layer: v(base + d/2) / v(surface bin), with the no-slip Bagnold value
    1 - (1 - d/(2h))^1.5 at that height for comparison (see the module docstring)."""
    d, h = profile.d, profile.thickness
    v_base = profile.at_height("velocity", 0.5 * d) if isinstance(profile, ms.Profile) else float(
        np.interp(h - 0.5 * d, profile.depth[np.isfinite(profile.velocity)],
                  profile.velocity[np.isfinite(profile.velocity)]))
    top = int(np.argmax(profile.depth > 0))
    v_surf = surface_velocity(profile)
    y = profile.depth[top]
    bagnold = (h**1.5 - (h - 0.5 * d) ** 1.5) / max(h**1.5 - max(y, 0.0) ** 1.5, 1e-300)
    slip = v_base / v_surf if v_surf != 0 else float("nan")
    return {"v_base": v_base, "v_surface": v_surf, "slip": slip, "bagnold_no_slip": float(bagnold),
            "excess": slip - float(bagnold)}


def bagnold_profile(depth, *, h: float, theta: float, theta_r: float, beta: float, s: float, d: float,
                    g: float = 9.81) -> np.ndarray:
    """Steady Bagnold velocity (2/3) b* (h^1.5 - y^1.5) [m/s] (Eq. 11a first term, b* of Eq. 12), via
    :mod:`warpgran.theory`; depth y [m]; angles in degrees."""
    from .theory import FlowParams, steady_velocity

    y = np.clip(np.asarray(depth, float), 0.0, h)
    p = FlowParams.from_degrees(h=h, d=d, theta=theta, theta_r=theta_r, beta=beta, s=s, g=g)
    return steady_velocity(p, y)


def bagnold_fit(profile, **kw) -> dict:
    """:func:`warpgran.analysis.bagnold_fit` of a profile (Profile or time average): v = A (H^alpha - y^alpha)
    with H and alpha free over the bulk, rms deviation / v_surface, I(depth). ``kw``: exclude_top [m],
    exclude_bottom [m], sigma."""
    if "sigma" not in kw and isinstance(profile, ms.Averaged) and profile.n > 2:
        kw["sigma"] = profile.err["velocity"]
    return an.bagnold_fit(profile.depth, profile.velocity, thickness=profile.thickness, d=profile.d,
                          inertial_number=profile.inertial_number, **kw)


# ----------------------------------------------------------------------------- mu(I) fits


def smooth_profiles(profiles, n: int) -> list:
    """Averages of ``n`` consecutive profiles (derived fields recomputed), as Averaged objects."""
    out = []
    for i in range(0, len(profiles) - n + 1, n):
        out.append(ms.average(profiles[i:i + n]))
    return out


def fit_mu_of_I_profiles(profiles, *, mode: str, depth_range=None, t_range=(-np.inf, np.inf), smooth: int = 1,
                         I_min: float = 0.0) -> MuIFit:
    """:func:`warpgran.analysis.fit_mu_of_I_profiles` (the one mu(I) fit, estimator ``mode``) on the profiles of
    one run with t_range[0] <= t <= t_range[1], optionally averaging ``smooth`` consecutive profiles first.
    Default depth range: 2 d below the surface to 3 d above the base."""
    sel = [p for p in profiles if t_range[0] <= p.time <= t_range[1]]
    groups = smooth_profiles(sel, smooth) if smooth > 1 else sel
    p0 = sel[0]
    if depth_range is None:  # of the first profile selected (before smoothing)
        depth_range = (2.0 * p0.d, p0.thickness - 3.0 * p0.d)
    return an.fit_mu_of_I_profiles(groups, mode=mode, depth_range=depth_range, I_min=I_min)


# ----------------------------------------------------------------------------- angle of repose


@dataclasses.dataclass
class Repose:
    """Static (theta_sr) and dynamic (theta_r) angles of repose [deg] from the tilt protocol, with the trace."""

    theta_static: float | None
    theta_dynamic: float | None
    times: np.ndarray  # s
    slopes: np.ndarray  # deg
    mean_velocity: np.ndarray  # m/s
    rate: float  # deg/s
    avalanches: list = dataclasses.field(default_factory=list)  # slopes [deg] of flows that died during the hold


def angle_of_repose(sim, *, theta_start: float = 10.0, theta_max: float = 30.0, theta_min: float = 0.0,
                    rate: float = 0.5, fast_rate: float | None = None, v_flow: float | None = None,
                    v_stop: float | None = None, confirm: float | None = None, hold_time: float | None = None,
                    overshoot: float = 1.0, sample: float | None = None, down: bool = True) -> Repose:
    """Tilt protocol (module docstring). From the current slope, tilt to ``theta_start`` at ``fast_rate``
    (default 10 rate) deg/s, then raise at ``rate`` deg/s until the layer flows: theta_sr is the slope of
    the first sample of a run of samples spanning ``confirm`` s (default 10 sqrt(d/g)) with a depth-
    averaged velocity above ``v_flow`` (this rejects the elastic response to a slope change and local
    rearrangements). Then hold at theta_sr + ``overshoot`` for ``hold_time`` s (default 50 sqrt(d/g)); if
    the flow has died by the end of the hold (velocity < v_flow) it was an avalanche (recorded in
    ``avalanches``) and the raise goes on. Then lower at ``rate`` until the velocity stays below
    ``v_stop`` for ``confirm`` s: theta_r is the slope of the first sample of that run. The slope
    changes by rate * sample every ``sample`` s (default: 0.05 deg steps)."""
    g, d = sim.scene.gravity.g, sim.scene.diameter
    vg, tg = math.sqrt(g * d), math.sqrt(d / g)
    v_flow = an.V_FLOW * vg if v_flow is None else v_flow
    v_stop = V_STOP_FLOOR * vg if v_stop is None else v_stop
    confirm = 10.0 * tg if confirm is None else confirm
    hold_time = 50.0 * tg if hold_time is None else hold_time
    fast_rate = 10.0 * rate if fast_rate is None else fast_rate
    sample = 0.05 / rate if sample is None else sample
    n = _steps(sim, sample)
    need = max(1, int(math.ceil(confirm / sample)))
    ts, th, vs = [], [], []

    def step(theta):
        sim.set_slope(theta)
        _advance(sim, n)
        ts.append(sim.time)
        th.append(theta)
        vs.append(mean_velocity(sim))
        return vs[-1]

    def ramp(theta, target, r):
        """Move to ``target`` at r deg/s (no detection)."""
        sgn = 1.0 if target >= theta else -1.0
        while sgn * (target - theta) > 1e-12:
            theta = theta + sgn * min(r * sample, sgn * (target - theta))
            step(theta)
        return theta

    def scan(theta, dtheta, hit, limit):
        """Tilt by dtheta per sample from theta while within limit: the first slope of ``need`` consecutive
        samples whose mean velocity satisfies ``hit`` (None if none), and the slope reached."""
        run_start, count = None, 0
        while (theta <= limit) if dtheta > 0 else (theta >= limit):
            if hit(step(theta)):
                run_start = theta if count == 0 else run_start
                count += 1
                if count >= need:
                    return run_start, theta
            else:
                count = 0
            theta += dtheta
        return None, theta

    theta = ramp(float(sim.slope), theta_start, fast_rate)
    theta_sr, avalanches = None, []
    while theta <= theta_max and theta_sr is None:
        candidate, theta = scan(theta, rate * sample, lambda v: v > v_flow, theta_max)
        if candidate is None:
            break
        # hold at candidate + overshoot: a flow that dies there was an avalanche, not the onset of flow
        theta = ramp(theta, min(candidate + overshoot, theta_max), fast_rate)
        t_end = sim.time + hold_time
        while sim.time < t_end:
            step(theta)
        if vs[-1] > v_flow:
            theta_sr = candidate
        else:
            avalanches.append(candidate)
            theta += rate * sample
    theta_r = None
    if theta_sr is not None and down:
        theta_r, theta = scan(theta, -rate * sample, lambda v: v < v_stop, theta_min)
    return Repose(theta_static=theta_sr, theta_dynamic=theta_r, times=np.array(ts), slopes=np.array(th),
                  mean_velocity=np.array(vs), rate=rate, avalanches=avalanches)


def t1_estimate(scene, theta: float, *, theta_r: float = 14.0, beta: float = 1.35, s: float = 0.8) -> float:
    """T1 [s] of Eq. 13 for the scene's h and d with the paper's rheology (for choosing windows)."""
    from .theory import FlowParams, t1

    d = scene.diameter
    p = FlowParams.from_degrees(h=scene.packing.height * d, d=d, theta=max(theta, 0.0), theta_r=theta_r, beta=beta,
                                s=s, g=scene.gravity.g)
    return t1(p)


__all__ = ["prepare", "Prepared", "save_prepared", "write_prepared", "load_prepared", "from_prepared", "rest_scene",
           "ke_ratio", "mean_velocity", "apply_drag", "float32_ke_floor", "record", "is_steady", "steady_time",
           "run_until_steady", "run_until_stopped", "stop_times", "stop_front", "FlowRun", "base_slip", "bagnold_profile", "bagnold_fit", "MuIFit",
           "fit_mu_of_I", "fit_mu_of_I_profiles", "fit_mu_of_I_steady", "smooth_profiles", "angle_of_repose",
           "Repose", "t1_estimate"]
