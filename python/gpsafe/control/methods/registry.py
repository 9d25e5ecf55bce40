"""Every control method by name, as data: ``gpsafe.control.make("ft-gp-hocbf", system, h, ...)``.

One entry per name (:class:`MethodInfo`): its factory, what it is (``concept``), the actuator
faults it handles, the options a user *must* give (``required``: a value only the user's plant
defines — a bias bound, gain bounds, confidence multipliers), the options it accepts with their
defaults, and, for a thesis name, the concept it is an instance of (``alias_of``) whose thesis
values are that name's preset. One name is one method. ``make``, ``safety_filter`` and the
campaigns resolve names here; :func:`available` lists them as a table.

Method modules register their factories at import with :func:`register`; :func:`make` and
:func:`available` import the catalogue first, so a name works without importing its module.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

#: the catalogue modules (each registers its methods when imported)
METHOD_MODULES = (
    "gpsafe.control.methods.barrier",
    "gpsafe.control.methods.gp_residual",
    "gpsafe.control.methods.gain_fault",
    "gpsafe.control.methods.adaptive_tracking",
)

#: what a method is, for the table (free text is allowed; these are the catalogue's own)
CONCEPTS = (
    "barrier",
    "gp-residual",
    "compound-gp",
    "robust",
    "gain-fault",
    "adaptive-tracking",
    "reference",
)


@dataclass(frozen=True)
class MethodInfo:
    """A registered method.

    ``defaults``: accepted options with their values (a thesis alias's preset); ``required``:
    options without a default that :func:`make` refuses to guess; ``faults``: the actuator faults
    the method accounts for (``"bias"``, ``"gain"``); ``alias_of``: the concept a thesis name is an
    instance of; ``barriers``: ``"one"`` (a single ``h``) or ``"several"`` (a mapping/list of ``h``,
    as :func:`~gpsafe.control.safety_filter` takes); ``short_path``: ``(constraint kind, fault
    tolerant)`` for the methods :func:`~gpsafe.control.safety_filter` composes per barrier."""

    name: str
    factory: Callable[..., Any]
    chapter: str
    description: str
    defaults: dict[str, Any] = field(default_factory=dict)
    concept: str = ""
    faults: tuple[str, ...] = ()
    required: tuple[str, ...] = ()
    alias_of: str | None = None
    short_path: tuple[str, bool] | None = None

    @property
    def barriers(self) -> str:
        return "several" if self.short_path is not None else "one"

    def row(self) -> dict[str, Any]:
        """The entry as plain data (name, concept, faults, required options, alias, description)."""
        return {
            "name": self.name,
            "concept": self.concept,
            "faults": list(self.faults),
            "required": list(self.required),
            "options": {k: v for k, v in self.defaults.items() if k != "method"},
            "alias_of": self.alias_of,
            "barriers": self.barriers,
            "chapter": self.chapter,
            "description": self.description,
        }


class MethodTable(dict):  # type: ignore[type-arg]
    """``name -> MethodInfo``, printed as a readable table (name, concept, faults, required
    options, what the name is an alias of)."""

    def rows(self) -> list[dict[str, Any]]:
        return [info.row() for info in self.values()]

    def __str__(self) -> str:
        head = ("method", "concept", "faults", "required options", "alias of", "barriers")
        rows = [
            (
                i.name,
                i.concept or "-",
                ", ".join(i.faults) or "-",
                ", ".join(i.required) or "-",
                i.alias_of or "-",
                i.barriers,
            )
            for i in self.values()
        ]
        widths = [max(len(str(r[c])) for r in [head, *rows]) for c in range(len(head))]
        line = lambda r: "  ".join(str(v).ljust(w) for v, w in zip(r, widths, strict=True)).rstrip()  # noqa: E731
        return "\n".join([line(head), line(tuple("-" * w for w in widths)), *map(line, rows)])

    __repr__ = __str__


_REGISTRY: dict[str, MethodInfo] = {}


def register(
    name: str,
    chapter: str,
    description: str,
    defaults: dict[str, Any] | None = None,
    *,
    concept: str = "",
    faults: Sequence[str] = (),
    required: Sequence[str] = (),
    alias_of: str | None = None,
    short_path: tuple[str, bool] | None = None,
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator registering a controller factory under ``name`` (lower-case, dash-separated)."""
    if name != name.lower() or " " in name:
        raise ValueError(f"method names are lower-case without spaces, got {name!r}")
    clash = set(required) & set(defaults or {})
    if clash:
        raise ValueError(f"method {name!r}: {sorted(clash)} cannot be both required and defaulted")

    def deco(factory: Callable[..., Any]) -> Callable[..., Any]:
        if name in _REGISTRY and not _same_definition(_REGISTRY[name].factory, factory):
            raise ValueError(f"method {name!r} is already registered")
        _REGISTRY[name] = MethodInfo(
            name,
            factory,
            chapter,
            description,
            dict(defaults or {}),
            concept,
            tuple(faults),
            tuple(required),
            alias_of,
            short_path,
        )
        return factory

    return deco


def _same_definition(a: Callable[..., Any], b: Callable[..., Any]) -> bool:
    """The same factory, or the same definition loaded twice (a user's file imported as a script
    and again by path, as a campaign worker does)."""
    if a is b:
        return True
    ca_, cb = getattr(a, "__code__", None), getattr(b, "__code__", None)
    return (
        ca_ is not None
        and cb is not None
        and a.__qualname__ == b.__qualname__
        and ca_.co_filename == cb.co_filename
        and ca_.co_firstlineno == cb.co_firstlineno
    )


def _load() -> None:
    for module in METHOD_MODULES:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise


def available() -> MethodTable:
    """Every registered method, by name (``print(available())`` shows the table; each value is a
    :class:`MethodInfo`, ``available().rows()`` the same as plain data)."""
    _load()
    return MethodTable(sorted(_REGISTRY.items()))


def method_info(name: str) -> MethodInfo:
    """The entry of ``name`` (``KeyError`` with the closest names otherwise)."""
    methods = available()
    if name not in methods:
        import difflib

        close = difflib.get_close_matches(name, list(methods), n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise KeyError(f"unknown method {name!r}{hint} (print(gpsafe.control.available()) lists them)")
    return methods[name]


def several_barriers(h: Any) -> bool:
    """Whether ``h`` names several safety functions (a mapping or a list/tuple of them)."""
    return isinstance(h, (Mapping, list, tuple))


def make(name: str, *args: Any, **kwargs: Any) -> Any:
    """Build method ``name``: its registered options, overridden by ``kwargs``.

    A required option left out is a ``TypeError`` naming it (no plant's value is guessed); ``h``
    may be a mapping or list of safety functions for the methods that take several barriers (the
    same composition as :func:`~gpsafe.control.safety_filter`: the factory of such a method hands
    them to :func:`~gpsafe.control.methods.short_path.compose_barriers`); ``method=`` is the name itself and
    cannot be overridden."""
    info = method_info(name)
    if "method" in kwargs and kwargs["method"] != info.defaults.get("method", name):
        raise TypeError(
            f"make({name!r}, method={kwargs['method']!r}): the method is its name; "
            f"call make({kwargs['method']!r}, ...) for that method"
        )
    kwargs.pop("method", None)
    missing = [k for k in info.required if kwargs.get(k) is None]
    if missing:
        raise TypeError(
            f"method {name!r} requires {', '.join(f'{k}=' for k in missing)} (values only your plant defines; "
            "a thesis plant's values are in its preset, e.g. gpsafe.thesis.ch5.presets)"
        )
    h = kwargs.get("h", args[1] if len(args) > 1 else None)
    if several_barriers(h) and info.short_path is None:
        raise ValueError(
            f"method {name!r} takes one safety function h; for several use one of "
            + ", ".join(n for n, i in available().items() if i.short_path is not None)
        )
    try:
        return info.factory(*args, **{**info.defaults, **kwargs})
    except TypeError as exc:
        if "unexpected keyword argument" not in str(exc):
            raise
        bad = str(exc).rpartition("argument")[2].strip(" '\"")
        raise TypeError(
            f"make({name!r}): {bad!r} is not an option of {name} ({info.description}); "
            f"its preset options: {', '.join(k for k in info.defaults if k != 'method') or 'none'}"
            + (f"; required: {', '.join(info.required)}" if info.required else "")
        ) from exc
