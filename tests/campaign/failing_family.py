"""A tiny scenario family whose tasks can fail (no plant, no GP): for the engine's error paths."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from gpsafe.campaign.families import Family, GroupData, nan_metrics, register_family


class FailingFamily(Family):
    """``tfail-ok``: data fine; ``tfail-nodata``: the data collection raises. Method ``ok`` gives a
    safe row (min h = 1), ``boom`` raises in its episode."""

    name = "tfail"
    scenarios: ClassVar = {"tfail-ok": ("p", False), "tfail-nodata": ("q", False)}
    labels: ClassVar = {"ok": "OK", "boom": "Boom"}
    seed_text = "nothing (a test family)"

    def setup(self, plant: str, options: Any) -> Any:
        return plant

    def collect(self, setup: Any, options: Any, seed: int) -> GroupData:
        if setup == "q":
            raise RuntimeError("no data: the logger was off")
        return GroupData(gps={}, n_train=0, x0=np.zeros(1), onset=math.nan)

    def episode(
        self, setup: Any, method: str, faulted: bool, data: GroupData, options: Any
    ) -> tuple[Any, float]:
        if method == "boom":
            raise ValueError("the plant diverged\nat t = 3 s")
        return None, 0.0

    def metrics(self, traj: Any, setup: Any, options: Any) -> dict[str, Any]:
        return {**nan_metrics(), "min_h_true": 1.0, "violation": False, "metrics": {"min_h_true": 1.0}}


FAMILY = register_family(FailingFamily())
