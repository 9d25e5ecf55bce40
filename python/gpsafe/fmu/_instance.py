"""One calling convention over fmpy's FMI 2.0 and FMI 3.0 classes (what :class:`FMUPlant` needs).

FMI 2.0 and 3.0 differ in names (``setReal``/``setFloat64``, ``newDiscreteStates``/
``updateDiscreteStates``, ``getDerivatives``/``getContinuousStateDerivatives``), in how an experiment
starts (``setupExperiment`` + ``enterInitializationMode`` vs. ``enterInitializationMode(startTime)``) and
in ``doStep``'s results.  :class:`Instance` hides that; log messages of the FMU are kept (the last few)
so that errors can quote them.
"""

from __future__ import annotations

import inspect
from collections import deque
from pathlib import Path
from typing import Any

__all__ = ["Instance", "fmpy_class", "required_symbols"]


def fmpy_class(version: str, mode: str) -> type:
    """fmpy's class for FMI ``version`` (``"2"`` or ``"3"``) and ``mode`` (``"ME"`` or ``"CS"``)."""
    if version == "2":
        from fmpy.fmi2 import FMU2Model, FMU2Slave

        return FMU2Model if mode == "ME" else FMU2Slave
    from fmpy.fmi3 import FMU3Model, FMU3Slave

    return FMU3Model if mode == "ME" else FMU3Slave


def required_symbols(version: str, mode: str) -> list[str]:
    """The C functions fmpy binds when it loads the binary (all must be exported, or fmpy fails)."""
    prefix = f"fmi{version}"
    return [n for n, _ in inspect.getmembers(fmpy_class(version, mode)) if n.startswith(prefix)]


class Instance:
    """An instantiated FMU (FMI 2.0 or 3.0, ME or CS) with version-neutral methods."""

    def __init__(
        self, version: str, mode: str, md: Any, unzip: Path, identifier: str, name: str, logging_on: bool
    ) -> None:
        self.version, self.mode = version, mode
        self.log: deque[str] = deque(maxlen=20)
        cls = fmpy_class(version, mode)
        self.fmu = cls(guid=md.guid, unzipDirectory=str(unzip), modelIdentifier=identifier, instanceName=name)
        self.component_ok = False
        if version == "2":
            # A plain ctypes logger, NOT fmpy's native logger proxy: the proxy keeps one process-wide
            # Python logger that dangles (and crashes the next FMU that logs) once this instance is
            # freed.  Without it printf arguments are not substituted; the message text is kept as is.
            from fmpy import calloc, free
            from fmpy.fmi2 import (
                fmi2CallbackAllocateMemoryTYPE,
                fmi2CallbackFreeMemoryTYPE,
                fmi2CallbackFunctions,
                fmi2CallbackLoggerTYPE,
            )

            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(self._log2)
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            self._callbacks = cb
        try:
            if version == "2":
                self.fmu.instantiate(callbacks=self._callbacks, loggingOn=logging_on)
            else:
                self.fmu.instantiate(loggingOn=logging_on, logMessage=self._log3)
        except BaseException as exc:
            self.fmu.freeLibrary()
            raise RuntimeError(f"{exc}{self.log_tail()}") from exc
        self.component_ok = True
        from fmpy.fmi2 import fmi2Real

        self.real_array = fmi2Real  # fmi2Real and fmi3Float64 are both c_double

    # -- logging -------------------------------------------------------------------------------
    _LABELS = ("ok", "warning", "discard", "error", "fatal", "pending")

    def _keep(self, status: int, category: bytes | None, message: bytes | None) -> None:
        label = self._LABELS[status] if 0 <= status < len(self._LABELS) else str(status)
        text = (message or b"").decode("utf-8", "replace")
        self.log.append(f"[{label}] {(category or b'').decode('utf-8', 'replace')}: {text}")

    def _log2(self, _env: Any, _name: Any, status: int, category: bytes, message: bytes) -> None:
        self._keep(status, category, message)

    def _log3(self, _env: Any, status: int, category: bytes, message: bytes) -> None:
        self._keep(status, category, message)

    def log_tail(self) -> str:
        """The last log messages of the FMU, for error texts (empty if it logged nothing)."""
        return ("; FMU log: " + " | ".join(self.log)) if self.log else ""

    # -- values --------------------------------------------------------------------------------
    def get_real(self, vrs: list[int]) -> list[float]:
        return self.fmu.getReal(vrs) if self.version == "2" else self.fmu.getFloat64(vrs)

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        if self.version == "2":
            self.fmu.setReal(vrs, values)
        else:
            self.fmu.setFloat64(vrs, values)

    def set_value(self, vtype: str, vr: int, value: Any) -> bool:
        """Set one non-array variable of any numeric/boolean type; ``False`` if the type is not supported."""
        if vtype in ("Real", "Float64", "Float32"):
            setter, conv = ("setReal" if self.version == "2" else f"set{vtype}"), float
        elif vtype in ("Integer", "Enumeration") and self.version == "2":
            setter, conv = "setInteger", int
        elif vtype.startswith(("Int", "UInt")) or vtype == "Enumeration":
            setter, conv = ("setInt64" if vtype == "Enumeration" else f"set{vtype}"), int
        elif vtype == "Boolean":
            setter, conv = "setBoolean", bool
        else:
            return False
        getattr(self.fmu, setter)([vr], [conv(value)])
        return True

    # -- lifecycle -----------------------------------------------------------------------------
    def initialize(self, t0: float) -> None:
        """Start an experiment at ``t0`` and enter Initialization Mode."""
        if self.version == "2":
            self.fmu.setupExperiment(startTime=t0)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=t0)

    def exit_initialization(self) -> None:
        self.fmu.exitInitializationMode()

    def reset(self) -> None:
        self.fmu.reset()

    def terminate(self) -> None:
        self.fmu.terminate()

    def free(self) -> None:
        if self.component_ok:
            self.fmu.freeInstance()  # frees the instance and unloads the library
        else:
            self.fmu.freeLibrary()

    # -- Model Exchange ------------------------------------------------------------------------
    def enter_event_mode(self) -> None:
        self.fmu.enterEventMode()

    def update_discrete_states(self) -> tuple[bool, bool, bool, float]:
        """(discrete states need update, terminate, next event time defined, next event time)."""
        f = self.fmu.newDiscreteStates if self.version == "2" else self.fmu.updateDiscreteStates
        need, terminate, _nominals, _values, defined, t_next = f()
        return bool(need), bool(terminate), bool(defined), float(t_next)

    def enter_continuous_time_mode(self) -> None:
        self.fmu.enterContinuousTimeMode()

    def completed_integrator_step(self) -> tuple[bool, bool]:
        enter, terminate = self.fmu.completedIntegratorStep()
        return bool(enter), bool(terminate)

    def set_time(self, t: float) -> None:
        self.fmu.setTime(t)

    def get_states(self, buf: Any, n: int) -> None:
        self.fmu.getContinuousStates(buf, n)

    def set_states(self, buf: Any, n: int) -> None:
        self.fmu.setContinuousStates(buf, n)

    def get_derivatives(self, buf: Any, n: int) -> None:
        if self.version == "2":
            self.fmu.getDerivatives(buf, n)
        else:
            self.fmu.getContinuousStateDerivatives(buf, n)

    def get_indicators(self, buf: Any, n: int) -> None:
        self.fmu.getEventIndicators(buf, n)

    # -- Co-Simulation -------------------------------------------------------------------------
    def do_step(self, t: float, dt: float) -> bool:
        """One communication step; returns whether the FMU asks to terminate."""
        if self.version == "2":
            self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
            return False
        _event, terminate, _early, _last = self.fmu.doStep(
            currentCommunicationPoint=t, communicationStepSize=dt
        )
        return bool(terminate)
