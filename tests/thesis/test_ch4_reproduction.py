"""Chapter 4 reproduction in quick mode: the report's numbers come from the runs it just made."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gpsafe.learning.datasets import ResidualDataset
from gpsafe.sim import Trajectory
from gpsafe.thesis import RunConfig, reproduce
from gpsafe.thesis.ch4 import runs as ch4


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    # the open-choice sweeps run on the campaign engine: tests/campaign/test_campaign_ch4.py and the
    # FMU smoke test below
    out = tmp_path_factory.mktemp("ch4_quick")
    config = RunConfig(out, quick=True, plant="native", progress=False, sweeps=False)
    path, results = reproduce(["ch4"], config)
    return config, path, results[0]


def _levels(tr: Trajectory) -> tuple[float, float]:
    return float(np.nanmin(tr.diag("beta_0")[:-1])), float(np.nanmin(tr.diag("beta_1")[:-1]))


def _outcome(tr: Trajectory) -> str:
    """The level outcome by hand: negative below −1e-6·max|β_i| for some level, touches at or above."""
    worst = "positive"
    for i in (0, 1):
        b = tr.diag(f"beta_{i}")[:-1]
        b = b[np.isfinite(b)]
        if b.min() < -1e-6 * np.abs(b).max():
            return "negative"
        if b.min() <= 0:
            worst = "touches"
    return worst


def _word(holds: bool, touches: bool) -> str:
    return "touches" if holds and touches else ("holds" if holds else "does not hold")


def test_claims_are_the_numbers_of_the_saved_runs(quick):
    config, path, res = quick
    assert [c.id for c in res.claims] == ["R4.1", "R4.2", "R4.3"]
    trajs = {name: Trajectory.load(p) for name, p in res.trajectories.items()}
    for name, tr in trajs.items():  # every file was written by this run
        assert tr.meta["run_id"] == config.run_id, name
        assert tr.meta["config"]["user"].get("run_id", config.run_id) == config.run_id
    c41, c42, c43 = res.claims
    # R4.1: recompute min β_i, the distance margin and the verdict from the reloaded files
    margins = {}
    for f in ch4.FORMS:
        tr = trajs[f"gp_{f}"]
        b0, b1 = _levels(tr)
        assert c41.measured[f"{f}.min_beta_0"] == pytest.approx(b0, abs=0, rel=1e-12)
        assert c41.measured[f"{f}.min_beta_1"] == pytest.approx(b1, abs=0, rel=1e-12)
        h = tr["true.distance"]
        assert c41.measured[f"{f}.min_d_minus_10"] == pytest.approx(float(np.min(tr["x.d"]) - 10.0), abs=1e-9)
        margin = float(np.sum(0.5 * (h[1:] + h[:-1]) * np.diff(tr.t)) / (tr.t[-1] - tr.t[0]))
        assert c41.measured[f"{f}.mean_margin_m"] == pytest.approx(margin, rel=1e-9)
        assert c41.measured[f"{f}.infeasible_steps"] == int(np.sum(tr.diag("feasible")[:-1] == 0))
        margins[f] = margin
        assert c41.measured[f"{f}.levels"] == _outcome(tr)
    outs = {_outcome(trajs[f"gp_{f}"]) for f in ch4.FORMS}
    root = margins["sqrt"] > max(margins["linear"], margins["quadratic"])
    assert not any(c.sweeps for c in res.claims)  # sweeps off
    assert all(c.open_choices for c in res.claims)
    assert (c41.holds, c41.touches) == (
        "negative" not in outs and root,
        "negative" not in outs and root and "touches" in outs,
    )
    # R4.2
    mins = {f: _levels(trajs[f"ft_{f}"]) for f in ch4.FORMS}
    for f, (b0, b1) in mins.items():
        assert c42.measured[f"{f}.min_beta_0"] == b0 and c42.measured[f"{f}.min_beta_1"] == b1
    outs = {_outcome(trajs[f"ft_{f}"]) for f in ch4.FORMS}
    assert (c42.holds, c42.touches) == ("negative" not in outs, "negative" not in outs and "touches" in outs)
    # R4.3: the baseline is ref. [38]'s affine-dot-product GP cone
    assert trajs["base_full"].meta["config"]["controller"]["method"] == "gp-adp-ref38"
    assert trajs["noft_full"].meta["config"]["controller"]["method"] == "gp-hocbf-no-ft"
    assert c43.measured["base_full.min_beta_0"] == _levels(trajs["base_full"])[0]
    assert c43.measured["base_half.min_beta_1"] == _levels(trajs["base_half"])[1]
    full, half = _outcome(trajs["base_full"]), _outcome(trajs["base_half"])
    assert c43.holds == (full == "negative" and half != "negative")
    assert c43.measured["base_no_fault.min_level"] == min(_levels(trajs["base_x0"]))
    assert "fault.bias.force" not in trajs["base_x0"].columns
    # the bias really was applied as recorded: S |sin t| from t_F
    tr = trajs["base_full"]
    S = c42.measured["bias_scale_N"]
    on = tr.t[:-1] >= 0.25
    assert np.allclose(tr["fault.bias.force"][:-1][on], S * np.abs(np.sin(tr.t[:-1][on])))
    assert np.all(tr["fault.bias.force"][:-1][~on] == 0.0)
    # the report and its json carry these numbers and the run id
    text = path.read_text()
    assert config.run_id in text and "R4.1" in text and "R4.3" in text
    payload = json.loads((path.parent / "report.json").read_text())
    assert payload["run_id"] == config.run_id
    ch = next(c for c in payload["chapters"] if c["chapter"] == "ch4")
    assert ch["claims"][0]["measured"]["linear.min_beta_0"] == c41.measured["linear.min_beta_0"]


def test_proposed_methods_keep_levels_nonnegative_on_their_scenarios(quick):
    """GP-CLF-HOCBF (linear, quadratic) without fault and FT-GP-CLF-HOCBF (linear, quadratic) under
    the bias keep every β_i ≥ 0; the nominal filter violates on the true plant (data end there)."""
    _, _, res = quick
    trajs = {name: Trajectory.load(p) for name, p in res.trajectories.items()}
    for name in ("gp_linear", "gp_quadratic", "ft_linear", "ft_quadratic", "ft_half"):
        assert min(_levels(trajs[name])) >= 0, name
        assert np.nanmin(trajs[name]["true.distance"]) >= 0, name
    for f in ch4.FORMS:
        assert min(_levels(trajs[f"nominal_{f}"])) < 0
    # root form (4.25): at most boundary chattering of the sampled-data loop (h within 1e-5 m)
    for name in ("gp_sqrt", "ft_sqrt"):
        tr = trajs[name]
        b0, b1 = _levels(tr)
        assert b0 > -1e-5 and b1 > -0.01, name
        neg = tr.diag("beta_1")[:-1] < 0
        assert np.all(tr["true.distance"][:-1][neg] < 1e-3), name


def test_datasets_and_figures_saved_with_the_run(quick):
    config, _, res = quick
    outdir = config.outdir / "ch4"
    for f in ch4.FORMS:
        for what in ("delta_h_r", "delta_V"):
            ds = ResidualDataset.load(outdir / "data" / f"{f}_{what}.npz")
            assert ds.meta["run_id"] == config.run_id and ds.meta["noise_var"] == 0.05
            assert ds.meta["stopped_at_violation"] is True and len(ds) > 100
    names = {p.name for p in res.figures}
    assert {"fig4_3_gp_clf_hocbf.png", "fig4_4_ft_gp_clf_hocbf.png", "fig4_5_comparison.png"} <= names
    for p in res.figures:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert any("bias unit" in c for c in res.choices) and any("class-K gains" in c for c in res.choices)


def test_fmu_smoke_with_seeds(tmp_path, monkeypatch):
    """The default FMU plant end to end (short horizon) with one seed (the sequential seed study:
    FMU plant), and one open choice swept on the campaign engine (GP-ADP ψ, two values)."""
    from gpsafe.thesis.ch4 import family as engine
    from gpsafe.thesis.choices import OptionSweep

    monkeypatch.setattr(
        ch4, "settings", lambda config: ch4.Settings(t_final=3.0, dt=0.05, max_points=30, n_restarts=0)
    )
    label = ch4.CHOICE_LABELS["adp_psi"]
    monkeypatch.setattr(
        engine, "plan", lambda quick: [OptionSweep("adp_psi", (1.2, 4.8), label, 1.2, ("acc",))]
    )
    config = RunConfig(tmp_path, quick=True, plant="fmu", seeds=1, progress=False)
    path, results = reproduce(["ch4"], config)
    res = results[0]
    assert (tmp_path / "fmus").exists() and path.exists()
    tr = Trajectory.load(res.trajectories["ft_linear"])
    assert tr.meta["run_id"] == config.run_id and "FMUPlant" in json.dumps(tr.meta["config"]["plant"])
    methods = {s.method for s in res.seed_stats}
    assert methods == set(ch4.METHODS)
    assert all(s.runs == 1 and 0 <= s.violations <= 1 and s.nominal_safety is None for s in res.seed_stats)
    assert [c.id for c in res.claims] == ["R4.1", "R4.2", "R4.3"]
    assert all(math.isfinite(c.measured["linear.min_beta_0"]) for c in res.claims[:2])
    # the sweep: R4.3 only (the ψ of the baseline), its own row and the (4.14)-baseline comparison
    c41, c42, c43 = res.claims
    assert not c41.sweeps and not c42.sweeps
    assert [(sw.choice, sw.counts) for sw in c43.sweeps] == [
        (label, True),
        (f"{label} [baseline {ch4.BASELINE_LABELS['noft']}]", False),
    ]
    sw = c43.sweeps[0]
    assert sw.values == ["1.2", "4.8"] and sw.used == "1.2" and len(sw.verdicts) == 2
    assert c43.depends == (set(sw.verdicts) != {c43.verdict})
    assert (tmp_path / "ch4" / "open_choices" / "adp_psi-acc" / "rows").is_dir()
    assert label in path.read_text()
