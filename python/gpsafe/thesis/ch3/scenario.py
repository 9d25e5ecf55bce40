"""The Chapter 3 pendulum (3.30) as a library :class:`~gpsafe.scenario.Scenario`, with its methods.

The plant, the start ``z0 = (3, 2)``, the bias ``0.5 cos t`` on ``[1, 7.5)`` s then ``0.3 cos t`` on
``[7.5, 15)`` s, the horizon and the period come from :mod:`gpsafe.thesis.ch3.runs`
(:func:`~gpsafe.thesis.ch3.runs.bias_fault`, :class:`~gpsafe.thesis.ch3.runs.Settings`): nothing of
the tracking run is random; a seed varies the offline data (``collect``: the chapter's main dataset,
3 PD runs × 4 s from random starts, with the measurement noise). The chapter's task is tracking
``z_d = sin t``: the scenario's ``goal`` is the chapter's seed criterion (``max ‖ω‖`` on
``[settle, t_final]`` at most ``tolerance``). The chapter prints no safety function; the scenario's
say the state stays in the region its GP data cover (``|z1|, |z2| ≤ 5``, the model's ``x_region``).

The bias varies in time, so :func:`gpsafe.sim.run_scenario` runs it in the Python loop under
``engine="auto"``; ``engine="native"`` compiles it (once: it is the same in every draw) for the
C++ episode.

    gpsafe campaign out/pendulum --scenarios gpsafe.thesis.ch3.scenario:pendulum_scenario \\
        --methods gpsafe.thesis.ch3.scenario:gp_aftc gpsafe.thesis.ch3.scenario:et_ddaftc --seeds 20
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gpsafe.scenario import Scenario

__all__ = ["ALPHA", "et_ddaftc", "gp_aftc", "pendulum_scenario", "tracks"]

#: the computation delay ᾱ of the scenario's controllers [s] (the smallest printed: Fig. 3.6)
ALPHA = 0.01


def _settings(dt: float | None = None) -> Any:
    from gpsafe.thesis.ch3.runs import Settings

    return Settings(dt=0.01 if dt is None else float(dt))  # the chapter's quick mode: 0.01 s


def tracks(traj: Any, settle: float | None = None, tolerance: float | None = None) -> bool:
    """``max ‖z − (sin t, cos t)‖`` on ``[settle, t_final]`` at most ``tolerance`` (the chapter's
    defaults): the run tracks ``z_d = sin t``."""
    s = _settings()
    settle = s.settle if settle is None else settle
    tolerance = s.tolerance if tolerance is None else tolerance
    t = traj.t[:-1]
    z = traj.x[:-1]
    w = z - np.column_stack([np.sin(t), np.cos(t)])
    late = t >= settle - 1e-9
    if not late.any():
        raise ValueError(
            f"the run ends at {traj.t[-1]:g} s, before the settle time {settle:g} s of the tracking goal"
        )
    return bool(np.linalg.norm(w[late], axis=1).max() <= tolerance)


def pendulum_scenario(dt: float | None = None) -> Scenario:
    """The pendulum of Chapter 3 under its bias schedule (module doc); ``dt`` the control period
    (default the chapter's quick mode, 0.01 s)."""
    from gpsafe.systems.plants import pendulum
    from gpsafe.thesis.ch3.runs import bias_fault

    s = _settings(dt)
    pm = pendulum()
    z = pm.nominal.x
    return Scenario(
        "ch3-pendulum",
        pm.nominal,
        pm.true,
        {"angle_region": 25.0 - z[0] ** 2, "rate_region": 25.0 - z[1] ** 2},
        s.t_final,
        s.dt,
        pm.x0,
        fault=tuple(bias_fault()),
        goal=tracks,
        collect=collect,
        description=(
            "ch3-pendulum: the Chapter 3 pendulum from z0 = (3, 2) under the bias 0.5 cos t on [1, 7.5) s "
            "and 0.3 cos t on [7.5, 15) s, tracking sin t; a seed varies the offline data (3 PD runs "
            "x 4 s from random starts, measurement noise 0.1)"
        ),
    )


def collect(sc: Scenario, rng: np.random.Generator) -> Any:
    """The chapter's main offline GP (dataset 2: 3 PD runs × 4 s, thinned to 120 points), its
    random starts and noise seeded from ``rng``."""
    from gpsafe.sim.native import NativePlant
    from gpsafe.systems.plants import pendulum
    from gpsafe.thesis.ch3 import runs

    s = _settings(sc.dt)
    pm = pendulum()
    X, y, _ = runs.collect_data(pm, NativePlant(pm.true), s, 3, 4.0, seed=int(rng.integers(2**31 - 1)))
    return runs.fit_gp(X, y, s)


def _law(method: str, dt: float, **kw: Any) -> Any:
    from gpsafe.systems.plants import pendulum
    from gpsafe.thesis.ch3.runs import law

    return law(method, pendulum(), _settings(dt), **kw)


def gp_aftc(sc: Scenario, data: Any) -> Any:
    """GP-AFTC (3.8) on the seed's offline GP, delay ``ALPHA``."""
    return _law("gp-aftc", sc.dt, gp=data, alpha=ALPHA)


def et_ddaftc(sc: Scenario, data: Any = None) -> Any:
    """ET-DDAFTC (3.21) from an empty GP, delay ``ALPHA``; it learns online, so a fresh controller
    per run (its GP fills during the run)."""
    from gpsafe.control.methods.adaptive_tracking import lipschitz_pendulum
    from gpsafe.thesis.ch3.runs import _online_kw

    s = _settings(sc.dt)
    return _law(
        "et-ddaftc",
        sc.dt,
        L_f=lipschitz_pendulum(),
        Z_tilde=s.Z_tilde,
        Zd_tilde=s.Zd_tilde,
        **_online_kw(s, ALPHA),
    )
