"""Chapter 4's input bound u_max (issue 29): an open choice of R4.1/R4.2, swept on the engine.

The sweep's verdicts are recomputed here from the saved trajectories by hand (levels of β0, β1 at
the claims' tolerance), the bound reaches the filter (every input within ±u_max_g·m g, the box
logged) while the bias unit stays in newtons. Short horizon (10 s at 20 Hz): the mechanism."""

from __future__ import annotations

import numpy as np
import pytest

from gpsafe.sim import Trajectory

pytest.importorskip("dask.distributed")
pytest.importorskip("pyarrow")

from gpsafe.systems.plants import acc_ch4
from gpsafe.thesis.ch4 import family as fam
from gpsafe.thesis.ch4 import runs as ch4
from gpsafe.thesis.choices import OptionSweep, run_option

SHORT = {"t_final": 10.0, "dt": 0.05, "max_points": 60}
MG = 1650 * 9.81  # acc_ch4: m g [N]
TOL = 1e-6  # report.LEVEL_RTOL


def _levels(tr: Trajectory) -> str:
    outs = set()
    for i in (0, 1):
        b = tr.diag(f"beta_{i}")[:-1]
        b = b[np.isfinite(b)]
        outs.add(
            "negative" if b.min() < -TOL * np.abs(b).max() else "touches" if b.min() <= 0 else "positive"
        )
    return "negative" if "negative" in outs else "touches" if "touches" in outs else "positive"


def test_u_max_is_listed_and_in_the_quick_plan():
    (sw,) = [sw for sw in fam.plan(True) if sw.option == "u_max_g"]
    assert sw.values == (0.3, 0.4, 0.6) and sw.used == 0.3 and fam.SWEPT_FOR["u_max_g"] == ("R4.1", "R4.2")
    for cid in ("R4.1", "R4.2"):
        assert ch4.CHOICE_LABELS["u_max_g"] in ch4.OPEN_CHOICES[cid]
    assert ch4.READING_49 in ch4.OPEN_CHOICES["R4.1"]
    with pytest.raises(ValueError, match="u_max_g"):
        acc_ch4(u_max_g=0.0)
    with pytest.raises(ValueError, match="u_max_g"):
        fam.FAMILY.options["u_max_g"].normalise("u_max_g", -1.0)


def test_u_max_sweep_verdicts_come_from_the_saved_runs(tmp_path, monkeypatch):
    sw = OptionSweep("u_max_g", (0.3, 0.6), ch4.CHOICE_LABELS["u_max_g"], 0.3, ("acc",))
    monkeypatch.setattr(fam, "plan", lambda quick: [sw])
    s = fam.settings_of({**{k: o.default for k, o in fam.FAMILY.options.items()}, **SHORT})
    res = fam.open_choice_sweeps(tmp_path, True, s)
    assert set(res) == {"R4.1", "R4.2"}  # R4.3 does not read the bound: its runs were not made
    (r41,), (r42,) = res["R4.1"], res["R4.2"]
    assert r41.choice == r42.choice == sw.label and r41.values == ["0.3", "0.6"] and r41.used == "0.3"
    methods = {sc: ms for cid in ("R4.1", "R4.2") for sc, ms in fam._claim_methods()[cid].items()}
    S = 0.1 * 0.3 * MG  # the bias unit: 0.1 of 0.3 m g, whatever the bound
    for i, value in enumerate(sw.values):
        _, df = run_option(
            tmp_path, "acc", "u_max_g", value, methods, fam.options_of(s), scenarios_of=fam.scenarios_of
        )
        assert df["error"].isna().all() and len(df) == sum(len(m) for m in methods.values())  # resumed
        tr = {
            fam.run_name(r["scenario"], r["method"]): Trajectory.load(r["trajectory"])
            for _, r in df.iterrows()
        }
        for t in tr.values():
            assert t.meta["task"]["options"]["u_max_g"] == value
            u = t["u_cmd.force"][:-1]
            assert np.abs(u).max() <= value * MG * (1 + 1e-9)
        # R4.1 also asks the root form to be the most conservative (largest mean distance margin)
        margin = {f: tr[f"gp_{f}"].mean_margin("true.distance") for f in ch4.FORMS}
        root_most = margin["sqrt"] > max(margin["linear"], margin["quadratic"])
        for kind, row in (("gp", r41), ("ft", r42)):
            outs = {_levels(tr[f"{kind}_{f}"]) for f in ch4.FORMS}
            holds, touches = "negative" not in outs and (root_most or kind == "ft"), "touches" in outs
            assert row.verdicts[i] == (
                "touches" if holds and touches else "holds" if holds else "does not hold"
            )
        ft = tr["ft_linear"]
        k = ft.t[:-1] >= s.t_F
        applied = ft["u.force"][:-1] - ft["u_cmd.force"][:-1]
        assert np.allclose(applied[k], S * np.abs(np.sin(ft.t[:-1][k])), atol=1e-6 * S)
    # the bound reached the filter: the larger box lets the law brake/accelerate harder
    peak = []
    for value in sw.values:
        _, df = run_option(
            tmp_path, "acc", "u_max_g", value, methods, fam.options_of(s), scenarios_of=fam.scenarios_of
        )
        row = df[df["method"] == "gp-clf-hocbf-qp-linear"].iloc[0]
        peak.append(float(np.abs(Trajectory.load(row["trajectory"])["u_cmd.force"][:-1]).max()))
    assert peak[1] > 0.3 * MG * (1 + 1e-6) and peak[0] <= 0.3 * MG * (1 + 1e-9)
