"""The method catalogue: every named method as an entry of one registry, grouped by concept.

:mod:`~gpsafe.control.methods.registry` (name → factory, options, aliases), ``assembly`` (how a method's
blocks become a controller: ``compose``, ``recipe``),
``barrier`` (HOCBF, its bias-margin and robust forms, the CLF-QP), ``gp_residual`` (GP-residual and
compound-GP methods with their fault-tolerant forms), ``gain_fault`` (gain-fault estimators), ``adaptive_tracking`` (adaptive tracking laws) and ``short_path``
(:func:`~gpsafe.control.methods.short_path.safety_filter`, the front door for one's own model).
"""
