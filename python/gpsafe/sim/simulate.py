"""The closed loop: ``simulate(plant, controller, t_final, dt, ...) -> Trajectory``.

One control interval ``[t_k, t_{k+1}]``:

1. the sensor gives ``y_k = x_k (+ noise)``; results of delayed computations that are due are
   applied;
2. the controller is asked ``step(t_k, y_k)`` (always without a delay; with a delay as its policy
   says) — its input is held at once, or from ``t_k + α(t_k)`` with a delay;
3. the row ``k`` is logged (true and measured state, commanded and applied input, true fault
   values, diagnostics, monitors on the true state);
4. the plant advances under zero-order hold of the *applied* input ``Θ(t) u + Δu_F(t)``; the
   interval is split where a fault starts or ends and where a delayed input arrives, and the
   fault model is sampled at the start of each piece (``substeps`` refines time-varying faults);
5. the learner observes ``(t_k, y_k, ū_applied, y_{k+1}, Δt)``.

The grid is ``t_k = t0 + k dt``; the last interval is shortened to end exactly at ``t_final``.
Anything unusable (a NaN state, a wrong-size or NaN input, a failing plant) raises
:class:`~gpsafe.protocols.SimulationError` carrying the rows recorded so far; when ``path``
is given the partial trajectory is saved too, with ``meta['status']`` saying what happened.
"""

from __future__ import annotations

import datetime as _dt
import functools
import math
import platform
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gpsafe._interrupt import interrupt_cause
from gpsafe.faults.actuator import ActuatorFault, FaultModel, as_fault_model
from gpsafe.faults.delay import ComputationDelay
from gpsafe.faults.noise import MeasurementNoise
from gpsafe.protocols import ControlOutput, SimulationError
from gpsafe.sim.trajectory import Trajectory, check_writable, to_jsonable

__all__ = [
    "MAX_STEPS",
    "interrupt_cause",
    "interrupted_path",
    "package_versions",
    "run_many",
    "safety_monitors",
    "simulate",
]

AUTO_PROGRESS_STEPS = 10_000  # progress=None shows a bar from this many steps on
#: Largest number of control intervals of one run: the log is preallocated (a few numbers per state,
#: input and diagnostic per row), so a horizon beyond this is a units mistake or needs run splitting.
MAX_STEPS = 10_000_000


def interrupted_path(path: str | Path) -> Path:
    """Where :func:`~gpsafe.sim.simulate` keeps the rows of an interrupted run (Ctrl-C): ``<stem>.interrupted<suffix>``
    next to ``path``, never ``path`` itself (a file under the final name is always a finished run
    or a failure record with ``meta['status']``)."""
    path = Path(path)
    return path.with_name(f"{path.stem}.interrupted{path.suffix}")


def _raise_if_interrupt(exc: BaseException) -> None:
    if interrupt_cause(exc) is not None:
        raise KeyboardInterrupt(f"interrupted ({type(exc).__name__}: {exc})") from exc


def package_versions() -> dict[str, str]:
    """Versions of Python, the platform and the packages a run depends on (for metadata)."""
    return dict(_package_versions())


@functools.lru_cache(maxsize=1)
def _package_versions() -> dict[str, str]:
    # looked up once per process: the metadata scans cost milliseconds, and every episode records them
    from importlib import metadata

    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for pkg in ("gpsafe", "numpy", "scipy", "casadi", "pandas", "matplotlib", "tqdm"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            mod = sys.modules.get(pkg)
            if mod is not None and hasattr(mod, "__version__"):
                out[pkg] = str(mod.__version__)
    return out


class _Progress:
    """tqdm if installed, else a line on stderr every 10 %."""

    def __init__(self, total: int, enabled: bool, desc: str) -> None:
        self.total, self.enabled, self.done, self._bar = total, enabled, 0, None
        self._next = 0.1
        if not enabled:
            return
        try:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=total, desc=desc, unit="step", mininterval=0.5, leave=False)
        except ImportError:
            self._desc = desc

    def update(self, n: int) -> None:
        if not self.enabled:
            return
        self.done += n
        if self._bar is not None:
            self._bar.update(n)
        elif self.done >= self._next * self.total:
            print(f"{self._desc}: {self.done}/{self.total} steps", file=sys.stderr, flush=True)
            self._next += 0.1

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def run_meta(
    engine: str, state_names: Sequence[str], input_names: Sequence[str], **config: Any
) -> dict[str, Any]:
    """A run's metadata as :func:`simulate` writes it (``status`` running until the run ends): the
    engine, names, package versions and the run's settings ``config``."""
    return {
        "status": "running",
        "engine": engine,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "state_names": list(state_names),
        "input_names": list(input_names),
        "versions": package_versions(),
        "config": config,
    }


def _describe(obj: Any) -> Any:
    if obj is None:
        return None
    desc = getattr(obj, "describe", None)
    if callable(desc):
        try:
            return to_jsonable(desc())
        except Exception as exc:  # metadata must never break a run
            return f"{type(obj).__name__} (describe() failed: {exc})"
    return {"class": f"{type(obj).__module__}.{type(obj).__qualname__}", "repr": repr(obj)[:500]}


def safety_monitors(
    models: Any, params: Mapping[str, float] | None = None
) -> dict[str, Callable[[np.ndarray], float]]:
    """Monitors for :func:`simulate` from a :class:`~gpsafe.systems.PlantModels`: each safety function
    ``h`` (at the default nominal/objective parameter values, or ``params`` by name) on the true state."""
    import casadi as ca

    pset = models.nominal.params.merged(models.objective_params)
    pvec = pset.vector(params)
    out: dict[str, Callable[[np.ndarray], float]] = {}
    for name, h in models.safety.items():
        fn = ca.Function(f"h_{name}", [models.nominal.x, pset.symbols], [h])
        out[name] = lambda x, fn=fn: float(fn(x, pvec))
    return out


def _all_finite(v: np.ndarray) -> bool:
    # one reduction in the common case; the exact test only when the sum is not finite (overflow)
    return math.isfinite(v.sum()) or bool(np.isfinite(v).all())


def _as_float_vector(value: Any, what: str, t: float) -> np.ndarray:
    try:
        return np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise SimulationError(f"{what} at t = {t:g} is not numeric: {value!r}", t) from exc


class _Log:
    """Preallocated columns for N + 1 rows; diagnostics columns created on first sight."""

    def __init__(self, rows: int, plant: Any, has_noise: bool, has_delay: bool, has_faults: bool) -> None:
        self.rows = rows
        self.n, self.m = plant.n_states, plant.n_inputs
        self.sn, self.un = tuple(plant.state_names), tuple(plant.input_names)
        nan = math.nan
        self.t = np.full(rows, nan)
        self.x = np.full((rows, self.n), nan)
        self.y = np.full((rows, self.n), nan) if has_noise else None
        self.u_cmd = np.full((rows, self.m), nan)
        self.u = np.full((rows, self.m), nan)
        self.u_issued = np.full((rows, self.m), nan) if has_delay else None
        self.issued = np.full(rows, nan) if has_delay else None
        self.age = np.full(rows, nan) if has_delay else None
        self.theta = np.full((rows, self.m), nan) if has_faults else None
        self.bias = np.full((rows, self.m), nan) if has_faults else None
        self.wall = np.full(rows, nan)
        self.diag: dict[str, np.ndarray] = {}
        self.monitors: dict[str, np.ndarray] = {}
        self.filled = 0

    def put_vector_group(
        self, store: dict[str, np.ndarray], key: str, k: int, v: np.ndarray, what: str, t: float
    ) -> None:
        arr = store.get(key)
        if arr is None:
            arr = store[key] = np.full((self.rows, v.size), math.nan)
        elif arr.shape[1] != v.size:
            raise SimulationError(
                f"{what} {key!r} changed size from {arr.shape[1]} to {v.size} at t = {t:g}", t
            )
        arr[k] = v

    def columns(self, rows: int | None = None) -> dict[str, np.ndarray]:
        r = self.filled if rows is None else rows
        cols: dict[str, np.ndarray] = {"t": self.t[:r]}

        def add(prefix: str, mat: np.ndarray | None, names: Sequence[str]) -> None:
            if mat is not None:
                for i, nm in enumerate(names):
                    cols[f"{prefix}.{nm}"] = mat[:r, i]

        add("x", self.x, self.sn)
        add("y", self.y, self.sn)
        add("u_cmd", self.u_cmd, self.un)
        add("u", self.u, self.un)
        add("u_issued", self.u_issued, self.un)
        add("fault.theta", self.theta, self.un)
        add("fault.bias", self.bias, self.un)
        if self.issued is not None:
            cols["ctrl.issued"] = self.issued[:r]
            cols["ctrl.age"] = self.age[:r]
        cols["ctrl.wall_time"] = self.wall[:r]
        for prefix, store in (("diag", self.diag), ("true", self.monitors)):
            for key, arr in store.items():
                if arr.shape[1] == 1:
                    cols[f"{prefix}.{key}"] = arr[:r, 0]
                else:
                    for i in range(arr.shape[1]):
                        cols[f"{prefix}.{key}[{i}]"] = arr[:r, i]
        return cols


def _check_plant(plant: Any) -> None:
    missing = [
        a
        for a in ("n_states", "n_inputs", "state_names", "input_names", "reset", "advance")
        if not hasattr(plant, a)
    ]
    if missing:
        from gpsafe.scenario import Scenario

        if isinstance(plant, Scenario):  # the seed of a scenario is not simulate's noise seed
            raise TypeError(
                f"simulate takes a plant; a Scenario ({plant.name!r}) runs by "
                "gpsafe.sim.run_scenario(scenario, controller, seed), its entry of simulate"
            )
        raise TypeError(f"plant {type(plant).__name__} lacks {missing} (see gpsafe.sim.Plant)")


def simulate(
    plant: Any,
    controller: Any,
    t_final: float,
    dt: float,
    *,
    x0: Any = None,
    t0: float = 0.0,
    faults: FaultModel | ActuatorFault | Sequence[ActuatorFault] | None = None,
    noise: MeasurementNoise | None = None,
    delay: ComputationDelay | float | None = None,
    learner: Any = None,
    seed: int | None = None,
    monitors: Mapping[str, Callable[[np.ndarray], Any]] | None = None,
    substeps: int = 1,
    progress: bool | None = None,
    path: str | Path | None = None,
    config: Mapping[str, Any] | None = None,
) -> Trajectory:
    """Run ``controller`` on ``plant`` from ``t0`` to ``t_final`` with control period ``dt``.

    A :class:`~gpsafe.scenario.Scenario` (its plant, horizon, period and one seed's draw of x0,
    parameters, fault and noise) runs by :func:`gpsafe.sim.run_scenario` (this loop, or the C++
    episode with ``engine="native"``: the same Trajectory).

    Parameters
    ----------
    plant, controller:
        A :class:`~gpsafe.sim.Plant` and a :class:`~gpsafe.sim.Controller`.
    x0:
        Initial state; the plant is reset to ``(x0, t0)``. ``None`` starts from the plant's current
        ``(x, t)`` (``t0`` is then ignored).
    faults:
        Actuator faults (:class:`~gpsafe.faults.ActuatorFault` or several, or a ``FaultModel``).
    noise:
        :class:`~gpsafe.faults.MeasurementNoise` on the state seen by the controller and learner.
    delay:
        :class:`~gpsafe.faults.ComputationDelay` (a number means a constant ``α``, policy
        ``"sampled"``).
    learner:
        Anything with ``observe(t, x, u_applied, x_next, dt)`` (see :class:`~gpsafe.sim.Learner`).
    seed:
        Seeds every random stream of the run (the noise); ``None`` draws fresh entropy, which is
        recorded in ``meta['config']['seed']`` so the run can still be repeated.
    monitors:
        ``{name: f(x)}`` evaluated on the *true* state at every row (columns ``true.<name>``), e.g.
        :func:`safety_monitors`.
    substeps:
        Split each hold interval into this many pieces, resampling the fault model on each
        (for time-varying gains/biases); the controller still runs once per ``dt``.
    progress:
        Show a progress bar (tqdm if installed); ``None`` means from 10 000 steps on.
    path:
        Save the trajectory there (``.csv`` or ``.npz``) when the run ends, also if it fails (with
        ``meta['status']``). Checked for writability before the run starts. If the run is
        interrupted (Ctrl-C) the rows so far go to :func:`~gpsafe.sim.simulate.interrupted_path` instead, never under
        ``path``, and the ``KeyboardInterrupt`` propagates (it is never reported as a controller,
        plant or learner error, even when it surfaces as a ``SystemError`` from a C extension).
    config:
        Extra settings to store in ``meta['config']['user']`` (experiment parameters ...).
    """
    _check_plant(plant)
    if not (hasattr(controller, "step") and hasattr(controller, "reset")):
        raise TypeError(f"controller {type(controller).__name__} needs reset() and step(t, x)")
    if learner is not None and not callable(getattr(learner, "observe", None)):
        raise TypeError(f"learner {type(learner).__name__} needs observe(t, x, u_applied, x_next, dt)")
    for name, val in (("dt", dt), ("t_final", t_final), ("t0", t0)):
        if (
            isinstance(val, bool)
            or not isinstance(val, (int, float, np.floating, np.integer))
            or not math.isfinite(val)
        ):
            raise ValueError(f"{name} must be a finite number, got {val!r}")
    if dt <= 0:
        raise ValueError(f"dt must be positive, got {dt!r}")
    if not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    n, m = int(plant.n_states), int(plant.n_inputs)
    if x0 is not None:
        x = np.asarray(plant.reset(x0, float(t0)), dtype=float).reshape(-1)
        start = float(t0)
    else:
        x = np.asarray(plant.x, dtype=float).reshape(-1).copy()
        start = float(plant.t)
    if x.size != n or not np.isfinite(x).all():
        raise ValueError(f"initial state must be {n} finite numbers, got {x}")
    if t_final <= start:
        raise ValueError(f"t_final ({t_final!r}) must be after the start time ({start!r})")
    ratio = (t_final - start) / dt
    if not ratio <= MAX_STEPS:
        raise ValueError(
            f"(t_final - t0) / dt = {ratio:.3g} control intervals exceeds MAX_STEPS = {MAX_STEPS:,}; "
            "use a larger dt or split the run"
        )
    steps = max(1, math.ceil(ratio - 1e-9))
    times = start + dt * np.arange(steps + 1)
    times[-1] = float(t_final)
    if not (np.diff(times) > 0).all():
        raise ValueError(
            f"dt = {dt!r} is below the floating-point resolution of the times near t = {start:g}: "
            "the control instants would not increase"
        )
    eps = 1e-9 * dt
    if path is not None:
        path = check_writable(path)  # fail now, not after the whole run

    fault_model = as_fault_model(faults, m, plant.input_names)
    if isinstance(delay, (int, float)) and not isinstance(delay, bool):
        delay = ComputationDelay(float(delay))
    if delay is not None and not isinstance(delay, ComputationDelay):
        raise TypeError(f"delay must be a ComputationDelay or a number, got {type(delay).__name__}")
    if noise is not None and not isinstance(noise, MeasurementNoise):
        raise TypeError(f"noise must be a MeasurementNoise, got {type(noise).__name__}")
    seq = np.random.SeedSequence(seed)
    if noise is not None:
        # default_rng(SeedSequence(seed)) is default_rng(seed): row k of the noise is the k-th draw of n
        # standard normals from default_rng(seed), as in the native episode (gpsafe.sim.episode)
        noise.start(n, np.random.default_rng(seq))
    mons = dict(monitors or {})
    for name, fn in mons.items():
        if not callable(fn):
            raise TypeError(f"monitor {name!r} is not callable")

    meta = run_meta(
        "python",
        plant.state_names,
        plant.input_names,
        t0=start,
        t_final=float(t_final),
        dt=float(dt),
        x0=x.tolist(),
        seed=seq.entropy if seed is None else seed,
        substeps=int(substeps),
        plant=_describe(plant),
        controller=_describe(controller),
        learner=_describe(learner),
        faults=None if fault_model is None else fault_model.describe(),
        noise=None if noise is None else noise.describe(),
        delay=None if delay is None else delay.describe(),
        monitors=list(mons),
        user=to_jsonable(dict(config or {})),
    )
    if hasattr(plant, "u_bounds"):
        meta["u_bounds"] = to_jsonable(np.asarray(plant.u_bounds, dtype=float))

    log = _Log(steps + 1, plant, noise is not None, delay is not None, fault_model is not None)
    measure = noise.measure if noise is not None else (lambda v: v.copy())
    bar = _Progress(steps, steps >= AUTO_PROGRESS_STEPS if progress is None else bool(progress), "simulate")
    wall0 = time.perf_counter()

    held = delay.initial_input(m) if delay is not None else np.zeros(m)
    held_issue = -math.inf
    pending: list[tuple[float, float, np.ndarray]] = []  # (available at, issued at, u)
    busy_until = -math.inf

    def take_due(now: float) -> None:
        nonlocal held, held_issue
        if not pending:
            return
        pending.sort(key=lambda p: p[0])
        while pending and pending[0][0] <= now + eps:
            _, issued_at, u_new = pending.pop(0)
            if issued_at >= held_issue:  # never replace a fresher input by an older one
                held, held_issue = u_new, issued_at

    def log_state(k: int, tk: float, xk: np.ndarray, yk: np.ndarray) -> None:
        log.t[k] = tk
        log.x[k] = xk
        if log.y is not None:
            log.y[k] = yk
        for name, fn in mons.items():
            try:
                val = _as_float_vector(fn(xk), f"monitor {name!r}", tk)
            except SimulationError:
                raise
            except Exception as exc:
                _raise_if_interrupt(exc)
                raise SimulationError(f"monitor {name!r} failed at t = {tk:g}: {exc}", tk) from exc
            log.put_vector_group(log.monitors, name, k, val, "monitor", tk)

    def call_controller(k: int, tk: float, yk: np.ndarray) -> np.ndarray:
        w = time.perf_counter()
        try:
            out = controller.step(tk, yk.copy())
        except Exception as exc:
            _raise_if_interrupt(exc)
            raise SimulationError(
                f"controller.step raised at t = {tk:g}: {type(exc).__name__}: {exc}", tk
            ) from exc
        log.wall[k] = time.perf_counter() - w
        if isinstance(out, ControlOutput):
            u_raw, diags = out.u, out.diagnostics
        elif hasattr(out, "u") and hasattr(out, "diagnostics"):
            u_raw, diags = out.u, out.diagnostics
        else:
            raise SimulationError(
                f"controller.step must return a ControlOutput, got {type(out).__name__} at t = {tk:g}", tk
            )
        u_new = _as_float_vector(u_raw, "controller input", tk)
        if u_new.size != m:
            raise SimulationError(
                f"controller returned {u_new.size} input(s) at t = {tk:g}, the plant has {m}", tk
            )
        if not _all_finite(u_new):
            raise SimulationError(f"controller returned a non-finite input {u_new} at t = {tk:g}", tk)
        if not isinstance(diags, Mapping):
            raise SimulationError(f"diagnostics must be a dict, got {type(diags).__name__} at t = {tk:g}", tk)
        for key, val in diags.items():
            col = log.diag.get(key)
            if col is not None and col.shape[1] == 1 and isinstance(val, (float, int)):
                col[k, 0] = val  # fast path: a known scalar key
                continue
            if not isinstance(key, str) or not key or any(c in key for c in ',"\n\r'):
                raise SimulationError(
                    f"diagnostics key {key!r} must be a non-empty string without commas or quotes", tk
                )
            log.put_vector_group(
                log.diag, key, k, _as_float_vector(val, f"diagnostics {key!r}", tk), "diagnostics", tk
            )
        return u_new

    status = "complete"
    traj: Trajectory | None = None
    try:
        controller.reset()
        if learner is not None and callable(getattr(learner, "reset", None)):
            learner.reset()
        y = measure(x)
        for k in range(steps):
            a, b = float(times[k]), float(times[k + 1])
            log_state(k, a, x, y)
            take_due(a)
            issue = delay is None or delay.policy == "pipelined" or busy_until <= a + eps
            if issue:
                u_new = call_controller(k, a, y)
                if delay is None:
                    held, held_issue = u_new, a
                else:
                    avail = a + delay(a)
                    if delay.policy == "sampled":
                        busy_until = avail
                    pending.append((avail, a, u_new))
                    take_due(a)
                    log.u_issued[k] = u_new
            if delay is not None:
                log.issued[k] = 1.0 if issue else 0.0
                log.age[k] = a - held_issue if math.isfinite(held_issue) else math.nan
            log.u_cmd[k] = held
            if fault_model is not None:
                theta, bias = fault_model.gain_bias(a)
                log.theta[k], log.bias[k] = theta, bias
                log.u[k] = theta * held + bias
            else:
                log.u[k] = held
            log.filled = k + 1

            pieces: list[float] = []
            if fault_model is not None or pending or substeps > 1:
                cuts = set(fault_model.breakpoints(a, b)) if fault_model is not None else set()
                cuts.update(p[0] for p in pending)
                if substeps > 1:
                    cuts.update(a + (b - a) * j / substeps for j in range(1, substeps))
                pieces = [c for c in sorted(cuts) if a + eps < c < b - eps]
            s, u_sum = a, np.zeros(m)
            for e in [*pieces, b]:
                if e - s <= eps:
                    continue
                take_due(s)
                u_app = fault_model.apply(s, held) if fault_model is not None else held.copy()
                try:
                    x_new = plant.advance(u_app, e - s)
                except Exception as exc:
                    _raise_if_interrupt(exc)
                    raise SimulationError(
                        f"plant.advance failed on [{s:g}, {e:g}]: {type(exc).__name__}: {exc}", s
                    ) from exc
                x_new = _as_float_vector(x_new, "plant state", e)
                if x_new.size != n:
                    raise SimulationError(f"plant returned {x_new.size} states at t = {e:g}, expected {n}", e)
                if not _all_finite(x_new):
                    raise SimulationError(
                        f"plant state is not finite at t = {e:g}: {x_new} (input {u_app})", e
                    )
                x = x_new.copy()
                u_sum += u_app * (e - s)
                s = e
            y_next = measure(x)
            if learner is not None:
                try:
                    learner.observe(a, y.copy(), u_sum / (b - a), y_next.copy(), b - a)
                except Exception as exc:
                    _raise_if_interrupt(exc)
                    raise SimulationError(
                        f"learner.observe raised at t = {a:g}: {type(exc).__name__}: {exc}", a
                    ) from exc
            y = y_next
            if k % 64 == 63:
                bar.update(64)
        log_state(steps, float(times[-1]), x, y)
        log.filled = steps + 1
        bar.update(steps % 64)
    except BaseException as exc:
        interrupted = not isinstance(exc, Exception)  # Ctrl-C, SystemExit: the run was stopped
        status = "interrupted" if interrupted else f"failed: {type(exc).__name__}: {exc}"
        meta["status"] = status
        meta["wall_time"] = time.perf_counter() - wall0
        rows = log.filled
        partial = Trajectory(log.columns(rows), meta) if rows >= 1 else None
        kept = None
        if path is not None and partial is not None:
            kept = partial.save(interrupted_path(path) if interrupted else path)
        if isinstance(exc, SimulationError):
            exc.trajectory = partial
        if interrupted:
            exc.trajectory = partial  # type: ignore[attr-defined]
            exc.partial_path = kept  # type: ignore[attr-defined]
            if kept is not None and hasattr(exc, "add_note"):
                exc.add_note(f"simulate: the {rows} rows recorded before the interrupt are in {kept}")
        raise
    finally:
        bar.close()
    meta["status"] = status
    meta["wall_time"] = time.perf_counter() - wall0
    traj = Trajectory(log.columns(), meta)
    if path is not None:
        traj.save(path)
    return traj


def run_many(
    runs: Mapping[str, Callable[[], Trajectory]],
    directory: str | Path,
    fmt: str = "npz",
    overwrite: bool = False,
    progress: bool | None = None,
) -> dict[str, Path]:
    """Run several simulations, saving each to ``directory/<name>.<fmt>`` as soon as it finishes.

    A run whose file exists is skipped unless ``overwrite`` (so an interrupted batch resumes). A run
    that raises is recorded in ``directory/<name>.error.txt`` and the batch goes on; the returned
    mapping holds the files of the runs that succeeded (or existed)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    if fmt not in ("npz", "csv"):
        raise ValueError(f"fmt must be 'npz' or 'csv', got {fmt!r}")
    out: dict[str, Path] = {}
    bar = _Progress(len(runs), len(runs) > 1 if progress is None else bool(progress), "runs")
    try:
        for name, make in runs.items():
            if not name or any(c in name for c in "/\\\0"):
                raise ValueError(f"run name {name!r} must be a non-empty file name")
            target = directory / f"{name}.{fmt}"
            if target.exists() and not overwrite:
                out[name] = target
                bar.update(1)
                continue
            try:
                traj = make()
            except Exception as exc:
                (directory / f"{name}.error.txt").write_text(f"{type(exc).__name__}: {exc}\n")
                bar.update(1)
                continue
            if not isinstance(traj, Trajectory):
                raise TypeError(f"run {name!r} returned {type(traj).__name__}, expected a Trajectory")
            traj.meta.setdefault("run_name", name)
            out[name] = traj.save(target)
            bar.update(1)
    finally:
        bar.close()
    return out
