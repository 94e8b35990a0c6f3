"""Estimators and run summaries (warpgran.analysis) on synthetic data with known answers (no Warp, fast)."""

import math

import numpy as np
import pytest

from warpgran import analysis as an
from warpgran import profiles as pf
from warpgran.theory import FlowParams, fit_exponential_t1_per_depth, solve, t1

TAN_R, BETA = 0.26, 1.35


def _transient(*, n_depth=20, n_t=40, noise=0.01, seed=0, early_bias=0.0):
    """mu(t, y) = tan_r + beta I(t, y) + noise, I rising from 0 to ~0.05 along an acceleration; the first
    10% of the instants are shifted by ``early_bias`` (a start that is not on the liquid branch)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.05, 3.0, n_t)
    depth = np.linspace(0.2, 2.0, n_depth)
    I = 0.05 * (1 - np.exp(-t[:, None] / 1.0)) * (1 + 0.1 * np.sin(depth))[None, :]
    mu = TAN_R + BETA * I + noise * rng.normal(size=I.shape)
    mu[t < 0.1 * 3.0] += early_bias
    return I, mu, depth, t


def test_per_depth_fit_recovers_the_line_and_reports_the_slope_intercept_anticorrelation():
    I, mu, depth, t = _transient()
    f = an.fit_mu_of_I(I, mu, depth, mode="per_depth", time=t)
    assert f.mode == "per_depth" and f.n_depths == 20 and f.n_points == I.size
    assert f.tan_theta_r == pytest.approx(TAN_R, abs=3 * f.tan_theta_r_sem)
    assert f.beta == pytest.approx(BETA, abs=3 * f.beta_sem)
    assert f.beta_err == pytest.approx(f.beta_sem * math.sqrt(20))
    # a line through I > 0 only: noise that raises the slope lowers the intercept
    assert f.correlation < -0.5 and f.fit_correlation < -0.5
    assert f.covariance[0, 1] < 0
    # the per-line correlation of a straight-line fit is -<I>/sqrt(<I^2>) (depth 0 as the example)
    x = I[:, 0]
    assert f.fit_correlation == pytest.approx(-x.mean() / math.sqrt(np.mean(x**2)), abs=0.02)
    d = f.as_dict()
    assert d["mode"] == "per_depth" and len(d["per_depth"]) == 20 and d["correlation"] == f.correlation


def test_excluding_early_instants_removes_a_start_off_the_liquid_branch():
    I, mu, depth, t = _transient(early_bias=0.05)
    biased = an.fit_mu_of_I(I, mu, depth, mode="per_depth", time=t)
    clean = an.fit_mu_of_I(I, mu, depth, mode="per_depth", time=t, t_min=0.3)
    assert abs(biased.beta - BETA) > 5 * biased.beta_sem
    assert clean.beta == pytest.approx(BETA, abs=3 * clean.beta_sem)
    assert clean.t_min == 0.3 and clean.n_points < biased.n_points


def test_depth_averaged_fit_has_one_point_per_instant_and_pooled_fit_all_points():
    I, mu, depth, t = _transient(noise=0.005)
    da = an.fit_mu_of_I(I, mu, depth, mode="depth_averaged", time=t, depth_range=(0.5, 1.5))
    assert da.n_points == len(t) and da.n_depths == int(np.sum((depth >= 0.5) & (depth <= 1.5)))
    np.testing.assert_allclose(da.inertial_number, I[:, (depth >= 0.5) & (depth <= 1.5)].mean(axis=1))
    assert da.tan_theta_r == pytest.approx(TAN_R, abs=4 * da.tan_theta_r_err)
    assert da.beta == pytest.approx(BETA, abs=4 * da.beta_err)
    po = an.fit_mu_of_I(I, mu, depth, mode="pooled", time=t)
    assert po.n_points == I.size and po.beta == pytest.approx(BETA, abs=4 * po.beta_err)
    assert po.beta_err < da.beta_err  # more (correlated) points: a smaller, optimistic error
    with pytest.raises(ValueError, match="per_depth, depth_averaged, pooled, steady"):
        an.fit_mu_of_I(I, mu, depth, mode="core")


def test_steady_mode_needs_two_slopes_and_recovers_the_line():
    with pytest.raises(ValueError, match="degenerate"):
        an.fit_mu_of_I_steady([17.0], [0.041])
    theta = np.array([17.0, 18.0, 19.0, 20.0])
    tan_r = math.tan(math.radians(14.0))
    I = (np.tan(np.radians(theta)) - tan_r) / BETA
    f = an.fit_mu_of_I_steady(theta, I)
    assert f.mode == "steady" and f.n_points == 4
    assert f.tan_theta_r == pytest.approx(tan_r, abs=1e-12) and f.beta == pytest.approx(BETA, rel=1e-10)


def test_beta_from_t1_inverts_eq13():
    p = FlowParams.from_degrees(h=9.6, d=0.1, theta=17.0, theta_r=14.0, beta=1.35, s=0.8)
    T = t1(p)
    b = an.beta_from_t1(T, h=9.6, d=0.1, theta=17.0, s=0.8, t1_err=0.02 * T, h_err=0.01 * 9.6)
    assert b["beta"] == pytest.approx(1.35, rel=1e-12)
    assert b["beta_err"] == pytest.approx(1.35 * math.hypot(0.02, 0.015), rel=1e-12)
    # T1 ~ h^1.5 / beta: a thinner no-slip depth for the same T1 means a smaller beta
    assert an.beta_from_t1(T, h=9.0, d=0.1, theta=17.0, s=0.8)["beta"] == pytest.approx(1.35 * (9.0 / 9.6) ** 1.5)


@pytest.mark.parametrize("alpha", [1.5, 1.2])
def test_bagnold_fit_recovers_exponent_and_no_slip_depth_from_noisy_data(alpha):
    rng = np.random.default_rng(4)
    d, h, H, A = 0.1, 9.6, 9.4, 0.7
    depth = (np.arange(-2, 48) + 0.5) * 0.2
    v = A * an.bagnold_shape(depth, H, alpha)
    v_s = A * H**alpha
    noisy = v + 0.005 * v_s * rng.normal(size=v.size)
    f = an.bagnold_fit(depth, noisy, thickness=h, d=d, inertial_number=np.full(depth.size, 0.04))
    assert f["alpha"] == pytest.approx(alpha, abs=max(3 * f["alpha_err"], 1e-3)) and f["alpha_err"] < 0.05
    assert f["H"] == pytest.approx(H, abs=max(3 * f["H_err"], 1e-3))
    assert f["rms_dev"] == pytest.approx(0.005, rel=0.3)  # the noise, normalised by the surface velocity
    assert f["bulk"] == [1.0, pytest.approx(h - 2 * d)]
    assert f["I_mean"] == pytest.approx(0.04) and f["I_std"] == 0.0
    # a Bagnold shape with the wrong exponent: the rms deviation says so, it does not diverge at the base
    lin = A * (H - depth) * H**0.5
    g = an.bagnold_fit(depth, lin, thickness=h, d=d)
    assert g["alpha"] == pytest.approx(1.0, abs=1e-3) and g["rms_dev"] < 1e-6


def test_t1_fit_with_free_final_velocity_recovers_T1_and_v_inf_from_noisy_data():
    rng = np.random.default_rng(7)
    T1, t = 33.0, np.arange(0.0, 160.0, 1.0)
    v_inf = np.array([20.0, 12.0, 3.0])
    v = v_inf[None, :] * (1 - np.exp(-t[:, None] / T1)) + 0.1 * rng.normal(size=(t.size, 3))
    f = an.fit_t1(t, v[:, 0], t_min=8.0, t_max=160.0)
    assert f["v_inf_free"] and f["t_min"] == 8.0 and f["t_max"] == 159.0
    assert f["t1"] == pytest.approx(T1, abs=3 * f["t1_err"]) and f["t1_err"] < 1.0
    assert f["v_inf"] == pytest.approx(20.0, abs=3 * f["v_inf_err"])
    per = fit_exponential_t1_per_depth(t, v, None, t_min=8.0)
    assert np.all(np.abs(per["t1"] - T1) < 3 * per["t1_err"])
    assert np.all(np.abs(per["v_inf"] - v_inf) < 3 * per["v_inf_err"])
    # a wrong fixed v_inf (5% low) biases T1; leaving it free does not
    low = an.fit_t1(t, v[:, 0], t_min=8.0, t_max=160.0, v_inf=19.0)
    assert abs(low["t1"] - T1) > 5 * f["t1_err"]


def test_breathing_period_and_window_of_whole_periods():
    t = np.arange(0.0, 40.0, 0.5)
    x = 1.0 + 0.2 * np.sin(2 * math.pi * t / 3.0) + 0.01 * t
    P = an.breathing_period(t, x)
    assert P == pytest.approx(3.0, rel=0.05)
    w0, w1, n = an.whole_periods_window(10.0, 39.5, P)
    assert n == 9 and w1 == 39.5 and w0 == pytest.approx(39.5 - 9 * P)
    # noise without an oscillation: no period, the whole window
    assert an.breathing_period(t, 1.0 + 0.01 * t + 0.05 * np.random.default_rng(1).normal(size=t.size)) is None
    assert an.whole_periods_window(10.0, 39.5, None) == (10.0, 39.5, None)


def _synthetic_run(breathing=0.1, period=3.0):
    """Profiles of the paper's flow (h = 96 d, 17 deg) from Eq. 11, every 1 s for 160 s, with mu = tan_r + beta I
    exactly in every bin and a normal stress that breathes by +/- ``breathing`` with ``period`` [s]."""
    d, h, rho, g, s, theta = 0.1, 9.6, 2500.0, 9.81, 0.8, 17.0
    p = FlowParams.from_degrees(h=h, d=d, theta=theta, theta_r=math.degrees(math.atan(TAN_R)), beta=BETA, s=s, g=g)
    sol = solve(p, tol=1e-5)
    dy = 2 * d
    depth = (np.arange(-2, 48) + 0.5) * dy
    inside = (depth > 0) & (depth < h)
    sf = np.where(inside, s, 0.0)
    out = []
    for tt in np.arange(0.0, 161.0, 1.0):
        v = np.where(inside, sol.velocity(np.clip(depth, 0, h), tt), np.nan)
        lit = pf.weight_above(depth, sf, rho=rho, g=g, theta_deg=theta)
        N = np.where(inside, lit * (1 + breathing * math.sin(2 * math.pi * tt / period)), 0.0)
        I = pf.derived_fields(depth, v, N, np.zeros_like(N), d=d, rho=rho)["inertial_number"]
        tau = np.where(inside, (TAN_R + BETA * np.nan_to_num(I)) * N, 0.0)
        der = pf.derived_fields(depth, v, N, tau, d=d, rho=rho)
        zero = np.zeros_like(depth)
        out.append(pf.Profile(time=float(tt), step=int(tt * 1000), slope=theta, surface=h, base_level=0.0, depth=depth,
                              velocity=v, solid_fraction=sf, normal_stress=N, shear_stress=tau,
                              normal_stress_kinetic=zero, shear_stress_kinetic=zero, mass=sf * dy, d=d, rho=rho,
                              n_samples=100, sample_every=2289, **der))
    return out, p


@pytest.fixture(scope="module")
def synthetic():
    profiles, p = _synthetic_run()
    return profiles, p, an.summarize_run(profiles, label="synthetic")


def test_summary_of_a_synthetic_paper_run_recovers_its_rheology_T1_and_steady_state(synthetic):
    profiles, p, sm = synthetic
    assert sm["format"] == an.SUMMARY_FORMAT and sm["n_profiles"] == 161 and sm["sampling"]["n_samples"] == 100
    assert sm["t1"]["t1"] == pytest.approx(t1(p), rel=0.03) and sm["t1"]["v_inf_free"]
    assert sm["t1"]["t_min"] == pytest.approx(0.25 * t1(p), abs=1.5)  # the stated window
    assert sm["t1_per_depth"]["median"] == pytest.approx(t1(p), rel=0.05)
    mu = sm["mu_of_I"]
    for mode in ("per_depth", "depth_averaged", "pooled"):
        assert mu[mode]["tan_theta_r"] == pytest.approx(TAN_R, abs=2e-3), mode
        assert mu[mode]["beta"] == pytest.approx(BETA, rel=0.02), mode
        assert mu[mode]["t_min"] == pytest.approx(0.1 * sm["t1"]["t1"])
    assert mu["beta_from_t1"]["beta"] == pytest.approx(BETA, rel=0.05)
    st = sm["steady"]
    assert st["breathing_period"] == pytest.approx(3.0, rel=0.05) and st["n_periods"] >= 10
    assert st["N_over_weight"] == pytest.approx(1.0, abs=0.005)  # over whole periods of the +/-10 % breathing
    assert st["s"] == pytest.approx(0.8) and st["mu_inf"] == pytest.approx(math.tan(math.radians(17.0)), rel=0.02)
    I_inf = (math.tan(math.radians(17.0)) - TAN_R) / BETA
    assert st["I_inf"] == pytest.approx(I_inf, rel=0.03)
    bag = sm["bagnold"]
    assert bag["alpha"] == pytest.approx(1.5, abs=0.05) and bag["H"] == pytest.approx(9.6, abs=0.2)
    assert bag["rms_dev"] < 0.01 and st["v_surface"] == pytest.approx(bag["v_surface"])
    assert st["reached"] and abs(st["v_rise"]) < 0.02  # 4.8 T1: the last quarter is steady
    assert sm["notes"] == []


def test_a_record_that_ends_before_the_steady_state_says_so(synthetic):
    """The card's run of 2026-12-22 stopped at t = 99 s = 3.1 T1: over its last quarter the theory's mean
    velocity still rises by ~6 %; the summary and the paper table must say the window is not steady (I_inf is
    then a lower bound), not report it as the steady I_inf."""
    profiles, p, _ = synthetic
    sm = an.summarize_run([q for q in profiles if q.time <= 99.0], label="cut")
    st = sm["steady"]
    assert not st["reached"] and 0.03 < st["v_rise"] < 0.12
    assert any("not steady" in n for n in sm["notes"])
    I_inf = (math.tan(math.radians(17.0)) - TAN_R) / BETA
    assert st["I_inf"] < 0.97 * I_inf  # below the steady value
    row = next(r for r in an.paper_table(sm).splitlines() if r.startswith("| I_inf"))
    assert "NOT STEADY" in row and "lower bound" in row
    # the four-slope estimator built from such windows says so too
    other = dict(sm, theta=18.0)
    est = an.steady_estimator([sm, other])
    assert est["not_steady"] == [17.0, 18.0]
    beta_row = next(r for r in an.paper_table(sm, steady=est).splitlines() if "steady (2 slopes)" in r)
    assert "NOT STEADY at 17, 18 deg" in beta_row


def test_seed_combination_and_the_paper_table(synthetic, tmp_path):
    import copy

    a = synthetic[2]
    b = copy.deepcopy(a)  # a second "seed": other numbers in the same structure
    b["mu_of_I"]["per_depth"]["beta"] *= 1.1
    b["t1"]["t1"] += 2.0
    both = an.combine_seeds([a, b])
    assert both["n_seeds"] == 2
    x = both["mu_of_I"]["per_depth"]["beta"]
    assert x["mean"] == pytest.approx(0.5 * (a["mu_of_I"]["per_depth"]["beta"] + b["mu_of_I"]["per_depth"]["beta"]))
    assert x["std"] == pytest.approx(np.std([a["mu_of_I"]["per_depth"]["beta"], b["mu_of_I"]["per_depth"]["beta"]],
                                            ddof=1)) and x["n"] == 2
    assert both["t1"]["t1"]["std"] == pytest.approx(math.sqrt(2.0)) and both["steady"]["s"]["std"] == 0.0
    assert both["bagnold"]["depth"]["n"] == 2  # equal-length lists element-wise
    path = an.write_summary(tmp_path / "s.json", both)
    assert path.read_text().count("NaN") == 0
    steady = {"tan_theta_r": 0.25, "tan_theta_r_err": 0.01, "beta": 1.3, "beta_err": 0.1, "slopes": [17, 18, 19, 20]}
    table = an.paper_table(both, steady=steady, repose={"theta_static": 16.5})
    lines = table.strip().splitlines()
    assert lines[0].startswith("| quantity | paper | measured")
    for paper_number in ("0.26 +/- 0.01", "1.35 +/- 0.08", "0.041", "0.8", "33", "17", "14"):
        assert paper_number in table
    assert "(the paper's Fig. 3b estimator)" in table and "std over 2 seeds" in table
    theta_r_row = next(r for r in lines if r.startswith("| theta_r [deg]"))
    assert "not measured" in theta_r_row  # no tilt-down result given
    sr = next(r for r in lines if r.startswith("| theta_sr [deg]"))
    assert "16.5" in sr and "-0.5" in sr


def test_a_flow_stopping_on_the_flat_gives_back_its_yield_friction_its_stop_times_and_stops_from_the_bottom_up():
    """Time-averaged profiles (0.5 s) of a flow on the flat after the switch at 160 s that follows Eq. 11b to first
    order, v = max(0, v0(y) exp(-t/T1) - g tan(theta_r) t) with v0 the Bagnold profile: the deceleration summary
    recovers tan(theta_r) from the per-depth decelerations, the stop times it predicts, the order of the stops
    (deeper first), and leaves out the profile whose interval straddles the switch."""
    d, h, g, T1, tan_r = 0.1, 9.6, 9.81, 33.0, 0.262
    dy = 2 * d
    depth = (np.arange(-2, 48) + 0.5) * dy
    inside = (depth > 0) & (depth < h)
    v0 = np.where(inside, 16.0 * (1.0 - (np.clip(depth, 0, h) / h) ** 1.5), np.nan)
    dt, every, n = 1e-3, 10, 51  # 50 x 10 steps of 1 ms: 0.5 s per profile
    zero = np.zeros_like(depth)
    out = []
    for t_end in np.arange(158.0, 170.01, 0.5):
        tm = t_end - 0.5 * (n - 1) * every * dt  # the mean time of the samples
        tt = max(0.0, tm - 160.0)
        v = np.where(inside, np.maximum(0.0, v0 * math.exp(-tt / T1) - g * tan_r * tt), np.nan)
        out.append(pf.Profile(time=float(t_end), step=int(round(t_end / dt)), slope=17.0 if t_end <= 160.0 else 0.0,
                              surface=h, base_level=0.0, depth=depth, velocity=v, solid_fraction=np.where(inside, 0.8, 0),
                              normal_stress=zero, shear_stress=zero, normal_stress_kinetic=zero,
                              shear_stress_kinetic=zero, shear_rate=zero, inertial_number=zero, friction=zero,
                              mass=np.where(inside, 1.0, 0.0), d=d, n_samples=n, sample_every=every))
    dec = an.deceleration_summary(out, t_switch=160.0, t1=T1, tan_theta_r=tan_r)
    assert dec["theta"] == 0.0 and dec["v0_surface"] == pytest.approx(v0[np.argmax(depth > 0)])
    fo = dec["first_order"]
    assert fo["n_depths"] >= 20 and fo["tan_theta_r"] == pytest.approx(tan_r, rel=0.01)
    assert dec["predicted_t_stop"]["stop_over_predicted"] == pytest.approx(1.0, abs=0.03)
    surface_pred = dec["predicted_t_stop"]["t_stop"][int(np.argmax(np.asarray(dec["stop"]["depth"]) > 0))]
    assert dec["stop"]["t_stop_surface_interpolated"] == pytest.approx(surface_pred, rel=0.03)
    assert dec["stop"]["rank_corr"] == pytest.approx(-1.0)  # the deeper bins stop first, in strict order
    assert -1.0 < dec["stop"]["rank_corr_profiles"] < -0.9  # the 0.5 s profiles tie neighbouring bins
    from scipy.optimize import brentq

    vs0 = dec["v0_surface"]
    surface_zero = brentq(lambda t: vs0 * math.exp(-t / T1) - g * tan_r * t, 0.0, 10.0)
    assert surface_pred < dec["t_stop_mean"] <= surface_zero + 0.25  # the mean reaches 1 % of v0 as the top stops
    # the profile ending at 160.25 s averages 159.75-160.25 s: neither the flow at the switch nor the deceleration
    with pytest.raises(ValueError, match="wholly after"):
        an.deceleration_summary(out[:6], t_switch=160.0, t1=T1)


def test_two_sets_of_seeds_differ_by_the_difference_of_their_means_in_welch_standard_errors():
    """compare_seed_sets: float64 against mixed, say. A shift of T1 by 2 s between sets of 4 seeds with a seed
    spread of 1 s is 2 / sqrt(1/4 + 1/4) = 2.83 standard errors; a quantity only one set has is left out."""
    rng = np.random.default_rng(3)
    base = rng.normal(size=4)
    base = (base - base.mean()) / base.std(ddof=1)  # mean 0, std 1 exactly
    a = an.combine_seeds([{"t1": {"t1": 35.0 + x}, "steady": {"I_inf": 0.03}} for x in base])
    b = an.combine_seeds([{"t1": {"t1": 33.0 + x}} for x in base[::-1]])
    rows = an.compare_seed_sets(a, b)
    assert [r["key"] for r in rows] == ["t1.t1"]
    r = rows[0]
    assert r["diff"] == pytest.approx(2.0) and r["diff_se"] == pytest.approx(math.sqrt(0.5))
    assert r["z"] == pytest.approx(2.0 / math.sqrt(0.5)) and r["rel"] == pytest.approx(2.0 / 33.0)
    table = an.compare_table(rows, names=("float64", "mixed"))
    assert "| float64 - mixed |" in table and "+2 +/- 0.71" in table


def test_a_layer_that_flows_as_its_ramp_begins_bounds_theta_sr_instead_of_locating_it():
    """The layer of the card's float64 run of 2026-12-24 crept at 0.3 m/s within a second of being released at 14
    deg: a ramp that starts past theta_sr does not measure it. tilt_summary says so (at_start, theta_bound), and
    the table gives theta_sr <= 14, not 14; a later crossing still locates the angle."""
    d, g = 0.1, 9.81
    t = np.arange(0.0, 60.01, 1.0)
    th = 14.0 + 0.1 * t
    v = 0.3 + 0.2 * np.sin(t) + np.clip(th - 15.0, 0.0, None)  # above 0.1 sqrt(g d) = 0.099 m/s from t = 1 s
    v[0] = 0.0  # released from rest
    up = an.tilt_summary(t, v, th, d=d, g=g)
    assert up["reached"] and up["at_start"] and up["theta_start"] is None and up["theta_bound"] == 14.0
    rep = an.repose_from_tilts([up])
    assert rep["theta_static"] is None and rep["theta_static_bound"] == 14.0
    row = [r for r in an.paper_table({}, repose=rep).splitlines() if r.startswith("| theta_sr")][0]
    assert "| <= 14 |" in row and "at_start" in row
    late = an.tilt_summary(t, np.where(th > 17.0, 2.0 * (th - 17.0), 0.0), th, d=d, g=g)
    assert not late["at_start"] and late["theta_start"] == pytest.approx(17.05, abs=0.01)


def test_tilt_thresholds_on_the_inertial_number_find_where_a_bagnold_flow_reaches_that_I():
    """A thick layer (h = 9.6 m, s = 0.8) raised at 0.1 deg/s whose mean velocity is that of the Bagnold flow of
    I = 2e-3 (theta - 15 deg) / deg past 15 deg: it crosses I = 1e-3 at 15.5 deg and I = 1e-2 at 20 deg, while
    0.1 sqrt(g d) (I ~ 3e-4 here) is crossed at 15.15 deg. v-bar of Eq. 11a's steady term: (2/5) I sqrt(s g cos)
    h^1.5 / d."""
    d, g, h, s = 0.1, 9.81, 9.6, 0.8
    assert an.bagnold_mean_velocity(1e-3, h=h, d=d, s=s, g=g, theta=14.0) == pytest.approx(
        0.4 * 1e-3 * math.sqrt(s * g * math.cos(math.radians(14.0))) * h**1.5 / d)
    t = np.arange(0.0, 80.01, 0.5)
    th = 14.0 + 0.1 * t
    i_of_t = np.clip(2e-3 * (th - 15.0), 0.0, None)
    v = an.bagnold_mean_velocity(i_of_t, h=h, d=d, s=s, g=g, theta=th)
    up = an.tilt_summary(t, v, th, d=d, g=g, h=h, s=s)
    by = up["by_inertial_number"]
    assert by["0.001"]["theta"] == pytest.approx(15.5, abs=1e-6) and not by["0.001"]["at_start"]
    assert by["0.01"]["theta"] == pytest.approx(20.0, abs=1e-6)
    i_v = an.V_FLOW * math.sqrt(g * d) / an.bagnold_mean_velocity(1.0, h=h, d=d, s=s, g=g, theta=15.15)
    assert 2e-4 < i_v < 4e-4 and up["theta_start"] == pytest.approx(15.0 + i_v / 2e-3, abs=0.01)
    assert "by_inertial_number" not in an.tilt_summary(t, v, th, d=d, g=g)  # without h and s: the velocity alone
