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
