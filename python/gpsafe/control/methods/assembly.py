"""How a method is assembled: a name → the blocks of a :class:`~gpsafe.control.SafeController` and
defaults (``compose``, ``recipe``); the catalogue itself is by concept in ``barrier``,
``gp_residual``, ``gain_fault`` and ``adaptive_tracking``.

One signature for all: ``make(name, system, h, **options)`` (``system`` a
:class:`~gpsafe.systems.ControlAffineSystem`, or a :class:`~gpsafe.systems.PlantModels` whose
nominal model, first safety function, CLF, objective parameters and its own cost and input scale,
where its definition gives them, are used).  Concept names come first; the thesis's names are
aliases with the thesis's defaults:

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
    CompoundGPRows,
    GPResidual,
    HOCBFRow,
)
from gpsafe.control.composition.controller import SafeController
from gpsafe.control.composition.laws import BrakingLaw, QuadraticCost
from gpsafe.control.methods.registry import register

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
#: the name of the one safety function of ``make(name, system, h)``: the short path's name for one
#: ``h`` too, so both front doors name its rows and diagnostics alike (``margin_h``, ``h.gp_mean``)
BARRIER = "h"


def _barrier(system: Any, h: Any, alphas: Any, form: Any, gains: Any, params: Any) -> HOCBF:
    if form is not None:
        probe = HOCBF(system, h, None, params=params, name=BARRIER)
        alphas = class_k_form(form, 1.0 if gains is None else gains, probe.r)
    return HOCBF(system, h, alphas, params=params, name=BARRIER)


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
    ft_on: Sequence[str] = (BARRIER,),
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

        pairs = [(b.gp, barrier if b.on == BARRIER else clf_obj) for b in blocks if isinstance(b, GPResidual)]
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


# ------------------------------------------------------------------------------ recipe
_CH4 = {"form": "linear", "gains": 1.0, "xi": 1.0, "backup": "braking", "fault_time_tol": 1e-12}
_CH6 = {"alphas": (1.0, 1.0)}


def _hocbf_blocks(barrier: HOCBF, clf: CLF | None) -> list[Block]:
    return [HOCBFRow(barrier)]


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
