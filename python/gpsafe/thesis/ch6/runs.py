"""Chapter 6 reproduction: Figures 6.2–6.5 and claims R6.1–R6.4.

Pipeline per plant (ACC (6.32), robot (6.34)):

1. **Data** — the nominal HOCBF filter runs on the *true* plant (no fault) until a barrier level
   turns negative (or the horizon ends); the measurements (6.11) are taken at the interval
   midpoints with noise variance 0.25 (``ResidualTarget``/``residuals_from_trajectory``), saved with
   the run (``ch6/data/<plant>.npz``); for the ACC also the CLF residual ``ΔV`` on the same samples
   (``ch6/data/acc_clf.npz``, :func:`collect_clf_data`).
2. **GPs** with the hyperparameters printed in Section 6.5: the compound GP (EGPBarrier), one SE GP on ``x``
   (GP-SK), the affine-dot-product GP (GP-ADP(L/H)) and, for the ACC, the compound GP of ``ΔV``
   behind the GP-CLF reference (6.32) that every ACC method uses (``acc_reference="nominal"``: the
   nominal CLF instead).
3. **Runs** of every method on the true plant (bundled FMU by default, ``config.plant="native"``
   for CVODE): Fig. 6.2 ACC, Fig. 6.3 ACC with ``Δu_F = 800 cos t`` from 5 s, Fig. 6.4 robot, Fig.
   6.5 robot with ``(0.2 cos t, 0.2 sin t)`` from 1 s.  Each trajectory is saved with the run id.
4. **Claims** computed from the metrics of those runs (:func:`run_metrics`), never stored.

With ``config.seeds = N`` the whole pipeline is repeated N times with fresh data noise, a jittered
initial state and a jittered fault onset, and each method's empirical violation rate is returned.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gpsafe.barriers import CLF, HOCBF
from gpsafe.control import SafeController, Status, make
from gpsafe.control.composition.laws import Goal, linear_feedback
from gpsafe.faults import ActuatorFault
from gpsafe.learning import AffineDotProductGP, CompoundGP, GaussianProcess
from gpsafe.learning.datasets import (
    ResidualDataset,
    ResidualTarget,
    measure_residuals,
    residuals_from_trajectory,
)
from gpsafe.sim import Trajectory, plot, safety_monitors, simulate
from gpsafe.systems import PlantModels, acc_ch6, robot_ch6
from gpsafe.thesis.common import ScenarioRun, pick, run_methods, true_plant
from gpsafe.thesis.common import reached as _reached
from gpsafe.thesis.common import thin as _thin
from gpsafe.thesis.report import LEVEL_RTOL, ChapterResult, Claim, RunConfig, SeedStat, atomic_write

TITLE = "Compound-kernel GP HOCBF (EGPBarrier) and fault-tolerant EGPBarrier (Figures 6.2–6.5)"

#: class-K gains of α_1, α_2 (linear) — not printed in the thesis; identical for every method
ALPHA_GAINS = (1.0, 1.0)
#: CLF rate ξ(V) = k V of the ACC reference (not printed)
CLF_RATE = 1.0
NOISE_STD = 0.5  # variance 0.25 (6.32)
#: plant sub-steps per control step when the fault bias varies within the step (the campaign option
#: ``fault_in_step = "varying"``; the bias at each sub-step's midpoint). Converged: on both plants'
#: faulted runs at dt = 0.02 s, 16 and 64 sub-steps agree to < 4e-6 of each state's range and to
#: 5 digits in min h and min β1 (docs/chapter6.md; tests/thesis/test_ch6_open_choices.py)
FAULT_SUBSTEPS = 16
#: ACC reference: "gp" = the thesis's GP-CLF (6.13) learned from the collection data, "nominal" = the
#: CLF-QP of the nominal model (the collection run always uses the nominal one: no GP exists yet)
ACC_REFERENCE = "gp"
REFERENCES = ("gp", "nominal")

LABELS = {
    "ch6-nominal": "Nominal",
    "egpbarrier": "EGPBarrier",
    "egpbarrier-joint": "EGPBarrier (joint)",
    "ch6-robust": "Robust",
    "gp-sk": "GP-SK",
    "gp-adp-l": "GP-ADP(L)",
    "gp-adp-h": "GP-ADP(H)",
    "ft-egpbarrier": "FT-EGPBarrier",
    "ft-egpbarrier-joint": "FT-EGPBarrier (joint)",
    "ch6-ft-robust": "FT-Robust",
}
ALL_METHODS = ["ch6-nominal", "egpbarrier", "egpbarrier-joint", "ch6-robust", "gp-sk", "gp-adp-l", "gp-adp-h"]
FT_METHODS = ["ch6-nominal", "ft-egpbarrier", "ft-egpbarrier-joint", "ch6-ft-robust"]


@dataclass
class PlantSetup:
    """Everything the thesis fixes (or we chose) for one plant."""

    key: str
    models: PlantModels
    t_final: float
    compound: dict[str, Any]
    psi_f: float
    psi_g: float
    sk: dict[str, Any]
    psi_sk: float
    adp: dict[str, Any]
    psi_l: float
    psi_h: float
    intervals: dict[str, tuple[float, float]]
    fault_onset: float
    fault_bias: Callable[[float], Any]
    du_max: float
    reference: Callable[..., Any]
    goal: Goal | None = None
    clf: Any = None
    reference_mode: str = "nominal"
    x0_jitter: np.ndarray = field(default_factory=lambda: np.zeros(0))
    target_tol: float = 0.1
    clip_reference: bool = False  # u_ref clipped to the input box before the program (open choice)
    clf_rate: float | None = None  # ACC: the CLF rate ξ of the reference (open choice); None: no CLF

    @property
    def h(self) -> Any:
        return next(iter(self.models.safety.values()))


def acc_setup(reference: str = ACC_REFERENCE, clf_rate: float = CLF_RATE) -> PlantSetup:
    """ACC (6.32)/(6.33) with the thesis's GP, Robust, GP-SK and GP-ADP settings.

    ``clf_rate``: ξ of the reference's CLF constraint ``L_fV + L_gV u + ξ V ≤ δ`` (not printed;
    an open choice of R6.1/R6.2).

    ``reference="gp"``: every method's reference is the GP-CLF (``setup.reference(gps)`` with the
    fitted ``gps["clf"]``); ``"nominal"``: the CLF-QP of the nominal model.  ``setup.reference()``
    without GPs is always the nominal CLF (used by the data collection run).
    """
    if reference not in REFERENCES:
        raise ValueError(f"reference must be one of {REFERENCES}, got {reference!r}")
    clf_rate = float(clf_rate)
    if not (math.isfinite(clf_rate) and clf_rate > 0):
        raise ValueError(f"clf_rate must be finite and > 0, got {clf_rate!r}")
    pm = acc_ch6()
    P = pm.nominal.params.as_dict()
    psi_f, psi_g = 1.5, 0.1

    def drag(t: Any, x: Any) -> Any:  # generic arithmetic: also the compiled policy's reference
        v = x[0]
        return P["f0"] + P["f1"] * v + P["f2"] * v * v

    def make_reference(gps: dict[str, Any] | None = None) -> SafeController:
        # cost ‖(u − F_r)/m‖² + δ² (the H = diag(2/m², 2), F = [−2F_r/m², 0] of Chapter 4)
        gp = (gps or {}).get("clf") if reference == "gp" else None
        if reference == "gp" and gps and gp is None:
            raise ValueError("reference='gp' needs the fitted CLF residual GP gps['clf'] (fit_gps)")
        return make(
            "clf-qp",
            pm.nominal,
            pm.clf["speed"],
            rate=clf_rate,
            weight=P["m"] ** 2,
            u_nominal=drag,
            params=pm.objective_params,
            gp=gp,
            psi_f=psi_f,
            psi_g=psi_g,
        )

    return PlantSetup(
        key="acc",
        models=pm,
        t_final=30.0,
        compound=dict(
            n_inputs=1, f_length_scale=1.0, f_signal_std=1.0, g_length_scale=0.08, g_signal_std=1e-3
        ),
        psi_f=psi_f,
        psi_g=psi_g,
        sk=dict(length_scale=1.0, signal_std=1.0),
        psi_sk=1.5,
        adp=dict(n_inputs=1, length_scale=0.1, signal_std=1e-3),
        psi_l=0.1,
        psi_h=0.6,
        # mass in [1650, 2250] kg, drag uncertainty in [0, (2, 6, 18)]: one-sided (known signs)
        intervals={"dm": (0.0, 600.0), "df0": (0.0, 2.0), "df1": (0.0, 6.0), "df2": (0.0, 18.0)},
        fault_onset=5.0,
        fault_bias=lambda t: 800.0 * np.cos(t),
        du_max=800.0,
        reference=make_reference,
        x0_jitter=np.array([0.5, 2.0]),
        clf=pm.clf["speed"],
        reference_mode=reference,
        clf_rate=clf_rate,
    )


def robot_setup(clip_reference: bool = False) -> PlantSetup:
    """Mobile robot (6.34)/(6.35) with the thesis's settings; hybrid law within 0.2 m of the target.

    ``clip_reference``: ``u_ref = sat(−K x)`` (clipped to the input box) instead of the literal
    ``−K x`` of (6.19a) — not printed, and it moves the robot verdicts (R6.3/R6.4 sweep both)."""
    pm = robot_ch6()
    K = 20.0 * np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0]])
    box = pm.nominal.u_bounds if clip_reference else None
    return PlantSetup(
        key="robot",
        models=pm,
        t_final=20.0,
        compound=dict(n_inputs=2, f_length_scale=1.5, f_signal_std=0.5, g_length_scale=0.7, g_signal_std=1.3),
        psi_f=1.9,
        psi_g=0.85,
        sk=dict(length_scale=1.5, signal_std=0.5),
        psi_sk=1.9,
        adp=dict(n_inputs=2, length_scale=0.7, signal_std=1.3),
        psi_l=0.85,
        psi_h=1.7,
        # Δx3 ∈ [0, 1.1], Δx4 ∈ [0, 18], Δm_i ∈ [0, Δm̄_i]: one-sided (a symmetric ±18 is infeasible at x0)
        intervals={"dx3": (0.0, 1.1), "dx4": (0.0, 18.0), "dm1": (0.0, 2.5), "dm2": (0.0, 2.3)},
        fault_onset=1.0,
        fault_bias=lambda t: np.array([0.2 * np.cos(t), 0.2 * np.sin(t)]),
        du_max=0.2,
        reference=lambda gps=None: linear_feedback(K, u_bounds=box),
        goal=Goal([0.0, 0.0], 0.2, K, states=[0, 1]),
        x0_jitter=np.array([0.1, 0.1, 0.0, 0.0]),
        clip_reference=clip_reference,
    )


# ------------------------------------------------------------------------------------ pieces
@dataclass
class Settings:
    """Mode-dependent settings (quick vs full), recorded in ``choices``."""

    dt: float
    max_points: int
    methods: list[str]
    ft_methods: list[str]


def settings(config: RunConfig) -> Settings:
    if config.quick:
        return Settings(0.02, 300, list(ALL_METHODS), list(FT_METHODS))
    return Settings(0.01, 1500, list(ALL_METHODS), list(FT_METHODS))


def _barrier(setup: PlantSetup) -> HOCBF:
    pm = setup.models
    return HOCBF(pm.nominal, setup.h, ALPHA_GAINS, params=pm.objective_params, name="safe")


def _clf(setup: PlantSetup) -> CLF:
    pm = setup.models
    return CLF(pm.nominal, setup.clf, setup.clf_rate or CLF_RATE, params=pm.objective_params, name="clf")


def _common(
    setup: PlantSetup, gps: dict[str, Any] | None = None, alphas: tuple[float, ...] = ALPHA_GAINS
) -> dict[str, Any]:
    return dict(
        alphas=tuple(alphas),
        params=setup.models.objective_params,
        reference=setup.reference(gps),
        goal=setup.goal,
        cone_diagnostics=True,  # Theorem 6.4.1 / Lemmas 6.4.2-6.4.3 next to each step (Fig. panels)
    )


def collect_data(
    setup: PlantSetup,
    plant: Any,
    st: Settings,
    seed: int,
    x0: np.ndarray,
    run_id: str,
    path: Path | None,
) -> tuple[ResidualDataset, Trajectory]:
    """Nominal filter on the true plant until a level turns negative; measurements (6.11)."""
    pm = setup.models
    ctrl = make("ch6-nominal", pm.nominal, setup.h, **_common(setup))
    traj = simulate(
        plant,
        ctrl,
        setup.t_final,
        st.dt,
        x0=x0,
        monitors=safety_monitors(pm),
        progress=False,
        config={"run_id": run_id, "scenario": f"{setup.key}-data", "method": "ch6-nominal"},
    )
    ds = residuals_from_trajectory(
        traj, ResidualTarget(_barrier(setup)), NOISE_STD, seed, stop_at_violation=True
    )
    ds = _thin(ds, st.max_points)  # uniform thinning over the collected interval
    ds.meta.update(run_id=run_id, plant=setup.key, seed=seed, noise_variance=NOISE_STD**2)
    if path is not None:
        atomic_write(path, ds.save)
    return ds, traj


def collect_clf_data(
    setup: PlantSetup,
    traj: Trajectory,
    ds: ResidualDataset,
    st: Settings,
    seed: int,
    path: Path | None = None,
) -> ResidualDataset:
    """CLF residual measurements ``ΔV`` on the SAME collection run and interval as the barrier data
    ``ds`` (same samples, same thinning; independent noise of variance 0.25)."""
    n = int(ds.meta["n_samples"])  # intervals before thinning
    rng = np.random.default_rng([seed, 1])
    cds = measure_residuals(
        traj.x[: n + 1],
        traj.u[:n],
        np.diff(traj.t[: n + 1]),
        ResidualTarget(_clf(setup)),
        NOISE_STD,
        rng,
        meta={"t_end": float(traj.t[n])},
    )
    cds = _thin(cds, st.max_points)
    cds.meta.update(
        run_id=ds.meta.get("run_id"), plant=setup.key, seed=seed, noise_variance=NOISE_STD**2, target="clf"
    )
    if path is not None:
        atomic_write(path, cds.save)
    return cds


def fit_gps(setup: PlantSetup, ds: ResidualDataset, clf_ds: ResidualDataset | None = None) -> dict[str, Any]:
    """The three GPs with the hyperparameters printed in Section 6.5 (no optimisation; listed in
    ``docs/chapter6.md``); with ``clf_ds`` also the compound GP of the CLF residual (same
    hyperparameters as the barrier's compound GP, (6.13))."""
    gps = {
        "compound": CompoundGP(**setup.compound, noise_std=NOISE_STD).fit(ds.X, ds.U, ds.y),
        "sk": GaussianProcess(**setup.sk, noise_std=NOISE_STD).fit(ds.X, ds.y),
        "adp": AffineDotProductGP(**setup.adp, noise_std=NOISE_STD).fit(ds.X, ds.U, ds.y),
    }
    if clf_ds is not None:
        gps["clf"] = CompoundGP(**setup.compound, noise_std=NOISE_STD).fit(clf_ds.X, clf_ds.U, clf_ds.y)
    return gps


def build(
    method: str,
    setup: PlantSetup,
    gps: dict[str, Any],
    fault_time: float | None,
    alphas: tuple[float, ...] = ALPHA_GAINS,
) -> Any:
    """One controller by registry name with this plant's settings (``alphas``: the class-K gains)."""
    pm = setup.models
    kw = _common(setup, gps, alphas)
    ft = dict(du_max=setup.du_max, fault_time=fault_time)
    egp = dict(gp=gps.get("compound"), psi_f=setup.psi_f, psi_g=setup.psi_g)
    extra: dict[str, dict[str, Any]] = {
        "ch6-nominal": {},
        "egpbarrier": egp,
        "egpbarrier-joint": egp,
        "ft-egpbarrier": {**egp, **ft},
        "ft-egpbarrier-joint": {**egp, **ft},
        "gp-sk": dict(gp=gps.get("sk"), psi=setup.psi_sk),
        "gp-adp-l": dict(gp=gps.get("adp"), psi=setup.psi_l),
        "gp-adp-h": dict(gp=gps.get("adp"), psi=setup.psi_h),
        "ch6-robust": dict(true_system=pm.true, intervals=setup.intervals),
        "ch6-ft-robust": dict(true_system=pm.true, intervals=setup.intervals, **ft),
    }
    return make(method, pm.nominal, setup.h, **kw, **extra[method])


def run_metrics(traj: Trajectory, setup_key: str) -> dict[str, float]:
    """The numbers behind the claims, from one trajectory (also used by the tests on reloaded files)."""
    t = traj.t
    b0 = traj["diag.beta_0"]
    b1 = traj["diag.beta_1"]
    hcol = traj.group("true")[0]
    h = traj[hcol]
    feas = traj["diag.feasible"]
    min_beta = float(np.nanmin(np.minimum(b0, b1)))
    out = {
        "min_beta0": float(np.nanmin(b0)),
        "min_beta1": float(np.nanmin(b1)),
        "min_beta": min_beta,
        "min_h_true": float(np.nanmin(h)),
        "max_abs_beta0": float(np.nanmax(np.abs(b0))),  # the scales of the level tolerance
        "max_abs_beta1": float(np.nanmax(np.abs(b1))),
        "max_abs_h_true": float(np.nanmax(np.abs(h))),
        "violation_time": traj.violation(hcol).first_time,
        "beta_violation_time": float(t[np.argmax(np.nan_to_num(np.minimum(b0, b1), nan=1.0) < 0)])
        if min_beta < 0
        else math.nan,
        "infeasible_steps": float(np.sum(feas == 0.0)),
        "infeasible_before_2s": float(np.sum((feas == 0.0) & (t < 2.0))),
        "hybrid_steps": float(np.sum(traj["diag.status"] == Status.HYBRID.code)),
        "mean_margin": traj.mean_margin(hcol),
        "input_deviation": traj.input_deviation(),
    }
    if setup_key == "acc":
        out["mean_speed"] = float(np.trapezoid(traj["x.v"], t) / (t[-1] - t[0]))
        out["final_gap"] = float(traj["x.z"][-1])
    elif setup_key == "robot":  # other plants (campaign user plants): the generic numbers only
        pos = np.column_stack([traj["x.x1"], traj["x.x2"]])
        dist = np.linalg.norm(pos, axis=1)
        out["final_distance"] = float(dist[-1])
        out["time_to_target"] = traj.time_to_target([0.0, 0.0], 0.1, states=["x1", "x2"], stay=True)
        speed = float(np.hypot(traj["x.x3"][-1], traj["x.x4"][-1]))
        out["final_speed"] = speed
        out["stalled"] = float(dist[-1] > 0.1 and speed < 0.05)
    return out


#: fault onset jitter of a seed per plant (half-width, s; a user plant: none)
ONSET_JITTER = {"acc": 0.5, "robot": 0.2}


def seed_variation(setup: PlantSetup, seed: int, jitter: float = 1.0) -> tuple[np.ndarray, float, int]:
    """``(x0, fault onset, data noise seed)`` of ``seed``: with ``rng = default_rng([seed, 6])`` the
    initial state ``x0 + jitter·U(−1, 1)·x0_jitter`` and the onset ``t_F + jitter·U(−1, 1)·j``
    (:data:`ONSET_JITTER`); the data noise seed is ``1000 + seed`` (``jitter`` 0: the thesis x0 and
    onset)."""
    rng = np.random.default_rng([int(seed), 6])
    x0 = setup.models.x0 + jitter * rng.uniform(-1, 1, setup.x0_jitter.size) * setup.x0_jitter
    onset = setup.fault_onset + jitter * rng.uniform(-1, 1) * ONSET_JITTER.get(setup.key, 0.0)
    return np.asarray(x0, dtype=float), float(onset), 1000 + int(seed)


def bias_fault(setup: PlantSetup, onset: float) -> ActuatorFault:
    """The plant's bias fault ``Δu_F(t)`` from ``onset`` (the chapter's runs; the scenario's too)."""
    return ActuatorFault(onset, bias=setup.fault_bias, name=f"bias@{onset:g}")


def run_scenario(
    scenario: str,
    figure: str,
    setup: PlantSetup,
    methods: list[str],
    gps: dict[str, Any],
    plant: Any,
    st: Settings,
    config: RunConfig,
    x0: np.ndarray,
    fault_onset: float | None,
    outdir: Path | None,
    extra_meta: dict[str, Any] | None = None,
) -> ScenarioRun:
    """Every method of one scenario on the true plant; trajectories saved with the run id."""
    faults = None if fault_onset is None else bias_fault(setup, fault_onset)
    return run_methods(
        scenario,
        figure,
        setup,
        {m: functools.partial(build, m, setup, gps, fault_onset) for m in methods},
        plant,
        setup.t_final,
        st.dt,
        config,
        x0,
        faults,
        outdir,
        lambda traj: run_metrics(traj, setup.key),
        {"alpha_gains": list(ALPHA_GAINS), **(extra_meta or {})},
    )


# ------------------------------------------------------------------------------------ claims
_LEVELS = (("min_beta0", "max_abs_beta0"), ("min_beta1", "max_abs_beta1"), ("min_h_true", "max_abs_h_true"))


def _safe(m: dict[str, float]) -> bool:
    """β0, β1 and the true h not negative beyond the tolerance of level claims (``LEVEL_RTOL`` times
    each one's max |value| over the run; without the scales, as metrics of older files: ``≥ 0``)."""
    return all(m[lo] >= -LEVEL_RTOL * m.get(scale, 0.0) for lo, scale in _LEVELS)


def _touches(m: dict[str, float]) -> bool:
    """Safe only within the tolerance: some level reaches 0 or dips below it by less."""
    return _safe(m) and min(m[lo] for lo, _ in _LEVELS) <= 0.0


def _touch(claim: Claim, M: dict[str, dict[str, float]], methods: list[str]) -> Claim:
    """Mark a holding claim whose safe methods are safe only within the tolerance."""
    claim.touches = bool(claim.holds) and any(_touches(M[m]) for m in methods if m in M)
    return claim


def _pick(mets: dict[str, dict[str, float]], keys: list[str], methods: list[str]) -> dict[str, float]:
    return pick(mets, keys, methods, LABELS)


def claim_r61(run: ScenarioRun, egp: str = "egpbarrier", cid: str = "R6.1") -> Claim:
    M = run.metrics
    safe_expected = [egp, "ch6-robust", "gp-sk"]
    viol_expected = ["ch6-nominal", "gp-adp-l", "gp-adp-h"]
    present = [m for m in safe_expected + viol_expected if m in M]
    ok_safe = all(_safe(M[m]) for m in safe_expected if m in M)
    ok_viol = all(not _safe(M[m]) for m in viol_expected if m in M)
    safe_others = [m for m in ("ch6-robust", "gp-sk") if m in M and _safe(M[m])]
    least = all(M[egp]["mean_margin"] < M[o]["mean_margin"] for o in safe_others)
    holds = bool(ok_safe and ok_viol and least)
    why = []
    if not ok_safe:
        why.append("unsafe: " + ", ".join(LABELS[m] for m in safe_expected if m in M and not _safe(M[m])))
    if not ok_viol:
        why.append("stayed safe: " + ", ".join(LABELS[m] for m in viol_expected if m in M and _safe(M[m])))
    if not least:
        why.append(f"{LABELS[egp]} is not the least conservative (mean margin)")
    return Claim(
        cid,
        "6.2",
        "ACC: EGPBarrier, Robust, GP-SK safe; Nominal, GP-ADP(L/H) violate; EGPBarrier least conservative"
        + (" [joint bound]" if egp.endswith("joint") else ""),
        _pick(
            M,
            ["min_beta", "min_h_true", "mean_margin", "input_deviation", "mean_speed", "infeasible_steps"],
            present,
        ),
        holds,
        "; ".join(why) or "reproduced",
    )


def claim_r62(run: ScenarioRun, egp: str = "ft-egpbarrier", cid: str = "R6.2") -> Claim:
    M = run.metrics
    ok = _safe(M[egp]) and _safe(M["ch6-ft-robust"]) and not _safe(M["ch6-nominal"])
    why = []
    for m in (egp, "ch6-ft-robust"):
        if not _safe(M[m]):
            why.append(f"{LABELS[m]} unsafe")
    if _safe(M["ch6-nominal"]):
        why.append("Nominal stayed safe")
    less = M[egp]["mean_margin"] < M["ch6-ft-robust"]["mean_margin"]
    return Claim(
        cid,
        "6.3",
        "ACC with bias 800 cos t: FT-EGPBarrier and (FT-)Robust safe, Nominal not"
        + (" [joint bound]" if egp.endswith("joint") else ""),
        {
            **_pick(
                M,
                ["min_beta", "min_h_true", "mean_margin", "input_deviation", "infeasible_steps"],
                [egp, "ch6-ft-robust", "ch6-nominal"],
            ),
            f"{LABELS[egp]} less conservative than FT-Robust": less,
        },
        bool(ok),
        "; ".join(why) or "reproduced",
    )


def claim_r63(run: ScenarioRun, egp: str = "egpbarrier", cid: str = "R6.3") -> Claim:
    M = run.metrics
    why = []
    hit = [m for m in ("ch6-nominal", "gp-sk", "gp-adp-l") if m in M]
    ok_hit = all(M[m]["min_h_true"] < 0 for m in hit)
    if not ok_hit:
        why.append("did not hit: " + ", ".join(LABELS[m] for m in hit if M[m]["min_h_true"] >= 0))
    ok_h = True
    if "gp-adp-h" in M:
        mh = M["gp-adp-h"]
        ok_h = mh["min_h_true"] >= 0 and not _reached(mh)
        if not ok_h:
            why.append("GP-ADP(H) " + ("hit the obstacle" if mh["min_h_true"] < 0 else "reached the target"))
    ok_egp = _safe(M[egp]) and _reached(M[egp])
    if not ok_egp:
        why.append(f"{LABELS[egp]} " + ("unsafe" if not _safe(M[egp]) else "did not reach the target"))
        if M[egp]["stalled"]:
            why.append(f"{LABELS[egp]} stalled at {M[egp]['final_distance']:.3g} m from the target")
    adp = [m for m in ("gp-adp-l", "gp-adp-h") if m in M]
    ok_inf = all(M[m]["infeasible_before_2s"] > 0 for m in adp) and M[egp]["infeasible_steps"] == 0
    if not ok_inf:
        why.append("infeasibility pattern differs (GP-ADP infeasible before 2 s, EGPBarrier never)")
    present = [m for m in ALL_METHODS if m in M and (not m.startswith("egpbarrier") or m == egp)]
    return Claim(
        cid,
        "6.4",
        "robot: Nominal, GP-SK, GP-ADP(L) hit the obstacle; GP-ADP(H) avoids but misses the target; "
        "EGPBarrier reaches it; GP-ADP infeasible before 2 s"
        + (" [joint bound]" if egp.endswith("joint") else ""),
        _pick(
            M,
            [
                "min_h_true",
                "min_beta1",
                "time_to_target",
                "final_distance",
                "stalled",
                "infeasible_before_2s",
                "infeasible_steps",
                "mean_margin",
            ],
            present,
        ),
        bool(ok_hit and ok_h and ok_egp and ok_inf),
        "; ".join(why) or "reproduced",
    )


def claim_r64(run: ScenarioRun, egp: str = "ft-egpbarrier", cid: str = "R6.4") -> Claim:
    M = run.metrics
    why = []
    ok = True
    for m in (egp, "ch6-ft-robust"):
        good = _safe(M[m]) and _reached(M[m])
        ok &= good
        if not good:
            why.append(
                f"{LABELS[m]} "
                + (
                    "unsafe"
                    if not _safe(M[m])
                    else ("stalled" if M[m]["stalled"] else "did not reach the target")
                )
            )
    if M["ch6-nominal"]["min_h_true"] >= 0:
        ok = False
        why.append("Nominal did not collide")
    return Claim(
        cid,
        "6.5",
        "robot with bias: FT-EGPBarrier and (FT-)Robust safe and reach the target; Nominal collides"
        + (" [joint bound]" if egp.endswith("joint") else ""),
        _pick(
            M,
            [
                "min_h_true",
                "min_beta",
                "time_to_target",
                "final_distance",
                "stalled",
                "infeasible_steps",
                "mean_margin",
            ],
            [egp, "ch6-ft-robust", "ch6-nominal"],
        ),
        bool(ok),
        "; ".join(why) or "reproduced",
    )


# ------------------------------------------------------------------------------------ figures
def figure(run: ScenarioRun, path: Path) -> Path:
    """Panels like the thesis figure: (a) speed with the leader speed v0 and the target v_d (ACC) /
    path with the obstacle and the target (robot), (b) β_0, (c) β_1, (d) feasibility (6.21); units
    on every axis (ACC: h = z − D in m, β1 in m/s; robot: h in m², β1 in m²/s), one legend, one
    time range (the horizon), axes squashed by a few samples clipped with a note."""
    trajs = {LABELS[method]: tr for method, tr in run.trajectories.items()}
    fig, ax = plot.figure_grid(
        2, 2, title=f"Figure {run.figure} ({run.scenario}) — gpsafe reproduction", figsize=(11, 8.2)
    )
    if run.setup.key == "acc":
        p = {**run.setup.models.nominal.params.as_dict(), **run.setup.models.objective_params.as_dict()}
        refs = [
            plot.HLine(p["v0"], "leader speed v0", "k", ":", 1.2),
            plot.HLine(p["v_d"], "target speed v_d", "gray", "--", 1.2),
        ]
        plot.draw_series(ax[0, 0], trajs, "x.v", ylabel="v [m/s]", title="(a) speed", hlines=refs)
        level_units = ("m", "m/s")
    else:
        p = run.setup.models.objective_params.as_dict()
        plot.draw_paths(
            ax[0, 0],
            trajs,
            "x.x1",
            "x.x2",
            obstacles=[((p["cx"], p["cy"]), p["R"])],
            targets=[(0.0, 0.0)],
            start=True,
            xlabel="x1 [m]",
            ylabel="x2 [m]",
            title="(a) position",
        )
        level_units = ("m²", "m²/s")
    plot.draw_levels(ax[0, 1], trajs, "diag.beta_0", ylabel=f"β0 [{level_units[0]}]", title="(b) β0 = h")
    plot.draw_levels(ax[1, 0], trajs, "diag.beta_1", ylabel=f"β1 [{level_units[1]}]", title="(c) β1")
    plot.draw_levels(
        ax[1, 1],
        trajs,
        "diag.lemma642",
        ylabel="1 − bᵀ(MᵀM)⁻¹b [-]",
        title="(d) Lemma 6.4.2 value (≤ 0: condition), infeasible ×",
        mark_infeasible=True,
        required=False,
    )
    plot.finish_figure(fig, xlim=plot.horizon(trajs))
    return plot.save_figure(fig, path, formats=("png",), dpi=110)[0]


# ------------------------------------------------------------------------------------ run
def _acc_reference_choice(mode: str) -> str:
    common = (
        f"min ‖(u − F_r(v))/m‖² + δ² s.t. L_fV + L_gV u{{gp}} + {CLF_RATE}·V ≤ δ, V = (v − 24)² (rate not "
        "printed), the same reference for every ACC method in the clean and the fault scenario; with one "
        "input the two-stage CLF → barrier design equals the joint program"
    )
    if mode == "gp":
        return (
            "ACC reference: the thesis's GP-CLF (6.32), "
            + common.format(gp=" + μ_f + μ_g u + ψ_f σ_f + ψ_g |σ_g u|")
            + (
                "; ΔV = ΔV_f + ΔV_g u learned by a compound GP (6.13) with the ACC hyperparameters (l_f = 1, "
                "σ_f = 1, l_g = 0.08, σ_g = 1e−3, noise variance 0.25, ψ_f = 1.5, ψ_g = 0.1) from the SAME "
                "collection run and interval as the barrier data (independent noise); the collection run "
                "itself uses the nominal CLF (no GP exists yet); option reference='nominal'"
            )
        )
    return "ACC reference: nominal CLF-QP (option reference='nominal'; the thesis uses a GP-CLF), " + (
        common.format(gp="")
    )


def _choices(st: Settings, config: RunConfig, acc_reference: str = ACC_REFERENCE) -> list[str]:
    mode = "quick" if config.quick else "full"
    return [
        f"mode {mode}: control period dt = {st.dt} s (data sampled at the same dt), at most {st.max_points} "
        "training points (uniform thinning of the collected interval); thesis horizons (ACC 30 s, robot 20 s) "
        "and every method in both modes",
        f"class-K functions α1(s) = {ALPHA_GAINS[0]} s, α2(s) = {ALPHA_GAINS[1]} s (linear; not printed) for "
        "every method and both plants",
        _acc_reference_choice(acc_reference),
        "robot reference u_ref = −K x with K = 20·[[1,0,1,0],[0,1,0,1]], passed to min ‖u − u_ref‖² as is "
        "(the literal (6.19a); robot_setup(clip_reference=True) clips it to the input box first — an open "
        "choice, swept on the campaign engine: R6.3/R6.4 rows); hybrid law u = sat(−K x) inside "
        "‖(x1, x2)‖ ≤ 0.2 m for every robot method",
        "u_ref logged for ∫‖u − u_ref‖ is the reference projected on the input box",
        "data: nominal filter on the true plant (no fault) until β0 or β1 < 0 (or the horizon), measurements "
        "(6.11) at the interval midpoints (α_r cancels), noise variance 0.25; GP input is the full state x",
        "GP hyperparameters as printed, not optimised; GP-SK and GP-ADP use the same data as EGPBarrier",
        "joint bound: ψ ‖Σ^{1/2}[1; u]‖ with ψ = max(ψ_f, ψ_g) = ψ_f; thesis bound ψ_f σ_f + ψ_g ‖diag(σ_g) u‖ "
        "(cone units: σ_g are standard deviations)",
        "FT terms: c(x) = ‖b‖Δu + ‖|μ_g| + ψ̂_g σ_g‖Δu (|μ_g|: a true bound), ψ̂_g = ψ_g (thesis bound) or ψ "
        "(joint), Δu_F^max = 800 (ACC) / 0.2 (robot), switched on at the fault onset (detection = onset)",
        "Robust / FT-Robust: one row per vertex of the one-sided box mass ∈ [1650, 2250] kg, Δf ∈ [0, (2, 6, 18)] "
        "(ACC); Δx3 ∈ [0, 1.1], Δx4 ∈ [0, 18], Δm_i ∈ [0, (2.5, 2.3)] (robot) — a symmetric Δx4 ∈ ±18 is "
        "infeasible at x0; exact worst case since β̂_2 is monotone in each parameter",
        "Fig. 6.3/6.5 compare Nominal, FT-EGPBarrier (both bounds) and FT-Robust (Section 6.6.1.2 "
        "introduces the comparison with FT-Robust; the discussion of Figs. 6.3 and 6.5 calls it Robust)",
        "'safe' = min β0, β1 ≥ 0 on the logged levels and true h ≥ 0; 'conservative' = mean true h (time "
        "average), also ∫‖u − u_ref‖, mean speed (ACC), time to ‖(x1,x2)‖ ≤ 0.1 m for good (robot); a stall "
        "= final distance > 0.1 m with speed < 0.05 m/s",
        "infeasible step = the verified solver found the program infeasible (status relaxed: least-violation "
        "input applied); Lemmas 6.4.2/6.4.3 and Theorem 6.4.1 are logged next to it as diagnostics only",
        "CARLA is not involved in Chapter 6; plants are (6.32), (6.34) with the obstacle typo corrected",
        "seeds: data noise seed, x0 jitter U(±0.5 m/s, ±2 m) (ACC) / U(±0.1 m) on the position (robot), fault "
        "onset jitter U(±0.5 s) (ACC) / U(±0.2 s) (robot); a violation = true h < 0 at some step; the thesis "
        "tunes ψ by hand, so no nominal 1 − ρ exists (reported as —)",
    ]


def _pipeline(
    setup: PlantSetup,
    st: Settings,
    config: RunConfig,
    plant: Any,
    seed: int,
    x0: np.ndarray,
    onset: float,
    outdir: Path | None,
    figures: tuple[str, str],
) -> tuple[ScenarioRun, ScenarioRun, ResidualDataset]:
    data_path = None if outdir is None else outdir.parent / "data" / f"{setup.key}.npz"
    ds, data_traj = collect_data(setup, plant, st, seed, x0, config.run_id, data_path)
    clf_ds = None
    if setup.clf is not None and setup.reference_mode == "gp":
        clf_path = None if outdir is None else outdir.parent / "data" / f"{setup.key}_clf.npz"
        clf_ds = collect_clf_data(setup, data_traj, ds, st, seed, clf_path)
    gps = fit_gps(setup, ds, clf_ds)
    meta = {"seed": seed, "n_train": len(ds), "data_t_end": ds.meta.get("t_end")}
    clean = run_scenario(
        setup.key, figures[0], setup, st.methods, gps, plant, st, config, x0, None, outdir, meta
    )
    fault = run_scenario(
        f"{setup.key}-fault",
        figures[1],
        setup,
        st.ft_methods,
        gps,
        plant,
        st,
        config,
        x0,
        onset,
        outdir,
        meta,
    )
    return clean, fault, ds


def run(config: RunConfig, acc_reference: str = ACC_REFERENCE) -> ChapterResult:
    """Run the Chapter 6 experiments (see module doc) and return the claims, figures and files.

    ``acc_reference``: ``"gp"`` (the thesis's GP-CLF, default) or ``"nominal"`` (nominal CLF-QP)."""
    st = settings(config)
    out = Path(config.outdir) / "ch6"
    traj_dir = out / "trajectories"
    t0 = time.perf_counter()
    setups = [acc_setup(acc_reference), robot_setup()]
    result = ChapterResult("ch6", TITLE, [], choices=_choices(st, config, acc_reference))
    runs: dict[str, ScenarioRun] = {}
    datasets: dict[str, ResidualDataset] = {}
    for setup, figs in zip(setups, [("6.2", "6.3"), ("6.4", "6.5")], strict=True):
        plant = true_plant(setup.models.true, config)
        clean, fault, ds = _pipeline(
            setup, st, config, plant, 0, setup.models.x0.copy(), setup.fault_onset, traj_dir, figs
        )
        runs[clean.scenario], runs[fault.scenario] = clean, fault
        datasets[setup.key] = ds
        if config.progress:
            print(f"[ch6] {setup.key}: {len(ds)} data points, {time.perf_counter() - t0:.0f} s")
    result.claims = claims_of(runs)
    if config.sweeps:
        _open_choice_sweeps(config, st, result)
    for key, ds in datasets.items():
        result.choices.append(
            f"{key} data: {len(ds)} points, collection ended at t = {ds.meta.get('t_end'):.3g} s "
            f"({'a level turned negative' if ds.meta.get('stopped_at_violation') else 'horizon reached, no level negative'})"
        )
    names = {
        "acc": "fig6_2_acc",
        "acc-fault": "fig6_3_acc_fault",
        "robot": "fig6_4_robot",
        "robot-fault": "fig6_5_robot_fault",
    }
    for key, r in runs.items():
        result.figures.append(figure(r, out / f"{names[key]}.png"))
        for method, p in r.paths.items():
            result.trajectories[f"{key}/{method}"] = p
    if config.seeds > 0:
        result.seed_stats = _seed_stats(config, st, setups)
    if config.progress:
        print(f"[ch6] done in {time.perf_counter() - t0:.0f} s")
    return result


#: (claim id, claim function, scenario, the EGPBarrier variant it is about)
CLAIMS: tuple[tuple[str, Callable[..., Claim], str, str], ...] = (
    ("R6.1", claim_r61, "acc", "egpbarrier"),
    ("R6.1j", claim_r61, "acc", "egpbarrier-joint"),
    ("R6.2", claim_r62, "acc-fault", "ft-egpbarrier"),
    ("R6.2j", claim_r62, "acc-fault", "ft-egpbarrier-joint"),
    ("R6.3", claim_r63, "robot", "egpbarrier"),
    ("R6.3j", claim_r63, "robot", "egpbarrier-joint"),
    ("R6.4", claim_r64, "robot-fault", "ft-egpbarrier"),
    ("R6.4j", claim_r64, "robot-fault", "ft-egpbarrier-joint"),
)
#: the methods a claim function needs besides its EGPBarrier variant
_NEEDS = {
    claim_r61: (),
    claim_r62: ("ch6-ft-robust", "ch6-nominal"),
    claim_r63: (),
    claim_r64: ("ch6-ft-robust", "ch6-nominal"),
}

#: the methods a claim says are safe, besides its EGPBarrier variant (a holding claim "touches" when
#: one of them is safe only within the tolerance)
_CLAIMED_SAFE = {
    claim_r61: ("ch6-robust", "gp-sk"),
    claim_r62: ("ch6-ft-robust",),
    claim_r63: ("gp-adp-h",),
    claim_r64: ("ch6-ft-robust",),
}

#: every unprinted quantity each claim's verdict may depend on (swept ones get a sweep row)
OPEN_CHOICES = {
    "R6.1": [
        "class-K gains α1, α2",
        "ACC reference (GP-CLF / nominal CLF)",
        "CLF rate ξ",
        "control period dt",
    ],
    "R6.2": [
        "class-K gains α1, α2",
        "ACC reference (GP-CLF / nominal CLF)",
        "CLF rate ξ",
        "FT terms from (onset / t = 0): the chapter switches them on at the onset (detection = onset)",
        "fault bias held per control step (zero-order hold at the control instants) or varying within it "
        f"(the plant sees Δu(t) at {FAULT_SUBSTEPS} sub-steps of each step)",
        "control period dt",
    ],
    "R6.3": [
        "u_ref clipped to the input box",
        "class-K gains α1, α2",
        "hybrid-law radius 0.2 m",
        "control period dt",
    ],
    "R6.4": [
        "u_ref clipped to the input box",
        "class-K gains α1, α2",
        "FT terms from (onset / t = 0): the chapter switches them on at the onset (detection = onset)",
        "fault bias held per control step (zero-order hold at the control instants) or varying within it "
        f"(the plant sees Δu(t) at {FAULT_SUBSTEPS} sub-steps of each step)",
        "control period dt",
    ],
}


def claims_of(runs: dict[str, ScenarioRun]) -> list[Claim]:
    """Every claim of :data:`CLAIMS` whose scenario and methods are in ``runs`` (the main run, or one
    point of an open-choice sweep), with its open choices."""
    out = []
    for cid, fn, sc, egp in CLAIMS:
        run = runs.get(sc)
        if run is None or egp not in run.metrics or any(m not in run.metrics for m in _NEEDS[fn]):
            continue
        claim = _touch(fn(run, egp, cid), run.metrics, [egp, *_CLAIMED_SAFE[fn]])
        claim.open_choices = list(OPEN_CHOICES[cid.rstrip("j")])
        out.append(claim)
    return out


#: the open-choice sweeps (campaign engine), loaded by name like the seed engine
CHOICE_ENGINE = "gpsafe.thesis.choices"
#: the data draws of each swept value (quick mode: one, full mode: three)
SWEEP_DRAWS = {True: (0,), False: (0, 1, 2)}


def _open_choice_sweeps(config: RunConfig, st: Settings, result: ChapterResult) -> None:
    """Each claim's verdict across the open choices of :func:`gpsafe.thesis.choices.plan`, on the
    campaign engine (needs the campaign extra: dask, pyarrow; otherwise recorded as not run)."""
    import importlib

    try:
        engine = importlib.import_module(CHOICE_ENGINE)
    except ImportError as exc:
        result.choices.append(f"open-choice sweeps not run: the campaign engine is unavailable ({exc})")
        return
    methods = (
        engine.QUICK_METHODS
        if config.quick
        else {"acc": ALL_METHODS, "robot": ALL_METHODS, "acc-fault": FT_METHODS, "robot-fault": FT_METHODS}
    )
    sweeps = engine.sweep_claims(
        Path(config.outdir) / "ch6" / "open_choices",
        engine.plan(config.quick, st.dt),
        methods,
        {"dt": st.dt, "max_points": st.max_points},
        claims_of,
        progress=print if config.progress else None,
        seeds=SWEEP_DRAWS[config.quick],
    )
    for c in result.claims:
        c.sweeps += sweeps.get(c.id, [])


#: the campaign engine (the layer above the experiments, loaded by name when ``--seeds`` asks for it)
SEED_ENGINE = "gpsafe.thesis.seeds"


def _seed_stats(config: RunConfig, st: Settings, setups: list[PlantSetup]) -> list[SeedStat]:
    """``--seeds N``: with ``--plant native`` on the campaign engine (C++ episodes on a Dask
    LocalCluster, rows streamed to ``<out>/ch6/campaign``, resumable) when dask and pyarrow are
    installed; otherwise (FMU plant, or no campaign extra) the sequential :func:`seed_study`."""
    if config.plant == "native":
        import importlib

        try:
            engine = importlib.import_module(SEED_ENGINE)
        except ImportError:
            engine = None
        if engine is not None:
            return engine.seed_stats(config, st, setups)
    return seed_study(config, st, setups)


def seed_study(config: RunConfig, st: Settings, setups: list[PlantSetup]) -> list[SeedStat]:
    """Repeat the pipeline over ``config.seeds`` seeds; count true-h violations per method."""
    counts: dict[tuple[str, str], list[int]] = {}
    for setup in setups:
        plant = true_plant(setup.models.true, config)
        for s in range(1, config.seeds + 1):
            x0, onset, data_seed = seed_variation(setup, s)
            clean, fault, _ = _pipeline(setup, st, config, plant, data_seed, x0, onset, None, ("", ""))
            for r in (clean, fault):
                for method, m in r.metrics.items():
                    c = counts.setdefault((r.scenario, method), [0, 0])
                    c[0] += 1
                    c[1] += int(m["min_h_true"] < 0)
    return [SeedStat(LABELS[m], sc, n, v, None) for (sc, m), (n, v) in counts.items()]
