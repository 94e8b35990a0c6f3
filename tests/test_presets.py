"""Scene presets (scene.preset, warpgran/scenes/presets/): what each sets, that scene keys win, and their headers."""

import pytest

from warpgran import contact as ct
from warpgran import scene as sc

KNOBS = {("material", "youngs_modulus"), ("material", "damping_rule"), ("time", "dt_factor"), ("scene", "precision")}


@pytest.mark.parametrize("name", ["paper", "balanced", "fast"])
def test_preset_sets_modulus_damping_rule_dt_factor_and_precision(name):
    keys = sc.preset(name)
    assert {(sec, k) for sec, kv in keys.items() for k in kv} == KNOBS
    s = sc.from_dict({"scene": {"preset": name}})
    for sec, kv in keys.items():
        for k, v in kv.items():
            assert getattr(getattr(s, sec), k) == v
    assert s.dt <= ct.stable_dt(s)


@pytest.mark.parametrize("name", ["paper", "balanced", "fast"])
def test_preset_header_states_its_cost_and_measured_error(name):
    header = [line for line in (sc.PRESET_DIR / f"{name}.toml").read_text().splitlines() if line.startswith("#")]
    text = "\n".join(header)
    assert "# cost:" in text and "# measured error:" in text


def test_scene_keys_win_over_the_preset_and_replace_applies_one():
    s = sc.from_dict({"scene": {"preset": "fast"}, "time": {"dt_factor": 0.05}})
    assert s.time.dt_factor == 0.05 and s.material.youngs_modulus == 1e8
    p = sc.default().replace(scene={"preset": "balanced"})
    assert p.material.youngs_modulus == 1.31e10 and p.material.damping_rule == "fixed" and p.time.dt_factor == 0.3
    q = sc.default().replace(scene={"preset": "fast", "precision": "float64"})
    assert q.scene.precision == "float64" and q.time.dt_factor == 0.2
    # a scene read back from its own dict (checkpoints, batch) keeps its values
    assert sc.from_dict(s.to_dict()) == s


def test_unknown_preset_is_refused_naming_the_key():
    with pytest.raises(sc.SceneError) as e:
        sc.from_dict({"scene": {"preset": "fastest"}})
    assert e.value.key == "scene.preset"
