"""Chapter 4 methods: CLF-HOCBF-QP (4.4), GP-CLF-HOCBF-QP (4.14), FT-GP-CLF-HOCBF-QP (4.21) and the
baseline GP-HOCBF of the thesis's ref. [38], all as one controller class with different settings.

Every method solves, each step, the parametric QP (one :class:`~gpsafe.control.SafetyFilter`, built
once) over ``w = [u; δ]``::

    min ½ wᵀ H w + F(x)ᵀ w
    s.t.  L_fV + L_gV u + m_V + ψσ_V + ξ(V) ≤ δ − c_V ‖L_gV‖ Δu_F^max                (4.14b), (4.17)
          L_f β_{r−1} + α_r(β_{r−1}) + m_h − ψσ_h − c_h ‖L_gL_f^{r−1}h‖ Δu_F^max + L_gL_f^{r−1}h u ≥ 0
                                                                                     (4.14c), (4.19)
          u ∈ U

with ``L_f β_{r−1} = L_f^r h + S(h)``.  The nominal filter (4.4) has no GP terms (``m = σ = 0``); the
GP filters use the posterior of the scalar residuals ``ΔV`` and ``Δh^r`` (learned from (4.9) with
:mod:`gpsafe.learning.datasets`); the fault-tolerant terms ``c = 1`` are switched on at fault
detection (Algorithm 4.1) and are *exactly zero* before it.  When the program is infeasible (the
HOCBF row against the input box — the CLF row always has its slack) the hybrid braking law of
Remark 4.5.1, or any user backup law, is applied (status ``infeasible-fallback``).

The GP-HOCBF of ref. [38] (Aali et al.) in the Chapter 4 setting — drift uncertainty only
(Assumption 4.3.1), so its ``[1; u]``-structured residual reduces to the drift part — is the same
GP-CLF-HOCBF-QP without the fault terms: it is the method that does not know about faults.

Choices where the thesis is silent (see ``docs/chapter4.md``): the class-K gains (default 1 for
each level, every form), the CLF rate ``ξ(V) = V``, and the internal input scaling (the QP is
solved in ``u / input_scale``, which leaves the optimum unchanged and conditions ``H = diag(2/m², 2)``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

from gpsafe.barriers import CLF, HOCBF, compile_terms
from gpsafe.barriers.class_k import ClassK, linear, quadratic, sqrt
from gpsafe.control import forms
from gpsafe.control.filter import (
    INFEASIBLE_FALLBACK,
    OPTIMAL,
    RELAXED,
    SOLVER_ERROR,
    LinearConstraint,
    SafetyFilter,
    Slack,
)
from gpsafe.control.registry import register
from gpsafe.learning.datasets import ResidualTarget
from gpsafe.sim.protocols import ControlOutput
from gpsafe.systems.control_affine import ControlAffineSystem, ParameterSet
from gpsafe.systems.plants import PlantModels

__all__ = [
    "FORMS",
    "STATUS_CODES",
    "Chapter4Controller",
    "acc_cost",
    "class_k_form",
    "clf_hocbf_qp",
    "ft_gp_clf_hocbf_qp",
    "gp_clf_hocbf_qp",
    "gp_hocbf_ref38",
]

#: the thesis's class-K forms (4.23)–(4.25) by name (sign-preserving variants, see barriers.class_k)
FORMS: dict[str, Callable[[float], ClassK]] = {"linear": linear, "quadratic": quadratic, "sqrt": sqrt}

#: numeric status codes logged as ``diag.status``
STATUS_CODES = {OPTIMAL: 0.0, RELAXED: 1.0, INFEASIBLE_FALLBACK: 2.0, SOLVER_ERROR: 3.0}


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


def acc_cost(models: PlantModels) -> tuple[np.ndarray, ca.SX]:
    """The thesis weights of the ACC, ``H = diag(2/m², 2)`` and ``F = [−2F_r/m², 0]`` (the QP's
    minimiser without constraints is ``u = F_r(v)``, the force that holds the speed)."""
    sysm = models.nominal
    p = sysm.params.as_dict()
    m = p["m"]
    v = sysm.x[0]
    fr = sysm.params["f0"] + sysm.params["f1"] * v + sysm.params["f2"] * v**2
    H = np.diag([2.0 / m**2, 2.0])
    F = ca.vertcat(-2.0 * fr / sysm.params["m"] ** 2, 0.0)
    return H, F


class Chapter4Controller:
    """CLF-HOCBF-QP family of Chapter 4 as a :class:`~gpsafe.sim.Controller` (and a Learner).

    Parameters
    ----------
    system:
        Nominal model (what the controller knows).
    h, V:
        Safety function (relative degree ``r`` detected) and CLF, SX in ``system.x``; ``V`` may be
        ``None`` (no CLF row; the slack is then unused).
    form, gains:
        Class-K form of every HOCBF level (``"linear"``, ``"quadratic"``, ``"sqrt"``, a ClassK or a
        list) and its gain(s).
    xi:
        CLF rate ``ξ`` (a number ``c`` means ``ξ(V) = c V``).
    H, F:
        Cost ``½wᵀHw + F(x)ᵀw`` with ``w = [u; δ]``: ``H`` ((m+1)², SPD), ``F`` an SX of ``system.x``
        (m+1 entries) or a constant; default ``H = 2I``, ``F = 0``.
    params:
        Extra parameters of ``h``/``V`` (e.g. ``PlantModels.objective_params``).
    gp_h, gp_V:
        Fitted regressors with ``predict(X, return_std=True)`` for ``Δh^r`` and ``ΔV`` (inputs: the
        state); ``None`` means that residual is not learned (``m = σ = 0``).
    psi:
        ``ψ`` of (4.10), (4.11).
    du_max:
        ``Δu_F^max`` of Assumption 4.4.1 (used only once a fault is detected).
    fault_tolerant:
        Switch to (4.17), (4.19) at fault detection (Algorithm 4.1). ``False``: never (4.14).
    detection_time:
        Time at which the fault detector fires (``None``: only :meth:`detect` switches).
    backup:
        ``"braking"`` (Remark 4.5.1, ``−u_max sign(v)`` on state ``velocity_index``), a callable
        ``backup(x) -> u`` or ``None`` (least-violation relaxation instead, status ``relaxed``).
    input_scale:
        The QP is solved in ``u / input_scale`` (same optimum; better conditioning).
    online:
        As a Learner (``simulate(..., learner=ctrl)``), add the measurements (4.9) to the GPs each
        step until a fault is detected (never after: Section 4.4.2).
    noise_std:
        Noise added to the online measurements (simulating the sensor chain of (4.9)).
    """

    def __init__(
        self,
        system: ControlAffineSystem,
        h: ca.SX,
        V: ca.SX | None = None,
        *,
        form: str | ClassK | Sequence[Any] = "linear",
        gains: float | Sequence[float] = 1.0,
        xi: Any = 1.0,
        H: Any = None,
        F: Any = None,
        params: ParameterSet | None = None,
        gp_h: Any = None,
        gp_V: Any = None,
        psi: float = 1.2,
        du_max: float = 0.0,
        fault_tolerant: bool = False,
        detection_time: float | None = None,
        backup: str | Callable[[np.ndarray], Any] | None = "braking",
        velocity_index: int = 0,
        input_scale: float = 1.0,
        solver: str = "ipm",
        online: bool = False,
        noise_std: float = 0.0,
        seed: int | None = None,
        name: str = "clf-hocbf-qp",
    ) -> None:
        if not isinstance(system, ControlAffineSystem):
            raise TypeError(f"system must be a ControlAffineSystem, got {type(system).__name__}")
        for label, val in (("psi", psi), ("du_max", du_max), ("noise_std", noise_std)):
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val >= 0):
                raise ValueError(f"{label} must be a finite number >= 0, got {val!r}")
        if not (math.isfinite(input_scale) and input_scale > 0):
            raise ValueError(f"input_scale must be finite and > 0, got {input_scale!r}")
        if detection_time is not None and not math.isfinite(detection_time):
            raise ValueError(f"detection_time must be finite or None, got {detection_time!r}")
        for label, gp in (("gp_h", gp_h), ("gp_V", gp_V)):
            if gp is not None and not callable(getattr(gp, "predict", None)):
                raise TypeError(f"{label} needs predict(X, return_std=True), got {type(gp).__name__}")
        if online and (gp_h is None or not callable(getattr(gp_h, "add", None))):
            raise ValueError("online learning needs gp_h (and gp_V if V is given) with add(x, y)")
        self.system = system
        self.name = name
        self.m = m = system.m
        if not np.isfinite(system.u_bounds).all():
            raise ValueError("Chapter 4 filters need finite input bounds (the braking law uses u_max)")
        pset = ParameterSet.coerce(params)
        probe = HOCBF(system, h, None, params=pset, name="hocbf")
        self.alphas = class_k_form(form, gains, probe.r)
        self.form = form if isinstance(form, str) else "custom"
        self.gains = gains
        self.barrier = HOCBF(system, h, self.alphas, params=pset, name="hocbf")
        self.r = self.barrier.r
        self.clf = CLF(system, V, xi, params=pset, name="clf") if V is not None else None
        self.terms = compile_terms(system, [self.barrier], self.clf, params=pset)
        self._beta = self.terms["hocbf.beta"]
        self._a = self.terms["hocbf.a"]
        self._b = self.terms["hocbf.b"]
        self.gp_h, self.gp_V = gp_h, gp_V
        self.psi, self.du_max = float(psi), float(du_max)
        self.fault_tolerant = bool(fault_tolerant)
        self.detection_time = detection_time
        self.online, self.noise_std = bool(online), float(noise_std)
        self._rng = np.random.default_rng(seed)
        self.scale = s = float(input_scale)
        self.velocity_index = int(velocity_index)

        nw = m + 1
        Hm = 2.0 * np.eye(nw) if H is None else np.asarray(H, dtype=float)
        if Hm.shape != (nw, nw):
            raise ValueError(f"H must be {nw}x{nw} (w = [u; delta]), got {Hm.shape}")
        S = np.diag([s] * m + [1.0])
        self._H = S @ Hm @ S
        Fx = ca.DM.zeros(nw, 1) if F is None else F
        Fsx = ca.densify(ca.SX(Fx))
        if Fsx.numel() != nw:
            raise ValueError(f"F must have {nw} entries (w = [u; delta]), got {Fsx.numel()}")
        zsym = ca.vertcat(system.x, self.terms.params.symbols)
        self._F_fn = ca.Function("F", [zsym], [ca.vec(Fsx) * ca.DM(np.diag(S))])
        self._F_u_fn = ca.Function("Fu", [zsym], [ca.vec(Fsx)])
        self._Hu = Hm

        lb, ub = system.u_bounds[:, 0], system.u_bounds[:, 1]
        self.u_max = np.maximum(np.abs(lb), np.abs(ub))
        if backup == "braking":
            law = forms.braking_law(self.u_max, self.velocity_index)
        elif backup is None or callable(backup):
            law = backup
        else:
            raise ValueError(f"backup must be 'braking', a callable or None, got {backup!r}")
        self._law = law

        def scaled_backup(x: Any, _law: Any = law) -> np.ndarray:
            return np.asarray(_law(x), dtype=float).reshape(-1) / s

        if law is not None:
            scaled_backup.__name__ = getattr(law, "__name__", "backup")
        # w = [u; δ] always (one layout for H, F); without a CLF its row is vacuous (a = 1e6)
        rows = [LinearConstraint("hocbf"), LinearConstraint("clf", slack="delta")]
        slacks = [Slack("delta")]
        self.filter = SafetyFilter(
            m,
            rows,
            (lb / s, ub / s),
            slacks=slacks,
            cost="quadratic",
            solver=solver,
            fallback="backup" if law is not None else "relax",
            backup=scaled_backup if law is not None else None,
            name=name.replace("-", "_"),
        )
        self.filter.set("H", self._H)
        self._vF = self.filter.view("F")
        self._vha, self._vhb = self.filter.view("hocbf.a"), self.filter.view("hocbf.b")
        self._vca, self._vcb = self.filter.view("clf.a"), self.filter.view("clf.b")
        if self.clf is None:
            self._vca[0] = 1e6
        self._q = np.zeros((1, system.n))
        self._target_h = ResidualTarget(self.barrier, dict(zip(pset.names, pset.defaults, strict=True)))
        self._target_V = (
            ResidualTarget(self.clf, dict(zip(pset.names, pset.defaults, strict=True)))
            if self.clf is not None
            else None
        )
        self.reset()

    # ------------------------------------------------------------------ fault detection
    def reset(self) -> None:
        """Start an episode: no fault detected."""
        self.detected_at: float | None = None
        self.added = 0
        self.refused = 0

    def detect(self, t: float) -> None:
        """Report a fault detection at ``t`` (Algorithm 4.1, line 5); the FT terms apply from now."""
        if self.detected_at is None:
            self.detected_at = float(t)

    @property
    def fault_mode(self) -> bool:
        """True once a fault is detected and the method is fault tolerant (4.21)."""
        return self.fault_tolerant and self.detected_at is not None

    # ------------------------------------------------------------------ GP
    def _posterior(self, gp: Any, x: np.ndarray) -> tuple[float, float]:
        if gp is None:
            return 0.0, 0.0
        self._q[0] = x
        mean, std = gp.predict(self._q, return_std=True)
        return float(mean[0]), float(std[0])

    # ------------------------------------------------------------------ step
    def step(self, t: float, x: np.ndarray) -> ControlOutput:
        """One control step: terms, GP posterior, (FT) rows, QP; diagnostics for the log."""
        if self.detection_time is not None and t >= self.detection_time - 1e-12:
            self.detect(t)
        x = np.asarray(x, dtype=float).reshape(-1)
        self.terms(x)
        z = self.terms.z
        s = self.scale
        m_h, s_h = self._posterior(self.gp_h, x)
        ft = self.du_max if self.fault_mode else 0.0  # FT terms exactly zero before detection
        a_h, b_h = forms.hocbf_row(float(self._a), self._b, m_h, s_h, self.psi, ft)
        self._vha[0] = a_h
        self._vhb[:] = b_h * s
        m_V = s_V = 0.0
        Vval = math.nan
        if self.clf is not None:
            m_V, s_V = self._posterior(self.gp_V, x)
            t_ = self.terms
            a_V, b_V = forms.clf_row(
                float(t_["clf.LfV"]), t_["clf.LgV"], float(t_["clf.xi"]), m_V, s_V, self.psi, ft
            )
            self._vca[0] = a_V
            self._vcb[:] = b_V * s
            Vval = float(t_["clf.V"])
            ft_V = float(np.linalg.norm(t_["clf.LgV"]) * ft)
        else:
            ft_V = 0.0
        self._vF[:] = np.asarray(self._F_fn(z)).reshape(-1)
        res = self.filter.solve(state=x)
        u = res.u * s
        u_ref = self._u_ref(z)
        beta = self._beta
        diag: dict[str, Any] = {f"beta_{i}": float(beta[i]) for i in range(self.r)}
        diag.update(
            {
                "V": Vval,
                "slack": float(res.slack[0]) if res.slack.size else 0.0,
                "status": STATUS_CODES.get(res.status, 3.0),
                "feasible": 1.0 if res.status == OPTIMAL else 0.0,
                "fallback": 0.0 if res.status == OPTIMAL else 1.0,
                "margin_hocbf": float(res.margins[0]),
                "margin_clf": float(res.margins[1]),
                "m_h": m_h,
                "sigma_h": s_h,
                "m_V": m_V,
                "sigma_V": s_V,
                "ft_h": float(np.linalg.norm(b_h) * ft),
                "ft_V": ft_V,
                "fault_mode": 1.0 if self.fault_mode else 0.0,
                "u_ref": u_ref,
                "solve_time": res.solve_time,
            }
        )
        return ControlOutput(u, diag)

    def _u_ref(self, z: np.ndarray) -> np.ndarray:
        """Unconstrained minimiser of the cost in ``u`` (``F_r`` for the ACC), for ``∫|u − u_ref|``."""
        Fu = np.asarray(self._F_u_fn(z)).reshape(-1)[: self.m]
        return -np.linalg.solve(self._Hu[: self.m, : self.m], Fu)

    # ------------------------------------------------------------------ learner
    def observe(self, t: float, x: np.ndarray, u_applied: np.ndarray, x_next: np.ndarray, dt: float) -> None:
        """Learner hook: with ``online``, add the (4.9) measurements of this interval to the GPs,
        unless a fault has been detected (then the point is refused and counted)."""
        if not self.online:
            return
        if self.detected_at is not None:
            self.refused += 1
            return
        X = np.vstack([x, x_next])
        mid = 0.5 * (X[0] + X[1])
        for gp, target in ((self.gp_h, self._target_h), (self.gp_V, self._target_V)):
            if gp is None or target is None:
                continue
            lv = target.level(X)
            y = (lv[1] - lv[0]) / dt - target.rate(mid[None, :], np.asarray(u_applied)[None, :])[0]
            gp.add(mid, y + self.noise_std * self._rng.standard_normal())
        self.added += 1

    def describe(self) -> dict[str, Any]:
        """Settings for the trajectory metadata."""
        return {
            "method": self.name,
            "form": self.form,
            "gains": self.gains,
            "alphas": [a.name for a in self.alphas],
            "psi": self.psi,
            "du_max": self.du_max,
            "fault_tolerant": self.fault_tolerant,
            "detection_time": self.detection_time,
            "gp_h": None if self.gp_h is None else type(self.gp_h).__name__,
            "gp_V": None if self.gp_V is None else type(self.gp_V).__name__,
            "backup": getattr(self._law, "__name__", None),
            "input_scale": self.scale,
        }

    def __repr__(self) -> str:
        return f"Chapter4Controller({self.name!r}, form={self.form!r}, r={self.r}, ft={self.fault_tolerant})"


# ---------------------------------------------------------------------- registered factories
def _from_models(models: PlantModels | None, safety: str | None, clf: str | None) -> dict[str, Any]:
    """System, h, V, cost and scaling for a thesis plant (default: the ACC of (4.22))."""
    if models is None:
        from gpsafe.systems.plants import acc_ch4

        models = acc_ch4()
    if not isinstance(models, PlantModels):
        raise TypeError(
            f"models must be a PlantModels (e.g. gpsafe.systems.acc_ch4()), got {type(models).__name__}"
        )
    sname = safety or next(iter(models.safety), None)
    if sname not in models.safety:
        raise KeyError(f"unknown safety function {sname!r}; known: {list(models.safety)}")
    cname = clf or next(iter(models.clf), None)
    V = models.clf.get(cname) if cname is not None else None
    out: dict[str, Any] = {
        "system": models.nominal,
        "h": models.safety[sname],
        "V": V,
        "params": models.objective_params,
    }
    names = set(models.nominal.param_names)
    if {"m", "f0", "f1", "f2"} <= names and models.nominal.m == 1:  # an ACC: thesis weights (4.22)
        H, F = acc_cost(models)
        out.update(H=H, F=F, input_scale=float(models.nominal.params.as_dict()["m"]))
    return out


def _build(models: PlantModels | None, safety: str | None, clf: str | None, **kw: Any) -> Chapter4Controller:
    base = _from_models(models, safety, clf)
    base.update(kw)
    return Chapter4Controller(**base)


_COMMON = {"form": "linear", "gains": 1.0, "xi": 1.0, "backup": "braking"}


@register("clf-hocbf-qp", "ch4", "CLF-HOCBF-QP (4.4), nominal model only", defaults=dict(_COMMON))
def clf_hocbf_qp(
    models: PlantModels | None = None, *, safety: str | None = None, clf: str | None = None, **kw: Any
) -> Chapter4Controller:
    """Nominal CLF-HOCBF-QP (4.4) for a thesis plant (default ``acc_ch4()``)."""
    kw.setdefault("name", "clf-hocbf-qp")
    return _build(models, safety, clf, gp_h=None, gp_V=None, fault_tolerant=False, **kw)


@register("gp-clf-hocbf-qp", "ch4", "GP-CLF-HOCBF-QP (4.14)", defaults={**_COMMON, "psi": 1.2})
def gp_clf_hocbf_qp(
    models: PlantModels | None = None,
    *,
    gp_h: Any = None,
    gp_V: Any = None,
    safety: str | None = None,
    clf: str | None = None,
    **kw: Any,
) -> Chapter4Controller:
    """GP-CLF-HOCBF-QP (4.14): GP posteriors of ``Δh^r`` and ``ΔV`` with ``ψ`` (default 1.2)."""
    if gp_h is None:
        raise ValueError("gp-clf-hocbf-qp needs a fitted gp_h (the Δh^r residual GP)")
    kw.setdefault("name", "gp-clf-hocbf-qp")
    return _build(models, safety, clf, gp_h=gp_h, gp_V=gp_V, fault_tolerant=False, **kw)


@register(
    "ft-gp-clf-hocbf-qp",
    "ch4",
    "FT-GP-CLF-HOCBF-QP (4.17), (4.19), (4.21), switched at fault detection (Algorithm 4.1)",
    defaults={**_COMMON, "psi": 1.2, "du_max": 1.0, "detection_time": 0.25},
)
def ft_gp_clf_hocbf_qp(
    models: PlantModels | None = None,
    *,
    gp_h: Any = None,
    gp_V: Any = None,
    safety: str | None = None,
    clf: str | None = None,
    **kw: Any,
) -> Chapter4Controller:
    """FT-GP-CLF-HOCBF-QP (4.21): (4.14) before detection, (4.17) + (4.19) from ``detection_time``
    (default ``t_F = 0.25`` s) with ``Δu_F^max`` (``du_max``, in the plant's input unit)."""
    if gp_h is None:
        raise ValueError("ft-gp-clf-hocbf-qp needs a fitted gp_h (the Δh^r residual GP)")
    kw.setdefault("name", "ft-gp-clf-hocbf-qp")
    return _build(models, safety, clf, gp_h=gp_h, gp_V=gp_V, fault_tolerant=True, **kw)


@register(
    "gp-hocbf-ref38",
    "ch4",
    "baseline GP-HOCBF of ref. [38] (GP residual, no fault terms)",
    defaults={**_COMMON, "psi": 1.2},
)
def gp_hocbf_ref38(
    models: PlantModels | None = None,
    *,
    gp_h: Any = None,
    gp_V: Any = None,
    safety: str | None = None,
    clf: str | None = None,
    **kw: Any,
) -> Chapter4Controller:
    """Baseline GP-HOCBF [38]: the learned HOCBF (and CLF) with no fault terms, whatever happens."""
    if gp_h is None:
        raise ValueError("gp-hocbf-ref38 needs a fitted gp_h (the Δh^r residual GP)")
    if kw.get("du_max", 0.0):
        raise ValueError("gp-hocbf-ref38 has no fault terms; du_max is not a parameter of it")
    kw.pop("du_max", None)
    kw.setdefault("name", "gp-hocbf-ref38")
    return _build(models, safety, clf, gp_h=gp_h, gp_V=gp_V, fault_tolerant=False, **kw)
