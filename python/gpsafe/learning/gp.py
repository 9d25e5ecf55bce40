"""Exact GP regression (SE-ARD kernel) as a scikit-learn regressor with online updates.

``GaussianProcess`` behaves like ``sklearn.gaussian_process.GaussianProcessRegressor`` with
kernel ``ConstantKernel(signal_std**2) * RBF(length_scale)`` and ``alpha = noise_std**2`` (zero
prior mean, no target normalisation), but its Cholesky factor lives in C++ and is updated in
O(N^2) when a point is added or removed, so a controller can learn online.

``predict(..., return_std=True)`` returns the std of the latent function, without the noise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils.validation import validate_data

from gpsafe import _core
from gpsafe.learning._base import CoreBackedGP
from gpsafe.learning._hyperparameters import log_bounds
from gpsafe.learning._validation import as_point, as_scalar, positive_array, positive_scalar

_EMPTY = np.empty((0, 0))  # no weights: the plain GP has one unit-weight part
_NO_WEIGHT = np.empty(0)

NotPositiveDefiniteError = _core.NotPositiveDefiniteError
NotPositiveDefiniteError.__doc__ = (
    "The kernel matrix (plus noise) is not positive definite: its Cholesky factorisation failed "
    "(duplicate inputs with too little noise, or hyperparameters that make it singular)."
)


class GaussianProcess(CoreBackedGP, RegressorMixin, BaseEstimator):
    """Exact GP regressor with an SE kernel, analytic-gradient likelihood fit and O(N^2) updates.

    Parameters
    ----------
    length_scale : float or array of shape (n_features,)
        A float gives an isotropic kernel (one length-scale), an array an ARD kernel.
    signal_std, noise_std : float
        Kernel signal standard deviation ``sigma_f`` and observation noise ``sigma_n`` of (2.5).
    optimize : bool
        Default for ``fit(..., optimize=None)``: maximise the log marginal likelihood.
    length_scale_bounds, signal_std_bounds, noise_std_bounds : (low, high)
        Box bounds for the optimiser (positive values; searched in log-space).
    n_restarts : int
        Extra L-BFGS-B starts drawn uniformly in the log-bounds.
    random_state : int or None
        Seed of the restarts.
    budget : int or None
        Bounded-cost online learning: keep at most this many training points; an ``add`` at the
        budget first drops one (``budget_policy``), so each add and each prediction costs
        O(budget²) however long the run (``None``: unbounded, exact over everything added).
        The storage of the whole budget is reserved at ``fit``: the ``budget × budget`` Cholesky
        factor (8·budget² bytes: 80 MB at 3,162, 8 GB at 31,623) plus the points; a budget whose
        reservation exceeds the available memory is refused with the sizes (not ``bad_alloc``).
        ``set_params(budget=B)`` on a fitted GP applies ``B`` at once (refused if the GP holds
        more than ``B`` points: refit).
    budget_policy : ``"oldest"`` or ``"nearest"``
        What an add at the budget drops: the oldest point, or the stored point most correlated
        with the new one under the kernel (the most redundant: keeps coverage of the state space
        and the newest data where the plant is now).

    Notes
    -----
    Threading: native episodes may read the model from other threads (without the GIL); while
    one does, ``add``/``remove``/``refactor`` raise ``gpsafe._core.ConcurrentUseError``.

    Numerics: overflowing scales (``signal_std**2``, weights² × variance) raise where they are
    built. A posterior variance ``k(x,x) - kᵀK⁻¹k`` below its rounding resolution
    ``(N + 2) eps (k(x,x) + kᵀK⁻¹k)`` has no digits left; that resolution is reported instead
    (a conservative value, never an exact 0 that is really noise).
    """

    def __init__(
        self,
        length_scale: float | Sequence[float] = 1.0,
        signal_std: float = 1.0,
        noise_std: float = 0.1,
        optimize: bool = False,
        length_scale_bounds: tuple[float, float] = (1e-3, 1e3),
        signal_std_bounds: tuple[float, float] = (1e-3, 1e3),
        noise_std_bounds: tuple[float, float] = (1e-6, 1e1),
        n_restarts: int = 0,
        random_state: int | None = None,
        budget: int | None = None,
        budget_policy: str = "oldest",
    ) -> None:
        self.length_scale = length_scale
        self.signal_std = signal_std
        self.noise_std = noise_std
        self.optimize = optimize
        self.length_scale_bounds = length_scale_bounds
        self.signal_std_bounds = signal_std_bounds
        self.noise_std_bounds = noise_std_bounds
        self.n_restarts = n_restarts
        self.random_state = random_state
        self.budget = budget
        self.budget_policy = budget_policy

    # ----------------------------------------------------------------- fitting
    def fit(self, X: object, y: object, optimize: bool | None = None) -> GaussianProcess:
        """Fit to (X, y); with ``optimize`` (default ``self.optimize``) maximise the likelihood."""
        X, y = validate_data(self, X, y, y_numeric=True, dtype=np.float64, ensure_min_samples=1)
        d = X.shape[1]
        isotropic = np.ndim(self.length_scale) == 0
        ell = positive_array(self.length_scale, d, "length_scale")
        kernel = _core.SEKernel(ell, positive_scalar(self.signal_std, "signal_std"))
        budget = self._budget()
        if budget and X.shape[0] > budget:
            raise ValueError(f"fit got {X.shape[0]} points, more than budget={budget}")
        self._core = _core.StructuredGP([kernel], positive_scalar(self.noise_std, "noise_std"), False)
        self._core.fit(np.ascontiguousarray(X), _EMPTY, np.ascontiguousarray(y))
        if self.optimize if optimize is None else optimize:
            self._optimize(d, isotropic)
        if budget:
            self._core.set_budget(budget, self.budget_policy)
        return self

    def _budget(self) -> int:
        return _checked_budget(self.budget, self.budget_policy, getattr(self, "n_features_in_", 1))

    def _fitted(self) -> bool:
        return getattr(self, "_core", None) is not None

    def set_params(self, **params: object) -> GaussianProcess:
        """scikit-learn's ``set_params``; on a fitted GP a new ``budget``/``budget_policy`` applies
        at once to the points it holds (a budget below them is refused: refit to apply it)."""
        if self._fitted() and ("budget" in params or "budget_policy" in params):
            budget = params.get("budget", self.budget)
            policy = params.get("budget_policy", self.budget_policy)
            b = _checked_budget(budget, policy, self.n_features_in_)
            held = self.n_train_
            if b and b < held:
                raise ValueError(
                    f"set_params(budget={budget!r}): this fitted GP holds {held} points, more than the "
                    f"budget; refit (fit) with at most {b} points to apply it"
                )
            super().set_params(**params)
            self._core.set_budget(b, str(policy))
            return self
        super().set_params(**params)
        return self

    def _optimize(self, d: int, isotropic: bool) -> None:
        n_ell = 1 if isotropic else d
        tie = np.zeros((d + 2, n_ell + 2))  # theta = [log l_1..l_d, log sf, log sn]
        tie[:d, :n_ell] = np.ones((d, 1)) if isotropic else np.eye(d)
        tie[d, n_ell] = tie[d + 1, n_ell + 1] = 1.0
        theta0 = self._core.log_params()
        phi0 = np.concatenate([theta0[:1] if isotropic else theta0[:d], theta0[d:]])
        bounds = log_bounds(
            [self.length_scale_bounds] * n_ell + [self.signal_std_bounds, self.noise_std_bounds]
        )
        names = ["length_scale"] if isotropic else [f"length_scale[{i}]" for i in range(d)]
        self._fit_hyperparameters(tie, phi0, bounds, [*names, "signal_std", "noise_std"])

    # ------------------------------------------------------------- prediction
    def _queries(self, X: object) -> np.ndarray:
        # Fast path for control loops: a C-contiguous float64 matrix of the right width goes
        # straight to C++ (which checks NaN/Inf); everything else gets scikit-learn's checks.
        if (
            isinstance(X, np.ndarray)
            and X.dtype == np.float64
            and X.ndim == 2
            and X.shape[1] == self.n_features_in_
            and X.shape[0] > 0
            and X.flags.c_contiguous
        ):
            return X
        shape = getattr(X, "shape", None)  # not np.shape: estimator checks pass objects refusing it
        if isinstance(shape, tuple) and len(shape) == 2 and shape[0] == 0:
            raise ValueError(f"X is an empty batch (shape {shape}): give at least one query point")
        return np.ascontiguousarray(validate_data(self, X, reset=False, dtype=np.float64))

    def predict(self, X: object, return_std: bool = False, return_cov: bool = False):
        """Posterior mean at X; with ``return_std`` or ``return_cov`` also the latent std / covariance."""
        if return_std and return_cov:
            raise RuntimeError("At most one of return_std or return_cov can be requested.")
        self._check_fitted()
        Xq = self._queries(X)
        if return_std and Xq.shape[0] == 1:  # one query (a control step): scalar fast path
            m, v = self._core.predict_one(Xq[0], _NO_WEIGHT)
            return np.array([m]), np.array([math.sqrt(v)])
        mean, var, cov = self._core.predict(Xq, _EMPTY, return_std, return_cov)
        if return_std:
            return mean, np.sqrt(var)
        if return_cov:
            return mean, cov
        return mean

    def posterior(self, X: object) -> tuple[np.ndarray, np.ndarray]:
        """Posterior mean (M,) and full latent covariance (M, M) at the rows of X."""
        return self.predict(X, return_cov=True)

    # ---------------------------------------------------------- online update
    def add(self, x: object, y: object) -> GaussianProcess:
        """Add one training point in O(N^2) (Cholesky row append); hyperparameters unchanged. At the
        budget (if any) one point is dropped first (``budget_policy``; counted in ``n_evicted_``)."""
        self._check_fitted()
        self._core.add(as_point(x, self.n_features_in_), _NO_WEIGHT, as_scalar(y))
        return self

    def reserve(self, n: int) -> GaussianProcess:
        """Storage for ``n`` training points now, so an online loop adding up to ``n`` never
        reallocates (a reallocation copies the factor: a spike of milliseconds at large N). The
        ``n × n`` factor is 8·n² bytes: more than the available memory is refused."""
        self._check_fitted()
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 0 <= n <= _MAX_POINTS:
            raise ValueError(f"reserve: n must be an integer in [0, {_MAX_POINTS}], got {n!r}")
        _check_reservation(int(n), self.n_features_in_, f"reserve({n})")
        self._core.reserve(int(n))
        return self

    @property
    def n_evicted_(self) -> int:
        """Points the budget has dropped since the last fit."""
        self._check_fitted()
        return int(self._core.evicted)

    @property
    def length_scale_(self) -> np.ndarray:
        self._check_fitted()
        return self._core.parts[0].length_scales

    @property
    def signal_std_(self) -> float:
        self._check_fitted()
        return self._core.parts[0].signal_std


#: the C++ core counts points in a 32-bit int
_MAX_POINTS = 2**31 - 1


def _checked_budget(budget: object, policy: object, d: int) -> int:
    """The budget as an int (0: none), or ``ValueError`` naming the argument: a budget must be a
    positive integer whose reserved storage (:func:`_check_reservation`) fits in memory."""
    if policy not in ("oldest", "nearest"):
        raise ValueError(f"budget_policy must be 'oldest' or 'nearest', got {policy!r}")
    if budget is None:
        return 0
    if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 1:
        raise ValueError(f"budget must be a positive integer or None, got {budget!r}")
    if budget > _MAX_POINTS:
        raise ValueError(
            f"budget must be at most {_MAX_POINTS} (the core counts points in 32 bits), got {budget}"
        )
    _check_reservation(int(budget), d, f"budget={budget}")
    return int(budget)


def _available_bytes() -> int | None:
    """Memory available to a new allocation (``MemAvailable``), or ``None`` if unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        import os

        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def _reserved_bytes(n: int, d: int) -> int:
    """What the core allocates for ``n`` points of dimension ``d``: the ``n × n`` Cholesky buffer
    and, per point, its inputs, weight, target and whitened target."""
    return 8 * n * n + 8 * n * (d + 3)


def _check_reservation(n: int, d: int, what: str) -> None:
    need, have = _reserved_bytes(n, d), _available_bytes()
    if have is not None and need > have:
        raise ValueError(
            f"{what} reserves its whole storage up front — the {n} x {n} Cholesky factor, "
            f"{_size(need)} — but {_size(have)} of memory is available; use a smaller budget"
        )


def _size(b: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if b < 1000 or unit == "PB":
            return f"{b:.3g} {unit}"
        b /= 1000
    return f"{b:.3g} PB"
