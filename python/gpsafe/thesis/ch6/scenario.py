"""The Chapter 6 ACC (6.32) as a library :class:`~gpsafe.scenario.Scenario`, with its nominal filter.

The plant, the safe distance, the uncertainty intervals, the fault's shape (``A cos t``, ``A``
up to the thesis's ``du_max = 800 N``) and the controller (``make("ch6-nominal", ...)`` as the
chapter builds it: α = (1, 1), the nominal CLF-QP reference) come from
:func:`gpsafe.thesis.ch6.runs.acc_setup`. What varies is a box, for worst-case search and
rare-event estimates (``gpsafe falsify gpsafe.thesis.ch6.scenario:acc_scenario
gpsafe.thesis.ch6.scenario:nominal``):

* ``v`` in 20 ± 0.5 m/s (the chapter's x0 jitter), ``z`` in [25, 45] m: a gap closer than the
  chapter's 100 m, so the encounter with the leader happens within a 15 s horizon (0.05 s period)
  and an episode stays cheap;
* the true mass and drag offsets ``dm, df0, df1, df2`` in the chapter's one-sided intervals;
* the fault onset in [0, 12] s and the bias amplitude ``A`` in [0, 800] N of ``A cos t``.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from gpsafe.faults import ActuatorFault
from gpsafe.scenario import Scenario

__all__ = ["acc_scenario", "nominal"]


@functools.cache
def _setup() -> Any:
    from gpsafe.thesis.ch6.runs import acc_setup

    return acc_setup("nominal")


def acc_scenario() -> Scenario:
    """The ACC of Chapter 6 with the box of what varies (module doc)."""
    setup = _setup()
    pm = setup.models
    dist = float(pm.objective_params.as_dict()["D"])
    space: dict[str, tuple[float, float]] = {
        "v": (19.5, 20.5),
        "z": (25.0, 45.0),
        **{k: (float(a), float(b)) for k, (a, b) in setup.intervals.items()},
        "onset": (0.0, 12.0),
        "amp": (0.0, float(setup.du_max)),
    }

    def realise(v: dict[str, float]) -> dict[str, Any]:
        amp = v["amp"]
        return {
            "x0": [v["v"], v["z"]],
            "params": {k: v[k] for k in setup.intervals},
            "fault": ActuatorFault(v["onset"], bias=lambda t: np.array([amp * np.cos(t)])),
        }

    def distance(x: np.ndarray) -> float:
        return float(x[1]) - dist

    return Scenario(
        "ch6-acc",
        pm.nominal,
        pm.true,
        {"distance": distance},
        15.0,
        0.05,
        [20.0, 35.0],
        space=space,
        realise=realise,
        description=(
            "ch6-acc: the Chapter 6 ACC; a point varies the speed (20 ± 0.5 m/s) and gap ([25, 45] m), "
            "the true mass and drag offsets in the chapter's intervals, the onset ([0, 12] s) and "
            "amplitude ([0, 800] N) of the bias A cos t"
        ),
    )


def nominal(sc: Scenario) -> Any:
    """``make("ch6-nominal", ...)`` as Chapter 6 builds it (α = (1, 1), nominal CLF-QP reference)."""
    from gpsafe.control import make
    from gpsafe.thesis.ch6.runs import _common

    setup = _setup()
    return make(
        "ch6-nominal", setup.models.nominal, setup.h, **{**_common(setup, None), "cone_diagnostics": False}
    )
