"""Chapter 6 controllers: EGPBarrier-SOCP (6.19), FT-EGPBarrier-SOCP (6.28)–(6.30) and their baselines.

Every controller here is one :class:`Chapter6Controller`: a reference law ``u_ref(t, x)`` (a callable,
or the CLF-QP of the ACC), one HOCBF of the *nominal* model (``a(x) = L_f β_{r−1} + α_r(β_{r−1})``,
``b(x) = L_g L_f^{r−1} h``), a safety program ``min ‖u − u_ref‖²`` over the input box built once as a
:class:`~gpsafe.control.SafetyFilter`, and the hybrid law near the goal (Section 6.5.2):
``u = sat(−K (x − x_d))`` inside ``X_desired``.  The methods differ only in the constraint they write:

* ``ch6-nominal`` — ``a + b u ≥ 0`` (6.3);
* ``egpbarrier`` (``bound="thesis"``) — (6.19) with the per-part posterior (6.13):
  ``ψ_g ‖diag(k̂) u‖ ≤ a + μ_f − ψ_f σ_f + (b + μ_g) u`` (``k̂`` are standard deviations: SPEC.md);
* ``egpbarrier-joint`` (``bound="joint"``) — the exact joint posterior ``(μ, Σ)`` of
  ``(Δβ_f, Δβ_g^1..m)``: ``ψ ‖Σ^{1/2} [1; u]‖ ≤ a + b u + μᵀ[1; u]`` (one cone; ``ψ`` defaults to
  ``max(ψ_f, ψ_g)``);
* ``ft-egpbarrier`` / ``ft-egpbarrier-joint`` — the same minus ``c(x)`` of (6.30) from the fault
  detection time on: ``c = ‖b‖ Δu_F^max + ‖|μ_g| + ψ̂_g σ_g‖ Δu_F^max`` (``fault_form="bound"``, the
  true bound) or the printed ``‖μ_g + ψ̂_g σ_g‖`` (``fault_form="thesis"``); exactly zero before;
* ``gp-sk`` — one SE GP of ``Δβ`` on ``x`` alone: ``a + μ(x) − ψ σ(x) + b u ≥ 0``;
* ``gp-adp-l`` / ``gp-adp-h`` — affine-dot-product GP of ref. [38] (shared hyperparameters):
  the joint cone with one ``ψ`` (``ψ_L`` or ``ψ_H``);
* ``ch6-robust`` / ``ch6-ft-robust`` — the worst case of the *true* constraint ``a_true + b_true u``
  over a box of the true model's uncertain parameters, one row per vertex (exact when ``β̂_r`` is
  monotone in each parameter, as for the ACC (6.32) and the robot (6.34)); FT adds
  ``−‖b_true‖ Δu_F^max`` per vertex after the fault.

Each step reports ``beta_0 .. beta_{r−1}``, ``u_ref``, ``feasible`` (the solver's verified verdict),
``fallback`` (1 = relaxation, 2 = backup, 3 = hybrid law), ``status`` (0 optimal, 1 relaxed,
2 infeasible-fallback, 3 solver-error, 4 hybrid) and, for cone programs, the thesis's feasibility
conditions next to it: ``thm641`` (Theorem 6.4.1, exact, no box), ``lemma642`` (value of (6.21),
``≤ 0`` is the printed condition), ``lemma643_zeta`` (ζ of Lemma 6.4.3, ``≤ 0``).  The lemmas are
diagnostics only (SPEC.md): they are neither necessary nor sufficient with an input box.

The program is solved in scaled inputs ``ũ = u / s`` with ``s = max |u bound|`` (one scalar, so the
minimiser is unchanged); this keeps the ACC's newton-sized inputs well conditioned.
"""

from __future__ import annotations

import itertools
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from gpsafe.barriers import CLF, HOCBF, compile_terms, compile_true_terms
from gpsafe.control import forms
from gpsafe.control.filter import (
    INFEASIBLE_FALLBACK,
    OPTIMAL,
    RELAXED,
    SOLVER_ERROR,
    ConeConstraint,
    FilterResult,
    LinearConstraint,
    SafetyFilter,
    Slack,
)
from gpsafe.control.registry import register
from gpsafe.sim.protocols import ControlOutput
from gpsafe.systems.control_affine import ControlAffineSystem

__all__ = [
    "STATUS_CODES",
    "CLFReference",
    "Chapter6Controller",
    "EGPBarrier",
    "GPSingleKernel",
    "Goal",
    "Nominal",
    "Robust",
    "linear_feedback",
]

#: numeric code of each step status in the ``status`` diagnostic
STATUS_CODES = {OPTIMAL: 0.0, RELAXED: 1.0, INFEASIBLE_FALLBACK: 2.0, SOLVER_ERROR: 3.0, "hybrid": 4.0}
_FALLBACK_CODES = {None: 0.0, "relax": 1.0}

Reference = Callable[[float, np.ndarray], Any]


def linear_feedback(K: Any, x_desired: Any = None) -> Reference:
    """``u_ref(t, x) = −K (x − x_d)`` (the robot's reference of (6.34))."""
    Km = np.atleast_2d(np.asarray(K, dtype=float))
    xd = np.zeros(Km.shape[1]) if x_desired is None else np.asarray(x_desired, dtype=float).reshape(-1)
    if xd.size != Km.shape[1]:
        raise ValueError(f"x_desired needs {Km.shape[1]} entries, got {xd.size}")

    def reference(t: float, x: np.ndarray) -> np.ndarray:
        if isinstance(x, (ca.SX, ca.MX)):  # symbolic (episode policies)
            return -ca.mtimes(ca.DM(Km), x - ca.DM(xd))
        return -Km @ (np.asarray(x, dtype=float) - xd)

    reference.__name__ = "linear_feedback"
    return reference


class Goal:
    """``X_desired`` of the hybrid law: ``‖x[states] − target‖ ≤ radius``, where ``u = sat(−K (x − x_d))``."""

    def __init__(self, target: Any, radius: float, K: Any, states: Sequence[int] | None = None) -> None:
        self.target = np.asarray(target, dtype=float).reshape(-1)
        self.K = np.atleast_2d(np.asarray(K, dtype=float))
        self.states = list(range(self.target.size)) if states is None else list(states)
        if len(self.states) != self.target.size:
            raise ValueError("target needs one entry per selected state")
        if not (math.isfinite(radius) and radius > 0):
            raise ValueError(f"radius must be positive and finite, got {radius!r}")
        self.radius = float(radius)
        xd = np.zeros(self.K.shape[1])
        xd[self.states] = self.target
        self.x_desired = xd

    def contains(self, x: np.ndarray) -> bool:
        return bool(np.linalg.norm(x[self.states] - self.target) <= self.radius)

    def law(self, x: np.ndarray) -> np.ndarray:
        return -self.K @ (x - self.x_desired)


class CLFReference:
    """CLF-QP reference (the ACC's ``v → v_d`` objective): ``min ‖u − u_nom(x)‖² + w δ²`` s.t.
    ``L_f V + L_g V u + ξ(V) ≤ δ`` inside the box (nominal model); with ``gp=`` the GP-CLF of
    Chapter 6 (the compound GP (6.13) of the CLF residual ``ΔV = ΔV_f + ΔV_g u``, per-part bound):
    ``L_f V + L_g V u + μ_f + μ_g u + ψ_f σ_f + ψ_g |σ_g u| + ξ(V) ≤ δ``.

    With one input ``ψ_g |σ_g u| ≤ s`` is the pair of rows ``± ψ_g σ_g u ≤ s`` sharing the slack
    ``δ`` (exactly the cone); the GP form is implemented for ``m = 1`` only.

    For one input this two-stage design gives exactly the joint CLF-HOCBF program of (6.3) with the
    CLF row: after minimising out ``δ`` the cost is convex in the scalar ``u`` and the barrier and the
    box cut an interval, so the joint optimum is the CLF optimum clipped to it.
    """

    def __init__(
        self,
        system: ControlAffineSystem,
        V: Any,
        rate: Any = 1.0,
        weight: float = 1.0,
        u_nominal: Reference | None = None,
        params: Any = None,
        *,
        gp: Any = None,
        psi_f: float = 1.5,
        psi_g: float = 0.1,
    ) -> None:
        if not (math.isfinite(weight) and weight > 0):
            raise ValueError(f"weight must be positive and finite, got {weight!r}")
        for key, val in (("psi_f", psi_f), ("psi_g", psi_g)):
            if not (math.isfinite(val) and val >= 0):
                raise ValueError(f"{key} must be finite and >= 0, got {val!r}")
        if gp is not None:
            _check_gp(gp, "posterior_parts")
            if system.m != 1 or gp.n_inputs != 1:
                raise ValueError("the GP-CLF reference is implemented for one input (m = 1)")
        self.gp = gp
        self.psi_f, self.psi_g = float(psi_f), float(psi_g)
        self.clf = CLF(system, V, rate, params=params, name="clf")
        self._terms = compile_terms(system, [], self.clf, name="clf_terms")
        bounds = np.asarray(system.u_bounds, dtype=float)
        self.scale = float(np.abs(bounds).max())
        self.m = system.m
        self.u_nominal = u_nominal
        self._rows = ["clf"] if gp is None else ["clf_plus", "clf_minus"]
        self.filter = SafetyFilter(
            self.m,
            [LinearConstraint(r, slack="delta") for r in self._rows],
            (bounds[:, 0] / self.scale, bounds[:, 1] / self.scale),
            slacks=[Slack("delta", weight / self.scale**2)],
            name="clf_reference" if gp is None else "gp_clf_reference",
        )
        self._a = [self.filter.view(f"{r}.a") for r in self._rows]
        self._b = [self.filter.view(f"{r}.b") for r in self._rows]
        self._uref = self.filter.view("u_ref")
        self.last_V = math.nan
        self.last_posterior: tuple[float, float, float, float] | None = None

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        self._terms(x)
        T = self._terms
        self.last_V = float(T["clf.V"])
        LfV, LgV, xi = (
            float(T["clf.LfV"]),
            np.array(T["clf.LgV"], dtype=float).reshape(-1),
            float(T["clf.xi"]),
        )
        if self.gp is None:
            a, b = forms.clf_row(LfV, LgV, xi)
            self._a[0][0] = a
            self._b[0][...] = b * self.scale
        else:
            p = self.gp.posterior_parts(np.asarray(x, dtype=float).reshape(-1))
            self.last_posterior = (p.mean_f, p.std_f, float(p.mean_g[0]), float(p.std_g[0]))
            a, b = forms.clf_row(LfV, LgV + p.mean_g, xi, p.mean_f, p.std_f, self.psi_f)
            spread = self.psi_g * p.std_g
            for k, sign in enumerate((1.0, -1.0)):
                self._a[k][0] = a
                self._b[k][...] = (b - sign * spread) * self.scale
        u_nom = np.zeros(self.m) if self.u_nominal is None else np.asarray(self.u_nominal(t, x), float)
        self._uref[...] = u_nom.reshape(-1) / self.scale
        return self.filter.solve().u * self.scale


class Chapter6Controller(ABC):
    """Reference law + one HOCBF safety program + hybrid law near the goal (see module doc).

    Subclasses define :meth:`_blocks` (the filter's constraints) and :meth:`_write` (the per-step
    data; returns extra diagnostics).  ``fault_time``: the FT terms are used for ``t ≥ fault_time``
    (the detection time; ``None`` = from the start); ``du_max`` is ``Δu_F^max``.
    """

    method = "chapter6"

    def __init__(
        self,
        system: ControlAffineSystem,
        h: Any,
        alphas: Any = (1.0, 1.0),
        *,
        params: Any = None,
        reference: Reference | None = None,
        goal: Goal | None = None,
        du_max: float = 0.0,
        fault_time: float | None = None,
        diagnostics: bool = True,
        solver: str = "ipm",
        name: str | None = None,
    ) -> None:
        if not isinstance(system, ControlAffineSystem):
            raise TypeError(f"system must be a ControlAffineSystem, got {type(system).__name__}")
        if not (math.isfinite(du_max) and du_max >= 0):
            raise ValueError(f"du_max must be finite and >= 0, got {du_max!r}")
        if reference is not None and not callable(reference):
            raise TypeError("reference must be callable: reference(t, x) -> u_ref")
        self.system = system
        self.name = name or self.method
        self.barrier = HOCBF(system, h, alphas, params=params, name="safe")
        self.r = self.barrier.r
        self.terms = compile_terms(system, [self.barrier], name="ch6_terms")
        bounds = np.asarray(system.u_bounds, dtype=float)
        if not np.isfinite(bounds).all():
            raise ValueError("Chapter 6 controllers need finite input bounds")
        self.lb, self.ub = bounds[:, 0].copy(), bounds[:, 1].copy()
        self.scale = float(np.abs(bounds).max())
        self.m = system.m
        self.reference = reference
        self.goal = goal
        self.du_max = float(du_max)
        if fault_time is not None:
            if isinstance(fault_time, bool) or not isinstance(
                fault_time, (int, float, np.integer, np.floating)
            ):
                raise TypeError(f"fault_time must be a real number or None, got {fault_time!r}")
            if not math.isfinite(float(fault_time)):
                raise ValueError(
                    f"fault_time must be finite (the FT terms would never switch on), got {fault_time!r}"
                )
            fault_time = float(fault_time)
        self.fault_time = fault_time
        blocks = self._blocks()
        self.has_cone = any(isinstance(b, ConeConstraint) for b in blocks)
        self.filter = SafetyFilter(
            self.m,
            blocks,
            (self.lb / self.scale, self.ub / self.scale),
            diagnostics=diagnostics and self.has_cone,
            solver=solver,
            name="ch6_" + "".join(ch if ch.isalnum() else "_" for ch in self.name).strip("_"),
        )
        self._uref = self.filter.view("u_ref")
        self.last: FilterResult | None = None

    # -- hooks ----------------------------------------------------------------------------------
    @abstractmethod
    def _blocks(self) -> list[LinearConstraint | ConeConstraint]:
        """The filter's constraint blocks (built once)."""

    @abstractmethod
    def _write(self, t: float, x: np.ndarray, a: float, b: np.ndarray) -> dict[str, float]:
        """Write this step's constraint data into the filter; return diagnostics."""

    def fault_active(self, t: float) -> bool:
        """Whether the FT terms are on at ``t`` (never when ``du_max = 0``)."""
        return self.du_max > 0 and (self.fault_time is None or t >= self.fault_time)

    def _set_row(self, name: str, a: float, b: np.ndarray) -> None:
        self.filter.view(f"{name}.a")[0] = a
        self.filter.view(f"{name}.b")[...] = np.asarray(b, dtype=float).reshape(-1) * self.scale

    def _set_cone(self, name: str, cone: tuple[float, np.ndarray, np.ndarray, np.ndarray]) -> None:
        a, b, M, c = cone
        f = self.filter
        f.view(f"{name}.a")[0] = a
        f.view(f"{name}.b")[...] = b * self.scale
        f.view(f"{name}.M")[...] = M * self.scale
        f.view(f"{name}.c")[...] = c

    # -- controller protocol --------------------------------------------------------------------
    def reset(self) -> None:
        self.last = None

    def step(self, t: float, x: np.ndarray) -> ControlOutput:
        """One control step: reference, terms, (hybrid law or) the safety program, diagnostics."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if self.reference is None:
            u_ref = np.zeros(self.m)
        else:
            u_ref = np.asarray(self.reference(t, x), dtype=float).reshape(-1)
            if u_ref.size != self.m or not np.isfinite(u_ref).all():
                raise ValueError(f"reference returned {u_ref}; expected {self.m} finite values")
        T = self.terms
        T(x)
        beta = np.array(T["safe.beta"], dtype=float).reshape(-1)
        a, b = float(T["safe.a"]), np.array(T["safe.b"], dtype=float).reshape(-1)
        diag: dict[str, float | np.ndarray] = {f"beta_{i}": float(v) for i, v in enumerate(beta)}
        diag["u_ref"] = np.clip(u_ref, self.lb, self.ub)
        diag["ft_active"] = float(self.fault_active(t))
        if self.goal is not None and self.goal.contains(x):
            u = np.clip(self.goal.law(x), self.lb, self.ub)
            diag.update(feasible=math.nan, fallback=3.0, status=STATUS_CODES["hybrid"])
            return ControlOutput(u, diag)
        diag.update(self._write(t, x, a, b))
        self._uref[...] = u_ref / self.scale
        res = self.filter.solve(state=x)
        self.last = res
        u = res.u * self.scale
        diag["feasible"] = 1.0 if res.status == OPTIMAL else 0.0
        diag["fallback"] = _FALLBACK_CODES.get(res.fallback, 2.0)
        diag["status"] = STATUS_CODES[res.status]
        diag["margin"] = float(res.margins[: len(self.filter.rows) + len(self.filter.cones)].min())
        if res.diagnostics:
            d = res.diagnostics[0]
            diag["thm641"] = float(d.theorem_6_4_1)
            diag["lemma642"] = d.lemma_6_4_2_value
            diag["lemma643_zeta"] = d.zeta
        return ControlOutput(u, diag)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, r={self.r}, du_max={self.du_max})"


class Nominal(Chapter6Controller):
    """HOCBF-QP (6.3) on the nominal model: ``a + b u ≥ 0``."""

    method = "ch6-nominal"

    def _blocks(self) -> list[LinearConstraint | ConeConstraint]:
        return [LinearConstraint("hocbf")]

    def _write(self, t: float, x: np.ndarray, a: float, b: np.ndarray) -> dict[str, float]:
        self._set_row("hocbf", a, b)
        return {}


def _check_gp(gp: Any, needed: str) -> None:
    if gp is None or not hasattr(gp, needed):
        raise TypeError(f"this method needs a fitted GP with {needed}() (got {type(gp).__name__})")
    if "_core" not in getattr(gp, "__dict__", {}):
        raise ValueError("the GP is not fitted: call fit(...) first")


class EGPBarrier(Chapter6Controller):
    """EGPBarrier-SOCP (6.19) and FT-EGPBarrier-SOCP (6.30); also GP-ADP (joint cone, one ψ).

    ``bound="thesis"``: ``ψ_g ‖diag(σ_g) u‖ ≤ a + μ_f − ψ_fσ_f + (b + μ_g) u − c(x)`` from
    ``gp.posterior_parts``; ``bound="joint"``: ``ψ ‖Σ^{1/2}[1; u]‖ ≤ a + b u + μᵀ[1; u] − c(x)`` from
    ``gp.posterior`` (``psi`` defaults to ``max(ψ_f, ψ_g)``).  ``c(x)`` of (6.30) with ``ψ̂_g``
    (``psi_g_hat``, default ``ψ_g``; ``psi`` for the joint bound) only when :meth:`fault_active`.
    """

    method = "egpbarrier"

    def __init__(
        self,
        system: ControlAffineSystem,
        h: Any,
        alphas: Any = (1.0, 1.0),
        *,
        gp: Any = None,
        bound: str = "thesis",
        psi_f: float = 1.5,
        psi_g: float = 0.1,
        psi: float | None = None,
        psi_g_hat: float | Sequence[float] | None = None,
        fault_form: str = "bound",
        **kw: Any,
    ) -> None:
        if bound not in ("thesis", "joint"):
            raise ValueError(f"bound must be 'thesis' or 'joint', got {bound!r}")
        if fault_form not in ("bound", "thesis"):
            raise ValueError(f"fault_form must be 'bound' or 'thesis', got {fault_form!r}")
        for key, val in (("psi_f", psi_f), ("psi_g", psi_g), ("psi", psi)):
            if val is not None and not (math.isfinite(val) and val >= 0):
                raise ValueError(f"{key} must be finite and >= 0, got {val!r}")
        _check_gp(gp, "posterior")
        if gp.n_inputs != system.m:
            raise ValueError(f"the GP models {gp.n_inputs} inputs, the system has {system.m}")
        self.gp = gp
        self.bound = bound
        self.psi_f, self.psi_g = float(psi_f), float(psi_g)
        self.psi = float(max(psi_f, psi_g) if psi is None else psi)
        default_hat = self.psi_g if bound == "thesis" else self.psi
        self.psi_g_hat = np.broadcast_to(
            np.asarray(default_hat if psi_g_hat is None else psi_g_hat, dtype=float), (system.m,)
        ).copy()
        self.fault_form = fault_form
        super().__init__(system, h, alphas, **kw)

    def _blocks(self) -> list[LinearConstraint | ConeConstraint]:
        return [ConeConstraint("egp", rows=self.m if self.bound == "thesis" else self.m + 1)]

    def episode_policy(self, reference: Any = None, name: str | None = None) -> Any:
        """This controller as ONE CasADi policy ``(x, t, g) -> (u, diagnostics)`` for
        :func:`gpsafe.sim.episode.run_native_episode` (``gps=[self.gp]``); see
        :func:`gpsafe.control.episode_policy.egp_episode_policy`."""
        from gpsafe.control.episode_policy import egp_episode_policy

        return egp_episode_policy(self, reference=reference, name=name)

    @property
    def episode_diagnostic_names(self) -> tuple[str, ...]:
        """Names of the diagnostics of :meth:`episode_policy`, in order."""
        from gpsafe.control.episode_policy import diagnostic_names

        return diagnostic_names(self)

    def _write(self, t: float, x: np.ndarray, a: float, b: np.ndarray) -> dict[str, float]:
        ft = self.fault_active(t)
        if self.bound == "thesis":
            p = self.gp.posterior_parts(x)
            mu_g, sd_g = p.mean_g, p.std_g
            c = forms.fault_margin(b, mu_g, sd_g, self.psi_g_hat, self.du_max, self.fault_form) if ft else 0.0
            cone = forms.egp_cone(a, b, p.mean_f, p.std_f, self.psi_f, mu_g, sd_g, self.psi_g, c)
            mu_f, sd_f = p.mean_f, p.std_f
        else:
            mean, cov = self.gp.posterior(x)
            mu_g, sd_g = mean[1:], np.sqrt(np.clip(np.diag(cov)[1:], 0.0, None))
            c = forms.fault_margin(b, mu_g, sd_g, self.psi_g_hat, self.du_max, self.fault_form) if ft else 0.0
            cone = forms.joint_cone(a, b, mean, cov, self.psi, c)
            mu_f, sd_f = float(mean[0]), float(math.sqrt(max(cov[0, 0], 0.0)))
        self._set_cone("egp", cone)
        return {"c_x": c, "mu_f": float(mu_f), "sigma_f": sd_f, "mu_g": mu_g, "sigma_g": sd_g}


class GPSingleKernel(Chapter6Controller):
    """GP-SK: one SE GP of ``Δβ`` on ``x`` alone, ``a + μ(x) − ψσ(x) + b u ≥ 0`` (affine in ``u``)."""

    method = "gp-sk"

    def __init__(
        self,
        system: ControlAffineSystem,
        h: Any,
        alphas: Any = (1.0, 1.0),
        *,
        gp: Any = None,
        psi: float = 1.5,
        **kw: Any,
    ) -> None:
        _check_gp(gp, "predict")
        if not (math.isfinite(psi) and psi >= 0):
            raise ValueError(f"psi must be finite and >= 0, got {psi!r}")
        self.gp, self.psi = gp, float(psi)
        self._q = np.zeros((1, system.n))
        super().__init__(system, h, alphas, **kw)

    def _blocks(self) -> list[LinearConstraint | ConeConstraint]:
        return [LinearConstraint("gpsk")]

    def _write(self, t: float, x: np.ndarray, a: float, b: np.ndarray) -> dict[str, float]:
        self._q[0] = x
        mean, std = self.gp.predict(self._q, return_std=True)
        row = forms.hocbf_row(a, b, float(mean[0]), float(std[0]), self.psi)
        self._set_row("gpsk", row[0], row[1])
        return {"mu": float(mean[0]), "sigma": float(std[0])}


class Robust(Chapter6Controller):
    """Robust HOCBF (and FT-Robust): the true constraint at every vertex of the parameter box.

    ``true_system`` is the true model with its uncertain parameters; ``intervals`` maps each of them
    to ``(low, high)``.  Row ``v``: ``a_true(x; θ_v) − ‖b_true(x; θ_v)‖ Δu_F^max·[FT on] +
    b_true(x; θ_v) u ≥ 0``.
    """

    method = "ch6-robust"

    def __init__(
        self,
        system: ControlAffineSystem,
        h: Any,
        alphas: Any = (1.0, 1.0),
        *,
        true_system: ControlAffineSystem | None = None,
        intervals: Mapping[str, tuple[float, float]] | None = None,
        **kw: Any,
    ) -> None:
        if not isinstance(true_system, ControlAffineSystem):
            raise TypeError("Robust needs true_system= (the true model with its uncertain parameters)")
        if not intervals:
            raise ValueError("Robust needs intervals={parameter: (low, high)}")
        for key, (lo, hi) in intervals.items():
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"interval of {key!r} must be finite with low <= high, got {(lo, hi)}")
        self.true_system = true_system
        self.intervals = {k: (float(lo), float(hi)) for k, (lo, hi) in intervals.items()}
        self.vertices = [
            dict(zip(self.intervals, combo, strict=True))
            for combo in itertools.product(*self.intervals.values())
        ]
        super().__init__(system, h, alphas, **kw)
        self.true_terms = compile_true_terms(true_system, [self.barrier], name="ch6_true_terms")
        unknown = [k for k in self.intervals if k not in self.true_terms.param_names]
        if unknown:
            raise ValueError(
                f"unknown uncertain parameter(s) {unknown}; known: {self.true_terms.param_names}"
            )
        base = dict(zip(self.true_terms.param_names, self.true_terms.z[self.true_terms.n_x :], strict=True))
        self._pvecs = [self.true_terms.params.vector({**base, **v}) for v in self.vertices]

    def _blocks(self) -> list[LinearConstraint | ConeConstraint]:
        return [LinearConstraint(f"vertex{i}") for i in range(len(self.vertices))]

    def _write(self, t: float, x: np.ndarray, a: float, b: np.ndarray) -> dict[str, float]:
        TT = self.true_terms
        n = TT.n_x
        ft = self.fault_active(t)
        worst = math.inf
        TT.z[:n] = x
        for i, pv in enumerate(self._pvecs):
            TT.z[n:] = pv
            TT.trigger()
            a_v = float(TT["safe.a_true"])
            b_v = np.array(TT["safe.b_true"], dtype=float).reshape(-1)
            if ft:
                a_v -= float(np.linalg.norm(b_v)) * self.du_max
            self._set_row(f"vertex{i}", a_v, b_v)
            worst = min(worst, a_v)
        return {"robust_a_min": worst}


# ------------------------------------------------------------------------------- registry
_COMMON = {"alphas": (1.0, 1.0)}


@register("ch6-nominal", "ch6", "Nominal HOCBF-QP (6.3), no learning", defaults=dict(_COMMON))
def make_nominal(system: ControlAffineSystem, h: Any, **kw: Any) -> Nominal:
    """Nominal HOCBF-QP (6.3)."""
    return Nominal(system, h, **kw)


@register(
    "egpbarrier-socp",
    "ch6",
    "EGPBarrier-SOCP (6.19), compound-kernel GP, thesis bound",
    defaults={**_COMMON, "bound": "thesis", "psi_f": 1.5, "psi_g": 0.1},
)
@register(
    "egpbarrier",
    "ch6",
    "EGPBarrier-SOCP (6.19), compound-kernel GP, thesis bound",
    defaults={**_COMMON, "bound": "thesis", "psi_f": 1.5, "psi_g": 0.1},
)
def make_egpbarrier(system: ControlAffineSystem, h: Any, **kw: Any) -> EGPBarrier:
    """EGPBarrier-SOCP (6.19); pass ``gp=`` a fitted :class:`~gpsafe.learning.CompoundGP`."""
    ctrl = EGPBarrier(system, h, **kw)
    ctrl.method = "egpbarrier" if ctrl.bound == "thesis" else "egpbarrier-joint"
    return ctrl


@register(
    "egpbarrier-joint",
    "ch6",
    "EGPBarrier-SOCP (6.19) with the exact joint-covariance cone psi ||Sigma^1/2 [1; u]||",
    defaults={**_COMMON, "bound": "joint", "psi_f": 1.5, "psi_g": 0.1},
)
def make_egpbarrier_joint(system: ControlAffineSystem, h: Any, **kw: Any) -> EGPBarrier:
    """EGPBarrier with the joint bound (one cone)."""
    ctrl = EGPBarrier(system, h, **{"bound": "joint", **kw})
    ctrl.method = "egpbarrier-joint"
    return ctrl


_FT = {"du_max": 1.0, "fault_time": None, "fault_form": "bound"}


@register(
    "ft-egpbarrier-socp",
    "ch6",
    "FT-EGPBarrier-SOCP (6.30), c(x) with |mu_g|, thesis bound",
    defaults={**_COMMON, "bound": "thesis", "psi_f": 1.5, "psi_g": 0.1, **_FT},
)
@register(
    "ft-egpbarrier",
    "ch6",
    "FT-EGPBarrier-SOCP (6.30), c(x) with |mu_g|, thesis bound",
    defaults={**_COMMON, "bound": "thesis", "psi_f": 1.5, "psi_g": 0.1, **_FT},
)
def make_ft_egpbarrier(system: ControlAffineSystem, h: Any, **kw: Any) -> EGPBarrier:
    """FT-EGPBarrier-SOCP (6.30); ``du_max`` = ``Δu_F^max``, ``fault_time`` = detection time."""
    ctrl = EGPBarrier(system, h, **kw)
    ctrl.method = "ft-egpbarrier" if ctrl.bound == "thesis" else "ft-egpbarrier-joint"
    return ctrl


@register(
    "ft-egpbarrier-joint",
    "ch6",
    "FT-EGPBarrier-SOCP (6.30) with the joint-covariance cone",
    defaults={**_COMMON, "bound": "joint", "psi_f": 1.5, "psi_g": 0.1, **_FT},
)
def make_ft_egpbarrier_joint(system: ControlAffineSystem, h: Any, **kw: Any) -> EGPBarrier:
    """FT-EGPBarrier with the joint bound."""
    ctrl = EGPBarrier(system, h, **{"bound": "joint", **kw})
    ctrl.method = "ft-egpbarrier-joint"
    return ctrl


@register(
    "gp-sk",
    "ch6",
    "GP-SK: one SE kernel GP of the residual on x (ref. [23])",
    defaults={**_COMMON, "psi": 1.5},
)
def make_gp_sk(system: ControlAffineSystem, h: Any, **kw: Any) -> GPSingleKernel:
    """GP-SK; pass ``gp=`` a fitted :class:`~gpsafe.learning.GaussianProcess` on ``x``."""
    return GPSingleKernel(system, h, **kw)


def _adp(system: ControlAffineSystem, h: Any, psi: float, method: str, **kw: Any) -> EGPBarrier:
    ctrl = EGPBarrier(system, h, bound="joint", psi=psi, **kw)
    ctrl.method = method
    return ctrl


@register(
    "gp-adp-l",
    "ch6",
    "GP-ADP(L): affine-dot-product GP (ref. [38]), low psi",
    defaults={**_COMMON, "psi": 0.1},
)
def make_gp_adp_l(system: ControlAffineSystem, h: Any, psi: float = 0.1, **kw: Any) -> EGPBarrier:
    """GP-ADP(L); pass ``gp=`` a fitted :class:`~gpsafe.learning.AffineDotProductGP`."""
    return _adp(system, h, psi, "gp-adp-l", **kw)


@register(
    "gp-adp-h",
    "ch6",
    "GP-ADP(H): affine-dot-product GP (ref. [38]), high psi",
    defaults={**_COMMON, "psi": 0.6},
)
def make_gp_adp_h(system: ControlAffineSystem, h: Any, psi: float = 0.6, **kw: Any) -> EGPBarrier:
    """GP-ADP(H); pass ``gp=`` a fitted :class:`~gpsafe.learning.AffineDotProductGP`."""
    return _adp(system, h, psi, "gp-adp-h", **kw)


@register(
    "ch6-robust",
    "ch6",
    "Robust HOCBF: worst case over the uncertainty box (ref. [139])",
    defaults=dict(_COMMON),
)
def make_robust(system: ControlAffineSystem, h: Any, **kw: Any) -> Robust:
    """Robust HOCBF; pass ``true_system=`` and ``intervals=``."""
    return Robust(system, h, **{**kw, "du_max": 0.0})


@register(
    "ch6-ft-robust",
    "ch6",
    "FT-Robust HOCBF: worst case over the uncertainty box and the bias bound",
    defaults={**_COMMON, "du_max": 1.0, "fault_time": None},
)
def make_ft_robust(system: ControlAffineSystem, h: Any, **kw: Any) -> Robust:
    """FT-Robust HOCBF; pass ``true_system=``, ``intervals=``, ``du_max=``, ``fault_time=``."""
    ctrl = Robust(system, h, **kw)
    ctrl.method = "ch6-ft-robust"
    return ctrl
