"""The program engine: one parametric QP/SOCP per controller, compiled to C and verified.

:mod:`~gpsafe.control.program.filter` (the program, its statuses and fallbacks),
:mod:`~gpsafe.control.program.conic` (the dense plain-C interior-point solver it compiles in),
:mod:`~gpsafe.control.program.diagnostics` (cone diagnostics). It knows rows and cones, not methods.
"""
