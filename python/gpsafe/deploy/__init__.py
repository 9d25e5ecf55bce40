"""Deploy a safety filter where the plant runs: a controller FMU and a standalone C library.

* :func:`export_controller_fmu` — an FMI 2.0 Co-Simulation FMU of a controller (inputs: measured
  state, reference input, fault-detection signal; outputs: safe input, status, diagnostics;
  controller state in ``fmi2GetFMUstate``), on the FMI runtime the plant FMUs use;
* :func:`export_c` — the same controller as ``.c``/``.h`` with
  ``gpsafe_<name>_step(x, u_ref, t, u, status, work)``, a CMakeLists.txt/Makefile and an example;
* :func:`cosimulate` — a plant FMU and a controller FMU in closed loop (fmpy, Gauss–Seidel);
* :func:`deployment` — what both are made of: one CasADi Function with the GP posteriors in C.

See ``docs/deploy.md``.
"""

from gpsafe.deploy.clib import export_c
from gpsafe.deploy.cosim import cosimulate
from gpsafe.deploy.fmu import export_controller_fmu
from gpsafe.deploy.plan import Deployment, deployment

__all__ = ["Deployment", "cosimulate", "deployment", "export_c", "export_controller_fmu"]
