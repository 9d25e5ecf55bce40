"""Maximum-likelihood hyperparameters for the C++ GP core, shared by every GP model.

The core exposes its log-hyperparameters ``theta`` and the analytic gradient of the log
marginal likelihood. Models tie parameters (an isotropic length-scale, the shared set of the
affine-dot-product kernel) through a 0/1 matrix ``T`` with ``theta = T @ phi``; the optimiser
works on the free vector ``phi`` inside log-space box bounds, with L-BFGS-B and random restarts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from gpsafe import _core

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
) -> FitResult:
    """Maximise the LML over ``phi`` (theta = tie @ phi); leaves ``core`` at the optimum."""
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
    return FitResult(best_phi, core.log_marginal_likelihood(), len(starts))
