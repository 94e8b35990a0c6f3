"""``warpgran.studies.paper_flow batch``: the paper's flow per seed (17 deg, then 0 deg) and steady runs at other
slopes in one batch, written so that ``summarize`` reads them (a tiny soft layer on the CPU)."""

import json

import numpy as np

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


def test_batch_runs_the_schedule_and_writes_what_summarize_reads(tmp_path):
    out = tmp_path / "pf"
    rc = paper_flow.main(["batch", "--out", str(out), "--h", "6", "--seeds", "1", "--steady", "18",
                          "--t-accel", "0.4", "--t-decel", "0.1", "--every", "0.05", "--youngs-modulus", "1e7"])
    assert rc == 0
    table = json.loads((out / "batch.json").read_text())
    assert [t["status"] for t in table] == ["done", "done"]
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
