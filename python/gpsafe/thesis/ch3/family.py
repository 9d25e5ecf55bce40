"""The Chapter 3 experiments (adaptive tracking of the pendulum under a bias fault) as a campaign family.

Scenarios (every one under the bias ``0.5 cos t`` on ``[1, 7.5)`` s and ``0.3 cos t`` on
``[7.5, 15)`` s): ``ch3-a<ᾱ>`` for the printed delays ``ᾱ`` = 0.01, 0.1, 0.5, 1 s (GP-AFTC on
offline dataset 2 and ET-DDAFTC; at 0.01 s also NN-FTAFTC and ET-DDC: Figs 3.4–3.6(a,b)) and
``ch3-offline-d<k>`` (GP-AFTC at ᾱ = 0.01 s on offline dataset k = 1, 3, 4: Fig. 3.6(c,d)). The
delay and the dataset are part of the plant name (``pendulum-a<ᾱ>-d<k>``), since they decide the
compiled law and the data of a group. Options: the chapter's open choices at its quick-run values.

What a **seed** varies (as :func:`gpsafe.thesis.ch3.runs._experiment`): the random starts and the
noise of offline dataset k are drawn with ``default_rng(1000·seed + k)``; the tracking run starts
at the printed ``z0`` (nothing else is random). The online methods start with an empty GP, so
their runs do not depend on the seed.

Every run is a C++ episode (the PD data collection included). GP-AFTC and NN-FTAFTC are reusable
compiled policies (the seed's offline GP is handed to the episode). ET-DDAFTC and ET-DDC learn
online, which :func:`gpsafe.campaign.pipeline.compile_policy` refuses: their policy and ``learn``
Function are built and compiled once per process and (method, ᾱ, law options), and every episode
gets a fresh empty GP with the printed hyperparameters that the episode's learner fills (the
policy reads the GP data at every step; the event-trigger memory is controller state starting
empty). The bias is a CasADi Function ``(t, u) -> u + Δh(t)`` evaluated at the control instants
(zero-order hold, as the Python loop on a grid that contains 1 s and 7.5 s).

A task **fails** when it does not track: ``max ‖ω‖`` on ``[settle, t_final]`` exceeds
``tolerance`` (the row's ``violation``; there is no safety function, ``min_h_true`` is NaN); the
metrics column holds the tracking numbers of :func:`gpsafe.thesis.ch3.runs._metrics`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from gpsafe.campaign import pipeline
from gpsafe.campaign.families import (
    COMMON_OPTIONS,
    Family,
    GroupData,
    Option,
    count,
    gains,
    one_of,
    positive,
    register_family,
    row_metrics,
)
from gpsafe.thesis.ch3 import runs as ch3
from gpsafe.thesis.common import ScenarioRun
from gpsafe.thesis.report import ChoiceSweep, SeedStat

__all__ = ["FAMILY", "SCENARIOS", "Chapter3", "options_of", "plan", "runs_of", "seed_stats", "sweep"]

_DELAYS = (0.01, 0.1, 0.5, 1.0)
#: scenario -> (plant, faulted)
SCENARIOS: dict[str, tuple[str, bool]] = {
    **{f"ch3-a{a:g}": (f"pendulum-a{a:g}-d2", True) for a in _DELAYS},
    **{f"ch3-offline-d{k}": (f"pendulum-a{_DELAYS[0]:g}-d{k}", True) for k in (1, 3, 4)},
}
_PLANT = re.compile(r"^pendulum-a([0-9.e+-]+)-d([1-4])$")
ONLINE = ("et-ddaftc", "et-ddc")

OPTIONS: dict[str, Option] = {
    "dt": dataclasses.replace(COMMON_OPTIONS["dt"], default=0.01),
    "t_final": dataclasses.replace(
        COMMON_OPTIONS["t_final"], help="horizon [s] (default: 15 s, the fault schedule)"
    ),
    "max_points": dataclasses.replace(
        COMMON_OPTIONS["max_points"],
        default=120,
        help="GP data size: at most this many offline points (uniform thinning; each dataset has 120)",
        check=count("max_points"),
    ),
    "initial_gains": Option(
        [1.0, 0.1], "initial adaptive gains k̂(0), ĥ(0) (not printed)", gains("initial_gains")
    ),
    "Z_tilde": Option(
        5.0, "trigger constant Z̃ of the ET-DDAFTC threshold (3.25) (not printed)", positive("Z_tilde")
    ),
    "start_spread": Option(
        5.0,
        "offline data: PD runs start uniformly on [−spread, spread]² (printed: 5)",
        positive("start_spread"),
    ),
    "capacity": Option(
        400,
        "data slots of ET-DDAFTC's and ET-DDC's event trigger (not printed; once full no point is added)",
        count("capacity"),
    ),
    "measurement": Option(
        "commanded",
        "online points with the commanded input (the fault enters the data) or the applied one",
        one_of("measurement", ("commanded", "applied")),
    ),
    "settle": Option(10.0, "the ultimate error is max ‖ω‖ on [settle, t_final] [s]", positive("settle")),
    "tolerance": Option(
        0.2, "a run fails to track when its ultimate error exceeds this", positive("tolerance")
    ),
    # the open-choice sweeps ask every family for "seed 0 without jitter": Chapter 3 has no jitter
    "seed_jitter": dataclasses.replace(
        COMMON_OPTIONS["seed_jitter"], help="no effect here: a Chapter 3 seed varies only the offline data"
    ),
}


@dataclass
class Setup:
    """The pendulum, the chapter's :class:`~gpsafe.thesis.ch3.runs.Settings` for these options, the
    delay ᾱ and the offline dataset of this plant."""

    plant: str
    models: Any
    s: ch3.Settings
    alpha: float
    dataset: int  # 1..4 (DATASETS[dataset - 1])


def settings_of(options: Mapping[str, Any]) -> ch3.Settings:
    """The chapter's settings with the options applied."""
    k0, h0 = (float(v) for v in options["initial_gains"])
    kw: dict[str, Any] = dict(
        dt=float(options["dt"]),
        k0=k0,
        h0=h0,
        Z_tilde=float(options["Z_tilde"]),
        start_spread=float(options["start_spread"]),
        max_points=int(options["max_points"]),
        capacity=int(options["capacity"]),
        measurement=str(options["measurement"]),
        settle=float(options["settle"]),
        tolerance=float(options["tolerance"]),
    )
    if options["t_final"] is not None:
        kw["t_final"] = float(options["t_final"])
    s = ch3.Settings(**kw)
    if not s.settle < s.t_final:
        raise ValueError(f"settle = {s.settle:g} s must be below the horizon {s.t_final:g} s")
    return s


def options_of(s: ch3.Settings) -> dict[str, Any]:
    """The campaign options of the chapter's settings ``s`` (the inverse of :func:`settings_of`)."""
    return {
        "dt": s.dt,
        "t_final": s.t_final,
        "max_points": s.max_points,
        "capacity": s.capacity,
        "measurement": s.measurement,
        "initial_gains": [s.k0, s.h0],
        "Z_tilde": s.Z_tilde,
        "start_spread": s.start_spread,
        "settle": s.settle,
        "tolerance": s.tolerance,
    }


def make_setup(plant: str, options: Mapping[str, Any]) -> Setup:
    m = _PLANT.match(plant)
    if m is None:
        raise ValueError(f"unknown Chapter 3 plant {plant!r} (pendulum-a<delay>-d<dataset>)")
    return Setup(plant, ch3.pendulum(), settings_of(options), float(m.group(1)), int(m.group(2)))


# ------------------------------------------------------------------------------------ episodes
def _plant(s: Setup) -> Any:
    return pipeline.native_plant("ch3:pendulum", s.models.true)


#: this process's compiled functions and online controllers (forgotten by pipeline.clear_caches)
_CACHE: dict[tuple[Any, ...], Any] = {}
pipeline.on_clear(_CACHE.clear)


def _cached(key: tuple[Any, ...], make: Callable[[], Any]) -> Any:
    if key not in _CACHE:
        _CACHE[key] = make()
    return _CACHE[key]


def _pd_policy(s: Setup) -> ca.Function:
    """The PD collection law ``u = −k_P ω1 − k_D ω2`` (:class:`ch3.PDCollector`) as an episode policy."""

    def make() -> ca.Function:
        x, t, g = ca.MX.sym("x", 2), ca.MX.sym("t"), ca.MX.sym("g", 0)
        u = -s.s.kP * (x[0] - ca.sin(t)) - s.s.kD * (x[1] - ca.cos(t))
        name = f"campaign_ch3_pd_{abs(hash((s.s.kP, s.s.kD))) % 10**8}"
        return pipeline.compiled(ca.Function(name, [x, t, g], [u, ca.MX(1, 1)]))  # one dummy diagnostic

    return _cached(("pd", s.s.kP, s.s.kD), make)


def collect_offline(s: Setup, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Offline dataset ``s.dataset`` of ``seed`` (as the chapter's ``_experiment``), the PD runs in C++."""
    from gpsafe.sim.episode import run_native_episode

    pol = _pd_policy(s)

    def run(x0: np.ndarray, duration: float) -> Any:
        return run_native_episode(_plant(s), pol, duration, s.s.dt, x0).to_trajectory()

    starts, duration = ch3.DATASETS[s.dataset - 1]
    X, y, _ = ch3.collect_data(s.models, None, s.s, starts, duration, 1000 * seed + s.dataset, run)
    return X, y


def bias_function(dt: float) -> ca.Function:
    """``(t, u) -> u + Δh(t)`` of :func:`ch3.bias_fault` at the control instants (each window from
    its first instant ≥ its start to the first ≥ its end)."""
    t, u = ca.MX.sym("t"), ca.MX.sym("u")
    b = ca.MX(0.0)
    for f in ch3.bias_fault():
        lo = (math.ceil(f.onset / dt - 1e-9) - 0.5) * dt
        hi = (math.ceil(f.end / dt - 1e-9) - 0.5) * dt
        b = b + ca.if_else(ca.logic_and(t >= lo, t < hi), f.bias(t), 0.0)
    return ca.Function(
        f"campaign_ch3_bias_{abs(hash(round(dt, 12))) % 10**8}", [t, u], [u + b], ["t", "u"], ["u_F"]
    )


def _bias(dt: float) -> ca.Function:
    return _cached(("bias", round(dt, 12)), lambda: pipeline.compiled(bias_function(dt)))


def method_kw(s: Setup, method: str, gp: Any) -> dict[str, Any]:
    """The keyword arguments of ``make(method, ...)`` as the chapter's runs give them."""
    st = s.s
    common = {"k1": st.k1, "h1": st.h1, "k0": st.k0, "h0": st.h0, "beta": st.beta}
    opts = {"nn-ftaftc": {}, "et-ddc": {"beta": st.beta}}.get(method, common)
    kw: dict[str, Any] = {}
    if method == "gp-aftc":
        kw = {"gp": gp, "alpha": s.alpha}
    elif method == "et-ddaftc":
        kw = {
            "L_f": ch3.lipschitz_pendulum(),
            "Z_tilde": st.Z_tilde,
            "Zd_tilde": st.Zd_tilde,
            **ch3._online_kw(st, s.alpha),
        }
    elif method == "et-ddc":
        kw = ch3._online_kw(st, s.alpha)
    elif method != "nn-ftaftc":
        raise ValueError(f"unknown method {method!r}; known: {', '.join(ch3.LABELS)}")
    return {**opts, **kw}


def build(s: Setup, method: str, gp: Any) -> Any:
    from gpsafe.control import make

    ctrl = make(method, s.models, u_max=s.s.u_max, **method_kw(s, method, gp))
    ctrl.filter.retry_with_reference = False  # as the chapter's runs (Python step only)
    return ctrl


def _law_key(s: Setup, method: str) -> tuple[Any, ...]:
    st = s.s
    return (
        "ch3",
        method,
        s.alpha,
        st.k0,
        st.h0,
        st.Z_tilde,
        st.u_max,
        round(st.dt, 12),
        st.capacity,
        st.measurement,
    )


@dataclass
class _Online:
    """An online-learning controller compiled once: the episode arguments without its GP."""

    args: dict[str, Any]


def _online(s: Setup, method: str) -> _Online:
    def make_it() -> Any:
        args = dict(build(s, method, None).native_episode_args())
        for k in ("policy", "learn"):
            pipeline.compiled(args[k])
        args.pop("gps")
        return _Online(args)

    return _cached(_law_key(s, method), make_it)


def _fresh_gp(s: Setup) -> Any:
    from gpsafe.control.methods.adaptive_tracking import empty_gp

    return empty_gp(2, **{k: s.s.gp[k] for k in ("length_scale", "signal_std", "noise_std")})


class Chapter3(Family):
    """The pendulum tracking experiments of Chapter 3 (Figs 3.4–3.6)."""

    name = "ch3"
    scenarios = SCENARIOS
    labels = ch3.LABELS
    options = OPTIONS
    seed_text = (
        "Seed s: the random starts (uniform on [−spread, spread]²) and the measurement noise (σ_n = 0.1) "
        "of offline dataset k come from `numpy.random.default_rng(1000 s + k)` (the chapter's own seed "
        "definition; seed 0 is its main run); the tracking run starts at the printed z0 = (3, 2), and the "
        "online methods start with an empty GP, so their runs do not depend on the seed."
    )
    violation_text = (
        "a failure to track: max ‖ω‖ on [settle, t_final] above `tolerance` (C++ episode, CVODE plant)"
    )

    def default_methods(self, scenario: str) -> list[str]:
        plant = self.scenario_info(scenario)[0]
        if plant.endswith("-d2"):
            return list(ch3.LABELS) if scenario == f"ch3-a{_DELAYS[0]:g}" else ["gp-aftc", "et-ddaftc"]
        return ["gp-aftc"]

    def setup(self, plant: str, options: Mapping[str, Any]) -> Setup:
        return make_setup(plant, options)

    def collect(self, setup: Setup, options: Mapping[str, Any], seed: int) -> GroupData:
        X, y = collect_offline(setup, seed)
        gp = ch3.fit_gp(X, y, setup.s)
        return GroupData({"offline": gp}, len(y), setup.models.x0.copy(), 1.0, {"dataset": setup.dataset})

    def episode(
        self, setup: Setup, method: str, faulted: bool, data: GroupData, options: Mapping[str, Any]
    ) -> tuple[Any, float]:
        from gpsafe.sim.episode import run_native_episode

        plant, st = _plant(setup), setup.s
        fault = _bias(st.dt) if faulted else None
        if method in ONLINE:
            args = _online(setup, method).args
            res = run_native_episode(
                plant, t_final=st.t_final, dt=st.dt, x0=data.x0, fault=fault, gps=[_fresh_gp(setup)], **args
            )
        else:
            gps = data.gps if method == "gp-aftc" else {}
            pol = pipeline.cached_policy(
                _law_key(setup, method),
                lambda: pipeline.compile_policy(build(setup, method, gps.get("offline")), gps),
            )
            res = pipeline.run_episode(plant, pol, gps, data.x0, st.t_final, st.dt, None, fault)
        return res.to_trajectory(), float(res.seconds)

    def metrics(self, traj: Any, setup: Setup, options: Mapping[str, Any]) -> dict[str, Any]:
        met = ch3._metrics(traj, setup.s)
        t, e = traj.t[:-1], traj["diag.track.e_norm"][:-1]
        out = np.flatnonzero(e > setup.s.tolerance)
        ttt = float(t[0]) if out.size == 0 else (float(t[out[-1] + 1]) if out[-1] + 1 < t.size else math.nan)
        return row_metrics(
            traj, None, met, time_to_target=ttt, violation=bool(met["e_ult"] > setup.s.tolerance)
        )


FAMILY = register_family(Chapter3())


# ------------------------------------------------------------------------------------ sweeps
def run_name(scenario: str, method: str) -> str:
    """The chapter's run name (:func:`ch3._experiment`) of a task."""
    if scenario.startswith("ch3-offline-d"):
        return f"offline_d{scenario[-1]}"
    if method in ("nn-ftaftc", "et-ddc"):
        return method.replace("-", "_")
    return f"{method.replace('-', '_')}_a{scenario[len('ch3-a') :]}"


def scenarios_of(plant: str) -> list[str]:
    """Every scenario: a sweep runs the whole chapter (its claims read runs of several plants)."""
    return list(SCENARIOS)


#: the sweeps' methods: quick mode those the offline-data choices touch (R3.1, R3.3, R3.4), full every one
QUICK_METHODS = {sc: ["gp-aftc"] for sc in SCENARIOS} | {f"ch3-a{_DELAYS[0]:g}": list(ch3.LABELS)}
FULL_METHODS = {sc: FAMILY.default_methods(sc) for sc in SCENARIOS}
#: the runs of R3.1 (GP-AFTC at every delay) and R3.3 (the four methods at the smallest delay): the
#: quick period sweep (1 ms episodes are ten times longer) runs only these
R31_R33_METHODS = {f"ch3-a{a:g}": ["gp-aftc"] for a in _DELAYS} | {f"ch3-a{_DELAYS[0]:g}": list(ch3.LABELS)}


def plan(quick: bool, s: ch3.Settings | None = None) -> list[Any]:
    """The open-choice sweeps: quick mode the GP data size, the control period (1 ms against the
    run's: R3.1/R3.3 are not converged in the period at 0.01 s), the online measurement (commanded
    or applied input) and the online data buffer (the law's default 48 points, which binds for
    ET-DDC, against the chapter's); full mode also the initial gains, the trigger constant Z̃ and
    the start spread, on wider grids."""
    from gpsafe.thesis.choices import OptionSweep

    s = s or ch3.Settings(dt=0.01)
    pl = ("pendulum",)
    every = FULL_METHODS  # the period, the measurement and the buffer touch every claim's runs
    if quick:
        period = OptionSweep("dt", (0.001, s.dt), "control period", s.dt, pl, R31_R33_METHODS)
    else:
        period = OptionSweep("dt", tuple(sorted({0.001, s.dt, 0.01})), "control period", s.dt, pl, every)
    common = [
        period,
        OptionSweep(
            "measurement",
            ("commanded", "applied"),
            "online measurement (commanded input: the fault enters the data; applied: it does not)",
            s.measurement,
            pl,
            every,
        ),
        OptionSweep(
            "capacity", tuple(sorted({48, s.capacity})), "online data buffer [points]", s.capacity, pl, every
        ),
    ]
    if quick:
        return [
            OptionSweep("max_points", (60, s.max_points), "GP data size (offline points)", s.max_points, pl),
            *common,
        ]
    gains0 = [s.k0, s.h0]
    return [
        OptionSweep("max_points", (30, 60, s.max_points), "GP data size (offline points)", s.max_points, pl),
        OptionSweep(
            "initial_gains",
            (gains0, [0.5, 0.1], [2.0, 0.1], [1.0, 1.0]),
            "initial gains k̂(0)/ĥ(0)",
            gains0,
            pl,
        ),
        OptionSweep("Z_tilde", (1.0, s.Z_tilde, 20.0), "trigger constant Z̃", s.Z_tilde, pl),
        OptionSweep("start_spread", (2.5, s.start_spread, 7.5), "data start spread", s.start_spread, pl),
        *common,
    ]


def task_options(row: Any) -> dict[str, Any]:
    return {**{k: o.default for k, o in OPTIONS.items()}, **json.loads(row["options"])}


def runs_of(df: Any, plant: str = "pendulum") -> dict[str, ScenarioRun]:
    """``{"pendulum": ScenarioRun}`` with the metrics of every saved run, recomputed from its
    trajectory and keyed by the chapter's run name (dataset 2's run is GP-AFTC at the smallest
    delay, as in the chapter); its ``setup`` is the chapter's Settings of the rows' options."""
    from gpsafe.sim import Trajectory

    rows = df[df["error"].isna() & df["trajectory"].notna()]
    if rows.empty:
        return {}
    opts = {json.dumps(task_options(r), sort_keys=True) for _, r in rows.iterrows()}
    if len(opts) != 1:
        raise ValueError(f"the table holds {len(opts)} option sets; one expected")
    s = settings_of(task_options(rows.iloc[0]))
    mets, paths = {}, {}
    for _, row in rows.iterrows():
        name = run_name(row["scenario"], row["method"])
        mets[name] = ch3._metrics(Trajectory.load(row["trajectory"]), s)
        paths[name] = Path(row["trajectory"])
    a0 = f"gp_aftc_a{s.delays[0]:g}"
    if a0 in mets:
        mets["offline_d2"], paths["offline_d2"] = mets[a0], paths[a0]
    return {"pendulum": ScenarioRun("pendulum", "3.4–3.6", s, {}, paths, mets)}


def sweep(
    out: Path,
    sweeps: Sequence[Any],
    options: Mapping[str, Any],
    quick: bool = True,
    progress: Callable[[str], None] | None = None,
    methods: Mapping[str, Sequence[str]] | None = None,
) -> dict[str, list[ChoiceSweep]]:
    """claim id -> its :class:`ChoiceSweep` rows (:func:`gpsafe.thesis.choices.sweep_claims`)."""
    from gpsafe.thesis.choices import sweep_claims

    meth = dict(methods or (QUICK_METHODS if quick else FULL_METHODS))
    return sweep_claims(
        out, sweeps, meth, options, ch3.claims_of, progress, runs_of=runs_of, scenarios_of=scenarios_of
    )


# ------------------------------------------------------------------------------------ seeds
def seed_stats(
    config: Any,
    options: Mapping[str, Any],
    scenarios: Sequence[str] = tuple(SCENARIOS),
    methods: Mapping[str, Sequence[str]] | None = None,
    client: Any = None,
) -> list[SeedStat]:
    """``gpsafe reproduce ch3 --seeds N`` on the engine: seeds 1..N into ``<out>/ch3/campaign``; a
    failure is a failure to track (the ``violation`` column, see the module doc)."""
    from gpsafe.thesis.seeds import run_seed_campaign, seed_stats_from_table

    c, df = run_seed_campaign(config, "ch3", list(scenarios), methods, options, client)
    s = settings_of({**{k: o.default for k, o in OPTIONS.items()}, **options})
    failure = f" (failure: max ‖ω‖ on [{s.settle:g}, {s.t_final:g}] s > {s.tolerance:g})"

    def label(sc: str) -> str:
        if sc.startswith("ch3-offline-d"):
            return f"offline dataset {sc[-1]}, ᾱ = {_DELAYS[0]:g} s" + failure
        return f"ᾱ = {sc[len('ch3-a') :]} s" + failure

    return seed_stats_from_table(c, df, failed=lambda row: bool(row["violation"]), scenario_label=label)
