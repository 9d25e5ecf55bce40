"""Safe RL set-up: a random agent on the adaptive cruise control, behind a safety filter.

The environment is the ACC of Chapter 6 given symbolically (integrated by CVODE); the agent acts in
``[−1, 1]`` (Gymnasium's ``RescaleAction``), the filter turns its action into the closest input that
keeps the distance ``h = z − 10 ≥ 0``, and ``info`` reports every intervention.  The same agent
without the filter crashes (its episodes end there, so the mean returns are not comparable: a
random agent is a test of the filter, not a policy).  The filter knows the nominal model only
(the true car is 550 kg heavier): where it cannot brake hard enough its status says ``relaxed``.

    python examples/gym_random_agent.py [--quick]
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
from gymnasium.wrappers import RescaleAction

from gpsafe import safety_filter
from gpsafe.envs import PlantEnv, SafetyFilterWrapper
from gpsafe.systems import acc_ch6


def make_env(safe: Any = None, max_steps: int = 200) -> Any:
    """The ACC environment (reward: track 24 m/s, −100 for a collision), with the filter when ``safe``
    is given."""
    pm = acc_ch6()
    env = PlantEnv.from_system(
        pm.true,
        (25.0, 25.0),
        0.1,
        x0_spread=(1.0, 2.0),
        max_steps=max_steps,
        reward=lambda x, u, xn: -((xn[0] - 24.0) ** 2) / 100.0 - (100.0 if xn[1] < 0.0 else 0.0),
        terminate=lambda xn: bool(xn[1] < 0.0),  # collision with the leader
        obs_bounds=(-1e3, 1e3),
    )
    if safe is not None:
        env = SafetyFilterWrapper(env, safe, penalty=1e-4)
    return RescaleAction(env, -1.0, 1.0)


def episode(env: Any, seed: int) -> dict[str, Any]:
    """One episode of the random agent: return, smallest gap, interventions, statuses."""
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    ret, gap, n, statuses, done = 0.0, obs[1], 0, set(), False
    while not done:
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        ret, gap = ret + r, min(gap, obs[1])
        n = info.get("interventions", 0)
        statuses.add(info.get("filter_status", "none"))
        done = term or trunc
    return {"return": ret, "min_gap": float(gap), "interventions": n, "statuses": statuses}


def main(quick: bool = False, episodes: int | None = None) -> dict[str, Any]:
    """Episodes of the random agent with and without the filter."""
    pm = acc_ch6()
    # the filter knows the nominal model only; gains chosen with room for the mass error
    safe = safety_filter(pm.nominal, pm.safety["distance"], alphas=[1.0, 1.0], params=pm.objective_params)
    k = episodes or (2 if quick else 10)
    steps = 100 if quick else 300
    runs = {
        "filtered": [episode(make_env(safe, steps), s) for s in range(k)],
        "unfiltered": [episode(make_env(None, steps), s) for s in range(k)],
    }
    return {
        name: {
            "min_gap": float(np.min([e["min_gap"] for e in eps])),
            "interventions": int(np.sum([e["interventions"] for e in eps])),
            "statuses": set().union(*(e["statuses"] for e in eps)),
            "mean_return": float(np.mean([e["return"] for e in eps])),
        }
        for name, eps in runs.items()
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    for name, stats in main(parser.parse_args().quick).items():
        print(name, stats)
