"""``SafeController``: a safety filter composed of blocks, written once, run in Python or in C++.

One control step is three parts, built once from the blocks as CasADi ``SX`` Functions of the
:class:`~gpsafe.control.composition.context.StepContext` symbols ``(x, t, g, s, k)`` and the reference ``r``:

1. ``pre`` → the filter's packed parameters (every block's data, scaled inputs), the backup input,
   the goal flag and the step's diagnostics;
2. the :class:`~gpsafe.control.program.filter.SafetyFilter` program (``solve`` in Python with its full
   recovery chain, :meth:`SafetyFilter.symbolic` in a compiled policy);
3. ``post`` → the input (the program's, or the goal's hybrid law), diagnostics, the next
   controller state.

:meth:`SafeController.step` evaluates them numerically; :meth:`SafeController.policy` composes the
same Functions into ONE CasADi Function for :func:`gpsafe.sim.episode.run_native_episode`.  The two
differ only where the Python step can do more: the Ipopt retry of an unverified step (the compiled
chain reports ``solver-error`` instead), the cone diagnostics of Chapter 6 and ``solve_time``.

Input scaling lives here and nowhere else: the program is solved in ``ũ = u / s`` (``s`` per
input, default ``max |u bound|``), which leaves the minimiser unchanged.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from gpsafe._checks import real_seconds, real_vector, user_stacklevel
from gpsafe._interrupt import interrupt_safe
from gpsafe.barriers import CLF, HOCBF, HOCBFFamily, compile_terms
from gpsafe.barriers.family import family_data
from gpsafe.control.composition.blocks import Block, Modifier
from gpsafe.control.composition.context import Learner, StepContext, learner_of
from gpsafe.control.composition.laws import Goal, QuadraticCost
from gpsafe.control.program.filter import ConeConstraint, FilterResult, SafetyFilter, Tolerances
from gpsafe.protocols import ControlOutput
from gpsafe.status import Status

__all__ = ["SafeController"]

_HYBRID = Status.HYBRID.code


def _vector_names(name: str, size: int) -> list[str]:
    return [name] if size == 1 else [f"{name}[{i}]" for i in range(size)]


def _refuse_constant_overflow(F: SafetyFilter, vals: Mapping[str, Any]) -> None:
    """``ValueError`` when a constraint's *constant* data (entries that depend on nothing: known at
    build) are not finite or overflow its scale ``σ`` as the program computes it (``‖M_{:,i}‖``,
    ``‖c‖`` as square roots of sums of squares): such a program could never verify a step."""
    U = np.maximum(np.abs(F.view("lb")), np.abs(F.view("ub")))
    for name in [r.name for r in F.rows] + [c.name for c in F.cones]:
        parts = {}
        for key in ("a", "b", "M", "c"):
            e = vals.get(f"{name}.{key}")
            if e is None or isinstance(e, (ca.MX, ca.Function)):
                continue
            e = _as_sx(e)
            if e.numel() and e.is_constant():
                parts[key] = np.array(ca.DM(e), dtype=float)
        for key, v in parts.items():
            if not np.isfinite(v).all():
                raise ValueError(
                    f"constraint {name!r}: its constant {key} is not finite ({v.ravel().tolist()[:6]}): "
                    "the filter could never verify a step"
                )
        with np.errstate(over="ignore", invalid="ignore"):
            sigma = 0.0
            if "a" in parts:
                sigma += float(np.abs(parts["a"]).sum())
            if "b" in parts:
                sigma += float(np.abs(parts["b"]).reshape(-1) @ U)
            if "M" in parts:
                sigma += float(np.sqrt((parts["M"] ** 2).sum(axis=0)) @ U)
            if "c" in parts:
                sigma += float(np.sqrt((parts["c"] ** 2).sum()))
        if not math.isfinite(sigma):
            raise ValueError(
                f"constraint {name!r}: its constant data ({', '.join(parts)}) overflow the float range "
                f"(the scale |a| + Σ|b_i|U_i + Σ‖M_:,i‖U_i + ‖c‖ is {sigma}): the filter could never verify "
                "a step; rescale the constraint"
            )


class SafeController:
    """A composed safe controller (see the module doc); a :class:`~gpsafe.protocols.Controller`.

    Parameters
    ----------
    system:
        The nominal :class:`~gpsafe.systems.ControlAffineSystem` (what the controller knows);
        its input box must be finite.
    blocks:
        Constraint blocks and modifiers (:mod:`gpsafe.control.composition.blocks`). At most one may be a *law
        block* (a ``law(ctx) -> (u, diagnostics)`` method, e.g. the Chapter 3 tracking laws of
        :mod:`gpsafe.control.methods.adaptive_tracking`): its law, a function of the whole context
        (state, time, posteriors, controller state), is the reference, and a law block may stand
        alone (the program is then the input box: ``u = sat(law)``).
    reference:
        ``reference(t, x) -> u_ref``, another :class:`SafeController` (e.g. the CLF-QP reference of
        Chapter 6), or ``None`` (``u_ref = 0``).  Written in generic arithmetic (numbers and CasADi
        symbols) it is compiled with the step and runs in the C++ episode and generated C too; a
        plain Python callable of numbers (numpy, ``if``) runs in the Python loop only, and asking
        for the compiled policy then says so.
        With the default tracking cost the program is ``min ‖u − u_ref‖²``.
    cost:
        ``None`` (tracking) or a :class:`~gpsafe.control.composition.laws.QuadraticCost` over ``w = [u; δ]``.
    goal:
        :class:`~gpsafe.control.composition.laws.Goal` of the hybrid law (status ``hybrid`` inside).
    backup:
        Backup law ``backup(x) -> u`` in generic arithmetic (e.g.
        :class:`~gpsafe.control.composition.laws.BrakingLaw`): applied when the program is infeasible (status
        ``infeasible-fallback``) or unverified.  ``None``: the least-violation relaxation (``relaxed``).
    fault_time:
        Fault detection time: the fault-tolerance terms (:class:`~gpsafe.control.composition.blocks.BiasMargin`)
        are on for ``t ≥ fault_time`` (``-inf``: from the start; ``None``: only after :meth:`detect`).
    fault_time_tol:
        Absolute tolerance of that comparison (for detection times on the sampling grid).
    input_scale:
        ``s`` (scalar or one per input); default ``max |u bound|``.
    params:
        Extra parameters of the barriers/CLF (e.g. ``PlantModels.objective_params``).
    cone_diagnostics:
        Report Theorem 6.4.1 / Lemmas 6.4.2–6.4.3 for every cone in the Python step (slower).
    learning:
        Online learning (:class:`~gpsafe.control.composition.online.OnlineResiduals`): points added each
        interval, by :meth:`observe` in the Python loop (``simulate(..., learner=ctrl)``) and by
        the C++ episode (:meth:`native_episode_args`).

    Notes
    -----
    Threading: a controller holds its step buffers and filter, so it is one controller per thread
    (a concurrent :meth:`step` gets the filter's ``RuntimeError``, never another thread's input).
    """

    @interrupt_safe  # CasADi graph building: a Ctrl-C there is never lost
    def __init__(
        self,
        system: Any,
        blocks: Sequence[Block],
        *,
        reference: Callable[[Any, Any], Any] | SafeController | None = None,
        cost: QuadraticCost | None = None,
        goal: Goal | None = None,
        backup: Callable[[Any], Any] | None = None,
        fault_time: float | None = None,
        fault_time_tol: float = 0.0,
        input_scale: float | Sequence[float] | None = None,
        params: Any = None,
        solver: str = "ipm",
        tol: Tolerances | None = None,
        cone_diagnostics: bool = False,
        name: str = "safe",
        method: str | None = None,
        settings: dict[str, Any] | None = None,
        learning: Any = None,
    ) -> None:
        from gpsafe.systems.control_affine import ControlAffineSystem

        if not isinstance(system, ControlAffineSystem):
            raise TypeError(f"system must be a ControlAffineSystem, got {type(system).__name__}")
        self.system = system
        self.n, self.m = system.n, system.m
        self.name = name
        self.method = method or name
        self.settings = dict(settings or {})
        bounds = np.asarray(system.u_bounds, dtype=float)
        if not np.isfinite(bounds).all():
            raise ValueError("a safe controller needs finite input bounds (set them on the system)")
        self.lb, self.ub = bounds[:, 0].copy(), bounds[:, 1].copy()
        if input_scale is None:
            scale = np.full(self.m, float(np.abs(bounds).max()) or 1.0)
        else:
            scale = np.broadcast_to(np.asarray(input_scale, dtype=float), (self.m,)).copy()
        if not (np.isfinite(scale).all() and (scale > 0).all()):
            raise ValueError(f"input_scale must be finite and > 0, got {input_scale!r}")
        self.scale = scale
        self.blocks = list(blocks)
        for b in self.blocks:
            if not isinstance(b, Block):
                raise TypeError(f"blocks must be Block instances, got {type(b).__name__}")
        self.constraints = [b for b in self.blocks if not isinstance(b, Modifier)]
        self.modifiers = [b for b in self.blocks if isinstance(b, Modifier)]
        names = [c.name for b in self.constraints for c in b.constraints()]
        laws = [b for b in self.blocks if callable(getattr(b, "law", None))]
        if len(laws) > 1:
            raise ValueError(f"one law block per controller, got {[b.name for b in laws]}")
        #: the block whose ``law(ctx)`` is the reference (a tracking law of its context), or None
        self.law = laws[0] if laws else None
        if not names and self.law is None:
            raise ValueError("a safe controller needs at least one constraint block (or a law block)")
        if self.law is not None and (reference is not None or cost is not None):
            raise ValueError(
                "a controller with a law block takes no reference or cost: the law is its reference"
            )
        for mod in self.modifiers:
            if not any(b.name == mod.on for b in self.constraints):
                raise ValueError(f"modifier {mod.name!r} acts on unknown block {mod.on!r}")
        if reference is not None and not callable(reference) and not isinstance(reference, SafeController):
            raise TypeError("reference must be callable: reference(t, x) -> u_ref (or a SafeController)")
        self.reference = reference
        if goal is not None and not isinstance(goal, Goal):
            raise TypeError(f"goal must be a Goal, got {type(goal).__name__}")
        self.goal = goal
        self.backup = backup
        self.cost = cost
        if fault_time is not None and (isinstance(fault_time, (bool, str)) or math.isnan(float(fault_time))):
            raise ValueError(
                f"fault_time must be a number (the detection time in seconds, or ±inf) or None, got {fault_time!r}"
            )
        self.fault_time = math.inf if fault_time is None else float(fault_time)
        if not (math.isfinite(fault_time_tol) and fault_time_tol >= 0):
            raise ValueError(f"fault_time_tol must be finite and >= 0, got {fault_time_tol!r}")
        self.fault_time_tol = float(fault_time_tol)

        # -- what the blocks read: barriers (one compiled term function) and learners ---------------
        hocbfs: list[HOCBF] = []
        clfs: list[CLF] = []
        for b in self.blocks:
            for obj in b.barriers():
                group = clfs if isinstance(obj, CLF) else hocbfs
                if not any(o is obj for o in group):
                    group.append(obj)
        if len(clfs) > 1:
            raise ValueError("one CLF per controller")
        self.barriers = hocbfs
        self.clf = clfs[0] if clfs else None
        #: barrier families (:class:`~gpsafe.barriers.HOCBFFamily`): their data are run-time values
        self.families: list[HOCBFFamily] = []
        for b in self.blocks:
            for fam in b.families():
                if not any(f is fam for f in self.families):
                    self.families.append(fam)
        taken = [o.name for o in hocbfs] + ([self.clf.name] if self.clf is not None else [])
        for fam in self.families:
            if fam.name in taken:
                raise ValueError(f"two barriers/families share the name {fam.name!r}")
            taken.append(fam.name)
        self.terms = (
            compile_terms(system, hocbfs, self.clf, params=params, name=f"{name}_terms")
            if hocbfs or clfs or self.families
            else None
        )
        learners: list[Learner] = []
        for b in self.blocks:
            for gp in b.gps():
                if not any(lr.gp is gp for lr in learners):
                    learners.append(learner_of(gp))
                    _check_gp_inputs(gp, system.n, getattr(b, "name", type(b).__name__))
        if isinstance(reference, SafeController):
            for lr in reference.learners:
                if not any(o.gp is lr.gp for o in learners):
                    learners.append(lr)
            if reference.state_names:
                raise ValueError("a reference controller with state is not supported")
        self.learners = tuple(learners)
        self.native = all(lr.native for lr in self.learners)
        state0: dict[str, float] = {}
        for b in self.blocks:
            state0.update(getattr(b, "state_vars", lambda: {})())
        self.online = learning
        if learning is not None:
            for gp, _ in learning.targets:
                if not any(lr.gp is gp for lr in learners):
                    raise ValueError("online learning of a GP the controller does not use")
            state0.update(learning.state_vars(self.n))
        self.state_names = tuple(state0)
        self.s0 = np.array(list(state0.values()), dtype=float)
        self.s = self.s0.copy()
        self._warned: set[str] = set()  # what check_state warned of in this episode (once each)
        self._singular_idx: list[tuple[HOCBF, int, int, slice]] | None = None
        knobs = ["fault_time", "fault_time_tol"]
        values = [np.array([_finite_time(self.fault_time), self.fault_time_tol])]
        #: where each family's data sit in ``k`` (row-major ``(k, d)``)
        self._family_slices: dict[str, tuple[slice, tuple[int, int]]] = {}
        for fam in self.families:
            o = len(knobs)
            knobs += [f"{fam.name}[{i},{j}]" for i in range(fam.k) for j in range(fam.d)]
            values.append(fam.data.reshape(-1))
            self._family_slices[fam.name] = (slice(o, len(knobs)), (fam.k, fam.d))
        self.knob_names = tuple(knobs)
        self.k = np.concatenate(values)

        # -- the program --------------------------------------------------------------------------
        slacks = []
        for b in self.blocks:
            for sl in b.slacks():
                if not any(o.name == sl.name for o in slacks):
                    slacks.append(sl)
        progs = [c for b in self.constraints for c in b.constraints()]
        s = self.scale
        if cost is not None:
            nw = self.m + len(slacks)
            if cost.H.shape != (nw, nw):
                raise ValueError(f"H must be {nw}x{nw} (w = [u; delta]), got {cost.H.shape}")
        if backup is not None and not callable(backup):
            raise TypeError("backup must be callable: backup(x) -> u")
        self.filter = SafetyFilter(
            self.m,
            progs,
            (self.lb / s, self.ub / s),
            slacks=[type(sl)(sl.name, sl.weight / float(s.max()) ** 2) for sl in slacks]
            if cost is None
            else slacks,
            cost="tracking" if cost is None else "quadratic",
            solver=solver,
            tol=tol,
            fallback="backup" if backup is not None else "relax",
            backup=self._backup_value if backup is not None else None,
            diagnostics=cone_diagnostics and any(isinstance(c, ConeConstraint) for c in progs),
            name=_program_name(
                self.m,
                _structure(progs, slacks),
                cost is None,
                solver,
                tol,
                backup is not None,
                cone_diagnostics,
            ),
        )
        if cost is not None:
            S = np.diag(np.concatenate([s, np.ones(len(slacks))]))
            self.filter.set("H", S @ cost.H @ S)
        self.n_hard = len(self.filter.rows) + len(self.filter.cones)
        self._build()
        self.last: FilterResult | None = None

    # ------------------------------------------------------------------ build
    def _build(self) -> None:
        ctx = StepContext(
            self.system, self.learners, self.terms, self.state_names, self.knob_names, (self.lb, self.ub)
        )
        self.ctx = ctx
        m, s = self.m, ca.DM(self.scale)
        r = ca.SX.sym("r", m)
        ctx.u_ref = r
        data: dict[str, dict[str, Any]] = {}
        for b in self.constraints:
            out = b.write(ctx)
            expected = {c.name for c in b.constraints()}
            if set(out) != expected:
                raise ValueError(f"block {b.name!r} wrote {sorted(out)}, declared {sorted(expected)}")
            for cname, d in out.items():
                d["block"] = b.name
                data[cname] = d
        ctx.rows = data
        for mod in self.modifiers:
            for cname, d in data.items():
                if d["block"] == mod.on:
                    data[cname] = mod.modify(ctx, cname, d)
        F = self.filter
        vals: dict[str, Any] = {}
        diag: dict[str, Any] = {}
        for cname, d in data.items():
            vals[f"{cname}.a"] = d["a"]
            vals[f"{cname}.b"] = ca.vec(d["b"]) * s
            if f"{cname}.M" in F.param_names:
                vals[f"{cname}.M"] = d["M"] * ca.repmat(s.T, d["M"].shape[0], 1)
                vals[f"{cname}.c"] = d["c"]
            diag.update(d.get("diag", {}))
        # a law block's law(ctx) -> (u, diagnostics), of x, t, g, s, replaces the reference input r
        u_ref = r
        if self.law is not None:
            u_law, law_diag = self.law.law(ctx)
            u_ref = ca.vec(ca.SX(u_law))
            if u_ref.numel() != m:
                raise ValueError(
                    f"the law of block {self.law.name!r} gives {u_ref.numel()} inputs, expected {m}"
                )
            diag.update(law_diag)
        if self.cost is None:
            vals["u_ref"] = u_ref / s
        else:
            T = self.terms
            zsym = ca.vertcat(self.system.x, T.params.symbols) if T is not None else self.system.x
            Ffn = ca.Function("F", [zsym], [self.cost.F_expr(F.n_w)])
            z = ca.vertcat(ctx.x, ca.DM(T.z[T.n_x :])) if T is not None else ctx.x
            Fx = Ffn(z)
            vals["F"] = Fx * ca.DM(np.concatenate([self.scale, np.ones(F.n_slack)]))
        _refuse_constant_overflow(F, vals)
        p = F.pack_symbolic(vals)
        if self.backup is not None:
            try:
                bk = ca.vec(ca.SX(self.backup(ctx.x)))
            except Exception as exc:
                raise TypeError(
                    f"the backup law {self.backup!r} must accept CasADi symbols (generic arithmetic): {exc}"
                ) from exc
            if bk.numel() != m:
                raise ValueError(f"the backup law gives {bk.numel()} inputs, expected {m}")
            bk = bk / s
        else:
            bk = ca.SX.zeros(m)
        inside = ca.SX(0.0) if self.goal is None else ca.if_else(self.goal.inside(ctx.x), 1.0, 0.0)
        # diagnostics known before the solve
        pre_diag: list[tuple[str, Any]] = []
        single = len(self.barriers) == 1
        for bar in self.barriers:
            beta = ctx.term(f"{bar.name}.beta")
            for i in range(beta.numel()):
                pre_diag.append((f"beta_{i}" if single else f"{bar.name}.beta_{i}", beta[i]))
        for fam in self.families:  # one vector per level: entry i is member i's
            fbeta = ctx.family_terms(fam)[1]
            for i in range(fam.r):
                pre_diag.append((f"{fam.name}.beta_{i}", ca.vec(fbeta[i, :])))
        if self.cost is None:
            uref_diag = ca.fmin(ca.fmax(u_ref, ca.DM(self.lb)), ca.DM(self.ub))
        else:
            Hu = self.cost.H[:m, :m]
            uref_diag = -ca.mtimes(ca.DM(np.linalg.inv(Hu)), Fx[:m])
        pre_diag.append(("u_ref", uref_diag))
        pre_diag.append(("fault_active", ctx.fault_active))
        pre_diag += list(diag.items())
        pre_sx = [_as_sx(v) for _, v in pre_diag]
        self._pre_layout = [(k, v.numel()) for (k, _), v in zip(pre_diag, pre_sx, strict=True)]
        dpre = ca.densify(ca.vertcat(*[ca.vec(v) for v in pre_sx]))
        bk, inside = ca.densify(bk), ca.densify(ca.SX(inside))
        self._pre = ca.Function(
            f"{self.filter.name}_pre",
            [*ctx.inputs, r],
            [p, bk, inside, dpre],
            ["x", "t", "g", "s", "k", "r"],
            ["p", "backup", "inside", "diag"],
        )
        # the same with check_state's [min h, any barrier singular] on the same terms (shared nodes:
        # the state check costs nothing beside the pre function; hundreds of barriers evaluated once)
        self._pre_checked = None
        if self.terms is not None and (self.barriers or self.families):
            parts = [
                (
                    ctx.term(f"{bar.name}.beta")[0],
                    ctx.term(f"{bar.name}.a")[0],
                    ca.sum1(ca.fabs(ctx.term(f"{bar.name}.b"))),
                    ctx.term(f"{bar.name}.Lf_beta")[0],
                )
                for bar in self.barriers
            ]
            for fam in self.families:  # the members' terms the rows use (built once per context)
                h, _, a, b, lf_beta = ctx.family_terms(fam)
                parts.append((ca.vec(h), ca.vec(a), ca.sum1(ca.fabs(b)).T, ca.vec(lf_beta)))
            self._pre_checked = ca.Function(
                f"{self.filter.name}_pre_checked",
                [*ctx.inputs, r],
                [p, bk, inside, dpre, self._state_check_expr(parts)],
            )
        # -- post: the input, the solve-dependent diagnostics, the next state -----------------------
        us = ca.SX.sym("u_s", m)
        st = ca.SX.sym("status")
        mg = ca.SX.sym("margins", len(F.margin_names))
        dp = ca.SX.sym("dpre", dpre.numel())
        sat = lambda v: ca.fmin(ca.fmax(v, ca.DM(self.lb)), ca.DM(self.ub))  # noqa: E731
        u_prog = us * s
        if self.goal is not None:
            u = ca.if_else(inside > 0, sat(self.goal.law(ctx.x)), u_prog)
            status = ca.if_else(inside > 0, _HYBRID, st)
        else:
            u, status = u_prog, st
        nan = ca.DM(math.nan)
        hyb = inside > 0
        fallback = ca.SX(math.nan)  # the ``fallback`` code of each status (gpsafe.Status.fallback)
        for code in reversed(Status):
            fallback = ca.if_else(status == code.code, code.fallback, fallback)
        post_diag: list[tuple[str, Any]] = [
            ("status", status),
            ("feasible", ca.if_else(hyb, nan, ca.if_else(st == 0, 1.0, 0.0))),
            ("fallback", fallback),
            # without hard constraints (a law block alone) the margin is the input box's
            ("margin", ca.if_else(hyb, nan, ca.mmin(mg[: self.n_hard] if self.n_hard else mg))),
        ]
        if self.n_hard:  # one vector operation, split by name (k rows: not k if_else calls)
            hard = ca.vertsplit(ca.if_else(hyb, nan * ca.DM.ones(self.n_hard), mg[: self.n_hard]))
            for nm, v in zip(F.margin_names[: self.n_hard], hard, strict=True):
                post_diag.append((f"margin_{nm}", v))
        sl = ca.SX.sym("slack", F.n_slack)
        if F.n_slack:
            post_diag.append(("slack", ca.if_else(hyb, nan, sl[0])))
        next_state = dict(
            zip(self.state_names, [ctx.s[i] for i in range(len(self.state_names))], strict=True)
        )
        for b in self.blocks:
            upd = getattr(b, "next_state", None)
            if upd is not None:
                next_state.update(upd(ctx, u))
        self._learn_fn = None
        if self.online is not None:
            next_state.update(self.online.next_state(ctx))
            u_prev = ca.SX.sym("u_prev", m)
            flags, points = self.online.learn(ctx, self.terms, u_prev)
            self._learn_fn = ca.Function(
                f"{self.filter.name}_learn_k",
                [ctx.x, ctx.t, ctx.s, ctx.k, u_prev],
                [ca.densify(flags), ca.densify(points)],
                ["x", "t", "s", "k", "u_prev"],
                ["flags", "points"],
            )
        s_next = ca.vertcat(*next_state.values()) if next_state else ca.SX(0, 1)
        post_sx = [_as_sx(v) for _, v in post_diag]
        self._post_layout = [(k, v.numel()) for (k, _), v in zip(post_diag, post_sx, strict=True)]
        dpost = ca.densify(ca.vertcat(*[ca.vec(v) for v in post_sx]))
        u, s_next = ca.densify(u), ca.densify(s_next)
        self._post = ca.Function(
            f"{self.filter.name}_post",
            [*ctx.inputs, r, dp, us, sl, st, mg],
            [u, ca.vertcat(dp, dpost), s_next],
            ["x", "t", "g", "s", "k", "r", "dpre", "u_s", "slack", "status", "margins"],
            ["u", "diag", "s_next"],
        )
        self.diagnostic_names = tuple(
            nm for key, n in self._pre_layout + self._post_layout for nm in _vector_names(key, n)
        )
        self._ref_fn = None
        #: why the reference has no compiled form (a plain Python callable), else None
        self._ref_numeric: str | None = None
        if self.reference is not None and not isinstance(self.reference, SafeController):
            self._ref_fn = self._reference_function()
        self._pre_buffers()

    def _reference_function(self) -> ca.Function | None:
        """The reference compiled on CasADi symbols, or None for a plain Python callable (it is then
        called with numbers, in the Python loop only; :attr:`_ref_numeric` says why)."""
        x, t = ca.SX.sym("x", self.n), ca.SX.sym("t")
        try:
            r = self.reference(t, x)  # type: ignore[misc]
            r = ca.vec(ca.SX(r)) if not isinstance(r, ca.SX) else ca.vec(r)
        except Exception as exc:  # any failure on symbols: a numbers-only callable
            first_line = (str(exc).strip().splitlines() or [""])[0]  # CasADi's messages run on
            self._ref_numeric = f"{type(exc).__name__}: {first_line}"
            return None
        if r.numel() != self.m:
            raise ValueError(f"the reference gives {r.numel()} inputs, expected {self.m}")
        return ca.Function(f"{self.filter.name}_reference", [x, t], [r])

    def _pre_buffers(self) -> None:
        """Numeric evaluation on preallocated arrays (no per-call argument conversion)."""
        F = self.filter
        n_s, n_k = len(self.state_names), len(self.knob_names)
        self._xin = np.zeros(self.n)
        self._tin = np.zeros(1)
        self._gin = np.zeros(self.ctx.G)
        self._sin = np.zeros(n_s)
        self._kin = np.zeros(n_k)
        self._rin = np.zeros(self.m)
        self._bk = np.zeros(self.m)
        self._inside = np.zeros(1)
        self._dpre = np.zeros(sum(n for _, n in self._pre_layout))
        ins = (self._xin, self._tin, self._gin, self._sin, self._kin, self._rin)
        self._pre_buf, self._pre_go = _buffer(self._pre, ins, (F.p, self._bk, self._inside, self._dpre))
        self._pre_check_out = np.zeros(self._pre_checked.size1_out(4) if self._pre_checked is not None else 2)
        if self._pre_checked is not None:
            self._prec_buf, self._prec_go = _buffer(
                self._pre_checked, ins, (F.p, self._bk, self._inside, self._dpre, self._pre_check_out)
            )
        self._us = np.zeros(self.m)
        self._sl = np.zeros(F.n_slack)
        self._code = np.zeros(1)
        self._mg = np.zeros(len(F.margin_names))
        self._u = np.zeros(self.m)
        self._dvec = np.zeros(self._dpre.size + sum(n for _, n in self._post_layout))
        self._snext = np.zeros(n_s)
        self._post_buf, self._post_go = _buffer(
            self._post,
            (*ins, self._dpre, self._us, self._sl, self._code, self._mg),
            (self._u, self._dvec, self._snext),
        )
        if self._ref_fn is not None:
            self._ref_out = np.zeros(self.m)
            self._ref_buf, self._ref_go = _buffer(self._ref_fn, (self._xin, self._tin), (self._ref_out,))

    # ------------------------------------------------------------------ controller protocol
    def reset(self) -> None:
        """Start an episode: initial controller state; the detection time as configured."""
        self.s = self.s0.copy()
        self.k[0] = _finite_time(self.fault_time)
        self.last = None
        self._warned = set()
        if isinstance(self.reference, SafeController):
            self.reference.reset()
        if self.online is not None:
            self.online.reset()

    def observe(self, t: float, x: np.ndarray, u_applied: np.ndarray, x_next: np.ndarray, dt: float) -> None:
        """Learner hook (``simulate(..., learner=ctrl)``): with online learning, the ``learn``
        Function at the start of the next step (``x_next``, ``t + dt``, the applied input) — what
        the C++ episode evaluates before that step's posteriors."""
        if self._learn_fn is None:
            return
        flags, points = self._learn_fn(x_next, t + dt, self.s, self.k, u_applied)
        self.online.add(self, np.asarray(flags, dtype=float).ravel(), np.asarray(points, dtype=float).ravel())

    def set_run_values(self, **values: Any) -> None:
        """Set run-time values by name — ``fault_time`` (the detection time; ``None``: only after
        :meth:`detect`, ``-inf``: from the start), ``fault_time_tol``, and the data of each barrier
        family by the family's name (a ``(k, d)`` array, finite, of the shape it was built with) —
        for the Python step and the C++ episode alike (both read ``k``); no rebuild."""
        known = ["fault_time", "fault_time_tol", *self._family_slices]
        unknown = set(values) - set(known)
        if unknown:
            raise KeyError(f"unknown run-time value(s) {sorted(unknown)}; known: {', '.join(known)}")
        checked = {
            fname: family_data(values[fname], f"run-time value {fname!r} (barrier family data)", shape)
            for fname, (_, shape) in self._family_slices.items()
            if fname in values
        }  # every family checked before anything is written
        if "fault_time" in values:
            ft = values["fault_time"]
            if ft is not None and (
                isinstance(ft, (bool, str)) or not isinstance(ft, (int, float, np.number))
            ):
                raise ValueError(f"fault_time must be a number (or ±inf) or None, got {ft!r}")
            if ft is not None and math.isnan(float(ft)):
                raise ValueError("fault_time must not be NaN")
            self.fault_time = math.inf if ft is None else float(ft)
            self.k[0] = _finite_time(self.fault_time)
            self.settings["detection_time"] = self.fault_time
        if "fault_time_tol" in values:
            tol = values["fault_time_tol"]
            if (
                isinstance(tol, bool)
                or not isinstance(tol, (int, float, np.number))
                or not (math.isfinite(tol) and tol >= 0)
            ):
                raise ValueError(f"fault_time_tol must be finite and >= 0, got {tol!r}")
            self.fault_time_tol = float(tol)
            self.k[1] = self.fault_time_tol
        for fname, arr in checked.items():
            self.k[self._family_slices[fname][0]] = arr.reshape(-1)

    def run_value(self, name: str) -> Any:
        """The current run-time value ``name`` (see :meth:`set_run_values`); a family's data as a
        ``(k, d)`` copy."""
        if name in self._family_slices:
            sl, shape = self._family_slices[name]
            return self.k[sl].reshape(shape).copy()
        if name == "fault_time":
            return self.fault_time
        if name == "fault_time_tol":
            return self.fault_time_tol
        raise KeyError(
            f"unknown run-time value {name!r}; known: fault_time, fault_time_tol, {', '.join(self._family_slices)}"
        )

    def detect(self, t: float) -> None:
        """Report a fault detection at ``t`` (Algorithm 4.1): the FT terms apply from now on."""
        if not math.isfinite(t):
            raise ValueError(f"detection time must be finite, got {t!r}")
        self.k[0] = min(self.k[0], float(t))

    def fault_detected(self, t: float) -> bool:
        """Whether the fault-tolerance terms are on at ``t`` (detection time reached or reported)."""
        return bool(t >= self.k[0] - self.k[1])

    def posterior_input(self, x: np.ndarray) -> np.ndarray:
        """The ``g`` input at ``x``: every learner's posterior, as the native episode stacks it."""
        parts = []
        for lr in self.learners:
            mean, cov = lr.posterior(x)
            parts += [mean.reshape(-1), cov.reshape(-1, order="F")]
        return np.concatenate(parts) if parts else np.zeros(0)

    def reference_value(self, t: float, x: np.ndarray) -> np.ndarray:
        """``u_ref`` at ``(t, x)`` (numbers)."""
        if self.reference is None:
            return np.zeros(self.m)
        if isinstance(self.reference, SafeController):
            return np.asarray(self.reference.step(t, x).u, dtype=float)
        if self._ref_fn is None:
            try:
                r = np.asarray(self.reference(float(t), np.array(x, dtype=float)), dtype=float).reshape(-1)
            except (TypeError, ValueError) as exc:
                raise ValueError(
                    f"the reference {self.reference!r} must return {self.m} numbers at t = {t:g}: {exc}"
                ) from exc
            if r.size != self.m:
                raise ValueError(f"the reference gives {r.size} inputs, expected {self.m}")
        else:
            self._xin[:] = x
            self._tin[0] = t
            self._ref_go()
            r = self._ref_out
        if not np.isfinite(r).all():
            raise ValueError(f"the reference returned {r} at t = {t:g}; expected {self.m} finite values")
        return r

    def step(self, t: float, x: Any, u_ref: Any = None) -> ControlOutput:
        """One control step (see the module doc); ``ValueError`` for a non-finite state.

        ``u_ref`` (``m`` finite values) replaces the ``reference`` for this step (tracking cost
        only: with a cost or a law block the reference is not an input)."""
        xv = real_vector(x, self.n, "state")
        t = real_seconds(t, "t")
        if not np.isfinite(xv).all() or not math.isfinite(t):
            raise ValueError(f"non-finite state or time (t = {t!r}, x = {xv}): no input computed")
        if u_ref is not None:
            if self.cost is not None or self.law is not None:
                raise ValueError(
                    "u_ref is not an input of this controller (its cost or law is the reference)"
                )
            rv = real_vector(u_ref, self.m, "u_ref")
            if not np.isfinite(rv).all():
                raise ValueError(f"u_ref must be {self.m} finite values, got {u_ref!r}")
        self._xin[:] = xv
        self._tin[0] = t
        self._gin[:] = self.posterior_input(xv)
        self._sin[:] = self.s
        self._kin[:] = self.k
        self._rin[:] = self.reference_value(t, xv) if u_ref is None else rv
        self.pre_and_check(xv)
        F = self.filter
        if self._inside[0] > 0:
            res = None
            self._us[:] = 0.0
            self._sl[:] = 0.0
            self._code[0] = math.nan
            self._mg[:] = math.nan
        else:
            res = F.solve(state=xv)
            self.last = res
            self._us[:] = res.u
            self._sl[:] = res.slack
            self._code[0] = res.status.code
            self._mg[:] = res.margins
        self._post_go()
        u = self._u.copy()
        dvec = self._dvec
        self.s = self._snext.copy()
        diag: dict[str, Any] = {}
        o = 0
        for key, n in self._pre_layout + self._post_layout:
            diag[key] = float(dvec[o]) if n == 1 and key != "u_ref" else dvec[o : o + n].copy()
            o += n
        if res is not None:
            diag["solve_time"] = res.solve_time
            if res.diagnostics:
                d = res.diagnostics[0]
                diag["thm641"] = float(d.theorem_6_4_1)
                diag["lemma642"] = d.lemma_6_4_2_value
                diag["lemma643_zeta"] = d.zeta
        return ControlOutput(u, diag)

    def check_state(self, x: np.ndarray) -> None:
        """Warn (``RuntimeWarning``, once per episode and barrier) when the state of the episode's
        first step is already unsafe (``h(x) < 0``: no filter can promise safety from there), and
        when a barrier is singular at ``x`` *where its constraint needs the input*: its input
        coefficient ``b(x) = L_g L_f^{r-1} h`` is 0 to rounding (no input in the box changes
        ``a + b u`` beyond rounding) while ``a = L_f β_{r-1} + α_r(β_{r-1})`` is violated or active
        (``a ≤ ε (|L_f β_{r-1}| + |α_r(β_{r-1})|)``, ``ε`` the filter's feasibility tolerance: relative
        to the size of the row's own terms): the filter cannot act there although it must.  A
        singular state where the constraint holds for every input (``b = −2v = 0`` of a speed limit
        ``v_max² − v²`` at rest, ``h`` at its maximum) is no concern and does not warn."""
        if self.terms is None or not (self.barriers or self.families):
            return
        if self._singular_idx is None:
            self._build_state_check()
        T = self.terms
        T.z[: T.n_x] = x
        self._check_go()  # one compiled call: [min h, any flag, each barrier's flag] (about a µs)
        first = "first" not in self._warned
        if not (first and self._check_out[0] < 0) and self._check_out[1] == 0.0:
            self._warned.add("first")
            return
        out = T.trigger()  # the terms themselves, only to word the warning
        for fam in self.families:
            self._warn_family(fam, x, first)
        self._warned.add("first")
        for i, (bar, ih, ia, sb) in enumerate(self._singular_idx):
            if first and out[ih] < 0:
                warnings.warn(
                    f"barrier {bar.name!r}: the state {x.tolist()} is already unsafe at the first step "
                    f"(h = {out[ih]:.6g} < 0); the filter steers back, but safety from this state is not guaranteed",
                    RuntimeWarning,
                    stacklevel=user_stacklevel(),
                )
            if self._check_out[2 + i] and f"singular:{bar.name}" not in self._warned:
                self._warned.add(f"singular:{bar.name}")
                warnings.warn(
                    f"barrier {bar.name!r} is singular at x = {x.tolist()} where its constraint needs the "
                    f"input: its input coefficient b = L_g L_f^{bar.r - 1} h is {out[sb].tolist()}, so no "
                    f"input changes a + b u, and a = {out[ia]:.6g}: the constraint is violated or active, "
                    "and the filter cannot act on it here",
                    RuntimeWarning,
                    stacklevel=user_stacklevel(),
                )

    def _warn_family(self, fam: HOCBFFamily, x: np.ndarray, first: bool) -> None:
        """:meth:`check_state`'s warnings for the members of a barrier family (at its current data;
        the singular flags are the compiled check's, after the single barriers')."""
        sl, (k, d) = self._family_slices[fam.name]
        h, _, a, b, _ = (
            np.asarray(v, dtype=float)
            for v in fam.mapped(np.tile(x.reshape(-1, 1), (1, k)), self.k[sl].reshape(k, d).T)
        )
        o = 2 + len(self._singular_idx or [])
        for f in self.families:
            if f is fam:
                break
            o += f.k
        for i, name in enumerate(fam.member_names):
            if first and h[0, i] < 0:
                warnings.warn(
                    f"barrier {name!r}: the state {x.tolist()} is already unsafe at the first step "
                    f"(h = {h[0, i]:.6g} < 0); the filter steers back, but safety from this state is not guaranteed",
                    RuntimeWarning,
                    stacklevel=user_stacklevel(),
                )
            if self._check_out[o + i] and f"singular:{name}" not in self._warned:
                self._warned.add(f"singular:{name}")
                warnings.warn(
                    f"barrier {name!r} is singular at x = {x.tolist()} where its constraint needs the "
                    f"input: its input coefficient b = L_g L_f^{fam.r - 1} h is {b[:, i].tolist()}, so no "
                    f"input changes a + b u, and a = {a[0, i]:.6g}: the constraint is violated or active, "
                    "and the filter cannot act on it here",
                    RuntimeWarning,
                    stacklevel=user_stacklevel(),
                )

    def pre_and_check(self, x: np.ndarray) -> None:
        """The pre function on the step's input buffers (``x`` already in them) and
        :meth:`check_state`'s test in the same compiled call; :meth:`check_state` itself (its own
        evaluation, the warnings' wording) runs only when there is something to warn about."""
        if self._pre_checked is None:
            self.check_state(x)
            self._pre_go()
            return
        self._prec_go()
        hmin, singular = self._pre_check_out[:2].tolist()
        if singular != 0.0 or (hmin < 0.0 and "first" not in self._warned):
            self.check_state(x)
        else:
            self._warned.add("first")

    def _state_check_expr(self, parts: Sequence[tuple[ca.SX, ca.SX, ca.SX, ca.SX]]) -> ca.SX:
        """``[min h, any barrier flagged, each barrier's flag]`` from ``(h, a, Σ|b|, L_f β)`` column
        vectors, one tuple per single barrier or family: what :meth:`check_state` tests — singular
        (``Σ|b| · max|u| <= 64 eps (|a| + Σ|b| · max|u|)``: no input moves ``a + b u`` beyond
        rounding) where the constraint needs the input (``a`` violated or active relative to its
        own terms)."""
        u_scale = float(np.max(np.abs(np.concatenate([self.lb, self.ub]))))
        eps64 = 64 * np.finfo(float).eps
        ftol = self.filter.tol.feasibility
        hs, flags = [], []
        for h, a, bsum, lf_beta in parts:
            hs.append(h)
            effect = bsum * u_scale  # the most u moves a + b u
            singular = effect <= eps64 * (ca.fabs(a) + effect)
            needed = a <= ftol * (ca.fabs(lf_beta) + ca.fabs(a - lf_beta))  # violated or active
            flags.append(ca.logic_and(singular, needed))  # 1.0 or 0.0
        flag = ca.vertcat(*flags)
        return ca.vertcat(ca.mmin(ca.vertcat(*hs)), ca.mmax(flag), flag)

    def _build_state_check(self) -> None:
        """The compiled check of :meth:`check_state` on the terms' packed input ``z`` and the
        run-time values ``k`` (a family's data): the least ``h``, whether any barrier is flagged,
        and each barrier's flag (singular where needed), then each family member's."""
        T = self.terms
        lay = T.layout
        self._singular_idx = [
            (bar, lay[f"{bar.name}.beta"].start, lay[f"{bar.name}.a"].start, lay[f"{bar.name}.b"])
            for bar in self.barriers
        ]
        z = ca.SX.sym("z", T.z.size)
        K = ca.SX.sym("k", self.k.size)
        flat = T.packed(z)
        parts = [
            (
                flat[ih],
                flat[ia],
                ca.sum1(ca.fabs(flat[sb.start : sb.stop])),
                flat[lay[f"{bar.name}.Lf_beta"].start],
            )
            for bar, ih, ia, sb in self._singular_idx
        ]
        for fam in self.families:  # every member at once, at the run-time data in k
            sl, _ = self._family_slices[fam.name]
            h, _, a, b, lf_beta = fam.terms(z[: T.n_x], ca.reshape(K[sl], fam.d, fam.k))
            parts.append((ca.vec(h), ca.vec(a), ca.sum1(ca.fabs(b)).T, ca.vec(lf_beta)))
        out = self._state_check_expr(parts)
        fn = ca.Function(f"{self.filter.name}_state_check", [z, K], [out])
        self._check_out = np.zeros(out.numel())
        self._check_buf, self._check_go = _buffer(fn, (T.z, self.k), (self._check_out,))

    def __call__(self, t: float, x: Any) -> np.ndarray:
        """The input alone (a controller used as a reference law): ``step(t, x).u``."""
        return self.step(t, x).u

    def _backup_value(self, state: Any) -> np.ndarray:
        return self._bk

    # ------------------------------------------------------------------ one description, C++
    def _policy_parts(self, X: ca.MX, T: ca.MX, G: ca.MX, S: ca.MX, K: Any) -> tuple[ca.MX, ca.MX, ca.MX]:
        """``(u, diagnostics, s_next)`` as MX of the episode's inputs (``G``: :attr:`learners`)."""
        if not self.native:
            bad = [type(lr.gp).__name__ for lr in self.learners if not lr.native]
            raise TypeError(
                f"learners {bad} have no C++ posterior: this controller runs in the Python loop only"
            )
        if self.reference is None:
            R = ca.MX.zeros(self.m)
        elif isinstance(self.reference, SafeController):
            inner = self.reference
            G_in = _slice_g(G, self.learners, inner.learners)
            R = inner._policy_parts(X, T, G_in, ca.MX(0, 1), ca.DM(inner.k))[0]
        elif self._ref_fn is None:
            raise TypeError(
                f"the reference {self.reference!r} is a plain Python callable (on CasADi symbols it "
                f"raised {self._ref_numeric}): it runs in the Python loop (step, simulate), but the C++ "
                "episode, generated C and FMUs compile the reference. Write it in generic arithmetic "
                "(numbers and CasADi symbols: ca.fmin/ca.fmax for np.clip, ca.if_else for if), or keep "
                "this controller in the Python loop"
            )
        else:
            R = self._ref_fn(X, T)
        p, bk, _, dpre = self._pre(X, T, G, S, K, R)
        sol = self.filter.symbolic(p, backup=bk if self.filter.backup is not None else None)
        return self._post(X, T, G, S, K, R, dpre, sol["u"], sol["slack"], sol["status"], sol["margins"])

    @property
    def gps(self) -> list[Any]:
        """The GPs to pass to :func:`~gpsafe.sim.episode.run_native_episode` (``gps=``), in order."""
        return [lr.gp for lr in self.learners]

    @property
    def episode_state_names(self) -> tuple[str, ...]:
        """The policy's state: the controller state, then the run-time settings (``setting.*``:
        the detection time and its tolerance) — in the state so one compiled policy serves every
        fault time (a campaign over seeds compiles it once)."""
        return self.state_names + tuple(f"setting.{k}" for k in self.knob_names)

    @property
    def episode_s0(self) -> np.ndarray:
        """Initial policy state: the controller's initial state and the current settings."""
        return np.concatenate([self.s0, self.k])

    def native_episode_args(self) -> dict[str, Any]:
        """Keyword arguments of :func:`gpsafe.sim.episode.run_native_episode` for this controller
        (policy, GPs, diagnostic and state names, initial state, online learning)."""
        out: dict[str, Any] = {
            "policy": self.policy(),
            "gps": self.gps,
            "diagnostic_names": self.diagnostic_names,
            "s0": self.episode_s0,
            "state_names": self.episode_state_names,
        }
        if self._learn_fn is not None:
            ns = len(self.state_names)
            X, T = ca.MX.sym("x", self.n), ca.MX.sym("t")
            S, U = ca.MX.sym("s", ns + len(self.knob_names)), ca.MX.sym("u_prev", self.m)
            flags, points = self._learn_fn(X, T, S[:ns], S[ns:], U)
            out["learn"] = ca.Function(
                f"{self.filter.name}_learn",
                [X, T, S, U],
                [flags, points],
                ["x", "t", "s", "u_prev"],
                ["flags", "points"],
            )
        return out

    @interrupt_safe  # generating and compiling the C policy
    def policy(self, name: str | None = None) -> ca.Function:
        """This controller as ONE CasADi Function for the C++ episode,
        ``(x, t, g, s) -> (u, diagnostics, s_next)``: diagnostics in ``diagnostic_names``
        order, ``s`` the :attr:`episode_state_names` (start from :attr:`episode_s0`).  Parameters
        and GP hyperparameters are read now: rebuild it after changing them (GP data are read
        by the episode at every step)."""
        ns = len(self.state_names)
        X, T = ca.MX.sym("x", self.n), ca.MX.sym("t")
        G = ca.MX.sym("g", self.ctx.G)
        S = ca.MX.sym("s", ns + len(self.knob_names))
        u, diag, s_next = self._policy_parts(X, T, G, S[:ns], S[ns:])
        fname = name or f"{self.filter.name}_policy"
        return ca.Function(
            fname,
            [X, T, G, S],
            [u, diag, ca.vertcat(s_next, S[ns:])],
            ["x", "t", "g", "s"],
            ["u", "diagnostics", "s_next"],
        )

    def describe(self) -> dict[str, Any]:
        """Settings for the trajectory metadata."""
        return {
            "method": self.method,
            "blocks": [b.describe() for b in self.blocks],
            "input_scale": self.scale.tolist(),
            "fault_time": self.fault_time,
            **self.settings,
        }

    def __repr__(self) -> str:
        return f"SafeController({self.method!r}, blocks={[type(b).__name__ for b in self.blocks]})"


def _check_gp_inputs(gp: Any, n: int, block: str) -> None:
    """A GP is evaluated at the state: one trained on another number of inputs is refused at
    construction (not at the first posterior)."""
    d = getattr(gp, "n_features_in_", None)
    if d is not None and int(d) != n:
        raise ValueError(
            f"the GP of block {block!r} ({type(gp).__name__}) was fitted on {int(d)} inputs, but it is "
            f"evaluated at the state, which has n = {n} entries: fit it on states (X of shape (N, {n}))"
        )


def _finite_time(t: float) -> float:
    """A detection time as a finite number (the episode state must be finite): ``±inf`` (never /
    from the start) become ``±1e300``, which no simulated time reaches."""
    return float(np.clip(t, -1e300, 1e300))


def _structure(progs: Sequence[Any], slacks: Sequence[Any]) -> tuple[Any, ...]:
    """The program's shape without its names (names are not in the generated C): the kind, rows
    and slack index of each constraint, and the number of slacks — so k rows named ``o0 …`` and a
    family's ``obstacle[0] …`` share one compiled library."""
    index = {sl.name: j for j, sl in enumerate(slacks)}
    shape = tuple(
        (type(c).__name__, getattr(c, "rows", None), index.get(getattr(c, "slack", None) or ""))
        for c in progs
    )
    return (shape, len(slacks))


def _as_sx(v: Any) -> ca.SX:
    """``v`` as SX, without a copy when it is one (a step of k rows has thousands of entries)."""
    return v if isinstance(v, ca.SX) else ca.SX(v)


def _program_name(*structure: Any) -> str:
    """The filter's name (it names the generated C): a digest of the program's structure, so two
    controllers with the same program share one compiled library (and its cache entry)."""
    import hashlib

    text = repr([repr(v) for v in structure])
    return "safe_" + hashlib.sha256(text.encode()).hexdigest()[:12]


def _buffer(fn: ca.Function, ins: Sequence[np.ndarray], outs: Sequence[np.ndarray]) -> tuple[Any, Any]:
    buf, go = fn.buffer()
    for i, a in enumerate(ins):
        buf.set_arg(i, memoryview(a))
    for i, a in enumerate(outs):
        buf.set_res(i, memoryview(a))
    return buf, go


def _slice_g(G: ca.MX, have: Sequence[Learner], want: Sequence[Learner]) -> ca.MX:
    """The posterior input of learners ``want`` cut from ``G`` stacked for learners ``have``."""
    segs, o = {}, 0
    for lr in have:
        size = lr.parts + lr.parts**2
        segs[id(lr.gp)] = G[o : o + size]
        o += size
    parts = [segs[id(lr.gp)] for lr in want]
    return ca.vertcat(*parts) if parts else ca.MX(0, 1)
