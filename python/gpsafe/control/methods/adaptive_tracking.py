"""Chapter 3: GP-based adaptive fault-tolerant *tracking* of canonical-form plants (3.1).

The methods of Chapter 3 are tracking laws, not safety filters.  Each is a **law block**
(:class:`TrackingLaw`): ``law(ctx)`` writes the input ``u = g_n(z)⁻¹ (v − f_n(z))`` as CasADi
expressions of the step context (state, time, GP posterior, controller state), and the
:class:`~gpsafe.control.SafeController` it sits in has no constraint rows — its program is the
input box alone, so ``u = sat(law)`` (status ``optimal``; the ``u_ref`` diagnostic is the saturated
law, ``margin`` the distance to the box).  The same description runs in the Python loop and in the
C++ episode, like every other method.

==================  ==========================================================  ==================
method              ``v`` (what the law adds to the known ``f_n``)               thesis
==================  ==========================================================  ==================
``gp-aftc``         ``û1 + û2``, ``û2 = −m_φ − β̄σ_φ`` on delayed predictions     (3.5)–(3.8)
``et-ddaftc``       ``û1 − m_φ``; a point is learned when ``β̄σ_φ ≥ ϑ`` (3.22)     (3.21)–(3.26)
``nn-ftaftc``       RBF-network finite-time backstepping (baseline)              ref. [65]
``et-ddc``          GP feedback linearisation, event-triggered (baseline)        ref. [29]
==================  ==========================================================  ==================

with ``û1 = −k̂ s − ĥ² s / (ĥ|s| + δ(t))``, ``s = ωᵀΥB``, the adaptive laws (3.6)
``k̂' = k1 s²``, ``ĥ' = h1 |s|`` and ``Υ`` of (3.7) (:func:`care_upsilon`).

**Delayed predictions** (Fig. 3.2, :class:`DelayedPrediction`): a model evaluation started at
``t_k`` (on ``z(t_k)``) finishes at ``t_k + α``; the law holds the last *finished* prediction until
the next one finishes, and the next evaluation starts when the previous one finishes.  Evaluations
can only start at control steps, so an evaluation that finishes between two steps is picked up at
the next step (exact when ``α`` is a multiple of the control period).  Before the first evaluation
finishes the law has no prediction and the GP term is 0.  ``α = 0`` is the undelayed law.  Only the
GP term is delayed; ``û1`` uses the current state (this is not an input delay,
cf. :class:`gpsafe.faults.ComputationDelay`).

**Event-triggered learning** (:class:`EventTrigger`): the check (3.22) runs when an evaluation
starts, at least ``α`` after the previous event (the minimum inter-event time of Remark 3.4.1:
no Zeno behaviour); the point is measured over the next control interval, at its midpoint,
``y = (z_n(t⁺) − z_n(t))/Δt − f_n(z̄) − g_n(z̄) u_cmd`` with the *commanded* input — the controller
does not know the actuator fault, so the fault enters the data (as the thesis says of ET-DDC;
``measurement="applied"`` uses the input the plant received instead, keeping the fault out).
The data inputs are kept in the controller state (at most ``capacity`` points; no event once
full, reported as ``et.full``) so that ``σ̄`` of (3.26) is part of the compiled law.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np
from scipy.linalg import solve_continuous_are

from gpsafe.control.composition.blocks import Block
from gpsafe.control.composition.context import StepContext, finite_or_raise, learner_of, nonneg_sqrt
from gpsafe.control.composition.controller import SafeController
from gpsafe.control.methods.registry import register

__all__ = [
    "DelayedPrediction",
    "DesiredTrajectory",
    "EventTrigger",
    "NNFiniteTimeLaw",
    "TrackingLaw",
    "care_upsilon",
    "empty_gp",
    "lipschitz_pendulum",
]

#: relative tolerance of the schedule's time comparisons (times on the control grid)
TIME_TOL = 1e-9


def _tol(t: Any) -> Any:
    return TIME_TOL * (1.0 + ca.fabs(t))


def _positive(value: float, name: str, allow_zero: bool = False) -> float:
    v = finite_or_raise(value, name, allow_none=False)
    if v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{name} must be {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return v


# ---------------------------------------------------------------------- Υ of (3.7)
def canonical_pair(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``A`` (shift) and ``B = e_n`` of the error system (3.4) for order ``n``."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"the order n must be a positive integer, got {n!r}")
    A = np.eye(n, k=1)
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    return A, B


def care_upsilon(Q: Any) -> np.ndarray:
    """``Υ`` of (3.7), ``ΥA + AᵀΥ − 2ΥBBᵀΥ = −Q``: the stabilising solution of the CARE with
    ``R = 1/2`` for the canonical pair of order ``n = Q.shape[0]``; ``Q`` symmetric positive definite.
    The residual is checked relative to ``‖Q‖ + 2‖Υ‖²``."""
    Qm = np.atleast_2d(np.asarray(Q, dtype=float))
    if Qm.ndim != 2 or Qm.shape[0] != Qm.shape[1]:
        raise ValueError(f"Q must be a square matrix, got shape {Qm.shape}")
    if not np.isfinite(Qm).all():
        raise ValueError("Q must be finite")
    scale = float(np.abs(Qm).max())
    if not np.allclose(Qm, Qm.T, rtol=0.0, atol=1e-12 * max(scale, 1e-300)):
        raise ValueError("Q must be symmetric")
    if np.linalg.eigvalsh(Qm).min() <= 0:
        raise ValueError(f"Q must be positive definite (eigenvalues {np.linalg.eigvalsh(Qm)})")
    A, B = canonical_pair(Qm.shape[0])
    Y = solve_continuous_are(A, B, Qm, np.array([[0.5]]))
    Y = 0.5 * (Y + Y.T)
    res = Y @ A + A.T @ Y - 2 * Y @ B @ B.T @ Y + Qm
    if np.abs(res).max() > 1e-8 * (scale + 2 * np.abs(Y).max() ** 2):
        raise RuntimeError(f"the CARE solution does not satisfy (3.7): residual {np.abs(res).max():.3g}")
    return Y


def lipschitz_pendulum(grav: float = 9.8, length: float = 1.0, b: float = 0.1, m: float = 0.1) -> float:
    """Euclidean Lipschitz constant of the pendulum's ``f(z) = −(g/l) sin z1 − b/(m l²) z2``:
    ``sup ‖∇f‖ = sqrt((g/l)² + (b/(m l²))²)`` (the ``L_f`` of Assumption 3.2.1 for (3.30))."""
    return math.hypot(grav / length, b / (m * length**2))


def empty_gp(
    n: int, length_scale: float | Sequence[float] = 1.0, signal_std: float = 1.0, noise_std: float = 0.1
) -> Any:
    """A :class:`~gpsafe.learning.GaussianProcess` on ``n`` inputs with NO data (the prior): the
    start of the online methods (ET-DDAFTC, ET-DDC), whose dataset is empty before the first event."""
    from gpsafe.learning import GaussianProcess

    gp = GaussianProcess(length_scale=length_scale, signal_std=signal_std, noise_std=noise_std)
    gp.fit(np.zeros((1, n)), np.zeros(1), optimize=False)
    gp._core.fit(np.zeros((0, n)), np.zeros((0, 0)), np.zeros(0))  # the core allows an empty dataset
    return gp


# ---------------------------------------------------------------------- pieces of the laws
class DesiredTrajectory:
    """``z_d(t)`` and its derivatives up to order ``n`` (Assumption 3.2.4), by symbolic
    differentiation of ``zd`` written in generic arithmetic (``ca.sin`` … accept symbols)."""

    def __init__(self, zd: Callable[[Any], Any] | None = None, name: str = "sin t") -> None:
        self.zd = zd if zd is not None else ca.sin
        self.name = name
        t = ca.SX.sym("t")
        try:
            e = ca.SX(self.zd(t))
        except Exception as exc:
            raise TypeError(f"the desired trajectory must accept a CasADi symbol: {exc}") from exc
        if e.numel() != 1:
            raise ValueError(f"the desired trajectory must be scalar, got {e.numel()} entries")
        self._t, self._e = t, e

    def derivatives(self, t: Any, n: int) -> ca.SX:
        """``[z_d, ż_d, …, z_d^(n)]`` at ``t`` (SX)."""
        out = [self._e]
        for _ in range(n):
            out.append(ca.gradient(out[-1], self._t))
        return ca.substitute(ca.vertcat(*out), self._t, t)

    def values(self, t: np.ndarray, n: int) -> np.ndarray:
        """The same at numeric times (rows: times)."""
        fn = ca.Function("zd", [self._t], [self.derivatives(self._t, n)])
        return np.array([np.asarray(fn(float(ti))).ravel() for ti in np.atleast_1d(t)])


class DelayedPrediction:
    """Fig. 3.2 as controller state: the held (finished) prediction, the pending one and its
    completion time (see the module doc).  :meth:`step` gives, at one control step, the value to use
    and the next state; ``values`` are the fresh model outputs at the current state."""

    def __init__(self, alpha: float, size: int, prefix: str = "delay") -> None:
        self.alpha = _positive(alpha, "alpha (computation delay)", allow_zero=True)
        self.size, self.p = int(size), prefix

    def state_vars(self) -> dict[str, float]:
        p = self.p
        out = {f"{p}.held[{i}]": 0.0 for i in range(self.size)}
        out.update({f"{p}.pend[{i}]": 0.0 for i in range(self.size)})
        out.update(
            {f"{p}.has": 0.0, f"{p}.busy": 0.0, f"{p}.t_done": 0.0, f"{p}.t_held": 0.0, f"{p}.t_pend": 0.0}
        )
        return out

    def step(self, ctx: StepContext, values: Any) -> dict[str, Any]:
        """``{"held", "has", "start", "age", "next"}`` at this step (SX)."""
        p, k = self.p, self.size
        S = ctx.state
        held = ca.vertcat(*[S(f"{p}.held[{i}]") for i in range(k)])
        pend = ca.vertcat(*[S(f"{p}.pend[{i}]") for i in range(k)])
        has, busy, t_done = S(f"{p}.has"), S(f"{p}.busy"), S(f"{p}.t_done")
        t_held, t_pend = S(f"{p}.t_held"), S(f"{p}.t_pend")
        t = ctx.t
        finished = ca.logic_and(busy > 0.5, t >= t_done - _tol(t_done))
        held = ca.if_else(finished, pend, held)
        t_held = ca.if_else(finished, t_pend, t_held)
        has = ca.if_else(finished, 1.0, has)
        start = ca.logic_or(busy < 0.5, finished)  # the evaluator is free: a new evaluation on z(t)
        pend = ca.if_else(start, values, pend)
        t_pend = ca.if_else(start, t, t_pend)
        t_done = ca.if_else(start, t + self.alpha, t_done)
        if self.alpha == 0.0:  # undelayed: the evaluation started now is used now
            held, t_held, has = (
                ca.if_else(start, values, held),
                ca.if_else(start, t, t_held),
                ca.if_else(start, 1.0, has),
            )
        nxt = {f"{p}.held[{i}]": held[i] for i in range(k)}
        nxt.update({f"{p}.pend[{i}]": pend[i] for i in range(k)})
        nxt.update(
            {
                f"{p}.has": has,
                f"{p}.busy": ca.SX(1.0),
                f"{p}.t_done": t_done,
                f"{p}.t_held": t_held,
                f"{p}.t_pend": t_pend,
            }
        )
        age = ca.if_else(has > 0.5, t - t_held, math.nan)
        return {"held": held, "has": has, "start": ca.if_else(start, 1.0, 0.0), "age": age, "next": nxt}


def _se_kernel(gp: Any) -> tuple[float, np.ndarray, float]:
    """``(σ_f, length-scales, σ_n)`` of a fitted SE :class:`~gpsafe.learning.GaussianProcess`."""
    try:
        return float(gp.signal_std_), np.asarray(gp.length_scale_, dtype=float), float(gp.noise_std_)
    except Exception as exc:
        raise TypeError(f"the event trigger needs an SE GaussianProcess (σ̄ of (3.26)): {exc}") from exc


class EventTrigger:
    """Event-triggered online learning (3.22) with ``σ̄`` of (3.26), as controller state plus the
    ``learn`` Function of :class:`~gpsafe.control.SafeController` (``learning=``).

    The law decides at each evaluation start whether ``β̄σ(z(t_k)) ≥ threshold`` (the threshold is
    the law's: ``ϑ`` of (3.25) for ET-DDAFTC, ``k_c|r|`` for ET-DDC), at least ``alpha`` after the
    last event; the point is added at the next step (see the module doc)."""

    def __init__(
        self,
        gp: Any,
        system: Any,
        alpha: float,
        capacity: int = 48,
        prefix: str = "et",
        measurement: str = "commanded",
    ) -> None:
        if measurement not in ("commanded", "applied"):
            raise ValueError(f"measurement must be 'commanded' or 'applied', got {measurement!r}")
        self.measurement = measurement
        lr = learner_of(gp)
        if not lr.native or lr.parts != 1 or not callable(getattr(gp, "add", None)):
            raise TypeError("the event trigger needs a GaussianProcess of the C++ core (one part, add(x, y))")
        if isinstance(capacity, bool) or not isinstance(capacity, (int, np.integer)) or capacity < 1:
            raise ValueError(f"capacity must be a positive integer, got {capacity!r}")
        self.gp, self.system = gp, system
        self.alpha = _positive(alpha, "alpha (minimum inter-event time)", allow_zero=True)
        self.capacity, self.p = int(capacity), prefix
        self.sf, self.ell, self.sn = _se_kernel(gp)
        n = system.n
        if self.ell.size not in (1, n):
            raise ValueError(f"length-scales {self.ell} do not fit {n} inputs")
        X0 = np.asarray(gp.X_train_, dtype=float).reshape(-1, n) if gp.n_train_ else np.zeros((0, n))
        if X0.shape[0] > self.capacity:
            raise ValueError(f"the GP already has {X0.shape[0]} points, more than capacity {self.capacity}")
        self.X0 = X0
        self.targets = [(gp, None)]  # what SafeController checks: the GP is one of its learners
        self.added = 0
        self.refused = 0

    # -- the learner protocol of SafeController -------------------------------------------------
    def reset(self) -> None:
        self.added = 0
        self.refused = 0

    def state_vars(self, n: int) -> dict[str, float]:
        p = self.p
        out = {
            f"{p}.fire": 0.0,
            f"{p}.t_prev": 0.0,
            f"{p}.u_cmd": 0.0,
            f"{p}.t_last": 0.0,
            f"{p}.events": 0.0,
        }
        out.update({f"{p}.x_prev[{i}]": 0.0 for i in range(n)})
        out[f"{p}.N"] = float(self.X0.shape[0])
        for j in range(self.capacity):
            for i in range(n):
                out[f"{p}.data[{j}][{i}]"] = float(self.X0[j, i]) if j < self.X0.shape[0] else 0.0
        return out

    def next_state(self, ctx: StepContext) -> dict[str, Any]:
        return {}  # the law block writes the trigger's state (it needs the input and the posterior)

    def _measurement(self, ctx: StepContext, u_applied: Any = None) -> tuple[ca.SX, ca.SX]:
        """The point ``(z̄, y)`` over the interval that ended at ``ctx.t`` (see the module doc); with
        ``measurement="applied"`` the input in ``y`` is ``u_applied`` (the faulted input the plant
        received: the fault is then kept out of the data)."""
        p, n = self.p, ctx.n
        x_prev = ca.vertcat(*[ctx.state(f"{p}.x_prev[{i}]") for i in range(n)])
        dt = ctx.t - ctx.state(f"{p}.t_prev")
        mid = 0.5 * (ctx.x + x_prev)
        f_n, g_n = _last_row(self.system, mid)
        u = ctx.state(f"{p}.u_cmd") if u_applied is None else u_applied[0]
        y = (ctx.x[-1] - x_prev[-1]) / ca.if_else(dt > 0, dt, 1.0) - f_n - g_n * u
        return mid, y

    def learn(self, ctx: StepContext, terms: Any, u_prev: ca.SX) -> tuple[ca.SX, ca.SX]:
        """``(flags, points)`` over the controller's learners: the point of the event decided at the
        previous step (``u_prev``, the applied input, is used only with ``measurement="applied"``:
        by default the fault is unknown, so it enters the data)."""
        mid, y = self._measurement(ctx, u_prev if self.measurement == "applied" else None)
        flags, points = [], []
        for lr in ctx.learners:
            mine = lr.gp is self.gp
            flags.append(ctx.state(f"{self.p}.fire") if mine else ca.SX(0.0))
            points.append(ca.vertcat(mid, y) if mine else ca.SX.zeros(ctx.n + 1))
        return ca.vertcat(*flags), ca.vertcat(*points)

    def add(self, ctrl: Any, flags: np.ndarray, points: np.ndarray) -> None:
        """The Python loop's half of :meth:`learn`."""
        n, o = ctrl.n, 0
        for k, lr in enumerate(ctrl.learners):
            pt = points[o : o + n + 1]
            o += n + 1
            if lr.gp is self.gp:
                if flags[k] > 0.5:
                    lr.gp.add(pt[:n], float(pt[-1]))
                    self.added += 1
                else:
                    self.refused += 1

    # -- the law's half: σ̄ and the decision -----------------------------------------------------
    def data(self, ctx: StepContext) -> tuple[list[ca.SX], ca.SX, ca.SX, dict[str, Any]]:
        """The data inputs including the point the ``learn`` Function just added: ``(slots, N,
        fired, next-state entries of the slots)``."""
        p, n = self.p, ctx.n
        fired = ctx.state(f"{p}.fire")
        N = ctx.state(f"{p}.N")
        mid, _ = self._measurement(ctx)
        slots, nxt = [], {}
        for j in range(self.capacity):
            old = ca.vertcat(*[ctx.state(f"{p}.data[{j}][{i}]") for i in range(n)])
            new = ca.if_else(ca.logic_and(fired > 0.5, ca.fabs(N - j) < 0.5), mid, old)
            slots.append(new)
            nxt.update({f"{p}.data[{j}][{i}]": new[i] for i in range(n)})
        N1 = N + ca.if_else(fired > 0.5, 1.0, 0.0)
        nxt[f"{p}.N"] = N1
        return slots, N1, fired, nxt

    def sigma_bar(self, z: ca.SX, slots: list[ca.SX], N: ca.SX) -> ca.SX:
        """(3.26): ``σ_f`` without data, else ``sqrt(σ_f² − Σ k(z_p, z)² / (N σ_f² + σ_n²))``."""
        sf2 = self.sf**2
        ell = ca.DM(np.broadcast_to(self.ell, (z.numel(),)).copy())
        acc = ca.SX(0.0)
        for j, zj in enumerate(slots):
            d = (zj - z) / ell
            kj = sf2 * ca.exp(-0.5 * ca.dot(d, d))
            acc += ca.if_else(N > j + 0.5, kj**2, 0.0)
        return ca.if_else(N > 0.5, nonneg_sqrt(sf2 - acc / (N * sf2 + self.sn**2)), self.sf)

    def decide(
        self, ctx: StepContext, start: ca.SX, lhs: ca.SX, threshold: ca.SX, N: ca.SX, u: ca.SX
    ) -> tuple[ca.SX, dict[str, Any]]:
        """The event at this step and the rest of the trigger's next state."""
        p, t = self.p, ctx.t
        t_last, events = ctx.state(f"{p}.t_last"), ctx.state(f"{p}.events")
        spaced = ca.logic_or(events < 0.5, t >= t_last + self.alpha - _tol(t_last + self.alpha))
        room = N < self.capacity - 0.5
        fire = ca.if_else(
            ca.logic_and(ca.logic_and(start > 0.5, spaced), ca.logic_and(room, lhs >= threshold)), 1.0, 0.0
        )
        nxt = {
            f"{p}.fire": fire,
            f"{p}.t_prev": t,
            f"{p}.u_cmd": u[0],
            f"{p}.t_last": ca.if_else(fire > 0.5, t, t_last),
        }
        nxt[f"{p}.events"] = events + fire
        nxt.update({f"{p}.x_prev[{i}]": ctx.x[i] for i in range(ctx.n)})
        return fire, nxt


# ---------------------------------------------------------------------- the laws
def _check_canonical(system: Any) -> None:
    """The plant must be in controllability canonical form (3.1): ``ż_i = z_{i+1}`` (i < n), one
    input entering the last row only, with ``g_n ≠ 0`` (checked at sample states)."""
    n = system.n
    if system.m != 1:
        raise ValueError(f"Chapter 3 laws are single-input (3.1); the system has {system.m} inputs")
    fg = ca.Function("fg", [system.x, system.p], [system.f, system.g])
    rng = np.random.default_rng(0)
    box = system.x_region if system.x_region is not None else np.array([[-1.0] * n, [1.0] * n]).T
    lo, hi = np.asarray(box, dtype=float)[:, 0], np.asarray(box, dtype=float)[:, 1]
    for _ in range(5):
        z = rng.uniform(lo, hi)
        f, g = (np.asarray(v, dtype=float).ravel() for v in fg(z, system.param_defaults))
        scale = 1.0 + np.abs(z).max()
        if np.abs(f[: n - 1] - z[1:]).max() > 1e-12 * scale or np.abs(g[: n - 1]).max() > 0:
            raise ValueError(f"system {system.name!r} is not in controllability canonical form (3.1)")
        if g[-1] == 0 or not math.isfinite(g[-1]):
            raise ValueError(f"g_n(z) must be nonzero (Assumption 3.2.1); it is {g[-1]} at z = {z}")


def _last_row(system: Any, z: Any) -> tuple[ca.SX, ca.SX]:
    """``(f_n(z), g_n(z))``: the known last row of the canonical-form model at ``z``."""
    fn = ca.Function("fg", [system.x, system.p], [system.f[-1], system.g[-1, 0]])
    f_n, g_n = fn(z, ca.DM(system.param_defaults))
    return f_n, g_n


def _solve_input(v: Any, f_n: Any, g_n: Any) -> ca.SX:
    """``u = (v − f_n)/g_n``; NaN (never a silent saturated input) where ``g_n = 0``."""
    return ca.if_else(g_n != 0, (v - f_n) / ca.if_else(g_n != 0, g_n, 1.0), math.nan)


class AdaptiveGains:
    """Adaptive parameters ``θ̂' = rate`` integrated with the rate held over each control interval
    (explicit Euler on the sampled error): at a step, ``θ̂(t) = θ̂(t⁻) + (t − t⁻) rate(t⁻)``."""

    def __init__(self, prefix: str, initial: dict[str, float]) -> None:
        self.p, self.initial = prefix, dict(initial)

    def state_vars(self) -> dict[str, float]:
        p = self.p
        out = {f"{p}.{k}": v for k, v in self.initial.items()}
        out.update({f"{p}.rate_{k}": 0.0 for k in self.initial})
        out.update({f"{p}.t_prev": 0.0, f"{p}.started": 0.0})
        return out

    def values(self, ctx: StepContext) -> dict[str, ca.SX]:
        p = self.p
        dt = ca.if_else(ctx.state(f"{p}.started") > 0.5, ctx.t - ctx.state(f"{p}.t_prev"), 0.0)
        return {k: ctx.state(f"{p}.{k}") + dt * ctx.state(f"{p}.rate_{k}") for k in self.initial}

    def next(self, ctx: StepContext, values: dict[str, Any], rates: dict[str, Any]) -> dict[str, Any]:
        p = self.p
        out = {f"{p}.{k}": values[k] for k in self.initial}
        out.update({f"{p}.rate_{k}": rates[k] for k in self.initial})
        out.update({f"{p}.t_prev": ctx.t, f"{p}.started": ca.SX(1.0)})
        return out


class _LawBlock(Block):
    """A law block: no constraint rows; :meth:`compute` (memoised per context) gives the input,
    the diagnostics and the next controller state, read by :meth:`law` and :meth:`next_state`."""

    def write(self, ctx: StepContext) -> dict[str, dict[str, Any]]:
        return {}  # no constraint rows: the program is the input box

    def compute(self, ctx: StepContext) -> dict[str, Any]:
        raise NotImplementedError  # each law defines it: {"u", "diag", "next"}

    def _computed(self, ctx: StepContext) -> dict[str, Any]:
        memo = getattr(self, "_memo", None)
        if memo is None or memo[0] is not ctx:
            self._memo = (ctx, self.compute(ctx))
        return self._memo[1]

    def law(self, ctx: StepContext) -> tuple[ca.SX, dict[str, Any]]:
        """``(u, diagnostics)``: the input the program saturates to the box."""
        c = self._computed(ctx)
        return c["u"], c["diag"]

    def next_state(self, ctx: StepContext, u: Any) -> dict[str, Any]:
        return dict(self._computed(ctx)["next"])


class TrackingLaw(_LawBlock):
    """A Chapter 3 law block (no constraint rows; see the module doc).

    ``feedback``: ``"adaptive"`` (``û1`` of (3.5) with the adaptive laws (3.6)) or ``"linear"``
    (feedback linearisation ``z_d^(n) − k_c r − Σ λ_i ω_{i+1}``, ``r = [λ; 1]ᵀω``, of ref. [29]).
    ``robust``: the GP term ``û2``: ``"printed"`` ``−m − β̄σ`` (3.5), ``"sign"`` ``−m − β̄σ sign(s)``
    (the sign-aware form: the printed one has a fixed sign and acts as a bias), ``"none"`` ``−m``
    (3.21).  ``trigger``: ``"et-ddaftc"`` (threshold (3.25)), ``"et-ddc"`` (``β̄σ ≥ k_c|r|``) or
    ``None`` (offline data)."""

    def __init__(
        self,
        system: Any,
        gp: Any,
        *,
        desired: DesiredTrajectory | Callable[[Any], Any] | None = None,
        feedback: str = "adaptive",
        robust: str = "printed",
        trigger: str | None = None,
        Q: Any = None,
        k1: float = 6.0,
        h1: float = 2.0,
        k0: float = 1.0,
        h0: float = 0.1,
        beta: float = 2.0,
        delta: Callable[[Any], Any] | None = None,
        alpha: float = 0.01,
        kc: float = 2.0,
        lam: Sequence[float] | None = None,
        L_f: float | None = None,
        Z_tilde: float = 5.0,
        Zd_tilde: float = 1.0,
        capacity: int = 48,
        measurement: str = "commanded",
        name: str = "aftc",
    ) -> None:
        _check_canonical(system)
        if feedback not in ("adaptive", "linear"):
            raise ValueError(f"feedback must be 'adaptive' or 'linear', got {feedback!r}")
        if robust not in ("printed", "sign", "none"):
            raise ValueError(f"robust must be 'printed', 'sign' or 'none', got {robust!r}")
        if trigger not in (None, "et-ddaftc", "et-ddc"):
            raise ValueError(f"trigger must be None, 'et-ddaftc' or 'et-ddc', got {trigger!r}")
        self.system, self.gp, self.name = system, gp, name
        learner_of(gp)
        n = system.n
        self.n = n
        self.desired = desired if isinstance(desired, DesiredTrajectory) else DesiredTrajectory(desired)
        self.feedback, self.robust, self.trigger_kind = feedback, robust, trigger
        self.Q = 5.0 * np.eye(n) if Q is None else np.atleast_2d(np.asarray(Q, dtype=float))
        self.Upsilon = care_upsilon(self.Q)
        self.eta = float(np.linalg.eigvalsh(self.Upsilon).max() / np.linalg.eigvalsh(self.Q).min())
        self.k1, self.h1 = _positive(k1, "k1"), _positive(h1, "h1")
        self.k0, self.h0 = _positive(k0, "k0 (initial k̂)"), _positive(h0, "h0 (initial ĥ)")
        self.beta = _positive(beta, "beta", allow_zero=True)
        self.delta = delta if delta is not None else (lambda t: ca.exp(-0.3 * t))
        self.kc = _positive(kc, "kc")
        lam_v = np.ones(n - 1) if lam is None else np.asarray(lam, dtype=float).reshape(-1)
        if lam_v.size != n - 1 or not (np.isfinite(lam_v).all() and (lam_v > 0).all()):
            raise ValueError(f"lam needs {n - 1} positive entries (Hurwitz [λ; 1]), got {lam!r}")
        self.lam = lam_v
        self.L_f = None if L_f is None else _positive(L_f, "L_f")
        self.Z_tilde, self.Zd_tilde = _positive(Z_tilde, "Z_tilde"), _positive(Zd_tilde, "Zd_tilde")
        self.delay = DelayedPrediction(alpha, 2, prefix=f"{name}.delay")
        self.alpha = self.delay.alpha
        self.events = (
            EventTrigger(gp, system, alpha, capacity, prefix=f"{name}.et", measurement=measurement)
            if trigger
            else None
        )
        if trigger == "et-ddaftc" and self.L_f is None:
            raise ValueError("ET-DDAFTC needs L_f (the Lipschitz constant of f, Assumption 3.2.1) for (3.25)")
        self.gains = (
            AdaptiveGains(name, {"k_hat": self.k0, "h_hat": self.h0}) if feedback == "adaptive" else None
        )

    def gps(self) -> list[Any]:
        return [self.gp]

    def state_vars(self) -> dict[str, float]:
        out = self.delay.state_vars()
        if self.gains is not None:
            out.update(self.gains.state_vars())
        return out

    def learning(self) -> EventTrigger | None:
        """The online learner to pass to the controller (``learning=``), if event-triggered."""
        return self.events

    # -- the law ----------------------------------------------------------------------------------
    def omega_bar(self, sigma_bar: Any) -> Any:
        """``ω̄`` of Theorem 3.4.1 at equality: ``2(Z̃ + Z̃_d*)ᾱ + 4ηL_fZ̃ᾱ + β̄σ̄``."""
        a, Z = self.alpha, self.Z_tilde
        return 2 * (Z + self.Zd_tilde) * a + 4 * self.eta * self.L_f * Z * a + self.beta * sigma_bar

    def compute(self, ctx: StepContext) -> dict[str, Any]:
        n, p = self.n, self.name
        f_n, g_n = _last_row(self.system, ctx.x)
        zd = self.desired.derivatives(ctx.t, n)
        w = ctx.x - zd[:n]
        mean, cov = ctx.posterior(self.gp)
        fresh = ca.vertcat(mean[0], nonneg_sqrt(cov[0, 0]))
        out: dict[str, Any] = {}
        nxt: dict[str, Any] = {}
        if self.events is not None:  # the data (with the point just added) before the model output
            slots, N, fired, data_next = self.events.data(ctx)
            nxt.update(data_next)
        d = self.delay.step(ctx, fresh)
        nxt.update(d["next"])
        has = d["has"]
        m_held = ca.if_else(has > 0.5, d["held"][0], 0.0)
        s_held = ca.if_else(has > 0.5, d["held"][1], 0.0)
        YB = ca.DM(self.Upsilon[:, -1])
        s = ca.dot(w, YB)
        diag = {
            "track.e_norm": ca.norm_2(w),
            "track.s": s,
            f"{p}.gp_mean_held": m_held,
            f"{p}.gp_std_held": s_held,
        }
        diag[f"{p}.delay_age"] = d["age"]
        diag[f"{p}.eval_start"] = d["start"]
        if self.gains is not None:
            g = self.gains.values(ctx)
            k_hat, h_hat = g["k_hat"], g["h_hat"]
            dl = ca.SX(self.delta(ctx.t))
            u1 = -k_hat * s - h_hat**2 * s / (h_hat * ca.fabs(s) + dl)
            nxt.update(self.gains.next(ctx, g, {"k_hat": self.k1 * s**2, "h_hat": self.h1 * ca.fabs(s)}))
            diag.update({f"{p}.k_hat": k_hat, f"{p}.h_hat": h_hat})
            r = s
        else:  # feedback linearisation of ref. [29]: r = [λ; 1]ᵀ ω
            lam1 = ca.DM(np.concatenate([self.lam, [1.0]]))
            r = ca.dot(lam1, w)
            u1 = zd[n] - self.kc * r - (ca.dot(ca.DM(self.lam), w[1:]) if n > 1 else 0.0)
        robust = {"printed": self.beta * s_held, "sign": self.beta * s_held * ca.sign(s), "none": ca.SX(0.0)}[
            self.robust
        ]
        u2 = -m_held - robust
        diag.update({f"{p}.u1": u1, f"{p}.u2": u2})
        u = _solve_input(u1 + u2, f_n, g_n)
        if self.events is not None:
            sigma_now = fresh[1]
            sb = self.events.sigma_bar(ctx.x, slots, N)
            lhs = self.beta * sigma_now
            if self.trigger_kind == "et-ddaftc":  # (3.25)
                a, Z = self.alpha, self.Z_tilde
                wbar = self.omega_bar(sb)
                threshold = (ca.fmax(ca.norm_2(w), wbar) - 2 * (Z + self.Zd_tilde) * a) / (2 * self.eta)
                threshold = threshold - 2 * self.L_f * Z * a
                diag[f"{p}.omega_bar"] = wbar
            else:  # ref. [29]: the model error bound exceeds what the feedback dominates
                threshold = self.kc * ca.fabs(r)
            out["decide"] = (d["start"], lhs, threshold, N)
            diag.update({f"{p}.sigma_bar": sb, f"{p}.trigger_lhs": lhs, f"{p}.threshold": threshold})
            diag[f"{p}.events"] = ctx.state(f"{self.events.p}.events")
            diag[f"{p}.fired"] = fired
            diag["et.full"] = ca.if_else(N > self.events.capacity - 0.5, 1.0, 0.0)
        out.update({"u": u, "diag": diag, "next": nxt})
        return out

    def next_state(self, ctx: StepContext, u: Any) -> dict[str, Any]:
        c = self._computed(ctx)
        nxt = dict(c["next"])
        if self.events is not None:
            _, trig_next = self.events.decide(ctx, *c["decide"], u)
            nxt.update(trig_next)
        return nxt

    def describe(self) -> dict[str, Any]:
        return {
            "block": type(self).__name__,
            "name": self.name,
            "feedback": self.feedback,
            "robust": self.robust,
            "trigger": self.trigger_kind,
            "alpha": self.alpha,
            "Q": self.Q.tolist(),
            "Upsilon": self.Upsilon.tolist(),
            "k1": self.k1,
            "h1": self.h1,
            "k0": self.k0,
            "h0": self.h0,
            "beta": self.beta,
            "desired": self.desired.name,
        }


class NNFiniteTimeLaw(_LawBlock):
    """NN-FTAFTC baseline (ref. [65], Wang et al.: RBF-network finite-time adaptive FTC by
    backstepping), in the standard "minimal learning parameter" form for ``n = 2``::

        e1 = z1 − z_d,  α1 = −c1 e1 − l1 sig^γ(e1) + ż_d,  e2 = z2 − α1
        u  = g⁻¹ (−e1 − c2 e2 − l2 sig^γ(e2) − e2 θ̂ S(Z)ᵀS(Z) / (2a²))
        θ̂' = r_θ e2² S(Z)ᵀS(Z) / (2a²) − σ_θ θ̂

    ``sig^γ(e) = sign(e)|e|^γ``; the RBF network ``WᵀS(Z)``, ``θ = ‖W‖²``, approximates the lumped
    unknown ``f(z) − α̇1 + g Δh`` on ``Z = [z1, z2, z_d, ż_d]`` (the bias fault and ``α̇1`` are
    absorbed by the network, as in ref. [65]).  The gains and the network are not printed in the
    thesis: our choices, recorded by :meth:`describe`."""

    def __init__(
        self,
        system: Any,
        *,
        desired: DesiredTrajectory | Callable[[Any], Any] | None = None,
        c1: float = 2.0,
        c2: float = 2.0,
        l1: float = 1.0,
        l2: float = 1.0,
        gamma: float = 0.8,
        a: float = 1.0,
        r_theta: float = 2.0,
        sigma_theta: float = 0.1,
        theta0: float = 0.0,
        centers: Any = None,
        width: float = 2.0,
        name: str = "nn",
    ) -> None:
        _check_canonical(system)
        if system.n != 2:
            raise ValueError(f"NN-FTAFTC is implemented for second-order plants (n = 2), got n = {system.n}")
        self.system, self.name = system, name
        self.desired = desired if isinstance(desired, DesiredTrajectory) else DesiredTrajectory(desired)
        self.c1, self.c2, self.l1, self.l2 = (
            _positive(v, k) for v, k in ((c1, "c1"), (c2, "c2"), (l1, "l1"), (l2, "l2"))
        )
        self.gamma = _positive(gamma, "gamma")
        if not self.gamma < 1:
            raise ValueError(f"gamma must be in (0, 1) (finite time), got {gamma!r}")
        self.a, self.r_theta = _positive(a, "a"), _positive(r_theta, "r_theta")
        self.sigma_theta = _positive(sigma_theta, "sigma_theta", allow_zero=True)
        self.theta0 = _positive(theta0, "theta0", allow_zero=True)
        if centers is None:
            grid = [
                np.linspace(-4, 4, 3),
                np.linspace(-4, 4, 3),
                np.linspace(-1, 1, 3),
                np.linspace(-1, 1, 3),
            ]
            centers = np.array(np.meshgrid(*grid, indexing="ij")).reshape(4, -1).T
        self.centers = np.atleast_2d(np.asarray(centers, dtype=float))
        if self.centers.shape[1] != 4 or not np.isfinite(self.centers).all():
            raise ValueError(
                f"centers must be finite with 4 columns (Z = [z1, z2, z_d, ż_d]), got {self.centers.shape}"
            )
        self.width = _positive(width, "width")
        self.gains = AdaptiveGains(name, {"theta": self.theta0})

    def state_vars(self) -> dict[str, float]:
        return self.gains.state_vars()

    def compute(self, ctx: StepContext) -> dict[str, Any]:
        p = self.name
        f_n, g_n = _last_row(self.system, ctx.x)
        zd = self.desired.derivatives(ctx.t, 2)
        sig = lambda e: ca.sign(e) * ca.fabs(e) ** self.gamma  # noqa: E731
        e1 = ctx.x[0] - zd[0]
        alpha1 = -self.c1 * e1 - self.l1 * sig(e1) + zd[1]
        e2 = ctx.x[1] - alpha1
        Z = ca.vertcat(ctx.x[0], ctx.x[1], zd[0], zd[1])
        SS = ca.SX(0.0)
        for c in self.centers:
            dz = Z - ca.DM(c)
            SS += ca.exp(-ca.dot(dz, dz) / self.width**2) ** 2
        theta = self.gains.values(ctx)["theta"]
        a2 = 2 * self.a**2
        v = -e1 - self.c2 * e2 - self.l2 * sig(e2) - e2 * theta * SS / a2
        u = _solve_input(v, f_n, g_n)
        rate = self.r_theta * e2**2 * SS / a2 - self.sigma_theta * theta
        nxt = self.gains.next(ctx, {"theta": theta}, {"theta": rate})
        w = ctx.x - zd[:2]
        diag = {"track.e_norm": ca.norm_2(w), f"{p}.theta": theta, f"{p}.e2": e2, f"{p}.SS": SS}
        return {"u": u, "diag": diag, "next": nxt}

    def describe(self) -> dict[str, Any]:
        return {
            "block": type(self).__name__,
            "name": self.name,
            "c": [self.c1, self.c2],
            "l": [self.l1, self.l2],
            "gamma": self.gamma,
            "a": self.a,
            "r_theta": self.r_theta,
            "sigma_theta": self.sigma_theta,
            "theta0": self.theta0,
            "centers": int(self.centers.shape[0]),
            "width": self.width,
        }


# ---------------------------------------------------------------------- recipes
def _with_box(system: Any, u_max: float) -> Any:
    """The nominal model with the input box ``±u_max`` (the program of a law controller)."""
    from gpsafe.systems.control_affine import ControlAffineSystem

    u_max = _positive(u_max, "u_max")
    return ControlAffineSystem(
        system.x,
        system.u,
        system.f,
        system.g,
        system.params,
        u_bounds=(np.full(system.m, -u_max), np.full(system.m, u_max)),
        state_names=system.state_names,
        input_names=system.input_names,
        name=system.name,
        x_region=system.x_region,
    )


def _nominal(system: Any) -> Any:
    from gpsafe.systems import PlantModels

    return system.nominal if isinstance(system, PlantModels) else system


def _controller(
    system: Any, block: Block, method: str, u_max: float, solver: str, learning: Any = None
) -> SafeController:
    return SafeController(
        _with_box(system, u_max),
        [block],
        method=method,
        name=method.replace("-", "_"),
        solver=solver,
        learning=learning,
        settings={"u_max": u_max},
    )


_CH3 = {"k1": 6.0, "h1": 2.0, "beta": 2.0, "alpha": 0.01}


@register(
    "gp-aftc",
    "ch3",
    "GP-based adaptive FTC with delayed predictions (3.5)–(3.8)",
    _CH3,
    concept="adaptive-tracking",
    faults=("gain", "bias"),
)
def make_gp_aftc(
    system: Any, *, gp: Any, u_max: float = 100.0, solver: str = "ipm", method: str = "gp-aftc", **kw: Any
) -> SafeController:
    """GP-AFTC (3.8) on offline data: ``û2 = −m − β̄σ`` held from the last finished evaluation
    (``alpha`` = the computation delay ᾱ); ``robust="sign"`` for the sign-aware term."""
    sysn = _nominal(system)
    block = TrackingLaw(_with_box(sysn, u_max), gp, feedback="adaptive", trigger=None, **kw)
    return _controller(sysn, block, method, u_max, solver)


@register(
    "et-ddaftc",
    "ch3",
    "event-triggered data-driven adaptive FTC (3.21)–(3.26)",
    {**_CH3, "robust": "none"},
    concept="adaptive-tracking",
    faults=("gain", "bias"),
    required=("gp", "L_f"),
)
def make_et_ddaftc(
    system: Any,
    *,
    gp: Any,
    L_f: float,
    u_max: float = 100.0,
    solver: str = "ipm",
    method: str = "et-ddaftc",
    **kw: Any,
) -> SafeController:
    """ET-DDAFTC (3.21): ``û2 = −m`` on delayed predictions; online points by (3.22)/(3.25).

    The points are added by the Learner hook: run it with ``simulate(..., learner=ctrl)`` (or in the
    C++ episode, whose ``native_episode_args()`` carry the ``learn`` Function).  Without the hook
    the GP gets no points while the controller state counts them (``σ̄`` then assumes data the GP
    does not have)."""
    sysn = _nominal(system)
    block = TrackingLaw(_with_box(sysn, u_max), gp, feedback="adaptive", trigger="et-ddaftc", L_f=L_f, **kw)
    return _controller(sysn, block, method, u_max, solver, learning=block.learning())


@register(
    "et-ddc",
    "ch3",
    "event-triggered GP feedback linearisation without fault compensation, ref. [29]",
    {"beta": 2.0, "alpha": 0.01, "robust": "none", "kc": 2.0},
    concept="adaptive-tracking",
    required=("gp",),
)
def make_et_ddc(
    system: Any, *, gp: Any, u_max: float = 100.0, solver: str = "ipm", method: str = "et-ddc", **kw: Any
) -> SafeController:
    """ET-DDC (Umlauft & Hirche, "Feedback linearization based on Gaussian processes with
    event-triggered online learning", IEEE TAC 65(10), 2020 — the thesis's ref. [29]):
    ``u = g⁻¹(−m + z_d^(n) − k_c r − Σλ_i ω_{i+1})``, ``r = [λ; 1]ᵀω``, a point when
    ``β̄σ(z) ≥ k_c|r|``; the same delayed predictions as ET-DDAFTC, no fault compensation."""
    sysn = _nominal(system)
    block = TrackingLaw(_with_box(sysn, u_max), gp, feedback="linear", trigger="et-ddc", **kw)
    return _controller(sysn, block, method, u_max, solver, learning=block.learning())


@register(
    "nn-ftaftc",
    "ch3",
    "RBF-network finite-time adaptive FTC, ref. [65]",
    concept="adaptive-tracking",
    faults=("gain", "bias"),
)
def make_nn_ftaftc(
    system: Any, *, u_max: float = 100.0, solver: str = "ipm", method: str = "nn-ftaftc", **kw: Any
) -> SafeController:
    """NN-FTAFTC (:class:`NNFiniteTimeLaw`, ref. [65])."""
    sysn = _nominal(system)
    block = NNFiniteTimeLaw(_with_box(sysn, u_max), **kw)
    return _controller(sysn, block, method, u_max, solver)
