"""Computation delay ``α`` of Chapter 3 (Fig. 3.2): a computation issued at ``t_k`` (on the state
measured at ``t_k``) becomes available at ``t_k + α(t_k)``; until then the actuator holds the last
available input.

Two policies:

* ``"sampled"`` (default, the thesis's single processor): a computation is issued at a control
  instant only if the previous one has finished, so ``t_{k+1} = t_k + α(t_k)`` rounded up to the
  control grid — exactly the thesis's sequence whenever ``α`` is a multiple of the control period
  (``ᾱ = 0.01, 0.1, 0.5, 1`` s with ``dt = 0.01`` s);
* ``"pipelined"``: a computation is issued at every control instant (a pure input delay: many
  computations may be in flight). A result older than one already applied is discarded.

The input switches *at* the availability time, also between control instants (the simulator
splits the hold interval there). Before the first result the actuator holds ``u_initial``
(default zeros).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = ["ComputationDelay"]

_POLICIES = ("sampled", "pipelined")


class ComputationDelay:
    """``alpha``: a number ``≥ 0`` or a callable ``t_k -> α(t_k) ≥ 0``; see the module docstring."""

    def __init__(
        self,
        alpha: float | Callable[[float], float],
        policy: str = "sampled",
        u_initial: float | Sequence[float] | None = None,
    ) -> None:
        if policy not in _POLICIES:
            raise ValueError(f"delay policy must be one of {_POLICIES}, got {policy!r}")
        if not callable(alpha):
            try:
                a = math.nan if isinstance(alpha, bool) else float(alpha)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"delay alpha must be a number or a callable, got {alpha!r}") from exc
            if not math.isfinite(a) or a < 0:
                raise ValueError(f"delay alpha must be finite and >= 0, got {alpha!r}")
        self.alpha = alpha
        self.policy = policy
        self.u_initial = None if u_initial is None else np.atleast_1d(np.asarray(u_initial, dtype=float))
        if self.u_initial is not None and not np.isfinite(self.u_initial).all():
            raise ValueError(f"u_initial must be finite, got {self.u_initial}")

    def __call__(self, t: float) -> float:
        """``α(t)``, validated."""
        a = float(self.alpha(t)) if callable(self.alpha) else float(self.alpha)
        if not math.isfinite(a) or a < 0:
            raise ValueError(f"delay alpha({t:g}) = {a!r}; it must be finite and >= 0")
        return a

    def initial_input(self, m: int) -> np.ndarray:
        """The input held before the first computation finishes."""
        if self.u_initial is None:
            return np.zeros(m)
        if self.u_initial.size == 1:
            return np.full(m, float(self.u_initial[0]))
        if self.u_initial.size != m:
            raise ValueError(f"u_initial has {self.u_initial.size} entries, the plant has {m} inputs")
        return self.u_initial.copy()

    def describe(self) -> dict[str, Any]:
        if callable(self.alpha):
            alpha: Any = f"callable {getattr(self.alpha, '__module__', '')}.{getattr(self.alpha, '__qualname__', repr(self.alpha))}"
        else:
            alpha = float(self.alpha)
        return {
            "alpha": alpha,
            "policy": self.policy,
            "u_initial": None if self.u_initial is None else self.u_initial.tolist(),
        }

    def __repr__(self) -> str:
        return f"ComputationDelay({self.describe()})"
