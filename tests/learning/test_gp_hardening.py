"""Issue 11: the GP core must not hang, crash or claim a certainty it does not have.

Hang and crash cases run in a child process with a timeout: before the fix each of the
overflow cases looped forever inside the jitter escalation (Ctrl-C ignored).
"""

from __future__ import annotations

import subprocess
import sys

import mpmath
import numpy as np
import pytest

from gpsafe import _core
from gpsafe.learning import CompoundGP, GaussianProcess

_SETUP = "import numpy as np\nfrom gpsafe.learning import CompoundGP, GaussianProcess\nrng = np.random.default_rng(0)\n"

OVERFLOW_CASES = {
    "signal_std=1e300": (
        "GaussianProcess(signal_std=1e300).fit(rng.random((5, 2)), np.zeros(5))",
        "ValueError",
    ),
    "noise_std=1e300": (
        "GaussianProcess(noise_std=1e300).fit(rng.random((5, 2)), np.zeros(5))",
        "ValueError",
    ),
    "log-noise 400": (
        "g = GaussianProcess().fit(rng.random((5, 2)), np.zeros(5))\n"
        "th = g._core.log_params(); th[-1] = 400.0\n"
        "g.log_marginal_likelihood(th)",
        "ValueError",
    ),
    "g_signal_std=1e200": (
        "CompoundGP(g_signal_std=1e200).fit(rng.random((5, 2)), rng.random((5, 1)), np.zeros(5))",
        "ValueError",
    ),
    "U * 1e160": (
        "CompoundGP().fit(rng.random((5, 2)), rng.random((5, 1)) * 1e160, np.zeros(5))",
        "OverflowError",
    ),
}


def run_child(code: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter; a hang fails the test through the timeout."""
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout)


def test_overflowing_scales_raise_instead_of_hanging():
    """Every case in one child (imports are slow); a hang in any fails through the timeout."""
    code = _SETUP
    for name, (case, error) in OVERFLOW_CASES.items():
        code += f"try:\n    exec({case!r})\nexcept {error} as e:\n    print({name!r}, 'RAISED', e)\n"
    r = run_child(code)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    for name in OVERFLOW_CASES:
        line = next((ln for ln in lines if ln.startswith(name)), "")
        assert "RAISED" in line, (name, r.stdout)
        assert "overflow" in line or "not a finite positive double" in line, line


def _exact_std(X: np.ndarray, sf: float, sn: float, ell: float, q: np.ndarray) -> float:
    """Latent posterior std at q from a 400-digit computation (an independent reference)."""
    with mpmath.workdps(400):
        sf2, sn2 = mpmath.mpf(sf) ** 2, mpmath.mpf(sn) ** 2

        def k(a, b):
            r2 = sum(
                (mpmath.mpf(float(ai)) - mpmath.mpf(float(bi))) ** 2 for ai, bi in zip(a, b, strict=True)
            )
            return sf2 * mpmath.exp(-r2 / (2 * mpmath.mpf(ell) ** 2))

        n = len(X)
        K = mpmath.matrix(n, n)
        for i in range(n):
            for j in range(n):
                K[i, j] = k(X[i], X[j]) + (sn2 if i == j else 0)
        ks = mpmath.matrix([k(X[i], q) for i in range(n)])
        var = k(q, q) - (ks.T * mpmath.lu_solve(K, ks))[0]
        return float(mpmath.sqrt(var))


def test_huge_signal_variance_never_reports_std_zero_at_a_training_point():
    """signal_std=1e150 gave std exactly 0 at training points: k(x,x) - k^T K^-1 k cancels."""
    X = np.random.default_rng(1).random((5, 2))
    gp = GaussianProcess(signal_std=1e150, noise_std=0.1).fit(X, np.zeros(5))
    exact = _exact_std(X, 1e150, 0.1, 1.0, X[0])
    assert 0 < exact <= 0.1  # the truth: noise-limited
    _, std_one = gp.predict(X[:1], return_std=True)
    _, std_all = gp.predict(X, return_std=True)
    _, cov = gp.predict(X, return_cov=True)
    for s in (std_one[0], std_all[0], np.sqrt(cov[0, 0])):
        assert np.isfinite(s) and s >= exact  # conservative: never certainty from noise


def test_ordinary_scales_match_the_exact_posterior_std():
    """The resolution floor must not touch ordinary variances (same data, sf = 1)."""
    X = np.random.default_rng(1).random((5, 2))
    gp = GaussianProcess(signal_std=1.0, noise_std=0.1).fit(X, np.zeros(5))
    q = np.array([0.3, 0.7])
    for point in (X[0], q):
        _, std = gp.predict(point[None, :], return_std=True)
        assert std[0] == pytest.approx(_exact_std(X, 1.0, 0.1, 1.0, point), rel=1e-9)


def test_compound_predict_with_overflowing_input_is_an_error_not_std_zero():
    rng = np.random.default_rng(2)
    gp = CompoundGP().fit(rng.random((5, 2)), rng.random((5, 1)), rng.random(5))
    with pytest.raises(OverflowError, match="not finite"):
        gp.predict(rng.random((1, 2)), np.array([[1e200]]), return_std=True)
    with pytest.raises(OverflowError):
        gp.add(rng.random(2), [1e200], 0.0)
    assert gp.n_train_ == 5


def test_remove_takes_integers_only():
    rng = np.random.default_rng(3)
    X, y = rng.random((6, 2)), rng.random(6)
    gp = GaussianProcess().fit(X, y)
    for bad in (1.7, "1", True, None, 1.0):
        with pytest.raises(TypeError, match="integer"):
            gp.remove(bad)
    assert gp.n_train_ == 6
    gp.remove(np.int64(2)).remove(np.int32(-1))  # numpy integers are integers
    ref = GaussianProcess().fit(np.delete(X, [2, 5], axis=0), np.delete(y, [2, 5]))
    np.testing.assert_allclose(gp.predict(X), ref.predict(X), rtol=1e-10, atol=1e-12)
    with pytest.raises(IndexError):
        gp.remove(np.int64(4))


def test_n_restarts_is_not_truncated():
    X = np.random.default_rng(4).random((6, 1))
    with pytest.raises(TypeError, match="n_restarts"):
        GaussianProcess(optimize=True, n_restarts=1.5).fit(X, X[:, 0])


def test_se_kernel_checks_sizes():
    k = _core.SEKernel(np.ones(2), 1.0)
    for a, b in ((np.ones(1), np.ones(5)), (np.ones(3), np.ones(2)), (np.ones(2), np.ones(1))):
        with pytest.raises(ValueError, match="2 entries"):
            k(a, b)
        with pytest.raises(ValueError, match="2 entries"):
            k.gradient(a, b)
    with pytest.raises(ValueError, match="NaN"):
        k(np.array([np.nan, 0.0]), np.ones(2))
    assert k(np.zeros(2), np.ones(2)) == pytest.approx(np.exp(-1.0))


def test_se_kernel_huge_dimension_mismatch_is_an_error_not_a_segfault():
    code = (
        "import numpy as np\nfrom gpsafe import _core\nk = _core.SEKernel(np.ones(2), 1.0)\n"
        "try:\n    k(np.ones(10**7), np.ones(2))\nexcept ValueError as e:\n    print('RAISED', e)\n"
    )
    r = run_child(code)
    assert r.returncode == 0 and "RAISED" in r.stdout, (r.returncode, r.stderr[-500:])
