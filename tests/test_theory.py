"""Tests of warpgran.theory against Parez, Aharonov & Toussaint, PRE 93, 042902 (2016).

Every test is named after the physical or mathematical fact it checks.  Reference system:
the DEM chute of Figs. 4-5 (h = 96 d = 9.6 m, d = 0.1 m, s = 0.8, beta = 1.35,
theta_r = 14 deg), accelerating on theta = 17 deg and decelerating on theta = 0 deg.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.special import jv

from warpgran.theory import (
    FlowParams,
    b_star,
    deceleration,
    fit_exponential_t1,
    fit_t1,
    kappa,
    mode_weights,
    solve,
    solve_fd,
    steady_velocity,
    t1,
    t1_prefactor,
    table_one,
    time_constants,
    velocity_first_order,
)
from warpgran.theory import cli as theory_cli

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

CHUTE = FlowParams.from_degrees(h=9.6, d=0.1, theta=17.0, theta_r=14.0, beta=1.35, s=0.8)
FLAT = dataclasses.replace(CHUTE, theta=0.0)  # Figs. 4b/5b: deceleration on a flat plane


def bagnold(y):
    """Steady profile on the 17 deg chute: the initial condition for deceleration."""
    return steady_velocity(CHUTE, y)


@pytest.fixture(scope="module")
def accel():
    return solve(CHUTE, tol=1e-5)


@pytest.fixture(scope="module")
def decel():
    return solve(FLAT, bagnold, tol=1e-5)


# ---------------------------------------------------------------------------------------------
# Table I, eigenvalues, time constants
# ---------------------------------------------------------------------------------------------
def test_table_I_kappa_T_ratio_and_weights_to_the_printed_digits():
    tab = table_one(3)
    paper = [  # n: kappa, T_n/T1, b^a/b*, b^d/b*
        (1.87, 1.0, -1.30, 1.30),
        (4.99, 0.14, 0.30, -0.30),
        (8.12, 0.053, -0.14, 0.14),
    ]
    for i, (k, tr, ba, bd) in enumerate(paper):
        assert round(tab["kappa"][i], 2) == k
        assert round(tab["T_ratio"][i], 3 if i == 2 else 2) == tr
        assert round(tab["b_a"][i], 2) == ba
        assert round(tab["b_d"][i], 2) == bd
    # the full-precision values behind the table (documented in the module docstring)
    np.testing.assert_allclose(tab["kappa"], [1.8663508588739, 4.9878532314352, 8.1242653819397],
                               rtol=1e-12)
    np.testing.assert_allclose(tab["b_a"], [-1.3007853331536, 0.2996294281316, -0.1442544152313],
                               rtol=1e-9)
    np.testing.assert_allclose(tab["b_d"], -tab["b_a"], rtol=1e-9)


def test_kappa_are_zeros_of_J_minus_one_third_ie_no_slip_at_the_base_eq13():
    k = kappa(30)
    assert np.all(np.abs(jv(-1.0 / 3.0, k)) < 1e-14)
    assert np.all(np.diff(k) > 0)
    np.testing.assert_allclose(np.diff(k)[-5:], math.pi, rtol=2e-3)  # McMahon spacing
    # Eq. (13) literally: d/dy[sqrt(y) J_{2/3}(kappa (y/h)^{3/4})] = 0 at y = h (here h = 1).
    f = lambda x, kk: np.sqrt(x) * jv(2.0 / 3.0, kk * x ** 0.75)
    eps = 1e-5
    for kk in k[:5]:
        assert abs((f(1 + eps, kk) - f(1 - eps, kk)) / (2 * eps)) < 1e-8
    # The text copy says "extrema of sqrt(z) J_{2/3}(z)": those are 1.7717, 4.9542, 8.1037 and do
    # not reproduce Table I (1.87, 4.99, 8.12); the derivation (extrema of z^{2/3} J_{2/3}) does.
    g = lambda z: jv(-1.0 / 3.0, z) - jv(2.0 / 3.0, z) / (6.0 * z)  # d/dz[sqrt(z) J_{2/3}]/sqrt(z)
    from scipy.optimize import brentq
    z_text = brentq(g, 1.0, 2.5)
    assert round(z_text, 2) == 1.77 != round(k[0], 2)


def test_T1_prefactor_is_16_over_9_kappa1_squared_and_T1_scales_as_sqrt_s():
    # Eq. (13): T1 = 16 sqrt(s) h^1.5 / (9 kappa_1^2 beta d sqrt(g cos theta)).  The Conclusion's
    # "T1 = 0.5 s h^3/2 / (beta d sqrt(g cos theta))" is this prefactor rounded (0.5104 -> 0.5);
    # the square root on s is lost in the text copy: T1 ~ sqrt(s) (not s) by Eq. (13).
    assert t1_prefactor() == pytest.approx(0.5103767609, rel=1e-9)
    assert round(t1_prefactor(), 1) == 0.5
    p = CHUTE
    T1_direct = 16 / (9 * kappa(1)[0] ** 2) * math.sqrt(p.s) * p.h ** 1.5 / (
        p.beta * p.d * math.sqrt(p.g * math.cos(p.theta)))
    assert t1(p) == pytest.approx(T1_direct, rel=1e-13)
    assert t1(p) / t1(dataclasses.replace(p, s=0.4)) == pytest.approx(math.sqrt(2), rel=1e-13)
    # Eq. (10) inverted gives back kappa_n from T_n
    T = time_constants(p, 5)
    k10 = (4 / 3) * (p.s * p.h ** 3 / (T ** 2 * p.beta ** 2 * p.d ** 2 * p.g * math.cos(p.theta))
                     ) ** 0.25
    np.testing.assert_allclose(k10, kappa(5), rtol=1e-13)


def test_quoted_T1_of_33s_for_the_9p6m_chute_of_fig5():
    # Sec. IV.C: "T1 (=33 s for the system in the figure)": h = 9.6 m, d = 0.1 m, theta = 17 deg,
    # s = 0.8 (2D solid fraction, Fig. 2), beta = 1.35 (Fig. 3).  Computed: 32.838 s with
    # g = 9.81 and 32.855 s with the paper's g = 9.8 (+0.05%); 33 is the rounded value (-0.5%).
    T1 = t1(CHUTE)
    assert T1 == pytest.approx(32.83797, rel=1e-6)
    assert t1(dataclasses.replace(CHUTE, g=9.8)) == pytest.approx(32.85472, rel=1e-6)
    assert round(T1) == 33


@pytest.mark.parametrize("h, quoted, computed", [(0.1, 0.7, 0.7350189), (1.0, 23.0, 23.243338),
                                                 (10.0, 720.0, 735.01889)])
def test_quoted_landslide_T1_values_of_the_conclusion(h, quoted, computed):
    # Conclusion (iii): theta = 35 deg, d = 1 cm, s = 0.6, beta = 0.6.  Computed T1 (g = 9.81):
    # 0.735 s, 23.24 s, 735.0 s versus the quoted 0.7, 23, 720 s.  0.7 and 23 are roundings.
    # 720 s is 2.0% below the exact 735.0 s: the paper evaluated the Conclusion's rounded formula
    # 0.5 sqrt(s) h^1.5/(beta d sqrt(g cos theta)) = 720.07 s (g = 9.81; 720.44 s with g = 9.8),
    # i.e. the difference is the rounding of 16/(9 kappa_1^2) = 0.5104 to 0.5, not g or s.
    p = FlowParams.from_degrees(h=h, d=0.01, theta=35.0, theta_r=20.0, beta=0.6, s=0.6)
    T1 = t1(p)
    assert T1 == pytest.approx(computed, rel=1e-6)
    rounded_formula = 0.5 * math.sqrt(p.s) * h ** 1.5 / (p.beta * p.d * math.sqrt(p.g * math.cos(
        p.theta)))
    digits = 1 if quoted < 1 else 0
    if h == 10.0:
        assert abs(T1 / quoted - 1) == pytest.approx(0.0209, abs=5e-4)  # real 2% difference
        assert round(rounded_formula, -1) == quoted
    else:
        assert round(T1, digits) == quoted and round(rounded_formula, digits) == quoted


# ---------------------------------------------------------------------------------------------
# The series satisfies the equations and boundary conditions
# ---------------------------------------------------------------------------------------------
def test_shear_stress_eq5_is_the_mu_of_I_law_eq4(accel):
    p = CHUTE
    y = np.linspace(0.0, p.h, 41)
    t = 7.0
    gdot = accel.shear_rate(y, t)
    N = accel.normal_stress(y)
    np.testing.assert_allclose(N, p.s * p.rho * p.g * math.cos(p.theta) * y)
    with np.errstate(invalid="ignore", divide="ignore"):
        I = np.where(y > 0, gdot * p.d / np.sqrt(N / p.rho), 0.0)  # Eq. (2)
    mu_N = (math.tan(p.theta_r) + p.beta * I) * N  # Eq. (4)
    np.testing.assert_allclose(accel.shear_stress(y, t), mu_N, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(accel.inertial_number(y[1:], t), I[1:], rtol=1e-12)
    assert np.isfinite(accel.inertial_number(0.0, t))  # I is finite at the free surface


@pytest.mark.parametrize("branch", ["accelerating", "decelerating"])
def test_series_shear_rate_obeys_the_diffusion_equation_eq6(branch, accel, decel):
    sol, p, t0 = (accel, CHUTE, 3.0) if branch == "accelerating" else (decel, FLAT, 0.8)
    D = p.beta * p.d * math.sqrt(p.g * math.cos(p.theta) / p.s)  # derived prefactor of Eq. (6)
    y = np.linspace(0.5, 6.0, 23)  # above the lock front at t0 for the decelerating case
    dt, dy = 1e-3, 1e-3
    gd = lambda yy, tt: sol.shear_rate(yy, tt)
    dgdt = (gd(y, t0 + dt) - gd(y, t0 - dt)) / (2 * dt)
    u = lambda yy: np.sqrt(yy) * gd(yy, t0)
    d2u = (u(y + dy) - 2 * u(y) + u(y - dy)) / dy ** 2
    scale = np.abs(dgdt).max()
    np.testing.assert_allclose(dgdt, D * d2u, atol=2e-5 * scale)
    # the diffusion coefficient read off the series is beta d sqrt(g cos(theta)/s) (the text copy
    # prints "beta d 1 s g cos theta" with the square root lost); 1/sqrt(s) = 1.118 here
    c_fit = float(np.dot(d2u, dgdt) / np.dot(d2u, d2u))
    assert c_fit == pytest.approx(D, rel=1e-5)
    assert c_fit / (p.beta * p.d * math.sqrt(p.g * math.cos(p.theta))) == pytest.approx(
        1 / math.sqrt(p.s), rel=1e-5)


@pytest.mark.parametrize("branch", ["accelerating", "decelerating"])
def test_free_surface_is_stress_free_and_momentum_balance_eq1_holds(branch, accel, decel):
    sol, p, t0 = (accel, CHUTE, 5.0) if branch == "accelerating" else (decel, FLAT, 0.8)
    assert np.all(sol.shear_stress(0.0, np.array([0.0, 1.0, 5.0, 30.0])) == 0.0)  # Eq. (7a)
    # tau(y) = int_0^y s rho (g sin(theta) - dv/dt) dy', the integral of Eq. (1) from tau(0) = 0
    y = np.linspace(0.0, 6.0, 3001)  # above the lock front at t0 for the decelerating case
    dt = 1e-3
    dvdt = (sol.velocity(y, t0 + dt) - sol.velocity(y, t0 - dt)) / (2 * dt)
    f = p.s * p.rho * (p.g * math.sin(p.theta) - dvdt)
    tau_int = np.r_[0.0, np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(y))]
    tau = sol.shear_stress(y, t0)
    np.testing.assert_allclose(tau_int, tau, atol=2e-5 * np.abs(tau).max())


def test_base_is_no_slip_and_eq11b_alone_would_move_the_base_backwards(accel, decel):
    ts = np.array([0.0, 0.3, 3.0, 30.0, 300.0])
    assert np.all(np.abs(accel.velocity(CHUTE.h, ts)) < 1e-12 * accel.v_ref)  # Eq. (7b)
    assert np.all(np.abs(decel.velocity(FLAT.h, ts)) < 1e-12 * decel.v_ref)
    assert np.all(decel.velocity(FLAT.h, ts[1:]) == 0.0)  # locked from t = 0+
    # Eq. (11b) as printed gives v(h, t) = -g cos(theta)(tan(theta_r) - tan(theta)) t at the base;
    # the no-slip condition is only restored by the locking rule (see the FD tests below).
    np.testing.assert_allclose(decel.velocity_unlocked(FLAT.h, ts), -deceleration(FLAT) * ts,
                               atol=1e-12 * decel.v_ref)
    assert deceleration(FLAT) == pytest.approx(9.81 * math.tan(math.radians(14)), rel=1e-12)


def test_initial_profile_is_reproduced_at_t0(accel, decel):
    y = np.linspace(0.0, CHUTE.h, 97)
    assert np.abs(accel.velocity(y, 0.0)).max() <= 1e-5 * accel.v_ref  # from rest
    assert np.abs(decel.velocity(y, 0.0) - bagnold(y)).max() <= 1e-5 * decel.v_ref
    # a non-trivial profile, as a callable and as sampled data
    V = 5.0
    v0 = lambda yy: V * np.cos(0.5 * np.pi * yy / CHUTE.h) ** 2 * (1 + yy / CHUTE.h)
    sol = solve(CHUTE, v0, tol=1e-4)
    assert sol.tail_bound <= 1e-4 * sol.v_ref
    assert np.abs(sol.velocity(y, 0.0) - v0(y)).max() <= 1e-4 * sol.v_ref
    ys = np.linspace(0.0, CHUTE.h, 401)
    sol_s = solve(CHUTE, (ys, v0(ys)), tol=1e-4)
    # piecewise-linear interpolation error of the samples is ~ 1e-5 V
    assert np.abs(sol_s.velocity(y, 0.0) - v0(y)).max() <= 1e-4 * sol_s.v_ref + 2e-5 * V
    np.testing.assert_allclose(sol_s.b[:10], sol.b[:10], rtol=1e-3, atol=1e-6 * abs(sol.b[0]))


def test_accelerating_flow_reaches_the_bagnold_steady_state(accel):
    p = CHUTE
    y = np.linspace(0.0, p.h, 49)
    t = 20 * accel.T[0]
    vinf = (2 / 3) * b_star(p) * (p.h ** 1.5 - y ** 1.5)  # Eq. (11a), first term, Eq. (12)
    np.testing.assert_allclose(accel.velocity(y, t), vinf, atol=1e-7 * accel.v_ref)
    np.testing.assert_allclose(accel.shear_rate(y, t), b_star(p) * np.sqrt(y),
                               atol=1e-7 * b_star(p) * math.sqrt(p.h))
    # the steady friction coefficient is tan(theta) (Sec. IV.B: mu_inf = 0.31 = tan 17 deg)
    mu = accel.shear_stress(y[1:], t) / accel.normal_stress(y[1:])
    np.testing.assert_allclose(mu, math.tan(p.theta), rtol=1e-7)
    # Sec. IV.B quotes I_inf = 0.041 for this system: I_inf = beta^-1 (tan 17 - tan 14) = 0.0418
    assert accel.inertial_number(1.0, t) == pytest.approx(
        (math.tan(p.theta) - math.tan(p.theta_r)) / p.beta, rel=1e-7)
    assert round(accel.inertial_number(1.0, t), 2) == 0.04
    # Fig. 4a: surface speed ~ 22.7 m/s
    assert steady_velocity(p, 0.0) == pytest.approx(22.6975, rel=1e-4)


def test_orthogonality_relation_A6_and_its_closed_form_norm():
    k = kappa(6)
    G = np.array([[quad(lambda x: np.sqrt(x) * jv(2 / 3, a * x ** 0.75) * jv(2 / 3, b * x ** 0.75),
                        0, 1, epsabs=1e-14, epsrel=1e-12, limit=200)[0] for b in k] for a in k])
    diag = np.diag(G)
    off = G - np.diag(diag)
    assert np.abs(off).max() < 1e-10 * diag.min()
    np.testing.assert_allclose(diag, (2 / 3) * jv(2 / 3, k) ** 2, rtol=1e-10)


def test_weights_of_table_I_are_universal_and_match_closed_forms():
    k = kappa(8)
    closed_a = -8.0 / (3.0 * k ** 2 * jv(2 / 3, k))  # b^a_n/b*, module docstring
    np.testing.assert_allclose(-2 * jv(5 / 3, k) / (k * jv(2 / 3, k) ** 2), closed_a, rtol=1e-12)
    for p in (CHUTE, dataclasses.replace(CHUTE, h=0.37, d=0.003, beta=0.6, s=0.55,
                                         theta=math.radians(30))):
        np.testing.assert_allclose(mode_weights(p, None, 8) / b_star(p), closed_a, rtol=1e-12)
        # deceleration from the steady profile of the (accelerating) slope p
        flat = dataclasses.replace(p, theta=0.0)
        bd = mode_weights(flat, lambda yy, _p=p: steady_velocity(_p, yy), 8) / b_star(p)
        np.testing.assert_allclose(bd, -closed_a, rtol=1e-9)
    # direct evaluation of Eq. (14a) with the derivative of v0, by scipy.quad
    p, n = CHUTE, 2
    v0 = lambda yy: 3.0 * (1 - (yy / p.h) ** 2)  # dv0/dy = -6 y/h^2
    q = lambda yy: jv(2 / 3, k[n] * (yy / p.h) ** 0.75)
    num = quad(lambda yy: (np.sqrt(yy) * (-6 * yy / p.h ** 2) + b_star(p) * yy) * q(yy), 0, p.h,
               epsrel=1e-12)[0]
    den = math.sqrt(p.h) * quad(lambda yy: q(yy) ** 2 * np.sqrt(yy), 0, p.h, epsrel=1e-12)[0]
    assert mode_weights(p, v0, n + 1)[n] == pytest.approx(-num / den, rel=1e-9)


def test_velocity_mode_equals_the_derivative_form_printed_in_eq11(accel):
    # Eq. (11): (16/9) h^2 (b_n/kappa_n^2) d/dy[sqrt(y) J_{2/3}(kappa_n (y/h)^{3/4})], differentiated
    # numerically here, versus the closed form used by the code.
    p = CHUTE
    sol = solve(p, n_modes=3)
    y = np.linspace(0.2, p.h - 0.2, 17)
    t = 0.4
    eps = 1e-6
    v = sol.steady_velocity(y)
    for n in range(3):
        u = lambda yy: np.sqrt(yy) * jv(2 / 3, sol.kappa[n] * (yy / p.h) ** 0.75)
        dudy = (u(y + eps) - u(y - eps)) / (2 * eps)
        v = v + (16 / 9) * p.h ** 2 * sol.b[n] / sol.kappa[n] ** 2 * dudy * math.exp(-t / sol.T[n])
    np.testing.assert_allclose(sol.velocity(y, t), v, atol=1e-8 * sol.v_ref)


# ---------------------------------------------------------------------------------------------
# Convergence of the series
# ---------------------------------------------------------------------------------------------
def test_truncation_error_falls_with_modes_and_automatic_choice_meets_tolerance():
    p = CHUTE
    y = np.linspace(0.0, p.h, 193)
    T1 = t1(p)
    ts = np.array([0.0, 1e-3, 1e-2, 0.1]) * T1
    ref = solve(p, n_modes=1000)
    Vref = ref.velocity(y[None, :], ts[:, None])
    errs = []
    for n in (2, 4, 8, 16, 32, 64):
        V = solve(p, n_modes=n).velocity(y[None, :], ts[:, None])
        errs.append(np.abs(V - Vref).max() / ref.v_ref)
    assert np.all(np.diff(errs) < 0), errs
    assert errs[-1] < 0.2 * errs[0] ** 1.5
    for tol in (1e-2, 1e-3, 1e-4):
        sol = solve(p, tol=tol)
        V = sol.velocity(y[None, :], ts[:, None])
        assert np.abs(V - Vref).max() <= tol * sol.v_ref, (tol, sol.n_modes)
    # later start -> fewer terms (the tail is damped by exp(-t/T_n))
    n0 = solve(p, tol=1e-4).n_modes
    n1 = solve(p, tol=1e-4, t_min=0.01 * T1).n_modes
    n2 = solve(p, tol=1e-4, t_min=0.3 * T1).n_modes
    assert n0 > n1 > n2 >= 1
    sol = solve(p, tol=1e-4, t_min=0.01 * T1)
    V = sol.velocity(y[None, :], ts[2:, None])  # t >= t_min only
    assert np.abs(V - Vref[2:]).max() <= 1e-4 * sol.v_ref


# ---------------------------------------------------------------------------------------------
# Independent finite-volume solution of Eq. (1) + Eq. (5)
# ---------------------------------------------------------------------------------------------
def test_finite_volume_solution_matches_series_for_acceleration_from_rest(accel):
    # grid error of the FV scheme ~ dy^1.4 (y^1.5 singularity at the surface): measured
    # 3.0e-5 v_ref (200 cells), 1.1e-5 (400 cells) at t = 4 T1.  Tolerance 1e-4 v_ref.
    T1 = accel.T[0]
    ts = np.array([0.05, 0.3, 0.8, 1.6, 4.0]) * T1
    fd = solve_fd(CHUTE, None, t_eval=ts, n_cells=200)
    V = accel.velocity(fd.y[None, :], ts[:, None])
    assert np.abs(fd.v - V).max() <= 1e-4 * accel.v_ref
    assert np.all(np.isinf(fd.lock_time[:-1]))  # theta > theta_r: no locking


def test_finite_volume_with_base_decelerating_like_eq11b_matches_unlocked_series(decel):
    # Eq. (11b) without locking solves Eq. (1)+(5) with v(h, t) = -a t at the base (not v = 0).
    # The FV solver with that base condition reproduces it to the grid error (measured 3e-5).
    a = deceleration(FLAT)
    ts = np.array([0.1, 0.5, 1.8, 3.4, 4.5])
    fd = solve_fd(FLAT, bagnold, t_eval=ts, n_cells=200, lock=False, base_velocity=lambda t: -a * t)
    V = decel.velocity_unlocked(fd.y[None, :], ts[:, None])
    assert np.abs(fd.v - V).max() <= 1e-4 * decel.v_ref


@pytest.fixture(scope="module")
def fd_decel():
    ts = np.array([0.1, 0.5, 1.8, 3.4, 4.5, 7.0, 8.0])
    return solve_fd(FLAT, bagnold, t_eval=ts, n_cells=200, dt=2.5e-3)


def test_finite_volume_with_locking_matches_series_above_the_base_boundary_layer(decel, fd_decel):
    fd = fd_decel
    upper = fd.y <= 0.5 * FLAT.h
    V = decel.velocity(fd.y[None, :], fd.t[:, None])
    err = np.abs(fd.v - V)[:2][:, upper].max()  # t = 0.1, 0.5 s, upper half of the layer
    assert err <= 1e-4 * decel.v_ref
    # the free surface stops at about the same time: 7.604 s (series) vs 7.64 s (FV), 0.5%
    assert decel.lock_time(0.0) == pytest.approx(7.604, abs=0.002)
    assert fd.lock_time[0] == pytest.approx(decel.lock_time(0.0), rel=0.01)


def test_paper_locking_rule_differs_from_no_slip_locking_near_the_base(decel, fd_decel):
    # Finding (not a grid effect: the same with 200, 400 and 800 cells).  The paper clips Eq. (11b),
    # whose base moves at -a t, to zero wherever it turns negative.  The clipped profile has a kink
    # at the lock front, i.e. the locked layer must carry tau = tan(theta_r) N + eta gdot_f, and its
    # lock front starts moving up at t = 0+.  Integrating Eq. (1)+(5) with no slip and the rule
    # "a layer that reaches v = 0 stays at rest" instead lets a diffusive boundary layer (width
    # ~ sqrt(D sqrt(h) t)) form at the base first, so layers near the base stop later (at y = 8.64 m:
    # 2.77 s vs 1.20 s) and run faster meanwhile.  The largest difference is 6.2% of the initial
    # surface speed (1.41 m/s at t = 2.6 s, y = 7.4 m; 6.1% at the times sampled here; 400 and
    # 800 cells give the same); the upper layers and the final stop agree.
    fd = fd_decel
    V = decel.velocity(fd.y[None, :], fd.t[:, None])
    diff = (fd.v - V) / bagnold(0.0)
    assert np.abs(diff).max() == pytest.approx(0.061, abs=0.003)
    assert diff.min() > -2e-4  # the FV (no-slip) flow is never slower than the paper's
    j = np.argmin(np.abs(fd.y - 8.64))
    assert decel.lock_time(fd.y[j]) == pytest.approx(1.20, abs=0.01)
    assert fd.lock_time[j] == pytest.approx(2.77, abs=0.03)
    assert np.all(fd.lock_time[:-1] >= decel.lock_time(fd.y[:-1]) - 0.01)


def test_decelerating_layers_lock_from_the_bottom_up_and_stay_at_rest(decel):
    y = np.linspace(0.0, FLAT.h, 41)
    tl = decel.lock_time(y)
    assert tl[-1] == 0.0 and np.all(np.diff(tl) < 0)  # deeper layers stop first
    ts = np.linspace(0.0, 10.0, 201)
    V = decel.velocity(y[None, :], ts[:, None])
    assert np.all(V >= 0.0)
    assert np.all(V[ts[:, None] >= tl[None, :]] == 0.0)  # at rest after the lock time
    assert np.all(V[ts[:, None] < tl[None, :] - 1e-9] > 0.0)  # moving before it
    assert np.all(decel.shear_rate(y[None, :], ts[:, None])[ts[:, None] >= tl[None, :]] == 0.0)
    # the flow stops much faster than it accelerated (T1 = 32.8 s): whole layer at rest by 7.6 s
    assert np.all(V[ts > 7.61] == 0.0)


# ---------------------------------------------------------------------------------------------
# First-order approximation, Eq. (15)
# ---------------------------------------------------------------------------------------------
def test_first_order_approximation_eq15_matches_its_formula_and_the_late_series(accel, decel):
    p = CHUTE
    y = np.linspace(0.0, p.h, 49)
    T1 = t1(p)
    ts = np.array([0.5, 1.0, 2.0, 4.0]) * T1
    v1 = velocity_first_order(p, y[None, :], ts[:, None])
    exact15a = (2 / 3) * b_star(p) * (p.h ** 1.5 - y ** 1.5) * (1 - np.exp(-ts[:, None] / T1))
    np.testing.assert_allclose(v1, exact15a, rtol=1e-13, atol=1e-12)
    # n = 1 truncation: mode 1's shape is not exactly the Bagnold shape; measured error of the
    # first-order form 4.0% of v_ref at t = T1/2, falling like exp(-t/T1).
    err = np.abs(v1 - accel.velocity(y[None, :], ts[:, None])).max(axis=1) / accel.v_ref
    assert np.all(np.diff(err) < 0) and err[0] < 0.06 and err[-1] < 0.006
    # 15b: v0 exp(-t/T1) - g cos(theta)(tan(theta_r) - tan(theta)) t, clipped at rest
    tb = np.array([0.5, 1.0, 2.0])
    v1b = velocity_first_order(FLAT, y[None, :], tb[:, None], bagnold)
    raw = bagnold(y) * np.exp(-tb[:, None] / t1(FLAT)) - deceleration(FLAT) * tb[:, None]
    np.testing.assert_allclose(v1b, np.maximum(raw, 0.0), rtol=1e-13, atol=1e-12)
    errb = np.abs(v1b - decel.velocity(y[None, :], tb[:, None])).max() / decel.v_ref
    assert errb < 0.05


# ---------------------------------------------------------------------------------------------
# Inverse problem
# ---------------------------------------------------------------------------------------------
def _noisy(sol, y, t, noise, seed):
    rng = np.random.default_rng(seed)
    V = sol.velocity(y[None, :], t[:, None])
    return V + noise * rng.standard_normal(V.shape)


def test_fit_recovers_T1_beta_and_theta_r_from_noisy_acceleration_data(accel):
    y = np.linspace(0.3, 9.3, 6)  # the depths of Fig. 5
    t = np.linspace(1.0, 160.0, 40)
    noise = 0.2  # m/s, ~1% of the surface speed
    v = _noisy(accel, y, t, noise, seed=5)
    T1_true = accel.T[0]
    r = fit_t1(y, t, v, params_guess=CHUTE, t1_guess=25.0)
    assert abs(r.t1 - T1_true) < 3 * r.t1_err and 0 < r.t1_err < 0.02 * T1_true
    assert r.residual_rms == pytest.approx(noise, rel=0.2)
    guess = dataclasses.replace(CHUTE, beta=1.0, theta_r=math.radians(12.0))
    r = fit_t1(y, t, v, params_guess=guess, fit_beta=True, fit_theta_r=True)
    assert abs(r.beta - CHUTE.beta) < 3 * r.beta_err and r.beta_err < 0.02 * CHUTE.beta
    assert abs(r.theta_r - CHUTE.theta_r) < 3 * r.theta_r_err
    assert r.theta_r_err < math.radians(0.1)
    assert abs(r.t1 - T1_true) < 3 * r.t1_err
    assert r.names == ("beta", "theta_r") and r.covariance.shape == (2, 2)
    # first-order model (Eq. 15a) on late data, where the n > 1 modes have died out
    late = t >= 40.0
    r = fit_t1(y, t[late], v[late], params_guess=CHUTE, model="first_order")
    assert abs(r.t1 - T1_true) < max(3 * r.t1_err, 0.03 * T1_true)


def test_fit_recovers_T1_and_theta_r_from_noisy_deceleration_data(decel):
    y = np.linspace(0.3, 9.3, 6)
    t = np.linspace(0.05, 7.0, 30)
    v = _noisy(decel, y, t, 0.1, seed=7)
    guess = dataclasses.replace(FLAT, theta_r=math.radians(12.0))
    r = fit_t1(y, t, v, params_guess=guess, v0=bagnold, fit_theta_r=True, t1_guess=20.0)
    assert abs(r.t1 - decel.T[0]) < 3 * r.t1_err and r.t1_err < 0.1 * decel.T[0]
    assert abs(r.theta_r - FLAT.theta_r) < 3 * r.theta_r_err


def test_exponential_fit_of_the_late_approach_to_steady_state_gives_T1(accel):
    # as for Fig. 6: fit v(y, t) - v(y, inf) ~ exp(-t/T1) at the depths of Fig. 5, t >= T1
    y = np.linspace(0.3, 9.3, 6)
    t = np.linspace(0.0, 160.0, 81)
    vinf = steady_velocity(CHUTE, y)
    v = _noisy(accel, y, t, 0.05, seed=3)
    r = fit_exponential_t1(t, v, vinf, t_min=accel.T[0])
    assert abs(r.t1 - accel.T[0]) < 3 * r.t1_err and r.t1_err < 0.05 * accel.T[0]
    assert r.amplitude.shape == (6,) and np.all(r.amplitude < 0)
    # noiseless single depth: exact up to the n = 2 contamination (exp(-T1/T2) ~ 8e-4)
    r1 = fit_exponential_t1(t, accel.velocity(y[0], t), vinf[0], t_min=2 * accel.T[0])
    assert r1.t1 == pytest.approx(accel.T[0], rel=1e-4)


# ---------------------------------------------------------------------------------------------
# Bad input and degenerate cases
# ---------------------------------------------------------------------------------------------
GOOD = dict(h=1.0, d=0.01, theta=0.5, theta_r=0.3, beta=0.6, s=0.6, rho=2500.0, g=9.81)


@pytest.mark.parametrize("name, bad", [
    ("h", 0.0), ("h", -1.0), ("h", float("nan")), ("h", float("inf")), ("d", 0.0), ("d", -0.1),
    ("theta", -0.1), ("theta", math.pi / 2), ("theta_r", 0.0), ("theta_r", 2.0),
    ("beta", 0.0), ("beta", -1.0), ("s", 0.0), ("s", 1.0), ("s", 1.5), ("rho", 0.0),
    ("g", 0.0), ("g", -9.81), ("h", "thick"),
])
def test_out_of_range_parameter_raises_value_error_naming_it(name, bad):
    kw = dict(GOOD, **{name: bad})
    with pytest.raises(ValueError) as e:
        FlowParams(**kw)
    msg = str(e.value)
    assert msg.startswith(name + " ") and repr(bad if isinstance(bad, str) else float(bad)) in msg
    assert "<" in msg or ">" in msg  # the allowed range is stated


def test_bad_degrees_and_bad_initial_profiles_raise_value_error():
    with pytest.raises(ValueError, match=r"theta must satisfy 0 <= theta < 90 \[deg\]; got theta=90"):
        FlowParams.from_degrees(h=1, d=0.01, theta=90, theta_r=20, beta=0.6, s=0.6)
    with pytest.raises(ValueError, match=r"v0\(h\)"):
        mode_weights(CHUTE, lambda y: 1.0 + 0 * y, 3)  # violates no slip (7b)
    with pytest.raises(ValueError, match="v0 sample depths"):
        solve(CHUTE, ([0.0, 20.0], [1.0, 0.0]))
    with pytest.raises(ValueError, match="y must lie"):
        solve(CHUTE).velocity(-1.0, 0.0)
    with pytest.raises(ValueError, match="t must be"):
        solve(CHUTE).velocity(1.0, -1.0)


def test_theta_equal_to_theta_r_has_no_steady_term_no_deceleration_and_no_division_by_zero():
    p = dataclasses.replace(CHUTE, theta=CHUTE.theta_r)
    assert b_star(p) == 0.0 and deceleration(p) == 0.0 and not p.accelerating
    assert np.isfinite(t1(p))
    y = np.linspace(0.0, p.h, 25)
    rest = solve(p)
    assert np.all(rest.velocity(y, 10.0) == 0.0)  # at rest and no net driving: stays at rest
    sol = solve(p, bagnold, tol=1e-4)
    v = sol.velocity(y[None, :], np.array([0.0, 50.0, 100.0])[:, None])
    assert np.all(np.isfinite(v)) and np.all(v >= 0)
    np.testing.assert_allclose(v[0], bagnold(y), atol=1e-4 * sol.v_ref)
    # pure exponential decay of mode 1 at late times (no -a t term)
    assert v[2, 0] / v[1, 0] == pytest.approx(math.exp(-50.0 / sol.T[0]), rel=1e-4)
    assert np.all(np.isfinite(velocity_first_order(p, y, 5.0, bagnold)))


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------
def test_cli_table_json_parses_and_gives_table_I(capsys):
    assert theory_cli.main(["theory", "--json", "--modes", "3"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = out["modes"]
    assert [round(r["kappa"], 2) for r in rows] == [1.87, 4.99, 8.12]
    assert [round(r["b_a_over_b_star"], 2) for r in rows] == [-1.30, 0.30, -0.14]
    assert [round(r["b_d_over_b_star"], 2) for r in rows] == [1.30, -0.30, 0.14]
    assert round(out["t1_prefactor"], 4) == 0.5104
    assert theory_cli.main(["theory"]) == 0
    assert "1.8664" in capsys.readouterr().out


def test_cli_t1_prints_the_transient_time(capsys):
    args = ["theory", "t1", "--h", "9.6", "--d", "0.1", "--theta", "17", "--s", "0.8",
            "--beta", "1.35"]
    assert theory_cli.main(args + ["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["T1_s"] == pytest.approx(32.83797, rel=1e-6) and out["g"] == 9.81
    assert theory_cli.main(args + ["--g", "9.8"]) == 0
    assert capsys.readouterr().out.strip() == "T1 = 32.8547 s"


@pytest.mark.parametrize("argv, word", [
    (["theory", "t1", "--h", "-1", "--d", "0.1", "--theta", "17", "--s", "0.8", "--beta", "1"], "--h"),
    (["theory", "t1", "--h", "1", "--d", "0.1", "--theta", "17", "--s", "1.2", "--beta", "1"], "--s"),
    (["theory", "t1", "--h", "1", "--d", "0.1", "--theta", "95", "--s", "0.8", "--beta", "1"],
     "--theta"),
    (["theory", "t1", "--h", "1", "--d", "0.1", "--theta", "17", "--s", "0.8", "--beta", "0"],
     "--beta"),
    (["theory", "t1", "--h", "1", "--d", "0.1", "--theta", "17", "--s", "0.8", "--beta", "1",
      "--g", "-1"], "--g"),
    (["theory", "t1", "--h", "x", "--d", "0.1", "--theta", "17", "--s", "0.8", "--beta", "1"], "--h"),
    (["theory", "t1", "--d", "0.1", "--theta", "17", "--s", "0.8", "--beta", "1"], "--h"),
    (["theory", "--modes", "0"], "--modes"),
    (["theory", "--modes", "two"], "--modes"),
])
def test_cli_bad_input_exits_2_with_one_line_naming_the_parameter(argv, word, capsys):
    try:
        rc = theory_cli.main(argv)
    except SystemExit as e:  # argparse-level errors
        rc = e.code
    assert rc == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and word in lines[0] and "Traceback" not in cap.err
    assert cap.out == ""


def test_cli_register_plugs_into_a_foreign_parser(capsys):
    parser = argparse.ArgumentParser(prog="warpgran")
    sub = parser.add_subparsers(dest="command")
    theory_cli.register(sub)
    args = parser.parse_args(["theory", "--modes", "2"])
    assert args.func(args) == 0
    assert len(capsys.readouterr().out.strip().splitlines()) == 2 + 2


def test_module_runs_standalone_and_theory_imports_no_warp():
    env = dict(os.environ, PYTHONPATH=REPO + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run([sys.executable, "-m", "warpgran.theory.cli", "theory", "--json"],
                       capture_output=True, text=True, env=env, cwd=REPO, timeout=120)
    assert r.returncode == 0, r.stderr
    assert len(json.loads(r.stdout)["modes"]) == 3
    # static check: no module of warpgran.theory imports warp (numpy/scipy only)
    import ast
    import warpgran.theory as th
    folder = os.path.dirname(th.__file__)
    for fn in sorted(os.listdir(folder)):
        if not fn.endswith(".py"):
            continue
        tree = ast.parse(open(os.path.join(folder, fn), encoding="utf-8").read())
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0
                     else [])
            for nm in names:
                top = nm.split(".")[0]
                assert top in {"numpy", "scipy", "__future__", "argparse", "dataclasses", "functools",
                               "json", "math", "sys", "typing", "warnings"}, (fn, nm)
