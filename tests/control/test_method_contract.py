"""The contract every registered method keeps (:func:`method_contract.check_contract`): built by name
on its plant, it runs in the Python loop and in the C++ episode with the same trajectory, reports
valid statuses and the same diagnostics, and refuses a NaN state. This file holds the cases of the
concepts and of Chapters 4 and 6; adding a method = one line in ``CASES`` (or in its chapter's
contract file, see ``method_contract.CONTRACT_FILES``)."""

from __future__ import annotations

import numpy as np
import pytest
from method_contract import (
    BLOCK_WITNESS,
    CONTRACT_FILES,
    DT,
    T_FINAL,
    block_classes,
    chapters_of,
    check_contract,
    methods_of,
    missing_contract_files,
    no_retry,
)

from gpsafe.control import SafeController, available, make
from gpsafe.learning import AffineDotProductGP, CompoundGP, GaussianProcess
from gpsafe.sim import simulate
from gpsafe.sim.episode import run_native_episode
from gpsafe.sim.native import NativePlant
from gpsafe.systems import acc_ch4
from gpsafe.thesis.ch6 import runs as ch6


def _robot_gps(rng):
    X = rng.uniform(-3, 3, size=(30, 4))
    U = rng.uniform(-1, 1, size=(30, 2))
    y = 0.1 * X[:, 2] - 0.2 * X[:, 3] + 0.3 * U[:, 0] * X[:, 0] + 0.05 * rng.normal(size=30)
    s = ch6.robot_setup()
    return {
        "compound": CompoundGP(**s.compound, noise_std=0.5).fit(X, U, y),
        "sk": GaussianProcess(**s.sk, noise_std=0.5).fit(X, y),
        "adp": AffineDotProductGP(**s.adp, noise_std=0.5).fit(X, U, y),
    }


def _acc_gps(rng):
    X = rng.uniform([10, 0], [30, 150], size=(30, 2))
    y = -(12 * X[:, 0] - 2) / 1650 + 1e-3 * rng.normal(size=30)
    gp_h = GaussianProcess(length_scale=[5.0, 50.0], signal_std=0.02, noise_std=0.005).fit(X, y)
    gp_V = GaussianProcess(length_scale=[5.0, 50.0], signal_std=0.5, noise_std=0.05).fit(X, 10 * y)
    U = rng.uniform(-3000, 3000, size=(30, 1))
    adp = AffineDotProductGP(n_inputs=1, length_scale=[5.0, 50.0], signal_std=1e-5, noise_std=0.005).fit(
        X, U, y
    )
    compound6 = CompoundGP(**ch6.acc_setup("nominal").compound, noise_std=0.005).fit(X, U, y)
    return {"h": gp_h, "V": gp_V, "adp4": adp, "compound6": compound6}


@pytest.fixture(scope="module")
def plants():
    rng = np.random.default_rng(0)
    robot = ch6.robot_setup()
    acc = ch6.acc_setup("nominal")
    return {"robot": robot, "acc6": acc, "acc4": acc_ch4(), "gps": {**_robot_gps(rng), **_acc_gps(rng)}}


def _robot(p, **kw):
    s = p["robot"]
    common = {"params": s.models.objective_params, "reference": s.reference(), "goal": s.goal}
    return s.models, (s.models.nominal, s.h), {**common, **kw}


def _acc4(p, **kw):
    return p["acc4"], (p["acc4"],), kw


def _acc6(p, **kw):
    s = p["acc6"]
    return (
        s.models,
        (s.models.nominal, s.h),
        {"params": s.models.objective_params, "reference": s.reference(), **kw},
    )


def _clf(p, **kw):
    s = p["acc6"]
    P = s.models.nominal.params.as_dict()
    ref = s.reference()
    return (
        s.models,
        (s.models.nominal, s.clf),
        {
            "weight": P["m"] ** 2,
            "u_nominal": ref.reference,
            "params": s.models.objective_params,
            **kw,
        },
    )


def _clf_gp(p):
    return _clf(p, gp=p["gps"]["compound6"], psi_f=1.0, psi_g=1.0)


def _egp(p):
    s = p["robot"]
    return {"gp": p["gps"]["compound"], "psi_f": s.psi_f, "psi_g": s.psi_g}


def _vertices(p):
    s = p["robot"]  # two of the four uncertain parameters: 4 vertex rows (a smaller program to compile)
    return {"true_system": s.models.true, "intervals": {k: s.intervals[k] for k in ("dx3", "dx4")}}


def _ft(p, onset=0.5):
    return {"du_max": p["robot"].du_max, "fault_time": onset}


def _ch4gp(p):
    return {"gp_h": p["gps"]["h"], "gp_V": p["gps"]["V"]}


#: method name -> (plant models, positional args, keyword args) — one line per registered method
CASES = {
    "hocbf": lambda p: _robot(p),
    "ch6-nominal": lambda p: _robot(p),
    "clf-hocbf-qp": lambda p: _acc4(p),
    "ft-hocbf": lambda p: _robot(p, **_ft(p)),
    "gp-hocbf": lambda p: _acc4(p, **_ch4gp(p), psi=1.2),
    "gp-clf-hocbf-qp": lambda p: _acc4(p, **_ch4gp(p)),
    "gp-hocbf-no-ft": lambda p: _acc4(p, **_ch4gp(p)),
    "gp-adp-ref38": lambda p: _acc4(p, gp=p["gps"]["adp4"]),
    "ft-gp-hocbf": lambda p: _acc4(
        p, **_ch4gp(p), psi=1.2, du_max=300.0, detection_time=0.5, fault_time_tol=1e-12
    ),
    "ft-gp-clf-hocbf-qp": lambda p: _acc4(p, **_ch4gp(p), du_max=300.0, detection_time=0.5),
    "gp-sk": lambda p: _robot(p, gp=p["gps"]["sk"], psi=1.9),
    "compound-gp-cone": lambda p: _robot(p, **_egp(p)),
    "egpbarrier": lambda p: _robot(p, **_egp(p)),
    "egpbarrier-socp": lambda p: _robot(p, **_egp(p)),
    "egpbarrier-joint": lambda p: _robot(p, **_egp(p)),
    "gp-adp-l": lambda p: _robot(p, gp=p["gps"]["adp"], psi=0.85),
    "gp-adp-h": lambda p: _robot(p, gp=p["gps"]["adp"], psi=1.7),
    "ft-compound-gp-cone": lambda p: _robot(p, **_egp(p), **_ft(p)),
    "ft-egpbarrier": lambda p: _robot(p, **_egp(p), **_ft(p)),
    "ft-egpbarrier-socp": lambda p: _robot(p, **_egp(p), **_ft(p)),
    "ft-egpbarrier-joint": lambda p: _robot(p, **_egp(p), **_ft(p)),
    "robust-hocbf": lambda p: _robot(p, **_vertices(p)),
    "ch6-robust": lambda p: _robot(p, **_vertices(p)),
    "ft-robust-hocbf": lambda p: _robot(p, **_vertices(p), **_ft(p)),
    "ch6-ft-robust": lambda p: _robot(p, **_vertices(p), **_ft(p)),
    "clf-qp": lambda p: _clf(p),
}


def _family(p):
    """The robot's obstacle (6.34) and a second disc as one barrier family (data: run-time values)."""
    from gpsafe import BarrierFamily

    models, (nominal, _), kw = _robot(p)
    discs = BarrierFamily(
        lambda x, c: (x[0] - c[0]) ** 2 + (x[1] - c[1]) ** 2 - c[2] ** 2, [[-1.0, 1.0, 1.0], [2.0, -2.0, 0.5]]
    )
    kw = {k: v for k, v in kw.items() if k != "goal"}  # several barriers: the per-barrier composition
    return models, (nominal, {"obstacle": discs}), kw


#: second cases of a method, for a block only its variant holds (``name[variant]``)
VARIANTS = {
    "clf-qp[gp]": _clf_gp,
    "hocbf[family]": _family,
}


def _needs_nothing(name: str) -> bool:
    """A barrier method that requires no option runs on the robot without a CASES line."""
    info = available()[name]
    return info.concept == "barrier" and not info.required and info.short_path is None


#: the registered methods of this file's chapters with no CASES line that run as they are
AUTO = {
    n: (lambda p: _robot(p))
    for n in sorted(methods_of(chapters_of("test_method_contract.py")) - set(CASES))
    if _needs_nothing(n)
}


def test_every_registered_method_has_a_contract_case():
    missing = methods_of(chapters_of("test_method_contract.py")) - set(CASES) - set(AUTO)
    assert not missing, f"add a CASES line (it needs options to run) for: {sorted(missing)}"
    assert not set(CASES) - methods_of(chapters_of("test_method_contract.py")), (
        "CASES names unregistered methods"
    )


def test_a_method_that_needs_nothing_is_picked_up_by_itself(monkeypatch):
    from gpsafe.control.methods import registry
    from gpsafe.control.methods.barrier import make_hocbf

    registry.available()
    monkeypatch.setitem(
        registry._REGISTRY,
        "toy-barrier",
        registry.MethodInfo("toy-barrier", make_hocbf, "concept", "a toy", {"method": "hocbf"}, "barrier"),
    )
    assert _needs_nothing("toy-barrier") and "toy-barrier" not in CASES


def test_every_registry_chapter_has_a_contract_file():
    assert {info.chapter for info in available().values()} <= set(CONTRACT_FILES)
    assert missing_contract_files() == []


def test_every_block_class_is_in_a_contract_case():
    """Each block class of the package runs through the contract in the case of a method that holds
    it (check_contract asserts the block is among that controller's blocks)."""
    names = {c.__name__ for c in block_classes()}
    assert len(names) == len(block_classes()), "two block classes share a name"
    missing = names - set(BLOCK_WITNESS)
    assert not missing, f"name a registered method holding each of {sorted(missing)} in BLOCK_WITNESS"
    assert not set(BLOCK_WITNESS) - names, "BLOCK_WITNESS names a block class that does not exist"
    for block, case in BLOCK_WITNESS.items():
        assert case.split("[")[0] in available(), (block, case)
        if "[" in case:
            assert case in VARIANTS, f"{block}: the variant case {case} is not in VARIANTS"


def test_a_new_block_class_without_a_contract_case_is_found():
    from gpsafe.control.composition.blocks import Block

    fake = type("FakeRow", (Block,), {"__module__": "gpsafe.control.composition.fake"})
    try:
        assert fake in block_classes() and "FakeRow" not in BLOCK_WITNESS
    finally:
        del fake
        import gc

        gc.collect()  # drop the class from Block.__subclasses__()
    assert "FakeRow" not in {c.__name__ for c in block_classes()}


@pytest.mark.parametrize("name", sorted({**CASES, **AUTO, **VARIANTS}))
def test_method_contract(plants, name):
    models, args, kw = {**CASES, **AUTO, **VARIANTS}[name](plants)
    check_contract(name, models, args, kw)


def test_a_scikit_learn_gp_runs_in_python_and_is_refused_by_the_episode(plants):
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF

    s = plants["robot"]
    rng = np.random.default_rng(2)
    X = rng.uniform(-3, 3, size=(20, 4))
    sk = GaussianProcessRegressor(RBF(1.5), alpha=0.25).fit(X, 0.1 * X[:, 2])
    _, args, kw = _robot(plants, gp=sk, psi=1.9)
    ctrl = make("gp-sk", *args, **kw)
    out = ctrl.step(0.0, s.models.x0)
    mean, std = sk.predict(s.models.x0[None], return_std=True)
    assert out.diagnostics["h.gp_mean"] == pytest.approx(mean[0])
    assert out.diagnostics["h.gp_std"] == pytest.approx(std[0])
    with pytest.raises(TypeError, match="Python loop only"):
        ctrl.policy()


def test_online_learning_is_the_same_in_python_and_in_the_episode(plants):
    """Chapter 4's online learning (4.9): the same learn Function adds the same points in the
    Python loop (Learner hook) and in the C++ episode; none after the detection time."""
    import copy

    models = plants["acc4"]
    runs = {}
    for engine in ("python", "native"):
        gp_h, gp_V = copy.deepcopy(plants["gps"]["h"]), copy.deepcopy(plants["gps"]["V"])
        n0 = gp_h.n_train_
        ctrl = make(
            "ft-gp-clf-hocbf-qp", models, gp_h=gp_h, gp_V=gp_V, du_max=300.0, detection_time=0.5, online=True
        )
        no_retry(ctrl)
        if engine == "python":
            traj = simulate(
                NativePlant(models.true), ctrl, T_FINAL, DT, x0=models.x0, learner=ctrl, progress=False
            )
            x, u = traj.x, traj.u_cmd[:-1]
            assert ctrl.online.added == 10 and ctrl.online.refused == 10  # [0, 0.5) learned, [0.5, 1) not
        else:
            res = run_native_episode(
                NativePlant(models.true), t_final=T_FINAL, dt=DT, x0=models.x0, **ctrl.native_episode_args()
            )
            x, u = res.x, res.u_command
            assert res.learned.sum(axis=0).tolist() == [10, 10]
        assert gp_h.n_train_ == n0 + 10 and gp_V.n_train_ == n0 + 10
        runs[engine] = (x, u, gp_h.X_train_[n0:].copy(), gp_h.y_train_[n0:].copy(), gp_V.y_train_[n0:].copy())
    for a, b in zip(runs["python"], runs["native"], strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)
    # the points are the (4.9) measurements: near the true residual −ΔF_r/m at the midpoint
    v, y = runs["native"][2][:, 0], runs["native"][3]
    assert np.allclose(y, -(12 * v - 2) / 1650, atol=0.02)


def test_a_controller_as_the_reference_runs_in_the_same_policy(plants):
    """The ACC of Chapter 6: FT-EGPBarrier whose reference is the GP-CLF program (a second
    SafeController with its own compound GP) — both programs and both GPs in ONE C++ policy."""
    s = ch6.acc_setup("gp")
    pm = s.models
    rng = np.random.default_rng(5)
    X = rng.uniform([15, 20], [30, 120], size=(30, 2))
    U = rng.uniform(-3000, 3000, size=(30, 1))
    y = -0.05 * X[:, 0] + 1e-4 * U[:, 0] + 0.01 * rng.normal(size=30)
    gps = {
        "compound": CompoundGP(**s.compound, noise_std=0.5).fit(X, U, y),
        "clf": CompoundGP(**s.compound, noise_std=0.5).fit(X, U, 2 * y),
    }
    ctrl = ch6.build("ft-egpbarrier", s, gps, 0.5)
    assert isinstance(ctrl.reference, SafeController) and ctrl.gps == [gps["compound"], gps["clf"]]
    no_retry(ctrl)
    traj = simulate(NativePlant(pm.true), ctrl, T_FINAL, DT, x0=pm.x0, progress=False)
    native = run_native_episode(
        NativePlant(pm.true), t_final=T_FINAL, dt=DT, x0=pm.x0, **ctrl.native_episode_args()
    )
    np.testing.assert_allclose(native.x, traj.x, rtol=1e-10, atol=1e-8)
    np.testing.assert_allclose(native.u_command, traj.u_cmd[:-1], rtol=1e-10, atol=1e-6)
    np.testing.assert_allclose(native.diagnostics["u_ref"], traj["diag.u_ref"][:-1], rtol=1e-10, atol=1e-6)
    assert np.ptp(native.diagnostics["u_ref"]) > 0  # the reference program is active
