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

__all__ = ["COMMANDS", "PLANTS", "build_parser", "main", "plant_model", "user_model"]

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


def user_model(spec: str, which: str | None = None) -> tuple[Any, Any, dict[str, str]]:
    """``(system, x0, units)`` of ``--model package.module:factory`` (or ``path/to/file.py:factory``):
    ``factory()`` returns a :class:`~gpsafe.systems.ControlAffineSystem` or a
    :class:`~gpsafe.systems.PlantModels` (``which`` picks its true or nominal model)."""
    from gpsafe._factory import FactoryError, call_factory
    from gpsafe.systems import ControlAffineSystem, PlantModels

    try:
        made = call_factory(spec, "--model")
    except FactoryError as exc:
        raise SystemExit(str(exc)) from exc
    if isinstance(made, PlantModels):
        system = made.true if which in (None, "true") else made.nominal
        return system, made.x0, {}
    if isinstance(made, ControlAffineSystem):
        if which == "nominal":
            raise SystemExit(f"--model: {spec} returns one model (a ControlAffineSystem): drop --nominal")
        return made, None, {}
    raise SystemExit(
        f"--model: {spec}() must return a ControlAffineSystem or a PlantModels, got {type(made).__name__}"
    )


def _model_and_out(args: argparse.Namespace) -> tuple[Any, Any, dict[str, str], str]:
    """The model to export and the output file, from ``NAME OUT`` or ``--model SPEC OUT``."""
    if args.model is not None:
        if args.out is not None:
            raise SystemExit(f"with --model give only the output file, got {args.name!r} and {args.out!r}")
        return (*user_model(args.model, args.which), args.name)
    if args.out is None:
        raise SystemExit("give a bundled plant and the output file (or --model package.module:factory OUT)")
    return (*plant_model(args.name, args.which or "true"), args.out)


def _add_model_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", help=f"bundled plant: {', '.join(PLANTS)} (with --model: the output file)")
    p.add_argument("out", nargs="?", help="output file")
    p.add_argument(
        "--model",
        metavar="MODULE:FACTORY",
        help="your own model: factory() returns a ControlAffineSystem or PlantModels "
        "(package.module:factory, importable from here, or path/to/file.py:factory)",
    )
    grp = p.add_mutually_exclusive_group()
    grp.add_argument(
        "--true", dest="which", action="store_const", const="true", help="the true plant (default)"
    )
    grp.add_argument(
        "--nominal", dest="which", action="store_const", const="nominal", help="the nominal model"
    )
    p.set_defaults(which=None)
    p.add_argument(
        "--fault",
        choices=("none", "parameters", "inputs"),
        default="none",
        help="export actuator gain theta_<u> and bias bias_<u> (applied input theta*u + bias)",
    )


def _export_controller(args: argparse.Namespace) -> int:
    """``--controller MODULE:FACTORY OUT.fmu``: the controller FMU of gpsafe.deploy."""
    from gpsafe._factory import FactoryError, call_factory
    from gpsafe.deploy import export_controller_fmu

    if args.out is not None or args.model is not None:
        raise SystemExit("with --controller give only the output file (and no --model)")
    try:
        made = call_factory(args.controller, "--controller")
    except FactoryError as exc:
        raise SystemExit(str(exc)) from exc
    try:
        path = export_controller_fmu(made, args.name, reference=args.reference)
    except (TypeError, ValueError) as exc:
        raise SystemExit(f"--controller {args.controller}: {exc}") from exc
    print(path)
    return 0


def _export_fmu(args: argparse.Namespace) -> int:
    from gpsafe.fmu import export_fmu

    if args.controller is not None:
        return _export_controller(args)
    system, x0, units, out = _model_and_out(args)
    path = export_fmu(system, out, x0=x0, fault=args.fault, units=units, cs_max_step=args.cs_max_step)
    print(path)
    return 0


def _export_modelica(args: argparse.Namespace) -> int:
    from gpsafe.fmu import export_modelica

    system, x0, units, out = _model_and_out(args)
    print(export_modelica(system, out, x0=x0, fault=args.fault, units=units))
    return 0


def add_export_fmu(sub: Any) -> None:
    """``gpsafe export-fmu NAME OUT.fmu | --model MODULE:FACTORY OUT.fmu [--true|--nominal] [--fault ...]
    [--cs-max-step H]``."""
    p = sub.add_parser("export-fmu", help="export a bundled plant or your model as an FMI 2.0 FMU (ME + CS)")
    _add_model_options(p)
    p.add_argument(
        "--cs-max-step", type=float, default=1e-3, help="largest RK4 sub-step in Co-Simulation [s]"
    )
    p.add_argument(
        "--controller",
        metavar="MODULE:FACTORY",
        help="export a controller instead (a Co-Simulation FMU, docs/deploy.md): factory() returns "
        "gpsafe.safety_filter(...) or a SafeController; NAME is then the output file",
    )
    p.add_argument(
        "--reference",
        choices=("auto", "input", "internal"),
        default="auto",
        help="with --controller: u_ref as an FMU input, or the controller's own reference compiled in",
    )
    p.set_defaults(func=_export_fmu)


def add_export_modelica(sub: Any) -> None:
    """``gpsafe export-modelica NAME OUT.mo | --model MODULE:FACTORY OUT.mo [--true|--nominal] [--fault ...]``."""
    p = sub.add_parser(
        "export-modelica", help="export a bundled plant or your model as a self-contained Modelica model"
    )
    _add_model_options(p)
    p.set_defaults(func=_export_modelica)


def _reproduce(args: argparse.Namespace) -> int:
    from pathlib import Path

    from gpsafe.thesis import RunConfig, reproduce

    modes = [True] if not args.full else ([False] if args.full_only else [True, False])
    for quick in modes:  # --full: the quick pass first (into OUT/quick), so the full report shows both
        config = RunConfig(
            outdir=Path(args.out) / "quick" if quick and args.full else args.out,
            quick=quick,
            plant=args.plant,
            seeds=args.seeds,
            progress=not args.no_progress,
            sweeps=not args.no_sweeps,
        )
        path, results = reproduce(args.chapters, config)
        held = sum(c.holds is True and not c.touches for r in results for c in r.claims)
        total = sum(len(r.claims) for r in results)
        mode = "quick" if quick else "full"
        print(f"{path}  ({mode}: {held}/{total} claims hold strictly; run id {config.run_id})")
    return 0


def add_reproduce(sub: Any) -> None:
    """``gpsafe reproduce [ch4 ch6 ...] [--out DIR] [--full [--full-only]] [--plant fmu|native] [--seeds N]
    [--no-sweeps]``."""
    p = sub.add_parser("reproduce", help="run the thesis experiments and write figures and report.md")
    p.add_argument("chapters", nargs="*", help="chapters to run (default: every available one)")
    p.add_argument("--out", default="out/reproduce", help="output folder (default: out/reproduce)")
    p.add_argument(
        "--full",
        action="store_true",
        help="full-length runs, after a quick pass into OUT/quick (default: quick mode only, minutes)",
    )
    p.add_argument("--full-only", action="store_true", help="with --full: skip the quick pass")
    p.add_argument("--no-sweeps", action="store_true", help="skip the open-choice sweeps of the claims")
    p.add_argument("--plant", choices=("fmu", "native"), default="fmu", help="true plant as FMU or CVODE")
    p.add_argument("--seeds", type=int, default=0, help="repeat each experiment over N seeds")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_reproduce)


def _option_value(text: str) -> Any:
    import json

    try:
        return json.loads(text)
    except ValueError:
        return text


def _key_values(items: Sequence[str], what: str, many: bool) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"{what} needs KEY=VALUE, got {item!r}")
        if many:  # a JSON list of values, or comma-separated values
            parsed = _option_value(value)
            out[key] = parsed if isinstance(parsed, list) else [_option_value(v) for v in value.split(",")]
        else:
            out[key] = _option_value(value)
    return out


def _positive_int(text: str) -> int:
    """An argparse type: an integer >= 1."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"needs an integer >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"needs an integer >= 1, got {n}")
    return n


def _list_families() -> int:
    """``gpsafe campaign --list``: every scenario family with its scenarios, methods and options."""
    from gpsafe.campaign import registered_families

    for name, fam in registered_families().items():
        scen = ", ".join(f"{sc}{' (faulted)' if f else ''}" for sc, (_, f) in fam.scenarios.items())
        print(
            f"{name}: scenarios {scen}"
            + (" (and user plants 'package.module:factory[+fault]')" if name == "ch6" else "")
        )
        print("  methods: " + ", ".join(f"{m} ({lab})" if lab != m else m for m, lab in fam.labels.items()))
        print("  options:")
        for k, o in fam.all_options().items():
            print(f"    {k} = {o.default!r}: {o.help}")
        print()
    return 0


def _campaign(args: argparse.Namespace) -> int:
    import gpsafe.thesis.families  # noqa: F401  (registers the thesis's scenario families)
    from gpsafe.campaign import Campaign, run_campaign, write_report

    if args.list:
        return _list_families()
    if not args.out:
        raise ValueError("give the output folder OUT (or --list to see the scenarios)")
    methods: Any = None
    if args.methods:
        methods = list(args.methods)
    seeds: Any = (
        args.seeds if args.seed_start == 0 else list(range(args.seed_start, args.seed_start + args.seeds))
    )
    try:
        campaign = Campaign(
            name=args.name,
            scenarios=args.scenarios,
            methods=methods,
            seeds=seeds,
            options=_key_values(args.set, "--set", False),
            grid=_key_values(args.grid, "--grid", True),
            rho=args.rho,
        )
    except TypeError as exc:  # a user plant's factory of the wrong type: one line, no traceback
        raise ValueError(str(exc)) from exc
    if args.report_only:
        print(write_report(args.out, campaign))
        return _campaign_errors(args.out, campaign)
    say = None if args.no_progress else (lambda s: print(s, flush=True))
    run = run_campaign(
        campaign,
        args.out,
        scheduler=args.scheduler,
        n_workers=args.workers,
        sequential=args.sequential,
        trajectory_fraction=args.trajectories,
        progress=say,
    )
    for name, reason in run.corrupt:
        print(f"row file {name} failed its checks ({reason}): moved to rows/corrupt/, its tasks re-run")
    print(
        f"{run.out / 'report.md'}  ({run.ran} tasks run, {run.skipped} already done, {run.errors} errors, "
        f"{run.seconds:.1f} s; run id {run.run_id})"
    )
    return _campaign_errors(args.out, campaign)


def _campaign_errors(out: str, campaign: Any) -> int:
    """1 (with each kind of failure on stderr) if a task of ``campaign`` failed, else 0: a campaign
    whose tasks fail is not a result."""
    from gpsafe.campaign.report import campaign_table, error_kinds

    kinds = error_kinds(campaign_table(out, campaign))
    for kind, count, first, _cells in kinds:
        print(
            f"gpsafe campaign: {count} task(s) failed with {kind}; first: {' '.join(first.split())[:300]}",
            file=sys.stderr,
        )
    return 1 if kinds else 0


def add_campaign(sub: Any) -> None:
    """``gpsafe campaign OUT [--scenarios ...] [--methods ...] [--seeds N] [--rho R] [--set K=V]
    [--grid K=V1,V2] [--workers N | --scheduler ADDRESS] [--sequential] [--trajectories F]``."""
    p = sub.add_parser(
        "campaign",
        help="Monte-Carlo safety certificates: a grid of C++ episodes on Dask, streamed to Parquet",
        description="Run (or resume) a campaign into OUT: rows/*.parquet, report.md, figures. "
        "Rerunning the same command skips the finished tasks.",
    )
    p.add_argument("out", nargs="?", help="output folder (rows/, report.md, figures)")
    p.add_argument(
        "--list",
        action="store_true",
        help="list the scenario families: scenarios, methods, options, defaults",
    )
    p.add_argument("--name", default="campaign", help="campaign name (one per folder)")
    p.add_argument(
        "--scenarios",
        nargs="+",
        default=["acc", "acc-fault"],
        help="acc, acc-fault, robot, robot-fault, or a user plant 'package.module:factory' "
        "(+fault for its faulted variant; factory() returns a gpsafe.thesis.ch6.runs.PlantSetup), "
        "or chN-... scenarios of another chapter (see --list) (default: acc acc-fault)",
    )
    p.add_argument(
        "--methods", nargs="+", help="registry names (default: the family's methods of each scenario)"
    )
    p.add_argument("--seeds", type=int, default=100, help="number of seeds (default 100)")
    p.add_argument("--seed-start", type=int, default=0, help="first seed (default 0)")
    p.add_argument(
        "--rho",
        type=float,
        default=None,
        help="target violation probability (default: the one each method's psi implies, Lemma 2.1.1, "
        "where defined, else 0.05)",
    )
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="fixed option (dt, t_final, ...)"
    )
    p.add_argument(
        "--grid", action="append", default=[], metavar="KEY=V1,V2", help="option swept over values"
    )
    p.add_argument(
        "--workers", type=_positive_int, help="LocalCluster worker processes, >= 1 (default: the cores)"
    )
    p.add_argument("--scheduler", help="address of an existing Dask scheduler (tcp://host:8786)")
    p.add_argument("--sequential", action="store_true", help="stop a cell once its interval decides")
    p.add_argument("--trajectories", type=float, default=0.0, help="fraction of trajectories to save")
    p.add_argument("--report-only", action="store_true", help="only rewrite report.md from the table")
    p.add_argument("--no-progress", action="store_true", help="no line per finished group")
    p.set_defaults(func=_campaign)


def _search_args(p: Any) -> None:
    p.add_argument(
        "scenario", help="scenario factory 'package.module:factory' or 'file.py:factory' (with space=)"
    )
    p.add_argument(
        "controller", help="controller factory 'module:factory' or 'file.py:factory' (factory(scenario))"
    )
    p.add_argument("out", help="output folder (rows/*.parquet, resumable; the result as JSON)")
    p.add_argument("--seed", type=int, default=0, help="seed of the search and its episodes (default 0)")
    p.add_argument("--workers", type=_positive_int, help="LocalCluster worker processes (default: the cores)")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler (tcp://host:8786)")


def _write_json(path: Any, obj: Any) -> None:
    import json
    from pathlib import Path

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(obj, indent=2, allow_nan=False, default=str))


def _falsify(args: argparse.Namespace) -> int:
    from gpsafe.campaign.falsify import falsify, random_search

    kw = dict(seed=args.seed, n_workers=args.workers, scheduler=args.scheduler)
    s = falsify(
        args.scenario, args.controller, args.out, budget=args.budget, stop_on_violation=args.first, **kw
    )
    res: dict[str, Any] = {"cma-es": s.summary()}
    print(f"CMA-ES: {s.episodes} episodes, {s.violations} violations (first at {s.first_violation}), "
          f"lowest worst {s.best.worst:.6g} at {s.best.values}, seed {s.best.seed}")  # fmt: skip
    if args.random:
        r = random_search(args.scenario, args.controller, args.out, budget=s.episodes, **kw)
        res["random"] = r.summary()
        print(f"random: {r.episodes} episodes, {r.violations} violations (first at {r.first_violation}), "
              f"lowest worst {r.best.worst:.6g}")  # fmt: skip
    s.best.figure(f"{args.out}/counterexample.png")
    _write_json(f"{args.out}/falsify.json", res)
    print(f"{args.out}/falsify.json, {args.out}/counterexample.png")
    return 0


def add_falsify(sub: Any) -> None:
    """``gpsafe falsify SCENARIO CONTROLLER OUT [--budget N] [--first] [--random]``."""
    p = sub.add_parser("falsify", help="worst-case search (CMA-ES) of a controller over a scenario's space")
    _search_args(p)
    p.add_argument("--budget", type=_positive_int, default=200, help="episodes at most (default 200)")
    p.add_argument("--first", action="store_true", help="stop at the generation of the first violation")
    p.add_argument("--random", action="store_true", help="also random sampling at the same budget")
    p.set_defaults(func=_falsify)


def _rare(args: argparse.Namespace) -> int:
    from gpsafe.campaign.rare import plain_monte_carlo, rare_event

    kw = dict(seed=args.seed, n_workers=args.workers, scheduler=args.scheduler)
    est = rare_event(
        args.scenario, args.controller, args.out, n_level=args.n_level, n_final=args.n_final, **kw
    )
    res: dict[str, Any] = {"rare": est.summary()}
    print(f"{est.label}: p = {est.p:.4g}, 95 % interval [{est.interval[0]:.4g}, {est.interval[1]:.4g}], "
          f"relative error {est.rel_error:.3g}, {est.episodes} episodes, {est.hits} violations in the final "
          f"sample{'' if est.reliable else ' (UNRELIABLE: too few violations or level not reached)'}")  # fmt: skip
    if args.mc:
        mc = plain_monte_carlo(args.scenario, args.controller, args.out, episodes=args.mc, **kw)
        res["plain_mc"] = mc.summary()
        print(f"plain Monte Carlo (the certificate): {mc.violations}/{mc.episodes}, Clopper-Pearson 95 % "
              f"[{mc.interval[0]:.4g}, {mc.interval[1]:.4g}]")  # fmt: skip
    _write_json(f"{args.out}/rare.json", res)
    print(f"{args.out}/rare.json")
    return 0


def add_rare(sub: Any) -> None:
    """``gpsafe rare SCENARIO CONTROLLER OUT [--n-level N] [--n-final N] [--mc N]``."""
    p = sub.add_parser("rare", help="rare-event estimate of a violation probability (cross-entropy IS)")
    _search_args(p)
    p.add_argument("--n-level", type=_positive_int, default=500, help="episodes per CE level (default 500)")
    p.add_argument(
        "--n-final", type=_positive_int, default=2000, help="episodes of the estimate (default 2000)"
    )
    p.add_argument("--mc", type=_positive_int, default=None, help="also plain Monte Carlo with N episodes")
    p.set_defaults(func=_rare)


#: subcommand registrars, in help order
COMMANDS: list[Callable[[Any], None]] = [
    add_export_fmu,
    add_export_modelica,
    add_reproduce,
    add_campaign,
    add_falsify,
    add_rare,
]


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
