"""Issue 24 for filters and controllers: a Ctrl-C while a script builds filters/controllers or
exports an FMU is never lost; bad states, times and references are ValueErrors naming them; the
compiled terms at a state where the model overflows raise instead of returning inf."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from ctrl_c import arm_ctrl_c_in_casadi, needs_default_sigint

from gpsafe import safety_filter
from gpsafe.barriers import compile_terms
from gpsafe.systems import acc_ch6


@pytest.fixture(scope="module")
def acc():
    return acc_ch6()


@pytest.fixture(scope="module")
def safe(acc):
    return safety_filter(acc.nominal, acc.safety["distance"], alphas=[0.5, 1.0], params=acc.objective_params)


@needs_default_sigint
@pytest.mark.parametrize("what", ["safety_filter", "export_fmu"])
def test_ctrl_c_swallowed_by_casadi_still_interrupts(acc, monkeypatch, tmp_path, what):
    state = arm_ctrl_c_in_casadi(monkeypatch)

    def build():
        if what == "safety_filter":
            state["arm"] = True
            return safety_filter(
                acc.nominal, acc.safety["distance"], alphas=[0.5, 1.0], params=acc.objective_params
            )
        from gpsafe.fmu import export_fmu

        state["arm"] = True
        return export_fmu(acc.true, tmp_path / "acc.fmu", x0=acc.x0)

    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):  # before: swallowed, the build finished and returned
        build()
    assert state["signalled"] and time.monotonic() - t0 < 120
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        (dict(x=[22.0 + 1j, 30.0]), r"state must be real, got complex values"),
        (dict(x="ab"), r"state must be 2 real numbers, got the string 'ab'"),
        (dict(x=[22.0, 30.0, 1.0]), r"state must have 2 entries, got 3"),
        (dict(t="0"), r"t must be a real number of seconds, got '0'"),
        (dict(u_ref="abc"), r"u_ref must be 1 real numbers, got the string 'abc'"),
        (dict(u_ref=[1.0 + 2j]), r"u_ref must be real, got complex values"),
    ],
)
def test_bad_step_arguments_are_value_errors_naming_them(safe, kw, match):
    args = {"x": [22.0, 30.0], "t": 0.0, "u_ref": [0.0], **kw}
    with pytest.raises(ValueError, match=match):
        safe(args["x"], args["u_ref"], t=args["t"])


def test_terms_that_overflow_at_a_state_raise(acc):
    pm = acc
    from gpsafe.barriers import HOCBF

    terms = compile_terms(
        pm.nominal, [HOCBF(pm.nominal, pm.safety["distance"], [0.5, 1.0], params=pm.objective_params)]
    )
    ok = terms.evaluate([22.0, 30.0])
    assert all(np.isfinite(v).all() for v in ok.values())
    with pytest.raises(ValueError, match=r"the term\(s\) .* are not finite at the state \[1e\+300, 30.0\]"):
        terms.evaluate([1e300, 30.0])
    with pytest.raises(ValueError, match=r"state must be real, got complex values"):
        terms.evaluate([22.0 + 0j, 30.0])


class _ConstantCone:
    """A user block: one cone whose M and c are constants (given), a = 1 (from the test)."""

    def __new__(cls, M, c, a=1.0):
        import casadi as ca

        from gpsafe.control import ConeConstraint
        from gpsafe.control.composition.blocks import Block

        class ConstantCone(Block):
            name = "k"

            def constraints(self):
                return [ConeConstraint("k", rows=len(c))]

            def write(self, ctx):
                return {
                    "k": {"a": ca.SX(a), "b": ca.SX.zeros(1, 1), "M": ca.SX(ca.DM(M)), "c": ca.SX(ca.DM(c))}
                }

        return ConstantCone()


@pytest.mark.parametrize(
    ("M", "c", "match"),
    [
        ([[1e160]], [0.0], r"constraint 'k': its constant data \(a, b, M, c\) overflow the float range"),
        ([[1.0]], [1e300], r"overflow the float range"),  # ‖c‖ = sqrt(c²): c² overflows
        ([[1e150]], [1e150], None),  # large but representable: builds
        ([[1.0], [1.0]], [1e300, 1e300], r"overflow the float range"),
        ([[1.0]], [float("inf")], r"constraint 'k': its constant c is not finite"),
    ],
)
def test_constant_data_that_overflow_are_refused_at_build(acc, M, c, match):
    from gpsafe.control import SafeController

    block = _ConstantCone(M, c)
    if match is None:
        SafeController(acc.nominal, [block], name="const_ok")
        return
    with pytest.raises(ValueError, match=match):
        SafeController(acc.nominal, [block], name="const_bad")
