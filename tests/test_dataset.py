"""Tests of imusim.dataset (writer, checker, readers): round trip, metadata, refusal, atomicity."""

import hashlib
import json
import os
import threading

import numpy as np
import pyarrow.parquet as pq
import pytest

from imusim.core.contract import IMU, Column, Table
from imusim.dataset import arrays as ds_arrays
from imusim.dataset import read as ds
from imusim.dataset.writer import registered_conventions
from imusim.sensors.gnss import GNSS_COLUMNS, GNSS_TRUE_COLUMNS

CHUNK_ROWS = [5, 7, 1, 4]


def _chunk(rng, k, n):
    """One chunk: truth and imu with n rows each, gnss only on even chunks."""
    t = np.arange(n, dtype=float) + 100.0 * k
    truth = {c: rng.standard_normal(n) for c in ds.TRUTH_COLUMNS}
    truth["t"] = t
    imu = {c: rng.standard_normal(n) for c in ds.IMU_COLUMNS}
    imu["t"] = t
    out = {"truth": truth, "imu": imu}
    if k % 2 == 0:
        # Every column of the contract, t increasing: what load's check requires of a table.
        g = {c: rng.standard_normal(2) for c in GNSS_COLUMNS + GNSS_TRUE_COLUMNS}
        g["t"] = 100.0 * k + np.array([0.0, 0.5])
        g["valid"] = np.array([True, False])
        out["gnss"] = g
    return out


def _chunks(seed=0):
    rng = np.random.default_rng(seed)
    return [_chunk(rng, k, n) for k, n in enumerate(CHUNK_ROWS)]


def _concat(chunks, table):
    parts = [c[table] for c in chunks if table in c]
    return {col: np.concatenate([p[col] for p in parts]) for col in parts[0]}


MANIFEST = {
    # imu_rate_hz: the checker holds t to it (t steps by 1 s within each chunk)
    "profile": {"name": "car", "imu_rate_hz": np.float64(1.0)},
    "seed": np.int64(7),
}


def _leftovers(parent):
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def test_round_trip(tmp_path):
    chunks = _chunks()
    out = ds.write_dataset(tmp_path / "car", iter(chunks), MANIFEST)
    assert out == tmp_path / "car"
    assert sorted(p.name for p in out.iterdir()) == [
        "gnss.parquet",
        "imu.parquet",
        "manifest.json",
        "truth.parquet",
    ]
    assert _leftovers(tmp_path) == []

    loaded = ds.load(out, verify=True)
    assert loaded.tables == {}
    for name, cols in [("truth", ds.TRUTH_COLUMNS), ("imu", ds.IMU_COLUMNS)]:
        df = getattr(loaded, name)
        assert list(df.columns) == cols
        assert all(df[c].dtype == np.float64 for c in cols)
        expected = _concat(chunks, name)
        for c in cols:
            # Bit-identical, not merely close.
            assert df[c].to_numpy().tobytes() == expected[c].tobytes(), (name, c)
    assert list(loaded.gnss.columns) == GNSS_COLUMNS + GNSS_TRUE_COLUMNS
    assert loaded.gnss["valid"].dtype == np.bool_
    np.testing.assert_array_equal(loaded.gnss["valid"], [True, False, True, False])

    # One row group per chunk in which the table appears.
    assert pq.ParquetFile(out / "truth.parquet").metadata.num_row_groups == len(CHUNK_ROWS)
    assert pq.ParquetFile(out / "gnss.parquet").metadata.num_row_groups == 2

    m = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    assert list(m) == ["profile", "seed", "files", "conventions"]
    assert m["seed"] == 7 and m["profile"]["imu_rate_hz"] == 1.0
    assert list(m["files"]) == ["truth.parquet", "imu.parquet", "gnss.parquet"]
    assert m["files"]["truth.parquet"]["rows"] == sum(CHUNK_ROWS)
    assert m["files"]["imu.parquet"]["rows"] == sum(CHUNK_ROWS)
    assert m["files"]["gnss.parquet"]["rows"] == 4
    for fname, entry in m["files"].items():
        assert entry["sha256"] == hashlib.sha256((out / fname).read_bytes()).hexdigest()
    assert m["files"]["imu.parquet"]["columns"]["f_x"] == "m/s^2"
    assert m["conventions"] == registered_conventions()
    assert loaded.manifest == m

    # Fast path without pandas gives the same arrays.
    arrays = ds_arrays.read_table(out, "truth")
    assert list(arrays) == ds.TRUTH_COLUMNS
    assert arrays["lat"].tobytes() == _concat(chunks, "truth")["lat"].tobytes()


def test_writing_in_the_callers_thread_gives_the_same_files(tmp_path):
    threaded = ds.write_dataset(tmp_path / "threads", _chunks(), MANIFEST)
    inline = ds.write_dataset(tmp_path / "inline", _chunks(), MANIFEST, threads=False)
    for path in threaded.iterdir():
        assert (inline / path.name).read_bytes() == path.read_bytes(), path.name


def test_column_order_follows_contract(tmp_path):
    rng = np.random.default_rng(1)
    imu = {c: rng.standard_normal(3) for c in reversed(ds.IMU_COLUMNS)}
    ds.write_dataset(tmp_path / "d", [{"imu": imu}], {})
    assert pq.read_schema(tmp_path / "d" / "imu.parquet").names == ds.IMU_COLUMNS


def test_units_in_schema_metadata(tmp_path):
    from imusim import __version__

    out = ds.write_dataset(tmp_path / "car", _chunks(), MANIFEST)
    units = ds_arrays.column_units(out / "truth.parquet")
    assert list(units) == ds.TRUTH_COLUMNS
    assert units["t"] == "s"
    assert units["lat"] == "rad" and units["alt"] == "m"
    assert units["v_n"] == "m/s" and units["f_x"] == "m/s^2" and units["w_z"] == "rad/s"
    assert units["dv_y"] == "m/s" and units["dtheta_x"] == "rad" and units["q_w"] == "1"
    assert units["b_a_x"] == "m/s^2" and units["b_g_z"] == "rad/s"
    assert ds_arrays.column_units(out / "gnss.parquet")["valid"] == "1"

    schema = pq.read_schema(out / "imu.parquet")
    fmeta = schema.field("f_x").metadata
    assert fmeta[b"unit"] == b"m/s^2"
    assert fmeta[b"frame"] == b"FRD"
    assert b"forward" in fmeta[b"description"]
    meta = json.loads(schema.metadata[b"imusim"])
    assert meta["table"] == "imu"
    assert meta["version"] == __version__
    assert meta["conventions"] == registered_conventions()
    assert meta["units"] == {c: IMU.columns[c].unit for c in ds.IMU_COLUMNS}


def test_refuses_existing_without_force_and_replaces_with_force(tmp_path):
    out = tmp_path / "car"
    ds.write_dataset(out, _chunks(seed=1), {**MANIFEST, "run": 1})
    with pytest.raises(ds.DatasetExistsError, match="--force"):
        ds.check_output(out, force=False)
    with pytest.raises(ds.DatasetExistsError, match="--force"):
        ds.write_dataset(out, _chunks(seed=2), {**MANIFEST, "run": 2})
    assert ds.load(out).manifest["run"] == 1

    assert ds.check_output(out, force=True) == out
    ds.write_dataset(out, _chunks(seed=2), {**MANIFEST, "run": 2}, force=True)
    loaded = ds.load(out, verify=True)
    assert loaded.manifest["run"] == 2
    expected = _concat(_chunks(seed=2), "truth")["yaw"]
    assert loaded.truth["yaw"].to_numpy().tobytes() == expected.tobytes()
    assert _leftovers(tmp_path) == []


def test_check_output_creates_nothing_and_refuses_files(tmp_path):
    out = tmp_path / "a" / "b"
    assert ds.check_output(out, force=False) == out
    assert not (tmp_path / "a").exists()
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ds.DatasetExistsError, match="not a directory"):
        ds.check_output(f, force=True)
    # A non-empty folder that is not a dataset is never deleted, even with force.
    other = tmp_path / "home"
    other.mkdir()
    (other / "thesis.tex").write_text("x")
    with pytest.raises(ds.DatasetExistsError, match="manifest.json"):
        ds.write_dataset(other, _chunks(), {}, force=True)
    assert (other / "thesis.tex").exists()


def test_parent_created(tmp_path):
    out = ds.write_dataset(tmp_path / "x" / "y" / "car", _chunks(), {})
    assert (out / "manifest.json").is_file()


class Boom(Exception):
    pass


def _failing(chunks, after, exc=Boom):
    for i, c in enumerate(chunks):
        if i == after:
            raise exc("simulated failure")
        yield c


@pytest.mark.parametrize("threads", [True, False], ids=["threads", "inline"])
@pytest.mark.parametrize("exc", [Boom, KeyboardInterrupt])
def test_failure_midway_leaves_nothing(tmp_path, exc, threads):
    with pytest.raises(exc):
        ds.write_dataset(tmp_path / "car", _failing(_chunks(), 2, exc), {}, threads=threads)
    assert list(tmp_path.iterdir()) == []
    assert not [t for t in threading.enumerate() if t.name.startswith("imusim-write")]


def test_failure_midway_keeps_existing_dataset(tmp_path):
    out = tmp_path / "car"
    ds.write_dataset(out, _chunks(seed=1), {**MANIFEST, "run": 1})
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(Boom):
        ds.write_dataset(out, _failing(_chunks(seed=2), 3), {"run": 2}, force=True)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["car"]


@pytest.mark.parametrize("threads", [True, False], ids=["threads", "inline"])
def test_writer_thread_error_propagates(tmp_path, threads):
    chunks = _chunks()
    chunks[1]["imu"]["f_y"] = chunks[1]["imu"]["f_y"][:-1]  # one row short
    with pytest.raises(ValueError, match="'f_y' has"):
        ds.write_dataset(tmp_path / "car", chunks, {}, threads=threads)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("threads", [True, False], ids=["threads", "inline"])
def test_writer_error_with_many_chunks_does_not_hang(tmp_path, threads):
    """The caller blocked on a full queue must wake up when the writer fails."""
    rng = np.random.default_rng(0)

    def gen():
        yield {"imu": {c: rng.standard_normal(3) for c in ds.IMU_COLUMNS}}
        for _ in range(50):
            yield {"imu": {"t": np.zeros(3)}}  # columns differ from the first chunk

    with pytest.raises(ValueError, match="columns differ"):
        ds.write_dataset(tmp_path / "car", gen(), {}, threads=threads)
    assert list(tmp_path.iterdir()) == []


def test_undocumented_column_is_refused(tmp_path):
    with pytest.raises(ValueError, match="no imusim.core.contract.Column"):
        ds.write_dataset(tmp_path / "d", [{"baro": {"t": np.zeros(2), "p": np.ones(2)}}], {})
    tables = {"baro": Table("baro", {"t": IMU.columns["t"], "p": Column("Pa", "pressure", "-")})}
    out = ds.write_dataset(
        tmp_path / "d", [{"baro": {"t": np.zeros(2), "p": np.ones(2)}}], {}, tables=tables
    )
    loaded = ds.load(out, verify=False)  # a table the contract does not know
    assert loaded.gnss is None and list(loaded.tables) == ["baro"]
    assert ds_arrays.column_units(out / "baro.parquet") == {"t": "s", "p": "Pa"}


def test_bad_manifest_fails_before_writing(tmp_path):
    consumed = []

    def gen():
        consumed.append(1)
        yield from _chunks()

    with pytest.raises(ValueError):
        ds.write_dataset(tmp_path / "car", gen(), {"x": float("nan")})
    assert consumed == [] and list(tmp_path.iterdir()) == []


def test_verify_detects_tampering(tmp_path):
    out = ds.write_dataset(tmp_path / "car", _chunks(), {})
    m = json.loads((out / "manifest.json").read_text())
    m["files"]["imu.parquet"]["rows"] += 1
    (out / "manifest.json").write_text(json.dumps(m))
    ds.load(out, verify=False)  # no verification: loads
    with pytest.raises(ValueError, match="imu.parquet"):
        ds.load(out, verify=True)

    out = ds.write_dataset(tmp_path / "car2", _chunks(), {})
    with open(out / "gnss.parquet", "r+b") as f:
        f.seek(100)
        b = f.read(1)
        f.seek(100)
        f.write(bytes([b[0] ^ 1]))
    with pytest.raises(ValueError, match="gnss.parquet.*sha256"):
        ds.load(out, verify=True)


def test_load_not_a_dataset(tmp_path):
    with pytest.raises(FileNotFoundError, match="manifest.json"):
        ds.load(tmp_path)


def test_write_and_read_table_do_not_import_pandas(tmp_path):
    """pandas costs 0.2-0.3 s of import: the generate and verify paths must not pull it in."""
    import subprocess
    import sys

    code = f"""
import sys
import numpy as np
from imusim.dataset import arrays as ds_arrays
from imusim.dataset import read as ds
from imusim.sensors.gnss import GNSS_COLUMNS
assert "pandas" not in sys.modules
g = {{c: np.zeros(3) for c in GNSS_COLUMNS}}
g["valid"] = np.array([True, False, True])
ds.write_dataset({str(tmp_path / "d")!r}, [{{"gnss": g}}], {{}})
cols = ds_arrays.read_table({str(tmp_path / "d")!r}, "gnss")
assert cols["valid"].tolist() == [True, False, True]
ds_arrays.column_units({str(tmp_path / "d" / "gnss.parquet")!r})
print("pandas" in sys.modules)
"""
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=os.environ
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "False"


def test_to_numpy_handles_offsets_and_chunks():
    import pyarrow as pa

    rng = np.random.default_rng(3)
    x = rng.standard_normal(50)
    v = rng.standard_normal(50) > 0
    fx = pa.chunked_array([pa.array(x[:20]), pa.array(x[20:])]).slice(3, 40)
    fv = pa.chunked_array([pa.array(v[:13]), pa.array(v[13:])]).slice(5, 40)
    gx, gv = ds_arrays._to_numpy(fx), ds_arrays._to_numpy(fv)
    assert gx.tobytes() == x[3:43].tobytes() and gx.flags.writeable
    np.testing.assert_array_equal(gv, v[5:45])
    assert gv.dtype == np.bool_


def test_relative_paths(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ds.write_dataset("outputs/car/", _chunks(), MANIFEST)
    assert ds.load("outputs/car", verify=True).truth.shape == (sum(CHUNK_ROWS), 32)
    monkeypatch.chdir(tmp_path / "outputs" / "car")
    ds.write_dataset(".", _chunks(seed=5), {**MANIFEST, "run": 5}, force=True)
    assert ds.load(tmp_path / "outputs" / "car", verify=True).manifest["run"] == 5
    assert _leftovers(tmp_path / "outputs") == []
