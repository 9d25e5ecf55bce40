"""What goes wrong between the controller and the plant: actuator faults (2.12), measurement noise,
and the computation delay of Chapter 3 (Fig. 3.2). :func:`gpsafe.sim.simulate` applies them.

* :class:`ActuatorFault` / :class:`FaultModel` — ``u_F = Θ(t) u + Δu_F(t)`` for ``t ≥ t_F``,
  per actuator, several in sequence;
* :class:`MeasurementNoise` — seeded Gaussian noise on the state the controller sees;
* :class:`ComputationDelay` — results issued at ``t_k`` are applied from ``t_k + α(t_k)``.
"""

from gpsafe.faults.actuator import ActuatorFault, FaultModel, as_fault_model
from gpsafe.faults.delay import ComputationDelay
from gpsafe.faults.noise import MeasurementNoise

__all__ = ["ActuatorFault", "ComputationDelay", "FaultModel", "MeasurementNoise", "as_fault_model"]
