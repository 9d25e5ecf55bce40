"""One parametric safety filter for every QP/SOCP of the thesis, solved with a verified answer.

Decision variables ``w = [u (m); δ (one per slack)]``.  Constraints, all written ``≥ 0``:

* linear rows ``a + bᵀu (+ δ_j) ≥ 0`` — CBF/HOCBF rows (4.3), (4.14c), (4.19) and CLF rows
  (4.14b), (4.17) written with their slack ``δ_j`` (see :mod:`gpsafe.control.forms`);
* cones ``a + bᵀu − ‖M u + c‖₂ ≥ 0`` — (5.21), (5.24), (6.19), (6.30), the joint form;
* the input box ``lb ≤ u ≤ ub`` (finite; the slacks are free).

Cost: ``"tracking"`` ``‖u − u_ref‖² + Σ_j w_j δ_j²`` or ``"quadratic"`` ``½ wᵀHw + Fᵀw`` (4.4).

The program is formulated once in CasADi with *all* numbers in one packed parameter vector
:attr:`SafetyFilter.p` (named views via :meth:`SafetyFilter.view`); each step is one call.  The
default backend (``"qrqp"``: CasADi's active-set QP, inside ``sqpmethod`` when there are cones) is
generated as C, compiled once and called through CasADi's ``FunctionBuffer``.

**Honest status.**  Inside the same compiled call the answer is *verified*: ``u`` is projected on
the box, every margin is recomputed with the exact norm, and the KKT conditions are checked with
the solver's multipliers (stationarity per component, relative; multiplier signs; complementarity).
``optimal`` means: every margin ``≥ −tol.feasibility`` and the KKT residual ``≤ tol.kkt``.  Anything
else goes to the recovery chain (see :meth:`SafetyFilter.solve`).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import casadi as ca
import numpy as np

from gpsafe.control._codegen import CompileError, compile_functions
from gpsafe.control.diagnostics import ConeDiagnostics, cone_diagnostics

__all__ = [
    "INFEASIBLE_FALLBACK",
    "OPTIMAL",
    "RELAXED",
    "SOLVERS",
    "SOLVER_ERROR",
    "ConeConstraint",
    "FilterResult",
    "LinearConstraint",
    "ProblemData",
    "SafetyFilter",
    "Slack",
    "Tolerances",
]

OPTIMAL = "optimal"
RELAXED = "relaxed"
INFEASIBLE_FALLBACK = "infeasible-fallback"
SOLVER_ERROR = "solver-error"

SOLVERS = ("daqp", "qrqp", "ipopt")
_TINY = 1e-300
_EPS_NORM = 1e-12  # smoothing of ‖z‖ seen by the solver: sqrt(‖z‖² + ε²) ≥ ‖z‖ (conservative by ≤ ε)


def _n_nonfinite(v: ca.SX) -> ca.SX:
    """Number of NaN/Inf entries (comparisons are false for NaN; CasADi folds ``0 * x`` to 0, so
    the usual ``0 * sum(x)`` trick does not survive simplification)."""
    return v.numel() - ca.sum1(ca.fabs(v) < 1e308)


@dataclass(frozen=True)
class Slack:
    """A free relaxation variable ``δ`` (e.g. of a CLF row) with tracking-cost weight ``w δ²``."""

    name: str
    weight: float = 1.0


@dataclass(frozen=True)
class LinearConstraint:
    """Row ``a + bᵀu (+ δ_slack) ≥ 0``; parameters ``<name>.a`` (1) and ``<name>.b`` (m).

    Rows without a slack are *hard*; rows with a slack are always satisfiable through ``δ``."""

    name: str
    slack: str | None = None


@dataclass(frozen=True)
class ConeConstraint:
    """Cone ``‖M u + c‖₂ ≤ a + bᵀu``; parameters ``<name>.M`` (rows × m), ``.c``, ``.a``, ``.b``."""

    name: str
    rows: int | None = None


@dataclass(frozen=True)
class Tolerances:
    """``feasibility``: absolute, on every margin; ``kkt``: relative KKT residual; ``solver``:
    inner tolerance (sqpmethod ``tol_pr``/``tol_du``, Ipopt ``tol``); ``max_iter``: SQP/IPM iterations."""

    feasibility: float = 1e-9
    kkt: float = 1e-9
    solver: float = 1e-12
    max_iter: int = 50


@dataclass(slots=True)
class FilterResult:
    """Outcome of one filter step.

    ``u`` is always inside the box.  ``status`` is one of ``optimal`` (verified optimum),
    ``relaxed`` (least-violation relaxation: hard constraints violated by ``relaxation``),
    ``infeasible-fallback`` (program infeasible, ``u`` from the backup law named in ``fallback``),
    ``solver-error`` (no verified solution; ``u`` from the backup law, or 0 projected on the box).
    ``margins`` follow :attr:`SafetyFilter.margin_names` (rows, cones, ``u − lb``, ``ub − u``) and are
    evaluated at the returned ``u``; ``slack`` holds ``δ``.
    """

    u: np.ndarray
    status: str
    slack: np.ndarray
    margins: np.ndarray
    solve_time: float = 0.0
    relaxation: np.ndarray | None = None
    fallback: str | None = None
    solver: str = ""
    violation: float = 0.0
    kkt_residual: float = 0.0
    diagnostics: tuple[ConeDiagnostics, ...] = field(default_factory=tuple)

    @property
    def optimal(self) -> bool:
        return self.status == OPTIMAL


@dataclass(frozen=True)
class ProblemData:
    """The current program in numbers: ``min ½wᵀHw + Fᵀw`` s.t. ``a + A w ≥ 0``,
    ``‖M_k w + c_k‖ ≤ a_k + b_kᵀw``, ``lbw ≤ w ≤ ubw`` (``±inf`` on the slacks)."""

    H: np.ndarray
    F: np.ndarray
    A: np.ndarray
    a: np.ndarray
    cones: tuple[tuple[np.ndarray, np.ndarray, float, np.ndarray], ...]
    lbw: np.ndarray
    ubw: np.ndarray
    n_u: int


class _Layout:
    """Named slices of the packed parameter vector (matrices stored row-major)."""

    def __init__(self) -> None:
        self.fields: dict[str, tuple[int, tuple[int, ...], np.ndarray]] = {}
        self.size = 0

    def add(self, name: str, shape: tuple[int, ...], default: Any) -> None:
        if name in self.fields:
            raise ValueError(f"duplicate parameter name {name!r}")
        n = int(np.prod(shape)) if shape else 1
        self.fields[name] = (self.size, shape, np.broadcast_to(np.asarray(default, float), shape).copy())
        self.size += n

    def sx(self, p: ca.SX, name: str) -> ca.SX:
        off, shape, _ = self.fields[name]
        if not shape:
            return p[off]
        if len(shape) == 1:
            return p[off : off + shape[0]]
        r, c = shape
        return ca.reshape(p[off : off + r * c], c, r).T

    def view(self, p: np.ndarray, name: str) -> np.ndarray:
        off, shape, _ = self.fields[name]
        n = int(np.prod(shape)) if shape else 1
        return p[off : off + n].reshape(shape) if shape else p[off : off + 1]


class _Program:
    """One compiled (or in-process) verified solve: ``p -> (w, margins, check)`` on buffers."""

    def __init__(self, fn: ca.Function, p: np.ndarray, n_w: int, n_marg: int, n_chk: int, label: str) -> None:
        self.fn = fn
        self.label = label
        self.w = np.zeros(n_w)
        self.margins = np.zeros(n_marg)
        self.check = np.zeros(n_chk)
        self._buf, self.trigger = fn.buffer()
        self._buf.set_arg(0, memoryview(p))
        self._buf.set_res(0, memoryview(self.w))
        self._buf.set_res(1, memoryview(self.margins))
        self._buf.set_res(2, memoryview(self.check))

    def arm(self) -> None:
        """Evaluate; the check is poisoned first so a failed evaluation (which leaves the
        outputs unwritten) can never pass as verified."""
        self.check[0] = math.nan
        self.trigger()


Backup = Callable[[Any], Any]


class SafetyFilter:
    """Parametric CLF/CBF/HOCBF QP or SOCP with verified statuses and fallbacks.

    Parameters
    ----------
    n_u:
        Number of inputs ``m``.
    constraints:
        :class:`LinearConstraint` and :class:`ConeConstraint` blocks (names must be unique).
    u_bounds:
        ``(lb, ub)`` of the input box, scalars or length-``m`` (finite; parameters ``lb``/``ub``).
    slacks:
        :class:`Slack` variables referenced by linear rows.
    cost:
        ``"tracking"`` (parameter ``u_ref``, slack weights ``<slack>.weight``) or ``"quadratic"``
        (parameters ``H`` (n_w × n_w, symmetric positive definite) and ``F`` (n_w), ``w = [u; δ]``).
    solver:
        ``"qrqp"`` (fast default; ``sqpmethod`` + ``qrqp`` with cones) or ``"ipopt"`` (reference).
    fallback:
        What to return when the program is infeasible: ``"relax"`` (least-violation relaxation,
        status ``relaxed``) or ``"backup"`` (the ``backup`` law, status ``infeasible-fallback``).
    backup:
        ``backup(state) -> u``, e.g. :func:`gpsafe.control.forms.braking_law` (Remark 4.5.1). Also
        used whenever no verified solution exists (``solver-error``).
    retry_with_reference:
        When the fast backend gives no verified answer, retry with Ipopt before giving up.
    relax_weight:
        Exact-penalty weight of the relaxation, relative to the cost's gradient scale.
    compile:
        Generate and compile C for the fast backend (cached); falls back to in-process CasADi
        with a warning if no compiler works.
    diagnostics:
        Report Theorem 6.4.1 / Lemma 6.4.2 / Lemma 6.4.3 for each cone with every result.
    """

    def __init__(
        self,
        n_u: int,
        constraints: Sequence[LinearConstraint | ConeConstraint],
        u_bounds: tuple[Any, Any],
        *,
        slacks: Sequence[Slack] = (),
        cost: Literal["tracking", "quadratic"] = "tracking",
        solver: str = "qrqp",
        fallback: Literal["relax", "backup"] = "relax",
        backup: Backup | None = None,
        retry_with_reference: bool = True,
        relax_weight: float = 1e3,
        tol: Tolerances | None = None,
        compile: bool = True,
        diagnostics: bool = False,
        name: str = "filter",
    ) -> None:
        if not isinstance(n_u, (int, np.integer)) or n_u < 1:
            raise ValueError(f"n_u must be a positive integer, got {n_u!r}")
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"filter name must be an identifier (it names generated C), got {name!r}")
        if cost not in ("tracking", "quadratic"):
            raise ValueError(f"cost must be 'tracking' or 'quadratic', got {cost!r}")
        if solver not in SOLVERS:
            raise ValueError(f"unknown solver {solver!r}; choose one of {SOLVERS}")
        if fallback not in ("relax", "backup"):
            raise ValueError(f"fallback must be 'relax' or 'backup', got {fallback!r}")
        if fallback == "backup" and backup is None:
            raise ValueError("fallback='backup' needs a backup controller")
        if backup is not None and not callable(backup):
            raise TypeError("backup must be callable: backup(state) -> u")
        if not (math.isfinite(relax_weight) and relax_weight > 0):
            raise ValueError("relax_weight must be a positive finite number")
        self.n_u = m = int(n_u)
        self.cost = cost
        self.solver = solver
        self.fallback = fallback
        self.backup = backup
        self.retry_with_reference = retry_with_reference
        self.relax_weight = float(relax_weight)
        self.tol = tol or Tolerances()
        self.name = name
        self.diagnostics = diagnostics
        self.slacks = tuple(slacks)
        self.rows = tuple(c for c in constraints if isinstance(c, LinearConstraint))
        self.cones = tuple(c for c in constraints if isinstance(c, ConeConstraint))
        for c in constraints:
            if not isinstance(c, (LinearConstraint, ConeConstraint)):
                raise TypeError(
                    f"constraints must be LinearConstraint/ConeConstraint, got {type(c).__name__}"
                )
        names = [c.name for c in constraints] + [s.name for s in self.slacks]
        if len(set(names)) != len(names):
            raise ValueError(f"constraint and slack names must be unique, got {names}")
        slack_names = [s.name for s in self.slacks]
        for r in self.rows:
            if r.slack is not None and r.slack not in slack_names:
                raise ValueError(f"row {r.name!r} uses unknown slack {r.slack!r}")
        for s in self.slacks:
            if not (math.isfinite(s.weight) and s.weight > 0):
                raise ValueError(f"slack {s.name!r} needs a positive finite weight")
        self.n_slack = len(self.slacks)
        self.n_w = m + self.n_slack
        self.hard = tuple(r.name for r in self.rows if r.slack is None) + tuple(c.name for c in self.cones)
        self.margin_names = (
            tuple(r.name for r in self.rows)
            + tuple(c.name for c in self.cones)
            + tuple(f"lb[{i}]" for i in range(m))
            + tuple(f"ub[{i}]" for i in range(m))
        )
        lb, ub = u_bounds
        lb = np.broadcast_to(np.asarray(lb, float), (m,)).copy()
        ub = np.broadcast_to(np.asarray(ub, float), (m,)).copy()
        self._check_box(lb, ub)

        L = self._layout = _Layout()
        L.add("lb", (m,), lb)
        L.add("ub", (m,), ub)
        if cost == "tracking":
            L.add("u_ref", (m,), 0.0)
            for s in self.slacks:
                L.add(f"{s.name}.weight", (), s.weight)
        else:
            L.add("H", (self.n_w, self.n_w), np.eye(self.n_w))
            L.add("F", (self.n_w,), 0.0)
        for r in self.rows:
            L.add(f"{r.name}.a", (), 0.0)
            L.add(f"{r.name}.b", (m,), 0.0)
        for c in self.cones:
            k = m if c.rows is None else int(c.rows)
            if k < 1:
                raise ValueError(f"cone {c.name!r} needs at least one row")
            L.add(f"{c.name}.a", (), 0.0)
            L.add(f"{c.name}.b", (m,), 0.0)
            L.add(f"{c.name}.M", (k, m), 0.0)
            L.add(f"{c.name}.c", (k,), 0.0)
        self.p = np.zeros(L.size)
        for key, (_, _, default) in L.fields.items():
            self.view(key)[...] = default
        self._lb = self.view("lb")
        self._ub = self.view("ub")
        self.param_names = tuple(L.fields)

        self._build()
        self.source: Any = None
        self._fast = self._make_programs(solver, compile)
        self._reference: tuple[_Program, _Program] | None = self._fast if solver == "ipopt" else None
        self._ftol = self.tol.feasibility
        self._ktol = self.tol.kkt
        self._no_relax = np.zeros(len(self.hard))
        self.recoveries = 0  # steps on which the fast answer did not verify

    # ------------------------------------------------------------------ parameters
    def view(self, name: str) -> np.ndarray:
        """Writable numpy view of one parameter inside :attr:`p` (the fast way to set data)."""
        if name not in self._layout.fields:
            raise KeyError(f"unknown parameter {name!r}; known: {self.param_names}")
        return self._layout.view(self.p, name)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.view(name)

    def __setitem__(self, name: str, value: Any) -> None:
        self.set(name, value)

    def set(self, name: str, value: Any) -> None:
        """Checked write of one parameter (shape and finiteness; ``H`` must be SPD)."""
        view = self.view(name)
        arr = np.asarray(value, dtype=float)
        if arr.size == 1 and view.size > 1 and name not in ("H",):
            arr = np.full(view.shape, float(arr.reshape(-1)[0]))
        if arr.size != view.size:
            raise ValueError(
                f"parameter {name!r} needs {view.size} values (shape {view.shape}), got {arr.size}"
            )
        arr = arr.reshape(view.shape)
        if not np.isfinite(arr).all():
            raise ValueError(f"parameter {name!r} contains NaN or Inf: {arr}")
        if name == "H":
            sym = 0.5 * (arr + arr.T)
            if not np.allclose(arr, arr.T, rtol=1e-12, atol=0.0):
                raise ValueError("H must be symmetric")
            try:
                np.linalg.cholesky(sym)
            except np.linalg.LinAlgError:
                raise ValueError(
                    "H must be positive definite (the filter needs a strictly convex cost)"
                ) from None
        view[...] = arr

    def update(self, values: Mapping[str, Any] | None = None, **kw: Any) -> None:
        """Checked write of several parameters by name, then a check of the box (on failure the
        box is restored)."""
        old = self._lb.copy(), self._ub.copy()
        for key, val in {**(values or {}), **kw}.items():
            self.set(key, val)
        try:
            self._check_box(self._lb, self._ub)
        except ValueError:
            self._lb[...], self._ub[...] = old
            raise

    @staticmethod
    def _check_box(lb: np.ndarray, ub: np.ndarray) -> None:
        if not (np.isfinite(lb).all() and np.isfinite(ub).all()):
            raise ValueError(f"input bounds must be finite, got lb={lb}, ub={ub}")
        if (lb > ub).any():
            raise ValueError(f"inconsistent input bounds: lb={lb} > ub={ub} at {np.flatnonzero(lb > ub)}")

    def _raise_bad_input(self) -> None:
        bad = [k for k in self.param_names if not np.isfinite(self.view(k)).all()]
        if bad:
            raise ValueError(f"non-finite (NaN/Inf) values in parameter(s) {bad}; the solver was not called")
        self._check_box(self._lb, self._ub)
        raise ValueError("invalid parameters")  # unreachable unless the precheck is inconsistent

    # ------------------------------------------------------------------ symbolic program
    def _build(self) -> None:
        m, nd, L = self.n_u, self.n_slack, self._layout
        p = ca.SX.sym("p", L.size)
        w = ca.SX.sym("w", self.n_w)
        u, d = w[:m], w[m:]
        lb, ub = L.sx(p, "lb"), L.sx(p, "ub")
        slack_index = {s.name: j for j, s in enumerate(self.slacks)}
        if self.cost == "tracking":
            uref = L.sx(p, "u_ref")
            f = ca.sumsqr(u - uref)
            for j, s in enumerate(self.slacks):
                f += L.sx(p, f"{s.name}.weight") * d[j] ** 2
            u0 = ca.fmin(ca.fmax(uref, lb), ub)
            gscale = ca.mmax(2 * (ca.fmax(ca.fabs(lb), ca.fabs(ub)) + ca.fabs(uref)))
        else:
            H = L.sx(p, "H")
            H = 0.5 * (H + H.T)
            F = L.sx(p, "F")
            f = 0.5 * ca.dot(w, H @ w) + ca.dot(F, w)
            u0 = ca.fmin(ca.fmax(ca.DM.zeros(m), lb), ub)
            bm = ca.vertcat(ca.fmax(ca.fabs(lb), ca.fabs(ub)), ca.DM.ones(nd))
            gscale = ca.mmax((ca.fabs(H) @ bm + ca.fabs(F))[:m])
        gscale = ca.fmax(gscale, 1e-12)
        g_s, g_e, rowscale, norms = [], [], [], []
        for r in self.rows:
            a, b = L.sx(p, f"{r.name}.a"), L.sx(p, f"{r.name}.b")
            expr = a + ca.dot(b, u)
            scale = ca.fabs(a) + ca.dot(ca.fabs(b), ca.fabs(u))
            if r.slack is not None:
                j = slack_index[r.slack]
                expr += d[j]
                scale += ca.fabs(d[j])
            g_s.append(expr)
            g_e.append(expr)
            rowscale.append(scale + _TINY)
            if r.slack is None:
                norms.append(ca.fmax(ca.norm_2(b), 1e-12))
        for c in self.cones:
            a, b = L.sx(p, f"{c.name}.a"), L.sx(p, f"{c.name}.b")
            M, cc = L.sx(p, f"{c.name}.M"), L.sx(p, f"{c.name}.c")
            z = M @ u + cc
            g_s.append(a + ca.dot(b, u) - ca.sqrt(ca.sumsqr(z) + _EPS_NORM**2))
            g_e.append(a + ca.dot(b, u) - ca.norm_2(z))
            rowscale.append(ca.fabs(a) + ca.dot(ca.fabs(b), ca.fabs(u)) + ca.norm_2(z) + _TINY)
            norms.append(ca.fmax(ca.norm_2(b) + ca.norm_fro(M), 1e-12))
        n_con = len(g_e)
        box_margins = ca.vertcat(u - lb, ub - u)
        self._margins_fn = ca.Function("margins", [w, p], [ca.vertcat(*g_e, box_margins)])
        # The box goes to the solver as rows, not variable bounds: qrqp stalls ("Maximum number of
        # iterations") on some 1-D problems with an active bound and an inactive row.
        for i in range(m):
            bsc = ca.fmax(ca.fabs(lb[i]), ca.fabs(ub[i])) + ca.fabs(u[i]) + _TINY
            g_s += [u[i] - lb[i], ub[i] - u[i]]
            g_e += [u[i] - lb[i], ub[i] - u[i]]
            rowscale += [bsc, bsc]
        g_s = ca.vertcat(*g_s)
        g_e = ca.vertcat(*g_e)
        self._sx = {"p": p, "w": w, "f": f, "g": g_s}
        inf = ca.inf
        lbw = -inf * ca.DM.ones(self.n_w)
        ubw = inf * ca.DM.ones(self.n_w)
        kinds = ["free"] * self.n_w
        self._nlp_p = {
            "w": w,
            "f": f,
            "g": g_s,
            "w0": ca.vertcat(u0, ca.DM.zeros(nd)),
            "lbw": lbw,
            "ubw": ubw,
            "kkt": self._kkt(
                w, p, f, g_s, g_e, ca.vertcat(*rowscale) if rowscale else ca.SX(0, 1), kinds, lb, ub
            ),
        }
        # least-violation relaxation: hard constraint k becomes g_k / n_k + s_k >= 0, s >= 0,
        # cost + ρ Σ (s_k + ½ s_k²) with ρ = relax_weight × gradient scale of the cost
        nh = len(self.hard)
        s = ca.SX.sym("s", nh)
        wr = ca.vertcat(w, s)
        rho = self.relax_weight * gscale
        fr = f + rho * (ca.sum1(s) + 0.5 * ca.sumsqr(s)) if nh else f
        gr, gre, rsc, k = [], [], [], 0
        hard_idx = [i for i, r in enumerate(self.rows) if r.slack is None] + [
            len(self.rows) + i for i in range(len(self.cones))
        ]
        hard_set = set(hard_idx)
        for i in range(g_s.numel()):
            if i in hard_set:
                gr.append(g_s[i] / norms[k] + s[k])
                gre.append(g_e[i] / norms[k] + s[k])
                rsc.append(rowscale[i] / norms[k] + ca.fabs(s[k]))
                k += 1
            else:
                gr.append(g_s[i])
                gre.append(g_e[i])
                rsc.append(rowscale[i])
        gr = ca.vertcat(*gr) if gr else ca.SX(0, 1)
        gre = ca.vertcat(*gre) if gre else ca.SX(0, 1)
        self._nlp_r = {
            "w": wr,
            "f": fr,
            "g": gr,
            "w0": ca.vertcat(u0, ca.DM.zeros(nd), ca.DM.zeros(nh)),
            "lbw": ca.vertcat(lbw, ca.DM.zeros(nh)),
            "ubw": ca.vertcat(ubw, inf * ca.DM.ones(nh)),
            "kkt": self._kkt(
                wr,
                p,
                fr,
                gr,
                gre,
                ca.vertcat(*rsc) if rsc else ca.SX(0, 1),
                [*kinds, *(["nonneg"] * nh)],
                lb,
                ub,
            ),
        }
        pre = ca.vertcat(_n_nonfinite(p), ca.mmin(ub - lb))
        self._pre_fn = ca.Function(f"{self.name}_pre", [p], [pre])
        self._n_marg = n_con + 2 * m

    def _kkt(
        self,
        w: ca.SX,
        p: ca.SX,
        f: ca.SX,
        g_s: ca.SX,
        g_e: ca.SX,
        rowscale: ca.SX,
        kinds: list[str],
        lb: ca.SX,
        ub: ca.SX,
    ) -> ca.Function:
        """``(w, p, lam_g, lam_x) -> [violation, kkt]`` with CasADi's sign convention
        (``∇f + Jᵀλ_g + λ_x = 0``; ``λ ≤ 0`` on active lower bounds)."""
        n, ng = w.numel(), g_s.numel()
        lam_g, lam_x = ca.SX.sym("lam_g", ng), ca.SX.sym("lam_x", n)
        gf = ca.gradient(f, w)
        Hf = ca.jacobian(gf, w)
        gf0 = ca.substitute(gf, w, ca.DM.zeros(n))
        J = ca.jacobian(g_s, w) if ng else ca.SX(0, n)
        r = gf + (J.T @ lam_g if ng else 0) + lam_x
        sc = ca.fabs(Hf) @ ca.fabs(w) + ca.fabs(gf0) + ca.fabs(lam_x) + ca.fabs(ca.diag(Hf))
        if ng:
            sc += ca.fabs(J).T @ ca.fabs(lam_g)
        gsc = ca.mmax(sc)
        terms = [ca.mmax(ca.fabs(r) / sc)]
        for k in range(ng):
            jn = ca.mmax(ca.fabs(J[k, :]))
            lam = lam_g[k]
            terms.append(ca.fmin(ca.fmax(g_e[k], 0) / rowscale[k], ca.fabs(lam) * jn / gsc))
            terms.append(ca.fmax(lam, 0) * jn / gsc)
        for i, kind in enumerate(kinds):
            lx = lam_x[i]
            if kind == "box":
                bsc = ca.fmax(ca.fabs(lb[i]), ca.fabs(ub[i])) + _TINY
                terms.append(ca.fmin((w[i] - lb[i]) / bsc, ca.fmax(-lx, 0) / gsc))
                terms.append(ca.fmin((ub[i] - w[i]) / bsc, ca.fmax(lx, 0) / gsc))
            elif kind == "free":
                terms.append(ca.fabs(lx) / gsc)
            else:
                terms.append(ca.fmin(ca.fmax(w[i], 0), ca.fmax(-lx, 0) / gsc))
                terms.append(ca.fmax(lx, 0) / gsc)
        viol = ca.fmax(0, -ca.mmin(g_e)) if ng else ca.SX(0)
        nan_guard = ca.if_else(_n_nonfinite(ca.vertcat(w, lam_g, lam_x)) == 0, 0, math.nan)
        out = ca.vertcat(viol + nan_guard, ca.mmax(ca.vertcat(*terms)) + nan_guard)
        return ca.Function("kkt", [w, p, lam_g, lam_x], [out])

    def _solver_fn(self, nlp: dict[str, Any], backend: str, label: str) -> ca.Function:
        p = self._sx["p"]
        prob = {"x": nlp["w"], "p": p, "f": nlp["f"], "g": nlp["g"]}
        if backend == "qrqp":
            qp_opts: dict[str, Any] = {
                "print_iter": False,
                "print_header": False,
                "print_info": False,
                "error_on_fail": False,
            }
        else:
            qp_opts = {"error_on_fail": False}
        has_cones = bool(self.cones)
        if backend == "ipopt":
            opts = {
                "print_time": False,
                "error_on_fail": False,
                "ipopt.print_level": 0,
                "ipopt.sb": "yes",
                "ipopt.tol": self.tol.solver,
                "ipopt.max_iter": max(200, self.tol.max_iter),
                "ipopt.bound_relax_factor": 0.0,
                "ipopt.mu_target": 0.0,
            }
            S = ca.nlpsol(f"{label}_ipopt", "ipopt", prob, opts)
        elif has_cones:
            opts = {
                "qpsol": backend,
                "qpsol_options": qp_opts,
                "print_header": False,
                "print_iteration": False,
                "print_status": False,
                "print_time": False,
                "error_on_fail": False,
                "tol_pr": self.tol.solver,
                "tol_du": self.tol.solver,
                "max_iter": self.tol.max_iter,
            }
            S = ca.nlpsol(f"{label}_sqp", "sqpmethod", prob, opts)
        else:
            S = ca.qpsol(f"{label}_{backend}", backend, prob, qp_opts)
        P = ca.MX.sym("p", p.numel())
        aux = ca.Function("aux", [p], [nlp["w0"], nlp["lbw"], nlp["ubw"]])
        w0, lbw, ubw = aux(P)
        sol = S(x0=w0, p=P, lbx=lbw, ubx=ubw, lbg=0, ubg=ca.inf)
        x = sol["x"]
        m = self.n_u
        lb, ub = self._layout.sx(P, "lb"), self._layout.sx(P, "ub")
        parts = [ca.fmin(ca.fmax(x[:m], lb), ub)]
        if self.n_w > m:
            parts.append(x[m : self.n_w])
        if x.numel() > self.n_w:
            parts.append(ca.fmax(x[self.n_w :], 0))
        wc = ca.vertcat(*parts)
        margins = self._margins_fn(wc[: self.n_w], P)
        chk = nlp["kkt"](wc, P, sol["lam_g"], sol["lam_x"])
        if x.numel() > self.n_w:
            chk = ca.vertcat(chk, ca.mmax(wc[self.n_w :]))
        else:
            chk = ca.vertcat(chk, 0)
        return ca.Function(
            f"{self.name}_{label}_{backend}", [P], [wc, margins, chk], ["p"], ["w", "margins", "check"]
        )

    def _make_programs(self, backend: str, compile: bool) -> tuple[_Program, _Program]:
        fp = self._solver_fn(self._nlp_p, backend, "main")
        fr = self._solver_fn(self._nlp_r, backend, "relaxed")
        pre = self._pre_fn
        if backend == self.solver:
            self._graph = (fp, fr, pre)  # not compiled: embeddable in other CasADi graphs
        if compile and backend != "ipopt":
            try:
                (fp, fr, pre), self.source = compile_functions([fp, fr, pre], tag=f"gpsafe_{self.name}")
            except (CompileError, RuntimeError) as exc:
                warnings.warn(f"filter not compiled ({exc}); using in-process CasADi (slower)", stacklevel=3)
        if backend == self.solver:
            self._pre = np.zeros(2)
            self._pre_buf, self._pre_trigger = pre.buffer()
            self._pre_buf.set_arg(0, memoryview(self.p))
            self._pre_buf.set_res(0, memoryview(self._pre))
        n_s = len(self.hard)
        return (
            _Program(fp, self.p, self.n_w, self._n_marg, 3, backend),
            _Program(fr, self.p, self.n_w + n_s, self._n_marg, 3, backend),
        )

    # ------------------------------------------------------------------ in a CasADi graph
    def pack_symbolic(self, values: Mapping[str, Any] | None = None, **kw: Any) -> ca.MX:
        """The packed parameter vector as a CasADi expression from named blocks (the inverse of
        :meth:`view`): entries not given keep their current numeric value from :attr:`p`.

        Values may be CasADi SX/MX/DM or numbers; a scalar broadcasts over a block, vectors may be
        rows or columns, matrices must have the block's shape (stored row-major, as in :attr:`p`)."""
        vals = {**(values or {}), **kw}
        unknown = [k for k in vals if k not in self._layout.fields]
        if unknown:
            raise KeyError(f"unknown parameter(s) {unknown}; known: {self.param_names}")
        parts = []
        for key, (_, shape, _) in self._layout.fields.items():
            n = int(np.prod(shape)) if shape else 1
            if key not in vals:
                parts.append(ca.DM(self.view(key).reshape(-1)))
                continue
            v = vals[key]
            if not isinstance(v, (ca.SX, ca.MX, ca.DM)):
                v = ca.DM(np.asarray(v, dtype=float))
            v = ca.MX(v) if isinstance(v, ca.DM) else v
            if v.numel() == 1 and n > 1:
                v = ca.repmat(v, n, 1)
            elif len(shape) == 2 and v.shape != shape:
                raise ValueError(f"parameter {key!r} needs shape {shape}, got {v.shape}")
            elif v.numel() != n or (len(shape) < 2 and min(v.shape) > 1):
                raise ValueError(f"parameter {key!r} needs {n} values (shape {shape}), got shape {v.shape}")
            parts.append(ca.vec(v.T) if len(shape) == 2 else ca.vec(v))
        return ca.vertcat(*[ca.MX(q) if isinstance(q, ca.DM) else q for q in parts])

    def symbolic(self, p: Any, *, backup: Any = None) -> dict[str, ca.MX]:
        """The program of :meth:`solve` as CasADi MX expressions of a packed parameter vector ``p``
        (e.g. from :meth:`pack_symbolic`), for code generation inside a larger Function.

        The same compiled-backend graph :meth:`solve` calls: primary solve with its in-graph
        verification, then — only when that does not verify (a ``Function.conditional``, so it
        costs nothing otherwise) — the least-violation relaxation and the same decisions as the
        recovery chain, *without* the Ipopt retry (not code-generatable).  Returns ``u`` (on the
        box), ``slack``, ``margins`` (at ``u``), ``status`` (codes: 0 optimal, 1 relaxed, 2
        infeasible-fallback, 3 solver-error) and ``check`` ``[violation, kkt]`` of the deciding
        program.  ``backup`` is the backup input as an expression (needed when the filter has a
        backup law; else 0 projected on the box, as :meth:`solve`).  Invalid parameters (NaN/Inf,
        ``lb > ub``), which :meth:`solve` rejects, give NaN ``u`` and ``status``."""
        if self.solver == "ipopt":
            raise ValueError("symbolic() needs a code-generatable backend (solver='qrqp')")
        if backup is None and self.backup is not None:
            raise ValueError("this filter has a backup law: pass its input as backup=<expression>")
        fp, fr, pre = self._graph
        m, nw = self.n_u, self.n_w
        n_con = len(self.rows) + len(self.cones)
        ftol, ktol = self._ftol, self._ktol
        P = ca.MX.sym("p", self._layout.size)
        B = ca.MX.sym("backup", m)
        lb, ub = self._layout.sx(P, "lb"), self._layout.sx(P, "ub")
        # fallback input and its margins (solver-error / infeasible-fallback)
        ub_ = ca.fmin(ca.fmax(B, lb), ub)
        wb = ca.vertcat(ub_, ca.DM.zeros(self.n_slack))
        mb = self._margins_fn(wb, P)

        def verified(chk: ca.MX) -> ca.MX:  # NaN compares false: never verified
            return ca.logic_and(chk[0] <= ftol, chk[1] <= ktol)

        out_names = ["w", "margins", "status", "check"]
        wm, mm, cm = fp(P)
        Wm, Mm, Cm = (ca.MX.sym(k, e.numel()) for k, e in (("wm", wm), ("mm", mm), ("cm", cm)))
        keep = ca.Function("keep", [P, B, Wm, Mm, Cm], [Wm, Mm, ca.MX(0.0), Cm[:2]])
        wr, mr, cr = fr(P)
        wr = wr[:nw]
        ok_r = verified(cr)
        zero_viol = ca.mmin(ca.vertcat(mr[:n_con], 0.0)) >= -ftol
        infeasible_code = 1.0 if self.fallback == "relax" else 2.0
        use_relaxed = ca.logic_or(zero_viol, self.fallback == "relax")
        status = ca.if_else(ok_r, ca.if_else(zero_viol, 0.0, infeasible_code), 3.0)
        take_r = ca.logic_and(ok_r, use_relaxed)
        w_rec = ca.if_else(take_r, wr, wb)
        m_rec = ca.if_else(take_r, mr, mb)
        c_rec = ca.if_else(ok_r, cr[:2], Cm[:2])
        recover = ca.Function("recover", [P, B, Wm, Mm, Cm], [w_rec, m_rec, status, c_rec])
        switch = ca.Function.conditional(f"{self.name}_chain", [recover], keep)
        res = switch(ca.if_else(verified(cm), 1, 0), P, B, wm, mm, cm)
        pv = pre(P)
        bad = ca.logic_or(pv[0] != 0, pv[1] < 0)
        nan = ca.DM(math.nan)
        w_out = ca.if_else(bad, nan * ca.DM.ones(nw), res[0])
        st_out = ca.if_else(bad, nan, res[2])
        fn = ca.Function(
            f"{self.name}_symbolic", [P, B], [w_out, res[1], st_out, res[3]], ["p", "backup"], out_names
        )
        bk = ca.DM.zeros(m) if backup is None else backup
        w, margins, st, chk = fn(p, bk)
        return {
            "u": w[:m],
            "slack": w[m:nw],
            "w": w,
            "margins": margins,
            "status": st,
            "check": chk,
        }

    # ------------------------------------------------------------------ solve
    def solve(self, values: Mapping[str, Any] | None = None, *, state: Any = None) -> FilterResult:
        """Solve with the current parameters (after a checked :meth:`update` with ``values``).

        Recovery chain when the fast answer does not verify: the least-violation relaxation
        (feasible with zero violation → ``optimal``; else the program is infeasible →
        ``relaxed`` or the backup law per ``fallback``); if that does not verify either, Ipopt
        (``retry_with_reference``); if nothing verifies → ``solver-error`` with the backup law
        (or ``0`` projected on the box).  ``state`` is passed to the backup law only.
        """
        t0 = time.perf_counter()
        if values is not None:
            self.update(values)
        self._pre_trigger()
        pre = self._pre
        if pre[0] != 0.0 or pre[1] < 0.0:
            self._raise_bad_input()
        prog = self._fast[0]
        prog.arm()
        viol, kkt, _ = prog.check
        if viol <= self._ftol and kkt <= self._ktol:
            w = prog.w
            m = self.n_u
            res = FilterResult(
                w[:m].copy(),
                OPTIMAL,
                w[m:].copy(),
                prog.margins.copy(),
                0.0,
                self._no_relax,
                None,
                prog.label,
                float(viol),
                float(kkt),
            )
        else:
            res = self._recover(state)
        if self.diagnostics:
            res.diagnostics = self._diagnose(res)
        res.solve_time = time.perf_counter() - t0
        return res

    def _reference_programs(self) -> tuple[_Program, _Program]:
        if self._reference is None:
            self._reference = self._make_programs("ipopt", compile=False)
        return self._reference

    def _recover(self, state: Any) -> FilterResult:
        self.recoveries += 1
        candidates = [self._fast]
        if self.retry_with_reference and self.solver != "ipopt":
            candidates.append(None)  # built lazily
        last = (math.inf, math.inf)
        for progs in candidates:
            main, relaxed = progs if progs is not None else self._reference_programs()
            if progs is None:
                main.arm()
                if main.check[0] <= self._ftol and main.check[1] <= self._ktol:
                    return self._result(main, main.w, OPTIMAL, None)
            relaxed.arm()
            rviol, rkkt, _ = relaxed.check
            last = (float(main.check[0]), float(main.check[1]))
            if not (rviol <= self._ftol and rkkt <= self._ktol):
                continue
            if relaxed.margins[: len(self.rows) + len(self.cones)].min(initial=0.0) >= -self._ftol:
                return self._result(relaxed, relaxed.w, OPTIMAL, None)
            if self.fallback == "relax":
                return self._result(relaxed, relaxed.w, RELAXED, "relax")
            return self._backup_result(state, INFEASIBLE_FALLBACK, relaxed.label)
        res = self._backup_result(state, SOLVER_ERROR, self.solver)
        res.violation, res.kkt_residual = last
        return res

    def _relaxation(self, margins: np.ndarray) -> np.ndarray:
        idx = [i for i, r in enumerate(self.rows) if r.slack is None] + [
            len(self.rows) + i for i in range(len(self.cones))
        ]
        return np.maximum(0.0, -margins[idx])

    def _result(self, prog: _Program, w: np.ndarray, status: str, fallback: str | None) -> FilterResult:
        m = self.n_u
        margins = prog.margins.copy()
        return FilterResult(
            w[:m].copy(),
            status,
            w[m : self.n_w].copy(),
            margins,
            relaxation=self._relaxation(margins),
            fallback=fallback,
            solver=prog.label,
            violation=float(prog.check[0]),
            kkt_residual=float(prog.check[1]),
        )

    def _backup_result(self, state: Any, status: str, solver: str) -> FilterResult:
        m = self.n_u
        if self.backup is not None:
            raw = np.asarray(self.backup(state), dtype=float).reshape(-1)
            if raw.size != m or not np.isfinite(raw).all():
                raise ValueError(f"backup controller returned {raw}; expected {m} finite values")
            name = getattr(self.backup, "__name__", type(self.backup).__name__)
        else:
            raw, name = np.zeros(m), "zero"
        u = np.clip(raw, self._lb, self._ub)
        w = np.concatenate([u, np.zeros(self.n_slack)])
        margins = np.asarray(self._margins_fn(w, self.p)).reshape(-1)
        return FilterResult(
            u,
            status,
            np.zeros(self.n_slack),
            margins,
            relaxation=self._relaxation(margins),
            fallback=name,
            solver=solver,
        )

    def _diagnose(self, res: FilterResult) -> tuple[ConeDiagnostics, ...]:
        verdict = True if res.status == OPTIMAL else (None if res.status == SOLVER_ERROR else False)
        return tuple(
            cone_diagnostics(
                c.name,
                self.view(f"{c.name}.M"),
                self.view(f"{c.name}.c"),
                float(self.view(f"{c.name}.a")[0]),
                self.view(f"{c.name}.b"),
                verdict,
            )
            for c in self.cones
        )

    # ------------------------------------------------------------------ numbers out
    def problem(self) -> ProblemData:
        """The current program as plain arrays (for references, other solvers and benchmarks)."""
        m, nw = self.n_u, self.n_w
        if self.cost == "tracking":
            diag = [2.0] * m + [2.0 * float(self.view(f"{s.name}.weight")[0]) for s in self.slacks]
            H = np.diag(diag)
            F = np.concatenate([-2.0 * self.view("u_ref"), np.zeros(self.n_slack)])
        else:
            H = 0.5 * (self.view("H") + self.view("H").T)
            F = self.view("F").copy()
        slack_index = {s.name: j for j, s in enumerate(self.slacks)}
        A = np.zeros((len(self.rows), nw))
        a = np.zeros(len(self.rows))
        for i, r in enumerate(self.rows):
            a[i] = self.view(f"{r.name}.a")[0]
            A[i, :m] = self.view(f"{r.name}.b")
            if r.slack is not None:
                A[i, m + slack_index[r.slack]] = 1.0
        cones = []
        for c in self.cones:
            M = np.zeros((self.view(f"{c.name}.M").shape[0], nw))
            M[:, :m] = self.view(f"{c.name}.M")
            b = np.zeros(nw)
            b[:m] = self.view(f"{c.name}.b")
            cones.append((M, self.view(f"{c.name}.c").copy(), float(self.view(f"{c.name}.a")[0]), b))
        lbw = np.concatenate([self._lb, -np.inf * np.ones(self.n_slack)])
        ubw = np.concatenate([self._ub, np.inf * np.ones(self.n_slack)])
        return ProblemData(H, F, A, a, tuple(cones), lbw, ubw, m)

    def __repr__(self) -> str:
        return (
            f"SafetyFilter(n_u={self.n_u}, rows={[r.name for r in self.rows]}, cones={[c.name for c in self.cones]}, "
            f"slacks={[s.name for s in self.slacks]}, cost={self.cost!r}, solver={self.solver!r})"
        )
