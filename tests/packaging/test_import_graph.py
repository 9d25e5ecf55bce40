"""The import graph of gpsafe has no circles, and the layers depend one way only.

Every module under ``python/gpsafe`` is parsed (AST; nothing is imported).  An edge ``A -> B`` means
that ``A`` imports the gpsafe module ``B``:

* ``import gpsafe.b`` and ``from gpsafe.b import name`` (relative imports resolved);
* ``from gpsafe.a import b`` where ``b`` is a submodule: the edge goes to ``gpsafe.a.b``;
* ``from gpsafe.a import name`` where ``name`` is not a submodule: the edge goes to the package
  ``gpsafe.a``, whose ``__init__`` imports (its re-exports) are the package node's own edges;
* imports inside functions and methods count as well: a deferred import is still a dependency,
  and moving one side of a circle into a function body does not remove the circle.

* a module named by a string is an edge too (``importlib.import_module("gpsafe.x")``,
  ``__import__``, a lazy-import table, ``"gpsafe.x:factory"``): any string constant that is a
  gpsafe module path, docstrings excepted. These *string edges* count for the layering, not for
  circles (a lazy loader is how a registry avoids one).

Imports under ``if TYPE_CHECKING:`` are never executed: they are left out of the circle check (an
annotation may name a class of a module above) but kept in the layering check (a layer must not
even name the layers above it).  Importing ``gpsafe.a.b`` also runs ``gpsafe/a/__init__.py``; that
implicit edge to the parent package is not drawn (else every submodule would be in a circle with
its own package).  Modules loaded by a name computed at run time (``importlib.import_module(variable)``)
are not seen.

Layers, bottom up (:data:`LAYERS`; a package imports only packages of lower floors, never one on
its own floor): the ground floor (status, protocols, provenance, files, the C core and compiler
glue), ``systems``, then ``barriers | learning | faults | fmu``, then ``scenario``, then ``control | sim``, then
``campaign | envs | deploy``, then ``thesis`` (the thesis as a client), then ``cli``. The root
``gpsafe/__init__`` (a lazy re-export table of the short path) is exempt from the floors but not
from the thesis rule: nothing outside ``gpsafe.thesis`` and ``gpsafe.cli`` names the thesis.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2] / "python"

#: the floors, bottom up: a package may import (directly, deferred, for annotations or by a
#: string) only packages of lower floors
LAYERS: tuple[tuple[str, ...], ...] = (
    (
        "gpsafe._core",
        "gpsafe._cc",
        "gpsafe._factory",
        "gpsafe.status",
        "gpsafe.protocols",
        "gpsafe.provenance",
        "gpsafe.files",
    ),
    ("gpsafe.systems",),
    ("gpsafe.barriers", "gpsafe.learning", "gpsafe.faults", "gpsafe.fmu"),
    ("gpsafe.scenario",),
    ("gpsafe.control", "gpsafe.sim"),
    ("gpsafe.campaign", "gpsafe.envs", "gpsafe.deploy"),
    ("gpsafe.thesis",),
    ("gpsafe.cli",),
)
#: only these may name the thesis (by import or by string)
THESIS_CLIENTS = ("gpsafe.thesis", "gpsafe.cli")


def floor_of(module: str) -> int | None:
    """The floor of a module (``None``: the root package ``gpsafe`` itself, exempt)."""
    for i, floor in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in floor):
            return i
    return None


def package_of(module: str) -> str:
    return ".".join(module.split(".")[:2])


#: known violations waiting for a fix (each entry must still occur: see test_pending_entries_still_occur)
PENDING_IN_REWRITE: set[str] = set()


@dataclass(frozen=True)
class Edge:
    source: str
    target: str
    where: str  # file:line, relative to the source root
    typing_only: bool
    by_string: bool = False


_MODULE_STRING = re.compile(r"^(gpsafe(?:\.[A-Za-z_]\w*)*)(?::[A-Za-z_]\w*)?$")


def _docstrings(tree: ast.Module) -> set[int]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                out.add(id(body[0].value))
    return out


def _module_strings(tree: ast.Module) -> Iterable[tuple[str, int]]:
    """Every string constant naming a gpsafe module (``"gpsafe.a.b"``, ``"gpsafe.a:f"``), docstrings excepted."""
    skip = _docstrings(tree)
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skip:
            m = _MODULE_STRING.match(node.value.strip())
            if m and "." in m.group(1):
                yield m.group(1), node.lineno


def modules(root: Path, package: str) -> dict[str, tuple[Path, bool]]:
    """Dotted name -> (file, is a package ``__init__``) for every ``.py`` file of ``package``."""
    out: dict[str, tuple[Path, bool]] = {}
    for path in sorted((root / package.replace(".", "/")).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        out[".".join(parts)] = (path, is_pkg)
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.Module) -> Iterable[tuple[ast.Import | ast.ImportFrom, bool]]:
    """Every import statement anywhere in the module, flagged when under ``if TYPE_CHECKING``."""

    def walk(node: ast.AST, typing_only: bool) -> Iterable[tuple[ast.Import | ast.ImportFrom, bool]]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                yield child, typing_only
            elif isinstance(child, ast.If) and _is_type_checking(child.test):
                for stmt in child.body:
                    yield from walk(ast.Module(body=[stmt], type_ignores=[]), True)
                for stmt in child.orelse:
                    yield from walk(ast.Module(body=[stmt], type_ignores=[]), typing_only)
            else:
                yield from walk(child, typing_only)

    return walk(tree, False)


def edges(root: Path, package: str) -> list[Edge]:
    """The import edges between the modules of ``package`` (see the module docstring)."""
    mods = modules(root, package)

    def known(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    out: list[Edge] = []
    for name, (path, is_pkg) in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node, typing_only in _imports(tree):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                if node.level:
                    base_parts = name.split(".") if is_pkg else name.split(".")[:-1]
                    base_parts = base_parts[: len(base_parts) - (node.level - 1)]
                    base = ".".join(base_parts + ([node.module] if node.module else []))
                else:
                    base = node.module or ""
                for alias in node.names:
                    sub = f"{base}.{alias.name}"
                    targets.append(sub if sub in mods else base)
            for target in targets:
                if target != package and not target.startswith(package + "."):
                    continue
                resolved = known(target)
                if resolved is not None and resolved != name:
                    where = f"{path.relative_to(root).as_posix()}:{node.lineno}"
                    out.append(Edge(name, resolved, where, typing_only))
        for target, line in _module_strings(tree):
            if not target.startswith(package + "."):
                continue
            resolved = known(target)
            # a module that is not a .py file (the C core gpsafe._core) keeps its own name
            resolved = target if resolved == package else resolved
            if resolved is not None and resolved != name:
                where = f"{path.relative_to(root).as_posix()}:{line}"
                out.append(Edge(name, resolved, where, False, by_string=True))
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every elementary circle, each once, starting at its smallest module name."""
    found: list[list[str]] = []
    nodes = sorted(graph)
    for start in nodes:
        stack = [(start, [start])]
        while stack:
            node, path = stack.pop()
            for nxt in sorted(graph.get(node, ()), reverse=True):
                if nxt == start:
                    found.append([*path, start])
                elif nxt > start and nxt not in path:
                    stack.append((nxt, [*path, nxt]))
    return sorted(found)


def problems(root: Path = ROOT, package: str = "gpsafe") -> dict[str, str]:
    """Every circle and layering violation, as ``entry -> where`` (the entry is what
    :data:`PENDING_IN_REWRITE` lists)."""
    all_edges = edges(root, package)
    graph: dict[str, set[str]] = {}
    for e in all_edges:
        if not e.typing_only and not e.by_string:
            graph.setdefault(e.source, set()).add(e.target)
    out: dict[str, str] = {}
    for circle in cycles(graph):
        out["cycle: " + " -> ".join(circle)] = "circle"
    for e in all_edges:
        src, dst = floor_of(e.source), floor_of(e.target)
        thesis = floor_of("gpsafe.thesis")
        names_thesis = dst == thesis and not any(
            e.source == c or e.source.startswith(c + ".") for c in THESIS_CLIENTS
        )
        if src is None and not names_thesis:
            continue  # the root package's lazy table
        if dst is None:
            continue  # ``from gpsafe import __version__``: the root package
        same_package = package_of(e.source) == package_of(e.target)
        if names_thesis or (not same_package and (src is None or dst >= src)):
            key = f"layer: {e.source} -> {e.target}"
            out[key] = f"{out[key]}, {e.where}" if key in out else e.where
    return out


def _report(entries: Iterable[str], found: dict[str, str]) -> str:
    return "\n".join(f"  {k}   ({found.get(k, 'circle')})" for k in sorted(entries))


def test_no_import_circles():
    found = problems()
    circles = {k for k in found if k.startswith("cycle: ")} - PENDING_IN_REWRITE
    assert not circles, "import circles between gpsafe modules:\n" + _report(circles, found)


def test_layers_depend_one_way():
    found = problems()
    bad = {k for k in found if k.startswith("layer: ")} - PENDING_IN_REWRITE
    assert not bad, "imports against the layering (module -> module, file:line):\n" + _report(bad, found)


def test_pending_entries_still_occur():
    gone = PENDING_IN_REWRITE - set(problems())
    assert not gone, (
        "these PENDING_IN_REWRITE entries no longer occur; remove them from the set:\n"
        + "\n".join(f"  {k}" for k in sorted(gone))
    )


def test_the_analysis_sees_every_kind_of_import(tmp_path):
    """Self-test on a made-up package: submodule imports, relative imports, package re-exports and
    deferred imports are edges; ``TYPE_CHECKING`` imports close no circle but break a layer."""
    files = {
        "gpsafe/__init__.py": "",
        "gpsafe/systems/__init__.py": "from gpsafe.systems.model import Model\n",
        "gpsafe/systems/model.py": (
            "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from gpsafe.control.law import Law\n"
        ),
        "gpsafe/control/__init__.py": "from .law import Law\n",
        "gpsafe/control/law.py": "from gpsafe.systems import Model\nfrom . import table\n",
        "gpsafe/control/table.py": "def f():\n    from gpsafe.control import law\n",
        "gpsafe/barriers/__init__.py": "",
        "gpsafe/barriers/a.py": "import gpsafe.barriers.b\n",
        "gpsafe/barriers/b.py": "from gpsafe.barriers import a\n",
        "gpsafe/thesis/__init__.py": "",
        "gpsafe/thesis/ch1.py": "from gpsafe.control import Law\n",
        "gpsafe/sim/__init__.py": "",
        "gpsafe/sim/loop.py": (
            '"""Docstrings may name gpsafe.thesis.ch1."""\nimport importlib\n'
            'def f():\n    return importlib.import_module("gpsafe.thesis.ch1")\n'
        ),
        "gpsafe/learning/__init__.py": "",
        "gpsafe/learning/gp.py": "LAZY = {'x': 'gpsafe.barriers.a'}\n",
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    found = problems(tmp_path, "gpsafe")
    assert set(found) == {
        "cycle: gpsafe.barriers.a -> gpsafe.barriers.b -> gpsafe.barriers.a",
        "cycle: gpsafe.control.law -> gpsafe.control.table -> gpsafe.control.law",
        "layer: gpsafe.systems.model -> gpsafe.control.law",
        "layer: gpsafe.sim.loop -> gpsafe.thesis.ch1",  # by string, inside a function
        "layer: gpsafe.learning.gp -> gpsafe.barriers.a",  # a string naming a module of the same floor
    }
    assert found["layer: gpsafe.systems.model -> gpsafe.control.law"] == "gpsafe/systems/model.py:3"
