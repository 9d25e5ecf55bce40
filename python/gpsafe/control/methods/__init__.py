"""The method catalogue: every named method as an entry of one registry, grouped by concept.

:mod:`~gpsafe.control.methods.registry` (name → factory, options, aliases), ``recipes`` (barrier,
GP-residual, compound-GP and robust methods, with their fault-tolerant forms), ``gain_fault``
(gain-fault estimators), ``adaptive_tracking`` (adaptive tracking laws) and ``short_path``
(:func:`~gpsafe.control.methods.short_path.safety_filter`, the front door for one's own model).
"""
