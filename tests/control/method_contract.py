"""The contract check every registered method passes (shared by the per-chapter contract files).

A chapter's contract file (``test_method_contract.py`` for the concepts and Chapters 4 and 6,
``test_chapter<N>_contract.py`` for the others) holds one case per method of its chapter and calls
:func:`check_contract` on each; :data:`CONTRACT_FILES` says which file covers which registry
chapter, so a method registered under a chapter without a contract file fails the registry check.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gpsafe.control import SafeController, Status, available, make
from gpsafe.sim import simulate
from gpsafe.sim.episode import run_native_episode
from gpsafe.sim.native import NativePlant

DT, T_FINAL = 0.05, 1.0

#: registry chapter -> the test file holding the contract cases of its methods
CONTRACT_FILES = {
    "concept": "test_method_contract.py",
    "ch3": "test_chapter3_contract.py",
    "ch4": "test_method_contract.py",
    "ch5": "test_chapter5_contract.py",
    "ch6": "test_method_contract.py",
}

#: every block class of the package -> a registered method whose controller holds one: that method's
#: contract case is the block's (crocoddyl's "every model through one contract"); a new block
#: class without a line here fails test_every_block_class_is_in_a_contract_case. Keys may name a
#: contract case with its variant (``"clf-qp[gp]"``).
BLOCK_WITNESS = {
    "HOCBFRow": "hocbf",
    "HOCBFFamilyRows": "hocbf[family]",
    "CLFRow": "clf-hocbf-qp",
    "GPResidual": "gp-hocbf",
    "CompoundGPCone": "compound-gp-cone",
    "CompoundGPRows": "clf-qp[gp]",
    "BiasMargin": "ft-hocbf",
    "RobustVertices": "robust-hocbf",
    "GainEstimateCone": "aft-gp-hocbf-socp",
    "GainVertices": "robust-gp-hocbf",
    "TrackingLaw": "gp-aftc",
    "NNFiniteTimeLaw": "nn-ftaftc",
}


def block_classes() -> set[type]:
    """The concrete block classes the package defines (after every catalogue module is imported):
    the subclasses of ``Block`` in ``gpsafe``, bar the abstract bases (``Modifier``, ``_``-names)."""
    from gpsafe.control.composition.blocks import Block, Modifier

    available()  # imports every catalogue module
    seen, todo = set(), [Block]
    while todo:
        for sub in todo.pop().__subclasses__():
            if sub not in seen:
                seen.add(sub)
                todo.append(sub)
    return {
        c
        for c in seen
        if c.__module__.startswith("gpsafe.") and c is not Modifier and not c.__name__.startswith("_")
    }


#: Python-step-only diagnostics (the C++ policy does not compute them)
PYTHON_ONLY_DIAGNOSTICS = {"solve_time", "thm641", "lemma642", "lemma643_zeta"}


def methods_of(chapters: set[str] | frozenset[str]) -> set[str]:
    """The registered method names whose registry chapter is in ``chapters``."""
    return {n for n, info in available().items() if info.chapter in chapters}


def chapters_of(filename: str) -> set[str]:
    """The registry chapters whose contract cases ``filename`` holds."""
    return {c for c, f in CONTRACT_FILES.items() if f == filename}


def no_retry(ctrl: SafeController) -> None:
    """The compiled chain has no Ipopt retry: compare like with like."""
    ctrl.filter.retry_with_reference = False
    if isinstance(ctrl.reference, SafeController):
        no_retry(ctrl.reference)


def check_contract(
    name: str,
    models: Any,
    args: tuple[Any, ...],
    kw: dict[str, Any],
    t_final: float = T_FINAL,
    dt: float = DT,
    x0: Any = None,
) -> SafeController:
    """Build ``name`` by registry name; the Python loop and the C++ episode of the same controller
    give the same trajectory and diagnostics, statuses are valid, a NaN state is refused."""
    ctrl = make(name.split("[")[0], *args, **kw)
    assert isinstance(ctrl, SafeController) and ctrl.method in available()
    held = {type(b).__name__ for b in ctrl.blocks}
    for block, case in BLOCK_WITNESS.items():  # the block this case stands for is really in it
        if case == name:
            assert block in held, f"{name}: no {block} among its blocks {sorted(held)}"
    no_retry(ctrl)
    x0 = models.x0 if x0 is None else np.asarray(x0, dtype=float)
    # a controller that learns online (ctrl.online) learns in both engines, each on its own copy
    # of the GPs as they are now: the Python loop through the Learner hook, the episode by `learn`
    online = ctrl.online is not None
    native_gps = [copy.deepcopy(gp) for gp in ctrl.gps] if online else None
    n0 = [gp.n_train_ for gp in ctrl.gps] if online else []
    # Python loop
    traj = simulate(
        NativePlant(models.true), ctrl, t_final, dt, x0=x0, progress=False, learner=ctrl if online else None
    )
    # the same controller, compiled, inside the C++ episode
    names = ctrl.diagnostic_names
    args = ctrl.native_episode_args()
    if online:
        args["gps"] = native_gps
    native = run_native_episode(NativePlant(models.true), t_final=t_final, dt=dt, x0=x0, **args)
    np.testing.assert_allclose(native.x, traj.x, rtol=1e-10, atol=1e-8)
    if online:  # the same points (the Python hook also observes the last interval: at most one more)
        for gp_py, gp_c, k in zip(ctrl.gps, native_gps, n0, strict=True):
            added = gp_c.n_train_ - k
            assert 0 <= gp_py.n_train_ - k - added <= 1
            if added == 0:
                continue
            np.testing.assert_allclose(
                gp_c.X_train_[k:], gp_py.X_train_[k : k + added], rtol=1e-10, atol=1e-10
            )
            np.testing.assert_allclose(
                gp_c.y_train_[k:], gp_py.y_train_[k : k + added], rtol=1e-10, atol=1e-10
            )
    np.testing.assert_allclose(native.u_command, traj.u_cmd[:-1], rtol=1e-10, atol=1e-8)
    codes = {s.code for s in Status}
    status = native.diagnostics["status"]
    assert set(np.unique(status)) <= codes, np.unique(status)
    for key in names:  # every C++ diagnostic is a Python diagnostic with the same values
        col = f"diag.{key}"
        assert col in traj.columns, key
        np.testing.assert_allclose(native.diagnostics[key], traj[col][:-1], rtol=1e-9, atol=1e-8, err_msg=key)
    extra = {c[5:].split("[")[0] for c in traj.group("diag")} - {k.split("[")[0] for k in names}
    assert extra <= PYTHON_ONLY_DIAGNOSTICS, extra
    assert {"status", "feasible", "fallback", "margin", "u_ref"} <= {k.split("[")[0] for k in names}
    # a NaN state: a clear error in Python, a NaN input (never a silent control) from the policy
    bad = np.full(models.nominal.n, math.nan)
    with pytest.raises(ValueError, match="non-finite"):
        ctrl.step(0.0, bad)
    u = ctrl.policy()(bad, 0.0, ctrl.posterior_input(x0), ctrl.episode_s0)[0]
    assert np.isnan(np.asarray(u)).all()
    return ctrl


def missing_contract_files() -> list[str]:
    """The contract files named in :data:`CONTRACT_FILES` that are missing (for the registry check)."""
    here = Path(__file__).parent
    return sorted(f for f in set(CONTRACT_FILES.values()) if not (here / f).is_file())
