"""Co-simulate a plant FMU and a controller FMU with fmpy's FMI 2.0 bindings (a Gauss–Seidel master).

At every communication point ``t_k``: read the plant's state outputs, set them (and the reference
input, the detection signal) on the controller, read the controller's outputs, set the safe input
on the plant, then ``fmi2DoStep(t_k, dt)`` on the controller (which commits its state) and on the
plant.  That is the sampled loop of :func:`gpsafe.sim.simulate` — ``u_k = controller(t_k, x_k)``
held over ``[t_k, t_k + dt]`` — so with a plant FMU in Co-Simulation on both sides the two give
the same trajectory.  (fmpy's own SSP master is a Jacobi scheme whose connectors start at 0: there
the controller sees the state one step late, which is a different loop.)

Variables are matched by name: the controller's state inputs are the plant's outputs of the same
names, the controller's input outputs the plant's inputs (as :func:`gpsafe.fmu.export_fmu` and
:func:`gpsafe.deploy.export_controller_fmu` name them for one system).
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

__all__ = ["FMUSlave", "cosimulate"]


class FMUSlave:
    """One Co-Simulation FMU instance (fmpy ``FMU2Slave``) with its variables by name."""

    def __init__(self, path: str | os.PathLike[str], instance_name: str) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.md = read_model_description(str(path))
        if self.md.coSimulation is None:
            raise ValueError(f"{path}: not a Co-Simulation FMU")
        self._dir = tempfile.mkdtemp(prefix="gpsafe_cosim_")
        try:
            extract(str(path), self._dir)
            self.vars = {v.name: v for v in self.md.modelVariables}
            self.fmu = FMU2Slave(
                guid=self.md.guid,
                unzipDirectory=self._dir,
                modelIdentifier=self.md.coSimulation.modelIdentifier,
                instanceName=instance_name,
            )
            self.fmu.instantiate()
        except BaseException:
            shutil.rmtree(self._dir, ignore_errors=True)
            raise

    def vr(self, names: list[str]) -> list[int]:
        """Value references of ``names`` (``KeyError`` naming the missing ones)."""
        missing = [n for n in names if n not in self.vars]
        if missing:
            raise KeyError(f"FMU {self.md.modelName!r} has no variable(s) {missing}")
        return [self.vars[n].valueReference for n in names]

    def names(self, causality: str) -> list[str]:
        """Names of the variables of ``causality``, in model-description order."""
        return [v.name for v in self.md.modelVariables if v.causality == causality]

    def close(self) -> None:
        """Terminate and free the instance, remove the extracted files."""
        try:
            self.fmu.terminate()
        except Exception:  # already in the error state: freeing is what matters
            pass
        self.fmu.freeInstance()
        shutil.rmtree(self._dir, ignore_errors=True)


def cosimulate(
    plant_fmu: str | os.PathLike[str],
    controller_fmu: str | os.PathLike[str],
    t_final: float,
    dt: float,
    *,
    x0: Any = None,
    u_ref: Any = None,
    detect_at: float | None = None,
    plant_parameters: Mapping[str, float] | None = None,
    controller_parameters: Mapping[str, float] | None = None,
    plant_inputs: Callable[[float], Mapping[str, float]] | None = None,
    master: str = "gauss-seidel",
) -> dict[str, Any]:
    """Run the closed loop (see the module doc) for ``round(t_final / dt)`` steps.

    ``u_ref``: the reference input — ``m`` numbers, or ``u_ref(t, x) -> m numbers`` — when the
    controller FMU has reference inputs; ``detect_at``: the fault-detection signal turns 1 at that
    time (controllers with a ``fault_detected`` input); ``plant_inputs(t) -> {name: value}``: other
    inputs of the plant at each step (e.g. the fault gains ``theta_<input>`` of a plant exported with
    ``fault="inputs"``).  ``master="jacobi"``: every FMU steps, then every connection is updated
    (what fixed-step masters such as libcosim's and fmpy's SSP simulation do): the plant then holds
    over step ``k`` the controller's output after its step ``k - 1`` (a one-step input delay; over
    step 0 the output at initialization).  Returns ``t`` (steps + 1), ``x``
    (steps + 1 × n), ``u`` (steps × m), ``status`` (steps, the Integer codes) and
    ``diagnostics`` (name → steps values)."""
    if master not in ("gauss-seidel", "jacobi"):
        raise ValueError(f"master must be 'gauss-seidel' or 'jacobi', got {master!r}")
    jacobi = master == "jacobi"
    if not (math.isfinite(dt) and dt > 0 and math.isfinite(t_final) and t_final >= 0):
        raise ValueError(f"need dt > 0 and t_final >= 0, got dt={dt}, t_final={t_final}")
    steps = round(t_final / dt)
    plant = FMUSlave(plant_fmu, "plant")
    try:
        ctrl = FMUSlave(controller_fmu, "controller")
    except BaseException:
        plant.close()
        raise
    try:
        c_in = ctrl.names("input")
        c_out = [n for n in ctrl.names("output") if n != "status"]
        refs = [n for n in c_in if n.endswith("_ref")]
        det = [n for n in c_in if n == "fault_detected"]
        states = [n for n in c_in if n not in refs and n not in det]
        inputs = [n for n in plant.names("input") if n in c_out]
        if not inputs:
            raise ValueError(f"no input of the plant ({plant.names('input')}) is an output of the controller")
        diags = [n for n in c_out if n not in inputs]
        vr_px, vr_pu = plant.vr(states), plant.vr(inputs)
        vr_cx, vr_cr, vr_cd = ctrl.vr(states), ctrl.vr(refs), ctrl.vr(det)
        vr_cu, vr_cg, vr_cs = ctrl.vr(inputs), ctrl.vr(diags), ctrl.vr(["status"])
        if refs and u_ref is None:
            raise ValueError(f"the controller FMU takes a reference input {refs}: pass u_ref=")
        for slave, params in ((plant, plant_parameters), (ctrl, controller_parameters)):
            slave.fmu.setupExperiment(startTime=0.0)
            slave.fmu.enterInitializationMode()
            if params:
                slave.fmu.setReal(slave.vr(list(params)), [float(v) for v in params.values()])
        if x0 is not None:
            plant.fmu.setReal(vr_px, [float(v) for v in np.asarray(x0, dtype=float).reshape(-1)])
        for slave in (plant, ctrl):
            slave.fmu.exitInitializationMode()
        n, m = len(states), len(inputs)
        T = np.arange(steps + 1) * dt
        X = np.zeros((steps + 1, n))
        U = np.zeros((steps, m))
        S = np.zeros(steps, dtype=int)
        D = np.zeros((steps, len(diags)))
        ref_fn: Callable[[float, np.ndarray], Any] | None = u_ref if callable(u_ref) else None

        def controller_inputs(t: float, x: np.ndarray) -> None:
            ctrl.fmu.setReal(vr_cx, x.tolist())
            if refs:
                r = ref_fn(t, x) if ref_fn is not None else u_ref
                ctrl.fmu.setReal(vr_cr, [float(v) for v in np.asarray(r, dtype=float).reshape(-1)])
            if det:
                ctrl.fmu.setReal(vr_cd, [1.0 if detect_at is not None and t >= detect_at else 0.0])

        def controller_outputs() -> tuple[list[float], int, list[float]]:
            return ctrl.fmu.getReal(vr_cu), ctrl.fmu.getInteger(vr_cs)[0], ctrl.fmu.getReal(vr_cg)

        if jacobi:  # the exchange after initialization
            controller_inputs(0.0, np.asarray(plant.fmu.getReal(vr_px), dtype=float))
            held = controller_outputs()
            plant.fmu.setReal(vr_pu, list(held[0]))
        for k in range(steps):
            t = k * dt
            x = np.asarray(plant.fmu.getReal(vr_px), dtype=float)
            X[k] = x
            if not jacobi:
                controller_inputs(t, x)
                held = controller_outputs()
                plant.fmu.setReal(vr_pu, list(held[0]))
            U[k], S[k], D[k] = held
            if plant_inputs is not None:
                extra = plant_inputs(t)
                plant.fmu.setReal(plant.vr(list(extra)), [float(v) for v in extra.values()])
            ctrl.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
            plant.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
            if jacobi:  # outputs after the step, then every connection at once
                held = controller_outputs()
                controller_inputs(t + dt, np.asarray(plant.fmu.getReal(vr_px), dtype=float))
                plant.fmu.setReal(vr_pu, list(held[0]))
        X[steps] = plant.fmu.getReal(vr_px)
    finally:
        ctrl.close()
        plant.close()
    return {
        "t": T,
        "x": X,
        "u": U,
        "status": S,
        "diagnostics": {nm: D[:, i] for i, nm in enumerate(diags)},
        "state_names": states,
        "input_names": inputs,
    }
