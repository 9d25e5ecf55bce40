"""Symbolic control-affine models and the thesis plants.

:class:`ControlAffineSystem` holds ``xdot = f(x, p) + g(x, p) u`` on CasADi SX with named
parameters; :mod:`~gpsafe.systems.plants` builds the nominal and true models of every thesis
experiment.  Inside the package the layers are :mod:`~gpsafe.systems.symbolic` (parameters, SX
checks) < :mod:`~gpsafe.systems.lie` (Lie derivatives, relative degree) <
:mod:`~gpsafe.systems.modelica` (Modelica models to SX, via pymoca) <
:mod:`~gpsafe.systems.control_affine` < :mod:`~gpsafe.systems.plants`.
"""

from gpsafe.systems.control_affine import (
    CodegenResult,
    ControlAffineSystem,
    NotControlAffineError,
    Parameter,
    ParameterSet,
)
from gpsafe.systems.modelica import ModelicaError, ModelicaModel
from gpsafe.systems.plants import PlantModels, acc_ch4, acc_ch5, acc_ch6, pendulum, robot_ch5, robot_ch6

__all__ = [
    "CodegenResult",
    "ControlAffineSystem",
    "ModelicaError",
    "ModelicaModel",
    "NotControlAffineError",
    "Parameter",
    "ParameterSet",
    "PlantModels",
    "acc_ch4",
    "acc_ch5",
    "acc_ch6",
    "pendulum",
    "robot_ch5",
    "robot_ch6",
]
