"""The write floor: how long :func:`imusim.dataset.writer.write_dataset` takes for data in memory.

The generator cannot write a dataset faster than this, so its end-to-end time is measured against
it. The tables are random float64 (incompressible, like real sensor data) of the sizes of a real
dataset and go through the same code path and writer settings: background threads, one row group
per chunk, sha256, manifest, atomic rename.

Run ``python benchmarks/parquet_floor.py`` for one hour at 100 Hz (360,001 rows: truth 32
columns, imu 13 columns).
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # run as a script from a checkout: find the package beside us
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from imusim.core.contract import Column, Table  # noqa: E402
from imusim.dataset import read as ds  # noqa: E402
from imusim.dataset.writer import registered_tables  # noqa: E402


def _columns(table: str, n_cols: int) -> tuple[list[str], Table]:
    """Real column names when the table has that many, otherwise synthetic documented ones."""
    known = registered_tables().get(table)
    names = known.column_names if known is not None else []
    if n_cols <= len(names) and not any(known.columns[c].bool for c in names[:n_cols]):
        return names[:n_cols], Table(table, {c: known.columns[c] for c in names[:n_cols]})
    names = ["t"] + [f"c{i}" for i in range(1, n_cols)]
    return names, Table(table, {c: Column("1", "benchmark column", "-") for c in names})


def parquet_floor(
    n_rows: int,
    n_cols_by_table: dict[str, int],
    tmpdir: str | os.PathLike,
    *,
    chunk_rows: int = 36_000,
    seed: int = 0,
) -> float:
    """Time one :func:`~imusim.dataset.writer.write_dataset` of random float64 tables.

    Parameters
    ----------
    n_rows : int
        Rows per table.
    n_cols_by_table : dict of str to int
        Number of columns of each table, e.g. ``{"truth": 32, "imu": 13}``; all tables have
        ``n_rows`` rows.
    tmpdir : str or path-like
        Folder in which the dataset is written (and removed afterwards).
    chunk_rows : int, optional
        Rows per chunk, hence per row group.
    seed : int, optional
        Seed of the random data.

    Returns
    -------
    float
        Wall-clock seconds of the write, data generation excluded.
    """
    rng = np.random.default_rng(seed)
    tables: dict = {}
    data = {}
    for table, n_cols in n_cols_by_table.items():
        names, tables[table] = _columns(table, n_cols)
        data[table] = {c: rng.standard_normal(n_rows) for c in names}

    def chunks():
        for start in range(0, n_rows, chunk_rows):
            yield {
                table: {c: a[start : start + chunk_rows] for c, a in cols.items()}
                for table, cols in data.items()
            }

    out = Path(tmpdir) / "parquet_floor"
    t0 = time.perf_counter()
    ds.write_dataset(out, chunks(), {"benchmark": "parquet_floor"}, force=True, tables=tables)
    seconds = time.perf_counter() - t0
    shutil.rmtree(out)
    return seconds


def _bytes_written(n_rows: int, n_cols_by_table: dict[str, int], tmpdir: Path) -> int:
    rng = np.random.default_rng(0)
    tables: dict = {}
    chunk = {}
    for table, n_cols in n_cols_by_table.items():
        names, tables[table] = _columns(table, n_cols)
        chunk[table] = {c: rng.standard_normal(n_rows) for c in names}
    out = ds.write_dataset(tmpdir / "size", [chunk], {}, force=True, tables=tables)
    size = sum(p.stat().st_size for p in out.iterdir())
    shutil.rmtree(out)
    return size


def main() -> None:
    n_rows = 360_001
    cases = {
        "truth (32 cols)": {"truth": 32},
        "imu (13 cols)": {"imu": 13},
        "truth + imu": {"truth": 32, "imu": 13},
    }
    repeats = 5
    with tempfile.TemporaryDirectory(dir=os.environ.get("IMUSIM_BENCH_DIR")) as tmp:
        tmp = Path(tmp)
        print(f"{n_rows:,} rows, chunks of 36,000 rows, best of {repeats}, written in {tmp}")
        print(f"{'tables':<18} {'seconds':>8} {'MB':>8} {'MB/s':>8}")
        for label, cols in cases.items():
            best = min(parquet_floor(n_rows, cols, tmp) for _ in range(repeats))
            mb = _bytes_written(n_rows, cols, tmp) / 1e6
            print(f"{label:<18} {best:8.3f} {mb:8.1f} {mb / best:8.0f}")
        for chunk_rows in (12_000, 120_000, 360_001):
            best = min(
                parquet_floor(n_rows, cases["truth + imu"], tmp, chunk_rows=chunk_rows)
                for _ in range(repeats)
            )
            print(f"truth + imu, chunks of {chunk_rows:,} rows: {best:.3f} s")


if __name__ == "__main__":
    main()
