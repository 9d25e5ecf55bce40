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
5. **Fig. 4.5**: FT-GP-CLF-HOCBF vs the GP-HOCBF of [38] (linear form) under ``S|sin t|`` and
   ``0.5 S|sin t|``, plus a sweep of the bias scale for the baseline (beyond the thesis).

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
from gpsafe.experiments.common import true_plant
from gpsafe.experiments.report import ChapterResult, Claim, RunConfig, SeedStat, atomic_write
from gpsafe.faults import ActuatorFault
from gpsafe.learning import GaussianProcess
from gpsafe.learning.datasets import ResidualDataset, ResidualTarget, residuals_from_trajectory
from gpsafe.sim import Trajectory, plot, safety_monitors, simulate
from gpsafe.systems.plants import PlantModels, acc_ch4

__all__ = ["FORMS", "TITLE", "Settings", "collect_data", "fit_residual_gp", "run", "settings", "summarize"]

TITLE = "Safety under actuator bias faults: GP-CLF-HOCBF and FT-GP-CLF-HOCBF on the ACC (Figs 4.3–4.5)"
FORMS = ("linear", "quadratic", "sqrt")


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
    sweep: tuple[float, ...] = (0.125, 0.25, 2.0, 4.0)  # extra bias multiples for the baseline sweep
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


def summarize(traj: Trajectory) -> dict[str, float]:
    """The numbers a claim uses, from one trajectory: min β_i (controller), min true h, first
    negative time and depth, mean distance margin, infeasible/fallback steps, ∫|u − u_ref|."""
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
    }


def _min_level(sm: dict[str, float]) -> float:
    return min(sm["min_beta_0"], sm["min_beta_1"])


def _negatives(sm: dict[str, dict[str, float]], prefix: str) -> str:
    """Which forms had a negative level, with the minima (for the claim comments)."""
    bad = [
        f"{f} (β0 {sm[prefix + f]['min_beta_0']:.2g}, β1 {sm[prefix + f]['min_beta_1']:.2g}, "
        f"min d − 10 = {sm[prefix + f]['min_h_true']:.2g} m)"
        for f in FORMS
        if _min_level(sm[prefix + f]) <= 0
    ]
    return "none" if not bad else "; ".join(bad)


# ---------------------------------------------------------------------- figures
def _plot_states(trajs: dict[str, Trajectory], models: PlantModels, title: str, path: Path) -> Path:
    """(v, d) with the leader speed, v_d and the safe distance; β0, β1 with the zero line (symlog)."""
    p = {**models.nominal.params.as_dict(), **models.objective_params.as_dict()}
    fig, ax = plot.figure_grid(2, 2, title=title, figsize=(11, 6.5), sharex=True)
    leader = [plot.HLine(p["v0"], "leader", "k", ":", 1), plot.HLine(p["v_d"], "v_d", "gray", "--", 1)]
    plot.draw_series(ax[0, 0], trajs, "x.v", ylabel="v [m/s]", xlabel=None, hlines=leader, legend=7)
    safe = [plot.HLine(p["D"], "safe distance", "r", "--", 1)]
    plot.draw_series(ax[1, 0], trajs, "x.d", ylabel="d [m]", hlines=safe)
    plot.draw_levels(
        ax[0, 1], trajs, "diag.beta_0", ylabel="β0(x)", xlabel=None, zero=_ZERO, linthresh=0.1, legend=7
    )
    plot.draw_levels(ax[1, 1], trajs, "diag.beta_1", ylabel="β1(x)", zero=_ZERO, linthresh=0.1)
    return plot.save_figure(fig, path, formats=("png",), dpi=110)[0]


def _plot_comparison(groups: dict[str, dict[str, Trajectory]], title: str, path: Path) -> Path:
    """β0, β1 (rows) of each group of runs (columns), zero line, symlog."""
    fig = plot.plot_comparison(
        groups,
        {"diag.beta_0": "β0(x)", "diag.beta_1": "β1(x)"},
        title=title,
        figsize=(5.5 * len(groups), 6.5),
        zero=_ZERO,
        linthresh=0.1,
    )
    return plot.save_figure(fig, path, formats=("png",), dpi=110)[0]


_ZERO = plot.HLine(0.0, color="r", ls="--", lw=1)  # the zero line of the level panels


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


def _experiment(
    models: PlantModels,
    runner: _Runner,
    s: Settings,
    seed: int,
    x0: np.ndarray,
    onset: float,
    save: bool,
    optimize: bool = True,
    hyper: dict[str, GaussianProcess] | None = None,
) -> tuple[dict[str, Trajectory], dict[str, Any]]:
    """One pass: data + GPs per form, then every scenario. Returns trajectories and fit info."""
    u_max = float(models.nominal.u_bounds[0, 1])
    S = s.bias_fraction * u_max
    trajs: dict[str, Trajectory] = {}
    info: dict[str, Any] = {"bias_scale_N": S}
    gps: dict[str, tuple[GaussianProcess, GaussianProcess]] = {}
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
    for label, mult in (("half", 0.5), ("full", 1.0)):
        base = make("gp-hocbf-ref38", models, gp_h=gp_h, gp_V=gp_V, form="linear", **common)
        trajs[f"base_{label}"] = runner.sim(
            base, x0, _fault(s, mult * S, onset), name=f"base_{label}", user={"bias_N": mult * S}
        )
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
    trajs["ft_half"] = runner.sim(ft, x0, _fault(s, 0.5 * S, onset), name="ft_half", user={"bias_N": 0.5 * S})
    return trajs, {**info, "gps": gps}


def _sub(ds: ResidualDataset, s: Settings) -> tuple[np.ndarray, np.ndarray]:
    idx = np.unique(np.linspace(0, len(ds) - 1, min(len(ds), s.max_points)).round().astype(int))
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
    # beyond the thesis: how large a bias the baseline tolerates
    gp_h, gp_V = gps["linear"]
    for mult in s.sweep:
        base = make(
            "gp-hocbf-ref38",
            models,
            gp_h=gp_h,
            gp_V=gp_V,
            form="linear",
            gains=s.gains["linear"],
            xi=s.xi,
            psi=s.psi,
        )
        trajs[f"base_x{mult:g}"] = runner.sim(
            base, models.x0, _fault(s, mult * S, s.t_F), name=f"base_x{mult:g}", user={"bias_N": mult * S}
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
                f"(a) bias {S:.0f}|sin t| N": {
                    "FT-GP-CLF-HOCBF": trajs["ft_linear"],
                    "GP-HOCBF [38]": trajs["base_full"],
                },
                f"(b) bias {0.5 * S:.0f}|sin t| N": {
                    "FT-GP-CLF-HOCBF": trajs["ft_half"],
                    "GP-HOCBF [38]": trajs["base_half"],
                },
            },
            "Fig. 4.5 — FT-GP-CLF-HOCBF vs GP-HOCBF [38] (linear form)",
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


def _claims(sm: dict[str, dict[str, float]], s: Settings, S: float) -> list[Claim]:
    # R4.1 -------------------------------------------------------------------------------------
    m41: dict[str, Any] = {}
    for f in FORMS:
        g = sm[f"gp_{f}"]
        m41[f"{f}.min_beta_0"] = g["min_beta_0"]
        m41[f"{f}.min_beta_1"] = g["min_beta_1"]
        m41[f"{f}.min_d_minus_10"] = g["min_h_true"]
        m41[f"{f}.mean_margin_m"] = g["mean_margin"]
        m41[f"{f}.infeasible_steps"] = g["infeasible_steps"]
    for f in FORMS:
        n = sm[f"nominal_{f}"]
        m41[f"nominal_{f}.min_level"] = _min_level(n)
        m41[f"nominal_{f}.first_negative_t"] = n["first_negative_level_t"]
    safe41 = all(sm[f"gp_{f}"]["min_beta_0"] > 0 and sm[f"gp_{f}"]["min_beta_1"] > 0 for f in FORMS)
    margins = {f: sm[f"gp_{f}"]["mean_margin"] for f in FORMS}
    root_most = margins["sqrt"] > max(margins["linear"], margins["quadratic"])
    most = max(margins, key=margins.get)  # type: ignore[arg-type]
    c41 = Claim(
        "R4.1",
        "4.3",
        "GP-CLF-HOCBF: d > 10, β0, β1 > 0 for all three forms; root form most conservative",
        m41,
        safe41 and root_most,
        f"levels ≤ 0: {_negatives(sm, 'gp_')}; most conservative by mean distance margin: "
        f"{most} ({margins[most]:.3g} m; quadratic gain {s.gains['quadratic']:g}) — root form most "
        f"conservative: {'yes' if root_most else 'no'}",
    )
    # R4.2 -------------------------------------------------------------------------------------
    m42: dict[str, Any] = {"bias_scale_N": S, "du_max_N": S}
    for f in FORMS:
        g = sm[f"ft_{f}"]
        m42[f"{f}.min_beta_0"] = g["min_beta_0"]
        m42[f"{f}.min_beta_1"] = g["min_beta_1"]
        m42[f"{f}.mean_margin_m"] = g["mean_margin"]
        m42[f"{f}.infeasible_steps"] = g["infeasible_steps"]
    safe42 = all(sm[f"ft_{f}"]["min_beta_0"] > 0 and sm[f"ft_{f}"]["min_beta_1"] > 0 for f in FORMS)
    c42 = Claim(
        "R4.2",
        "4.4",
        "FT-GP-CLF-HOCBF keeps β0, β1 > 0 under |sin t| bias",
        m42,
        safe42,
        f"levels ≤ 0: {_negatives(sm, 'ft_')}",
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
        "ft_full.min_level": _min_level(sm["ft_linear"]),
        "ft_half.min_level": _min_level(sm["ft_half"]),
    }
    for mult in s.sweep:
        key = f"base_x{mult:g}"
        if key in sm:
            m43[f"sweep.x{mult:g}.min_level"] = _min_level(sm[key])
    neg_full = _min_level(full) < 0
    pos_half = _min_level(half) > 0
    c43 = Claim(
        "R4.3",
        "4.5",
        "GP-HOCBF [38] goes negative under |sin t|, stays positive under 0.5|sin t|",
        m43,
        neg_full and pos_half,
        f"negative under full bias: {'yes' if neg_full else 'no'}; positive under half: "
        f"{'yes' if pos_half else 'no'} (bias unit {S:.0f} N; the sweep gives the baseline's tolerance)",
    )
    return [c41, c42, c43]


def _seeds(
    models: PlantModels, runner: _Runner, s: Settings, info: dict[str, Any], config: RunConfig
) -> list[SeedStat]:
    """Repeat every scenario over seeds: data noise, x0 jitter, fault-onset jitter. A run counts as
    a violation when some β_i < 0 on it. GPs are refitted with the main run's hyperparameters."""
    hyper = {f"{f}_{r}": _gp_kwargs(info[f][f"gp_{r}"]) for f in FORMS for r in ("h", "V")}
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
        "base": "gp-hocbf-ref38",
    }[kind]
    if rest in FORMS:
        scenario = ("no fault" if kind in ("nominal", "gp") else "bias S|sin t|") + f", {rest}"
    else:
        scenario = {"full": "bias S|sin t|, linear", "half": "bias 0.5 S|sin t|, linear"}[rest]
    return method, scenario + " (violation: some β_i < 0)"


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
        "baseline GP-HOCBF [38]: the drift-only residual GP of this chapter (Assumption 4.3.1) and the same "
        "CLF/HOCBF rows, without fault terms; linear form as in the thesis's comparison",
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
