"""FMUPlant: an FMI 2.0 or 3.0 FMU (Model Exchange or Co-Simulation) behind the ``Plant`` protocol.

Loading checks, in this order, before any native code is touched: every archive member is a plain
relative path (no absolute path, drive letter, ``..`` component, backslash escape or symlink: zip slip);
the archive has at most ``max_members`` members and unpacks to at most ``max_unpacked_bytes``
(decompression bombs); ``modelDescription.xml`` exists and is well-formed XML; ``fmiVersion`` is 2.0 or
3.0; fmpy's schema validation passes; the requested interface (ME/CS) is present and its
``modelIdentifier`` is a plain C identifier; a binary for this platform is in the archive or the sources
to build it are (every ``SourceFiles`` entry confined to ``sources/``).  Extraction writes only below the
extraction folder.  Before ``dlopen`` the binary is validated (:mod:`gpsafe.fmu._elf`: ELF header, every
segment/section inside the file, every FMI function fmpy binds exported).  Every failure raises
:class:`~gpsafe.fmu.FMUError` naming the FMU, and the temporary folder is removed.

Model Exchange is integrated here with a ``scipy.integrate`` solver (default ``DOP853``, ``rtol = 1e-10``,
``atol = 1e-12``) stepped one accepted step at a time, with the inputs held over each ``advance``
(zero-order hold).  After each step the event indicators are checked; a sign change (``z > 0`` vs
``z <= 0``, as FMI defines it) is located by bisection on the step's dense output and the FMU is set to
the first point *past* the crossing (as CVODE does), so the FMU sees the crossing.  State, time
(``nextEventTime``) and step events (``completedIntegratorStep``) and a change of a discrete input enter
Event Mode and iterate ``newDiscreteStates``/``updateDiscreteStates`` until no update is needed.  Every
loop is bounded.  Co-Simulation calls ``doStep(t, dt)`` once per ``advance``.  Communication points are
``t0 + k dt`` (no drift from accumulating ``t + dt``).
"""

from __future__ import annotations

import contextlib
import difflib
import math
import os
import shutil
import subprocess
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gpsafe.fmu._archive import (
    MAX_MEMBERS,
    MAX_UNPACKED_BYTES,
    check_identifier,
    check_limits,
    check_member,
    confined_source,
    open_zip,
    safe_extract,
)
from gpsafe.fmu._common import FMUBuildError, FMUError, compiler, fmi2_headers_dir
from gpsafe.fmu._elf import check_shared_library
from gpsafe.fmu._instance import Instance, required_symbols

__all__ = ["FMUPlant", "safe_extract"]

_REAL = ("Real", "Float64")
_MAX_EVENT_ITERATIONS = 1000


def _inspect(fmu: Path, mode: str, max_bytes: int, max_members: int) -> tuple[Any, str, str, str, bool]:
    """Check archive and description; returns (description, FMI major version, identifier, binary, present)."""
    import fmpy
    from fmpy import read_model_description

    with open_zip(fmu) as zf:
        infos = zf.infolist()
        for info in infos:
            check_member(str(fmu), info.orig_filename, info)
        check_limits(str(fmu), infos, max_bytes, max_members)
        names = {info.filename for info in infos}
        if "modelDescription.xml" not in names:
            raise FMUError(f"{fmu}: modelDescription.xml is missing")
        raw = zf.read("modelDescription.xml")
    try:
        root = ET.fromstring(raw)
    except ET.ParseError as exc:
        raise FMUError(f"{fmu}: corrupt modelDescription.xml ({exc})") from exc
    if root.tag != "fmiModelDescription":
        raise FMUError(f"{fmu}: modelDescription.xml has root <{root.tag}>, expected <fmiModelDescription>")
    version = root.get("fmiVersion") or ""
    if version == "2.0":
        major = "2"
    elif version.startswith("3."):
        major = "3"
    else:
        raise FMUError(
            f"{fmu}: unsupported FMI version {version!r} in modelDescription.xml (FMUPlant needs 2.0 or 3.0)"
        )
    try:
        md = read_model_description(str(fmu), validate=True)
    except Exception as exc:  # fmpy raises ValidationError or plain exceptions on bad content
        problems = getattr(exc, "problems", None)
        detail = "; ".join(problems) if problems else str(exc)
        raise FMUError(f"{fmu}: invalid modelDescription.xml: {detail}") from exc
    iface = md.modelExchange if mode == "ME" else md.coSimulation
    if iface is None:
        have = [k for k, v in (("ME", md.modelExchange), ("CS", md.coSimulation)) if v is not None]
        raise FMUError(
            f"{fmu}: the FMU has no {'Model Exchange' if mode == 'ME' else 'Co-Simulation'} interface "
            f"(it provides {have or 'none'})"
        )
    ident = check_identifier(str(fmu), iface.modelIdentifier)
    plat = fmpy.platform if major == "2" else fmpy.platform_tuple
    member = f"binaries/{plat}/{ident}{fmpy.sharedLibraryExtension}"
    present = member in names
    if not present:
        has_sources = bool(_source_files(md, ident)) and any(n.startswith("sources/") for n in names)
        if not has_sources:
            plats = sorted(
                {n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2}
            )
            raise FMUError(
                f"{fmu}: no binary for this platform ({member} is missing; binaries for {plats or 'no platform'}) "
                "and no sources to build it"
            )
    return md, major, ident, member, present


def _source_files(md: Any, identifier: str) -> list[str]:
    """The ``SourceFiles`` listed for ``identifier`` (fmpy keeps them as build configurations)."""
    for bc in md.buildConfigurations:
        if bc.modelIdentifier == identifier:
            return [f for sfs in bc.sourceFileSets for f in sfs.sourceFiles]
    return []


def _build(fmu: Path, unzip: Path, md: Any, identifier: str, member: str) -> None:
    """Compile ``sources/`` into the missing platform binary (our own layout or the listed SourceFiles).

    Every source is confined to ``sources/`` and the output path is built from the checked identifier,
    so nothing outside the extraction folder is compiled, written or later loaded.
    """
    from gpsafe.fmu.export import build_binary

    src = unzip / "sources"
    out = unzip / member
    if (src / "gpsafe_model.h").is_file() and not (src / "gpsafe_model.h").is_symlink():
        build_binary(src, out)
        return
    files = [str(confined_source(str(fmu), src, f)) for f in _source_files(md, identifier)]
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [
        compiler(),
        "-O2",
        "-fPIC",
        "-shared",
        f"-I{src}",
        f"-I{fmi2_headers_dir()}",
        *files,
        "-o",
        str(out),
        "-lm",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=src)
    if proc.returncode != 0:
        raise FMUBuildError(f"{fmu}: building the FMU from its sources failed:\n{proc.stderr[-4000:]}")


def _solver_class(name: str) -> type:
    import scipy.integrate as si

    cls = getattr(si, name, None) if isinstance(name, str) else None
    if not (isinstance(cls, type) and issubclass(cls, si.OdeSolver)) or cls is si.OdeSolver:
        raise ValueError(
            f"solver must name a scipy.integrate OdeSolver (RK45, DOP853, Radau, BDF, ...), got {name!r}"
        )
    return cls


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (v > 0 and math.isfinite(v)):
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return v


class FMUPlant:
    """An FMI 2.0/3.0 FMU as a plant: ``reset(x0, t0)`` and ``advance(u, dt)`` (zero-order hold of ``u``).

    Parameters
    ----------
    path:
        The ``.fmu`` file.
    inputs:
        Names of the FMU inputs that receive ``u`` (in order; Real/Float64, continuous or discrete).
    states:
        Names of the variables that form the plant state ``x``: ``reset(x0)`` sets them (ME: continuous
        states, set after initialisation; CS: variables with ``initial="exact"``/``"approx"``, set before).
    outputs:
        Alternatively, names of the observed variables forming ``x`` (read only; ``reset(x0)`` then needs
        ``x0=None`` or the outputs to have a settable start value).
    parameters:
        Start values (by name) set before every initialisation: parameters, or any variable with a start.
    mode:
        ``"ME"`` (integrated here) or ``"CS"`` (the FMU's own ``doStep``).
    solver, rtol, atol:
        ``scipy.integrate`` solver class name and tolerances for ME (defaults ``DOP853``, ``1e-10``, ``1e-12``).
    extract_dir:
        Where to unpack; default a fresh temporary folder removed by :meth:`close`.
    max_unpacked_bytes, max_members:
        Limits on the archive (decompression bombs): total uncompressed size and number of members.
    max_events, max_steps:
        Limits per ``advance`` (ME): number of events, number of solver steps.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        inputs: Sequence[str],
        states: Sequence[str] | None = None,
        outputs: Sequence[str] | None = None,
        parameters: Mapping[str, float] | None = None,
        mode: str = "ME",
        *,
        solver: str = "DOP853",
        rtol: float = 1e-10,
        atol: float = 1e-12,
        extract_dir: str | os.PathLike[str] | None = None,
        instance_name: str = "gpsafe",
        logging_on: bool = False,
        max_unpacked_bytes: int = MAX_UNPACKED_BYTES,
        max_members: int = MAX_MEMBERS,
        max_events: int = 10_000,
        max_steps: int = 1_000_000,
    ) -> None:
        self._inst: Instance | None = None
        self._dir: Path | None = None
        self._own_dir = extract_dir is None
        if mode not in ("ME", "CS"):
            raise ValueError(f"mode must be 'ME' or 'CS', got {mode!r}")
        if (states is None) == (outputs is None):
            raise ValueError("give exactly one of states=[...] or outputs=[...]")
        self.path = Path(path)
        self.mode = mode
        self._solver_cls = _solver_class(solver)
        self.solver = solver
        self.rtol, self.atol = _positive("rtol", rtol), _positive("atol", atol)
        self.max_events, self.max_steps = (
            int(_positive("max_events", max_events)),
            int(_positive("max_steps", max_steps)),
        )
        md, version, ident, member, present = _inspect(self.path, mode, max_unpacked_bytes, max_members)
        self.model_description = md
        self.fmi_version = version
        self._vars = {v.name: v for v in md.modelVariables}
        self._in = [self._var(n, "input", {"input"}) for n in inputs]
        observed = list(states if states is not None else outputs)  # type: ignore[arg-type]
        if not observed:
            raise ValueError("the plant needs at least one state/output variable")
        self._obs = [self._var(n, "state" if states is not None else "output") for n in observed]
        for v in self._in + self._obs:
            if v.type not in _REAL or getattr(v, "dimensions", None):
                raise FMUError(
                    f"{self.path}: variable {v.name!r} is of type {v.type}"
                    f"{' (array)' if getattr(v, 'dimensions', None) else ''}; inputs and states must be scalar Real/Float64"
                )
        self._params = dict(parameters or {})
        for name, value in self._params.items():
            v = self._var(name, "parameter")
            if v.causality not in ("parameter", "input") and v.initial not in ("exact", "approx"):
                raise FMUError(
                    f"{self.path}: variable {name!r} (causality={v.causality}) cannot be set as a parameter"
                )
            if v.type != "String" and not math.isfinite(float(value)):
                raise ValueError(f"parameter {name!r} must be finite, got {value}")
        self._settable = all(v.initial in ("exact", "approx") or v.causality == "input" for v in self._obs)
        self._state_index: list[int] | None = None
        if states is not None:
            cont = [d.variable.derivative for d in md.derivatives]
            if mode == "ME":
                names = [c.name for c in cont]
                missing = [v.name for v in self._obs if v.name not in names]
                if missing:
                    raise FMUError(
                        f"{self.path}: {missing} are not continuous states of the FMU (its states: {names})"
                    )
                self._state_index = [names.index(v.name) for v in self._obs]
            elif not self._settable:
                bad = [v.name for v in self._obs if v.initial not in ("exact", "approx")]
                raise FMUError(
                    f"{self.path}: states {bad} have no settable start value (initial is not exact/approx)"
                )
        self.state_names = tuple(observed)
        self.input_names = tuple(inputs)
        self.n_states = len(self._obs)
        self.n_inputs = len(self._in)
        self._disc = np.array([v.variability == "discrete" for v in self._in], dtype=bool)
        self._dir = Path(tempfile.mkdtemp(prefix="gpsafe_fmu_")) if extract_dir is None else Path(extract_dir)
        try:
            safe_extract(self.path, self._dir, max_unpacked_bytes=max_unpacked_bytes, max_members=max_members)
            if not present:
                _build(self.path, self._dir, md, ident, member)
            binary = self._dir / member
            check_shared_library(binary, required_symbols(version, mode), f"{self.path}: binary {member}")
            self._instantiate(version, ident, instance_name, logging_on)
        except BaseException:
            self.close()
            raise
        self.t = 0.0
        self.x = np.full(self.n_states, np.nan)
        self._initialized = False
        self._clock = (0.0, math.nan, 0)  # (t0 of the run of equal steps, its dt, steps taken)
        self._u_disc: np.ndarray | None = None

    # -- variables --------------------------------------------------------------------------------
    def _var(self, name: str, role: str, causalities: set[str] | None = None) -> Any:
        v = self._vars.get(name)
        if v is None:
            close = difflib.get_close_matches(name, list(self._vars), n=5, cutoff=0.5)
            hint = f"; close matches: {', '.join(close)}" if close else "; no close match"
            raise FMUError(f"{self.path}: unknown {role} variable {name!r}{hint}")
        if causalities and v.causality not in causalities:
            raise FMUError(
                f"{self.path}: variable {name!r} has causality={v.causality!r}, not {sorted(causalities)}"
            )
        return v

    def _set(self, v: Any, value: Any) -> None:
        if not self._fmi_inst.set_value(v.type, v.valueReference, value):
            raise FMUError(f"{self.path}: cannot set variable {v.name!r} of type {v.type}")

    @property
    def _fmi_inst(self) -> Instance:
        if self._inst is None:
            raise FMUError(f"{self.path}: the plant is closed")
        return self._inst

    @contextlib.contextmanager
    def _calls(self, doing: str, t: float | None = None) -> Iterator[None]:
        """Turn fmpy's ``FMICallException`` into :class:`FMUError` naming the FMU, the call, time and status."""
        from fmpy.fmi1 import FMICallException

        try:
            yield
        except FMICallException as exc:
            labels = ("ok", "warning", "discard", "error", "fatal", "pending")
            label = labels[exc.status] if 0 <= exc.status < len(labels) else "illegal"
            at = "" if t is None else f" at t = {t!r}"
            log = self._inst.log_tail() if self._inst is not None else ""
            raise FMUError(
                f"{self.path}: {exc.function} returned status {exc.status} ({label}) while {doing}{at}{log}"
            ) from exc

    # -- lifecycle ---------------------------------------------------------------------------------
    def _instantiate(self, version: str, ident: str, instance_name: str, logging_on: bool) -> None:
        md = self.model_description
        fn = f"fmi{version}Instantiate" + (
            "" if version == "2" else ("ModelExchange" if self.mode == "ME" else "CoSimulation")
        )
        try:
            inst = Instance(version, self.mode, md, self._dir, ident, instance_name, logging_on)  # type: ignore[arg-type]
        except Exception as exc:
            # fmpy raises plain exceptions: "Failed to load shared library ..." (dlopen) or
            # "Failed to instantiate ..." (the FMU returned NULL, typically a GUID/token mismatch)
            token = "instantiationToken" if version == "3" else "GUID"
            hint = (
                f"{fn} returned NULL (does the binary match the description's {token} {md.guid!r}?)"
                if "instantiate" in str(exc).lower()
                else "the shared library could not be loaded"
            )
            raise FMUError(f"{self.path}: {hint}: {exc}") from exc
        self._inst = inst
        self._nx = md.numberOfContinuousStates
        self._nz = md.numberOfEventIndicators
        self._xbuf = (inst.real_array * max(self._nx, 1))()
        self._dxbuf = (inst.real_array * max(self._nx, 1))()
        self._zbuf = (inst.real_array * max(self._nz, 1))()
        self._in_vr = [v.valueReference for v in self._in]
        self._obs_vr = [v.valueReference for v in self._obs]

    def close(self) -> None:
        """Terminate and free the FMU instance; remove the extraction folder if it was ours."""
        if self._inst is not None:
            inst, self._inst = self._inst, None
            with contextlib.suppress(Exception):
                if getattr(self, "_initialized", False):
                    inst.terminate()
            with contextlib.suppress(Exception):
                inst.free()
        if self._own_dir and self._dir is not None and self._dir.exists():
            shutil.rmtree(self._dir, ignore_errors=True)
        self._dir = None

    def __enter__(self) -> FMUPlant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()

    # -- Plant protocol ----------------------------------------------------------------------------
    def _read(self) -> np.ndarray:
        x = np.asarray(self._fmi_inst.get_real(self._obs_vr), dtype=float)
        if not np.isfinite(x).all():
            raise FMUError(
                f"{self.path}: the FMU returned non-finite values {x} for {self.state_names} at t = {self.t!r}"
            )
        return x

    def _cont_states(self) -> np.ndarray:
        if not self._nx:  # an FMU without continuous states may refuse the call (FMI 3.0 Stair, Feedthrough)
            return np.zeros(0)
        self._fmi_inst.get_states(self._xbuf, self._nx)
        return np.array(self._xbuf[: self._nx], dtype=float)

    def _set_cont_states(self, x: np.ndarray) -> None:
        if not self._nx:
            return
        self._xbuf[: self._nx] = [float(v) for v in x]
        self._fmi_inst.set_states(self._xbuf, self._nx)

    def reset(self, x0: Sequence[float] | np.ndarray | None = None, t0: float = 0.0) -> np.ndarray:
        """(Re)initialise at time ``t0`` with the parameters and ``x0`` (``None``: the FMU's start values)."""
        inst = self._fmi_inst
        xv = None
        t0 = float(t0)
        if not math.isfinite(t0):
            raise ValueError(f"t0 must be finite, got {t0}")
        if x0 is not None:
            xv = np.asarray(x0, dtype=float).reshape(-1)
            if xv.size != self.n_states or not np.isfinite(xv).all():
                raise ValueError(f"x0 must be {self.n_states} finite numbers, got {xv}")
            if self._state_index is None and not self._settable:
                raise FMUError(
                    f"{self.path}: x0 given but the outputs {self.state_names} have no settable start"
                )
        with self._calls("initialising", t0):
            if self._initialized:
                inst.reset()
                self._initialized = False
            for name, value in self._params.items():
                self._set(self._vars[name], value)
            if xv is not None and self._settable:
                inst.set_real(self._obs_vr, [float(v) for v in xv])
            inst.initialize(t0)
            inst.exit_initialization()
            self._initialized = True
            self.t = t0
            self._clock = (t0, math.nan, 0)
            self._u_disc = None
            if self.mode == "ME":
                self._next_time_event = self._event_iteration()
                inst.enter_continuous_time_mode()
                if xv is not None and self._state_index is not None:
                    x = self._cont_states()
                    x[self._state_index] = xv
                    inst.set_time(self.t)
                    self._set_cont_states(x)
            self.x = self._read()
        return self.x.copy()

    def _event_iteration(self) -> float:
        """FMI event iteration (in Event Mode); returns the next time event (``inf`` if none)."""
        for _ in range(_MAX_EVENT_ITERATIONS):
            need, terminate, defined, t_next = self._fmi_inst.update_discrete_states()
            if terminate:
                raise FMUError(
                    f"{self.path}: the FMU requested termination (terminateSimulation) at t = {self.t!r}"
                )
            if not need:
                if defined and not math.isfinite(t_next):
                    raise FMUError(
                        f"{self.path}: the FMU gave a non-finite next event time {t_next} at t = {self.t!r}"
                    )
                return t_next if defined else math.inf
        raise FMUError(
            f"{self.path}: event iteration did not converge at t = {self.t!r} "
            f"({_MAX_EVENT_ITERATIONS} newDiscreteStates calls still needing an update)"
        )

    def _handle_event(self, t: float, before: Callable[[], None] | None = None) -> None:
        """Event Mode at ``t``: ``before()`` (e.g. set discrete inputs), iterate, back to continuous time."""
        inst = self._fmi_inst
        self.t = t
        inst.enter_event_mode()
        if before is not None:
            before()
        self._next_time_event = self._event_iteration()
        inst.enter_continuous_time_mode()

    def _next_point(self, dt: float) -> float:
        """The next communication point ``t0 + k dt`` of the current run of equal steps."""
        t0, dt0, k = self._clock
        if dt != dt0:
            t0, k = self.t, 0
        k += 1
        self._clock = (t0, dt, k)
        return t0 + k * dt

    def advance(self, u: Sequence[float] | np.ndarray, dt: float) -> np.ndarray:
        """Hold ``u`` over ``[t, t + dt]`` and return ``x(t + dt)``."""
        if not self._initialized:
            raise FMUError(f"{self.path}: call reset() before advance()")
        uv = np.asarray(u, dtype=float).reshape(-1)
        if uv.size != self.n_inputs or not np.isfinite(uv).all():
            raise ValueError(f"u must be {self.n_inputs} finite numbers, got {uv}")
        dt = float(dt)
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be positive, got {dt}")
        inst = self._fmi_inst
        t_end = self._next_point(dt)
        if not t_end > self.t:
            raise ValueError(f"dt = {dt} is too small to advance t = {self.t!r}")
        try:
            if self.mode == "CS":
                with self._calls("setting the inputs", self.t):
                    inst.set_real(self._in_vr, [float(v) for v in uv])
                with self._calls(f"doStep(t, {t_end - self.t!r})", self.t):
                    if inst.do_step(self.t, t_end - self.t):
                        raise FMUError(
                            f"{self.path}: the FMU requested termination in doStep at t = {self.t!r}"
                        )
            else:
                self._set_inputs_me(uv)
                with self._calls("integrating", self.t):
                    self._integrate(t_end)
        except BaseException:
            self._clock = (self.t, math.nan, 0)  # the next advance restarts the step count from here
            raise
        self.t = t_end
        self.x = self._read()
        return self.x.copy()

    def _set_inputs_me(self, uv: np.ndarray) -> None:
        """Continuous inputs in Continuous-Time Mode; changed discrete inputs in Event Mode at ``t``."""
        inst = self._fmi_inst
        cont = ~self._disc
        with self._calls("setting the continuous inputs", self.t):
            if cont.any():
                inst.set_real(
                    [vr for vr, c in zip(self._in_vr, cont, strict=True) if c], [float(v) for v in uv[cont]]
                )
        if self._disc.any():
            ud = uv[self._disc]
            if self._u_disc is None or not np.array_equal(ud, self._u_disc):
                vrs = [vr for vr, d in zip(self._in_vr, self._disc, strict=True) if d]
                with self._calls("setting the discrete inputs in Event Mode", self.t):
                    inst.set_time(self.t)
                    self._handle_event(self.t, lambda: inst.set_real(vrs, [float(v) for v in ud]))
                self._u_disc = ud.copy()

    def _indicators(self, t: float, x: np.ndarray) -> np.ndarray:
        inst = self._fmi_inst
        inst.set_time(t)
        if self._nx:
            self._set_cont_states(x)
        if not self._nz:
            return np.zeros(0)
        inst.get_indicators(self._zbuf, self._nz)
        return np.array(self._zbuf[: self._nz], dtype=float)

    def _integrate(self, t_end: float) -> None:
        """Integrate from ``self.t`` to ``t_end`` through every event (see the module docstring)."""
        inst, nx = self._fmi_inst, self._nx

        def rhs(t: float, x: np.ndarray) -> np.ndarray:
            inst.set_time(t)
            self._set_cont_states(x)
            inst.get_derivatives(self._dxbuf, nx)
            return np.array(self._dxbuf[:nx])

        t = self.t
        events = steps = 0
        while t < t_end:
            t_stop = min(t_end, self._next_time_event)
            x = self._cont_states()
            above = self._side(t, x, t_stop, rhs)
            kind = ""
            if nx > 0 and t_stop > t:
                solver = self._solver_cls(rhs, t, x, t_stop, rtol=self.rtol, atol=self.atol)
                while solver.status == "running":
                    steps += 1
                    if steps > self.max_steps:
                        raise FMUError(
                            f"{self.path}: more than {self.max_steps} solver steps between {self.t!r} and {t_end!r}"
                        )
                    message = solver.step()
                    if solver.status == "failed":
                        raise FMUError(f"{self.path}: ME integration failed at t = {solver.t!r}: {message}")
                    t1, x1 = float(solver.t), np.array(solver.y)
                    if not np.isfinite(x1).all():
                        raise FMUError(f"{self.path}: the states became non-finite at t = {t1!r}: {x1}")
                    if self._nz and ((self._indicators(t1, x1) > 0) != above).any():
                        t1, x1 = self._locate(solver.dense_output(), float(solver.t_old), t1, above)
                        self._indicators(t1, x1)  # leaves the FMU at the post-crossing point
                        kind = "state"
                    elif not self._nz:
                        inst.set_time(t1)
                        self._set_cont_states(x1)
                    t = t1
                    step_event, terminate = inst.completed_integrator_step()
                    if terminate:
                        raise FMUError(f"{self.path}: the FMU requested termination at t = {t!r}")
                    if step_event and not kind:
                        kind = "step"
                    if kind:
                        break
            else:  # no continuous states: only time passes, indicators may still depend on it
                t1 = t_stop
                if self._nz and ((self._indicators(t1, x) > 0) != above).any():
                    t1, _ = self._locate(lambda _s, x=x: x, t, t1, above)
                    self._indicators(t1, x)
                    kind = "state"
                else:
                    inst.set_time(t1)
                t = t1
                _step_event, terminate = inst.completed_integrator_step()
                if terminate:
                    raise FMUError(f"{self.path}: the FMU requested termination at t = {t!r}")
            if t >= self._next_time_event:
                kind = kind or "time"
            if kind:
                events += 1
                if events > self.max_events:
                    raise FMUError(
                        f"{self.path}: more than {self.max_events} events between t = {self.t!r} and {t_end!r} "
                        f"(last: {kind} event at t = {t!r}; chattering or Zeno behaviour?)"
                    )
                self._handle_event(t)
        self.t = t_end

    def _side(self, t: float, x: np.ndarray, t_stop: float, rhs: Callable[..., np.ndarray]) -> np.ndarray:
        """``z > 0`` per indicator at the start of a segment.  An indicator that is exactly 0 there (e.g. a
        ball just reset to the floor) takes the side it moves to, so that a crossing back within the
        first step (a short hop) is still seen as a sign change."""
        z = self._indicators(t, x)
        above = z > 0
        zero = z == 0
        if zero.any() and self._nx and t_stop > t:
            delta = min(t_stop - t, 1e-8 * max(1.0, abs(t)))
            ahead = self._indicators(t + delta, x + delta * rhs(t, x))
            above = np.where(zero, ahead > 0, above)
            self._indicators(t, x)  # leave the FMU at the segment start
        return above

    def _locate(
        self, dense: Callable[[float], np.ndarray], lo: float, hi: float, above: np.ndarray
    ) -> tuple[float, np.ndarray]:
        """Bisect ``[lo, hi]`` (no crossing at ``lo``, one at ``hi``) down to adjacent floats; return the
        first point past the crossing and the state there."""
        for _ in range(2000):
            mid = 0.5 * (lo + hi)
            if not lo < mid < hi:
                break
            if ((self._indicators(mid, dense(mid)) > 0) != above).any():
                hi = mid
            else:
                lo = mid
        return hi, np.asarray(dense(hi), dtype=float)

    def __repr__(self) -> str:
        return (
            f"FMUPlant({str(self.path)!r}, mode={self.mode!r}, inputs={self.input_names}, "
            f"states={self.state_names}, t={self.t:g})"
        )
