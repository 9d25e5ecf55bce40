"""Online learning of the barrier/CLF residuals during a run (Section 4.4.2), as a Learner.

Each control interval adds the measurement (4.9) ``y = (ℓ(x⁺) − ℓ(x)) / dt − ℓ̇_nominal(x̄, u)`` at
the midpoint ``x̄`` to each residual GP, until a fault is detected (then points are refused and
counted: data of a faulty actuator would teach the GP the fault).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gpsafe.learning.datasets import ResidualTarget

__all__ = ["OnlineResiduals"]


class OnlineResiduals:
    """Learner hook of a :class:`~gpsafe.control.SafeController` whose rows carry
    :class:`~gpsafe.control.blocks.GPResidual` modifiers (pass the controller as ``learner=``)."""

    def __init__(self, ctrl: Any, noise_std: float = 0.0, seed: int | None = None) -> None:
        from gpsafe.control.blocks import GPResidual

        if not (np.isfinite(noise_std) and noise_std >= 0):
            raise ValueError(f"noise_std must be finite and >= 0, got {noise_std!r}")
        self.ctrl = ctrl
        self.noise_std = float(noise_std)
        self._rng = np.random.default_rng(seed)
        pset = ctrl.terms.params
        values = dict(zip(pset.names, pset.defaults, strict=True))
        objs = {"hocbf": ctrl.barrier, "clf": ctrl.clf}
        self.pairs = []
        for b in ctrl.modifiers:
            if isinstance(b, GPResidual):
                if not callable(getattr(b.gp, "add", None)):
                    raise ValueError(f"online learning needs GPs with add(x, y); {type(b.gp).__name__} has none")
                self.pairs.append((b.gp, ResidualTarget(objs[b.on], values)))
        if not self.pairs:
            raise ValueError("online learning needs a residual GP (gp_h=)")
        self.reset()

    def reset(self) -> None:
        self.added = 0
        self.refused = 0

    def observe(self, t: float, x: np.ndarray, u_applied: np.ndarray, x_next: np.ndarray, dt: float) -> None:
        if self.ctrl.fault_detected_at is not None:
            self.refused += 1
            return
        X = np.vstack([x, x_next])
        mid = 0.5 * (X[0] + X[1])
        for gp, target in self.pairs:
            lv = target.level(X)
            y = (lv[1] - lv[0]) / dt - target.rate(mid[None, :], np.asarray(u_applied)[None, :])[0]
            gp.add(mid, y + self.noise_std * self._rng.standard_normal())
        self.added += 1
