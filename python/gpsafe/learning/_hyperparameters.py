"""Maximum-likelihood hyperparameters for the C++ GP core, shared by every GP model.

The core exposes its log-hyperparameters ``theta`` and the analytic gradient of the log
marginal likelihood. Models tie parameters (an isotropic length-scale, the shared set of the
affine-dot-product kernel) through a 0/1 matrix ``T`` with ``theta = T @ phi``; the optimiser
works on the free vector ``phi`` inside log-space box bounds, with L-BFGS-B and random restarts.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from sklearn.exceptions import ConvergenceWarning

from gpsafe import _core
from gpsafe._checks import user_stacklevel

_FAILED = 1e25  # objective value reported where the kernel matrix cannot be factored


@dataclass(frozen=True)
class FitResult:
    """Best free log-parameters found and their log marginal likelihood."""

    phi: np.ndarray
    log_marginal_likelihood: float
    n_starts: int


def log_bounds(bounds: Sequence[tuple[float, float]]) -> np.ndarray:
    """Positive (low, high) bounds -> log-space array of shape (k, 2), validated."""
    b = np.asarray(bounds, dtype=float)
    if (
        b.ndim != 2
        or b.shape[1] != 2
        or not np.all(np.isfinite(b))
        or np.any(b <= 0)
        or np.any(b[:, 0] > b[:, 1])
    ):
        raise ValueError(f"hyperparameter bounds must be finite pairs 0 < low <= high, got {bounds!r}")
    return np.log(b)


def maximise_likelihood(
    core: _core.StructuredGP,
    tie: np.ndarray,
    phi0: np.ndarray,
    bounds: np.ndarray,
    n_restarts: int,
    rng: np.random.Generator,
    names: Sequence[str] | None = None,
    model: str = "GP",
) -> FitResult:
    """Maximise the LML over ``phi`` (theta = tie @ phi); leaves ``core`` at the optimum.

    A free parameter that ends on a bound of its box (``names`` name them) gets the
    ``ConvergenceWarning`` scikit-learn gives for the same case: the likelihood wanted a value
    beyond the bound, so widening it and fitting again may find a better one."""
    if n_restarts < 0:
        raise ValueError(f"n_restarts must be >= 0, got {n_restarts}")

    def objective(phi: np.ndarray) -> tuple[float, np.ndarray]:
        try:
            core.set_log_params(tie @ phi)
        except _core.NotPositiveDefiniteError:
            return _FAILED, np.zeros_like(phi)
        return -core.log_marginal_likelihood(), -(tie.T @ core.lml_gradient())

    starts = [np.clip(phi0, bounds[:, 0], bounds[:, 1])]
    starts += [rng.uniform(bounds[:, 0], bounds[:, 1]) for _ in range(n_restarts)]
    best_phi, best_value = None, np.inf
    for start in starts:
        res = minimize(objective, start, jac=True, method="L-BFGS-B", bounds=bounds)
        if res.fun < best_value:
            best_phi, best_value = res.x, float(res.fun)
    if best_phi is None or best_value >= _FAILED:
        raise _core.NotPositiveDefiniteError(
            "hyperparameter optimisation found no point where the kernel matrix is positive definite"
        )
    core.set_log_params(tie @ best_phi)
    warn_at_bounds(best_phi, bounds, names, model)
    return FitResult(best_phi, core.log_marginal_likelihood(), len(starts))


def warn_at_bounds(phi: np.ndarray, bounds: np.ndarray, names: Sequence[str] | None, model: str) -> None:
    """``ConvergenceWarning`` for every log-parameter on (close to, as scikit-learn's
    ``np.isclose`` of the log values) the lower or upper end of its box."""
    close = np.isclose(bounds, np.asarray(phi, dtype=float)[:, None])
    for i, (lo, hi) in enumerate(close):
        if not (lo or hi):
            continue
        name = names[i] if names is not None and i < len(names) else f"hyperparameter {i}"
        side, b = ("lower", bounds[i, 0]) if lo else ("upper", bounds[i, 1])
        warnings.warn(
            f"{model}: the fitted {name} = {np.exp(phi[i]):.6g} is at its {side} bound {np.exp(b):.6g}; "
            f"the likelihood wants it beyond: widen the bound ({_bounds_name(name)}) and fit again "
            "(scikit-learn warns alike)",
            ConvergenceWarning,
            stacklevel=user_stacklevel(),
        )


def _bounds_name(name: str) -> str:
    """The estimator option that bounds ``name`` (``length_scale[0]`` -> ``length_scale_bounds``)."""
    for kind in ("length_scale", "signal_std", "noise_std"):
        if kind in name:
            return f"{kind}_bounds"
    return "its bounds"
