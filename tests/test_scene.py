"""Scene validation: every invalid input is refused with one line naming key, value and range."""

import subprocess
import sys

import numpy as np
import pytest

from warpgran import scene as sc


def test_defaults_are_the_papers_quartz():
    s = sc.default()
    assert s.material.youngs_modulus == 1.31e10 and s.material.poisson_ratio == 0.235
    assert s.grains.density == 2500.0 and s.material.friction == 0.5 and s.material.damping == 0.8
    # dt = 0.1 d sqrt(rho/E)
    assert s.dt == pytest.approx(0.1 * 0.1 * (2500 / 1.31e10) ** 0.5)
    # gamma = 0.8 d sqrt(rho E) in SI
    assert s.damping_si == pytest.approx(0.8 * 0.1 * (2500 * 1.31e10) ** 0.5)


@pytest.mark.parametrize("data, key", [
    ({"grains": {"diameter": -1.0}}, "grains.diameter"),
    ({"grains": {"diameter": "big"}}, "grains.diameter"),
    ({"scene": {"dim": 4}}, "scene.dim"),
    ({"scene": {"dimension": 2}}, "scene.dimension"),
    ({"nonsense": {}}, "nonsense"),
    ({"material": {"poisson_ratio": 0.6}}, "material.poisson_ratio"),
    ({"contact": {"rotation": 1}}, "contact.rotation"),
    ({"time": {"steps": 1.5}}, "time.steps"),
    ({"time": {"dt_factor": 50.0}}, "time.dt_factor"),
    ({"time": {"dt": 1.0}}, "time.dt"),
    ({"grains": {"size_min": 1.0, "size_max": 1.0, "density": float("nan")}}, "grains.density"),
    ({"gravity": {"theta": 95.0}}, "gravity.theta"),
    ({"grains": {"diameter": 6.7e154}}, "grains.diameter"),  # masses overflow: no stability bound (found by fuzzing)
    ({"grains": {"diameter": 5.1e-98}}, "grains.diameter"),
])
def test_invalid_scene_is_refused_naming_the_key(data, key):
    with pytest.raises(sc.SceneError) as e:
        sc.from_dict(data)
    assert e.value.key == key
    assert "\n" not in str(e.value) and key in str(e.value)


def test_time_step_above_stability_bound_is_refused():
    from warpgran.contact import stable_dt

    s = sc.default()
    bound = stable_dt(s)
    assert s.dt < bound
    with pytest.raises(sc.SceneError, match="stability bound"):
        sc.from_dict({"time": {"dt": 1.01 * bound}})


def test_scene_reference_documents_every_key():
    doc = sc.schema_markdown()
    for sec, keys in sc.SCHEMA.items():
        for k, spec in keys.items():
            assert f"`{k}`" in doc and spec.unit in doc


def test_cli_invalid_scene_exits_2_with_one_line(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[grains]\ndiameter = -0.1\n")
    r = subprocess.run([sys.executable, "-m", "warpgran.cli", "run", str(p)], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "grains.diameter" in r.stderr


def test_cli_unparsable_toml_exits_2(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[grains\n")
    r = subprocess.run([sys.executable, "-m", "warpgran.cli", "run", str(p)], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr


# --- every documented unit is the unit the engine applies ---------------------------------------------------------
# Each check builds a scene whose grain diameter d = 0.2 m is not 1, so that a key read in metres instead of d (or
# the reverse) fails; "[-]" keys are checked to enter as pure numbers (unchanged when d changes).

D = 0.2
BASE = {"scene": {"dim": 2, "seed": 1}, "grains": {"diameter": D, "size_sigma": 0.0},
        "material": {"youngs_modulus": 1e7}, "box": {"length": 10.0}, "packing": {"height": 3.0}}


def _scene(**over):
    data = {k: dict(v) for k, v in BASE.items()}
    for sec, kv in over.items():
        data.setdefault(sec, {}).update(kv)
    return sc.from_dict(data)


def _model(**over):
    from warpgran.build import build

    return build(_scene(**over))


def _gravity(scene):
    from warpgran.build import build
    from warpgran.model import make_control

    return make_control(build(scene)[0]).gravity.numpy()[0]


def _mobile_radii(**over):
    m, _ = _model(**over)
    return m.radius_np[~m.fixed_np]


def _check_overlap_fraction_of_the_smaller_radius():
    """max_overlap [r]: two grains overlapping by 0.3 r stop a run whose max_overlap is 0.25 (r), not 0.35."""
    from warpgran import verify
    from warpgran.simulation import Simulation
    from warpgran.build import from_grains
    from warpgran.solver import SimulationError

    r = 0.01
    out = {}
    for lim in (0.35, 0.25):
        scene = verify.impact_scene(verify.GLASS, radius=r, dt=1e-8).replace(safety={"max_overlap": lim})
        model, state = from_grains(scene, position=[[0, 0, 0], [2 * r - 0.3 * r, 0, 0]], radius=[r, r])
        try:
            Simulation(scene, model=model, state=state, keep_last_good=False).run(1, output_every=1)
            out[lim] = False
        except SimulationError:
            out[lim] = True
    assert out == {0.35: False, 0.25: True}


UNIT_CHECKS = {
    "grains.diameter": lambda: np.testing.assert_array_equal(_mobile_radii(), 0.5 * D),
    "grains.size_sigma": lambda: pytest.approx(0.05, rel=0.15) == np.std(
        2 * _mobile_radii(grains={"size_sigma": 0.05}, packing={"height": 40.0})) / D,
    "grains.size_min": lambda: abs(2 * _mobile_radii(grains={"size_sigma": 1.0, "size_min": 0.9}).min() / D - 0.9)
    < 0.02,
    "grains.size_max": lambda: abs(2 * _mobile_radii(grains={"size_sigma": 1.0, "size_max": 1.1}).max() / D - 1.1)
    < 0.02,
    "grains.density": lambda: np.allclose(_model(grains={"density": 3000.0})[0].mass_np[-1],
                                          4 / 3 * np.pi * (0.5 * D) ** 3 * 3000.0, rtol=1e-12),
    "material.youngs_modulus": lambda: _scene(material={"youngs_modulus": 4e7}).dt == pytest.approx(
        0.1 * D * (2500 / 4e7) ** 0.5, rel=1e-12),
    "material.poisson_ratio": lambda: _model(material={"poisson_ratio": 0.3})[0].kn == pytest.approx(
        _model(grains={"diameter": 1.0}, material={"poisson_ratio": 0.3})[0].kn, rel=1e-12),
    "material.friction": lambda: _model(material={"friction": 0.37})[0].mu == 0.37,
    "material.damping": lambda: _model(material={"damping": 0.5})[0].cn == pytest.approx(
        0.5 * D * (2500 * 1e7) ** 0.5, rel=1e-12),
    "contact.linear_stiffness": lambda: _model(contact={"law": "linear", "linear_stiffness": 3e5})[0].kn == 3e5,
    "contact.linear_tangential_ratio": lambda: _model(contact={"law": "linear", "linear_stiffness": 3e5,
                                                               "linear_tangential_ratio": 0.5})[0].kt == 1.5e5,
    "contact.linear_damping": lambda: _model(contact={"law": "linear", "linear_damping": 2.5})[0].cn == 2.5,
    "contact.viscous_friction": lambda: _model(contact={"tangential": "viscous", "viscous_friction": 4.0})[0].ct
    == 4.0,
    "box.length": lambda: _model(box={"length": 12.0})[0].box[0] == pytest.approx(12.0 * D, rel=1e-15),
    "box.width": lambda: _model(scene={"dim": 3}, box={"width": 6.0})[0].box[2] == pytest.approx(6.0 * D, rel=1e-15),
    "base.spacing": lambda: _base_spacing(1.25) == pytest.approx(1.25 * D, rel=1e-12),  # 8 grains over 10 d
    "base.jitter": lambda: 0.5 * 0.4 * D < _base_lift(0.4) <= 0.4 * D,
    "packing.height": lambda: sum(~_model(packing={"height": 6.0})[0].fixed_np) == round(
        0.8 * 10.0 * 6.0 / (np.pi / 4)),
    "packing.fraction": lambda: sum(~_model(packing={"fraction": 0.6})[0].fixed_np) == round(
        0.6 * 10.0 * 3.0 / (np.pi / 4)),
    "packing.loose_spacing": lambda: _row_spacing(1.5) == pytest.approx(1.5 * D, rel=0.05),  # rows jittered
    "gravity.g": lambda: np.linalg.norm(_gravity(_scene(gravity={"g": 5.0}))) == pytest.approx(5.0, rel=1e-6),
    "gravity.theta": lambda: np.allclose(_gravity(_scene(gravity={"theta": 30.0})),
                                         [9.81 * 0.5, -9.81 * 3 ** 0.5 / 2], rtol=1e-6),  # float32
    "gravity.theta_end": lambda: _scene(gravity={"schedule": "step", "theta_end": 12.0, "t_switch": 2.0}).slope_at(
        2.5) == 12.0,
    "gravity.t_switch": lambda: [_scene(gravity={"schedule": "step", "theta_end": 12.0, "t_switch": 2.0}).slope_at(t)
                                 for t in (1.999, 2.0)] == [0.0, 12.0],
    "gravity.ramp_rate": lambda: _scene(gravity={"schedule": "ramp", "theta_end": 30.0, "t_switch": 1.0,
                                                 "ramp_rate": 2.0}).slope_at(4.0) == pytest.approx(6.0),
    "time.dt": lambda: _model(time={"dt": 1e-5})[0].dt == 1e-5,
    "time.dt_factor": lambda: _model(time={"dt_factor": 0.05})[0].dt == pytest.approx(
        0.05 * D * (2500 / 1e7) ** 0.5, rel=1e-12),
    "neighbors.skin": lambda: _model(neighbors={"skin": 0.3})[0].skin == pytest.approx(0.3 * D, rel=1e-15),
    "safety.max_overlap": _check_overlap_fraction_of_the_smaller_radius,
    "material.damping_reference_modulus": lambda: _model(
        material={"damping": 0.5, "damping_rule": "restitution", "damping_reference_modulus": 1e9})[0].cn
    == pytest.approx(0.5 * D * (2500 * 1e7) ** 0.5 * (1e7 / 1e9) ** 0.1, rel=1e-12),
    "contact.restitution": lambda: _check_tsuji_rebounds_at_the_requested_restitution(),
    "contact.viscoelastic_damping": lambda: _check_viscoelastic_dashpot_is_lammps_eta_n0(),
    "contact.tangential_damping": lambda: _model(contact={"tangential": "history", "tangential_damping": 0.3})[0].ct
    == 0.3,
    "profiles.bin_height": lambda: _run_profiles(bin_height=2.0).dy == pytest.approx(2.0 * D, rel=1e-15),
    "profiles.every": lambda: _run_profiles(every=0.5).every_steps == round(0.5 / _scene().dt),
    "safety.max_height": lambda: _check_escape_bound_in_diameters(),
}


def _check_tsuji_rebounds_at_the_requested_restitution():
    """damping_law "tsuji": a head-on collision (unclamped ODE, the setting of Tsuji's fit) rebounds at e."""
    from warpgran.contact import collision_restitution

    md, _ = _model(contact={"damping_law": "tsuji", "restitution": 0.6})
    r = 0.5 * D
    m = 2500 * np.pi * r**2 * D  # 2D disks of thickness d: the mass the scale cancels out of e anyway
    e = collision_restitution("tsuji", m_eff=0.5 * m, r_ij=r, kn=md.kn, cn=md.cn, v=1.0, clamp=False)
    return e == pytest.approx(0.6, rel=0.01)


def _check_viscoelastic_dashpot_is_lammps_eta_n0():
    """damping_law "viscoelastic": eta_n = eta_n0 m_eff sqrt(R* xi), R* = r_i r_j / (r_i + r_j) (LAMMPS's
    ``damping viscoelastic``), eta_n0 = contact.viscoelastic_damping in 1/(m s)."""
    from warpgran.contact import normal_dashpot

    md, _ = _model(contact={"damping_law": "viscoelastic", "viscoelastic_damping": 2000.0})
    r, xi, m_eff = 0.5 * D, 1e-3 * D, 3.0
    harmonic = 2 * r * r / (r + r)  # the R of Eq. 16 the kernels take, a = sqrt(R xi)
    eta = normal_dashpot("viscoelastic", a=(harmonic * xi) ** 0.5, kn=md.kn, cn=md.cn, m_eff=m_eff)
    return eta == pytest.approx(2000.0 * m_eff * (r * r / (r + r) * xi) ** 0.5, rel=1e-12)


def _run_profiles(**profiles):
    from warpgran.workflow import RunProfiles

    return RunProfiles.from_scene(_scene(profiles={"every": 1.0, **profiles}))


def _check_escape_bound_in_diameters():
    """safety.max_height: a grain above y = max_height d has left the box (the check's upper bound)."""
    from warpgran.simulation import Simulation

    sim = Simulation(_scene(safety={"max_height": 40.0}))
    sim._init_escape_check()
    return sim._y_hi == pytest.approx(40.0 * D, rel=1e-12)


def _base_lift(jitter):
    m, s = _model(base={"jitter": jitter})
    y = s.position.numpy()[m.fixed_np, 1]
    return float(y.max() - 0.5 * D)


def _base_spacing(spacing):
    """Centre spacing [m] of the base row (in units of the mean diameter, adjusted to tile the box)."""
    m, s = _model(base={"spacing": spacing})
    x = np.sort(s.position.numpy()[m.fixed_np, 0].astype(np.float64))
    return float(np.mean(np.diff(x)))


def _row_spacing(spacing):
    """Vertical spacing [m] of the loose layer's lattice rows (mean heights of consecutive rows)."""
    m, s = _model(packing={"loose_spacing": spacing, "height": 6.0})
    y = np.sort(s.position.numpy()[~m.fixed_np, 1].astype(np.float64))
    nx = int(10.0 // spacing)
    rows = y[: (len(y) // nx) * nx].reshape(-1, nx).mean(axis=1)
    return float(np.mean(np.diff(rows)))


def test_every_key_with_a_unit_has_a_unit_check():
    with_unit = {f"{sec}.{k}" for sec, keys in sc.SCHEMA.items() for k, spec in keys.items() if spec.unit}
    assert with_unit == set(UNIT_CHECKS)


@pytest.mark.parametrize("key", sorted(UNIT_CHECKS))
def test_documented_unit_is_the_unit_the_engine_applies(key):
    result = UNIT_CHECKS[key]()
    assert result is None or bool(result) is True, key
