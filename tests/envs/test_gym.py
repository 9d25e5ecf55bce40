"""The Gymnasium wrapper: Gymnasium's own checker, a random agent kept safe on the ACC, and errors."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env  # a test requirement (the test extra)
from gymnasium.wrappers import RescaleAction

from gpsafe import safety_filter
from gpsafe.envs import PlantEnv, SafetyFilterWrapper
from gpsafe.systems import acc_ch6

X0 = (22.0, 30.0)  # 22 m/s, 30 m behind a leader at 16 m/s: a random agent soon hits h = z - 10 < 0


@pytest.fixture(scope="module")
def acc():
    pm = acc_ch6()
    safe = safety_filter(pm.nominal, pm.safety["distance"], alphas=[0.5, 1.0], params=pm.objective_params)
    return pm, safe


def _env(pm, **kw):
    return PlantEnv.from_system(
        pm.nominal,
        X0,
        0.1,
        x0_spread=(1.0, 2.0),
        max_steps=150,
        reward=lambda x, u, xn: -((xn[0] - 24.0) ** 2) / 100.0,
        obs_bounds=(-1e3, 1e3),
        **kw,
    )


def _episode(env, seed):
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    zs, infos, done = [obs[1]], [], False
    while not done:
        obs, _, term, trunc, info = env.step(env.action_space.sample())
        zs.append(obs[1])
        infos.append(info)
        done = term or trunc
    return np.array(zs), infos


def _warnings(fn) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn()
    return [str(w.message) for w in caught]


def test_gymnasium_checker_passes(acc):
    pm, safe = acc
    raw = _warnings(lambda: check_env(_env(pm), skip_render_check=True))
    # the physical input box (±6.5 kN) is only not the recommended normalised range
    assert all("normalized space" in w for w in raw), raw
    wrapped = RescaleAction(SafetyFilterWrapper(_env(pm), safe), -1.0, 1.0)
    msgs = _warnings(lambda: check_env(wrapped, skip_render_check=True))
    assert all("unwrapped" in w for w in msgs), msgs  # a wrapper, as check_env notes


def test_random_agent_is_kept_safe_and_interventions_reported(acc):
    pm, safe = acc
    raw_z, _ = _episode(_env(pm), seed=3)
    assert raw_z.min() - 10.0 < -5.0  # without the filter the random agent crashes into the gap
    env = SafetyFilterWrapper(_env(pm), safe, penalty=1e-4)
    for seed in (3, 4):
        z, infos = _episode(env, seed)
        assert z.min() - 10.0 >= -1e-3  # h = z - D stays >= 0 (sampled at dt = 0.1)
        assert {i["filter_status"] for i in infos} <= {"optimal"}
        n = sum(i["intervened"] for i in infos)
        assert 0 < n < len(infos) and infos[-1]["interventions"] == n
        hit = next(i for i in infos if i["intervened"])
        assert hit["intervention"] == pytest.approx(np.linalg.norm(hit["u_agent"] - hit["u_safe"]))
        assert set(hit["h"]) == {"h"}


def test_bad_setup_is_refused(acc):
    pm, safe = acc
    with pytest.raises(ValueError, match="finite"):
        PlantEnv.from_system(pm.nominal, (math.nan, 1.0), 0.1)
    with pytest.raises(ValueError, match="dt"):
        PlantEnv.from_system(pm.nominal, X0, 0.0)
    narrow = PlantEnv(_env(pm).plant, (-1.0, 1.0), X0, 0.1)
    with pytest.raises(ValueError, match="not inside the action space"):
        SafetyFilterWrapper(narrow, safe)
    env = SafetyFilterWrapper(_env(pm), safe)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(1))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="u_ref"):
        env.step(np.array([math.nan]))
    with pytest.raises(TypeError, match="BarrierFilter or a SafeController"):
        SafetyFilterWrapper(_env(pm), lambda x, u: u)
    from gpsafe.control import make

    thesis = make("clf-hocbf-qp", pm, alphas=None)  # the thesis ACC: its own cost (4.22), no u_ref
    with pytest.raises(ValueError, match="cannot be called as safe"):
        SafetyFilterWrapper(_env(pm), thesis)


@pytest.mark.parametrize("penalty", [0.0, 1e-4])
def test_a_huge_action_is_clipped_and_the_reward_stays_finite(acc, penalty):
    """Action 1e300 (was: reward NaN, 0 x an overflowed intervention): the agent's action is clipped
    to the action space first, so the step equals the step with the box's bound (the reference)."""
    pm, safe = acc
    out = {}
    for name, action in (("huge", 1e300), ("bound", None)):
        env = SafetyFilterWrapper(_env(pm), safe, penalty=penalty)
        env.reset(seed=5)
        a = np.array([action if action is not None else env.action_space.high[0]])
        out[name] = env.step(a)
    (obs, r, *_, info), (obs_ref, r_ref, *_, info_ref) = out["huge"], out["bound"]
    assert math.isfinite(r) and r == r_ref and math.isfinite(info["intervention"])
    np.testing.assert_array_equal(obs, obs_ref)
    assert info["intervention"] == info_ref["intervention"] and info["u_agent"][0] == 1e300
    with pytest.raises(ValueError, match=r"action \(the filter's u_ref\) must be 1 finite values"):
        env.step(np.array([math.inf]))
