"""Build the FMUs and Modelica models of every bundled plant into ``fmus/build/`` (git-ignored).

Usage (from the repository root)::

    PYTHONPATH=python python fmus/build_all.py            # -> fmus/build/<plant>_<true|nominal>.{fmu,mo}
    PYTHONPATH=python python fmus/build_all.py --fault parameters --out /tmp/fmus

Each file is written through the ``gpsafe export-fmu`` / ``gpsafe export-modelica`` commands, so this
script is exactly the documented CLI applied to every plant.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from gpsafe.cli import PLANTS, main


def build(out: Path, fault: str = "none") -> list[Path]:
    """Export every plant (true and nominal) as FMU and .mo into ``out``; returns the files."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name in PLANTS:
        for which in ("true", "nominal"):
            stem = out / f"{name}_{which}"
            for cmd, ext in (("export-fmu", ".fmu"), ("export-modelica", ".mo")):
                target = stem.with_suffix(ext)
                if main([cmd, name, str(target), f"--{which}", "--fault", fault]) != 0:
                    raise SystemExit(f"{cmd} {name} --{which} failed")
                written.append(target)
    return written


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "build")
    ap.add_argument("--fault", choices=("none", "parameters", "inputs"), default="none")
    ns = ap.parse_args()
    build(ns.out, ns.fault)
