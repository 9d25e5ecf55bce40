"""The controller FMU (gpsafe.deploy.export_controller_fmu): fmpy's validation, a closed loop with a
plant FMU co-simulated through fmpy that gives gpsafe's own loop (simulate on the same plant FMU,
Co-Simulation) to 1e-9, for a plain HOCBF filter, a GP-HOCBF filter with a detection input and the
Chapter 5 gain estimator (stateful); the FMU state restored bit for bit."""

from __future__ import annotations

import shutil

import casadi as ca
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from gpsafe import ControlAffineSystem, safety_filter
from gpsafe.control import make
from gpsafe.deploy import cosimulate, export_controller_fmu
from gpsafe.deploy.cosim import FMUSlave
from gpsafe.faults import ActuatorFault
from gpsafe.faults.delay import ComputationDelay
from gpsafe.fmu import FMUPlant, export_fmu
from gpsafe.learning import GaussianProcess
from gpsafe.sim import simulate
from gpsafe.systems import acc_ch5

pytestmark = pytest.mark.skipif(
    shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler"
)


def _cart(push=0.0, name="cart"):
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    sys_ = ControlAffineSystem(
        x,
        u,
        f=ca.vertcat(x[1], push),
        g=ca.vertcat(0, 1),
        u_bounds=(-2, 2),
        state_names=("p", "v"),
        name=name,
    )
    return sys_, x


def _python_loop(plant_fmu, ctrl, t_final, dt, x0, states, inputs, faults=None):
    plant = FMUPlant(plant_fmu, inputs=inputs, states=states, mode="CS")
    try:
        traj = simulate(plant, ctrl, t_final, dt, x0=x0, faults=faults, progress=False)
    finally:
        plant.close()
    X = np.column_stack([traj[f"x.{s}"] for s in states])
    U = np.column_stack([traj[f"u_cmd.{s}"][:-1] for s in inputs])
    return traj, X, U


def _same_loop(res, traj, X, U, diag_names):
    scale_x = np.abs(X).max(axis=0) + 1.0
    assert np.all(np.abs(res["x"] - X).max(axis=0) <= 1e-9 * scale_x)
    assert np.abs(res["u"] - U).max() <= 1e-9 * (np.abs(U).max() + 1.0)
    assert np.array_equal(res["status"], traj["diag.status"][:-1].astype(int))
    for nm in diag_names:
        ref = traj[f"diag.{nm}"][:-1]
        got = res["diagnostics"][nm]
        assert np.allclose(got, ref, rtol=1e-9, atol=1e-9 * (np.nanmax(np.abs(ref)) + 1.0), equal_nan=True), (
            nm
        )


def test_hocbf_filter_fmu_validates_and_cosimulates_like_gpsafe(tmp_path):
    cart, x = _cart()
    safe = safety_filter(cart, h=5.0 - x[0], reference=lambda t, x: 2.0)
    pf = export_fmu(cart, tmp_path / "cart.fmu", cs_max_step=1e-3)
    cf = export_controller_fmu(safe, tmp_path / "filter.fmu", name="cart")
    assert validate_fmu(str(cf)) == []
    slave = FMUSlave(cf, "probe")
    try:
        assert slave.names("input") == ["p", "v"]  # the reference is compiled in
        assert slave.vars["status"].type == "Enumeration"
        assert slave.names("parameter") == ["fault_time", "fault_time_tol"]
    finally:
        slave.close()
    res = cosimulate(pf, cf, 6.0, 0.01, x0=[0.0, 0.0])
    traj, X, U = _python_loop(pf, safe, 6.0, 0.01, [0.0, 0.0], ["p", "v"], ["u1"])
    _same_loop(res, traj, X, U, ["beta_0", "beta_1", "margin"])
    assert res["x"][:, 0].max() <= 5.0 and res["x"][-1, 0] > 4.5  # safe, and it got close


def test_reference_as_an_input(tmp_path):
    cart, x = _cart()
    safe = safety_filter(cart, h=5.0 - x[0])  # no reference: u_ref is an FMU input
    pf = export_fmu(cart, tmp_path / "cart.fmu", cs_max_step=1e-3)
    cf = export_controller_fmu(safe, tmp_path / "filter.fmu", name="cart_in")
    assert validate_fmu(str(cf)) == []
    res = cosimulate(pf, cf, 3.0, 0.01, x0=[0.0, 0.0], u_ref=lambda t, x: [2.0 * np.cos(t)])
    ref = safety_filter(cart, h=5.0 - x[0], reference=lambda t, x: 2.0 * ca.cos(t))
    traj, X, U = _python_loop(pf, ref, 3.0, 0.01, [0.0, 0.0], ["p", "v"], ["u1"])
    _same_loop(res, traj, X, U, ["beta_0"])
    with pytest.raises(ValueError, match="u_ref="):
        cosimulate(pf, cf, 1.0, 0.01)


def test_gp_hocbf_filter_with_detection_input(tmp_path):
    """ft-gp-hocbf: the GP of the unmodelled push embedded, the bias margin switched on by the
    FMU's fault_detected input at 1.5 s (the Python loop: fault_time = 1.5)."""
    cart, x = _cart()
    true_cart, _ = _cart(push=0.5, name="true_cart")
    rng = np.random.default_rng(0)
    X = rng.uniform([-1.0, -3.0], [6.0, 3.0], size=(60, 2))
    gp = GaussianProcess(length_scale=[2.0, 2.0], signal_std=1.0, noise_std=1e-3).fit(X, np.full(60, -0.5))
    opts = dict(
        method="ft-gp-hocbf", psi=2.0, gp=gp, du_max=0.3, alphas=[1.0, 2.0], reference=lambda t, x: 2.0
    )
    fmu_ctrl = safety_filter(cart, h=5.0 - x[0], fault_time=None, **opts)  # detection from the input
    py_ctrl = safety_filter(cart, h=5.0 - x[0], fault_time=1.5, **opts)
    pf = export_fmu(true_cart, tmp_path / "true_cart.fmu", cs_max_step=1e-3)
    cf = export_controller_fmu(fmu_ctrl, tmp_path / "gp.fmu", name="gp_cart")
    assert validate_fmu(str(cf)) == []
    res = cosimulate(pf, cf, 4.0, 0.02, x0=[0.0, 0.0], detect_at=1.5)
    traj, Xs, U = _python_loop(pf, py_ctrl, 4.0, 0.02, [0.0, 0.0], ["p", "v"], ["u1"])
    _same_loop(res, traj, Xs, U, ["beta_0", "beta_1", "fault_active"])
    active = res["diagnostics"]["fault_active"]
    assert active[:75].max() == 0 and active[75:].min() == 1  # from the detection at 1.5 s on


def _acc_reference(P, amplitude):
    def ref(t, x):
        v = x[1]
        sin = ca.sin if isinstance(x, (ca.SX, ca.MX)) else np.sin
        return P["f0"] + P["f1"] * v + P["f2"] * v * v + amplitude * P["m"] * 9.81 * sin(2.0 * t)

    return ref


@pytest.fixture(scope="module", params=["ch5-ft-cbf", "aft-gp-cbf-socp"])
def estimator(request, tmp_path_factory):
    """Chapter 5 on the ACC with a gain fault 0.7 at 1 s: ch5-ft-cbf (the FT-CBF with the online gain
    estimator) and aft-gp-cbf-socp (the estimator's cone with a GP of the barrier residual)."""
    method = request.param
    tmp = tmp_path_factory.mktemp("acc")
    pm = acc_ch5(df0=0.0, df1=0.0, df2=0.0)
    P = pm.nominal.params.as_dict()
    extra = {}
    if method.startswith("aft-gp"):
        rng = np.random.default_rng(2)
        X = pm.x0 + rng.uniform([-50.0, -5.0, -40.0], [50.0, 5.0, 40.0], size=(40, 3))
        gp = GaussianProcess(length_scale=[1e3, 3.0, 20.0], signal_std=0.5, noise_std=1e-2)
        extra = dict(gp=gp.fit(X, 0.05 * np.sin(X[:, 1])), psi=0.5)
    opts = dict(
        **extra,
        params=pm.objective_params,
        reference=_acc_reference(P, 0.2),
        alphas=(1.0,),
        theta0=0.9,
        theta_bounds=(0.4, 1.0),
        eta=3.0,
        kappa=3.0,
        fault_time=1.0,
    )
    ctrl = make(method, pm.nominal, pm.safety["headway"], **opts)
    faulty = export_fmu(pm.true, tmp / "acc_fault.fmu", fault="inputs", cs_max_step=1e-3)
    clean = export_fmu(pm.true, tmp / "acc.fmu", cs_max_step=1e-3)
    cf = export_controller_fmu(ctrl, tmp / "aft.fmu", name=method.replace("-", "_"))
    return pm, ctrl, faulty, clean, cf


def test_gain_estimator_fmu_cosimulates_like_gpsafe(estimator):
    pm, ctrl, faulty, clean, cf = estimator
    assert validate_fmu(str(cf)) == []
    assert ctrl.state_names  # stateful: the estimate lives in the controller state
    res = cosimulate(
        faulty, cf, 6.0, 0.02, x0=pm.x0, plant_inputs=lambda t: {"theta_force": 0.7 if t >= 1.0 else 1.0}
    )
    states, inputs = list(pm.true.state_names), list(pm.true.input_names)
    traj, X, U = _python_loop(
        clean, ctrl, 6.0, 0.02, pm.x0, states, inputs, faults=ActuatorFault(1.0, gain=0.7)
    )
    _same_loop(res, traj, X, U, ["aft.theta_hat", "beta_0"])
    th = res["diagnostics"]["aft.theta_hat"]
    assert abs(th[-1] - 0.7) < abs(th[0] - 0.7)  # the estimate moved towards the true gain


def test_fmu_state_round_trip_is_bit_for_bit(estimator):
    pm, _, _, _, cf = estimator
    slave = FMUSlave(cf, "ctrl")
    fmu = slave.fmu
    vr_x = slave.vr(list(pm.true.state_names))
    vr_out = slave.vr([n for n in slave.names("output") if n != "status"])
    rng = np.random.default_rng(5)
    xs = pm.x0 + rng.normal(scale=[0.5, 1.0, 2.0], size=(40, 3))
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()

        def run(k0, k1):
            outs = []
            for k in range(k0, k1):
                fmu.setReal(vr_x, xs[k].tolist())
                outs.append(np.array([*fmu.getReal(vr_out), fmu.getInteger([0])[0]]))
                fmu.doStep(currentCommunicationPoint=k * 0.05, communicationStepSize=0.05)
            return np.array(outs)

        run(0, 25)  # past the fault time: the estimator has moved
        saved = fmu.getFMUstate()
        blob = fmu.serializeFMUstate(saved)
        first = run(25, 40)
        fmu.setFMUstate(saved)
        again = run(25, 40)
        restored = fmu.deSerializeFMUstate(blob)
        fmu.setFMUstate(restored)
        third = run(25, 40)
        assert first.tobytes() == again.tobytes() == third.tobytes()  # bit for bit
        assert np.ptp(first[:, slave.names("output").index("aft.theta_hat")]) > 0  # the state moved
        fmu.freeFMUstate(saved)
        fmu.freeFMUstate(restored)
    finally:
        slave.close()


FACTORY = """
import casadi as ca
from gpsafe import ControlAffineSystem, safety_filter


def cart_filter():
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    cart = ControlAffineSystem(x, u, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), u_bounds=(-2, 2))
    return safety_filter(cart, h=5.0 - x[0])


def not_a_controller():
    return 42
"""


def test_cli_export_fmu_controller(tmp_path, capsys):
    from gpsafe.cli import main

    (tmp_path / "my_filter.py").write_text(FACTORY)
    out = tmp_path / "cli.fmu"
    assert main(["export-fmu", "--controller", f"{tmp_path / 'my_filter.py'}:cart_filter", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    assert validate_fmu(str(out)) == []
    with pytest.raises(SystemExit, match="SafeController"):
        main(["export-fmu", "--controller", f"{tmp_path / 'my_filter.py'}:not_a_controller", str(out)])


def _libcosim_loop(plant_fmu, controller_fmu, steps, dt, states, inputs):
    """The same two FMUs under libcosim (OSP's C++ co-simulation library, FMI Library importer):
    its fixed-step master is a Jacobi scheme."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_step_size(round(dt * 1e9))
    p = ex.add_local_slave(CosimLocalSlave(str(plant_fmu), "plant"))
    c = ex.add_local_slave(CosimLocalSlave(str(controller_fmu), "ctrl"))
    pv = {v.name.decode(): v.reference for v in ex.slave_variables(p)}
    cv = {v.name.decode(): v.reference for v in ex.slave_variables(c)}
    for nm in states:
        ex.connect_real_variables(p, pv[nm], c, cv[nm])
    for nm in inputs:
        ex.connect_real_variables(c, cv[nm], p, pv[nm])
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    X = []
    for _ in range(steps):
        ex.step()
        X.append(obs.last_real_values(p, [pv[nm] for nm in states]))
    return np.array(X)  # the states after each step


def test_a_second_importer_libcosim_runs_the_same_fmus(tmp_path):
    """libcosim (if installed) co-simulates the plant and controller FMUs. Its fixed-step master is
    Jacobi (outputs read after every FMU stepped): the loop it runs is gpsafe's own loop with a
    one-step pipelined computation delay (the first input held: the filter's at x0), which
    simulate() gives to 1e-9 — and fmpy driving the same FMUs with master='jacobi' to 1e-12."""
    pytest.importorskip("libcosimpy")
    cart, x = _cart()
    safe = safety_filter(cart, h=5.0 - x[0], reference=lambda t, x: 2.0)
    pf = export_fmu(cart, tmp_path / "cart.fmu", cs_max_step=1e-3)
    cf = export_controller_fmu(safe, tmp_path / "filter.fmu", name="cart_lc")
    steps, dt = 300, 0.01
    Xl = _libcosim_loop(pf, cf, steps, dt, ["p", "v"], ["u1"])
    res = cosimulate(pf, cf, steps * dt, dt, master="jacobi")
    assert np.abs(Xl - res["x"][1:]).max() <= 1e-12 * (np.abs(res["x"]).max() + 1.0)
    assert np.ptp(res["u"]) > 1.0 and res["x"][:, 0].max() <= 5.0 + 1e-6  # it braked, at the wall
    gs = cosimulate(pf, cf, steps * dt, dt)
    assert np.abs(gs["x"] - res["x"]).max() > 1e-6  # the one-step delay is a different loop
    delay = ComputationDelay(dt, "pipelined", u_initial=safe.step(0.0, [0.0, 0.0]).u)
    plant = FMUPlant(pf, inputs=["u1"], states=["p", "v"], mode="CS")
    try:
        traj = simulate(plant, safe, steps * dt, dt, x0=[0.0, 0.0], delay=delay, progress=False)
    finally:
        plant.close()
    X = np.column_stack([traj["x.p"], traj["x.v"]])
    assert np.all(np.abs(Xl - X[1:]).max(axis=0) <= 1e-9 * (np.abs(X).max(axis=0) + 1.0))


def test_misuse_is_an_fmi_error_never_a_crash(tmp_path):
    from fmpy.fmi1 import FMICallException

    cart, x = _cart()
    cf = export_controller_fmu(safety_filter(cart, h=5.0 - x[0]), tmp_path / "f.fmu", name="cart_bad")
    slave = FMUSlave(cf, "bad")
    fmu = slave.fmu
    vr_x, vr_r, vr_u = slave.vr(["p", "v"]), slave.vr(["u1_ref"]), slave.vr(["u1"])
    try:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        with pytest.raises(FMICallException):
            fmu.setReal(vr_x, [np.nan, 0.0])  # a non-finite measurement
        with pytest.raises(FMICallException):
            fmu.setReal(vr_u, [1.0])  # an output
        with pytest.raises(FMICallException):
            fmu.doStep(currentCommunicationPoint=0.5, communicationStepSize=0.1)  # not the FMU time
        with pytest.raises(FMICallException):
            fmu.deSerializeFMUstate(b"\0" * 64)  # not a state of this FMU
        fmu.setReal(vr_x + vr_r, [4.9, 1.0, 2.0])
        assert fmu.getReal(vr_u)[0] < 0.0  # still works: it brakes before the wall
    finally:
        slave.close()
