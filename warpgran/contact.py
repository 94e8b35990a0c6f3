"""Contact laws: constants and closed forms, in plain Python (no Warp).

The force laws themselves run inside the kernels (``warpgran.kernels``); this
module holds the coefficients they use, each written once beside the equation
it comes from, and the analytic results the verification compares against.

Eq. 16 of Parez, Aharonov & Toussaint (PRE 93, 042902, 2016), read as

    F_n = sqrt(2) E / (3 (1 - nu^2)) * sqrt(R xi) * xi  +  gamma * sqrt(R xi) * dxi/dt
    F_t = min( 2 sqrt(2) E / ((2 - nu)(1 + nu)) * sqrt(R xi) * s ,  mu_gg F_n )

with R = 2 r_i r_j / (r_i + r_j) the harmonic mean of the radii, xi the overlap
and s the shear displacement accumulated since the contact formed.

* Normal force. With R* = r_i r_j / (r_i + r_j) = R / 2 and, for equal
  materials, E* = E / (2 (1 - nu^2)), Hertz's law (4/3) E* sqrt(R*) xi^1.5 is
  exactly sqrt(2) E / (3 (1 - nu^2)) sqrt(R xi) xi: the paper's form is Hertz.
* Damping sign. The printed "- gamma sqrt(R xi) xi_dot" opposes the approach
  only if xi_dot there is the normal relative velocity (rate of change of the
  centre distance, = -dxi/dt). We write the physically meant form, a dashpot
  +gamma sqrt(R xi) dxi/dt that resists both approach and separation
  (Kuwabara-Kono type: the restitution coefficient depends on impact speed and
  tends to 1 as the speed goes to 0), and clamp F_n >= 0 (no attraction).
* Damping units. gamma = 0.8 is dimensionless in the paper; read in units of
  d, rho and E (the same units as its time step 0.1 d sqrt(rho/E)) it is
  gamma_SI = 0.8 d sqrt(rho E) [Pa s] (``Scene.damping_si``).
* Tangential stiffness. Textbook Mindlin is k_t = 8 G* sqrt(R* xi) with
  G* = G / (2 (2 - nu)), G = E / (2 (1 + nu)), i.e.
  k_t = sqrt(2) E / ((2 - nu)(1 + nu)) sqrt(R xi). The paper prints twice that
  (2 sqrt(2) instead of sqrt(2)). ``contact.tangential_stiffness = "paper"``
  (default) uses the printed factor, ``"mindlin"`` the textbook one.
* Walls (``base.wall``). Glued grains are of the grains' material by default (``"grain"``): a grain on
  a glued grain has the E* above. ``"rigid"`` makes them infinitely stiff: the contact compliance
  1/E* = (1 - nu1^2)/E1 + (1 - nu2^2)/E2 keeps only the mobile grain's term, E* = E / (1 - nu^2), twice
  the grain-grain value, and likewise G* = G / (2 - nu) (Mindlin, 1/G* = (2 - nu1)/G1 + (2 - nu2)/G2):
  the kernels multiply k_n and k_t by ``RIGID_WALL_FACTOR`` = 2 in contacts with a glued grain. The
  geometry (R of the glued grain's own radius) and the damping gamma are unchanged.
"""

from __future__ import annotations

import math

import numpy as np


RIGID_WALL_FACTOR = 2.0  # E*(grain, rigid) / E*(grain, grain), = G*(grain, rigid) / G*(grain, grain), for any nu


def effective_modulus(e1: float, nu1: float, e2: float | None = None, nu2: float | None = None) -> float:
    """Hertz's contact modulus E* [Pa]: 1/E* = (1 - nu1^2)/E1 + (1 - nu2^2)/E2. Default: two grains of one
    material, E / (2 (1 - nu^2)) (Eq. 16's k_n = (2 sqrt(2)/3) E*: :func:`hertz_normal_coefficient`);
    ``e2 = math.inf``: a rigid body."""
    e2 = e1 if e2 is None else e2
    nu2 = nu1 if nu2 is None else nu2
    return 1.0 / ((1.0 - nu1**2) / e1 + (0.0 if math.isinf(e2) else (1.0 - nu2**2) / e2))


def effective_shear_modulus(e1: float, nu1: float, e2: float | None = None, nu2: float | None = None) -> float:
    """Mindlin's G* [Pa]: 1/G* = (2 - nu1)/G1 + (2 - nu2)/G2 with G = E / (2 (1 + nu)). Default: one material;
    ``e2 = math.inf``: rigid."""
    e2 = e1 if e2 is None else e2
    nu2 = nu1 if nu2 is None else nu2
    g1 = e1 / (2.0 * (1.0 + nu1))
    return 1.0 / ((2.0 - nu1) / g1 + (0.0 if math.isinf(e2) else (2.0 - nu2) * 2.0 * (1.0 + nu2) / e2))


def hertz_normal_coefficient(youngs_modulus: float, poisson_ratio: float) -> float:
    """k of F_n = k sqrt(R xi) xi [Pa], Eq. 16: sqrt(2) E / (3 (1 - nu^2)) (= (2 sqrt(2)/3) E*, written in the
    paper's form so that the kernels' coefficient keeps its bits)."""
    return math.sqrt(2.0) * youngs_modulus / (3.0 * (1.0 - poisson_ratio**2))


def mindlin_tangential_coefficient(youngs_modulus: float, poisson_ratio: float, *, convention: str = "paper") -> float:
    """k of k_t = k sqrt(R xi) [Pa]. "paper": Eq. 16 as printed, 2 sqrt(2) E/((2-nu)(1+nu)); "mindlin": half that."""
    factor = {"paper": 2.0 * math.sqrt(2.0), "mindlin": math.sqrt(2.0)}[convention]
    return factor * youngs_modulus / ((2.0 - poisson_ratio) * (1.0 + poisson_ratio))


def harmonic_mean_radius(r_i, r_j):
    """R_ij of Eq. 16: 2 r_i r_j / (r_i + r_j) [m]; a rigid wall is r_j -> inf (R = 2 r_i)."""
    if np.isinf(r_j):
        return 2.0 * r_i
    return 2.0 * r_i * r_j / (r_i + r_j)


def grain_mass(radius, density, *, dim: int, inertia: str = "sphere", thickness: float = 0.0):
    """Mass [kg] and moment of inertia [kg m^2] of grains of the given radii.

    "sphere" (default, also in 2D: balls confined to a plane): m = 4/3 pi r^3 rho, I = 2/5 m r^2.
    "disk" (2D only): a cylinder of length ``thickness`` (the mean diameter): m = pi r^2 t rho, I = m r^2 / 2.
    """
    r = np.asarray(radius, dtype=np.float64)
    if inertia == "sphere":
        m = 4.0 / 3.0 * math.pi * r**3 * density
        return m, 0.4 * m * r**2
    if dim != 2:
        raise ValueError("disk inertia is a 2D option")
    m = math.pi * r**2 * thickness * density
    return m, 0.5 * m * r**2


def kinetic_energy(mass, velocity, *, inertia=None, angular_velocity=None) -> float:
    """Translational + rotational kinetic energy [J]: sum m v^2 / 2 + sum I w^2 / 2 (float64), for grains of
    mass (N,) [kg] and velocity (N, dim) [m/s]; inertia (N,) [kg m^2] with angular_velocity (N,) in 2D (about
    z) or (N, 3) [rad/s], if given."""
    m = np.asarray(mass, dtype=np.float64)
    v = np.asarray(velocity, dtype=np.float64)
    ke = 0.5 * float(np.sum(m * np.sum(v * v, axis=1)))
    if inertia is not None and angular_velocity is not None:
        w = np.asarray(angular_velocity, dtype=np.float64)
        w2 = w * w if w.ndim == 1 else np.sum(w * w, axis=1)
        ke += 0.5 * float(np.sum(np.asarray(inertia, dtype=np.float64) * w2))
    return ke


def contact_coefficients(scene) -> tuple[float, float, float, float]:
    """(k_n, k_t, c_n, mu) as the kernels use them.

    hertz_mindlin: k_n, k_t in Pa (multiplied by sqrt(R xi) in the kernel), c_n = gamma_SI in Pa s.
    linear: k_n, k_t in N/m, c_n in N s/m.
    """
    c, m = scene.contact, scene.material
    mu = m.friction if c.tangential != "none" else 0.0
    if c.law == "hertz_mindlin":
        kn = hertz_normal_coefficient(m.youngs_modulus, m.poisson_ratio)
        kt = mindlin_tangential_coefficient(m.youngs_modulus, m.poisson_ratio, convention=c.tangential_stiffness)
        return kn, kt, scene.damping_si, mu
    return c.linear_stiffness, c.linear_stiffness * c.linear_tangential_ratio, c.linear_damping, mu


def stable_dt(scene) -> float:
    """Largest stable time step [s] for the stiffest contact the scene allows.

    The stiffest contact is between the two smallest grains at the overlap that
    stops a run (``safety.max_overlap`` r_min). Its normal stiffness is
    dF_n/dxi = 1.5 k_n sqrt(R xi) (Hertz) or k_n (linear), on the reduced mass
    m_min/2; the tangential spring acts on the smaller effective mass
    m_eff / (1 + m r^2 / I) when grains rotate. A damped oscillator of angular
    frequency omega and damping ratio zeta is stable under velocity Verlet for
    dt < 2 (sqrt(1 + zeta^2) - zeta) / omega; this returns that bound.
    """
    g = scene.grains
    d = g.diameter
    r_min = 0.5 * g.size_min * d
    m_min, i_min = grain_mass(r_min, g.density, dim=scene.dim, inertia=g.inertia, thickness=d)
    m_eff = 0.5 * float(m_min)
    kn, kt, cn, _ = contact_coefficients(scene)
    xi = scene.safety.max_overlap * r_min
    if scene.contact.law == "hertz_mindlin":
        a = math.sqrt(r_min * xi)  # R = r_min for two grains of radius r_min
        k_norm, k_tan, c_norm = 1.5 * kn * a, kt * a, cn * a
    else:
        k_norm, k_tan, c_norm = kn, kt, cn
    omega_n = math.sqrt(k_norm / m_eff)
    zeta = c_norm / (2.0 * math.sqrt(k_norm * m_eff))
    bound = 2.0 * (math.sqrt(1.0 + zeta**2) - zeta) / omega_n
    if scene.base.wall == "rigid":
        # the smallest grain on a rigid glued grain: RIGID_WALL_FACTOR k_n, R up to 2 r_min, the grain's own mass
        a_w = math.sqrt(2.0 * r_min * xi) if scene.contact.law == "hertz_mindlin" else 1.0
        k_w = RIGID_WALL_FACTOR * (1.5 * kn * a_w if scene.contact.law == "hertz_mindlin" else kn)
        c_w = cn * a_w
        zeta_w = c_w / (2.0 * math.sqrt(k_w * m_min))
        bound = min(bound, 2.0 * (math.sqrt(1.0 + zeta_w**2) - zeta_w) / math.sqrt(k_w / float(m_min)))
    if scene.contact.tangential == "history" and scene.material.friction > 0.0:
        rot = float(m_min) * r_min**2 / float(i_min) if scene.contact.rotation else 0.0
        omega_t = math.sqrt(k_tan * (1.0 + rot) / m_eff)
        bound = min(bound, 2.0 / omega_t)
        if scene.base.wall == "rigid":
            k_tw = RIGID_WALL_FACTOR * kt * (math.sqrt(2.0 * r_min * xi) if scene.contact.law == "hertz_mindlin" else 1.0)
            bound = min(bound, 2.0 / math.sqrt(k_tw * (1.0 + rot) / float(m_min)))
    return bound


# ---------------------------------------------------------------------------
# Analytic results used by the verification
# ---------------------------------------------------------------------------


def hertz_impact(*, m_eff: float, r_eff: float, e_eff: float, v: float) -> dict:
    """Elastic Hertz impact (Johnson 1985, Sec. 11.4): contact duration [s], max overlap [m], max force [N].

    m_eff = m1 m2/(m1+m2), r_eff = R* = r1 r2/(r1+r2), e_eff = E* = (((1-nu1^2)/E1 + (1-nu2^2)/E2))^-1,
    v the relative approach speed.
    """
    k = 4.0 / 3.0 * e_eff * math.sqrt(r_eff)
    xi_max = (15.0 * m_eff * v**2 / (16.0 * e_eff * math.sqrt(r_eff))) ** 0.4
    # duration = 2 * int_0^xi_max dxi / sqrt(v^2 - 4k/(5m) xi^2.5) = 2.9432 xi_max / v
    from scipy.special import beta as _beta

    duration = 2.0 * xi_max / v * 0.4 * _beta(0.4, 0.5)
    return {"duration": duration, "max_overlap": xi_max, "max_force": k * xi_max**1.5}


def linear_dashpot_restitution(*, k: float, c: float, m_eff: float) -> float:
    """Normal restitution of a linear spring-dashpot whose force is clamped at zero (no attraction).

    xi(t) = v/w e^{-b t} sin(w t), b = c/(2m), w = sqrt(k/m - b^2); the contact ends
    when k xi + c xi' = 0, at w t_c = pi - atan(2 b w / (w^2 - b^2)) (Schwager & Poeschel 2007),
    and e = -xi'(t_c)/v. Valid for b < w0 / sqrt(2) (else the force never vanishes before xi = 0).
    """
    b = c / (2.0 * m_eff)
    w0sq = k / m_eff
    w = math.sqrt(w0sq - b * b)
    phase = math.atan2(2.0 * b * w, w * w - b * b)
    tc = (math.pi - phase) / w
    return -math.exp(-b * tc) * (math.cos(w * tc) - b / w * math.sin(w * tc))


def linear_dashpot_damping(*, k: float, m_eff: float, restitution: float) -> float:
    """Dashpot c_n [N s/m] that gives the requested restitution (inverts linear_dashpot_restitution)."""
    from scipy.optimize import brentq

    if restitution >= 1.0:
        return 0.0
    cmax = math.sqrt(2.0 * k * m_eff) * 0.999  # b < w0/sqrt(2)
    return brentq(lambda c: linear_dashpot_restitution(k=k, c=c, m_eff=m_eff) - restitution, 0.0, cmax, xtol=1e-14)
