"""The thesis's Chapter 5 values are presets of the thesis, equal to the settings its runs use; the
library's methods require them from any other plant (issue 23)."""

from __future__ import annotations

import numpy as np

from gpsafe.control import available
from gpsafe.thesis.ch5 import presets
from gpsafe.thesis.ch5 import runs as ch5


def test_presets_are_the_settings_of_the_runs():
    for setup, preset in ((ch5.acc_setup(), presets.ACC), (ch5.robot_setup(), presets.ROBOT)):
        assert tuple(setup.theta_bounds) == preset["theta_bounds"]
        assert (setup.eta, setup.kappa, setup.psi) == (preset["eta"], preset["kappa"], preset["psi"])


def test_every_chapter5_method_gets_what_it_requires_from_its_preset():
    methods = [m for m, i in available().items() if i.chapter == "ch5"]
    assert {"ch5-ft-cbf", "ch5-ft-hocbf", "haft-gp-cbf", "laft-gp-hocbf"} <= set(methods)
    for m in methods:
        missing = set(available()[m].required) - set(presets.preset(m))
        assert not missing, (m, missing)
    assert np.allclose(presets.preset("laft-gp-hocbf")["theta0"], (0.5, 0.4))
    assert presets.preset("haft-gp-cbf")["theta0"] == 0.9
