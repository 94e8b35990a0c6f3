"""The analysis of a T1 sweep (studies/t1_analysis.py) and the free-v_inf T1 fit it uses
(warpgran.theory.fit_exponential_t1_free), on synthetic data with known answers: T1 and v_inf from noisy
v(t); the power-law exponents with confidence intervals that cover the truth; the no-slip level of a
Bagnold profile; and a whole run analysed from files holding the theory's own solution (Eqs. 9-14), whose
measured T1, beta and h must come back as Eq. (13) and the inputs say."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from warpgran.studies import t1_analysis as ta
from warpgran.theory import FlowParams, fit_exponential_t1, fit_exponential_t1_free, solve, t1


def test_free_fit_recovers_t1_and_v_inf_from_noisy_data():
    rng = np.random.default_rng(7)
    T1, v_inf = 30.0, 5.0
    t = np.arange(0.0, 150.0, 0.5)
    hits = 0
    for _ in range(20):
        v = v_inf * (1 - np.exp(-t / T1)) + rng.normal(0, 0.05, t.size)
        f = fit_exponential_t1_free(t, v, t_min=0.25 * T1)
        assert f.t1 == pytest.approx(T1, rel=0.03)
        assert float(f.v_inf) == pytest.approx(v_inf, rel=0.005)
        assert float(f.amplitude) == pytest.approx(v_inf, rel=0.03)
        hits += abs(f.t1 - T1) < 2 * f.t1_err
        assert f.t_min >= 0.25 * T1 and f.t_max == t[-1] and f.n_samples == np.sum(t >= 0.25 * T1)
    assert hits >= 17  # the standard error is honest for white noise (~95 % within 2 sigma)


def test_free_fit_shares_t1_over_depths_with_a_v_inf_each():
    rng = np.random.default_rng(3)
    t = np.linspace(0, 100, 201)
    vi = np.array([1.0, 2.5, 4.0])
    V = vi[None, :] * (1 - np.exp(-t[:, None] / 20.0)) + rng.normal(0, 0.02, (t.size, 3))
    V[5, 1] = np.nan  # a missing sample is skipped
    f = fit_exponential_t1_free(t, V, t_min=5.0)
    assert f.t1 == pytest.approx(20.0, rel=0.02)
    assert np.allclose(f.v_inf, vi, rtol=0.01)


def test_late_mean_v_inf_biases_t1_low_where_the_free_fit_does_not():
    """A record 3 T1 long: v_inf fixed at the mean of its last 20 % (still 4 % below v_inf) gives a T1 too short."""
    t = np.linspace(0, 90.0, 361)
    v = 5.0 * (1 - np.exp(-t / 30.0))
    late = v[t >= 0.8 * t[-1]].mean()
    fixed = fit_exponential_t1(t, v, late, t_min=7.5)
    free = fit_exponential_t1_free(t, v, t_min=7.5)
    assert fixed.t1 < 0.9 * 30.0
    assert free.t1 == pytest.approx(30.0, rel=1e-6)


def test_free_fit_refuses_a_window_with_too_few_samples():
    with pytest.raises(ValueError, match="at least 4"):
        fit_exponential_t1_free(np.arange(10.0), np.arange(10.0), t_min=7.5)


def test_power_law_fit_recovers_exponents_with_ci_covering_truth():
    rng = np.random.default_rng(11)
    h, d, th = [], [], []
    for hd in (12, 16, 24, 32, 48, 64, 96):
        h.append(hd * 0.1), d.append(0.1), th.append(17.0)
    for hd in (48, 70, 96):
        for dd in (0.3, 1.0):
            h.append(hd * dd), d.append(dd), th.append(17.0)
    for dd in (0.1, 1.0):
        for a in (18, 20, 22, 25):
            h.append(48 * dd), d.append(dd), th.append(float(a))
    h, d, c = np.repeat(h, 3), np.repeat(d, 3), np.repeat(np.cos(np.radians(th)), 3)  # three seeds
    truth = dict(a=1.5, b=-1.0, c=-0.5)
    covered = {k: 0 for k in truth}
    for _ in range(20):
        T1 = 0.5 * h ** 1.5 / d * c ** -0.5 * np.exp(rng.normal(0, 0.04, h.size))
        fit = ta.fit_power_law(T1, h, d, c, level=0.95)
        assert fit["fitted"] == ["a", "b", "c"] and fit["dof"] == h.size - 4
        for k, v in truth.items():
            lo, hi = fit["ci"][k]
            assert lo < fit["exponents"][k] < hi
            covered[k] += lo <= v <= hi
        assert fit["exponents"]["a"] == pytest.approx(1.5, abs=0.05)
        assert fit["exponents"]["b"] == pytest.approx(-1.0, abs=0.05)
        assert fit["prefactor"] == pytest.approx(0.5, rel=0.3)
    assert all(n >= 16 for n in covered.values()), covered  # 95 % intervals: ~19 of 20


def test_power_law_leaves_out_a_variable_that_does_not_vary():
    h = np.array([1.2, 1.6, 2.4, 3.2, 4.8])
    fit = ta.fit_power_law(2.0 * h ** 1.5, h, np.full(5, 0.1), np.full(5, math.cos(0.3)))
    assert fit["fitted"] == ["a"] and fit["exponents"]["b"] is None and fit["exponents"]["c"] is None
    assert fit["exponents"]["a"] == pytest.approx(1.5, abs=1e-9)


def test_no_slip_level_recovers_h_of_a_bagnold_profile_above_the_glued_tops():
    d = 0.1
    H, glued = 4.72, 4.8  # the profile vanishes 0.8 d above the tops of the glued grains
    rng = np.random.default_rng(5)
    y = np.arange(-2.5, 52) * d
    v = 1.3 * (H ** 1.5 - np.clip(y, 0, H) ** 1.5) + rng.normal(0, 0.01, y.size)
    v[y < 0] = np.nan
    r = ta.no_slip_level(y, v, d=d, thickness=glued)
    assert r["h"] == pytest.approx(H, abs=0.05 * d)
    assert r["A"] == pytest.approx(1.3, rel=0.01)
    assert r["depth_range"] == pytest.approx([0.2, glued - d])


def test_analysis_options_reject_an_unknown_key():
    with pytest.raises(ValueError, match="steady_tolerance: unknown key"):
        ta.check_options({"steady_tolerance": 0.1})
    with pytest.raises(ValueError, match="core = "):
        ta.check_options({"core": [0.9, 0.1]})


def _theory_run(tmp_path, *, H=4.8, d=0.1, theta=22.0, theta_r=15.0, beta=0.8, s=0.8, every_t1=0.02,
                duration_t1=6.0, t1_nominal=None, startup_mu=None):
    """A run directory (summary.json, vbar.npz, profiles.h5 in warpgran.measure's layout) holding the
    series solution of Eqs. (9)-(14): v(y, t) from rest, N = s rho g cos(theta) y, tau from Eq. (5) with the
    discrete shear rate of the profiles, so that mu = tan(theta_r) + beta I holds at every bin. With
    ``startup_mu``, the profiles of t < 0.1 T1 carry tau = startup_mu N instead (a layer just released, whose
    stresses have not yet relaxed to the rheology)."""
    import h5py

    from warpgran import measure as ms
    from warpgran import profiles as pf

    rho, g = 2500.0, 9.81
    p = FlowParams.from_degrees(h=H, d=d, theta=theta, theta_r=theta_r, beta=beta, s=s, rho=rho, g=g)
    T1 = t1(p)
    sol = solve(p, t_min=0.0)
    dy = d
    depth = (np.arange(int(H / dy) + 4) + 0.5 - 3) * dy
    times = np.arange(0.0, duration_t1 * T1 + 1e-9, every_t1 * T1)
    inside = (depth > 0) & (depth < H)
    run = tmp_path / "runs" / "theory"
    run.mkdir(parents=True)
    base_level = 0.3
    Vp = np.where(times[:, None] > 0, sol.velocity(np.clip(depth, 0, H)[None, :], times[:, None]), 0.0)
    yb = np.linspace(0, H, 400)
    vbar = np.where(times > 0, sol.velocity(yb[None, :], times[:, None]).mean(axis=1), 0.0)
    with h5py.File(run / "profiles.h5", "w") as f:
        scene = {"gravity": {"g": g}, "material": {"youngs_modulus": 1e7}}
        grp = pf.create_group(f, "profiles", depth=depth, attrs=dict(dy=dy, n_above=3, d=d, rho=rho, dim=2,
                                                                       thickness_2d=d, base_level=base_level,
                                                                       scene=json.dumps(scene)))
        for k, tt in enumerate(times):
            v = np.where(inside, Vp[k], np.nan)
            N = np.where(inside, s * rho * g * math.cos(p.theta) * np.clip(depth, 0, None), np.nan)
            gd = np.full(depth.size, np.nan)
            gd[inside] = -np.gradient(v[inside], depth[inside])
            tau = math.tan(p.theta_r) * N + rho * beta * d * np.sqrt(np.clip(N, 0, None) / rho) * gd
            if startup_mu is not None and 0 < tt < 0.1 * T1:
                tau = startup_mu * N
            der = ms.derived_fields(depth, v, N, tau, d=d, rho=rho)
            prof = ms.Profile(time=float(tt), step=k, slope=theta, surface=base_level + H, base_level=base_level,
                              depth=depth, velocity=v, solid_fraction=np.where(inside, s, 0.0), normal_stress=N,
                              shear_stress=tau, normal_stress_kinetic=np.zeros(depth.size),
                              shear_stress_kinetic=np.zeros(depth.size), mass=np.ones(depth.size), d=d, rho=rho,
                              **der)
            pf.append(grp, prof)
    np.savez(run / "vbar.npz", times=times, vbar=vbar)
    T1n = t1_nominal or T1
    summary = dict(run_id="theory", status="done", message="", n_grains=100, steps=1000, wall_s=1.0, dt=1e-4,
                   device="cpu", case=dict(identity=dict(h=H / d, d=d, theta=theta, seed=1, youngs_modulus=1e7,
                                                         precision="float64", duration=times[-1], every=times[1],
                                                         scene="x.toml", length=None),
                                           groups=["theory", "variable h"], t1_nominal=T1n,
                                           duration_t1=duration_t1))
    (run / "summary.json").write_text(json.dumps(summary))
    return run, T1


def test_analyse_run_recovers_eq13_t1_beta_and_h_from_the_theorys_own_solution(tmp_path):
    run, T1 = _theory_run(tmp_path)
    row = ta.analyse_run(run, options={"mu_smooth": 1, "noslip_top": 0.5, "noslip_bottom": 0.0})
    assert row["steady"] and row["fitted"]
    assert row["beta"] == pytest.approx(0.8, rel=0.02)
    assert row["tan_theta_r"] == pytest.approx(math.tan(math.radians(15.0)), rel=0.02)
    assert row["beta_depth_averaged"] == pytest.approx(0.8, rel=0.02)
    assert row["mu_t_range"][0] >= 0.1 * T1 - 1e-9  # the mu(I) window starts at mu_t_min T1_nom
    assert row["s"] == pytest.approx(0.8)
    assert row["h_noslip"] == pytest.approx(4.8, abs=0.02)
    assert row["t1_predicted"] == pytest.approx(T1, rel=0.03)
    assert row["t1_measured"] == pytest.approx(T1, rel=0.03)  # the n > 1 modes have decayed after 0.25 T1
    assert row["ratio"] == pytest.approx(1.0, abs=0.04)
    assert row["ratio_depth_averaged"] == pytest.approx(1.0, abs=0.04)
    assert row["fit_t_min_s"] == pytest.approx(0.25 * row["t1_measured"], abs=0.02 * T1)
    assert row["t1_core"] == pytest.approx(T1, rel=0.05)
    assert len(row["t1_depth"]) > 30
    # the study's files: Fig. 6 reads the table, one point per group of the run
    study = ta.analyse_study(tmp_path, options={"mu_smooth": 1, "noslip_top": 0.5, "noslip_bottom": 0.0})
    assert study["n_fitted"] == 1 and study["collapse"]["within"] == 1.0
    pytest.importorskip("matplotlib")
    from warpgran.viz import figures

    paths = ta.write_results(study, tmp_path, command="warpgran study x.toml")
    pts = figures.read_study(paths["json"])
    assert [p["group"] for p in pts] == ["theory", "variable h"]
    assert pts[0]["t1_measured"] == pytest.approx(row["t1_measured"]) and paths["fig6"].stat().st_size > 0


def test_a_run_that_is_not_steady_is_reported_and_not_fitted(tmp_path):
    run, T1 = _theory_run(tmp_path, duration_t1=2.0)
    row = ta.analyse_run(run, options={"mu_smooth": 1})
    assert not row["steady"] and not row["fitted"] and row["t1_measured"] is None
    assert "not steady" in row["message"]
    study = ta.analyse_study(tmp_path)
    assert study["n_fitted"] == 0 and study["power_law"] is None
    md = ta.markdown(study, command="warpgran study x.toml", device="cpu", date="2026-12-18")
    assert "not steady" in md and "warpgran study x.toml" in md


QUARTZ = Path(__file__).resolve().parents[1] / "docs/results/t1_study_quartz_h100_2026-12-22/t1_study.json"


def test_a_study_split_in_two_parts_merges_back_to_the_same_fits(tmp_path):
    """The quartz study of 2026-12-22 (H100), its rows split into two files as two sessions would write them:
    the merge refits the collapse and the power law over both and finds what the whole study found."""
    whole = json.loads(QUARTZ.read_text())
    parts = []
    for k, rows in enumerate((whole["rows"][::2], whole["rows"][1::2])):
        p = tmp_path / f"part{k}.json"
        p.write_text(json.dumps(dict(whole, rows=rows)))
        parts.append(p)
    merged = ta.merge_studies(parts, name="quartz_gpu")
    assert merged["n_runs"] == whole["n_runs"] and merged["n_fitted"] == whole["n_fitted"] == 12
    assert merged["collapse"]["mean"] == pytest.approx(whole["collapse"]["mean"], rel=1e-12)
    for k in ("a", "b", "c"):
        assert merged["power_law"]["exponents"][k] == pytest.approx(whole["power_law"]["exponents"][k], rel=1e-9)
    # one part alone fits fewer runs, so its exponents differ: the merge did use both
    half = ta.merge_studies(parts[:1], name="half")
    assert half["n_fitted"] < 12


def test_merging_studies_analysed_differently_or_twice_fails_naming_the_file(tmp_path):
    whole = json.loads(QUARTZ.read_text())
    a, b, c = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "c.json"
    a.write_text(json.dumps(dict(whole, rows=whole["rows"][:3])))
    b.write_text(json.dumps(dict(whole, rows=whole["rows"][3:], options=dict(whole["options"], steady_tol=0.05))))
    c.write_text(json.dumps(dict(whole, rows=whole["rows"][2:4])))
    with pytest.raises(ValueError, match=r"b\.json: analysis options differ .*steady_tol"):
        ta.merge_studies([a, b], name="x")
    with pytest.raises(ValueError, match=r"c\.json: run .*_s3 is also in .*a\.json"):
        ta.merge_studies([a, c], name="x")
    # the quartz file predates mu_t_min (its mu(I) window began at t = 0): rows of today's default differ
    new = tmp_path / "new.json"
    new.write_text(json.dumps(dict(whole, rows=whole["rows"][3:], options=ta.check_options({}))))
    with pytest.raises(ValueError, match=r"new\.json: analysis options differ .*mu_t_min"):
        ta.merge_studies([a, new], name="x")


def test_the_merge_command_writes_the_merged_study(tmp_path):
    out = tmp_path / "merged"
    assert ta.main(["merge", str(QUARTZ), "--out", str(out), "--name", "quartz_all", "--device", "H100"]) == 0
    st = json.loads((out / "t1_study.json").read_text())
    assert st["name"] == "quartz_all" and st["n_fitted"] == 12
    assert "Collapse on Eq. (13)" in (out / "t1_study.md").read_text()


def test_the_first_instants_after_release_do_not_bias_beta(tmp_path):
    """A layer just released carries stresses that have not relaxed to mu(I) (here mu = tan(theta) = 0.40 at
    every depth for t < 0.1 T1, while I is already growing): left in the fit, those instants bias beta; the
    window from mu_t_min = 0.1 T1_nom leaves them out and recovers the rheology."""
    run, T1 = _theory_run(tmp_path, startup_mu=math.tan(math.radians(22.0)))
    kept = ta.analyse_run(run, options={"mu_smooth": 1, "noslip_top": 0.5, "noslip_bottom": 0.0})
    assert kept["beta"] == pytest.approx(0.8, rel=0.02)
    assert kept["beta_depth_averaged"] == pytest.approx(0.8, rel=0.02)
    biased = ta.analyse_run(run, options={"mu_smooth": 1, "noslip_top": 0.5, "noslip_bottom": 0.0,
                                          "mu_t_min": 0.0})
    assert abs(biased["beta_depth_averaged"] / 0.8 - 1) > 0.05


def test_a_layer_that_comes_to_rest_is_reported_at_rest_not_merely_unsteady(tmp_path):
    """Thin layers at 17 deg stop (h below h_stop: 6 of the quartz study's runs at h = 12-16 d): the row says
    so, and such a run is not fitted."""
    run, T1 = _theory_run(tmp_path)
    with np.load(run / "vbar.npz") as z:
        t, v = z["times"], z["vbar"]
    np.savez(run / "vbar.npz", times=t, vbar=np.where(t < 2 * T1, v, 0.0))  # stopped after 2 T1
    row = ta.analyse_run(run, options={"mu_smooth": 1, "noslip_top": 0.5, "noslip_bottom": 0.0})
    assert row["arrested"] and not row["steady"] and not row["fitted"]
    assert row["message"].startswith("at rest by t =")
    study = ta.analyse_study(tmp_path)
    assert study["n_arrested"] == 1
    assert "| at rest |" in ta.markdown(study, command="x", device="cpu", date="2026-12-22")


def test_h_stop_is_bracketed_by_the_layers_that_came_to_rest():
    """The quartz study's pattern at 17 deg (12 and 16 d all at rest, 24 d one run of three, 32 d none): h_stop
    lies above 16 d and at most at 32 d; a slope where nothing stopped is not listed."""
    def r(h, theta, seed, rest):
        return dict(status="done", d=0.1, theta=theta, h_d=h, seed=seed, arrested=rest)
    rows = [r(12, 17, k, True) for k in range(3)] + [r(16, 17, k, True) for k in range(3)]
    rows += [r(24, 17, 0, True), r(24, 17, 1, False), r(24, 17, 2, False)] + [r(32, 17, k, False) for k in range(3)]
    rows += [r(48, 18, k, False) for k in range(3)] + [dict(status="incomplete", d=0.1, theta=17, h_d=8)]
    (b,) = ta.h_stop_brackets(rows)
    assert (b["d"], b["theta"]) == (0.1, 17)
    assert b["at_rest"] == {"12": [3, 3], "16": [3, 3], "24": [1, 3], "32": [0, 3]}
    assert b["h_stop_above"] == 16 and b["h_stop_at_most"] == 32
    md = "\n".join(ta.h_stop_markdown(ta.h_stop_brackets(rows)))
    assert "## Layers at rest: h_stop" in md and "| 0.1 | 17 | 12: 3/3, 16: 3/3, 24: 1/3, 32: 0/3 | > 16, ≤ 32 |" in md
    assert ta.h_stop_markdown([]) == []
