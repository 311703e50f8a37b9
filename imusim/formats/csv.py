"""One CSV file per table, the unit of each column in its header, and the manifest.

``<out>/<table>.csv`` for every table of the dataset, with the header ``t [s],f_x [m/s^2],...``
(the unit from the Parquet field metadata) and the rows in the file's order, every value written
so that it reads back to the same float64; a null (a GNSS column without a fix) is an empty
field, a bool ``true``/``false``.  ``<out>/manifest.json`` is the dataset's manifest, byte for
byte (its ``files`` entries describe the Parquet files, not the CSV ones).  Frames and units are
the dataset's own: nothing is converted.
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from typing import Any

from .text import CsvTable

__all__ = ["OPTIONS", "check", "headers", "write"]

OPTIONS: dict[str, Any] = {}


def check(source, options: Mapping[str, Any]) -> dict[str, Any]:
    return dict(options)


def headers(source, name: str) -> list[str]:
    """``"<column> [<unit>]"`` for each column of a table, in file order."""
    import pyarrow.parquet as pq

    from ..dataset.arrays import column_units

    path = source.path / f"{name}.parquet"
    units = column_units(path)
    return [f"{c} [{units[c]}]" if c in units else c for c in pq.read_schema(path).names]


def progress_total(source) -> int:
    """The progress total: every row of every table."""
    return sum(source.rows(n) for n in source.tables)


def write(source, work, opts: Mapping[str, Any], progress) -> dict[str, Any]:
    """Write the CSV folder ``work``; return the marker info."""
    from ..dataset.arrays import iter_row_groups

    work.mkdir()
    for name in source.tables:
        with CsvTable(work / f"{name}.csv", headers(source, name)) as out:
            for group in iter_row_groups(source.path, name):
                out.write(list(group.values()), nulls=True)
                progress.update(len(group["t"]))
    shutil.copyfile(source.path / "manifest.json", work / "manifest.json")
    return {"tables": source.tables}
