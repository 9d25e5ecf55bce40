"""Shared helpers of FMU/Modelica export: errors, fault variables, units, the C compiler."""

from __future__ import annotations

import numbers
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gpsafe import _cc
from gpsafe.systems import ControlAffineSystem

FAULT_MODES = ("none", "parameters", "inputs")
CS_STEP_NAME = "cs_max_step"


class FMUError(ValueError):
    """A problem with an FMU file or its use (bad archive, description, variable name, ...)."""


class FMUBuildError(RuntimeError):
    """Building an FMU binary failed (no compiler, compile error)."""


def compiler() -> str:
    """The C compiler (see :func:`gpsafe._cc.compiler`); raises :class:`FMUBuildError` when absent."""
    try:
        return _cc.compiler()
    except _cc.CompilerNotFoundError as exc:
        raise FMUBuildError(str(exc)) from exc


def fmi2_headers_dir() -> Path:
    """Folder with the FMI 2.0 headers shipped by fmpy (``fmi2Functions.h`` ...)."""
    import fmpy

    path = Path(fmpy.__file__).parent / "c-code"
    if not (path / "fmi2Functions.h").is_file():
        raise FMUBuildError(f"FMI 2.0 headers not found in {path} (is fmpy installed completely?)")
    return path


def template_dir() -> Path:
    """Folder holding ``fmi2_wrapper.c``: ``$GPSAFE_FMU_TEMPLATES``, ``gpsafe/fmu/c`` or the repo's ``fmus/``."""
    here = Path(__file__).resolve().parent
    cands = [os.environ.get("GPSAFE_FMU_TEMPLATES"), here / "c", here.parents[2] / "fmus"]
    for cand in cands:
        if cand and (Path(cand) / "fmi2_wrapper.c").is_file():
            return Path(cand)
    raise FMUBuildError(
        "the FMI wrapper template fmi2_wrapper.c was not found; looked in "
        + ", ".join(str(c) for c in cands if c)
        + " (set GPSAFE_FMU_TEMPLATES to the folder holding it)"
    )


@dataclass(frozen=True)
class FaultVars:
    """Names of the exported fault gain/bias variables (one pair per input), empty when ``mode == 'none'``."""

    mode: str
    theta: tuple[str, ...]
    bias: tuple[str, ...]


def fault_vars(system: ControlAffineSystem, fault: str) -> FaultVars:
    """``u_applied_i = theta_<input> * u_i + bias_<input>``: the variable names for ``fault``."""
    if fault not in FAULT_MODES:
        raise ValueError(f"fault must be one of {FAULT_MODES}, got {fault!r}")
    if fault == "none":
        return FaultVars(fault, (), ())
    return FaultVars(
        fault,
        tuple(f"theta_{n}" for n in system.input_names),
        tuple(f"bias_{n}" for n in system.input_names),
    )


def check_names(system: ControlAffineSystem, fv: FaultVars, extra: tuple[str, ...] = ()) -> None:
    """All exported names distinct (states, derivatives, inputs, fault variables, parameters, extras)."""
    names = [
        *system.state_names,
        *(f"der({s})" for s in system.state_names),
        *system.input_names,
        *fv.theta,
        *fv.bias,
        *system.param_names,
        *extra,
    ]
    seen: set[str] = set()
    for n in names:
        if n in seen:
            raise ValueError(
                f"variable name {n!r} is used twice (states, inputs, fault variables, parameters)"
            )
        seen.add(n)


_UNIT_RE = re.compile(r"^(1|([A-Za-z]+(-?[0-9]+)?)([./][A-Za-z]+(-?[0-9]+)?)*)$")


def normalise_unit(text: str) -> str | None:
    """``'N s^2/m^2'`` -> ``'N.s2/m2'`` (Modelica unit syntax); ``None`` if it does not look like a unit."""
    s = text.strip().replace("^", "")
    s = re.sub(r"\s*\*\s*|\s+", ".", s)
    return s if _UNIT_RE.match(s) else None


def units_of(system: ControlAffineSystem, units: Mapping[str, str] | None) -> dict[str, str]:
    """Units by variable name: ``[unit]`` in parameter docs, overridden by ``units``; all normalised."""
    if units is not None and not isinstance(units, Mapping):
        raise TypeError(f"units must be a mapping of variable name to unit, got {type(units).__name__}")
    for name, unit in (units or {}).items():
        if not isinstance(name, str) or not isinstance(unit, str):
            raise TypeError(f"units must map str to str, got {name!r}: {unit!r}")
    out: dict[str, str] = {}
    for p in system.params:
        m = re.search(r"\[([^\]]+)\]", p.doc or "")
        if m:
            u = normalise_unit(m.group(1))
            if u:
                out[p.name] = u
    for name, unit in (units or {}).items():
        u = normalise_unit(unit)
        if u is None:
            raise ValueError(f"unit {unit!r} of {name!r} is not of the form 'kg.m/s2'")
        out[name] = u
    return out


# characters XML 1.0 cannot carry (C0 controls except tab/newline/return, surrogates, U+FFFE/U+FFFF)
_NOT_XML = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")


def check_text(value: Any, what: str) -> str:
    """``value`` as a string an FMU description or a Modelica string can carry; else a clear error."""
    if not isinstance(value, str):
        raise TypeError(f"{what} must be a str, got {type(value).__name__}")
    bad = _NOT_XML.search(value)
    if bad:
        raise ValueError(f"{what} contains {bad.group()!r} (at {bad.start()}), which XML cannot carry")
    return value


def check_x0(system: ControlAffineSystem, x0: Any) -> np.ndarray:
    """The initial state: ``n`` finite real numbers (zeros when ``None``); bools, strings refused."""
    if x0 is None:
        return np.zeros(system.n)
    if isinstance(x0, str | bytes):
        raise TypeError(f"x0 must be {system.n} real numbers, got the string {x0!r}")
    arr = np.asarray(x0)
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"x0 must be {system.n} real numbers, got {arr.dtype} values {x0!r}")
    arr = arr.astype(float).reshape(-1)
    if arr.size != system.n or not np.isfinite(arr).all():
        raise ValueError(f"x0 must be {system.n} finite numbers, got {arr}")
    return arr


def check_real(value: Any, what: str) -> float:
    """``value`` as a finite float (numpy numbers accepted; bool, str and non-finite refused)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise TypeError(f"{what} must be a real number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not np.isfinite(v):
        raise ValueError(f"{what} must be finite, got {v}")
    return v


def check_finite_start(system: ControlAffineSystem, x0: np.ndarray) -> None:
    """The right-hand side is finite where the exported model starts (``x0``, inputs 0, fault gain 1 and
    bias 0, default parameters): otherwise the model could not even initialise (the FMU would fail in
    ``fmi2ExitInitializationMode``).  An infinite Jacobian there (``sqrt`` at 0) is allowed."""
    value = np.asarray(system.xdot(x0, np.zeros(system.m)), dtype=float)
    if not np.isfinite(value).all():
        raise ValueError(
            f"model {system.name!r}: the right-hand side is not finite at the start (x0 = {list(x0)}, "
            f"inputs 0, default parameters {system.params.as_dict()}): der = {value.tolist()}"
        )
