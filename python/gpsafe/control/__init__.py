"""Safe controllers: constraint blocks composed into one verified QP/SOCP filter, run in Python or C++.

* :class:`SafetyFilter` — the parametric program (QP/SOCP, verified statuses and fallbacks);
* :mod:`~gpsafe.control.composition.blocks` — one constraint block per concept (HOCBF row, CLF row, GP
  residual, compound-GP cone, bias-fault margin, robust vertices);
* :class:`SafeController` — blocks + reference + cost + goal, compiled once: ``step`` in Python,
  ``policy()`` for the C++ episode;
* :func:`make` / :func:`available` — every method by name (``gpsafe.control.methods``);
* :func:`safety_filter` — the short path: a model and ``h(x)`` (one or several) → ``u = safe(x, u_ref)``
  (:mod:`~gpsafe.control.methods.short_path`).
"""

from gpsafe.control.composition.blocks import (
    BiasMargin,
    Block,
    CLFRow,
    CompoundGPCone,
    CompoundGPRows,
    GPResidual,
    HOCBFFamilyRows,
    HOCBFRow,
    Modifier,
    RobustVertices,
)
from gpsafe.control.composition.controller import SafeController
from gpsafe.control.composition.laws import BrakingLaw, Goal, QuadraticCost, linear_feedback
from gpsafe.control.methods.registry import MethodInfo, available, make, register
from gpsafe.control.methods.short_path import Barrier, BarrierFamily, BarrierFilter, safety_filter
from gpsafe.control.program.diagnostics import ConeDiagnostics, cone_diagnostics
from gpsafe.control.program.filter import (
    INFEASIBLE_FALLBACK,
    OPTIMAL,
    RELAXED,
    SOLVER_ERROR,
    SOLVERS,
    ConeConstraint,
    FilterResult,
    LinearConstraint,
    ProblemData,
    SafetyFilter,
    Slack,
    Tolerances,
)
from gpsafe.status import Status

__all__ = [
    "INFEASIBLE_FALLBACK",
    "OPTIMAL",
    "RELAXED",
    "SOLVERS",
    "SOLVER_ERROR",
    "Barrier",
    "BarrierFamily",
    "BarrierFilter",
    "BiasMargin",
    "Block",
    "BrakingLaw",
    "CLFRow",
    "CompoundGPCone",
    "CompoundGPRows",
    "ConeConstraint",
    "ConeDiagnostics",
    "FilterResult",
    "GPResidual",
    "Goal",
    "HOCBFFamilyRows",
    "HOCBFRow",
    "LinearConstraint",
    "MethodInfo",
    "Modifier",
    "ProblemData",
    "QuadraticCost",
    "RobustVertices",
    "SafeController",
    "SafetyFilter",
    "Slack",
    "Status",
    "Tolerances",
    "available",
    "cone_diagnostics",
    "linear_feedback",
    "make",
    "register",
    "safety_filter",
]
