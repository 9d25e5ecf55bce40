"""The three things a closed-loop simulation connects: a plant, a controller and (optionally) a learner.

They are structural protocols: any object with these members works, nothing has to inherit.

Diagnostics conventions (what :class:`~gpsafe.sim.trajectory.Trajectory` metrics look for):

* keys whose last dotted component starts with ``beta`` (``"beta_0"``, ``"distance.beta_1"``, a
  vector ``"beta"``) are barrier levels ``β_i``: their minimum and violations are reported;
* ``"feasible"``: 1.0 if the safety program was solved, 0.0 if it was infeasible;
* ``"fallback"``: 0.0 if the filter's own input was used, ``k > 0`` if fallback law ``k`` was;
* ``"u_ref"``: the reference input (vector, ``m`` entries) for ``∫‖u − u_ref‖``;
* ``"x_ref"``: the reference state (vector, ``n`` entries), drawn next to the states;
* anything else (``"V"``, ``"slack"``, ``"status"``, ``"solve_time"``, ``"gp_size"``,
  ``"theta_hat"`` ...) is logged as given, one column per scalar entry.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["ControlOutput", "Controller", "Learner", "Plant", "PlantError", "SimulationError"]


class PlantError(RuntimeError):
    """The plant could not advance (integrator failure, non-finite state)."""


class SimulationError(RuntimeError):
    """The closed loop produced something unusable (bad input from the controller, NaN state ...).

    ``trajectory`` holds the rows recorded before the failure (or ``None``), ``t`` the time."""

    def __init__(self, message: str, t: float | None = None, trajectory: object | None = None) -> None:
        super().__init__(message)
        self.t = t
        self.trajectory = trajectory


@runtime_checkable
class Plant(Protocol):
    """The true system the controller acts on.

    ``advance`` holds ``u`` constant (zero-order hold) over ``[t, t + dt]`` and returns
    ``x(t + dt)``; ``t`` and ``x`` are the current time and state after the last call.
    """

    n_states: int
    n_inputs: int
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    t: float
    x: np.ndarray

    def reset(self, x0: np.ndarray, t0: float = 0.0) -> np.ndarray: ...

    def advance(self, u: np.ndarray, dt: float) -> np.ndarray: ...


@dataclass
class ControlOutput:
    """What a controller returns each step: the input and named diagnostics (floats or arrays)."""

    u: np.ndarray
    diagnostics: dict[str, float | np.ndarray] = field(default_factory=dict)


@runtime_checkable
class Controller(Protocol):
    """Anything that turns ``(t, x)`` into a :class:`ControlOutput`; ``reset`` starts an episode."""

    def reset(self) -> None: ...

    def step(self, t: float, x: np.ndarray) -> ControlOutput: ...


@runtime_checkable
class Learner(Protocol):
    """Receives every control interval's transition; what it does with it is its own business.

    ``observe(t, x, u_applied, x_next, dt)`` is called once per control interval
    ``[t, t + dt]``, after the plant has advanced and *before* the controller is asked for the
    input at ``t + dt`` (so an event-triggered learner that adds a point to a GP shared with the
    controller affects the very next input).

    * ``x``, ``x_next``: the state at ``t`` and ``t + dt`` **as measured** (with the same
      measurement noise the controller sees; the true state when there is no noise);
    * ``u_applied``: the actuator output after the fault model, averaged over the interval (it is
      the held value unless a delayed input or a fault onset switched inside the interval);
    * ``dt``: the interval length (the last one may be shorter than the control period).

    The learner is told nothing about faults: data after a fault contains the faulty actuator's
    output, as on a real machine. An optional ``reset()`` is called at the start of a run.
    """

    def observe(
        self, t: float, x: np.ndarray, u_applied: np.ndarray, x_next: np.ndarray, dt: float
    ) -> None: ...
