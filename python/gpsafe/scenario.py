"""A scenario: the one description of a closed-loop problem every runner takes.

A :class:`Scenario` bundles what a controller is designed on (the nominal model), what it runs
against (the true plant: a :class:`~gpsafe.systems.ControlAffineSystem` integrated by CVODE, an
FMU, or a factory of any plant object), the safety functions checked on the true state, the
horizon and period, and what varies from one run to the next — samplers of the initial state,
the true plant's parameters, the actuator fault, plus measurement noise and a data-collection
recipe. ``scenario.draw(seed)`` is one run's values, the same on every machine; the runners
(:func:`gpsafe.sim.run_scenario`, the campaign engine) take the scenario and a seed.

The library knows no particular scenario: the thesis's plants are instances written with this
type, as a user's are (``docs/quickstart.md``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gpsafe.faults import ActuatorFault, MeasurementNoise
from gpsafe.systems import ControlAffineSystem

__all__ = ["Scenario", "ScenarioDraw", "uniform_box"]


@dataclass(frozen=True)
class ScenarioDraw:
    """The values of one run of a scenario (``scenario.draw(seed)`` or ``scenario.draw_at(values)``)."""

    seed: int
    x0: np.ndarray
    params: dict[str, float]  # the true plant's parameter values of this run (by name)
    fault: ActuatorFault | tuple[ActuatorFault, ...] | None  # several: one after another (FaultModel rules)
    noise_seed: int
    values: dict[str, float] = field(default_factory=dict)  # the point of ``space`` (when it has one)

    @property
    def onset(self) -> float:
        """The first fault onset of this run (NaN without a fault)."""
        faults = _faults(self.fault)
        return min(f.onset for f in faults) if faults else math.nan


def _faults(fault: Any) -> tuple[ActuatorFault, ...]:
    """``fault`` as a tuple of faults (``None``: none), or ``TypeError``."""
    if fault is None:
        return ()
    if isinstance(fault, ActuatorFault):
        return (fault,)
    if isinstance(fault, (list, tuple)) and all(isinstance(f, ActuatorFault) for f in fault):
        return tuple(fault)
    raise TypeError(f"the fault is {fault!r}, not an ActuatorFault, a sequence of them or None")


def uniform_box(low: Sequence[float], high: Sequence[float]) -> Callable[[np.random.Generator], np.ndarray]:
    """A sampler of points uniform in the box ``[low, high]`` (for ``x0=`` or a parameter)."""
    lo, hi = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    if lo.shape != hi.shape or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)):
        raise ValueError(f"uniform_box needs finite low <= high of one shape, got {low!r}, {high!r}")

    def sample(rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(lo, hi)

    sample.description = f"uniform in [{lo.tolist()}, {hi.tolist()}]"  # type: ignore[attr-defined]
    return sample


def _describe(fn: Any, fallback: str) -> str:
    return (
        str(getattr(fn, "description", None) or getattr(fn, "__doc__", None) or fallback)
        .strip()
        .splitlines()[0]
    )


@dataclass(frozen=True)
class Scenario:
    """One closed-loop problem: nominal model, true plant, safety functions, horizon, what varies.

    Parameters
    ----------
    name:
        A short identifier (letters, digits, ``-``, ``_``).
    nominal:
        The model the controllers are designed on.
    plant:
        The true plant: a :class:`~gpsafe.systems.ControlAffineSystem` (integrated by CVODE; its
        parameters can vary per run through ``params``), a path to an FMU (``fmu_inputs`` /
        ``fmu_states`` name its variables), or a zero-argument factory returning any object with
        ``reset(x0)`` and ``advance(u, dt)`` (``plant=lambda: MuJoCoPlant(...)``).
    safety:
        ``name -> h(x)`` (SX of ``nominal.x``, or a callable of the state): a run violates a
        function when ``h < -tolerance · scale`` on the true state (``scale``: the largest ``|h|``
        along the run, at least 1); the strict minimum is reported beside it.
    t_final, dt:
        Horizon and control period [s].
    x0:
        The initial state, or a sampler ``rng -> x0`` (e.g. :func:`uniform_box`).
    params:
        ``name -> value`` or ``name -> sampler`` for the true plant's parameters (native plant).
    fault:
        An :class:`~gpsafe.faults.ActuatorFault` (or a sequence of them: a later onset replaces an
        earlier fault, as in :class:`~gpsafe.faults.FaultModel`), or a sampler ``rng -> fault | None``.
    noise:
        Measurement noise of every run (:class:`~gpsafe.faults.MeasurementNoise`).
    collect:
        Optional data-collection recipe ``(scenario, rng) -> data`` whose result a controller
        factory may take as its second argument (a GP fitted per seed, say).
    goal:
        Optional predicate on a run's :class:`~gpsafe.sim.Trajectory` ("reached the target").
    space, realise:
        The other way to say what varies, for worst-case search and rare-event estimation: a box
        ``{variable: (low, high)}`` and ``realise(values) -> {"x0": ..., "params": {...}, "fault":
        ...}`` (any of the keys; the rest from ``x0``/``params``/``fault``). A seed then draws
        ``values`` uniformly in the box; :meth:`draw_at` realises a chosen point.
    description:
        One paragraph for reports: what the scenario is and what a seed varies (default: built
        from the samplers' own descriptions).
    tolerance:
        Relative violation tolerance (default ``1e-6`` of the scale of ``h``).
    detection_delay:
        When the controller learns of the fault: ``detection_delay`` seconds after the draw's first
        fault onset, told by name before the run (``set_run_values(fault_time=...)`` of a controller
        with that run-time value; never without a fault). ``None`` (default): the controller
        keeps its own detection time.
    """

    name: str
    nominal: ControlAffineSystem
    plant: Any
    safety: Mapping[str, Any]
    t_final: float
    dt: float
    x0: Any
    params: Mapping[str, Any] = field(default_factory=dict)
    fault: Any = None
    noise: MeasurementNoise | None = None
    collect: Callable[[Scenario, np.random.Generator], Any] | None = None
    goal: Callable[[Any], bool] | None = None
    description: str = ""
    tolerance: float = 1e-6
    fmu_inputs: Sequence[str] | None = None
    fmu_states: Sequence[str] | None = None
    space: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    realise: Callable[[dict[str, float]], Mapping[str, Any]] | None = None
    detection_delay: float | None = None

    def __post_init__(self) -> None:
        import re

        if not isinstance(self.name, str) or not re.fullmatch(r"[A-Za-z][\w-]*", self.name):
            raise ValueError(f"scenario name must be letters, digits, - and _, got {self.name!r}")
        if not isinstance(self.nominal, ControlAffineSystem):
            raise TypeError(f"nominal must be a ControlAffineSystem, got {type(self.nominal).__name__}")
        for what in ("t_final", "dt"):
            v = getattr(self, what)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"{what} must be a positive finite number, got {v!r}")
        if self.dt > self.t_final:
            raise ValueError(f"dt = {self.dt} is longer than the horizon t_final = {self.t_final}")
        steps = self.t_final / self.dt
        if abs(steps - round(steps)) > 1e-9 * steps:
            raise ValueError(f"t_final = {self.t_final} is not a whole number of periods dt = {self.dt}")
        if not isinstance(self.safety, Mapping) or not self.safety:
            raise ValueError("safety needs at least one named safety function {name: h(x)}")
        for k in self.safety:
            if not isinstance(k, str) or not k.isidentifier():
                raise ValueError(f"safety function names must be identifiers, got {k!r}")
        dd = self.detection_delay
        if dd is not None and (
            isinstance(dd, bool) or not isinstance(dd, (int, float)) or not (math.isfinite(dd) and dd >= 0)
        ):
            raise ValueError(f"detection_delay must be a finite number >= 0 (seconds) or None, got {dd!r}")
        if not (isinstance(self.tolerance, (int, float)) and 0 <= self.tolerance < 1):
            raise ValueError(f"tolerance is relative: in [0, 1), got {self.tolerance!r}")
        if not callable(self.x0):
            x0 = np.asarray(self.x0, dtype=float).reshape(-1)
            if x0.size != self.nominal.n or not np.all(np.isfinite(x0)):
                raise ValueError(f"x0 needs {self.nominal.n} finite entries, got {self.x0!r}")
        if isinstance(self.plant, ControlAffineSystem):
            if self.plant.n != self.nominal.n or self.plant.m != self.nominal.m:
                raise ValueError(
                    f"the true plant has n={self.plant.n}, m={self.plant.m}; the nominal model "
                    f"n={self.nominal.n}, m={self.nominal.m}"
                )
            unknown = set(self.params) - set(self.plant.param_names)
            if unknown:
                raise ValueError(f"params names {sorted(unknown)}, not parameters of the true plant")
        elif self.params:
            raise ValueError(
                "params= varies a native plant's parameters; this plant is not a ControlAffineSystem"
            )
        elif not (
            callable(self.plant) or isinstance(self.plant, (str, bytes)) or hasattr(self.plant, "__fspath__")
        ):
            raise TypeError(
                "plant must be a ControlAffineSystem, an FMU path or a zero-argument plant factory"
            )
        elif not callable(self.plant) and (self.fmu_inputs is None or self.fmu_states is None):
            raise ValueError("an FMU plant needs fmu_inputs= and fmu_states= (its variable names)")
        if bool(self.space) != (self.realise is not None):
            raise ValueError("space= and realise= go together (the box of what varies and its realisation)")
        for k, b in self.space.items():
            ok = isinstance(b, (tuple, list)) and len(b) == 2 and all(math.isfinite(float(v)) for v in b)
            if not (isinstance(k, str) and ok and float(b[0]) <= float(b[1])):
                raise ValueError(f"space[{k!r}] must be a finite (low, high) with low <= high, got {b!r}")
        if not callable(self.fault):
            try:
                _faults(self.fault)
            except TypeError:
                raise TypeError(
                    f"fault must be an ActuatorFault, a sequence of them or a sampler rng -> fault, got {self.fault!r}"
                ) from None

    # ----------------------------------------------------------------------------- one run
    def draw(self, seed: int) -> ScenarioDraw:
        """The values of run ``seed``: one stream per seed (the ``space`` point, or x0, then the
        parameters, then the fault, from their samplers)."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**63:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        rng = np.random.default_rng(int(seed))
        if self.space:
            lo, hi = self.bounds()
            values = dict(zip(self.space, rng.uniform(lo, hi).tolist(), strict=True))
            return self.draw_at(values, seed=int(seed), noise_seed=int(rng.integers(2**31 - 1)))
        x0 = self.x0(rng) if callable(self.x0) else self.x0
        params = {k: (v(rng) if callable(v) else v) for k, v in self.params.items()}
        fault = self.fault(rng) if callable(self.fault) else self.fault
        return self._checked(int(seed), x0, params, fault, int(rng.integers(2**31 - 1)), {})

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The ``space`` box as ``(low, high)`` arrays, in the order of ``space``."""
        lo = np.array([float(b[0]) for b in self.space.values()])
        hi = np.array([float(b[1]) for b in self.space.values()])
        return lo, hi

    def draw_at(
        self, values: Mapping[str, float], *, seed: int = 0, noise_seed: int | None = None
    ) -> ScenarioDraw:
        """The run at a point of ``space`` (a worst-case search's candidate, an importance sample);
        ``noise_seed`` the measurement-noise stream (default: from ``seed``)."""
        if not self.space:
            raise ValueError(f"scenario {self.name!r} has no space= (the box of what varies) to evaluate at")
        missing, extra = set(self.space) - set(values), set(values) - set(self.space)
        if missing or extra:
            raise ValueError(
                f"values must name exactly {list(self.space)}; missing {sorted(missing)}, extra {sorted(extra)}"
            )
        vals = {k: float(values[k]) for k in self.space}
        for k, (lo, hi) in self.space.items():
            if not (float(lo) <= vals[k] <= float(hi)):
                raise ValueError(f"{k} = {vals[k]!r} is outside its range [{lo}, {hi}]")
        out = dict(self.realise(dict(vals)))  # type: ignore[misc]
        unknown = set(out) - {"x0", "params", "fault"}
        if unknown:
            raise ValueError(f"realise() gave {sorted(unknown)}; it may give x0, params and fault")
        rng = np.random.default_rng(int(seed))
        x0 = out.get("x0", self.x0(rng) if callable(self.x0) else self.x0)
        params = {
            **{k: (v(rng) if callable(v) else v) for k, v in self.params.items()},
            **out.get("params", {}),
        }
        fault = out["fault"] if "fault" in out else (self.fault(rng) if callable(self.fault) else self.fault)
        ns = (
            int(np.random.default_rng([int(seed), 7]).integers(2**31 - 1))
            if noise_seed is None
            else int(noise_seed)
        )
        return self._checked(int(seed), x0, params, fault, ns, vals)

    def _checked(
        self,
        seed: int,
        x0: Any,
        params: Mapping[str, Any],
        fault: Any,
        noise_seed: int,
        values: dict[str, float],
    ) -> ScenarioDraw:
        x = np.asarray(x0, dtype=float).reshape(-1).copy()
        if x.size != self.nominal.n or not np.all(np.isfinite(x)):
            raise ValueError(f"scenario {self.name!r}: x0 = {x0!r} is not {self.nominal.n} finite numbers")
        pv: dict[str, float] = {}
        for k, v in params.items():
            val = float(np.asarray(v, dtype=float))
            if not math.isfinite(val):
                raise ValueError(f"scenario {self.name!r}: parameter {k} = {val!r}")
            pv[k] = val
        if isinstance(self.plant, ControlAffineSystem):
            unknown = set(pv) - set(self.plant.param_names)
            if unknown:
                raise ValueError(
                    f"scenario {self.name!r}: {sorted(unknown)} are not parameters of the true plant"
                )
        try:
            faults = _faults(fault)
        except TypeError as exc:
            raise TypeError(f"scenario {self.name!r}: {exc}") from None
        fault = faults[0] if len(faults) == 1 and isinstance(fault, ActuatorFault) else (faults or None)
        return ScenarioDraw(seed, x, pv, fault, noise_seed, values)

    def seed_text(self) -> str:
        """What a seed varies, for reports (the ``description``, else from the samplers)."""
        if self.description:
            return self.description
        parts = []
        if self.space:
            box = ", ".join(f"{k} in [{float(lo):g}, {float(hi):g}]" for k, (lo, hi) in self.space.items())
            parts.append(f"uniformly {box}")
        elif callable(self.x0):
            parts.append(f"x0 {_describe(self.x0, 'drawn')}")
        else:
            parts.append("x0 fixed")
        varied = [k for k, v in self.params.items() if callable(v)]
        if varied:
            parts.append(
                "parameters " + ", ".join(f"{k} ({_describe(self.params[k], 'drawn')})" for k in varied)
            )
        if callable(self.fault):
            parts.append(f"the fault ({_describe(self.fault, 'drawn')})")
        elif self.fault is not None:
            parts.append("the fault fixed")
        if self.noise is not None:
            parts.append("the measurement noise")
        if self.collect is not None:
            parts.append("the collected data")
        return f"{self.name}: a seed varies " + "; ".join(parts) if parts else f"{self.name}: nothing varies"

    def safety_functions(self) -> dict[str, Callable[[np.ndarray], float]]:
        """``name -> h(x)`` as numeric functions of the state (nominal parameters at their values)."""
        import casadi as ca

        out: dict[str, Callable[[np.ndarray], float]] = {}
        sys = self.nominal
        for name, h in self.safety.items():
            if isinstance(h, (ca.SX, ca.MX)):
                fn = _safety_function(sys, name, h)
                pv = sys.params.defaults
                out[name] = lambda x, fn=fn, pv=pv: float(fn(x, pv))
            elif callable(h):
                out[name] = lambda x, h=h: float(np.asarray(h(np.asarray(x, dtype=float))))
            else:
                raise TypeError(f"safety function {name!r} must be SX of the state or a callable")
        return out

    def safety_values(self, X: Any) -> dict[str, np.ndarray]:
        """``name -> h`` on every row of the states ``X`` (rows x n): row by row what
        :meth:`safety_functions` gives, a symbolic ``h`` evaluated on all rows in one call."""
        import casadi as ca

        X = np.atleast_2d(np.asarray(X, dtype=float))
        sys = self.nominal
        out: dict[str, np.ndarray] = {}
        for name, h in self.safety.items():
            if isinstance(h, (ca.SX, ca.MX)):
                fn = _safety_function(sys, name, h)
                pv = ca.repmat(ca.DM(sys.params.defaults), 1, X.shape[0])
                out[name] = np.asarray(fn.map(X.shape[0])(X.T, pv), dtype=float).reshape(-1)
            else:
                fnum = self.safety_functions()[name]
                out[name] = np.array([fnum(x) for x in X])
        return out


_SAFETY_FNS: dict[tuple[int, str], tuple[Any, Any]] = {}


def _safety_function(sys: ControlAffineSystem, name: str, h: Any) -> Any:
    """``h(x, p)`` as a CasADi Function, built once per expression (the entry keeps ``h`` alive)."""
    import casadi as ca

    key = (id(h), name)
    hit = _SAFETY_FNS.get(key)
    if hit is None or hit[0] is not h:
        if len(_SAFETY_FNS) > 256:
            _SAFETY_FNS.clear()
        hit = _SAFETY_FNS[key] = (h, ca.Function(f"h_{name}", [sys.x, sys.params.symbols], [h]))
    return hit[1]
