"""The reproduction report writer and the Clopper–Pearson interval."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import binomtest

from gpsafe.thesis import ChapterResult, Claim, RunConfig, SeedStat, clopper_pearson, write_report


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


def test_level_outcome_is_scale_aware():
    from gpsafe.thesis.report import LEVEL_RTOL, level_outcome

    assert level_outcome([3.0, 0.5, 1e-9]) == "positive"
    # a metre-scale level parked on the boundary: −0.5 µm is a touch, −0.5 mm a violation
    assert level_outcome([20.0, 5.0, -0.5e-6]) == "touches"
    assert level_outcome([20.0, 5.0, -0.5e-3]) == "negative"
    # the same relative depth on a level of scale 1e-3 is negative beyond the tolerance
    assert level_outcome([1e-3, -0.5e-6]) == "negative"
    assert level_outcome([np.nan, 1.0, -LEVEL_RTOL]) == "touches"  # NaN rows ignored; the bound is inclusive
    assert level_outcome([0.0, 2.0]) == "touches"
    with pytest.raises(ValueError):
        level_outcome([np.nan])


def test_verdicts_touches_depends_and_the_other_modes_column(tmp_path):
    from gpsafe.thesis.report import ChoiceSweep

    sweep = ChoiceSweep("bias unit", ["0.025", "0.1"], ["holds", "does not hold"], used="0.1")
    shown = ChoiceSweep("other baseline", ["0.1"], ["holds"], used="0.1", counts=False)
    claims = [
        Claim("R9.1", "9.1", "levels stay positive", {}, True, touches=True),
        Claim(
            "R9.2",
            "9.2",
            "baseline goes negative",
            {},
            False,
            sweeps=[sweep],
            open_choices=["bias unit", "gain"],
        ),
        Claim("R9.3", "9.3", "compared only", {}, True, sweeps=[shown]),
    ]
    assert [c.verdict for c in claims] == ["touches", "does not hold", "holds"]
    assert [c.depends for c in claims] == [False, True, False]
    quick = RunConfig(outdir=tmp_path / "quick", quick=True)
    text = write_report([ChapterResult("ch9", "T", claims)], quick, {}).read_text()
    assert "| **touches within tolerance** |" in text
    assert "**depends** (this run: does not hold)" in text
    assert "bias unit: 0.025 holds, 0.1 (run) does not hold<br>not swept: gain" in text
    assert "mode (last run" not in text  # no other mode's verdicts yet
    assert json.loads((tmp_path / "quick" / "verdicts.quick.json").read_text())["verdicts"] == {
        "R9.1": "touches",
        "R9.2": "depends (run: does not hold)",
        "R9.3": "holds",
    }
    # the full report (in the parent folder, as `gpsafe reproduce --full` writes them) shows the quick ones
    full = RunConfig(outdir=tmp_path, quick=False)
    claims_full = [Claim("R9.1", "9.1", "levels stay positive", {}, False), claims[1], claims[2]]
    text = write_report([ChapterResult("ch9", "T", claims_full)], full, {}).read_text()
    assert f"| quick mode (last run `{quick.run_id[:8]}`) |" in text
    assert "| [R9.1](#r91) | 9.1 | levels stay positive | **does not hold** | — | touches |" in text
    # and a later quick report shows the full verdicts
    text = write_report([ChapterResult("ch9", "T", claims)], quick, {}).read_text()
    assert f"| full mode (last run `{full.run_id[:8]}`) |" in text and "| does not hold |" in text


def test_provenance_is_the_packages_not_the_working_directorys(tmp_path, monkeypatch):
    import subprocess
    import sys
    import types
    from pathlib import Path

    import gpsafe
    from gpsafe.provenance import describe, provenance

    monkeypatch.chdir(tmp_path)  # not a git checkout
    pkg = Path(gpsafe.__file__).resolve().parent
    here = subprocess.run(["git", "-C", str(pkg), "rev-parse", "HEAD"], capture_output=True, text=True)
    p = provenance()
    assert p["source_dir"] == str(pkg)
    assert p["source_commit"] == (here.stdout.strip() if here.returncode == 0 else None)
    fake = types.ModuleType("gpsafe._build_info")
    fake.COMMIT, fake.DIRTY, fake.BUILT = "0123456789abcdef0123", False, "2026-01-01T00:00:00Z"
    monkeypatch.setitem(sys.modules, "gpsafe._build_info", fake)
    p = provenance()
    assert (p["build_commit"], p["build_dirty"]) == ("0123456789abcdef0123", False)
    assert describe(p).startswith("commit `0123456789ab` (clean, recorded at build 2026-01-01T00:00:00Z)")
    monkeypatch.setitem(sys.modules, "gpsafe._build_info", None)  # no build record: import fails
    p = provenance()
    assert p["build_commit"] == "unknown" and describe(p).startswith("build commit unknown")
    text = write_report([], RunConfig(outdir=tmp_path), {}).read_text()
    assert "Provenance: " + describe() in text


def test_reproduce_full_runs_the_quick_pass_first(tmp_path, monkeypatch):
    """`gpsafe reproduce --full` runs quick into OUT/quick, then full into OUT (so the full report
    carries the quick verdicts); --full-only and the default run one mode."""
    import gpsafe.thesis as experiments
    from gpsafe.cli import main

    calls = []

    def fake(chapters, config):
        calls.append((list(chapters), config.quick, config.outdir, config.sweeps))
        return write_report([], config, {}), []

    monkeypatch.setattr(experiments, "reproduce", fake)
    assert main(["reproduce", "ch9", "--full", "--out", str(tmp_path), "--no-progress"]) == 0
    assert calls == [(["ch9"], True, tmp_path / "quick", True), (["ch9"], False, tmp_path, True)]
    calls.clear()
    assert main(["reproduce", "--full", "--full-only", "--no-sweeps", "--out", str(tmp_path)]) == 0
    assert calls == [([], False, tmp_path, False)]
    calls.clear()
    assert main(["reproduce", "--out", str(tmp_path)]) == 0
    assert calls == [([], True, tmp_path, True)]


def _tables(markdown: str) -> list[tuple[list[str], list[list[str]]]]:
    """(header cells, [cells of each body row]) of every table as markdown-it-py (GFM tables) parses
    it, each cell its inline source after the parser's unescaping of ``\\|``."""
    from markdown_it import MarkdownIt

    tables, head, rows, cells, in_head, in_cell = [], [], [], [], False, False
    for tok in MarkdownIt("commonmark").enable("table").parse(markdown):
        if tok.type == "table_open":
            head, rows = [], []
        elif tok.type in ("thead_open", "thead_close"):
            in_head = tok.type == "thead_open"
        elif tok.type == "tr_open":
            cells = []
        elif tok.type in ("th_open", "td_open"):
            cells.append("")
            in_cell = True
        elif tok.type in ("th_close", "td_close"):
            in_cell = False
        elif tok.type == "inline" and in_cell:
            cells[-1] = "".join(c.content for c in tok.children if c.type in ("text", "code_inline"))
        elif tok.type == "tr_close":
            (head.extend if in_head else rows.append)(cells)
        elif tok.type == "table_close":
            tables.append((head, rows))
    return tables


def test_report_tables_render_with_every_row_at_the_header_width(tmp_path):
    """Claim texts, comments, measured names and sweep values with ``|`` (``|sin t|``) and line
    breaks stay in their cell: each row of each rendered table has the header's column count and
    the cells read back as written (GFM drops a row's excess cells, so the count alone cannot see
    a split cell)."""
    from gpsafe.thesis.report import ChoiceSweep

    sweep = ChoiceSweep("bias |unit|", ["0.1 |x|", "0.2"], ["holds", "does not hold"], used="0.1 |x|")
    claims = [
        Claim(
            "R9.1",
            "9.1",
            "Δu_F = S|sin t| is tolerated",
            {"max |u| [N]": 1.5, "a | b": "x | y"},
            True,
            sweeps=[sweep],
            open_choices=["bias |unit|", "ξ | dt"],
        ),
        Claim("R9.2", "9.2", "plain", {"v": 1}, False),
    ]
    res = ChapterResult("ch9", "T", claims, seed_stats=[SeedStat("A|B", "s |1|", 3, 1)])
    text = write_report([res], RunConfig(outdir=tmp_path), {"gpsafe": "0"}).read_text()
    tables = _tables(text)
    assert len(tables) == 5  # claims, two measured tables, the sweep, the seed statistics
    for head, rows in tables:
        assert rows and all(len(r) == len(head) for r in rows), (head, rows)
    claims_table, measured = tables[0], tables[1]
    assert len(claims_table[0]) == 5
    assert [r[2] for r in claims_table[1]] == ["Δu_F = S|sin t| is tolerated", "plain"]
    assert measured[1] == [["max |u| [N]", "1.5"], ["a | b", "x | y"]]
    assert tables[2][1][0] == ["0.1 |x|", "holds"]
    assert tables[4][1][0][:2] == ["A|B", "s |1|"]
    # the unescaped row is what broke: markdown-it drops its excess cells, the content check sees it
    broken = _tables("| a | b |\n|---|---|\n| S|sin t| | x |\n")[0]
    assert len(broken[1][0]) == 2 and broken[1][0] != ["S|sin t|", "x"]
