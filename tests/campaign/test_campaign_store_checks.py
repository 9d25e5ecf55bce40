"""The row store verifies what it reads: bytes flipped inside a column, a damaged page header and a
truncated file are errors naming the file (never data), and a resumed run moves such a file aside."""

from __future__ import annotations

import pyarrow.parquet as pq
import pytest
from row_damage import flip_column_bytes

from gpsafe.campaign.store import CorruptRowFile, ResultStore, read_row_file


def rows(n: int = 4) -> list[dict]:
    return [
        {"key": f"k{i}", "scenario": "acc", "method": "m", "seed": i, "min_h_true": 70.0 + 2.5 * i}
        for i in range(n)
    ]


def test_written_files_carry_page_checksums(tmp_path):
    path = ResultStore(tmp_path).write(rows())
    # the independent check: without verification the flipped values are read as data ...
    flip_column_bytes(path, "min_h_true")
    silent = pq.read_table(path).column("min_h_true").to_pylist()
    assert silent != [r["min_h_true"] for r in rows()]
    # ... the store's read verifies the CRC of every page and names the file
    store = ResultStore(tmp_path)
    with pytest.raises(CorruptRowFile, match=rf"row file .*{path.name}.*CRC"):
        store.read()


def test_quarantine_moves_every_failing_file_and_keeps_the_good_ones(tmp_path):
    store = ResultStore(tmp_path)
    good = store.write(rows(2))
    flipped = store.write([{**r, "key": "f" + r["key"]} for r in rows(3)])
    header = store.write([{**r, "key": "h" + r["key"]} for r in rows(3)])
    cut = store.write([{**r, "key": "t" + r["key"]} for r in rows(3)])
    flip_column_bytes(flipped, "min_h_true")
    data = bytearray(header.read_bytes())
    data[4:12] = b"\xff" * 8  # the first page header
    header.write_bytes(bytes(data))
    cut.write_bytes(cut.read_bytes()[: cut.stat().st_size // 2])
    with pytest.raises(CorruptRowFile, match=header.name):  # a page-header error names the file
        read_row_file(header)
    moved = dict(store.quarantine_corrupt())
    assert set(moved) == {flipped.name, header.name, cut.name}
    assert "CRC" in moved[flipped.name]
    assert store.files() == [good]
    assert sorted(p.name for p in (tmp_path / "rows" / "corrupt").iterdir()) == sorted(moved)
    assert store.finished_keys() == {"k0", "k1"}
    assert store.quarantine_corrupt() == []  # nothing left to move
