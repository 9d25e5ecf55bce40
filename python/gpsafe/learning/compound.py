"""Compound-kernel GP for control-affine residuals (thesis (6.10)-(6.16)).

The residual of a barrier's highest-order condition is affine in the input,
``Δβ(x, u) = Δβ_f(x) + Δβ_g(x) u``, so it is modelled with the kernel
``k_f(x, x') + Σ_i u_i u'_i k_g^i(x, x')``: one SE part for the drift and one per input, each
with its own hyperparameters. At a query ``x`` the model gives the *joint* posterior of
``(Δβ_f, Δβ_g^1..m)`` — mean (m+1,) and covariance (m+1, m+1) — including the cross-covariances
that the thesis's per-part form (6.13) drops; ``posterior_parts`` returns that diagonal form.

``AffineDotProductGP`` is the same model with one shared hyperparameter set (ref. [38]).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sklearn.base import BaseEstimator

from gpsafe import _core
from gpsafe.learning._base import CoreBackedGP
from gpsafe.learning._hyperparameters import log_bounds
from gpsafe.learning._validation import as_matrix, as_point, as_scalar, positive_array, positive_scalar


@dataclass(frozen=True)
class PartsPosterior:
    """Per-part (diagonal) posterior of thesis (6.13): means and standard deviations."""

    mean_f: float
    std_f: float
    mean_g: np.ndarray  # (m,)
    std_g: np.ndarray  # (m,)


def _affine(U: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.hstack([np.ones((U.shape[0], 1)), U]))


class DataOverflowError(ValueError, OverflowError):
    """Training data whose kernel matrix overflows: a ``ValueError`` naming the argument (also an
    ``OverflowError``, as the core raised before)."""


class CompoundGP(CoreBackedGP, BaseEstimator):
    """GP of ``Δβ(x, u) = Δβ_f(x) + Δβ_g(x) u`` with a compound kernel.

    Parameters
    ----------
    n_inputs : int
        Number of control inputs m.
    f_length_scale, f_signal_std : hyperparameters of the drift part ``k_f``.
    g_length_scale : float, (n_features,) or (m, n_features)
        Length-scales of the gain parts; a float is isotropic, a vector ARD shared as start value
        by every input, a matrix one row per input.
    g_signal_std : float or (m,)
    noise_std : float
        Std of the measurement noise of ``y``.
    bounds, n_restarts, random_state : see ``GaussianProcess``; ``optimize`` is the fit default.

    Notes
    -----
    Threading: native episodes may read the model from other threads (without the GIL); while
    one does, ``add``/``remove``/``refactor`` raise ``gpsafe._core.ConcurrentUseError``.

    Numerics: overflowing scales (``signal_std**2``, weights² × variance) raise where they are
    built. A posterior variance ``k(x,x) - kᵀK⁻¹k`` below its rounding resolution
    ``(N + 2) eps (k(x,x) + kᵀK⁻¹k)`` has no digits left; that resolution is reported instead
    (a conservative value, never an exact 0 that is really noise).
    """

    _tied = False

    def __init__(
        self,
        n_inputs: int = 1,
        f_length_scale: float | Sequence[float] = 1.0,
        f_signal_std: float = 1.0,
        g_length_scale: float | Sequence[float] = 1.0,
        g_signal_std: float | Sequence[float] = 1.0,
        noise_std: float = 0.1,
        optimize: bool = False,
        length_scale_bounds: tuple[float, float] = (1e-3, 1e3),
        signal_std_bounds: tuple[float, float] = (1e-5, 1e3),
        noise_std_bounds: tuple[float, float] = (1e-6, 1e1),
        n_restarts: int = 0,
        random_state: int | None = None,
    ) -> None:
        self.n_inputs = n_inputs
        self.f_length_scale = f_length_scale
        self.f_signal_std = f_signal_std
        self.g_length_scale = g_length_scale
        self.g_signal_std = g_signal_std
        self.noise_std = noise_std
        self.optimize = optimize
        self.length_scale_bounds = length_scale_bounds
        self.signal_std_bounds = signal_std_bounds
        self.noise_std_bounds = noise_std_bounds
        self.n_restarts = n_restarts
        self.random_state = random_state

    # ---------------------------------------------------------------- kernels
    def _part_settings(self, d: int) -> list[tuple[np.ndarray, float, bool]]:
        """(length-scales, signal std, isotropic) for the parts [f, g_1..g_m]."""
        m = self._m()
        parts = [
            (
                positive_array(self.f_length_scale, d, "f_length_scale"),
                positive_scalar(self.f_signal_std, "f_signal_std"),
                np.ndim(self.f_length_scale) == 0,
            )
        ]
        g_ell = np.asarray(self.g_length_scale, dtype=float)
        g_sf = positive_array(self.g_signal_std, m, "g_signal_std")
        for i in range(m):
            ell_i = g_ell[i] if g_ell.ndim == 2 else g_ell
            if g_ell.ndim == 2 and g_ell.shape != (m, d):
                raise ValueError(f"g_length_scale as a matrix must have shape ({m}, {d}), got {g_ell.shape}")
            parts.append((positive_array(ell_i, d, "g_length_scale"), float(g_sf[i]), np.ndim(ell_i) == 0))
        return parts

    def _n_parts_unfitted(self) -> int:
        return self._m() + 1

    def _m(self) -> int:
        m = self.n_inputs
        if isinstance(m, bool) or not isinstance(m, int | np.integer) or m < 1:
            raise ValueError(f"n_inputs must be an integer >= 1, got {m!r}")
        return int(m)

    # ----------------------------------------------------------------- fitting
    def fit(self, X: object, U: object, y: object, optimize: bool | None = None) -> CompoundGP:
        """Fit to states X (N, n), inputs U (N, m) and residual measurements y (N,)."""
        Xa = np.asarray(X, dtype=float)
        if Xa.ndim != 2 or Xa.shape[0] == 0 or Xa.shape[1] == 0:
            raise ValueError(f"X must be a non-empty 2-D array (N, n_features), got shape {Xa.shape}")
        n, d = Xa.shape
        m = self._m()
        Xa = as_matrix(Xa, n, d, "X")
        Ua = as_matrix(U, n, m, "U")
        ya = as_matrix(y, n, 1, "y")[:, 0]
        settings = self._part_settings(d)
        kernels = [_core.SEKernel(ell, sf) for ell, sf, _ in settings]
        self._core = _core.StructuredGP(kernels, positive_scalar(self.noise_std, "noise_std"), True)
        try:
            self._core.fit(Xa, _affine(Ua), np.ascontiguousarray(ya))
        except OverflowError as exc:  # the weights are [1, U]: their squares times a variance
            big = float(np.max(np.abs(Ua))) if Ua.size else 0.0
            raise DataOverflowError(
                f"U (the inputs, largest |U| = {big:.3g}) with g_signal_std = {self.g_signal_std!r}: "
                f"{exc}; rescale the inputs (e.g. in kN instead of N)"
            ) from exc
        self.n_features_in_ = d
        if self.optimize if optimize is None else optimize:
            self._optimize(d, settings)
        return self

    def _optimize(self, d: int, settings: list[tuple[np.ndarray, float, bool]]) -> None:
        theta0 = self._core.log_params()
        n_theta = theta0.size
        columns: list[np.ndarray] = []  # one column of the tie matrix per free parameter
        phi0: list[float] = []
        bounds: list[tuple[float, float]] = []
        names: list[str] = []

        def free(rows: list[int], start: float, bound: tuple[float, float], name: str) -> None:
            col = np.zeros(n_theta)
            col[rows] = 1.0
            columns.append(col)
            phi0.append(start)
            bounds.append(bound)
            names.append(name)

        groups = [range(len(settings))] if self._tied else [[p] for p in range(len(settings))]
        for group in groups:
            first = group[0]
            iso = settings[first][2]
            for k in [None] if iso else range(d):
                dims = range(d) if k is None else [k]
                rows = [p * (d + 1) + j for p in group for j in dims]
                part = _part_name(first, len(settings), self._tied)
                dim = "" if k is None else f"[{k}]"
                free(
                    rows,
                    theta0[first * (d + 1) + (0 if k is None else k)],
                    self.length_scale_bounds,
                    f"{part}length_scale{dim}",
                )
            part = _part_name(first, len(settings), self._tied)
            free(
                [p * (d + 1) + d for p in group],
                theta0[first * (d + 1) + d],
                self.signal_std_bounds,
                f"{part}signal_std",
            )
        free([n_theta - 1], theta0[-1], self.noise_std_bounds, "noise_std")
        self._fit_hyperparameters(np.column_stack(columns), np.asarray(phi0), log_bounds(bounds), names)

    # ---------------------------------------------------------- online update
    def add(self, x: object, u: object, y: object) -> CompoundGP:
        """Add one measurement (x, u, y) in O(N^2)."""
        self._check_fitted()
        w = np.concatenate([[1.0], as_point(u, self._m(), "u")])
        self._core.add(as_point(x, self.n_features_in_), w, as_scalar(y))
        return self

    # -------------------------------------------------------------- posterior
    def posterior(self, x: object) -> tuple[np.ndarray, np.ndarray]:
        """Joint posterior of (Δβ_f, Δβ_g^1..m) at one state: mean (m+1,), covariance (m+1, m+1).

        For a batch X (M, n) the results are stacked: (M, m+1) and (M, m+1, m+1).
        """
        self._check_fitted()
        xa = np.asarray(x, dtype=float)
        if xa.ndim == 2 and xa.shape[0] != 1:
            pairs = [self._core.parts_posterior(as_point(row, self.n_features_in_)) for row in xa]
            return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])
        return self._core.parts_posterior(as_point(xa, self.n_features_in_))

    def posterior_parts(self, x: object) -> PartsPosterior:
        """The thesis's per-part form (6.13): the diagonal of the joint posterior at one state."""
        self._check_fitted()
        mean, cov = self.posterior(as_point(x, self.n_features_in_))
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        return PartsPosterior(float(mean[0]), float(std[0]), mean[1:].copy(), std[1:].copy())

    def predict(self, X: object, U: object, return_std: bool = False):
        """Posterior of the residual Δβ(x, u) itself at the rows of (X, U)."""
        self._check_fitted()
        Xa = np.asarray(X, dtype=float)
        if Xa.ndim != 2:
            raise ValueError(f"X must be 2-D (M, {self.n_features_in_}), got shape {Xa.shape}")
        M = Xa.shape[0]
        Xa = as_matrix(Xa, M, self.n_features_in_, "X")
        W = _affine(as_matrix(U, M, self._m(), "U"))
        mean, var, _ = self._core.predict(Xa, W, return_std, False)
        return (mean, np.sqrt(var)) if return_std else mean


class AffineDotProductGP(CompoundGP):
    """Affine-dot-product kernel GP of ref. [38]: the [1; u] structure with one shared SE kernel.

    Same model as ``CompoundGP`` with every part's hyperparameters tied together (also in the
    likelihood fit).
    """

    _tied = True

    def __init__(
        self,
        n_inputs: int = 1,
        length_scale: float | Sequence[float] = 1.0,
        signal_std: float = 1.0,
        noise_std: float = 0.1,
        optimize: bool = False,
        length_scale_bounds: tuple[float, float] = (1e-3, 1e3),
        signal_std_bounds: tuple[float, float] = (1e-5, 1e3),
        noise_std_bounds: tuple[float, float] = (1e-6, 1e1),
        n_restarts: int = 0,
        random_state: int | None = None,
    ) -> None:
        self.n_inputs = n_inputs
        self.length_scale = length_scale
        self.signal_std = signal_std
        self.noise_std = noise_std
        self.optimize = optimize
        self.length_scale_bounds = length_scale_bounds
        self.signal_std_bounds = signal_std_bounds
        self.noise_std_bounds = noise_std_bounds
        self.n_restarts = n_restarts
        self.random_state = random_state

    @property
    def f_length_scale(self):  # the shared set serves every part
        return self.length_scale

    @property
    def g_length_scale(self):
        return self.length_scale

    @property
    def f_signal_std(self):
        return self.signal_std

    @property
    def g_signal_std(self):
        return self.signal_std


def _part_name(p: int, n_parts: int, tied: bool) -> str:
    """The prefix of part ``p``'s hyperparameter names in messages: ``f_`` (drift), ``g_`` (gain;
    ``g<i>_`` with several inputs), nothing for a tied model."""
    if tied:
        return ""
    if p == 0:
        return "f_"
    return "g_" if n_parts == 2 else f"g{p - 1}_"
