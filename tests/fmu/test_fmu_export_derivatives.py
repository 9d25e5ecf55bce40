"""Directional derivatives and ModelStructure of every exported FMU (every plant, every fault mode).

Each exported FMU is instantiated through fmpy; at a random point (states, inputs, fault variables and
parameters all moved off their defaults) every column of ``fmi2GetDirectionalDerivative`` over all
unknowns (the state outputs and the derivatives) and all knowns (states, inputs, fault variables,
parameters) is compared with

* CasADi's Jacobian of ``[x; f + g (theta u + bias)]`` built here from the system's symbols (1e-9,
  relative to the entry with a floor of 1e-6 of the column's scale), in initialization and in
  continuous-time mode;
* central finite differences of the FMU's own ``fmi2GetDerivatives`` (1e-6 relative to the column
  scale and to the round-off ``|xdot| / |value|``).

The declared ``ModelStructure`` (outputs, derivatives, initial unknowns) must equal the structural
sparsity of that Jacobian over the knowns of each list (FMI 2.0: outputs/derivatives depend on states
and inputs, initial unknowns also on ``initial="exact"`` parameters).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from conftest import PLANT_NAMES, input_sequence
from fmpy import read_model_description
from fmpy.fmi2 import fmi2Real
from test_fmu_export import _instantiated

from gpsafe.cli import plant_model
from gpsafe.fmu._common import FAULT_MODES
from gpsafe.systems import plants

CASES = [
    (name, which, fault)
    for name in PLANT_NAMES
    for which, fault in (("true", "none"), ("nominal", "none"), ("true", "parameters"), ("true", "inputs"))
]


def test_fmu_every_bundled_plant_is_covered():
    """The cases are every plant factory of gpsafe.systems.plants (a new plant cannot be missed)."""
    factories = {n for n in plants.__all__ if n != "PlantModels"}
    assert factories == set(PLANT_NAMES)
    assert {f for _, _, f in CASES} == set(FAULT_MODES)


def _reference(system, fault):
    """Names of unknowns/knowns and the CasADi Jacobian function (x, u, theta, bias, p) -> J."""
    th, bi = ca.SX.sym("theta", system.m), ca.SX.sym("bias", system.m)
    rhs = system.rhs(th * system.u + bi)
    unknowns = [*system.state_names, *(f"der({s})" for s in system.state_names)]
    theta = [f"theta_{n}" for n in system.input_names] if fault != "none" else []
    bias = [f"bias_{n}" for n in system.input_names] if fault != "none" else []
    syms = [system.x, system.u] + ([th, bi] if theta else []) + [system.p]
    knowns = [*system.state_names, *system.input_names, *theta, *bias, *system.param_names]
    jac = ca.jacobian(ca.vertcat(system.x, rhs), ca.vertcat(*syms))
    fn = ca.Function("reference_jacobian", [system.x, system.u, th, bi, system.p], [jac])
    sparsity = np.array(ca.DM(jac.sparsity(), 1)).astype(bool)
    return unknowns, knowns, fn, sparsity


def _point(system, x0, seed):
    rng = np.random.default_rng(seed)
    x = np.asarray(x0, dtype=float) + 0.1 * (1.0 + np.abs(x0)) * rng.normal(size=system.n)
    u = input_sequence(system, 1, seed=seed)[0]
    th = rng.uniform(0.5, 1.0, system.m)
    bias = 0.1 * (1.0 + np.abs(u)) * rng.normal(size=system.m)
    p = system.param_defaults * rng.uniform(0.8, 1.2, len(system.params))
    return x, u, th, bias, p


def _assert_columns(fmu, vr, unknowns, knowns, J, what):
    """Every column (one known seeded at a time) and one mixed seed against J."""
    uvr = [vr[n] for n in unknowns]
    for k, name in enumerate(knowns):
        col = np.asarray(fmu.getDirectionalDerivative(uvr, [vr[name]], [1.0]))
        scale = np.max(np.abs(J[:, k]))
        err = np.abs(col - J[:, k])
        bad = err > 1e-9 * (np.abs(J[:, k]) + 1e-6 * scale)
        assert not bad.any(), (
            f"{what}: d{[unknowns[i] for i in np.nonzero(bad)[0]]}/d{name}: "
            f"FMU {col[bad]} vs CasADi {J[bad, k]}"
        )
    seed = np.random.default_rng(1).normal(size=len(knowns))
    mixed = np.asarray(fmu.getDirectionalDerivative(uvr, [vr[n] for n in knowns], list(seed)))
    bound = np.abs(J) @ np.abs(seed)
    np.testing.assert_array_less(np.abs(mixed - J @ seed), 1e-9 * bound + 1e-300, err_msg=what)


def _derivatives(fmu, n):
    buf = (fmi2Real * n)()
    fmu.getDerivatives(buf, n)
    return np.array(buf[:])


def _finite_differences(fmu, vr, knowns, values, n):
    """Central differences of fmi2GetDerivatives w.r.t. each known (set through fmi2SetReal)."""
    cols, scales = [], []
    for name in knowns:
        v = values[name]
        h = 1e-6 * max(1.0, abs(v))
        fmu.setReal([vr[name]], [v + h])
        fp = _derivatives(fmu, n)
        fmu.setReal([vr[name]], [v - h])
        fm = _derivatives(fmu, n)
        fmu.setReal([vr[name]], [v])
        cols.append((fp - fm) / (2.0 * h))
        scales.append(max(1.0, abs(v)))
    return np.array(cols).T, np.array(scales)


@pytest.mark.parametrize(("name", "which", "fault"), CASES)
def test_fmu_directional_derivatives_every_pair(exported, tmp_path, name, which, fault):
    system, x0, _ = plant_model(name, which)
    path = exported(name, which, fault)
    md, fmu = _instantiated(path, tmp_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unknowns, knowns, jac, _ = _reference(system, fault)
    x, u, th, bias, p = _point(system, x0, seed=CASES.index((name, which, fault)))
    values = dict(zip(knowns, [*x, *u, *((*th, *bias) if fault != "none" else ()), *p], strict=True))
    J = np.asarray(jac(x, u, th if fault != "none" else 1.0, bias if fault != "none" else 0.0, p))

    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([vr[k] for k in knowns], [values[k] for k in knowns])
    _assert_columns(fmu, vr, unknowns, knowns, J, f"{path.name} (initialization mode)")

    # the FMU's own derivatives, differenced, agree with its directional derivatives
    fd, vscale = _finite_differences(fmu, vr, knowns, values, system.n)
    ders = [vr[d] for d in unknowns[system.n :]]
    dd = np.array([fmu.getDirectionalDerivative(ders, [vr[k]], [1.0]) for k in knowns]).T
    xdot = _derivatives(fmu, system.n)
    tol = 1e-6 * (np.abs(dd) + np.max(np.abs(dd), axis=0) + np.max(np.abs(xdot)) / vscale)
    assert (np.abs(fd - dd) <= tol).all(), f"{path.name}: finite differences {fd} vs directional {dd}"

    fmu.exitInitializationMode()
    fmu.enterContinuousTimeMode()
    _assert_columns(fmu, vr, unknowns, knowns, J, f"{path.name} (continuous-time mode)")
    fmu.terminate()
    fmu.freeInstance()


@pytest.mark.parametrize(("name", "which", "fault"), CASES)
def test_fmu_model_structure_is_the_jacobian_sparsity(exported, name, which, fault):
    system, _, _ = plant_model(name, which)
    md = read_model_description(str(exported(name, which, fault)))
    unknowns, knowns, _, sparsity = _reference(system, fault)
    causality = {v.name: v.causality for v in md.modelVariables}
    # FMI 2.0: knowns of outputs/derivatives are the states and inputs; of the initial unknowns also
    # the exact parameters (every parameter here)
    continuous = [k for k in knowns if k in system.state_names or causality[k] == "input"]

    def expected(unknown, among):
        row = sparsity[unknowns.index(unknown)]
        return {k for j, k in enumerate(knowns) if row[j] and k in among}

    def declared(items):
        return {d.variable.name: {x.name for x in d.dependencies} for d in items}

    assert declared(md.outputs) == {s: expected(s, continuous) for s in system.state_names}
    ders = [f"der({s})" for s in system.state_names]
    assert declared(md.derivatives) == {d: expected(d, continuous) for d in ders}
    assert declared(md.initialUnknowns) == {d: expected(d, knowns) for d in ders}
