"""Control Lyapunov functions: ``V``, ``L_f V``, ``L_g V`` and the rate ``xi(V)``.

The filter constraint is ``L_f V + L_g V u + xi(V) <= delta`` (4.4b) with a slack ``delta``.  The
thesis's CLFs are not always positive definite in the whole state (e.g. ``V = (v - v_d)^2`` in the
ACC), so positivity is not enforced; only scalar-ness and independence of ``u`` are.
"""

from __future__ import annotations

from typing import Any

import casadi as ca

from gpsafe._interrupt import interrupt_safe
from gpsafe.barriers.class_k import ClassK, as_class_k
from gpsafe.systems.control_affine import ControlAffineSystem
from gpsafe.systems.lie import lie_derivative, scalar_function
from gpsafe.systems.symbolic import ParameterSet, check_finite_expression, check_symbols

__all__ = ["CLF"]


class CLF:
    """CLF ``V`` for ``system`` with rate ``xi`` (class-K; a number means ``xi(V) = k V``)."""

    @interrupt_safe  # building the terms is CasADi graph work: a Ctrl-C there is not lost
    def __init__(
        self,
        system: ControlAffineSystem,
        V: Any,
        xi: Any = 1.0,
        *,
        params: ParameterSet | Any = None,
        name: str = "V",
    ) -> None:
        if not isinstance(system, ControlAffineSystem):
            raise TypeError(f"system must be a ControlAffineSystem, got {type(system).__name__}")
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"CLF name must be an identifier, got {name!r}")
        self.system = system
        self.name = name
        self.params = ParameterSet.coerce(params)
        self.V = scalar_function(system, V, "V", extra=[self.params.symbols])
        self.xi: ClassK = as_class_k(xi)
        self.LfV: ca.SX = lie_derivative(self.V, system.x, system.f)
        self.LgV: ca.SX = ca.densify(lie_derivative(self.V, system.x, system.g))
        self.xi_V: ca.SX = ca.SX(self.xi(self.V))
        check_symbols(self.xi_V, [system.x, system.p, self.params.symbols], f"xi of CLF {name!r}")
        pset = system.params.merged(self.params)
        for expr, what in ((self.V, "V"), (self.LfV, "L_f V"), (self.LgV, "L_g V"), (self.xi_V, "xi(V)")):
            check_finite_expression(expr, f"CLF {name!r}: {what}", pset)

    def terms(self) -> dict[str, ca.SX]:
        """``V``, ``LfV``, ``LgV`` (1 x m), ``xi`` = ``xi(V)``."""
        return {"V": self.V, "LfV": self.LfV, "LgV": self.LgV, "xi": self.xi_V}

    def true_terms(self, true_system: ControlAffineSystem) -> tuple[dict[str, ca.SX], ParameterSet]:
        """``L_{f^} V``, ``L_{g^} V`` and ``Delta V`` of (4.6) split as drift and gain parts."""
        f_t, g_t, merged = self.system.aligned(true_system)
        lf = lie_derivative(self.V, self.system.x, f_t)
        lg = ca.densify(lie_derivative(self.V, self.system.x, g_t))
        return {"LfV_true": lf, "LgV_true": lg, "delta_f": lf - self.LfV, "delta_g": lg - self.LgV}, merged

    def __repr__(self) -> str:
        return f"CLF(name={self.name!r}, xi={self.xi.name})"
