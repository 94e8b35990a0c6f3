"""Smoke test of studies/t1_scaling.py (T1 scaling study, Fig. 6) on a tiny softened case (h = 8 d,
E = 1e7 Pa, 22 deg, 5 s cap; ~4 s of CPU each): ``run_case`` in-process (finite positive T1 measured and
predicted), then the command's ``main`` in-process with one worker, whose JSON table viz.figures reads
(read_study; fig6_t1 to a PNG when matplotlib is installed), and the exit status 2 of ``--dask``
without dask."""

import importlib.util
import json
import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(h=8, d=0.1, theta=22, seed=1, youngs_modulus=1e7, max_time=5.0, window=1.5, every=0.1, smooth=3,
            device="cpu")


def _study():
    spec = importlib.util.spec_from_file_location("t1_scaling", ROOT / "studies" / "t1_scaling.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def study():
    return _study()


@pytest.fixture(scope="module")
def row(study):
    return study.run_case(dict(TINY))


def test_row(row):
    for k in ("h", "d", "theta", "seed", "n_grains", "t1_measured", "t1_measured_err", "t1_predicted",
              "t1_predicted_err", "beta", "beta_err", "tan_theta_r", "s", "steps", "wall_s", "device"):
        assert k in row, k
    for k in ("t1_measured", "t1_predicted", "beta", "tan_theta_r"):
        assert row[k] is not None and math.isfinite(row[k]) and row[k] > 0, (k, row[k])
    assert 0 < row["s"] < 1
    assert row["n_grains"] > 0 and row["steps"] > 0
    assert (row["h"], row["d"], row["theta"], row["seed"], row["device"]) == (8.0, 0.1, 22.0, 1, "cpu")
    # T1 within a factor 5 of Eq. (13) with the fitted beta: a units or scaling error (d, sqrt(g cos theta),
    # h^1.5) moves it by more. The layer is thin and the run short and noisy: measured/predicted was 0.24, 0.41,
    # 0.47 for seeds 1-3 (h = 10 d: 0.59, 0.38, 0.54) on 2026-12-14, below 1 as thin layers are
    assert 1 / 5 < row["t1_measured"] / row["t1_predicted"] < 5


def test_command_json_readable_by_fig6(study, tmp_path):
    """The command itself (in-process, one worker) on the tiny case: the JSON it writes is a list of rows
    that viz.figures reads (and draws as Fig. 6)."""
    out = tmp_path / "study.json"
    rc = study.main(["--h", "8", "--theta", "22", "--seeds", "1", "--youngs-modulus", "1e7", "--max-time", "5",
                     "--window", "1.5", "--every", "0.1", "--smooth", "3", "--workers", "1", "--out", str(out)])
    assert rc == 0
    rows = json.loads(out.read_text())
    assert isinstance(rows, list) and len(rows) == 1
    assert rows[0]["t1_measured"] > 0 and rows[0]["t1_predicted"] > 0
    from viz import figures

    pts = figures.read_study(out)
    assert pts[0]["t1_measured"] == pytest.approx(rows[0]["t1_measured"])
    assert pts[0]["t1_predicted"] == pytest.approx(rows[0]["t1_predicted"])
    pytest.importorskip("matplotlib")
    fig = figures.fig6_t1(studies=[out], out=str(tmp_path / "fig6.png"))
    assert len(fig.points) == 1 and (tmp_path / "fig6.png").stat().st_size > 0


def test_dask_missing_exits_2(study, tmp_path):
    if importlib.util.find_spec("dask") is not None:
        pytest.skip("dask is installed")
    with pytest.raises(SystemExit) as e:
        sys.exit(study.main(["--h", "8", "--dask", "tcp://127.0.0.1:1", "--out", str(tmp_path / "x.json")]))
    assert e.value.code == 2
