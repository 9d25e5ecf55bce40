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
nitpicky = False  # references to numpy/casadi types are not resolvable offline; ours must be
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_inherit_docstrings = False  # a method shows its own docstring, not gymnasium's or sklearn's
autodoc_default_options = {"members": True, "show-inheritance": True}
napoleon_numpy_docstring = True
napoleon_google_docstring = True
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


def setup(app):
    app.connect("builder-inited", _report_undocumented)
    app.connect("autodoc-skip-member", _skip)
