"""One lookup of a user's factory, ``package.module:factory`` or ``path/to/file.py:factory``.

Every place that takes a user's code by name (``gpsafe export-fmu --model``, ``export-modelica``,
campaign user plants) resolves it here, so they accept the same spellings and fail the same way:

* ``package.module:factory``: imported as ``python -m`` would, the working directory first on the
  path (a module next to the user is found without ``PYTHONPATH=.``);
* ``path/to/file.py:factory``: that file, loaded once per process (relative to the working
  directory);
* every failure — bad spelling, no such file or module, no such callable, a factory that needs
  arguments or raises — is a one-line :class:`FactoryError` (a ``ValueError``) naming the spec.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import os
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

__all__ = ["FactoryError", "call_factory", "find_factory", "is_factory_spec"]

_FILES: dict[str, ModuleType] = {}  # resolved file path -> its module (loaded once per process)


class FactoryError(ValueError):
    """A user factory that cannot be found or called; the message names the spec."""


def is_factory_spec(spec: str) -> bool:
    """Whether ``spec`` is spelled ``target:factory`` (a module path or a ``.py`` file, an identifier)."""
    target, sep, attr = spec.rpartition(":")
    if not sep or not target or not attr.isidentifier():
        return False
    return target.endswith(".py") or all(part.isidentifier() for part in target.split("."))


def _module(target: str, what: str) -> ModuleType:
    if target.endswith(".py"):
        path = Path(target)
        if not path.is_file():
            raise FactoryError(f"{what}: no file {target!r} (from {os.getcwd()})")
        resolved = str(path.resolve())
        if resolved not in _FILES:
            name = f"_gpsafe_user_{path.stem}_{hashlib.sha256(resolved.encode()).hexdigest()[:12]}"
            spec = importlib.util.spec_from_file_location(name, path)
            module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
            sys.modules[name] = module  # dataclasses and pickle look their module up by name
            try:
                spec.loader.exec_module(module)  # type: ignore[union-attr]
            except BaseException:
                del sys.modules[name]
                raise
            _FILES[resolved] = module
        return _FILES[resolved]
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.insert(0, cwd)  # modules next to the user, as `python -m` finds them
    return importlib.import_module(target)


def find_factory(spec: str, what: str = "factory") -> Callable[..., Any]:
    """The callable ``spec`` names (see the module doc); ``what`` prefixes every error message
    (e.g. ``"--model"``, ``"user plant 'm:f'"``)."""
    if not isinstance(spec, str) or not is_factory_spec(spec):
        raise FactoryError(f"{what} needs package.module:factory (or path/to/file.py:factory), got {spec!r}")
    target, _, attr = spec.rpartition(":")
    try:
        module = _module(target, what)
    except FactoryError:
        raise
    except ImportError as exc:
        raise FactoryError(f"{what}: cannot import {target!r}: {exc}") from exc
    except Exception as exc:  # the module itself raised while it was imported
        raise FactoryError(f"{what}: importing {target!r} raised {type(exc).__name__}: {exc}") from exc
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise FactoryError(f"{what}: {target!r} has no callable {attr!r}")
    return factory


def call_factory(spec: str, what: str = "factory") -> Any:
    """``factory()`` of ``spec``: a factory that needs arguments or raises is a one-line
    :class:`FactoryError` naming it (the cause chained), not a traceback."""
    factory = find_factory(spec, what)
    try:
        inspect.signature(factory).bind()
    except TypeError as exc:
        raise FactoryError(f"{what}: {spec} must be callable without arguments ({exc})") from None
    except ValueError:  # no signature (a builtin): let the call decide
        pass
    try:
        return factory()
    except Exception as exc:
        raise FactoryError(f"{what}: {spec}() raised {type(exc).__name__}: {exc}") from exc
