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
    # Measured against Eq. (13) with the fitted beta. On this thin (8 d), short, noisy layer the prediction does not
    # hold (that check is test_study_measures_eq13_T1_on_the_continuum_flow_it_models): measured/predicted was 0.24,
    # 0.41, 0.47 for seeds 1-3 (h = 10 d: 0.59, 0.38, 0.54) on 2026-12-14 (CPU), below 1 as thin layers are. The
    # run is deterministic on the CPU, so this band around that spread is a regression check; it excludes the
    # errors of a factor ~3 (g cos theta for sqrt(g cos theta): x 3.0; h for h^1.5: x 0.9^-1 ... 2.8)
    assert 0.15 < row["t1_measured"] / row["t1_predicted"] < 0.65


def _kappa_1():
    """First zero of J_{-1/3} (scipy), the kappa_1 of Eq. (13), found here independently of warpgran.theory."""
    from scipy.optimize import brentq
    from scipy.special import jv

    return brentq(lambda z: jv(-1.0 / 3.0, z), 1.0, 2.5, xtol=1e-15)


def test_predicted_t1_is_eq13_of_the_measured_thickness_fraction_and_rheology(study, row):
    """The study's prediction is warpgran.theory.t1 (Eq. 13) of the row's measured inputs, and equals Eq. (13)
    written out: T1 = 16 sqrt(s) h^1.5 / (9 kappa_1^2 beta d sqrt(g cos theta))."""
    from warpgran.theory import FlowParams, t1

    g = study.make_scene(8, 0.1, 22, 1, 1e7).gravity.g
    p = FlowParams.from_degrees(h=row["h_measured"], d=row["d"], theta=row["theta"], theta_r=row["theta_r"],
                                beta=row["beta"], s=row["s"], g=g)
    assert row["t1_predicted"] == pytest.approx(t1(p), rel=1e-12)
    closed = 16.0 * math.sqrt(row["s"]) * row["h_measured"] ** 1.5 / (
        9.0 * _kappa_1() ** 2 * row["beta"] * row["d"] * math.sqrt(g * math.cos(math.radians(row["theta"]))))
    assert row["t1_predicted"] == pytest.approx(closed, rel=1e-10)


def test_study_measures_eq13_T1_on_the_continuum_flow_it_models(study):
    """On the flow Eq. (13) describes (Eq. 1 with the mu(I) law, integrated by theory.solve_fd, which shares no
    code with the series), the study's measurement (study.measure_t1 of the depth-averaged velocity, v_inf from
    the tail as in run_case) gives Eq. (13)'s T1 within 2 %: the band holds the modes n >= 2 left at
    t >= 0.25 T1 (0.2 %), the tail's residual e^-6 in v_inf (0.5 %) and the discretisation (200 cells)."""
    import numpy as np

    from warpgran import theory

    h = 0.8  # [m]: the tiny case's 8 d, with the thin layers' rheology (GUESS in the study)
    p = theory.FlowParams.from_degrees(h=h, d=0.1, theta=22, theta_r=16, beta=0.7, s=0.8)
    T1 = theory.t1(p)
    t = np.arange(0.0, 8.0 * T1, T1 / 40.0)
    fd = theory.solve_fd(p, t_eval=t, n_cells=200)
    vbar = np.trapezoid(fd.v, fd.y, axis=1) / h
    fit = study.measure_t1(t, vbar, vbar[t > 6.0 * T1].mean(), T1)
    assert fit.t1 == pytest.approx(T1, rel=0.02)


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
