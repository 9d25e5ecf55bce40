"""Pieces every chapter's experiments share: the true plant (bundled FMU or native CVODE), dataset
thinning, the runs of one scenario and the helpers the claims are written with."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gpsafe.learning.datasets import ResidualDataset
from gpsafe.systems import ControlAffineSystem
from gpsafe.thesis.report import RunConfig


def true_plant(system: ControlAffineSystem, config: RunConfig, units: dict[str, str] | None = None) -> Any:
    """The true plant as a ``Plant``: by default the model exported as an FMI 2.0 FMU (under
    ``config.outdir / "fmus"``) and driven through fmpy in Model Exchange; with
    ``config.plant == "native"`` the CVODE ``NativePlant``. Both come from the same symbolic model.
    """
    if config.plant == "native":
        from gpsafe.sim.native import NativePlant

        return NativePlant(system)
    from gpsafe.fmu import FMUPlant, export_fmu

    path = Path(config.outdir) / "fmus" / f"{system.name}.fmu"
    if not path.exists():
        export_fmu(system, path, units=units)
    return FMUPlant(path, inputs=list(system.input_names), states=list(system.state_names), mode="ME")


def thin(ds: ResidualDataset, max_points: int) -> ResidualDataset:
    """At most ``max_points`` samples of ``ds``, uniformly spread over the collected interval."""
    if len(ds) <= max_points:
        return ds
    keep = np.unique(np.linspace(0, len(ds) - 1, max_points).round().astype(int))
    return ResidualDataset(ds.X[keep], ds.U[keep], ds.y[keep], {**ds.meta, "thinned_to": int(keep.size)})


@dataclass
class ScenarioRun:
    """Every method of one scenario: trajectories, their files and the metrics behind the claims."""

    scenario: str
    figure: str
    setup: Any
    trajectories: dict[str, Any]
    paths: dict[str, Path]
    metrics: dict[str, dict[str, float]]


def reached(m: dict[str, float]) -> bool:
    """The run reached its target (a finite ``time_to_target``)."""
    return math.isfinite(m["time_to_target"])


def pick(
    mets: dict[str, dict[str, float]], keys: list[str], methods: list[str], labels: dict[str, str]
) -> dict[str, float]:
    """The measured numbers of a claim: ``"<label>: <metric>"`` for each method present and metric it has."""
    return {f"{labels[m]}: {k}": mets[m][k] for m in methods if m in mets for k in keys if k in mets[m]}


def run_methods(
    scenario: str,
    figure: str,
    setup: Any,
    builds: dict[str, Any],
    plant: Any,
    t_final: float,
    dt: float,
    config: RunConfig,
    x0: np.ndarray,
    faults: Any,
    outdir: Path | None,
    metrics: Any,
    meta: dict[str, Any],
) -> ScenarioRun:
    """Run every controller of ``builds`` (method -> zero-argument builder) from ``x0`` on the true
    plant with the monitors of ``setup.models``, save each trajectory (``<outdir>/<scenario>__<method>.npz``
    with the run id, scenario, method and ``meta``) and compute ``metrics(traj)`` — the scenario loop
    the chapter modules share."""
    from gpsafe.sim import safety_monitors, simulate

    trajs, paths, mets = {}, {}, {}
    for method, build in builds.items():
        path = None if outdir is None else outdir / f"{scenario}__{method}.npz"
        traj = simulate(
            plant,
            build(),
            t_final,
            dt,
            x0=x0,
            faults=faults,
            monitors=safety_monitors(setup.models),
            progress=False,
            path=path,
            config={"run_id": config.run_id, "scenario": scenario, "method": method, **meta},
        )
        trajs[method], mets[method] = traj, metrics(traj)
        if path is not None:
            paths[method] = path
    return ScenarioRun(scenario, figure, setup, trajs, paths, mets)


def campaign_engine(module: str) -> Any:
    """A chapter's campaign family module (``gpsafe.campaign.chN``, loaded by name: experiments do not
    import the campaign package), or ``None`` without the campaign extra (dask, pyarrow)."""
    import importlib

    try:
        engine = importlib.import_module(module)
        importlib.import_module("gpsafe.thesis.choices")
        importlib.import_module("gpsafe.thesis.seeds")
    except ImportError:
        return None
    return engine


def method_factory(method: Callable[..., Any], name: str, doc: str, module: str) -> Callable[..., Any]:
    """The factory ``(scenario, data=None) -> method(name, scenario, data)`` of a chapter's method
    ``name`` (a chapter scenario module's ``method``), importable as ``module:<name with _>``: a
    campaign loads a controller factory by that name, and pickles it by reference."""

    def factory(sc: Any, data: Any = None) -> Any:
        return method(name, sc, data)

    factory.__name__ = factory.__qualname__ = name.replace("-", "_")
    factory.__module__ = module
    factory.__doc__ = doc
    return factory
