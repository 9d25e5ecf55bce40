"""Chapter 4's methods under their thesis names: thin aliases of the recipes (:mod:`gpsafe.control.recipes`).

``clf_hocbf_qp`` (4.4), ``gp_clf_hocbf_qp`` (4.14), ``ft_gp_clf_hocbf_qp`` (4.21), the Fig. 4.5
baseline of ref. [38] ``gp_adp_ref38`` (affine-dot-product GP, ``gp=`` a fitted
:class:`~gpsafe.learning.AffineDotProductGP`) and ``gp_hocbf_no_ft`` ((4.14) without fault terms) build a :class:`~gpsafe.control.SafeController` for a thesis plant (default the
ACC of (4.22), :func:`gpsafe.systems.acc_ch4`) exactly as ``gpsafe.control.make(name, models, ...)``.
The choices where the thesis is silent are in ``docs/chapter4.md``.
"""

from __future__ import annotations

from typing import Any

from gpsafe.control.controller import SafeController
from gpsafe.control.recipes import FORMS, acc_cost, class_k_form
from gpsafe.control.registry import make

__all__ = [
    "FORMS",
    "acc_cost",
    "class_k_form",
    "clf_hocbf_qp",
    "ft_gp_clf_hocbf_qp",
    "gp_adp_ref38",
    "gp_clf_hocbf_qp",
    "gp_hocbf_no_ft",
]


def _models(models: Any) -> Any:
    if models is None:
        from gpsafe.systems.plants import acc_ch4

        return acc_ch4()
    return models


def clf_hocbf_qp(models: Any = None, **kw: Any) -> SafeController:
    """Nominal CLF-HOCBF-QP (4.4) (``make("clf-hocbf-qp", models, ...)``)."""
    return make("clf-hocbf-qp", _models(models), **kw)


def gp_clf_hocbf_qp(models: Any = None, **kw: Any) -> SafeController:
    """GP-CLF-HOCBF-QP (4.14): ``gp_h=`` (and ``gp_V=``) the residual GPs."""
    return make("gp-clf-hocbf-qp", _models(models), **kw)


def ft_gp_clf_hocbf_qp(models: Any = None, **kw: Any) -> SafeController:
    """FT-GP-CLF-HOCBF-QP (4.21): (4.14) before ``detection_time`` (default 0.25 s), (4.17) + (4.19) from it."""
    return make("ft-gp-clf-hocbf-qp", _models(models), **kw)


def gp_adp_ref38(models: Any = None, **kw: Any) -> SafeController:
    """Baseline of Fig. 4.5, ref. [38]: the affine-dot-product GP cone (``gp=``), no fault terms."""
    return make("gp-adp-ref38", _models(models), **kw)


def gp_hocbf_no_ft(models: Any = None, **kw: Any) -> SafeController:
    """The learned CLF-HOCBF (4.14) without fault terms, whatever happens (not ref. [38])."""
    return make("gp-hocbf-no-ft", _models(models), **kw)
