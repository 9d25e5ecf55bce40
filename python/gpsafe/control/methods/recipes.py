"""Every method as a recipe: a name → the blocks of a :class:`~gpsafe.control.SafeController` and defaults.

One signature for all: ``make(name, system, h, **options)`` (``system`` a
:class:`~gpsafe.systems.ControlAffineSystem`, or a :class:`~gpsafe.systems.PlantModels` whose
nominal model, first safety function, CLF, objective parameters and — for an ACC — the thesis cost
(4.22) are used).  Concept names come first; the thesis's names are aliases with the thesis's
defaults:

========================  =============================================  ===============================
concept                   blocks                                          thesis aliases
========================  =============================================  ===============================
``hocbf``                 HOCBFRow (+ CLFRow with ``V=``)                 ``clf-hocbf-qp`` (4.4),
                                                                          ``ch6-nominal`` (6.3)
``gp-hocbf``              + GPResidual on each row                        ``gp-clf-hocbf-qp`` (4.14),
                                                                          ``gp-hocbf-no-ft``, ``gp-sk``
``ft-gp-hocbf``           + BiasMargin from detection                     ``ft-gp-clf-hocbf-qp`` (4.21)
``compound-gp-cone``      CompoundGPCone                                  ``egpbarrier`` (6.19),
                                                                          ``egpbarrier-joint``,
                                                                          ``gp-adp-l``, ``gp-adp-h``,
                                                                          ``gp-adp-ref38`` (Fig. 4.5)
``ft-compound-gp-cone``   + BiasMargin with the GP part of ``c(x)``       ``ft-egpbarrier`` (6.30),
                                                                          ``ft-egpbarrier-joint``
``robust-hocbf``          RobustVertices                                  ``ch6-robust``
``ft-robust-hocbf``       + BiasMargin per vertex                         ``ch6-ft-robust``
``clf-qp``                CLFRow (or CompoundGPRows with ``gp=``)          the ACC reference of Ch. 6
========================  =============================================  ===============================

Common options: ``alphas`` (class-K functions or gains) or ``form``/``gains`` (the thesis forms
(4.23)–(4.25)), ``params``, ``reference``, ``goal``, ``backup`` (``"braking"``, a law, or ``None``),
``V``/``xi``/``clf_weight``, ``cost``, ``input_scale``, ``solver``, ``cone_diagnostics``, ``name``;
fault tolerance: ``du_max``, ``fault_time`` (``detection_time``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gpsafe.barriers import CLF, HOCBF
from gpsafe.barriers.class_k import ClassK, linear, quadratic, sqrt
from gpsafe.control.composition.blocks import (
    BiasMargin,
    Block,
    CLFRow,
    CompoundGPCone,
    CompoundGPRows,
    GPResidual,
    HOCBFRow,
    RobustVertices,
)
from gpsafe.control.composition.controller import SafeController
from gpsafe.control.composition.laws import BrakingLaw, QuadraticCost
from gpsafe.control.methods.registry import register, several_barriers

__all__ = ["FORMS", "class_k_form", "compose", "plant_options", "recipe"]

#: the thesis's class-K forms (4.23)–(4.25) by name (sign-preserving variants, see barriers.class_k)
FORMS: dict[str, Callable[[float], ClassK]] = {"linear": linear, "quadratic": quadratic, "sqrt": sqrt}


def class_k_form(form: str | ClassK | Sequence[Any], gains: float | Sequence[float], r: int) -> list[ClassK]:
    """The ``r`` class-K functions of one thesis form (``"linear"``, ``"quadratic"``, ``"sqrt"``) with
    ``gains`` (one for all levels or one per level); a ClassK or a list of them passes through."""
    if isinstance(form, str):
        if form not in FORMS:
            raise ValueError(f"unknown class-K form {form!r}; choose one of {sorted(FORMS)}")
        ks = [float(gains)] * r if np.ndim(gains) == 0 else [float(g) for g in gains]  # type: ignore[arg-type]
        if len(ks) != r:
            raise ValueError(f"need {r} gains for relative degree {r}, got {len(ks)}")
        return [FORMS[form](k) for k in ks]
    if isinstance(form, ClassK):
        return [form] * r
    out = list(form)
    if len(out) != r:
        raise ValueError(f"need {r} class-K functions for relative degree {r}, got {len(out)}")
    return out


def plant_options(models: Any, safety: str | None = None, clf: str | None = None) -> dict[str, Any]:
    """``system``, ``h``, ``V``, ``params`` (and the plant's own ``cost`` and ``input_scale`` where its
    definition gives them) of a :class:`~gpsafe.systems.PlantModels`."""
    from gpsafe.systems.plants import PlantModels

    if not isinstance(models, PlantModels):
        raise TypeError(f"models must be a PlantModels, got {type(models).__name__}")
    sname = safety or next(iter(models.safety), None)
    if sname not in models.safety:
        raise KeyError(f"unknown safety function {sname!r}; known: {list(models.safety)}")
    cname = clf or next(iter(models.clf), None)
    out: dict[str, Any] = {
        "system": models.nominal,
        "h": models.safety[sname],
        "V": models.clf.get(cname) if cname is not None else None,
        "params": models.objective_params,
    }
    if models.cost is not None:  # the plant's own objective (the ACC's (4.22)), never inferred from names
        out["cost"] = QuadraticCost(*models.cost)
    if models.input_scale is not None:
        out["input_scale"] = models.input_scale
    return out


# ------------------------------------------------------------------------------ assembly
def _barrier(system: Any, h: Any, alphas: Any, form: Any, gains: Any, params: Any) -> HOCBF:
    if form is not None:
        probe = HOCBF(system, h, None, params=params, name="hocbf")
        alphas = class_k_form(form, 1.0 if gains is None else gains, probe.r)
    return HOCBF(system, h, alphas, params=params, name="hocbf")


def _backup(system: Any, backup: Any, velocity_index: int | Sequence[int]) -> Any:
    if backup == "braking":
        bounds = np.asarray(system.u_bounds, dtype=float)
        return BrakingLaw(np.abs(bounds).max(axis=1), velocity_index)
    if backup is None or callable(backup):
        return backup
    raise ValueError(f"backup must be 'braking', a callable or None, got {backup!r}")


def _fault_time(fault_time: Any, detection_time: Any, default: float) -> float:
    ft = detection_time if detection_time is not None else fault_time
    if ft is _UNSET:
        return default
    if ft is None:
        return default
    if isinstance(ft, bool) or not isinstance(ft, (int, float, np.integer, np.floating)):
        raise TypeError(f"fault_time must be a real number or None, got {ft!r}")
    if not math.isfinite(float(ft)):
        raise ValueError(f"fault_time must be finite (the FT terms would never switch on), got {ft!r}")
    return float(ft)


_UNSET: Any = object()
#: the fault-tolerant concept names: unset fault_time = from the start, None = after detect() (the
#: rule of safety_filter); the thesis aliases keep their chapters' readings
_CONCEPT_FT = ("ft-hocbf", "ft-gp-hocbf", "ft-compound-gp-cone", "ft-robust-hocbf")


def compose(
    system: Any,
    h: Any,
    core: Callable[[HOCBF, CLF | None], list[Block]],
    *,
    method: str,
    alphas: Any = None,
    form: Any = None,
    gains: Any = None,
    params: Any = None,
    V: Any = None,
    xi: Any = 1.0,
    clf_weight: float = 1.0,
    reference: Any = None,
    goal: Any = None,
    backup: Any = None,
    velocity_index: int | Sequence[int] = 0,
    cost: Any = None,
    input_scale: Any = None,
    du_max: float = 0.0,
    fault_time: Any = _UNSET,
    detection_time: Any = None,
    ft_default: float = -math.inf,
    fault_time_tol: float = 0.0,
    ft_on: Sequence[str] = ("hocbf",),
    fault_form: str = "bound",
    psi_g_hat: Any = None,
    solver: str = "ipm",
    cone_diagnostics: bool = False,
    name: str | None = None,
    settings: dict[str, Any] | None = None,
    safety: str | None = None,
    clf: str | None = None,
    online: bool = False,
) -> SafeController:
    """The common assembly of every recipe: the HOCBF of ``h`` (``alphas`` or ``form``/``gains``),
    the CLF of ``V`` (a ``CLFRow`` unless ``core`` writes the CLF rows itself), the blocks
    ``core(barrier, clf)``, a ``BiasMargin`` on each block named in ``ft_on`` when ``du_max > 0``,
    the backup law, the cost and the options of :class:`~gpsafe.control.SafeController`.
    ``system`` may be a :class:`~gpsafe.systems.PlantModels` (see :func:`plant_options`)."""
    from gpsafe.systems.plants import PlantModels

    if isinstance(system, PlantModels):
        opts = plant_options(system, safety, clf)
        system = opts.pop("system")
        h = opts.pop("h") if h is None else h
        V = opts.get("V") if V is None else V
        params = opts.get("params") if params is None else params
        cost = opts.get("cost") if cost is None else cost
        input_scale = opts.get("input_scale") if input_scale is None else input_scale
    if h is None:
        raise ValueError("a safety function h is needed")
    barrier = _barrier(system, h, alphas, form, gains, params)
    clf_obj = CLF(system, V, xi, params=params, name="clf") if V is not None else None
    blocks = core(barrier, clf_obj)
    if clf_obj is not None and not any(isinstance(b, (CLFRow, CompoundGPRows)) for b in blocks):
        blocks.insert(1, CLFRow(clf_obj, weight=clf_weight))
    if not (isinstance(du_max, (int, float)) and math.isfinite(du_max) and du_max >= 0):
        raise ValueError(f"du_max must be a finite number >= 0, got {du_max!r}")
    if method in _CONCEPT_FT and fault_time is None and detection_time is None:
        ft = math.inf  # the short path's rule for every concept: None = only after detect()
    else:
        ft = _fault_time(fault_time, detection_time, ft_default)
    if du_max > 0:
        names = {b.name for b in blocks}
        for on in ft_on:
            if on in names:
                blocks.append(BiasMargin(du_max, on, psi_g_hat=psi_g_hat, form=fault_form))
    learning = None
    if online:
        from gpsafe.control.composition.online import OnlineResiduals

        pairs = [(b.gp, barrier if b.on == "hocbf" else clf_obj) for b in blocks if isinstance(b, GPResidual)]
        learning = OnlineResiduals(pairs)
    ctrl = SafeController(
        system,
        blocks,
        learning=learning,
        reference=reference,
        cost=cost,
        goal=goal,
        backup=_backup(system, backup, velocity_index),
        fault_time=ft if du_max > 0 else None,
        fault_time_tol=fault_time_tol,
        input_scale=input_scale,
        params=params,
        solver=solver,
        cone_diagnostics=cone_diagnostics,
        name=(name or method).replace("-", "_"),
        method=method,
        settings={
            "alphas": [a.name for a in barrier.alphas],
            "du_max": du_max,
            **(settings or {}),
        },
    )
    ctrl.barrier = barrier
    ctrl.r = barrier.r
    ctrl.du_max = float(du_max)
    return ctrl


def _several(system: Any, h: Any, method: str, kw: dict[str, Any]) -> SafeController:
    """Several safety functions: the per-barrier composition of the short path (same rules as
    :func:`~gpsafe.control.safety_filter`)."""
    from gpsafe.control.methods.short_path import compose_barriers

    return compose_barriers(system, h, method, **kw)


# ------------------------------------------------------------------------------ recipes
_CH4 = {"form": "linear", "gains": 1.0, "xi": 1.0, "backup": "braking", "fault_time_tol": 1e-12}
_CH6 = {"alphas": (1.0, 1.0)}


def _hocbf_blocks(barrier: HOCBF, clf: CLF | None) -> list[Block]:
    return [HOCBFRow(barrier)]


def _gp_rows(gp_h: Any, gp_V: Any, psi: float) -> Callable[[HOCBF, CLF | None], list[Block]]:
    def core(barrier: HOCBF, clf: CLF | None) -> list[Block]:
        blocks: list[Block] = [HOCBFRow(barrier), GPResidual(gp_h, psi, "hocbf")]
        if clf is not None:
            blocks.append(CLFRow(clf))
            if gp_V is not None:
                blocks.append(GPResidual(gp_V, psi, "clf"))
        return blocks

    return core


def recipe(
    name: str,
    chapter: str,
    description: str,
    defaults: dict[str, Any] | None = None,
    method: str | None = None,
    **meta: Any,
) -> Callable[[Callable[..., Any]], Any]:
    """Register a recipe under ``name`` with its defaults (``meta``: the registry's concept,
    faults, required, alias_of, short_path); the controller's ``method`` is ``name`` (or ``method``
    for a second name of the same thing)."""
    return register(
        name, chapter, description, defaults={**(defaults or {}), "method": method or name}, **meta
    )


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
        ft_on=("hocbf", "clf"),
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
    method = "clf-qp" if gp is None else "gp-clf-qp"
    return SafeController(
        system,
        [block],
        reference=u_nominal,
        input_scale=scale,
        params=params,
        solver=solver,
        name=(name or method).replace("-", "_"),
        method=method,
    )
