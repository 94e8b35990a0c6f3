"""``warpgran.studies.paper_flow batch``: the paper's flow per seed (17 deg, then 0 deg) and steady runs at other
slopes in one batch, written so that ``summarize`` reads them (a tiny soft layer on the CPU)."""

import json

import numpy as np
import pytest

from warpgran import profiles as pf
from warpgran.studies import paper_flow


def test_batch_cases_switch_the_flows_to_the_flat_and_keep_the_steady_slopes(tmp_path):
    cases = paper_flow.batch_cases(seeds=[1, 2], steady=[18.0, 20.0], out=tmp_path, t_accel=160.0, t_decel=15.0)
    flows = [c for c in cases if c["name"].startswith("flow_")]
    steady = [c for c in cases if c["name"].startswith("steady_")]
    assert [c["seed"] for c in flows] == [1, 2] and [c["theta"] for c in steady] == [18.0, 20.0]
    assert all(c["duration"] == 175.0 and c["overrides"]["gravity"] == {"schedule": "step", "theta_end": 0.0,
                                                                          "t_switch": 160.0} for c in flows)
    assert all(c["duration"] == 160.0 and "overrides" not in c for c in steady)
    assert len({c["run_dir"] for c in cases}) == len(cases)


def test_tilt_cases_raise_a_resting_layer_and_lower_a_flowing_one_through_the_papers_angles(tmp_path):
    cases = paper_flow.batch_cases(seeds=[1], steady=[], out=tmp_path, tilt_rates=[0.1, 0.2], tilt_hold=120.0)
    up = [c for c in cases if c["name"].startswith("tiltup_")]
    down = [c for c in cases if c["name"].startswith("tiltdown_")]
    assert [c["overrides"]["gravity"]["ramp_rate"] for c in up] == [0.1, 0.2] and len(down) == 2
    assert up[0]["duration"] == pytest.approx(100.0) and down[1]["duration"] == pytest.approx(120.0 + 35.0)
    from warpgran.scene import slope_at

    for c in up + down:  # from 10 up to 20 deg, from 17 down to 10 deg: through theta_sr = 17 and theta_r = 14
        g = {"theta": c["theta"], **c["overrides"]["gravity"]}
        lo, hi = sorted((slope_at(g, 0.0), slope_at(g, c["duration"])))
        assert lo <= 14.0 and hi >= 17.0
    assert len({c["run_dir"] for c in cases}) == len(cases) == 5
    only_up = paper_flow.batch_cases(seeds=[], steady=[14.0], out=tmp_path, tilt_rates=[0.1, 0.2],
                                     tilt_directions=("up",))
    assert [c["name"].split("_")[0] for c in only_up] == ["steady", "tiltup", "tiltup"]
    with pytest.raises(ValueError, match="'up' and 'down'"):
        paper_flow.batch_cases(seeds=[1], steady=[], out=tmp_path, tilt_rates=[0.1], tilt_directions=("sideways",))
    # the checkpoint of 2026-12-24 (raised from 14 deg) continues under its own case names
    old = paper_flow.batch_cases(seeds=[1], steady=[], out=tmp_path, tilt_rates=[0.1], tilt_up_start=14.0)
    assert [c["name"] for c in old if c["name"].startswith("tiltup_")] == ["tiltup_h96_d0.1_th14_s1_r0.1_mixed"]


def test_the_tilt_protocol_reads_the_angles_where_the_layer_starts_and_stops_for_good():
    """v(t) of a layer raised at 0.1 deg/s that stays at rest until 17 deg, with an avalanche at 15 deg that stops
    again, then flows: theta_sr is where it starts for good (17 deg plus the time to reach the threshold); a flow
    lowered from 17 deg that stops at 14.5 deg: theta_r there. Both read from fixed ramps."""
    from warpgran import analysis as an

    d, g = 0.1, 9.81
    t = np.arange(0.0, 60.01, 0.5)
    th_up = 14.0 + 0.1 * t
    v_up = np.where(th_up > 17.0, 2.0 * (th_up - 17.0), 0.0) + np.where(np.abs(th_up - 15.0) < 0.1, 0.5, 0.0)
    up = an.tilt_summary(t, v_up, th_up, d=d, g=g)
    v_flow = an.V_FLOW * np.sqrt(g * d)
    assert up["direction"] == "up" and up["rate"] == pytest.approx(0.1)
    assert up["theta_start"] == pytest.approx(17.0 + v_flow / 2.0, abs=0.01)  # not the 15 deg avalanche
    t2 = np.arange(0.0, 100.01, 0.5)
    th_dn = np.where(t2 < 20.0, 17.0, np.maximum(10.0, 17.0 - 0.1 * (t2 - 20.0)))
    v_dn = np.clip(3.0 * (th_dn - 14.5), 0.0, None)
    dn = an.tilt_summary(t2, v_dn, th_dn, d=d, g=g, t_ramp=20.0)
    assert dn["direction"] == "down" and dn["theta_stop"] == pytest.approx(14.5, abs=0.01)
    never = an.tilt_summary(t2, np.full(t2.size, 3.0), th_dn, d=d, g=g, t_ramp=20.0)
    assert never["theta_stop"] is None and not never["reached"]
    rep = an.repose_from_tilts([dict(up, rate=0.2, theta_start=17.5), up, dn])
    assert rep["theta_static"] == up["theta_start"] and rep["theta_static_rate"] == pytest.approx(0.1)
    assert rep["theta_dynamic"] == pytest.approx(14.5, abs=0.01) and set(rep["by_rate"]["up"]) == {"0.1", "0.2"}
    rows = [r for r in an.paper_table({}, repose=rep).splitlines() if r.startswith("| theta_")]
    assert len(rows) == 2 and all("fixed ramp of the slope at 0.1 deg/s" in r for r in rows)
    assert "| 14.5 " in rows[1] and "not measured" not in "".join(rows)


def test_batch_runs_the_schedule_and_writes_what_summarize_reads(tmp_path):
    out = tmp_path / "pf"
    rc = paper_flow.main(["batch", "--out", str(out), "--h", "6", "--seeds", "1", "--steady", "18",
                          "--t-accel", "0.4", "--t-decel", "0.1", "--every", "0.05", "--youngs-modulus", "1e7",
                          "--tilt-rates", "30", "--tilt-hold", "0.1"])
    assert rc == 0
    table = json.loads((out / "batch.json").read_text())
    assert [t["status"] for t in table] == ["done"] * 4
    # the tilt runs follow their ramps (30 deg/s: 10 -> 20 deg in 0.33 s; 17 deg for 0.1 s, then down to 10)
    up = pf.read_profiles(out / table[2]["name"] / "profiles.h5")
    down = pf.read_profiles(out / table[3]["name"] / "profiles.h5")
    assert table[2]["name"].startswith("tiltup_") and table[3]["name"].startswith("tiltdown_")
    su, sd = np.asarray(up["slope"]), np.asarray(down["slope"])
    assert su[0] == paper_flow.TILT_UP[0] == 10.0 and su[-1] > 17.0 and np.all(np.diff(su) > 0)
    assert sd[0] == 17.0 and sd[-1] < 14.0 and np.all(np.diff(sd) <= 0)
    for k in (2, 3):
        assert paper_flow.main(["summarize", str(out / table[k]["name"] / "profiles.h5"),
                                "--out", str(tmp_path / f"tilt{k}.json")]) == 0
    tilts = [json.loads((tmp_path / f"tilt{k}.json").read_text())["tilt"] for k in (2, 3)]
    assert [t["direction"] for t in tilts] == ["up", "down"] and all(t["rate"] > 20 for t in tilts)
    assert paper_flow.main(["repose", str(tmp_path / "tilt2.json"), str(tmp_path / "tilt3.json"),
                            "--out", str(tmp_path / "repose.json")]) == 0
    rep = json.loads((tmp_path / "repose.json").read_text())
    assert set(rep["by_rate"]) == {"up", "down"}
    flow = out / table[0]["name"]
    r = pf.read_profiles(flow / "profiles.h5")
    t, slope = np.asarray(r["time"]), np.asarray(r["slope"])
    assert np.all(slope[t < 0.4 - 1e-9] == 17.0) and np.all(slope[t > 0.4 + 1e-3] == 0.0) and t[-1] >= 0.5 - 1e-9
    assert np.all(np.asarray(r["n_samples"])[1:] >= 1)  # time averages of the interval's chunk samples
    meta = json.loads((flow / "profiles.json").read_text())
    assert meta["status"] == "done" and meta["mean_velocity_file"] == "vbar.npz" and "times" not in meta  # v(t) once
    with np.load(flow / "vbar.npz") as z:
        assert len(z["times"]) == len(z["vbar"]) > 5
    st = pf.read_profiles(out / table[1]["name"] / "profiles.h5")
    assert np.all(np.asarray(st["slope"]) == 18.0)
    assert paper_flow.main(["summarize", str(flow / "profiles.h5"), "--out", str(tmp_path / "s.json")]) == 0
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["theta"] == 17.0 and s["source"]["mean_velocity"].endswith("vbar.npz")
