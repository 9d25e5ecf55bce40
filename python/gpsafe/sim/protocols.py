"""The closed-loop protocols, re-exported where the simulation loop uses them (defined in
:mod:`gpsafe.protocols`, below every package, so controllers need not import the simulator)."""

from gpsafe.protocols import Controller, ControlOutput, Learner, Plant, PlantError, SimulationError

__all__ = ["ControlOutput", "Controller", "Learner", "Plant", "PlantError", "SimulationError"]
