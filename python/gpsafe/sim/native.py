"""The true plant integrated natively: SUNDIALS CVODE in the C++ core on the model's
CasADi-generated C right-hand side, compiled once (cached by content hash).

No Python callback runs inside the integration. The input is held constant over each
``advance(u, dt)`` (zero-order hold) and the integrator restarts at each sample instant. The
defaults (Adams with fixed-point iterations, rtol = atol = 1e-12) keep every thesis
plant within 1e-9 (relative to max(1, |x|)) of a DOP853 reference at 1e-13 over 10-20 s of
random piecewise-constant input, at ~8 internal steps per 10 ms sample; rtol 1e-10 drifted to
~1e-7. CasADi's own cvodes at its defaults was ~2e-4 off on the ACC over 20 s, so looser
tolerances are opt-in. Use ``method="bdf"`` for stiff plants.
"""

from __future__ import annotations

import math
import numbers
import operator
import tempfile
import threading
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from gpsafe import _cc, _core
from gpsafe._checks import real_array, real_seconds
from gpsafe.systems.control_affine import ControlAffineSystem

_PREFIX = "gpsafe_model"


def compile_model(system: ControlAffineSystem) -> Path:
    """The model's right-hand side and its state Jacobian as a cached shared library."""
    with tempfile.TemporaryDirectory() as tmp:
        result = system.codegen(tmp, prefix=_PREFIX, with_header=False, jacobian=True)
        source = result.c_file.read_text()
    return _cc.shared_library(source, stem=system.name if system.name.isidentifier() else "model")


def _positive_float(value: object, name: str) -> float:
    """A finite real number > 0 (not a bool, not a string)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


def _positive_int(value: object, name: str) -> int:
    """An integer >= 1 (numpy integers too; 1.5 and True refused)."""
    if isinstance(value, bool):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    try:
        v = operator.index(value)
    except TypeError:
        raise TypeError(f"{name} must be an integer, got {type(value).__name__} {value!r}") from None
    if not 1 <= v <= 2**62:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return v


class NativePlant:
    """A ``ControlAffineSystem`` as a plant: ``reset(x0)``, ``advance(u, dt) -> x``.

    Threading: one integrator state, so one user at a time. A native episode holds the plant
    for its whole run (without the GIL); meanwhile every call from another thread (``reset``,
    ``advance``, ``x``, a second episode) raises ``gpsafe._core.ConcurrentUseError`` (a
    ``RuntimeError``) instead of interleaving two trajectories. Use one plant per thread.

    Parameters
    ----------
    system : the model to integrate, usually the *true* model of an experiment.
    params : overrides of the system's parameter defaults, by name.
    rtol, atol : CVODE tolerances.
    method : ``"adams"`` (non-stiff, default; fixed-point iterations, no linear algebra) or
        ``"bdf"`` (stiff; Newton iterations with the model's exact state Jacobian).
    max_steps : internal steps allowed per ``advance``.
    """

    def __init__(
        self,
        system: ControlAffineSystem,
        params: Mapping[str, float] | None = None,
        rtol: float = 1e-12,
        atol: float = 1e-12,
        method: str = "adams",
        max_steps: int = 100_000,
    ) -> None:
        if method not in ("bdf", "adams"):
            raise ValueError(f"method must be 'bdf' or 'adams', got {method!r}")
        rtol, atol = _positive_float(rtol, "rtol"), _positive_float(atol, "atol")
        max_steps = _positive_int(max_steps, "max_steps")
        self.system = system
        self.library = compile_model(system)
        rhs = _core.CompiledFunction(str(self.library), f"{_PREFIX}_rhs")
        jac = _core.CompiledFunction(str(self.library), f"{_PREFIX}_rhs_jac_x")
        opt = _core.CvodeOptions()
        opt.rtol, opt.atol, opt.max_steps, opt.bdf = rtol, atol, max_steps, method == "bdf"
        self._plant = _core.CvodePlant(rhs, jac, system.params.vector(params), opt)
        self.n_states, self.n_inputs = system.n, system.m
        self.state_names = tuple(system.state_names)
        self.input_names = tuple(system.input_names)
        self.options = {"rtol": rtol, "atol": atol, "method": method, "max_steps": max_steps}

    @property
    def native(self) -> _core.CvodePlant:
        """The C++ integrator (``gpsafe._core.CvodePlant``) behind this plant, e.g. for ``_core.run_episode``."""
        return self._plant

    @property
    def t(self) -> float:
        return self._plant.t

    @property
    def x(self) -> np.ndarray:
        return self._plant.x

    @property
    def params(self) -> dict[str, float]:
        return dict(zip(self.system.param_names, self._plant.params, strict=True))

    def set_params(self, **values: float) -> None:
        """Change parameters by name (e.g. a mass) between steps."""
        self._plant.params = self.system.params.vector({**self.params, **values})

    def use_params(self, values: Mapping[str, float] | None = None) -> None:
        """Every parameter at its default, then ``values`` by name (a new run's draw on a reused plant)."""
        self._plant.params = self.system.params.vector(values)

    def reset(self, x0: object, t0: float = 0.0) -> np.ndarray:
        """Set the state and time; returns the state."""
        self._plant.reset(real_array(x0, "x0"), real_seconds(t0, "t0"))
        return self._plant.x

    def advance(self, u: object, dt: float) -> np.ndarray:
        """Hold ``u`` over ``[t, t + dt]``; returns ``x(t + dt)``. Raises on NaN/Inf or failure."""
        return self._plant.advance(real_array(u, "u"), real_seconds(dt, "dt"))

    def xdot(self, x: object, u: object) -> np.ndarray:
        """The compiled right-hand side at (x, u) with the current parameters."""
        return self._plant.xdot(real_array(x, "x"), real_array(u, "u"))


#: native plants of this process by (identity of their model, thread, options): the entry keeps the
#: model alive, so an id is never reused while cached; one plant per thread (a plant has one
#: integrator state); least recently used dropped first
_PLANTS: OrderedDict[tuple[int, int, tuple], tuple[ControlAffineSystem, NativePlant]] = OrderedDict()
_PLANTS_MAX = 32


def cached_plant(
    system: ControlAffineSystem, params: Mapping[str, float] | None = None, **options: object
) -> NativePlant:
    """This thread's :class:`NativePlant` of ``system`` (built once: code generation, compile
    lookup and load cost ~10 ms), with every parameter at its default and then ``params`` by name.

    For runners that build one plant per run (scenario seeds, campaigns): the plant is shared by
    every caller in the thread, so use it for one run at a time; ``options`` are
    :class:`NativePlant`'s (``rtol``, ``method`` ...), part of the key."""
    key = (id(system), threading.get_ident(), tuple(sorted(options.items())))
    hit = _PLANTS.get(key)
    if hit is not None and hit[0] is system:
        _PLANTS.move_to_end(key)
        plant = hit[1]
    else:
        plant = NativePlant(system, **options)  # type: ignore[arg-type]
        _PLANTS[key] = (system, plant)
        while len(_PLANTS) > _PLANTS_MAX:
            _PLANTS.popitem(last=False)
    plant.use_params(params)
    return plant
