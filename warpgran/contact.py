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

Damping (``material.damping_rule``, ``contact.damping_law``, ``contact.tangential_damping``). The normal force
is F_n = F_ne + eta_n(xi) dxi/dt with F_ne = k_n sqrt(R xi) xi (Hertz) or k_n xi (linear), clamped >= 0 (no
attraction: LAMMPS's ``limit_damping``), where

* ``"eq16"`` (default): eta_n = gamma_SI sqrt(R xi), the paper's dashpot. ``damping_rule = "fixed"`` (default):
  gamma_SI = gamma d sqrt(rho E), the reading above. ``"restitution"``: gamma_SI = gamma d sqrt(rho E) (E/E_ref)^(1/10)
  with E_ref = ``material.damping_reference_modulus`` (quartz, 1.31e10 Pa), which keeps the restitution e(v) of
  grains of modulus E_ref at every impact speed when E is softened (``restitution_rule_factor``).
* ``"viscoelastic"``: eta_n = eta_n0 a m_eff (LAMMPS ``damping viscoelastic``, Brilliantov et al. 1996), a the
  contact radius sqrt(R* xi) = sqrt(R xi / 2), m_eff = m_i m_j / (m_i + m_j), eta_n0 [1/(m s)] =
  ``contact.viscoelastic_damping``.
* ``"tsuji"``: eta_n = alpha(e) sqrt(m_eff k_n), k_n = F_ne / xi (= 4/3 E* a for Hertz) and alpha of the target
  restitution e = ``contact.restitution`` (LAMMPS ``damping tsuji``; ``tsuji_alpha``).

The tangential dashpot (``contact.tangential_damping`` = x_t, history model only) adds -x_t eta_n v_t to the shear
spring's force before the Coulomb cap; when the cap acts, the spring is reset so that spring + dashpot equal the
capped force (LAMMPS ``linear_history``/``mindlin`` with x_gamma,t; Luding 2008 Eq. 20).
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
def restitution_rule_factor(youngs_modulus: float, reference_modulus: float) -> float:
    """gamma(E) / gamma(E_ref) of ``damping_rule = "restitution"``: (E / E_ref)^(1/10) [-].

    The head-on collision of Eq. 16, m xi'' = -k sqrt(R) xi^(3/2) - c sqrt(R) xi^(1/2) xi' (k = k_n,
    c = gamma_SI, m = m_eff), xi(0) = 0, xi'(0) = v, is made dimensionless by xi = v T y, t = T tau with
    T = (m / (k sqrt(R) v^(1/2)))^(2/5): y'' = -y^(3/2) - b y^(1/2) y', y(0) = 0, y'(0) = 1, with the single group
    b = c R^(1/5) m^(-2/5) k^(-3/5) v^(1/5). The restitution e = -y'(end) is a function of b alone. At fixed
    grains (R, m, nu) and speed, b is unchanged when c scales as k^(3/5), i.e. as E^(3/5); with
    c = gamma d sqrt(rho E) that is gamma ~ E^(3/5 - 1/2) = E^(1/10), at every speed at once.
    (tests/test_damping.py checks it on the ODE and finds the exponent numerically.)"""
    return (youngs_modulus / reference_modulus) ** 0.1


def damping_si(scene) -> float:
    """gamma_SI of Eq. 16 [Pa s]: ``material.damping`` d sqrt(rho E), times restitution_rule_factor under the
    ``"restitution"`` rule."""
    g, m = scene.grains, scene.material
    gamma = m.damping
    if m.damping_rule == "restitution":
        gamma *= restitution_rule_factor(m.youngs_modulus, m.damping_reference_modulus)
    return float(gamma * g.diameter * math.sqrt(g.density * m.youngs_modulus))


def tsuji_alpha(restitution: float) -> float:
    """alpha(e) of Tsuji's dashpot eta_n = alpha sqrt(m_eff k_n) [-]: Marshall (2009) Eq. 53's polynomial
    1.2728 - 4.2783 e + 11.087 e^2 - 22.348 e^3 + 27.467 e^4 - 18.022 e^5 + 4.8218 e^6 (the LAMMPS pair_granular
    documentation), times sqrt(2) as LAMMPS's code applies it (gran_sub_mod_damping.cpp: "effective mass
    convention as in Tsuji 1992"). With the sqrt(2), an unclamped Hertz dashpot rebounds at e to 0.5 %; with the
    no-attraction clamp of this engine the rebound is faster at small e (tests/test_damping.py)."""
    e = restitution
    poly = 1.2728 - 4.2783 * e + 11.087 * e**2 - 22.348 * e**3 + 27.467 * e**4 - 18.022 * e**5 + 4.8218 * e**6
    return math.sqrt(2.0) * poly


def normal_damping_coefficient(scene) -> float:
    """c_n the kernels take for the scene's ``contact.damping_law``: eq16: gamma_SI [Pa s] (``damping_si``);
    viscoelastic: eta_n0 / sqrt(2) [1/(m s)] (LAMMPS's contact radius sqrt(R* xi) is sqrt(R xi) / sqrt(2));
    tsuji: alpha(e) [-]; linear law: ``contact.linear_damping`` [N s/m]."""
    c = scene.contact
    if c.law == "linear":
        return float(c.linear_damping)
    if c.damping_law == "viscoelastic":
        return float(c.viscoelastic_damping) / math.sqrt(2.0)
    if c.damping_law == "tsuji":
        return tsuji_alpha(c.restitution)
    return damping_si(scene)


def normal_dashpot(law: str, *, a: float, kn: float, cn: float, m_eff: float) -> float:
    """eta_n [N s/m] of F_n = F_ne + eta_n dxi/dt at a contact with a = sqrt(R xi) [m] (1 for the linear law),
    k_n and c_n as ``contact_coefficients`` gives them, m_eff [kg]; the same formula as the kernels'."""
    if law == "viscoelastic":
        return cn * a * m_eff
    if law == "tsuji":
        return cn * math.sqrt(m_eff * kn * a)
    return cn * a


def tangential_coefficient(scene) -> float:
    """c_t the kernels take: tangential "viscous": ``contact.viscous_friction`` [N s/m] (0: critical damping);
    "history": the tangential dashpot ratio x_t = ``contact.tangential_damping`` [-] (eta_t = x_t eta_n)."""
    c = scene.contact
    return float(c.tangential_damping if c.tangential == "history" else c.viscous_friction)


def contact_coefficients(scene) -> tuple[float, float, float, float]:
    """(k_n, k_t, c_n, mu) as the kernels use them.

    hertz_mindlin: k_n, k_t in Pa (multiplied by sqrt(R xi) in the kernel), c_n per ``normal_damping_coefficient``.
    linear: k_n, k_t in N/m, c_n in N s/m.
    """
    c, m = scene.contact, scene.material
    mu = m.friction if c.tangential != "none" else 0.0
    if c.law == "hertz_mindlin":
        kn = hertz_normal_coefficient(m.youngs_modulus, m.poisson_ratio)
        kt = mindlin_tangential_coefficient(m.youngs_modulus, m.poisson_ratio, convention=c.tangential_stiffness)
        return kn, kt, normal_damping_coefficient(scene), mu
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
        k_norm, k_tan = 1.5 * kn * a, kt * a
        c_norm = normal_dashpot(scene.contact.damping_law, a=a, kn=kn, cn=cn, m_eff=m_eff)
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
        m_t = m_eff / (1.0 + rot)
        omega_t = math.sqrt(k_tan / m_t)
        zeta_t = scene.contact.tangential_damping * c_norm / (2.0 * math.sqrt(k_tan * m_t))
        bound = min(bound, 2.0 * (math.sqrt(1.0 + zeta_t**2) - zeta_t) / omega_t)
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


def damped_hertz_restitution(*, m_eff: float, r_eff: float, e_eff: float, gamma: float, v: float) -> float:
    """Normal restitution of the paper's damped Hertz contact, from its ODE (scipy ``solve_ivp``, rtol 1e-10).

    The equation of the overlap xi(t) of a head-on impact at relative speed v [m/s], written from Johnson's
    (1985) Hertz law and the damping term of Eq. 16 (independently of the kernels and of
    ``hertz_normal_coefficient``): m_eff xi'' = -F, F = (4/3) E* sqrt(R*) xi^1.5 + gamma sqrt(2 R* xi) xi'
    (R = 2 R* is Eq. 16's harmonic-mean radius), xi(0) = 0, xi'(0) = v. The contact ends when F falls to
    zero (the clamp F >= 0 of contact.py; afterwards the grains separate freely), and e = -xi'(end) / v.
    m_eff [kg], r_eff = R* [m], e_eff = E* [Pa], gamma [Pa s] (``Scene.damping_si``).
    """
    from scipy.integrate import solve_ivp

    k = 4.0 / 3.0 * e_eff * math.sqrt(r_eff)
    c = gamma * math.sqrt(2.0 * r_eff)
    xi_max = (15.0 * m_eff * v**2 / (16.0 * e_eff * math.sqrt(r_eff))) ** 0.4  # undamped maximum: the scales
    t_s = xi_max / v

    def rhs(t, y):  # y = (xi / xi_max, xi' / v), t in units of t_s
        xi, dxi = max(y[0], 0.0) * xi_max, y[1] * v
        f = math.sqrt(xi) * (k * xi + c * dxi)
        return [y[1], -f / m_eff * t_s / v]

    def force_zero(t, y):
        return k * y[0] * xi_max + c * y[1] * v if t > 0.0 else 1.0

    force_zero.terminal, force_zero.direction = True, -1
    sol = solve_ivp(rhs, (0.0, 100.0), [0.0, 1.0], events=force_zero, rtol=1e-10, atol=1e-13, method="DOP853")
    if not sol.t_events[0].size:
        raise RuntimeError(f"damped Hertz impact at {v} m/s: the contact did not end")
    return float(-sol.y_events[0][0][1])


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


def collision_restitution(law: str, *, m_eff: float, r_ij: float, kn: float, cn: float, v: float,
                          hertz: bool = True, clamp: bool = True) -> float:
    """Normal restitution of a head-on two-grain collision at approach speed v [m/s], from the ODE
    m_eff xi'' = -max(0, F_ne(xi) + eta_n(xi) xi'), xi(0) = 0, xi'(0) = v, integrated (scipy solve_ivp, rtol 1e-10)
    to the separation (F_n = 0 while xi' < 0: clamped, the grains fly apart at that speed); e = -xi'(end) / v.

    law: ``contact.damping_law``; r_ij the harmonic-mean radius R of Eq. 16 [m] (the grains' R = 2 r_i r_j/(r_i+r_j));
    kn, cn as ``contact_coefficients``; hertz False: the linear law (F_ne = k_n xi, eta_n = c_n). Independent of the
    kernels: the reference the engine's collisions are checked against. ``clamp=False``: the force may pull (LAMMPS
    without ``limit_damping``) and the contact ends when xi returns to 0."""
    from scipy.integrate import solve_ivp

    def force(xi, u):
        a = math.sqrt(r_ij * max(xi, 0.0)) if hertz else 1.0
        fe = kn * a * max(xi, 0.0)
        return fe + normal_dashpot(law if hertz else "eq16", a=a, kn=kn, cn=cn, m_eff=m_eff) * u

    def rhs(t, y):
        f = force(y[0], y[1])
        return [y[1], -(max(f, 0.0) if clamp else f) / m_eff]

    def separated(t, y):  # the clamped force vanishes on the way out (xi' < 0), or xi returns to 0
        if not clamp:
            return y[0]
        return force(y[0], y[1]) if y[0] > 0.0 else -1.0

    separated.terminal, separated.direction = True, -1
    # the elastic contact duration sets the time scale (Hertz: 2.94 xi_max / v; linear: pi sqrt(m/k))
    if hertz:
        t_c = 2.94 * (15.0 * m_eff * v**2 / (16.0 * kn * math.sqrt(r_ij))) ** 0.4 / v
    else:
        t_c = math.pi * math.sqrt(m_eff / kn)
    y0 = [v * 1e-6 * t_c, v]  # a hair into the contact (xi = 0 is a zero of the event function)
    sol = solve_ivp(rhs, (0.0, 50.0 * t_c), y0, events=separated, rtol=1e-10, atol=1e-14 * v * t_c,
                    method="LSODA", first_step=1e-4 * t_c)
    if not sol.t_events[0].size:
        raise RuntimeError(f"collision ODE did not separate within 50 contact times (law {law}, v = {v:g} m/s)")
    return float(-sol.y_events[0][0][1] / v)
