"""The Gymnasium classes of :mod:`gpsafe.envs` (see the package doc)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gpsafe._checks import real_vector

try:
    import gymnasium as gym
    from gymnasium import spaces
except ModuleNotFoundError as exc:  # pragma: no cover - depends on the environment
    raise ModuleNotFoundError(
        "gpsafe.envs needs gymnasium: pip install 'gpsafe[rl]' (or pip install gymnasium)"
    ) from exc

__all__ = ["PlantEnv", "SafetyFilterWrapper"]


def _box(low: Any, high: Any, n: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    lo = np.broadcast_to(np.asarray(low, dtype=float), (n,)).copy()
    hi = np.broadcast_to(np.asarray(high, dtype=float), (n,)).copy()
    if np.isnan(lo).any() or np.isnan(hi).any() or (lo > hi).any():
        raise ValueError(f"{what}: need low <= high without NaN, got {lo} and {hi}")
    return lo, hi


class PlantEnv(gym.Env):
    """A plant as a Gymnasium environment: the action is the input ``u`` (held over ``dt``), the
    observation the state ``x`` (``float64``).

    Parameters
    ----------
    plant:
        A :class:`~gpsafe.sim.Plant` (``reset(x0)``, ``advance(u, dt)``): a
        :class:`~gpsafe.sim.native.NativePlant`, an :class:`~gpsafe.fmu.FMUPlant`, a
        :class:`~gpsafe.sim.MuJoCoPlant` ...
    u_bounds:
        ``(low, high)`` of the input (the action space); must be finite.
    x0:
        Initial state; with ``x0_spread`` the reset draws ``x0 + U(−spread, spread)`` from the
        environment's seeded generator.
    dt:
        Control period [s].
    max_steps:
        Episode length (``truncated`` after it).
    reward:
        ``reward(x, u, x_next) -> float`` (default 0).
    terminate:
        ``terminate(x_next) -> bool`` (default never).
    obs_bounds:
        ``(low, high)`` of the observation space (default unbounded).
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - Gymnasium's class attribute

    def __init__(
        self,
        plant: Any,
        u_bounds: tuple[Any, Any],
        x0: Sequence[float],
        dt: float,
        *,
        x0_spread: Sequence[float] | float = 0.0,
        max_steps: int = 200,
        reward: Callable[[np.ndarray, np.ndarray, np.ndarray], float] | None = None,
        terminate: Callable[[np.ndarray], bool] | None = None,
        obs_bounds: tuple[Any, Any] | None = None,
    ) -> None:
        super().__init__()
        n, m = int(plant.n_states), int(plant.n_inputs)
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
        if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
            raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
        lo, hi = _box(*u_bounds, m, "u_bounds")
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise ValueError("u_bounds must be finite (the action space is a box)")
        self.x0 = real_vector(x0, n, "x0")
        if not np.isfinite(self.x0).all():
            raise ValueError(f"x0 must be {n} finite values, got {x0!r}")
        self.x0_spread = np.broadcast_to(np.asarray(x0_spread, dtype=float), (n,)).copy()
        if not (np.isfinite(self.x0_spread).all() and (self.x0_spread >= 0).all()):
            raise ValueError(f"x0_spread must be finite and >= 0, got {x0_spread!r}")
        self.plant, self.dt, self.max_steps = plant, float(dt), max_steps
        self.reward_fn, self.terminate_fn = reward, terminate
        self.action_space = spaces.Box(lo, hi, dtype=np.float64)
        olo, ohi = _box(*(obs_bounds or (-np.inf, np.inf)), n, "obs_bounds")
        self.observation_space = spaces.Box(olo, ohi, dtype=np.float64)
        self.state = self.x0.copy()
        self.t = 0.0
        self._k = 0

    @classmethod
    def from_system(
        cls,
        system: Any,
        x0: Sequence[float],
        dt: float,
        *,
        x0_spread: Sequence[float] | float = 0.0,
        max_steps: int = 200,
        reward: Callable[[np.ndarray, np.ndarray, np.ndarray], float] | None = None,
        terminate: Callable[[np.ndarray], bool] | None = None,
        obs_bounds: tuple[Any, Any] | None = None,
    ) -> PlantEnv:
        """An environment on a :class:`~gpsafe.systems.ControlAffineSystem` integrated by CVODE
        (:class:`~gpsafe.sim.native.NativePlant`), its action space the system's input box; the
        options are the constructor's (``x0_spread``, ``max_steps``, ``reward``, ``terminate``,
        ``obs_bounds``)."""
        from gpsafe.sim.native import NativePlant

        bounds = np.asarray(system.u_bounds, dtype=float)
        return cls(
            NativePlant(system),
            (bounds[:, 0], bounds[:, 1]),
            x0,
            dt,
            x0_spread=x0_spread,
            max_steps=max_steps,
            reward=reward,
            terminate=terminate,
            obs_bounds=obs_bounds,
        )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        """Start an episode at ``x0`` (plus a uniform spread of ``x0_spread``; ``options={"x0": ...}``
        sets it): ``(x, {"t": 0})``."""
        super().reset(seed=seed)
        x0 = self.x0 + self.np_random.uniform(-1.0, 1.0, self.x0.size) * self.x0_spread
        if options and "x0" in options:
            x0 = np.asarray(options["x0"], dtype=float).reshape(-1)
        self.state = np.asarray(self.plant.reset(x0), dtype=float).copy()
        self.t, self._k = 0.0, 0
        return self.state.copy(), {"t": self.t}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        """Hold ``action`` (clipped to the action space) for ``dt``: ``(x_next, reward, terminated,
        truncated, {"t": t})``, truncated after ``max_steps``."""
        u = np.asarray(action, dtype=float).reshape(-1)
        if u.size != self.action_space.shape[0] or not np.isfinite(u).all():
            raise ValueError(f"action must be {self.action_space.shape[0]} finite values, got {action!r}")
        u = np.clip(u, self.action_space.low, self.action_space.high)
        x = self.state
        x_next = np.asarray(self.plant.advance(u, self.dt), dtype=float).copy()
        self._k += 1
        self.t = self._k * self.dt
        reward = 0.0 if self.reward_fn is None else float(self.reward_fn(x, u, x_next))
        terminated = bool(self.terminate_fn(x_next)) if self.terminate_fn is not None else False
        self.state = x_next
        return x_next.copy(), reward, terminated, self._k >= self.max_steps, {"t": self.t}


class SafetyFilterWrapper(gym.Wrapper):
    """Puts a safety filter between the agent and the environment: the agent's action, clipped to
    the action space (as :class:`PlantEnv` clips its input), is ``u_ref``; the environment gets
    ``u = safe(x, u_ref, t)``. A non-finite action is a ``ValueError``; a huge finite one (1e300)
    is clipped, so the intervention and the reward stay finite.

    ``info`` of every step has ``filter_status`` (``optimal``, ``relaxed``, ...), ``intervened``
    (the filter changed the action), ``intervention`` (``‖u − u_ref‖``), ``interventions`` (count in
    the episode), ``u_agent``, ``u_safe``, ``margin`` and ``h`` (each barrier's value at the state
    the filter saw).

    Parameters
    ----------
    env:
        The environment (its action space must contain the filter's input box).
    safe:
        A :class:`~gpsafe.control.BarrierFilter` (:func:`~gpsafe.control.safety_filter`) or a
        :class:`~gpsafe.control.SafeController`.
    state_of:
        ``state_of(observation) -> x`` (default: ``env.unwrapped.state`` when it has one, else the
        observation).
    penalty:
        Subtracted from the reward per unit of intervention (safe-RL shaping; default 0).
    dt:
        Control period for the filter's time (default ``env.unwrapped.dt``).
    """

    def __init__(
        self,
        env: gym.Env,
        safe: Any,
        *,
        state_of: Callable[[Any], np.ndarray] | None = None,
        penalty: float = 0.0,
        dt: float | None = None,
    ) -> None:
        super().__init__(env)
        from gpsafe.control.composition.controller import SafeController
        from gpsafe.control.methods.short_path import BarrierFilter

        if isinstance(safe, SafeController):
            safe = BarrierFilter(safe, {b.name: b for b in safe.barriers})
        if not isinstance(safe, BarrierFilter):
            raise TypeError(f"safe must be a BarrierFilter or a SafeController, got {type(safe).__name__}")
        space = env.action_space
        if not isinstance(space, spaces.Box) or space.shape != (safe.m,):
            raise ValueError(f"the action space must be a Box of {safe.m} inputs, got {space}")
        ctrl = safe.controller
        if (ctrl.lb < space.low - 1e-12).any() or (ctrl.ub > space.high + 1e-12).any():
            raise ValueError(
                f"the filter's input box [{ctrl.lb}, {ctrl.ub}] is not inside the action space "
                f"[{space.low}, {space.high}]"
            )
        if not (math.isfinite(penalty) and penalty >= 0):
            raise ValueError(f"penalty must be finite and >= 0, got {penalty!r}")
        self.safe, self.penalty, self.state_of = safe, float(penalty), state_of
        step = dt if dt is not None else getattr(env.unwrapped, "dt", None)
        if step is None or not (math.isfinite(step) and step > 0):
            raise ValueError("give dt= (the environment has no dt attribute)")
        self.dt = float(step)
        self._obs: Any = None
        self._k = 0
        self.interventions = 0

    def _state(self, obs: Any) -> np.ndarray:
        if self.state_of is not None:
            return np.asarray(self.state_of(obs), dtype=float)
        inner = getattr(self.env.unwrapped, "state", None)
        return np.asarray(obs if inner is None else inner, dtype=float)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.safe.reset()
        self._obs, self._k, self.interventions = obs, 0, 0
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        x = self._state(self._obs)
        u_agent = np.asarray(action, dtype=float).reshape(-1)
        space = self.env.action_space
        if u_agent.size != space.shape[0] or not np.isfinite(u_agent).all():
            raise ValueError(
                f"action (the filter's u_ref) must be {space.shape[0]} finite values, got {action!r}"
            )
        u = self.safe(x, np.clip(u_agent, space.low, space.high), t=self._k * self.dt)
        s = self.safe.info()
        self.interventions += int(s["intervened"])
        obs, reward, terminated, truncated, info = self.env.step(u.astype(self.env.action_space.dtype))
        self._obs, self._k = obs, self._k + 1
        info = dict(info)
        info.update(
            filter_status=s["status"],
            intervened=s["intervened"],
            intervention=s["intervention"],
            interventions=self.interventions,
            u_agent=u_agent,
            u_safe=u.copy(),
            margin=s["margin"],
            h=self.safe.h(x),
        )
        return obs, float(reward) - self.penalty * s["intervention"], terminated, truncated, info
