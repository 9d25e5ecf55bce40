"""Barrier and Lyapunov functions derived automatically from a symbolic model.

* Lie derivatives and relative-degree detection, re-exported from :mod:`gpsafe.systems.lie`;
* :mod:`~gpsafe.barriers.class_k` — class-K forms (thesis forms 1-3, sign-preserving variants);
* :class:`HOCBF` — levels ``beta_0..beta_{r-1}``, ``a(x)``, ``b(x)``, ``S(h)`` for any ``r >= 1``;
* :class:`CLF` — ``V``, ``L_f V``, ``L_g V``, ``xi(V)``;
* :class:`HOCBFFamily` — k barriers of one form ``h(x, θ_i)``: one set of terms mapped over data rows;
* :func:`compile_terms` / :func:`compile_true_terms` — everything in one CasADi call.
"""

from gpsafe.barriers import class_k
from gpsafe.barriers.class_k import ClassK, as_class_k, custom, linear, quadratic, sqrt
from gpsafe.barriers.clf import CLF
from gpsafe.barriers.compile import CompiledTerms, compile_terms, compile_true_terms
from gpsafe.barriers.family import HOCBFFamily
from gpsafe.barriers.hocbf import HOCBF
from gpsafe.systems.lie import RelativeDegreeError, lie_derivative, lie_f_chain, relative_degree

__all__ = [
    "CLF",
    "HOCBF",
    "ClassK",
    "CompiledTerms",
    "HOCBFFamily",
    "RelativeDegreeError",
    "as_class_k",
    "class_k",
    "compile_terms",
    "compile_true_terms",
    "custom",
    "lie_derivative",
    "lie_f_chain",
    "linear",
    "quadratic",
    "relative_degree",
    "sqrt",
]
