"""Chapter 6 EGPBarrier controllers as ONE CasADi policy for the C++ episode (no Python per step).

:func:`egp_episode_policy` turns an :class:`~gpsafe.control.chapter6.EGPBarrier` (thesis bound
(6.19) or joint bound, with or without the FT margin ``c(x)`` of (6.30)) into the Function
``policy(x[n], t[1], g[G]) -> (u[m], diagnostics[D])`` that
:func:`gpsafe.sim.episode.run_native_episode` generates as C and calls from C++, with
``gps=[ctrl.gp]``: ``g`` is the GP's joint posterior of ``(Δβ_f, Δβ_g^1..m)`` at the measured
state, mean (m+1) then covariance ((m+1)², column-major).

Everything :meth:`Chapter6Controller.step` does is in the graph: the reference law, the nominal
HOCBF terms (current parameter values), the cone data of :mod:`gpsafe.control.forms` on symbols,
the FT terms switched on by ``if_else(t >= fault_time, ...)``, the hybrid law inside the goal, and
the controller's own :class:`~gpsafe.control.SafetyFilter` through
:meth:`~gpsafe.control.SafetyFilter.symbolic` (the same verified program and relaxation; no
Ipopt retry — a step nothing verifies is ``solver-error``, status 3, with ``0`` on the box).

The reference must accept CasADi symbols: :func:`~gpsafe.control.chapter6.linear_feedback` does;
so does any callable written with generic arithmetic (e.g. ``lambda t, x: 0.5 * m * (24 - x[0])``).
A :class:`~gpsafe.control.chapter6.CLFReference` (a second filter) is not supported yet: pass
``reference=`` a symbolic stand-in or use the Python loop.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from gpsafe.control import forms

__all__ = ["diagnostic_names", "egp_episode_policy"]


def diagnostic_names(ctrl: Any) -> tuple[str, ...]:
    """Diagnostics of the policy, in order: ``beta_0 .. beta_{r−1}``, ``status`` (the codes of
    :data:`~gpsafe.control.chapter6.STATUS_CODES`), ``margin`` (min over the cone at ``u``; NaN in
    the goal), ``c_x``, ``ft_active``, ``u_ref_0 .. u_ref_{m−1}`` (clipped on the box)."""
    return (
        *(f"beta_{i}" for i in range(ctrl.r)),
        "status",
        "margin",
        "c_x",
        "ft_active",
        *(f"u_ref_{i}" for i in range(ctrl.m)),
    )


def egp_episode_policy(ctrl: Any, reference: Any = None, name: str | None = None) -> ca.Function:
    """The policy Function of an EGPBarrier controller ``ctrl`` (see the module doc).

    ``reference``: ``reference(t, x) -> u_ref`` on CasADi MX symbols (default: ``ctrl.reference``;
    ``None`` there means ``u_ref = 0``).  The filter, terms and parameters are read when this is
    called: rebuild the policy after changing them (or refitting the GP)."""
    from gpsafe.control.chapter6 import EGPBarrier

    if not isinstance(ctrl, EGPBarrier):
        raise TypeError(f"egp_episode_policy needs an EGPBarrier, got {type(ctrl).__name__}")
    n, m = ctrl.system.n, ctrl.m
    P = m + 1
    if ctrl.gp._core.n_parts != P:
        raise ValueError(f"the GP has {ctrl.gp._core.n_parts} parts, expected {P}")
    x, t, g = ca.MX.sym("x", n), ca.MX.sym("t"), ca.MX.sym("g", P + P * P)
    lb, ub = ca.DM(ctrl.lb), ca.DM(ctrl.ub)
    s = ctrl.scale

    ref = ctrl.reference if reference is None else reference
    if ref is None:
        u_ref = ca.MX.zeros(m)
    else:
        try:
            u_ref = ref(t, x)
        except Exception as exc:  # a numeric-only reference
            raise TypeError(
                f"the reference {ref!r} does not accept CasADi symbols ({exc}); pass reference= "
                "a callable (t, x) -> u_ref written with generic arithmetic"
            ) from exc
        u_ref = ca.vec(ca.MX(u_ref) if isinstance(u_ref, (ca.DM, float, int)) else u_ref)
        if u_ref.numel() != m:
            raise ValueError(f"the reference gives {u_ref.numel()} inputs, expected {m}")

    T = ctrl.terms
    z = ca.vertcat(x, ca.DM(T.z[T.n_x :]))
    terms = T.function.call({"z": z})
    beta, a, b = ca.vec(terms["safe.beta"]), terms["safe.a"], ca.vec(terms["safe.b"])

    mean = g[:P]
    cov = ca.reshape(g[P:], P, P)
    if ctrl.du_max > 0:
        ft = ca.MX(1.0) if ctrl.fault_time is None else ca.if_else(t >= ctrl.fault_time, 1.0, 0.0)
    else:
        ft = ca.MX(0.0)
    mu_g = mean[1:]
    sd_g = ca.sqrt(ca.fmax(ca.diag(cov)[1:], 0.0))
    if ctrl.du_max > 0:
        c_on = forms.fault_margin(b, mu_g, sd_g, ca.DM(ctrl.psi_g_hat), ctrl.du_max, ctrl.fault_form)
        c = ca.if_else(ft > 0, c_on, 0.0)
    else:
        c = ca.MX(0.0)
    if ctrl.bound == "thesis":
        sd_f = ca.sqrt(ca.fmax(cov[0, 0], 0.0))
        cone = forms.egp_cone(a, b, mean[0], sd_f, ctrl.psi_f, mu_g, sd_g, ctrl.psi_g, c)
    else:
        cone = forms.joint_cone(a, b, mean, cov, ctrl.psi, c)
    ca_, cb, cM, cc = cone
    F = ctrl.filter
    p = F.pack_symbolic({"egp.a": ca_, "egp.b": cb * s, "egp.M": cM * s, "egp.c": cc, "u_ref": u_ref / s})
    sol = F.symbolic(p)
    u = sol["u"] * s
    status = sol["status"]
    margin = ca.mmin(sol["margins"][: len(F.rows) + len(F.cones)])
    if ctrl.goal is not None:
        goal = ctrl.goal
        inside = ca.norm_2(x[goal.states] - ca.DM(goal.target)) <= goal.radius
        law = -ca.mtimes(ca.DM(goal.K), x - ca.DM(goal.x_desired))
        u = ca.if_else(inside, ca.fmin(ca.fmax(law, lb), ub), u)
        status = ca.if_else(inside, 4.0, status)
        margin = ca.if_else(inside, np.nan, margin)
    diag = ca.vertcat(beta, status, margin, c, ft, ca.fmin(ca.fmax(u_ref, lb), ub))
    fname = name or f"{F.name}_policy"
    return ca.Function(fname, [x, t, g], [u, diag], ["x", "t", "g"], ["u", "diagnostics"])
