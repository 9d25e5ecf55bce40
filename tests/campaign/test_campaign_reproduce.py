"""``gpsafe reproduce ch6 --plant native --seeds N`` runs its seed study on the campaign engine."""

from __future__ import annotations

from gpsafe.thesis.ch6 import runs as ch6
from gpsafe.thesis.report import RunConfig


def test_seed_study_on_the_campaign_engine(tmp_path):
    config = RunConfig(outdir=tmp_path, quick=True, plant="native", seeds=1, progress=False)
    st = ch6.settings(config)
    st.methods, st.ft_methods = ["ch6-nominal", "egpbarrier"], ["ch6-nominal"]  # fewer compiles
    stats = ch6._seed_stats(config, st, [ch6.robot_setup()])
    by_key = {(s.scenario, s.method): s for s in stats}
    assert {sc for sc, _ in by_key} == {"robot", "robot-fault"}
    assert all(s.runs == 1 for s in stats)
    # the same verdicts as the sequential seed study (tests/experiments: seed_study)
    assert by_key[("robot", "Nominal")].violations == 1
    assert by_key[("robot", "EGPBarrier")].violations == 0
    # streamed and resumable under <out>/ch6/campaign, with its own report
    assert (tmp_path / "ch6" / "campaign" / "report.md").exists()
    assert list((tmp_path / "ch6" / "campaign" / "rows").glob("part-*.parquet"))
