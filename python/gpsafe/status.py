"""One status vocabulary for every control step: filter, controllers, native episode and reports.

A :class:`Status` is a ``str`` (``Status.OPTIMAL == "optimal"``) with a numeric :attr:`~Status.code`,
the value logged in the ``status`` diagnostic of a trajectory (also by the C++ episode).
"""

from __future__ import annotations

import math
from enum import Enum

__all__ = ["Status"]


class Status(str, Enum):
    """What produced the input of one step."""

    #: the program's verified optimum
    OPTIMAL = "optimal"
    #: the program was infeasible: the least-violation relaxation (its violation is reported)
    RELAXED = "relaxed"
    #: the program was infeasible: the backup law (e.g. the braking law of Remark 4.5.1)
    INFEASIBLE_FALLBACK = "infeasible-fallback"
    #: no solver produced a verified answer: the backup law, or 0 projected on the input box
    SOLVER_ERROR = "solver-error"
    #: inside the goal set: the hybrid law ``sat(−K (x − x_d))`` of Section 6.5.2
    HYBRID = "hybrid"

    @property
    def code(self) -> float:
        """The number logged in the ``status`` diagnostic (0 optimal … 4 hybrid)."""
        return float(_ORDER.index(self))

    @property
    def fallback(self) -> float:
        """The ``fallback`` diagnostic: 0 the program's own optimum, 1 relaxation, 2 backup law, 3 hybrid law."""
        return _FALLBACK[self]

    @classmethod
    def from_code(cls, code: float) -> Status:
        """The status of a logged code (``ValueError`` for NaN or an unknown code)."""
        if not (isinstance(code, (int, float)) and math.isfinite(code) and float(code).is_integer()):
            raise ValueError(f"not a status code: {code!r}")
        i = int(code)
        if not 0 <= i < len(_ORDER):
            raise ValueError(f"not a status code: {code!r} (known 0..{len(_ORDER) - 1})")
        return _ORDER[i]

    def __str__(self) -> str:
        return self.value


_ORDER = (Status.OPTIMAL, Status.RELAXED, Status.INFEASIBLE_FALLBACK, Status.SOLVER_ERROR, Status.HYBRID)
_FALLBACK = {
    Status.OPTIMAL: 0.0,
    Status.RELAXED: 1.0,
    Status.INFEASIBLE_FALLBACK: 2.0,
    Status.SOLVER_ERROR: 2.0,
    Status.HYBRID: 3.0,
}
