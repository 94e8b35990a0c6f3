"""studies/t1_3d.py (the 3D unsteady-flow study, issue 20) on its 'tiny' group on the CPU: two 3D chutes of a
couple of hundred softened spheres (E = 3e6 Pa, h = 4 d, 8 d long, 4 and 5 d wide, 25 deg) sedimented and flowed
for one guessed T1 (a batch per width), stopped by the wall limit and resumed from the checkpoint, analysed
(finite s, h, v_inf, mu(I), T1 measured and by Eq. 13), then summarised (lateral-size spread); and the power-law
fit of the exponents on synthetic data; and the protocol groups at tiny size (repose_tiny, decel_tiny: h = 6 d,
8 d x 4 d, E = 1e7 Pa, one seed): sedimented once for both, the tilt protocol (raised from 18 deg at 3 deg/s, as
test_chute3d_protocols: theta_sr 27.30, theta_r 15.90 deg on this layer, 2026-12-24; the group's 15 deg at 2 deg/s
gave 26.65 and 18.80 deg in ~1.6x the time) and the deceleration on the flat run stage by stage across calls (wall
limit, a failed stage kept failed until its file is deleted), and summarised."""

import importlib
import json
import math

import numpy as np
import pytest

TINY = ["--group", "tiny", "--youngs-modulus", "3e6", "--box-length", "8", "--t1-multiple", "1", "--seeds", "1",
        "--mu-depths", "0.5,1.5", "--bin-height", "0.5"]  # half-d bins: 4 in the 4 d layer's bulk (Bagnold fit)


@pytest.fixture(scope="module")
def study():
    return importlib.import_module("warpgran.studies.t1_3d")


def test_tiny_group_runs_resumes_analyses_and_summarises(study, tmp_path, capsys):
    out = tmp_path / "t1_3d"
    # two widths are two batches (scenes of other periodic widths cannot share one): the first is sedimented and
    # stopped at once by the wall limit, the second left for the next call
    assert study.main(TINY + ["--out", str(out), "--wall", "0"]) == 0
    rows = json.loads((out / "tiny" / "rows.json").read_text())
    assert [r["status"] for r in rows] == ["incomplete", "not started"]
    assert (out / "tiny" / "batch_w4_d0.1" / "batch.ckpt.npz").exists()
    assert study.main(TINY + ["--out", str(out)]) == 0  # the first continues from its checkpoint, the second runs
    rows = json.loads((out / "tiny" / "rows.json").read_text())
    assert [r["status"] for r in rows] == ["done", "done"]
    assert [r["width"] for r in rows] == [4.0, 5.0] and rows[0]["n_grains"] < rows[1]["n_grains"]
    for r in rows:
        assert r["dim"] == 3 and r["name"].endswith(f"_w{r['width']:g}")
        assert r["times"][-1] >= r["t1_guess"]
        for k in ("v_inf", "h_measured", "s", "beta", "tan_theta_r", "t1_predicted", "t1_measured", "bagnold_alpha",
                  "v_surface_measured",
                  "base_slip", "I_steady"):
            assert r[k] is not None and math.isfinite(r[k]), (k, r[k])
        assert 0.4 < r["s"] < 0.7 and abs(r["h_measured"] / 0.1 - 4) < 1.5 and r["v_inf"] > 0
        assert r["t1_predicted"] > 0 and r["t1_measured"] > 0
    capsys.readouterr()
    assert study.main(["--summary", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert len(s["table"]) == 2 and all(e["n"] == 1 for e in s["table"])
    (lat,) = s["lateral"]
    assert lat["widths"] == [4.0, 5.0] and math.isfinite(lat["max_rel_dev_from_widest"]["v_inf"])
    assert "lateral size at h = 4 d" in capsys.readouterr().out


def test_power_law_fit_recovers_an_exponent_within_its_interval(study):
    rng = np.random.default_rng(1)
    h = np.repeat([1.2, 1.6, 2.4, 3.2, 4.8], 3)
    y = 0.7 * h**1.5 * np.exp(0.03 * rng.standard_normal(h.size))
    fit = study.fit_power_law(h, y)
    assert fit["ci"][0] < 1.5 < fit["ci"][1] and fit["ci"][1] - fit["ci"][0] < 0.2
    assert fit["prefactor"] == pytest.approx(0.7, rel=0.1) and fit["n"] == 15
    with pytest.raises(ValueError, match="need >= 3"):
        study.fit_power_law([1.0, 1.0, 1.0], [1.0, 2.0, 3.0])


PROTO = ["--youngs-modulus", "1e7", "--box-length", "8", "--seeds", "1"]
REPOSE = ["--group", "repose_tiny", "--repose-start", "18", "--repose-rate", "3"] + PROTO
DECEL = ["--group", "decel_tiny", "--t1-multiple", "3", "--bin-height", "0.5"] + PROTO


def test_protocol_groups_tilt_and_decelerate_stage_by_stage_and_summarise(study, tmp_path, capsys, monkeypatch):
    from warpgran.solver import SimulationError

    out = tmp_path / "t1_3d"
    arg = ["--out", str(out)]
    # call 1 sediments the layer (the first stage of a call always runs) and stops at the wall limit
    assert study.main(REPOSE + arg + ["--wall", "0"]) == 0
    (row,) = json.loads((out / "repose_tiny" / "rows.json").read_text())
    assert row["status"] == "incomplete" and "stage repose" in row["message"]
    rest = sorted((out / "rest").glob("*.npz"))
    assert len(rest) == 1 and row["rest"] == str(rest[0])
    assert study.main(REPOSE + arg) == 0  # the tilt protocol
    (row,) = json.loads((out / "repose_tiny" / "rows.json").read_text())
    repose = row
    assert row["status"] == "done" and row["protocol"] == "repose" and row["at_rest_end"]
    assert row["theta_start"] == 18.0 and row["rate"] == 3.0  # the command line's protocol reached the stage
    assert 20.0 < row["theta_static"] < 32.0 and 12.0 < row["theta_dynamic"] < row["theta_static"] - 2.0
    assert row["hysteresis"] == pytest.approx(row["theta_static"] - row["theta_dynamic"])
    assert "slopes" not in row and len(json.loads((out / "repose_tiny" / row["name"] / "repose.json").read_text())[
        "slopes"]) > 100  # the trace stays in the stage's file
    capsys.readouterr()
    assert study.main(REPOSE + ["--repose-rate", "1"] + arg) == 2  # not mixed with 3 deg/s
    assert "repose.json was written with" in capsys.readouterr().err

    # decel_tiny reuses the sedimented layer; a stage that fails stays failed (not redone) until its file is deleted
    def boom(*a, **k):
        raise SimulationError("overlap above 0.25 of the radius (test)")

    monkeypatch.setitem(study.STAGES, "accel", boom)
    assert study.main(DECEL + arg) == 1
    monkeypatch.undo()
    assert study.main(DECEL + arg) == 1
    (row,) = json.loads((out / "decel_tiny" / "rows.json").read_text())
    assert row["status"] == "failed" and "accel: overlap above" in row["message"]
    (out / "decel_tiny" / row["name"] / "accel.failed.json").unlink()
    assert study.main(DECEL + arg + ["--wall", "0"]) == 0  # the acceleration only: the wall is spent after it
    (row,) = json.loads((out / "decel_tiny" / "rows.json").read_text())
    assert row["status"] == "incomplete" and (out / "decel_tiny" / row["name"] / "flowing.npz").exists()
    assert study.main(DECEL + arg) == 0  # the deceleration, from the saved flowing state
    (row,) = json.loads((out / "decel_tiny" / "rows.json").read_text())
    assert sorted((out / "rest").glob("*.npz")) == rest
    assert row["status"] == "done" and row["stopped"] and row["all_at_rest"] and 0 < row["t_stop"] < 1.0
    assert row["v_surface_start"] > 1.0 and row["v_stop"] == pytest.approx(0.05 * row["v_surface_start"])
    assert len(row["stop_depth"]) >= 10 and row["rank_depth_stop"] < -0.8  # deeper bins stop first
    capsys.readouterr()
    assert study.main(["--summary"] + arg) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["table"] == [] and len(s["repose"]) == 1 and len(s["decel"]) == 1
    (rep,), (dec,) = s["repose"], s["decel"]
    assert rep["theta_sr"] == dict(n=1, mean=repose["theta_static"], std=None)
    assert rep["theta_r"]["mean"] == repose["theta_dynamic"] and rep["at_rest_end"] == 1
    assert dec["bottom_up"] and dec["stopped"] == 1 and dec["t_stop"]["mean"] == row["t_stop"]
    assert [f["mean"] for f in dec["stop_front"]] == row["stop_time"]
    text = capsys.readouterr().out
    assert f"theta_sr = {repose['theta_static']:.2f}" in text and "deeper bins stop first" in text
