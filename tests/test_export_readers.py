"""The CSV export reads back exactly with pandas, polars and DuckDB, and the documented ways of
reading a dataset, a batch and the CSV export (docs/dataset.md, "Reading a dataset") run.

Each reader uses its default type inference.  A float written as ``0`` or ``-0`` would make a
reader guess an integer column (DuckDB then reads 0.49 as 0, polars fails, pandas loses the
sign of -0.0); every float column must come back as float64, bit for bit, the sign of zero
included, and every other column as written.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import imusim
from imusim.formats import export
from imusim.formats.text import CsvTable

ROOT = Path(__file__).resolve().parents[1]


def _bits(a: np.ndarray) -> np.ndarray:
    """The float64 bit patterns, every NaN (a null) as one pattern."""
    a = np.where(np.isnan(a), np.nan, a)
    return a.view(np.int64)


def test_every_float_is_written_with_a_point_or_an_exponent(tmp_path):
    values = np.array(
        [0.0, -0.0, 3.0, -3.0, 0.49, 1e-300, 5e-324, 1e16, 2.0**53, 1e300, -1e22, 3600.0, 0.1]
    )
    rest = np.random.default_rng(7).normal(size=1000) * 10.0 ** np.arange(-150, 150, 0.3)
    col = np.concatenate([values, rest, np.round(rest[:200])])
    with CsvTable(tmp_path / "x.csv", ["x", "n"]) as out:
        out.write([col, np.arange(len(col))])
    lines = (tmp_path / "x.csv").read_text().splitlines()[1:]
    texts = [line.split(",")[0] for line in lines]
    assert all(re.search(r"[.e]", t) for t in texts), [t for t in texts if "." not in t][:5]
    back = np.array([float(t) for t in texts])  # Python's own parser
    assert np.array_equal(back.view(np.int64), col.view(np.int64))
    assert texts[:2] == ["0.0", "-0.0"] and texts[2] == "3.0"
    assert [line.split(",")[1] for line in lines[:3]] == ["0", "1", "2"]  # ints stay ints


@pytest.fixture(scope="module")
def aircraft(tmp_path_factory):
    root = tmp_path_factory.mktemp("readers")
    ds = imusim.generate("aircraft", root / "aircraft")
    return ds, export(ds, "csv", root / "csv", quiet=True)


def _readers():
    import duckdb
    import pandas as pd

    pl = pytest.importorskip("polars")
    return {
        "pandas": lambda p: {c: s.to_numpy() for c, s in pd.read_csv(p).items()},
        "polars": lambda p: {c: s.to_numpy() for c, s in pl.read_csv(p).to_dict().items()},
        "duckdb": lambda p: {c: s.to_numpy() for c, s in duckdb.read_csv(str(p)).df().items()},
    }


@pytest.mark.parametrize("reader", ["pandas", "polars", "duckdb"])
def test_the_csv_export_reads_back_exactly(aircraft, reader):
    ds, csv = aircraft
    read = _readers()[reader]
    for table in ("truth", "imu", "gnss", "baro"):
        if not (ds / f"{table}.parquet").exists():
            continue
        ref = pq.read_table(ds / f"{table}.parquet")
        got = read(csv / f"{table}.csv")
        assert len(got) == ref.num_columns
        for (name, col), field in zip(got.items(), ref.schema, strict=True):
            assert name.split(" [")[0] == field.name
            want = ref.column(field.name).to_numpy(zero_copy_only=False)
            if want.dtype.kind == "f":
                assert col.dtype == np.float64, (table, name, col.dtype)
                assert np.array_equal(_bits(col), _bits(want.astype(float))), (table, name)
            else:
                assert np.array_equal(col, want), (table, name)
    # The case that failed: the aircraft's roll is 0 for its first rows, then 0.49 and more.
    roll = read(csv / "truth.csv")["roll [rad]"]
    assert roll[0] == 0.0 and np.max(np.abs(roll)) > 0.4
    assert np.any(np.signbit(read(csv / "truth.csv")["v_d [m/s]"]))


def _section():
    text = (ROOT / "docs" / "dataset.md").read_text()
    return text[text.index("## Reading a dataset") : text.index("\n## ", text.index("## Reading"))]


def test_the_reading_a_dataset_snippets_run(tmp_path, monkeypatch):
    """Every block of the section, in order, after the README's quick start wrote outputs/car
    (60 s of it here): the command blocks through the shell, the python blocks in-process."""
    monkeypatch.chdir(tmp_path)
    imusim.generate("car", tmp_path / "outputs" / "car", duration_s=60)
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    blocks = re.findall(r"```(python|sh)\n(.*?)```", _section(), re.S)
    assert sum(kind == "python" for kind, _ in blocks) >= 4
    for i, (kind, code) in enumerate(blocks):
        if kind == "sh":
            r = subprocess.run(code, shell=True, env=env, capture_output=True, text=True)
            assert r.returncode == 0, (code, r.stderr)
        else:
            exec(compile(code, f"docs/dataset.md block {i + 1}", "exec"), {})
