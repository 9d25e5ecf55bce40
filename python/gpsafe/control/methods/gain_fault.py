"""Chapter 5: safety under actuator gain faults ``u_F = Θ u`` — the online gain estimator and its filters.

* :class:`GainFaultEstimator` — the estimator (5.15)–(5.16) as discrete controller state, with the
  projection of ``Θ̂`` onto the known bounds and the error bound of Lemma 5.4.1;
* :class:`GainEstimateCone` — the cone of (5.21b)/(5.24b), ``a + b Θ̂ u ≥ ‖b‖ v_max ‖u‖`` (optionally
  intersected with the bounds of ``θ``), carrying the estimator;
* :class:`GainVertices` — the robust rows ``a + b Θ_v u ≥ 0`` at every vertex of the gain box;
* the Chapter 5 recipes: AFT-GP-CBF/HOCBF-SOCP and its H/L variants, FT-CBF/HOCBF (ref. [134]),
  Robust GP-CBF/HOCBF and the CBF / GP-CBF names of the nominal and learned baselines.

**Discretisation of the estimator.**  The controller state changes once per control step.  At the
step at ``t_k`` (state ``x_k``) the estimator ODE is integrated over ``[t_{k−1}, t_k]`` with
``substeps`` classical RK4 steps, the previous command ``u_{k−1}`` held (zero-order hold, as the
plant saw it), and the measured state interpolated linearly between the samples ``x_{k−1}`` and
``x_k`` (and so the learned drift ``μ``, stored with the state); after each substep ``Θ̂`` is
clipped to the bounds, and inside a substep its rate is projected (a component at a bound does not
move outward).  The filter at ``t_k`` then uses ``Θ̂(t_k)``.

**Before the detection time** the actuator is healthy (``Θ = I``) and nothing changes: the rows use
the nominal gain, the cone is zero, and the estimator sits at its initial condition
(``x̂ = x``, ``ω = 0``, ``Θ̂ = Θ̂(0)``, ``ϑ = e = 0``, ``Q = 0``), so Lemma 5.4.1 starts at the
detection time, as it must (``v_max`` needs ``Θ̃`` at ``t_F``).  The first interval integrated is the
first whose start is at or after the detection time.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from gpsafe.barriers import CLF, HOCBF
from gpsafe.control.composition.blocks import Block, GPResidual, _barrier_row
from gpsafe.control.composition.context import StepContext, learner_of, nonneg_sqrt
from gpsafe.control.composition.controller import SafeController
from gpsafe.control.methods.assembly import _UNSET, _fault_time, compose, recipe
from gpsafe.control.methods.barrier import make_hocbf
from gpsafe.control.methods.gp_residual import make_gp_hocbf
from gpsafe.control.program.filter import ConeConstraint, LinearConstraint

__all__ = ["GainEstimateCone", "GainFaultEstimator", "GainVertices", "lambda_min_lower"]


def _positive(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return float(value)


def _per_input(value: Any, m: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.full(m, float(arr[0]))
    if arr.size != m:
        raise ValueError(f"{name} needs 1 or {m} values (one per input), got {arr.size}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr


def gain_bounds(bounds: Any, m: int) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` per input from ``(low, high)`` scalars or per-input sequences; ``0 < low ≤ high``."""
    try:
        lo, hi = bounds
    except (TypeError, ValueError) as exc:
        raise ValueError(f"theta_bounds must be (low, high), got {bounds!r}") from exc
    lo, hi = _per_input(lo, m, "theta_bounds low"), _per_input(hi, m, "theta_bounds high")
    if not ((lo > 0).all() and (lo <= hi).all()):
        raise ValueError(f"theta_bounds need 0 < low <= high per input, got {bounds!r}")
    return lo, hi


def lambda_min_lower(Q: Any) -> Any:
    """``λ_min(Q)`` of a symmetric positive semidefinite ``Q`` in generic arithmetic: exact for
    ``m ≤ 2`` (closed form), the lower bound ``det Q / (tr Q)^{m−1}`` for ``m > 2`` (valid since
    ``det Q ≤ λ_min λ_max^{m−1}``; a smaller ``λ`` only makes ``φ`` larger, i.e. the bound safer)."""
    m = Q.shape[0]
    if m == 1:
        return ca.fmax(Q[0, 0], 0.0)
    if m == 2:
        a, b, d = Q[0, 0], 0.5 * (Q[0, 1] + Q[1, 0]), Q[1, 1]
        return ca.fmax(0.5 * (a + d) - nonneg_sqrt(0.25 * (a - d) ** 2 + b * b), 0.0)
    tr = ca.trace(Q)
    return ca.if_else(tr > 0, ca.fmax(ca.det(Q), 0.0) / ca.fmax(tr, 1e-300) ** (m - 1), 0.0)


class GainFaultEstimator:
    """The online estimator (5.15)–(5.16) of the actuator effectiveness ``Θ = diag(θ)`` as controller
    state, with Lemma 5.4.1's bound (see the module doc for the discretisation and the detection time)::

        x̂' = f(x) [+ μ(x)] + g(x) Û Θ̂ + κ e + ω Θ̂',   ω' = g(x) Û − κ ω,   e = x − x̂,
        Θ̂' = Proj(η ωᵀ (e − ϑ)),   ϑ' = −κ ϑ,   Q' = ωᵀω,
        φ = 1 / (1 + η λ_min(Q)),   v_max = sqrt(φ) · ‖max(Θ̂(0) − θ_low, θ_high − Θ̂(0))‖.

    (The thesis writes ``Θ̃'`` on the left of (5.16); the update is on ``Θ̂`` — with ``Θ̃ = Θ − Θ̂``
    it gives ``Θ̃' = −η ωᵀω Θ̃`` when the drift is known exactly.)  ``Q`` is ``m × m`` (the thesis
    says ``n × n``; ``ωᵀω`` is ``m × m``).  ``v_max`` bounds ``‖Θ̃(t)‖`` (hence every ``|θ̃_i|``)
    when the drift error is zero; with a drift error the estimate is biased (SPEC, Chapter 5 notes).

    ``drift``: ``{state index: fitted GP}`` of the learned drift ``μ`` (the option "estimator on
    ``f + μ(x)``"); ``None``: the printed estimator on the nominal ``f``.  ``theta0`` is the initial
    estimate ``Θ̂(0)``; it lives in the controller state (so variants H and L share one policy).
    """

    def __init__(
        self,
        system: Any,
        theta_bounds: Any,
        eta: float,
        kappa: float,
        theta0: Any = None,
        substeps: int = 4,
        drift: Mapping[int, Any] | None = None,
        name: str = "est",
    ) -> None:
        from gpsafe.systems.control_affine import ControlAffineSystem

        if not isinstance(system, ControlAffineSystem):
            raise TypeError(f"system must be a ControlAffineSystem, got {type(system).__name__}")
        self.system, self.name = system, name
        self.n, self.m = n, m = system.n, system.m
        self.lo, self.hi = gain_bounds(theta_bounds, m)
        self.eta, self.kappa = _positive(eta, "eta"), _positive(kappa, "kappa")
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        self.substeps = int(substeps)
        self.theta0 = self.hi.copy() if theta0 is None else _per_input(theta0, m, "theta0")
        if not ((self.theta0 >= self.lo) & (self.theta0 <= self.hi)).all():
            raise ValueError(f"theta0 = {self.theta0} must lie in the bounds [{self.lo}, {self.hi}]")
        self.drift = {}
        for i, gp in (drift or {}).items():
            if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < n:
                raise ValueError(f"drift keys are state indices in [0, {n}), got {i!r}")
            learner_of(gp)
            self.drift[int(i)] = gp
        p = system.params.vector()
        x = system.x
        self._f = ca.Function("f", [x], [ca.substitute(system.f, system.p, ca.DM(p))])
        self._g = ca.Function("g", [x], [ca.densify(ca.substitute(system.g, system.p, ca.DM(p)))])
        self._cache: weakref.WeakKeyDictionary[StepContext, dict[str, Any]] = weakref.WeakKeyDictionary()

    # -- layout ---------------------------------------------------------------------------------
    def _names(self, key: str, size: int) -> list[str]:
        return [f"{self.name}.{key}[{i}]" for i in range(size)]

    def _layout(self) -> list[tuple[str, int]]:
        n, m = self.n, self.m
        return [
            ("xhat", n),
            ("omega", n * m),
            ("theta", m),
            ("vartheta", n),
            ("Q", m * m),
            ("x_prev", n),
            ("u_prev", m),
            ("mu_prev", len(self.drift)),
            ("theta0", m),
        ]

    def state_vars(self) -> dict[str, float]:
        """Initial controller state (the reset branch rewrites it at the first step)."""
        out: dict[str, float] = {}
        for key, size in self._layout():
            init = self.theta0 if key in ("theta", "theta0") else np.zeros(size)
            out.update(zip(self._names(key, size), map(float, init), strict=True))
        out[f"{self.name}.t_prev"] = 0.0
        out[f"{self.name}.started"] = 0.0
        return out

    def gps(self) -> list[Any]:
        return list(self.drift.values())

    def _get(self, ctx: StepContext, key: str, size: int) -> ca.SX:
        return ca.vertcat(*[ctx.state(nm) for nm in self._names(key, size)]) if size else ca.SX(0, 1)

    # -- the ODE --------------------------------------------------------------------------------
    def _mu(self, ctx: StepContext) -> ca.SX:
        return (
            ca.vertcat(*[ctx.posterior(gp)[0][0] for gp in self.drift.values()])
            if self.drift
            else ca.SX(0, 1)
        )

    def _rhs(self, z: dict[str, Any], x: Any, u: Any, mu: Any) -> dict[str, Any]:
        n, m = self.n, self.m
        G = ca.mtimes(self._g(x), ca.diag(u)) if m > 1 else self._g(x) * u
        e = x - z["xhat"]
        rate = self.eta * ca.mtimes(z["omega"].T, e - z["vartheta"])
        th = z["theta"]
        lo, hi = ca.DM(self.lo), ca.DM(self.hi)
        rate = ca.if_else(
            ca.logic_or(ca.logic_and(th >= hi, rate > 0), ca.logic_and(th <= lo, rate < 0)), 0, rate
        )
        fx = self._f(x)
        if self.drift:
            rows: list[Any] = [ca.SX(0.0)] * n
            for k, i in enumerate(self.drift):
                rows[i] = mu[k]
            fx = fx + ca.vertcat(*rows)
        return {
            "xhat": fx + ca.mtimes(G, th) + self.kappa * e + ca.mtimes(z["omega"], rate),
            "omega": G - self.kappa * z["omega"],
            "theta": rate,
            "vartheta": -self.kappa * z["vartheta"],
            "Q": ca.mtimes(z["omega"].T, z["omega"]),
        }

    def _integrate(
        self, z: dict[str, Any], x0: Any, x1: Any, u: Any, mu0: Any, mu1: Any, dt: Any
    ) -> dict[str, Any]:
        N = self.substeps
        h = dt / N
        lo, hi = ca.DM(self.lo), ca.DM(self.hi)

        def at(s: Any) -> tuple[Any, Any]:  # the interpolated measurement at fraction s of the interval
            return x0 + s * (x1 - x0), (mu0 + s * (mu1 - mu0)) if self.drift else mu0

        def add(a: dict[str, Any], k: dict[str, Any], c: Any) -> dict[str, Any]:
            return {key: a[key] + c * k[key] for key in a}

        for j in range(N):
            s0 = j / N
            xa, ma = at(s0)
            xm, mm = at(s0 + 0.5 / N)
            xb, mb = at(s0 + 1.0 / N)
            k1 = self._rhs(z, xa, u, ma)
            k2 = self._rhs(add(z, k1, h / 2), xm, u, mm)
            k3 = self._rhs(add(z, k2, h / 2), xm, u, mm)
            k4 = self._rhs(add(z, k3, h), xb, u, mb)
            z = {key: z[key] + h / 6 * (k1[key] + 2 * k2[key] + 2 * k3[key] + k4[key]) for key in z}
            z["theta"] = ca.fmin(ca.fmax(z["theta"], lo), hi)
        return z

    # -- one step -------------------------------------------------------------------------------
    def advance(self, ctx: StepContext) -> dict[str, Any]:
        """The estimator at ``(t, x)`` (SX of the context; computed once per context): ``theta``
        (``Θ̂``, m), ``v_max``, ``phi``, ``lambda_min``, ``active`` and the state entries."""
        if ctx in self._cache:
            return self._cache[ctx]
        n, m = self.n, self.m
        z = {
            "xhat": self._get(ctx, "xhat", n),
            "omega": ca.reshape(self._get(ctx, "omega", n * m), n, m),
            "theta": self._get(ctx, "theta", m),
            "vartheta": self._get(ctx, "vartheta", n),
            "Q": ca.reshape(self._get(ctx, "Q", m * m), m, m),
        }
        x_prev, u_prev = self._get(ctx, "x_prev", n), self._get(ctx, "u_prev", m)
        mu_prev, theta0 = self._get(ctx, "mu_prev", len(self.drift)), self._get(ctx, "theta0", m)
        t_prev, started = ctx.state(f"{self.name}.t_prev"), ctx.state(f"{self.name}.started")
        detect = ctx.knob("fault_time") if "fault_time" in ctx.knob_names else ca.SX(math.inf)
        mu = self._mu(ctx)
        dt = ctx.t - t_prev
        run = ca.logic_and(ca.logic_and(started > 0, t_prev >= detect), dt > 0)
        stepped = self._integrate(z, x_prev, ctx.x, u_prev, mu_prev, mu, dt)
        reset = {
            "xhat": ctx.x,
            "omega": ca.SX.zeros(n, m),
            "theta": theta0,
            "vartheta": ca.SX.zeros(n),
            "Q": ca.SX.zeros(m, m),
        }
        new = {k: ca.if_else(run, stepped[k], reset[k]) for k in z}
        lam = lambda_min_lower(0.5 * (new["Q"] + new["Q"].T))
        phi = 1.0 / (1.0 + self.eta * lam)
        e0 = ca.norm_2(ca.fmax(theta0 - ca.DM(self.lo), ca.DM(self.hi) - theta0))
        out = {
            **new,
            "mu": mu,
            "theta0": theta0,
            "phi": phi,
            "lambda_min": lam,
            "v_max": ca.sqrt(phi) * e0,
            "active": ctx.fault_active,
        }
        self._cache[ctx] = out
        return out

    def next_state(self, ctx: StepContext, u: Any) -> dict[str, Any]:
        """The state after this step: the estimator at ``t_k``, and ``x_k``, ``u_k``, ``t_k``, ``μ(x_k)``."""
        est = self.advance(ctx)
        vals = {
            "xhat": est["xhat"],
            "omega": ca.vec(est["omega"]),
            "theta": est["theta"],
            "vartheta": est["vartheta"],
            "Q": ca.vec(est["Q"]),
            "x_prev": ctx.x,
            "u_prev": ca.vec(u),
            "mu_prev": est["mu"],
            "theta0": est["theta0"],
        }
        out: dict[str, Any] = {}
        for key, size in self._layout():
            out.update(zip(self._names(key, size), [vals[key][i] for i in range(size)], strict=True))
        out[f"{self.name}.t_prev"] = ctx.t
        out[f"{self.name}.started"] = ca.SX(1.0)
        return out

    def describe(self) -> dict[str, Any]:
        return {
            "theta_bounds": [self.lo.tolist(), self.hi.tolist()],
            "theta0": self.theta0.tolist(),
            "eta": self.eta,
            "kappa": self.kappa,
            "substeps": self.substeps,
            "drift": sorted(self.drift),
        }


class GainEstimateCone(Block):
    """The AFT cone of (5.21b)/(5.24b) on a barrier with the estimator's ``Θ̂`` and ``v_max``::

        a(x) + b(x) Θ̂ u ≥ ‖b(x)‖ v_max ‖u‖                       (bound="thesis")

    ``a = L_f β_{r−1} + α_r(β_{r−1})`` (which holds ``S(h)``), ``b = L_g L_f^{r−1} h``; a
    :class:`~gpsafe.control.composition.blocks.GPResidual` on this block adds ``m_h − ψσ_h``.
    ``bound="bounds"`` intersects the error set with the known bounds: ``θ̃_i ∈ [max(θ_low − θ̂_i,
    −v), min(θ_high − θ̂_i, v)] = c_i ± r_i`` gives ``a + b (Θ̂ + diag c) u ≥ ‖b ∘ r‖ ‖u‖`` (Cauchy–
    Schwarz on ``Σ r_i |b_i u_i|``; never looser than the thesis cone).  Before the detection time
    the row is the nominal ``a + b u ≥ 0`` (zero cone)."""

    def __init__(
        self, barrier: HOCBF, estimator: GainFaultEstimator, bound: str = "thesis", name: str = "aft"
    ) -> None:
        if not isinstance(barrier, HOCBF):
            raise TypeError(f"barrier must be an HOCBF, got {type(barrier).__name__}")
        if not isinstance(estimator, GainFaultEstimator):
            raise TypeError(f"estimator must be a GainFaultEstimator, got {type(estimator).__name__}")
        if bound not in ("thesis", "bounds"):
            raise ValueError(f"bound must be 'thesis' or 'bounds', got {bound!r}")
        if estimator.m != barrier.system.m:
            raise ValueError(
                f"the estimator has {estimator.m} inputs, the barrier's system {barrier.system.m}"
            )
        self.barrier, self.estimator, self.bound, self.name = barrier, estimator, bound, name

    def barriers(self) -> list[HOCBF | CLF]:
        return [self.barrier]

    def gps(self) -> list[Any]:
        return self.estimator.gps()

    def constraints(self) -> list[LinearConstraint | ConeConstraint]:
        return [ConeConstraint(self.name, rows=self.estimator.m)]

    def state_vars(self) -> dict[str, float]:
        return self.estimator.state_vars()

    def next_state(self, ctx: StepContext, u: Any) -> dict[str, Any]:
        return self.estimator.next_state(ctx, u)

    def write(self, ctx: StepContext) -> dict[str, dict[str, Any]]:
        est = self.estimator.advance(ctx)
        row = _barrier_row(ctx, self.barrier)
        b, m = row["b"], self.estimator.m
        th, v, on = est["theta"], est["v_max"], est["active"] > 0
        if self.bound == "thesis":
            gain, k = th, ca.norm_2(b) * v
        else:
            low = ca.fmax(ca.DM(self.estimator.lo) - th, -v)
            high = ca.fmin(ca.DM(self.estimator.hi) - th, v)
            gain, k = th + 0.5 * (low + high), ca.norm_2(b * 0.5 * (high - low))
        gain = ca.if_else(on, gain, ca.DM.ones(m))
        k = ca.if_else(on, k, 0.0)
        n = self.name
        diag = {
            f"{n}.theta_hat": est["theta"],
            f"{n}.v_max": v,
            f"{n}.phi": est["phi"],
            f"{n}.cone": k,
            f"{n}.active": ca.if_else(on, 1.0, 0.0),
        }
        data = {"a": row["a"], "b": b * gain, "M": k * ca.SX.eye(m), "c": ca.SX.zeros(m)}
        return {n: {**data, "b_nominal": b, "residual_sign": 1.0, "diag": diag}}

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "bound": self.bound, **self.estimator.describe()}


class GainVertices(Block):
    """Robust rows against an unknown gain ``θ_i ∈ [θ_low, θ_high]``: ``a + b Θ_v u ≥ 0`` at each of
    the ``2^m`` vertices ``Θ_v`` of the gain box (exact: the row is linear in ``θ``), from the
    detection time on; before it the nominal row (every vertex at ``Θ = I``)."""

    def __init__(self, barrier: HOCBF, theta_bounds: Any, name: str = "vertex") -> None:
        if not isinstance(barrier, HOCBF):
            raise TypeError(f"barrier must be an HOCBF, got {type(barrier).__name__}")
        self.barrier, self.name = barrier, name
        m = barrier.system.m
        self.lo, self.hi = gain_bounds(theta_bounds, m)
        import itertools

        self.vertices = [np.array(v) for v in itertools.product(*zip(self.lo, self.hi, strict=True))]

    def barriers(self) -> list[HOCBF | CLF]:
        return [self.barrier]

    def constraints(self) -> list[LinearConstraint | ConeConstraint]:
        return [LinearConstraint(f"{self.name}{i}") for i in range(len(self.vertices))]

    def write(self, ctx: StepContext) -> dict[str, dict[str, Any]]:
        row = _barrier_row(ctx, self.barrier)
        on = ctx.fault_active > 0
        out = {}
        for i, v in enumerate(self.vertices):
            gain = ca.if_else(on, ca.DM(v), ca.DM.ones(v.size))
            out[f"{self.name}{i}"] = {
                "a": row["a"],
                "b": row["b"] * gain,
                "b_nominal": row["b"],
                "residual_sign": 1.0,
            }
        return out


# ------------------------------------------------------------------------------------ recipes
#: what the gain-fault methods need from the user's plant (the thesis's values are the presets of
#: gpsafe.thesis.ch5.presets): gain bounds and estimator gains, and ψ where they learn; the initial
#: estimate ``theta0`` defaults to the upper gain bound
_GAIN = {"concept": "gain-fault", "faults": ("gain",)}
_ESTIMATOR = ("theta_bounds", "eta", "kappa")


def _detection(ctrl: SafeController, fault_time: Any, detection_time: Any) -> SafeController:
    """Set the detection time of a Chapter 5 controller (``None``/unset: from the start)."""
    ctrl.set_run_values(fault_time=_fault_time(fault_time, detection_time, -math.inf))
    return ctrl


def _relative_degree_one(ctrl: SafeController, method: str) -> SafeController:
    if ctrl.r != 1:
        raise ValueError(
            f"{method} is the relative-degree-1 (CBF) form; h has relative degree {ctrl.r}: "
            f"use the HOCBF name ({method.replace('cbf', 'hocbf')})"
        )
    return ctrl


def _no_bias(kw: dict[str, Any], method: str) -> None:
    if kw.pop("du_max", 0.0):
        raise ValueError(f"{method} handles gain faults; du_max (a bias bound) is not a parameter of it")


def _gain_fault(
    system: Any,
    h: Any,
    method: str,
    *,
    gp: Any,
    psi: float,
    learn: bool,
    theta_bounds: Any,
    eta: float,
    kappa: float,
    theta0: Any,
    bound: str,
    substeps: int,
    drift: Mapping[int, Any] | None,
    fault_time: Any,
    detection_time: Any,
    cbf: bool,
    **kw: Any,
) -> SafeController:
    if learn and gp is None:
        raise ValueError(f"{method} needs a fitted GP of the barrier residual (gp=)")
    if not learn and gp is not None:
        raise ValueError(
            f"{method} does not learn (estimation only, ref. [134]); gp= is not a parameter of it"
        )
    _no_bias(kw, method)
    est: dict[str, GainFaultEstimator] = {}

    def core(barrier: HOCBF, clf: CLF | None) -> list[Block]:
        est["e"] = GainFaultEstimator(barrier.system, theta_bounds, eta, kappa, theta0, substeps, drift)
        blocks: list[Block] = [GainEstimateCone(barrier, est["e"], bound=bound)]
        if learn:
            blocks.append(GPResidual(gp, psi, "aft"))
        return blocks

    settings = {"psi": psi if learn else None, "cone": bound, **kw.pop("settings", {})}
    ctrl = compose(system, h, core, method=method, settings=settings, **kw)
    ctrl.settings.update(est["e"].describe())
    ctrl.estimator = est["e"]
    _detection(ctrl, fault_time, detection_time)
    return _relative_degree_one(ctrl, method) if cbf else ctrl


def _aft_recipe(kind: str) -> Any:
    cbf = kind == "cbf"

    def factory(
        system: Any,
        h: Any = None,
        *,
        gp: Any = None,
        psi: float | None = None,
        theta_bounds: Any = None,
        eta: float | None = None,
        kappa: float | None = None,
        theta0: Any = None,
        bound: str = "thesis",
        substeps: int = 4,
        drift: Mapping[int, Any] | None = None,
        fault_time: Any = _UNSET,
        detection_time: Any = None,
        learn: bool = True,
        method: str = f"aft-gp-{kind}-socp",
        **kw: Any,
    ) -> SafeController:
        return _gain_fault(
            system,
            h,
            method,
            gp=gp,
            psi=psi,
            learn=learn,
            theta_bounds=theta_bounds,
            eta=eta,
            kappa=kappa,
            theta0=theta0,
            bound=bound,
            substeps=substeps,
            drift=drift,
            fault_time=fault_time,
            detection_time=detection_time,
            cbf=cbf,
            **kw,
        )

    factory.__doc__ = (
        f"AFT-GP-{kind.upper()}-SOCP ({'(5.19), (5.21)' if cbf else '(5.22), (5.24)'}): ``min ‖u − u_ref‖²`` s.t. the "
        "estimator cone with the GP residual (``learn=False``: FT, estimation only); ``theta0`` the initial "
        "estimate (default the upper bound), ``bound='bounds'`` the cone intersected with the θ bounds, "
        "``drift={i: gp}`` the estimator on ``f + μ``, ``fault_time`` the detection time (default: from the start)."
    )
    return factory


make_aft_gp_cbf = _aft_recipe("cbf")
make_aft_gp_hocbf = _aft_recipe("hocbf")

for _kind, _factory in (("cbf", make_aft_gp_cbf), ("hocbf", make_aft_gp_hocbf)):
    _eq = "(5.21)" if _kind == "cbf" else "(5.24)"
    _K = _kind.upper()
    _alphas = {"alphas": (1.0,)} if _kind == "cbf" else {}
    _aft = f"aft-gp-{_kind}-socp"
    #: name -> (description, extra defaults, alias of)
    _NAMES = {
        _aft: (f"AFT-GP-{_K}-SOCP {_eq}: estimated gain cone + GP residual", {}, None),
        f"haft-gp-{_kind}": (
            f"HAFT-GP-{_K}: AFT-GP-{_K}-SOCP {_eq} from the high initial estimate",
            {},
            _aft,
        ),
        f"laft-gp-{_kind}": (f"LAFT-GP-{_K}: AFT-GP-{_K}-SOCP {_eq} from the low initial estimate", {}, _aft),
        f"ch5-ft-{_kind}": (
            f"FT-{_K} (ref. [134]): the gain-estimate cone {_eq} without learning",
            {"learn": False},
            _aft,
        ),
    }
    for _name, (_what, _extra, _of) in _NAMES.items():
        _learns = "learn" not in _extra
        recipe(
            _name,
            "ch5",
            _what,
            defaults={**_alphas, **_extra},
            required=(*_ESTIMATOR, "psi") if _learns else _ESTIMATOR,
            alias_of=_of,
            **_GAIN,
        )(_factory)


def _robust_recipe(kind: str) -> Any:
    cbf = kind == "cbf"

    def factory(
        system: Any,
        h: Any = None,
        *,
        gp: Any = None,
        psi: float | None = None,
        theta_bounds: Any = None,
        fault_time: Any = _UNSET,
        detection_time: Any = None,
        method: str = f"robust-gp-{kind}",
        **kw: Any,
    ) -> SafeController:
        if gp is None:
            raise ValueError(f"{method} needs a fitted GP of the barrier residual (gp=)")
        _no_bias(kw, method)

        def core(barrier: HOCBF, clf: CLF | None) -> list[Block]:
            return [GainVertices(barrier, theta_bounds), GPResidual(gp, psi, "vertex")]

        ctrl = compose(
            system, h, core, method=method, settings={"psi": psi, "theta_bounds": theta_bounds}, **kw
        )
        _detection(ctrl, fault_time, detection_time)
        return _relative_degree_one(ctrl, method) if cbf else ctrl

    factory.__doc__ = (
        f"Robust GP-{kind.upper()}: the GP residual row at every vertex of the gain box (worst case "
        "``θ_min``, ref. [77]), from the detection time (default: from the start)."
    )
    return factory


make_robust_gp_cbf = recipe(
    "robust-gp-cbf",
    "ch5",
    "Robust GP-CBF: GP residual row at the worst-case gain theta_min (ref. [77])",
    {"alphas": (1.0,)},
    required=("theta_bounds", "psi"),
    **_GAIN,
)(_robust_recipe("cbf"))
make_robust_gp_hocbf = recipe(
    "robust-gp-hocbf",
    "ch5",
    "Robust GP-HOCBF: GP residual row at every vertex of the gain box",
    {},
    required=("theta_bounds", "psi"),
    **_GAIN,
)(_robust_recipe("hocbf"))


@recipe(
    "cbf",
    "ch5",
    "CBF filter on the nominal model (relative degree 1; ref. [21])",
    {"alphas": (1.0,)},
    concept="barrier",
    alias_of="hocbf",
)
def make_cbf(system: Any, h: Any = None, *, method: str = "cbf", **kw: Any) -> SafeController:
    """The nominal CBF (the ``hocbf`` concept with a relative-degree-1 check)."""
    return _relative_degree_one(make_hocbf(system, h, method=method, **kw), method)


@recipe(
    "gp-cbf",
    "ch5",
    "GP-CBF: the CBF row with the residual GP's mean - psi std (ref. [34])",
    {"alphas": (1.0,)},
    concept="gp-residual",
    required=("psi",),
    alias_of="gp-hocbf",
)
def make_gp_cbf(system: Any, h: Any = None, *, method: str = "gp-cbf", **kw: Any) -> SafeController:
    """The learned CBF without estimation (the ``gp-hocbf`` concept with a relative-degree-1 check)."""
    return _relative_degree_one(make_gp_hocbf(system, h, method=method, **kw), method)


def theta_error_bound(est: GainFaultEstimator, Q: Any) -> float:
    """``sqrt(φ) · ‖max(Θ̂(0) − θ_low, θ_high − Θ̂(0))‖`` for a numeric ``Q`` (Lemma 5.4.1; tests, reports)."""
    Q = np.asarray(Q, dtype=float).reshape(est.m, est.m)
    lam = float(np.linalg.eigvalsh(0.5 * (Q + Q.T)).min())
    e0 = float(np.linalg.norm(np.maximum(est.theta0 - est.lo, est.hi - est.theta0)))
    return math.sqrt(1.0 / (1.0 + est.eta * max(lam, 0.0))) * e0
