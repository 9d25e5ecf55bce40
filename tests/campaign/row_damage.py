"""Damage a Parquet row file the way a disk or a copy can: values changed, the file well-formed."""

from __future__ import annotations

import pyarrow.parquet as pq


def flip_column_bytes(path, column: str, n: int = 8) -> None:
    """Flip ``n`` bytes inside ``column``'s values (the end of its dictionary page, else of its
    data page): the file stays a well-formed Parquet file whose values changed."""
    meta = pq.ParquetFile(path).metadata
    j = meta.schema.names.index(column)
    chunk = meta.row_group(0).column(j)
    if chunk.has_dictionary_page:
        end = chunk.data_page_offset
    else:
        end = chunk.data_page_offset + chunk.total_compressed_size
    data = bytearray(path.read_bytes())
    for k in range(end - n, end):
        data[k] ^= 0x5A
    path.write_bytes(bytes(data))
