"""Build the FMUs and Modelica models of every bundled plant into ``fmus/build/`` (git-ignored).

Usage (from the repository root)::

    PYTHONPATH=python python fmus/build_all.py            # -> fmus/build/<plant>_<true|nominal>.{fmu,mo}
    PYTHONPATH=python python fmus/build_all.py --fault parameters --out /tmp/fmus
    PYTHONPATH=python python fmus/build_all.py --fault all  # -> <plant>_<true|nominal>_<fault>.{fmu,mo}

Each file is written through the ``gpsafe export-fmu`` / ``gpsafe export-modelica`` commands, so this
script is exactly the documented CLI applied to every plant.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from gpsafe.cli import PLANTS, main
from gpsafe.fmu._common import FAULT_MODES


def build(out: Path, fault: str = "none") -> list[Path]:
    """Export every plant (true and nominal) as FMU and .mo into ``out``; returns the files.

    ``fault="all"`` writes every fault mode, named ``<plant>_<which>_<fault>``.
    """
    if fault != "all" and fault not in FAULT_MODES:
        raise ValueError(f"fault must be 'all' or one of {FAULT_MODES}, got {fault!r}")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for mode in FAULT_MODES if fault == "all" else (fault,):
        for name in PLANTS:
            for which in ("true", "nominal"):
                stem = out / (f"{name}_{which}_{mode}" if fault == "all" else f"{name}_{which}")
                for cmd, ext in (("export-fmu", ".fmu"), ("export-modelica", ".mo")):
                    target = stem.with_suffix(ext)
                    if main([cmd, name, str(target), f"--{which}", "--fault", mode]) != 0:
                        raise SystemExit(f"{cmd} {name} --{which} --fault {mode} failed")
                    written.append(target)
    return written


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "build")
    ap.add_argument("--fault", choices=(*FAULT_MODES, "all"), default="none")
    ns = ap.parse_args()
    build(ns.out, ns.fault)
