"""The barrier methods: HOCBF on the nominal model, its bias-margin and robust (vertex) variants,
and the CLF-QP reference.  Each is one registry entry (concept name first, thesis names as
aliases with their chapters' defaults)."""

from __future__ import annotations

from typing import Any

import numpy as np

from gpsafe.barriers import CLF, HOCBF
from gpsafe.control.composition.blocks import (
    Block,
    CLFRow,
    CompoundGPRows,
    RobustVertices,
)
from gpsafe.control.composition.controller import SafeController
from gpsafe.control.methods.assembly import (
    _CH4,
    _CH6,
    _hocbf_blocks,
    _several,
    compose,
    recipe,
)
from gpsafe.control.methods.registry import register, several_barriers

_B = {"concept": "barrier"}


@recipe(
    "hocbf",
    "concept",
    "HOCBF filter on the nominal model (with a CLF row when V= is given)",
    defaults={},
    short_path=("nominal", False),
    **_B,
)
@recipe(
    "ch6-nominal", "ch6", "Nominal HOCBF-QP (6.3), no learning", defaults=dict(_CH6), alias_of="hocbf", **_B
)
@recipe(
    "clf-hocbf-qp",
    "ch4",
    "CLF-HOCBF-QP (4.4), nominal model only",
    defaults=dict(_CH4),
    alias_of="hocbf",
    **_B,
)
def make_hocbf(system: Any, h: Any = None, *, method: str = "hocbf", **kw: Any) -> SafeController:
    """Nominal HOCBF filter: ``a + b u ≥ 0`` (and the CLF row with ``V=``)."""
    if several_barriers(h):
        return _several(system, h, method, kw)
    if method == "hocbf" and kw.get("du_max"):
        raise ValueError("hocbf has no fault terms; ft-hocbf takes du_max")
    return compose(system, h, _hocbf_blocks, method=method, **kw)


@recipe(
    "ft-hocbf",
    "concept",
    "HOCBF filter minus the bias-fault margin ||b|| du_max from the detection time on",
    defaults={},
    concept="barrier",
    faults=("bias",),
    required=("du_max",),
    short_path=("nominal", True),
)
def make_ft_hocbf(system: Any, h: Any = None, *, method: str = "ft-hocbf", **kw: Any) -> SafeController:
    """FT-HOCBF: ``a + b u − ‖b‖ Δu_F^max ≥ 0`` from ``fault_time`` on (default: from the start)."""
    if several_barriers(h):
        return _several(system, h, method, kw)
    return compose(system, h, _hocbf_blocks, method=method, **kw)


def _robust(system: Any, h: Any, method: str, true_system: Any, intervals: Any, **kw: Any) -> SafeController:
    def core(barrier: HOCBF, clf: CLF | None) -> list[Block]:
        return [RobustVertices(barrier, true_system, intervals or {})]

    return compose(system, h, core, method=method, ft_on=("vertex",), **kw)


@recipe(
    "robust-hocbf",
    "concept",
    "the true constraint at every vertex of a parameter box",
    defaults={},
    concept="robust",
    required=("true_system", "intervals"),
    short_path=("robust", False),
)
@recipe(
    "ch6-robust",
    "ch6",
    "Robust HOCBF: worst case over the uncertainty box (ref. [139])",
    defaults=dict(_CH6),
    concept="robust",
    alias_of="robust-hocbf",
)
def make_robust_hocbf(
    system: Any,
    h: Any = None,
    *,
    true_system: Any = None,
    intervals: Any = None,
    method: str = "robust-hocbf",
    **kw: Any,
) -> SafeController:
    """Robust HOCBF; pass ``true_system=`` and ``intervals=``."""
    if several_barriers(h):
        return _several(system, h, method, {"true_system": true_system, "intervals": intervals, **kw})
    kw["du_max"] = 0.0
    return _robust(system, h, method, true_system, intervals, **kw)


@recipe(
    "ft-robust-hocbf",
    "concept",
    "robust HOCBF minus the bias bound per vertex",
    defaults={},
    concept="robust",
    faults=("bias",),
    required=("true_system", "intervals", "du_max"),
    short_path=("robust", True),
)
@recipe(
    "ch6-ft-robust",
    "ch6",
    "FT-Robust HOCBF: worst case over the uncertainty box and the bias bound",
    defaults={**_CH6, "du_max": 1.0, "fault_time": None},
    concept="robust",
    faults=("bias",),
    alias_of="ft-robust-hocbf",
)
def make_ft_robust_hocbf(
    system: Any,
    h: Any = None,
    *,
    true_system: Any = None,
    intervals: Any = None,
    method: str = "ft-robust-hocbf",
    **kw: Any,
) -> SafeController:
    """FT-Robust HOCBF; pass ``true_system=``, ``intervals=``, ``du_max=``, ``fault_time=``."""
    if several_barriers(h):
        return _several(system, h, method, {"true_system": true_system, "intervals": intervals, **kw})
    return _robust(system, h, method, true_system, intervals, **kw)


@register(
    "clf-qp",
    "concept",
    "CLF-QP reference (nominal, or the compound-GP CLF of Chapter 6 with gp=: then psi_f=, psi_g=)",
    concept="reference",
)
def make_clf_qp(
    system: Any,
    V: Any,
    *,
    rate: Any = 1.0,
    weight: float = 1.0,
    u_nominal: Any = None,
    params: Any = None,
    gp: Any = None,
    psi_f: float | None = None,
    psi_g: float | None = None,
    solver: str = "ipm",
    name: str | None = None,
) -> SafeController:
    """``min ‖u − u_nom(x)‖² + w δ²`` s.t. ``L_f V + L_g V u + ξ(V) ≤ δ`` inside the box (nominal
    model); with ``gp=`` the GP-CLF of Chapter 6 (:class:`~gpsafe.control.composition.blocks.CompoundGPRows`).

    For one input this two-stage design gives exactly the joint CLF-HOCBF program of (6.3): after
    minimising out ``δ`` the cost is convex in the scalar ``u`` and the barrier and the box cut an
    interval, so the joint optimum is the CLF optimum clipped to it."""
    if gp is not None and (psi_f is None or psi_g is None):
        raise TypeError("clf-qp with gp= (the GP-CLF) needs psi_f= and psi_g=")
    clf = CLF(system, V, rate, params=params, name="clf")
    bounds = np.asarray(system.u_bounds, dtype=float)
    scale = float(np.abs(bounds).max())
    block: Block = (
        CLFRow(clf, weight=weight)
        if gp is None
        else CompoundGPRows(clf, gp, psi_f=psi_f, psi_g=psi_g, weight=weight)
    )
    return SafeController(
        system,
        [block],
        reference=u_nominal,
        input_scale=scale,
        params=params,
        solver=solver,
        name=(name or ("clf-qp" if gp is None else "gp-clf-qp")).replace("-", "_"),
        method="clf-qp",  # the registry's name (gp= is an option of it, not another method)
    )
