"""``ScipyPlant``: a :class:`~gpsafe.protocols.Plant` integrated by ``scipy.integrate.solve_ivp``.

It is the tight-tolerance independent integrator the CVODE plant is tested against, and a fallback
where no compiler is available. The right-hand side is the model's CasADi Function called through a
preallocated ``FunctionBuffer`` (no per-call argument conversion); implicit methods (``Radau``,
``BDF``, ``LSODA``) also get the exact state Jacobian.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from gpsafe.protocols import PlantError

__all__ = ["ScipyPlant"]

_IMPLICIT = ("Radau", "BDF", "LSODA")


class ScipyPlant:
    """The true ``system`` (a :class:`~gpsafe.systems.ControlAffineSystem`) under zero-order hold.

    ``params`` overrides parameter values by name (or gives the full vector); ``rtol``/``atol``/
    ``method`` go to ``solve_ivp``. Each :meth:`advance` is one fresh ``solve_ivp`` call over
    ``[t, t + dt]`` with ``u`` constant, so the integrator never steps across an input switch.
    """

    def __init__(
        self,
        system: Any,
        params: Mapping[str, float] | np.ndarray | None = None,
        rtol: float = 1e-10,
        atol: float = 1e-12,
        method: str = "DOP853",
    ) -> None:
        for name, tol in (("rtol", rtol), ("atol", atol)):
            if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
                raise ValueError(f"{name} must be a positive finite number, got {tol!r}")
        self.system = system
        self.n_states = int(system.n)
        self.n_inputs = int(system.m)
        self.state_names = tuple(system.state_names)
        self.input_names = tuple(system.input_names)
        self.u_bounds = np.asarray(system.u_bounds, dtype=float)
        self.rtol, self.atol, self.method = float(rtol), float(atol), method
        self.p = system.param_vector(params)
        self._xbuf = np.zeros(self.n_states)
        self._ubuf = np.zeros(self.n_inputs)
        self._out = np.zeros(self.n_states)
        fn = system.function("rhs")
        self._buf, self._trigger = fn.buffer()
        self._buf.set_arg(0, memoryview(self._xbuf))
        self._buf.set_arg(1, memoryview(self._ubuf))
        self._buf.set_arg(2, memoryview(self.p))
        self._buf.set_res(0, memoryview(self._out))
        self._jac = system.function("rhs_jac_x") if method in _IMPLICIT else None
        self.t = 0.0
        self.x = np.zeros(self.n_states)
        self.n_rhs = 0  # right-hand-side evaluations since construction (a cost measure)

    def _rhs(self, _t: float, x: np.ndarray) -> np.ndarray:
        self._xbuf[:] = x
        self._trigger()
        return self._out.copy()

    def _jacobian(self, _t: float, x: np.ndarray) -> np.ndarray:
        return np.asarray(self._jac(x, self._ubuf, self.p))

    def reset(self, x0: Any, t0: float = 0.0) -> np.ndarray:
        """Set the state and time; returns a copy of the state."""
        x = np.asarray(x0, dtype=float).reshape(-1)
        if x.size != self.n_states:
            raise ValueError(f"x0 must have {self.n_states} entries, got {x.size}")
        if not np.isfinite(x).all():
            raise ValueError(f"x0 must be finite, got {x}")
        if not math.isfinite(t0):
            raise ValueError(f"t0 must be finite, got {t0!r}")
        self.t, self.x = float(t0), x.copy()
        return self.x.copy()

    def advance(self, u: Any, dt: float) -> np.ndarray:
        """Hold ``u`` over ``[t, t + dt]``; returns ``x(t + dt)`` (also stored in ``x``, ``t``)."""
        uv = np.asarray(u, dtype=float).reshape(-1)
        if uv.size != self.n_inputs:
            raise ValueError(f"u must have {self.n_inputs} entries, got {uv.size}")
        if not np.isfinite(uv).all():
            raise ValueError(f"u must be finite, got {uv}")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive and finite, got {dt!r}")
        self._ubuf[:] = uv
        kwargs: dict[str, Any] = {"method": self.method, "rtol": self.rtol, "atol": self.atol}
        if self._jac is not None:
            kwargs["jac"] = self._jacobian
        sol = solve_ivp(self._rhs, (self.t, self.t + dt), self.x, **kwargs)
        self.n_rhs += int(sol.nfev)
        if not sol.success:
            raise PlantError(f"solve_ivp failed on [{self.t:g}, {self.t + dt:g}]: {sol.message}")
        x = sol.y[:, -1]
        if not np.isfinite(x).all():
            raise PlantError(f"state became non-finite on [{self.t:g}, {self.t + dt:g}]: {x}")
        self.t, self.x = self.t + dt, x.copy()
        return x.copy()

    def describe(self) -> dict[str, Any]:
        """JSON-friendly configuration (for trajectory metadata)."""
        return {
            "class": "ScipyPlant",
            "system": getattr(self.system, "name", repr(self.system)),
            "params": dict(zip(self.system.param_names, self.p.tolist(), strict=True)),
            "rtol": self.rtol,
            "atol": self.atol,
            "method": self.method,
        }

    def __repr__(self) -> str:
        return f"ScipyPlant({self.describe()})"
