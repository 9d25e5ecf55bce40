"""FMU and Modelica export of control-affine models, and FMUs as plants.

* :func:`export_fmu` — FMI 2.0 FMU (Model Exchange + Co-Simulation in one binary) built from the
  CasADi-generated C of a :class:`~gpsafe.systems.ControlAffineSystem` and ``fmus/fmi2_wrapper.c``.
* :func:`export_modelica` — a self-contained Modelica model (no MSL) with the same equations.
* :class:`FMUPlant` — any FMI 2.0 or 3.0 FMU (ME or CS) behind the ``Plant`` protocol, loaded safely
  (archive limits, path confinement, ELF validation before loading; see ``docs/fmu.md``).
"""

from gpsafe.fmu._common import FMUBuildError, FMUError
from gpsafe.fmu.export import build_binary, export_fmu
from gpsafe.fmu.modelica import export_modelica, modelica_expression
from gpsafe.fmu.plant import FMUPlant, safe_extract

__all__ = [
    "FMUBuildError",
    "FMUError",
    "FMUPlant",
    "build_binary",
    "export_fmu",
    "export_modelica",
    "modelica_expression",
    "safe_extract",
]
