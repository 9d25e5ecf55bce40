"""FMI 3.0 FMUs through ``FMUPlant`` (ME and CS, Float64): the answers of their FMI 2.0 twins.

The twins are the same C model (``tests/fmu/c``) behind ``fmi2_glue.c`` and ``fmi3_glue.c``; the FMI 2.0
answers are themselves checked against closed forms and fmpy in ``test_fmu_events.py``.  The third-party
FMI 3.0 FMU is in ``test_fmu_third_party.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from gpsafe.fmu import FMUError, FMUPlant

CASES = {
    "bouncing_ball": {"inputs": [], "outputs": ["h", "v"], "u": lambda k: [], "params": {"e": 0.8}},
    "stair": {"inputs": [], "outputs": ["counter", "x"], "u": lambda k: [], "params": {}},
    "discrete_input": {"inputs": ["u"], "outputs": ["x"], "u": lambda k: [np.sin(k)], "params": {}},
}


def _trajectory(fmu, case, mode, n=25, dt=0.06):
    c = CASES[case]
    with FMUPlant(fmu, inputs=c["inputs"], outputs=c["outputs"], mode=mode, parameters=c["params"]) as p:
        x0 = p.reset()
        xs = [p.advance(c["u"](k), dt) for k in range(n)]
        return p.fmi_version, p.t, np.vstack([x0, *xs])


@pytest.mark.parametrize("mode", ["ME", "CS"])
@pytest.mark.parametrize("case", list(CASES))
def test_fmi3_gives_the_answers_of_its_fmi2_twin(test_fmu, case, mode):
    v2, t2, x2 = _trajectory(test_fmu(case, 2), case, mode)
    v3, t3, x3 = _trajectory(test_fmu(case, 3), case, mode)
    assert (v2, v3) == ("2", "3")
    assert t2 == t3 == 25 * 0.06
    scale = np.max(np.abs(x2), axis=0)
    np.testing.assert_allclose(x3, x2, rtol=1e-12, atol=1e-12 * float(np.max(scale)))
    assert np.ptp(x2, axis=0).min() > 0  # the trajectories are not trivial


def test_fmi3_states_by_name_and_reset(test_fmu):
    """ME states of an FMI 3.0 FMU are set by name after initialisation, like FMI 2.0."""
    out = {}
    for version in (2, 3):
        with FMUPlant(test_fmu("bouncing_ball", version), inputs=[], states=["h", "v"]) as p:
            np.testing.assert_array_equal(p.reset([2.0, 1.0], t0=0.5), [2.0, 1.0])
            out[version] = np.array([p.advance([], 0.1) for _ in range(12)])
            assert p.t == pytest.approx(1.7, rel=1e-15)
    np.testing.assert_allclose(out[3], out[2], rtol=1e-12, atol=1e-12)
    # a projectile from h = 2, v = 1 until its first bounce (t - 0.5 < 0.75 s)
    s = 0.1 * np.arange(1, 8)
    np.testing.assert_allclose(out[3][:7, 0], 2.0 + s - 0.5 * 9.81 * s**2, rtol=1e-9)


def test_fmi3_variable_errors(test_fmu):
    fmu = test_fmu("discrete_input", 3)
    with pytest.raises(FMUError, match=r"unknown input variable 'uu'; close matches: u"):
        FMUPlant(fmu, inputs=["uu"], outputs=["x"])
    with pytest.raises(FMUError, match=r"causality='independent'"):
        FMUPlant(fmu, inputs=["time"], outputs=["x"])


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("mode", ["ME", "CS"])
def test_an_fmu_without_continuous_states_runs(test_fmu, version, mode):
    """A Model-Exchange FMU with no continuous state (the reference FMUs Stair and Feedthrough) runs:
    the importer never asks it for states or derivatives (FMI 3.0 refused that with status 3 at t = 0).
    Closed form: the counter is 1 + floor(t) (time events at t = 1, 2, 3, ...)."""
    with FMUPlant(test_fmu("counter", version), inputs=[], outputs=["counter"], mode=mode) as p:
        assert p.reset().tolist() == [1.0]
        dt = 0.25
        xs = [float(p.advance([], dt)[0]) for _ in range(14)]
    expected = [1.0 + np.floor((k + 1) * dt + 1e-12) for k in range(14)]
    assert xs == expected
