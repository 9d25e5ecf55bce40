"""Certificate targets: the stated rho, else the rho a method's psi implies (Lemma 2.1.1 as a lower
bound on the seed's data), else the default — recomputed here from the GPs of the same seed."""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest

from gpsafe.campaign import Campaign, certificates, pipeline
from gpsafe.campaign.certify import DEFAULT_RHO, FALLBACK, IMPLIED, STATED, cell_target
from gpsafe.learning.bounds import information_gain, lemma_psi
from gpsafe.thesis.ch6 import family as chapter6

OPTIONS = {"t_final": 4.0, "dt": 0.05, "max_points": 100}  # the engine tests' programs (shared compiles)


def test_cell_target_rules():
    assert cell_target(0.1, [math.nan]) == (0.1, STATED)
    assert cell_target(None, [0.01, 0.02]) == (0.02, IMPLIED)  # the weakest seed's guarantee
    assert cell_target(None, [0.01, math.nan]) == (DEFAULT_RHO, FALLBACK)  # one seed without one
    assert cell_target(None, []) == (DEFAULT_RHO, FALLBACK)


def test_rows_carry_what_the_methods_psi_implies_on_the_seeds_data():
    c = Campaign("t", ["acc"], ["ch6-nominal", "gp-sk"], seeds=[2], options=OPTIONS)
    assert c.rho is None
    rows = {r["method"]: r for r in pipeline.run_group(c.groups()[0])}
    assert all(r["error"] is None for r in rows.values())
    assert math.isnan(rows["ch6-nominal"]["metrics"]["rho_implied"])  # no GP bound
    m = rows["gp-sk"]["metrics"]
    setup = chapter6.setup_for("acc", c.option_sets()[0])
    gps, n, _, _ = chapter6.collect(setup, c.option_sets()[0], 2)  # the same seed, refitted
    gain = information_gain(gps["sk"])
    assert gain > 1 and m["info_gain"] == pytest.approx(gain, rel=1e-12)
    assert m["psi_for_default"] == pytest.approx(lemma_psi(DEFAULT_RHO, 0.0, gain, n), rel=1e-12)
    assert m["psi_for_default"] > 100 > setup.psi_sk  # the printed psi implies no rho
    assert math.isnan(m["rho_implied"])
    # certificates: the default target for both cells (no rho implied), the stated one if given
    df = pd.DataFrame([{**r, "metrics": json.dumps(r["metrics"])} for r in rows.values()])
    assert {(x.rho, x.rho_source) for x in certificates(df, None)} == {(DEFAULT_RHO, FALLBACK)}
    assert {(x.rho, x.rho_source) for x in certificates(df, 0.2)} == {(0.2, STATED)}
    # a cell whose rows imply a rho is certified against the largest of them
    df2 = df.copy()
    df2["metrics"] = [json.dumps({"rho_implied": v}) for v in (0.001, 0.003)]
    df2["method"] = "gp-sk"
    (cert,) = certificates(df2, None)
    assert (cert.rho, cert.rho_source) == (0.003, IMPLIED)
