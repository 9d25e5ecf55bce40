"""The thesis constraint forms produce the data whose cone/row equals the printed inequality."""

import forms
import numpy as np
import pytest
from conic_reference import conic_reference

from gpsafe.control import LinearConstraint, SafetyFilter, Slack

rng = np.random.default_rng(11)


def _cone_value(cone, u):
    a, b, M, c = cone
    return a + b @ u - np.linalg.norm(M @ u + c)


def test_gain_fault_cone_is_5_21():
    for _ in range(50):
        b, th, v = rng.normal(size=2), rng.uniform(0.4, 1, 2), rng.uniform(0, 0.5, 2)
        a, mh, sh, psi, u = rng.normal(), rng.normal(), rng.uniform(), 0.5, rng.normal(size=2)
        cone = forms.gain_fault_cone(a, b, th, v, mh, sh, psi)
        printed = (
            a
            + b @ np.diag(th) @ u
            + mh
            - psi * sh
            - np.linalg.norm(b) * np.linalg.norm(np.diag(v), 2) * np.linalg.norm(u)
        )
        assert _cone_value(cone, u) == pytest.approx(printed)


def test_egp_cone_is_6_19_and_6_30():
    for _ in range(50):
        b, bh, k = rng.normal(size=2), rng.normal(size=2), rng.uniform(0, 1, 2)
        a, mf, sf, cx, u = rng.normal(), rng.normal(), rng.uniform(), rng.uniform(), rng.normal(size=2)
        cone = forms.egp_cone(a, b, mf, sf, 1.5, bh, k, 0.1, cx)
        printed = a + mf - 1.5 * sf + (b + bh) @ u - cx - 0.1 * np.linalg.norm(k * u)
        assert _cone_value(cone, u) == pytest.approx(printed)


def test_joint_cone_is_psi_norm_sigma_half():
    for _ in range(50):
        R = rng.normal(size=(3, 3))
        S = R @ R.T
        mu, b, u, a = rng.normal(size=3), rng.normal(size=2), rng.normal(size=2), rng.normal()
        cone = forms.joint_cone(a, b, mu, S, 1.3, c_x=0.2)
        v = np.concatenate([[1.0], u])
        printed = a + b @ u + mu @ v - 0.2 - 1.3 * np.sqrt(v @ S @ v)
        assert _cone_value(cone, u) == pytest.approx(printed)
    with pytest.raises(ValueError, match="semidefinite"):
        forms.joint_cone(0, [0, 0], [0, 0, 0], -np.eye(3), 1.0)


def test_fault_margin_bound_holds_and_printed_form_can_fail():
    b, mu, sg, psi, du = np.array([0.5, -0.2]), np.array([-1.0, 0.4]), np.array([0.1, 0.2]), 2.0, 0.7
    bound = forms.fault_margin(b, mu, sg, psi, du)
    printed = forms.fault_margin(b, mu, sg, psi, du, form="thesis")
    worst = 0.0
    for _ in range(2000):  # any Δβ_g within the GP band and any ‖Δu‖ ≤ du
        dbg = mu + psi * sg * rng.uniform(-1, 1, 2)
        d = rng.normal(size=2)
        d *= du / np.linalg.norm(d)
        worst = max(worst, abs(b @ d) + abs(dbg @ d))
        assert abs(b @ d) + abs(dbg @ d) <= bound + 1e-12
    assert printed < worst  # the printed ‖μ_g + ψ̂σ_g‖ under-estimates with negative μ_g


def test_rows_sign_conventions():
    for _ in range(50):
        LfV, LgV, xi, u, d = (
            rng.normal(),
            rng.normal(size=2),
            abs(rng.normal()),
            rng.normal(size=2),
            rng.normal(),
        )
        a, b = forms.clf_row(LfV, LgV, xi, 0.1, 0.2, 1.2, 0.5)
        printed_ok = LfV + LgV @ u + 0.1 + 1.2 * 0.2 + xi <= d - np.linalg.norm(LgV) * 0.5
        assert (a + b @ u + d >= 0) == printed_ok
        ah, bh = forms.hocbf_row(LfV, LgV, 0.3, 0.2, 1.2, 0.5)
        printed_ok = LfV + LgV @ u + 0.3 - 1.2 * 0.2 >= np.linalg.norm(LgV) * 0.5
        assert (ah + bh @ u >= 0) == printed_ok


def test_acc_ch4_ft_gp_clf_hocbf_qp_step():
    """(4.21) on the Chapter 4 ACC at x0 with the thesis H, F, terms from gpsafe.barriers."""
    from gpsafe.barriers import CLF, HOCBF, compile_terms
    from gpsafe.systems import acc_ch4

    plant = acc_ch4()
    sys_ = plant.nominal
    hb = HOCBF(sys_, plant.safety["distance"], alphas=1.0, name="h", params=plant.objective_params)
    clf = CLF(sys_, plant.clf["speed"], xi=1.0, name="V", params=plant.objective_params)
    terms = compile_terms(sys_, [hb], clf).evaluate(plant.x0)
    m_veh = 1650.0
    v = plant.x0[0]
    Fr = 2.0 + 5.0 * v + 3.0 * v**2
    lb, ub = sys_.u_bounds[:, 0], sys_.u_bounds[:, 1]
    f = SafetyFilter(
        1,
        [LinearConstraint("clf", slack="delta"), LinearConstraint("cbf")],
        (lb, ub),
        slacks=[Slack("delta")],
        cost="quadratic",
    )
    f.update(H=np.diag([2 / m_veh**2, 2.0]), F=[-2 * Fr / m_veh**2, 0.0])
    forms.set_row(f, "clf", forms.clf_row(terms["V.LfV"], terms["V.LgV"], terms["V.xi"], 0.05, 0.1, 1.2, 1.0))
    forms.set_row(f, "cbf", forms.hocbf_row(terms["h.a"], terms["h.b"], -0.02, 0.1, 1.2, 1.0))
    res = f.solve()
    assert res.status == "optimal"
    ref = conic_reference(f.problem())  # independent of gpsafe's solvers (Clarabel + KKT polish)
    assert ref.status == "optimal"
    assert abs(res.u[0] - ref.u[0]) <= 1e-6 * max(1.0, abs(ref.u[0]))
    assert abs(res.slack[0] - ref.slack[0]) <= 1e-6 * max(1.0, abs(ref.slack[0]))
