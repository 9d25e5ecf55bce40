"""High-order control barrier functions of any relative degree (r = 1 is an ordinary CBF).

For ``h`` of relative degree ``r`` and class-K functions ``alpha_1 .. alpha_r`` (2.20):

    beta_0 = h,    beta_i = L_f beta_{i-1} + alpha_i(beta_{i-1}),   i = 1 .. r-1

(``L_g beta_{i-1} = 0`` below the relative degree, so ``beta_i`` is a function of ``x`` only), and the
constraint (2.22)/(4.3) is ``a(x) + b(x) u >= 0`` with

    a(x) = L_f beta_{r-1}(x) + alpha_r(beta_{r-1}(x)),     b(x) = L_g L_f^{r-1} h(x)   (1 x m).

``S(h)`` of (4.6) is ``sum_{i=1}^{r-1} L_f^i (alpha_{r-i} o beta_{r-i-1})``, so that
``L_f beta_{r-1} = L_f^r h + S``; it is computed from that sum (not by subtraction), which makes the
identity a real check.

Ground truth on the true model ``(f^, g^)``: the nominal levels ``beta_i`` are what the controller
computes and what the data (4.9)/(6.11) differentiate, so the residuals are the derivative of the
*nominal* ``beta_{r-1}`` along the true fields minus the nominal one:

    delta_f = L_{f^} beta_{r-1} - L_f beta_{r-1}       ((6.6); = Delta h^r of (4.6) when g^ = g)
    delta_g = L_{g^} beta_{r-1} - L_g L_f^{r-1} h      ((6.7))

These coincide with the thesis's printed forms whenever the uncertainty does not lower the
relative degree (true for every thesis plant); the choice is recorded in ``docs/methods.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import casadi as ca

from gpsafe._interrupt import interrupt_safe
from gpsafe.barriers.class_k import ClassK, as_class_k
from gpsafe.systems.control_affine import ControlAffineSystem
from gpsafe.systems.lie import lie_derivative, lie_f_chain, scalar_function
from gpsafe.systems.lie import relative_degree as detect_relative_degree
from gpsafe.systems.symbolic import ParameterSet, check_finite_expression, check_symbols

__all__ = ["HOCBF"]


_ALPHAS_HELP = (
    "a number (the gain of a linear class-K function), a ClassK (gpsafe.barriers.class_k.linear(k), "
    "quadratic(k), sqrt(k), custom(fn)), a callable on SX, or a sequence of these, one per level"
)


def _as_alphas(alphas: Any, r: int) -> tuple[ClassK, ...]:
    if alphas is None:
        return tuple(as_class_k(1.0) for _ in range(r))
    if isinstance(alphas, (str, bytes, bool)):
        raise TypeError(f"alphas must be {_ALPHAS_HELP}; got {alphas!r}")
    if isinstance(alphas, (ClassK, int, float, ca.SX)) or (
        callable(alphas) and not isinstance(alphas, Sequence)
    ):
        one = as_class_k(alphas)
        return tuple(one for _ in range(r))
    try:
        alphas = list(alphas)
    except TypeError:
        raise TypeError(f"alphas must be {_ALPHAS_HELP}; got {alphas!r}") from None
    if len(alphas) != r:
        raise ValueError(
            f"alphas has {len(alphas)} entries but h has relative degree {r} (need one per level)"
        )
    out = []
    for i, a in enumerate(alphas):
        if isinstance(a, (str, bytes, bool)):
            raise TypeError(f"alphas[{i}] must be {_ALPHAS_HELP}; got {a!r}")
        try:
            out.append(as_class_k(a))
        except TypeError as exc:
            raise TypeError(f"alphas[{i}]: {exc} (use {_ALPHAS_HELP})") from exc
    return tuple(out)


class HOCBF:
    """HOCBF of ``h`` for ``system`` with class-K functions ``alphas`` (one per level, or one for all).

    Parameters
    ----------
    system:
        The nominal :class:`~gpsafe.systems.ControlAffineSystem`.
    h:
        Scalar SX of ``system.x`` and parameters (or a callable ``x -> SX``).
    alphas:
        ``None`` (all linear with gain 1), one class-K (number = linear gain, :class:`ClassK`,
        callable on SX) used for every level, or a sequence ``alpha_1 .. alpha_r``.
    relative_degree:
        Override of the detected relative degree.
    params:
        Extra parameters of ``h`` or of the class-K gains (e.g. an obstacle centre), packed after
        the system parameters by :func:`gpsafe.barriers.compile_terms`.
    name:
        Prefix of this barrier's terms in compiled outputs.
    rd_options:
        Keyword arguments for :func:`gpsafe.systems.lie.relative_degree` (``region``, ``samples``, ``seed``, ``rtol``, ``atol``, ``max_order``).
    """

    @interrupt_safe  # building the terms is CasADi graph work: a Ctrl-C there is not lost
    def __init__(
        self,
        system: ControlAffineSystem,
        h: Any,
        alphas: Any = None,
        *,
        relative_degree: int | None = None,
        params: ParameterSet | Any = None,
        name: str = "h",
        rd_options: dict[str, Any] | None = None,
    ) -> None:
        if not isinstance(system, ControlAffineSystem):
            raise TypeError(f"system must be a ControlAffineSystem, got {type(system).__name__}")
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"barrier name must be an identifier, got {name!r}")
        self.system = system
        self.name = name
        self.params = ParameterSet.coerce(params)
        self.h = scalar_function(system, h, "h", extra=[self.params.symbols])
        self.r = detect_relative_degree(
            system, self.h, override=relative_degree, extra_params=self.params, **(rd_options or {})
        )
        self.alphas = _as_alphas(alphas, self.r)
        self._build()

    def _build(self) -> None:
        sysm, x, r = self.system, self.system.x, self.r
        lf = lie_f_chain(sysm, self.h, r)  # h, L_f h, ..., L_f^r h
        levels = [self.h]
        for i in range(1, r):
            prev = levels[-1]
            levels.append(lie_derivative(prev, x, sysm.f) + self.alphas[i - 1](prev))
        self.levels: list[ca.SX] = levels
        self.Lfr_h: ca.SX = lf[r]
        self.Lf_beta: ca.SX = lie_derivative(levels[-1], x, sysm.f)
        S = ca.SX(0)
        for i in range(1, r):
            term = self.alphas[r - i - 1](levels[r - i - 1])
            for _ in range(i):
                term = lie_derivative(term, x, sysm.f)
            S = S + term
        self.S: ca.SX = S
        self.alpha_r: ca.SX = self.alphas[r - 1](levels[-1])
        self.a: ca.SX = self.Lf_beta + self.alpha_r
        self.b: ca.SX = ca.densify(lie_derivative(lf[r - 1], x, sysm.g))
        allowed = [x, sysm.p, self.params.symbols]
        for expr in (self.a, self.b):
            check_symbols(expr, allowed, f"barrier {self.name!r} (a class-K gain uses an undeclared symbol?)")
        pset = sysm.params.merged(self.params)
        for expr, what in ((self.h, "h"), (self.a, "a"), (self.b, "b")):
            check_finite_expression(expr, f"barrier {self.name!r}: {what}", pset)

    # -- terms ----------------------------------------------------------------------------------
    @property
    def beta(self) -> ca.SX:
        """Column of the levels ``beta_0 .. beta_{r-1}``."""
        return ca.vertcat(*self.levels)

    def beta_r(self, u: ca.SX | None = None) -> ca.SX:
        """``beta_r(x, u) = a(x) + b(x) u`` (the constraint function, >= 0 is safe)."""
        return self.a + ca.mtimes(self.b, self.system.u if u is None else u)

    def terms(self) -> dict[str, ca.SX]:
        """Every nominal term: ``beta`` (r), ``a``, ``b`` (1 x m), ``S``, ``Lfr_h``, ``Lf_beta``."""
        return {
            "beta": self.beta,
            "a": self.a,
            "b": self.b,
            "S": ca.SX(self.S),
            "Lfr_h": self.Lfr_h,
            "Lf_beta": self.Lf_beta,
        }

    def true_terms(self, true_system: ControlAffineSystem) -> tuple[dict[str, ca.SX], ParameterSet]:
        """Terms on the true model and the residuals of (4.6), (6.6), (6.7) (see module doc).

        Returns the expressions (in the nominal ``x`` and merged parameter symbols) and the merged
        parameter set (nominal parameters, then the true model's extra ones).
        """
        f_t, g_t, merged = self.system.aligned(true_system)
        beta = self.levels[-1]
        lf_true = lie_derivative(beta, self.system.x, f_t)
        lg_true = ca.densify(lie_derivative(beta, self.system.x, g_t))
        terms = {
            "a_true": lf_true + self.alpha_r,
            "b_true": lg_true,
            "delta_f": lf_true - self.Lf_beta,
            "delta_g": lg_true - self.b,
        }
        return terms, merged

    def __repr__(self) -> str:
        return f"HOCBF(name={self.name!r}, r={self.r}, alphas={[a.name for a in self.alphas]})"
