"""Scene validation: every invalid input is refused with one line naming key, value and range."""

import subprocess
import sys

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
