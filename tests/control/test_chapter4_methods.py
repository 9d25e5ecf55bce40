"""Chapter 4 methods on the ACC (4.22): nominal violation, GP safety, FT switching, fallback, registry."""

from __future__ import annotations

import numpy as np
import pytest

from gpsafe.control import BiasMargin, GPResidual, SafeController, Status, available, make
from gpsafe.control.methods.assembly import class_k_form
from gpsafe.faults import ActuatorFault
from gpsafe.sim import safety_monitors, simulate
from gpsafe.sim.native import NativePlant
from gpsafe.systems import acc_ch4
from gpsafe.thesis.ch4.runs import Settings, bias_law, collect_data, fit_residual_gp

CH4 = ("clf-hocbf-qp", "gp-clf-hocbf-qp", "ft-gp-clf-hocbf-qp", "gp-hocbf-no-ft")
T_FINAL, DT = 30.0, 0.02  # the approach to the leader and the steady following


@pytest.fixture(scope="module")
def models():
    return acc_ch4()


@pytest.fixture(scope="module")
def true_plant(models):
    return NativePlant(models.true)


@pytest.fixture(scope="module")
def settings():
    return Settings(t_final=T_FINAL, dt=DT, max_points=150, n_restarts=0)


@pytest.fixture(scope="module")
def gps(models, true_plant, settings):
    """GPs of Δh^r and ΔV per form, from the nominal filter's data on the true plant."""
    out = {}
    for form in ("linear", "quadratic"):
        _, ds_h, ds_V = collect_data(models, true_plant, form, settings, seed=3)
        out[form] = (fit_residual_gp(ds_h, settings, 0), fit_residual_gp(ds_V, settings, 0))
    return out


def _run(plant, ctrl, models, faults=None, t_final=T_FINAL, x0=None):
    return simulate(
        plant,
        ctrl,
        t_final,
        DT,
        x0=models.x0 if x0 is None else x0,
        faults=faults,
        monitors=safety_monitors(models),
        progress=False,
    )


def _levels(traj):
    return np.nanmin(traj.diag("beta_0")[:-1]), np.nanmin(traj.diag("beta_1")[:-1])


def _bias(models, mult=1.0):
    S = 0.1 * models.nominal.u_bounds[0, 1]
    return ActuatorFault(0.25, bias=bias_law(mult * S)), S


# ------------------------------------------------------------------ registry
def test_registry_builds_every_ch4_name(models, gps):
    methods = available()
    for name in CH4:
        assert name in methods and methods[name].chapter == "ch4"
    gp_h, gp_V = gps["linear"]
    built = {name: make(name, models, gp_h=gp_h, gp_V=gp_V) for name in CH4[1:]}
    built["clf-hocbf-qp"] = make("clf-hocbf-qp", models)
    for name, ctrl in built.items():
        assert isinstance(ctrl, SafeController) and ctrl.method == name
        assert ctrl.r == 2 and [a.name for a in ctrl.barrier.alphas] == ["linear(1.0)", "linear(1.0)"]

    def kinds(ctrl):
        return [type(b).__name__ for b in ctrl.blocks]

    assert kinds(built["clf-hocbf-qp"]) == ["HOCBFRow", "CLFRow"]
    gp = built["gp-clf-hocbf-qp"]
    assert [b.psi for b in gp.blocks if isinstance(b, GPResidual)] == [1.2, 1.2]
    assert not any(isinstance(b, BiasMargin) for b in gp.blocks)
    ft = built["ft-gp-clf-hocbf-qp"]
    assert [b.du_max for b in ft.blocks if isinstance(b, BiasMargin)] == [1.0, 1.0]
    assert ft.fault_time == 0.25
    assert not any(isinstance(b, BiasMargin) for b in built["gp-hocbf-no-ft"].blocks)
    # thesis weights H = diag(2/m², 2), solved in u/m: scaled H = diag(2, 2)
    assert np.allclose(ft.filter.view("H"), np.diag([2.0, 2.0]))
    q = make("ft-gp-clf-hocbf-qp", models, gp_h=gp_h, form="sqrt", gains=0.5, du_max=300.0)
    assert q.du_max == 300.0 and q.barrier.alphas[0].name.startswith("sqrt(0.5")


def test_bad_input_is_refused(models, gps):
    gp_h, _ = gps["linear"]
    with pytest.raises(ValueError, match="needs a fitted GP"):
        make("gp-clf-hocbf-qp", models)
    with pytest.raises(ValueError, match="unknown class-K form"):
        make("clf-hocbf-qp", models, form="cubic")
    with pytest.raises(ValueError, match="psi"):
        make("gp-clf-hocbf-qp", models, gp_h=gp_h, psi=-1.0)
    with pytest.raises(TypeError, match="predict"):
        make("gp-clf-hocbf-qp", models, gp_h=object())
    with pytest.raises(ValueError, match="safety function"):
        make("clf-hocbf-qp", models.nominal)
    with pytest.raises(ValueError, match="no fault terms"):
        make("gp-hocbf-no-ft", models, gp_h=gp_h, du_max=1.0)
    with pytest.raises(ValueError, match="need 2 gains"):
        class_k_form("linear", [1.0, 2.0, 3.0], 2)
    with pytest.raises(ValueError, match="backup"):
        make("clf-hocbf-qp", models, backup="stop")


# ------------------------------------------------------------------ the thesis scenario
def test_nominal_filter_violates_on_true_plant_only(models, true_plant):
    """CLF-HOCBF-QP (4.4) is safe on its own model and violates on the true plant (Δf)."""
    on_true = _run(true_plant, make("clf-hocbf-qp", models), models)
    b0, b1 = _levels(on_true)
    assert b0 < -0.05 and b1 < -0.05  # steady state h → −|Δh^r|/(k1 k2) ≈ −0.1
    assert on_true.violation("true.distance").violated
    assert on_true.infeasible_steps() == 0  # a modelling error, not an input-bound problem
    on_nominal = _run(NativePlant(models.nominal), make("clf-hocbf-qp", models), models)
    assert min(_levels(on_nominal)) > -1e-6
    assert (
        not on_nominal.violation("true.distance").violated
        or on_nominal.violation("true.distance").depth < 1e-6
    )


def test_quadratic_gain_design_check(models):
    """The recorded gain choice: on the NOMINAL model, quadratic k = 1 needs fallbacks, k = 0.5 not."""
    plant = NativePlant(models.nominal)
    k1 = _run(plant, make("clf-hocbf-qp", models, form="quadratic", gains=1.0), models)
    k05 = _run(plant, make("clf-hocbf-qp", models, form="quadratic", gains=0.5), models)
    assert k1.infeasible_steps() > 0 and k05.infeasible_steps() == 0
    assert min(_levels(k05)) > 0


@pytest.mark.parametrize("form", ["linear", "quadratic"])
def test_gp_filter_keeps_every_level_positive(models, true_plant, gps, settings, form):
    gp_h, gp_V = gps[form]
    gains = settings.gains[form]
    traj = _run(
        true_plant, make("gp-clf-hocbf-qp", models, gp_h=gp_h, gp_V=gp_V, form=form, gains=gains), models
    )
    b0, b1 = _levels(traj)
    assert b0 >= 0 and b1 >= 0
    assert np.nanmin(traj["true.distance"]) >= 0
    assert abs(traj["x.v"][-1] - 13.89) < 0.05  # follows the leader at the end


def test_ft_keeps_levels_positive_where_baseline_goes_negative(models, true_plant, gps):
    gp_h, gp_V = gps["linear"]
    fault, S = _bias(models)
    ft = make("ft-gp-clf-hocbf-qp", models, gp_h=gp_h, gp_V=gp_V, du_max=S)
    traj_ft = _run(true_plant, ft, models, fault)
    assert min(_levels(traj_ft)) >= 0
    assert np.all(traj_ft.diag("fault_active")[:-1][traj_ft.t[:-1] >= 0.25] == 1.0)
    base = make("gp-hocbf-no-ft", models, gp_h=gp_h, gp_V=gp_V)
    traj_b = _run(true_plant, base, models, fault)
    assert min(_levels(traj_b)) < 0
    assert not traj_b.has_diag("h.fault_margin")  # the baseline has no fault terms
    assert np.all(traj_b.diag("fault_active")[:-1] == 0.0)


def test_ft_terms_exactly_zero_before_detection(models, true_plant, gps):
    """Before detection the FT filter IS (4.14): zero FT terms, identical inputs; after, (4.21)."""
    gp_h, gp_V = gps["linear"]
    t_det = 5.0
    ft = make("ft-gp-clf-hocbf-qp", models, gp_h=gp_h, gp_V=gp_V, du_max=400.0, detection_time=t_det)
    gp = make("gp-clf-hocbf-qp", models, gp_h=gp_h, gp_V=gp_V)
    a = _run(true_plant, ft, models, t_final=8.0)
    b = _run(true_plant, gp, models, t_final=8.0)
    before = a.t[:-1] < t_det
    assert before.sum() == 250
    for key in ("h.fault_margin", "clf.fault_margin", "fault_active"):
        assert np.all(a.diag(key)[:-1][before] == 0.0)
    assert np.array_equal(a.u_cmd[:-1][before], b.u_cmd[:-1][before])
    after = ~before
    assert np.all(
        a.diag("h.fault_margin")[:-1][after] == pytest.approx(400.0 / models.nominal.params.as_dict()["m"])
    )
    assert np.all(a.diag("clf.fault_margin")[:-1][after] > 0)
    assert not np.array_equal(a.u_cmd[:-1][after], b.u_cmd[:-1][after])
    # a manual detection (no detection_time) switches at the call
    ctrl = make("ft-gp-clf-hocbf-qp", models, gp_h=gp_h, du_max=400.0, detection_time=None)
    ctrl.reset()
    assert ctrl.step(1.0, models.x0).diagnostics["h.fault_margin"] == 0.0
    ctrl.detect(1.0)
    assert ctrl.step(1.02, models.x0).diagnostics["h.fault_margin"] > 0.0


def test_no_data_is_added_after_a_detected_fault(models, true_plant, settings):
    _, ds_h, ds_V = collect_data(models, true_plant, "linear", settings, seed=5)
    gp_h = fit_residual_gp(ds_h, settings, 0, optimize=False)
    gp_V = fit_residual_gp(ds_V, settings, 0, optimize=False)
    n0 = gp_h.n_train_
    ctrl = make(
        "ft-gp-clf-hocbf-qp", models, gp_h=gp_h, gp_V=gp_V, du_max=400.0, detection_time=1.0, online=True
    )
    fault = ActuatorFault(1.0, bias=400.0)
    simulate(true_plant, ctrl, 2.0, DT, x0=models.x0, faults=fault, learner=ctrl, progress=False)
    assert ctrl.online.added == 50 and ctrl.online.refused == 50  # intervals [0, 1) learned, [1, 2) refused
    assert gp_h.n_train_ == n0 + 50 and gp_V.n_train_ == n0 + 50
    # the online points are the (4.9) measurements: near the true residual −ΔF_r/m at the midpoint
    v = gp_h.X_train_[n0:, 0]
    y = gp_h.y_train_[n0:]
    assert np.allclose(y, -(12 * v - 2) / 1650, atol=0.02)


def test_braking_fallback_when_infeasible(models):
    """Remark 4.5.1: too close and too fast for the input bounds → u = −u_max, status logged."""
    ctrl = make("clf-hocbf-qp", models)
    ctrl.reset()
    out = ctrl.step(0.0, np.array([25.0, 10.5]))
    u_max = models.nominal.u_bounds[0, 1]
    assert out.u[0] == pytest.approx(-u_max)
    d = out.diagnostics
    assert d["status"] == Status.INFEASIBLE_FALLBACK.code and d["feasible"] == 0.0 and d["fallback"] == 2.0
    out = ctrl.step(0.0, np.array([0.0, 10.5]))  # at rest: feasible again
    assert out.diagnostics["status"] == 0.0 and out.diagnostics["feasible"] == 1.0
    relax = make("clf-hocbf-qp", models, backup=None)
    relax.reset()
    assert relax.step(0.0, np.array([25.0, 10.5])).diagnostics["status"] == Status.RELAXED.code


def test_step_reports_and_matches_closed_form(models):
    """At a free state the QP minimiser is u = F_r(v) capped by the HOCBF / CLF rows; check
    against the closed form of the two rows and the diagnostics."""
    ctrl = make("clf-hocbf-qp", models)
    ctrl.reset()
    x = np.array([14.0, 40.0])
    out = ctrl.step(0.0, x)
    d = out.diagnostics
    for key in (
        "beta_0",
        "beta_1",
        "V",
        "slack",
        "status",
        "margin_h",
        "margin_clf",
        "u_ref",
        "solve_time",
    ):
        assert key in d
    p = models.nominal.params.as_dict()
    v, dist = x
    fr = p["f0"] + p["f1"] * v + p["f2"] * v**2
    assert d["beta_0"] == pytest.approx(dist - 10)
    assert d["beta_1"] == pytest.approx(p["v0"] - v + (dist - 10))
    assert d["V"] == pytest.approx((v - 18) ** 2)
    assert d["u_ref"][0] == pytest.approx(fr)
    # HOCBF row: F_r/m + (v0 − v) + β1 − u/m ≥ 0
    u_cap = fr + p["m"] * ((p["v0"] - v) + d["beta_1"])
    assert out.u[0] <= u_cap + 1e-6 and d["margin_h"] >= -1e-9
    # the CLF slack makes its row tight at the optimum: δ = L_fV + L_gV u + V
    lfv = 2 * (v - 18) * (-fr / p["m"])
    lgv = 2 * (v - 18) / p["m"]
    assert d["slack"] == pytest.approx(lfv + lgv * out.u[0] + (v - 18) ** 2, rel=1e-6)
    # closed-form optimum (HOCBF row inactive here): min (u − F_r)²/m² + (c0 + L_gV u)², c0 = L_fV + V
    c0 = lfv + (v - 18) ** 2
    u_star = (fr / p["m"] ** 2 - lgv * c0) / (1 / p["m"] ** 2 + lgv**2)
    u_star = float(np.clip(u_star, *models.nominal.u_bounds[0]))
    assert out.u[0] == pytest.approx(u_star, rel=1e-7)
    # the scaling of the QP does not change its optimum
    unscaled = make("clf-hocbf-qp", models, input_scale=1.0)
    unscaled.reset()
    assert unscaled.step(0.0, x).u[0] == pytest.approx(out.u[0], rel=1e-6, abs=1e-3)


def test_ref38_baseline_is_the_affine_dot_product_gp(models):
    """Fig. 4.5's [38] is the affine-dot-product GP cone (as GP-ADP in Chapter 6), not (4.14) without
    fault terms; that one is kept as gp-hocbf-no-ft and the old name is gone."""
    from gpsafe.control import CLFRow, CompoundGPCone
    from gpsafe.learning import AffineDotProductGP

    assert "gp-hocbf-ref38" not in available()
    rng = np.random.default_rng(1)
    X, U = rng.uniform([10, 0], [30, 150], size=(20, 2)), rng.uniform(-3000, 3000, size=(20, 1))
    adp = AffineDotProductGP(n_inputs=1, length_scale=[5.0, 50.0], signal_std=1e-4).fit(X, U, 0.01 * X[:, 0])
    ctrl = make("gp-adp-ref38", models, gp=adp)
    assert available()["gp-adp-ref38"].chapter == "ch4" and ctrl.method == "gp-adp-ref38"
    cone = [b for b in ctrl.blocks if isinstance(b, CompoundGPCone)]
    assert len(cone) == 1 and cone[0].gp is adp and any(isinstance(b, CLFRow) for b in ctrl.blocks)
    assert not any(isinstance(b, (BiasMargin, GPResidual)) for b in ctrl.blocks)
    assert ctrl.du_max == 0.0 and [a.name for a in ctrl.barrier.alphas] == ["linear(1.0)", "linear(1.0)"]
