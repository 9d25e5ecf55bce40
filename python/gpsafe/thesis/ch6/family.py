"""The Chapter 6 scenarios (ACC and robot, clean and faulted; user plants) as a campaign family.

What a **seed** varies (as in :func:`gpsafe.thesis.ch6.runs.seed_study`): with
``rng = numpy.random.default_rng([seed, 6])`` the initial state ``x0 + U(−1, 1)·jitter``
(ACC ±0.5 m/s, ±2 m; robot ±0.1 m on the position) and the fault onset ``t_F + U(−1, 1)·j``
(ACC ±0.5 s, robot ±0.2 s); the data noise seed is ``1000 + seed``. Nothing reads global random
state, so a task's row depends only on its spec.

Every episode runs in the C++ core (CVODE plant, compiled policy, GP posteriors from the GP core),
the data-collection run included (the nominal HOCBF filter with the nominal reference). Per worker
process, each (plant, method, reference, class-K gains) policy is built and compiled **once**:
the policy does not depend on the seed — the GP data are read from the GPs handed to the episode
(the seed's refitted GPs, in the order of ``ctrl.gps``) and the fault detection time is the
``setting.fault_time`` entry of the policy's state (``ctrl.episode_s0``). The fault model
``u + bias(t)`` for ``t ≥ t_F`` is a CasADi Function applied by the episode at the control
instants (zero-order hold), so it starts at the first control instant ``≥ t_F``; it is compiled
once per onset instant on the control grid. With the option ``fault_in_step = "varying"`` the
bias varies within the step instead: the episode advances the plant in ``ch6.FAULT_SUBSTEPS``
sub-steps, the bias at each sub-step's midpoint, from ``t_F`` itself.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from gpsafe.campaign import pipeline
from gpsafe.campaign.families import (
    COMMON_OPTIONS,
    Family,
    GroupData,
    Option,
    flag,
    one_of,
    positive,
    register_family,
    row_metrics,
)
from gpsafe.campaign.pipeline import Policy, compile_policy
from gpsafe.thesis.ch6 import runs as ch6

__all__ = ["FAMILY", "METHODS", "build_controller", "collect", "seed_variation", "setup_for"]

#: scenario -> (plant, faulted, default methods); the Chapter 6 experiments (Figs 6.2–6.5)
SCENARIOS: dict[str, tuple[str, bool]] = {
    "acc": ("acc", False),
    "acc-fault": ("acc", True),
    "robot": ("robot", False),
    "robot-fault": ("robot", True),
}

#: a user scenario's faulted variant: ``"package.module:factory+fault"``
FAULT_SUFFIX = "+fault"


def user_scenario_info(name: str) -> tuple[str, bool]:
    """``(plant, faulted)`` of a user plant scenario (``ValueError`` if ``name`` is not one)."""
    from gpsafe._factory import is_factory_spec

    base, faulted = (name[: -len(FAULT_SUFFIX)], True) if name.endswith(FAULT_SUFFIX) else (name, False)
    if is_factory_spec(base):
        return base, faulted
    raise ValueError(
        f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}, a user plant "
        "'package.module:factory' or 'path/to/file.py:factory' (add '+fault' for its faulted variant), "
        "or 'chN-...' of another chapter"
    )


def is_user_plant(plant: str) -> bool:
    return plant not in {p for p, _ in SCENARIOS.values()}


def load_user_setup(plant: str) -> Any:
    """The :class:`~gpsafe.thesis.ch6.runs.PlantSetup` of a user plant ``"package.module:factory"``
    or ``"path/to/file.py:factory"`` (found as ``export-fmu --model`` finds it,
    :func:`gpsafe._factory.call_factory`: the working directory first; a factory that cannot be
    found, needs arguments or raises is a one-line ``ValueError``), its ``key`` set to that name so
    caches and task keys never mix it with another plant."""
    import dataclasses

    from gpsafe._factory import call_factory
    from gpsafe.thesis.ch6.runs import PlantSetup

    attr = plant.rpartition(":")[2]
    setup = call_factory(plant, f"user plant {plant!r}")
    if not isinstance(setup, PlantSetup):
        raise TypeError(
            f"user plant {plant!r}: {attr}() must return a gpsafe.thesis.ch6.runs.PlantSetup, "
            f"got {type(setup).__name__}"
        )
    return dataclasses.replace(setup, key=plant)


#: open choices of one task and their defaults (the Chapter 6 quick mode); ``None`` = the
#: plant's own value (``t_final``: ACC 30 s, robot 20 s)
DEFAULT_OPTIONS: dict[str, Any] = {
    "dt": 0.02,
    "t_final": None,
    "max_points": 300,
    "alpha_gains": [1.0, 1.0],
    "acc_reference": "gp",
    "bias_scale": 1.0,
}

#: options added after the first campaigns (issue 16): valid everywhere, but left out of a task's
#: spec — and so of its key — while at their default, so the tasks of earlier campaigns keep their keys
ADDED_OPTIONS: dict[str, Any] = {
    "u_ref_clip": False,
    "seed_jitter": 1.0,
    "ft_from": "onset",
    "fault_in_step": "held",
    "clf_rate": ch6.CLF_RATE,
}
#: when the FT methods' fault terms act: from the fault onset (detection = onset, the chapter) or from t = 0
FT_FROM = ("onset", "start")
#: the true fault bias within a control step: held from the control instant (zero-order hold, the
#: package's reading) or varying (the plant sees Δu(t) at every sub-step of FAULT_SUBSTEPS)
FAULT_IN_STEP = ("held", "varying")
FAULT_SUBSTEPS = ch6.FAULT_SUBSTEPS
ALL_DEFAULTS: dict[str, Any] = {**DEFAULT_OPTIONS, **ADDED_OPTIONS}

OPTION_HELP: dict[str, str] = {
    "dt": "control period [s] (data sampled at the same period)",
    "t_final": "horizon [s] (default: the plant's, ACC 30 s, robot 20 s)",
    "max_points": "at most this many GP training points (uniform thinning)",
    "alpha_gains": "linear class-K gains of alpha_1, alpha_2 (every method, and the residual target)",
    "acc_reference": "ACC reference: 'gp' (GP-CLF, thesis) or 'nominal' (nominal CLF-QP)",
    "bias_scale": "factor on the true fault bias (the controllers' bound du_max is unchanged)",
    "u_ref_clip": "robot: u_ref = -K x clipped to the input box before the program (false: as (6.19a) reads)",
    "seed_jitter": "factor on a seed's x0 and fault-onset jitter (0: the thesis x0 and onset, data noise only)",
    "ft_from": "faulted runs: the FT terms act from the onset ('onset', detection = onset) or from t = 0 ('start')",
    "fault_in_step": "faulted runs: the true bias held over each control step from its control instant "
    f"('held') or varying within it ('varying': {FAULT_SUBSTEPS} plant sub-steps, the bias at each, from the onset itself)",
    "clf_rate": "ACC: the CLF rate ξ of the reference's constraint L_fV + L_gV u + ξ V ≤ δ (not printed)",
}


#: methods a campaign can run (the Chapter 6 registry names)
METHODS: tuple[str, ...] = tuple(ch6.LABELS)
#: fault onset jitter per plant (half-width, s), as in ch6.seed_study
ONSET_JITTER = ch6.ONSET_JITTER
#: ACC "time to target": |v − v_d| ≤ this [m/s] (v_d = 24 m/s) from then on
ACC_SPEED_TOL = 0.5
ACC_SPEED = 24.0

_SETUPS: dict[Any, ch6.PlantSetup] = {}
pipeline.on_clear(_SETUPS.clear)


def setup_for(plant: str, options: Mapping[str, Any]) -> ch6.PlantSetup:
    """The plant's setup for these options (one per plant, ACC reference and clipping, per process)."""
    if is_user_plant(plant):
        if plant not in _SETUPS:
            _SETUPS[plant] = load_user_setup(plant)
        return _SETUPS[plant]
    ref = str(options.get("acc_reference", "gp")) if plant == "acc" else "-"
    clip = bool(options.get("u_ref_clip", False)) and plant == "robot"  # the ACC reference is a CLF-QP
    rate = float(options.get("clf_rate", ch6.CLF_RATE)) if plant == "acc" else None  # the robot has no CLF
    key = (plant, ref, clip, rate)
    if key not in _SETUPS:
        _SETUPS[key] = (
            ch6.acc_setup(ref, clf_rate=rate) if plant == "acc" else ch6.robot_setup(clip_reference=clip)
        )
    return _SETUPS[key]


#: a seed's ``(x0, fault onset, data noise seed)`` (the module doc; ``jitter``: option ``seed_jitter``)
seed_variation = ch6.seed_variation


# ------------------------------------------------------------------------------------ controllers
def _barrier(setup: ch6.PlantSetup, alphas: Sequence[float]) -> Any:
    from gpsafe.barriers import HOCBF

    pm = setup.models
    return HOCBF(pm.nominal, setup.h, tuple(alphas), params=pm.objective_params, name="safe")


def build_controller(
    method: str,
    setup: ch6.PlantSetup,
    gps: Mapping[str, Any] | None,
    fault_time: float | None,
    alphas: Sequence[float] = ch6.ALPHA_GAINS,
) -> Any:
    """:func:`gpsafe.thesis.ch6.runs.build` with the class-K gains as an option (same controller
    for the default gains); ``method="collect"``: the data-collection filter (nominal reference)."""
    from gpsafe.control import make

    if method == "collect":
        return make("ch6-nominal", setup.models.nominal, setup.h, **ch6._common(setup, None, tuple(alphas)))
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; known: {', '.join(METHODS)}")
    return ch6.build(method, setup, dict(gps or {}), fault_time, tuple(float(a) for a in alphas))


def _policy(method: str, setup: ch6.PlantSetup, gps: Mapping[str, Any], alphas: Sequence[float]) -> Policy:
    key = (
        "ch6",
        setup.key,
        setup.reference_mode,
        setup.clip_reference,
        setup.clf_rate,
        method,
        tuple(float(a) for a in alphas),
    )
    return pipeline.cached_policy(
        key, lambda: compile_policy(build_controller(method, setup, gps, None, alphas), gps)
    )


def native_plant(setup: ch6.PlantSetup) -> Any:
    return pipeline.native_plant(setup.key, setup.models.true)


def run_episode(
    setup: ch6.PlantSetup,
    pol: Policy,
    gps: Mapping[str, Any],
    x0: np.ndarray,
    t_final: float,
    dt: float,
    fault_time: float | None,
    fault: Any = None,
    fault_substeps: int = 1,
) -> Any:
    """One C++ episode of a compiled policy on the setup's true plant (see :func:`pipeline.run_episode`)."""
    return pipeline.run_episode(
        native_plant(setup), pol, gps, x0, t_final, dt, fault_time, fault, fault_substeps
    )


def fault_function(setup: ch6.PlantSetup, onset: float, dt: float, scale: float = 1.0) -> Any:
    """The setup's bias fault as the episode's ``(t, u) -> u_F`` (see :func:`pipeline.fault_function`)."""
    return pipeline.fault_function(setup.key, setup.models.true.m, setup.fault_bias, onset, dt, scale)


def compiled_fault(
    setup: ch6.PlantSetup, onset: float, dt: float, scale: float, within_step: bool = False
) -> Any:
    return pipeline.compiled_fault(
        setup.key, setup.models.true.m, setup.fault_bias, onset, dt, scale, within_step
    )


# ------------------------------------------------------------------------------------ data
def collect(
    setup: ch6.PlantSetup, options: Mapping[str, Any], seed: int
) -> tuple[dict[str, Any], int, np.ndarray, float]:
    """The seed's data collection (C++ episode of the nominal filter, no fault) and GP fit:
    ``(gps, n_train, x0, onset)``."""
    from gpsafe.learning.datasets import ResidualTarget, residuals_from_trajectory

    alphas = options["alpha_gains"]
    dt = float(options["dt"])
    t_final = float(options["t_final"] or setup.t_final)
    x0, onset, data_seed = seed_variation(setup, seed, float(options.get("seed_jitter", 1.0)))
    pol = _policy("collect", setup, {}, alphas)
    traj = run_episode(setup, pol, {}, x0, t_final, dt, None).to_trajectory()
    ds = residuals_from_trajectory(
        traj, ResidualTarget(_barrier(setup, alphas)), ch6.NOISE_STD, data_seed, stop_at_violation=True
    )
    max_points = int(options["max_points"])
    ds = ch6._thin(ds, max_points)
    clf_ds = None
    if setup.clf is not None and setup.reference_mode == "gp":
        st = ch6.Settings(dt, max_points, [], [])
        clf_ds = ch6.collect_clf_data(setup, traj, ds, st, data_seed)
    return ch6.fit_gps(setup, ds, clf_ds), len(ds), x0, onset


def safety_bounds(method: str, setup: ch6.PlantSetup) -> tuple[str, list[float]] | None:
    """``(GP role, its ψ's)`` of a method's probabilistic safety bound (``None``: no GP bound —
    Nominal, Robust). EGPBarrier bounds the drift and the input part with ψ_f and ψ_g."""
    if "egpbarrier" in method:
        return "compound", [setup.psi_f, setup.psi_g]
    return {
        "gp-sk": ("sk", [setup.psi_sk]),
        "gp-adp-l": ("adp", [setup.psi_l]),
        "gp-adp-h": ("adp", [setup.psi_h]),
    }.get(method)


def bound_metrics(method: str, setup: ch6.PlantSetup, data: GroupData) -> dict[str, float]:
    """What Lemma 2.1.1 says about the method's ψ on this seed's data (:mod:`gpsafe.learning.bounds`,
    ``B = 0``): the ρ it implies (NaN: none), the information gain and the ψ that ρ = 0.05 needs."""
    from gpsafe.campaign.certify import DEFAULT_RHO
    from gpsafe.learning.bounds import implied_rho, lemma_psi

    nan = math.nan
    bound = safety_bounds(method, setup)
    if bound is None or bound[0] not in data.gps:
        return {"rho_implied": nan}
    role, psis = bound
    gain, n = data.extra["info_gain"][role], int(data.gps[role].n_train_)
    rho = implied_rho(psis, gain, n)
    return {
        "rho_implied": nan if rho is None else rho,
        "info_gain": gain,
        "psi_for_default": lemma_psi(DEFAULT_RHO / len(psis), 0.0, gain, n),  # per bound (union)
    }


def metrics_row(traj: Any, setup: ch6.PlantSetup) -> dict[str, Any]:
    """The row columns of one run (:func:`~gpsafe.campaign.families.row_metrics` of ch6's metrics,
    with the episode's :func:`bound_metrics` from ``traj.meta["bound"]``)."""
    met = {**ch6.run_metrics(traj, setup.key), **traj.meta.get("bound", {})}
    if setup.key == "acc":
        ttt = traj.time_to_target([ACC_SPEED], ACC_SPEED_TOL, states=["v"], stay=True)
    else:  # the robot's distance to its target; a user plant has none
        ttt = met.get("time_to_target", math.nan)
    return row_metrics(
        traj, traj.group("true")[0], met, time_to_target=ttt, violation=bool(met["min_h_true"] < 0)
    )


# ------------------------------------------------------------------------------------ family
def _options() -> dict[str, Option]:
    opts = {k: COMMON_OPTIONS[k] for k in ("dt", "t_final", "max_points", "alpha_gains", "bias_scale")}
    opts = {k: Option(DEFAULT_OPTIONS[k], OPTION_HELP[k], o.check) for k, o in opts.items()}
    opts["acc_reference"] = Option(
        "gp", OPTION_HELP["acc_reference"], one_of("acc_reference", ch6.REFERENCES)
    )
    return {k: opts[k] for k in DEFAULT_OPTIONS}  # the order (and set) of the task keys so far


class Chapter6(Family):
    """ACC and robot (Figs 6.2–6.5), clean and faulted, and user plants ``package.module:factory``."""

    name = "ch6"
    scenarios = SCENARIOS
    labels = ch6.LABELS
    options = _options()
    added_options: ClassVar[Mapping[str, Option]] = {
        "u_ref_clip": Option(ADDED_OPTIONS["u_ref_clip"], OPTION_HELP["u_ref_clip"], flag("u_ref_clip")),
        "seed_jitter": Option(
            ADDED_OPTIONS["seed_jitter"], OPTION_HELP["seed_jitter"], COMMON_OPTIONS["seed_jitter"].check
        ),
        "ft_from": Option(ADDED_OPTIONS["ft_from"], OPTION_HELP["ft_from"], one_of("ft_from", FT_FROM)),
        "fault_in_step": Option(
            ADDED_OPTIONS["fault_in_step"],
            OPTION_HELP["fault_in_step"],
            one_of("fault_in_step", FAULT_IN_STEP),
        ),
        "clf_rate": Option(ADDED_OPTIONS["clf_rate"], OPTION_HELP["clf_rate"], positive("clf_rate")),
    }
    seed_text = (
        "Seed s: initial state and fault onset jittered with `numpy.random.default_rng([s, 6])` "
        "(ACC x0 ± (0.5 m/s, 2 m), onset ± 0.5 s; robot position ± 0.1 m, onset ± 0.2 s), data noise "
        "seed 1000 + s (variance 0.25). Data: the nominal filter on the true plant until a level turns "
        "negative; GPs with the printed hyperparameters (see docs/chapter6.md). The fault starts at the "
        "first control instant ≥ the onset (zero-order hold in the C++ episode); the FT methods detect "
        "it at the onset."
    )
    violation_text = "true h < 0 at some control instant of the run (C++ episode, CVODE plant)"

    def scenario_info(self, scenario: str) -> tuple[str, bool]:
        if scenario in SCENARIOS:
            return SCENARIOS[scenario]
        return user_scenario_info(scenario)

    def check_scenario(self, scenario: str) -> None:
        plant, _ = self.scenario_info(scenario)
        if is_user_plant(plant):
            load_user_setup(plant)  # importable and a PlantSetup: checked here, not on a worker

    def default_methods(self, scenario: str) -> list[str]:
        return list(ch6.FT_METHODS if self.scenario_info(scenario)[1] else ch6.ALL_METHODS)

    def setup(self, plant: str, options: Mapping[str, Any]) -> ch6.PlantSetup:
        return setup_for(plant, options)

    def collect(self, setup: ch6.PlantSetup, options: Mapping[str, Any], seed: int) -> GroupData:
        from gpsafe.learning.bounds import information_gain

        gps, n, x0, onset = collect(setup, options, seed)
        gains = {role: information_gain(gp) for role, gp in gps.items()}
        return GroupData(gps, n, x0, onset, {"info_gain": gains})

    def episode(
        self, setup: ch6.PlantSetup, method: str, faulted: bool, data: GroupData, options: Mapping[str, Any]
    ) -> tuple[Any, float]:
        dt = float(options["dt"])
        t_final = float(options["t_final"] or setup.t_final)
        pol = _policy(method, setup, data.gps, options["alpha_gains"])
        varying = faulted and options.get("fault_in_step", "held") == "varying"
        scale = float(options["bias_scale"])
        fault = compiled_fault(setup, data.onset, dt, scale, varying) if faulted else None
        fault_time = data.onset if faulted else None
        if faulted and options.get("ft_from", "onset") == "start":
            fault_time = 0.0  # the FT terms (detection) from the start, before the fault
        substeps = FAULT_SUBSTEPS if varying else 1
        res = run_episode(setup, pol, data.gps, data.x0, t_final, dt, fault_time, fault, substeps)
        traj = pipeline.with_monitors(res.to_trajectory(), setup.models)
        traj.meta["bound"] = bound_metrics(method, setup, data)
        return traj, float(res.seconds)

    def metrics(self, traj: Any, setup: ch6.PlantSetup, options: Mapping[str, Any]) -> dict[str, Any]:
        return metrics_row(traj, setup)


FAMILY = register_family(Chapter6(), default=True)
