"""CompoundGP / AffineDotProductGP against a dense textbook computation of (6.12)-(6.16)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from gpsafe.learning import AffineDotProductGP, CompoundGP


def _se(A: np.ndarray, B: np.ndarray, ell: np.ndarray, sf: float) -> np.ndarray:
    diff = (A[:, None, :] - B[None, :, :]) / ell
    return sf**2 * np.exp(-0.5 * np.sum(diff**2, axis=-1))


def _data(n: int = 40, d: int = 2, m: int = 2, seed: int = 0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-2, 2, size=(n, d))
    U = rng.uniform(-1, 1, size=(n, m))
    f = np.sin(X[:, 0]) * np.cos(X[:, 1])
    g = np.column_stack([1.0 + 0.3 * X[:, 0], -0.5 + 0.2 * X[:, 1] ** 2])[:, :m]
    y = f + np.sum(g * U, axis=1) + 0.05 * rng.normal(size=n)
    return X, U, y


PARAMS = dict(
    n_inputs=2,
    f_length_scale=[1.0, 0.8],
    f_signal_std=1.2,
    g_length_scale=[[0.7, 1.1], [1.5, 0.6]],
    g_signal_std=[0.6, 0.4],
    noise_std=0.07,
)


def _dense_posterior(X, U, y, x):
    ells = [np.array(PARAMS["f_length_scale"])] + [np.array(r) for r in PARAMS["g_length_scale"]]
    sfs = [PARAMS["f_signal_std"], *PARAMS["g_signal_std"]]
    W = np.column_stack([np.ones(len(X)), U])
    K = sum(np.outer(W[:, p], W[:, p]) * _se(X, X, ells[p], sfs[p]) for p in range(3))
    K += PARAMS["noise_std"] ** 2 * np.eye(len(X))
    Cc = np.column_stack([W[:, p] * _se(X, x[None, :], ells[p], sfs[p])[:, 0] for p in range(3)])
    mean = Cc.T @ np.linalg.solve(K, y)
    cov = np.diag(np.square(sfs)) - Cc.T @ np.linalg.solve(K, Cc)
    return mean, cov


def test_joint_posterior_matches_dense_computation():
    X, U, y = _data()
    gp = CompoundGP(**PARAMS).fit(X, U, y)
    x = np.array([0.3, -0.4])
    mean, cov = gp.posterior(x)
    mean_r, cov_r = _dense_posterior(X, U, y, x)
    np.testing.assert_allclose(mean, mean_r, atol=1e-10)
    np.testing.assert_allclose(cov, cov_r, atol=1e-10)
    assert np.abs(cov_r[1, 2]) > 1e-4  # the cross-covariance the thesis's (6.13) drops is real


def test_parts_form_is_the_diagonal_and_predict_is_the_affine_image():
    X, U, y = _data()
    gp = CompoundGP(**PARAMS).fit(X, U, y)
    x, u = np.array([-0.8, 1.1]), np.array([0.4, -0.9])
    mean, cov = gp.posterior(x)
    parts = gp.posterior_parts(x)
    assert parts.mean_f == pytest.approx(mean[0])
    np.testing.assert_allclose(parts.mean_g, mean[1:])
    np.testing.assert_allclose(np.r_[parts.std_f, parts.std_g], np.sqrt(np.diag(cov)))
    w = np.r_[1.0, u]
    m, s = gp.predict(x[None, :], u[None, :], return_std=True)
    assert m[0] == pytest.approx(w @ mean, abs=1e-12)
    assert s[0] == pytest.approx(np.sqrt(w @ cov @ w), abs=1e-12)
    batch_mean, batch_cov = gp.posterior(np.vstack([x, x + 0.1]))
    assert batch_mean.shape == (2, 3)
    assert batch_cov.shape == (2, 3, 3)
    np.testing.assert_allclose(batch_cov[0], cov)


def test_learns_drift_and_gain_separately():
    rng = np.random.default_rng(1)
    X = rng.uniform(-2, 2, size=(150, 1))
    U = rng.uniform(-2, 2, size=(150, 1))
    y = np.sin(X[:, 0]) + (0.5 + 0.2 * X[:, 0]) * U[:, 0] + 0.01 * rng.normal(size=150)
    gp = CompoundGP(n_inputs=1, f_length_scale=1.0, g_length_scale=1.5, noise_std=0.01).fit(X, U, y)
    for x in (-1.0, 0.0, 1.2):
        mean, cov = gp.posterior([x])
        assert mean[0] == pytest.approx(np.sin(x), abs=0.05)
        assert mean[1] == pytest.approx(0.5 + 0.2 * x, abs=0.05)
        assert np.all(np.diag(cov) < 0.05)


def test_affine_dot_product_is_compound_with_tied_hyperparameters():
    X, U, y = _data()
    adp = AffineDotProductGP(n_inputs=2, length_scale=0.9, signal_std=0.7, noise_std=0.1).fit(X, U, y)
    same = CompoundGP(
        n_inputs=2, f_length_scale=0.9, f_signal_std=0.7, g_length_scale=0.9, g_signal_std=0.7, noise_std=0.1
    ).fit(X, U, y)
    for a, b in zip(adp.posterior([0.1, 0.2]), same.posterior([0.1, 0.2]), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
    adp.fit(X, U, y, optimize=True)
    theta = adp._core.log_params().reshape(-1)
    d = 2
    blocks = theta[:-1].reshape(3, d + 1)
    assert np.ptp(blocks, axis=0).max() == 0.0  # every part kept the one shared set
    assert np.ptp(blocks[:, :d]) == 0.0  # isotropic start stays isotropic


def test_optimisation_reaches_a_local_optimum_of_the_likelihood():
    X, U, y = _data(n=60)
    gp = CompoundGP(n_inputs=2, f_length_scale=1.0, g_length_scale=1.0, g_signal_std=0.5, noise_std=0.2)
    gp.fit(X, U, y)
    start = gp.log_marginal_likelihood()
    gp.fit(X, U, y, optimize=True)
    assert gp.log_marginal_likelihood_value_ > start
    # an independent derivative-free search from the optimum finds nothing better
    theta = gp._core.log_params()
    tie = _free_to_core(theta.size)
    phi = np.array([theta[0], theta[1], theta[2], theta[4], theta[5], theta[6], theta[7]])
    res = minimize(
        lambda p: -gp.log_marginal_likelihood(tie @ p),
        phi,
        method="Nelder-Mead",
        options=dict(maxiter=400, xatol=1e-6, fatol=1e-9),
    )
    assert -res.fun <= gp.log_marginal_likelihood_value_ + 1e-4


def _free_to_core(n_theta: int) -> np.ndarray:
    # isotropic parts in 2-D: theta = [l_f, l_f, sf_f, l_g1, l_g1, sf_g1, l_g2, l_g2, sf_g2, sn]
    tie = np.zeros((n_theta, 7))
    for col, rows in enumerate([[0, 1], [2], [3, 4], [5], [6, 7], [8], [9]]):
        tie[rows, col] = 1.0
    return tie


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(U=np.zeros((40, 3))), "U must have shape"),
        (dict(y=np.zeros(39)), "y must have shape"),
        (dict(X=np.full((40, 2), np.nan)), "NaN"),
        (dict(X=np.zeros((0, 2)), U=np.zeros((0, 2)), y=np.zeros(0)), "non-empty"),
    ],
)
def test_fit_input_validation(kwargs, match):
    X, U, y = _data()
    args = dict(X=X, U=U, y=y) | kwargs
    with pytest.raises(ValueError, match=match):
        CompoundGP(n_inputs=2).fit(args["X"], args["U"], args["y"])


def test_online_and_query_validation():
    X, U, y = _data()
    gp = CompoundGP(n_inputs=2).fit(X, U, y)
    with pytest.raises(ValueError, match="u must have shape"):
        gp.add(X[0], [1.0], 0.0)
    with pytest.raises(ValueError, match="NaN"):
        gp.posterior([np.nan, 0.0])
    with pytest.raises(ValueError, match="shape"):
        gp.posterior([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="n_inputs"):
        CompoundGP(n_inputs=0).fit(X, U, y)
    with pytest.raises(ValueError, match="g_length_scale"):
        CompoundGP(n_inputs=2, g_length_scale=np.ones((3, 2))).fit(X, U, y)
