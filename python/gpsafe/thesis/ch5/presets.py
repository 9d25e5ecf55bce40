"""The thesis's values of the Chapter 5 methods (Section 5.5): what ``make(name, plant, ...)``
requires from a plant, for the two plants of the chapter. A user's plant never inherits them:
name the preset to use them, ``make("haft-gp-cbf", acc.nominal, h, **preset("haft-gp-cbf"))``."""

from __future__ import annotations

from typing import Any

#: the ACC (5.25), for the CBF names
ACC = {"theta_bounds": (0.4, 1.0), "eta": 3.0, "kappa": 3.0, "psi": 0.5, "alphas": (1.0,)}
#: the robot (5.26), for the HOCBF names
ROBOT = {"theta_bounds": (0.35, 1.0), "eta": 10.0, "kappa": 1.0, "psi": 0.1}
#: the high and low initial estimates of HAFT / LAFT (AFT-...-SOCP and FT-...: the high one)
THETA0 = {"cbf": {"h": 0.9, "l": 0.5}, "hocbf": {"h": (0.9, 0.8), "l": (0.5, 0.4)}}

__all__ = ["ACC", "ROBOT", "THETA0", "preset", "theta0"]


def theta0(method: str) -> Any:
    """The initial gain estimate the thesis uses for ``method`` (``laft-``: the low one)."""
    kind = "hocbf" if "hocbf" in method else "cbf"
    return THETA0[kind]["l" if method.startswith("laft-") else "h"]


def preset(method: str) -> dict[str, Any]:
    """Every thesis value of a Chapter 5 method name for its plant (CBF names: the ACC, HOCBF
    names: the robot): the class-K gain, the gain bounds and estimator gains, θ̂(0), and ψ for
    the methods that learn."""
    plant = ROBOT if "hocbf" in method else ACC
    out: dict[str, Any] = {"alphas": plant["alphas"]} if "alphas" in plant else {}
    if method.startswith(("aft-", "haft-", "laft-", "ch5-ft-")):
        out.update({k: plant[k] for k in ("theta_bounds", "eta", "kappa")}, theta0=theta0(method))
    if method.startswith("robust-gp-"):
        out["theta_bounds"] = plant["theta_bounds"]
    if method not in ("cbf", "hocbf") and not method.startswith("ch5-ft-"):
        out["psi"] = plant["psi"]
    return out
