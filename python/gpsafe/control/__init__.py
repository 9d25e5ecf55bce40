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
from gpsafe.control.registry import MethodInfo, available, make, register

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
    "MethodInfo",
    "ProblemData",
    "SafetyFilter",
    "Slack",
    "Tolerances",
    "available",
    "cone_diagnostics",
    "make",
    "register",
]
