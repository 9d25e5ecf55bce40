"""What a deployed controller is: one CasADi Function of the measured state, the reference input,
time and the controller state, with every GP's posterior embedded as C.

:func:`deployment` takes a controller built by the front doors (a
:class:`~gpsafe.control.BarrierFilter` from ``safety_filter`` or a
:class:`~gpsafe.control.SafeController` from ``make``) and composes the pieces its C++ episode
policy is made of — the ``pre`` Function (barrier terms, block data), the filter program
(:meth:`SafetyFilter.symbolic`: the conic solver and its verification) and the ``post`` Function
(input, diagnostics, next state) — with the GP posteriors of :mod:`gpsafe.deploy._gp` in place of
the episode's ``g`` input:

    ``step(x, u_ref, t, s) -> (u, diagnostics, s_next)``

``s`` is the episode state (:attr:`SafeController.episode_state_names`: the controller state,
then the run-time settings ``setting.fault_time`` / ``setting.fault_time_tol``), so fault
detection is ``s[fault_time] = min(s[fault_time], t)`` — what :meth:`SafeController.detect` does.

Refused by name: learners without a C++ core (a scikit-learn GP), online learning (the data
change at run time), a GP with more than :data:`gpsafe.deploy._gp.MAX_POINTS` points.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from gpsafe.deploy._gp import gp_posterior_function, native_core

__all__ = ["Deployment", "deployment"]

_C_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass
class Deployment:
    """One controller, ready to be written as C (see the module doc)."""

    name: str  #: C identifier: the library's functions are ``gpsafe_<name>_*``
    controller: Any  #: the SafeController
    function: ca.Function  #: step(x, u_ref, t, s) -> (u, diagnostics, s_next)
    n: int
    m: int
    uses_u_ref: bool  #: False: the controller's own reference (or cost/law) is compiled in
    uses_detection: bool  #: the input depends on the fault-detection time
    state_names: tuple[str, ...]
    s0: np.ndarray
    diagnostic_names: tuple[str, ...]
    state_names_x: tuple[str, ...]
    input_names: tuple[str, ...]
    gp_points: tuple[int, ...]  #: training points embedded, per GP

    @property
    def n_state(self) -> int:
        return len(self.state_names)

    @property
    def fault_time_index(self) -> int:
        """Index of ``setting.fault_time`` in the state."""
        return self.state_names.index("setting.fault_time")

    def status_index(self) -> int:
        return self.diagnostic_names.index("status")

    def evaluate(
        self, x: Any, u_ref: Any, t: float, s: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The step Function evaluated numerically (CasADi's VM: a reference for the C)."""
        r = np.zeros(self.m) if u_ref is None else np.asarray(u_ref, dtype=float).reshape(-1)
        out = self.function(np.asarray(x, dtype=float), r, float(t), np.asarray(s, dtype=float))
        return tuple(np.asarray(o, dtype=float).reshape(-1) for o in out)  # type: ignore[return-value]


def _controller_of(obj: Any) -> Any:
    from gpsafe.control import BarrierFilter, SafeController

    if isinstance(obj, BarrierFilter):
        return obj.controller
    if isinstance(obj, SafeController):
        return obj
    raise TypeError(
        "controller must be a SafeController (gpsafe.control.make) or a BarrierFilter "
        f"(gpsafe.safety_filter), got {type(obj).__name__}"
    )


def _check_exportable(ctrl: Any) -> None:
    bad = [type(lr.gp).__name__ for lr in ctrl.learners if not lr.native]
    if bad:
        raise TypeError(
            f"method {ctrl.method!r} cannot be exported: its learner(s) {bad} have no C++ core "
            "(e.g. a scikit-learn GP); use gpsafe.learning.GaussianProcess / CompoundGP"
        )
    if ctrl.online is not None:
        raise TypeError(
            f"method {ctrl.method!r} cannot be exported: it learns online (its GP data change at run "
            "time); export a controller with fixed GP data"
        )
    inner = ctrl.reference
    from gpsafe.control import SafeController

    if isinstance(inner, SafeController):
        _check_exportable(inner)


def _uses_fault_time(ctrl: Any) -> bool:
    """Whether the input depends on the detection time (the ``pre``/``post`` SX Functions' ``k[0]``)."""
    i = list(ctrl.knob_names).index("fault_time")
    for fn in (ctrl._pre, ctrl._post):
        args = fn.sx_in()
        outs = fn.call(args)
        k = args[fn.index_in("k")]
        used = [o for nm, o in zip(fn.name_out(), outs, strict=True) if nm != "diag" and o.numel()]
        if any(ca.depends_on(o, k[i]) for o in used):
            return True
    return False


def deployment(controller: Any, name: str | None = None, *, reference: str = "auto") -> Deployment:
    """The :class:`Deployment` of ``controller`` (see the module doc).

    ``reference``: ``"input"`` — ``u_ref`` is an input of every step (tracking cost only);
    ``"internal"`` — the controller's own ``reference(t, x)`` (or cost, or law block) is compiled
    in and ``u_ref`` is ignored; ``"auto"`` — internal when the controller has a reference, a cost
    or a law, else input."""
    ctrl = _controller_of(controller)
    _check_exportable(ctrl)
    name = name or re.sub(r"\W", "_", ctrl.method)
    if not isinstance(name, str) or not _C_IDENT.match(name):
        raise ValueError(f"name must be a plain C identifier (letters, digits, '_'), got {name!r}")
    if reference not in ("auto", "input", "internal"):
        raise ValueError(f"reference must be 'auto', 'input' or 'internal', got {reference!r}")
    own = ctrl.reference is not None or ctrl.cost is not None or ctrl.law is not None
    if reference == "input" and (ctrl.cost is not None or ctrl.law is not None):
        raise ValueError(
            f"reference='input': method {ctrl.method!r} tracks its own cost or law block, u_ref is not an input"
        )
    uses_u_ref = reference == "input" or (reference == "auto" and not own)
    n, m = ctrl.n, ctrl.m
    ns = len(ctrl.state_names)
    X, T = ca.MX.sym("x", n), ca.MX.sym("t")
    R = ca.MX.sym("u_ref", m)
    S = ca.MX.sym("s", ns + len(ctrl.knob_names))
    parts = [gp_posterior_function(native_core(lr.gp))(X) for lr in ctrl.learners]
    G = ca.vertcat(*parts) if parts else ca.MX(0, 1)
    if uses_u_ref:
        # the policy's composition (SafeController._policy_parts) with u_ref an input
        p, bk, _, dpre = ctrl._pre(X, T, G, S[:ns], S[ns:], R)
        sol = ctrl.filter.symbolic(p, backup=bk if ctrl.filter.backup is not None else None)
        u, diag, s_next = ctrl._post(
            X, T, G, S[:ns], S[ns:], R, dpre, sol["u"], sol["slack"], sol["status"], sol["margins"]
        )
    else:
        u, diag, s_next = ctrl._policy_parts(X, T, G, S[:ns], S[ns:])
    fn = ca.Function(
        f"gpsafe_{name}_casadi",
        [X, R, T, S],
        [u, diag, ca.vertcat(s_next, S[ns:])],
        ["x", "u_ref", "t", "s"],
        ["u", "diagnostics", "s_next"],
    )
    uses_det = _uses_fault_time(ctrl)
    return Deployment(
        name=name,
        controller=ctrl,
        function=fn,
        n=n,
        m=m,
        uses_u_ref=uses_u_ref,
        uses_detection=uses_det,
        state_names=tuple(ctrl.episode_state_names),
        s0=np.asarray(ctrl.episode_s0, dtype=float).copy(),
        diagnostic_names=tuple(ctrl.diagnostic_names),
        state_names_x=tuple(ctrl.system.state_names),
        input_names=tuple(ctrl.system.input_names),
        gp_points=tuple(int(native_core(lr.gp).size) for lr in ctrl.learners),
    )
