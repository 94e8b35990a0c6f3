"""The model variants of issue 14 (studies/specs/variants/*.toml) each change exactly one thing of the paper's
scene (scenes/paper_fig4_accel.toml), as their headers say: a variant study compares one change at a time."""

import dataclasses
from pathlib import Path

import pytest

from warpgran import scene as sc

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = ROOT / "studies" / "specs" / "variants"
CHANGES = {"baseline": set(), "disk": {("grains", "inertia")}, "mindlin": {("contact", "tangential_stiffness")},
           "rigid_base": {("base", "wall")}, "dense_base": {("base", "spacing"), ("base", "jitter")},
           "gamma_half": {("material", "damping")}}


def _fields(s):
    out = {}
    for sec in dataclasses.fields(s):
        v = getattr(s, sec.name)
        if dataclasses.is_dataclass(v):
            for f in dataclasses.fields(v):
                out[(sec.name, f.name)] = getattr(v, f.name)
    return out


@pytest.mark.parametrize("name", sorted(CHANGES))
def test_each_variant_changes_only_what_its_header_names(name):
    base = _fields(sc.load(ROOT / "warpgran" / "scenes" / "paper_fig4_accel.toml"))
    var = _fields(sc.load(VARIANTS / f"{name}.toml"))
    changed = {k for k in base if base[k] != var[k]} - {("scene", "name")}
    assert changed == CHANGES[name]


def test_every_variant_file_is_covered():
    assert {p.stem for p in VARIANTS.glob("*.toml")} == set(CHANGES)
