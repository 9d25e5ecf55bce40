"""Gymnasium integration: a plant as an environment, and a safety filter between agent and environment.

* :class:`PlantEnv` — a ``gymnasium.Env`` whose dynamics are any gpsafe plant: the user's
  :class:`~gpsafe.systems.ControlAffineSystem` integrated natively (:meth:`PlantEnv.from_system`),
  an FMU (:class:`~gpsafe.fmu.FMUPlant`) or a MuJoCo model (:class:`~gpsafe.sim.MuJoCoPlant`), with
  the user's reward and termination;
* :class:`SafetyFilterWrapper` — the agent's action is the filter's ``u_ref``; the environment
  receives the safe input; ``info`` reports the filter status and the intervention.

Needs the optional dependency ``gymnasium`` (``pip install gpsafe[rl]``).
"""

from gpsafe.envs.gym import PlantEnv, SafetyFilterWrapper

__all__ = ["PlantEnv", "SafetyFilterWrapper"]
