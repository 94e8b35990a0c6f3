"""The engine's CPU trajectories are those of the code before the kernel split (commit cc06303), bit for bit.

``tests/golden/hashes.json`` holds one SHA-256 per run of ``benchmarks/golden.py`` (every array of the state after
1600 steps of a small flow landing on its base, the contact pressure and count, a depth profile; batches of two
scenes), made from that commit. Each feature set runs here under one (scheme, neighbour search) in rotation, so
that every combination and every feature switch is checked; ``python benchmarks/golden.py dump`` /
``compare`` checks all of them against a reference tree. Bit identity is defined for one Warp version on one kind
of CPU: elsewhere the test is skipped (regenerate the file from the reference commit there)."""

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HASHES = ROOT / "tests" / "golden" / "hashes.json"


def _golden():
    spec = importlib.util.spec_from_file_location("golden", ROOT / "benchmarks" / "golden.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_cpu_trajectories_are_those_before_the_kernel_split_bit_for_bit(monkeypatch):
    golden = _golden()
    ref = json.loads(HASHES.read_text())
    here = golden.platform_key()
    if any(here[k] != ref[k] for k in ("warp", "machine", "cpu_features")):
        pytest.skip(f"hashes made with {ref['warp']} on {ref['machine']} {ref['cpu_features']}, here {here}")
    monkeypatch.chdir(ROOT)  # the scene paths are relative to the repository
    out: dict = {}
    golden.run_cases(out, rotate=True)
    golden.run_batches(out, which=golden.BATCHES[1:2])
    got = golden.hashes(out)
    assert len(got) == len(golden.CASES) + 2
    bad = sorted(run for run, h in got.items() if ref["runs"].get(run) != h)
    assert not bad, f"runs that differ from {ref['source']}: {bad}"
