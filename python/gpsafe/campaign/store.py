"""The result table: a Parquet dataset of one file per finished group, written atomically.

``<out>/rows/part-<digest>.parquet``: each file holds the rows of one finished group (one row per
task). It is written to ``.part-<digest>.parquet.tmp`` in the same directory and renamed
(``os.replace``), so a reader — or a run killed with SIGKILL at any instant — sees a whole file or
none: a finished row is never lost or half-written, an in-flight one is simply not there. A rerun
reads the keys already written and runs only the others, so a key is never written twice
(:meth:`ResultStore.read` still keeps the first row of a key, and :meth:`duplicates` reports any).

Every file is written with Parquet page checksums (CRC-32 per page) and every read verifies them,
so bytes changed on disk are an error naming the file (:class:`CorruptRowFile`), never data. A
resumed run moves a file that fails (checksum, truncation, unreadable header or schema) to
``rows/corrupt/`` and runs its tasks again (:meth:`ResultStore.quarantine_corrupt`; the report
says which files). A file written without checksums (before they were added) is read unverified.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

__all__ = ["SCHEMA", "CorruptRowFile", "ResultStore"]

_F = pa.float64()
SCHEMA = pa.schema(
    [
        ("key", pa.string()),
        ("scenario", pa.string()),
        ("plant", pa.string()),
        ("method", pa.string()),
        ("label", pa.string()),
        ("seed", pa.int64()),
        ("options", pa.string()),
        ("spec", pa.string()),
        ("version", pa.string()),
        ("n_train", pa.int64()),
        ("fault_onset", _F),
        ("x0", pa.list_(_F)),
        ("min_h_true", _F),
        ("violation", pa.bool_()),
        ("violation_time", _F),
        ("violation_depth", _F),
        ("violation_duration", _F),
        ("min_beta", _F),
        ("infeasible_steps", pa.int64()),
        ("time_to_target", _F),
        ("mean_margin", _F),
        ("input_deviation", _F),
        ("status_optimal", pa.int64()),
        ("status_relaxed", pa.int64()),
        ("status_infeasible-fallback", pa.int64()),
        ("status_solver-error", pa.int64()),
        ("status_hybrid", pa.int64()),
        ("metrics", pa.string()),
        ("error", pa.string()),
        ("trajectory", pa.string()),
        ("episode_seconds", _F),
        ("task_seconds", _F),
        ("data_seconds", _F),
        ("run_id", pa.string()),
        ("worker", pa.string()),
    ]
)

#: columns that depend on the machine or the run, not on the task spec
VOLATILE = ("episode_seconds", "task_seconds", "data_seconds", "run_id", "worker", "trajectory")


class CorruptRowFile(ValueError):
    """A row file that cannot be read whole and verified (checksum, truncation, schema)."""

    def __init__(self, path: Path, reason: BaseException | str) -> None:
        self.path = Path(path)
        self.reason = str(reason).strip().splitlines()[0] if str(reason).strip() else type(reason).__name__
        super().__init__(f"row file {self.path}: corrupt or unreadable ({self.reason})")


def read_row_file(path: Path, columns: Sequence[str] | None = None) -> pa.Table:
    """One row file with its page checksums verified (:class:`CorruptRowFile` naming it if it fails)."""
    try:
        return pq.read_table(path, columns=columns, schema=SCHEMA, page_checksum_verification=True)
    except (OSError, ValueError, pa.ArrowException) as exc:  # ArrowInvalid, thrift, UnicodeDecodeError
        raise CorruptRowFile(path, exc) from exc


class ResultStore:
    """The rows of one campaign output folder (see the module doc)."""

    def __init__(self, out: str | Path) -> None:
        self.out = Path(out)
        self.rows_dir = self.out / "rows"
        self.rows_dir.mkdir(parents=True, exist_ok=True)

    def files(self) -> list[Path]:
        return sorted(self.rows_dir.glob("part-*.parquet"))

    def clean_partial(self) -> int:
        """Remove temporary files a killed run left (never a finished file); how many."""
        n = 0
        for p in self.rows_dir.glob(".part-*.tmp"):
            p.unlink(missing_ok=True)
            n += 1
        return n

    def quarantine_corrupt(self) -> list[tuple[str, str]]:
        """Read every file whole with its checksums; move each one that fails to ``rows/corrupt/``
        (its tasks then count as not run); ``[(file name, reason)]`` of the files moved."""
        moved = []
        for p in self.files():
            try:
                read_row_file(p)
            except CorruptRowFile as exc:
                bad = self.rows_dir / "corrupt"
                bad.mkdir(exist_ok=True)
                dest, n = bad / p.name, 1
                while dest.exists():
                    dest, n = bad / f"{p.name}.{n}", n + 1
                os.replace(p, dest)
                moved.append((p.name, exc.reason))
        return moved

    def finished_keys(self) -> set[str]:
        keys: set[str] = set()
        for p in self.files():
            keys.update(read_row_file(p, ["key"]).column("key").to_pylist())
        return keys

    def write(self, rows: Sequence[dict[str, Any]]) -> Path | None:
        """One file for these rows, atomically; ``None`` for no rows."""
        if not rows:
            return None
        table = pa.Table.from_pylist([_to_record(r) for r in rows], schema=SCHEMA)
        digest = hashlib.sha256("\n".join(sorted(r["key"] for r in rows)).encode()).hexdigest()[:20]
        final = self.rows_dir / f"part-{digest}.parquet"
        tmp = self.rows_dir / f".part-{digest}.parquet.tmp"
        try:
            pq.write_table(table, tmp, write_page_checksum=True)
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, final)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        return final

    def read_arrow(self) -> pa.Table:
        files = self.files()
        if not files:
            return SCHEMA.empty_table()
        return pa.concat_tables([read_row_file(p) for p in files])

    def read(self, dedupe: bool = True) -> Any:
        """Every row as a pandas DataFrame sorted by key (first row of a key if ``dedupe``)."""
        df = self.read_arrow().to_pandas()
        if dedupe:
            df = df.drop_duplicates("key", keep="first")
        return df.sort_values("key", kind="stable").reset_index(drop=True)

    def duplicates(self) -> int:
        """How many rows repeat a key (0 unless two runs shared the folder at once)."""
        keys = self.read_arrow().column("key").to_pylist()
        return len(keys) - len(set(keys))


def _to_record(row: dict[str, Any]) -> dict[str, Any]:
    rec = {name: row.get(name) for name in SCHEMA.names}
    if isinstance(rec["metrics"], dict):
        rec["metrics"] = json.dumps(rec["metrics"], sort_keys=True)
    return rec


def deterministic_columns(names: Iterable[str]) -> list[str]:
    """The columns two runs of the same tasks must agree on."""
    return [c for c in names if c not in VOLATILE]
