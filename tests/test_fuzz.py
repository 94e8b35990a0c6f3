"""Property-based fuzzing of scene input: every case is a valid scene or a one-line error, exit status 2."""

import io
import json
import math
from contextlib import redirect_stderr, redirect_stdout

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from warpgran import cli
from warpgran import scene as sc

SECTIONS = list(sc.SCHEMA)
KEYS = {s: list(k) for s, k in sc.SCHEMA.items()}

scalars = st.one_of(
    st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
    st.text(max_size=8), st.sampled_from([0, 1, 2, 3, 0.1, 1e-9, 1e9, "float64", "linear", "none", "disk", "step"]),
)
values = st.one_of(scalars, st.lists(scalars, max_size=3))


@st.composite
def scene_dicts(draw):
    out = {}
    for sec in draw(st.lists(st.sampled_from(SECTIONS + ["bogus"]), max_size=5, unique=True)):
        keys = KEYS.get(sec, []) + ["junk"]
        out[sec] = {k: draw(values) for k in draw(st.lists(st.sampled_from(keys), max_size=4, unique=True))}
    if draw(st.booleans()):
        out[draw(st.sampled_from(SECTIONS))] = draw(scalars)  # a section that is not a table
    return out


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


def to_toml(d):
    lines = [f"{k} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for sec, kv in d.items():
        if isinstance(kv, dict):
            lines.append(f"[{sec}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in kv.items()]
    return "\n".join(lines) + "\n"


@settings(max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scene_dicts())
def test_loader_returns_a_scene_or_a_one_line_scene_error(data):
    try:
        s = sc.from_dict(data)
    except sc.SceneError as e:
        assert "\n" not in str(e) and e.key
    else:
        assert isinstance(s, sc.Scene) and s.dt > 0


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.one_of(scene_dicts().map(to_toml), st.text(max_size=200)))
def test_cli_answers_every_file_with_success_or_one_line_exit_2(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("fz") / "s.toml"
    p.write_text(text)
    err, out = io.StringIO(), io.StringIO()
    with redirect_stderr(err), redirect_stdout(out):
        code = cli.main(["run", str(p), "--dry-run", "--steps", "5"])
    assert code in (0, 2, 5)  # 5: a fuzzed scene too large for this machine's memory (refused before allocating)
    if code in (2, 5):
        assert err.getvalue().count("\n") == 1 and err.getvalue().startswith("warpgran: ")
    assert "Traceback" not in err.getvalue()


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.fixed_dictionaries({
    "scene": st.fixed_dictionaries({"dim": st.sampled_from([2, 3]), "seed": st.integers(0, 100)}),
    "material": st.fixed_dictionaries({"youngs_modulus": st.sampled_from([1e7, 1e8]),
                                       "friction": st.sampled_from([0.0, 0.5])}),
    "box": st.fixed_dictionaries({"length": st.sampled_from([6.0, 8.0]), "width": st.sampled_from([4.0, 5.0])}),
    "packing": st.fixed_dictionaries({"height": st.sampled_from([2.0, 3.0])}),  # (0 with no base: no grains)
    "base": st.fixed_dictionaries({"enabled": st.booleans()}),
}))
def test_fuzzed_valid_scenes_run_and_write_their_steps(tmp_path_factory, data):
    """Every scene of this family is valid (each value in its documented range): it must run (exit 0) and write
    its 20 steps; a refusal (exit 2) of a valid scene is a failure. In this process (``cli.main``, as the test
    above; a fresh interpreter per example cost ~1.5 s of start-up each): an exception escapes to pytest."""
    sc.from_dict(data)  # valid by construction: the loader accepts it
    p = tmp_path_factory.mktemp("fzr") / "s.toml"
    p.write_text(to_toml(data))
    out = p.with_suffix(".h5")
    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        code = cli.main(["run", str(p), "--steps", "20", "--out", str(out), "--quiet"])
    assert "Traceback" not in err.getvalue()
    assert code == 0, err.getvalue()
    from warpgran.io import read_frames

    assert int(read_frames(out)["step"][-1]) == 20
