"""studies/t1_3d.py (the 3D unsteady-flow study, issue 20) on its 'tiny' group on the CPU: two 3D chutes of a
couple of hundred softened spheres (E = 3e6 Pa, h = 4 d, 8 d long, 4 and 5 d wide, 25 deg) sedimented and flowed
for one guessed T1 (a batch per width), stopped by the wall limit and resumed from the checkpoint, analysed
(finite s, h, v_inf, mu(I), T1 measured and by Eq. 13), then summarised (lateral-size spread); and the power-law
fit of the exponents on synthetic data."""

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
