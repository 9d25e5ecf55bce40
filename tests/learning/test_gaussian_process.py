"""GaussianProcess against scikit-learn's GaussianProcessRegressor, and its own contract."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, WhiteKernel
from sklearn.gaussian_process.kernels import ConstantKernel as C

from gpsafe.learning import GaussianProcess, NotPositiveDefiniteError


def _data(n: int, d: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.uniform(-3, 3, size=(n, d))
    y = np.sin(X).sum(axis=1) + 0.5 * np.cos(2 * X[:, 0]) + 0.1 * rng.normal(size=n)
    return X, y


def _sklearn_fixed(ell, sf: float, sn: float) -> GaussianProcessRegressor:
    return GaussianProcessRegressor(C(sf**2, "fixed") * RBF(ell, "fixed"), alpha=sn**2, optimizer=None)


@pytest.mark.parametrize(
    ("n", "d", "ell"),
    [(40, 1, 0.7), (120, 4, [0.8, 1.3, 2.0, 0.5]), (300, 2, [1.5, 0.4])],
)
def test_fixed_hyperparameters_match_sklearn(n, d, ell):
    X, y = _data(n, d)
    ours = GaussianProcess(length_scale=ell, signal_std=1.4, noise_std=0.15).fit(X, y)
    ref = _sklearn_fixed(ell, 1.4, 0.15).fit(X, y)
    Xq = _data(25, d, seed=1)[0]
    m, s = ours.predict(Xq, return_std=True)
    mr, sr = ref.predict(Xq, return_std=True)
    np.testing.assert_allclose(m, mr, atol=1e-9, rtol=0)
    np.testing.assert_allclose(s, sr, atol=1e-9, rtol=0)
    assert abs(ours.log_marginal_likelihood() - ref.log_marginal_likelihood_value_) < 1e-9
    _, cov = ours.predict(Xq, return_cov=True)
    _, covr = ref.predict(Xq, return_cov=True)
    np.testing.assert_allclose(cov, covr, atol=1e-9, rtol=0)


def test_log_marginal_likelihood_at_theta_matches_sklearn():
    X, y = _data(60, 3)
    ours = GaussianProcess(length_scale=[1.0, 1.0, 1.0]).fit(X, y)
    ell, sf, sn = np.array([0.6, 1.7, 1.1]), 0.8, 0.3
    theta = np.log(np.r_[ell, sf, sn])
    ref = _sklearn_fixed(ell, sf, sn).fit(X, y)
    assert abs(ours.log_marginal_likelihood(theta) - ref.log_marginal_likelihood_value_) < 1e-9
    # evaluating at theta leaves the fitted model untouched
    assert np.allclose(ours.length_scale_, 1.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_optimised_likelihood_at_least_sklearns_optimum(seed):
    X, y = _data(80, 2, seed=seed)
    bounds = dict(
        length_scale_bounds=(1e-2, 1e2), signal_std_bounds=(1e-2, 1e2), noise_std_bounds=(1e-3, 1e1)
    )
    ours = GaussianProcess(length_scale=[1.0, 1.0], n_restarts=3, random_state=seed, **bounds).fit(
        X, y, optimize=True
    )
    kernel = C(1.0, (1e-4, 1e4)) * RBF([1.0, 1.0], (1e-2, 1e2)) + WhiteKernel(
        1e-2, (1e-6, 1e2)
    )  # variance bounds = squared std bounds
    ref = GaussianProcessRegressor(kernel, alpha=0.0, n_restarts_optimizer=3, random_state=seed).fit(X, y)
    assert ours.log_marginal_likelihood_value_ >= ref.log_marginal_likelihood_value_ - 1e-6
    assert ours.optimizer_result_.n_starts == 4
    # the optimum is a stationary point: no bound is hit here and the gradient vanishes
    assert np.all(np.abs(ours._core.lml_gradient()) < 1e-3)


def test_isotropic_length_scale_stays_tied_when_optimised():
    X, y = _data(60, 3)
    gp = GaussianProcess(length_scale=1.0).fit(X, y, optimize=True)
    assert np.ptp(gp.length_scale_) == 0.0
    ard = GaussianProcess(length_scale=[1.0, 1.0, 1.0]).fit(X, y, optimize=True)
    assert ard.log_marginal_likelihood_value_ >= gp.log_marginal_likelihood_value_ - 1e-8


def test_optimize_default_comes_from_the_constructor():
    X, y = _data(50, 2)
    fixed = GaussianProcess(length_scale=[1.0, 1.0]).fit(X, y)
    tuned = GaussianProcess(length_scale=[1.0, 1.0], optimize=True).fit(X, y)
    assert tuned.log_marginal_likelihood_value_ > fixed.log_marginal_likelihood_value_
    assert np.allclose(fixed.length_scale_, 1.0)


def test_add_and_remove_change_the_model_like_refitting():
    X, y = _data(70, 2)
    gp = GaussianProcess(length_scale=[0.9, 1.2]).fit(X[:50], y[:50])
    for i in range(50, 70):
        gp.add(X[i], y[i])
    gp.remove(3).remove(-1)
    keep = np.r_[0:3, 4:69]
    ref = GaussianProcess(length_scale=[0.9, 1.2]).fit(X[keep], y[keep])
    Xq = _data(10, 2, seed=5)[0]
    for a, b in zip(gp.predict(Xq, return_std=True), ref.predict(Xq, return_std=True), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-10)
    np.testing.assert_allclose(gp.X_train_, X[keep])
    assert gp.n_train_ == 68
    assert abs(gp.log_marginal_likelihood_value_ - ref.log_marginal_likelihood_value_) < 1e-9


def test_pickle_and_clone():
    X, y = _data(30, 2)
    gp = GaussianProcess(length_scale=[0.5, 2.0], noise_std=0.05).fit(X, y)
    gp.add(X[0] + 0.1, 0.3)
    restored = pickle.loads(pickle.dumps(gp))
    Xq = _data(5, 2, seed=9)[0]
    np.testing.assert_allclose(restored.predict(Xq), gp.predict(Xq), atol=1e-12)
    fresh = clone(gp)
    assert fresh.get_params() == gp.get_params()
    with pytest.raises(NotFittedError):
        fresh.predict(Xq)


def test_duplicated_points_with_tiny_noise_get_jitter_not_nan():
    X = np.repeat(np.linspace(0, 1, 5)[:, None], 4, axis=0)
    y = np.repeat(np.sin(np.linspace(0, 1, 5)), 4)
    gp = GaussianProcess(length_scale=10.0, noise_std=1e-9).fit(X, y)
    assert gp.jitter_ > 0
    m, s = gp.predict(np.linspace(-1, 2, 30)[:, None], return_std=True)
    assert np.all(np.isfinite(m))
    assert np.all(np.isfinite(s))
    assert np.all(s >= 0)
    assert np.isfinite(gp.log_marginal_likelihood())
    assert issubclass(NotPositiveDefiniteError, ValueError)


@pytest.mark.parametrize(
    ("X", "y", "match"),
    [
        (np.array([[0.0, np.nan]]), np.array([1.0]), "NaN"),
        (np.array([[0.0, np.inf]]), np.array([1.0]), "infinity"),
        (np.zeros((0, 2)), np.zeros(0), "0 sample"),
        (np.zeros((3, 2)), np.zeros(2), "inconsistent"),
        (np.zeros((2, 2)), np.array([0.0, np.nan]), "NaN"),
    ],
)
def test_fit_rejects_bad_data(X, y, match):
    with pytest.raises(ValueError, match=match):
        GaussianProcess().fit(X, y)


@pytest.mark.parametrize(
    ("params", "match"),
    [
        (dict(length_scale=-1.0), "length_scale"),
        (dict(length_scale=[1.0, 2.0, 3.0]), "length_scale"),
        (dict(noise_std=0.0), "noise_std"),
        (dict(signal_std=np.nan), "signal_std"),
        (dict(length_scale_bounds=(2.0, 1.0)), "bounds"),
    ],
)
def test_bad_hyperparameters_are_rejected(params, match):
    X, y = _data(10, 2)
    with pytest.raises(ValueError, match=match):
        GaussianProcess(**params).fit(X, y, optimize=True)


def test_online_and_prediction_input_checks():
    X, y = _data(10, 2)
    gp = GaussianProcess().fit(X, y)
    with pytest.raises(ValueError, match="shape"):
        gp.add([1.0, 2.0, 3.0], 0.0)
    with pytest.raises(ValueError, match="NaN"):
        gp.add([1.0, np.nan], 0.0)
    with pytest.raises(ValueError, match="finite"):
        gp.add([1.0, 2.0], np.inf)
    with pytest.raises(IndexError):
        gp.remove(10)
    with pytest.raises(ValueError, match="features"):
        gp.predict(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="NaN"):
        gp.predict(np.array([[0.0, np.nan]]))
    with pytest.raises(RuntimeError):
        gp.predict(X, return_std=True, return_cov=True)
    single = GaussianProcess().fit(X[:1], y[:1])
    with pytest.raises(ValueError, match="last"):
        single.remove(0)


def test_single_query_fast_path_equals_batch_prediction():
    X, y = _data(80, 3)
    gp = GaussianProcess(length_scale=[0.7, 1.1, 1.9]).fit(X, y)
    Xq = _data(5, 3, seed=2)[0]
    m, s = gp.predict(Xq, return_std=True)
    for i in range(5):
        mi, si = gp.predict(Xq[i : i + 1], return_std=True)
        assert mi.shape == si.shape == (1,)
        assert abs(mi[0] - m[i]) < 1e-12 and abs(si[0] - s[i]) < 1e-12
