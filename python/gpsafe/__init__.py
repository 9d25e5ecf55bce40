"""gpsafe: probabilistically safe fault-tolerant control.

Gaussian processes learn the model uncertainty, control barrier functions of any relative
degree keep the plant safe, control Lyapunov functions make it converge, and fault-tolerant
terms account for actuator gain loss and bias. Heavy numerics live in :mod:`gpsafe._core`.
"""

__version__ = "0.1.0"

#: the short path, importable from the top level (loaded on first use: ``import gpsafe`` stays light)
_LAZY = {
    "safety_filter": "gpsafe.control.methods.short_path",
    "Barrier": "gpsafe.control.methods.short_path",
    "BarrierFamily": "gpsafe.control.methods.short_path",
    "BarrierFilter": "gpsafe.control.methods.short_path",
    "ControlAffineSystem": "gpsafe.systems",
}


def __getattr__(name: str) -> object:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'gpsafe' has no attribute {name!r}")
