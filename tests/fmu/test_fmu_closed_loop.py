"""FMUs as true plants in closed loop with a safety filter.

* our exported FMU driven through ``FMUPlant`` inside ``simulate`` gives the native trajectory;
* a third-party OpenModelica FMU (Mass_Damper, from the gemseo-fmu wheel) is kept under a
  displacement bound by an HOCBF filter on our symbolic model of it, and when that model is
  wrong, a GP learned from closed-loop data restores the bound.
"""

from __future__ import annotations

import casadi as ca
import forms
import numpy as np

from gpsafe.barriers import HOCBF, compile_terms, linear
from gpsafe.control import LinearConstraint, SafetyFilter
from gpsafe.fmu import FMUPlant
from gpsafe.learning import GaussianProcess
from gpsafe.learning.datasets import ResidualTarget, residuals_from_trajectory
from gpsafe.sim import ControlOutput, simulate
from gpsafe.sim.native import NativePlant
from gpsafe.systems import ControlAffineSystem, ParameterSet, plants


class HOCBFFilter:
    """min (u − u_ref)² s.t. a(x) + b(x) u ≥ 0 (plus an optional GP correction of a)."""

    def __init__(self, system, barrier, u_ref, u_max, gp=None, psi=2.0):
        self.terms = compile_terms(system, [barrier])
        self.name = barrier.name
        self.filter = SafetyFilter(system.m, [LinearConstraint("cbf")], (-u_max, u_max))
        self.u_ref, self.gp, self.psi = u_ref, gp, psi

    def reset(self):
        pass

    def step(self, t, x):
        self.terms(x)
        a = float(self.terms[f"{self.name}.a"])
        b = np.array(self.terms[f"{self.name}.b"], dtype=float).reshape(-1)
        beta = np.array(self.terms[f"{self.name}.beta"], dtype=float).reshape(-1)
        if self.gp is not None:  # robust GP correction: a + μ(x) − ψ σ(x)
            mu, sd = self.gp.predict(np.asarray(x, dtype=float)[None, :], return_std=True)
            a += mu[0] - self.psi * sd[0]
        forms.set_row(self.filter, "cbf", forms.hocbf_row(a_x=a, b_x=b))
        self.filter["u_ref"] = np.atleast_1d(self.u_ref(t, x))
        res = self.filter.solve()
        diag = {f"beta_{i}": v for i, v in enumerate(beta)}
        diag.update(feasible=float(res.status == "optimal"), fallback=float(res.status != "optimal"))
        return ControlOutput(np.asarray(res.u, dtype=float), diag)


def test_exported_fmu_in_closed_loop_matches_native(exported):
    pm = plants.acc_ch6()
    barrier = HOCBF(pm.nominal, pm.safety["distance"], [linear(0.5), linear(1.0)], params=pm.objective_params,
                    name="dist")  # fmt: off
    m = pm.nominal.param_defaults[0]
    u_max = pm.nominal.u_bounds[0, 1]

    def make():
        return HOCBFFilter(pm.nominal, barrier, lambda t, x: 0.8 * m * (30.0 - x[0]), u_max)

    x0 = [20.0, 40.0]  # close enough that the filter brakes
    with FMUPlant(exported("acc_ch6"), inputs=["force"], states=["v", "z"], mode="ME") as fmu:
        via_fmu = simulate(fmu, make(), 10.0, 0.05, x0=x0, progress=False)
    native = simulate(NativePlant(pm.true), make(), 10.0, 0.05, x0=x0, progress=False)
    np.testing.assert_allclose(via_fmu.x, native.x, rtol=1e-7, atol=1e-7)
    assert via_fmu.min_beta()["diag.beta_0"] >= -1e-6
    # the filter really acted: the reference alone would have closed the gap
    assert np.max(np.abs(via_fmu.u_cmd[:-1, 0] - 0.8 * m * (30.0 - via_fmu.x[:-1, 0]))) > 100


S_MIN = (
    0.95  # FMU state damper.s_rel = 0.5 - y: the bound y <= -0.45; at rest s = 1, the push alone reaches 0.9
)
DT, T_FINAL, U_MAX = 2e-3, 0.6, 5000.0


def damper_coordinates(c: float = 1e4, d: float = 10.0) -> ControlAffineSystem:
    """Our model of Mass_Damper in its own states ``s = damper.s_rel = 0.5 − y``, ``w = damper.v_rel = −v``:
    ``s' = w``, ``w' = (c (1 − s) − d w − f) / m`` (from ``m y'' = f − d y' − c (y + 0.5)``)."""
    P = ParameterSet()
    m, dd, cc = P.add("m", 1.0), P.add("d", d), P.add("c", c)
    x, u = ca.SX.sym("x", 2), ca.SX.sym("f")
    f = ca.vertcat(x[1], (cc * (1 - x[0]) - dd * x[1]) / m)
    return ControlAffineSystem(x, u, f, ca.vertcat(0, -1 / m), P, state_names=("s", "w"), input_names=("f",))


def _push(t, x):
    return 1000.0


def _run(fmu_path, controller):
    with FMUPlant(fmu_path, inputs=["f"], states=["damper.s_rel", "damper.v_rel"], mode="ME") as plant:
        return simulate(plant, controller, T_FINAL, DT, x0=[1.0, 0.0], progress=False)  # at rest


class _OpenLoop:
    def reset(self):
        pass

    def step(self, t, x):
        return ControlOutput(np.array([_push(t, x)]), {})


def test_third_party_fmu_kept_under_bound_and_gp_fixes_a_wrong_model(mass_damper):
    exact = damper_coordinates()
    open_loop = _run(mass_damper, _OpenLoop())
    assert open_loop.x[:, 0].min() < S_MIN - 0.03  # the push alone breaks the bound

    def barrier_for(system):
        return HOCBF(system, system.x[0] - S_MIN, [linear(30.0), linear(30.0)], name="smin")

    safe = _run(mass_damper, HOCBFFilter(exact, barrier_for(exact), _push, U_MAX))
    assert safe.x[:, 0].min() >= S_MIN - 2e-4  # sampled-data HOCBF: tiny inter-sample excess only
    assert safe.x[-1, 0] < S_MIN + 0.01  # and it does push up to the bound, not stop early

    # a wrong nominal model (stiffer spring, less damping) lets the filter push too hard
    wrong = damper_coordinates(c=1.3e4, d=5.0)
    wrong_barrier = barrier_for(wrong)
    nominal = _run(mass_damper, HOCBFFilter(wrong, wrong_barrier, _push, U_MAX))
    assert nominal.x[:, 0].min() < S_MIN - 0.05

    # learn Δβ(x) from that run's data (4.9) and filter with a + μ − ψσ
    data = residuals_from_trajectory(
        nominal, ResidualTarget(wrong_barrier), noise_std=0.0, stop_at_violation=False
    )
    gp = GaussianProcess(length_scale=[0.05, 1.0], signal_std=500.0, noise_std=1.0)
    gp.fit(data.X, data.y, optimize=True)
    learned = _run(mass_damper, HOCBFFilter(wrong, wrong_barrier, _push, U_MAX, gp=gp))
    assert learned.x[:, 0].min() >= S_MIN - 2e-4
    assert learned.x[-1, 0] < S_MIN + 5e-3  # safe without giving up the push
