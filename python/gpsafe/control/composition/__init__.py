"""Composition: constraint blocks, laws and context turned into one controller description.

:mod:`~gpsafe.control.composition.blocks` (one block per concept), ``context`` (what a block sees at
a step), ``laws`` (references, goals, backups, costs), ``online`` (learning during a run) and
:class:`~gpsafe.control.composition.controller.SafeController` (compiled once: the Python step and
the C++ policy from one description).
"""
