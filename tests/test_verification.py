"""The engine against analytic and exact results (warpgran.verify): each row names the physical fact."""

import pytest

from warpgran import verify


@pytest.mark.parametrize("case", list(verify.CASES))
def test_verification_case(case, device):
    rows = verify.CASES[case](device=device)
    checked = [r for r in rows if not r["reported"]]
    assert checked, "a case must produce verified rows"
    for r in rows:  # a reported row has no reference and is never counted as passed
        assert (r["passed"] is None and r["analytic"] is None) if r["reported"] else isinstance(r["passed"], bool)
    failed = [r for r in checked if not r["passed"]]
    assert not failed, "\n".join(
        f"{r['case']}: simulated {r['simulated']:.6g}, analytic {r['analytic']:.6g}, error {r['rel_error']:.3g} "
        f"> {r['tolerance']:.3g}" for r in failed)


def test_paper_restitution_depends_on_speed_and_tends_to_one():
    e = verify.hertz_restitution_curve((1e-6, 1e-2, 1.0))
    assert e[0] > e[1] > e[2]
    assert e[0] > 0.95 and e[2] < 0.8


def test_float32_velocities_bias_free_flight_at_the_papers_time_step():
    """The fact behind float64 velocities in "mixed": at 9 m/s a float32 velocity moves in ulps of 9.5e-7 m/s and
    the paper's half kick g sin(17 deg) dt/2 = 6.3e-6 m/s rounds to 7 of them: the grain gains ~6.5 % too much."""
    gain, exact = verify.free_flight("float32")
    assert 0.03 < gain / exact - 1 < 0.1
    gain, exact = verify.free_flight("mixed")
    assert abs(gain / exact - 1) < 1e-6


def test_float32_scene_with_the_papers_time_step_warns_of_biased_kicks():
    """The bias above is announced: a float32 scene at the paper's dt on its 17 deg slope warns (the along-slope
    kick is resolved to 1 % only below ~1 m/s); mixed does not."""
    import warnings
    from pathlib import Path

    from warpgran import scene as sc
    from warpgran.model import make_model

    paper = sc.load(Path(verify.__file__).parent / "scenes" / "paper_fig4_accel.toml")
    assert paper.gravity.theta == 17.0
    with pytest.warns(UserWarning, match="rounding bias"):
        make_model(paper.replace(scene={"precision": "float32"}), radius=[0.05], fixed=[False])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        make_model(paper.replace(scene={"precision": "mixed"}), radius=[0.05], fixed=[False])


def test_damped_hertz_ode_reference_is_elastic_without_damping_and_kuwabara_kono_at_low_speed():
    """The reference of the paper-damping rows (contact.damped_hertz_restitution, scipy solve_ivp) on its own:
    e = 1 at gamma = 0, and 1 - e = a v^(1/5) at small speed with one constant a (Kuwabara-Kono scaling)."""
    from warpgran import contact as ct

    kw = dict(m_eff=0.5, r_eff=0.025, e_eff=7e9)
    assert ct.damped_hertz_restitution(gamma=0.0, v=1.0, **kw) == pytest.approx(1.0, abs=1e-8)
    a = [(1 - ct.damped_hertz_restitution(gamma=1e5, v=v, **kw)) / v**0.2 for v in (1e-7, 1e-6)]
    assert a[0] == pytest.approx(a[1], rel=2e-3)
