"""warpgran.paths.write_json: the one JSON writer of the studies writes strict JSON, atomically."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from warpgran.paths import jsonable, write_json


def test_non_finite_numbers_python_or_numpy_are_written_as_null(tmp_path):
    data = {"a": float("nan"), "b": np.float64("inf"), "c": np.array([1.0, np.nan]), "d": (1, 2), "p": Path("x/y"),
            "n": np.int32(3)}
    write_json(tmp_path / "r.json", data)
    text = (tmp_path / "r.json").read_text()
    got = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    assert got == {"a": None, "b": None, "c": [1.0, None], "d": [1, 2], "p": "x/y", "n": 3}
    assert jsonable(math.pi) == math.pi


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    p = tmp_path / "r.json"
    write_json(p, {"old": 1})
    with pytest.raises(TypeError):
        write_json(p, {"new": object()})  # not serialisable: raises before anything is renamed
    assert json.loads(p.read_text()) == {"old": 1}
    assert [q.name for q in tmp_path.iterdir()] == ["r.json"]


def test_chute_target_table_with_a_missing_value_survives_a_save_and_reload(tmp_path):
    """studies/chute_targets writes its table through write_json: a NaN measurement comes back as "no value"
    (null), the row's pass/fail stays undecided, and the markdown table shows it as "-"."""
    import argparse

    from warpgran.studies import chute_targets as ct

    p = ct.paths(argparse.Namespace(out=tmp_path, seed=1))
    res = ct.load_results(p)
    ct.row(res, "accel: steady I_inf (bulk)", measured=float("nan"), paper=0.041, tol=0.008)
    ct.row(res, "accel: steady s", measured=np.float64(0.8), paper=0.80, tol=0.02)
    ct.save_results(p, res)
    back = ct.load_results(p)
    assert back["targets"]["accel: steady I_inf (bulk)"]["measured"] is None
    assert back["targets"]["accel: steady I_inf (bulk)"]["passed"] is None
    assert back["targets"]["accel: steady s"]["passed"] is True
    assert "| accel: steady I_inf (bulk) | - |" in ct.markdown(back)
    assert sorted(q.name for q in tmp_path.iterdir()) == ["results.json", "results.md"]
