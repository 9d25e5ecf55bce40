"""Constraint blocks: one class per concept of the thesis, each written once as CasADi expressions.

A method is a list of blocks (see :mod:`gpsafe.control.methods.assembly`).  A *constraint* block adds rows
or cones to the safety program and writes their data from a
:class:`~gpsafe.control.composition.context.StepContext`; a *modifier* changes the data of another block's
constraints (``on=``).  All data are in the filter's convention ``a + bᵀu (+ δ) ≥ 0`` and
``‖M u + c‖ ≤ a + bᵀu`` in the plant's input units: the controller applies the input scaling.

==========================  ========================================================  ==============
block                       constraint                                                 thesis
==========================  ========================================================  ==============
:class:`HOCBFRow`           ``a(x) + b(x) u ≥ 0`` (nominal HOCBF)                      (4.3), (6.3)
:class:`HOCBFFamilyRows`    one such row per member of a barrier family                (4.3), (6.3)
                            (data ``θ_i``: run-time values of the controller)
:class:`CLFRow`             ``−(L_fV + L_gV u + ξ(V)) + δ ≥ 0`` (slack ``δ``)          (4.4), (4.14b)
:class:`GPResidual`         + ``sign·μ − ψσ`` of any GP with ``predict`` (modifier)    (4.14), GP-SK
:class:`CompoundGPCone`     compound-GP cone, thesis or joint bound                    (6.19)
:class:`CompoundGPRows`     compound-GP CLF rows ``±ψ_g σ_g u`` (one input)            (6.13) GP-CLF
:class:`BiasMargin`         − ``‖b‖Δu_F^max`` (+ the GP part of ``c(x)``) once a
                            fault is detected (modifier)                               (4.19), (6.30)
:class:`RobustVertices`     the true constraint at every vertex of a parameter box     Robust [139]
==========================  ========================================================  ==============

Adding a concept = one subclass with :meth:`~gpsafe.control.Block.constraints` and
:meth:`~gpsafe.control.Block.write` (see
``docs/extending.md``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from gpsafe.barriers import CLF, HOCBF, HOCBFFamily, compile_true_terms
from gpsafe.control.composition.context import StepContext, learner_of, nonneg_sqrt
from gpsafe.control.program.filter import ConeConstraint, LinearConstraint, Slack

__all__ = [
    "BiasMargin",
    "Block",
    "CLFRow",
    "CompoundGPCone",
    "CompoundGPRows",
    "GPResidual",
    "HOCBFFamilyRows",
    "HOCBFRow",
    "Modifier",
    "RobustVertices",
]


def _nonneg(value: float, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return float(value)


class Block:
    """A constraint block: program structure (:meth:`constraints`) and per-step data (:meth:`write`).

    ``write(ctx)`` returns, for each of its constraints, a dict with ``a``, ``b`` (rows) or ``a``,
    ``b``, ``M``, ``c`` (cones) as SX, plus any extra entries modifiers may read (``b_nominal``,
    ``residual_sign``, ``mu_g``, ``sigma_g``) and ``diag`` (named SX diagnostics)."""

    name: str = "block"

    def barriers(self) -> list[HOCBF | CLF]:
        """The barriers/CLFs whose terms this block reads."""
        return []

    def gps(self) -> list[Any]:
        """The learners whose posteriors this block reads."""
        return []

    def families(self) -> list[HOCBFFamily]:
        """The barrier families whose data (run-time values of the controller) this block reads."""
        return []

    def constraints(self) -> list[LinearConstraint | ConeConstraint]:
        """The rows and cones this block adds to the program (their names key :meth:`write`'s dict);
        none for a modifier."""
        return []

    def slacks(self) -> list[Slack]:
        """The slack variables this block adds to the program (relaxed rows, CLF decrease)."""
        return []

    def write(self, ctx: StepContext) -> dict[str, dict[str, Any]]:
        """The data of each of :meth:`constraints` at one step, as SX of the step's context
        ``ctx`` (its state, terms and learners): the hook every constraint block defines."""
        raise NotImplementedError  # the hook every constraint block defines (see the class doc)

    def describe(self) -> dict[str, Any]:
        """What the block is, for the trajectory metadata (:meth:`SafeController.describe`): its class
        and name (a block with options adds them)."""
        return {"block": type(self).__name__, "name": self.name}


class Modifier(Block):
    """Changes the data of the constraints of block :attr:`on` (applied after every constraint block)."""

    #: the name of the block whose constraints this modifier changes
    on: str = ""

    def modify(self, ctx: StepContext, name: str, data: dict[str, Any]) -> dict[str, Any]:
        """The data of constraint ``name`` of block :attr:`on` after this modifier: ``data`` is what
        :meth:`Block.write` (and earlier modifiers) produced; the hook every modifier defines."""
        raise NotImplementedError  # the hook every modifier defines (see the class doc)


def _barrier_row(ctx: StepContext, barrier: HOCBF) -> dict[str, Any]:
    a = ctx.term(f"{barrier.name}.a")
    b = ctx.term(f"{barrier.name}.b")
    return {"a": a, "b": b, "b_nominal": b, "residual_sign": 1.0}


class HOCBFRow(Block):
    """The nominal HOCBF row ``a(x) + b(x) u ≥ 0`` with ``a = L_f β_{r−1} + α_r(β_{r−1})`` and
    ``b = L_g L_f^{r−1} h`` ((4.3), (6.3))."""

    def __init__(self, barrier: HOCBF, name: str | None = None) -> None:
        if not isinstance(barrier, HOCBF):
            raise TypeError(f"barrier must be an HOCBF, got {type(barrier).__name__}")
        self.barrier = barrier
        self.name = name or barrier.name

    def barriers(self) -> list[HOCBF | CLF]:
        return [self.barrier]

    def constraints(self) -> list[LinearConstraint | ConeConstraint]:
        return [LinearConstraint(self.name)]

    def write(self, ctx: StepContext) -> dict[str, dict[str, Any]]:
        return {self.name: _barrier_row(ctx, self.barrier)}


class HOCBFFamilyRows(Block):
    """One nominal HOCBF row ``a(x, θ_i) + b(x, θ_i) u ≥ 0`` per member ``i`` of a
    :class:`~gpsafe.barriers.HOCBFFamily`: the family's one term function mapped over its data
    columns, which the controller reads from its run-time values (``set_run_values(<name>=data)``),
    so new data need no rebuild.  Constraint ``i`` is named ``"<name>[i]"``."""

    def __init__(self, family: HOCBFFamily, name: str | None = None) -> None:
        if not isinstance(family, HOCBFFamily):
            raise TypeError(f"family must be an HOCBFFamily, got {type(family).__name__}")
        self.family = family
        self.name = name or family.name

    def families(self) -> list[HOCBFFamily]:
        return [self.family]

    def constraints(self) -> list[LinearConstraint | ConeConstraint]:
        return [LinearConstraint(f"{self.name}[{i}]") for i in range(self.family.k)]

    def write(self, ctx: StepContext) -> dict[str, dict[str, Any]]:
        _, _, a, b, _ = ctx.family_terms(self.family)
        out = {}
        for i in range(self.family.k):
            bi = b[:, i]
            out[f"{self.name}[{i}]"] = {"a": a[i], "b": bi, "b_nominal": bi, "residual_sign": 1.0}
        return out

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "family": self.family.name, "k": self.family.k, "r": self.family.r}


class CLFRow(Block):
    """The CLF row with its slack, ``L_fV + L_gV u + ξ(V) ≤ δ`` written ``−(L_fV + ξ) − L_gV u + δ ≥ 0``
    ((4.4), (4.14b)); ``weight`` is the slack's cost weight (tracking cost only)."""

    def __init__(self, clf: CLF, name: str = "clf", slack: str = "delta", weight: float = 1.0) -> None:
        if not isinstance(clf, CLF):
            raise TypeError(f"clf must be a CLF, got {type(clf).__name__}")
        if not (math.isfinite(weight) and weight > 0):
            raise ValueError(f"weight must be positive and finite, got {weight!r}")
        self.clf, self.name, self.slack, self.weight = clf, name, slack, float(weight)

    def barriers(self) -> list[HOCBF | CLF]:
        return [self.clf]

    def constraints(self) -> list[LinearConstraint | ConeConstraint]:
        return [LinearConstraint(self.name, slack=self.slack)]

    def slacks(self) -> list[Slack]:
        return [Slack(self.slack, self.weight)]

    def write(self, ctx: StepContext) -> dict[str, dict[str, Any]]:
        c = self.clf.name
        LgV = ctx.term(f"{c}.LgV")
        a = -(ctx.term(f"{c}.LfV") + ctx.term(f"{c}.xi"))
        return {
            self.name: {
                "a": a,
                "b": -LgV,
                "b_nominal": -LgV,
                "residual_sign": -1.0,
                "diag": {"V": ctx.term(f"{c}.V")},
            }
        }


class GPResidual(Modifier):
    """Adds the learned residual of any regressor with ``predict`` to block ``on``'s rows: the true
    row is ``a + sign·Δ(x) + b u`` with ``Δ ~ N(μ, σ²)``, bounded by ``a + sign·μ − ψσ`` ((4.10),
    (4.14c); GP-SK's ``a + μ − ψσ``).  ``sign`` is +1 on barrier rows, −1 on CLF rows."""

    def __init__(self, gp: Any, psi: float, on: str) -> None:
        self.gp = gp
        learner_of(gp)  # fitted, and a regressor
        self.psi = _nonneg(psi, "psi")
        self.on = on
        self.name = f"{on}.gp"

    def gps(self) -> list[Any]:
        return [self.gp]

    def modify(self, ctx: StepContext, name: str, data: dict[str, Any]) -> dict[str, Any]:
        mean, cov = ctx.posterior(self.gp)
        mu, sd = mean[0], nonneg_sqrt(cov[0, 0])
        out = dict(data)
        out["a"] = data["a"] + data["residual_sign"] * mu - self.psi * sd
        out["diag"] = {**data.get("diag", {}), f"{name}.gp_mean": mu, f"{name}.gp_std": sd}
        return out


class CompoundGPCone(Block):
    """The compound-GP (or affine-dot-product GP) cone of the barrier residual ``Δβ_f + Δβ_g u`` (6.19).

    ``bound="thesis"``: ``ψ_g ‖diag(σ_g) u‖ ≤ a + μ_f − ψ_f σ_f + (b + μ_g) u`` from the per-part
    posterior; ``bound="joint"``: ``ψ ‖Σ^{1/2} [1; u]‖ ≤ a + b u + μᵀ[1; u]`` from the joint
    posterior (``ψ`` default ``max(ψ_f, ψ_g)``; GP-ADP uses this with one ``ψ``). The multipliers
    have no default: they are the user's confidence choice (the thesis's are its presets)."""

    def __init__(
        self,
        barrier: HOCBF,
        gp: Any,
        bound: str = "thesis",
        psi_f: float | None = None,
        psi_g: float | None = None,
        psi: float | None = None,
        name: str = "egp",
    ) -> None:
        if bound not in ("thesis", "joint"):
            raise ValueError(f"bound must be 'thesis' or 'joint', got {bound!r}")
        if (psi_f is None or psi_g is None) and (bound == "thesis" or psi is None):
            need = "psi_f= and psi_g=" if bound == "thesis" else "psi= (or psi_f= and psi_g=)"
            raise TypeError(f"the compound-GP cone with bound={bound!r} needs {need}")
        if not isinstance(barrier, HOCBF):
            raise TypeError(f"barrier must be an HOCBF, got {type(barrier).__name__}")
        lr = learner_of(gp)
        m = barrier.system.m
        if not lr.native or lr.parts != m + 1:
            raise ValueError(
                f"the cone needs a compound GP of the C++ core with {m + 1} parts (f and one per input: the system has {m} inputs), "
                f"got {type(gp).__name__} with {lr.parts}"
            )
        self.barrier, self.gp, self.bound, self.name = barrier, gp, bound, name
        self.psi_f = None if psi_f is None else _nonneg(psi_f, "psi_f")
        self.psi_g = None if psi_g is None else _nonneg(psi_g, "psi_g")
        self.psi = float(max(psi_f, psi_g)) if psi is None else _nonneg(psi, "psi")  # type: ignore[type-var]
        self.m = m

    def barriers(self) -> list[HOCBF | CLF]:
        return [self.barrier]

    def gps(self) -> list[Any]:
        return [self.gp]

    def constraints(self) -> list[LinearConstraint | ConeConstraint]:
        return [ConeConstraint(self.name, rows=self.m if self.bound == "thesis" else self.m + 1)]

    def write(self, ctx: StepContext) -> dict[str, dict[str, Any]]:
        row = _barrier_row(ctx, self.barrier)
        a, b = row["a"], row["b"]
        mean, cov = ctx.posterior(self.gp)
        m = self.m
        mu_f, mu_g = mean[0], mean[1:]
        sd = ca.vertcat(*[nonneg_sqrt(cov[i, i]) for i in range(m + 1)])
        sd_f, sd_g = sd[0], sd[1:]
        if self.bound == "thesis":
            data = {
                "a": a + mu_f - self.psi_f * sd_f,
                "b": b + mu_g,
                "M": self.psi_g * (ca.diag(sd_g) if m > 1 else ca.reshape(sd_g, 1, 1)),
                "c": ca.SX.zeros(m),
            }
            psi_g_hat = self.psi_g
        else:
            R = _chol_upper(0.5 * (cov + cov.T))
            data = {"a": a + mu_f, "b": b + mu_g, "M": self.psi * R[:, 1:], "c": self.psi * R[:, 0]}
            psi_g_hat = self.psi
        n = self.name
        diag = {f"{n}.mu_f": mu_f, f"{n}.sigma_f": sd_f, f"{n}.mu_g": mu_g, f"{n}.sigma_g": sd_g}
        return {
            n: {
                **data,
                "b_nominal": b,
                "residual_sign": 1.0,
                "mu_g": mu_g,
                "sigma_g": sd_g,
                "psi_g_hat": psi_g_hat,
                "diag": diag,
            }
        }


def _chol_upper(S: Any) -> Any:
    """Upper Cholesky factor ``R`` (``RᵀR = S``) in generic arithmetic; a non-positive pivot gives a
    zero row (a semidefinite ``S``), never NaN.  The cone ``‖R [1; u]‖ = ‖Σ^{1/2} [1; u]‖``."""
    n = S.shape[0]
    R = [[ca.SX(0.0)] * n for _ in range(n)]
    for j in range(n):
        d = S[j, j] - sum((R[k][j] ** 2 for k in range(j)), ca.SX(0.0))
        r = nonneg_sqrt(d)
        R[j][j] = r
        inv = ca.if_else(r > 0, 1.0 / ca.fmax(r, 1e-300), 0.0)
        for i in range(j + 1, n):
            R[j][i] = (S[j, i] - sum((R[k][j] * R[k][i] for k in range(j)), ca.SX(0.0))) * inv
    return ca.vertcat(*[ca.horzcat(*row) for row in R])


class CompoundGPRows(Block):
    """GP-CLF rows of Chapter 6 (one input): the compound GP of the CLF residual ``ΔV_f + ΔV_g u``,
    per-part bound ``L_fV + (L_gV + μ_g) u + μ_f + ψ_f σ_f + ψ_g |σ_g u| + ξ(V) ≤ δ`` as the two
    rows ``± ψ_g σ_g u`` sharing the slack (exactly the cone for ``m = 1``)."""

    def __init__(
        self,
        clf: CLF,
        gp: Any,
        psi_f: float,
        psi_g: float,
        name: str = "clf",
        slack: str = "delta",
        weight: float = 1.0,
    ) -> None:
        if not isinstance(clf, CLF):
            raise TypeError(f"clf must be a CLF, got {type(clf).__name__}")
        lr = learner_of(gp)
        if clf.system.m != 1 or lr.parts != 2:
            raise ValueError("the GP-CLF rows are implemented for one input (a compound GP with 2 parts)")
        if not (math.isfinite(weight) and weight > 0):
            raise ValueError(f"weight must be positive and finite, got {weight!r}")
        self.clf, self.gp, self.name, self.slack, self.weight = clf, gp, name, slack, float(weight)
        self.psi_f, self.psi_g = _nonneg(psi_f, "psi_f"), _nonneg(psi_g, "psi_g")

    def barriers(self) -> list[HOCBF | CLF]:
        return [self.clf]

    def gps(self) -> list[Any]:
        return [self.gp]

    def constraints(self) -> list[LinearConstraint | ConeConstraint]:
        return [LinearConstraint(f"{self.name}_{s}", slack=self.slack) for s in ("plus", "minus")]

    def slacks(self) -> list[Slack]:
        return [Slack(self.slack, self.weight)]

    def write(self, ctx: StepContext) -> dict[str, dict[str, Any]]:
        c = self.clf.name
        mean, cov = ctx.posterior(self.gp)
        sd_f, sd_g = nonneg_sqrt(cov[0, 0]), nonneg_sqrt(cov[1, 1])
        LgV = ctx.term(f"{c}.LgV") + mean[1]
        a = -(ctx.term(f"{c}.LfV") + mean[0] + self.psi_f * sd_f + ctx.term(f"{c}.xi"))
        spread = self.psi_g * sd_g
        out = {}
        for sign, s in ((1.0, "plus"), (-1.0, "minus")):
            out[f"{self.name}_{s}"] = {"a": a, "b": -(LgV + sign * spread), "residual_sign": -1.0}
        out[f"{self.name}_plus"]["diag"] = {
            "V": ctx.term(f"{c}.V"),
            f"{self.name}.mu_f": mean[0],
            f"{self.name}.sigma_f": sd_f,
            f"{self.name}.mu_g": mean[1],
            f"{self.name}.sigma_g": sd_g,
        }
        return out


class BiasMargin(Modifier):
    """Fault-tolerance margin of an additive actuator bias ``‖Δu_F‖ ≤ Δu_F^max`` on block ``on``,
    subtracted from its rows from the fault detection time on (exactly zero before):
    ``c(x) = ‖b‖ Δu_F^max`` ((4.17), (4.19), the FT-Robust vertices) and, when the row carries a
    compound-GP input part, ``+ ‖|μ_g| + ψ̂_g σ_g‖ Δu_F^max`` ((6.30); ``form="thesis"`` is the
    printed ``‖μ_g + ψ̂_g σ_g‖``, which is not a bound — kept for comparison)."""

    def __init__(
        self, du_max: float, on: str, psi_g_hat: float | Sequence[float] | None = None, form: str = "bound"
    ) -> None:
        if form not in ("bound", "thesis"):
            raise ValueError(f"form must be 'bound' or 'thesis', got {form!r}")
        self.du_max = _nonneg(du_max, "du_max")
        self.on, self.form, self.name = on, form, f"{on}.fault"
        if psi_g_hat is not None:
            arr = np.atleast_1d(np.asarray(psi_g_hat, dtype=float))
            if not (np.isfinite(arr).all() and (arr >= 0).all()):
                raise ValueError(f"psi_g_hat must be finite and >= 0, got {psi_g_hat!r}")
        self.psi_g_hat = psi_g_hat

    def modify(self, ctx: StepContext, name: str, data: dict[str, Any]) -> dict[str, Any]:
        b = data.get("b_nominal", data["b"])
        c = ca.norm_2(b) * self.du_max
        if "mu_g" in data:
            mu, sd = data["mu_g"], data["sigma_g"]
            hat = data.get("psi_g_hat", 0.0) if self.psi_g_hat is None else self.psi_g_hat
            spread = ca.DM(np.broadcast_to(np.asarray(hat, dtype=float), (mu.numel(),)).copy()) * sd
            inner = (ca.fabs(mu) if self.form == "bound" else mu) + spread
            c = c + ca.norm_2(inner) * self.du_max
        c = ca.if_else(ctx.fault_active > 0, c, 0.0)
        out = dict(data)
        out["a"] = data["a"] - c
        out["diag"] = {**data.get("diag", {}), f"{name}.fault_margin": c}
        return out


class RobustVertices(Block):
    """Robust HOCBF: the *true* constraint ``a_true(x; θ_v) + b_true(x; θ_v) u ≥ 0`` at every vertex
    ``θ_v`` of the box ``intervals`` of the true model's uncertain parameters (exact when the
    constraint is monotone in each parameter, as for the ACC (6.32) and the robot (6.34))."""

    def __init__(
        self,
        barrier: HOCBF,
        true_system: Any,
        intervals: Mapping[str, tuple[float, float]],
        name: str = "vertex",
    ) -> None:
        from gpsafe.systems.control_affine import ControlAffineSystem

        if not isinstance(true_system, ControlAffineSystem):
            raise TypeError(
                "RobustVertices needs true_system= (the true model with its uncertain parameters)"
            )
        if not intervals:
            raise ValueError("RobustVertices needs intervals={parameter: (low, high)}")
        for key, (lo, hi) in intervals.items():
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"interval of {key!r} must be finite with low <= high, got {(lo, hi)}")
        self.barrier, self.true_system, self.name = barrier, true_system, name
        self.intervals = {k: (float(lo), float(hi)) for k, (lo, hi) in intervals.items()}
        self.vertices = [
            dict(zip(self.intervals, combo, strict=True))
            for combo in itertools.product(*self.intervals.values())
        ]
        self.true_terms = compile_true_terms(true_system, [barrier], name=f"{name}_true_terms")
        unknown = [k for k in self.intervals if k not in self.true_terms.param_names]
        if unknown:
            raise ValueError(
                f"unknown uncertain parameter(s) {unknown}; known: {self.true_terms.param_names}"
            )
        TT = self.true_terms
        base = dict(zip(TT.param_names, TT.z[TT.n_x :], strict=True))
        self._pvecs = [TT.params.vector({**base, **v}) for v in self.vertices]

    def barriers(self) -> list[HOCBF | CLF]:
        return [self.barrier]

    def constraints(self) -> list[LinearConstraint | ConeConstraint]:
        return [LinearConstraint(f"{self.name}{i}") for i in range(len(self.vertices))]

    def write(self, ctx: StepContext) -> dict[str, dict[str, Any]]:
        bn = self.barrier.name
        out = {}
        for i, pv in enumerate(self._pvecs):
            res = self.true_terms.function.call({"z": ca.vertcat(ctx.x, ca.DM(pv))})
            b = ca.vec(res[f"{bn}.b_true"])
            out[f"{self.name}{i}"] = {"a": res[f"{bn}.a_true"], "b": b, "b_nominal": b, "residual_sign": 1.0}
        return out
