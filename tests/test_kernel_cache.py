"""benchmarks/kernel_cache.py cuts a GPU study spec to a CPU run that loads the same Warp modules: the cut spec is a
valid spec with the same scene and precision, one seed, one short run."""

import importlib.util
from pathlib import Path

import pytest

from warpgran.studies.sweep import expand, load_spec

ROOT = Path(__file__).resolve().parents[1]


def _kernel_cache():
    spec = importlib.util.spec_from_file_location("kernel_cache", ROOT / "benchmarks/kernel_cache.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", ["quartz_gpu", "quartz_lease"])
def test_cut_spec_keeps_the_feature_set_and_runs_one_short_scene(tmp_path, name):
    full = load_spec(ROOT / f"studies/specs/{name}.toml")
    cut = load_spec(_kernel_cache().tiny_spec(ROOT / f"studies/specs/{name}.toml", tmp_path))
    for key in ("scene", "precision"):
        assert cut.study[key] == full.study[key]
    assert cut.study["seeds"] == [1] and cut.study["youngs_modulus"] == 1e7 and cut.study["duration"] == 0.02
    assert len(expand(cut, tmp_path / "out")) == 1
