"""The GP budget's limits (issue 24): a budget set on a fitted GP applies (or is refused), and a
budget (or reserve) whose up-front storage cannot fit is refused with the sizes, not bad_alloc."""

from __future__ import annotations

import numpy as np
import pytest

import gpsafe.learning.gp as gp_module
from gpsafe.learning import GaussianProcess


def data(n, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-3, 3, size=(n, 2))
    return X, np.sin(X[:, 0]) + 0.1 * X[:, 1]


def test_set_params_budget_on_a_fitted_gp_applies_or_is_refused():
    X, y = data(71)
    gp = GaussianProcess(length_scale=1.0, noise_std=0.1).fit(X[:51], y[:51])
    with pytest.raises(ValueError, match=r"set_params\(budget=10\): this fitted GP holds 51 points"):
        gp.set_params(budget=10)
    assert gp.budget is None  # nothing changed by the refused call
    gp.set_params(budget=60, budget_policy="oldest")
    for x, t in zip(X[51:], y[51:], strict=True):
        gp.add(x, t)
    assert gp.n_train_ == 60 and gp.n_evicted_ == 11
    # the independent reference: a GP built with that budget from the start, same stream
    ref = GaussianProcess(length_scale=1.0, noise_std=0.1, budget=60).fit(X[:51], y[:51])
    for x, t in zip(X[51:], y[51:], strict=True):
        ref.add(x, t)
    Xq = data(5, seed=1)[0]
    m, s = gp.predict(Xq, return_std=True)
    m_ref, s_ref = ref.predict(Xq, return_std=True)
    np.testing.assert_allclose(m, m_ref, rtol=1e-12, atol=1e-12 * np.abs(m_ref).max())
    np.testing.assert_allclose(s, s_ref, rtol=1e-12, atol=1e-12 * s_ref.max())
    gp.set_params(budget=None)  # unbounded again: the next add keeps every point
    gp.add(X[0], y[0])
    assert gp.n_train_ == 61


@pytest.mark.parametrize(
    ("budget", "match"),
    [
        (2**31, r"budget must be at most 2147483647"),
        (
            10**6,
            r"budget=1000000 reserves its whole storage up front — the 1000000 x 1000000 Cholesky factor, 8 TB",
        ),
    ],
)
def test_a_budget_that_cannot_be_reserved_is_refused_with_its_size(budget, match):
    X, y = data(5)
    with pytest.raises(ValueError, match=match):
        GaussianProcess(budget=budget).fit(X, y)
    gp = GaussianProcess().fit(X, y)
    with pytest.raises(ValueError, match=match):
        gp.set_params(budget=budget)


def test_the_reservation_is_checked_against_the_available_memory(monkeypatch):
    monkeypatch.setattr(gp_module, "_available_bytes", lambda: 4_000_000)  # 4 MB free
    X, y = data(5)
    GaussianProcess(budget=500).fit(X, y)  # 2 MB: fits
    with pytest.raises(
        ValueError, match=r"budget=1000 reserves .* 8\.04 MB — but 4 MB of memory is available"
    ):
        GaussianProcess(budget=1000).fit(X, y)
    with pytest.raises(ValueError, match=r"reserve\(1000\) reserves"):
        GaussianProcess().fit(X, y).reserve(1000)
    with pytest.raises(ValueError, match=r"reserve: n must be an integer"):
        GaussianProcess().fit(X, y).reserve(-1)


def test_inputs_whose_kernel_overflows_are_a_value_error_naming_U():
    """Was a bare OverflowError from the core; now a ValueError (still an OverflowError) naming U."""
    from gpsafe.learning import CompoundGP

    rng = np.random.default_rng(0)
    with pytest.raises(
        ValueError, match=r"U \(the inputs, largest \|U\| = \d\.\d+e\+159\) with g_signal_std = 1\.0"
    ) as exc:
        CompoundGP().fit(rng.random((5, 2)), rng.random((5, 1)) * 1e160, np.zeros(5))
    assert isinstance(exc.value, OverflowError)


def test_an_empty_batch_of_queries_says_so():
    X, y = data(5)
    gp = GaussianProcess().fit(X, y)
    for call in (gp.predict, gp.posterior, lambda q: gp.predict(q, return_std=True)):
        with pytest.raises(
            ValueError, match=r"X is an empty batch \(shape \(0, 2\)\): give at least one query"
        ):
            call(np.zeros((0, 2)))
