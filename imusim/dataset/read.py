"""Dataset folders: Parquet tables plus ``manifest.json`` (the contract is in ``docs/dataset.md``).

A dataset is a folder::

    outputs/<name>/
        truth.parquet   one row per IMU epoch: true state, ideal IMU output, true sensor errors
        imu.parquet     same epochs as truth, row for row: what the IMU outputs
        <sensor>.parquet   one row per epoch of each aiding sensor the profile has (gnss, ...)
        manifest.json   resolved profile, seed, version, start time, per-file rows / sha256 /
                        units, conventions

Everything stored is SI and radians.  This module reads them (:func:`load`, :func:`read_table`,
:func:`iter_row_groups`); :mod:`imusim.dataset.writer` writes them.  Only numpy and pyarrow are
imported
at module level; pandas is imported by :func:`load`.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..core.contract import CONVENTIONS, IMU_COLUMNS, TRUTH_COLUMNS, Table
from .writer import DatasetExistsError, _sha256, check_output, write_dataset

__all__ = [
    "CONVENTIONS",
    "IMU_COLUMNS",
    "TRUTH_COLUMNS",
    "Dataset",
    "DatasetError",
    "DatasetExistsError",
    "DatasetNotFoundError",
    "check_dataset",
    "check_output",
    "column_units",
    "iter_row_groups",
    "load",
    "read_table",
    "write_dataset",
]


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


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


@dataclass
class Dataset:
    """A dataset folder loaded into memory.

    Attributes
    ----------
    path : Path
        The dataset folder.
    manifest : dict
        Contents of ``manifest.json``.
    truth, imu : pandas.DataFrame or None
        ``truth.parquet`` and ``imu.parquet`` (None only if the manifest does not list them).
    gnss : pandas.DataFrame or None
        ``gnss.parquet``, None when the profile has no receiver.
    tables : dict of str to pandas.DataFrame
        Every other table listed in the manifest, by name (``"odometer"``, ...).
    """

    path: Path | None
    manifest: dict
    truth: Any = None
    imu: Any = None
    gnss: Any = None
    tables: dict[str, Any] = field(default_factory=dict)
    #: Rows per Parquet row group of each table (one per streamed window), so that
    #: :meth:`to_parquet` writes the same files as ``imusim generate``.
    row_groups: dict[str, list[int]] = field(default_factory=dict, repr=False)

    @classmethod
    def from_frames(cls, path, manifest: dict, frames: dict, row_groups: dict) -> Dataset:
        """A dataset of tables by name (``truth``, ``imu``, ``gnss`` get their attributes)."""
        frames = dict(frames)
        return cls(
            path=path,
            manifest=manifest,
            truth=frames.pop("truth", None),
            imu=frames.pop("imu", None),
            gnss=frames.pop("gnss", None),
            tables=frames,
            row_groups=row_groups,
        )

    def table_names(self) -> list[str]:
        """The tables, in file order: ``["truth", "imu", "gnss", ...]``."""
        named = [n for n in ("truth", "imu", "gnss") if getattr(self, n) is not None]
        return named + list(self.tables)

    def __getitem__(self, name: str):
        """A table by name: ``ds["imu"]``, ``ds["mag"]``."""
        if name in ("truth", "imu", "gnss") and getattr(self, name) is not None:
            return getattr(self, name)
        if name in self.tables:
            return self.tables[name]
        raise KeyError(f"no table {name!r}; this dataset has {', '.join(self.table_names())}")

    def utc(self, table: str = "imu"):
        """The table's epochs as a UTC :class:`pandas.DatetimeIndex` (start_time + t, exact to
        the nanosecond; no leap second inside a run)."""
        from ..core.timebase import utc_index

        return utc_index(self[table]["t"].to_numpy(), self.start_time)

    def gps_seconds(self, table: str = "imu") -> np.ndarray:
        """The table's epochs in GPS seconds since 1980-01-06T00:00:00 (start's GPS time + t)."""
        from ..core.timebase import gps_seconds

        return gps_seconds(self[table]["t"].to_numpy(), self.start_time)

    def noise(self):
        """The IMU's and the GNSS receiver's error parameters in SI, with the equivalent Kalibr
        terms (:class:`imusim.sensors.noise.NoiseModel`)."""
        from ..sensors.noise import noise_model

        return noise_model(self.manifest)

    @property
    def start_time(self) -> str:
        """The run's UTC start (``t = 0``) as ISO 8601."""
        from ..core.timebase import DEFAULT_START

        return self.manifest.get("time", {}).get("start_time_utc", DEFAULT_START)

    def to_parquet(self, path: str | os.PathLike, *, force: bool = False) -> Path:
        """Write the dataset as a folder, as ``imusim generate`` writes it.

        The tables are written as they are now (change a DataFrame and the file holds the
        change), with the same row groups, column descriptions and conventions; an unchanged
        dataset gives the same bytes as the folder it came from or, for one from
        :func:`imusim.simulate`, as ``imusim generate`` with the same arguments.
        """
        from .writer import registered_conventions, registered_tables

        known = registered_tables()
        tables = {n: known[n] for n in self.table_names() if n in known}
        chunks = []
        for name in self.table_names():
            frame = self[name]
            arrays = {c: frame[c].to_numpy() for c in frame.columns}
            sizes = self.row_groups.get(name) or [len(frame)]
            start = 0
            for size in sizes:
                chunks.append({name: {c: a[start : start + size] for c, a in arrays.items()}})
                start += size
        manifest = {k: v for k, v in self.manifest.items() if k not in ("files", "conventions")}
        conventions = self.manifest.get("conventions") or registered_conventions()
        return write_dataset(
            path, chunks, manifest, force=force, tables=tables, conventions=conventions
        )


# --------------------------------------------------------------------------------------------
# Checking
# --------------------------------------------------------------------------------------------

#: A manifest is ~15 kB; a far larger file is not one, and is not read into memory.
MAX_MANIFEST_BYTES = 16 << 20
_FILE_NAME = re.compile(r"^[a-z][a-z0-9_]*\.parquet$")
_SHA256 = re.compile(r"^[0-9a-f]{64}$")
_FORMAT = CONVENTIONS["format"]


class DatasetError(ValueError):
    """A dataset folder that is missing, damaged or not an imusim dataset.

    ``str(e)`` is one paragraph, ``"<file>: <what is wrong>"``, naming the folder, the manifest
    or the table file at fault.

    Attributes
    ----------
    path : str
        The folder or file at fault.
    reason : str
        What is wrong with it.
    """

    def __init__(self, path: str | os.PathLike, reason: str):
        self.path = os.fspath(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")

    def __str__(self) -> str:
        return f"{self.path}: {self.reason}"

    def __reduce__(self):  # picklable (a worker process can raise it)
        return (type(self), (self.path, self.reason))


class DatasetNotFoundError(DatasetError, FileNotFoundError):
    """The folder, or its ``manifest.json``, does not exist."""


def _read_manifest(path: Path) -> dict:
    """The manifest of a dataset folder, parsed and checked to be an imusim manifest."""
    if os.fspath(path) == "":
        raise DatasetNotFoundError("''", "the dataset path is empty; give a dataset folder")
    if not path.is_dir():
        if not path.exists():
            raise DatasetNotFoundError(path, "no such dataset folder")
        raise DatasetError(path, "is a file; a dataset is a folder holding manifest.json")
    mpath = path / "manifest.json"
    if not mpath.is_file():
        raise DatasetNotFoundError(
            path, "not an imusim dataset: it has no manifest.json (imusim generate writes one)"
        )
    try:
        with open(mpath, "rb") as f:
            raw = f.read(MAX_MANIFEST_BYTES + 1)
    except OSError as exc:
        raise DatasetError(mpath, f"cannot be read: {exc.strerror or exc}") from None
    if len(raw) > MAX_MANIFEST_BYTES:
        raise DatasetError(mpath, f"larger than {MAX_MANIFEST_BYTES >> 20} MiB: not a manifest")
    try:
        manifest = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise DatasetError(mpath, f"not UTF-8 text (byte {exc.start}): not a manifest") from None
    except json.JSONDecodeError as exc:
        raise DatasetError(
            mpath, f"not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})"
        ) from None
    except RecursionError:
        raise DatasetError(mpath, "not a manifest: its JSON is nested too deeply") from None
    if not isinstance(manifest, dict):
        raise DatasetError(mpath, "not an imusim manifest: the top level is not a JSON object")
    files, conv = manifest.get("files"), manifest.get("conventions")
    if not isinstance(conv, dict) or conv.get("format") != _FORMAT:
        raise DatasetError(
            mpath, f"not an imusim manifest: it has no conventions of format {_FORMAT!r}"
        )
    if not isinstance(files, dict) or not files:
        raise DatasetError(mpath, "not an imusim manifest: 'files' lists no table")
    for fname, entry in files.items():
        if not _FILE_NAME.match(fname):
            # Also keeps a hostile manifest from pointing outside the folder (../x.parquet).
            raise DatasetError(
                mpath, f"lists {fname!r}, which is not a table file name (<table>.parquet)"
            )
        rows = entry.get("rows") if isinstance(entry, dict) else None
        digest = entry.get("sha256") if isinstance(entry, dict) else None
        if isinstance(rows, bool) or not isinstance(rows, int) or rows < 0:
            raise DatasetError(mpath, f"files.{fname}.rows must be a row count, got {rows!r}")
        if not isinstance(digest, str) or not _SHA256.match(digest):
            raise DatasetError(mpath, f"files.{fname}.sha256 must be a sha256 digest")
    return manifest


def _known_tables() -> dict[str, Table]:
    from .writer import registered_tables

    return registered_tables()


def _check_columns(fpath: Path, schema: pa.Schema, table: Table) -> str | None:
    """What is wrong with a table file's columns against the contract, or None."""
    names, expected = schema.names, table.column_names
    missing = [c for c in expected if c not in names]
    extra = [c for c in names if c not in table.columns]
    if missing or extra:
        parts = []
        if missing:
            parts.append(f"column(s) {', '.join(missing)} missing")
        if extra:
            parts.append(f"unexpected column(s) {', '.join(extra)}")
        return (
            f"{' and '.join(parts)}; the contract's columns of {fpath.name} are "
            f"{', '.join(expected)}"
        )
    if names != expected:
        return f"the columns are not in the contract's order ({', '.join(expected)})"
    for fld in schema:
        want = pa.bool_() if table.columns[fld.name].bool else pa.float64()
        if fld.type != want:
            return f"column {fld.name} is of type {fld.type}; the contract says {want}"
    return None


def _check_values(f: pq.ParquetFile, table: Table, t_digest) -> str | None:
    """Stream the file by row group: finite values where required, t strictly increasing.

    NaN (a null) is allowed only in the contract's nullable columns; infinity nowhere; a bool
    column has no nulls.  ``t_digest`` is fed the bytes of ``t`` (row for row comparison of
    truth and imu without holding either).
    """
    row, last_t = 0, -math.inf
    for i in range(f.num_row_groups):
        group = f.read_row_group(i)
        for name, col in table.columns.items():
            arr = group.column(name)
            if col.bool:
                if arr.null_count:
                    return f"column {name} has {arr.null_count} null value(s); it must be set"
                continue
            values = _to_numpy(arr)
            bad = np.isinf(values) if col.nullable else ~np.isfinite(values)
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                allowed = "a finite number or null" if col.nullable else "a finite number"
                return (
                    f"column {name} holds {float(values[k])!r} at row {row + k}; it must hold "
                    f"{allowed} in every row"
                )
            if name == "t" and len(values):
                steps = np.diff(values, prepend=last_t)
                if not (steps > 0).all():
                    k = int(np.flatnonzero(~(steps > 0))[0])
                    before = values[k - 1] if k else last_t
                    return (
                        f"t is not strictly increasing at row {row + k} (t = "
                        f"{float(values[k])!r} s after {float(before)!r} s)"
                    )
                last_t = float(values[-1])
                if t_digest is not None:
                    t_digest.update(values.tobytes())
        row += group.num_rows
    return None


def _check_file(path: Path, fname: str, entry: Mapping[str, Any], table: Table, t_digest):
    """Raise DatasetError naming ``path/fname`` when it differs from its manifest entry."""
    fpath = path / fname
    if not fpath.is_file():
        raise DatasetError(fpath, "listed in the manifest but missing")
    try:
        size = fpath.stat().st_size
        digest = _sha256(fpath)
    except OSError as exc:
        raise DatasetError(fpath, f"cannot be read: {exc.strerror or exc}") from None
    changed = digest != entry["sha256"]
    # A structural reason says more than a digest; the digest is added to it when it differs.
    also = (
        "; its sha256 also differs from the manifest's: the file was changed or damaged after "
        "it was written"
        if changed
        else ""
    )
    if size == 0:
        raise DatasetError(fpath, f"is empty (0 bytes){also}")
    try:
        with pq.ParquetFile(fpath) as f:
            rows = f.metadata.num_rows
            problem = None
            if rows != entry["rows"]:
                problem = f"has {rows} rows but the manifest says {entry['rows']}"
            table = table.as_written(f.schema_arrow.names)  # written before a column was added
            problem = problem or _check_columns(fpath, f.schema_arrow, table)
            problem = problem or _check_values(f, table, t_digest)
    except (pa.ArrowException, OSError, ValueError) as exc:
        text = " ".join(str(exc).split())[:200]
        problem = f"cannot be read as a Parquet table (truncated, or not Parquet: {text})"
    if problem:
        raise DatasetError(fpath, problem + also)
    if changed:
        raise DatasetError(
            fpath,
            f"its sha256 {digest[:16]}... differs from the manifest's {entry['sha256'][:16]}...: "
            "the file was changed after it was written",
        )
    units = column_units(fpath)
    if "columns" in entry and units != entry["columns"]:
        raise DatasetError(fpath, "its column units differ from those the manifest lists")


def check_dataset(path: str | os.PathLike, require: Iterable[str] = ()) -> dict:
    """Check a dataset folder before anything is computed from it; return its manifest.

    The one checker behind ``imusim verify``, ``imusim allan`` and :func:`load`: the manifest
    parses and is an imusim manifest; every file it lists is present, with the listed row count
    and sha256; its columns are those the contract lists for its table, in order, of the
    contract's types; every value is finite (NaN or null only in nullable columns); ``t`` is
    strictly increasing; ``truth`` and ``imu`` hold the same epochs row for row; the fields the
    commands read (profile, rates, start time ...) are valid and agree with the tables
    (:func:`imusim.dataset.manifest.check_fields`).  Reads every
    file once for the digest and once, row group by row group, for the values (memory stays
    bounded).

    Parameters
    ----------
    path : str or path-like
        The dataset folder.
    require : iterable of str, optional
        Tables that must be listed (e.g. ``("truth", "imu")``).

    Returns
    -------
    dict
        The manifest.

    Raises
    ------
    DatasetNotFoundError
        The folder or its manifest.json does not exist (also a FileNotFoundError).
    DatasetError
        Anything else, naming the file and what is wrong with it.
    """
    path = Path(path)
    manifest = _read_manifest(path)
    mpath = path / "manifest.json"
    files = manifest["files"]
    known = _known_tables()
    for name in require:
        if f"{name}.parquet" not in files:
            raise DatasetError(mpath, f"lists no {name}.parquet; this command needs it")
    t_digests: dict[str, Any] = {}
    for fname, entry in files.items():
        name = fname.removesuffix(".parquet")
        table = known.get(name)
        if table is None:
            raise DatasetError(
                mpath,
                f"lists {fname}, which is not a table of the dataset contract (known tables: "
                f"{', '.join(known)})",
            )
        digest = hashlib.sha256() if name in ("truth", "imu") else None
        _check_file(path, fname, entry, table, digest)
        if digest is not None:
            t_digests[name] = digest.digest()
    if len(t_digests) == 2:
        rows = {n: files[f"{n}.parquet"]["rows"] for n in ("truth", "imu")}
        if rows["truth"] != rows["imu"]:
            raise DatasetError(
                path / "imu.parquet",
                f"has {rows['imu']} rows and truth.parquet {rows['truth']}; the two tables must "
                "hold the same epochs row for row",
            )
        if t_digests["truth"] != t_digests["imu"]:
            raise DatasetError(
                path / "imu.parquet",
                "its t differs from truth.parquet's; the two tables must hold the same epochs "
                "row for row",
            )
    from .manifest import FieldError, check_fields

    try:
        check_fields(path, manifest)  # the manifest's other fields, now the tables are sound
    except FieldError as exc:
        raise DatasetError(exc.path, exc.reason) from None
    return manifest


def load(path: str | os.PathLike, verify: bool = True) -> Dataset:
    """Load a dataset folder.

    Parameters
    ----------
    path : str or path-like
        The dataset folder (containing ``manifest.json``).
    verify : bool, optional
        Check the dataset first with :func:`check_dataset` (sha256 and row count of every file
        against the manifest, the contract's columns and types, finite values, increasing
        ``t``); default True.  ``verify=False`` is the explicit opt-out: the files are read as
        they are.

    Returns
    -------
    Dataset
        With ``truth``, ``imu``, ``gnss`` (None when absent) and any other tables as pandas
        DataFrames (float64 columns in SI units and radians; ``gnss.valid`` bool).

    Raises
    ------
    DatasetNotFoundError
        If ``path`` or its ``manifest.json`` does not exist (a FileNotFoundError too).
    DatasetError
        With ``verify``, naming the file that is missing, damaged or differs from the manifest
        or the contract (a ValueError); also without it for a manifest that is not one.
    """
    import pandas  # noqa: F401 - fail here, not inside pyarrow, if pandas is missing

    path = Path(path)
    manifest = check_dataset(path) if verify else _read_manifest(path)
    frames: dict[str, Any] = {}
    row_groups: dict[str, list[int]] = {}
    for fname in manifest["files"]:
        if not fname.endswith(".parquet"):
            continue
        with pq.ParquetFile(path / fname) as f:
            table = f.read()
            sizes = [f.metadata.row_group(i).num_rows for i in range(f.num_row_groups)]
        name = fname[: -len(".parquet")]
        frames[name] = table.to_pandas(split_blocks=True)
        row_groups[name] = sizes
    return Dataset.from_frames(path, manifest, frames, row_groups)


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
