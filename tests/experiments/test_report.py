"""The reproduction report writer and the Clopper–Pearson interval."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import binomtest

from gpsafe.experiments import ChapterResult, Claim, RunConfig, SeedStat, clopper_pearson, write_report


@pytest.mark.parametrize(("k", "n"), [(0, 10), (3, 10), (10, 10), (17, 250)])
def test_clopper_pearson_matches_scipy(k, n):
    ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
    assert clopper_pearson(k, n) == pytest.approx((ref.low, ref.high), abs=1e-12)


def test_clopper_pearson_bad_counts():
    with pytest.raises(ValueError):
        clopper_pearson(5, 3)
    assert all(np.isnan(clopper_pearson(0, 0)))


def test_report_lists_every_claim_with_its_numbers(tmp_path):
    config = RunConfig(outdir=tmp_path, seeds=4)
    res = ChapterResult(
        "ch9",
        "Test chapter",
        [
            Claim("R9.1", "9.1", "method A is safe", {"min beta0": 0.25, "violation s": 0.0}, True),
            Claim("R9.2", "9.2", "B violates", {"min beta0": 0.5}, False, "B stayed safe"),
        ],
        choices=["leader speed 13.89 m/s"],
        seed_stats=[SeedStat("A", "nominal", 4, 1, nominal_safety=0.95)],
    )
    path = write_report([res], config, {"gpsafe": "0"})
    text = path.read_text()
    assert config.run_id in text
    assert "| [R9.1](#r91) | 9.1 | method A is safe | **holds** |" in text
    assert "### R9.1" in text and "| min beta0 | 0.25 |" in text and "| violation s | 0 |" in text
    assert "**does not hold** — B stayed safe" in text
    assert "leader speed 13.89 m/s" in text
    lo, hi = clopper_pearson(1, 4)
    assert f"[{lo:.3g}, {hi:.3g}]" in text
    data = json.loads((tmp_path / "report.json").read_text())
    assert data["run_id"] == config.run_id
    assert data["chapters"][0]["claims"][1]["holds"] is False


def test_run_config_validation(tmp_path):
    with pytest.raises(ValueError, match="plant"):
        RunConfig(outdir=tmp_path, plant="carla")
    with pytest.raises(ValueError, match="seeds"):
        RunConfig(outdir=tmp_path, seeds=-1)
    assert RunConfig(outdir=tmp_path).run_id != RunConfig(outdir=tmp_path).run_id
