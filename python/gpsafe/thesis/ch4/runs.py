"""Chapter 4 reproduction: Figures 4.3–4.5 and claims R4.1–R4.3 on the ACC (4.22).

CARLA is replaced by our ACC plant (``gpsafe.systems.acc_ch4``: true rolling resistance
``F_r(v − 2)``), driven as the bundled FMU (default) or natively (CVODE).  Pipeline:

1. **Data** (step (1) of ``docs/chapter4.md``, Experiments): for each class-K form, the nominal
   CLF-HOCBF-QP (4.4) runs on the true plant from the thesis ``x0``; the measurements (4.9) of
   ``Δh^r`` and ``ΔV`` are taken at the interval midpoints until a barrier level turns negative,
   with noise variance 0.05; the datasets are saved with the run.
2. **GPs**: one SE-ARD GP per residual and form, hyperparameters by maximum likelihood.
3. **Fig. 4.3**: GP-CLF-HOCBF-QP (4.14) for the three forms, no fault.
4. **Fig. 4.4**: FT-GP-CLF-HOCBF-QP (4.21) for the three forms under ``Δu_F = S |sin t|`` from
   ``t_F = 0.25`` s, detection at ``t_F``, ``Δu_F^max = S``.
5. **Fig. 4.5**: FT-GP-CLF-HOCBF vs the GP-HOCBF of [38] — the affine-dot-product GP cone
   ``gp-adp-ref38`` on the same data, hyperparameters by likelihood — (linear form) under
   ``S|sin t|`` and ``0.5 S|sin t|``; also (4.14) without fault terms (``gp-hocbf-no-ft``).
6. **Open choices** (beyond the thesis), swept one at a time on the campaign engine
   (:mod:`gpsafe.thesis.ch4.family`: C++ episodes, seed 0 without jitter, every trajectory saved, the
   claims recomputed from the saved files): the class-K gains, the bias unit ``S`` (R4.2, and R4.3
   from the pair of baseline runs (unit, unit/2)), the CLF rate ξ, the horizon, the detection
   time, the GP-ADP ψ and its input unit.

Level claims use the scale-aware tolerance of :func:`gpsafe.thesis.report.level_outcome`.
Every claim's verdict is computed from the trajectories of this run (saved with the run id).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gpsafe.control import SafeController, make
from gpsafe.faults import ActuatorFault
from gpsafe.learning import AffineDotProductGP, CompoundGP, GaussianProcess
from gpsafe.learning.datasets import ResidualDataset, ResidualTarget, residuals_from_trajectory
from gpsafe.sim import Trajectory, plot, safety_monitors, simulate
from gpsafe.systems.plants import PlantModels, acc_ch4
from gpsafe.thesis.common import true_plant
from gpsafe.thesis.report import (
    LEVEL_RTOL,
    NEGATIVE,
    TOUCHES,
    ChapterResult,
    Claim,
    RunConfig,
    SeedStat,
    atomic_write,
    combine_outcomes,
    level_outcome,
    verdict_word,
)

__all__ = [
    "BASELINES",
    "CHOICE_LABELS",
    "FORMS",
    "METHODS",
    "TITLE",
    "Settings",
    "adp_hyper",
    "bias_unit",
    "build",
    "collect_data",
    "data_seed",
    "fit_adp_gp",
    "fit_form",
    "fit_residual_gp",
    "main_hyper",
    "nominal_filter",
    "residual_datasets",
    "run",
    "seed_variation",
    "settings",
    "summarize",
]

TITLE = "Safety under actuator bias faults: GP-CLF-HOCBF and FT-GP-CLF-HOCBF on the ACC (Figs 4.3–4.5)"
FORMS = ("linear", "quadratic", "sqrt")
#: trajectory-name prefix -> registry name of the Fig. 4.5 baselines (ref. [38] is the GP-ADP one)
BASELINES = {"base": "gp-adp-ref38", "noft": "gp-hocbf-no-ft"}
#: labels in figures and claims
BASELINE_LABELS = {"base": "GP-ADP [38]", "noft": "GP-HOCBF (4.14) w/o FT"}
#: the registry names Chapter 4 runs, with their labels
METHODS = {
    "clf-hocbf-qp": "CLF-HOCBF-QP (4.4)",
    "gp-clf-hocbf-qp": "GP-CLF-HOCBF-QP (4.14)",
    "ft-gp-clf-hocbf-qp": "FT-GP-CLF-HOCBF-QP (4.21)",
    "gp-adp-ref38": BASELINE_LABELS["base"],
    "gp-hocbf-no-ft": BASELINE_LABELS["noft"],
}


@dataclass
class Settings:
    """Every number of the Chapter 4 experiments (recorded with the runs)."""

    t_final: float  # s, horizon of every run (data collection included)
    dt: float  # s, control period = sampling interval of (4.9)
    max_points: int  # GP training points per residual (evenly subsampled from the collection)
    n_restarts: int  # extra likelihood-fit starts
    noise_var: float = 0.05  # variance of the measurement noise of (4.9) (thesis)
    psi: float = 1.2  # (thesis)
    #: class-K gain of both levels, per form (not printed: chosen; see docs/chapter4.md)
    gains: dict[str, float] = field(default_factory=lambda: {"linear": 1.0, "quadratic": 0.5, "sqrt": 1.0})
    xi: float = 1.0  # CLF rate xi(V) = xi * V (not printed: chosen)
    t_F: float = 0.25  # s, fault onset (thesis); detection at t_F (Algorithm 4.1, default)
    bias_fraction: float = 0.1  # one throttle unit = this fraction of the drive-force bound 0.3 m g
    u_max_g: float = 0.3  # input bound ±u_max_g·m g (not printed: Chapter 5's; moves R4.1/R4.2, swept)
    detection_delay: float = 0.0  # s, detection at t_F + this (Algorithm 4.1: at t_F; not printed)
    adp_psi: float = 1.2  # ψ of the GP-ADP [38] cone (not printed for Chapter 4: the thesis's ψ)
    #: the input unit of the GP-ADP kernel k(x, x')(1 + (u/c)(u'/c)), in N (not printed)
    adp_input_unit: float = 1.0
    x0_jitter: tuple[float, float] = (1.0, 2.0)  # seeds: v0 ~ U[0, 1] added, d0 ± 2 m
    onset_jitter: float = 0.1  # seeds: t_F ± 0.1 s
    extra: dict[str, Any] = field(default_factory=dict)


def settings(config: RunConfig) -> Settings:
    """Quick mode: 30 s at 50 Hz, 200 GP points; full mode: 40 s at 100 Hz, 400 points, 2 restarts."""
    if config.quick:
        return Settings(t_final=30.0, dt=0.02, max_points=200, n_restarts=0)
    return Settings(t_final=40.0, dt=0.01, max_points=400, n_restarts=2)


# ---------------------------------------------------------------------- pieces
def bias_law(scale: float) -> Any:
    """``Δu_F(t) = scale · |sin t|`` (a named function, so the metadata says what it was)."""

    def abs_sin_bias(t: float) -> float:
        return scale * abs(math.sin(t))

    abs_sin_bias.__name__ = f"abs_sin_bias_{scale:g}N"
    return abs_sin_bias


def collect_data(
    models: PlantModels,
    plant: Any,
    form: str,
    s: Settings,
    seed: int,
    x0: np.ndarray | None = None,
    meta: dict[str, Any] | None = None,
) -> tuple[Trajectory, ResidualDataset, ResidualDataset]:
    """Run the nominal filter (4.4) of ``form`` on the true ``plant`` and measure ``Δh^r`` and ``ΔV``
    (4.9) until a level turns negative (noise ``N(0, noise_var)``, seeded)."""
    ctrl = nominal_filter(models, form, s)
    traj = simulate(
        plant,
        ctrl,
        s.t_final,
        s.dt,
        x0=models.x0 if x0 is None else x0,
        monitors=safety_monitors(models),
        progress=False,
        config={"role": "data collection", "form": form, **(meta or {})},
    )
    return (traj, *residual_datasets(traj, ctrl, form, s, seed, meta))


def nominal_filter(models: PlantModels, form: str, s: Settings) -> SafeController:
    """The nominal CLF-HOCBF-QP (4.4) of ``form`` (the data-collection filter)."""
    return make("clf-hocbf-qp", models, form=form, gains=s.gains[form], xi=s.xi)


def residual_datasets(
    traj: Trajectory,
    ctrl: SafeController,
    form: str,
    s: Settings,
    seed: int,
    meta: dict[str, Any] | None = None,
) -> tuple[ResidualDataset, ResidualDataset]:
    """The measurements (4.9) of ``Δh^r`` and ``ΔV`` along a run of the nominal filter ``ctrl``, up
    to its first negative level (noise ``N(0, noise_var)`` from ``default_rng(seed)``)."""
    rng = np.random.default_rng(seed)
    std = math.sqrt(s.noise_var)
    assert ctrl.clf is not None
    ds_h = residuals_from_trajectory(traj, ResidualTarget(ctrl.barrier), std, rng)
    # ΔV on the same samples as Δh^r: stop where the barrier's levels turn negative
    end = len(ds_h) + 1
    cut = Trajectory({k: traj[k][:end] for k in traj.names}, traj.meta)
    ds_V = residuals_from_trajectory(cut, ResidualTarget(ctrl.clf), std, rng, stop_at_violation=False)
    ds_V.meta.update({k: ds_h.meta[k] for k in ("stopped_at_violation", "t_end")})
    for ds, what in ((ds_h, "delta_h_r"), (ds_V, "delta_V")):
        ds.meta.update(
            {"residual": what, "form": form, "seed": seed, "noise_var": s.noise_var, **(meta or {})}
        )
    return ds_h, ds_V


def fit_residual_gp(ds: ResidualDataset, s: Settings, seed: int, optimize: bool = True) -> GaussianProcess:
    """SE-ARD GP on the state, evenly subsampled to ``max_points``, hyperparameters by likelihood."""
    X, y = _sub(ds, s)
    gp = GaussianProcess(
        length_scale=[5.0, 20.0],
        signal_std=max(float(np.std(y)), 0.05),
        noise_std=math.sqrt(s.noise_var),
        length_scale_bounds=(0.5, 1e3),
        signal_std_bounds=(1e-3, 1e2),
        noise_std_bounds=(1e-2, 10.0),
        n_restarts=s.n_restarts,
        random_state=seed,
    )
    return gp.fit(X, y, optimize=optimize)


def fit_adp_gp(
    ds: ResidualDataset, s: Settings, seed: int, optimize: bool = True, hyper: dict[str, Any] | None = None
) -> AffineDotProductGP | CompoundGP:
    """The affine-dot-product GP of ref. [38] on ``(x, u) → Δh^r``, evenly subsampled like
    :func:`fit_residual_gp`; tied hyperparameters by likelihood (not printed), or ``hyper`` (seeds:
    the main run's) without optimisation.

    The kernel sees the input in units of ``s.adp_input_unit`` N (default 1: newtons, the plant's):
    ``k(x, x')(1 + (u/c)(u'/c))``. For ``c ≠ 1`` the tied fit runs on ``u/c`` and the model is
    returned in newtons as the equal :class:`CompoundGP` (gain part's signal std ``σ/c``), so the
    controllers read it like the ``c = 1`` one."""
    idx = _idx(ds, s)
    c = float(s.adp_input_unit)
    kw = hyper or dict(length_scale=[5.0, 20.0], signal_std=1e-3, noise_std=math.sqrt(s.noise_var))
    gp = AffineDotProductGP(
        n_inputs=1,
        **kw,
        length_scale_bounds=(0.5, 1e3),
        signal_std_bounds=(1e-7, 1e2),
        noise_std_bounds=(1e-2, 10.0),
        n_restarts=s.n_restarts,
        random_state=seed,
    )
    gp.fit(ds.X[idx], ds.U[idx] / c, ds.y[idx], optimize=optimize and hyper is None)
    if c == 1.0:
        return gp
    h = adp_hyper(gp)
    same = CompoundGP(
        n_inputs=1,
        f_length_scale=h["length_scale"],
        f_signal_std=h["signal_std"],
        g_length_scale=h["length_scale"],
        g_signal_std=h["signal_std"] / c,
        noise_std=h["noise_std"],
    )
    same.fit(ds.X[idx], ds.U[idx], ds.y[idx], optimize=False)
    same.adp_hyper_ = h  # the tied hyperparameters in the kernel's unit (what the seeds reuse)
    return same


def adp_hyper(gp: AffineDotProductGP | CompoundGP) -> dict[str, Any]:
    """The tied hyperparameters ``ℓ, σ, σ_n`` of a GP-ADP fit (in the kernel's input unit)."""
    if hasattr(gp, "adp_hyper_"):
        return dict(gp.adp_hyper_)
    theta = np.exp(np.asarray(gp._core.log_params(), dtype=float))  # [ℓ (d), σ_f] per part, σ_n; tied
    d = int(gp.n_features_in_)
    return {"length_scale": theta[:d].tolist(), "signal_std": float(theta[d]), "noise_std": float(theta[-1])}


def level_result(traj: Trajectory) -> str:
    """The worst :func:`~gpsafe.thesis.report.level_outcome` of β0, β1 along a run."""
    return combine_outcomes([level_outcome(traj.diag(f"beta_{i}")[:-1]) for i in (0, 1)])


def summarize(traj: Trajectory) -> dict[str, Any]:
    """The numbers a claim uses, from one trajectory: min β_i (controller), min true h, first
    negative time and depth, mean distance margin, infeasible/fallback steps, ∫|u − u_ref|, and
    the level outcome with the tolerance (positive / touches / negative)."""
    b0, b1 = traj.diag("beta_0")[:-1], traj.diag("beta_1")[:-1]
    h = traj["true.distance"]
    neg = np.flatnonzero((b0 < 0) | (b1 < 0))
    viol = traj.violation("true.distance")
    return {
        "min_beta_0": float(np.nanmin(b0)),
        "min_beta_1": float(np.nanmin(b1)),
        "min_h_true": float(np.nanmin(h)),
        "first_negative_level_t": float(traj.t[neg[0]]) if neg.size else math.nan,
        "h_violation_time": float(viol.duration),
        "h_violation_depth": float(viol.depth),
        "mean_margin": float(traj.mean_margin("true.distance")),
        "infeasible_steps": int(traj.infeasible_steps()),
        "fallback_steps": int(sum(traj.fallbacks_used().values())),
        "input_deviation": float(traj.input_deviation()),
        "max_abs_beta_0": float(np.nanmax(np.abs(b0))),
        "max_abs_beta_1": float(np.nanmax(np.abs(b1))),
        "levels": level_result(traj),
    }


def _min_level(sm: dict[str, float]) -> float:
    return min(sm["min_beta_0"], sm["min_beta_1"])


def _negatives(sm: dict[str, dict[str, float]], prefix: str) -> str:
    """Which forms had a negative level, with the minima (for the claim comments)."""
    bad = [
        f"{f} (β0 {sm[prefix + f]['min_beta_0']:.2g}, β1 {sm[prefix + f]['min_beta_1']:.2g}, "
        f"min d − 10 = {sm[prefix + f]['min_h_true']:.2g} m)"
        + ("" if sm[prefix + f]["levels"] == NEGATIVE else ", within tolerance")
        for f in FORMS
        if _min_level(sm[prefix + f]) <= 0
    ]
    return "none" if not bad else "; ".join(bad)


# ---------------------------------------------------------------------- figures
def _plot_states(trajs: dict[str, Trajectory], models: PlantModels, title: str, path: Path) -> Path:
    """(v, d) with the leader speed, v_d and the safe distance; β0 = h = d − D [m], β1 [m/s] with the
    zero line (symlog); one legend, one time range, axes squashed by a few samples clipped."""
    p = {**models.nominal.params.as_dict(), **models.objective_params.as_dict()}
    fig, ax = plot.figure_grid(2, 2, title=title, figsize=(11, 7.2), sharex=True)
    leader = [
        plot.HLine(p["v0"], "leader speed v0", "k", ":", 1.2),
        plot.HLine(p["v_d"], "desired speed v_d", "gray", "--", 1.2),
    ]
    plot.draw_series(ax[0, 0], trajs, "x.v", ylabel="v [m/s]", title="(a) speed", hlines=leader)
    safe = [plot.HLine(p["D"], _ZERO.label, "r", "--", 1)]
    plot.draw_series(ax[1, 0], trajs, "x.d", ylabel="d [m]", title="(a) distance", hlines=safe)
    plot.draw_levels(
        ax[0, 1], trajs, "diag.beta_0", ylabel="β0(x) [m]", title="(b) β0 = d − D", zero=_ZERO, linthresh=0.1
    )
    plot.draw_levels(
        ax[1, 1], trajs, "diag.beta_1", ylabel="β1(x) [m/s]", title="(b) β1", zero=_ZERO, linthresh=0.1
    )
    plot.finish_figure(fig, xlim=plot.horizon(trajs))
    return plot.save_figure(fig, path, formats=("png",), dpi=110)[0]


def _plot_comparison(groups: dict[str, dict[str, Trajectory]], title: str, path: Path) -> Path:
    """β0 [m], β1 [m/s] (rows) of each group of runs (columns), zero line, symlog, one legend."""
    fig = plot.plot_comparison(
        groups,
        {"diag.beta_0": "β0(x) [m]", "diag.beta_1": "β1(x) [m/s]"},
        title=title,
        figsize=(5.5 * len(groups), 7.2),
        zero=_ZERO,
        linthresh=0.1,
    )
    return plot.save_figure(fig, path, formats=("png",), dpi=110)[0]


#: the zero line of the level panels; the safe distance d = D is the same boundary, drawn alike
_ZERO = plot.HLine(0.0, "safety boundary (d = D, βi = 0)", color="r", ls="--", lw=1)


# ---------------------------------------------------------------------- the experiments
class _Runner:
    """Runs one experiment: builds controllers, simulates, saves with the run id."""

    def __init__(self, models: PlantModels, plant: Any, s: Settings, config: RunConfig, outdir: Path) -> None:
        self.models, self.plant, self.s, self.config, self.outdir = models, plant, s, config, outdir
        self.monitors = safety_monitors(models)

    def sim(
        self,
        ctrl: SafeController,
        x0: np.ndarray,
        faults: Any = None,
        name: str | None = None,
        user: dict[str, Any] | None = None,
    ) -> Trajectory:
        cfg = {"run_id": self.config.run_id, "experiment": name, **(user or {})}
        traj = simulate(
            self.plant,
            ctrl,
            self.s.t_final,
            self.s.dt,
            x0=x0,
            faults=faults,
            monitors=self.monitors,
            progress=False,
            config=cfg,
        )
        traj.meta["run_id"] = self.config.run_id
        traj.meta["experiment"] = name
        return traj

    def save(self, traj: Trajectory, name: str) -> Path:
        return traj.save(self.outdir / "traj" / f"{name}.npz")


def _fault(s: Settings, scale: float, onset: float) -> ActuatorFault:
    return ActuatorFault(onset, bias=bias_law(scale), name=f"bias {scale:g}|sin t| N")


#: the input bound [m g] the bias unit is a fraction of (the chapter's main value of ``u_max_g``)
U_REF_G = 0.3


def bias_unit(models: PlantModels, s: Settings) -> float:
    """The bias unit ``S = bias_fraction · 0.3 m g`` [N] (``Δu_F = S|sin t|``, ``Δu_F^max = S``): a
    fraction of the chapter's input bound, kept in newtons when the bound ``u_max_g`` is swept."""
    return s.bias_fraction * float(models.nominal.u_bounds[0, 1]) * U_REF_G / s.u_max_g


def build(
    method: str,
    form: str,
    models: PlantModels,
    gps: dict[str, Any],
    s: Settings,
    detection_time: float | None = None,
) -> SafeController:
    """The controller of registry name ``method`` (:data:`METHODS`) for class-K ``form`` on the GPs
    ``gps`` (``{"<form>_h", "<form>_V", "adp"}`` of :func:`fit_form`), with the settings' gains,
    ξ and ψ; the FT method with ``Δu_F^max = S`` detecting at ``detection_time``. The one builder
    of the experiments and of the campaign family (:mod:`gpsafe.thesis.ch4.family`)."""
    if method not in METHODS:
        raise ValueError(f"unknown Chapter 4 method {method!r}; known: {', '.join(METHODS)}")
    if form not in FORMS:
        raise ValueError(f"unknown class-K form {form!r}; known: {', '.join(FORMS)}")
    if method == "clf-hocbf-qp":
        return nominal_filter(models, form, s)
    common: dict[str, Any] = {"form": form, "gains": s.gains[form], "xi": s.xi, "psi": s.psi}
    if method == "gp-adp-ref38":
        return make(method, models, gp=gps["adp"], **{**common, "psi": s.adp_psi})
    learned = {"gp_h": gps[f"{form}_h"], "gp_V": gps[f"{form}_V"]}
    if method == "ft-gp-clf-hocbf-qp":
        ft = {"du_max": bias_unit(models, s), "detection_time": detection_time}
        return make(method, models, **learned, **ft, **common)
    return make(method, models, **learned, **common)


def _experiment(
    models: PlantModels,
    runner: _Runner,
    s: Settings,
    seed: int,
    x0: np.ndarray,
    onset: float,
    save: bool,
    optimize: bool = True,
    hyper: dict[str, Any] | None = None,
) -> tuple[dict[str, Trajectory], dict[str, Any]]:
    """One pass: data + GPs per form, then every scenario. Returns trajectories and fit info."""
    S = bias_unit(models, s)
    trajs: dict[str, Trajectory] = {}
    info: dict[str, Any] = {"bias_scale_N": S}
    gps: dict[str, Any] = {}
    for k, form in enumerate(FORMS):
        col, ds_h, ds_V = collect_data(
            models, runner.plant, form, s, seed=data_seed(seed, k), meta={"run_id": runner.config.run_id}
        )
        col.meta["run_id"] = runner.config.run_id
        trajs[f"nominal_{form}"] = col
        fitted, info[form] = fit_form(form, ds_h, ds_V, s, seed, optimize, hyper)
        gps.update(fitted)
        if "adp" in fitted:
            info["adp"] = adp_hyper(gps["adp"])
        if save:
            atomic_write(runner.outdir / "data" / f"{form}_delta_h_r.npz", ds_h.save)
            atomic_write(runner.outdir / "data" / f"{form}_delta_V.npz", ds_V.save)
    detect = onset + s.detection_delay
    for form in FORMS:
        ctrl = build("gp-clf-hocbf-qp", form, models, gps, s)
        trajs[f"gp_{form}"] = runner.sim(ctrl, x0, name=f"gp_{form}", user={"form": form})
        ctrl = build("ft-gp-clf-hocbf-qp", form, models, gps, s, detect)
        trajs[f"ft_{form}"] = runner.sim(
            ctrl, x0, _fault(s, S, onset), name=f"ft_{form}", user={"form": form, "bias_N": S}
        )
    for kind, method in BASELINES.items():
        for label, mult in (("half", 0.5), ("full", 1.0)):
            trajs[f"{kind}_{label}"] = runner.sim(
                build(method, "linear", models, gps, s),
                x0,
                _fault(s, mult * S, onset),
                name=f"{kind}_{label}",
                user={"bias_N": mult * S, "method": method},
            )
    ft = build("ft-gp-clf-hocbf-qp", "linear", models, gps, s, detect)
    trajs["ft_half"] = runner.sim(ft, x0, _fault(s, 0.5 * S, onset), name="ft_half", user={"bias_N": 0.5 * S})
    return trajs, {**info, "gps": gps}


def data_seed(seed: int, k: int) -> int:
    """The noise seed of the data of form number ``k`` in seed ``seed``'s pass."""
    return 1000 * int(seed) + k


def fit_form(
    form: str,
    ds_h: ResidualDataset,
    ds_V: ResidualDataset,
    s: Settings,
    seed: int,
    optimize: bool = True,
    hyper: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The GPs of one form's data: ``({"<form>_h", "<form>_V"[, "adp"]: GP}, fit info)``; the
    linear form also fits the GP-ADP of ref. [38] on the same ``Δh^r``. Hyperparameters by
    likelihood, or ``hyper`` (``{"<form>_h": {...}, ..., "adp": {...}}``, seeds: the main run's)."""
    if hyper is not None:  # seeds: refit the data with the main run's hyperparameters
        gp_h = GaussianProcess(**hyper[f"{form}_h"]).fit(*_sub(ds_h, s), optimize=False)
        gp_V = GaussianProcess(**hyper[f"{form}_V"]).fit(*_sub(ds_V, s), optimize=False)
    else:
        gp_h = fit_residual_gp(ds_h, s, seed, optimize)
        gp_V = fit_residual_gp(ds_V, s, seed, optimize)
    gps: dict[str, Any] = {f"{form}_h": gp_h, f"{form}_V": gp_V}
    info = {
        "n_data": len(ds_h),
        "t_end_collection": ds_h.meta.get("t_end"),
        "gp_h": _hyper(gp_h),
        "gp_V": _hyper(gp_V),
    }
    if form == "linear":  # ref. [38]: the affine-dot-product GP of the same Δh^r data
        gps["adp"] = fit_adp_gp(ds_h, s, seed, optimize, None if hyper is None else hyper["adp"])
    return gps, info


def main_hyper(info: dict[str, Any]) -> dict[str, Any]:
    """The hyperparameters of a pass's fits (``_experiment``'s info) in :func:`fit_form`'s ``hyper`` form."""
    hyper: dict[str, Any] = {f"{f}_{r}": _gp_kwargs(info[f][f"gp_{r}"]) for f in FORMS for r in ("h", "V")}
    hyper["adp"] = dict(info["adp"])
    return hyper


def seed_variation(
    models: PlantModels, s: Settings, seed: int, jitter: float = 1.0
) -> tuple[np.ndarray, float]:
    """``(x0, fault onset)`` of seed ``seed``: ``v(0) + U[0, 1]``, ``d(0) ± 2`` m, ``t_F ± 0.1`` s
    (``Settings.x0_jitter``, ``onset_jitter``) from ``default_rng(10_000 + seed)``; ``jitter``
    scales the draws (0: the thesis ``x0`` and ``t_F``)."""
    rng = np.random.default_rng(10_000 + int(seed))
    dx = np.array([rng.uniform(0, s.x0_jitter[0]), rng.uniform(-s.x0_jitter[1], s.x0_jitter[1])])
    onset = max(0.01, s.t_F + jitter * rng.uniform(-s.onset_jitter, s.onset_jitter))
    return models.x0 + jitter * dx, float(onset)


def _idx(ds: ResidualDataset, s: Settings) -> np.ndarray:
    return np.unique(np.linspace(0, len(ds) - 1, min(len(ds), s.max_points)).round().astype(int))


def _sub(ds: ResidualDataset, s: Settings) -> tuple[np.ndarray, np.ndarray]:
    idx = _idx(ds, s)
    return ds.X[idx], ds.y[idx]


def _hyper(gp: GaussianProcess) -> dict[str, Any]:
    return {
        "length_scale": [float(v) for v in gp.length_scale_],
        "signal_std": float(gp.signal_std_),
        "noise_std": float(gp.noise_std_),
    }


def _gp_kwargs(info: dict[str, Any]) -> dict[str, Any]:
    return {
        "length_scale": info["length_scale"],
        "signal_std": info["signal_std"],
        "noise_std": info["noise_std"],
    }


def run(config: RunConfig) -> ChapterResult:
    """Run the Chapter 4 experiments (see module doc) and return the claims with their numbers."""
    t_start = time.perf_counter()
    s = settings(config)
    models = acc_ch4(u_max_g=s.u_max_g)
    outdir = Path(config.outdir) / "ch4"
    outdir.mkdir(parents=True, exist_ok=True)
    plant = true_plant(models.true, config, units={"v": "m/s", "d": "m", "force": "N"})
    runner = _Runner(models, plant, s, config, outdir)
    u_max = float(models.nominal.u_bounds[0, 1])
    S = bias_unit(models, s)

    trajs, info = _experiment(models, runner, s, seed=0, x0=models.x0, onset=s.t_F, save=True)
    gps = info.pop("gps")
    # both baselines without any fault (does the GP learn the residual?)
    for kind, method in BASELINES.items():
        trajs[f"{kind}_x0"] = runner.sim(
            build(method, "linear", models, gps, s),
            models.x0,
            name=f"{kind}_x0",
            user={"bias_N": 0.0, "method": method},
        )
    paths = {name: runner.save(tr, name) for name, tr in trajs.items()}
    sm = {name: summarize(tr) for name, tr in trajs.items()}

    figures = [
        _plot_states(
            {f: trajs[f"gp_{f}"] for f in FORMS},
            models,
            "Fig. 4.3 — GP-CLF-HOCBF, forms 1–3 (linear, quadratic, sqrt), no fault",
            outdir / "fig4_3_gp_clf_hocbf.png",
        ),
        _plot_states(
            {f: trajs[f"ft_{f}"] for f in FORMS},
            models,
            f"Fig. 4.4 — FT-GP-CLF-HOCBF, forms 1–3, bias {S:.0f}|sin t| N from t_F = {s.t_F} s",
            outdir / "fig4_4_ft_gp_clf_hocbf.png",
        ),
        _plot_comparison(
            {
                f"({tag}) bias {m * S:.0f}|sin t| N": {
                    "FT-GP-CLF-HOCBF": trajs["ft_linear" if label == "full" else "ft_half"],
                    **{BASELINE_LABELS[k]: trajs[f"{k}_{label}"] for k in BASELINES},
                }
                for tag, label, m in (("a", "full", 1.0), ("b", "half", 0.5))
            },
            "Fig. 4.5 — FT-GP-CLF-HOCBF vs GP-ADP [38] and (4.14) without fault terms (linear form)",
            outdir / "fig4_5_comparison.png",
        ),
        _plot_states(
            {f: trajs[f"nominal_{f}"] for f in FORMS},
            models,
            "Data collection — nominal CLF-HOCBF-QP (4.4) on the true plant (data up to the first β_i < 0)",
            outdir / "data_collection_nominal.png",
        ),
    ]

    claims = _claims(sm, s, S)
    choices = _choices(s, S, u_max, config, info)
    if config.sweeps:
        _open_choice_sweeps(config, s, claims, choices)
    seed_stats = _seed_stats(models, runner, s, info, config, choices) if config.seeds else []
    choices.append(f"wall time of this chapter: {time.perf_counter() - t_start:.1f} s")
    return ChapterResult(
        chapter="ch4",
        title=TITLE,
        claims=claims,
        figures=figures,
        trajectories=paths,
        choices=choices,
        seed_stats=seed_stats,
    )


def verdict_r41(sm: dict[str, dict[str, Any]], prefix: str = "") -> tuple[bool, bool, bool]:
    """R4.1 on the runs ``prefix + gp_<form>``: ``(holds, touches, root form most conservative)``;
    levels with the tolerance (touching is not violating)."""
    out = combine_outcomes([sm[f"{prefix}gp_{f}"]["levels"] for f in FORMS])
    margins = {f: sm[f"{prefix}gp_{f}"]["mean_margin"] for f in FORMS}
    root_most = margins["sqrt"] > max(margins["linear"], margins["quadratic"])
    return out != NEGATIVE and root_most, out == TOUCHES, root_most


def verdict_r42(sm: dict[str, dict[str, Any]], prefix: str = "") -> tuple[bool, bool]:
    """R4.2 on the runs ``prefix + ft_<form>``: ``(holds, touches)``."""
    out = combine_outcomes([sm[f"{prefix}ft_{f}"]["levels"] for f in FORMS])
    return out != NEGATIVE, out == TOUCHES


def verdict_r43(full: dict[str, Any], half: dict[str, Any]) -> tuple[bool, bool]:
    """R4.3 from a baseline's run under a bias and under half of it: ``(holds, touches)`` — negative
    (beyond the tolerance) under the full bias, not negative under the half."""
    holds = full["levels"] == NEGATIVE and half["levels"] != NEGATIVE
    return holds, holds and half["levels"] == TOUCHES


#: the labels of the swept open choices (``gpsafe.thesis.ch4.family.plan``: one option each)
CHOICE_LABELS = {
    "gains": "class-K gain factor (every gain × factor)",
    "bias_unit": "bias unit S/u_max (Δu_F = S|sin t|, Δu_F^max = S)",
    "u_max_g": "input bound u_max [m g] (the bias unit kept in N)",
    "xi": "CLF rate ξ (ξ(V) = ξ·V)",
    "t_final": "horizon [s] (data collection and every run)",
    "detection_delay": "detection delay after t_F [s]",
    "adp_psi": "GP-ADP [38] ψ",
    "adp_input_unit": "GP-ADP [38] input unit [N] (kernel 1 + (u/c)(u'/c))",
}
_L = CHOICE_LABELS
#: the reading of (4.9) an independent implementation took (issue 29), not the package's
READING_49 = (
    "reading of (4.9): the package's residual data cancel α_r (the known class-K part) exactly; the "
    "printed (4.9) can be read as biasing them by −α2(β1)"
)
OPEN_CHOICES = {
    "R4.1": [
        _L["gains"],
        _L["u_max_g"],
        _L["xi"],
        _L["t_final"],
        "control period",
        "GP points and hyperparameter fit",
        READING_49,
    ],
    "R4.2": [_L["gains"], _L["u_max_g"], _L["bias_unit"], _L["detection_delay"], _L["xi"], _L["t_final"]],
    "R4.3": [
        _L["bias_unit"],
        _L["gains"],
        _L["adp_psi"],
        _L["adp_input_unit"],
        "GP-ADP [38] hyperparameters (likelihood fit)",
        _L["xi"],
        _L["t_final"],
    ],
}


def _claims(sm: dict[str, dict[str, Any]], s: Settings, S: float) -> list[Claim]:
    # R4.1 -------------------------------------------------------------------------------------
    m41: dict[str, Any] = {}
    for f in FORMS:
        g = sm[f"gp_{f}"]
        m41[f"{f}.min_beta_0"] = g["min_beta_0"]
        m41[f"{f}.min_beta_1"] = g["min_beta_1"]
        m41[f"{f}.levels"] = g["levels"]
        m41[f"{f}.min_d_minus_10"] = g["min_h_true"]
        m41[f"{f}.mean_margin_m"] = g["mean_margin"]
        m41[f"{f}.infeasible_steps"] = g["infeasible_steps"]
    for f in FORMS:
        n = sm[f"nominal_{f}"]
        m41[f"nominal_{f}.min_level"] = _min_level(n)
        m41[f"nominal_{f}.first_negative_t"] = n["first_negative_level_t"]
    holds41, touch41, root_most = verdict_r41(sm)
    margins = {f: sm[f"gp_{f}"]["mean_margin"] for f in FORMS}
    most = max(margins, key=margins.get)  # type: ignore[arg-type]
    c41 = Claim(
        "R4.1",
        "4.3",
        "GP-CLF-HOCBF: d > 10, β0, β1 > 0 for all three forms; root form most conservative",
        m41,
        holds41,
        f"levels ≤ 0: {_negatives(sm, 'gp_')}; most conservative by mean distance margin: "
        f"{most} ({margins[most]:.3g} m; quadratic gain {s.gains['quadratic']:g}) — root form most "
        f"conservative: {'yes' if root_most else 'no'}",
        touches=touch41,
        open_choices=list(OPEN_CHOICES["R4.1"]),
    )
    # R4.2 -------------------------------------------------------------------------------------
    m42: dict[str, Any] = {"bias_scale_N": S, "du_max_N": S}
    for f in FORMS:
        g = sm[f"ft_{f}"]
        m42[f"{f}.min_beta_0"] = g["min_beta_0"]
        m42[f"{f}.min_beta_1"] = g["min_beta_1"]
        m42[f"{f}.levels"] = g["levels"]
        m42[f"{f}.mean_margin_m"] = g["mean_margin"]
        m42[f"{f}.infeasible_steps"] = g["infeasible_steps"]
    holds42, touch42 = verdict_r42(sm)
    c42 = Claim(
        "R4.2",
        "4.4",
        "FT-GP-CLF-HOCBF keeps β0, β1 > 0 under |sin t| bias",
        m42,
        holds42,
        f"levels ≤ 0: {_negatives(sm, 'ft_')}",
        touches=touch42,
        open_choices=list(OPEN_CHOICES["R4.2"]),
    )
    # R4.3 -------------------------------------------------------------------------------------
    full, half = sm["base_full"], sm["base_half"]
    m43: dict[str, Any] = {
        "base_full.min_beta_0": full["min_beta_0"],
        "base_full.min_beta_1": full["min_beta_1"],
        "base_full.first_negative_t": full["first_negative_level_t"],
        "base_full.h_violation_time_s": full["h_violation_time"],
        "base_full.h_violation_depth_m": full["h_violation_depth"],
        "base_half.min_beta_0": half["min_beta_0"],
        "base_half.min_beta_1": half["min_beta_1"],
        "base_no_fault.min_level": _min_level(sm["base_x0"]),
        "noft_no_fault.min_level": _min_level(sm["noft_x0"]),
        "noft_full.min_level": _min_level(sm["noft_full"]),
        "noft_half.min_level": _min_level(sm["noft_half"]),
        "ft_full.min_level": _min_level(sm["ft_linear"]),
        "ft_half.min_level": _min_level(sm["ft_half"]),
    }
    holds43, touch43 = verdict_r43(full, half)
    noft = verdict_word(*verdict_r43(sm["noft_full"], sm["noft_half"]))
    c43 = Claim(
        "R4.3",
        "4.5",
        "GP-HOCBF [38] goes negative under |sin t|, stays positive under 0.5|sin t|",
        m43,
        holds43,
        f"[38] = GP-ADP (affine-dot-product GP, ψ = {s.adp_psi:g}): negative under full bias: "
        f"{'yes' if full['levels'] == NEGATIVE else 'no'}; not negative under half: "
        f"{'yes' if half['levels'] != NEGATIVE else 'no'} (min levels {_min_level(full):.3g}, "
        f"{_min_level(half):.3g}; bias unit {S:.0f} N); with (4.14) without fault terms as the baseline "
        f"the claim {noft}",
        touches=touch43,
        open_choices=list(OPEN_CHOICES["R4.3"]),
    )
    return [c41, c42, c43]


#: the campaign engine's Chapter 4 family (the layer above the experiments: loaded by name)
ENGINE = "gpsafe.thesis.ch4.family"


def _engine(choices: list[str], what: str) -> Any:
    """The Chapter 4 campaign module, or None (recorded in ``choices``) without the campaign extra."""
    import importlib

    try:
        return importlib.import_module(ENGINE)
    except ImportError as exc:
        choices.append(f"{what} not on the campaign engine: it is unavailable ({exc})")
        return None


def _open_choice_sweeps(config: RunConfig, s: Settings, claims: list[Claim], choices: list[str]) -> None:
    """Each claim's verdict across the open choices of :func:`gpsafe.thesis.ch4.family.plan`, on the
    campaign engine (C++ episodes, seed 0 without jitter; needs dask and pyarrow)."""
    engine = _engine(choices, "open-choice sweeps (not run)")
    if engine is None:
        return
    sweeps = engine.open_choice_sweeps(
        Path(config.outdir) / "ch4" / "open_choices",
        config.quick,
        s,
        progress=print if config.progress else None,
    )
    for c in claims:
        c.sweeps += sweeps.get(c.id, [])
    choices.append(engine.plan_text(config.quick))


def _seed_stats(
    models: PlantModels,
    runner: _Runner,
    s: Settings,
    info: dict[str, Any],
    config: RunConfig,
    choices: list[str],
) -> list[SeedStat]:
    """``--seeds N``: with ``--plant native`` on the campaign engine (C++ episodes on a Dask
    LocalCluster, rows in ``<out>/ch4/campaign``, resumable) when dask and pyarrow are installed;
    otherwise (FMU plant, or no campaign extra) the sequential :func:`_seeds`."""
    if config.plant == "native":
        engine = _engine(choices, "seed study (sequential instead)")
        if engine is not None:
            return engine.seed_stats(config, s, main_hyper(info))
    return _seeds(models, runner, s, info, config)


def _seeds(
    models: PlantModels, runner: _Runner, s: Settings, info: dict[str, Any], config: RunConfig
) -> list[SeedStat]:
    """Repeat every scenario over seeds: data noise, x0 jitter, fault-onset jitter. A run counts as
    a violation when some β_i < 0 on it. GPs are refitted with the main run's hyperparameters
    (sequential: the Python loop on the configured plant)."""
    hyper = main_hyper(info)
    counts: dict[tuple[str, str], list[int]] = {}
    for i in range(1, config.seeds + 1):
        x0, onset = seed_variation(models, s, i)
        trajs, _ = _experiment(models, runner, s, seed=i, x0=x0, onset=onset, save=False, hyper=hyper)
        for name, tr in trajs.items():
            method, scenario = seed_label(name)
            counts.setdefault((method, scenario), []).append(int(_min_level(summarize(tr)) < 0))
    return [
        SeedStat(method, scenario, len(v), sum(v), None) for (method, scenario), v in sorted(counts.items())
    ]


def seed_label(name: str) -> tuple[str, str]:
    kind, _, rest = name.partition("_")
    method = {
        "nominal": "clf-hocbf-qp",
        "gp": "gp-clf-hocbf-qp",
        "ft": "ft-gp-clf-hocbf-qp",
        **BASELINES,
    }[kind]
    if rest in FORMS:
        scenario = ("no fault" if kind in ("nominal", "gp") else "bias S|sin t|") + f", {rest}"
    else:
        scenario = {"full": "bias S|sin t|, linear", "half": "bias 0.5 S|sin t|, linear"}[rest]
    return method, scenario + " (violation: some β_i < 0)"


def _adp_text(info: dict[str, Any]) -> str:
    a = info["adp"]
    return f"l = {np.round(a['length_scale'], 3).tolist()}, σ = {a['signal_std']:.3g}, σ_n = {a['noise_std']:.3g}"


def _choices(s: Settings, S: float, u_max: float, config: RunConfig, info: dict[str, Any]) -> list[str]:
    mode = "quick" if config.quick else "full"
    out = [
        "CARLA is replaced by the ACC plant acc_ch4 (4.22) as "
        + ("the bundled FMU (fmpy, Model Exchange)" if config.plant == "fmu" else "the native CVODE plant")
        + "; the 'training course' and the 'test course' are the same scenario from x0 = [0, 31.14]",
        f"leader speed v0 = 13.89 m/s, u ∈ ±{s.u_max_g:g} m g = ±{u_max:.0f} N (not printed; an open choice of "
        "R4.1/R4.2, swept), true resistance F_r(v − 2) (acc_ch4 defaults)",
        READING_49,
        f"{mode} mode: horizon {s.t_final:g} s, control/sampling period {s.dt:g} s "
        "(the thesis horizon is not printed; the approach to the leader takes about 20 s with these "
        "input bounds, so the horizon covers the approach and the steady following)",
        f"class-K gains (not printed; both levels, same for every method): {s.gains}; the quadratic gain "
        "is the largest of 1, 0.5, 0.25, ... for which the nominal filter on the NOMINAL model (design "
        "check, no uncertainty) needs no fallback under the input bounds (k = 1 does: 34 infeasible "
        "steps); sign-preserving quadratic (k s)|k s| and root sign(s)sqrt(k|s|) (= thesis forms for s ≥ 0)",
        f"CLF rate ξ(V) = {s.xi:g}·V (not printed); CLF slack free; H = diag(2/m², 2), F = [−2F_r/m², 0]",
        f"data: nominal filter of each form on the true plant, (4.9) at the midpoints with α_r cancelled "
        f"(docs/methods.md, residual measurements), noise variance {s.noise_var:g} on both residuals, cut at the first negative level; "
        f"GP on x = [v, d], SE-ARD, ML hyperparameters, at most {s.max_points} points (even subsample), "
        f"{s.n_restarts} restarts",
        f"bias unit: one CARLA throttle unit = {s.bias_fraction:g}·u_max = {S:.1f} N (the thesis's unit is "
        "unknown; a full-throttle unit u_max would leave the FT filter no braking authority in the worst "
        f"case, since u ≥ −u_max and Δu_F^max = u_max), so Δu_F = {S:.1f}|sin t| N and Δu_F^max = {S:.1f} N",
        f"fault at t_F = {s.t_F} s, detection at t_F + {s.detection_delay:g} s (Algorithm 4.1; the detector "
        "is not modelled); "
        "no data is added after the fault (the GPs are offline, fitted before the test runs)",
        "baseline GP-HOCBF [38] = gp-adp-ref38: the affine-dot-product GP of ref. [38] (one SE kernel shared by "
        "the drift and the input part, k(x, x')(1 + u u'), u in N) fitted to the same Δh^r data as the linear "
        f"form's GP, tied hyperparameters by likelihood ({_adp_text(info)}), ψ = {s.adp_psi:g} on the joint "
        "cone ψ‖Σ^{1/2}[1; u]‖, the same CLF row, no fault terms; linear form as in the thesis's comparison. "
        "Also run: gp-hocbf-no-ft, (4.14) without fault terms (the package's baseline before issue 16)",
        f"level claims: a level whose minimum lies in [−{LEVEL_RTOL:g}·max|β|, 0] along the run touches zero "
        "within tolerance (not a violation); R4.3's 'negative' means below that",
        "open choices swept on the campaign engine (see the claims' sweep rows)"
        if config.sweeps
        else "open-choice sweeps not run (sweeps off)",
        "infeasible QP → hybrid braking law of Remark 4.5.1 (u = −u_max sign v), logged as fallback",
        "conservatism = time-average of the true distance margin d − 10 over the run (mean_margin)",
        "nominal 1 − ρ: none — ψ = 1.2 is below any value Lemma 2.1.1 gives (ψ² = 2B + 300γ ln³((N+1)/ρ) "
        "> 1.44 for N ≥ 1, ρ < 1), so the method has no stated ρ; seed statistics report the rate only",
    ]
    for f in FORMS:
        fi = info[f]
        out.append(
            f"GP fit ({f}): {fi['n_data']} measurements up to t = {fi['t_end_collection']:.2f} s; "
            f"Δh^r l = {np.round(fi['gp_h']['length_scale'], 3).tolist()}, σ_f = {fi['gp_h']['signal_std']:.3g}, "
            f"σ_n = {fi['gp_h']['noise_std']:.3g}; ΔV l = {np.round(fi['gp_V']['length_scale'], 3).tolist()}, "
            f"σ_f = {fi['gp_V']['signal_std']:.3g}, σ_n = {fi['gp_V']['noise_std']:.3g}"
        )
    if config.seeds:
        out.append(
            f"seeds: {config.seeds}; per seed new data noise, v(0) + U[0, {s.x0_jitter[0]:g}] m/s, "
            f"d(0) ± {s.x0_jitter[1]:g} m, t_F ± {s.onset_jitter:g} s (detection = onset); GPs refitted on "
            "the new data with the main run's hyperparameters"
        )
    out.append(f"settings: {asdict(s)}")
    return out
