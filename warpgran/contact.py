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
"""

from __future__ import annotations

import math

import numpy as np


def hertz_normal_coefficient(youngs_modulus: float, poisson_ratio: float) -> float:
    """k of F_n = k sqrt(R xi) xi [Pa], Eq. 16: sqrt(2) E / (3 (1 - nu^2))."""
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
    if scene.contact.tangential == "history" and scene.material.friction > 0.0:
        rot = float(m_min) * r_min**2 / float(i_min) if scene.contact.rotation else 0.0
        omega_t = math.sqrt(k_tan * (1.0 + rot) / m_eff)
        bound = min(bound, 2.0 / omega_t)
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
