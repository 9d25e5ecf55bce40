"""MuJoCoPlant's cost per control period against the bare MuJoCo loop a user would otherwise write.

Both hold ``ctrl`` for one control period (``k`` physics steps) and read ``x = [qpos, qvel]``:

* bare: ``d.ctrl[:] = u; mujoco.mj_step(m, d, nstep=k); np.concatenate([d.qpos, d.qvel])``;
* plant: ``MuJoCoPlant.advance(u, dt)`` (input and step checks, the instability warnings, a copy).

Printed per model (a cart: nq = 1; a 4-link chain: nq = 4) and per ``k``: µs per control period for
each and the ratio plant / bare (the overhead is per call, so it matters most at small ``k``).

    python bench/bench_mujoco_plant.py [--calls 2000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

CART = """
<mujoco><option timestep="0.002"/>
  <worldbody><body><joint name="p" type="slide" axis="1 0 0" damping="0.2"/>
    <geom type="box" size="0.1 0.1 0.1" mass="1"/></body></worldbody>
  <actuator><motor joint="p" ctrllimited="true" ctrlrange="-2 2"/></actuator>
</mujoco>"""


def chain(links: int = 4) -> str:
    body = ""
    for i in range(links):
        body = f'<body pos="0 0 -0.3"><joint name="j{i}" type="hinge" axis="0 1 0" damping="0.05"/>' + (
            f'<geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.03" mass="0.2"/>{body}</body>'
        )
    motors = "".join(f'<motor joint="j{i}" ctrllimited="true" ctrlrange="-1 1"/>' for i in range(links))
    return f'<mujoco><option timestep="0.002"/><worldbody>{body}</worldbody><actuator>{motors}</actuator></mujoco>'


def per_call(fn, calls: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t0) / calls * 1e6


def main(calls: int) -> None:
    import mujoco

    from gpsafe.sim import MuJoCoPlant

    print(f"mujoco {mujoco.__version__}, {calls} control periods per measurement")
    print(f"{'model':10s} {'k':>4s} {'bare [µs]':>10s} {'plant [µs]':>11s} {'ratio':>6s}")
    for label, xml in (("cart", CART), ("chain-4", chain(4))):
        for k in (1, 10, 50):
            plant = MuJoCoPlant(xml)
            dt = k * plant.timestep
            plant.reset(np.zeros(plant.n_states))
            u = np.full(plant.n_inputs, 0.1)
            m = mujoco.MjModel.from_xml_string(xml)
            d = mujoco.MjData(m)

            def bare(m=m, d=d, u=u, k=k) -> np.ndarray:
                d.ctrl[:] = u
                mujoco.mj_step(m, d, nstep=k)
                return np.concatenate([d.qpos, d.qvel])

            t_bare = per_call(bare, calls)
            t_plant = per_call(lambda plant=plant, u=u, dt=dt: plant.advance(u, dt), calls)
            print(f"{label:10s} {k:4d} {t_bare:10.2f} {t_plant:11.2f} {t_plant / t_bare:6.2f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000)
    main(parser.parse_args().calls)
