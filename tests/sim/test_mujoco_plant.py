"""MuJoCoPlant (issue 27 §3): a MuJoCo model as a plant, against closed forms, in simulate and PlantEnv.

The reference for the physics is the closed-form solution of a damped cart under a held force,
``m v' = F - c v`` (MuJoCo's RK4 integrator on a fine timestep must agree to its O(h^4) error);
the zero-order hold is checked by splitting a hold into two; the state map and the errors by
construction.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco", reason="MuJoCoPlant needs the mujoco package (the mujoco extra)")

from gpsafe.protocols import ControlOutput, Plant  # noqa: E402
from gpsafe.sim import MuJoCoPlant, PlantError, simulate  # noqa: E402

MASS, DAMPING = 2.0, 0.7


def cart_xml(timestep: float = 1e-3, integrator: str = "RK4", ctrlrange: str | None = "-3 3") -> str:
    limit = f'ctrllimited="true" ctrlrange="{ctrlrange}"' if ctrlrange else 'ctrllimited="false"'
    return f"""
<mujoco>
  <option timestep="{timestep}" integrator="{integrator}" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="cart">
      <joint name="p" type="slide" axis="1 0 0" damping="{DAMPING}"/>
      <geom type="box" size="0.1 0.1 0.1" mass="{MASS}" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator><motor name="push" joint="p" {limit}/></actuator>
</mujoco>
"""


def closed_form(x0, F, t):
    """p, v of m v' = F - c v after t with F held (exact)."""
    p0, v0 = x0
    a = DAMPING / MASS
    vinf = F / DAMPING
    e = np.exp(-a * t)
    v = vinf + (v0 - vinf) * e
    p = p0 + vinf * t + (v0 - vinf) * (1 - e) / a
    return np.array([p, v])


def test_mujoco_plant_matches_the_closed_form_under_zero_order_hold():
    plant = MuJoCoPlant(cart_xml(), control_period=0.05)
    assert isinstance(plant, Plant)
    assert plant.state_names == ("p", "p_vel") and plant.input_names == ("push",)
    np.testing.assert_array_equal(plant.u_bounds, [[-3.0, 3.0]])
    x = plant.reset([0.1, -0.5], t0=2.0)
    np.testing.assert_array_equal(x, [0.1, -0.5])
    rng = np.random.default_rng(0)
    want = x.copy()
    for _ in range(20):
        F = rng.uniform(-3, 3)
        got = plant.advance([F], 0.05)
        want = closed_form(want, F, 0.05)
        scale = np.abs(want).max() + 1.0
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-10 * scale)
    assert plant.t == pytest.approx(2.0 + 20 * 0.05, rel=1e-15)
    assert plant.n_physics_steps == 20 * 50


def test_mujoco_plant_hold_is_exact_and_steps_must_divide_dt():
    a, b = MuJoCoPlant(cart_xml(2e-3)), MuJoCoPlant(cart_xml(2e-3))
    a.reset([0.0, 0.0])
    b.reset([0.0, 0.0])
    one = a.advance([1.5], 0.04)
    b.advance([1.5], 0.02)
    np.testing.assert_array_equal(b.advance([1.5], 0.02), one)  # the same 20 physics steps
    with pytest.raises(
        ValueError, match=r"dt = 0\.003 s is not a whole number of MuJoCo physics steps.*0\.002"
    ):
        a.advance([0.0], 0.003)
    with pytest.raises(ValueError, match="not a whole number"):
        MuJoCoPlant(cart_xml(2e-3), control_period=0.025)
    with pytest.raises(ValueError, match="dt must be positive"):
        a.advance([0.0], 0.0)
    with pytest.raises(ValueError, match=r"u must have 1 entries \(push\)"):
        a.advance([0.0, 1.0], 0.02)


def test_mujoco_plant_user_state_map_and_input_names():
    xml = """
<mujoco>
  <option timestep="0.005"/>
  <worldbody>
    <body name="cart"><joint name="slider" type="slide" axis="1 0 0"/>
      <geom type="box" size="0.1 0.1 0.1" mass="1"/>
      <body name="pole"><joint name="hinge" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.02" mass="0.1"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="slider" ctrllimited="true" ctrlrange="-1 1"/></actuator>
</mujoco>"""
    full = MuJoCoPlant(xml)
    assert full.state_names == ("slider", "hinge", "slider_vel", "hinge_vel") and full.input_names == ("u1",)

    def state_of(d):
        return [d.qpos[0], d.qvel[0]]

    def set_state(d, x):
        d.qpos[0], d.qvel[0] = x

    cart = MuJoCoPlant(xml, state_of=state_of, set_state=set_state, state_names=["p", "v"], input_names=["F"])
    assert cart.n_states == 2 and cart.input_names == ("F",)
    np.testing.assert_array_equal(cart.reset([0.2, 0.0]), [0.2, 0.0])
    assert cart.data.qpos[1] == 0.0  # the hinge starts from MuJoCo's reset state
    x = cart.advance([1.0], 0.05)
    assert x.shape == (2,) and x[1] > 0  # pushed to the right
    with pytest.raises(ValueError, match="give both state_of= and set_state="):
        MuJoCoPlant(xml, state_of=state_of, state_names=["p", "v"])
    with pytest.raises(ValueError, match="state_names= is required"):
        MuJoCoPlant(xml, state_of=state_of, set_state=set_state)


def test_mujoco_plant_refuses_bad_models_and_unstable_steps(monkeypatch, tmp_path):
    with pytest.raises(ValueError, match="no actuator"):
        MuJoCoPlant(
            "<mujoco><worldbody><body><joint type='slide'/><geom size='0.1'/></body></worldbody></mujoco>"
        )
    with pytest.raises(FileNotFoundError, match="no MJCF/URDF file"):
        MuJoCoPlant(tmp_path / "missing.xml")
    path = tmp_path / "cart.xml"
    path.write_text(cart_xml())
    assert MuJoCoPlant(path).state_names == ("p", "p_vel")
    free = MuJoCoPlant(cart_xml(ctrlrange=None))
    free.reset([0.0, 0.0])
    with pytest.raises(PlantError, match="BADCTRL"):
        free.advance([1e300], 0.01)
    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(ImportError, match=r"gpsafe\[mujoco\]"):
        MuJoCoPlant(cart_xml())


class _Hold:
    """A controller that pushes with a constant force."""

    def __init__(self, F):
        self.F = F

    def reset(self):
        pass

    def step(self, t, x):
        return ControlOutput(np.array([self.F]), {})


def test_mujoco_plant_in_simulate_and_plantenv():
    plant = MuJoCoPlant(cart_xml())
    tr = simulate(plant, _Hold(1.0), 1.0, 0.05, x0=[0.0, 0.0], progress=False)
    np.testing.assert_allclose(tr.x[-1], closed_form([0.0, 0.0], 1.0, 1.0), rtol=0, atol=1e-9)
    assert tr.meta["config"]["plant"]["class"] == "MuJoCoPlant"

    gym = pytest.importorskip("gymnasium")
    from gpsafe.envs import PlantEnv

    env = PlantEnv(plant, (plant.u_bounds[:, 0], plant.u_bounds[:, 1]), x0=[0.0, 0.0], dt=0.05, max_steps=4)
    obs, _ = env.reset(seed=0)
    assert isinstance(env.action_space, gym.spaces.Box)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step([2.0])
        done = terminated or truncated
    np.testing.assert_allclose(obs, closed_form([0.0, 0.0], 2.0, 0.2), rtol=0, atol=1e-9)
    assert info["t"] == pytest.approx(0.2)
