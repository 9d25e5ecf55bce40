"""One parametric safety filter for every QP/SOCP of the thesis, solved with a verified answer.

Decision variables ``w = [u (m); δ (one per slack)]``.  Constraints, all written ``≥ 0``:

* linear rows ``a + bᵀu (+ δ_j) ≥ 0`` — CBF/HOCBF rows (4.3), (4.14c), (4.19) and CLF rows
  (4.14b), (4.17) written with their slack ``δ_j`` (the blocks of :mod:`gpsafe.control.composition.blocks` build them);
* cones ``a + bᵀu − ‖M u + c‖₂ ≥ 0`` — (5.21), (5.24), (6.19), (6.30), the joint form;
* the input box ``lb ≤ u ≤ ub`` (finite; the slacks are free).

Cost: ``"tracking"`` ``‖u − u_ref‖² + Σ_j w_j δ_j²`` or ``"quadratic"`` ``½ wᵀHw + Fᵀw`` (4.4).

The program is formulated once in CasADi with *all* numbers in one packed parameter vector
:attr:`SafetyFilter.p` (named views via :meth:`SafetyFilter.view`); each step is one call.  The
default backend (``"ipm"``: a dense conic interior-point method in C, :mod:`gpsafe.control.program.conic`)
is generated as C together with the data preparation and the verification, compiled once and
called through CasADi's ``FunctionBuffer``.

**Scale-invariant, honest status.**  Every row and cone is measured against its own scale ``σ``
(:attr:`FilterResult.scales`): with ``U_i = max(|lb_i|, |ub_i|)``, ``σ = |a| + Σ|b_i|U_i`` for a row
(``+ |δ|`` with a slack), ``σ = |a| + Σ|b_i|U_i + Σ‖M_{:,i}‖U_i + ‖c‖`` for a cone, ``U_i`` for a box
side.  Inside the same compiled call the answer is *verified* in these units: ``u`` is projected on
the box, every margin is recomputed with the exact norm, the multipliers are projected on the dual
cone, and stationarity (per component, relative to its terms) and the complementarity of every
block are checked.  ``optimal`` means: every relative margin ``≥ −tol.feasibility`` and the KKT
residual ``≤ tol.kkt``.  Anything else goes to the recovery chain (see :meth:`SafetyFilter.solve`).
"""

from __future__ import annotations

import math
import threading
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import casadi as ca
import numpy as np

from gpsafe._checks import real_array
from gpsafe._interrupt import interrupt_safe
from gpsafe.control.program._codegen import CompileError, compile_functions, load_cached, structural_key
from gpsafe.control.program.conic import conic_solver
from gpsafe.control.program.diagnostics import ConeDiagnostics, cone_diagnostics
from gpsafe.status import Status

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

#: the verified optimum of the program (:class:`~gpsafe.status.Status` ``OPTIMAL``)
OPTIMAL = Status.OPTIMAL
#: the program was infeasible: its least-violation relaxation (:class:`~gpsafe.status.Status` ``RELAXED``)
RELAXED = Status.RELAXED
#: the program was infeasible: the backup law's input
INFEASIBLE_FALLBACK = Status.INFEASIBLE_FALLBACK
#: no solver produced a verified answer: the backup law, or 0 projected on the input box
SOLVER_ERROR = Status.SOLVER_ERROR

#: the solvers of :class:`SafetyFilter`: the compiled interior-point method, or CasADi's Ipopt
SOLVERS = ("ipm", "ipopt")
_EPS_NORM = 1e-12  # Ipopt's smoothing of ‖v‖ in normalised units: sqrt(‖v‖² + ε²) ≥ ‖v‖
_N_CHECK = 7  # [violation, kkt, relaxation, solver status, iterations, violation′, kkt′]
#: from this many rows on the program is written in MX (whole-matrix operations, generated as loops:
#: C whose size does not grow with the rows) instead of SX (straight-line C per row, fastest for the
#: small programs of the thesis, whose generated code stays as it was)
MX_ROWS = 32


def _n_nonfinite(v: Any) -> Any:
    """Number of NaN/Inf entries (comparisons are false for NaN; CasADi folds ``0 * x`` to 0, so
    the usual ``0 * sum(x)`` trick does not survive simplification). ``|v| < inf``: every finite
    double counts as finite (``1e308`` too), ``±inf`` and NaN do not."""
    return v.numel() - ca.sum1(ca.fabs(v) < ca.inf)


def _finite_or_nan(v: Any) -> Any:
    """0 when every entry of ``v`` is finite, else NaN: added to a check, it makes the check fail
    (NaN compares false), so a non-finite scale or margin can never verify."""
    return ca.if_else(_n_nonfinite(v) == 0, 0, math.nan)


#: box bounds at or beyond this size are refused: the program is normalised by the box (its
#: squares enter the cost) and an answer is accurate to the tolerance times the box size
MAX_BOX = 1e150


def _seg(v: Any, a: int, b: int) -> Any:
    """``v[a:b]`` as a column (CasADi slices an empty range of MX as 1×0)."""
    return v[a:b] if b > a else type(v)(0, 1)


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
    """``feasibility``: on every margin relative to its scale ``σ``; ``kkt``: KKT residual in the
    same normalised units; ``solver``: the interior-point stopping tolerance (Ipopt ``tol``);
    ``max_iter``: interior-point iterations."""

    feasibility: float = 1e-9
    kkt: float = 1e-9
    solver: float = 1e-13
    max_iter: int = 50


@dataclass(slots=True)
class FilterResult:
    """Outcome of one filter step.

    ``u`` is always inside the box.  ``status`` is one of ``optimal`` (verified optimum),
    ``relaxed`` (least-violation relaxation: hard constraints violated by ``relaxation``),
    ``infeasible-fallback`` (program infeasible, ``u`` from the backup law named in ``fallback``),
    ``solver-error`` (no verified solution; ``u`` from the backup law, or 0 projected on the box).
    ``margins`` follow ``SafetyFilter.margin_names`` (rows, cones, ``u − lb``, ``ub − u``) and are
    evaluated at the returned ``u``; ``scales`` are their scales ``σ`` (``margins / scales`` are the
    relative margins the verification uses); ``slack`` holds ``δ``.  ``violation`` (largest relative
    violation) and ``kkt_residual`` are those of the program that decided the status; ``reason``
    says why a ``solver-error`` has no verified answer when that is known (data whose margins or
    scales overflow the float range: never verified, by construction).
    """

    u: np.ndarray
    status: Status
    slack: np.ndarray
    margins: np.ndarray
    solve_time: float = 0.0
    relaxation: np.ndarray | None = None
    fallback: str | None = None
    solver: str = ""
    violation: float = 0.0
    kkt_residual: float = 0.0
    diagnostics: tuple[ConeDiagnostics, ...] = field(default_factory=tuple)
    scales: np.ndarray | None = None
    reason: str | None = None  # why there is no verified answer (e.g. data that overflow), if known

    @property
    def optimal(self) -> bool:
        return self.status == OPTIMAL

    @property
    def relative_margins(self) -> np.ndarray:
        """``margins / scales``: each margin in units of its own constraint's scale."""
        if self.scales is None:
            raise ValueError("this result carries no scales")
        return self.margins / self.scales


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
    """One compiled (or in-process) verified solve: ``p -> (w, margins, scales, check)`` on buffers."""

    def __init__(self, fn: ca.Function, p: np.ndarray, n_w: int, n_marg: int, n_chk: int, label: str) -> None:
        self.fn = fn
        self.label = label
        self.w = np.zeros(n_w)
        self.margins = np.zeros(n_marg)
        self.scales = np.zeros(n_marg)
        self.check = np.zeros(n_chk)
        self._buf, self.trigger = fn.buffer()
        self._buf.set_arg(0, memoryview(p))
        self._buf.set_res(0, memoryview(self.w))
        self._buf.set_res(1, memoryview(self.margins))
        self._buf.set_res(2, memoryview(self.scales))
        self._buf.set_res(3, memoryview(self.check))

    def arm(self) -> None:
        """Evaluate; the check is poisoned first so a failed evaluation (which leaves the
        outputs unwritten) can never pass as verified."""
        self.check[0] = math.nan
        self.trigger()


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
        ``"ipm"`` (fast default: the compiled conic interior-point method) or ``"ipopt"`` (reference).
    fallback:
        What to return when the program is infeasible: ``"relax"`` (least-violation relaxation,
        status ``relaxed``) or ``"backup"`` (the ``backup`` law, status ``infeasible-fallback``).
    backup:
        ``backup(state) -> u``, e.g. :class:`gpsafe.control.BrakingLaw` (Remark 4.5.1). Also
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

    @interrupt_safe  # CasADi graph building and the compile: a Ctrl-C there is never lost
    def __init__(
        self,
        n_u: int,
        constraints: Sequence[LinearConstraint | ConeConstraint],
        u_bounds: tuple[Any, Any],
        *,
        slacks: Sequence[Slack] = (),
        cost: Literal["tracking", "quadratic"] = "tracking",
        solver: str = "ipm",
        fallback: Literal["relax", "backup"] = "relax",
        backup: Callable[[Any], Any] | None = None,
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

        #: the symbol type of the program's graph: MX (loops) for many rows, SX (straight-line) else
        self._sym = ca.MX if len(self.rows) >= MX_ROWS else ca.SX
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
        self._graph_fns: tuple[ca.Function, ca.Function, ca.Function] | None = None
        self._fast = self._make_programs(solver, compile)
        self._reference: tuple[_Program, _Program] | None = self._fast if solver == "ipopt" else None
        self._ftol = self.tol.feasibility
        self._ktol = self.tol.kkt
        self._no_relax = np.zeros(len(self.hard))
        self.recoveries = 0  # steps on which the fast answer did not verify
        self._busy = threading.Lock()

    # ------------------------------------------------------------------ parameters
    def view(self, name: str) -> np.ndarray:
        """Writable numpy view of one parameter inside ``p`` (the fast way to set data)."""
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
        arr = real_array(value, f"parameter {name!r}")  # a string, complex or None: named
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
        huge = np.flatnonzero(np.maximum(np.abs(lb), np.abs(ub)) >= MAX_BOX)
        if huge.size:
            raise ValueError(
                f"input bounds of input(s) {huge.tolist()} are ±{MAX_BOX:g} or wider (lb={lb}, ub={ub}): "
                "the filter is normalised by its box and is accurate to its tolerance times the box size; "
                "give the box the actuator really has"
            )
        if (lb > ub).any():
            raise ValueError(f"inconsistent input bounds: lb={lb} > ub={ub} at {np.flatnonzero(lb > ub)}")

    def _raise_bad_input(self) -> None:
        bad = [k for k in self.param_names if not np.isfinite(self.view(k)).all()]
        if bad:
            raise ValueError(f"non-finite (NaN/Inf) values in parameter(s) {bad}; the solver was not called")
        self._check_box(self._lb, self._ub)
        raise ValueError(  # the compiled precheck and this one disagree: a bug, say what was seen
            f"filter {self.name!r}: the parameter precheck failed ({self._pre.tolist()}: non-finite "
            "count, smallest ub - lb) although every parameter is finite and the box is consistent"
        )

    # ------------------------------------------------------------------ symbolic program
    def _build(self) -> None:
        """The program in normalised units, written once as CasADi expressions of ``p``.

        Inputs are scaled by ``U_i = max(|lb_i|, |ub_i|)``, slacks so that their curvature is 1,
        the cost by its own size, and every row and cone by its own scale ``σ`` (see
        :meth:`scales`), so a margin of the normalised program *is* the relative margin.  The
        solver, the verification and the relaxation all see this one program."""
        m, nd, L = self.n_u, self.n_slack, self._layout
        nw = self.n_w
        X = self._sym
        p = X.sym("p", L.size)
        w = X.sym("w", nw)
        u, d = w[:m], w[m:]
        lb, ub = L.sx(p, "lb"), L.sx(p, "ub")
        slack_index = {s.name: j for j, s in enumerate(self.slacks)}

        def nonzero(v: ca.SX) -> ca.SX:  # a scale of 0 (an all-zero block) counts as 1
            return ca.if_else(v > 0, v, 1.0)

        U = nonzero(ca.fmax(ca.fabs(lb), ca.fabs(ub)))
        if self.cost == "tracking":
            uref = L.sx(p, "u_ref")
            hdiag = [2.0] * m + [2.0 * L.sx(p, f"{s.name}.weight") for s in self.slacks]
            H = ca.diag(ca.vertcat(*hdiag))
            F = ca.vertcat(-2.0 * uref, ca.DM.zeros(nd))
        else:
            H = L.sx(p, "H")
            H = 0.5 * (H + H.T)
            F = L.sx(p, "F")
        Huu = H[:m, :m] * (U @ U.T)
        c_s = nonzero(ca.fmax(ca.mmax(ca.fabs(Huu)), ca.mmax(ca.fabs(F[:m] * U))))
        # every row at once (k rows: a few whole-matrix operations, not k of each): the rows' data
        # are consecutive in p, [a_i, b_i] per row, so they are one (m + 1) × k block
        nl = len(self.rows)
        if nl:
            o0 = L.fields[f"{self.rows[0].name}.a"][0]
            for i, r in enumerate(self.rows):  # the layout of __init__; a change there must show here
                if not L.fields[f"{r.name}.a"][0] == o0 + i * (m + 1) == L.fields[f"{r.name}.b"][0] - 1:
                    raise RuntimeError(f"filter {self.name!r}: the rows' data are not one block in p")
            R = ca.reshape(p[o0 : o0 + nl * (m + 1)], m + 1, nl).T
            a_rows, B_rows = R[:, 0], R[:, 1:]
            sig_rows = nonzero(ca.fabs(a_rows) + ca.mtimes(ca.fabs(B_rows), U))
        # a slack in units of its (first) row's scale: δ = σ_row x, so the row reads ã + b̃ᵀx + x_δ
        row_sigma = {}
        for i, r in enumerate(self.rows):
            if r.slack is not None and r.slack not in row_sigma:
                row_sigma[r.slack] = sig_rows[i]
        S_d = ca.vertcat(*[row_sigma.get(s.name, X(1.0)) for s in self.slacks]) if nd else X(0, 1)
        D = ca.vertcat(U, S_d)  # w = D x
        Pn = H * (D @ D.T) / c_s
        qn = F * D / c_s
        self._cost_fn = ca.Function("cost", [w, p], [0.5 * ca.dot(w, H @ w) + ca.dot(F, w)])

        # rows and cones: exact margins (original units), scales, normalised G/h blocks
        g_e, scales, G_rows, h_rows, G_cones, h_cones, cone_dims = [], [], [], [], [], [], []
        if nl:
            expr_rows = a_rows + ca.mtimes(B_rows, u)
            scale_rows = X(sig_rows)
            grows = ca.horzcat(B_rows * ca.repmat(U.T, nl, 1), X.zeros(nl, nd))
            for i, r in enumerate(self.rows):
                if r.slack is not None:
                    j = slack_index[r.slack]
                    expr_rows[i] += d[j]
                    scale_rows[i] += ca.fabs(d[j])
                    grows[i, m + j] = S_d[j]
            g_e.append(expr_rows)
            scales.append(scale_rows)
            G_rows.append(-grows / ca.repmat(sig_rows, 1, nw))
            h_rows.append(a_rows / sig_rows)
        for c in self.cones:
            a, b = L.sx(p, f"{c.name}.a"), L.sx(p, f"{c.name}.b")
            M, cc = L.sx(p, f"{c.name}.M"), L.sx(p, f"{c.name}.c")
            g_e.append(a + ca.dot(b, u) - ca.norm_2(M @ u + cc))
            colnorms = ca.vertcat(*[ca.norm_2(M[:, i]) for i in range(m)])
            sig = nonzero(ca.fabs(a) + ca.dot(ca.fabs(b), U) + ca.dot(colnorms, U) + ca.norm_2(cc))
            scales.append(sig)
            blk = ca.vertcat(b.T, M) * ca.repmat(U.T, M.shape[0] + 1, 1)
            blk = ca.horzcat(blk, ca.DM.zeros(M.shape[0] + 1, nd))
            G_cones.append(-blk / sig)
            h_cones.append(ca.vertcat(a, cc) / sig)
            cone_dims.append(M.shape[0] + 1)
        n_con = nl + len(self.cones)
        margins = ca.vertcat(*g_e, u - lb, ub - u)
        self._margins_fn = ca.Function("margins", [w, p], [margins])
        self._scales_fn = ca.Function("scales", [w, p], [ca.vertcat(*scales, U, U)])
        self._n_marg = n_con + 2 * m
        self._cone_dims = tuple(cone_dims)
        self._D_fn = ca.Function("unscale", [p], [D])

        G = ca.vertcat(*G_rows, *G_cones) if (G_rows or G_cones) else X(0, nw)
        h = ca.vertcat(*h_rows, *h_cones) if (h_rows or h_cones) else X(0, 1)
        inf = ca.inf
        lbx = ca.vertcat(lb / U, -inf * ca.DM.ones(nd))
        ubx = ca.vertcat(ub / U, inf * ca.DM.ones(nd))
        main = {"P": Pn, "q": qn, "G": G, "h": h, "lbx": lbx, "ubx": ubx, "n": nw}
        # least-violation relaxation: hard block k gets + r_k (relative units), r >= 0,
        # cost + ρ Σ (r_k + ½ r_k²), ρ = relax_weight in the normalised cost units
        hard_rows = [i for i, r in enumerate(self.rows) if r.slack is None]
        nh = len(hard_rows) + len(self.cones)
        # the penalty must exceed the multipliers (exact relaxation): relax_weight × the largest
        # cost curvature in normalised units (a CLF slack can dominate the cost by orders)
        rho = self.relax_weight * ca.fmax(1.0, ca.mmax(ca.diag(Pn)))
        # each relaxation amount enters one row (a hard row, or a cone's t-row): a separable variable
        # of the conic solver, so the Newton system stays the size of w however many rows there are
        srows = [*hard_rows]
        off = nl
        for dim in cone_dims:
            srows.append(off)
            off += dim
        E = ca.DM(ca.Sparsity.triplet(G.shape[0], nh, srows, list(range(nh))), -1.0)
        Gr = ca.horzcat(G, E) if nh else G
        relaxed = {
            "P": ca.diagcat(Pn, rho * ca.DM.eye(nh)) if nh else Pn,
            "q": ca.vertcat(qn, rho * ca.DM.ones(nh)),
            "G": Gr,
            "h": h,
            "lbx": ca.vertcat(lbx, ca.DM.zeros(nh)),
            "ubx": ca.vertcat(ubx, inf * ca.DM.ones(nh)),
            "n": nw + nh,
            # the same program in the solver's structured form
            "sep": (Pn, rho * ca.DM.ones(nh), G, -ca.DM.ones(nh), tuple(srows)),
        }
        self._n_relax = nh
        self._progs = {"main": main, "relaxed": relaxed}
        self._sx = {"p": p}
        pre = ca.vertcat(_n_nonfinite(p), ca.mmin(ub - lb))
        self._pre_fn = ca.Function(f"{self.name}_pre", [p], [pre])

    def _verify_fn(self, prog: dict[str, Any], n_primary: int) -> ca.Function:
        """``(x, z, zl, zu, p) -> (x on the box, [violation, kkt])`` in normalised units.

        Every quantity is recomputed from the certificate: ``x`` projected on the box, ``z``
        projected on the dual cone, margins with the exact norm.  ``violation`` is the largest
        relative margin violation; ``kkt`` the largest of the stationarity residual (per component,
        relative to the size of its terms, at least the cost's scale 1) and the complementarity of
        each block ``‖s∘z‖∞ / max(1, ‖z‖∞)`` (Jordan product; ``s z`` for a row).  The first ``n_primary`` variables are the program's
        own; later ones (relaxation amounts) are kept ``≥ 0``."""
        n = prog["n"]
        nl = len(self.rows)
        mg = prog["G"].shape[0]
        p = self._sx["p"]
        X = self._sym
        x = X.sym("x", n)
        z = X.sym("z", mg)
        zl = X.sym("zl", n)
        zu = X.sym("zu", n)
        m = self.n_u
        lbx, ubx = prog["lbx"], prog["ubx"]
        xs = ca.vertcat(
            ca.fmin(ca.fmax(x[:m], lbx[:m]), ubx[:m]),
            _seg(x, m, n_primary),
            ca.fmax(_seg(x, n_primary, n), 0),
        )
        P, q, G, h = prog["P"], prog["q"], prog["G"], prog["h"]
        s = h - G @ xs
        parts, zp, comps = [], [], []
        if nl:  # every row at once
            zr = ca.fmax(z[:nl], 0)
            zp.append(zr)
            parts.append(s[:nl])
            comps.append(ca.fabs(s[:nl] * zr) / ca.fmax(1, zr))
        off = nl
        for dim in self._cone_dims:
            sk, zk = s[off : off + dim], z[off : off + dim]
            z0 = ca.fmax(zk[0], ca.norm_2(zk[1:]))
            zk = ca.vertcat(z0, zk[1:])
            zp.append(zk)
            parts.append(sk[0] - ca.norm_2(sk[1:]))
            # Jordan product s∘z = (sᵀz, s0 z1 + z0 s1): its vector part aligns z with s (the gap
            # sᵀz alone tolerates a misalignment of order sqrt(gap), i.e. u off by ~1e-7)
            jord = ca.vertcat(ca.dot(sk, zk), sk[0] * zk[1:] + zk[0] * sk[1:])
            comps.append(ca.mmax(ca.fabs(jord)) / ca.fmax(1, ca.mmax(ca.fabs(zk))))
            off += dim
        zpv = ca.vertcat(*zp) if zp else X(0, 1)
        zlp = X.zeros(n)
        zup = X.zeros(n)
        tail = list(range(n_primary, n))  # the relaxation amounts (one per hard row and cone)
        if X is ca.MX and tail:  # all at once: one loop in the generated C, not one block per amount
            zt = ca.fmax(zl[n_primary:n], 0)
            comps.append(ca.fabs((xs[n_primary:n] - lbx[n_primary:n]) * zt) / ca.fmax(1, zt))
            zlp = ca.vertcat(X.zeros(n_primary), zt)
            tail = []
        for i in list(range(m)) + tail:
            zlp[i] = ca.fmax(zl[i], 0)
            comps.append(ca.fabs((xs[i] - lbx[i]) * zlp[i]) / ca.fmax(1, zlp[i]))
            if i < m:
                zup[i] = ca.fmax(zu[i], 0)
                comps.append(ca.fabs((ubx[i] - xs[i]) * zup[i]) / ca.fmax(1, zup[i]))
        r = P @ xs + q - zlp + zup
        den = ca.fabs(P) @ ca.fabs(xs) + ca.fabs(q) + ca.fabs(zlp) + ca.fabs(zup)
        if mg:
            r += G.T @ zpv
            den += ca.fabs(G).T @ ca.fabs(zpv)
        stat = ca.mmax(ca.fabs(r) / ca.fmax(den, 1))
        viol = ca.fmax(0, -ca.mmin(ca.vertcat(*parts))) if parts else X(0)
        kkt = ca.mmax(ca.vertcat(stat, *comps))
        nan_guard = ca.if_else(_n_nonfinite(ca.vertcat(x, z, zl, zu)) == 0, 0, math.nan)
        return ca.Function("verify", [x, z, zl, zu, p], [xs, ca.vertcat(viol + nan_guard, kkt + nan_guard)])

    def _data_fn(self, prog: dict[str, Any], structured: bool = False) -> ca.Function:
        """The solver's data from ``p``: ``[vec(P); q; vec(G); h; lb; ub]``, or with ``structured``
        the conic solver's form with the separable relaxation amounts (:func:`conic_solver`)."""
        p = self._sx["p"]
        if structured and "sep" in prog:
            Pd, ps, Gd, gs, _ = prog["sep"]
            parts = [ca.vec(Pd), ps, prog["q"], ca.vec(Gd), gs]
        else:
            parts = [ca.vec(prog["P"]), prog["q"], ca.vec(prog["G"])]
        data = ca.vertcat(*parts, prog["h"], prog["lbx"], prog["ubx"])
        return ca.Function("data", [p], [data])

    def _ipopt(self, prog: dict[str, Any], label: str) -> ca.Function:
        """The same normalised program for Ipopt (reference backend): cones as smooth constraints
        ``t − sqrt(‖v‖² + ε²) ≥ 0``; multipliers returned in the conic convention."""
        n, nl = prog["n"], len(self.rows)
        x = ca.SX.sym("x", n)
        pd = ca.SX.sym("d", self._data_fn(prog).size1_out(0))
        mg = prog["G"].shape[0]
        o = 0
        P = ca.reshape(pd[o : o + n * n], n, n)
        o += n * n
        q = pd[o : o + n]
        o += n
        G = ca.reshape(pd[o : o + mg * n], mg, n)
        o += mg * n
        h = pd[o : o + mg]
        s = h - G @ x
        g = [s[:nl]] if nl else []
        vhat = []
        off = nl
        for dim in self._cone_dims:
            v = s[off + 1 : off + dim]
            nv = ca.sqrt(ca.sumsqr(v) + _EPS_NORM**2)
            g.append(s[off] - nv)
            vhat.append(v / nv)
            off += dim
        g = ca.vertcat(*g) if g else ca.SX(0, 1)
        f = 0.5 * ca.dot(x, P @ x) + ca.dot(q, x)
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
        S = ca.nlpsol(f"{self.name}_{label}_ipopt", "ipopt", {"x": x, "p": pd, "f": f, "g": g}, opts)
        D = ca.MX.sym("d", pd.numel())
        lbx = D[pd.numel() - 2 * n : pd.numel() - n]
        ubx = D[pd.numel() - n :]
        x0 = ca.fmin(ca.fmax(0, lbx), ubx)
        sol = S(x0=x0, p=D, lbx=lbx, ubx=ubx, lbg=0, ubg=ca.inf)
        lam, lx = -sol["lam_g"], sol["lam_x"]  # CasADi: ∇f + Jᵀλ_g + λ_x = 0, λ_g ≤ 0 when active
        zs = [lam[:nl]] if nl else []
        vh = ca.Function("vhat", [x, pd], [ca.vertcat(*vhat) if vhat else ca.SX(0, 1)])(sol["x"], D)
        o = 0
        for k, dim in enumerate(self._cone_dims):
            zs.append(ca.vertcat(lam[nl + k], -lam[nl + k] * vh[o : o + dim - 1]))
            o += dim - 1
        z = ca.vertcat(*zs) if zs else ca.MX(0, 1)
        info = ca.MX.zeros(5)  # Ipopt's own verdict is not used: the verification decides
        return ca.Function(
            f"{self.name}_{label}_ipopt_raw", [D], [sol["x"], z, ca.fmax(-lx, 0), ca.fmax(lx, 0), info]
        )

    def _solver_fn(self, kind: str, backend: str) -> ca.Function:
        """``p -> (w, margins, scales, check)``: solve, unscale, verify — one graph per program.

        ``check = [violation, kkt, relaxation, solver status, iterations, violation′, kkt′]`` where
        the primed entries verify the answer as a solution of the *primary* program (how a
        relaxation with zero violation is recognised as the optimum)."""
        prog = self._progs[kind]
        main = self._progs["main"]
        nw, n = self.n_w, prog["n"]
        P = ca.MX.sym("p", self._layout.size)
        data = self._data_fn(prog, structured=backend == "ipm")(P)
        if backend == "ipm":
            solver = conic_solver(
                n,
                len(self.rows),
                self._cone_dims,
                separable_rows=prog["sep"][4] if "sep" in prog else (),
                max_iter=self.tol.max_iter,
                tol=self.tol.solver,
            )
        else:
            solver = self._ipopt(prog, kind)
        x, z, zl, zu, info = solver(data)
        xs, chk = self._verify_fn(prog, nw)(x, z, zl, zu, P)
        if kind == "relaxed":
            _, chk_p = self._verify_fn(main, nw)(x[:nw], z, zl[:nw], zu[:nw], P)
            relax = ca.mmax(ca.vertcat(_seg(xs, nw, n), 0))
        else:
            chk_p, relax = chk, ca.MX(0)
        Dv = self._D_fn(P)
        w = xs[:nw] * Dv
        m = self.n_u
        lb, ub = self._layout.sx(P, "lb"), self._layout.sx(P, "ub")
        w = ca.vertcat(ca.fmin(ca.fmax(w[:m], lb), ub), _seg(w, m, nw))  # exact box after unscaling
        wout = ca.vertcat(w, _seg(xs, nw, n))
        margins = self._margins_fn(w, P)
        scales = self._scales_fn(w, P)
        # by construction: a non-finite margin, scale or unscaling factor (data that overflow, e.g.
        # M = 1e160 I or c = 1e300: scale inf, relative margin NaN) never verifies
        overflow = _finite_or_nan(ca.vertcat(margins, scales, Dv))
        check = ca.vertcat(chk + overflow, relax, info[0], info[1], chk_p + overflow)
        return ca.Function(
            f"{self.name}_{kind}_{backend}",
            [P],
            [wout, margins, scales, check],
            ["p"],
            ["w", "margins", "scales", "check"],
        )

    def _structure_key(self, backend: str) -> str:
        """What the generated C of the programs depends on (with the code writing it)."""
        slack_index = {s.name: j for j, s in enumerate(self.slacks)}
        rows = tuple(slack_index.get(r.slack or "") for r in self.rows)
        return structural_key(
            self.name, self.n_u, rows, self._cone_dims, self.n_slack, self.cost, backend,
            repr(self.tol), self.relax_weight,
        )  # fmt: skip

    @property
    def _graph(self) -> tuple[ca.Function, ca.Function, ca.Function]:
        """The programs as CasADi graphs (not compiled: embeddable in other graphs), built on first
        use — a filter loaded from the compile cache never builds them unless :meth:`symbolic` asks."""
        if self._graph_fns is None:
            self._graph_fns = (
                self._solver_fn("main", self.solver),
                self._solver_fn("relaxed", self.solver),
                self._pre_fn,
            )
        return self._graph_fns

    def _make_programs(self, backend: str, compile: bool) -> tuple[_Program, _Program]:
        tag = f"gpsafe_{self.name}"
        names = [f"{self.name}_main_{backend}", f"{self.name}_relaxed_{backend}", self._pre_fn.name()]
        key = self._structure_key(backend) if compile and backend != "ipopt" else None
        hit = load_cached(key, tag, names) if key is not None else None
        if hit is not None:  # the same program was compiled before: no graph, no C generated
            (fp, fr, pre), self.source = hit
        elif backend == self.solver:
            fp, fr, pre = self._graph
        else:
            fp, fr, pre = self._solver_fn("main", backend), self._solver_fn("relaxed", backend), self._pre_fn
        if key is not None and hit is None:
            try:
                (fp, fr, pre), self.source = compile_functions([fp, fr, pre], tag=tag, key=key)
            except (CompileError, RuntimeError) as exc:
                if "interrupt" in str(exc).lower():  # Ctrl-C (CasADi reports it as a RuntimeError)
                    raise KeyboardInterrupt(str(exc)) from exc
                warnings.warn(f"filter not compiled ({exc}); using in-process CasADi (slower)", stacklevel=3)
        if backend == self.solver:
            self._pre = np.zeros(2)
            self._pre_buf, self._pre_trigger = pre.buffer()
            self._pre_buf.set_arg(0, memoryview(self.p))
            self._pre_buf.set_res(0, memoryview(self._pre))
        return (
            _Program(fp, self.p, self.n_w, self._n_marg, _N_CHECK, backend),
            _Program(fr, self.p, self.n_w + self._n_relax, self._n_marg, _N_CHECK, backend),
        )

    # ------------------------------------------------------------------ in a CasADi graph
    def pack_symbolic(self, values: Mapping[str, Any] | None = None, **kw: Any) -> ca.SX | ca.MX:
        """The packed parameter vector as a CasADi expression from named blocks (the inverse of
        :meth:`view`): entries not given keep their current numeric value from ``p``.

        Values may be CasADi SX/MX/DM or numbers; a scalar broadcasts over a block, vectors may be
        rows or columns, matrices must have the block's shape (stored row-major, as in ``p``).
        The result is MX if any value is MX, else SX (a composed controller packs SX terms)."""
        vals = {**(values or {}), **kw}
        unknown = [k for k in vals if k not in self._layout.fields]
        if unknown:
            raise KeyError(f"unknown filter parameter(s) {unknown}; known: {self.param_names}")
        sym = ca.MX if any(isinstance(v, ca.MX) for v in vals.values()) else ca.SX
        parts = []
        for key, (off, shape, _) in self._layout.fields.items():
            n = math.prod(shape)  # (numpy's prod costs ~0.3 ms a call: k = 200 rows pack 400 fields)
            if key not in vals:
                parts.append(sym(ca.DM(self.p[off : off + n])))
                continue
            v = vals[key]
            if len(shape) < 2 and isinstance(v, sym) and v.is_dense() and v.size2() == 1 and v.size1() == n:
                parts.append(v)  # already a dense column of the block's size (most rows of a controller)
                continue
            if not isinstance(v, (ca.SX, ca.MX, ca.DM)):
                v = ca.DM(np.asarray(v, dtype=float))
            v = ca.densify(sym(v))
            if v.numel() == 1 and n > 1:
                v = ca.repmat(v, n, 1)
            elif len(shape) == 2 and v.shape != shape:
                raise ValueError(f"parameter {key!r} needs shape {shape}, got {v.shape}")
            elif v.numel() != n or (len(shape) < 2 and min(v.shape) > 1):
                raise ValueError(f"parameter {key!r} needs {n} values (shape {shape}), got shape {v.shape}")
            parts.append(ca.vec(v.T) if len(shape) == 2 else ca.vec(v))
        return ca.densify(ca.vertcat(*parts))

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
            raise ValueError("symbolic() needs a code-generatable backend (solver='ipm')")
        if backup is None and self.backup is not None:
            raise ValueError("this filter has a backup law: pass its input as backup=<expression>")
        fp, fr, pre = self._graph
        m, nw = self.n_u, self.n_w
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
        wm, mm, _, cm = fp(P)
        Wm, Mm, Cm = (ca.MX.sym(k, e.numel()) for k, e in (("wm", wm), ("mm", mm), ("cm", cm)))
        keep = ca.Function("keep", [P, B, Wm, Mm, Cm], [Wm, Mm, ca.MX(Status.OPTIMAL.code), Cm[:2]])
        wr, mr, _, cr = fr(P)
        wr = wr[:nw]
        ok_r = verified(cr)
        zero_viol = verified(cr[5:7])  # the relaxation's answer verifies as the primary optimum

        # the Python chain's decision table (_after_relaxation), as if_else over its four cases
        def case(pick: Callable[[Status | None, bool], float]) -> ca.MX:
            def leaf(ok: bool, zero: bool) -> float:
                return pick(*self._after_relaxation(ok, zero))

            return ca.if_else(
                ok_r,
                ca.if_else(zero_viol, leaf(True, True), leaf(True, False)),
                ca.if_else(zero_viol, leaf(False, True), leaf(False, False)),
            )

        status = case(lambda st, _: (st or Status.SOLVER_ERROR).code)
        take_r = case(lambda _, relaxed: float(relaxed))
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
        (its answer verifies as the primary optimum → ``optimal``; else the program is infeasible
        → ``relaxed`` or the backup law per ``fallback``); if that does not verify either, Ipopt
        (``retry_with_reference``); if nothing verifies → ``solver-error`` with the backup law
        (or ``0`` projected on the box).  ``state`` is passed to the backup law only.

        Threading: a filter holds its parameters and answer buffers, so it is one filter per
        thread; a second thread calling :meth:`solve` while one is running gets a ``RuntimeError``
        (never the other thread's answer).
        """
        t0 = time.perf_counter()
        if not self._busy.acquire(blocking=False):
            raise RuntimeError(
                f"SafetyFilter {self.name!r} is being solved by another thread; use one filter per thread"
            )
        try:
            if values is not None:
                self.update(values)
            self._pre_trigger()
            pre = self._pre
            if pre[0] != 0.0 or pre[1] < 0.0:
                self._raise_bad_input()
            prog = self._fast[0]
            prog.arm()
            chk = prog.check
            if chk[0] <= self._ftol and chk[1] <= self._ktol:
                res = self._result(prog, OPTIMAL, None)
            else:
                res = self._recover(state)
            if self.diagnostics:
                res.diagnostics = self._diagnose(res)
        finally:
            self._busy.release()
        res.solve_time = time.perf_counter() - t0
        return res

    def _reference_programs(self) -> tuple[_Program, _Program]:
        if self._reference is None:
            self._reference = self._make_programs("ipopt", compile=False)
        return self._reference

    def _verified(self, chk: np.ndarray, offset: int = 0) -> bool:
        return bool(chk[offset] <= self._ftol and chk[offset + 1] <= self._ktol)  # NaN: False

    def _overflow_reason(self, margins: np.ndarray, scales: np.ndarray) -> str | None:
        """Which margins or scales are not finite (the data overflow), if any."""
        bad = ~(np.isfinite(margins) & np.isfinite(scales))
        if not bad.any():
            return None
        names = [self.margin_names[i] for i in np.flatnonzero(bad)]
        return (
            f"the data overflow: the margin or scale of {', '.join(names)} is not finite "
            "(terms beyond the float range); no answer can be verified"
        )

    def _recover(self, state: Any) -> FilterResult:
        self.recoveries += 1
        w0 = np.zeros(self.n_w)  # the scales at w = 0 depend on the data alone
        scales0 = np.asarray(self._scales_fn(w0, self.p)).reshape(-1)
        reason = self._overflow_reason(np.zeros_like(scales0), scales0)
        if reason is not None:  # the same data in every program: no relaxation or retry can verify
            res = self._backup_result(state, SOLVER_ERROR, self.solver)
            res.violation = res.kkt_residual = math.nan
            res.reason = reason
            return res
        candidates = [self._fast]
        if self.retry_with_reference and self.solver != "ipopt":
            candidates.append(None)  # built lazily
        last = (math.inf, math.inf)
        for progs in candidates:
            main, relaxed = progs if progs is not None else self._reference_programs()
            if progs is None:
                main.arm()
                if self._verified(main.check):
                    return self._result(main, OPTIMAL, None)
            relaxed.arm()
            last = (float(main.check[0]), float(main.check[1]))
            status, take = self._after_relaxation(
                self._verified(relaxed.check), self._verified(relaxed.check, 5)
            )
            if status is None:
                continue
            if take:
                fallback = None if status == OPTIMAL else "relax"
                return self._result(relaxed, status, fallback, primary=status == OPTIMAL)
            return self._backup_result(state, status, relaxed.label)
        res = self._backup_result(state, SOLVER_ERROR, self.solver)
        res.violation, res.kkt_residual = last
        main = self._fast[0]
        res.reason = self._overflow_reason(main.margins, main.scales)  # at the primary's answer
        return res

    def _after_relaxation(self, verifies: bool, zero_violation: bool) -> tuple[Status | None, bool]:
        """The recovery chain's decision once the least-violation relaxation is solved, written once
        for the Python chain (:meth:`_recover`) and the generated one (:meth:`symbolic`): the status
        (``None``: nothing verified, try the next program or end in ``solver-error``) and whether the
        relaxation's answer is taken (else the backup input).  Its answer verifying with zero
        violation is the primary optimum; otherwise the program is infeasible and ``fallback``
        decides."""
        if not verifies:
            return None, False
        if zero_violation:
            return OPTIMAL, True
        if self.fallback == "relax":
            return RELAXED, True
        return INFEASIBLE_FALLBACK, False

    def _relaxation(self, margins: np.ndarray) -> np.ndarray:
        idx = [i for i, r in enumerate(self.rows) if r.slack is None] + [
            len(self.rows) + i for i in range(len(self.cones))
        ]
        return np.maximum(0.0, -margins[idx])

    def _result(
        self, prog: _Program, status: Status, fallback: str | None, primary: bool = False
    ) -> FilterResult:
        m = self.n_u
        w = prog.w
        margins = prog.margins.copy()
        o = 5 if primary else 0
        return FilterResult(
            w[:m].copy(),
            status,
            w[m : self.n_w].copy(),
            margins,
            relaxation=self._no_relax if status == OPTIMAL else self._relaxation(margins),
            fallback=fallback,
            solver=prog.label,
            violation=float(prog.check[o]),
            kkt_residual=float(prog.check[o + 1]),
            scales=prog.scales.copy(),
        )

    def _backup_result(self, state: Any, status: Status, solver: str) -> FilterResult:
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
        scales = np.asarray(self._scales_fn(w, self.p)).reshape(-1)
        return FilterResult(
            u,
            status,
            np.zeros(self.n_slack),
            margins,
            relaxation=self._relaxation(margins),
            fallback=name,
            solver=solver,
            scales=scales,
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
