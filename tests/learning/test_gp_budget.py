"""Bounded-cost online learning: a GP with a budget keeps at most B points, each add drops one by
its policy, and the model is exactly the GP of the points it keeps (checked against a fresh fit
and against scikit-learn); the same budget holds in the Python loop and in the C++ episode."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from gpsafe.learning import GaussianProcess


def _stream(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.uniform(-3, 3, size=(n, 2))
    return X, np.sin(X[:, 0]) + 0.1 * X[:, 1] + 0.05 * rng.normal(size=n)


def test_oldest_keeps_the_last_points_and_equals_scikit_learn_on_them():
    X, y = _stream(60)
    B = 15
    gp = GaussianProcess(length_scale=1.2, signal_std=0.9, noise_std=0.1, budget=B).fit(X[:B], y[:B])
    for k in range(B, len(X)):
        gp.add(X[k], y[k])
    assert gp.n_train_ == B and gp.n_evicted_ == len(X) - B
    np.testing.assert_array_equal(gp.X_train_, X[-B:])
    kernel = ConstantKernel(0.81, "fixed") * RBF(1.2, "fixed") + WhiteKernel(0.01, "fixed")
    sk = GaussianProcessRegressor(kernel, alpha=0.0, optimizer=None).fit(X[-B:], y[-B:])
    Xq = np.random.default_rng(1).uniform(-3, 3, size=(7, 2))
    m, s = gp.predict(Xq, return_std=True)
    m_sk, s_sk = sk.predict(Xq, return_std=True)
    np.testing.assert_allclose(m, m_sk, rtol=1e-8, atol=1e-10)
    # scikit-learn's std includes the white noise (it is part of its kernel); ours is the latent std
    np.testing.assert_allclose(s**2 + 0.01, s_sk**2, rtol=1e-8, atol=1e-10)


def test_nearest_drops_the_most_correlated_point():
    X, y = _stream(10, seed=2)
    gp = GaussianProcess(length_scale=0.8, budget=10, budget_policy="nearest").fit(X, y)
    j = 6
    new = X[j] + 1e-3
    gp.add(new, 0.5)
    kept = np.vstack([np.delete(X, j, axis=0), new])
    np.testing.assert_array_equal(gp.X_train_, kept)
    ref = GaussianProcess(length_scale=0.8).fit(kept, np.append(np.delete(y, j), 0.5))
    Xq = X[:3] + 0.2
    np.testing.assert_allclose(gp.predict(Xq), ref.predict(Xq), rtol=1e-10, atol=1e-12)


def test_a_long_stream_stays_bounded_without_reallocation():
    X, y = _stream(3000, seed=3)
    gp = GaussianProcess(length_scale=1.0, budget=50, budget_policy="nearest").fit(X[:10], y[:10])
    cap = gp.native.capacity
    for k in range(10, len(X)):
        gp.add(X[k], y[k])
    assert gp.n_train_ == 50 and gp.native.capacity == cap
    ref = GaussianProcess(length_scale=1.0).fit(gp.X_train_, gp.y_train_)
    Xq = X[:5]
    m, s = gp.predict(Xq, return_std=True)
    m_ref, s_ref = ref.predict(Xq, return_std=True)
    np.testing.assert_allclose(m, m_ref, rtol=1e-7, atol=1e-9)  # ~3000 rank-1 up/downdates
    np.testing.assert_allclose(s, s_ref, rtol=1e-6, atol=1e-8)


def test_budget_is_a_parameter_kept_by_clone_pickle_and_deepcopy():
    X, y = _stream(20, seed=4)
    gp = GaussianProcess(budget=20, budget_policy="nearest").fit(X, y)
    assert clone(gp).get_params()["budget"] == 20
    for other in (copy.deepcopy(gp), pickle.loads(pickle.dumps(gp))):
        assert other.native.budget == 20 and other.native.budget_policy == "nearest"
        other.add(X[0] + 0.5, 1.0)
        assert other.n_train_ == 20


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"budget": 0}, "positive integer"),
        ({"budget": 2.5}, "positive integer"),
        ({"budget": True}, "positive integer"),
        ({"budget": 5, "budget_policy": "random"}, "budget_policy"),
        ({"budget": 5}, "more than budget"),
    ],
)
def test_bad_budgets_are_refused(kw, match):
    X, y = _stream(8)
    with pytest.raises(ValueError, match=match):
        GaussianProcess(**kw).fit(X, y)


def test_reserve_makes_room_for_the_adds_of_a_run():
    X, y = _stream(40, seed=5)
    gp = GaussianProcess().fit(X[:10], y[:10]).reserve(500)
    cap = gp.native.capacity
    assert cap >= 500
    for k in range(10, 40):
        gp.add(X[k], y[k])
    assert gp.native.capacity == cap and gp.n_train_ == 40


def test_a_budgeted_gp_learns_the_same_online_in_python_and_in_the_episode():
    """Chapter 4's online learning with budgets smaller than the points it adds: the Python loop
    (Learner hook) and the C++ episode drop the same points and end with the same models."""
    from gpsafe.control import make
    from gpsafe.sim import simulate
    from gpsafe.sim.episode import run_native_episode
    from gpsafe.sim.native import NativePlant
    from gpsafe.systems import acc_ch4

    models = acc_ch4()
    rng = np.random.default_rng(0)
    Xd = rng.uniform([10, 0], [30, 150], size=(12, 2))
    yd = -(12 * Xd[:, 0] - 2) / 1650 + 1e-3 * rng.normal(size=12)
    runs = {}
    for engine in ("python", "native"):
        gp_h = GaussianProcess(length_scale=[5.0, 50.0], signal_std=0.02, noise_std=0.005, budget=16)
        gp_V = GaussianProcess(length_scale=[5.0, 50.0], signal_std=0.5, noise_std=0.05, budget=16)
        gp_h.fit(Xd, yd)
        gp_V.fit(Xd, 10 * yd)
        ctrl = make(
            "ft-gp-clf-hocbf-qp", models, gp_h=gp_h, gp_V=gp_V, du_max=300.0, detection_time=0.5, online=True
        )
        ctrl.filter.retry_with_reference = False
        if engine == "python":
            traj = simulate(
                NativePlant(models.true), ctrl, 1.0, 0.05, x0=models.x0, learner=ctrl, progress=False
            )
            x = traj.x
        else:
            res = run_native_episode(
                NativePlant(models.true), t_final=1.0, dt=0.05, x0=models.x0, **ctrl.native_episode_args()
            )
            x = res.x
        assert gp_h.n_train_ == 16 and gp_h.n_evicted_ == 12 + 10 - 16
        runs[engine] = (x, gp_h.X_train_.copy(), gp_V.y_train_.copy())
    for a, b in zip(runs["python"], runs["native"], strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)
