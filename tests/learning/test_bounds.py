"""Lemma 2.1.1 both ways, and the information gain of a data set against scikit-learn's kernels."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sklearn.gaussian_process.kernels import RBF

from gpsafe.learning import CompoundGP, GaussianProcess
from gpsafe.learning.bounds import implied_rho, information_gain, lemma_psi, lemma_rho


def test_lemma_psi_is_the_printed_formula_and_lemma_rho_inverts_it():
    assert lemma_psi(0.05, 1.0, 0.5, 99) == pytest.approx(math.sqrt(2 + 150 * math.log(100 / 0.05) ** 3))
    for rho in (1e-6, 0.01, 0.05, 0.5):
        for b, g, n in ((0.0, 2.0, 300), (3.0, 0.1, 10), (0.5, 40.0, 5000)):
            assert lemma_rho(lemma_psi(rho, b, g, n), b, g, n) == pytest.approx(rho, rel=1e-9)
    # the thesis's psi = 1.2 implies no rho once the data carry any information (N >= 1)
    assert lemma_rho(1.2, 0.0, 1.0, 300) is None
    assert lemma_rho(1.0, 1.0, 0.1, 10) is None  # psi^2 <= 2B
    assert lemma_rho(2.0, 0.0, 0.0, 10) == 0.0  # nothing learned: any rho
    psi_a, psi_b = lemma_psi(0.01, 0.0, 0.5, 100), lemma_psi(0.02, 0.0, 0.5, 100)
    assert psi_a > 300  # what rho = 0.01 costs with 100 points of gain 0.5
    assert implied_rho([psi_a, psi_b], 0.5, 100) == pytest.approx(0.03)  # union bound
    assert implied_rho([psi_a, 1.2], 0.5, 100) is None
    for bad in (dict(rho=0.0), dict(rho=1.0), dict(rkhs_bound=-1.0), dict(info_gain=math.nan), dict(n=2.5)):
        kw = {"rho": 0.05, "rkhs_bound": 0.0, "info_gain": 1.0, "n": 10, **bad}
        with pytest.raises(ValueError):
            lemma_psi(**kw)


def test_information_gain_of_a_gp_equals_half_logdet_with_sklearn_kernels():
    rng = np.random.default_rng(4)
    X = rng.uniform(-2, 2, size=(60, 2))
    y = np.sin(X[:, 0]) + 0.1 * rng.normal(size=60)
    gp = GaussianProcess(length_scale=[0.7, 1.3], signal_std=1.5, noise_std=0.2).fit(X, y)
    K = 1.5**2 * RBF([0.7, 1.3])(X)
    want = 0.5 * np.linalg.slogdet(np.eye(60) + K / (0.2**2 + gp.native.jitter))[1]
    assert information_gain(gp) == pytest.approx(want, rel=1e-10)
    # compound GP: weighted parts k_f + u u' k_g
    U = rng.uniform(-3, 3, size=(60, 1))
    cgp = CompoundGP(n_inputs=1, f_length_scale=0.9, g_length_scale=0.5, g_signal_std=0.3, optimize=False)
    cgp.fit(X, U, y)
    f, g = cgp.native.parts
    Kc = f.signal_std**2 * RBF(np.asarray(f.length_scales))(X) + np.outer(U, U) * g.signal_std**2 * RBF(
        np.asarray(g.length_scales)
    )(X)
    noise = cgp.native.noise_std**2 + cgp.native.jitter
    want = 0.5 * np.linalg.slogdet(np.eye(60) + Kc / noise)[1]
    assert information_gain(cgp) == pytest.approx(want, rel=1e-10)
    assert information_gain(GaussianProcess().fit(X[:1], y[:1])) > 0
