"""Chapter 6 controllers on small cases: registry, thesis behaviour, FT switching, SOCP/QP agreement."""

from __future__ import annotations

import forms
import numpy as np
import pytest

from gpsafe.control import Goal, SafeController, available, make
from gpsafe.control.program.filter import LinearConstraint, SafetyFilter, Slack
from gpsafe.learning import AffineDotProductGP, CompoundGP, GaussianProcess
from gpsafe.protocols import ControlOutput
from gpsafe.sim import safety_monitors, simulate
from gpsafe.sim.native import NativePlant
from gpsafe.thesis import RunConfig
from gpsafe.thesis.ch6 import runs as ch6

CH6_NAMES = {
    "ch6-nominal",
    "egpbarrier",
    "egpbarrier-socp",
    "egpbarrier-joint",
    "ft-egpbarrier",
    "ft-egpbarrier-socp",
    "ft-egpbarrier-joint",
    "gp-sk",
    "gp-adp-l",
    "gp-adp-h",
    "ch6-robust",
    "ch6-ft-robust",
}


@pytest.fixture(scope="module")
def robot():
    """Robot setup, data from the nominal filter on the true plant, and the three GPs (quick settings)."""
    setup = ch6.robot_setup()
    st = ch6.settings(RunConfig(outdir="unused", quick=True))
    plant = NativePlant(setup.models.true)
    ds, data_traj = ch6.collect_data(setup, plant, st, 0, setup.models.x0, "test", None)
    return setup, st, plant, ch6.fit_gps(setup, ds), data_traj


def _kwargs(name, setup, gps, fault_time=None):
    pm = setup.models
    kw = {"params": pm.objective_params, "reference": setup.reference()}
    if name.startswith(("egp", "ft-egp")):
        kw.update(gp=gps["compound"], psi_f=setup.psi_f, psi_g=setup.psi_g)
    elif name == "gp-sk":
        kw.update(gp=gps["sk"])
    elif name.startswith("gp-adp"):
        kw.update(gp=gps["adp"])
    elif "robust" in name:
        kw.update(true_system=pm.true, intervals=setup.intervals)
    if name.startswith("ft-") or name == "ch6-ft-robust":
        kw.update(du_max=setup.du_max, fault_time=fault_time)
    return kw


def test_registry_builds_every_ch6_name(robot):
    setup, _, _, gps, _ = robot
    ch6_names = {n for n, info in available().items() if info.chapter == "ch6"}
    assert ch6_names == CH6_NAMES
    lb, ub = setup.models.nominal.u_bounds.T
    for name in sorted(ch6_names):
        ctrl = make(name, setup.models.nominal, setup.h, **_kwargs(name, setup, gps))
        ctrl.reset()
        out = ctrl.step(0.0, setup.models.x0)
        assert out.u.shape == (2,) and np.all(out.u >= lb - 1e-12) and np.all(out.u <= ub + 1e-12), name
        assert out.diagnostics["feasible"] == 1.0, name
        assert {"beta_0", "beta_1", "u_ref", "status"} <= set(out.diagnostics), name


def test_nominal_filter_hits_the_obstacle_on_the_true_robot(robot):
    """Fig. 6.4: the nominal HOCBF collides on the true robot (larger gain and drift)."""
    _setup, _st, _plant, _gps, data_traj = robot
    # the collection run is exactly the nominal filter on the true plant from x0
    assert data_traj["true.obstacle"].min() < 0.0
    assert np.nanmin(data_traj["diag.beta_1"]) < 0.0


def test_egpbarrier_keeps_every_level_nonnegative_on_the_robot(robot):
    setup, st, plant, gps, _ = robot
    for name in ("egpbarrier", "egpbarrier-joint"):
        ctrl = ch6.build(name, setup, gps, None)
        tr = simulate(plant, ctrl, 14.0, st.dt, x0=setup.models.x0, monitors=safety_monitors(setup.models))
        assert np.nanmin(tr["diag.beta_0"]) >= 0.0, name
        assert np.nanmin(tr["diag.beta_1"]) >= 0.0, name
        assert tr["true.obstacle"].min() >= 0.0, name
        assert np.hypot(tr["x.x1"][-1], tr["x.x2"][-1]) < 0.1, name  # reached the target
        assert {"diag.thm641", "diag.lemma642", "diag.lemma643_zeta", "diag.feasible"} <= set(tr.names)


def test_ft_terms_are_exactly_zero_before_the_fault(robot):
    setup, _, _, gps, _ = robot
    pm = setup.models
    x = np.array([-2.0, 2.2, 0.3, -0.4])
    for bound in ("thesis", "joint"):
        base = ch6.build("egpbarrier" if bound == "thesis" else "egpbarrier-joint", setup, gps, None)
        ft = ch6.build("ft-egpbarrier" if bound == "thesis" else "ft-egpbarrier-joint", setup, gps, 1.0)
        d_base, d_before = base.step(0.5, x).diagnostics, ft.step(0.5, x).diagnostics
        assert d_before["egp.fault_margin"] == 0.0 and d_before["fault_active"] == 0.0
        for key in ("egp.a", "egp.b", "egp.M", "egp.c"):
            np.testing.assert_array_equal(ft.filter.view(key), base.filter.view(key))
        d_after = ft.step(1.5, x).diagnostics
        b = ft.terms.evaluate(x)["h.b"]
        hat = setup.psi_g if bound == "thesis" else max(setup.psi_f, setup.psi_g)
        expect = forms.fault_margin(b, d_after["egp.mu_g"], d_after["egp.sigma_g"], hat, setup.du_max)
        assert d_after["egp.fault_margin"] == pytest.approx(expect, rel=1e-12) and expect > 0
        assert ft.filter.view("egp.a")[0] == pytest.approx(
            base.filter.view("egp.a")[0] - expect, rel=1e-9, abs=1e-9
        )
        np.testing.assert_allclose(d_base["egp.mu_g"], d_after["egp.mu_g"])
    rob = make("ch6-robust", pm.nominal, setup.h, **_kwargs("ch6-robust", setup, gps))
    ftr = make("ch6-ft-robust", pm.nominal, setup.h, **_kwargs("ch6-ft-robust", setup, gps, fault_time=1.0))
    rob.step(0.5, x)
    ftr.step(0.5, x)
    np.testing.assert_array_equal(rob.filter.p, ftr.filter.p)
    ftr.step(1.5, x)
    assert ftr.filter.view("vertex0.a")[0] < rob.filter.view("vertex0.a")[0]


def test_fault_margin_form_option_changes_c_with_negative_mu_g(robot):
    setup, _, _, gps, _ = robot
    x = np.array([-2.0, 2.2, 0.3, -0.4])
    kw = dict(gp=gps["compound"], psi_f=setup.psi_f, psi_g=setup.psi_g, du_max=1.0, fault_time=0.0)
    c = {}
    for form in ("bound", "thesis"):
        ctrl = make(
            "ft-egpbarrier",
            setup.models.nominal,
            setup.h,
            params=setup.models.objective_params,
            fault_form=form,
            **kw,
        )
        c[form] = ctrl.step(0.0, x).diagnostics
    mu = c["bound"]["egp.mu_g"]
    assert (mu < 0).any()  # this state makes the |μ_g| correction matter
    assert c["bound"]["egp.fault_margin"] > c["thesis"]["egp.fault_margin"]


def test_socp_and_qp_agree_when_the_cone_term_vanishes():
    """EGPBarrier with ψ = 0 and a GP that learned y ≡ 0 (μ = 0) is the nominal HOCBF-QP."""
    setup = ch6.robot_setup()
    pm = setup.models
    rng = np.random.default_rng(3)
    X = rng.uniform(-3, 3, (40, 4))
    U = rng.uniform(-4, 4, (40, 2))
    gp = CompoundGP(**setup.compound, noise_std=0.5).fit(X, U, np.zeros(40))
    ref = setup.reference()
    kw = {"params": pm.objective_params, "reference": ref}
    nominal = make("ch6-nominal", pm.nominal, setup.h, **kw)
    socps = [
        make("egpbarrier", pm.nominal, setup.h, gp=gp, psi_f=0.0, psi_g=0.0, **kw),
        make("egpbarrier-joint", pm.nominal, setup.h, gp=gp, psi=0.0, **kw),
    ]
    active = 0
    for x in np.column_stack(
        [rng.uniform(-3.5, 1, 60), rng.uniform(-1, 3.5, 60), rng.uniform(-2, 2, (60, 2))]
    ):
        qp = nominal.step(0.0, x)
        if qp.diagnostics["feasible"] != 1.0:
            continue
        active += abs(qp.diagnostics["margin"]) < 1e-9
        for s in socps:
            out = s.step(0.0, x)
            assert out.diagnostics["feasible"] == 1.0
            np.testing.assert_allclose(out.u, qp.u, atol=1e-6)
    assert active >= 5  # the comparison covers states where the barrier binds


def test_gp_sk_row_matches_a_hand_built_qp(robot):
    setup, _, _, gps, _ = robot
    ctrl = ch6.build("gp-sk", setup, gps, None)
    x = np.array([-2.4, 2.4, 0.6, -0.6])
    out = ctrl.step(0.0, x)
    T = ctrl.terms.evaluate(x)
    a, b = float(T["h.a"]), T["h.b"]
    mean, std = gps["sk"].predict(x[None], return_std=True)
    filt = SafetyFilter(2, [LinearConstraint("r")], (-4.5, 4.5))
    forms.set_row(filt, "r", forms.hocbf_row(a, b, mean[0], std[0], setup.psi_sk))
    filt["u_ref"] = np.clip(setup.reference()(0.0, x), -1e3, 1e3)
    np.testing.assert_allclose(out.u, filt.solve().u, atol=1e-6)


def test_robust_rows_bound_the_true_constraint(robot):
    """Each vertex row is ≤ the true constraint at any parameter inside the box; the min is attained."""
    setup, _, _, gps, _ = robot
    pm = setup.models
    rob = make("ch6-robust", pm.nominal, setup.h, **_kwargs("ch6-robust", setup, gps))
    rng = np.random.default_rng(7)
    vertices = rob.blocks[0]
    TT = vertices.true_terms
    for _ in range(20):
        x = np.concatenate([rng.uniform(-3, 1, 2), rng.uniform(-2, 2, 2)])
        u = rng.uniform(-4.5, 4.5, 2)
        rob.step(0.0, x)
        rows = [
            rob.filter.view(f"vertex{i}.a")[0] + rob.filter.view(f"vertex{i}.b") @ (u / rob.scale)
            for i in range(len(vertices.vertices))
        ]
        theta = {k: rng.uniform(lo, hi) for k, (lo, hi) in setup.intervals.items()}
        ev = TT.evaluate(x, {**dict(zip(TT.param_names, TT.z[TT.n_x :], strict=True)), **theta})
        true_val = float(ev["h.a_true"] + ev["h.b_true"].reshape(-1) @ u)
        assert min(rows) <= true_val + 1e-9


def test_hybrid_law_inside_the_goal_region(robot):
    setup, _, _, gps, _ = robot
    ctrl = ch6.build("egpbarrier", setup, gps, None)
    x = np.array([0.05, -0.05, 0.1, 0.0])
    out = ctrl.step(0.0, x)
    assert out.diagnostics["status"] == 4.0 and out.diagnostics["fallback"] == 3.0
    np.testing.assert_allclose(out.u, np.clip(-setup.goal.K @ x, -4.5, 4.5))


def test_bad_inputs_fail_clearly(robot):
    setup, _, _, gps, _ = robot
    pm = setup.models
    P = pm.objective_params
    with pytest.raises(TypeError, match="fitted GP"):
        make("egpbarrier", pm.nominal, setup.h, params=P)
    with pytest.raises(ValueError, match="not fitted"):
        make("egpbarrier", pm.nominal, setup.h, params=P, gp=CompoundGP(2))
    with pytest.raises(ValueError, match="bound"):
        make("egpbarrier", pm.nominal, setup.h, params=P, gp=gps["compound"], bound="tight")
    with pytest.raises(ValueError, match="inputs"):
        X = np.zeros((3, 4))
        make(
            "egpbarrier", pm.nominal, setup.h, params=P, gp=CompoundGP(1).fit(X, np.ones((3, 1)), np.zeros(3))
        )
    with pytest.raises(ValueError, match="intervals"):
        make("ch6-robust", pm.nominal, setup.h, params=P, true_system=pm.true)
    with pytest.raises(ValueError, match="unknown uncertain"):
        make(
            "ch6-robust",
            pm.nominal,
            setup.h,
            params=pm.objective_params,
            true_system=pm.true,
            intervals={"zz": (0.0, 1.0)},
        )
    with pytest.raises(ValueError, match="du_max"):
        make("ft-egpbarrier", pm.nominal, setup.h, params=P, gp=gps["compound"], du_max=-1.0)
    with pytest.raises(ValueError, match="radius"):
        Goal([0.0, 0.0], 0.0, np.eye(2, 4))
    for bad in (float("nan"), float("inf")):  # the FT margin would never switch on
        with pytest.raises(ValueError, match="fault_time"):
            make("ft-egpbarrier", pm.nominal, setup.h, **_kwargs("ft-egpbarrier", setup, gps, fault_time=bad))
    with pytest.raises(TypeError, match="fault_time"):
        make("ft-egpbarrier", pm.nominal, setup.h, **_kwargs("ft-egpbarrier", setup, gps, fault_time="1.0"))
    assert isinstance(gps["sk"], GaussianProcess) and isinstance(gps["adp"], AffineDotProductGP)


# ------------------------------------------------------------------------------- ACC GP-CLF reference
@pytest.fixture(scope="module")
def acc():
    """ACC setup (GP-CLF reference), the collection run, both datasets and the GPs (quick settings)."""
    setup = ch6.acc_setup()
    st = ch6.settings(RunConfig(outdir="unused", quick=True))
    plant = NativePlant(setup.models.true)
    ds, data_traj = ch6.collect_data(setup, plant, st, 0, setup.models.x0, "test", None)
    clf_ds = ch6.collect_clf_data(setup, data_traj, ds, st, 0)
    return setup, st, plant, ds, clf_ds, ch6.fit_gps(setup, ds, clf_ds)


class _ReferenceOnly:
    """The reference law applied directly (no barrier): isolates the speed objective."""

    def __init__(self, reference):
        self.reference = reference

    def reset(self):
        pass

    def step(self, t, x):
        return ControlOutput(np.asarray(self.reference(t, x), dtype=float).reshape(-1), {})


def test_clf_data_come_from_the_same_collection_samples(acc):
    _, _, _, ds, clf_ds, gps = acc
    np.testing.assert_array_equal(clf_ds.X, ds.X)
    np.testing.assert_array_equal(clf_ds.U, ds.U)
    assert clf_ds.meta["target"] == "clf" and clf_ds.meta["noise_variance"] == pytest.approx(0.25)
    assert not np.allclose(clf_ds.y, ds.y)
    assert isinstance(gps["clf"], CompoundGP) and gps["clf"] is not gps["compound"]


def test_gp_clf_reference_brings_the_true_car_closer_to_v_d(acc):
    """The learned ΔV (extra drag, heavier car) raises the speed the reference alone reaches."""
    setup, st, plant, _, _, gps = acc
    v_d = 24.0
    speeds = {}
    for kind, ref in (("nominal", setup.reference()), ("gp", setup.reference(gps))):
        assert (ref.gps == []) == (kind == "nominal")
        tr = simulate(plant, _ReferenceOnly(ref), 15.0, st.dt, x0=setup.models.x0, progress=False)
        late = tr.t >= 5.0  # settled, still inside the region the collection run covered
        speeds[kind] = float(np.mean(tr["x.v"][late]))
    assert speeds["nominal"] < speeds["gp"] < v_d
    assert v_d - speeds["gp"] < v_d - speeds["nominal"] - 0.5


def test_gp_clf_rows_match_a_hand_built_program(acc):
    """GP-CLF: L_fV + L_gV u + μ_f + μ_g u + ψ_f σ_f + ψ_g |σ_g u| + ξ(V) ≤ δ (two rows, shared δ)."""
    setup, _, _, _, _, gps = acc
    pm = setup.models
    ref = setup.reference(gps)
    m = pm.nominal.params.as_dict()["m"]
    for x in (np.array([20.0, 100.0]), np.array([18.5, 60.0]), np.array([16.2, 15.0])):
        out = ref.step(0.0, x)
        u = out.u
        T = ref.terms.evaluate(x)
        LfV, LgV, xi = float(T["clf.LfV"]), float(np.ravel(T["clf.LgV"])[0]), float(T["clf.xi"])
        p = gps["clf"].posterior_parts(x)
        assert (p.mean_f, p.std_f) == pytest.approx(
            (out.diagnostics["clf.mu_f"], out.diagnostics["clf.sigma_f"])
        )
        s = float(ref.scale[0])
        filt = SafetyFilter(
            1,
            [LinearConstraint("p", slack="d"), LinearConstraint("n", slack="d")],
            (-0.4 * m * 9.81 / s, 0.4 * m * 9.81 / s),
            slacks=[Slack("d", m**2 / s**2)],
        )
        a = -(LfV + p.mean_f + setup.psi_f * p.std_f + xi)
        for name, sign in (("p", 1.0), ("n", -1.0)):
            forms.set_row(
                filt, name, (a, -np.array([LgV + p.mean_g[0] + sign * setup.psi_g * p.std_g[0]]) * s)
            )
        v = x[0]
        P = pm.nominal.params.as_dict()
        filt["u_ref"] = np.array([P["f0"] + P["f1"] * v + P["f2"] * v * v]) / s
        np.testing.assert_allclose(u, filt.solve().u * s, rtol=1e-6, atol=1e-3)


def test_gp_clf_with_a_zero_gp_and_no_margin_is_the_nominal_clf(acc):
    setup, _, _, ds, _, _ = acc
    pm = setup.models
    gp0 = CompoundGP(**setup.compound, noise_std=0.5).fit(ds.X, ds.U, np.zeros(len(ds)))
    nominal = setup.reference()
    P = pm.nominal.params.as_dict()
    zero = make(
        "clf-qp",
        pm.nominal,
        pm.clf["speed"],
        rate=ch6.CLF_RATE,
        weight=P["m"] ** 2,
        u_nominal=nominal.reference,
        params=pm.objective_params,
        gp=gp0,
        psi_f=0.0,
        psi_g=0.0,
    )
    for x in (np.array([20.0, 100.0]), np.array([17.0, 40.0]), np.array([25.0, 80.0])):
        np.testing.assert_allclose(zero(0.0, x), nominal(0.0, x), rtol=1e-8, atol=1e-6)


def test_every_acc_method_uses_the_one_gp_clf_reference(acc):
    setup, _, _, _, _, gps = acc
    for method in ch6.ALL_METHODS + ch6.FT_METHODS:
        ctrl = ch6.build(method, setup, gps, 5.0)
        assert isinstance(ctrl.reference, SafeController) and ctrl.reference.gps == [gps["clf"]], method
    nominal_setup = ch6.acc_setup("nominal")
    assert nominal_setup.reference_mode == "nominal"
    assert ch6.build("egpbarrier", nominal_setup, gps, None).reference.gps == []
    with pytest.raises(ValueError, match="reference must be"):
        ch6.acc_setup("clf")
    no_clf = {k: v for k, v in gps.items() if k != "clf"}
    with pytest.raises(ValueError, match="gps\\['clf'\\]"):
        ch6.build("ch6-nominal", setup, no_clf, None)
    with pytest.raises(ValueError, match="one input"):
        robot = ch6.robot_setup().models
        make("clf-qp", robot.nominal, robot.nominal.x[0] ** 2, gp=gps["clf"], psi_f=1.5, psi_g=0.1)
