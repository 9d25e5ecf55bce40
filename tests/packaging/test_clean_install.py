"""The main job is complete on a clean install: no "not run" for a missing component (issue 27 §1).

`gpsafe reproduce` records "open-choice sweeps not run: the campaign engine is unavailable" when a
chapter's probe (``importlib.import_module`` of its campaign module: ``ENGINE``, ``CHOICE_ENGINE``,
``SEED_ENGINE``, plus ``gpsafe.thesis.choices``/``reproduce``) raises ImportError. A clean install
has the runtime dependencies of pyproject.toml and nothing of the extras: the probes run here in a
subprocess where every module that only an *extra* brings in (pytest, hypothesis, cvxpy, gymnasium,
pymoca, mujoco, ... and, before this issue, dask and pyarrow) is made unimportable. The whole
reproduction is not run (minutes); the probe is the only path that writes the "not run" line.
"""

from __future__ import annotations

import importlib.metadata as md
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from packaging.requirements import Requirement

tomllib = pytest.importorskip("tomllib", reason="tomllib is in the standard library from Python 3.11")

ROOT = Path(__file__).resolve().parents[2]


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _closure(requirements: list[str]) -> set[str]:
    """Normalised names of the installed distributions these requirements pull in (markers evaluated)."""
    seen: set[str] = set()
    todo = [Requirement(r) for r in requirements]
    while todo:
        req = todo.pop()
        name = _norm(req.name)
        extras = set(req.extras)
        key = name + "[" + ",".join(sorted(extras)) + "]"
        if key in seen:
            continue
        seen.add(key)
        seen.add(name)
        try:
            reqs = md.requires(req.name) or []
        except md.PackageNotFoundError:
            continue
        for text in reqs:
            sub = Requirement(text)
            envs = [{"extra": e} for e in extras] or [{"extra": ""}]
            if sub.marker is None or any(sub.marker.evaluate(env) for env in envs):
                todo.append(sub)
    return {s for s in seen if "[" not in s}


def _extras_only_modules() -> tuple[set[str], set[str]]:
    """Top-level modules provided only by distributions an extra adds (not the runtime closure)."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    runtime = _closure(project["dependencies"])
    extras = _closure([r for reqs in project["optional-dependencies"].values() for r in reqs]) - runtime
    blocked = set()
    for module, dists in md.packages_distributions().items():
        names = {_norm(d) for d in dists}
        if names and names <= extras and module.isidentifier():
            blocked.add(module)
    return blocked, extras


_PROBE = r"""
import importlib, importlib.abc, importlib.util, json, sys

BLOCKED = set(json.loads(sys.argv[1]))

class Blocker(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {name!r} (not in a clean install)", name=name)
        return None

sys.meta_path.insert(0, Blocker())
out = {"blocked_works": False, "chapters": {}, "failed": {}}
try:
    import pytest  # noqa: F401
except ModuleNotFoundError:
    out["blocked_works"] = True
home = "gpsafe.thesis" if importlib.util.find_spec("gpsafe.thesis") else "gpsafe.thesis"
chapters = importlib.import_module(home).CHAPTERS
probes = {"gpsafe.thesis.choices", "gpsafe.thesis.seeds"}
for chapter, module in chapters.items():
    mod = importlib.import_module(module)
    names = sorted(v for k, v in vars(mod).items() if k.endswith("ENGINE") and isinstance(v, str))
    out["chapters"][chapter] = names
    probes.update(names)
for name in sorted(probes):
    try:
        importlib.import_module(name)
    except ImportError as exc:
        out["failed"][name] = str(exc)
print(json.dumps(out))
"""


def test_clean_install_runs_every_campaign_engine_probe():
    blocked, extras = _extras_only_modules()
    assert {"pytest", "hypothesis"} <= blocked  # the extras are really taken away
    assert not {"dask", "distributed", "pyarrow"} & blocked, (
        "the campaign engine must be a runtime dependency"
    )
    run = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(sorted(blocked))],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=False,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["blocked_works"], "the blocker did not hide pytest"
    assert set(out["chapters"]) == {"ch3", "ch4", "ch5", "ch6"}
    assert all(out["chapters"].values()), out["chapters"]  # every chapter probes a campaign module
    assert out["failed"] == {}, (
        f"on a clean install (without {sorted(extras)}) these campaign modules do not import, so the "
        f"report would say 'not run: the campaign engine is unavailable': {out['failed']}"
    )
