"""Damping laws (contact.py): the restitution rule, Tsuji's alpha(e), viscoelastic damping, each on the collision ODE
(``contact.collision_restitution``, scipy, independent of the kernels). The engine against the same ODE at several
speeds, and the tangential dashpot against the damped oscillator: ``verify.damping_cases``, asserted by
tests/test_verification.py (``warpgran verify --only damping``)."""

import math

import pytest
from scipy.optimize import brentq

from warpgran import contact as ct
from warpgran import scene as sc

R = 0.05  # the paper's grains: d = 0.1 m quartz
M_EFF = 0.5 * 4.0 / 3.0 * math.pi * R**3 * 2500.0
E_QUARTZ = 1.31e10


def _ode_e(scene, v, clamp=True):
    kn, _, cn, _ = ct.contact_coefficients(scene)
    return ct.collision_restitution(scene.contact.damping_law, m_eff=M_EFF, r_ij=R, kn=kn, cn=cn, v=v, clamp=clamp)


def _scene(**material):
    return sc.from_dict({"material": material})


@pytest.mark.parametrize("E", [1e7, 1e8, 1e9])
def test_restitution_rule_keeps_quartz_restitution_at_every_speed(E):
    quartz = _scene()
    soft = _scene(youngs_modulus=E, damping_rule="restitution")
    for v in (1e-3, 0.1, 1.0, 10.0, 100.0):
        assert _ode_e(soft, v) == pytest.approx(_ode_e(quartz, v), rel=1e-6)


def test_fixed_rule_makes_softened_grains_more_dissipative():
    """The issue's numbers: at 1 m/s e = 0.66 for quartz, 0.53 at 1e8 Pa with gamma kept at 0.8 d sqrt(rho E)."""
    e_quartz = _ode_e(_scene(), 1.0)
    e_soft = _ode_e(_scene(youngs_modulus=1e8), 1.0)
    assert e_quartz == pytest.approx(0.664, abs=2e-3) and e_soft == pytest.approx(0.53, abs=1e-2)


def test_restitution_rule_exponent_is_one_tenth_found_on_the_ode():
    """Find gamma(E) that matches quartz's e at 1 m/s by root finding on the ODE alone: gamma ~ E^0.1, and the
    same gamma then matches at 10 m/s (the rule holds at every speed, not only where it was fitted)."""
    e_target = _ode_e(_scene(), 1.0)
    E = 1e8
    gamma = brentq(lambda g: _ode_e(_scene(youngs_modulus=E, damping=g), 1.0) - e_target, 0.05, 0.8, xtol=1e-12)
    exponent = math.log(gamma / 0.8) / math.log(E / E_QUARTZ)
    assert exponent == pytest.approx(0.1, abs=1e-5)
    assert _ode_e(_scene(youngs_modulus=E, damping=gamma), 10.0) == pytest.approx(_ode_e(_scene(), 10.0), rel=1e-5)


def test_restitution_rule_is_refused_for_the_linear_law():
    with pytest.raises(sc.SceneError) as e:
        sc.from_dict({"material": {"damping_rule": "restitution"}, "contact": {"law": "linear"}})
    assert e.value.key == "material.damping_rule"


@pytest.mark.parametrize("e_target", [0.3, 0.5, 0.7, 0.9])
def test_tsuji_alpha_gives_its_target_restitution_without_the_clamp_and_more_with_it(e_target):
    s = sc.from_dict({"contact": {"damping_law": "tsuji", "restitution": e_target}})
    free = [_ode_e(s, v, clamp=False) for v in (0.01, 1.0, 10.0)]
    clamped = _ode_e(s, 1.0)
    assert free[1] == pytest.approx(e_target, abs=5e-3)
    assert max(free) - min(free) < 1e-6  # Tsuji's dashpot: e does not depend on the speed
    assert clamped > free[1]  # no attraction: the grains leave before the overlap closes, faster


def test_viscoelastic_damping_scales_with_the_effective_mass():
    """LAMMPS's viscoelastic eta_n = eta_n0 a m_eff equals Eq. 16's gamma_SI sqrt(R xi) when
    eta_n0 = sqrt(2) gamma_SI / m_eff (a = sqrt(R xi / 2)): the two laws then rebound alike."""
    eq16 = _scene()
    eta0 = math.sqrt(2.0) * eq16.damping_si / M_EFF
    visco = sc.from_dict({"contact": {"damping_law": "viscoelastic", "viscoelastic_damping": eta0}})
    for v in (0.1, 3.0):
        assert _ode_e(visco, v) == pytest.approx(_ode_e(eq16, v), rel=1e-7)


def test_tangential_damping_is_refused_outside_the_history_model():
    with pytest.raises(sc.SceneError) as e:
        sc.from_dict({"contact": {"tangential": "viscous", "tangential_damping": 0.5}})
    assert e.value.key == "contact.tangential_damping"


def test_stable_dt_accounts_for_each_dashpot():
    """A stronger dashpot lowers the stability bound (velocity Verlet's damped-oscillator limit); the tangential
    dashpot lowers the tangential one."""
    base = sc.default()
    frictionless = {"material": {"friction": 0.0}}  # the normal bound alone (with friction the tangential one is lower)
    heavy = sc.from_dict({**frictionless, "contact": {"damping_law": "tsuji", "restitution": 0.05}})
    light = sc.from_dict({**frictionless, "contact": {"damping_law": "tsuji", "restitution": 0.99}})
    assert ct.stable_dt(heavy) < ct.stable_dt(light)
    damped_t = sc.from_dict({"contact": {"tangential_damping": 1.0}})
    assert ct.stable_dt(damped_t) < ct.stable_dt(base)
