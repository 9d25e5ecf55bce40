"""``examples/fmu_wrong_model.py`` in its quick settings on the third-party Mass_Damper FMU (the
session fixture of ``conftest.py``): the wrong model's filter breaks the bound, the GP filter keeps it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "fmu_wrong_model.py"


def test_fmu_wrong_model_example(mass_damper, tmp_path):
    spec = importlib.util.spec_from_file_location("gpsafe_example_fmu_wrong_model", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    res = module.main(quick=True, fmu=mass_damper, out=tmp_path)
    s_min, bound = res["s_min"], module.S_MIN
    assert s_min["open loop"] < bound - 0.05  # the push alone breaks the bound
    assert s_min["hocbf (wrong model)"] < bound - 0.05  # so does the filter on the wrong model
    assert s_min["gp-hocbf"] >= bound - 2e-4  # sampled-data HOCBF: tiny inter-sample excess only
    assert res["s_end"]["gp-hocbf"] < bound + 5e-3  # safe without giving up the push
    assert res["n_data"] > 100 and all(p.stat().st_size > 10_000 for p in res["figures"])
