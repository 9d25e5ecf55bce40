"""Chapter 6's methods under their thesis names: thin aliases of the recipes (:mod:`gpsafe.control.recipes`).

Every Chapter 6 method is ``gpsafe.control.make(name, system, h, ...)`` with ``name`` one of
``ch6-nominal`` (6.3), ``egpbarrier`` (6.19), ``egpbarrier-joint``, ``ft-egpbarrier`` (6.30),
``ft-egpbarrier-joint``, ``gp-sk``, ``gp-adp-l``, ``gp-adp-h``, ``ch6-robust``, ``ch6-ft-robust``;
the ACC's CLF-QP reference is :func:`clf_reference` (``make("clf-qp", ...)``).  The reference law,
goal and hybrid law are in :mod:`gpsafe.control.laws`.
"""

from __future__ import annotations

from typing import Any

from gpsafe.control.controller import SafeController
from gpsafe.control.laws import Goal, linear_feedback
from gpsafe.control.registry import make

__all__ = ["Goal", "clf_reference", "linear_feedback"]


def clf_reference(
    system: Any, V: Any, rate: Any = 1.0, weight: float = 1.0, u_nominal: Any = None, **kw: Any
) -> SafeController:
    """CLF-QP reference ``min ‖u − u_nom‖² + w δ²`` (``gp=``: the GP-CLF of Chapter 6)."""
    return make("clf-qp", system, V, rate=rate, weight=weight, u_nominal=u_nominal, **kw)
