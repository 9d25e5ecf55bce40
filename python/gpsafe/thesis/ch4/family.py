"""The Chapter 4 experiments (ACC (4.22), Figs 4.3–4.5) as a campaign family, its seed study and
its open-choice sweeps.

**Scenarios** (one plant, ``acc``: ``gpsafe.systems.acc_ch4``): ``ch4-acc`` (no fault, Fig. 4.3),
``ch4-acc-fault`` (``Δu_F = S|sin t|`` from ``t_F``, Fig. 4.4 and 4.5(a)) and
``ch4-acc-fault-half`` (``0.5 S|sin t|``, Fig. 4.5(b); the FT method still bounds it by
``Δu_F^max = S``). The scenario's second entry is the bias multiple (0, 1, 0.5): a truthy number
where the engine reads "faulted".

**Methods**: the registry names of Chapter 4 with their class-K form —
``clf-hocbf-qp-<form>`` (4.4), ``gp-clf-hocbf-qp-<form>`` (4.14), ``ft-gp-clf-hocbf-qp-<form>``
(4.21) for ``<form>`` in linear, quadratic, sqrt — and the Fig. 4.5 baselines on the linear form,
``gp-adp-ref38`` (ref. [38]) and ``gp-hocbf-no-ft``. Controllers come from
:func:`gpsafe.thesis.ch4.runs.build`, the chapter's own builder.

**A seed** (as :func:`gpsafe.thesis.ch4.runs._seeds`): ``x0`` and onset from
:func:`~gpsafe.thesis.ch4.runs.seed_variation` (``default_rng(10_000 + s)``, scaled by
``seed_jitter``), data noise of form ``k`` from ``default_rng(1000 s + k)``. Per group (seed,
options) the three nominal filters run on the true plant, the (4.9) measurements up to the first
negative level are fitted (:func:`~gpsafe.thesis.ch4.runs.fit_form`: SE-ARD per residual and form,
the GP-ADP on the linear form's ``Δh^r``; likelihood, or the fixed ``hyperparameters`` option).
Seed 0 with ``seed_jitter = 0`` and the default options is the main quick run.

**Episodes** run in the C++ core (CVODE plant, compiled policy): each policy is compiled once per
worker process (key: method, form, gains, ξ, ψ, the FT bound ``S``, the GP-ADP ψ and model class)
and reused across seeds with the seed's GPs and detection time. The bias is applied by the episode
at the control instants from the first one ``≥ t_F`` (zero-order hold); the Python loop of
:mod:`gpsafe.thesis.ch4.runs` also holds it over the piece ``[t_F, next instant)``, so a row
equals the chapter's own run to a tolerance (tested), not bit for bit.

A row's ``violation`` is Chapter 4's seed criterion: some ``β_i < 0`` (strict) along the run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import casadi as ca

from gpsafe.campaign import pipeline
from gpsafe.campaign.families import (
    COMMON_OPTIONS,
    Family,
    GroupData,
    Option,
    count,
    gains,
    nonnegative,
    positive,
    register_family,
    row_metrics,
)
from gpsafe.thesis.ch4 import runs as ch4
from gpsafe.thesis.common import ScenarioRun
from gpsafe.thesis.report import ChoiceSweep, Claim, RunConfig, SeedStat

__all__ = [
    "FAMILY",
    "METHODS",
    "SCENARIOS",
    "claims_of",
    "open_choice_sweeps",
    "options_of",
    "plan",
    "runs_of",
    "scenarios_of",
    "seed_stats",
    "settings_of",
]

FORMS = ch4.FORMS
PLANT = "acc"
#: scenario -> (plant, bias multiple of S; 0: no fault)
SCENARIOS: dict[str, tuple[str, float]] = {
    "ch4-acc": (PLANT, 0.0),
    "ch4-acc-fault": (PLANT, 1.0),
    "ch4-acc-fault-half": (PLANT, 0.5),
}
_FORM_METHODS = ("clf-hocbf-qp", "gp-clf-hocbf-qp", "ft-gp-clf-hocbf-qp")
#: campaign method -> (registry name, class-K form)
METHODS: dict[str, tuple[str, str]] = {
    **{f"{m}-{f}": (m, f) for m in _FORM_METHODS for f in FORMS},
    **{m: (m, "linear") for m in ch4.BASELINES.values()},
}
LABELS = {
    name: ch4.METHODS[m] + ("" if m in ch4.BASELINES.values() else f", {f}")
    for name, (m, f) in METHODS.items()
}
#: ch4's run name prefix of each registry name (its trajectories "<prefix>_<form|full|half>")
_PREFIX = {"clf-hocbf-qp": "nominal", "gp-clf-hocbf-qp": "gp", "ft-gp-clf-hocbf-qp": "ft"}
_KIND = {m: k for k, m in ch4.BASELINES.items()}  # gp-adp-ref38 -> base, gp-hocbf-no-ft -> noft

_HYPER_KEYS = (*(f"{f}_{r}" for f in FORMS for r in ("h", "V")), "adp")


def _hyperparameters(v: Any) -> dict[str, Any]:
    """The ``hyperparameters`` option: ``{"<form>_h"|"<form>_V"|"adp": {length_scale: [2],
    signal_std, noise_std}}``, every number positive and finite."""
    if not isinstance(v, Mapping) or set(v) != set(_HYPER_KEYS):
        raise ValueError(f"option hyperparameters must map exactly {list(_HYPER_KEYS)}, got {v!r}")
    out = {}
    for k in _HYPER_KEYS:
        h = v[k]
        if not isinstance(h, Mapping) or set(h) != {"length_scale", "signal_std", "noise_std"}:
            raise ValueError(
                f"option hyperparameters[{k!r}] needs length_scale, signal_std, noise_std; got {h!r}"
            )
        ls = gains(f"hyperparameters[{k!r}].length_scale")(h["length_scale"])
        out[k] = {
            "length_scale": ls,
            "signal_std": positive(f"hyperparameters[{k!r}].signal_std")(h["signal_std"]),
            "noise_std": positive(f"hyperparameters[{k!r}].noise_std")(h["noise_std"]),
        }
    return out


_QUICK = ch4.Settings(t_final=30.0, dt=0.02, max_points=200, n_restarts=0)  # = ch4.settings(quick)


def _options() -> dict[str, Option]:
    d = _QUICK
    return {
        "dt": dataclasses.replace(COMMON_OPTIONS["dt"], default=d.dt),
        "t_final": Option(
            d.t_final, "horizon [s] of every run, data collection included", positive("t_final")
        ),
        "max_points": dataclasses.replace(COMMON_OPTIONS["max_points"], default=d.max_points),
        "n_restarts": Option(d.n_restarts, "extra likelihood-fit starts per GP", count("n_restarts", 0)),
        "gains": Option(
            [d.gains[f] for f in FORMS],
            "class-K gains of the linear, quadratic and root forms (both levels, every method)",
            gains("gains", 3),
        ),
        "xi": Option(d.xi, "CLF rate: xi(V) = xi * V", positive("xi")),
        "bias_unit": Option(
            d.bias_fraction,
            "bias unit S as a fraction of u_max (bias S|sin t|, FT bound S)",
            positive("bias_unit"),
        ),
        "u_max_g": Option(
            d.u_max_g,
            "input bound ±u_max_g·m g (the bias unit stays in N: a fraction of 0.3 m g)",
            positive("u_max_g"),
        ),
        "fault_onset": Option(
            d.t_F, "fault onset t_F [s] (before the seed's jitter)", positive("fault_onset")
        ),
        "detection_delay": Option(
            d.detection_delay,
            "the FT method detects the fault this long after the onset [s]",
            nonnegative("detection_delay"),
        ),
        "adp_psi": Option(d.adp_psi, "psi of the GP-ADP [38] cone", positive("adp_psi")),
        "adp_input_unit": Option(
            d.adp_input_unit,
            "input unit of the GP-ADP kernel 1 + (u/c)(u'/c), c in N",
            positive("adp_input_unit"),
        ),
        "hyperparameters": Option(
            None,
            "fixed GP hyperparameters (the seed study: the main run's); null: likelihood fit",
            _hyperparameters,
        ),
        "seed_jitter": COMMON_OPTIONS["seed_jitter"],
    }


def settings_of(options: Mapping[str, Any]) -> ch4.Settings:
    """The :class:`~gpsafe.thesis.ch4.runs.Settings` of a task's options."""
    return dataclasses.replace(
        _QUICK,
        t_final=float(options["t_final"]),
        dt=float(options["dt"]),
        max_points=int(options["max_points"]),
        n_restarts=int(options["n_restarts"]),
        gains=dict(zip(FORMS, (float(g) for g in options["gains"]), strict=True)),
        xi=float(options["xi"]),
        bias_fraction=float(options["bias_unit"]),
        u_max_g=float(options["u_max_g"]),
        t_F=float(options["fault_onset"]),
        detection_delay=float(options["detection_delay"]),
        adp_psi=float(options["adp_psi"]),
        adp_input_unit=float(options["adp_input_unit"]),
    )


def options_of(s: ch4.Settings) -> dict[str, Any]:
    """The campaign options of a :class:`~gpsafe.thesis.ch4.runs.Settings` (inverse of :func:`settings_of`)."""
    return {
        "dt": s.dt,
        "t_final": s.t_final,
        "max_points": s.max_points,
        "n_restarts": s.n_restarts,
        "gains": [s.gains[f] for f in FORMS],
        "xi": s.xi,
        "bias_unit": s.bias_fraction,
        "u_max_g": s.u_max_g,
        "fault_onset": s.t_F,
        "detection_delay": s.detection_delay,
        "adp_psi": s.adp_psi,
        "adp_input_unit": s.adp_input_unit,
    }


@dataclasses.dataclass
class Setup:
    """The plant models and the settings of one options set."""

    models: Any
    s: ch4.Settings
    S: float  # bias unit [N]
    v_d: float  # desired speed [m/s] (time to target)


def _plant_key(s: ch4.Settings) -> str:
    """The native plant of an input bound (the bound is part of the true system)."""
    return "ch4-acc" if s.u_max_g == ch4.U_REF_G else f"ch4-acc-umax{s.u_max_g:g}"


def _unit_bias(t: Any) -> Any:
    return ca.fabs(ca.sin(t))


def _policy(method: str, setup: Setup, gps: Mapping[str, Any], detection: float | None) -> pipeline.Policy:
    reg, form = METHODS[method]
    s = setup.s
    key: tuple[Any, ...] = ("ch4", reg, form, s.gains[form], s.xi, s.psi, s.u_max_g)
    if reg == "ft-gp-clf-hocbf-qp":
        key += (setup.S,)
    if reg == "gp-adp-ref38":
        key += (s.adp_psi, type(gps["adp"]).__name__)
    return pipeline.cached_policy(
        key, lambda: pipeline.compile_policy(ch4.build(reg, form, setup.models, dict(gps), s, detection), gps)
    )


def _episode(
    setup: Setup, method: str, gps: Mapping[str, Any], x0: Any, onset: float, mult: float
) -> tuple[Any, float]:
    s = setup.s
    detection = onset + s.detection_delay if mult else None
    pol = _policy(method, setup, gps, detection)
    fault = None
    if mult:
        fault = pipeline.compiled_fault("ch4_acc", 1, _unit_bias, onset, s.dt, mult * setup.S)
    plant = pipeline.native_plant(_plant_key(setup.s), setup.models.true)
    res = pipeline.run_episode(plant, pol, gps, x0, s.t_final, s.dt, detection, fault)
    return pipeline.with_monitors(res.to_trajectory(), setup.models), float(res.seconds)


def run_metrics(traj: Any) -> dict[str, float]:
    """The numbers of one run (:func:`gpsafe.thesis.ch4.runs.summarize`) as floats, with
    ``min_beta = min(β0, β1)``."""
    sm = ch4.summarize(traj)
    met = {k: float(v) for k, v in sm.items() if k != "levels"}
    met["min_beta"] = min(met["min_beta_0"], met["min_beta_1"])
    return met


class Chapter4(Family):
    """The ACC of Chapter 4: no fault, ``S|sin t|`` and ``0.5 S|sin t|`` (Figs 4.3–4.5)."""

    name = "ch4"
    scenarios = SCENARIOS
    labels = LABELS
    options = _options()
    seed_text = (
        "Seed s: v(0) + U[0, 1] m/s, d(0) ± 2 m and t_F ± 0.1 s (detection = onset + delay) from "
        "`numpy.random.default_rng(10_000 + s)` (scaled by seed_jitter), data noise of form k from "
        "`default_rng(1000 s + k)` (variance 0.05). Data: the nominal filter of each form on the true "
        "plant until a level turns negative; GPs by likelihood (or the fixed hyperparameters option). "
        "The bias starts at the first control instant ≥ t_F (zero-order hold in the C++ episode)."
    )
    violation_text = "some β_i < 0 at a control instant of the run (Chapter 4's criterion; C++ episode)"

    def default_methods(self, scenario: str) -> list[str]:
        mult = self.scenario_info(scenario)[1]
        if not mult:
            return [f"{m}-{f}" for m in ("clf-hocbf-qp", "gp-clf-hocbf-qp") for f in FORMS] + list(_KIND)
        fts = [f"ft-gp-clf-hocbf-qp-{f}" for f in (FORMS if mult == 1.0 else ("linear",))]
        return fts + list(_KIND)

    def setup(self, plant: str, options: Mapping[str, Any]) -> Setup:
        from gpsafe.systems.plants import acc_ch4

        if plant != PLANT:
            raise ValueError(f"unknown Chapter 4 plant {plant!r}; known: {PLANT}")
        s = settings_of(options)
        models = acc_ch4(u_max_g=s.u_max_g)
        p = {**models.nominal.params.as_dict(), **models.objective_params.as_dict()}
        return Setup(models, s, ch4.bias_unit(models, s), float(p["v_d"]))

    def collect(self, setup: Setup, options: Mapping[str, Any], seed: int) -> GroupData:
        s, models = setup.s, setup.models
        x0, onset = ch4.seed_variation(models, s, seed, float(options["seed_jitter"]))
        hyper = options.get("hyperparameters")
        plant = pipeline.native_plant(_plant_key(s), models.true)
        gps: dict[str, Any] = {}
        runs: dict[str, Any] = {}
        n_train = {}
        for k, form in enumerate(FORMS):  # the nominal filter of each form on the true plant
            pol = _policy(f"clf-hocbf-qp-{form}", setup, {}, None)
            res = pipeline.run_episode(plant, pol, {}, x0, s.t_final, s.dt, None)
            traj = pipeline.with_monitors(res.to_trajectory(), models)
            runs[form] = (traj, float(res.seconds))
            ds_h, ds_V = ch4.residual_datasets(traj, pol.ctrl, form, s, ch4.data_seed(seed, k))
            fitted, _ = ch4.fit_form(form, ds_h, ds_V, s, seed, True, hyper)
            gps.update(fitted)
            n_train[form] = len(ds_h)
        return GroupData(gps, n_train["linear"], x0, onset, extra={"nominal": runs, "n_data": n_train})

    def episode(
        self, setup: Setup, method: str, faulted: Any, data: GroupData, options: Mapping[str, Any]
    ) -> tuple[Any, float]:
        reg, form = METHODS[method]
        mult = float(faulted)
        if reg == "clf-hocbf-qp" and not mult:  # the data-collection run itself
            traj, seconds = data.extra["nominal"][form]
            return traj, seconds
        return _episode(setup, method, data.gps, data.x0, data.onset, mult)

    def metrics(self, traj: Any, setup: Setup, options: Mapping[str, Any]) -> dict[str, Any]:
        met = run_metrics(traj)
        ttt = traj.time_to_target([setup.v_d], 0.5, states=["v"], stay=True)
        return row_metrics(
            traj, "true.distance", met, time_to_target=ttt, violation=bool(met["min_beta"] < 0)
        )


FAMILY = register_family(Chapter4())


# ------------------------------------------------------------------------------------ seeds
#: the seed study's grid: the runs of one pass of ch4's pipeline
SEED_METHODS: dict[str, list[str]] = {
    "ch4-acc": [f"{m}-{f}" for m in ("clf-hocbf-qp", "gp-clf-hocbf-qp") for f in FORMS],
    "ch4-acc-fault": [f"ft-gp-clf-hocbf-qp-{f}" for f in FORMS] + list(_KIND),
    "ch4-acc-fault-half": ["ft-gp-clf-hocbf-qp-linear", *_KIND],
}


def run_name(scenario: str, method: str) -> str:
    """ch4's name of the run of ``method`` on ``scenario`` (``gp_linear``, ``base_half``, ...);
    ``"<method>@<scenario>"`` for a run the chapter does not make."""
    reg, form = METHODS[method]
    mult = SCENARIOS[scenario][1]
    if reg in _KIND:
        return f"{_KIND[reg]}_{'x0' if not mult else 'full' if mult == 1.0 else 'half'}"
    if reg == "ft-gp-clf-hocbf-qp" and mult == 1.0:
        return f"ft_{form}"
    if reg == "ft-gp-clf-hocbf-qp" and mult == 0.5 and form == "linear":
        return "ft_half"
    if reg != "ft-gp-clf-hocbf-qp" and not mult:
        return f"{_PREFIX[reg]}_{form}"
    return f"{method}@{scenario}"


def seed_stats(
    config: RunConfig, s: ch4.Settings, hyper: Mapping[str, Any], client: Any = None
) -> list[SeedStat]:
    """``gpsafe reproduce ch4 --seeds N`` on the engine: seeds 1..N of one pass of the pipeline
    (:data:`SEED_METHODS`) with the mode's settings and the main run's ``hyper``; a run fails when
    some ``β_i < 0``. Rows in ``<out>/ch4/campaign`` (resumable)."""
    from gpsafe.thesis.seeds import run_seed_campaign, seed_stats_from_table

    opts = {**options_of(s), "hyperparameters": _hyperparameters(hyper)}
    c, df = run_seed_campaign(config, "ch4", list(SEED_METHODS), SEED_METHODS, opts, client)
    stats = seed_stats_from_table(c, df, failed=lambda row: bool(row["min_beta"] < 0))
    cells = [(sc, m) for sc in c.scenarios for m in c.methods_for(sc)]
    out = []
    for st, (sc, m) in zip(stats, cells, strict=True):
        method, scenario = ch4.seed_label(run_name(sc, m))
        out.append(SeedStat(method, scenario, st.runs, st.violations, None))
    return sorted(out, key=lambda st: (st.method, st.scenario))


# ------------------------------------------------------------------------------------ open choices
def _claim_methods() -> dict[str, dict[str, list[str]]]:
    return {
        "R4.1": {"ch4-acc": [f"gp-clf-hocbf-qp-{f}" for f in FORMS]},
        "R4.2": {"ch4-acc-fault": [f"ft-gp-clf-hocbf-qp-{f}" for f in FORMS]},
        "R4.3": {"ch4-acc-fault": list(_KIND), "ch4-acc-fault-half": list(_KIND)},
    }


#: the claims each open choice is swept for (the others do not read it)
SWEPT_FOR = {
    "gains": ("R4.1", "R4.2", "R4.3"),
    "bias_unit": ("R4.2", "R4.3"),
    "u_max_g": ("R4.1", "R4.2"),
    "xi": ("R4.1", "R4.2", "R4.3"),
    "t_final": ("R4.1", "R4.2", "R4.3"),
    "detection_delay": ("R4.2",),
    "adp_psi": ("R4.3",),
    "adp_input_unit": ("R4.3",),
}
_G = [_QUICK.gains[f] for f in FORMS]


def _scaled(factor: float) -> list[float]:
    return [g * factor for g in _G]


def plan(quick: bool) -> list[Any]:
    """The open-choice sweeps (one option at a time, the others at the mode's values): small grids
    in quick mode (each value that changes a policy compiles it once: ~3 s each, cached on disk),
    larger ones in full mode."""
    from gpsafe.thesis.choices import OptionSweep

    L = ch4.CHOICE_LABELS
    q = quick
    grids: dict[str, tuple[Any, ...]] = {
        "gains": tuple(_scaled(f) for f in ((0.5, 1.0, 2.0) if q else (0.25, 0.5, 1.0, 2.0, 4.0))),
        "bias_unit": (0.025, 0.05, 0.1, 0.2) if q else (0.0125, 0.025, 0.05, 0.1, 0.2, 0.4),
        "u_max_g": (0.3, 0.4, 0.6) if q else (0.2, 0.3, 0.4, 0.6, 0.8),
        "xi": (1.0, 2.0) if q else (0.25, 0.5, 1.0, 2.0, 4.0),
        "t_final": (20.0, 30.0) if q else (20.0, 30.0, 40.0, 60.0),
        "detection_delay": (0.0, 1.0) if q else (0.0, 0.25, 0.5, 1.0, 2.0),
        "adp_psi": (1.2, 4.8) if q else (0.6, 1.2, 2.4, 4.8, 9.6),
        "adp_input_unit": (1.0, 1000.0) if q else (1.0, 10.0, 100.0, 1000.0, 4856.0),
    }
    used = options_of(_QUICK if q else ch4.settings(RunConfig(Path("."), quick=False)))
    return [OptionSweep(k, v, L[k], used[k], (PLANT,)) for k, v in grids.items()]


def plan_text(quick: bool) -> str:
    """One line for the report's choices: what was swept, on which grid."""
    parts = [f"{sw.option} {', '.join(_fmt(sw.option, v) for v in sw.values)}" for sw in plan(quick)]
    return (
        f"open choices swept ({'quick' if quick else 'full'} mode; campaign engine, C++ episodes, seed 0 "
        "without jitter, one choice at a time): " + "; ".join(parts)
    )


def _fmt(option: str, v: Any) -> str:
    if option == "gains":
        return f"×{v[0] / _G[0]:g}"
    return f"{v:g}"


def scenarios_of(plant: str) -> list[str]:
    """The Chapter 4 scenarios of ``plant`` (one plant: all three)."""
    return [sc for sc, (p, _) in SCENARIOS.items() if p == plant]


def runs_of(df: Any, plant: str) -> dict[str, ScenarioRun]:
    """The runs of a campaign table, metrics recomputed from the saved trajectories."""
    from gpsafe.thesis.choices import saved_runs

    return saved_runs(df, scenarios_of(plant), lambda traj, sc: {**ch4.summarize(traj)})


def _sm(runs: Mapping[str, ScenarioRun]) -> dict[str, dict[str, Any]]:
    """ch4's run name -> summary, of every run present."""
    return {run_name(sc, m): met for sc, r in runs.items() for m, met in r.metrics.items()}


def _levels(sm: Mapping[str, Mapping[str, Any]], names: Sequence[str]) -> str:
    return ", ".join(f"{n} {min(sm[n]['min_beta_0'], sm[n]['min_beta_1']):.3g}" for n in names)


def claims_of(runs: Mapping[str, ScenarioRun]) -> list[Claim]:
    """The claims R4.1–R4.3 decidable from ``runs`` (one point of a sweep), by ch4's verdict
    functions; ``R4.3 noft``: R4.3 with (4.14) without fault terms as the baseline (shown, not an
    open choice of the claim)."""
    sm = _sm(runs)
    out = []
    if all(f"gp_{f}" in sm for f in FORMS):
        holds, touches, root = ch4.verdict_r41(sm)
        names = [f"gp_{f}" for f in FORMS]
        margins = ", ".join(f"{f} {sm[f'gp_{f}']['mean_margin']:.3g} m" for f in FORMS)
        note = f"min levels {_levels(sm, names)}; margins {margins} (root most: {'yes' if root else 'no'})"
        out.append(Claim("R4.1", "4.3", "", {}, holds, note, touches=touches))
    if all(f"ft_{f}" in sm for f in FORMS):
        holds, touches = ch4.verdict_r42(sm)
        out.append(
            Claim(
                "R4.2",
                "4.4",
                "",
                {},
                holds,
                f"min levels {_levels(sm, [f'ft_{f}' for f in FORMS])}",
                touches=touches,
            )
        )
    for kind, cid in (("base", "R4.3"), ("noft", "R4.3 noft")):
        if f"{kind}_full" in sm and f"{kind}_half" in sm:
            holds, touches = ch4.verdict_r43(sm[f"{kind}_full"], sm[f"{kind}_half"])
            note = f"min levels {_levels(sm, [f'{kind}_full', f'{kind}_half'])}"
            out.append(Claim(cid, "4.5", "", {}, holds, note, touches=touches))
    return out


def open_choice_sweeps(
    out: Path, quick: bool, s: ch4.Settings, progress: Callable[[str], None] | None = None
) -> dict[str, list[ChoiceSweep]]:
    """claim id -> its :class:`ChoiceSweep` per open choice of :func:`plan` (``R4.3`` also the
    comparison row with (4.14) without fault terms, ``counts=False``). The mode's settings ``s``
    are every other option; each choice runs only the methods of the claims it is swept for."""
    from gpsafe.thesis.choices import sweep_claims

    base = options_of(s)
    result: dict[str, list[ChoiceSweep]] = {}
    need = _claim_methods()
    for sw in plan(quick):
        methods: dict[str, list[str]] = {}
        for cid in SWEPT_FOR[sw.option]:
            for sc, ms in need[cid].items():
                methods.setdefault(sc, []).extend(m for m in ms if m not in methods.get(sc, []))
        sw = dataclasses.replace(sw, used=base[sw.option])
        got = sweep_claims(
            out, [sw], methods, base, claims_of, progress, runs_of=runs_of, scenarios_of=scenarios_of
        )
        for cid, sweeps in got.items():
            for one in sweeps:
                one = dataclasses.replace(
                    one, values=[_fmt(sw.option, v) for v in sw.values], used=_fmt(sw.option, sw.used)
                )
                if cid == "R4.3 noft":
                    one = dataclasses.replace(
                        one, choice=f"{one.choice} [baseline {ch4.BASELINE_LABELS['noft']}]", counts=False
                    )
                result.setdefault(cid.split()[0], []).append(one)
    return result
