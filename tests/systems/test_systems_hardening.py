"""Issue 24 for systems: an unknown parameter name is a KeyError naming the known ones (was a bare
KeyError 'kk'); a complex or string state/input is a ValueError naming it."""

from __future__ import annotations

import pytest
from ctrl_c import needs_default_sigint

from gpsafe.systems import acc_ch6


def test_an_unknown_parameter_name_lists_the_known_ones():
    pm = acc_ch6()
    with pytest.raises(KeyError, match=r"unknown parameter 'kk'; known: \('m', 'f0'"):
        pm.nominal.params["kk"]
    assert pm.nominal.params["m"].name() == "m"


@pytest.mark.parametrize(
    ("x", "u", "match"),
    [
        ([22.0 + 1j, 30.0], [0.0], r"state must be real, got complex values"),
        ("ab", [0.0], r"state must be 2 real numbers, got the string 'ab'"),
        ([22.0, 30.0], ["a"], r"input must be 1 real numbers, got \['a'\]"),
    ],
)
def test_xdot_names_a_bad_state_or_input(x, u, match):
    with pytest.raises(ValueError, match=match):
        acc_ch6().nominal.xdot(x, u)


@pytest.fixture
def ctrl_c_in_casadi(monkeypatch):
    from ctrl_c import arm_ctrl_c_in_casadi

    return arm_ctrl_c_in_casadi(monkeypatch)


@needs_default_sigint
def test_ctrl_c_while_a_model_is_built_is_not_lost(ctrl_c_in_casadi):
    import casadi as ca
    import numpy as np

    from gpsafe.systems import ControlAffineSystem

    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    f = ca.vertcat(x[1], -x[0])
    g = np.array([[0.0], [1.0]])  # converted inside the constructor (CasADi's swallowing helper)
    ctrl_c_in_casadi["arm"] = True
    with pytest.raises(KeyboardInterrupt):
        ControlAffineSystem(x, u, f, g)
    assert ctrl_c_in_casadi["signalled"]
