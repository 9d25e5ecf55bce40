"""The short path: a model and safety functions ``h(x)`` → a filter called as ``u = safe(x, u_ref)``.

:func:`~gpsafe.control.safety_filter` composes the blocks of :mod:`gpsafe.control.composition.blocks`
for one or several barriers (each its own relative degree, class-K functions and GP) into one
:class:`~gpsafe.control.SafeController` and wraps it in a :class:`BarrierFilter`::

    safe = safety_filter(system, {"wall": h1, "obstacle": h2}, method="gp-hocbf", gp={...})
    u = safe(x, u_ref)            # and safe(x, u_ref, t=t) when time matters (fault detection)

The variants are registered methods chosen by name (:func:`short_path_methods`): the nominal HOCBF, the GP-residual rows, the
compound-GP cone, the robust vertices, each with a fault-tolerant ``ft-`` form (the bias margin
``‖b‖ Δu_F^max`` from the detection time on).  The controller stays available as
:attr:`~gpsafe.control.BarrierFilter.controller` (``simulate``, the C++ episode, diagnostics); the low-level path
(blocks, :func:`~gpsafe.control.make`) is unchanged.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from gpsafe._checks import real_seconds, real_vector
from gpsafe.barriers import CLF, HOCBF, HOCBFFamily
from gpsafe.control.composition.blocks import (
    BiasMargin,
    Block,
    CLFRow,
    CompoundGPCone,
    GPResidual,
    HOCBFFamilyRows,
    HOCBFRow,
    RobustVertices,
)
from gpsafe.control.composition.controller import SafeController
from gpsafe.protocols import ControlOutput
from gpsafe.status import Status

_OPTIMAL_CODE = Status.OPTIMAL.code

__all__ = [
    "Barrier",
    "BarrierFamily",
    "BarrierFilter",
    "compose_barriers",
    "safety_filter",
    "short_path_methods",
]


def short_path_methods() -> dict[str, tuple[str, bool]]:
    """Method name -> (what the constraint of each barrier is, fault tolerant), from the registry:
    every method composed per barrier (``hocbf``, ``gp-hocbf``, ``compound-gp-cone``,
    ``robust-hocbf`` and their ``ft-`` forms)."""
    from gpsafe.control.methods.registry import available

    return {n: i.short_path for n, i in available().items() if i.short_path is not None}


@dataclass
class Barrier:
    """One safety function with its own options (overriding :func:`safety_filter`'s for this one).

    ``h`` is an SX of the system state (and parameters) or a callable ``x -> SX``; ``alphas`` the
    class-K functions (one for all levels or one per level, default linear gain 1); ``gp`` the
    fitted GP of this barrier's residual (``gp-hocbf``: any regressor with ``predict``; cones: a
    :class:`~gpsafe.learning.CompoundGP`); ``relative_degree`` overrides the detected one."""

    h: Any
    alphas: Any = None
    gp: Any = None
    relative_degree: int | None = None


@dataclass
class BarrierFamily:
    """k safety functions of one form, ``h(x, θ_i) ≥ 0`` for each row ``θ_i`` of ``data``
    (``(k, d)``: e.g. k disc obstacles ``[c_x, c_y, r]``), compiled once as ONE term function mapped
    over the rows; the rows are run-time values, so moving obstacles need no rebuild::

        obstacles = BarrierFamily(lambda x, c: (x[0] - c[0])**2 + (x[1] - c[1])**2 - c[2]**2, data)
        safe = safety_filter(system, {"obstacle": obstacles}, alphas=[1.0, 2.0])
        safe.set_run_values(obstacle=moved)  # same compiled filter, new centres

    ``h(x, theta)`` returns a scalar SX (``theta``: a column of ``d`` symbols); ``alphas`` and
    ``relative_degree`` as for :class:`Barrier` (one for every member; the relative degree is detected
    at the first row).  Member ``i`` of family ``"obstacle"`` is ``"obstacle[i]"`` in margins and
    :meth:`BarrierFilter.h`.  Methods: ``hocbf`` and ``ft-hocbf``."""

    h: Callable[[Any, Any], Any]
    data: Any
    alphas: Any = None
    relative_degree: int | None = None


def _as_barriers(h: Any) -> dict[str, Barrier | BarrierFamily]:
    if isinstance(h, Mapping):
        items = list(h.items())
    elif isinstance(h, (list, tuple)):
        items = [(f"h{i}" if len(h) > 1 else "h", v) for i, v in enumerate(h)]
    else:
        items = [("h", h)]
    if not items:
        raise ValueError("give at least one safety function h")
    out: dict[str, Barrier | BarrierFamily] = {}
    for name, spec in items:
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"barrier names must be identifiers, got {name!r}")
        if spec is None:
            raise ValueError(f"barrier {name!r}: h is None")
        out[name] = spec if isinstance(spec, (Barrier, BarrierFamily)) else Barrier(spec)
    return out


def _per_barrier(value: Any, names: Sequence[str], what: str) -> dict[str, Any]:
    """``value`` for each barrier: a mapping by name (every name known) or one value for all."""
    if isinstance(value, Mapping):
        unknown = set(value) - set(names)
        if unknown:
            raise KeyError(f"{what} for unknown barrier(s) {sorted(unknown)}; barriers: {list(names)}")
        return {n: value.get(n) for n in names}
    return dict.fromkeys(names, value)


_UNSET: Any = object()  # fault_time not given: -inf (from the start) for the ft- methods


def safety_filter(
    system: Any,
    h: Any,
    method: str = "hocbf",
    *,
    alphas: Any = None,
    gp: Any = None,
    psi: float | None = None,
    psi_f: float | None = None,
    psi_g: float | None = None,
    bound: str = "thesis",
    du_max: float | None = None,
    fault_time: Any = _UNSET,
    true_system: Any = None,
    intervals: Mapping[str, tuple[float, float]] | None = None,
    V: Any = None,
    xi: Any = 1.0,
    reference: Callable[[Any, Any], Any] | None = None,
    backup: Callable[[Any], Any] | None = None,
    params: Any = None,
    solver: str = "ipm",
    name: str = "safe",
) -> BarrierFilter:
    """A safety filter keeping every ``h(x) ≥ 0``: ``u = safe(x, u_ref)`` is the input closest to
    ``u_ref`` inside the input box that satisfies each barrier's constraint.

    Parameters
    ----------
    system:
        The (nominal) :class:`~gpsafe.systems.ControlAffineSystem`, with finite input bounds.
    h:
        A safety function (SX of ``system.x`` or a callable ``x -> SX``), a list of them, or a
        mapping ``name -> h`` (or ``name ->`` :class:`Barrier` for per-barrier options, or
        ``name ->`` :class:`BarrierFamily` for k barriers of one form whose data are run-time
        values). The relative degree of each is detected.
    method:
        A registered method composed per barrier
        (:func:`~gpsafe.control.methods.short_path.short_path_methods`): ``hocbf``,
        ``gp-hocbf`` (``a + μ − ψσ`` of the residual GP, ``psi=`` required),
        ``compound-gp-cone`` (a :class:`~gpsafe.learning.CompoundGP` cone, ``bound="thesis"`` or
        ``"joint"``, ``psi_f=`` and ``psi_g=`` required), ``robust-hocbf`` (``true_system=``,
        ``intervals=``), and their ``ft-`` forms (``du_max=`` the bias bound ``Δu_F^max``,
        ``fault_time=`` the detection time: ``-inf`` from the start (default), ``None`` only after
        :meth:`BarrierFilter.detect`). ``gpsafe.control.make(method, system, h, ...)`` builds the
        same controller.
    alphas, gp:
        Class-K functions and the residual GP: one for all barriers or a mapping by barrier name.
    V, xi:
        Optional CLF ``V(x)`` (with rate ``ξ``): a soft row that makes the filter also converge.
    reference:
        ``reference(t, x) -> u_ref`` in generic arithmetic, used when ``u_ref`` is not passed (and
        by the compiled C++ episode policy); ``None``: ``u_ref = 0``.
    backup:
        Law ``backup(x) -> u`` used when the program is infeasible; ``None``: the least-violation
        relaxation (status ``relaxed``).
    """
    ctrl = compose_barriers(
        system,
        h,
        method,
        alphas=alphas,
        gp=gp,
        psi=psi,
        psi_f=psi_f,
        psi_g=psi_g,
        bound=bound,
        du_max=du_max,
        fault_time=fault_time,
        true_system=true_system,
        intervals=intervals,
        V=V,
        xi=xi,
        reference=reference,
        backup=backup,
        params=params,
        solver=solver,
        name=name,
    )
    return BarrierFilter(ctrl, {b.name: b for b in ctrl.barriers}, params)


def compose_barriers(
    system: Any,
    h: Any,
    method: str,
    *,
    alphas: Any = None,
    gp: Any = None,
    psi: float | None = None,
    psi_f: float | None = None,
    psi_g: float | None = None,
    bound: str = "thesis",
    du_max: float | None = None,
    fault_time: Any = _UNSET,
    true_system: Any = None,
    intervals: Mapping[str, tuple[float, float]] | None = None,
    V: Any = None,
    xi: Any = 1.0,
    reference: Callable[[Any, Any], Any] | None = None,
    backup: Callable[[Any], Any] | None = None,
    params: Any = None,
    solver: str = "ipm",
    name: str | None = None,
) -> SafeController:
    """The :class:`~gpsafe.control.SafeController` of :func:`~gpsafe.control.safety_filter` (one or several
    barriers, each its own block); ``make(method, system, {...})`` comes here too."""
    methods = short_path_methods()
    if method not in methods:
        import difflib

        close = difflib.get_close_matches(method, list(methods), n=2)
        hint = f"; did you mean {' or '.join(close)}?" if close else ""
        raise KeyError(f"unknown method {method!r}{hint} (known: {', '.join(methods)})")
    kind, ft = methods[method]

    specs = _as_barriers(h)
    names = list(specs)
    alpha_of = _per_barrier(alphas, names, "alphas")
    gp_of = _per_barrier(gp, names, "gp")
    if ft:
        if du_max is None:
            raise ValueError(f"{method} needs du_max= (the bound of the actuator bias, Δu_F^max)")
        if isinstance(du_max, bool) or not (isinstance(du_max, (int, float)) and math.isfinite(du_max)):
            raise ValueError(f"du_max must be a finite number >= 0, got {du_max!r}")
        if du_max < 0:
            raise ValueError(f"du_max must be a finite number >= 0, got {du_max!r}")
    elif du_max or fault_time is not _UNSET:
        raise ValueError(f"{method} has no fault terms; use ft-{method} for du_max and fault_time")
    if fault_time is _UNSET:
        fault_time = -math.inf
    if kind != "robust" and (true_system is not None or intervals is not None):
        raise ValueError(f"true_system/intervals are options of robust-hocbf, not of {method}")
    if kind == "residual" and psi is None:
        raise TypeError(f"{method} requires psi= (the multiplier of the residual GP's standard deviation)")
    if kind == "cone" and (psi_f is None or psi_g is None):
        raise TypeError(f"{method} requires psi_f= and psi_g= (the confidence multipliers of the cone)")

    blocks: list[Block] = []
    barriers: dict[str, HOCBF | HOCBFFamily] = {}
    for bname, spec in specs.items():
        al = spec.alphas if spec.alphas is not None else alpha_of[bname]
        if isinstance(spec, BarrierFamily):
            if kind != "nominal":
                raise ValueError(
                    f"barrier family {bname!r}: a BarrierFamily is composed by hocbf and ft-hocbf, not by "
                    f"{method} (give its members as separate barriers for that method)"
                )
            if gp_of[bname] is not None:
                raise ValueError(f"{method} uses no GP; got one for barrier family {bname!r}")
            fam = HOCBFFamily(
                system, spec.h, spec.data, al, relative_degree=spec.relative_degree, params=params, name=bname
            )
            barriers[bname] = fam
            blocks.append(HOCBFFamilyRows(fam))
            if ft:
                blocks.append(BiasMargin(float(du_max), bname))  # type: ignore[arg-type]
            continue
        bar = HOCBF(system, spec.h, al, relative_degree=spec.relative_degree, params=params, name=bname)
        barriers[bname] = bar
        g = spec.gp if spec.gp is not None else gp_of[bname]
        if kind in ("residual", "cone") and g is None:
            raise ValueError(f"{method} needs a fitted GP for barrier {bname!r} (gp= or Barrier(gp=...))")
        if kind in ("nominal", "robust") and g is not None:
            raise ValueError(
                f"{method} uses no GP; got one for barrier {bname!r} (did you mean gp-{method}?)"
            )
        if kind == "nominal":
            blocks.append(HOCBFRow(bar))
            on = bname
        elif kind == "residual":
            blocks += [HOCBFRow(bar), GPResidual(g, psi, bname)]
            on = bname
        elif kind == "cone":
            on = f"{bname}_cone"
            blocks.append(CompoundGPCone(bar, g, bound=bound, psi_f=psi_f, psi_g=psi_g, name=on))
        else:
            if true_system is None or not intervals:
                raise ValueError(f"{method} needs true_system= and intervals={{parameter: (low, high)}}")
            on = f"{bname}_vertex"
            blocks.append(RobustVertices(bar, true_system, intervals, name=on))
        if ft:
            blocks.append(BiasMargin(float(du_max), on))  # type: ignore[arg-type]
    if V is not None:
        blocks.append(CLFRow(CLF(system, V, xi, params=params, name="clf")))
    ctrl = SafeController(
        system,
        blocks,
        reference=reference,
        backup=backup,
        fault_time=fault_time if ft else None,
        params=params,
        solver=solver,
        name=(name or method).replace("-", "_"),
        method=method,
        settings={"barriers": {n: b.r for n, b in barriers.items()}, "du_max": du_max or 0.0},
    )
    return ctrl


_F64 = np.dtype(np.float64)


def _fill(buf: np.ndarray, value: Any) -> bool:
    """Copy ``value`` into ``buf`` when it is a plain real vector of ``buf``'s size — a float64
    ndarray, or a list/tuple of floats and ints — and say so; anything else (strings, bools,
    complex, mappings, other sizes) is left to the full check, which names the problem."""
    if type(value) is np.ndarray:
        if value.dtype is not _F64 or value.size != buf.size:
            return False
        buf[:] = value if value.ndim == 1 else value.reshape(-1)
        return True
    if (type(value) is not list and type(value) is not tuple) or len(value) != buf.size:
        return False
    i = 0
    try:
        for v in value:  # checked and copied in one pass (faster than numpy's sequence conversion)
            if type(v) is not float and type(v) is not int:
                return False  # what was written is overwritten by the full check
            buf[i] = v
            i += 1
    except OverflowError:  # an int beyond the float range
        return False
    return True


class BarrierFilter:
    """``u = safe(x, u_ref, t=0.0)``: a composed safety filter with the call of a function.

    Also a :class:`~gpsafe.protocols.Controller` (``step(t, x)`` with the ``reference``) for
    :func:`~gpsafe.sim.simulate`.  After a call, :attr:`last` holds the step's diagnostics and
    :meth:`info` the summary (status, intervention, barrier values)."""

    def __init__(self, controller: SafeController, barriers: Mapping[str, HOCBF], params: Any = None) -> None:
        if not (barriers or controller.families) or controller.terms is None:
            raise ValueError("a BarrierFilter needs a controller with at least one barrier")
        if controller.cost is not None or controller.law is not None:
            raise ValueError(
                f"{controller.method!r} tracks its own cost or law, not a u_ref: it cannot be called as safe(x, u_ref)"
            )
        #: the composed :class:`~gpsafe.control.SafeController` (what ``simulate``, the C++ episode
        #: and the deployment run)
        self.controller = controller
        self.barriers = dict(barriers)
        #: barrier families by name (their data: :meth:`set_run_values`)
        self.families = {f.name: f for f in controller.families}
        self.m, self.n = controller.m, controller.n
        self._last: ControlOutput | None = None
        self._snap: tuple[np.ndarray, np.ndarray, float] | None = None  # a lean call's (u, diagnostics)
        self._u_ref = np.zeros(self.m)
        self._post_prog: Any = None  # the program the lean post buffer reads (see _bind_post)
        self._goal = controller.goal is not None  # a hybrid goal set: the step may not solve at all
        # the lean call (see __call__) needs the filter's plain verified solve: no cone diagnostics
        self._lean = not controller.filter.diagnostics
        x = controller.system.x
        pset = controller.terms.params  # system parameters, then the barriers' own
        hs = [b.h for b in self.barriers.values()]
        self._h_names = list(self.barriers)
        K = ca.SX.sym("k", controller.k.size)  # the run-time values: a family's data
        for fam in self.families.values():
            sl, _ = controller._family_slices[fam.name]
            hs.append(ca.vec(fam.terms(x, ca.reshape(K[sl], fam.d, fam.k))[0]))
            self._h_names += fam.member_names
        self._h = ca.Function("h", [x, pset.symbols, K], [ca.vertcat(*hs)])
        self._p = controller.terms.z[controller.terms.n_x :].copy()
        # h(x) through a buffer: one evaluation on preallocated arrays (a plain call costs ~60 us)
        self._hx, self._hv = np.zeros(self.n), np.zeros(len(self._h_names))
        self._hbuf, self._hgo = self._h.buffer()
        self._hbuf.set_arg(0, memoryview(self._hx))
        self._hbuf.set_arg(1, memoryview(self._p))
        self._hbuf.set_arg(2, memoryview(controller.k))  # read live: set_run_values writes it in place
        self._hbuf.set_res(0, memoryview(self._hv))

    # -- the short call -------------------------------------------------------------------------
    def __call__(self, x: Any, u_ref: Any = None, t: float = 0.0) -> np.ndarray:
        """The safe input at state ``x`` closest to ``u_ref`` (default: the ``reference``, else 0).

        The same step as :meth:`SafeController.step` on the controller's own compiled pieces (the
        pre function, the filter's verified program, the post function reading the program's answer
        buffers), without building the diagnostics dict and the filter result of every call:
        :attr:`last` is made from the step's numbers when read.  A plain real vector (a float64
        array, or a list/tuple of floats and ints) is copied straight into the step's buffer; any
        other argument goes through the full check.  Any step that is not a verified optimum
        (recovery, fallback, invalid or non-finite data) is redone by ``SafeController.step`` itself,
        so statuses, errors and fallbacks are its own; ``controller.last`` (the FilterResult) is only
        kept on those steps."""
        c = self.controller
        if not self._lean:
            return self._full(x, u_ref, t)
        xin = c._xin
        if not _fill(xin, x):
            xin[:] = real_vector(x, self.n, "state")
        if type(t) is not float:
            t = real_seconds(t, "t")
        # sum() of the entries: non-finite (or overflowing) -> the step's own error on the full path
        if not (math.isfinite(sum(xin.tolist())) and math.isfinite(t)):
            return self._full(x, u_ref, t)
        rin = c._rin
        if u_ref is None:
            rin[:] = c.reference_value(t, xin)
        else:
            if not _fill(rin, u_ref):
                rin[:] = real_vector(u_ref, self.m, "u_ref")
            if not math.isfinite(sum(rin.tolist())):
                return self._full(x, u_ref, t)
        c._tin[0] = t
        if c.learners:
            c._gin[:] = c.posterior_input(xin)
        if c._sin.size:
            c._sin[:] = c.s
        if c._kin.size:
            c._kin[:] = c.k
        c.pre_and_check(xin)  # the pre function and the unsafe-start / singular-step test, one call
        F = c.filter
        if (self._goal and c._inside[0] > 0) or not F._busy.acquire(blocking=False):
            return self._full(x, u_ref, t)
        try:
            t0 = time.perf_counter()
            F._pre_trigger()
            prog = F._fast[0]
            bad, box = F._pre.tolist()
            ok = bad == 0.0 and box >= 0.0
            if ok:
                prog.arm()
                viol, kkt = prog.check[:2].tolist()
                ok = viol <= F._ftol and kkt <= F._ktol  # NaN: False
            dt = time.perf_counter() - t0
        finally:
            F._busy.release()
        if not ok:
            return self._full(x, u_ref, t)
        if self._post_prog is not prog:
            self._bind_post(prog)
        self._post_go()  # reads u, slack and margins from the program's own buffers
        if c._snext.size:
            c.s = c._snext.copy()
        c.last = None
        self._u_ref[:] = rin
        self._last = None
        self._snap = (self._pu, self._pdiag, dt)  # overwritten only by the next lean call
        return self._pu.copy()

    def _bind_post(self, prog: Any) -> None:
        """The controller's post function on the verified program's buffers (no copies per call)."""
        c = self.controller
        m, nw = self.m, c.filter.n_w
        self._pu, self._pdiag = np.zeros(self.m), np.zeros(c._dvec.size)
        self._post_args = (  # kept alive: the buffer holds views of them
            c._xin,
            c._tin,
            c._gin,
            c._sin,
            c._kin,
            c._rin,
            c._dpre,
            prog.w[:m],
            prog.w[m:nw],
            np.full(1, _OPTIMAL_CODE),
            prog.margins,
        )
        self._post_buf, self._post_go = c._post.buffer()
        for i, a in enumerate(self._post_args):
            self._post_buf.set_arg(i, memoryview(a))
        for i, a in enumerate((self._pu, self._pdiag, c._snext)):
            self._post_buf.set_res(i, memoryview(a))
        self._post_prog = prog

    def _full(self, x: Any, u_ref: Any, t: float) -> np.ndarray:
        out = self.controller.step(t, x, u_ref=u_ref)
        self._record(out, u_ref, t, x)
        return out.u

    @property
    def last(self) -> ControlOutput | None:
        """The last call's output: ``u`` and the step's diagnostics (``None`` before the first)."""
        if self._last is None and self._snap is not None:
            u, dvec, dt = self._snap
            c = self.controller
            diag: dict[str, Any] = {}
            o = 0
            for key, n in c._pre_layout + c._post_layout:  # as SafeController.step writes them
                diag[key] = float(dvec[o]) if n == 1 and key != "u_ref" else dvec[o : o + n].copy()
                o += n
            diag["solve_time"] = dt
            self._last = ControlOutput(u.copy(), diag)
        return self._last

    @last.setter
    def last(self, out: ControlOutput | None) -> None:
        self._last, self._snap = out, None

    def step(self, t: float, x: Any) -> ControlOutput:
        """Controller protocol: one step with the ``reference`` (or ``u_ref = 0``)."""
        out = self.controller.step(t, x)
        self._record(out, None, t, x)
        return out

    def _record(self, out: ControlOutput, u_ref: Any, t: float, x: Any) -> None:
        self.last = out
        self._u_ref = (
            self.controller.reference_value(t, np.asarray(x, dtype=float).reshape(-1))
            if u_ref is None
            else np.asarray(u_ref, dtype=float).reshape(-1)
        ).copy()

    def reset(self) -> None:
        """Start an episode (controller state, detection time as configured)."""
        self.controller.reset()
        self.last = None

    def detect(self, t: float) -> None:
        """Report a fault detection at ``t``: the ``ft-`` margins apply from then on."""
        self.controller.detect(t)

    def set_run_values(self, **values: Any) -> None:
        """Run-time values by name, no rebuild (:meth:`SafeController.set_run_values`): a barrier
        family's data (``obstacle=data``, the ``(k, d)`` shape it was built with), ``fault_time``,
        ``fault_time_tol``; the next call, :meth:`h` and the C++ episode's arguments use them."""
        self.controller.set_run_values(**values)

    def run_value(self, name: str) -> Any:
        """The current run-time value ``name`` (a family's data as a ``(k, d)`` copy)."""
        return self.controller.run_value(name)

    def observe(self, t: float, x: np.ndarray, u_applied: np.ndarray, x_next: np.ndarray, dt: float) -> None:
        """Learner hook, passed to the controller (online learning, when it has some)."""
        self.controller.observe(t, x, u_applied, x_next, dt)

    # -- what happened --------------------------------------------------------------------------
    def h(self, x: Any) -> dict[str, float]:
        """Every barrier's ``h(x)`` by name (≥ 0 is safe; a family's members as ``"<name>[i]"``, at
        its current data); a non-finite state is refused, as by ``safe(x, u_ref)``."""
        hx = self._hx
        if not _fill(hx, x):  # a mapping, a string, complex numbers ...: the message safe(x, u_ref) gives
            hx[:] = real_vector(x, self.n, "state")
        if not math.isfinite(sum(hx.tolist())) and not np.isfinite(hx).all():
            raise ValueError(f"non-finite state x = {hx}: h not evaluated")
        self._hgo()
        return dict(
            zip(self._h_names, self._hv.tolist(), strict=False)
        )  # one value per name, by construction

    @property
    def status(self) -> Status | None:
        """The filter status of the last call (``None`` before the first)."""
        if self._last is None and self._snap is not None:
            return Status.OPTIMAL  # a lean call is a verified optimum
        if self.last is None:
            return None
        return Status.from_code(float(self.last.diagnostics["status"]))

    def info(self) -> dict[str, Any]:
        """Summary of the last call: ``status``, ``u``, ``u_ref``, ``intervention`` (‖u − u_ref‖),
        ``intervened`` (the filter changed the input beyond the solver's accuracy) and ``margin``
        (the smallest constraint margin); empty before the first call."""
        if self.last is None:
            return {}
        d = self.last.diagnostics
        u = np.asarray(self.last.u, dtype=float)
        gap = float(np.linalg.norm(u - self._u_ref))
        tol = 1e-6 * float(np.max(self.controller.scale))
        return {
            "status": str(self.status),
            "u": u.copy(),
            "u_ref": self._u_ref.copy(),
            "intervention": gap,
            "intervened": bool(gap > tol),
            "margin": float(d.get("margin", math.nan)),
        }

    # -- the same filter elsewhere --------------------------------------------------------------
    def native_episode_args(self) -> dict[str, Any]:
        """Keyword arguments of :func:`~gpsafe.sim.episode.run_native_episode` (the C++ episode)."""
        return self.controller.native_episode_args()

    def describe(self) -> dict[str, Any]:
        return self.controller.describe()

    def __repr__(self) -> str:
        rd = ", ".join(
            [f"{n} (r={b.r})" for n, b in self.barriers.items()]
            + [f"{n}[0..{f.k - 1}] (r={f.r})" for n, f in self.families.items()]
        )
        return f"BarrierFilter({self.controller.method!r}, barriers: {rd})"
