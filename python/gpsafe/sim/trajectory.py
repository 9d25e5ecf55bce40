"""``Trajectory``: the record of one closed-loop run, as named columns of equal length, with metrics.

Column names (``<state>``/``<input>`` are the plant's names, ``<key>`` a diagnostics key):

=========================  =================================================================
``t``                      time of the row (the control instants, then the final time)
``x.<state>``              true state
``y.<state>``              measured state seen by the controller (only with noise)
``u_cmd.<input>``          commanded input held by the actuator from ``t`` (after any delay)
``u.<input>``              applied input ``Θ u_cmd + Δu_F`` at ``t`` (what the plant receives)
``u_issued.<input>``       controller output computed at ``t`` (only with a delay; NaN if none)
``fault.theta.<input>``    true ``θ(t)``; ``fault.bias.<input>`` true ``Δu_F(t)`` (with faults)
``ctrl.issued``            1 if the controller was called at ``t`` (with a delay)
``ctrl.age``               age of the held input: ``t`` minus its issue time (with a delay)
``ctrl.wall_time``         wall-clock seconds of the controller call
``diag.<key>``             diagnostics; vectors as ``diag.<key>[i]``
``true.<name>``            monitors evaluated on the *true* state (e.g. the safety functions ``h``)
=========================  =================================================================

The last row holds the final state; its input and diagnostics columns are NaN (nothing is
computed after the end). ``meta`` holds the run's configuration and package versions.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gpsafe.status import Status

__all__ = ["Trajectory", "TrajectoryFileError", "Violation", "check_writable", "to_jsonable"]

_FORMAT = "gpsafe-trajectory"
_FORMAT_VERSION = 2  # 2: a sha256 checksum of columns, data and metadata (version 1 files had none)
_SUFFIXES = ("csv", "npz")


class TrajectoryFileError(ValueError):
    """A trajectory file cannot be read: missing pieces, corrupted data or a checksum mismatch."""


def _checksum(names: Sequence[str], data: np.ndarray, meta_json: str) -> str:
    """sha256 of the column names, the data (float64 little-endian, NaNs made canonical, so a CSV
    round trip through ``%.17g`` gives the same digest) and the metadata JSON text."""
    h = hashlib.sha256()
    h.update(f"{_FORMAT} {_FORMAT_VERSION}\n".encode())
    h.update(json.dumps(list(names)).encode())
    arr = np.ascontiguousarray(data, dtype="<f8")
    arr = np.where(np.isnan(arr), np.nan, arr).astype("<f8")
    h.update(f"\n{arr.shape}\n".encode())
    h.update(arr.tobytes())
    h.update(meta_json.encode())
    return h.hexdigest()


def _trajectory_format(path: Path, fmt: str | None = None) -> str:
    fmt = (fmt or path.suffix.lstrip(".")).lower()
    if fmt not in _SUFFIXES:
        raise ValueError(f"unknown trajectory format {fmt!r} for {path}: use .csv or .npz")
    return fmt


def check_writable(path: str | Path, fmt: str | None = None) -> Path:
    """Fail now, with a clear ``OSError``/``ValueError``, if :meth:`Trajectory.save` could not write
    ``path`` (unknown suffix, a directory in the way, no permission): a run should not be lost at
    its end because its file cannot be written. Creates the parent folder; leaves no file behind."""
    path = Path(path)
    _trajectory_format(path, fmt)
    if path.is_dir():
        raise IsADirectoryError(f"cannot save a trajectory to {path}: it is a directory")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        probe = path.with_name(path.name + ".part")
        with open(probe, "wb"):
            pass
        probe.unlink()
    except OSError as exc:
        raise OSError(f"cannot write the trajectory file {path}: {exc.strerror or exc}") from exc
    return path


_BAD_NAME = re.compile(r"[,\n\r\"]")


def to_jsonable(obj: Any) -> Any:
    """Best-effort conversion to JSON types (numpy to lists, unknown objects to ``repr``)."""
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else repr(obj)
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return repr(obj)


@dataclass(frozen=True)
class Violation:
    """Where a column goes below zero: first time (NaN if never), total time below, and depth
    (``max(0, −min)``). Time below counts each row below zero with its interval length."""

    first_time: float
    duration: float
    depth: float

    @property
    def violated(self) -> bool:
        return not math.isnan(self.first_time)


class Trajectory:
    """Named columns of equal length plus metadata. See the module docstring for the names."""

    def __init__(self, columns: Mapping[str, Any], meta: Mapping[str, Any] | None = None) -> None:
        if "t" not in columns:
            raise ValueError("a trajectory needs a 't' column")
        cols: dict[str, np.ndarray] = {}
        length = None
        for name, values in columns.items():
            if not isinstance(name, str) or not name or _BAD_NAME.search(name):
                raise ValueError(
                    f"column name {name!r} must be a non-empty string without commas, quotes or newlines"
                )
            arr = np.asarray(values, dtype=float).reshape(-1)
            if length is None:
                length = arr.size
            elif arr.size != length:
                raise ValueError(f"column {name!r} has {arr.size} rows, expected {length}")
            cols[name] = arr
        t = cols["t"]
        if not np.isfinite(t).all() or (np.diff(t) <= 0).any():
            raise ValueError("column 't' must be finite and strictly increasing")
        self.columns = cols
        self.meta: dict[str, Any] = dict(meta or {})

    # -- access ---------------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.columns["t"].size

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise KeyError(f"no column {name!r}; columns: {list(self.columns)}") from None

    def __contains__(self, name: object) -> bool:
        return name in self.columns

    @property
    def names(self) -> list[str]:
        return list(self.columns)

    @property
    def t(self) -> np.ndarray:
        return self.columns["t"]

    def group(self, prefix: str) -> list[str]:
        """Column names starting with ``prefix + '.'`` in order (e.g. ``group('x')``)."""
        p = prefix + "."
        return [c for c in self.columns if c.startswith(p)]

    def matrix(self, prefix: str) -> np.ndarray:
        """The ``prefix`` group stacked as a (rows, k) array (``matrix('x')`` is the true state)."""
        names = self.group(prefix)
        if not names:
            return np.zeros((len(self), 0))
        return np.column_stack([self.columns[c] for c in names])

    @property
    def x(self) -> np.ndarray:
        return self.matrix("x")

    @property
    def u(self) -> np.ndarray:
        """Applied input (after the fault model)."""
        return self.matrix("u")

    @property
    def u_cmd(self) -> np.ndarray:
        return self.matrix("u_cmd")

    @property
    def state_names(self) -> list[str]:
        return [c[2:] for c in self.group("x")]

    @property
    def input_names(self) -> list[str]:
        return [c[2:] for c in self.group("u")]

    def diag(self, key: str) -> np.ndarray:
        """Diagnostics ``key``: a 1-D array for a scalar key, (rows, k) for a vector key."""
        if f"diag.{key}" in self.columns:
            return self.columns[f"diag.{key}"]
        parts = [c for c in self.columns if c.startswith(f"diag.{key}[")]
        if not parts:
            raise KeyError(
                f"no diagnostics {key!r}; have {sorted({c[5:].split('[')[0] for c in self.group('diag')})}"
            )
        return np.column_stack([self.columns[c] for c in parts])

    def has_diag(self, key: str) -> bool:
        return f"diag.{key}" in self.columns or any(c.startswith(f"diag.{key}[") for c in self.columns)

    def to_dataframe(self) -> Any:
        """A ``pandas.DataFrame`` of the columns; ``df.attrs['meta']`` holds the metadata."""
        try:
            import pandas as pd
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("Trajectory.to_dataframe needs pandas: pip install pandas") from exc
        df = pd.DataFrame(dict(self.columns))
        df.attrs["meta"] = self.meta
        return df

    # -- metrics --------------------------------------------------------------------------------
    def _weights(self) -> np.ndarray:
        """Interval length owned by each row (ZOH: row k owns [t_k, t_{k+1}); the last row owns 0)."""
        w = np.zeros(len(self))
        w[:-1] = np.diff(self.t)
        return w

    def beta_columns(self) -> list[str]:
        """Diagnostics columns that are barrier levels (key's last dotted part starts with 'beta')."""
        out = []
        for c in self.group("diag"):
            last = c[5:].split("[")[0].split(".")[-1]
            if last.startswith("beta"):
                out.append(c)
        return out

    def safety_columns(self) -> list[str]:
        """The β columns and the ``true.*`` monitor columns: what violation metrics look at."""
        return self.beta_columns() + self.group("true")

    def min_beta(self) -> dict[str, float]:
        """Minimum of each β column over the run (NaN rows ignored; NaN if a column is all NaN)."""
        return {c: _nanmin(self.columns[c]) for c in self.beta_columns()}

    def violation(self, column: str) -> Violation:
        """First time, total time and depth of ``column < 0``."""
        v = self[column]
        below = np.nan_to_num(v, nan=0.0) < 0
        if not below.any():
            return Violation(math.nan, 0.0, 0.0)
        first = float(self.t[np.argmax(below)])
        return Violation(first, float(self._weights()[below].sum()), float(max(0.0, -_nanmin(v))))

    def violations(self) -> dict[str, Violation]:
        """:meth:`violation` of every safety column."""
        return {c: self.violation(c) for c in self.safety_columns()}

    def time_to_target(
        self,
        target: Sequence[float] | float,
        tol: float,
        states: Sequence[str] | None = None,
        stay: bool = False,
    ) -> float:
        """First time ``‖x_states − target‖₂ ≤ tol`` (``stay``: from then on until the end); NaN if never.

        ``states`` selects state names (default all); ``target`` has one entry per selected state."""
        names = list(states) if states is not None else self.state_names
        xs = np.column_stack([self[f"x.{s}"] for s in names])
        tgt = np.broadcast_to(np.asarray(target, dtype=float), (len(names),))
        inside = np.linalg.norm(xs - tgt, axis=1) <= tol
        if not inside.any():
            return math.nan
        if not stay:
            return float(self.t[np.argmax(inside)])
        if not inside[-1]:
            return math.nan
        outside = np.flatnonzero(~inside)
        return float(self.t[0 if outside.size == 0 else outside[-1] + 1])

    def mean_margin(self, column: str | None = None) -> float:
        """Time average (trapezoidal) of a safety column; default the first ``true.*`` monitor, else
        the first β column whose key ends in ``beta_0``/``beta[0]``, else the first β column."""
        if column is None:
            column = self._default_margin_column()
        v, t = self[column], self.t
        ok = np.isfinite(v)
        if ok.sum() < 2:
            return float(v[ok][0]) if ok.any() else math.nan
        return float(_trapezoid(v[ok], t[ok]) / (t[ok][-1] - t[ok][0]))

    def _default_margin_column(self) -> str:
        if self.group("true"):
            return self.group("true")[0]
        betas = self.beta_columns()
        for c in betas:
            if c.endswith("beta_0") or c.endswith("beta[0]") or c.endswith("beta0"):
                return c
        if betas:
            return betas[0]
        raise ValueError("no safety column (true.* monitor or β diagnostics) to average")

    def input_deviation(
        self, u_ref: np.ndarray | Callable[[float], Any] | None = None, which: str = "cmd"
    ) -> float:
        """``∫‖u − u_ref‖₂ dt`` with ``u`` held over each interval; ``which`` is ``"cmd"``
        (commanded, default) or ``"applied"``. ``u_ref`` defaults to the ``u_ref`` diagnostics, held
        over rows where no computation was issued (NaN rows under a computation delay)."""
        if which not in ("cmd", "applied"):
            raise ValueError(f"which must be 'cmd' or 'applied', got {which!r}")
        u = self.u_cmd if which == "cmd" else self.u
        if u_ref is None:
            if not self.has_diag("u_ref"):
                raise ValueError("no u_ref given and no 'u_ref' diagnostics recorded")
            ref = _forward_fill(np.asarray(self.diag("u_ref"), dtype=float).reshape(len(self), -1))
        elif callable(u_ref):
            ref = np.array([np.asarray(u_ref(t), dtype=float).reshape(-1) for t in self.t])
        else:
            ref = np.asarray(u_ref, dtype=float)
            ref = np.broadcast_to(ref.reshape(len(self), -1) if ref.ndim == 2 else ref, u.shape)
        if ref.shape != u.shape:
            raise ValueError(f"u_ref has shape {ref.shape}, the inputs {u.shape}")
        w = self._weights()
        dev = np.linalg.norm(u[:-1] - ref[:-1], axis=1)
        if not np.isfinite(dev).all():
            raise ValueError("u or u_ref is NaN on some interval; cannot integrate")
        return float(np.dot(dev, w[:-1]))

    def infeasible_steps(self) -> int:
        """Rows whose ``feasible`` diagnostic is 0 (NaN rows are not counted)."""
        if "diag.feasible" not in self.columns:
            return 0
        return int(np.sum(self.columns["diag.feasible"] == 0.0))

    def statuses(self) -> list[Status | None]:
        """The :class:`~gpsafe.status.Status` of every row (``"optimal"``, ``"relaxed"`` ... — a
        ``str`` enum), from the ``status`` diagnostic's code; ``None`` where no step was taken (the
        final row, a NaN code). ``KeyError`` when no controller status was logged."""
        if "diag.status" not in self.columns:
            raise KeyError(f"no 'status' diagnostic in this trajectory; have {self.group('diag')}")
        return [Status.from_code(float(c)) if math.isfinite(c) else None for c in self.columns["diag.status"]]

    def status_counts(self) -> dict[str, int]:
        """``{status name: number of rows}`` over the rows that took a step (see :meth:`statuses`)."""
        counts: dict[str, int] = {}
        for st in self.statuses():
            if st is not None:
                counts[st.value] = counts.get(st.value, 0) + 1
        return counts

    def fallbacks_used(self) -> dict[int, int]:
        """``{fallback id: number of rows}`` from the ``fallback`` diagnostic (0 = none, not listed)."""
        if "diag.fallback" not in self.columns:
            return {}
        f = self.columns["diag.fallback"]
        f = f[np.isfinite(f) & (f != 0)]
        ids, counts = np.unique(f, return_counts=True)
        return {int(i): int(c) for i, c in zip(ids, counts, strict=True)}

    def metrics(self) -> dict[str, float]:
        """A flat summary: min and violation of each safety column, mean margin, input deviation
        (if ``u_ref`` was logged), infeasible steps, fallback steps."""
        out: dict[str, float] = {"duration": float(self.t[-1] - self.t[0]), "steps": float(len(self) - 1)}
        for c in self.safety_columns():
            viol = self.violation(c)
            out[f"min[{c}]"] = _nanmin(self[c])
            out[f"violation_time[{c}]"] = viol.first_time
            out[f"violation_duration[{c}]"] = viol.duration
            out[f"violation_depth[{c}]"] = viol.depth
        try:
            out["mean_margin"] = self.mean_margin()
        except ValueError:
            pass
        if self.has_diag("u_ref") and self.group("u_cmd"):
            out["input_deviation"] = self.input_deviation()
        out["infeasible_steps"] = float(self.infeasible_steps())
        out["fallback_steps"] = float(sum(self.fallbacks_used().values()))
        return out

    # -- persistence ----------------------------------------------------------------------------
    def save(self, path: str | Path, fmt: str | None = None) -> Path:
        """Write as CSV (``.csv``) or NPZ (``.npz``; or ``fmt``), metadata and a sha256 checksum
        included. The file is written to ``<path>.part`` and renamed, so an interrupted save never
        leaves a truncated file under the final name. Returns the path."""
        path = Path(path)
        fmt = _trajectory_format(path, fmt)
        meta = json.dumps(to_jsonable(self.meta), sort_keys=True)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".part")
        names = self.names
        data = np.column_stack([self.columns[c] for c in names])
        digest = _checksum(names, data, meta)
        try:
            if fmt == "npz":
                with open(tmp, "wb") as fh:
                    np.savez_compressed(
                        fh,
                        format=np.array(f"{_FORMAT} {_FORMAT_VERSION}"),
                        columns=np.array(names),
                        data=data,
                        meta=np.array(meta),
                        sha256=np.array(digest),
                    )
            else:
                buf = io.StringIO()
                buf.write(f"# {_FORMAT} {_FORMAT_VERSION}\n# meta {meta}\n# sha256 {digest}\n")
                csv.writer(buf, lineterminator="\n").writerow(names)
                np.savetxt(buf, data, delimiter=",", fmt="%.17g")
                tmp.write_text(buf.getvalue())
            tmp.replace(path)  # never leave a half-written file under the final name
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return path

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a file written by :meth:`save` (format from the suffix) and verify its checksum.

        Every problem with the file's content raises ``TrajectoryFileError`` naming the file
        (a missing file raises ``FileNotFoundError``). Format-1 files (no checksum) are still read.
        """
        path = Path(path)
        fmt = _trajectory_format(path)
        if not path.is_file():
            raise FileNotFoundError(f"no trajectory file {path}")
        try:
            names, data, meta_json, version, digest = (_read_npz if fmt == "npz" else _read_csv)(path)
            if version >= 2:
                if digest is None:
                    raise TrajectoryFileError("the checksum is missing")
                if _checksum(names, data, meta_json) != digest:
                    raise TrajectoryFileError("checksum mismatch: the file is corrupted or was edited")
            meta = json.loads(meta_json)
            if not isinstance(meta, dict):
                raise TrajectoryFileError("the metadata is not a JSON object")
            return cls({c: data[:, i] for i, c in enumerate(names)}, meta)
        except TrajectoryFileError as exc:
            raise TrajectoryFileError(f"{path}: {exc}") from exc
        except Exception as exc:  # zipfile, zlib, numpy, json, csv: whatever broke, name the file
            raise TrajectoryFileError(
                f"{path}: cannot read the trajectory: {type(exc).__name__}: {exc}"
            ) from exc

    @classmethod
    def from_rows(
        cls, parts: Iterable[Mapping[str, Any]], meta: Mapping[str, Any] | None = None
    ) -> Trajectory:
        """Build from row dicts (missing keys become NaN) — handy for hand-made trajectories."""
        rows = list(parts)
        keys: list[str] = []
        for r in rows:
            keys.extend(k for k in r if k not in keys)
        return cls({k: [r.get(k, math.nan) for r in rows] for k in keys}, meta)

    def __repr__(self) -> str:
        return f"Trajectory({len(self)} rows, t = [{self.t[0]:g}, {self.t[-1]:g}], columns={self.names})"


def _version(tag: str) -> int:
    parts = tag.split()
    if len(parts) != 2 or parts[0] != _FORMAT or not parts[1].isdigit():
        raise TrajectoryFileError(f"not a gpsafe trajectory (format tag {tag[:80]!r})")
    version = int(parts[1])
    if version > _FORMAT_VERSION:
        raise TrajectoryFileError(f"format version {version} is newer than this gpsafe ({_FORMAT_VERSION})")
    return version


def _read_npz(path: Path) -> tuple[list[str], np.ndarray, str, int, str | None]:
    with np.load(path, allow_pickle=False) as z:
        if "format" not in z:
            raise TrajectoryFileError("not a gpsafe trajectory (no format entry)")
        version = _version(str(z["format"]))
        for key in ("columns", "data", "meta"):
            if key not in z:
                raise TrajectoryFileError(f"the {key!r} entry is missing")
        names = [str(c) for c in z["columns"]]
        data = np.asarray(z["data"], dtype=float)
        meta_json = str(z["meta"])
        digest = str(z["sha256"]) if "sha256" in z else None
    if data.ndim != 2 or data.shape[1] != len(names):
        raise TrajectoryFileError(f"data has shape {data.shape}, expected (rows, {len(names)})")
    return names, data, meta_json, version, digest


def _read_csv(path: Path) -> tuple[list[str], np.ndarray, str, int, str | None]:
    with open(path, encoding="utf-8") as fh:
        head = fh.readline()
        if not head.startswith("# "):
            raise TrajectoryFileError(f"not a gpsafe trajectory (first line {head.strip()[:80]!r})")
        version = _version(head[2:].strip())
        meta_line = fh.readline()
        if not meta_line.startswith("# meta "):
            raise TrajectoryFileError("missing metadata line")
        meta_json = meta_line[len("# meta ") :].rstrip("\n")
        digest = None
        line = fh.readline()
        if line.startswith("# sha256 "):
            digest = line[len("# sha256 ") :].strip()
            line = fh.readline()
        names = next(csv.reader([line]))
        try:
            data = np.loadtxt(fh, delimiter=",", ndmin=2)
        except ValueError as exc:  # numpy's message suggests `usecols`: say what is wrong with the file
            detail = str(exc).split("; use `usecols`")[0].rstrip(".")
            raise TrajectoryFileError(
                f"the data rows are not {len(names)} numbers each (columns {', '.join(names)}): {detail}"
            ) from None
    if data.size == 0:
        data = data.reshape(0, len(names))
    if data.ndim != 2 or data.shape[1] != len(names):
        raise TrajectoryFileError(f"data has shape {data.shape}, expected (rows, {len(names)})")
    return names, data, meta_json, version, digest


def _forward_fill(a: np.ndarray) -> np.ndarray:
    """Replace NaN rows by the last finite row above them (leading NaN rows stay NaN)."""
    a = np.asarray(a)
    if a.ndim == 1:
        return _forward_fill(a[:, None])[:, 0]
    rows = np.arange(a.shape[0])[:, None]
    last = np.where(np.isnan(a), 0, rows)  # per entry: the row of the last finite value at or above
    np.maximum.accumulate(last, axis=0, out=last)
    return a[last, np.arange(a.shape[1])]


def _trapezoid(v: np.ndarray, t: np.ndarray) -> float:
    return float(np.sum((v[1:] + v[:-1]) * np.diff(t)) / 2.0)


def _nanmin(v: np.ndarray) -> float:
    ok = v[np.isfinite(v)]
    return float(ok.min()) if ok.size else math.nan
