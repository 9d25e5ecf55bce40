"""Every control method by name, with its defaults: ``gpsafe.control.make("ft-egpbarrier", ...)``.

Method modules register their factories at import with :func:`register`; :func:`make` and
:func:`available` import the known method modules first, so a name works without importing its
module by hand.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

#: modules that register methods when imported
METHOD_MODULES = (
    "gpsafe.control.methods.recipes",
    "gpsafe.control.methods.gain_fault",
    "gpsafe.control.methods.adaptive_tracking",
)


@dataclass(frozen=True)
class MethodInfo:
    """A registered method: its factory, the thesis chapter and equations, and its defaults."""

    name: str
    factory: Callable[..., Any]
    chapter: str
    description: str
    defaults: dict[str, Any] = field(default_factory=dict)


_REGISTRY: dict[str, MethodInfo] = {}


def register(
    name: str, chapter: str, description: str, defaults: dict[str, Any] | None = None
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator registering a controller factory under ``name`` (lower-case, dash-separated)."""
    if name != name.lower() or " " in name:
        raise ValueError(f"method names are lower-case without spaces, got {name!r}")

    def deco(factory: Callable[..., Any]) -> Callable[..., Any]:
        if name in _REGISTRY and _REGISTRY[name].factory is not factory:
            raise ValueError(f"method {name!r} is already registered")
        _REGISTRY[name] = MethodInfo(name, factory, chapter, description, dict(defaults or {}))
        return factory

    return deco


def _load() -> None:
    for module in METHOD_MODULES:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise


def available() -> dict[str, MethodInfo]:
    """Every registered method, by name."""
    _load()
    return dict(sorted(_REGISTRY.items()))


def make(name: str, *args: Any, **kwargs: Any) -> Any:
    """Build method ``name``: its registered defaults, overridden by ``kwargs``."""
    methods = available()
    if name not in methods:
        import difflib

        close = difflib.get_close_matches(name, list(methods), n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise KeyError(f"unknown method {name!r}{hint} (known: {', '.join(methods)})")
    info = methods[name]
    return info.factory(*args, **{**info.defaults, **kwargs})
