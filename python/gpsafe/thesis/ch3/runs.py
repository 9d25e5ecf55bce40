"""Chapter 3 reproduction: Figures 3.4–3.6 and claims R3.1–R3.4 on the pendulum (3.30).

Pipeline:

1. **Data** (Section 3.5.2.1): the PD law ``u = −k_P ω1 − k_D ω2`` (``k_P = 7``, ``k_D = 5``,
   tracking ``z_d = sin t``, no fault) runs on the true plant from random starts (uniform on
   ``[−5, 5]²``); every 0.1 s one measurement of ``f`` — the finite difference of ``z2`` over the
   next control interval minus ``g u``, at the interval midpoint — plus ``N(0, 0.1²)`` noise.  Main
   dataset: 3 starts × 4 s = 120 points; Fig. 3.6(c,d): (starts, time) = (2, 6), (3, 4), (4, 3),
   (6, 2) s, 120 points each.  Saved with the run.
2. **GPs**: SE kernel ``σ_f = 1``, ``l = 1``, ``σ_n = 0.1`` (printed; kept fixed).
3. **Fig. 3.4**: GP-AFTC (3.8) for ``ᾱ ∈ {0.01, 0.1, 0.5, 1}`` s under the bias ``0.5 cos t`` on
   ``[1, 7.5)`` s and ``0.3 cos t`` on ``[7.5, 15)`` s.
4. **Fig. 3.5**: ET-DDAFTC (3.21) from an empty dataset, same delays and fault; data counts.
5. **Fig. 3.6**: (a,b) GP-AFTC, ET-DDAFTC, NN-FTAFTC [65], ET-DDC [29] at ``ᾱ = 0.01`` s;
   (c,d) GP-AFTC on the four offline datasets vs ET-DDAFTC.

Every claim's verdict is computed from the trajectories of this run (saved with the run id). Each
claim lists its open choices (:data:`OPEN_CHOICES`) and its verdict across a sweep of some of them
(:func:`gpsafe.thesis.ch3.family.plan`: the GP data size in quick mode; also the initial gains, the
trigger constant Z̃, the start spread and the control period in full mode), run on the campaign
engine (C++ episodes, every trajectory saved, the claims recomputed from the files). ``--seeds N``
runs on the engine with ``--plant native`` (the sequential loop otherwise).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from gpsafe.control import make
from gpsafe.control.methods.adaptive_tracking import (
    DesiredTrajectory,
    care_upsilon,
    empty_gp,
    lipschitz_pendulum,
)
from gpsafe.faults import ActuatorFault
from gpsafe.learning import GaussianProcess
from gpsafe.protocols import ControlOutput
from gpsafe.sim import Trajectory, plot, simulate
from gpsafe.systems.plants import PlantModels, pendulum
from gpsafe.thesis.common import campaign_engine, true_plant
from gpsafe.thesis.report import (
    ChapterResult,
    Claim,
    RunConfig,
    SeedStat,
    atomic_write,
)

__all__ = ["DATASETS", "TITLE", "PDCollector", "Settings", "collect_data", "run", "settings"]

TITLE = "GP-based adaptive FTC with delayed predictions and event-triggered learning (Figs 3.4–3.6)"
#: (initialisations, collection time [s]) of the offline datasets of Fig. 3.6(c,d); #2 is the main one
DATASETS = ((2, 6.0), (3, 4.0), (4, 3.0), (6, 2.0))
PRINTED_COUNTS = {0.01: 15, 0.1: 8, 0.5: 6, 1.0: 5}  # Section 3.5.2.2
LABELS = {
    "gp-aftc": "GP-AFTC",
    "et-ddaftc": "ET-DDAFTC",
    "nn-ftaftc": "NN-FTAFTC [65]",
    "et-ddc": "ET-DDC [29]",
}


@dataclass
class Settings:
    """Every number of the Chapter 3 experiments (recorded with the runs)."""

    dt: float  # s, control period (the laws are sampled; the thesis integrates in continuous time)
    t_final: float = 15.0  # s (the fault schedule ends at 15 s)
    delays: tuple[float, ...] = (0.01, 0.1, 0.5, 1.0)  # ᾱ (printed)
    kP: float = 7.0  # PD collection law (printed)
    kD: float = 5.0
    sample: float = 0.1  # s between measurements (printed)
    noise_std: float = 0.1  # σ_n (printed)
    gp: dict[str, float] = field(
        default_factory=lambda: {"length_scale": 1.0, "signal_std": 1.0, "noise_std": 0.1}
    )
    k1: float = 6.0  # adaptive law (printed)
    h1: float = 2.0
    k0: float = 1.0  # k̂(0) (not printed: chosen)
    h0: float = 0.1  # ĥ(0) (not printed: chosen)
    beta: float = 2.0  # β̄ (printed)
    Z_tilde: float = 5.0  # bound on ‖ż‖ used in (3.25) (not printed: chosen; the measured sup is reported)
    Zd_tilde: float = 1.0  # ‖ż_d*‖ = ‖[cos t, −sin t]‖ = 1
    settle: float = 10.0  # s: the "ultimate" error is measured on [settle, t_final]
    tolerance: float = 0.2  # seeds: a run "fails to track" when max ‖ω‖ on [settle, t_final] exceeds it
    u_max: float = 100.0  # N m, input box of the law controllers (never active in these runs)
    start_spread: float = 5.0  # data collection: starts uniform on [−spread, spread]² (printed: 5)
    max_points: int = 120  # at most this many offline points per dataset (uniform thinning; each has 120)
    measurement: str = "commanded"  # online points: the commanded input (fault in the data) or "applied"
    capacity: int = 400  # data slots of the online methods' event trigger (not printed; full: no event)


def settings(config: RunConfig) -> Settings:
    """Quick mode: control period 0.01 s; full mode: 0.005 s (both represent every delay)."""
    if config.quick:
        return Settings(dt=0.01)
    return Settings(dt=0.005)


def bias_fault() -> list[ActuatorFault]:
    """``Δh = 0.5 cos t`` on ``[1, 7.5)`` s and ``0.3 cos t`` on ``[7.5, 15)`` s (Section 3.5.1)."""

    def b1(t: Any) -> Any:  # generic arithmetic: also the campaign's compiled fault
        return 0.5 * (ca.cos(t) if isinstance(t, ca.MX | ca.SX) else math.cos(t))

    def b2(t: Any) -> Any:
        return 0.3 * (ca.cos(t) if isinstance(t, ca.MX | ca.SX) else math.cos(t))

    return [
        ActuatorFault(1.0, bias=b1, end=7.5, name="0.5 cos t"),
        ActuatorFault(7.5, bias=b2, end=15.0, name="0.3 cos t"),
    ]


class PDCollector:
    """The data-collection law ``u = −k_P ω1 − k_D ω2`` with ``ω = z − [z_d, ż_d]``."""

    def __init__(self, kP: float, kD: float, desired: DesiredTrajectory | None = None) -> None:
        self.kP, self.kD = float(kP), float(kD)
        self.desired = desired or DesiredTrajectory()

    def reset(self) -> None:
        pass

    def step(self, t: float, x: np.ndarray) -> ControlOutput:
        zd = self.desired.values(np.array([t]), 1)[0]
        w = np.asarray(x, dtype=float) - zd[:2]
        return ControlOutput(np.array([-self.kP * w[0] - self.kD * w[1]]), {})


def measurements(
    traj: Trajectory, models: PlantModels, sample: float, std: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Every ``sample`` seconds: ``y = (z2(t+Δt) − z2(t))/Δt − g u`` at the midpoint + noise."""
    t, x, u = traj.t, traj.x, traj.u[:, 0]
    g = 1.0 / (models.nominal.params.as_dict()["m"] * models.nominal.params.as_dict()["l"] ** 2)
    every = max(1, round(sample / (t[1] - t[0])))
    idx = np.arange(0, len(t) - 1, every)
    mid = 0.5 * (x[idx] + x[idx + 1])
    y = (x[idx + 1, 1] - x[idx, 1]) / (t[idx + 1] - t[idx]) - g * u[idx]
    return mid, y + std * rng.normal(size=y.size)


def collect_data(
    models: PlantModels,
    plant: Any,
    s: Settings,
    starts: int,
    duration: float,
    seed: int,
    run: Callable[[np.ndarray, float], Trajectory] | None = None,
) -> tuple[np.ndarray, np.ndarray, list[Trajectory]]:
    """``starts`` PD runs of ``duration`` s from uniform random starts on ``[−spread, spread]²`` (no
    fault), thinned to ``s.max_points``; ``run(x0, duration)``: the PD run (default: the Python loop
    on ``plant``; the campaign passes its C++ episode)."""

    def python_run(x0: np.ndarray, duration: float) -> Trajectory:
        return simulate(
            plant,
            PDCollector(s.kP, s.kD),
            duration,
            s.dt,
            x0=x0,
            progress=False,
            config={"role": "data collection"},
        )

    rng = np.random.default_rng(seed)
    X, Y, trajs = [], [], []
    for _ in range(starts):
        x0 = rng.uniform(-s.start_spread, s.start_spread, size=2)
        tr = (run or python_run)(x0, duration)
        xm, ym = measurements(tr, models, s.sample, s.noise_std, rng)
        X.append(xm)
        Y.append(ym)
        trajs.append(tr)
    X_all, y_all = np.vstack(X), np.concatenate(Y)
    if len(y_all) > s.max_points:  # uniformly over the collected points (as common.thin)
        keep = np.unique(np.linspace(0, len(y_all) - 1, s.max_points).round().astype(int))
        X_all, y_all = X_all[keep], y_all[keep]
    return X_all, y_all, trajs


def fit_gp(X: np.ndarray, y: np.ndarray, s: Settings) -> GaussianProcess:
    return GaussianProcess(**s.gp).fit(X, y, optimize=False)


def _metrics(traj: Trajectory, s: Settings) -> dict[str, float]:
    t = traj.t[:-1]
    e = traj["diag.track.e_norm"][:-1]
    late = t >= s.settle - 1e-9
    zdot = np.diff(traj.x, axis=0) / np.diff(traj.t)[:, None]
    out = {
        "e_max": float(e.max()),
        "e_ult": float(e[late].max()),
        "e_mean_late": float(e[late].mean()),
        "e_mean": float(e.mean()),
        "e_final": float(e[-1]),
        "zdot_sup": float(np.linalg.norm(zdot, axis=1).max()),
    }
    if "diag.aftc.events" in traj.columns:
        fired = traj["diag.aftc.fired"][:-1] > 0.5
        out["events"] = int(fired.sum())
        out["last_event_t"] = float(t[np.flatnonzero(fired)[-1] - 1]) if fired.any() else math.nan
    if "diag.et.full" in traj.columns:  # buffer saturation: when the data slots filled, what they refused
        out.update(buffer_saturation(traj))
    if "diag.aftc.k_hat" in traj.columns:
        out["k_final"] = float(traj["diag.aftc.k_hat"][-2])
        out["h_final"] = float(traj["diag.aftc.h_hat"][-2])
    if "diag.aftc.omega_bar" in traj.columns:  # > 0: (3.25) is the ratio test σ ≥ σ̄/(2η)
        out["omega_bar_margin"] = float(np.min(traj["diag.aftc.omega_bar"][:-1] - e))
    out["delay_age_max"] = (
        float(np.nanmax(traj["diag.aftc.delay_age"][:-1]))
        if "diag.aftc.delay_age" in traj.columns
        else math.nan
    )
    return out


def buffer_saturation(traj: Trajectory) -> dict[str, float]:
    """``buffer_full_t``: the first step at which the event trigger's data slots are all used (NaN:
    never); ``dropped``: the steps from then on at which the trigger would fire (an evaluation
    starts and ``β̄σ ≥ threshold``) but the full buffer refuses the point (issue 29: ET-DDC filled
    48 slots at 2.01 s and then refused 1,045 firings, so its reported error measured the capacity)."""
    t = traj.t[:-1]
    full = traj["diag.et.full"][:-1] > 0.5
    want = (traj["diag.aftc.eval_start"][:-1] > 0.5) & (
        traj["diag.aftc.trigger_lhs"][:-1] >= traj["diag.aftc.threshold"][:-1]
    )
    refused = np.flatnonzero(full & want)
    return {
        "buffer_full_t": float(t[np.flatnonzero(full)[0]]) if full.any() else math.nan,
        "dropped": int(refused.size),
        "first_dropped_t": float(t[refused[0]]) if refused.size else math.nan,
    }


def law(method: str, models: PlantModels, s: Settings, **kw: Any) -> Any:
    """The chapter's controller ``method`` (its printed gains, the input box; ``kw``: the GP, the
    delay ...), without the Ipopt retry (the compiled chain alone, as in the C++ episode)."""
    common = {"k1": s.k1, "h1": s.h1, "k0": s.k0, "h0": s.h0, "beta": s.beta}
    opts = {"nn-ftaftc": {}, "et-ddc": {"beta": s.beta}}.get(method, common)
    ctrl = make(method, models, u_max=s.u_max, **{**opts, **kw})
    ctrl.filter.retry_with_reference = False
    return ctrl


class _Runner:
    def __init__(self, models: PlantModels, plant: Any, s: Settings, config: RunConfig, outdir: Path) -> None:
        self.models, self.plant, self.s, self.config, self.outdir = models, plant, s, config, outdir

    def run(self, method: str, name: str, save: bool = True, **kw: Any) -> Trajectory:
        s = self.s
        ctrl = law(method, self.models, s, **kw)
        traj = simulate(
            self.plant,
            ctrl,
            s.t_final,
            s.dt,
            x0=self.models.x0,
            faults=bias_fault(),
            learner=ctrl if ctrl.online is not None else None,
            progress=False,
            config={"run_id": self.config.run_id, "experiment": name, "method": method},
        )
        traj.meta["run_id"] = self.config.run_id
        traj.meta["experiment"] = name
        if save:
            traj.save(self.outdir / "traj" / f"{name}.npz")
        return traj


def _online_kw(s: Settings, alpha: float) -> dict[str, Any]:
    return {
        "gp": empty_gp(2, **{k: s.gp[k] for k in ("length_scale", "signal_std", "noise_std")}),
        "alpha": alpha,
        "capacity": s.capacity,
        "measurement": s.measurement,
    }


def _experiment(
    runner: _Runner, s: Settings, seed: int, save: bool
) -> tuple[dict[str, Trajectory], dict[str, Any]]:
    """One pass: the datasets, Figs 3.4–3.6 runs. Returns trajectories and data info."""
    models, plant = runner.models, runner.plant
    data: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    collect: dict[str, Trajectory] = {}
    for k, (starts, duration) in enumerate(DATASETS, start=1):
        X, y, trs = collect_data(models, plant, s, starts, duration, seed=1000 * seed + k)
        data[k] = (X, y)
        for j, tr in enumerate(trs):
            collect[f"collect_d{k}_{j}"] = tr
        if save:
            atomic_write(
                runner.outdir / "data" / f"offline_dataset{k}.npz", lambda p, X=X, y=y: np.savez(p, X=X, y=y)
            )
    trajs: dict[str, Trajectory] = {}
    main_gp = fit_gp(*data[2], s)
    L_f = lipschitz_pendulum()
    for a in s.delays:
        trajs[f"gp_aftc_a{a:g}"] = runner.run("gp-aftc", f"gp_aftc_a{a:g}", save, gp=main_gp, alpha=a)
        tr = runner.run(
            "et-ddaftc",
            f"et_ddaftc_a{a:g}",
            save,
            L_f=L_f,
            Z_tilde=s.Z_tilde,
            Zd_tilde=s.Zd_tilde,
            **_online_kw(s, a),
        )
        trajs[f"et_ddaftc_a{a:g}"] = tr
    a0 = s.delays[0]
    trajs["nn_ftaftc"] = runner.run("nn-ftaftc", "nn_ftaftc", save)
    trajs["et_ddc"] = runner.run("et-ddc", "et_ddc", save, **_online_kw(s, a0))
    for k in range(1, len(DATASETS) + 1):
        if k == 2:
            trajs[f"offline_d{k}"] = trajs[f"gp_aftc_a{a0:g}"]
            continue
        trajs[f"offline_d{k}"] = runner.run(
            "gp-aftc", f"offline_d{k}", save, gp=fit_gp(*data[k], s), alpha=a0
        )
    info = {
        "n_points": {k: len(v[1]) for k, v in data.items()},
        "collect": collect,
        "data": data,
        "gp": main_gp,
    }
    return trajs, info


def theorem_bound(alpha: float, Z: float, Q: np.ndarray, L_f: float) -> float:
    """``ω̄`` of Theorem 3.3.1, ``4 λmax(Υ) L_f Z̃ ᾱ / λmin(Q)``, or NaN where ``ᾱ ≥ 1/L_f``
    (the theorem does not apply: vacuous)."""
    if alpha * L_f >= 1.0:
        return math.nan
    Y = care_upsilon(Q)
    return 4 * np.linalg.eigvalsh(Y).max() * L_f * Z * alpha / np.linalg.eigvalsh(Q).min()


def _r31(ult: list[float], e0: float) -> tuple[bool, bool]:
    """R3.1's two tests: tracks at the smallest delay (ultimate error < 10 % of ‖ω(0)‖), and the
    ultimate error is non-decreasing in ᾱ (to 0.1 % of its value)."""
    return ult[0] < 0.1 * e0, all(b >= a * (1 - 1e-3) for a, b in itertools.pairwise(ult))


#: the unprinted quantities each claim depends on (issue 16; swept ones get a sweep row)
OPEN_CHOICES = {
    "R3.1": [
        "initial gains k̂(0)/ĥ(0)",
        "GP data size (offline points)",
        "data start spread",
        "control period",
        "settle time of the ultimate error",
        "GP hyperparameters",
    ],
    "R3.2": [
        "trigger constant Z̃",
        "bound Z̃_d* on ‖ż_d*‖ in (3.25)",
        "control period",
        "online measurement (commanded input: the fault enters the data; applied: it does not)",
        "online data buffer [points]",
    ],
    "R3.3": [
        "baseline settings of NN-FTAFTC and ET-DDC",
        "initial gains k̂(0)/ĥ(0)",
        "GP data size (offline points)",
        "control period",
        "online measurement (commanded input: the fault enters the data; applied: it does not)",
        "online data buffer [points]",
    ],
    "R3.4": [
        "offline data (PD gains, sampling, starts)",
        "GP data size (offline points)",
        "data start spread",
        "GP hyperparameters",
        "control period",
        "online measurement (commanded input: the fault enters the data; applied: it does not)",
        "online data buffer [points]",
    ],
}


def _saturation(m: dict[str, float], who: str, s: Settings) -> dict[str, Any]:
    """The measured numbers of an online method's data buffer (:func:`buffer_saturation`)."""
    t = m.get("buffer_full_t", math.nan)
    return {
        f"{who}: data buffer ({s.capacity} points) full at [s]": "never" if math.isnan(t) else t,
        f"{who}: trigger firings refused by the full buffer": int(m.get("dropped", 0)),
    }


def _claim_r31(sm: dict[str, dict[str, float]], s: Settings) -> Claim:
    """R3.1 (Fig. 3.4) from the GP-AFTC runs at every delay."""
    L_f = lipschitz_pendulum()
    Q = 5 * np.eye(2)
    ds = s.delays
    ult = [sm[f"gp_aftc_a{a:g}"]["e_ult"] for a in ds]
    e0 = float(np.linalg.norm(pendulum().x0 - np.array([0.0, 1.0])))
    measured1: dict[str, Any] = {"‖ω(0)‖": e0, "1/L_f [s]": 1 / L_f}
    for a, u in zip(ds, ult, strict=True):
        Z = sm[f"gp_aftc_a{a:g}"]["zdot_sup"]
        bound = theorem_bound(a, Z, Q, L_f)
        measured1[f"ᾱ={a:g}: max ‖ω‖ on [{s.settle:g}, {s.t_final:g}] s"] = u
        measured1[f"ᾱ={a:g}: Theorem 3.3.1 bound (Z̃ = measured sup‖ż‖ = {Z:.3g})"] = (
            "vacuous (ᾱ ≥ 1/L_f)" if math.isnan(bound) else bound
        )
    for a in ds:
        m = sm[f"gp_aftc_a{a:g}"]
        measured1[f"ᾱ={a:g}: final k̂, ĥ"] = f"{m['k_final']:.4g}, {m['h_final']:.4g}"
    tracks, grows = _r31(ult, e0)
    gains_grow = all(
        sm[f"gp_aftc_a{b:g}"][k] >= sm[f"gp_aftc_a{a:g}"][k]
        for a, b in itertools.pairwise(ds)
        for k in ("k_final", "h_final")
    )
    r31 = Claim(
        "R3.1",
        "3.4",
        "GP-AFTC tracks; the error bound grows with the delay ᾱ",
        measured1,
        tracks and grows,
        ("tracks at ᾱ = 0.01 (ultimate error < 10 % of ‖ω(0)‖)" if tracks else "does not track at ᾱ = 0.01")
        + ("; ultimate error non-decreasing in ᾱ" if grows else "; ultimate error NOT monotone in ᾱ")
        + "; the theorem's bound is vacuous for ᾱ ≥ 1/L_f"
        + (
            "; final k̂, ĥ increase with ᾱ (Fig. 3.4(c))"
            if gains_grow
            else "; final k̂, ĥ do NOT both increase with ᾱ"
        ),
    )
    return r31


def _claim_r32(sm: dict[str, dict[str, float]], s: Settings) -> Claim:
    """R3.2 (Fig. 3.5) from the ET-DDAFTC runs at every delay."""
    ds = s.delays
    counts = [sm[f"et_ddaftc_a{a:g}"]["events"] for a in ds]
    measured2: dict[str, Any] = {}
    for a, c in zip(ds, counts, strict=True):
        measured2[f"ᾱ={a:g}: points collected (printed {PRINTED_COUNTS.get(a, '—')})"] = c
        measured2[f"ᾱ={a:g}: last event [s]"] = sm[f"et_ddaftc_a{a:g}"]["last_event_t"]
        measured2[f"ᾱ={a:g}: max ‖ω‖ on [{s.settle:g}, {s.t_final:g}] s"] = sm[f"et_ddaftc_a{a:g}"]["e_ult"]
        measured2.update(_saturation(sm[f"et_ddaftc_a{a:g}"], f"ᾱ={a:g}", s))
    decreasing = all(b <= a for a, b in itertools.pairwise(counts))
    fewer = max(counts) < 120
    r32 = Claim(
        "R3.2",
        "3.5",
        "ET-DDAFTC collects few points — fewer than the 120 offline, fewer for a larger ᾱ (printed: 15/8/6/5 "
        "for ᾱ = 0.01/0.1/0.5/1 s)",
        measured2,
        decreasing and fewer,
        f"counts {counts} vs printed {[PRINTED_COUNTS.get(a) for a in ds]} "
        f"(ratio {[round(c / PRINTED_COUNTS[a], 2) for a, c in zip(ds, counts, strict=True) if a in PRINTED_COUNTS]}): "
        + ("non-increasing in ᾱ" if decreasing else "NOT non-increasing in ᾱ")
        + (", all below 120" if fewer else ", not all below 120")
        + f"; last event at {max(sm[f'et_ddaftc_a{a:g}']['last_event_t'] for a in ds):.2f} s (thesis: mainly before 12 s)",
    )
    return r32


def _claim_r33(sm: dict[str, dict[str, float]], s: Settings) -> Claim:
    """R3.3 (Fig. 3.6(a,b)) from the four methods at the smallest delay."""
    a0 = s.delays[0]
    keys = {
        "gp-aftc": f"gp_aftc_a{a0:g}",
        "et-ddaftc": f"et_ddaftc_a{a0:g}",
        "nn-ftaftc": "nn_ftaftc",
        "et-ddc": "et_ddc",
    }
    late = {m: sm[k]["e_mean_late"] for m, k in keys.items()}
    measured3: dict[str, Any] = {
        f"{LABELS[m]}: mean ‖ω‖ on [{s.settle:g}, {s.t_final:g}] s": v for m, v in late.items()
    }
    measured3.update({f"{LABELS[m]}: max ‖ω‖ over the run": sm[k]["e_max"] for m, k in keys.items()})
    for m in ("et-ddaftc", "et-ddc"):
        measured3.update(_saturation(sm[keys[m]], LABELS[m], s))
    full = [LABELS[m] for m in ("et-ddaftc", "et-ddc") if sm[keys[m]].get("dropped", 0) > 0]
    gp_worst = max(late["gp-aftc"], late["et-ddaftc"])
    base_best = min(late["nn-ftaftc"], late["et-ddc"])
    r33 = Claim(
        "R3.3",
        "3.6(a,b)",
        "GP methods (GP-AFTC, ET-DDAFTC) end with smaller error than NN-FTAFTC and ET-DDC",
        measured3,
        gp_worst < base_best,
        f"worst GP method {gp_worst:.3g} vs best baseline {base_best:.3g} (late mean ‖ω‖, ᾱ = {a0:g} s)"
        + (
            f"; the data buffer ({s.capacity} points) of {', '.join(full)} filled and refused points: "
            "its error measures the capacity"
            if full
            else f"; no online buffer filled (capacity {s.capacity} points)"
        ),
    )
    return r33


def _claim_r34(sm: dict[str, dict[str, float]], s: Settings) -> Claim:
    """R3.4 (Fig. 3.6(c,d)) from GP-AFTC on the four offline datasets and ET-DDAFTC."""
    a0 = s.delays[0]
    off = {k: sm[f"offline_d{k}"] for k in range(1, len(DATASETS) + 1)}
    online = sm[f"et_ddaftc_a{a0:g}"]
    measured4: dict[str, Any] = {
        f"offline dataset {k} ({n}×{d:g} s): mean ‖ω‖ over the run": off[k]["e_mean"]
        for k, (n, d) in enumerate(DATASETS, 1)
    }
    measured4["online (ET-DDAFTC): mean ‖ω‖ over the run"] = online["e_mean"]
    for k in off:
        measured4[f"offline dataset {k}: mean ‖ω‖ on [{s.settle:g}, {s.t_final:g}] s"] = off[k]["e_mean_late"]
    measured4[f"online: mean ‖ω‖ on [{s.settle:g}, {s.t_final:g}] s"] = online["e_mean_late"]
    worst = max(off, key=lambda k: off[k]["e_mean"])
    measured4["worst offline dataset"] = worst
    r34 = Claim(
        "R3.4",
        "3.6(c,d)",
        "offline dataset 4 (6 starts × 2 s) tracks worst of the four; online collection keeps a smaller error than offline",
        measured4,
        worst == 4 and online["e_mean"] < min(v["e_mean"] for v in off.values()),
        f"worst offline: dataset {worst}; online mean ‖ω‖ {online['e_mean']:.3g} vs best offline {min(v['e_mean'] for v in off.values()):.3g}",
    )
    return r34


def claim_runs(s: Settings) -> dict[str, list[str]]:
    """The run names (of :func:`_experiment`) each claim reads."""
    a0 = s.delays[0]
    return {
        "R3.1": [f"gp_aftc_a{a:g}" for a in s.delays],
        "R3.2": [f"et_ddaftc_a{a:g}" for a in s.delays],
        "R3.3": [f"gp_aftc_a{a0:g}", f"et_ddaftc_a{a0:g}", "nn_ftaftc", "et_ddc"],
        "R3.4": [f"offline_d{k}" for k in range(1, len(DATASETS) + 1)] + [f"et_ddaftc_a{a0:g}"],
    }


_CLAIMS = {"R3.1": _claim_r31, "R3.2": _claim_r32, "R3.3": _claim_r33, "R3.4": _claim_r34}


def _claims(sm: dict[str, dict[str, float]], s: Settings) -> list[Claim]:
    """Every claim whose runs are in ``sm`` (run name -> metrics), with its open choices."""
    out = []
    for cid, names in claim_runs(s).items():
        if all(n in sm for n in names):
            claim = _CLAIMS[cid](sm, s)
            claim.open_choices = list(OPEN_CHOICES[cid])
            out.append(claim)
    return out


def claims_of(runs: dict[str, Any]) -> list[Claim]:
    """The claims on runs recomputed from saved files (``{"pendulum": ScenarioRun}`` whose metrics
    are keyed by run name and whose ``setup`` is the :class:`Settings`; the sweeps' form)."""
    run = runs.get("pendulum")
    return [] if run is None else _claims(run.metrics, run.setup)


# ---------------------------------------------------------------------- figures
#: axis labels of the pendulum (3.30): z1 an angle, z2 its rate; ω = (z1 − z_d, z2 − ż_d) mixes both;
#: the adaptive gains k̂, ĥ have no consistent physical unit (Q = 5 I and the CARE (3.7) are unitless)
_E_LABEL = "‖ω‖ [rad, rad/s mixed]"
_Z_LABELS = ("z1 [rad]", "z2 [rad/s]")
_GAIN_UNIT = "[a.u.]"


def _panel(
    ax: Any,
    trajs: dict[str, Trajectory],
    column: str,
    ylabel: str,
    title: str,
    order: list[str],
    log: bool = False,
) -> None:
    """``column`` of each run against time (the last row, which holds no control, left out)."""
    for label, tr in trajs.items():
        plot.draw_line(ax, tr.t[:-1], tr[column][:-1], order.index(label), label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if log:
        ax.set_yscale("log")
    ax.grid(alpha=0.3)


def _states(ax: Any, trajs: dict[str, Trajectory], state: int, title: str, order: list[str]) -> None:
    """State ``z1`` or ``z2`` of each run with the desired ``z_d = sin t`` (or ``ż_d``)."""
    t = max((tr.t for tr in trajs.values()), key=len)
    zd = DesiredTrajectory().values(t, 1)
    ax.plot(t, zd[:, state], "k--", lw=1.2, label="desired z_d = sin t, ż_d = cos t")
    for label, tr in trajs.items():
        plot.draw_line(ax, tr.t, tr.x[:, state], order.index(label), label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(_Z_LABELS[state])
    ax.set_title(title)
    ax.grid(alpha=0.3)


def _fig(
    path: Path, title: str, panels: list[Any], cols: int = 2, xlim: tuple[float, float] | None = None
) -> Path:
    """Panels drawn in a grid of ``cols`` columns (an empty last cell removed), one legend, every time
    axis on ``xlim`` (the horizon), axes squashed by a few samples clipped with a note."""
    rows = -(-len(panels) // cols)
    fig, axes = plot.figure_grid(rows, cols, title=title, figsize=(5.6 * cols, 2.9 * rows + 0.9))
    flat = list(axes.flat)
    for ax, draw in zip(flat, panels, strict=False):
        draw(ax)
    for ax in flat[len(panels) :]:
        ax.remove()
    fig.suptitle(title, fontsize=10)
    plot.finish_figure(fig, xlim=xlim)
    return plot.save_figure(fig, path, formats=("png",), dpi=110)[0]


def _figures(trajs: dict[str, Trajectory], s: Settings, outdir: Path) -> list[Path]:
    ds, a0 = s.delays, s.delays[0]
    off = {f"ᾱ={a:g} s": trajs[f"gp_aftc_a{a:g}"] for a in ds}
    on = {f"ᾱ={a:g} s": trajs[f"et_ddaftc_a{a:g}"] for a in ds}
    delays = list(off)

    def gain(group: dict[str, Trajectory], column: str, name: str, title: str) -> Any:
        return lambda ax: _panel(ax, group, f"diag.aftc.{column}", f"{name} {_GAIN_UNIT}", title, delays)

    def counts(ax: Any) -> None:
        for label, tr in on.items():
            fired = tr["diag.aftc.fired"][:-1] > 0.5
            k = delays.index(label)
            plot.draw_line(ax, tr.t[:-1], np.cumsum(fired), k, label, step=True)
            ax.annotate(
                f" {int(fired.sum())}",
                (tr.t[-2], int(fired.sum())),
                color=plot.line_style(k)["color"],
                fontsize=7,
                va="center",
            )
        ax.set_xlabel("t [s]")
        ax.set_ylabel("points collected [-]")
        ax.set_title("(d) data collected (count at the end)")
        ax.grid(alpha=0.3)

    comp = {LABELS["gp-aftc"]: trajs[f"gp_aftc_a{a0:g}"], LABELS["et-ddaftc"]: trajs[f"et_ddaftc_a{a0:g}"]}
    comp.update({LABELS["nn-ftaftc"]: trajs["nn_ftaftc"], LABELS["et-ddc"]: trajs["et_ddc"]})
    offon = {
        f"offline dataset {k} ({n}×{d:g} s)": trajs[f"offline_d{k}"] for k, (n, d) in enumerate(DATASETS, 1)
    }
    offon[LABELS["et-ddaftc"]] = trajs[f"et_ddaftc_a{a0:g}"]  # the online run: the same line as in (a, b)
    both = list(dict.fromkeys([*comp, *offon]))
    e = "diag.track.e_norm"
    xlim = plot.horizon(trajs)
    return [
        _fig(
            outdir / "fig3_4_gp_aftc.png",
            "Fig. 3.4 — GP-AFTC (3.8): (a) ‖ω‖, (b) states, (c) k̂, ĥ per delay ᾱ",
            [
                lambda ax: _panel(ax, off, e, _E_LABEL, "(a) tracking error", delays, log=True),
                lambda ax: _states(ax, off, 0, "(b) z1 and z_d", delays),
                lambda ax: _states(ax, off, 1, "(b) z2 and ż_d", delays),
                gain(off, "k_hat", "k̂", "(c) adaptive gain k̂"),
                gain(off, "h_hat", "ĥ", "(c) adaptive gain ĥ"),
            ],
            xlim=xlim,
        ),
        _fig(
            outdir / "fig3_5_et_ddaftc.png",
            "Fig. 3.5 — ET-DDAFTC (3.21): (a) ‖ω‖, (b) states, (c) k̂, ĥ, (d) data collected per delay",
            [
                lambda ax: _panel(ax, on, e, _E_LABEL, "(a) tracking error", delays, log=True),
                lambda ax: _states(ax, on, 0, "(b) z1 and z_d", delays),
                lambda ax: _states(ax, on, 1, "(b) z2 and ż_d", delays),
                gain(on, "k_hat", "k̂", "(c) adaptive gain k̂"),
                gain(on, "h_hat", "ĥ", "(c) adaptive gain ĥ"),
                counts,
            ],
            xlim=xlim,
        ),
        _fig(
            outdir / "fig3_6_comparison.png",
            f"Fig. 3.6 — (a,b) methods at ᾱ = {a0:g} s; (c,d) offline datasets vs online collection",
            [
                lambda ax: _panel(ax, comp, e, _E_LABEL, "(a) tracking error, methods", both, log=True),
                lambda ax: _panel(
                    ax, offon, e, _E_LABEL, "(c) tracking error, offline vs online", both, log=True
                ),
                lambda ax: _states(ax, comp, 0, "(b) z1, methods", both),
                lambda ax: _states(ax, offon, 0, "(d) z1, offline vs online", both),
                lambda ax: _states(ax, comp, 1, "(b) z2, methods", both),
                lambda ax: _states(ax, offon, 1, "(d) z2, offline vs online", both),
            ],
            xlim=xlim,
        ),
    ]


def _data_figure(info: dict[str, Any], outdir: Path) -> Path:
    def draw(ax: Any) -> None:
        for k, (X, _) in info["data"].items():
            n, d = DATASETS[k - 1]
            plot.draw_line(
                ax,
                X[:, 0],
                X[:, 1],
                k - 1,
                f"dataset {k} ({n}×{d:g} s, {len(X)} points)",
                ls="none",
                ms=3,
                markevery=None,
            )
        zd = DesiredTrajectory().values(np.linspace(0, 2 * np.pi, 200), 1)
        ax.plot(zd[:, 0], zd[:, 1], "k--", lw=1, label="desired (z_d, ż_d)")
        ax.set_xlabel(_Z_LABELS[0])
        ax.set_ylabel(_Z_LABELS[1])
        ax.grid(alpha=0.3)

    return _fig(
        outdir / "fig3_data_offline.png",
        "Offline datasets (PD law, random starts in [−5, 5]²)",
        [draw],
        cols=1,
    )


# ---------------------------------------------------------------------- run
def run(config: RunConfig) -> ChapterResult:
    """Run the Chapter 3 experiments (see module doc) and return the claims with their numbers."""
    t_start = time.perf_counter()
    s = settings(config)
    models = pendulum()
    outdir = Path(config.outdir) / "ch3"
    outdir.mkdir(parents=True, exist_ok=True)
    plant = true_plant(models.true, config, units={"angle": "rad", "rate": "rad/s", "torque": "N.m"})
    runner = _Runner(models, plant, s, config, outdir)
    trajs, info = _experiment(runner, s, seed=0, save=True)
    sm = {name: _metrics(tr, s) for name, tr in trajs.items()}
    paths = {name: outdir / "traj" / f"{tr.meta['experiment']}.npz" for name, tr in trajs.items()}
    figures = [*_figures(trajs, s, outdir), _data_figure(info, outdir)]
    claims = _claims(sm, s)
    choices = _choices(s, config, info, sm)
    if config.sweeps:
        _open_choice_sweeps(config, s, claims, choices)
    seed_stats = _seeds(runner, s, config) if config.seeds else []
    choices.append(f"wall time of this chapter: {time.perf_counter() - t_start:.1f} s")
    return ChapterResult("ch3", TITLE, claims, figures, paths, choices, seed_stats)


#: the campaign family of this chapter (loaded by name: experiments do not import the campaign package)
ENGINE = "gpsafe.thesis.ch3.family"


def _engine() -> Any:
    """:mod:`gpsafe.thesis.ch3.family`, or ``None`` without the campaign extra (dask, pyarrow)."""
    return campaign_engine(ENGINE)


def _open_choice_sweeps(config: RunConfig, s: Settings, claims: list[Claim], choices: list[str]) -> None:
    """Each claim's verdict across the open choices of :func:`gpsafe.thesis.ch3.family.plan`, on the
    campaign engine (every trajectory saved into ``<out>/ch3/open_choices``, the claims recomputed
    from the files); recorded as not run without the campaign extra."""
    engine = _engine()
    if engine is None:
        choices.append("open-choice sweeps not run: the campaign engine is unavailable (dask, pyarrow)")
        return
    plan = engine.plan(config.quick, s)
    sweeps = engine.sweep(
        Path(config.outdir) / "ch3" / "open_choices",
        plan,
        engine.options_of(s),
        quick=config.quick,
        progress=print if config.progress else None,
    )
    for c in claims:
        c.sweeps += sweeps.get(c.id, [])
    choices.append(
        "open-choice sweeps (campaign engine, C++ episodes on the native plant, seed 0, one choice at a "
        "time): " + "; ".join(f"{sw.label} ∈ {{{', '.join(map(str, sw.values))}}}" for sw in plan)
    )


def _seeds(runner: _Runner, s: Settings, config: RunConfig) -> list[SeedStat]:
    """``--seeds N``: with ``--plant native`` on the campaign engine (C++ episodes on a Dask
    LocalCluster, rows streamed to ``<out>/ch3/campaign``, resumable) when dask and pyarrow are
    installed; otherwise (FMU plant, or no campaign extra) the sequential :func:`seed_study`."""
    engine = _engine() if config.plant == "native" else None
    if engine is not None:
        return engine.seed_stats(config, engine.options_of(s))
    return seed_study(runner, s, config)


def seed_study(runner: _Runner, s: Settings, config: RunConfig) -> list[SeedStat]:
    """Repeat the pipeline over seeds (new random starts and noise); a run counts as a failure to
    track when max ‖ω‖ on [settle, t_final] exceeds ``tolerance``."""
    fails: dict[tuple[str, str], list[int]] = {}
    for i in range(1, config.seeds + 1):
        trajs, _ = _experiment(runner, s, seed=i, save=False)
        for name, tr in trajs.items():
            if name.startswith("offline_d2"):
                continue
            fails.setdefault(_label(name, s), []).append(int(_metrics(tr, s)["e_ult"] > s.tolerance))
    return [
        SeedStat(
            LABELS.get(m, m),
            f"{sc} (failure: max ‖ω‖ on [{s.settle:g}, {s.t_final:g}] s > {s.tolerance:g})",
            len(v),
            sum(v),
        )
        for (m, sc), v in sorted(fails.items())
    ]


def _label(name: str, s: Settings) -> tuple[str, str]:
    """``(registered method, scenario)`` of a run name of :func:`_experiment`."""
    a0 = f"ᾱ = {s.delays[0]:g} s"
    if name.startswith("offline_d"):
        return "gp-aftc", f"offline dataset {name[-1]}, {a0}"
    if name in ("nn_ftaftc", "et_ddc"):
        return name.replace("_", "-"), a0 if name == "et_ddc" else "no GP"
    method, _, alpha = name.rpartition("_a")
    return method.replace("_", "-"), f"ᾱ = {alpha} s"


def _choices(
    s: Settings, config: RunConfig, info: dict[str, Any], sm: dict[str, dict[str, float]]
) -> list[str]:
    Y = care_upsilon(5 * np.eye(2))
    L_f = lipschitz_pendulum()
    eta = np.linalg.eigvalsh(Y).max() / 5.0
    return [
        "true plant: the pendulum (3.30) as "
        + ("the bundled FMU (fmpy, Model Exchange)" if config.plant == "fmu" else "the native CVODE plant")
        + "; the controllers know g = 1/(m l²) and learn f",
        f"control period {s.dt:g} s (the thesis integrates the laws in continuous time; at 0.05 s the "
        "sampled adaptive law with k1 = 6 goes unstable, since k̂ grows to ~10–20 and k̂·(ΥB)_2·Δt must stay below 2); "
        "the adaptive laws (3.6) are integrated by explicit Euler with the error held over each interval",
        f"k̂(0) = {s.k0:g}, ĥ(0) = {s.h0:g} (not printed); δ(t) = exp(−0.3 t); Q = 5 I, Υ = {np.round(Y, 5).tolist()}",
        "delayed predictions (Fig. 3.2): the next evaluation starts when the previous one finishes; "
        "before the first one finishes the GP term is 0; α(t) = ᾱ constant",
        "the robust term −β̄σ is implemented as printed (a fixed-sign bias); the sign-aware form is "
        "the option robust='sign'",
        f"GP: SE kernel σ_f = {s.gp['signal_std']:g}, l = {s.gp['length_scale']:g}, σ_n = {s.gp['noise_std']:g} "
        "kept fixed (printed as initial values; ET-DDAFTC starts with no data, so no likelihood fit is possible there)",
        f"offline data: PD k_P = {s.kP:g}, k_D = {s.kD:g} tracking z_d = sin t, uniform starts on [−5, 5]², one "
        f"measurement every {s.sample:g} s: finite difference of z2 over one control interval at its "
        f"midpoint minus g u, + N(0, {s.noise_std:g}²); points per dataset {info['n_points']}",
        f"ET-DDAFTC: L_f = sqrt((g/l)² + (b/(m l²))²) = {L_f:.4g} (1/L_f = {1 / L_f:.3g} s), "
        f"Z̃ = {s.Z_tilde:g}, Z̃_d* = {s.Zd_tilde:g}, η = λmax(Υ)/λmin(Q) = {eta:.4g}; min(ω̄ − ‖ω‖) per delay "
        + str({a: round(sm[f"et_ddaftc_a{a:g}"]["omega_bar_margin"], 3) for a in s.delays})
        + " — where it is ≥ 0, (3.25) is the ratio test σ ≥ σ̄/(2η) and L_f, Z̃ drop out",
        "largest age of the held prediction per delay (Fig. 3.2: below 2ᾱ) "
        + str({a: round(sm[f"gp_aftc_a{a:g}"]["delay_age_max"], 4) for a in s.delays}),
        "online points: measured over the control interval after the event with the "
        + (
            "COMMANDED input (the fault is unknown, so it enters the data)"
            if s.measurement == "commanded"
            else "APPLIED input (the faulted input the plant received: the fault stays out of the data)"
        )
        + "; no measurement noise added online",
        "NN-FTAFTC [65]: c = (2, 2), l = (1, 1), γ = 0.8, a = 1, r_θ = 2, σ_θ = 0.1, θ̂(0) = 0, 81 RBF "
        "centres on a 3⁴ grid of Z = [z1, z2, z_d, ż_d] ∈ [−4, 4]² × [−1, 1]², width 2 (not printed)",
        "ET-DDC [29]: k_c = 2, λ = 1, β̄ = 2, trigger β̄σ ≥ k_c|r|, delayed predictions ᾱ = 0.01 s, no fault compensation",
        f"online data buffer: {s.capacity} points for ET-DDAFTC and ET-DDC (not printed; chosen so that it does not "
        "bind — the law's default 48 fills for ET-DDC, see the capacity sweep of R3.3); per run: points "
        + str({n: sm[n]["events"] for n in sm if "dropped" in sm[n]})
        + ", firings refused by a full buffer "
        + str({n: sm[n]["dropped"] for n in sm if "dropped" in sm[n]}),
        f"ultimate error = max ‖ω‖ on [{s.settle:g}, {s.t_final:g}] s; Theorem 3.3.1's bound evaluated with Z̃ = "
        "the measured sup ‖ż‖ of each run, reported vacuous where ᾱ ≥ 1/L_f",
        f"settings: {asdict(s)}",
    ]
