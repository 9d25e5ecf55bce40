"""``MuJoCoPlant``: a MuJoCo model as a :class:`~gpsafe.protocols.Plant` (``pip install "gpsafe[mujoco]"``).

The state is ``x = [qpos, qvel]`` (or what a user map reads from ``MjData``), the input is ``ctrl``,
held constant over each :meth:`~MuJoCoPlant.advance` (zero-order hold) while MuJoCo takes
``dt / timestep`` physics steps: the physics timestep (``<option timestep=...>``) must divide every
hold interval, else a clear ``ValueError`` says so (MuJoCo has no step of arbitrary length).

It runs wherever a Python plant runs: :func:`gpsafe.sim.simulate`, the Gymnasium
:class:`gpsafe.envs.PlantEnv`, a campaign family whose episode calls ``simulate``. It does **not**
run in the C++ episode (:mod:`gpsafe.sim.episode`, the built-in campaign families): that loop
integrates a CasADi right-hand side with CVODE and never calls back into Python.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gpsafe.protocols import PlantError

__all__ = ["MuJoCoPlant"]

_EXTRA = 'pip install "gpsafe[mujoco]"'
#: a hold interval is a whole number of physics steps when within this fraction of itself of one
_STEP_TOL = 1e-9


def _mujoco() -> Any:
    try:
        import mujoco
    except ImportError as exc:
        raise ImportError(f"MuJoCoPlant needs the mujoco package (the 'mujoco' extra): {_EXTRA}") from exc
    return mujoco


def _load(model: Any, mujoco: Any) -> Any:
    if isinstance(model, mujoco.MjModel):
        return model
    if isinstance(model, os.PathLike) or (isinstance(model, str) and not model.lstrip().startswith("<")):
        path = Path(model)
        if not path.is_file():
            raise FileNotFoundError(f"model: no MJCF/URDF file {str(path)!r} (or give the XML text itself)")
        return mujoco.MjModel.from_xml_path(str(path))
    if isinstance(model, str):
        try:
            return mujoco.MjModel.from_xml_string(model)
        except ValueError as exc:
            raise ValueError(f"model: MuJoCo cannot load this XML: {exc}") from exc
    raise TypeError(
        f"model must be a mujoco.MjModel, MJCF XML text or a path to an XML file, got {type(model).__name__}"
    )


def _joint_names(m: Any, mujoco: Any) -> tuple[list[str], list[str]]:
    """Names of the qpos and qvel entries: ``<joint>`` / ``<joint>_vel`` (``[i]`` for multi-dof joints)."""
    qpos = [f"qpos{i}" for i in range(m.nq)]
    qvel = [f"qvel{i}" for i in range(m.nv)]
    widths = {
        int(mujoco.mjtJoint.mjJNT_FREE): (7, 6),
        int(mujoco.mjtJoint.mjJNT_BALL): (4, 3),
        int(mujoco.mjtJoint.mjJNT_SLIDE): (1, 1),
        int(mujoco.mjtJoint.mjJNT_HINGE): (1, 1),
    }
    for j in range(m.njnt):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        if not name:
            continue
        npos, nvel = widths[int(m.jnt_type[j])]
        a, b = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
        for k in range(npos):
            qpos[a + k] = name if npos == 1 else f"{name}[{k}]"
        for k in range(nvel):
            qvel[b + k] = f"{name}_vel" if nvel == 1 else f"{name}_vel[{k}]"
    return qpos, qvel


def _finite_vector(value: Any, names: tuple[str, ...], what: str) -> np.ndarray:
    """``value`` as a float vector of ``len(names)`` finite entries, else a ValueError naming ``what``."""
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.size != len(names):
        raise ValueError(f"{what} must have {len(names)} entries ({', '.join(names)}), got {v.size}")
    if not np.isfinite(v).all():
        raise ValueError(f"{what} must be finite, got {v}")
    return v


class MuJoCoPlant:
    """A MuJoCo model under zero-order hold of ``ctrl``.

    Parameters
    ----------
    model:
        A ``mujoco.MjModel``, MJCF XML text, or the path of an MJCF/URDF file.
    state_of, set_state:
        Optional user map: ``state_of(data) -> x`` reads the state from ``MjData``,
        ``set_state(data, x)`` writes it (``reset`` then calls ``mj_forward``). Give both, and
        ``state_names``. Default: ``x = [qpos, qvel]``.
    state_names, input_names:
        Names of ``x`` and ``u``; defaults from the joint names (``<joint>``, ``<joint>_vel``) and
        the actuator names (else ``qpos0``..., ``u1``...).
    control_period:
        Optional: checked at construction to be a whole number of physics steps (every
        :meth:`advance` checks its own ``dt`` anyway).

    ``u_bounds`` is the actuators' ``ctrlrange`` (``±inf`` where not limited); MuJoCo clamps a
    limited ``ctrl`` to it. ``n_physics_steps`` counts the steps taken (a cost measure).
    """

    def __init__(
        self,
        model: Any,
        *,
        state_of: Callable[[Any], Any] | None = None,
        set_state: Callable[[Any, np.ndarray], None] | None = None,
        state_names: Sequence[str] | None = None,
        input_names: Sequence[str] | None = None,
        control_period: float | None = None,
    ) -> None:
        mj = _mujoco()
        self._mj = mj
        self.model = _load(model, mj)
        self.data = mj.MjData(self.model)
        m = self.model
        if m.nu == 0:
            raise ValueError("model has no actuator: the plant's input is ctrl (add an <actuator>)")
        if (state_of is None) != (set_state is None):
            raise ValueError("give both state_of= and set_state= (a state map reads and writes), or neither")
        self._state_of, self._set_state = state_of, set_state
        if state_of is None:
            qpos, qvel = _joint_names(m, mj)
            default_names: list[str] = qpos + qvel
        else:
            if state_names is None:
                raise ValueError("state_names= is required with a user state map (state_of=)")
            default_names = list(state_names)
        self.state_names = self._names(
            state_names if state_names is not None else default_names, "state_names"
        )
        self.n_states = len(self.state_names)
        if state_of is None and self.n_states != m.nq + m.nv:
            raise ValueError(f"state_names has {self.n_states} entries, expected nq + nv = {m.nq + m.nv}")
        actuators = [mj.mj_id2name(m, mj.mjtObj.mjOBJ_ACTUATOR, i) or f"u{i + 1}" for i in range(m.nu)]
        self.input_names = self._names(input_names if input_names is not None else actuators, "input_names")
        if len(self.input_names) != m.nu:
            raise ValueError(f"input_names has {len(self.input_names)} entries, the model has nu = {m.nu}")
        self.n_inputs = int(m.nu)
        lim = np.asarray(m.actuator_ctrllimited, dtype=bool).reshape(-1)
        rng = np.asarray(m.actuator_ctrlrange, dtype=float).reshape(-1, 2)
        self.u_bounds = np.where(lim[:, None], rng, np.array([-np.inf, np.inf]))
        self.timestep = float(m.opt.timestep)
        if control_period is not None:
            self._steps(control_period)
        self.t = 0.0
        self.x = self._read()
        self.n_physics_steps = 0
        # the warnings after which MuJoCo resets its data (the step did not happen); a live view
        names = ("mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC", "mjWARN_BADCTRL")
        self._bad_names = [w.removeprefix("mjWARN_") for w in names]
        self._bad = np.array([int(getattr(mj.mjtWarning, w)) for w in names])
        self._warnings = self.data.warning.number
        self._last: tuple[float, int] = (math.nan, 0)  # (dt, steps) of the last advance

    @staticmethod
    def _names(names: Sequence[str], what: str) -> tuple[str, ...]:
        out = tuple(names)
        if len(set(out)) != len(out) or not all(isinstance(s, str) and s for s in out):
            raise ValueError(f"{what} must be distinct non-empty strings, got {out}")
        return out

    def _steps(self, dt: Any) -> int:
        """How many physics steps make ``dt``; ``ValueError`` unless a whole number."""
        if (
            isinstance(dt, bool)
            or not isinstance(dt, int | float | np.floating)
            or not (math.isfinite(dt) and dt > 0)
        ):
            raise ValueError(f"dt must be positive and finite, got {dt!r}")
        k = round(dt / self.timestep)
        if k < 1 or abs(k * self.timestep - dt) > _STEP_TOL * dt:
            raise ValueError(
                f"dt = {dt!r} s is not a whole number of MuJoCo physics steps (timestep "
                f"{self.timestep!r} s, dt / timestep = {dt / self.timestep:.6g}): choose a control "
                "period (and fault onsets, delays) on the timestep grid, or change <option timestep=...>"
            )
        return int(k)

    def _read(self) -> np.ndarray:
        if self._state_of is not None:
            x = np.asarray(self._state_of(self.data), dtype=float).reshape(-1)
            if x.size != self.n_states:
                raise PlantError(f"state_of returned {x.size} values, expected {self.n_states}")
            return x.copy()
        return np.concatenate([self.data.qpos, self.data.qvel]).astype(float)

    def reset(self, x0: Any, t0: float = 0.0) -> np.ndarray:
        """Fresh ``MjData`` state ``x0`` at time ``t0`` (``mj_resetData``, the state written, ``mj_forward``)."""
        x = _finite_vector(x0, self.state_names, "x0")
        if not math.isfinite(t0):
            raise ValueError(f"t0 must be finite, got {t0!r}")
        mj, m, d = self._mj, self.model, self.data
        mj.mj_resetData(m, d)
        if self._set_state is not None:
            self._set_state(d, x.copy())
        else:
            d.qpos[:] = x[: m.nq]
            d.qvel[:] = x[m.nq :]
        d.time = float(t0)
        mj.mj_forward(m, d)
        self.t, self.x = float(t0), self._read()
        return self.x.copy()

    def advance(self, u: Any, dt: float) -> np.ndarray:
        """Hold ``ctrl = u`` over ``[t, t + dt]`` (``dt / timestep`` MuJoCo steps); returns ``x(t + dt)``."""
        uv = _finite_vector(u, self.input_names, "u")
        k = self._last[1] if isinstance(dt, float) and dt == self._last[0] else self._steps(dt)
        self._last = (dt, k)
        d = self.data
        before = self._warnings[self._bad]
        d.ctrl[:] = uv
        self._mj.mj_step(self.model, d, nstep=k)
        self.n_physics_steps += k
        after = self._warnings[self._bad]
        if (after != before).any():
            hit = [n for n, b, a in zip(self._bad_names, before, after, strict=True) if a != b]
            raise PlantError(
                f"MuJoCo found the simulation unstable on [{self.t:g}, {self.t + dt:g}] (warning "
                f"{', '.join(hit)}: a NaN, inf or huge value; MuJoCo reset its data): a smaller timestep "
                f"or input (u = {uv})"
            )
        x = self._read()
        if not np.isfinite(x).all():
            raise PlantError(f"state became non-finite on [{self.t:g}, {self.t + dt:g}]: {x}")
        self.t, self.x = self.t + float(dt), x
        return x.copy()

    def describe(self) -> dict[str, Any]:
        """JSON-friendly configuration (for trajectory metadata)."""
        return {
            "class": "MuJoCoPlant",
            "mujoco": getattr(self._mj, "__version__", "?"),
            "timestep": self.timestep,
            "integrator": int(self.model.opt.integrator),
            "states": list(self.state_names),
            "inputs": list(self.input_names),
            "state_map": self._state_of is not None,
        }

    def __repr__(self) -> str:
        return f"MuJoCoPlant({self.describe()})"
