"""The table files of a dataset as numpy arrays, without pandas.

:func:`read_table` reads one table whole, :func:`iter_row_groups` one row group (one streamed
window) at a time, :func:`column_units` gives the units stored in a file's schema.  The Arrow
buffers are copied into numpy directly, because pyarrow's own conversion imports pandas (0.2 s)
and the streamed paths (the checker, the exports, ``imusim verify``) do not need it.  Only numpy
and pyarrow are imported.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

__all__ = ["column_units", "iter_row_groups", "read_table"]


def _read_parquet(path: Path) -> pa.Table:
    # pq.read_table goes through pyarrow.dataset, which imports pandas; ParquetFile does not.
    with pq.ParquetFile(path) as f:
        return f.read()


def _to_numpy(column: pa.ChunkedArray) -> np.ndarray:
    """Copy an Arrow column into one writable numpy array.

    Reads the buffers directly, because ``Array.to_numpy`` imports pandas (0.2 s) and the verify
    path does not need it. Nulls of a float64 column become NaN; bool columns with nulls (not
    written by imusim) and other types take the general route.
    """
    if column.type not in (pa.float64(), pa.bool_()) or (
        column.null_count and column.type == pa.bool_()
    ):
        return column.to_numpy()
    is_bool = column.type == pa.bool_()
    out = np.empty(len(column), dtype=np.bool_ if is_bool else np.float64)
    start = 0
    for chunk in column.chunks:
        n, off = len(chunk), chunk.offset
        buf = chunk.buffers()[1]
        if n == 0:
            continue
        if is_bool:
            bits = np.frombuffer(buf, dtype=np.uint8)
            out[start : start + n] = np.unpackbits(bits, count=off + n, bitorder="little")[off:]
        else:
            out[start : start + n] = np.frombuffer(buf, dtype=np.float64, count=n, offset=8 * off)
            if chunk.null_count:
                bits = np.frombuffer(chunk.buffers()[0], dtype=np.uint8)
                valid = np.unpackbits(bits, count=off + n, bitorder="little")[off:]
                out[start : start + n][valid == 0] = np.nan
        start += n
    return out


def read_table(path: str | os.PathLike, name: str) -> dict[str, np.ndarray]:
    """Read one table of a dataset into numpy arrays, without pandas.

    Parameters
    ----------
    path : str or path-like
        The dataset folder.
    name : str
        Table name (``"truth"``, ``"imu"``, ``"gnss"``, ...), with or without ``.parquet``.

    Returns
    -------
    dict of str to numpy.ndarray
        Columns in file order; float64 in SI units and radians, bool for ``valid``.
    """
    name = name.removesuffix(".parquet")
    table = _read_parquet(Path(path) / f"{name}.parquet")
    return {c: _to_numpy(table.column(c)) for c in table.column_names}


def iter_row_groups(path: str | os.PathLike, name: str, columns=None):
    """Yield one table of a dataset row group by row group (one streamed window each).

    Parameters
    ----------
    path : str or path-like
        The dataset folder.
    name : str
        Table name, with or without ``.parquet``.
    columns : list of str, optional
        Columns to read (default all).

    Yields
    ------
    dict of str to numpy.ndarray
        The row group's columns, as :func:`read_table` returns them; memory stays bounded by one
        row group whatever the length of the run.
    """
    name = name.removesuffix(".parquet")
    with pq.ParquetFile(Path(path) / f"{name}.parquet") as f:
        for i in range(f.num_row_groups):
            table = f.read_row_group(i, columns=columns)
            yield {c: _to_numpy(table.column(c)) for c in table.column_names}


def column_units(path_to_parquet: str | os.PathLike) -> dict[str, str]:
    """Units of the columns of one Parquet file, from its schema metadata.

    Parameters
    ----------
    path_to_parquet : str or path-like
        A ``<table>.parquet`` file.

    Returns
    -------
    dict of str to str
        ``{column: unit}`` in file order, e.g. ``{"t": "s", "lat": "rad", ...}``. Columns
        without a stored unit are left out.
    """
    schema = pq.read_schema(path_to_parquet)
    file_units: dict[str, str] = {}
    if schema.metadata and b"imusim" in schema.metadata:
        file_units = json.loads(schema.metadata[b"imusim"]).get("units", {})
    units = {}
    for fld in schema:
        meta = fld.metadata or {}
        if b"unit" in meta:
            units[fld.name] = meta[b"unit"].decode()
        elif fld.name in file_units:
            units[fld.name] = file_units[fld.name]
    return units
