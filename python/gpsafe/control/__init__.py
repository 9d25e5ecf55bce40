"""Safety filters: the CLF-HOCBF QP and the SOCP family as one parametric CasADi program."""

from gpsafe.control.diagnostics import ConeDiagnostics, cone_diagnostics
from gpsafe.control.filter import (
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

__all__ = [
    "INFEASIBLE_FALLBACK",
    "OPTIMAL",
    "RELAXED",
    "SOLVERS",
    "SOLVER_ERROR",
    "ConeConstraint",
    "ConeDiagnostics",
    "FilterResult",
    "LinearConstraint",
    "ProblemData",
    "SafetyFilter",
    "Slack",
    "Tolerances",
    "cone_diagnostics",
]
