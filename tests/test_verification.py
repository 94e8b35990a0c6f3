"""The engine against analytic and exact results (warpgran.verify): each row names the physical fact."""

import pytest

from warpgran import verify


@pytest.mark.parametrize("case", list(verify.CASES))
def test_verification_case(case, device):
    rows = verify.CASES[case](device=device)
    assert rows, "a case must produce rows"
    failed = [r for r in rows if not r["passed"]]
    assert not failed, "\n".join(
        f"{r['case']}: simulated {r['simulated']:.6g}, analytic {r['analytic']:.6g}, error {r['rel_error']:.3g} "
        f"> {r['tolerance']:.3g}" for r in failed)


def test_paper_restitution_depends_on_speed_and_tends_to_one():
    e = verify.hertz_restitution_curve((1e-6, 1e-2, 1.0))
    assert e[0] > e[1] > e[2]
    assert e[0] > 0.95 and e[2] < 0.8
