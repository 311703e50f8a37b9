"""The Parquet codec: smaller files, the same values for every reader."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from imusim.cli import main
from imusim.dataset import check_dataset, load
from imusim.dataset.table_writer import COMPRESSIONS, DEFAULT_COMPRESSION, parquet_options
from imusim.pipeline import generate

#: 30 s of the car with GNSS (bool and nullable columns) and a noisy IMU.
RUN = {"imu": "tactical", "duration_s": 30.0, "seed": 5}


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("codecs")
    return {c: generate("car", root / str(c), compression=c, **RUN) for c in (*COMPRESSIONS, None)}


def _codecs(path):
    meta = pq.ParquetFile(path).metadata
    return {
        (meta.schema.column(j).name, meta.row_group(0).column(j).compression,
         tuple(sorted(meta.row_group(0).column(j).encodings)))
        for j in range(meta.num_columns)
    }  # fmt: skip


def test_the_default_is_lz4_with_byte_stream_split_floats(written):
    assert DEFAULT_COMPRESSION == "lz4"
    for name, codec, encodings in _codecs(written[None] / "imu.parquet"):
        assert codec == "LZ4" and "BYTE_STREAM_SPLIT" in encodings, name
    gnss = {n: e for n, _, e in _codecs(written[None] / "gnss.parquet")}
    assert "BYTE_STREAM_SPLIT" not in gnss["valid"]  # a bool column stays bit-packed
    for name, codec, encodings in _codecs(written["none"] / "truth.parquet"):
        assert codec == "UNCOMPRESSED" and "BYTE_STREAM_SPLIT" not in encodings, name


def test_every_codec_holds_the_same_values(written):
    ref = load(written["none"])
    for path in written.values():
        check_dataset(path)
        ds = load(path)
        for table in ("truth", "imu", "gnss"):
            pd.testing.assert_frame_equal(ds[table], ref[table], check_exact=True)


def test_readers_see_the_same_values(written):
    """pyarrow, pandas and DuckDB (and polars when installed) read the compressed files."""
    duckdb = pytest.importorskip("duckdb")
    ref = pq.read_table(written["none"] / "gnss.parquet").to_pandas()
    for codec in ("lz4", "zstd"):
        for table in ("imu", "gnss"):
            path = written[codec] / f"{table}.parquet"
            expected = pq.read_table(written["none"] / f"{table}.parquet").to_pandas()
            pd.testing.assert_frame_equal(pd.read_parquet(path), expected, check_exact=True)
            got = duckdb.sql(f"SELECT * FROM read_parquet('{path}') ORDER BY t").df()
            for col in expected.columns:
                a, b = got[col].to_numpy(), expected[col].to_numpy()
                if a.dtype == object or b.dtype == object:
                    np.testing.assert_array_equal(pd.isna(a), pd.isna(b))
                    a, b = a[~pd.isna(a)].astype(b.dtype), b[~pd.isna(b)]
                np.testing.assert_array_equal(a, b, err_msg=f"{codec} {table}.{col}")
            try:
                import polars as pl
            except ImportError:
                continue
            np.testing.assert_array_equal(pl.read_parquet(path)["t"].to_numpy(), expected["t"])
    assert ref["valid"].dtype == bool


def test_compressed_files_are_smaller(written):
    def size(path):
        return sum(p.stat().st_size for p in path.glob("*.parquet"))

    assert size(written["lz4"]) < 0.8 * size(written["none"])
    assert size(written["zstd"]) < 0.8 * size(written["none"])


def test_unknown_codec_and_cli_flag(tmp_path):
    with pytest.raises(ValueError, match="unknown compression"):
        parquet_options("brotli")
    out = tmp_path / "z"
    args = ["generate", "--profile", "car", "--duration", "5", "--out", str(out)]
    res = CliRunner().invoke(main, [*args, "--compression", "zstd"])
    assert res.exit_code == 0, res.output
    assert {c for _, c, _ in _codecs(out / "imu.parquet")} == {"ZSTD"}
    res = CliRunner().invoke(main, [*args, "--compression", "brotli", "--force"])
    assert res.exit_code == 2 and "--compression" in res.output
