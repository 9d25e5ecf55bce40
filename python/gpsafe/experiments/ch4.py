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
6. **Open choices** (beyond the thesis): the bias unit ``S`` (baselines at ``S·{1/8, 1/4, 1/2, 1,
   2, 4}``: the R4.3 verdict for each unit from the pair (unit, unit/2)) and the class-K gains
   (everything of steps 1–5 again with every gain scaled, ``Settings.gain_factors``).

Level claims use the scale-aware tolerance of :func:`gpsafe.experiments.report.level_outcome`.
Every claim's verdict is computed from the trajectories of this run (saved with the run id).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gpsafe.control import SafeController, make
from gpsafe.experiments.common import true_plant
from gpsafe.experiments.report import (
    LEVEL_RTOL,
    NEGATIVE,
    TOUCHES,
    ChapterResult,
    ChoiceSweep,
    Claim,
    RunConfig,
    SeedStat,
    atomic_write,
    combine_outcomes,
    level_outcome,
    verdict_word,
)
from gpsafe.faults import ActuatorFault
from gpsafe.learning import AffineDotProductGP, GaussianProcess
from gpsafe.learning.datasets import ResidualDataset, ResidualTarget, residuals_from_trajectory
from gpsafe.sim import Trajectory, plot, safety_monitors, simulate
from gpsafe.systems.plants import PlantModels, acc_ch4

__all__ = [
    "BASELINES",
    "FORMS",
    "TITLE",
    "Settings",
    "collect_data",
    "fit_adp_gp",
    "fit_residual_gp",
    "run",
    "settings",
    "summarize",
]

TITLE = "Safety under actuator bias faults: GP-CLF-HOCBF and FT-GP-CLF-HOCBF on the ACC (Figs 4.3–4.5)"
FORMS = ("linear", "quadratic", "sqrt")
#: trajectory-name prefix -> registry name of the Fig. 4.5 baselines (ref. [38] is the GP-ADP one)
BASELINES = {"base": "gp-adp-ref38", "noft": "gp-hocbf-no-ft"}
#: labels in figures and claims
BASELINE_LABELS = {"base": "GP-ADP [38]", "noft": "GP-HOCBF (4.14) w/o FT"}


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
    bias_fraction: float = 0.1  # one throttle unit = this fraction of the drive-force bound u_max
    #: extra bias multiples of the baselines; with 0.5 and 1 a geometric grid of ratio 2, so every
    #: unit u of {0.25, 0.5, 1, 2, 4}·S has its pair (u, u/2) for the R4.3 verdict
    sweep: tuple[float, ...] = (0.125, 0.25, 2.0, 4.0)
    #: class-K gain sweep: every gain (every form, both levels) times each factor, whole pipeline
    gain_factors: tuple[float, ...] = (0.5, 2.0)
    adp_psi: float = 1.2  # ψ of the GP-ADP [38] cone (not printed for Chapter 4: the thesis's ψ)
    x0_jitter: tuple[float, float] = (1.0, 2.0)  # seeds: v0 ~ U[0, 1] added, d0 ± 2 m
    onset_jitter: float = 0.1  # seeds: t_F ± 0.1 s
    extra: dict[str, Any] = field(default_factory=dict)


def settings(config: RunConfig) -> Settings:
    """Quick mode: 30 s at 50 Hz, 200 GP points; full mode: 40 s at 100 Hz, 400 points, 2 restarts."""
    if config.quick:
        return Settings(t_final=30.0, dt=0.02, max_points=200, n_restarts=0)
    return Settings(t_final=40.0, dt=0.01, max_points=400, n_restarts=2, gain_factors=(0.25, 0.5, 2.0, 4.0))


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
    ctrl = make("clf-hocbf-qp", models, form=form, gains=s.gains[form], xi=s.xi)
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
    return traj, ds_h, ds_V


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
) -> AffineDotProductGP:
    """The affine-dot-product GP of ref. [38] on ``(x, u) → Δh^r`` (inputs in N, as the plant's),
    evenly subsampled like :func:`fit_residual_gp`; tied hyperparameters by likelihood (not printed),
    or ``hyper`` (seeds: the main run's) without optimisation."""
    idx = _idx(ds, s)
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
    return gp.fit(ds.X[idx], ds.U[idx], ds.y[idx], optimize=optimize and hyper is None)


def _adp_hyper(gp: AffineDotProductGP) -> dict[str, Any]:
    theta = np.exp(np.asarray(gp._core.log_params(), dtype=float))  # [ℓ (d), σ_f] per part, σ_n; tied
    d = int(gp.n_features_in_)
    return {"length_scale": theta[:d].tolist(), "signal_std": float(theta[d]), "noise_std": float(theta[-1])}


def level_result(traj: Trajectory) -> str:
    """The worst :func:`~gpsafe.experiments.report.level_outcome` of β0, β1 along a run."""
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


def _baseline(
    models: PlantModels, kind: str, gps: dict[str, Any], s: Settings, common: dict[str, Any]
) -> SafeController:
    """A Fig. 4.5 baseline (``kind`` a key of :data:`BASELINES`) on the linear form's GPs."""
    gp_h, gp_V = gps["linear"]
    if kind == "base":
        return make("gp-adp-ref38", models, gp=gps["adp"], form="linear", **{**common, "psi": s.adp_psi})
    return make("gp-hocbf-no-ft", models, gp_h=gp_h, gp_V=gp_V, form="linear", **common)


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
    full: bool = True,
) -> tuple[dict[str, Trajectory], dict[str, Any]]:
    """One pass: data + GPs per form, then every scenario. Returns trajectories and fit info.
    ``full=False`` (a point of the gain sweep): only the runs the claims read."""
    u_max = float(models.nominal.u_bounds[0, 1])
    S = s.bias_fraction * u_max
    trajs: dict[str, Trajectory] = {}
    info: dict[str, Any] = {"bias_scale_N": S}
    gps: dict[str, Any] = {}
    for k, form in enumerate(FORMS):
        col, ds_h, ds_V = collect_data(
            models, runner.plant, form, s, seed=1000 * seed + k, meta={"run_id": runner.config.run_id}
        )
        col.meta["run_id"] = runner.config.run_id
        trajs[f"nominal_{form}"] = col
        if hyper is not None:  # seeds: refit the data with the main run's hyperparameters
            gp_h = GaussianProcess(**hyper[f"{form}_h"]).fit(*_sub(ds_h, s), optimize=False)
            gp_V = GaussianProcess(**hyper[f"{form}_V"]).fit(*_sub(ds_V, s), optimize=False)
        else:
            gp_h = fit_residual_gp(ds_h, s, seed, optimize)
            gp_V = fit_residual_gp(ds_V, s, seed, optimize)
        gps[form] = (gp_h, gp_V)
        info[form] = {
            "n_data": len(ds_h),
            "t_end_collection": ds_h.meta.get("t_end"),
            "gp_h": _hyper(gp_h),
            "gp_V": _hyper(gp_V),
        }
        if form == "linear":  # ref. [38]: the affine-dot-product GP of the same Δh^r data
            gps["adp"] = fit_adp_gp(ds_h, s, seed, optimize, None if hyper is None else hyper["adp"])
            info["adp"] = _adp_hyper(gps["adp"])
        if save:
            atomic_write(runner.outdir / "data" / f"{form}_delta_h_r.npz", ds_h.save)
            atomic_write(runner.outdir / "data" / f"{form}_delta_V.npz", ds_V.save)
    common = {"xi": s.xi, "psi": s.psi}
    for form in FORMS:
        gp_h, gp_V = gps[form]
        common["gains"] = s.gains[form]
        ctrl = make("gp-clf-hocbf-qp", models, gp_h=gp_h, gp_V=gp_V, form=form, **common)
        trajs[f"gp_{form}"] = runner.sim(ctrl, x0, name=f"gp_{form}", user={"form": form})
        ctrl = make(
            "ft-gp-clf-hocbf-qp",
            models,
            gp_h=gp_h,
            gp_V=gp_V,
            form=form,
            du_max=S,
            detection_time=onset,
            **common,
        )
        trajs[f"ft_{form}"] = runner.sim(
            ctrl, x0, _fault(s, S, onset), name=f"ft_{form}", user={"form": form, "bias_N": S}
        )
    gp_h, gp_V = gps["linear"]
    common["gains"] = s.gains["linear"]
    for kind in BASELINES if full else ("base",):
        for label, mult in (("half", 0.5), ("full", 1.0)):
            trajs[f"{kind}_{label}"] = runner.sim(
                _baseline(models, kind, gps, s, common),
                x0,
                _fault(s, mult * S, onset),
                name=f"{kind}_{label}",
                user={"bias_N": mult * S, "method": BASELINES[kind]},
            )
    if full:
        ft = make(
            "ft-gp-clf-hocbf-qp",
            models,
            gp_h=gp_h,
            gp_V=gp_V,
            form="linear",
            du_max=S,
            detection_time=onset,
            **common,
        )
        trajs["ft_half"] = runner.sim(
            ft, x0, _fault(s, 0.5 * S, onset), name="ft_half", user={"bias_N": 0.5 * S}
        )
    return trajs, {**info, "gps": gps}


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
    models = acc_ch4()
    outdir = Path(config.outdir) / "ch4"
    outdir.mkdir(parents=True, exist_ok=True)
    plant = true_plant(models.true, config, units={"v": "m/s", "d": "m", "force": "N"})
    runner = _Runner(models, plant, s, config, outdir)
    u_max = float(models.nominal.u_bounds[0, 1])
    S = s.bias_fraction * u_max

    trajs, info = _experiment(models, runner, s, seed=0, x0=models.x0, onset=s.t_F, save=True)
    gps = info.pop("gps")
    # open choice: the bias unit — both baselines at every multiple of the unit S
    common = {"xi": s.xi, "psi": s.psi, "gains": s.gains["linear"]}
    for kind in BASELINES:
        for mult in (0.0, *s.sweep):  # 0: the baseline without any fault (does it learn the residual?)
            trajs[f"{kind}_x{mult:g}"] = runner.sim(
                _baseline(models, kind, gps, s, common),
                models.x0,
                _fault(s, mult * S, s.t_F),
                name=f"{kind}_x{mult:g}",
                user={"bias_N": mult * S, "method": BASELINES[kind]},
            )
    # open choice: the class-K gains — the claims' runs again with every gain scaled
    if config.sweeps:
        for factor in s.gain_factors:
            sg = replace(s, gains={f: g * factor for f, g in s.gains.items()})
            more, _ = _experiment(
                models, runner, sg, seed=0, x0=models.x0, onset=s.t_F, save=False, full=False
            )
            trajs.update(
                {f"{_gain_prefix(factor)}{k}": v for k, v in more.items() if not k.startswith("nominal")}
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

    claims = _claims(sm, s, S, config.sweeps)
    seed_stats = _seeds(models, runner, s, info, config) if config.seeds else []
    choices = _choices(s, S, u_max, config, info)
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


def _gain_prefix(factor: float) -> str:
    return f"gains_x{factor:g}/"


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


def _unit_sweep(sm: dict[str, dict[str, Any]], s: Settings, kind: str) -> ChoiceSweep:
    """R4.3 of baseline ``kind`` for every bias unit ``u`` whose pair (u, u/2) was run."""
    runs = {1.0: f"{kind}_full", 0.5: f"{kind}_half", **{m: f"{kind}_x{m:g}" for m in s.sweep}}
    units = sorted(m for m in runs if m > 0 and m / 2 in runs)
    verdicts = [verdict_word(*verdict_r43(sm[runs[u]], sm[runs[u / 2]])) for u in units]
    name = "bias unit S/u_max" + ("" if kind == "base" else f" [baseline {BASELINE_LABELS[kind]}]")
    return ChoiceSweep(
        name,
        [f"{u * s.bias_fraction:g}" for u in units],
        verdicts,
        used=f"{s.bias_fraction:g}",
        where="Python loop, the main run's GPs; one baseline run per unit multiple (pairs u, u/2)",
        counts=kind == "base",
        note="min level per multiple of S: "
        + ", ".join(f"{m:g}S {_min_level(sm[runs[m]]):.3g}" for m in sorted(runs)),
    )


def _gain_sweep(sm: dict[str, dict[str, Any]], s: Settings, which: str) -> ChoiceSweep | None:
    factors = [f for f in s.gain_factors if f"{_gain_prefix(f)}gp_linear" in sm]
    if not factors:
        return None
    allf = sorted([1.0, *factors])
    verdicts = []
    for f in allf:
        pre = "" if f == 1.0 else _gain_prefix(f)
        if which == "R4.1":
            v = verdict_r41(sm, pre)[:2]
        elif which == "R4.2":
            v = verdict_r42(sm, pre)
        else:
            v = verdict_r43(sm[f"{pre}base_full"], sm[f"{pre}base_half"])
        verdicts.append(verdict_word(*v))
    note = ""
    if which == "R4.1":
        note = "root form most conservative: " + ", ".join(
            f"×{f:g} {'yes' if verdict_r41(sm, '' if f == 1.0 else _gain_prefix(f))[2] else 'no'}"
            for f in allf
        )
    return ChoiceSweep(
        "class-K gain factor (every gain × factor)",
        [f"×{f:g}" for f in allf],
        verdicts,
        used="×1",
        where="Python loop; data, GP fits and the claim's runs again for each factor",
        note=note,
    )


OPEN_CHOICES = {
    "R4.1": [
        "class-K gain factor (every gain × factor)",
        "CLF rate ξ",
        "horizon and control period",
        "GP points and hyperparameter fit",
    ],
    "R4.2": [
        "class-K gain factor (every gain × factor)",
        "bias unit S/u_max (Δu_F^max = S)",
        "detection time (= t_F)",
        "CLF rate ξ",
    ],
    "R4.3": [
        "bias unit S/u_max",
        "class-K gain factor (every gain × factor)",
        "GP-ADP [38] hyperparameters (likelihood fit) and ψ",
        "GP-ADP input unit (N: the kernel's 1 + u u' weighs the input part by u² ~ 1e6)",
    ],
}


def _claims(sm: dict[str, dict[str, Any]], s: Settings, S: float, sweeps: bool = True) -> list[Claim]:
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
    for kind in BASELINES:
        for mult in s.sweep:
            key = f"{kind}_x{mult:g}"
            if key in sm:
                m43[f"sweep.{key}.min_level"] = _min_level(sm[key])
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
    c43.sweeps = [_unit_sweep(sm, s, "base"), _unit_sweep(sm, s, "noft")]
    for c in (c41, c42, c43):
        g = _gain_sweep(sm, s, c.id) if sweeps else None
        if g is not None:
            c.sweeps.append(g)
    return [c41, c42, c43]


def _seeds(
    models: PlantModels, runner: _Runner, s: Settings, info: dict[str, Any], config: RunConfig
) -> list[SeedStat]:
    """Repeat every scenario over seeds: data noise, x0 jitter, fault-onset jitter. A run counts as
    a violation when some β_i < 0 on it. GPs are refitted with the main run's hyperparameters."""
    hyper: dict[str, Any] = {f"{f}_{r}": _gp_kwargs(info[f][f"gp_{r}"]) for f in FORMS for r in ("h", "V")}
    hyper["adp"] = info["adp"]
    counts: dict[tuple[str, str], list[int]] = {}
    for i in range(1, config.seeds + 1):
        rng = np.random.default_rng(10_000 + i)
        x0 = models.x0 + np.array(
            [rng.uniform(0, s.x0_jitter[0]), rng.uniform(-s.x0_jitter[1], s.x0_jitter[1])]
        )
        onset = max(0.01, s.t_F + rng.uniform(-s.onset_jitter, s.onset_jitter))
        trajs, _ = _experiment(models, runner, s, seed=i, x0=x0, onset=onset, save=False, hyper=hyper)
        for name, tr in trajs.items():
            method, scenario = _label(name)
            counts.setdefault((method, scenario), []).append(int(_min_level(summarize(tr)) < 0))
    return [
        SeedStat(method, scenario, len(v), sum(v), None) for (method, scenario), v in sorted(counts.items())
    ]


def _label(name: str) -> tuple[str, str]:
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
        f"leader speed v0 = 13.89 m/s, u ∈ ±0.3 m g = ±{u_max:.0f} N, true resistance F_r(v − 2) "
        "(acc_ch4 defaults)",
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
        f"fault at t_F = {s.t_F} s, detection at t_F (Algorithm 4.1; the detector is not modelled); "
        "no data is added after the fault (the GPs are offline, fitted before the test runs)",
        "baseline GP-HOCBF [38] = gp-adp-ref38: the affine-dot-product GP of ref. [38] (one SE kernel shared by "
        "the drift and the input part, k(x, x')(1 + u u'), u in N) fitted to the same Δh^r data as the linear "
        f"form's GP, tied hyperparameters by likelihood ({_adp_text(info)}), ψ = {s.adp_psi:g} on the joint "
        "cone ψ‖Σ^{1/2}[1; u]‖, the same CLF row, no fault terms; linear form as in the thesis's comparison. "
        "Also run: gp-hocbf-no-ft, (4.14) without fault terms (the package's baseline before issue 16)",
        f"level claims: a level whose minimum lies in [−{LEVEL_RTOL:g}·max|β|, 0] along the run touches zero "
        "within tolerance (not a violation); R4.3's 'negative' means below that",
        "class-K gain sweep: every gain × "
        + ", ".join(f"{f:g}" for f in s.gain_factors)
        + (" (data, GP fits and the claims' runs again)" if config.sweeps else " (not run: sweeps off)"),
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
