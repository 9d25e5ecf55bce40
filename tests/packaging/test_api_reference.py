"""The API reference's check of the public names (docs/conf.py, run by the Sphinx build in .ci/test):
every name of a documented package's ``__all__`` has a docstring, and the check does catch one that
has not."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

pytest.importorskip("sphinx")
CONF = Path(__file__).resolve().parents[2] / "docs" / "conf.py"


@pytest.fixture(scope="module")
def conf():
    spec = importlib.util.spec_from_file_location("gpsafe_docs_conf", CONF)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_every_public_name_is_documented(conf):
    assert conf.undocumented() == []


def test_the_check_catches_an_undocumented_name(conf, tmp_path, monkeypatch):
    (tmp_path / "h6_fake_pkg.py").write_text(
        '__all__ = ["good", "bad", "LIMIT", "BARE", "missing"]\n'
        "def good():\n"
        '    """Documented."""\n'
        "def bad():\n"
        "    pass\n"
        "#: a documented constant\n"
        "LIMIT = 3\n"
        "BARE = 4\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        problems = conf.undocumented(["h6_fake_pkg", "h6_no_such_pkg"])
    finally:
        sys.modules.pop("h6_fake_pkg", None)
    assert problems == [
        "public name h6_fake_pkg.bad has no docstring",
        "public name h6_fake_pkg.BARE has no docstring",
        "h6_fake_pkg.__all__ names 'missing', which the module does not define",
        "cannot import h6_no_such_pkg for the API reference: No module named 'h6_no_such_pkg'",
    ]


def test_every_public_package_and_guide_page_is_in_the_reference(conf):
    """A new public module (one with ``__all__``) or a new docs/*.md page is part of the reference
    (Sphinx would otherwise skip the module silently; it warns for the page, this says which)."""
    import importlib
    import pkgutil

    import gpsafe

    public = []
    for info in pkgutil.iter_modules(gpsafe.__path__):
        if not info.name.startswith("_") and getattr(
            importlib.import_module(f"gpsafe.{info.name}"), "__all__", None
        ):
            public.append(f"gpsafe.{info.name}")
    assert sorted(set(public) - set(conf.DOCUMENTED)) == []
    index = (CONF.parent / "index.md").read_text()
    pages = {p.stem for p in CONF.parent.glob("*.md")} - {"index"}
    assert sorted(p for p in pages if f"\n{p}\n" not in index) == []


def test_a_broken_cross_reference_is_reported(tmp_path):
    """The reference's settings (nitpicky, what it ignores) on a two-line page: a reference to a name
    gpsafe does not have is a warning (an error under the build's -W); numpy's types are not."""
    import io

    from sphinx.application import Sphinx

    (tmp_path / "conf.py").write_text(
        f"exec(compile(open({str(CONF)!r}).read(), 'conf.py', 'exec'))\n"
        "def setup(app):  # the page only: no API pages, so no public-name check\n    pass\n"
        "extensions = ['sphinx.ext.autodoc', 'sphinx.ext.napoleon']\n"
        "root_doc = 'index'\n"
    )
    (tmp_path / "index.rst").write_text(
        "Page\n====\n\nSee :func:`gpsafe.does_not_exist` and :class:`numpy.ndarray`.\n"
    )
    warnings = io.StringIO()
    app = Sphinx(
        str(tmp_path), str(tmp_path), str(tmp_path / "out"), str(tmp_path / "doctrees"), "html",
        status=None, warning=warnings, freshenv=True,
    )  # fmt: skip
    app.build()
    text = warnings.getvalue()
    assert "reference target not found: gpsafe.does_not_exist" in text
    assert "numpy.ndarray" not in text


def test_no_gpsafe_reference_is_whitelisted(conf):
    """A broken reference to gpsafe is fixed where it is written (the docstring's spelling, a missing
    docstring, an entry in docs/api/), never ignored: no exact-target whitelist, and the ignored
    patterns (libraries whose inventories are not fetched, the compiled core) match no gpsafe name."""
    import re

    assert list(getattr(conf, "nitpick_ignore", [])) == []
    names = [
        "gpsafe.control.safety_filter",
        "safety_filter",
        "gpsafe.campaign.families.GroupData",
        "GroupData",
        "gpsafe.sim.simulate.interrupted_path",
        "BarrierFilter.controller",
    ]
    for _, pattern in conf.nitpick_ignore_regex:
        assert [n for n in names if re.fullmatch(pattern, n)] == [], pattern
    assert re.fullmatch(conf.nitpick_ignore_regex[0][1], "argparse.ArgumentParser")  # the check can match
