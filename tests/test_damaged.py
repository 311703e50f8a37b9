"""Damaged datasets: every command that reads a dataset refuses them, naming the file and why.

One small dataset (a short car run at 20 Hz with a GNSS receiver and an outage, so that the
nullable GNSS columns hold nulls) is generated once; each test copies it, damages the copy one
way and runs ``imusim verify``, ``imusim allan`` (plain and ``--errors``), ``imusim.load`` and
``imusim.dataset.load`` on it: exit status 2 or a :class:`~imusim.dataset.check.DatasetError`, one
paragraph naming the file and the reason, no traceback, and the damaged folder left as it was.
All of them go through :func:`imusim.dataset.check.check_dataset`.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

import imusim
from imusim import dataset
from imusim.cli import main
from imusim.pipeline import generate

PROFILE = """\
vehicle: car
imu_rate_hz: 20
initial: {lat_deg: 32.0, lon_deg: 34.8, alt_m: 10}
segments:
  - hold: {duration_s: 2}
  - accelerate: {to_speed_mps: 10, accel_mps2: 2}
  - straight: {duration_s: 3}
gnss:
  outages: [{start_s: 3, end_s: 5}]
"""


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    folder = tmp_path_factory.mktemp("damaged")
    (folder / "small.yaml").write_text(PROFILE)
    out = generate(folder / "small.yaml", folder / "small", imu_grade="consumer")
    assert dataset.load(out).gnss["lat"].isna().any(), "the outage gives nulls"
    return out


# --------------------------------------------------------------------------------------------
# Damages: each changes a copy of the dataset and says what the message must name.


def _read(path: Path) -> pa.Table:
    with pq.ParquetFile(path) as f:
        return f.read()


def _rewrite(path: Path, change) -> None:
    """Rewrite a table file with ``change(columns) -> columns`` applied (schema metadata kept)."""
    table = _read(path)
    cols = {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}
    cols = change(cols)
    fields = {f.name: f for f in table.schema}
    schema = pa.schema(
        [fields.get(n, pa.field(n, pa.float64())) for n in cols], metadata=table.schema.metadata
    )
    new = pa.table({n: pa.array(v, type=schema.field(n).type) for n, v in cols.items()}, schema)
    pq.write_table(new, path, compression="none")


def _update_manifest(folder: Path, *names: str) -> None:
    """Make the manifest agree with the files again (a damage that hides its traces)."""
    mpath = folder / "manifest.json"
    m = json.loads(mpath.read_text())
    for name in names:
        f = folder / f"{name}.parquet"
        m["files"][f"{name}.parquet"]["sha256"] = hashlib.sha256(f.read_bytes()).hexdigest()
        m["files"][f"{name}.parquet"]["rows"] = pq.ParquetFile(f).metadata.num_rows
    mpath.write_text(json.dumps(m))


def _set(column: str, row: int, value: float):
    def change(cols):
        cols[column] = cols[column].copy()
        cols[column][row] = value
        return cols

    return change


def truncated(d):
    data = (d / "imu.parquet").read_bytes()
    (d / "imu.parquet").write_bytes(data[: len(data) // 2])
    return "imu.parquet", "cannot be read as a Parquet table"


def empty(d):
    (d / "imu.parquet").write_bytes(b"")
    return "imu.parquet", "is empty"


def not_parquet(d):
    (d / "truth.parquet").write_bytes(b"t,lat,lon\n0,1,2\n" * 200)
    return "truth.parquet", "cannot be read as a Parquet table"


def removed_column(d):
    _rewrite(d / "imu.parquet", lambda c: {k: v for k, v in c.items() if k != "dtheta_z"})
    return "imu.parquet", "dtheta_z missing"


def renamed_column(d):
    _rewrite(d / "imu.parquet", lambda c: {("time" if k == "t" else k): v for k, v in c.items()})
    return "imu.parquet", "unexpected column(s) time"


def nan_injected(d):
    _rewrite(d / "imu.parquet", _set("f_x", 5, np.nan))
    return "imu.parquet", "column f_x holds nan at row 5"


def inf_injected(d):
    _rewrite(d / "truth.parquet", _set("lat", 3, np.inf))
    return "truth.parquet", "column lat holds inf at row 3"


def nan_hidden(d):
    # The manifest rewritten to match: the values are checked, not only the digests.
    _rewrite(d / "imu.parquet", _set("dtheta_z", 7, np.nan))
    _update_manifest(d, "imu")
    return "imu.parquet", "column dtheta_z holds nan at row 7"


def inf_in_a_nullable_column(d):
    _rewrite(d / "gnss.parquet", _set("lat", 1, -np.inf))
    _update_manifest(d, "gnss")
    return "gnss.parquet", "column lat holds -inf at row 1"


def hash_mismatch(d):
    def nudge(cols):
        cols["f_x"] = cols["f_x"].copy()
        cols["f_x"][10] = np.nextafter(cols["f_x"][10], np.inf)
        return cols

    _rewrite(d / "imu.parquet", nudge)
    return "imu.parquet", "sha256"


def shuffled_rows(d):
    order = np.random.default_rng(1).permutation(
        pq.ParquetFile(d / "imu.parquet").metadata.num_rows
    )
    _rewrite(d / "imu.parquet", lambda c: {k: v[order] for k, v in c.items()})
    _update_manifest(d, "imu")
    return "imu.parquet", "t is not strictly increasing"


def unequal_rows(d):
    # truth shortened and the manifest made to agree: imu and truth no longer match row for row
    _rewrite(d / "truth.parquet", lambda c: {k: v[:-3] for k, v in c.items()})
    _update_manifest(d, "truth")
    return "imu.parquet", "truth.parquet 218"


def shifted_times(d):
    # the same rows, but imu's epochs are not truth's
    _rewrite(d / "imu.parquet", lambda c: {**c, "t": c["t"] + 1e-3})
    _update_manifest(d, "imu")
    return "imu.parquet", "its t differs from truth.parquet's"


def missing_file(d):
    (d / "gnss.parquet").unlink()
    return "gnss.parquet", "listed in the manifest but missing"


def manifest_not_json(d):
    (d / "manifest.json").write_text('{"files": {"truth.parquet": ')
    return "manifest.json", "not valid JSON"


def manifest_not_imusim(d):
    (d / "manifest.json").write_text(json.dumps({"hello": "world"}))
    return "manifest.json", "not an imusim manifest"


def manifest_points_outside(d):
    m = json.loads((d / "manifest.json").read_text())
    m["files"]["../small.yaml"] = m["files"].pop("gnss.parquet")
    (d / "manifest.json").write_text(json.dumps(m))
    return "manifest.json", "not a table file name"


DAMAGES = [
    truncated,
    empty,
    not_parquet,
    removed_column,
    renamed_column,
    nan_injected,
    inf_injected,
    nan_hidden,
    inf_in_a_nullable_column,
    hash_mismatch,
    shuffled_rows,
    unequal_rows,
    shifted_times,
    missing_file,
    manifest_not_json,
    manifest_not_imusim,
    manifest_points_outside,
]


def _snapshot(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.fixture(params=DAMAGES, ids=[d.__name__ for d in DAMAGES])
def damaged(request, pristine, tmp_path):
    folder = tmp_path / "small"
    shutil.copytree(pristine, folder)
    shutil.copy(pristine.parent / "small.yaml", tmp_path / "small.yaml")
    fname, reason = request.param(folder)
    return folder, fname, reason


COMMANDS = [("verify",), ("verify", "--json"), ("allan",), ("allan", "--errors", "--json")]


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_commands_refuse_a_damaged_dataset(damaged, command):
    folder, fname, reason = damaged
    before = _snapshot(folder)
    r = CliRunner().invoke(main, [command[0], str(folder), *command[1:]])
    assert r.exit_code == 2, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    assert r.stdout == "" and "Traceback" not in r.output
    err = r.stderr
    assert err.startswith(f"error: {folder}") and err.count("\n") == 1, err
    assert fname in err and reason in err, err
    assert _snapshot(folder) == before


@pytest.mark.parametrize("loader", [imusim.load, dataset.load], ids=["imusim.load", "dataset.load"])
def test_load_refuses_a_damaged_dataset(damaged, loader):
    folder, fname, reason = damaged
    before = _snapshot(folder)
    with pytest.raises(dataset.DatasetError) as info:
        loader(folder)
    text = str(info.value)
    assert text.startswith(str(folder)) and "\n" not in text
    assert fname in text and reason in text, text
    assert info.value.path.endswith(fname)
    assert _snapshot(folder) == before


def test_the_pristine_dataset_passes_every_command(pristine):
    for command in COMMANDS:
        r = CliRunner().invoke(main, [command[0], str(pristine), *command[1:]])
        assert r.exit_code == 0, r.output
    ds = imusim.load(pristine)
    assert ds.gnss["lat"].isna().any() and len(ds.imu) == len(ds.truth)
    assert dataset.check_dataset(pristine, require=("truth", "imu", "gnss"))["seed"] == 0


def test_verify_false_is_the_explicit_opt_out(pristine, tmp_path):
    folder = tmp_path / "small"
    shutil.copytree(pristine, folder)
    hash_mismatch(folder)
    with pytest.raises(dataset.DatasetError, match="sha256"):
        dataset.load(folder)
    assert len(dataset.load(folder, verify=False).imu) == len(imusim.load(pristine).imu)


def test_allan_takes_dt_from_t_and_refuses_a_non_uniform_t(pristine, tmp_path):
    folder = tmp_path / "small"
    shutil.copytree(pristine, folder)
    m = json.loads((folder / "manifest.json").read_text())
    good = json.dumps(m)
    m["imu_rate_hz"] = 1000.0  # a wrong rate in the manifest is refused (imusim.dataset.manifest)
    (folder / "manifest.json").write_text(json.dumps(m))
    r = CliRunner().invoke(main, ["allan", str(folder), "--json"])
    assert r.exit_code == 2 and "imu_rate_hz" in r.stderr, r.output
    (folder / "manifest.json").write_text(good)
    r = CliRunner().invoke(main, ["allan", str(folder), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["dt_s"] == pytest.approx(0.05, rel=1e-12)

    def jitter(cols):
        cols["t"] = cols["t"].copy()
        cols["t"][50] += 0.01  # still increasing, no longer uniform
        return cols

    _rewrite(folder / "imu.parquet", jitter)
    _rewrite(folder / "truth.parquet", jitter)
    _update_manifest(folder, "imu", "truth")
    r = CliRunner().invoke(main, ["allan", str(folder)])
    assert r.exit_code == 2 and "t is not uniformly spaced" in r.stderr, r.output
    assert "imu.parquet" in r.stderr and r.stderr.count("\n") == 1
