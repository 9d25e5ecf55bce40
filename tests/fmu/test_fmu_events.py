"""Model Exchange events through ``FMUPlant``: state events (bouncing ball), time events (stair), discrete
inputs, exact communication points, and FMI call failures wrapped in ``FMUError``.

References are independent of the code under test: the closed form of a bouncing ball with restitution,
fmpy's own ``simulate_fmu`` (CVODE with its root finding), and the closed forms of the stair and of an
integrated piecewise-constant input.  The FMUs are built from ``tests/fmu/c`` (see ``conftest.py``).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from gpsafe.fmu import FMUError, FMUPlant

G, H0 = 9.81, 1.0


def ball_closed_form(t: np.ndarray, e: float, h0: float = H0, g: float = G) -> np.ndarray:
    """``[h, v]`` of a ball dropped from rest at ``h0`` bouncing with restitution ``e`` (before Zeno)."""
    t1 = math.sqrt(2 * h0 / g)
    assert max(t) < t1 * (1 + 2 * e / (1 - e)), "past the accumulation point of the bounces"
    out = []
    for tk in t:
        if tk < t1:
            out.append([h0 - 0.5 * g * tk**2, -g * tk])
            continue
        tb, vb = t1, e * g * t1
        while tk >= tb + 2 * vb / g:
            tb, vb = tb + 2 * vb / g, e * vb
        s = tk - tb
        out.append([vb * s - 0.5 * g * s**2, vb - g * s])
    return np.array(out)


def run(plant: FMUPlant, n: int, dt: float, u=()) -> np.ndarray:
    plant.reset()
    return np.array([plant.advance(list(u), dt) for _ in range(n)])


@pytest.mark.parametrize("e", [0.7, 0.6])
def test_bouncing_ball_me_matches_closed_form(test_fmu, e):
    """The first bounce at t = 0.4515 used to loop in Event Mode (the root on the pre-crossing side)."""
    n, dt = 30, 0.05
    with FMUPlant(test_fmu("bouncing_ball"), inputs=[], outputs=["h", "v"], parameters={"e": e}) as p:
        got = run(p, n, dt)
        assert p.t == n * dt
    ref = ball_closed_form(dt * np.arange(1, n + 1), e)
    v_scale = G * math.sqrt(2 * H0 / G)  # impact speed
    assert np.max(np.abs(got[:, 0] - ref[:, 0])) < 1e-7 * H0
    assert np.max(np.abs(got[:, 1] - ref[:, 1])) < 1e-7 * v_scale
    assert (got[:, 0] > -1e-9 * H0).all()  # never below the floor


def test_bouncing_ball_me_matches_fmpy(test_fmu):
    from fmpy import simulate_fmu

    fmu, n, dt = test_fmu("bouncing_ball"), 30, 0.05
    res = simulate_fmu(
        str(fmu), fmi_type="ModelExchange", stop_time=n * dt, output_interval=dt, output=["h", "v"]
    )
    grid = dt * np.arange(1, n + 1)
    # fmpy records two rows at an event; take the last row at each communication point
    rows = [np.flatnonzero(np.isclose(res["time"], tk, rtol=0, atol=1e-12))[-1] for tk in grid]
    ref = np.column_stack([res["h"][rows], res["v"][rows]])
    with FMUPlant(fmu, inputs=[], outputs=["h", "v"], mode="ME") as p:
        got = run(p, n, dt)
    scale = np.array([H0, G * math.sqrt(2 * H0 / G)])
    # fmpy's CVODE runs at rtol 1e-4..1e-5: agreement to its accuracy, relative to the scale of h and v
    assert np.max(np.abs(got - ref) / scale) < 2e-3
    # and fmpy itself is close to the closed form (the reference is sane)
    assert np.max(np.abs(ref - ball_closed_form(grid, 0.7)) / scale) < 2e-3


def test_bouncing_ball_cs_matches_closed_form(test_fmu):
    """CS: the FMU's own fixed-step RK4 (1e-4) with events at step ends: accurate to ~1e-4 of the scale."""
    n, dt = 30, 0.05
    with FMUPlant(test_fmu("bouncing_ball"), inputs=[], outputs=["h", "v"], mode="CS") as p:
        got = run(p, n, dt)
    ref = ball_closed_form(dt * np.arange(1, n + 1), 0.7)
    scale = np.array([H0, G * math.sqrt(2 * H0 / G)])
    assert np.max(np.abs(got - ref) / scale) < 2e-3


_ZENO = textwrap.dedent(
    """
    import json, sys
    from gpsafe.fmu import FMUError, FMUPlant
    p = FMUPlant(sys.argv[1], inputs=[], outputs=["h", "v"], max_events=50)
    p.reset()
    try:
        for _ in range(80):
            p.advance([], 0.05)
        print(json.dumps({"error": None, "t": p.t}))
    except FMUError as exc:
        print(json.dumps({"error": "FMUError", "message": str(exc)}))
    """
)


def test_zeno_ball_stops_with_a_clear_error(test_fmu):
    """Past the accumulation point (t = 2.56 s) the bounces pile up: a bounded loop and a clear error."""
    proc = subprocess.run(
        [sys.executable, "-c", _ZENO, str(test_fmu("bouncing_ball"))],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["error"] == "FMUError", out
    assert "more than 50 events" in out["message"] and "Zeno" in out["message"]


@pytest.mark.parametrize("mode", ["ME", "CS"])
def test_stair_communication_points_do_not_drift(test_fmu, mode):
    """10 x advance(0.2) reaches t = 2.0 exactly, so the time event at 2 fires (counter 3, as in fmpy)."""
    from fmpy import simulate_fmu

    fmu = test_fmu("stair")
    fmi_type = "ModelExchange" if mode == "ME" else "CoSimulation"
    ref = simulate_fmu(str(fmu), fmi_type=fmi_type, stop_time=2.0, output_interval=0.2, output=["counter"])
    with FMUPlant(fmu, inputs=[], outputs=["counter", "x"], mode=mode) as p:
        got = run(p, 10, 0.2)
        assert p.t == 2.0
        assert got[-1, 0] == ref["counter"][-1] == 3.0  # closed form: 1 + floor(t)
        counters = got[:, 0]
        np.testing.assert_array_equal(counters, 1 + np.floor(0.2 * np.arange(1, 11) + 1e-12))
        np.testing.assert_allclose(got[-1, 1], 3.0, rtol=1e-9)  # x = integral of the counter = 1 + 2
        # mixed step sizes: each run of equal steps is t0 + k dt
        p.reset()
        for _ in range(5):
            p.advance([], 0.1)
        for _ in range(2):
            x = p.advance([], 0.25)
        assert p.t == 1.0 and x[0] == 2.0
        p.reset(t0=0.0)
        for _ in range(100):  # summing t += 0.01 would give 1.0000000000000007
            p.advance([], 0.01)
        assert p.t == 1.0


@pytest.mark.parametrize("version", [2, 3])
def test_discrete_input_is_set_in_event_mode(test_fmu, version):
    """A discrete Real input may not be set in Continuous-Time Mode (the FMU refuses): FMUPlant enters
    Event Mode at the communication point where it changes.  x' = u, so x = sum(u_k dt)."""
    us = np.array([1.0, 1.0, -2.0, 0.5, 0.5, 3.0, 0.0])
    dt = 0.1
    with FMUPlant(test_fmu("discrete_input", version), inputs=["u"], outputs=["x"], mode="ME") as p:
        p.reset()
        got = np.array([p.advance([u], dt)[0] for u in us])
    np.testing.assert_allclose(got, np.cumsum(us * dt), rtol=1e-10, atol=1e-12 * np.max(np.abs(us)))


@pytest.mark.parametrize("version", [2, 3])
def test_cs_discard_is_an_fmu_error_with_time_and_status(test_fmu, version):
    fmu = test_fmu("discrete_input", version)
    with FMUPlant(fmu, inputs=["u"], outputs=["x"], mode="CS", parameters={"t_fail": 0.35}) as p:
        p.reset()
        for _ in range(3):
            p.advance([1.0], 0.1)
        with pytest.raises(FMUError) as err:
            p.advance([1.0], 0.1)
    msg = str(err.value)
    assert fmu.name in msg and f"fmi{version}DoStep" in msg and "discard" in msg and "at t = 0.3" in msg, msg
    assert "doStep past t_fail" in msg  # the FMU's log is quoted
