"""A real Ctrl-C (SIGINT to this process) delivered where CasADi swallows it: inside the Python
conversion helper its SWIG wrappers call (``casadi.DM_from_array``) and clear any error from."""

from __future__ import annotations

import os
import signal

import casadi as ca
import pytest

needs_default_sigint = pytest.mark.skipif(
    signal.getsignal(signal.SIGINT) is not signal.default_int_handler, reason="needs Python's SIGINT handler"
)


def arm_ctrl_c_in_casadi(monkeypatch: pytest.MonkeyPatch) -> dict:
    """Patch the helper; set ``state["arm"] = True`` and the next conversion sends one SIGINT."""
    original = ca.DM_from_array
    state = {"arm": False, "signalled": False}

    def helper(m, check_only=True):
        if state["arm"] and not state["signalled"]:
            state["signalled"] = True
            os.kill(os.getpid(), signal.SIGINT)
        return original(m, check_only)

    monkeypatch.setattr(ca, "DM_from_array", helper)
    return state
