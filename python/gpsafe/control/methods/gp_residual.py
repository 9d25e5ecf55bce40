"""The GP-residual methods: a GP's posterior on each barrier/CLF row (GP-HOCBF, with a bias margin)
and the compound-GP cone of Chapter 6 (the joint posterior of the drift and input parts)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from gpsafe.barriers import CLF, HOCBF
from gpsafe.control.composition.blocks import (
    Block,
    CLFRow,
    CompoundGPCone,
    GPResidual,
    HOCBFRow,
)
from gpsafe.control.composition.controller import SafeController
from gpsafe.control.methods.assembly import (
    _CH4,
    _CH6,
    BARRIER,
    _several,
    compose,
    recipe,
)
from gpsafe.control.methods.registry import several_barriers


def _gp_rows(gp_h: Any, gp_V: Any, psi: float) -> Callable[[HOCBF, CLF | None], list[Block]]:
    def core(barrier: HOCBF, clf: CLF | None) -> list[Block]:
        blocks: list[Block] = [HOCBFRow(barrier), GPResidual(gp_h, psi, BARRIER)]
        if clf is not None:
            blocks.append(CLFRow(clf))
            if gp_V is not None:
                blocks.append(GPResidual(gp_V, psi, "clf"))
        return blocks

    return core


def _gp_hocbf(
    system: Any, h: Any, method: str, gp: Any, gp_h: Any, gp_V: Any, psi: float, ft: bool, **kw: Any
) -> SafeController:
    if several_barriers(h):
        return _several(system, h, method, {"gp": gp, "psi": psi, **kw})
    gp_h = gp if gp_h is None else gp_h
    if gp_h is None:
        raise ValueError(f"{method} needs a fitted GP of the barrier residual (gp= or gp_h=)")
    if not ft and kw.get("du_max", 0.0):
        raise ValueError(f"{method} has no fault terms; du_max is not a parameter of it")
    if not ft:
        kw.pop("du_max", None)
        kw.pop("detection_time", None)
    # the thesis names: no detection time = manual detection (detect()); the concept: as the short path
    ft_default = -math.inf if method == "ft-gp-hocbf" else math.inf
    return compose(
        system,
        h,
        _gp_rows(gp_h, gp_V, psi),
        method=method,
        ft_on=(BARRIER, "clf"),
        ft_default=ft_default,
        **kw,
    )


_GPR = {"concept": "gp-residual"}


@recipe(
    "gp-hocbf",
    "concept",
    "HOCBF row with the residual GP's mean - psi std (any GP with predict)",
    defaults={},
    required=("psi",),
    short_path=("residual", False),
    **_GPR,
)
@recipe(
    "gp-sk",
    "ch6",
    "GP-SK: one SE kernel GP of the residual on x (ref. [23])",
    defaults={**_CH6, "psi": 1.5},
    alias_of="gp-hocbf",
    **_GPR,
)
@recipe(
    "gp-clf-hocbf-qp",
    "ch4",
    "GP-CLF-HOCBF-QP (4.14)",
    defaults={**_CH4, "psi": 1.2},
    alias_of="gp-hocbf",
    **_GPR,
)
@recipe(
    "gp-hocbf-no-ft",
    "ch4",
    "the learned CLF-HOCBF (4.14) without fault terms whatever happens (not ref. [38]: see gp-adp-ref38)",
    defaults={**_CH4, "psi": 1.2},
    alias_of="gp-hocbf",
    **_GPR,
)
def make_gp_hocbf(
    system: Any,
    h: Any = None,
    *,
    gp: Any = None,
    gp_h: Any = None,
    gp_V: Any = None,
    psi: float | None = None,
    method: str = "gp-hocbf",
    **kw: Any,
) -> SafeController:
    """HOCBF (and CLF) rows with the GP residual bound ``sign·μ − ψσ``; no fault terms."""
    return _gp_hocbf(system, h, method, gp, gp_h, gp_V, psi, False, **kw)


@recipe(
    "ft-gp-hocbf",
    "concept",
    "GP-HOCBF with the bias-fault margins from the detection time on",
    defaults={},
    required=("psi", "du_max"),
    faults=("bias",),
    short_path=("residual", True),
    **_GPR,
)
@recipe(
    "ft-gp-clf-hocbf-qp",
    "ch4",
    "FT-GP-CLF-HOCBF-QP (4.17), (4.19), (4.21), switched at fault detection (Algorithm 4.1)",
    defaults={**_CH4, "psi": 1.2, "du_max": 1.0, "detection_time": 0.25},
    faults=("bias",),
    alias_of="ft-gp-hocbf",
    **_GPR,
)
def make_ft_gp_hocbf(
    system: Any,
    h: Any = None,
    *,
    gp: Any = None,
    gp_h: Any = None,
    gp_V: Any = None,
    psi: float | None = None,
    method: str = "ft-gp-hocbf",
    **kw: Any,
) -> SafeController:
    """FT-GP-HOCBF: (4.14) before the detection time, (4.17) + (4.19) from it (``du_max`` = ``Δu_F^max``)."""
    return _gp_hocbf(system, h, method, gp, gp_h, gp_V, psi, True, **kw)


_EGP = {**_CH6, "bound": "thesis", "psi_f": 1.5, "psi_g": 0.1}  # the thesis preset of (6.19)
_CGP = {"concept": "compound-gp"}
_FT6 = {"du_max": 1.0, "fault_time": None, "fault_form": "bound"}


def _cone(
    system: Any,
    h: Any,
    method: str,
    gp: Any,
    bound: str,
    psi_f: float,
    psi_g: float,
    psi: float | None,
    ft: bool,
    **kw: Any,
) -> SafeController:
    if several_barriers(h):  # the per-barrier composition of the concept (short path)
        kw.pop("fault_form", None)
        concept = "ft-compound-gp-cone" if ft else "compound-gp-cone"
        return _several(system, h, concept, {"gp": gp, "bound": bound, "psi_f": psi_f, "psi_g": psi_g, **kw})

    def core(barrier: HOCBF, clf: CLF | None) -> list[Block]:
        return [CompoundGPCone(barrier, gp, bound=bound, psi_f=psi_f, psi_g=psi_g, psi=psi)]

    if not ft:
        kw["du_max"] = 0.0
    return compose(system, h, core, method=method, ft_on=("egp",), **kw)


@recipe(
    "compound-gp-cone",
    "concept",
    "compound-GP cone of the barrier residual (thesis or joint bound)",
    defaults={"bound": "thesis"},
    required=("psi_f", "psi_g"),
    short_path=("cone", False),
    **_CGP,
)
@recipe(
    "egpbarrier",
    "ch6",
    "EGPBarrier-SOCP (6.19), compound-kernel GP, thesis bound",
    defaults=dict(_EGP),
    alias_of="compound-gp-cone",
    **_CGP,
)
@recipe(
    "egpbarrier-socp",
    "ch6",
    "EGPBarrier-SOCP (6.19), compound-kernel GP, thesis bound",
    dict(_EGP),
    "egpbarrier",
    alias_of="compound-gp-cone",
    **_CGP,
)
@recipe(
    "egpbarrier-joint",
    "ch6",
    "EGPBarrier-SOCP (6.19) with the exact joint-covariance cone psi ||Sigma^1/2 [1; u]||",
    defaults={**_EGP, "bound": "joint"},
    alias_of="compound-gp-cone",
    **_CGP,
)
@recipe(
    "gp-adp-l",
    "ch6",
    "GP-ADP(L): affine-dot-product GP (ref. [38]), low psi",
    defaults={**_CH6, "bound": "joint", "psi": 0.1},
    alias_of="compound-gp-cone",
    **_CGP,
)
@recipe(
    "gp-adp-h",
    "ch6",
    "GP-ADP(H): affine-dot-product GP (ref. [38]), high psi",
    defaults={**_CH6, "bound": "joint", "psi": 0.6},
    alias_of="compound-gp-cone",
    **_CGP,
)
@recipe(
    "gp-adp-ref38",
    "ch4",
    "baseline of Fig. 4.5, ref. [38]: affine-dot-product GP cone on the HOCBF row, CLF row, no fault terms",
    defaults={**_CH4, "bound": "joint", "psi": 1.2},
    alias_of="compound-gp-cone",
    **_CGP,
)
def make_compound_gp_cone(
    system: Any,
    h: Any = None,
    *,
    gp: Any = None,
    bound: str = "thesis",
    psi_f: float | None = None,
    psi_g: float | None = None,
    psi: float | None = None,
    method: str | None = None,
    **kw: Any,
) -> SafeController:
    """EGPBarrier-SOCP (6.19) (``gp=`` a fitted CompoundGP) or GP-ADP (``gp=`` an AffineDotProductGP)."""
    method = method or ("egpbarrier" if bound == "thesis" else "egpbarrier-joint")
    return _cone(system, h, method, gp, bound, psi_f, psi_g, psi, False, **kw)


_FTC = {**_CGP, "faults": ("bias",), "alias_of": "ft-compound-gp-cone"}


@recipe(
    "ft-compound-gp-cone",
    "concept",
    "compound-GP cone minus the bias-fault margin c(x) from the detection time on",
    defaults={"bound": "thesis", "fault_form": "bound"},
    required=("psi_f", "psi_g", "du_max"),
    faults=("bias",),
    short_path=("cone", True),
    **_CGP,
)
@recipe(
    "ft-egpbarrier",
    "ch6",
    "FT-EGPBarrier-SOCP (6.30), c(x) with |mu_g|, thesis bound",
    defaults={**_EGP, **_FT6},
    **_FTC,
)
@recipe(
    "ft-egpbarrier-socp",
    "ch6",
    "FT-EGPBarrier-SOCP (6.30), c(x) with |mu_g|, thesis bound",
    {**_EGP, **_FT6},
    "ft-egpbarrier",
    **_FTC,
)
@recipe(
    "ft-egpbarrier-joint",
    "ch6",
    "FT-EGPBarrier-SOCP (6.30) with the joint-covariance cone",
    defaults={**_EGP, **_FT6, "bound": "joint"},
    **_FTC,
)
def make_ft_compound_gp_cone(
    system: Any,
    h: Any = None,
    *,
    gp: Any = None,
    bound: str = "thesis",
    psi_f: float | None = None,
    psi_g: float | None = None,
    psi: float | None = None,
    method: str | None = None,
    **kw: Any,
) -> SafeController:
    """FT-EGPBarrier-SOCP (6.30); ``du_max`` = ``Δu_F^max``, ``fault_time`` = detection time
    (``None``: from the start)."""
    method = method or ("ft-egpbarrier" if bound == "thesis" else "ft-egpbarrier-joint")
    return _cone(system, h, method, gp, bound, psi_f, psi_g, psi, True, **kw)
