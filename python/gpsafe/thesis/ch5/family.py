"""The Chapter 5 experiments (ACC and robot under an actuator gain fault) as a campaign family.

Scenarios ``ch5-acc`` (the printed drift), ``ch5-acc-push`` (its sign flipped) and ``ch5-robot``,
all with the gain fault ``u_F = Θ u`` from ``t_F`` (Figs 5.2–5.3); methods: every method of
:data:`gpsafe.thesis.ch5.runs.LABELS` (the printed ones and the ``(f+μ)``/``(θ-bounds cone)``
variants). The options are the chapter's open choices, at defaults that give the quick run's
numbers: ``seed 0`` with ``seed_jitter = 0`` is the chapter's main run (the same data, GP and
trajectory to ~1e-9, tested).

What a **seed** varies (:func:`gpsafe.thesis.ch5.runs.seed_variation`, also the sequential
``seed_study``): the data noise seed is the seed; with ``rng = default_rng([seed, 5])`` the initial
state (ACC ±1 m/s on v, ±5 m on z; robot ±0.1 m on the position) and the fault onset (ACC ±0.5 s,
robot ±0.2 s, then moved to the first control instant at or after it), both times
``seed_jitter``.

Every episode runs in the C++ core, the data collection included (the nominal CBF/HOCBF on the true
plant, no fault, until a level turns negative). The gain-fault estimator (5.15)–(5.16) is
controller state of the compiled policy, and the detection time is its ``setting.fault_time``
entry, so each (plant, method, class-K gains, η, dt) policy is built and compiled **once** per
worker process and reused for every seed and fault choice: the seed's GPs (barrier residual and
drift GPs) are handed to the episode. The fault is a CasADi Function ``(t, u) -> Θ u`` from the
first control instant ``≥ t_F`` (the Python loop's :class:`~gpsafe.faults.ActuatorFault` on the
grid), compiled once per onset instant and ``Θ``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca

from gpsafe.campaign import pipeline
from gpsafe.campaign.families import (
    COMMON_OPTIONS,
    Family,
    GroupData,
    Option,
    nonnegative,
    one_of,
    positive,
    register_family,
    row_metrics,
)
from gpsafe.thesis.ch5 import runs as ch5
from gpsafe.thesis.common import ScenarioRun
from gpsafe.thesis.report import ChoiceSweep, SeedStat

__all__ = ["FAMILY", "SCENARIOS", "Chapter5", "Setup", "plan", "runs_of", "seed_stats", "sweep"]

#: scenario -> (plant, faulted): the three experiments of :func:`gpsafe.thesis.ch5.runs.run`
SCENARIOS: dict[str, tuple[str, bool]] = {
    "ch5-acc": ("acc", True),
    "ch5-acc-push": ("acc-push", True),
    "ch5-robot": ("robot", True),
}
#: when the estimator-based methods (FT, HAFT, LAFT, AFT) start their estimator and its cone
CONE_FROM = ("detection", "start")
#: the largest factor on the gain loss (the robot's θ2 = 0.6 would reach 0 at 2.5)
MAX_LOSS_SCALE = 2.0


def _loss_scale(v: Any) -> float:
    x = nonnegative("fault_loss_scale")(v)
    if x > MAX_LOSS_SCALE:
        raise ValueError(f"option fault_loss_scale = {v!r} out of range (must be <= {MAX_LOSS_SCALE:g})")
    return x


OPTIONS: dict[str, Option] = {
    "dt": dataclasses.replace(COMMON_OPTIONS["dt"], default=0.05),
    "t_final": dataclasses.replace(
        COMMON_OPTIONS["t_final"], help="horizon [s] (default: 20 s, both plants)"
    ),
    "max_points": dataclasses.replace(COMMON_OPTIONS["max_points"], default=200),
    "alpha_gains": dataclasses.replace(
        COMMON_OPTIONS["alpha_gains"],
        help="linear class-K gains, every method: ACC α(h) = k1 h (r = 1, k2 unused), robot α1 = k1 s, α2 = k2 s",
    ),
    "fault_loss_scale": Option(
        1.0,
        "factor on the gain loss 1 − θ (1: the printed θ = 0.7 ACC, (0.7, 0.6) robot; 0: no fault; at most 2)",
        _loss_scale,
    ),
    "fault_onset": Option(
        None, "fault onset t_F [s] (default: the printed 6 s ACC, 2 s robot)", nonnegative("fault_onset")
    ),
    "detection_delay": Option(
        0.0,
        "the estimator starts this long after the onset [s] (0: detection at the onset)",
        nonnegative("detection_delay"),
    ),
    "cone_from": Option(
        "detection",
        "the estimator-based methods' estimator and cone act from the detection (the chapter) or from t = 0",
        one_of("cone_from", CONE_FROM),
    ),
    "eta_scale": Option(
        1.0, "factor on the estimator gain η (printed: ACC 3, robot 10)", positive("eta_scale")
    ),
    "drift_scale": Option(
        1.0,
        "factor on the true drift error Δf (0: the nominal drift is exact, Lemma 5.4.1's setting)",
        nonnegative("drift_scale"),
    ),
    "seed_jitter": COMMON_OPTIONS["seed_jitter"],
}


@dataclass
class Setup:
    """One plant of Chapter 5 for one set of options: the chapter's setup with the options applied."""

    plant: str
    setup: ch5.PlantSetup  # θ, onset, η, detection delay, horizon and gains as the options say
    st: ch5.Settings

    @property
    def dt(self) -> float:
        return self.st.dt


def make_setup(plant: str, options: Mapping[str, Any]) -> Setup:
    """The chapter's :class:`~gpsafe.thesis.ch5.runs.PlantSetup` of ``plant`` with ``options``."""
    k = [float(g) for g in options["alpha_gains"]]
    drift = float(options["drift_scale"])
    if plant == "robot":
        base = ch5.robot_setup((k[0], k[1]), drift)
    elif plant in ("acc", "acc-push"):
        base = ch5.acc_setup(k[0], "push" if plant == "acc-push" else "printed", drift)
    else:
        raise ValueError(f"unknown Chapter 5 plant {plant!r}")
    loss = float(options["fault_loss_scale"])
    onset = base.fault_onset if options["fault_onset"] is None else float(options["fault_onset"])
    ps = dataclasses.replace(
        base,
        theta=1.0 - loss * (1.0 - base.theta),
        fault_onset=onset,
        eta=base.eta * float(options["eta_scale"]),
        detection_delay=float(options["detection_delay"]),
        t_final=float(options["t_final"] or base.t_final),
    )
    st = ch5.Settings(float(options["dt"]), int(options["max_points"]), (), ())
    return Setup(plant, ps, st)


# ------------------------------------------------------------------------------------ episodes
def _flat(gps: Mapping[str, Any]) -> dict[str, Any]:
    """``{"h": gp, "drift": {i: gp}}`` (what :func:`ch5.build` reads) as role -> GP."""
    out = {"h": gps["h"]} if gps.get("h") is not None else {}
    out.update({f"drift_x{i}": gp for i, gp in gps.get("drift", {}).items()})
    return out


def _nested(flat: Mapping[str, Any]) -> dict[str, Any]:
    drift = {int(k[len("drift_x") :]): gp for k, gp in flat.items() if k.startswith("drift_x")}
    return {"h": flat.get("h"), "drift": drift}


def _policy(s: Setup, method: str, gps: Mapping[str, Any]) -> pipeline.Policy:
    """The compiled policy of ``method`` (built on ``gps``, reused with any GPs of the same roles)."""
    ps = s.setup
    key = ("ch5", ps.key.split("-")[0], method, ps.gains, ps.eta, ps.kappa, round(s.dt, 12))

    def build() -> pipeline.Policy:
        return pipeline.compile_policy(ch5.build(method, ps, _nested(gps), None), gps)

    return pipeline.cached_policy(key, build)


def _plant(s: Setup) -> Any:
    return pipeline.native_plant(f"ch5:{s.setup.models.true.name}", s.setup.models.true)


_FAULTS: dict[tuple[Any, ...], ca.Function] = {}
pipeline.on_clear(_FAULTS.clear)


def gain_fault(ps: ch5.PlantSetup, onset: float, dt: float) -> ca.Function:
    """``(t, u) -> Θ u`` from the first control instant ``≥ onset`` (compiled once per process,
    onset instant and ``Θ``)."""
    k_on = max(0, math.ceil(onset / dt - 1e-9))
    theta = tuple(float(v) for v in ps.theta)
    key = (ps.models.true.m, k_on, theta, round(dt, 12))
    if key not in _FAULTS:
        t, u = ca.MX.sym("t"), ca.MX.sym("u", ps.models.true.m)
        t_on = (k_on - 0.5) * dt if k_on > 0 else -1.0
        name = f"campaign_gain_fault_{k_on}_{abs(hash(key)) % 10**8}"
        fn = ca.Function(name, [t, u], [ca.if_else(t >= t_on, ca.DM(theta) * u, u)], ["t", "u"], ["u_F"])
        _FAULTS[key] = pipeline.compiled(fn)
    return _FAULTS[key]


def detection_time(ps: ch5.PlantSetup, method: str, onset: float) -> float | None:
    """The fault time the chapter gives ``method`` (:func:`ch5.method_options`; ``None``: the
    method's own setting, e.g. the robust filters' rows from the start)."""
    base = ch5.VARIANTS.get(method, (method, None))[0]
    return ch5.method_options(base, ps, None, onset + ps.detection_delay).get("fault_time")


class Chapter5(Family):
    """ACC (printed and pushing drift) and robot under the gain fault (Figs 5.2–5.3)."""

    name = "ch5"
    scenarios = SCENARIOS
    labels = ch5.LABELS
    options = OPTIONS
    seed_text = (
        "Seed s: data noise seed s (variance 0.5); with `numpy.random.default_rng([s, 5])` the initial "
        "state (ACC ± 1 m/s on v, ± 5 m on z; robot ± 0.1 m on the position) and the fault onset (ACC "
        "± 0.5 s, robot ± 0.2 s, moved to the next control instant), both times `seed_jitter` (seed 0 without jitter: the chapter's main "
        "run). Data: the nominal CBF/HOCBF on the true plant (no fault) until a level turns negative; "
        "GPs with the printed hyperparameters (see docs/chapter5.md). The gain fault starts at the "
        "first control instant ≥ the onset; the estimators start at the onset plus `detection_delay`."
    )
    violation_text = "true h < 0 at some control instant of the run (C++ episode, CVODE plant)"

    def default_methods(self, scenario: str) -> list[str]:
        plant = self.scenario_info(scenario)[0]
        return list(make_setup(plant, {k: o.default for k, o in OPTIONS.items()}).setup.methods)

    def check_method(self, scenario: str, method: str) -> None:
        super().check_method(scenario, method)
        runs = self.default_methods(scenario)
        if method not in runs:
            raise ValueError(f"method {method!r} does not run on {scenario}; known: {', '.join(runs)}")

    def setup(self, plant: str, options: Mapping[str, Any]) -> Setup:
        return make_setup(plant, options)

    def collect(self, setup: Setup, options: Mapping[str, Any], seed: int) -> GroupData:
        ps = setup.setup
        x0, onset, data_seed = ch5.seed_variation(ps, seed, float(options["seed_jitter"]), setup.dt)
        pol = _policy(setup, ps.nominal_method, {})
        res = pipeline.run_episode(_plant(setup), pol, {}, x0, ps.t_final, setup.dt, None)
        ds, drift = ch5.datasets_of(ps, res.to_trajectory(), setup.st, data_seed)
        gps = _flat(ch5.fit_gps(ps, ds, drift))
        extra = {"data_t_end": ds.meta.get("t_end"), "data_seed": data_seed}
        return GroupData(gps, len(ds), x0, onset, extra)

    def episode(
        self, setup: Setup, method: str, faulted: bool, data: GroupData, options: Mapping[str, Any]
    ) -> tuple[Any, float]:
        ps = setup.setup
        if method not in ps.methods:
            raise ValueError(
                f"method {method!r} does not run on {setup.plant}; known: {', '.join(ps.methods)}"
            )
        pol = _policy(setup, method, data.gps)
        fault = gain_fault(ps, data.onset, setup.dt) if faulted else None
        t_fault = detection_time(ps, method, data.onset) if faulted else None
        if (
            options.get("cone_from", "detection") == "start"
            and detection_time(ps, method, data.onset) is not None
        ):
            t_fault = 0.0  # the estimator and its cone from the start, before the fault (clean runs too)
        if t_fault is None:  # as built (a robust filter's own setting: its vertex rows from the start)
            t_fault = float(pol.s0[pol.fault_index])
        res = pipeline.run_episode(
            _plant(setup), pol, data.gps, data.x0, ps.t_final, setup.dt, t_fault, fault
        )
        return pipeline.with_monitors(res.to_trajectory(), ps.models), float(res.seconds)

    def metrics(self, traj: Any, setup: Setup, options: Mapping[str, Any]) -> dict[str, Any]:
        met = ch5.run_metrics(traj, setup.setup)
        return row_metrics(
            traj, traj.group("true")[0], met, time_to_target=met.get("time_to_target", math.nan)
        )


FAMILY = register_family(Chapter5())


# ------------------------------------------------------------------------------------ sweeps
def scenarios_of(plant: str) -> list[str]:
    """The scenario of a plant (one each in this family)."""
    return [sc for sc, (p, _) in SCENARIOS.items() if p == plant]


#: the methods of the sweeps: the printed ones, which the claims read
SWEEP_METHODS = {
    "ch5-acc": list(ch5.ACC_METHODS),
    "ch5-acc-push": list(ch5.ACC_METHODS),
    "ch5-robot": list(ch5.ROBOT_METHODS),
}


#: the label of the cone sweep (and the open choice of every Chapter 5 claim)
CONE_LABEL = "estimator and cone from (detection / t = 0)"


def plan(
    quick: bool, gains: Sequence[float] = (), plants: Sequence[str] = ("acc-push", "robot")
) -> list[Any]:
    """The open-choice sweeps: quick mode the fault size, the detection delay and whether the
    estimator and its cone act from the detection or from t = 0 (none changes a compiled policy:
    the fault time is policy state); full mode wider grids and the estimator gain and drift error; the class-K gain
    ``k`` (α1 = α2 = k) over ``gains`` when given."""
    from gpsafe.thesis.choices import OptionSweep

    pl = tuple(plants)
    loss = (0.5, 1.0, 1.5) if quick else (0.0, 0.5, 1.0, 1.5, 2.0)
    delay = (0.0, 0.5) if quick else (0.0, 0.25, 0.5, 1.0)
    out = [
        OptionSweep("fault_loss_scale", loss, "fault size (factor on the gain loss 1 − θ)", 1.0, pl),
        OptionSweep("detection_delay", delay, "detection delay after the onset [s]", 0.0, pl),
        OptionSweep("cone_from", CONE_FROM, CONE_LABEL, "detection", pl),
    ]
    if not quick:
        out += [
            OptionSweep("eta_scale", (0.3, 1.0, 3.0), "estimator gain (factor on η)", 1.0, pl),
            OptionSweep("drift_scale", (0.0, 0.5, 1.0), "drift error (factor on Δf)", 1.0, pl),
        ]
    if gains:
        vals = tuple([float(g), float(g)] for g in gains)
        out.append(OptionSweep("alpha_gains", vals, "class-K gain k (α1 = α2 = k)", [1.0, 1.0], pl))
    return out


def task_options(row: Any) -> dict[str, Any]:
    """Every option of a table row (its ``options`` JSON over the family's defaults)."""
    return {**{k: o.default for k, o in OPTIONS.items()}, **json.loads(row["options"])}


def runs_of(df: Any, plant: str) -> dict[str, ScenarioRun]:
    """The :class:`ScenarioRun` of ``plant`` (keyed by the chapter's plant key, as
    :func:`ch5.claims_of` reads them) with the metrics recomputed from the saved trajectories and
    the setup of the rows' options; tasks with an error or no trajectory are left out."""
    from gpsafe.sim import Trajectory

    rows = df[df["scenario"].isin(scenarios_of(plant))]
    rows = rows[rows["error"].isna() & rows["trajectory"].notna()]
    if rows.empty:
        return {}
    opts = {json.dumps(task_options(r), sort_keys=True) for _, r in rows.iterrows()}
    if len(opts) != 1:
        raise ValueError(f"the table holds {len(opts)} option sets for {plant}; one expected")
    ps = make_setup(plant, task_options(rows.iloc[0])).setup
    mets, paths = {}, {}
    for _, row in rows.iterrows():
        mets[row["method"]] = ch5.run_metrics(Trajectory.load(row["trajectory"]), ps)
        paths[row["method"]] = Path(row["trajectory"])
    fig = "5.3" if plant == "robot" else "5.2"
    return {plant: ScenarioRun(plant, fig, ps, {}, paths, mets)}


def sweep(
    out: Path,
    sweeps: Sequence[Any],
    options: Mapping[str, Any],
    progress: Callable[[str], None] | None = None,
    methods: Mapping[str, Sequence[str]] | None = None,
) -> dict[str, list[ChoiceSweep]]:
    """claim id -> its :class:`ChoiceSweep` rows (:func:`gpsafe.thesis.choices.sweep_claims` with
    this family's scenarios, runs and claims)."""
    from gpsafe.thesis.choices import sweep_claims

    return sweep_claims(
        out,
        sweeps,
        dict(methods or SWEEP_METHODS),
        options,
        ch5.claims_of,
        progress,
        runs_of=runs_of,
        scenarios_of=scenarios_of,
    )


# ------------------------------------------------------------------------------------ seeds
def seed_stats(
    config: Any,
    options: Mapping[str, Any],
    scenarios: Sequence[str] = tuple(SCENARIOS),
    methods: Mapping[str, Sequence[str]] | None = None,
    client: Any = None,
) -> list[SeedStat]:
    """``gpsafe reproduce ch5 --seeds N`` on the engine: seeds 1..N of every scenario and method
    into ``<out>/ch5/campaign``; a violation is true ``h < 0``."""
    from gpsafe.thesis.seeds import run_seed_campaign, seed_stats_from_table

    c, df = run_seed_campaign(config, "ch5", list(scenarios), methods, options, client)
    return seed_stats_from_table(c, df, scenario_label=lambda sc: SCENARIOS[sc][0])
