"""Actuator faults (2.12): ``u_F = Θ(t) u + Δu_F(t)`` for ``t ≥ t_F``, per actuator, in sequence.

An :class:`ActuatorFault` is one fault on some actuators, active on ``[onset, end)``. A
:class:`FaultModel` holds several; on each actuator the fault with the **latest onset** among
those active at ``t`` is the one applied (a later fault replaces an earlier one: Chapter 3's bias
``0.5 cos t`` from 1 s is replaced by ``0.3 cos t`` at 7.5 s by giving a second fault with onset
7.5). A fault with an ``end`` is temporary: after it, the fault it replaced applies again. Two
faults on the same actuator with the same onset are refused (ambiguous). An actuator with no
active fault is healthy: ``Θ = 1``, ``Δu_F = 0``.

The gain is not restricted to the thesis's ``(0, 1]`` (a stuck-at-zero ``θ = 0`` or a test with
``θ > 1`` are legitimate simulations); it must be finite.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gpsafe.faults._timefn import TimeFunction, as_time_function

__all__ = ["ActuatorFault", "FaultModel", "as_fault_model"]


def _finite_time(value: Any, what: str) -> float:
    """``value`` as a finite float (numpy scalars accepted); NaN/inf/bool/non-numbers refused."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{what} must be a finite number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{what} must be a finite number, got {value!r}")
    return v


@dataclass(frozen=True)
class ActuatorFault:
    """One actuator fault active on ``[onset, end)``.

    Parameters
    ----------
    onset:
        ``t_F``; the fault applies for ``t >= onset``.
    gain:
        ``θ`` of the affected actuators: a number, one number per affected actuator, a callable
        ``t -> value(s)`` or a CasADi expression of one time symbol. Default 1 (no gain loss).
    bias:
        ``Δu_F(t)`` in the same forms. Default 0.
    end:
        Optional end of the fault (exclusive); ``None`` means until the end of the run.
    inputs:
        Affected actuators, by index or by input name; ``None`` means all.
    name:
        A label for logs and metadata.
    """

    onset: float
    gain: Any = None
    bias: Any = None
    end: float | None = None
    inputs: Sequence[int | str] | int | str | None = None
    name: str = ""

    def __post_init__(self) -> None:
        onset = _finite_time(self.onset, "fault onset")
        object.__setattr__(self, "onset", onset)
        if self.end is not None:
            end = _finite_time(self.end, "fault end")
            if end <= onset:
                raise ValueError(f"fault end must be after the onset {onset:g}, got {self.end!r}")
            object.__setattr__(self, "end", end)


@dataclass
class _Bound:
    fault: ActuatorFault
    index: np.ndarray
    gain: TimeFunction
    bias: TimeFunction
    end: float


class FaultModel:
    """Several :class:`ActuatorFault` on an ``m``-input plant; evaluates ``Θ(t)``, ``Δu_F(t)``, ``u_F``."""

    def __init__(
        self,
        faults: Sequence[ActuatorFault] | ActuatorFault,
        n_inputs: int,
        input_names: Sequence[str] | None = None,
    ) -> None:
        if isinstance(faults, ActuatorFault):
            faults = [faults]
        faults = list(faults)
        for f in faults:
            if not isinstance(f, ActuatorFault):
                raise TypeError(f"faults must be ActuatorFault instances, got {type(f).__name__}")
        if isinstance(n_inputs, bool) or not isinstance(n_inputs, (int, np.integer)) or n_inputs < 1:
            raise ValueError(f"n_inputs must be a positive integer, got {n_inputs!r}")
        self.n_inputs = n_inputs = int(n_inputs)
        self.input_names = (
            tuple(input_names) if input_names is not None else tuple(f"u{i + 1}" for i in range(n_inputs))
        )
        if len(self.input_names) != n_inputs:
            raise ValueError(f"input_names has {len(self.input_names)} entries, expected {n_inputs}")
        #: the faults, in the order given (:meth:`active` indexes into it)
        self.faults = tuple(faults)
        self._bound = [self._bind(i, f) for i, f in enumerate(faults)]
        for a in range(len(self._bound)):
            for b in range(a + 1, len(self._bound)):
                fa, fb = self._bound[a], self._bound[b]
                shared = np.intersect1d(fa.index, fb.index)
                if shared.size and fa.fault.onset == fb.fault.onset:
                    names = [self.input_names[i] for i in shared]
                    raise ValueError(
                        f"faults {a} and {b} both start at t = {fa.fault.onset:g} on {names}: ambiguous; "
                        "give one fault with both gain and bias instead"
                    )

    def _resolve(self, item: int | str) -> int:
        if isinstance(item, str):
            if item not in self.input_names:
                raise ValueError(f"unknown input {item!r}; inputs are {self.input_names}")
            return self.input_names.index(item)
        if isinstance(item, (int, np.integer)) and not isinstance(item, bool) and 0 <= item < self.n_inputs:
            return int(item)
        raise ValueError(f"input index {item!r} out of range for {self.n_inputs} input(s)")

    def _bind(self, i: int, f: ActuatorFault) -> _Bound:
        if f.inputs is None:
            idx = np.arange(self.n_inputs)
        else:
            items = [f.inputs] if isinstance(f.inputs, (int, str, np.integer)) else list(f.inputs)
            idx = np.array([self._resolve(it) for it in items], dtype=int)
            if idx.size == 0 or np.unique(idx).size != idx.size:
                raise ValueError(f"fault {i}: inputs must be non-empty and distinct, got {f.inputs!r}")
        label = f"fault {i}{' (' + f.name + ')' if f.name else ''}"
        gain = as_time_function(f.gain, idx.size, f"{label} gain", 1.0)
        bias = as_time_function(f.bias, idx.size, f"{label} bias", 0.0)
        gain(f.onset)  # fail now, not in the middle of a run, on a wrong shape or a non-finite value
        bias(f.onset)
        return _Bound(f, idx, gain, bias, math.inf if f.end is None else float(f.end))

    # -- evaluation -----------------------------------------------------------------------------
    def inputs_of(self, i: int) -> np.ndarray:
        """The actuator indices fault ``i`` (of :attr:`faults`) acts on, in the order of its gain
        and bias entries."""
        return self._bound[i].index.copy()

    def active(self, t: float) -> np.ndarray:
        """Index (into :attr:`faults`) of the fault applied on each actuator at ``t``; −1 if healthy."""
        which = np.full(self.n_inputs, -1, dtype=int)
        best = np.full(self.n_inputs, -math.inf)
        for i, b in enumerate(self._bound):
            if b.fault.onset <= t < b.end:
                take = b.index[b.fault.onset > best[b.index]]
                which[take] = i
                best[take] = b.fault.onset
        return which

    def gain_bias(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(θ(t), Δu_F(t))``, each of length ``m``."""
        theta = np.ones(self.n_inputs)
        bias = np.zeros(self.n_inputs)
        which = self.active(t)
        for i in np.unique(which[which >= 0]):
            b = self._bound[i]
            sel = which[b.index] == i
            theta[b.index[sel]] = b.gain(t)[sel]
            bias[b.index[sel]] = b.bias(t)[sel]
        return theta, bias

    def apply(self, t: float, u: np.ndarray) -> np.ndarray:
        """The actuator output ``Θ(t) u + Δu_F(t)``."""
        theta, bias = self.gain_bias(t)
        return theta * np.asarray(u, dtype=float).reshape(-1) + bias

    def breakpoints(self, t0: float, t1: float) -> list[float]:
        """Onsets and ends strictly inside ``(t0, t1)``: the simulator splits its hold intervals there."""
        pts = {b.fault.onset for b in self._bound} | {b.end for b in self._bound if math.isfinite(b.end)}
        return sorted(p for p in pts if t0 < p < t1)

    @property
    def time_varying(self) -> bool:
        """True if some gain or bias is a non-constant signal."""
        return any(not (b.gain.constant and b.bias.constant) for b in self._bound)

    def describe(self) -> list[dict[str, Any]]:
        """JSON-friendly description of every fault (for trajectory metadata)."""
        return [
            {
                "name": b.fault.name,
                "onset": b.fault.onset,
                "end": b.fault.end,
                "inputs": [self.input_names[i] for i in b.index],
                "gain": b.gain.description,
                "bias": b.bias.description,
            }
            for b in self._bound
        ]

    def __repr__(self) -> str:
        return f"FaultModel({self.describe()!r})"


def as_fault_model(
    faults: FaultModel | ActuatorFault | Sequence[ActuatorFault] | None,
    n_inputs: int,
    input_names: Sequence[str] | None = None,
) -> FaultModel | None:
    """Coerce what :func:`gpsafe.sim.simulate` accepts as ``faults`` into a :class:`FaultModel`."""
    if faults is None:
        return None
    if isinstance(faults, FaultModel):
        if faults.n_inputs != n_inputs:
            raise ValueError(f"fault model is for {faults.n_inputs} input(s), the plant has {n_inputs}")
        return faults
    return FaultModel(faults, n_inputs, input_names)
