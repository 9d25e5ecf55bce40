"""Behaviour shared by every model backed by a ``gpsafe._core.StructuredGP``: online removal,
refactoring, likelihood inspection and the likelihood fit. Subclasses build the core in ``fit``.

``native`` (the core itself) and ``n_parts`` are the public handles for code that hands the model
to C++ (``gpsafe.sim.episode.run_native_episode``). Nothing about the data is cached in Python:
sizes and training data are read from the core, so points a native episode adds are seen at once.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from sklearn.utils.validation import check_is_fitted

from gpsafe import _core
from gpsafe.learning._hyperparameters import FitResult, maximise_likelihood
from gpsafe.learning._validation import as_integer


class CoreBackedGP:
    """Mixin: everything that only needs ``self._core`` and ``self.random_state``.

    Threading: a model is not for concurrent use from several threads, except that any number
    of native episodes (``gpsafe.sim.episode.run_native_episode``, which runs without the GIL)
    may read it at once. While one runs, ``add``/``remove``/``refactor`` raise
    ``gpsafe._core.ConcurrentUseError`` (a ``RuntimeError``) instead of changing what the episode
    reads; an episode that *learns* into the model holds it exclusively, so then predictions and
    data reads raise too. ``fit`` builds a new core, which the running episode does not see.
    """

    _core: _core.StructuredGP

    def _n_parts_unfitted(self) -> int:  # subclasses whose structure depends on parameters
        return 1

    @property
    def native(self) -> _core.StructuredGP:
        """The C++ model (``gpsafe._core.StructuredGP``) this estimator wraps; NotFittedError before ``fit``.

        A new object after every ``fit``; ``add``/``remove`` change it in place."""
        self._check_fitted()
        return self._core

    @property
    def n_parts(self) -> int:
        """Number of kernel parts P (1 for a plain GP, m + 1 for the [1, u] models); known before ``fit``."""
        core = self.__dict__.get("_core")
        return int(core.n_parts) if core is not None else self._n_parts_unfitted()

    def _fit_hyperparameters(
        self, tie: np.ndarray, phi0: np.ndarray, bounds: np.ndarray, names: Sequence[str] | None = None
    ) -> FitResult:
        rng = np.random.default_rng(self.random_state)  # type: ignore[attr-defined]
        result = maximise_likelihood(
            self._core,
            tie,
            phi0,
            bounds,
            as_integer(self.n_restarts, "n_restarts"),  # type: ignore[attr-defined]
            rng,
            names=names,
            model=type(self).__name__,
        )
        self.optimizer_result_ = result
        return result

    def _check_fitted(self) -> None:
        # check_is_fitted costs microseconds; online loops call this every step
        if "_core" not in self.__dict__:
            check_is_fitted(self, "_core")

    @property
    def log_marginal_likelihood_value_(self) -> float:
        """LML (2.6) of the current training data at the current hyperparameters."""
        self._check_fitted()
        return self._core.log_marginal_likelihood()

    def remove(self, i: int):
        """Remove training point ``i`` (an integer, numpy integers too; negative counts from the end) in O(N^2)."""
        self._check_fitted()
        n = self._core.size
        index = as_integer(i, "index")  # refuses 1.7 (no truncation) and '1'
        if not -n <= index < n:
            raise IndexError(f"index {index} out of range for {n} training points")
        if n == 1:
            raise ValueError("cannot remove the last training point; fit new data instead")
        self._core.remove(index % n)
        return self

    def refactor(self):
        """Recompute the Cholesky factor from scratch (resets any jitter added so far)."""
        self._check_fitted()
        self._core.refactor()
        return self

    def log_marginal_likelihood(self, theta: object | None = None) -> float:
        """LML (2.6) of the training data at the fitted, or the given, core log-parameters."""
        self._check_fitted()
        if theta is None:
            return self._core.log_marginal_likelihood()
        saved = self._core.log_params()
        try:
            self._core.set_log_params(np.asarray(theta, dtype=float))
            return self._core.log_marginal_likelihood()
        finally:
            self._core.set_log_params(saved)

    @property
    def n_train_(self) -> int:
        self._check_fitted()
        return self._core.size

    @property
    def X_train_(self) -> np.ndarray:
        self._check_fitted()
        return self._core.X

    @property
    def y_train_(self) -> np.ndarray:
        self._check_fitted()
        return self._core.y

    @property
    def noise_std_(self) -> float:
        self._check_fitted()
        return self._core.noise_std

    @property
    def jitter_(self) -> float:
        """Jitter currently added to the kernel diagonal (0 unless the matrix needed it)."""
        self._check_fitted()
        return self._core.jitter
