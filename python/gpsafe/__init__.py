"""gpsafe: probabilistically safe fault-tolerant control.

Gaussian processes learn the model uncertainty, control barrier functions of any relative
degree keep the plant safe, control Lyapunov functions make it converge, and fault-tolerant
terms account for actuator gain loss and bias. Heavy numerics live in :mod:`gpsafe._core`.
"""

__version__ = "0.1.0"
