"""Chapter 3 methods: the contract (Python loop = C++ episode), Υ of (3.7), the delayed-prediction
schedule of Fig. 3.2 and the event trigger (3.22)/(3.26) on hand-checked timelines."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from method_contract import check_contract

from gpsafe.control import make
from gpsafe.control.methods.adaptive_tracking import (
    DelayedPrediction,
    EventTrigger,
    care_upsilon,
    empty_gp,
    lipschitz_pendulum,
)
from gpsafe.learning import GaussianProcess
from gpsafe.sim import simulate
from gpsafe.sim.native import NativePlant
from gpsafe.systems.plants import pendulum

DT3, T3 = 0.01, 0.6  # the Chapter 3 laws need a short control period (high adaptive gains)


@pytest.fixture(scope="module")
def pm():
    return pendulum()


@pytest.fixture(scope="module")
def offline_gp():
    rng = np.random.default_rng(3)
    X = rng.uniform(-4, 4, size=(30, 2))
    y = -9.8 * np.sin(X[:, 0]) - X[:, 1] + 0.1 * rng.normal(size=30)
    return GaussianProcess(length_scale=1.0, signal_std=1.0, noise_std=0.1).fit(X, y)


CASES = {
    "gp-aftc": lambda gp: {"gp": gp, "alpha": 0.05},
    "et-ddaftc": lambda gp: {"gp": empty_gp(2), "L_f": lipschitz_pendulum(), "alpha": 0.05},
    "et-ddc": lambda gp: {"gp": empty_gp(2), "alpha": 0.05},
    "nn-ftaftc": lambda gp: {},
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_contract(name, pm, offline_gp):
    # from near the desired trajectory: ET-DDC learns only once kc|r| ≤ β̄σ
    x0 = [0.2, 1.2] if name == "et-ddc" else None
    ctrl = check_contract(name, pm, (pm,), CASES[name](offline_gp), t_final=T3, dt=DT3, x0=x0)
    if ctrl.online is not None:
        assert ctrl.online.added > 0  # the online methods did learn in the run


def test_every_ch3_method_has_a_case():
    from method_contract import methods_of

    assert methods_of({"ch3"}) == set(CASES)


# ---------------------------------------------------------------------- Υ (3.7)
def test_upsilon_thesis_value():
    Y = care_upsilon(5 * np.eye(2))
    np.testing.assert_allclose(Y, [[6.38838, 1.58114], [1.58114, 2.02018]], atol=5e-6)


@pytest.mark.parametrize("n", [1, 3, 4])
def test_upsilon_any_order(n):
    rng = np.random.default_rng(n)
    M = rng.normal(size=(n, n))
    Q = M @ M.T + n * np.eye(n)
    Y = care_upsilon(Q)
    A, B = np.eye(n, k=1), np.eye(n)[:, -1:]
    res = Y @ A + A.T @ Y - 2 * Y @ B @ B.T @ Y + Q
    assert np.abs(res).max() <= 1e-9 * np.abs(Q).max()
    assert np.linalg.eigvalsh(Y).min() > 0
    assert np.linalg.eigvals(A - 2 * B @ B.T @ Y).real.max() < 0  # the stabilising solution
    if n == 1:  # closed form: −2Υ² = −q
        assert Y[0, 0] == pytest.approx(math.sqrt(Q[0, 0] / 2), rel=1e-12)


@pytest.mark.parametrize("Q", [np.eye(2) * -1.0, np.array([[1.0, 2.0], [0.0, 1.0]]), np.full((2, 2), np.nan)])
def test_upsilon_refuses_bad_q(Q):
    with pytest.raises(ValueError):
        care_upsilon(Q)


# ---------------------------------------------------------------------- Fig. 3.2 schedule
class _Ctx:
    """The part of a step context the schedule and the trigger read."""

    def __init__(self, names, n=2):
        self.names = list(names)
        self.t = ca.SX.sym("t")
        self.s = ca.SX.sym("s", len(self.names))
        self.x = ca.SX.sym("x", n)
        self.n = n

    def state(self, name):
        return self.s[self.names.index(name)]


def _timeline(alpha, dt, steps):
    """Run the schedule with the 'prediction' = its start time; returns held start times per step."""
    d = DelayedPrediction(alpha, 1, prefix="d")
    s0 = d.state_vars()
    ctx = _Ctx(s0)
    v = ca.SX.sym("v")
    out = d.step(ctx, v)
    fn = ca.Function(
        "f",
        [ctx.t, ctx.s, v],
        [out["held"][0], out["has"], out["start"], ca.vertcat(*[out["next"][k] for k in s0])],
    )
    s, held, starts = np.array(list(s0.values())), [], []
    for k in range(steps):
        t = k * dt
        h, has, st, s = fn(t, s, t)
        held.append(float(h) if float(has) > 0.5 else None)
        if float(st) > 0.5:
            starts.append(round(t, 9))
        s = np.asarray(s).ravel()
    return held, starts


def test_delayed_prediction_off_grid_delay():
    """α = 0.25 on a 0.1 s grid: evaluations start at 0, 0.3, 0.6, 0.9 (when the previous one
    finished, picked up at the next step); each result is held until the next one finishes."""
    held, starts = _timeline(0.25, 0.1, 11)
    assert starts == [0.0, 0.3, 0.6, 0.9]
    expect = [None, None, None, 0.0, 0.0, 0.0, 0.3, 0.3, 0.3, 0.6, 0.6]
    assert [None if h is None else round(h, 9) for h in held] == expect


def test_delayed_prediction_on_grid_and_zero_delay():
    held, starts = _timeline(0.2, 0.1, 7)  # α a multiple of dt: exactly t_k + α
    assert starts == [0.0, 0.2, 0.4, 0.6]
    assert [None if h is None else round(h, 9) for h in held] == [None, None, 0.0, 0.0, 0.2, 0.2, 0.4]
    held, _ = _timeline(0.1, 0.1, 4)  # α = dt: one step old
    assert [None if h is None else round(h, 9) for h in held] == [None, 0.0, 0.1, 0.2]
    held, _ = _timeline(0.0, 0.1, 3)  # α = 0: the current prediction
    assert [round(h, 9) for h in held] == [0.0, 0.1, 0.2]


def test_delayed_prediction_refuses_negative_delay():
    with pytest.raises(ValueError, match="alpha"):
        DelayedPrediction(-0.1, 1)
    with pytest.raises(ValueError, match="finite"):
        DelayedPrediction(math.nan, 1)


# ---------------------------------------------------------------------- the trigger
def test_minimum_inter_event_time(pm):
    """A condition that always holds, checked at every step: events at 0, then at the first step
    at least α = 0.25 after the previous one — 0.3, 0.6, 0.9 (no Zeno burst)."""
    trig = EventTrigger(empty_gp(2), pm.nominal, alpha=0.25, capacity=8, prefix="et")
    s0 = trig.state_vars(2)
    ctx = _Ctx(s0)
    fire, nxt = trig.decide(ctx, ca.SX(1.0), ca.SX(1.0), ca.SX(0.0), ca.SX(0.0), ca.SX.zeros(1))
    step = ca.Function(
        "d", [ctx.t, ctx.s, ctx.x], [fire, ca.vertcat(*[nxt.get(k, ctx.state(k)) for k in s0])]
    )
    s, events = np.array(list(s0.values())), []
    for k in range(11):
        f, s = step(k * 0.1, s, np.zeros(2))
        s = np.asarray(s).ravel()
        if float(f) > 0.5:
            events.append(round(k * 0.1, 9))
    assert events == [0.0, 0.3, 0.6, 0.9]


def test_sigma_bar_is_3_26_and_bounds_the_posterior(pm):
    """σ̄ of (3.26) against numpy, and Lemma 3.4.1: σ(z) ≤ σ̄(z) for the GP's own posterior."""
    rng = np.random.default_rng(7)
    X = rng.uniform(-2, 2, size=(6, 2))
    gp = GaussianProcess(length_scale=1.0, signal_std=1.0, noise_std=0.1).fit(X, np.sin(X[:, 0]))
    trig = EventTrigger(gp, pm.nominal, alpha=0.1, capacity=10)
    z = ca.SX.sym("z", 2)
    slots = [ca.DM(X[j]) if j < 6 else ca.DM.zeros(2) for j in range(10)]
    fn = ca.Function("sb", [z], [trig.sigma_bar(z, slots, ca.SX(6.0))])
    for q in rng.uniform(-3, 3, size=(20, 2)):
        k2 = np.exp(-0.5 * ((X - q) ** 2).sum(axis=1)) ** 2
        ref = math.sqrt(1.0 - k2.sum() / (6 * 1.0 + 0.01))
        assert float(fn(q)) == pytest.approx(ref, rel=1e-12)
        _, sd = gp.predict(q.reshape(1, -1), return_std=True)
        assert sd[0] <= ref * (1 + 1e-12)
    empty = ca.Function("e", [z], [trig.sigma_bar(z, slots, ca.SX(0.0))])
    assert float(empty(np.zeros(2))) == 1.0  # no data: σ_f


def test_et_ddaftc_timeline(pm):
    """ET-DDAFTC from an empty GP: events only at evaluation starts, never closer than α; the
    points are the midpoint measurements of f (no fault: y ≈ f(z̄))."""
    alpha, dt = 0.1, 0.02
    gp = empty_gp(2)
    ctrl = make("et-ddaftc", pm, gp=gp, L_f=lipschitz_pendulum(), alpha=alpha)
    tr = simulate(NativePlant(pm.true), ctrl, 2.0, dt, x0=pm.x0, learner=ctrl, progress=False)
    fired = tr["diag.aftc.fired"][:-1] > 0.5  # fired at step k: the event decided at step k − 1
    starts = tr["diag.aftc.eval_start"][:-1] > 0.5
    t = tr.t[:-1]
    ev = t[np.flatnonzero(fired) - 1]
    assert ev.size >= 2 and gp.n_train_ - ev.size in (0, 1)  # + the last interval's, if one fired
    assert starts[np.flatnonzero(fired) - 1].all()
    assert np.diff(ev).min() >= alpha - 1e-9
    f = -9.8 * np.sin(gp.X_train_[:, 0]) - 1.0 * gp.X_train_[:, 1]
    scale = np.abs(f).max()
    assert np.abs(gp.y_train_ - f).max() <= 0.05 * scale  # finite-difference error, relative


# ---------------------------------------------------------------------- the law, recomputed
def test_gp_aftc_law_and_adaptive_laws_recomputed(pm, offline_gp):
    """From a run: u = g⁻¹(û1 + û2) with û1 of (3.5) from the logged k̂, ĥ, s and δ(t) = e^{−0.3t};
    s = ωᵀΥB from the states; k̂, ĥ integrate (3.6) by explicit Euler with the error held."""
    dt = 0.01
    ctrl = make("gp-aftc", pm, gp=offline_gp, alpha=0.03, k0=1.5, h0=0.2)
    tr = simulate(NativePlant(pm.true), ctrl, 1.0, dt, x0=pm.x0, progress=False)
    t, x, u = tr.t[:-1], tr.x[:-1], tr.u_cmd[:-1, 0]
    Y = care_upsilon(5 * np.eye(2))
    w = x - np.stack([np.sin(t), np.cos(t)], axis=1)
    s = w @ Y[:, 1]
    np.testing.assert_allclose(tr["diag.track.s"][:-1], s, rtol=1e-12, atol=1e-12)
    k, h = tr["diag.aftc.k_hat"][:-1], tr["diag.aftc.h_hat"][:-1]
    assert k[0] == 1.5 and h[0] == 0.2
    np.testing.assert_allclose(np.diff(k), dt * 6.0 * s[:-1] ** 2, rtol=1e-9)
    np.testing.assert_allclose(np.diff(h), dt * 2.0 * np.abs(s[:-1]), rtol=1e-9)
    u1 = -k * s - h**2 * s / (h * np.abs(s) + np.exp(-0.3 * t))
    np.testing.assert_allclose(tr["diag.aftc.u1"][:-1], u1, rtol=1e-10)
    m, sd = tr["diag.aftc.gp_mean_held"][:-1], tr["diag.aftc.gp_std_held"][:-1]
    np.testing.assert_allclose(tr["diag.aftc.u2"][:-1], -m - 2.0 * sd, rtol=1e-12, atol=1e-12)
    scale = np.abs(u).max()
    np.testing.assert_allclose(u, 0.1 * (u1 - m - 2.0 * sd), rtol=0, atol=1e-9 * scale)  # g = 1/(m l²) = 10
    # the held prediction is the GP's output at the state where its evaluation started
    starts = np.flatnonzero(tr["diag.aftc.eval_start"][:-1] > 0.5)
    assert np.allclose(np.diff(t[starts]), 0.03, atol=1e-9)
    j = starts[2]  # evaluation started at t_j, used from t_j + 0.03 until the next finishes
    mu, sdv = offline_gp.predict(x[j].reshape(1, -1), return_std=True)
    assert m[j + 3] == pytest.approx(mu[0], rel=1e-12) and sd[j + 3] == pytest.approx(sdv[0], rel=1e-9)


def test_bad_inputs_are_refused(pm, offline_gp):
    from gpsafe.systems import acc_ch4

    with pytest.raises(ValueError, match="canonical"):
        make("gp-aftc", acc_ch4(), gp=offline_gp)
    with pytest.raises(ValueError, match="robust"):
        make("gp-aftc", pm, gp=offline_gp, robust="both")
    with pytest.raises(TypeError, match="L_f"):
        make("et-ddaftc", pm, gp=empty_gp(2))  # (3.25) needs the Lipschitz constant
    with pytest.raises(ValueError, match="k1"):
        make("gp-aftc", pm, gp=offline_gp, k1=-1.0)
    with pytest.raises(ValueError, match="n = 2"):
        from gpsafe.control.methods.adaptive_tracking import NNFiniteTimeLaw
        from gpsafe.systems.control_affine import ControlAffineSystem

        z, v = ca.SX.sym("z", 3), ca.SX.sym("u")
        NNFiniteTimeLaw(ControlAffineSystem(z, v, ca.vertcat(z[1], z[2], 0), ca.vertcat(0, 0, 1)))
