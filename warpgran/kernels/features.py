"""What the kernels are specialised for (``Features``), their Warp types, the Warp module of a feature set, and
the status codes the kernels write. Imports no other part of ``warpgran.kernels``."""

import dataclasses
import functools
from dataclasses import dataclass
from types import SimpleNamespace

import warp as wp

# overlap-check and error codes written to the ``status`` array
STATUS_OK = 0
STATUS_NAN = 1
STATUS_OVERLAP = 2
STATUS_NEIGHBOR_OVERFLOW = 3


@dataclass(frozen=True)
class Features:
    """What the kernels model. Everything here is a compile-time constant."""

    dim: int = 2
    precision: str = "float32"  # "float32" | "float64" | "mixed" (float32, compensated positions, float64 velocities)
    law: str = "hertz_mindlin"  # or "linear"
    tangential: str = "history"  # "history" | "viscous" | "none"
    rotation: bool = True
    fixed: bool = True  # some grains are glued (infinite mass)
    # several independent scenes in one model (warpgran.batch): gravity per grain (each scene its own slope) and
    # grid points offset in y by scene (neighbour search never pairs grains of different scenes)
    batched: bool = False
    wall: str = "grain"  # glued grains' material in contacts with mobile ones: "grain" or "rigid" (contact.py)
    damping: str = "eq16"  # normal dashpot law: "eq16" | "viscoelastic" | "tsuji" (contact.py)
    tangential_damping: bool = False  # dashpot on the history shear spring (eta_t = c_t eta_n)
    # contact coefficients (k_n, k_t, c_n, mu, c_t) per scene of a batch (warpgran.batch: scenes of other friction,
    # damping or tangential stiffness at one time step), read through the grain's scene index; off: one set
    scene_material: bool = False

    @classmethod
    def from_scene(cls, scene) -> "Features":
        c = scene.contact
        tangential = c.tangential if scene.material.friction > 0.0 else "none"
        return cls(
            dim=scene.dim,
            precision=scene.scene.precision,
            law=c.law,
            tangential=tangential,
            rotation=bool(c.rotation) and tangential != "none",
            fixed=bool(scene.base.enabled),
            wall=scene.base.wall,
            damping=c.damping_law if c.law == "hertz_mindlin" else "eq16",
            tangential_damping=tangential == "history" and c.tangential_damping > 0.0,
        )


def types_for(features: Features):
    """(scalar, vector, angular, history) Warp types for the features."""
    F = wp.float64 if features.precision == "float64" else wp.float32
    vec = wp.types.vector(length=features.dim, dtype=F)
    vec3 = wp.types.vector(length=3, dtype=F)
    ang = F if features.dim == 2 else vec3  # angular velocity / torque: scalar about z in 2D
    hist = F if features.dim == 2 else vec3  # shear displacement: along the tangent in 2D
    return F, vec, vec3, ang, hist


def module_name(prefix: str, features: Features) -> str:
    """The name of the Warp module of ``prefix`` for this feature set (``feature_module``)."""
    return prefix + "." + "_".join(str(v) for v in dataclasses.astuple(features))


def feature_module(prefix: str, features: Features):
    """(kernel, func) decorators that register into a Warp module of its own for this feature set: a process that
    uses several feature sets (tests, studies) then compiles each once, where one shared module would recompile
    all earlier sets at every new one. No adjoint code (nothing here is differentiated); lean launches."""
    module = module_name(prefix, features)
    wp.set_module_options({"enable_backward": False, "default_grid_stride": False}, module=module)
    return functools.partial(wp.kernel, module=module), functools.partial(wp.func, module=module)


def keyed_as_build(decorator):
    """``decorator`` (a kernel or func decorator of ``feature_module``) registering each definition under the Warp
    key it has when written directly in a part's ``build`` (``build__locals__<name>``), whichever of the part's
    builders defines it. Warp keys a kernel or func by its ``__qualname__`` and names the generated code and hashes
    the module by that key: the parts are split into builders by concern, and this keeps the generated code, the
    module hashes and the cached binaries of one ``build`` per part. Names must be unique within a Warp module."""

    def apply(f):
        return decorator(f, name=f"build__locals__{f.__name__}")

    return apply


def base_namespace(features: Features) -> SimpleNamespace:
    """The namespace that ``build_kernels`` fills: the feature set's Warp types, its compile-time switches and the
    (kernel, func) decorators of its Warp module (one module per feature set, shared by every part; each
    definition keyed as if written in its part's ``build``: ``keyed_as_build``)."""
    F, vec, vec3, ang, hist = types_for(features)
    DIM = features.dim
    # velocities (and their arrays) are float64 in "mixed" too: a float32 velocity of 9 m/s moves in steps of
    # 9.5e-7 m/s, and the half kick g sin(17 deg) dt/2 of the paper's dt (6.3e-6 m/s) rounds to a whole number
    # of them, a bias of up to ~7 % on the acceleration of a grain (verify.free_flight,
    # tests/test_verification.py); forces stay float32
    V = wp.float64 if features.precision in ("float64", "mixed") else F
    vel = wp.types.vector(length=DIM, dtype=V)
    kernel, func = (keyed_as_build(d) for d in feature_module("warpgran.kernels", features))
    return SimpleNamespace(
        features=features, F=F, vec=vec, vel=vel, V=V, vec3=vec3, ang=ang, hist=hist, kernel=kernel, func=func,
        module=module_name("warpgran.kernels", features),
        DIM=DIM,
        HERTZ=features.law == "hertz_mindlin",
        TANGENTIAL=features.tangential,
        ROTATION=features.rotation,
        FIXED=features.fixed,
        BATCHED=features.batched,
        DAMPING=features.damping,
        TDAMP=features.tangential_damping,
        # "mixed": positions are carried as float32 pairs hi + lo (compensated summation), so that a
        # position of 10 m keeps ~1e-12 m resolution and float32 overlaps of 1e-4 d stay exact
        COMP=features.precision == "mixed",
        RIGID=features.wall == "rigid",
    )
