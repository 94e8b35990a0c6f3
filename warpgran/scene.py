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
    items: tuple | None = None  # type list: the allowed elements (a non-empty list of distinct ones)

    def allowed(self) -> str:
        if self.items is not None:
            return "a non-empty list of distinct names from " + ", ".join(repr(c) for c in self.items)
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

# coarse-grained profile fields (warpgran.measure.FIELDS, checked equal by tests/test_workflow.py)
PROFILE_FIELDS = ("velocity", "solid_fraction", "normal_stress", "shear_stress", "normal_stress_kinetic",
                  "shear_stress_kinetic", "shear_rate", "inertial_number", "friction")

# Section -> key -> Key. The paper's quartz (Parez et al. 2016, Sec. III) are the defaults.
SCHEMA: dict[str, dict[str, Key]] = {
    "scene": {
        "name": Key(str, "scene", "", "free-form name of the scene"),
        "dim": Key(int, 2, "", "2: balls moving in the x-y plane (the paper's case); 3: spheres", choices=(2, 3)),
        "seed": Key(int, 0, "", "seed of every random draw (sizes, packing)", lo=0, hi=2**64 - 1),
        "preset": Key(str, "none", "", "speed/accuracy preset (warpgran/scenes/presets/NAME.toml: youngs_modulus, damping_rule, dt_factor, precision; each file's header states its cost and measured error): keys given in the scene win over the preset's", choices=("none", "paper", "balanced", "fast")),
        "precision": Key(str, "mixed", "", "float32; float64; mixed: float32 forces with compensated (hi+lo float32) positions, which keep overlaps of stiff grains exact far from the origin, and float64 velocities, which take the small kicks of a short dt without bias (see warpgran/kernels/features.py)", choices=("float32", "float64", "mixed")),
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
        "damping": Key(_NUM, 0.8, "[d sqrt(rho E)]", "normal damping gamma of Eq. 16 in units of d*sqrt(rho*E): gamma_SI = damping*d*sqrt(rho*E) (damping_law 'eq16')", lo=0.0),
        "damping_rule": Key(str, "fixed", "", "how gamma follows E (damping_law 'eq16'): fixed: gamma_SI = damping*d*sqrt(rho*E); restitution: gamma_SI = damping*(E/damping_reference_modulus)^(1/10)*d*sqrt(rho*E), which keeps the restitution e(v) of grains of the reference modulus at every impact speed when E is softened (derivation in contact.py)", choices=("fixed", "restitution")),
        "damping_reference_modulus": Key(_NUM, 1.31e10, "Pa", "damping_rule 'restitution': the modulus E_ref whose restitution is kept (the paper's quartz)", lo=0.0, lo_open=True),
    },
    "contact": {
        "law": Key(str, "hertz_mindlin", "", "normal/tangential contact law", choices=("hertz_mindlin", "linear")),
        "tangential": Key(str, "history", "", "history: elastic shear spring with Coulomb cap (Eq. 16); viscous: Coulomb-capped viscous friction, no history; none: frictionless", choices=("history", "viscous", "none")),
        "tangential_stiffness": Key(str, "paper", "", "paper: k_t of Eq. 16 as printed; mindlin: textbook Mindlin (half of the paper's, see contact.py)", choices=("paper", "mindlin")),
        "rotation": Key(bool, True, "", "integrate grain rotation (torques from tangential forces)"),
        "linear_stiffness": Key(_NUM, 1.0e6, "N/m", "linear law: normal spring k_n", lo=0.0, lo_open=True),
        "linear_tangential_ratio": Key(_NUM, 2.0 / 7.0, "[-]", "linear law: k_t / k_n", lo=0.0, hi=10.0),
        "linear_damping": Key(_NUM, 0.0, "N s/m", "linear law: normal dashpot c_n", lo=0.0),
        "damping_law": Key(str, "eq16", "", "normal dashpot eta_n of F_n = F_ne + eta_n dxi/dt (hertz_mindlin law; contact.py): eq16: gamma_SI sqrt(R xi) (the paper); viscoelastic: viscoelastic_damping * a * m_eff, a = sqrt(R* xi) the contact radius (LAMMPS 'damping viscoelastic'); tsuji: alpha(restitution) * sqrt(m_eff F_ne/xi) (LAMMPS 'damping tsuji')", choices=("eq16", "viscoelastic", "tsuji")),
        "viscoelastic_damping": Key(_NUM, 0.0, "1/(m s)", "damping_law 'viscoelastic': eta_n0 (LAMMPS's damping coefficient of the normal model)", lo=0.0),
        "restitution": Key(_NUM, 0.9, "[-]", "damping_law 'tsuji': target restitution e of Tsuji's alpha(e) (reached without the no-attraction clamp; with it, e is higher at small e: see contact.tsuji_alpha)", lo=0.0, hi=1.0),
        "tangential_damping": Key(_NUM, 0.0, "[-]", "tangential 'history': dashpot eta_t = tangential_damping * eta_n added to the shear spring before the Coulomb cap (LAMMPS x_gamma,t); 0: none", lo=0.0, hi=10.0),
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
        "wall": Key(str, "grain", "", "material of the glued grains in a contact with a mobile grain: grain (the grains' own: E* = E / (2 (1 - nu^2)), the paper's rough base); rigid (infinitely stiff: E* = E / (1 - nu^2) from the mobile grain alone, and the same for the Mindlin G*; damping unchanged)", choices=("grain", "rigid")),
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
    "profiles": {
        "every": Key(_NUM, 0.0, "s", "time between the coarse-grained depth profiles that `warpgran run` records into the run file's /profiles group (warpgran.measure; the figures of `warpgran plot` read them); 0: none", lo=0.0),
        "bin_height": Key(_NUM, 1.0, "[d]", "height of the depth bins (slabs over the whole periodic length)", lo=0.05, hi=20.0),
        "fields": Key(list, PROFILE_FIELDS, "", "fields recorded (units in docs of warpgran.measure: velocity m/s, stresses Pa, shear_rate 1/s, the others dimensionless); depth, time, step, free surface, slope and mass per bin are always written", items=PROFILE_FIELDS),
    },
    "neighbors": {
        "skin": Key(_NUM, 0.2, "[d]", "Verlet skin: pairs closer than r_i+r_j+skin are listed; rebuild after a displacement of skin/2", lo=0.0, lo_open=True, hi=2.0),
        "max_neighbors": Key(int, 0, "", "slots per grain (0: 16 in 2D, 48 in 3D); overflow stops the run", lo=0, hi=256),
    },
    "safety": {
        "max_overlap": Key(_NUM, 0.25, "[r]", "overlap, as a fraction of the smaller radius, that stops the run as a blow-up", lo=0.0, lo_open=True, hi=1.0),
        "max_height": Key(_NUM, 1000.0, "[d]", "a mobile grain whose centre rises above this height (y = max_height*d), or falls below the bottom of the glued base (without a base: below -max_height*d), has left the box: the run stops naming it", lo=1.0),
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
    profiles: Any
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
        """gamma of Eq. 16 in Pa*s: the reduced value times d*sqrt(rho*E) (units of d, rho, E), under
        ``material.damping_rule`` (``contact.damping_si``)."""
        from .contact import damping_si

        return damping_si(self)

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
        """Slope theta(t) [deg] of the gravity schedule at time t [s] (:func:`slope_at`)."""
        return slope_at(self.gravity, t)

    def to_dict(self) -> dict:
        """Nested plain dict (lists for list keys): what ``from_dict`` and the JSON of ``to_json`` take."""
        out = {}
        for name in SCHEMA:
            sec = dataclasses.asdict(getattr(self, name))
            out[name] = {k: list(v) if isinstance(v, tuple) else v for k, v in sec.items()}
        return out

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    def replace(self, **sections: dict) -> "Scene":
        """A new validated scene with some keys changed: ``scene.replace(time={"steps": 10})``. Setting
        ``scene.preset`` applies the preset's keys over the scene's (keys given in the same call still win)."""
        d = self.to_dict()
        name = sections.get("scene", {}).get("preset") if isinstance(sections.get("scene"), dict) else None
        if name is not None and name != "none":
            for sec, kv in preset(name).items():
                d[sec].update(kv)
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
    if spec.items is not None:
        if (not isinstance(value, (list, tuple)) or not value or len(set(map(str, value))) != len(value)
                or any(not isinstance(v, str) or v not in spec.items for v in value)):
            raise SceneError(key, value, spec.allowed())
        return tuple(value)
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


PRESET_DIR = Path(__file__).parent / "scenes" / "presets"


def preset(name: str) -> dict:
    """The sections and keys a preset sets (``PRESET_DIR/NAME.toml``)."""
    choices = SCHEMA["scene"]["preset"].choices
    if name not in choices or name == "none":
        raise SceneError("scene.preset", name, SCHEMA["scene"]["preset"].allowed())
    with open(PRESET_DIR / f"{name}.toml", "rb") as fh:
        data = tomllib.load(fh)
    if "preset" in data.get("scene", {}):
        raise SceneError("scene.preset", name, "a preset file that sets no preset itself")
    return data


def _with_preset(data: dict) -> dict:
    """``data`` over the keys of the preset it names (keys given in ``data`` win)."""
    given = data.get("scene", {})
    name = given.get("preset", "none") if isinstance(given, dict) else "none"
    if name == "none" or not isinstance(name, str):
        return data
    out = {sec: dict(kv) for sec, kv in preset(name).items()}
    for sec, kv in data.items():
        if isinstance(kv, dict) and isinstance(out.get(sec), dict):
            out[sec].update(kv)
        else:
            out[sec] = kv
    return out


def from_dict(data: dict) -> Scene:
    """Validate a nested dict (as read from TOML) into a :class:`Scene`; ``scene.preset`` fills the keys not given."""
    if not isinstance(data, dict):
        raise SceneError("<root>", type(data).__name__, "a table of sections")
    data = _with_preset(data)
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


# float ranges the checks keep clear of: (smallest, largest) magnitude, position resolution (relative)
_RANGE = {"float32": (1e-30, 1e30), "mixed": (1e-30, 1e30), "float64": (1e-290, 1e290)}
_POSITION_EPS = {"float32": 2.0**-24, "mixed": 2.0**-48, "float64": 2.0**-53}


def _culprit_of_small_dt(scene) -> tuple[str, float]:
    """The key that makes dt = dt_factor d sqrt(rho/E) small, measured against the defaults (the paper's grains)."""
    if scene.time.dt is not None:
        return "time.dt", scene.time.dt
    return _most_extreme(scene, {"material.youngs_modulus": -1.0, "grains.density": 1.0, "time.dt_factor": 1.0,
                                 "grains.diameter": 1.0}, signed=True)


def numeric_range_problem(scene) -> tuple[str, float, str] | None:
    """(key, value, what is wrong) when the scene's numbers leave what its precision can carry, else None.

    * masses of the grains and the normal force at the overlap cap (``safety.max_overlap``) must lie within
      1e-30..1e30 for float32 forces (precision float32, mixed), 1e-290..1e290 for float64;
    * under gravity, a step must move a grain at sqrt(g d) by more than the resolution of positions (relative
      2^-24 float32, 2^-48 mixed, 2^-53 float64) at the scene's largest coordinate: below it nothing moves (e.g.
      youngs_modulus = 1e300 gives dt = 5e-151 s). Scenes without gravity are not checked for this."""
    import numpy as np

    from .contact import contact_coefficients, grain_mass

    prec = scene.scene.precision
    lo, hi = _RANGE[prec]
    g = scene.grains
    d = g.diameter
    r_min, r_max = 0.5 * g.size_min * d, 0.5 * g.size_max * d
    masses = [float(x) for x in grain_mass(np.array([r_min, r_max]), g.density, dim=scene.dim, inertia=g.inertia,
                                           thickness=d)[0]]
    for mass in masses:
        if not lo <= mass <= hi:
            key, val = _most_extreme(scene, {"grains.density": 1.0, "grains.diameter": 3.0})  # m ~ rho d^3
            return key, val, (f"grain masses {masses[0]:.3g}..{masses[1]:.3g} kg leave the {lo:g}..{hi:g} range of "
                              f"precision '{prec}' (change grains.density or grains.diameter"
                              + (", or use scene.precision = 'float64')" if prec != "float64" else ")"))
    if scene.gravity.g > 0.0:
        v = math.sqrt(scene.gravity.g * d)
        extent = max(scene.box.length, scene.packing.height + 2.0, scene.box.width if scene.dim == 3 else 0.0) * d
        res = _POSITION_EPS[prec] * extent
        if v * scene.dt <= res:
            key, val = _culprit_of_small_dt(scene)
            return key, val, (f"the time step {scene.dt:.3g} s moves a grain at sqrt(g d) = {v:.3g} m/s by "
                              f"{v * scene.dt:.3g} m a step, below the {res:.3g} m resolution of '{prec}' positions "
                              f"{extent:.3g} m from the origin: the motion of a step is lost to rounding (soften the grains, or raise the "
                              "time step" + (", or use scene.precision = 'mixed' or 'float64')" if prec == "float32" else ")"))
    kn, _, _, _ = contact_coefficients(scene)
    xi = scene.safety.max_overlap * r_min
    f_cap = kn * math.sqrt(r_min * xi) * xi if scene.contact.law == "hertz_mindlin" else kn * xi
    if not f_cap <= hi:
        key = "material.youngs_modulus" if scene.contact.law == "hertz_mindlin" else "contact.linear_stiffness"
        val = scene.material.youngs_modulus if scene.contact.law == "hertz_mindlin" else scene.contact.linear_stiffness
        return key, val, (f"the contact force at the overlap cap, {f_cap:.3g} N, overflows precision '{prec}' "
                          f"(largest {hi:g})" + (": use scene.precision = 'float64' or a softer contact"
                                                 if prec != "float64" else ": use a softer contact"))
    return None


def _check_consistency(scene: Scene) -> None:
    """Cross-key rules, and the time step against the contact's stability bound."""
    g = scene.grains
    if g.size_min > g.size_max:
        raise SceneError("grains.size_min", g.size_min, f"<= grains.size_max ({g.size_max:g})")
    if scene.packing.loose_spacing < (g.size_max if g.size_sigma > 0 else 1.0):
        raise SceneError("packing.loose_spacing", scene.packing.loose_spacing, f">= grains.size_max ({g.size_max:g})")
    if scene.dim == 3 and g.inertia != "sphere":
        raise SceneError("grains.inertia", g.inertia, "'sphere' in 3D ('disk' is a 2D option)")
    c, m = scene.contact, scene.material
    if c.law == "linear" and m.damping_rule != "fixed":
        raise SceneError("material.damping_rule", m.damping_rule, "'fixed' with contact.law = 'linear' (the rule scales the Hertz damping with E)")
    if c.law == "linear" and c.damping_law != "eq16":
        raise SceneError("contact.damping_law", c.damping_law, "'eq16' with contact.law = 'linear' (linear_damping is its dashpot)")
    if c.tangential_damping > 0.0 and c.tangential != "history":
        raise SceneError("contact.tangential_damping", c.tangential_damping, f"0 with contact.tangential = {c.tangential!r} (a dashpot of the 'history' shear spring; 'viscous' has viscous_friction)")
    # minimum image: a grain must not touch two images of one neighbour (nor its own image) across a periodic axis
    # (the contacts are those of the nearest image; the neighbour search lists each pair once, also in boxes of
    # fewer than three cells)
    reach = 2.0 * (g.size_max if g.size_sigma > 0 else 1.0)
    for key, L in [("box.length", scene.box.length)] + ([("box.width", scene.box.width)] if scene.dim == 3 else []):
        if L < reach:
            raise SceneError(key, L, f">= {reach:g} [d]: twice the largest contact distance (grains.size_max); "
                                     f"in a shorter periodic box a grain touches two periodic images of one "
                                     f"neighbour (or its own image), and the nearest-image contact sees only one")
    import numpy as np

    from .contact import stable_dt  # local import: scene must not need warp

    with np.errstate(all="ignore"):  # numpy's overflow warnings: the refusals below say it in one line
        try:
            problem = numeric_range_problem(scene)
        except (ZeroDivisionError, OverflowError, ValueError):
            problem = (*_most_extreme(scene), "a value with which the grain masses and contact force are numbers "
                                              "float64 arithmetic can hold")
        if problem is not None:
            raise SceneError(*problem)
        try:
            dt_max = stable_dt(scene)
        except (ZeroDivisionError, OverflowError, ValueError):
            dt_max = math.nan
    if not (math.isfinite(dt_max) and dt_max > 0.0):  # extreme sizes or moduli: masses and stiffnesses out of range
        key, val = _most_extreme(scene)
        raise SceneError(key, val, "a value with which the grain masses, moments of inertia and contact stiffness "
                                   "(from grains.diameter, grains.density, the material and contact keys) are "
                                   "numbers float64 arithmetic can hold: the stability bound of the time step "
                                   "cannot be computed")
    if scene.dt > dt_max:
        key = "time.dt" if scene.time.dt is not None else "time.dt_factor"
        val = scene.time.dt if scene.time.dt is not None else scene.time.dt_factor
        raise SceneError(key, val, f"time step {scene.dt:.3g} s exceeds the stability bound {dt_max:.3g} s of the contact stiffness (contact.stable_dt: time.dt_factor <= {dt_max / (scene.dt / scene.time.dt_factor) if scene.time.dt is None else dt_max / (g.diameter * math.sqrt(g.density / m.youngs_modulus)):.4g})")


def _most_extreme(scene: Scene, weights: dict | None = None, *, signed: bool = False) -> tuple[str, Any]:
    """The key (and value) furthest, in decades, from the paper's value (the schema's default; 1 N s/m for
    ``contact.linear_damping``, whose default is 0): the one to name when a combination of keys leaves a range.
    ``weights`` {key: w}: the candidates, each key's decades times w (default: the mass and stiffness keys, w = 1);
    ``signed``: only the direction that makes the quantity at fault small counts, w > 0 for a key whose growth
    raises it (e.g. the time step), so a key on the other side of its reference scores below zero."""
    weights = weights or dict.fromkeys(("grains.diameter", "grains.density", "material.youngs_modulus",
                                        "material.damping", "contact.linear_stiffness", "contact.linear_damping"),
                                       1.0)

    def value(key):
        sec, name = key.split(".")
        return getattr(getattr(scene, sec), name)

    def score(key):
        sec, name = key.split(".")
        ref = 1.0 if key == "contact.linear_damping" else SCHEMA[sec][name].default
        v = abs(value(key))
        if not 0 < v < math.inf:
            return 0.0
        x = weights[key] * math.log10(v / ref)
        return -x if signed else abs(x)

    key = max(weights, key=score)
    return key, value(key)


SCENES_DIR = Path(__file__).resolve().parent / "scenes"


def packaged_scenes() -> list[str]:
    """Names of the scenes shipped in ``warpgran/scenes`` (``load("paper_fig2")`` reads one)."""
    return sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def resolve(path: str | Path) -> Path:
    """A scene path: the file if it exists, else a packaged scene of that name (``paper_fig2`` or
    ``paper_fig2.toml`` -> ``warpgran/scenes/paper_fig2.toml``); SceneError naming the packaged ones if neither."""
    from .paths import packaged_file

    p = packaged_file(path, SCENES_DIR)
    if p is not None:
        return p
    raise SceneError("<file>", str(path), "a readable scene file or a packaged scene name (one of "
                     + ", ".join(packaged_scenes()) + ")")


def load(path: str | Path) -> Scene:
    """Read and validate a scene TOML file, or a packaged scene by name (:func:`resolve`)."""
    path = resolve(path)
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
            default = "all" if spec.items is not None and list(spec.default) == list(spec.items) else repr(spec.default)
            lines.append(f"| `{k}` | `{default}` | {spec.unit} | {spec.allowed()} | {spec.doc} |")
        lines.append("")
    return "\n".join(lines + NOTES)


NOTES = [
    "## Notes",
    "",
    "**Damping.** `contact.damping_law` picks the normal dashpot eta_n of F_n = F_ne + eta_n dxi/dt (clamped >= 0, "
    "as LAMMPS's `limit_damping`); formulas and derivations in `warpgran/contact.py`. From LAMMPS `pair_style "
    "granular` with `hertz/material E eta_n0 nu`: `damping viscoelastic` is `damping_law = \"viscoelastic\"` with "
    "`viscoelastic_damping = eta_n0` [1/(m s)]; `damping tsuji` with restitution e is `damping_law = \"tsuji\"`, "
    "`restitution = e` (alpha(e) as LAMMPS's code, including its sqrt(2)); `tangential ... x_gamma,t` is "
    "`tangential_damping = x_gamma,t` (history model). `material.damping_rule = \"restitution\"` scales the paper's "
    "gamma by (E / damping_reference_modulus)^(1/10), which keeps the restitution e(v) of the reference grains at "
    "every speed when E is softened; `\"fixed\"` keeps gamma (a softened grain then dissipates more: e = 0.53 "
    "against 0.66 at 1 m/s for E = 1e8 Pa). Each law is checked against its collision ODE: `warpgran verify --only "
    "damping`.",
    "",
    "**Presets.** `scene.preset = \"paper\" | \"balanced\" | \"fast\"` sets youngs_modulus, damping_rule, "
    "dt_factor and precision from `warpgran/scenes/presets/NAME.toml` (keys in the scene win); each file's header "
    "states its cost and its measured error (from the trade study, `docs/results/speed_accuracy.md`: so far its "
    "parts alone, the presets as a whole are variants `preset_fast` and `preset_balanced` still to run).",
    "",
    "**Refused before a run.** A time step above `contact.stable_dt` (the message gives the largest "
    "`time.dt_factor`); numbers the precision cannot carry: grain masses or the contact force at the overlap cap "
    "outside 1e-30..1e30 (float32 forces) or 1e-290..1e290 (float64), and, under gravity, a step that moves a grain "
    "at sqrt(g d) by less than the resolution of positions (e.g. `youngs_modulus = 1e300`). **Stopped during a run**, "
    "naming the grains: overlaps above `safety.max_overlap`, non-finite positions, neighbour overflow, and grains "
    "that leave the box (above `safety.max_height`, or below the glued base).",
    "",
]


# ----------------------------------------------------------------------------- the slope schedule


def _gravity_key(gravity, key: str):
    """A [gravity] key of a Scene's section, or of a (partial) dict such as a scene's JSON, with the SCHEMA default."""
    if isinstance(gravity, dict):
        return gravity.get(key, SCHEMA["gravity"][key].default)
    return getattr(gravity, key)


def slope_at(gravity, t: float) -> float:
    """Slope theta(t) [deg] at time t [s] of a gravity schedule (``Scene.gravity`` or the [gravity] dict of a
    scene's JSON; missing keys take their defaults): ``constant`` theta; ``step`` theta before t_switch,
    theta_end from it; ``ramp`` from theta at t_switch towards theta_end at ramp_rate [deg/s], then theta_end."""
    theta, end = float(_gravity_key(gravity, "theta")), float(_gravity_key(gravity, "theta_end"))
    kind, ts = _gravity_key(gravity, "schedule"), float(_gravity_key(gravity, "t_switch"))
    if kind == "constant":
        return theta
    if kind == "step":
        return theta if t < ts else end
    sign = 1.0 if end >= theta else -1.0
    th = theta + sign * float(_gravity_key(gravity, "ramp_rate")) * max(0.0, t - ts)
    return min(th, end) if sign > 0 else max(th, end)


def slope_phases(gravity, t_end: float) -> list:
    """Constant-slope phases (t0, t1, theta) [s, s, deg] of a gravity schedule up to t_end [s], the slopes from
    :func:`slope_at`: ``constant`` one phase; ``step`` [0, t_switch) and [t_switch, t_end] (one phase when
    t_switch is outside (0, t_end)); ``ramp`` is not piecewise constant: one phase at its initial slope."""
    t_end = float(t_end)
    if _gravity_key(gravity, "schedule") == "step":
        ts = float(_gravity_key(gravity, "t_switch"))
        if 0.0 < ts < t_end:
            return [(0.0, ts, slope_at(gravity, 0.0)), (ts, t_end, slope_at(gravity, ts))]
        return [(0.0, t_end, slope_at(gravity, 0.0))]
    return [(0.0, t_end, slope_at(gravity, 0.0))]
