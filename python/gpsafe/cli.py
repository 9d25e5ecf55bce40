"""``gpsafe`` command line: one subcommand per task, each registered by a small ``add_*`` function.

To add a subcommand (``reproduce``, ``bench``, ...) write ``def add_xyz(sub)`` that creates its parser
with ``sub.add_parser(...)`` and sets ``func=`` (a callable taking the parsed ``Namespace`` and returning
an exit code), then append it to :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["COMMANDS", "PLANTS", "build_parser", "main", "plant_model"]

#: bundled plants: name -> (factory, units by variable name)
PLANTS: dict[str, tuple[str, dict[str, str]]] = {
    "pendulum": ("pendulum", {"angle": "rad", "rate": "rad/s", "torque": "N.m"}),
    "acc_ch4": ("acc_ch4", {"v": "m/s", "d": "m", "force": "N"}),
    "acc_ch5": ("acc_ch5", {"p": "m", "v": "m/s", "z": "m", "force": "N"}),
    "acc_ch6": ("acc_ch6", {"v": "m/s", "z": "m", "force": "N"}),
    "robot_ch5": ("robot_ch5", {"x1": "m", "x2": "m", "x3": "m/s", "x4": "m/s", "u1": "N", "u2": "N"}),
    "robot_ch6": ("robot_ch6", {"x1": "m", "x2": "m", "x3": "m/s", "x4": "m/s", "u1": "N", "u2": "N"}),
}


def plant_model(name: str, which: str = "true") -> tuple[Any, Any, dict[str, str]]:
    """``(system, x0, units)`` of a bundled plant; ``which`` is ``"true"`` or ``"nominal"``."""
    from gpsafe import systems

    if name not in PLANTS:
        import difflib

        close = difflib.get_close_matches(name, list(PLANTS), n=3)
        hint = f" (did you mean {close[0]}?)" if close else ""
        raise SystemExit(f"unknown plant {name!r}; known: {', '.join(PLANTS)}{hint}")
    factory, units = PLANTS[name]
    pm = getattr(systems, factory)()
    system = pm.true if which == "true" else pm.nominal
    return system, pm.x0, dict(units)


def _add_model_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", help=f"bundled plant: {', '.join(PLANTS)}")
    p.add_argument("out", help="output file")
    grp = p.add_mutually_exclusive_group()
    grp.add_argument(
        "--true", dest="which", action="store_const", const="true", help="the true plant (default)"
    )
    grp.add_argument(
        "--nominal", dest="which", action="store_const", const="nominal", help="the nominal model"
    )
    p.set_defaults(which="true")
    p.add_argument(
        "--fault",
        choices=("none", "parameters", "inputs"),
        default="none",
        help="export actuator gain theta_<u> and bias bias_<u> (applied input theta*u + bias)",
    )


def _export_fmu(args: argparse.Namespace) -> int:
    from gpsafe.fmu import export_fmu

    system, x0, units = plant_model(args.name, args.which)
    path = export_fmu(system, args.out, x0=x0, fault=args.fault, units=units, cs_max_step=args.cs_max_step)
    print(path)
    return 0


def _export_modelica(args: argparse.Namespace) -> int:
    from gpsafe.fmu import export_modelica

    system, x0, units = plant_model(args.name, args.which)
    print(export_modelica(system, args.out, x0=x0, fault=args.fault, units=units))
    return 0


def add_export_fmu(sub: Any) -> None:
    """``gpsafe export-fmu NAME OUT.fmu [--true|--nominal] [--fault ...] [--cs-max-step H]``."""
    p = sub.add_parser("export-fmu", help="export a bundled plant as an FMI 2.0 FMU (ME + CS)")
    _add_model_options(p)
    p.add_argument(
        "--cs-max-step", type=float, default=1e-3, help="largest RK4 sub-step in Co-Simulation [s]"
    )
    p.set_defaults(func=_export_fmu)


def add_export_modelica(sub: Any) -> None:
    """``gpsafe export-modelica NAME OUT.mo [--true|--nominal] [--fault ...]``."""
    p = sub.add_parser("export-modelica", help="export a bundled plant as a self-contained Modelica model")
    _add_model_options(p)
    p.set_defaults(func=_export_modelica)


def _reproduce(args: argparse.Namespace) -> int:
    from gpsafe.experiments import RunConfig, reproduce

    config = RunConfig(
        outdir=args.out,
        quick=not args.full,
        plant=args.plant,
        seeds=args.seeds,
        progress=not args.no_progress,
    )
    path, results = reproduce(args.chapters, config)
    held = sum(c.holds is True for r in results for c in r.claims)
    total = sum(len(r.claims) for r in results)
    print(f"{path}  ({held}/{total} claims hold; run id {config.run_id})")
    return 0


def add_reproduce(sub: Any) -> None:
    """``gpsafe reproduce [ch4 ch6 ...] [--out DIR] [--full] [--plant fmu|native] [--seeds N]``."""
    p = sub.add_parser("reproduce", help="run the thesis experiments and write figures and report.md")
    p.add_argument("chapters", nargs="*", help="chapters to run (default: every available one)")
    p.add_argument("--out", default="out/reproduce", help="output folder (default: out/reproduce)")
    p.add_argument("--full", action="store_true", help="full-length runs (default: quick mode, minutes)")
    p.add_argument("--plant", choices=("fmu", "native"), default="fmu", help="true plant as FMU or CVODE")
    p.add_argument("--seeds", type=int, default=0, help="repeat each experiment over N seeds")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_reproduce)


#: subcommand registrars, in help order
COMMANDS: list[Callable[[Any], None]] = [add_export_fmu, add_export_modelica, add_reproduce]


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="gpsafe", description="probabilistically safe fault-tolerant control"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for register in COMMANDS:
        register(sub)
    return parser


#: exit code after Ctrl-C (128 + SIGINT), as a shell reports it
EXIT_INTERRUPTED = 130


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``gpsafe`` script; returns the exit code (130 after Ctrl-C)."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt as exc:
        summary = exc.summary() if callable(getattr(exc, "summary", None)) else "interrupted"
        print(f"gpsafe {args.command}: {summary}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (ValueError, RuntimeError, OSError) as exc:
        print(f"gpsafe {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
