"""Reading and checking a user's recorded trajectory file: bounded, located, one error type.

:mod:`imusim.motion.recorded.fit` turns samples into a truth; this module is everything before that
which
touches the user's file.  Every file is opened through :func:`imusim.core.userfiles.read_bounded`
(a regular file of at most :data:`MAX_TRAJECTORY_BYTES`, never a FIFO or a device, so no read
hangs or exhausts the machine); every parser keeps, for each sample, the 1-based line (text) or
row (Parquet) where the user sees it; :func:`imusim.motion.recorded.checks.validate` (re-exported
here) is the one check after parsing, shared by
all formats (shape, finiteness, strictly increasing time, physical ranges, unit quaternions,
gaps and jumps); and every problem is one :class:`RecordedFileError`, which the profile turns
into the one-paragraph :class:`imusim.core.messages.ProfileError` naming the file, the key and the
line.

Units are never guessed: a unit the file states (a Parquet field's ``unit`` metadata, as in an
imusim ``truth.parquet``; a CSV header ``lat [rad]``, as ``imusim export csv`` writes) is used,
else the profile's ``angle_unit`` / ``time_unit`` (or the format's, ``imusim``: radians and
seconds).  When the file states one unit and the profile explicitly another, the file is
refused with both named.
"""

from __future__ import annotations

import csv
import io
import math
import re
from pathlib import Path

import numpy as np

from ...core.userfiles import UserFileError, read_bounded
from .checks import ANGLES, MIN_SAMPLES, QUAT, Located, RecordedFileError, first_index, validate

__all__ = [
    "MAX_OXTS_FILES",
    "MAX_TRAJECTORY_BYTES",
    "Located",
    "RecordedFileError",
    "Table",
    "read_euroc",
    "read_kitti",
    "read_table",
    "table_samples",
    "validate",
]

#: Largest trajectory file read [bytes]: 256 MiB, some 3 million CSV rows of time, position and
#: quaternion (a day at 30 Hz) -- far more than a spline fit of one run needs.
MAX_TRAJECTORY_BYTES = 256 * 2**20
#: Largest Parquet content once decompressed [bytes]: a small file cannot unpack into more.
MAX_PARQUET_UNPACKED_BYTES = 1024 * 2**20
#: Largest KITTI OxTS data file [bytes] (one line of 30 numbers is ~300 bytes).
MAX_OXTS_FILE_BYTES = 64 * 2**10
#: Most KITTI OxTS data files read: 27 hours at KITTI's 10 Hz.
MAX_OXTS_FILES = 1_000_000

_ANGLE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}
_TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
_UNIT_WORDS = {"degrees": "deg", "degree": "deg", "radians": "rad", "radian": "rad", "sec": "s"}
_HEADER_UNIT = re.compile(r"^(.*?)\s*\[([^\[\]]*)\]$")


def _read(path: Path, limit=MAX_TRAJECTORY_BYTES) -> bytes:
    try:
        return read_bounded(path, limit)
    except UserFileError as exc:
        raise RecordedFileError(f"{exc}", path) from None


def _text(raw: bytes, path: Path) -> str:
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        hint = " (it starts like a Parquet file: set format: parquet)" * raw.startswith(b"PAR1")
        raise RecordedFileError(
            f"is not UTF-8 text (byte {exc.start + 1:,}){hint}; a CSV file is text",
            path,
            f"line {line}",
        ) from None


def _csv_rows(text: str, path: Path, comments=False):
    """Header and data rows of a comma-separated text, with each data row's 1-based line.

    Blank lines are skipped; with ``comments``, lines starting with ``#`` are too, the first of
    them before any data being the header (EuRoC's ``#timestamp,...``).
    """
    header, rows, lines = None, [], []
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        for fields in reader:
            if not fields or all(not f.strip() for f in fields):
                continue
            first = fields[0].lstrip()
            if header is None and not rows and (not comments or first.startswith("#")):
                header = [f.strip().lstrip("#").strip() for f in fields]
            elif not (comments and first.startswith("#")):
                rows.append(fields)
                lines.append(reader.line_num)
    except csv.Error as exc:
        raise RecordedFileError(
            f"is not a readable CSV ({exc})", path, f"line {reader.line_num + 1}"
        ) from None
    return header, rows, np.array(lines, dtype=np.int64)


def _floats(cells, where: Located, name: str, integer=False):
    """A column of text cells as float64, naming the first cell that is no number.

    With ``integer``, int64 if every cell is an integer of magnitude below 2**62 (so that
    differences cannot overflow), else None.
    """
    arr = np.array(cells, dtype=np.str_)
    if integer:
        try:
            out = arr.astype(np.int64)
        except (ValueError, OverflowError):
            return None
        return out if out.size == 0 or np.abs(out).max() < 2**62 else None
    try:
        return arr.astype(np.float64)
    except (ValueError, OverflowError):
        pass
    out = np.empty(len(cells))
    for i, c in enumerate(cells):  # only on the error path: find the first bad cell
        try:
            out[i] = float(c)
        except (ValueError, OverflowError):
            raise where.error(i, f"{name} is {c.strip()[:40]!r}, not a number") from None
    return out


class Table:
    """The columns of a CSV or Parquet file: names, the units the file states, numbers on demand.

    ``column(name)`` converts one column (only the columns used are converted, so another
    column may hold text); a cell that is not a number is refused at its line or row.
    """

    def __init__(self, file, names, units, where, getter):
        self.file, self.names, self.units, self.where = file, names, units, where
        self._get = getter

    def column(self, name: str) -> np.ndarray:
        return self._get(name, False)

    def integers(self, name: str) -> np.ndarray | None:
        """The column as int64 if every cell is an integer below 2**62, else None (so that ns
        stamps since 1970 are differenced exactly)."""
        return self._get(name, True)


def _unique(names, path):
    seen = {}
    for j, n in enumerate(names):
        if n in seen:
            raise RecordedFileError(
                f"the column {n!r} appears twice (columns {seen[n] + 1} and {j + 1}); name "
                "each column once",
                path,
            )
        seen[n] = j


def _unit_of(text):
    u = text.strip()
    return _UNIT_WORDS.get(u.lower(), u) if u else None


def _csv_table(path: Path, raw: bytes) -> Table:
    header, rows, lines = _csv_rows(_text(raw, path), path)
    if header is None:
        raise RecordedFileError("is empty; a CSV needs a header line and data lines", path)
    names, units = [], {}
    for h in header:
        m = _HEADER_UNIT.match(h)
        name = m.group(1).strip() if m else h
        names.append(name)
        if m:
            units[name] = _unit_of(m.group(2))
    _unique(names, path)
    where = Located(path, "line", lines)
    for i, r in enumerate(rows):
        if len(r) != len(names):
            raise where.error(
                i, f"{len(r)} fields, but the header (line 1) names {len(names)} columns"
            )

    def get(name, integer):
        j = names.index(name)
        return _floats([r[j] for r in rows], where, name, integer)

    return Table(path, names, units, where, get)


def _parquet_table(path: Path, raw: bytes) -> Table:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        pf = pq.ParquetFile(pa.BufferReader(raw))
        meta = pf.metadata
        unpacked = sum(meta.row_group(i).total_byte_size for i in range(meta.num_row_groups))
        schema = pf.schema_arrow
    except Exception as exc:  # pyarrow's errors on a damaged file are not one closed set
        raise RecordedFileError(
            f"is not a readable Parquet file ({str(exc).splitlines()[0][:160]})", path
        ) from None
    if unpacked > MAX_PARQUET_UNPACKED_BYTES:
        raise RecordedFileError(
            f"unpacks to {unpacked:,} bytes, more than the {MAX_PARQUET_UNPACKED_BYTES:,} read "
            "at most",
            path,
        )
    names = list(schema.names)
    _unique(names, path)
    units = {}
    for field in schema:
        u = (field.metadata or {}).get(b"unit")
        if u is not None:
            units[field.name] = _unit_of(u.decode("utf-8", "replace"))
    where = Located(path, "row", np.arange(1, meta.num_rows + 1, dtype=np.int64))

    def get(name, integer):
        ftype = schema.field(name).type
        if not (pa.types.is_integer(ftype) or pa.types.is_floating(ftype)):
            raise RecordedFileError(f"the column {name!r} holds {ftype}, not numbers", path)
        if integer and not pa.types.is_integer(ftype):
            return None
        try:
            col = pf.read(columns=[name]).column(0)
        except Exception as exc:  # a damaged page: the same as a damaged footer
            raise RecordedFileError(
                f"is not a readable Parquet file ({str(exc).splitlines()[0][:160]})", path
            ) from None
        if len(col) != meta.num_rows:
            raise RecordedFileError(f"the column {name!r} has {len(col)} rows", path)
        if col.null_count:
            i = int(np.nonzero(col.is_null().to_numpy(zero_copy_only=False))[0][0])
            raise where.error(i, f"{name} is empty (null), not a number")
        values = col.to_numpy()
        if integer:
            big = values.size and np.abs(values.astype(np.float64)).max() >= 2**62
            return None if big else values.astype(np.int64)
        return values.astype(np.float64)

    return Table(path, names, units, where, get)


def read_table(path: Path, fmt: str) -> Table:
    """The CSV or Parquet table of ``path`` (``fmt``: csv, parquet, imusim or auto).

    ``auto`` and ``imusim`` read a file that starts with Parquet's magic bytes, or is named
    ``.parquet``, as Parquet, anything else as CSV; ``csv`` and ``parquet`` are taken as said.
    """
    raw = _read(path)
    parquet = fmt == "parquet" or (
        fmt in ("auto", "imusim") and (raw.startswith(b"PAR1") or path.suffix == ".parquet")
    )
    return _parquet_table(path, raw) if parquet else _csv_table(path, raw)


def _angle_unit(table: Table, spec, fmt, name):
    """The unit of angle column ``name``: the file's if it states one, else the profile's."""
    said = spec.angle_unit is not None
    default = spec.angle_unit or ("rad" if fmt == "imusim" else "deg")
    stated = table.units.get(name)
    if stated is None:
        return _ANGLE_UNITS[default]
    if stated not in _ANGLE_UNITS:
        raise RecordedFileError(
            f"the column {name!r} states the unit {stated!r}; an angle is in deg or rad",
            table.file,
        )
    if (said or fmt == "imusim") and stated != default:
        given = f"angle_unit: {default}" if said else "format: imusim (radians)"
        raise RecordedFileError(
            f"the file states the column {name!r} in {stated}, but the profile says {given}; "
            f"remove the profile's setting or correct the file",
            table.file,
            key="trajectory.angle_unit" if said else "trajectory.format",
        )
    return _ANGLE_UNITS[stated]


def _time_scale(table: Table, spec, fmt, name):
    said = spec.time_unit is not None
    stated = table.units.get(name)
    if stated is None:
        return _TIME_UNITS[spec.time_unit or "s"]
    if stated not in _TIME_UNITS:
        raise RecordedFileError(
            f"the column {name!r} states the unit {stated!r}; time is in s, ms, us or ns",
            table.file,
        )
    if said and stated != spec.time_unit:
        raise RecordedFileError(
            f"the file states the column {name!r} in {stated}, but the profile says "
            f"time_unit: {spec.time_unit}; remove the profile's setting or correct the file",
            table.file,
            key="trajectory.time_unit",
        )
    return _TIME_UNITS[stated]


def table_samples(table: Table, spec, fmt):
    """Samples in imusim units from a table, with the profile's column mapping.

    Returns ``(samples, located)``: t [s from the first sample], lat, lon [rad], alt [m], and
    q_w..q_z (if all four columns are there) or roll, pitch, yaw [rad] (if all three are).
    """
    if fmt == "imusim" and spec.angle_unit not in (None, "rad"):
        raise RecordedFileError(
            f"format imusim is a truth table in radians, but angle_unit: {spec.angle_unit} "
            "is given; remove one of them",
            table.file,
            key="trajectory.angle_unit",
        )
    for key, col in spec.columns.items():
        if col not in table.names:
            raise RecordedFileError(
                f"the file has no column {col!r} (columns: {', '.join(table.names) or 'none'})",
                table.file,
                key=f"trajectory.columns.{key}",
            )
    names = {k: spec.columns.get(k, k) for k in ("t", "lat", "lon", "alt", *ANGLES, *QUAT)}
    for key in ("t", "lat", "lon", "alt"):
        if names[key] not in table.names:
            raise RecordedFileError(
                f"the file has no column {names[key]!r} for {key} (columns: "
                f"{', '.join(table.names) or 'none'}); map it with columns: {{{key}: <name>}}",
                table.file,
                key=f"trajectory.columns.{key}",
            )
    if len(table.where.numbers) == 0:
        raise RecordedFileError(
            f"has no data {table.where.label}s, only the column names; a recorded trajectory "
            f"needs at least {MIN_SAMPLES} samples",
            table.file,
        )
    scale = _time_scale(table, spec, fmt, names["t"])
    exact = table.integers(names["t"])
    if exact is not None:  # integer stamps (ns since 1970) differenced exactly
        t = (exact - exact[0]).astype(np.float64) * scale
    else:
        with np.errstate(over="ignore", invalid="ignore"):
            t = table.column(names["t"]) * scale
            t = t - t[0]
    out = {"t": t}
    for key in ("lat", "lon"):
        out[key] = table.column(names[key]) * _angle_unit(table, spec, fmt, names[key])
    out["alt"] = table.column(names["alt"])
    read_as = {"deg" if _angle_unit(table, spec, fmt, names["lat"]) != 1.0 else "rad"}
    if all(names[k] in table.names for k in QUAT):
        out.update({k: table.column(names[k]) for k in QUAT})
    elif all(names[k] in table.names for k in ANGLES):
        out.update(
            {k: table.column(names[k]) * _angle_unit(table, spec, fmt, names[k]) for k in ANGLES}
        )
        read_as |= {
            "deg" if _angle_unit(table, spec, fmt, names[k]) != 1.0 else "rad" for k in ANGLES
        }
    units = " and ".join(sorted(read_as))
    table.where.angles = (
        f"the file's angles were read as {units}; angle_unit or the file's unit says which"
    )
    return out, table.where


def read_euroc(path: Path):
    """A EuRoC ground-truth CSV: ``(d, ns, located)``, d the first 8 columns as float64 (ns
    stamp, p_RS_R x, y, z [m], q_RS w, x, y, z), ns the stamps as int64 [ns]."""
    _, rows, lines = _csv_rows(_text(_read(path), path), path, comments=True)
    where = Located(path, "line", lines)
    if not rows:
        raise RecordedFileError(
            "has no data lines; a EuRoC ground truth has lines of a ns stamp, p_RS_R x y z "
            "[m] and q_RS w x y z",
            path,
        )
    for i, r in enumerate(rows):
        if len(r) < 8:
            raise where.error(
                i,
                f"{len(r)} fields; a EuRoC ground truth line has at least 8 (a ns stamp, "
                "p_RS_R x y z [m], q_RS w x y z)",
            )
    ns = _floats([r[0] for r in rows], where, "the ns stamp", integer=True)
    if ns is None:
        stamps = _floats([r[0] for r in rows], where, "the ns stamp")
        i = first_index(~((stamps == np.round(stamps)) & (np.abs(stamps) < 2**62)))
        raise where.error(
            0 if i is None else i, "the ns stamp is not an integer below 2**62 nanoseconds"
        )
    d = np.stack([_floats([r[j] for r in rows], where, f"column {j + 1}") for j in range(8)], -1)
    _all_finite(d, where, ("the ns stamp", "p_x", "p_y", "p_z", "q_w", "q_x", "q_y", "q_z"))
    return d, ns, where


def _all_finite(d, where: Located, names):
    """Refuse a value that is not finite before a format's conversion computes with it."""
    bad = np.argwhere(~np.isfinite(d))
    if bad.size:
        i, j = (int(x) for x in bad[0])
        raise where.error(i, f"{names[j]} is not a finite number ({d[i, j]})")


def read_kitti(root: Path):
    """A KITTI raw OxTS folder (``timestamps.txt``, ``data/*.txt``): ``(ns, d, located)``, ns
    the stamps [ns from the first], d the first 6 numbers of each data file (lat, lon [deg],
    alt [m], roll, pitch, yaw [rad], KITTI's axes)."""
    stamps_path = root / "timestamps.txt"
    if not (root.is_dir() and (stamps_path.exists() or stamps_path.is_symlink())):
        raise RecordedFileError(
            "is not a KITTI raw OxTS folder: it has no timestamps.txt (nor an oxts/ folder with "
            "one) beside data/*.txt",
            root,
        )
    text = _text(_read(stamps_path), stamps_path)
    stamps, lines = [], []
    for n, s in enumerate(text.splitlines(), 1):
        if s.strip():
            stamps.append(s.strip())
            lines.append(n)
    if not stamps:
        raise RecordedFileError(
            "is empty; a KITTI timestamps.txt has one 'YYYY-MM-DD HH:MM:SS.fffffffff' a line",
            stamps_path,
        )
    try:
        files = sorted(p for p in (root / "data").iterdir() if p.suffix == ".txt")
    except OSError as exc:
        raise RecordedFileError(
            f"cannot be listed ({exc.strerror or exc}); a KITTI OxTS folder has data/*.txt",
            root / "data",
        ) from None
    if len(files) > MAX_OXTS_FILES:
        raise RecordedFileError(
            f"holds {len(files):,} files, more than the {MAX_OXTS_FILES:,} read at most",
            root / "data",
        )
    if len(files) != len(stamps):
        raise RecordedFileError(
            f"{len(stamps)} timestamps but {len(files)} OxTS data files in data/; each stamp "
            "needs its data file",
            stamps_path,
        )
    names = [f"data/{p.name}" for p in files]
    where = Located(stamps_path, "line", np.array(lines, np.int64), names)
    iso = [s.replace(" ", "T")[:29] for s in stamps]
    try:
        t = np.array(iso, dtype="datetime64[ns]")
    except ValueError:
        for i, s in enumerate(iso):  # only on the error path: find the bad line
            try:
                np.datetime64(s, "ns")
            except ValueError:
                raise where.error(
                    i, f"{stamps[i][:40]!r} is not a 'YYYY-MM-DD HH:MM:SS.fffffffff' time"
                ) from None
        raise
    if np.any(np.isnat(t)):
        raise where.error(int(np.nonzero(np.isnat(t))[0][0]), "the time is NaT, not a time")
    d = np.empty((len(files), 6))
    for i, p in enumerate(files):
        vals = _text(_read(p, MAX_OXTS_FILE_BYTES), p).split()[:6]
        d[i, : len(vals)] = _floats(vals, Located(p, "line", np.ones(6, np.int64)), "a value")
        if len(vals) < 6:
            raise RecordedFileError(
                f"{len(vals)} numbers; an OxTS line starts with lat lon alt roll pitch yaw", p
            )
    _all_finite(d, where, ("lat", "lon", "alt", "roll", "pitch", "yaw"))
    return (t - t[0]).astype(np.int64), d, where
