"""FMUPlant: an FMI 2.0 FMU (Model Exchange or Co-Simulation) behind the ``Plant`` protocol, loaded safely.

Loading checks, in this order, before any native code is touched: every archive member is a plain
relative path (no absolute path, drive letter, ``..`` component, backslash escape or symlink: zip slip);
``modelDescription.xml`` exists and is well-formed XML; ``fmiVersion`` is ``"2.0"``; fmpy's schema
validation passes; the requested interface (ME/CS) is present; a binary for this platform is in the
archive or the sources to build it are.  Extraction writes only below the extraction folder (each target
is resolved and checked again).  Every failure raises :class:`~gpsafe.fmu.FMUError` naming the file or
variable; unknown variable names list the close matches.

Model Exchange is integrated by ``scipy.integrate.solve_ivp`` (default ``DOP853``, ``rtol = 1e-10``,
``atol = 1e-12``) with the inputs held constant over each ``advance`` (zero-order hold), time events
and state events (event indicators, located by ``solve_ivp``'s root finding) handled by FMI event
iteration.  Co-Simulation calls ``fmi2DoStep(t, dt)`` once per ``advance``.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import shutil
import stat
import subprocess
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from gpsafe.fmu._common import FMUBuildError, FMUError, compiler, fmi2_headers_dir

__all__ = ["FMUPlant", "safe_extract"]

_DRIVE = re.compile(r"^[A-Za-z]:")


def _check_member(fmu: str, name: str, info: zipfile.ZipInfo) -> None:
    where = f"{fmu}: refusing archive member {name!r}"
    if not name or "\0" in name:
        raise FMUError(f"{where}: empty name or NUL byte")
    if name.startswith(("/", "\\")) or _DRIVE.match(name):
        raise FMUError(f"{where}: absolute path (zip slip)")
    parts = re.split(r"[\\/]+", name)
    if ".." in parts:
        raise FMUError(f"{where}: '..' path component (zip slip)")
    if stat.S_ISLNK(info.external_attr >> 16):
        raise FMUError(f"{where}: symbolic link")


def _open_zip(path: Path) -> zipfile.ZipFile:
    if not path.is_file():
        raise FMUError(f"FMU file not found: {path}")
    try:
        return zipfile.ZipFile(path)
    except zipfile.BadZipFile as exc:
        raise FMUError(f"{path} is not an FMU (not a zip archive): {exc}") from exc


def safe_extract(path: str | os.PathLike[str], target: str | os.PathLike[str]) -> Path:
    """Extract the FMU ``path`` into ``target`` after the zip-slip checks; returns ``target``."""
    fmu = Path(path)
    root = Path(target).resolve()
    with _open_zip(fmu) as zf:
        infos = zf.infolist()
        for info in infos:
            _check_member(str(fmu), info.orig_filename, info)
        root.mkdir(parents=True, exist_ok=True)
        for info in infos:
            dest = (root / PurePosixPath(info.filename)).resolve()
            if dest != root and root not in dest.parents:
                raise FMUError(f"{fmu}: archive member {info.filename!r} would be written outside {root}")
            if info.is_dir():
                dest.mkdir(parents=True, exist_ok=True)
                continue
            dest.parent.mkdir(parents=True, exist_ok=True)
            with zf.open(info) as src, open(dest, "wb") as out:
                shutil.copyfileobj(src, out)
    return root


def _inspect(fmu: Path, mode: str) -> tuple[Any, str, bool]:
    """Check the archive and the description; returns (model description, binary member, binary present)."""
    import fmpy
    from fmpy import read_model_description

    with _open_zip(fmu) as zf:
        names = set()
        for info in zf.infolist():
            _check_member(str(fmu), info.orig_filename, info)
            names.add(info.filename)
        if "modelDescription.xml" not in names:
            raise FMUError(f"{fmu}: modelDescription.xml is missing")
        raw = zf.read("modelDescription.xml")
    try:
        root = ET.fromstring(raw)
    except ET.ParseError as exc:
        raise FMUError(f"{fmu}: corrupt modelDescription.xml ({exc})") from exc
    if root.tag != "fmiModelDescription":
        raise FMUError(f"{fmu}: modelDescription.xml has root <{root.tag}>, expected <fmiModelDescription>")
    version = root.get("fmiVersion")
    if version != "2.0":
        raise FMUError(
            f"{fmu}: unsupported FMI version {version!r} in modelDescription.xml (FMUPlant needs 2.0)"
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
    member = f"binaries/{fmpy.platform}/{iface.modelIdentifier}{fmpy.sharedLibraryExtension}"
    present = member in names
    if not present:
        has_sources = bool(_source_files(md, iface.modelIdentifier)) and any(
            n.startswith("sources/") for n in names
        )
        if not has_sources:
            plats = sorted(
                {n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2}
            )
            raise FMUError(
                f"{fmu}: no binary for this platform ({member} is missing; binaries for {plats or 'no platform'}) "
                "and no sources to build it"
            )
    return md, member, present


def _source_files(md: Any, identifier: str) -> list[str]:
    """The ``SourceFiles`` listed for ``identifier`` (fmpy keeps them as build configurations)."""
    for bc in md.buildConfigurations:
        if bc.modelIdentifier == identifier:
            return [f for sfs in bc.sourceFileSets for f in sfs.sourceFiles]
    return []


def _build(unzip: Path, md: Any, mode: str, member: str) -> None:
    """Compile ``sources/`` into the missing platform binary (our own layout or the listed SourceFiles)."""
    from gpsafe.fmu.export import build_binary

    src = unzip / "sources"
    out = unzip / member
    if (src / "gpsafe_model.h").is_file():
        build_binary(src, out)
        return
    iface = md.modelExchange if mode == "ME" else md.coSimulation
    files = [str(src / f) for f in _source_files(md, iface.modelIdentifier)]
    for f in files:
        if not Path(f).is_file():
            raise FMUError(f"cannot build the FMU: source file {f} listed in modelDescription.xml is missing")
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
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise FMUBuildError(f"building the FMU from its sources failed:\n{proc.stderr[-4000:]}")


class FMUPlant:
    """An FMI 2.0 FMU as a plant: ``reset(x0, t0)`` and ``advance(u, dt)`` (zero-order hold of ``u``).

    Parameters
    ----------
    path:
        The ``.fmu`` file.
    inputs:
        Names of the FMU inputs that receive ``u`` (in order).
    states:
        Names of the variables that form the plant state ``x``: ``reset(x0)`` sets them (ME: continuous
        states, set after initialisation; CS: variables with ``initial="exact"``/``"approx"``, set before).
    outputs:
        Alternatively, names of the observed variables forming ``x`` (read only; ``reset(x0)`` then needs
        ``x0=None`` or the outputs to have a settable start value).
    parameters:
        Start values (by name) set before every initialisation: parameters, or any variable with a start.
    mode:
        ``"ME"`` (integrated here with ``solve_ivp``) or ``"CS"`` (the FMU's own ``fmi2DoStep``).
    solver, rtol, atol:
        ``solve_ivp`` settings for ME (defaults ``DOP853``, ``1e-10``, ``1e-12``).
    extract_dir:
        Where to unpack; default a fresh temporary folder removed by :meth:`close`.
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
    ) -> None:
        if mode not in ("ME", "CS"):
            raise ValueError(f"mode must be 'ME' or 'CS', got {mode!r}")
        if (states is None) == (outputs is None):
            raise ValueError("give exactly one of states=[...] or outputs=[...]")
        self.path = Path(path)
        self.mode = mode
        self.solver, self.rtol, self.atol = solver, float(rtol), float(atol)
        self._fmu: Any = None
        self._own_dir = extract_dir is None
        self._dir: Path | None = None
        md, member, present = _inspect(self.path, mode)
        self.model_description = md
        self._vars = {v.name: v for v in md.modelVariables}
        self._in = [self._var(n, "input", {"input"}) for n in inputs]
        observed = list(states if states is not None else outputs)  # type: ignore[arg-type]
        if not observed:
            raise ValueError("the plant needs at least one state/output variable")
        self._obs = [self._var(n, "state" if states is not None else "output") for n in observed]
        for v in self._in + self._obs:
            if v.type != "Real":
                raise FMUError(
                    f"{self.path}: variable {v.name!r} is of type {v.type}; inputs and states must be Real"
                )
        self._params = dict(parameters or {})
        for name, value in self._params.items():
            v = self._var(name, "parameter")
            if v.causality not in ("parameter", "input") and v.initial not in ("exact", "approx"):
                raise FMUError(
                    f"{self.path}: variable {name!r} (causality={v.causality}) cannot be set as a parameter"
                )
            if v.type in ("Real", "Integer") and not math.isfinite(float(value)):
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
        self._dir = Path(tempfile.mkdtemp(prefix="gpsafe_fmu_")) if extract_dir is None else Path(extract_dir)
        try:
            safe_extract(self.path, self._dir)
            if not present:
                _build(self._dir, md, mode, member)
            self._instantiate(instance_name, logging_on)
        except BaseException:
            self.close()
            raise
        self.t = 0.0
        self.x = np.full(self.n_states, np.nan)
        self._initialized = False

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
        if v.type == "Real":
            self._fmu.setReal([v.valueReference], [float(value)])
        elif v.type in ("Integer", "Enumeration"):
            self._fmu.setInteger([v.valueReference], [int(value)])
        elif v.type == "Boolean":
            self._fmu.setBoolean([v.valueReference], [bool(value)])
        else:
            raise FMUError(f"{self.path}: cannot set variable {v.name!r} of type {v.type}")

    # -- lifecycle ---------------------------------------------------------------------------------
    def _instantiate(self, instance_name: str, logging_on: bool) -> None:
        from fmpy.fmi2 import FMU2Model, FMU2Slave, fmi2Real

        md = self.model_description
        iface = md.modelExchange if self.mode == "ME" else md.coSimulation
        cls = FMU2Model if self.mode == "ME" else FMU2Slave
        self._fmu = cls(
            guid=md.guid,
            unzipDirectory=str(self._dir),
            modelIdentifier=iface.modelIdentifier,
            instanceName=instance_name,
        )
        self._fmu.instantiate(loggingOn=logging_on)
        self._nx = md.numberOfContinuousStates
        self._nz = md.numberOfEventIndicators
        self._xbuf = (fmi2Real * max(self._nx, 1))()
        self._dxbuf = (fmi2Real * max(self._nx, 1))()
        self._zbuf = (fmi2Real * max(self._nz, 1))()
        self._in_vr = [v.valueReference for v in self._in]
        self._obs_vr = [v.valueReference for v in self._obs]

    def close(self) -> None:
        """Terminate and free the FMU instance; remove the extraction folder if it was ours."""
        if self._fmu is not None:
            try:
                if getattr(self, "_initialized", False):
                    self._fmu.terminate()
                self._fmu.freeInstance()
            except Exception:
                pass
            self._fmu = None
        if self._own_dir and self._dir is not None and self._dir.exists():
            shutil.rmtree(self._dir, ignore_errors=True)
        self._dir = None

    def __enter__(self) -> FMUPlant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # -- Plant protocol ----------------------------------------------------------------------------
    def _read(self) -> np.ndarray:
        return np.asarray(self._fmu.getReal(self._obs_vr), dtype=float)

    def _cont_states(self) -> np.ndarray:
        self._fmu.getContinuousStates(self._xbuf, self._nx)
        return np.array(self._xbuf[: self._nx], dtype=float)

    def _set_cont_states(self, x: np.ndarray) -> None:
        self._xbuf[: self._nx] = [float(v) for v in x]
        self._fmu.setContinuousStates(self._xbuf, self._nx)

    def reset(self, x0: Sequence[float] | np.ndarray | None = None, t0: float = 0.0) -> np.ndarray:
        """(Re)initialise at time ``t0`` with the parameters and ``x0`` (``None``: the FMU's start values)."""
        if self._fmu is None:
            raise FMUError(f"{self.path}: the plant is closed")
        xv = None
        if x0 is not None:
            xv = np.asarray(x0, dtype=float).reshape(-1)
            if xv.size != self.n_states or not np.isfinite(xv).all():
                raise ValueError(f"x0 must be {self.n_states} finite numbers, got {xv}")
            if self._state_index is None and not self._settable:
                raise FMUError(
                    f"{self.path}: x0 given but the outputs {self.state_names} have no settable start"
                )
        if self._initialized:
            self._fmu.reset()
            self._initialized = False
        fmu = self._fmu
        for name, value in self._params.items():
            self._set(self._vars[name], value)
        if xv is not None and self._settable:
            fmu.setReal(self._obs_vr, [float(v) for v in xv])
        fmu.setupExperiment(startTime=float(t0))
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        self._initialized = True
        self.t = float(t0)
        if self.mode == "ME":
            self._next_time_event = self._event_iteration()
            fmu.enterContinuousTimeMode()
            if xv is not None and self._state_index is not None:
                x = self._cont_states()
                x[self._state_index] = xv
                fmu.setTime(self.t)
                self._set_cont_states(x)
        self.x = self._read()
        return self.x.copy()

    def _event_iteration(self) -> float:
        """FMI event iteration (in Event Mode); returns the next time event (``inf`` if none)."""
        for _ in range(1000):
            need, terminate, _nom, _val, defined, t_next = self._fmu.newDiscreteStates()
            if terminate:
                raise FMUError(f"{self.path}: the FMU requested termination at t = {self.t}")
            if not need:
                return float(t_next) if defined else math.inf
        raise FMUError(f"{self.path}: event iteration did not converge at t = {self.t}")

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
        self._fmu.setReal(self._in_vr, [float(v) for v in uv])
        if self.mode == "CS":
            self._fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=dt)
            self.t += dt
        else:
            self._integrate(self.t + dt)
        self.x = self._read()
        return self.x.copy()

    def _integrate(self, t_end: float) -> None:
        from scipy.integrate import solve_ivp

        fmu, nx = self._fmu, self._nx

        def rhs(t: float, x: np.ndarray) -> np.ndarray:
            fmu.setTime(t)
            self._set_cont_states(x)
            fmu.getDerivatives(self._dxbuf, nx)
            return np.array(self._dxbuf[:nx])

        def indicator(i: int) -> Any:
            def z(t: float, x: np.ndarray) -> float:
                fmu.setTime(t)
                self._set_cont_states(x)
                fmu.getEventIndicators(self._zbuf, self._nz)
                return float(self._zbuf[i])

            z.terminal = True  # type: ignore[attr-defined]
            return z

        events = [indicator(i) for i in range(self._nz)] or None
        t = self.t
        for _ in range(10000):
            if t >= t_end:
                break
            t_stop = min(t_end, self._next_time_event)
            event = False
            if nx > 0:
                sol = solve_ivp(
                    rhs,
                    (t, t_stop),
                    self._cont_states(),
                    method=self.solver,
                    rtol=self.rtol,
                    atol=self.atol,
                    events=events,
                )
                if sol.status < 0:
                    raise FMUError(f"{self.path}: ME integration failed at t = {t}: {sol.message}")
                x_new, t_new = sol.y[:, -1], float(sol.t[-1])
                event = sol.status == 1
            else:
                x_new, t_new = np.zeros(0), t_stop
            fmu.setTime(t_new)
            if nx > 0:
                self._set_cont_states(x_new)
            step_event, terminate = fmu.completedIntegratorStep()
            if terminate:
                raise FMUError(f"{self.path}: the FMU requested termination at t = {t_new}")
            t = t_new
            if event or step_event or t >= self._next_time_event:
                fmu.enterEventMode()
                self.t = t
                self._next_time_event = self._event_iteration()
                fmu.enterContinuousTimeMode()
        else:
            raise FMUError(f"{self.path}: too many events between {self.t} and {t_end}")
        self.t = t_end

    def __repr__(self) -> str:
        return (
            f"FMUPlant({str(self.path)!r}, mode={self.mode!r}, inputs={self.input_names}, "
            f"states={self.state_names}, t={self.t:g})"
        )
