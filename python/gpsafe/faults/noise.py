"""Measurement noise on the state the controller sees: ``y = x + v``, ``v ~ N(mean, Σ)``, seeded."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["MAX_NOISE_STD", "MeasurementNoise"]

#: Largest accepted standard deviation (and |mean|, and sqrt of a covariance eigenvalue). Larger
#: noise swamps any physical state, and squares and products of measured states (barriers, CLFs,
#: GP kernels) would overflow float64; such a value is a units or typing mistake, so it is refused.
MAX_NOISE_STD = 1e100


class MeasurementNoise:
    """Gaussian measurement noise, independent at every sample.

    Give either ``std`` (a number or one standard deviation per state; 0 leaves a state exact) or
    a full ``covariance`` matrix. ``mean`` adds a constant sensor offset. The random stream comes
    from the simulator's ``seed`` (so one seed reproduces the whole run) unless ``seed`` is given
    here. The true state is never changed: only what the controller and the learner see.
    """

    def __init__(
        self,
        std: float | Sequence[float] | None = None,
        *,
        covariance: Any = None,
        mean: float | Sequence[float] = 0.0,
        seed: int | None = None,
    ) -> None:
        if (std is None) == (covariance is None):
            raise ValueError("give exactly one of std or covariance")
        self.std = None if std is None else np.atleast_1d(np.asarray(std, dtype=float))
        self.covariance = None if covariance is None else np.atleast_2d(np.asarray(covariance, dtype=float))
        self.mean = np.atleast_1d(np.asarray(mean, dtype=float))
        self.seed = seed
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0
        ):
            raise ValueError(f"noise seed must be a non-negative integer or None, got {seed!r}")
        if self.std is not None and (not np.isfinite(self.std).all() or (self.std < 0).any()):
            raise ValueError(f"noise std must be finite and >= 0, got {self.std}")
        if self.std is not None and (self.std > MAX_NOISE_STD).any():
            raise ValueError(f"noise std {self.std} is absurd (above {MAX_NOISE_STD:g}); check the units")
        if not np.isfinite(self.mean).all():
            raise ValueError(f"noise mean must be finite, got {self.mean}")
        if (np.abs(self.mean) > MAX_NOISE_STD).any():
            raise ValueError(f"noise mean {self.mean} is absurd (above {MAX_NOISE_STD:g} in size)")
        self._chol: np.ndarray | None = None
        if self.covariance is not None:
            c = self.covariance
            if c.ndim != 2 or c.shape[0] != c.shape[1] or not np.isfinite(c).all() or not np.allclose(c, c.T):
                raise ValueError("noise covariance must be a finite symmetric square matrix")
            if np.abs(c).max(initial=0.0) > MAX_NOISE_STD**2:
                raise ValueError(
                    f"noise covariance entries above {MAX_NOISE_STD**2:g} are absurd; check the units"
                )
            w, v = np.linalg.eigh(c)
            if w.min() < -1e-12 * max(1.0, abs(w).max()):
                raise ValueError(f"noise covariance is not positive semidefinite (eigenvalue {w.min():g})")
            self._chol = v * np.sqrt(np.clip(w, 0.0, None))  # C = L L^T, valid for singular C too
        self._n: int | None = None
        self._rng: np.random.Generator | None = None

    def start(self, n: int, rng: np.random.Generator) -> None:
        """Bind to an ``n``-state plant and (re)start the random stream (``rng`` unless ``seed`` was given)."""
        size = self.std.size if self.std is not None else self.covariance.shape[0]
        if size not in (1, n) or (self._chol is not None and size != n):
            raise ValueError(f"noise is for {size} state(s), the plant has {n}")
        if self.mean.size not in (1, n):
            raise ValueError(f"noise mean has {self.mean.size} entries, the plant has {n} states")
        self._n = n
        self._rng = np.random.default_rng(self.seed) if self.seed is not None else rng

    def measure(self, x: np.ndarray) -> np.ndarray:
        """``x`` plus one fresh noise sample."""
        if self._rng is None or self._n is None:
            raise RuntimeError("MeasurementNoise.start(n, rng) must be called before measure()")
        z = self._rng.standard_normal(self._n)
        v = self._chol @ z if self._chol is not None else np.broadcast_to(self.std, (self._n,)) * z
        return x + v + self.mean

    def describe(self) -> dict[str, Any]:
        return {
            "std": None if self.std is None else self.std.tolist(),
            "covariance": None if self.covariance is None else self.covariance.tolist(),
            "mean": self.mean.tolist(),
            "seed": self.seed,
        }

    def __repr__(self) -> str:
        return f"MeasurementNoise({self.describe()})"
