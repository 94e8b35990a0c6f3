"""Each formula once: the shared definitions agree with the forms they replaced (no Warp, fast)."""

import math

import numpy as np
import pytest

from warpgran import chute, contact, scene as sc
from warpgran.theory import FlowParams, t1


def test_hertz_coefficient_of_eq16_is_two_sqrt2_thirds_of_the_effective_modulus():
    for E, nu in ((1.31e10, 0.235), (4.8e10, 0.2), (1e8, 0.0)):
        estar = contact.effective_modulus(E, nu)
        assert estar == pytest.approx(1.0 / (2 * (1 - nu**2) / E), rel=1e-15)  # 1/E* = sum (1 - nu_i^2)/E_i
        assert contact.hertz_normal_coefficient(E, nu) == pytest.approx(2 * math.sqrt(2) / 3 * estar, rel=1e-15)


def test_kinetic_energy_sums_translation_and_rotation_in_2d_and_3d():
    m, inertia = np.array([2.0, 3.0]), np.array([0.5, 1.0])
    v = np.array([[1.0, 2.0], [0.0, -1.0]])
    assert contact.kinetic_energy(m, v) == pytest.approx(0.5 * (2 * 5 + 3 * 1))
    assert contact.kinetic_energy(m, v, inertia=inertia, angular_velocity=np.array([2.0, 1.0])) == pytest.approx(
        6.5 + 0.5 * (0.5 * 4 + 1.0))
    w3 = np.array([[1.0, 0.0, 2.0], [0.0, 3.0, 0.0]])
    v3 = np.c_[v, [1.0, 1.0]]
    assert contact.kinetic_energy(m, v3, inertia=inertia, angular_velocity=w3) == pytest.approx(
        0.5 * (2 * 6 + 3 * 2) + 0.5 * (0.5 * 5 + 9.0))


def test_slope_schedule_of_a_scene_and_of_its_json_agree():
    for g in ({"schedule": "step", "theta": 17.0, "theta_end": 0.0, "t_switch": 160.0},
              {"schedule": "ramp", "theta": 10.0, "theta_end": 20.0, "t_switch": 5.0, "ramp_rate": 0.5},
              {"schedule": "ramp", "theta": 20.0, "theta_end": 12.0, "t_switch": 0.0, "ramp_rate": 2.0},
              {"theta": 22.0}):
        s = sc.from_dict({"gravity": g})
        for t in (0.0, 4.9, 5.0, 10.0, 159.9, 160.0, 200.0):
            assert s.slope_at(t) == sc.slope_at(g, t) == sc.slope_at(s.gravity, t)
    g = {"schedule": "ramp", "theta": 10.0, "theta_end": 20.0, "t_switch": 5.0, "ramp_rate": 0.5}
    assert sc.slope_at(g, 15.0) == 15.0 and sc.slope_at(g, 100.0) == 20.0
    step = {"schedule": "step", "theta": 17.0, "theta_end": 0.0, "t_switch": 160.0}
    assert sc.slope_phases(step, 175.0) == [(0.0, 160.0, 17.0), (160.0, 175.0, 0.0)]
    assert sc.slope_phases(step, 100.0) == [(0.0, 100.0, 17.0)]
    assert sc.slope_phases({**step, "t_switch": 0.0}, 10.0) == [(0.0, 10.0, 0.0)]


def test_t1_estimate_of_a_scene_is_eq13():
    s = sc.load(sc.__file__.replace("scene.py", "scenes/paper_fig2.toml"))
    p = FlowParams.from_degrees(h=s.packing.height * s.diameter, d=s.diameter, theta=17.0, theta_r=14.0, beta=1.35,
                                s=0.8, g=s.gravity.g)
    assert chute.t1_estimate(s, 17.0) == t1(p)
    assert chute.t1_estimate(s, 17.0) == pytest.approx(32.84, abs=0.01)  # Sec. IV.C: "T1 (= 33 s ...)"
