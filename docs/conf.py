"""Sphinx configuration of the gpsafe documentation: the docs/*.md pages (the guide, through
myst-parser) and an API reference generated from the docstrings (autodoc + napoleon).

Built by ``.ci/test`` with ``-W --keep-going``: a broken cross-reference, a docstring Sphinx cannot
parse, or a public name (one in a documented package's ``__all__``) without a docstring fails the
build.  ``sphinx-build -W --keep-going -j 1 -b html docs docs/_build/html`` builds it by hand.
"""

from __future__ import annotations

import importlib
import inspect

project = "gpsafe"
author = "gpsafe developers"
extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]
html_theme = "alabaster"
# every cross-reference must resolve (a broken one fails the -W build) — except into the standard library
# and the libraries gpsafe builds on, whose inventories are not fetched (the build runs offline)
nitpicky = True
nitpick_ignore_regex = [
    (
        r"py:.*",
        r"(numpy|np|casadi|ca|collections|pathlib|os|typing|enum|sklearn|scipy|gymnasium|gym|pandas"
        r"|dask|distributed|pyarrow|mujoco|fmpy|matplotlib|concurrent|threading|io|types|dataclasses|abc|argparse)"
        r"(\..*)?",
    ),
    (r"py:.*", r"gpsafe\._core\..*"),  # the compiled core (pybind11): documented through its Python wrappers
    (r"py:.*", r"(Path|Any|Callable|Sequence|Mapping|Iterable|Iterator|ndarray|SX|MX|DM|Function)"),
]
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_inherit_docstrings = False  # a method shows its own docstring, not gymnasium's or sklearn's
autodoc_default_options = {"members": True, "show-inheritance": True}
napoleon_numpy_docstring = True
# a parameter's or return's type is prose here ("(n,) array", "float or None"): not cross-references
napoleon_use_param = False
napoleon_use_rtype = False
napoleon_google_docstring = False  # numpy style only: a #: comment's colon is no type
myst_heading_anchors = 3

#: every package whose ``__all__`` is documented in api/ (the public API); checked below
DOCUMENTED = [
    "gpsafe.systems",
    "gpsafe.barriers",
    "gpsafe.learning",
    "gpsafe.control",
    "gpsafe.faults",
    "gpsafe.sim",
    "gpsafe.scenario",
    "gpsafe.envs",
    "gpsafe.fmu",
    "gpsafe.deploy",
    "gpsafe.campaign",
    "gpsafe.files",
    "gpsafe.status",
    "gpsafe.protocols",
    "gpsafe.provenance",
    "gpsafe.cli",
    "gpsafe.thesis",
]


def undocumented(packages: list[str] = DOCUMENTED) -> list[str]:
    """Every problem of the public API's documentation: a name of a package's ``__all__`` without a
    docstring of its own (autodoc would skip it silently), a name ``__all__`` lists but the package
    does not define, a package that does not import."""
    problems = []
    for mod_name in packages:
        try:
            mod = importlib.import_module(mod_name)
        except ImportError as exc:
            problems.append(f"cannot import {mod_name} for the API reference: {exc}")
            continue
        for name in getattr(mod, "__all__", None) or []:
            if not hasattr(mod, name):
                problems.append(f"{mod_name}.__all__ names {name!r}, which the module does not define")
                continue
            obj = getattr(mod, name)
            if inspect.ismodule(obj) or inspect.isclass(obj) or inspect.isroutine(obj):
                doc = obj.__doc__
            else:  # a constant: documented by a #: comment (or a string after it) in its module
                doc = _constant_doc(mod, name)
            if not (doc and doc.strip()):
                problems.append(f"public name {mod_name}.{name} has no docstring")
    return problems


def _report_undocumented(app):
    from sphinx.util import logging

    log = logging.getLogger("gpsafe.api")
    for problem in undocumented():
        log.warning("%s", problem)  # an error under -W


def _constant_doc(mod, name):
    """The ``#:`` comment (or string after it) of a constant, in the package or where it comes from."""
    from sphinx.pycode import ModuleAnalyzer

    for home in (mod.__name__, *_defining_modules(mod, name)):
        try:
            attrs = ModuleAnalyzer.for_module(home).find_attr_docs()
        except Exception:
            continue
        if ("", name) in attrs:
            return "\n".join(attrs[("", name)])
    return None


def _defining_modules(mod, name):
    """Modules the package imports ``name`` from (read from its source)."""
    import ast

    try:
        tree = ast.parse(inspect.getsource(mod))
    except (OSError, TypeError):
        return []
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and any(a.name == name for a in node.names):
            out.append(node.module)
    return out


def _skip(app, what, name, obj, skip, options):
    """Leave out what scikit-learn generates on every estimator (``set_fit_request`` ...): its
    docstrings point into scikit-learn's own documentation."""
    if name.startswith("set_") and name.endswith("_request"):
        return True
    return None


def _inline_attribute(app, what, name, obj, options, lines):
    """Napoleon reads a constant's, attribute's or property's first line ``a: b`` as
    ``type: description``; here the text before the colon is prose ("the program was infeasible:
    ...", "bundled plants: name -> ..."): keep it so."""
    if (
        what in ("data", "attribute", "property")
        and lines
        and ": " in lines[0]
        and "`" not in lines[0].split(": ")[0]
    ):
        lines[0] = lines[0].replace(": ", " — ", 1)


def _public_bases(app, name, obj, options, bases):
    """``Bases:`` names documented classes: a private base (``_LawBlock``), which has no entry to
    link to, is replaced by its own bases, up to the first public ones."""

    def public(cls):
        if not cls.__name__.startswith("_"):
            return [cls]
        return [p for b in cls.__bases__ for p in public(b)]

    out = []
    for b in bases:
        for p in public(b) if isinstance(b, type) else [b]:
            if p not in out:
                out.append(p)
    bases[:] = out


def setup(app):
    app.connect("builder-inited", _report_undocumented)
    app.connect("autodoc-process-bases", _public_bases)
    app.connect("autodoc-skip-member", _skip)
    app.connect("autodoc-process-docstring", _inline_attribute, priority=400)  # before napoleon
