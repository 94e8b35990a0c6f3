"""Scenes: a TOML file validated into a typed, frozen object.

Every key has a type, a default, a unit and an allowed range, listed once in
``SCHEMA`` below; ``docs/scene.md`` is generated from it (``warpgran scene-doc``).
An invalid scene raises :class:`SceneError` with one line naming the key, the
value and what is allowed, before anything runs.

Units: SI throughout, except where a key says ``[d]`` (a length in mean grain
diameters) or ``[-]`` (dimensionless).
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class SceneError(ValueError):
    """An invalid scene: ``str(err)`` is one line naming key, value and allowed range."""

    def __init__(self, key: str, value: Any, allowed: str):
        self.key, self.value, self.allowed = key, value, allowed
        super().__init__(f"scene key '{key}' = {value!r}: {allowed}")


@dataclass(frozen=True)
class Key:
    """One scene key: Python type, default, unit, allowed range and meaning."""

    type: type | tuple
    default: Any
    unit: str
    doc: str
    lo: float | None = None  # inclusive lower bound
    hi: float | None = None  # inclusive upper bound
    lo_open: bool = False  # lower bound exclusive
    choices: tuple | None = None
    optional: bool = False  # None allowed (means "derive it")

    def allowed(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        parts = []
        def num(x):
            return str(x) if isinstance(x, int) else f"{x:g}"

        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {num(self.lo)}")
        if self.hi is not None:
            parts.append(f"<= {num(self.hi)}")
        t = self.type if isinstance(self.type, tuple) else (self.type,)
        kind = "/".join("number" if x in (int, float) else x.__name__ for x in t)
        kind = "number" if kind == "number/number" else kind
        return f"a {kind}" + (" " + " and ".join(parts) if parts else "")


_NUM = (int, float)

# Section -> key -> Key. The paper's quartz (Parez et al. 2016, Sec. III) are the defaults.
SCHEMA: dict[str, dict[str, Key]] = {
    "scene": {
        "name": Key(str, "scene", "", "free-form name of the scene"),
        "dim": Key(int, 2, "", "2: balls moving in the x-y plane (the paper's case); 3: spheres", choices=(2, 3)),
        "seed": Key(int, 0, "", "seed of every random draw (sizes, packing)", lo=0, hi=2**64 - 1),
        "precision": Key(str, "mixed", "", "float32; float64; mixed: float32 forces with compensated (hi+lo float32) positions, which keep overlaps of stiff grains exact far from the origin, and float64 velocities, which take the small kicks of a short dt without bias (see kernels.py)", choices=("float32", "float64", "mixed")),
    },
    "grains": {
        "diameter": Key(_NUM, 0.1, "m", "mean grain diameter d", lo=0.0, lo_open=True),
        "size_sigma": Key(_NUM, 1.0, "[d]", "standard deviation of the Gaussian the diameters are drawn from (paper: 1 d)", lo=0.0),
        "size_min": Key(_NUM, 0.8, "[d]", "smallest diameter kept (draws outside are resampled)", lo=0.05, hi=1.0),
        "size_max": Key(_NUM, 1.2, "[d]", "largest diameter kept", lo=1.0, hi=5.0),
        "density": Key(_NUM, 2500.0, "kg/m^3", "grain density rho", lo=0.0, lo_open=True),
        "inertia": Key(str, "sphere", "", "2D only: mass and moment of inertia of a sphere (balls in a plane, default) or of a disk (a cylinder of length d)", choices=("sphere", "disk")),
    },
    "material": {
        "youngs_modulus": Key(_NUM, 1.31e10, "Pa", "Young's modulus E (Eq. 16)", lo=0.0, lo_open=True),
        "poisson_ratio": Key(_NUM, 0.235, "[-]", "Poisson ratio nu (Eq. 16)", lo=0.0, hi=0.49),
        "friction": Key(_NUM, 0.5, "[-]", "grain-grain Coulomb friction mu_gg (Eq. 16)", lo=0.0, hi=10.0),
        "damping": Key(_NUM, 0.8, "[d sqrt(rho E)]", "normal damping gamma of Eq. 16 in units of d*sqrt(rho*E): gamma_SI = damping*d*sqrt(rho*E)", lo=0.0),
    },
    "contact": {
        "law": Key(str, "hertz_mindlin", "", "normal/tangential contact law", choices=("hertz_mindlin", "linear")),
        "tangential": Key(str, "history", "", "history: elastic shear spring with Coulomb cap (Eq. 16); viscous: Coulomb-capped viscous friction, no history; none: frictionless", choices=("history", "viscous", "none")),
        "tangential_stiffness": Key(str, "paper", "", "paper: k_t of Eq. 16 as printed; mindlin: textbook Mindlin (half of the paper's, see contact.py)", choices=("paper", "mindlin")),
        "rotation": Key(bool, True, "", "integrate grain rotation (torques from tangential forces)"),
        "linear_stiffness": Key(_NUM, 1.0e6, "N/m", "linear law: normal spring k_n", lo=0.0, lo_open=True),
        "linear_tangential_ratio": Key(_NUM, 2.0 / 7.0, "[-]", "linear law: k_t / k_n", lo=0.0, hi=10.0),
        "linear_damping": Key(_NUM, 0.0, "N s/m", "linear law: normal dashpot c_n", lo=0.0),
        "viscous_friction": Key(_NUM, 0.0, "N s/m", "tangential 'viscous': friction coefficient c_t of F_t = -min(mu F_n, c_t |v_t|); 0 = derived from the normal stiffness (critical damping)", lo=0.0),
    },
    "box": {
        "length": Key(_NUM, 96.0, "[d]", "periodic length along the flow (x)", lo=1.0),
        "width": Key(_NUM, 8.0, "[d]", "3D only: periodic width across the flow (z)", lo=1.0),
    },
    "base": {
        "enabled": Key(bool, True, "", "rough base of glued (fixed) grains at y = 0"),
        "spacing": Key(_NUM, 1.0, "[-]", "centre spacing of base grains in units of their mean diameter (< 1 overlaps them, > 1 leaves gaps: rougher)", lo=0.5, hi=2.0),
        "layers": Key(int, 1, "", "number of glued layers", lo=1, hi=4),
        "jitter": Key(_NUM, 0.1, "[d]", "random vertical offset of base grains (roughness)", lo=0.0, hi=1.0),
    },
    "packing": {
        "height": Key(_NUM, 12.0, "[d]", "target layer thickness h above the base (the number of grains is derived)", lo=0.0),
        "count": Key(int, 0, "", "number of mobile grains (0: derived from height)", lo=0),
        "fraction": Key(_NUM, 0.8, "[-]", "solid fraction assumed to derive the count from the height (2D area or 3D volume fraction)", lo=0.05, hi=0.95),
        "loose_spacing": Key(_NUM, 1.25, "[d]", "lattice spacing of the loose initial placement (>= size_max)", lo=1.0, hi=3.0),
    },
    "gravity": {
        "g": Key(_NUM, 9.81, "m/s^2", "gravitational acceleration", lo=0.0),
        "theta": Key(_NUM, 0.0, "deg", "slope: angle between gravity and the base normal (at t = 0)", lo=0.0, hi=89.0),
        "schedule": Key(str, "constant", "", "slope schedule: constant theta; step to theta_end at t_switch; ramp from theta at ramp_rate until theta_end", choices=("constant", "step", "ramp")),
        "theta_end": Key(_NUM, 0.0, "deg", "slope after the step, or where the ramp stops", lo=0.0, hi=89.0),
        "t_switch": Key(_NUM, 0.0, "s", "time of the step (schedule = step), or when the ramp starts (ramp)", lo=0.0),
        "ramp_rate": Key(_NUM, 0.1, "deg/s", "ramp speed (schedule = ramp); the sign is taken from theta_end - theta", lo=0.0, lo_open=True),
    },
    "time": {
        "dt": Key(_NUM, None, "s", "time step; unset: dt_factor * d * sqrt(rho/E)", lo=0.0, lo_open=True, optional=True),
        "dt_factor": Key(_NUM, 0.1, "[d sqrt(rho/E)]", "time step in units of d*sqrt(rho/E) (paper: 0.1)", lo=0.0, lo_open=True),
        "steps": Key(int, 1000, "", "steps to run (overridden by --steps/--time)", lo=0),
        "output_every": Key(int, 0, "", "steps between output frames (0: 20 frames per run)", lo=0),
        "check_every": Key(int, 200, "", "steps between blow-up checks (bounds the steps run after a failure)", lo=1, hi=100000),
    },
    "neighbors": {
        "skin": Key(_NUM, 0.2, "[d]", "Verlet skin: pairs closer than r_i+r_j+skin are listed; rebuild after a displacement of skin/2", lo=0.0, lo_open=True, hi=2.0),
        "max_neighbors": Key(int, 0, "", "slots per grain (0: 16 in 2D, 48 in 3D); overflow stops the run", lo=0, hi=256),
    },
    "safety": {
        "max_overlap": Key(_NUM, 0.25, "[r]", "overlap, as a fraction of the smaller radius, that stops the run as a blow-up", lo=0.0, lo_open=True, hi=1.0),
    },
}


@dataclass(frozen=True)
class Section:
    """Base of the typed sections; attributes are the keys of ``SCHEMA``."""


def _section_class(name: str, keys: dict[str, Key]):
    fields = [(k, Any, field(default=v.default)) for k, v in keys.items()]
    return dataclasses.make_dataclass(name.capitalize() + "Section", fields, frozen=True, bases=(Section,))


SECTION_CLASSES = {name: _section_class(name, keys) for name, keys in SCHEMA.items()}


@dataclass(frozen=True)
class Scene:
    """A validated scene. Sections are frozen dataclasses with the keys of ``SCHEMA``."""

    scene: Any
    grains: Any
    material: Any
    contact: Any
    box: Any
    base: Any
    packing: Any
    gravity: Any
    time: Any
    neighbors: Any
    safety: Any

    # --- derived quantities (one place each) ---
    @property
    def dim(self) -> int:
        return self.scene.dim

    @property
    def diameter(self) -> float:
        return float(self.grains.diameter)

    @property
    def damping_si(self) -> float:
        """gamma of Eq. 16 in Pa*s: the reduced value times d*sqrt(rho*E) (units of d, rho, E)."""
        g = self.grains
        return float(self.material.damping * g.diameter * math.sqrt(g.density * self.material.youngs_modulus))

    @property
    def dt(self) -> float:
        """Time step [s]: ``time.dt`` or dt_factor*d*sqrt(rho/E) (paper: 0.1 d sqrt(rho/E))."""
        if self.time.dt is not None:
            return float(self.time.dt)
        g = self.grains
        return float(self.time.dt_factor * g.diameter * math.sqrt(g.density / self.material.youngs_modulus))

    @property
    def max_neighbors(self) -> int:
        return self.neighbors.max_neighbors or (16 if self.dim == 2 else 48)

    def slope_at(self, t: float) -> float:
        """Slope theta(t) [deg] of the gravity schedule at time t [s]."""
        g = self.gravity
        if g.schedule == "constant":
            return float(g.theta)
        if g.schedule == "step":
            return float(g.theta if t < g.t_switch else g.theta_end)
        sign = 1.0 if g.theta_end >= g.theta else -1.0
        theta = g.theta + sign * g.ramp_rate * max(0.0, t - g.t_switch)
        return float(min(theta, g.theta_end) if sign > 0 else max(theta, g.theta_end))

    def to_dict(self) -> dict:
        return {name: dataclasses.asdict(getattr(self, name)) for name in SCHEMA}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    def replace(self, **sections: dict) -> "Scene":
        """A new validated scene with some keys changed: ``scene.replace(time={"steps": 10})``."""
        d = self.to_dict()
        for sec, kv in sections.items():
            if sec not in d:
                raise SceneError(sec, kv, "unknown section; sections are " + ", ".join(SCHEMA))
            d[sec].update(kv)
        return from_dict(d)


def _check_value(key: str, spec: Key, value: Any) -> Any:
    if value is None:
        if spec.optional:
            return None
        raise SceneError(key, value, spec.allowed())
    types = spec.type if isinstance(spec.type, tuple) else (spec.type,)
    # bool is a subclass of int: refuse it where a number is wanted, and numbers where a bool is.
    if isinstance(value, bool) != (bool in types) or not isinstance(value, types):
        raise SceneError(key, value, spec.allowed())
    if isinstance(value, float) and not math.isfinite(value):
        raise SceneError(key, value, spec.allowed())
    if spec.choices is not None and value not in spec.choices:
        raise SceneError(key, value, spec.allowed())
    if spec.lo is not None and (value < spec.lo or (spec.lo_open and value == spec.lo)):
        raise SceneError(key, value, spec.allowed())
    if spec.hi is not None and value > spec.hi:
        raise SceneError(key, value, spec.allowed())
    if float in types and not isinstance(value, bool):
        value = float(value) if types == _NUM else value
    return value


def from_dict(data: dict) -> Scene:
    """Validate a nested dict (as read from TOML) into a :class:`Scene`."""
    if not isinstance(data, dict):
        raise SceneError("<root>", type(data).__name__, "a table of sections")
    for sec in data:
        if sec not in SCHEMA:
            raise SceneError(str(sec), data[sec] if not isinstance(data[sec], dict) else "{...}",
                             "unknown section; sections are " + ", ".join(SCHEMA))
    sections = {}
    for sec, keys in SCHEMA.items():
        given = data.get(sec, {})
        if not isinstance(given, dict):
            raise SceneError(sec, given, "a table [" + sec + "]")
        for k in given:
            if k not in keys:
                raise SceneError(f"{sec}.{k}", given[k], f"unknown key; [{sec}] has " + ", ".join(keys))
        values = {k: _check_value(f"{sec}.{k}", spec, given.get(k, spec.default)) for k, spec in keys.items()}
        sections[sec] = SECTION_CLASSES[sec](**values)
    scene = Scene(**sections)
    _check_consistency(scene)
    return scene


def _check_consistency(scene: Scene) -> None:
    """Cross-key rules, and the time step against the contact's stability bound."""
    g = scene.grains
    if g.size_min > g.size_max:
        raise SceneError("grains.size_min", g.size_min, f"<= grains.size_max ({g.size_max:g})")
    if scene.packing.loose_spacing < (g.size_max if g.size_sigma > 0 else 1.0):
        raise SceneError("packing.loose_spacing", scene.packing.loose_spacing, f">= grains.size_max ({g.size_max:g})")
    if scene.dim == 3 and g.inertia != "sphere":
        raise SceneError("grains.inertia", g.inertia, "'sphere' in 3D ('disk' is a 2D option)")
    # minimum image: a grain must not reach two images of one neighbour (nor its own) across a periodic axis
    reach = 2.0 * ((g.size_max if g.size_sigma > 0 else 1.0) + scene.neighbors.skin)
    for key, L in [("box.length", scene.box.length)] + ([("box.width", scene.box.width)] if scene.dim == 3 else []):
        if L < reach:
            raise SceneError(key, L, f">= {reach:g} [d]: twice the neighbour cutoff (largest diameter "
                                     f"grains.size_max + skin neighbors.skin); a shorter periodic box lets a grain "
                                     f"touch its own or a neighbour's periodic image twice")
    from .contact import stable_dt  # local import: scene must not need warp

    import numpy as np

    try:
        with np.errstate(all="ignore"):
            dt_max = stable_dt(scene)
    except (ZeroDivisionError, OverflowError, ValueError):
        dt_max = math.nan
    if not (math.isfinite(dt_max) and dt_max > 0.0):
        key, val = _most_extreme(scene)
        raise SceneError(key, val, "a value with which the grain masses, moments of inertia and contact stiffness "
                                   "(from grains.diameter, grains.density, the material and contact keys) are "
                                   "numbers float64 arithmetic can hold")
    if scene.dt > dt_max:
        key = "time.dt" if scene.time.dt is not None else "time.dt_factor"
        val = scene.time.dt if scene.time.dt is not None else scene.time.dt_factor
        raise SceneError(key, val, f"time step {scene.dt:.3g} s exceeds the stability bound {dt_max:.3g} s of the contact stiffness")
    if scene.gravity.g > 0.0:
        t_g = math.sqrt(g.diameter / scene.gravity.g)  # time to fall half a diameter from rest, about
        if scene.dt < DT_FLOOR * t_g:
            key, val = (("time.dt", scene.time.dt) if scene.time.dt is not None
                        else ("material.youngs_modulus", scene.material.youngs_modulus))
            raise SceneError(key, val, f"a value giving a time step of at least {DT_FLOOR:g} sqrt(d/g) = "
                                       f"{DT_FLOOR * t_g:.3g} s; this one gives {scene.dt:.3g} s, with which no grain "
                                       f"moves measurably in any practical number of steps")
    _check_representable(scene)


def _most_extreme(scene: Scene) -> tuple[str, Any]:
    """The key (and value) of the mass and stiffness keys furthest, in decades, from the paper's value."""
    ref = {"grains.diameter": 0.1, "grains.density": 2500.0, "material.youngs_modulus": 1.31e10,
           "material.damping": 0.8, "contact.linear_stiffness": 1e6, "contact.linear_damping": 1.0}

    def decades(key):
        v = abs(getattr(getattr(scene, key.split(".")[0]), key.split(".")[1]))
        return abs(math.log10(v / ref[key])) if v > 0 else 0.0

    key = max(ref, key=decades)
    return key, getattr(getattr(scene, key.split(".")[0]), key.split(".")[1])


DT_FLOOR = 1e-9  # smallest time step accepted, in units of sqrt(d/g) (the paper's dt is 4e-5 of it)


def _check_representable(scene: Scene) -> None:
    """The kernels' coefficients (contact stiffness and damping, largest contact force, inverse masses) fit the
    floating-point type the forces are computed in (float32 for "float32" and "mixed")."""
    from .contact import contact_coefficients, grain_mass

    g = scene.grains
    f32 = scene.scene.precision != "float64"
    limit = 1e36 if f32 else 1e300  # headroom below float32's 3.4e38 / float64's 1.8e308 for sums and products
    r_min, r_max = 0.5 * g.size_min * g.diameter, 0.5 * max(g.size_max, 1.0) * g.diameter
    import numpy as np

    with np.errstate(all="ignore"):
        m_min, i_min = (float(x) for x in grain_mass(r_min, g.density, dim=scene.dim, inertia=g.inertia,
                                                      thickness=g.diameter))
    kn, kt, cn, _ = contact_coefficients(scene)
    xi = scene.safety.max_overlap * r_max
    try:
        f_max = kn * math.sqrt(r_max * xi) * xi if scene.contact.law == "hertz_mindlin" else kn * xi
    except OverflowError:
        f_max = math.inf
    values = {"contact stiffness k_n": kn, "tangential stiffness k_t": kt, "damping c_n": cn,
              "largest contact force": f_max, "inverse grain mass": 1.0 / m_min if m_min > 0 else math.inf,
              "inverse moment of inertia": 1.0 / i_min if i_min > 0 else math.inf}
    for what, v in values.items():
        if not (math.isfinite(v) and abs(v) < limit):
            raise SceneError("scene.precision" if f32 else "grains.diameter",
                             scene.scene.precision if f32 else g.diameter,
                             f"values that {'float32' if f32 else 'float64'} arithmetic can hold: the {what} is "
                             f"{v:.3g}, above {limit:g} (change grains.diameter, grains.density or the stiffness"
                             + (', or use scene.precision = "float64")' if f32 else ")"))


def load(path: str | Path) -> Scene:
    """Read and validate a scene TOML file."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as e:
        raise SceneError("<file>", str(path), f"valid TOML ({e})") from None
    except UnicodeDecodeError as e:
        raise SceneError("<file>", str(path), f"a UTF-8 TOML text file (byte {e.start} is not UTF-8: a binary "
                                              f"file?)") from None
    except RecursionError:
        raise SceneError("<file>", str(path), "valid TOML (nested too deeply)") from None
    except OSError as e:
        raise SceneError("<file>", str(path), f"a readable file ({e.strerror})") from None
    return from_dict(data)


def default() -> Scene:
    return from_dict({})


def schema_markdown() -> str:
    """The scene reference (docs/scene.md): every key with default, unit and range."""
    lines = ["# Scene reference", "", "Generated from `warpgran.scene.SCHEMA` (`warpgran scene-doc`).", ""]
    for sec, keys in SCHEMA.items():
        lines += [f"## [{sec}]", "", "| key | default | unit | allowed | meaning |", "|---|---|---|---|---|"]
        for k, spec in keys.items():
            lines.append(f"| `{k}` | `{spec.default!r}` | {spec.unit} | {spec.allowed()} | {spec.doc} |")
        lines.append("")
    return "\n".join(lines)
