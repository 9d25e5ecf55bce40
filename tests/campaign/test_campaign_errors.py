"""Honest reports (issue 25): a task error is an error — verdict ``error`` for its cell, the first
message of each kind in report.md, a non-zero exit status — and certificates.json is strict JSON."""

from __future__ import annotations

import json

import failing_family  # noqa: F401  registers the family 'tfail'
import pytest
from dask.distributed import Client

from gpsafe.campaign import Campaign, run_campaign
from gpsafe.cli import main


def strict_loads(text: str):
    """json.loads that refuses NaN/Infinity (as JavaScript's and most other parsers do)."""

    def refuse(name):
        raise ValueError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def failed(tmp_path_factory):
    out = tmp_path_factory.mktemp("failed")
    c = Campaign("errs", ["tfail-ok", "tfail-nodata"], ["ok", "boom"], seeds=3, rho=0.75)
    with Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None) as client:
        run = run_campaign(c, out, client=client)
    return out, c, run


def test_failed_tasks_give_cells_with_verdict_error(failed):
    out, _, run = failed
    assert run.ran == 12 and run.errors == 9
    certs = {(c["scenario"], c["method"]): c for c in strict_loads((out / "certificates.json").read_text())}
    assert certs[("tfail-ok", "ok")]["verdict"] == "certified"  # 3 safe runs, rho = 0.75
    for cell in (("tfail-ok", "boom"), ("tfail-nodata", "ok"), ("tfail-nodata", "boom")):
        assert certs[cell]["verdict"] == "error" and certs[cell]["errors"] == 3
    # no runs: rate and bounds are null (was a bare NaN that strict parsers reject)
    assert certs[("tfail-ok", "boom")]["rate"] is None and certs[("tfail-ok", "boom")]["min_h_mean"] is None


def test_the_report_gives_the_first_message_of_each_kind(failed):
    out, _, _ = failed
    text = (out / "report.md").read_text()
    assert "## Errors" in text and "**9 task(s) failed**" in text
    assert "* `ValueError` — 3 task(s), in tfail-ok / boom: ValueError: the plant diverged at t = 3 s" in text
    assert (
        "* `data: RuntimeError` — 6 task(s), in tfail-nodata / boom, tfail-nodata / ok: "
        "data: RuntimeError: no data: the logger was off"
    ) in text or (
        "* `data: RuntimeError` — 6 task(s), in tfail-nodata / ok, tfail-nodata / boom: "
        "data: RuntimeError: no data: the logger was off"
    ) in text
    assert "| tfail-ok | Boom | defaults | 0 | 0 | — | [—, —] | 0.75 (stated) | **error** |" in text


def test_the_cli_exits_non_zero_when_tasks_failed(failed, capsys):
    out, _, _ = failed
    argv = ["campaign", str(out), "--name", "errs", "--scenarios", "tfail-ok", "tfail-nodata"]
    argv += ["--methods", "ok", "boom", "--seeds", "3", "--rho", "0.75", "--report-only"]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "3 task(s) failed with ValueError; first: ValueError: the plant diverged at t = 3 s" in err
    assert "6 task(s) failed with data: RuntimeError" in err
    ok = ["campaign", str(out), "--name", "errs", "--scenarios", "tfail-ok", "--methods", "ok"]
    assert (
        main([*ok, "--seeds", "3", "--rho", "0.75", "--report-only"]) == 0
    )  # a campaign of the safe cell only
