"""The engine at its extremes stays stable or fails loudly, naming the key or the grains, never quietly wrong."""

import math

import numpy as np
import pytest

from warpgran import contact as ct
from warpgran import scene as sc
from warpgran import verify
from warpgran.build import from_grains
from warpgran.simulation import Simulation
from warpgran.solver import SimulationError

PILE = {"scene": {"seed": 3, "precision": "float64"}, "material": {"youngs_modulus": 1e7}, "box": {"length": 8.0},
        "packing": {"height": 4.0, "loose_spacing": 1.2}, "time": {"check_every": 100}}


def _bound_factor(data) -> float:
    """The largest dt_factor contact.stable_dt allows for the scene ``data``."""
    s = sc.from_dict(data)
    return ct.stable_dt(s) / (s.dt / s.time.dt_factor)


def test_time_step_is_accepted_up_to_the_stability_bound_and_refused_past_it():
    f = _bound_factor(PILE)
    at = sc.from_dict({**PILE, "time": {**PILE["time"], "dt_factor": f * (1 - 1e-12)}})
    assert at.dt <= ct.stable_dt(at)
    with pytest.raises(sc.SceneError) as e:
        sc.from_dict({**PILE, "time": {**PILE["time"], "dt_factor": f * (1 + 1e-9)}})
    assert e.value.key == "time.dt_factor" and "stability bound" in str(e.value) and f"{f:.4g}" in str(e.value)
    bound = ct.stable_dt(at)
    with pytest.raises(sc.SceneError) as e:
        sc.from_dict({**PILE, "time": {**PILE["time"], "dt": bound * (1 + 1e-9)}})
    assert e.value.key == "time.dt"


def test_a_pile_settling_at_the_stability_bound_stays_bounded():
    """At the largest accepted dt a loose layer falls, collides and settles: no blow-up, the energy never exceeds
    what the fall released, and the pile comes to rest with overlaps far below the cap."""
    f = _bound_factor(PILE)
    scene = sc.from_dict({**PILE, "time": {**PILE["time"], "dt_factor": f * (1 - 1e-12)}})
    sim = Simulation(scene, keep_last_good=False)
    md = sim.model
    mob = ~md.fixed_np
    m = md.mass_np[mob]
    g = scene.gravity.g
    y0 = sim.numpy()["position"][mob, 1].copy()
    energies = []
    for _ in range(12):
        sim.run(250, output_every=250)
        y = sim.numpy()["position"][mob, 1]
        energies.append((sim.kinetic_energy(), g * float(np.sum(m * (y0 - y)))))
    assert all(np.isfinite(ke) and ke <= released * 1.05 + 1e-12 for ke, released in energies)
    assert energies[-1][0] < 0.05 * max(ke for ke, _ in energies)  # dissipating, not growing
    assert verify.max_overlap(md, sim.numpy()["position"]) < 0.5 * scene.safety.max_overlap * 0.5 * 0.8 * scene.diameter


def test_grains_too_soft_for_their_load_stop_naming_the_grains_and_the_key():
    scene = sc.from_dict({**PILE, "material": {"youngs_modulus": 1e5}, "time": {"dt_factor": 0.05}})
    sim = Simulation(scene, keep_last_good=False)
    with pytest.raises(SimulationError) as e:
        sim.run(20000, output_every=20000)
    msg = str(e.value)
    assert "overlap above" in msg and "material.youngs_modulus" in msg
    i, j = (int(w) for w in __import__("re").search(r"grain (\d+) at .* with grain (\d+)", msg).groups())
    assert i != j and max(i, j) < sim.model.n


@pytest.mark.parametrize("E, verdict", [(1e5, "too soft for the weight of their layer"),
                                        (1e6, "an impact (a fall, a release)")])
def test_an_overlap_stop_says_whether_the_layer_is_too_heavy_or_an_impact_too_hard(E, verdict):
    """The contact law at the cap in grain weights against the grain's depth: at 1e5 Pa the cap carries less than
    one grain weight (no dt helps), at 1e6 Pa about ten, more than the 2 d of layer above (the fall's impacts)."""
    scene = sc.from_dict({**PILE, "material": {"youngs_modulus": E}, "time": {"dt_factor": 0.05}})
    sim = Simulation(scene, keep_last_good=False)
    with pytest.raises(SimulationError) as e:
        sim.run(20000, output_every=20000)
    msg = str(e.value)
    assert verdict in msg and "grain weights" in msg and "material.youngs_modulus" in msg, msg


def test_a_100_m_s_impact_of_quartz_grains_is_resolved_at_the_papers_time_step():
    """Head-on at 100 m/s relative, dt = 0.1 d sqrt(rho/E): ~50 steps per contact, overlap 0.16 r below the cap;
    the rebound matches the collision ODE."""
    mat, radius, v = verify.QUARTZ, 0.05, 100.0
    scene = verify.impact_scene(mat, radius=radius, dt=0.1 * 2 * radius * math.sqrt(mat["density"] / mat["youngs_modulus"]),
                                damping=0.8)
    e_sim = verify.collision_restitution_sim(scene, radius=radius, v=v, steps=200)
    kn, _, cn, _ = ct.contact_coefficients(scene)
    m = 4.0 / 3.0 * math.pi * radius**3 * mat["density"]
    e_ode = ct.collision_restitution("eq16", m_eff=m / 2, r_ij=radius, kn=kn, cn=cn, v=v)
    assert e_sim == pytest.approx(e_ode, rel=0.01)


def test_a_100_m_s_impact_of_softened_grains_is_refused_at_the_overlap_cap():
    """At E = 1e9 Pa the same impact would overlap by 0.45 r, past the 0.25 r cap: a clear stop, not a rebound
    through a deep, wrong overlap."""
    mat, radius = {**verify.QUARTZ, "youngs_modulus": 1e9}, 0.05
    scene = verify.impact_scene(mat, radius=radius, dt=0.1 * 2 * radius * math.sqrt(mat["density"] / 1e9), damping=0.8)
    with pytest.raises(SimulationError, match="overlap above 0.25 of the radius"):
        verify.collision_restitution_sim(scene, radius=radius, v=100.0, steps=200)


@pytest.mark.parametrize("data, key, words", [
    ({"material": {"youngs_modulus": 1e300}}, "material.youngs_modulus", "lost to rounding"),
    ({"scene": {"precision": "float64"}, "material": {"youngs_modulus": 1e200}}, "material.youngs_modulus",
     "lost to rounding"),
    ({"scene": {"precision": "float32"}, "material": {"youngs_modulus": 1e12}}, "material.youngs_modulus",
     "'mixed' or 'float64'"),
    ({"grains": {"density": 1e-300}}, "grains.density", "range"),
    ({"grains": {"density": 1e300}}, "grains.density", "range"),
    ({"time": {"dt": 1e-30}}, "time.dt", "lost to rounding"),
    ({"scene": {"precision": "float64"}, "material": {"youngs_modulus": 1e300}, "gravity": {"g": 0.0}},
     "material.youngs_modulus", "overflows"),
])
def test_numbers_the_precision_cannot_carry_are_refused_naming_the_key(data, key, words):
    """youngs_modulus = 1e300 gave dt = 5e-151 s, and a run where nothing moved."""
    with pytest.raises(sc.SceneError) as e:
        sc.from_dict(data)
    assert e.value.key == key and words in str(e.value)


def test_every_shipped_scene_is_inside_the_numeric_range():
    from pathlib import Path

    for p in sorted((Path(sc.__file__).parent / "scenes").rglob("*.toml")):
        assert sc.numeric_range_problem(sc.load(p)) is None, p


def test_a_grain_flung_above_the_box_stops_the_run_naming_it():
    scene = sc.from_dict({**PILE, "safety": {"max_height": 20.0}})
    sim = Simulation(scene, keep_last_good=False)
    v = sim.state.velocity.numpy()
    i = int(np.nonzero(~sim.model.fixed_np)[0][-1])
    v[i, 1] = 30.0  # apex 46 m = 460 d
    sim.state.velocity.assign(v)
    with pytest.raises(SimulationError) as e:
        sim.run(5000, output_every=5000)
    msg = str(e.value)
    assert f"grain {i} " in msg and "safety.max_height" in msg and "left the box" in msg


def test_a_grain_falling_through_a_gap_in_the_base_stops_the_run_naming_it():
    d = 0.1
    scene = sc.from_dict({"scene": {"precision": "float64"}, "grains": {"size_sigma": 0.0},
                          "material": {"youngs_modulus": 1e7}, "box": {"length": 8.0}, "packing": {"height": 0.0},
                          "time": {"check_every": 100}})
    base_x = np.arange(4) * 2.0 * d  # glued grains 2 d apart: gaps of one diameter
    pos = [[x, 0.5 * d] for x in base_x] + [[d, 1.5 * d]]  # a small grain over the middle of a gap
    rad = [0.5 * d] * 4 + [0.3 * d]
    model, state = from_grains(scene, position=pos, radius=rad, fixed=[True] * 4 + [False],
                               velocity=[[0, 0]] * 4 + [[0.0, -1.0]])
    sim = Simulation(scene, model=model, state=state, keep_last_good=False)
    with pytest.raises(SimulationError) as e:
        sim.run(20000, output_every=20000)
    msg = str(e.value)
    assert "grain 4 " in msg and "below the bottom of the glued base" in msg
