"""Contract cases of the Chapter 5 methods (:func:`method_contract.check_contract`): each, built by
name on its plant of Section 5.5, runs in the Python loop and in the C++ episode with the same
trajectory and diagnostics (the gain estimator's state included: it decides ``Θ̂`` and the cone),
reports valid statuses and refuses a NaN state.  The detection time is inside the 1 s horizon so
both branches (before / after detection) are compared."""

from __future__ import annotations

import numpy as np
import pytest
from method_contract import chapters_of, check_contract, methods_of

from gpsafe.learning import GaussianProcess
from gpsafe.thesis.ch5 import runs as ch5

DETECT = 0.5  # inside the contract horizon (1 s)


@pytest.fixture(scope="module")
def setups():
    rng = np.random.default_rng(5)
    acc, robot = ch5.acc_setup(), ch5.robot_setup()
    Xa = rng.uniform([0, 10, 20], [200, 25, 120], size=(30, 3))
    ya = -(0.6 + 3 * Xa[:, 1] + 2 * Xa[:, 1] ** 2) / 1650 * 3.0 + 0.05 * rng.normal(size=30)
    Xr = rng.uniform(-3, 3, size=(30, 4))
    yr = 0.2 * (Xr[:, 0] + 1) + 1.6 * (Xr[:, 1] - 1) + 0.05 * rng.normal(size=30)
    gp_a = GaussianProcess(length_scale=[50.0, 5.0, 50.0], signal_std=2.0, noise_std=0.1).fit(Xa, ya)
    gp_r = GaussianProcess(**ch5.GP_HYPER, noise_std=ch5.NOISE_STD).fit(Xr, yr)
    return {"acc": (acc, gp_a), "robot": (robot, gp_r)}


def _case(plant: str, name: str):
    def build(p):
        setup, gp = p[plant]
        opts = {**ch5.common_options(setup), **ch5.method_options(name, setup, gp, DETECT)}
        if "eta" in opts:  # one RK4 substep: the same code path, a smaller program to compile
            opts["substeps"] = 1
        return setup.models, (setup.models.nominal, setup.h), opts

    return build


#: concept recipes (``hocbf``, ``gp-hocbf``: the HOCBF and GP-HOCBF baselines) have their cases in
#: test_method_contract.py; the H/L variants share the compiled policy of their AFT method (the
#: initial estimate is controller state), so they add no compile
_ACC = [m for m in ch5.ACC_METHODS] + ["aft-gp-cbf-socp"]
_ROBOT = [m for m in ch5.ROBOT_METHODS if m not in ("hocbf", "gp-hocbf")] + ["aft-gp-hocbf-socp"]
CASES = {**{n: _case("acc", n) for n in _ACC}, **{n: _case("robot", n) for n in _ROBOT}}


def test_every_chapter5_method_has_a_contract_case():
    assert set(CASES) == methods_of(chapters_of("test_chapter5_contract.py"))


@pytest.mark.parametrize("name", sorted(CASES))
def test_method_contract(setups, name):
    models, args, kw = CASES[name](setups)
    ctrl = check_contract(name, models, args, kw)
    if hasattr(ctrl, "estimator") or name.startswith("robust"):
        assert ctrl.fault_time == (DETECT if not name.startswith("robust") else -np.inf)
