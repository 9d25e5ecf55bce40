"""The thesis plants, each as a nominal model and a true model sharing one parameter table.

Every function returns a :class:`PlantModels`: the nominal model (what the controller knows), the
true model (nominal parameters + the uncertainty parameters, *the same symbols*), the initial
state, the thesis's safety functions ``h`` and CLFs ``V`` as SX, and the parameters those use.
Keyword overrides change any default (nominal, uncertainty or objective) by name; input bounds
that the thesis states in terms of parameters (``±0.3 m g``) are computed from the overridden
values.  Numbers are those of the thesis's experiments (3.30), (4.22), (5.25), (5.26), (6.32) and
(6.34); choices where the thesis is silent or wrong (e.g. the sign typo of the robot obstacle in
(5.26)) are in ``notes`` and in ``docs/methods.md`` ("Choices where the thesis is silent or wrong").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from gpsafe.systems.control_affine import ControlAffineSystem, ParameterSet

__all__ = ["PlantModels", "acc_ch4", "acc_ch5", "acc_ch6", "pendulum", "robot_ch5", "robot_ch6"]

GRAVITY = 9.81  # m/s^2, the value of (5.25) and (6.32)


@dataclass(frozen=True)
class PlantModels:
    """Nominal and true model of one thesis experiment plus its safety/CLF functions."""

    nominal: ControlAffineSystem
    true: ControlAffineSystem
    x0: np.ndarray
    safety: dict[str, ca.SX] = field(default_factory=dict)
    clf: dict[str, ca.SX] = field(default_factory=dict)
    objective_params: ParameterSet = field(default_factory=ParameterSet)
    notes: str = ""
    #: the plant's own cost ``(H, F)`` of ``½ wᵀHw + Fᵀw`` over ``w = [u; δ]`` and input scale, when
    #: its experiment fixes them (the ACC's (4.22)); read by ``make(name, models)``, never inferred
    cost: tuple[Any, Any] | None = None
    input_scale: float | None = None


class _Table:
    """One source of truth for a plant's parameters, with override bookkeeping."""

    def __init__(self, overrides: dict[str, float]) -> None:
        self.overrides = dict(overrides)
        self.used: set[str] = set()
        self.nominal = ParameterSet()
        self.uncertainty = ParameterSet()
        self.objective = ParameterSet()

    def _add(self, group: ParameterSet, name: str, default: float, doc: str) -> ca.SX:
        self.used.add(name)
        return group.add(name, self.overrides.get(name, default), doc)

    def nom(self, name: str, default: float, doc: str = "") -> ca.SX:
        return self._add(self.nominal, name, default, doc)

    def unc(self, name: str, default: float, doc: str = "") -> ca.SX:
        return self._add(self.uncertainty, name, default, doc)

    def obj(self, name: str, default: float, doc: str = "") -> ca.SX:
        return self._add(self.objective, name, default, doc)

    def value(self, name: str) -> float:
        for grp in (self.nominal, self.uncertainty, self.objective):
            if name in grp:
                return float(grp.vector()[grp.names.index(name)])
        raise KeyError(name)

    def true_params(self) -> ParameterSet:
        return self.nominal.merged(self.uncertainty)

    def check(self) -> None:
        unknown = set(self.overrides) - self.used
        if unknown:
            raise KeyError(f"unknown plant parameter(s) {sorted(unknown)}; known: {sorted(self.used)}")


def _acc_resistance(v: ca.SX, f0: ca.SX, f1: ca.SX, f2: ca.SX) -> ca.SX:
    return f0 + f1 * v + f2 * v**2


def pendulum(**overrides: float) -> PlantModels:
    """Pendulum (3.30) in canonical form: ``z1' = z2``, ``z2' = f(z) + u / (m l^2)``.

    Chapter 3 treats ``f(z) = -(g/l) sin z1 - b/(m l^2) z2`` as unknown and learns it, so the
    nominal model has ``f = 0`` in the second row and the known gain ``1/(m l^2)``; the true model
    adds ``f``.  Unbounded input.
    """
    P = _Table(overrides)
    m = P.nom("m", 0.1, "mass [kg]")
    length = P.nom("l", 1.0, "length [m]")
    b = P.unc("b", 0.1, "friction coefficient [kg m^2/s]")
    grav = P.unc("grav", 9.8, "gravitational acceleration [m/s^2] (thesis value)")
    P.check()
    z = ca.SX.sym("z", 2)
    u = ca.SX.sym("u")
    gain = ca.vertcat(0, 1 / (m * length**2))
    common = {"state_names": ("angle", "rate"), "input_names": ("torque",), "x_region": ((-5, -5), (5, 5))}
    nominal = ControlAffineSystem(
        z, u, ca.vertcat(z[1], 0), gain, P.nominal, name="pendulum_nominal", **common
    )
    f_true = ca.vertcat(z[1], -grav / length * ca.sin(z[0]) - b / (m * length**2) * z[1])
    true = ControlAffineSystem(z, u, f_true, gain, P.true_params(), name="pendulum_true", **common)
    return PlantModels(
        nominal, true, np.array([3.0, 2.0]), notes="nominal drift second row = 0 (learned by the GP)"
    )


def _acc_cost(nominal: ControlAffineSystem) -> tuple[np.ndarray, ca.SX]:
    """The thesis weights of the ACC (4.22): ``H = diag(2/m², 2)``, ``F = [−2F_r/m², 0]`` over
    ``w = [u; δ]`` (the unconstrained minimiser is ``u = F_r(v)``, the force that holds the speed)."""
    m = nominal.params.as_dict()["m"]
    v = nominal.x[0]
    fr = nominal.params["f0"] + nominal.params["f1"] * v + nominal.params["f2"] * v**2
    return np.diag([2.0 / m**2, 2.0]), ca.vertcat(-2.0 * fr / nominal.params["m"] ** 2, 0.0)


def acc_ch4(u_max_g: float = 0.3, **overrides: float) -> PlantModels:
    """ACC of Chapter 4 (4.22), ``x = [v, d]``, ``h = d - D`` (r = 2), ``V = (v - v_d)^2``.

    Thesis-silent choices: leader speed ``v0 = 13.89`` m/s (the ACC of ref. [94] the chapter
    builds on); input bounds ``±u_max_g · m g`` (default 0.3, as in Chapter 5; an open choice of
    the reproduction); the uncertainty is read from "the state
    is converted into x^ = [v - 2, d]" as a true drift whose rolling resistance is evaluated at
    ``v - v_shift`` (``v_shift = 2``), i.e. ``Δf = [(Fr(v) - Fr(v - v_shift))/m, 0]``, which is
    matched (it enters at the second derivative of ``h``, Assumption 4.3.1).
    """
    P = _Table(overrides)
    m = P.nom("m", 1650.0, "mass [kg]")
    f0 = P.nom("f0", 2.0, "rolling resistance constant [N]")
    f1 = P.nom("f1", 5.0, "rolling resistance linear [N s/m]")
    f2 = P.nom("f2", 3.0, "rolling resistance quadratic [N s^2/m^2]")
    v0 = P.nom("v0", 13.89, "leader speed [m/s] (chosen, not in the thesis)")
    vs = P.unc("v_shift", 2.0, "true resistance is Fr(v - v_shift) [m/s]")
    D = P.obj("D", 10.0, "safe distance [m]")
    vd = P.obj("v_d", 18.0, "desired speed [m/s]")
    P.check()
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    v, d = x[0], x[1]
    if isinstance(u_max_g, bool) or not (isinstance(u_max_g, (int, float)) and 0 < u_max_g < float("inf")):
        raise ValueError(
            f"u_max_g must be a positive finite number (the input bound in m g), got {u_max_g!r}"
        )
    ub = float(u_max_g) * P.value("m") * GRAVITY
    common = {
        "state_names": ("v", "d"),
        "input_names": ("force",),
        "u_bounds": (-ub, ub),
        "x_region": ((0, 0), (40, 200)),
    }
    gain = ca.vertcat(1 / m, 0)
    f_nom = ca.vertcat(-_acc_resistance(v, f0, f1, f2) / m, v0 - v)
    f_true = ca.vertcat(-_acc_resistance(v - vs, f0, f1, f2) / m, v0 - v)
    nominal = ControlAffineSystem(x, u, f_nom, gain, P.nominal, name="acc4_nominal", **common)
    true = ControlAffineSystem(x, u, f_true, gain, P.true_params(), name="acc4_true", **common)
    return PlantModels(
        nominal,
        true,
        np.array([0.0, 31.14]),
        safety={"distance": d - D},
        clf={"speed": (v - vd) ** 2},
        objective_params=P.objective,
        notes="v0 = 13.89 m/s and u in ±0.3 m g chosen; true resistance Fr(v - 2)",
        cost=_acc_cost(nominal),
        input_scale=float(P.value("m")),
    )


def acc_ch5(**overrides: float) -> PlantModels:
    """ACC of Chapter 5 (5.25), ``x = [p, v, z]``, ``Δf = [0, -ΔFr(v)/m, 0]``,
    ``h = z - 1.8 v - 5 (v - v0)^2 / (3 g)`` (r = 1), ``u ∈ ±0.3 m g``."""
    P = _Table(overrides)
    m = P.nom("m", 1650.0, "mass [kg]")
    f0 = P.nom("f0", 0.1, "drag constant [N]")
    f1 = P.nom("f1", 5.0, "drag linear [N s/m]")
    f2 = P.nom("f2", 0.25, "drag quadratic [N s^2/m^2]")
    v0 = P.nom("v0", 14.0, "leader speed [m/s]")
    df0 = P.unc("df0", 0.6, "drag uncertainty constant")
    df1 = P.unc("df1", 3.0, "drag uncertainty linear")
    df2 = P.unc("df2", 2.0, "drag uncertainty quadratic")
    grav = P.obj("grav", GRAVITY, "gravitational acceleration in h [m/s^2]")
    P.check()
    x = ca.SX.sym("x", 3)
    u = ca.SX.sym("u")
    v, z = x[1], x[2]
    ub = 0.3 * P.value("m") * GRAVITY
    common = {
        "state_names": ("p", "v", "z"),
        "input_names": ("force",),
        "u_bounds": (-ub, ub),
        "x_region": ((0, 0, 0), (500, 40, 200)),
    }
    gain = ca.vertcat(0, 1 / m, 0)
    fr = _acc_resistance(v, f0, f1, f2)
    dfr = _acc_resistance(v, df0, df1, df2)
    nominal = ControlAffineSystem(
        x, u, ca.vertcat(v, -fr / m, v0 - v), gain, P.nominal, name="acc5_nominal", **common
    )
    true = ControlAffineSystem(
        x, u, ca.vertcat(v, -(fr + dfr) / m, v0 - v), gain, P.true_params(), name="acc5_true", **common
    )
    h = z - 1.8 * v - 5 * (v - v0) ** 2 / (3 * grav)
    return PlantModels(
        nominal, true, np.array([0.0, 20.0, 100.0]), safety={"headway": h}, objective_params=P.objective
    )


def acc_ch6(**overrides: float) -> PlantModels:
    """ACC of Chapter 6 (6.32), ``x = [v, z]``, known mass ``m``, true mass ``m + dm`` and drag
    ``Fr + ΔFr``; ``h = z - D`` (r = 2), ``V = (v - v_d)^2``, ``u ∈ ±0.4 m g`` (nominal ``m``).

    (6.33) prints ``g^ = [1, 0]``; that is a typo for ``[1/(m + dm), 0]`` of (6.32) and is ignored.
    """
    P = _Table(overrides)
    m = P.nom("m", 1650.0, "known mass [kg]")
    f0 = P.nom("f0", 0.1, "drag constant [N]")
    f1 = P.nom("f1", 5.0, "drag linear [N s/m]")
    f2 = P.nom("f2", 0.25, "drag quadratic [N s^2/m^2]")
    v0 = P.nom("v0", 16.0, "leader speed [m/s]")
    dm = P.unc("dm", 550.0, "mass uncertainty [kg] (true mass 2200)")
    df0 = P.unc("df0", 0.2, "drag uncertainty constant")
    df1 = P.unc("df1", 2.5, "drag uncertainty linear")
    df2 = P.unc("df2", 7.0, "drag uncertainty quadratic")
    D = P.obj("D", 10.0, "safe distance [m]")
    vd = P.obj("v_d", 24.0, "target speed [m/s]")
    P.check()
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u")
    v, z = x[0], x[1]
    ub = 0.4 * P.value("m") * GRAVITY
    common = {
        "state_names": ("v", "z"),
        "input_names": ("force",),
        "u_bounds": (-ub, ub),
        "x_region": ((0, 0), (40, 200)),
    }
    fr = _acc_resistance(v, f0, f1, f2)
    dfr = _acc_resistance(v, df0, df1, df2)
    nominal = ControlAffineSystem(
        x, u, ca.vertcat(-fr / m, v0 - v), ca.vertcat(1 / m, 0), P.nominal, name="acc6_nominal", **common
    )
    mt = m + dm
    true = ControlAffineSystem(
        x,
        u,
        ca.vertcat(-(fr + dfr) / mt, v0 - v),
        ca.vertcat(1 / mt, 0),
        P.true_params(),
        name="acc6_true",
        **common,
    )
    return PlantModels(
        nominal,
        true,
        np.array([20.0, 100.0]),
        safety={"distance": z - D},
        clf={"speed": (v - vd) ** 2},
        objective_params=P.objective,
        cost=_acc_cost(nominal),
        input_scale=float(P.value("m")),
    )


def _robot(P: _Table, u_max: float, chapter: int) -> PlantModels:
    m = P.nom("m", 1.0, "mass [kg]")
    dx3 = P.unc("dx3", 0.1, "drift uncertainty on x3")
    dx4 = P.unc("dx4", 0.8, "drift uncertainty on x4")
    if chapter == 6:
        dm1 = P.unc("dm1", 1.5, "gain uncertainty on u1")
        dm2 = P.unc("dm2", 1.3, "gain uncertainty on u2")
    cx = P.obj("cx", -1.0, "obstacle centre x1")
    cy = P.obj("cy", 1.0, "obstacle centre x2")
    R = P.obj("R", 1.0, "obstacle radius")
    P.check()
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u", 2)
    common = {
        "state_names": ("x1", "x2", "x3", "x4"),
        "input_names": ("u1", "u2"),
        "u_bounds": (-u_max, u_max),
        "x_region": ((-5, -5, -3, -3), (5, 5, 3, 3)),
    }
    zero = ca.SX(0)
    g_nom = ca.vertcat(ca.horzcat(0, 0), ca.horzcat(0, 0), ca.horzcat(1 / m, 0), ca.horzcat(0, 1 / m))
    f_nom = ca.vertcat(x[2], x[3], zero, zero)
    nominal = ControlAffineSystem(x, u, f_nom, g_nom, P.nominal, name=f"robot{chapter}_nominal", **common)
    if chapter == 5:
        f_true, g_true = ca.vertcat(x[2], x[3], dx3 / m, dx4 / m), g_nom
    else:
        f_true = ca.vertcat(x[2], x[3], dx3, dx4)
        g_true = ca.vertcat(
            ca.horzcat(0, 0), ca.horzcat(0, 0), ca.horzcat(1 / m + dm1, 0), ca.horzcat(0, 1 / m + dm2)
        )
    true = ControlAffineSystem(x, u, f_true, g_true, P.true_params(), name=f"robot{chapter}_true", **common)
    h = (x[0] - cx) ** 2 + (x[1] - cy) ** 2 - R**2
    return PlantModels(
        nominal,
        true,
        np.array([-3.5, 3.5, 0.0, 0.0]),
        safety={"obstacle": h},
        objective_params=P.objective,
        notes="obstacle is the disc (x1+1)^2 + (x2-1)^2 - 1 (the thesis prints a minus sign: typo)",
    )


def robot_ch5(**overrides: float) -> PlantModels:
    """Mobile robot of Chapter 5 (5.26): double integrator, ``Δf = [0, 0, dx3/m, dx4/m]``,
    ``u ∈ ±2.5``, obstacle ``h = (x1 - cx)^2 + (x2 - cy)^2 - R^2`` (r = 2) with the sign typo fixed."""
    return _robot(_Table(overrides), 2.5, 5)


def robot_ch6(**overrides: float) -> PlantModels:
    """Mobile robot of Chapter 6 (6.34): true drift ``[x3, x4, dx3, dx4]`` (as printed, not divided
    by ``m``), true gain ``diag(1/m + dm1, 1/m + dm2)``, ``u ∈ ±4.5``, same obstacle as Chapter 5."""
    return _robot(_Table(overrides), 4.5, 6)
