"""What every export shares: its errors, the frames, time, streaming, atomic output, progress.

- **Errors.** :class:`ExportError` (and its kinds) carries one paragraph naming what is wrong and
  what to do; the command line prints it and exits with status 2.  Every check runs before
  anything is created, so a refused export writes nothing.
- **Frames.** imusim stores NED / FRD (``docs/dataset.md``); ROS (REP-103), EuRoC and KITTI use
  ENU / FLU.  The conversions are exact permutations and sign flips: v_enu = [v_e, v_n, -v_d],
  v_flu = [v_x, -v_y, -v_z], and the attitude q_flu^enu = q_ned^enu (x) q_frd^ned (x) q_flu^frd with
  q_ned^enu a half turn about (x + y) / sqrt(2) and q_flu^frd a half turn about x.
  :class:`LocalFrame` is the world frame of the exports: ENU on the tangent plane at the run's
  start point (the truth's first row), computed exactly through ECEF.
- **Time.** Stamps are absolute UTC in int64 nanoseconds, the manifest's ``time.start_time_utc``
  plus round(t 1e9) ns in integer arithmetic, as :meth:`imusim.dataset.read.Dataset.utc` computes
  them (a float of epoch nanoseconds would resolve only 256 ns).
- **Streaming.** :func:`windows` walks the IMU table row group by row group
  (:func:`imusim.dataset.arrays.iter_row_groups`) and hands each window the rows of the other tables
  up to its last epoch: memory is bounded by a row group whatever the length of the run.
- **Atomic output.** :class:`Staging` builds the export in a hidden folder beside the target and
  renames it into place when complete; it replaces only an earlier export of the same format,
  recognised by the marker file :data:`MARKER` that lists what that export wrote.  The folder is
  made, locked and swept as a dataset's partial folder is (:mod:`imusim.dataset.folders`).
- **Progress.** :class:`Progress` calls the caller's ``progress(done, total)``, or shows a tqdm
  bar on a terminal, or nothing.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import math
import os
import shutil
import sys
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..dataset import folders
from ..nav.local_frame import (  # re-exported: the format writers import them from here
    C_NED_TO_ENU,
    Q_FLU_TO_FRD,
    Q_NED_TO_ENU,
    LocalFrame,
    attitude_flu_enu,
    frd_to_flu,
    ned_to_enu,
)

__all__ = [
    "C_NED_TO_ENU",
    "MARKER",
    "Q_FLU_TO_FRD",
    "Q_NED_TO_ENU",
    "ExportDependencyError",
    "ExportError",
    "ExportExistsError",
    "LocalFrame",
    "Progress",
    "Source",
    "Staging",
    "CsvTable",
    "attitude_flu_enu",
    "check_target",
    "frd_to_flu",
    "ned_to_enu",
    "windows",
    "yaml_number",
]

#: The file each export writes into its folder: format, imusim version, the dataset exported and
#: every file written (relative paths).  ``--force`` replaces a folder only when this file says
#: it holds an export of the same format and the folder holds nothing else.
MARKER = ".imusim-export.json"
_MARKER_MAX_BYTES = 1 << 24  # a real marker of a 10-day KITTI export is ~10 MB


# --------------------------------------------------------------------------------------------
# Errors
# --------------------------------------------------------------------------------------------


class ExportError(Exception):
    """An export that cannot be made; ``str(e)`` is one paragraph saying why and what to do.

    Nothing was written when it is raised (the checks run before anything is created, and a
    failure later removes everything the export had made).
    """


class ExportExistsError(ExportError):
    """The target exists and may not be replaced (no ``force``, or not an earlier export)."""


class ExportDependencyError(ExportError, ImportError):
    """An optional package the format needs is not installed (the message names the extra)."""


# --------------------------------------------------------------------------------------------
# Frames
# --------------------------------------------------------------------------------------------

# --------------------------------------------------------------------------------------------
# The dataset being exported
# --------------------------------------------------------------------------------------------


class Source:
    """A checked dataset folder, as the format writers read it.

    Parameters
    ----------
    path : Path
        The dataset folder.
    manifest : dict
        Its manifest, as :func:`imusim.dataset.check.check_dataset` returned it.
    """

    def __init__(self, path: Path, manifest: dict):
        self.path = Path(path)
        self.manifest = manifest
        self._origin = None
        self._noise = None

    @property
    def tables(self) -> list[str]:
        """The table names the dataset holds, in file order."""
        return [f.removesuffix(".parquet") for f in self.manifest["files"]]

    def has(self, name: str) -> bool:
        return f"{name}.parquet" in self.manifest["files"]

    def rows(self, name: str) -> int:
        """The row count of a table (0 when absent)."""
        entry = self.manifest["files"].get(f"{name}.parquet")
        return int(entry["rows"]) if entry else 0

    @property
    def imu_rate_hz(self) -> float:
        return float(self.manifest.get("imu_rate_hz") or self.manifest["profile"]["imu_rate_hz"])

    @property
    def start_time(self) -> str:
        from ..core.timebase import DEFAULT_START

        return self.manifest.get("time", {}).get("start_time_utc", DEFAULT_START)

    @property
    def start_ns(self) -> int:
        """The run's start (t = 0) in UTC nanoseconds since 1970-01-01."""
        from ..core.timebase import parse_start_time

        delta = parse_start_time(self.start_time) - _dt.datetime(
            1970, 1, 1, tzinfo=_dt.timezone.utc
        )
        return ((delta.days * 86400 + delta.seconds) * 1_000_000 + delta.microseconds) * 1000

    def stamps_ns(self, t) -> np.ndarray:
        """UTC stamps [ns] (int64) of run times t [s]: start + round(t 1e9), in integers."""
        return np.int64(self.start_ns) + np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)

    def config(self, key: str):
        """The validated configuration of the profile's sensor block ``key``, or None."""
        block = self.manifest["profile"].get(key)
        if block is None:
            return None
        from ..sensors import plugin

        return plugin(key).config.model_validate(block)

    def noise(self):
        """The run's error parameters (:func:`imusim.sensors.noise.noise_model`)."""
        if self._noise is None:
            from ..sensors.noise import noise_model

            self._noise = noise_model(self.manifest)
        return self._noise

    def origin(self) -> tuple[float, float, float]:
        """lat [rad], lon [rad], alt [m] of the IMU at t = 0 (the truth's first row)."""
        if self._origin is None:
            import pyarrow.parquet as pq

            with pq.ParquetFile(self.path / "truth.parquet") as f:
                first = f.read_row_group(0, columns=["lat", "lon", "alt"]).slice(0, 1)
            self._origin = tuple(float(first.column(c)[0].as_py()) for c in ("lat", "lon", "alt"))
        return self._origin

    def local_frame(self) -> LocalFrame:
        return LocalFrame(*self.origin())


class _Cursor:
    """Reads a table forward by row group and hands out its rows up to a time."""

    def __init__(self, path: Path, name: str, columns):
        from ..dataset.arrays import iter_row_groups

        self._groups = iter_row_groups(path, name, columns)
        self._buf: dict[str, np.ndarray] | None = None
        self._empty: dict[str, np.ndarray] = {"t": np.empty(0)}
        self._done = False

    def _next(self) -> bool:
        if self._done:
            return False
        group = next(self._groups, None)
        if group is None:
            self._done = True
            return False
        self._empty = {c: a[:0] for c, a in group.items()}  # keeps the columns' dtypes
        self._buf = group
        return True

    def take_through(self, t_last: float) -> dict[str, np.ndarray]:
        """The rows with t <= t_last not handed out yet (all the rest for t_last = inf)."""
        parts = []
        while True:
            if self._buf is None and not self._next():
                break
            t = self._buf["t"]
            k = int(np.searchsorted(t, t_last, side="right"))
            if k == len(t):
                parts.append(self._buf)
                self._buf = None
                continue
            if k:
                parts.append({c: a[:k] for c, a in self._buf.items()})
                self._buf = {c: a[k:] for c, a in self._buf.items()}
            break
        if not parts:
            return dict(self._empty)
        if len(parts) == 1:
            return parts[0]
        return {c: np.concatenate([p[c] for p in parts]) for c in parts[0]}


def windows(
    source: Source, tables: Mapping[str, list[str] | None], driver: str = "imu"
) -> Iterator[dict[str, dict[str, np.ndarray]]]:
    """The dataset in windows: one per row group of ``driver``, with the other tables' rows.

    Parameters
    ----------
    source : Source
    tables : mapping of str to list of str or None
        The tables to read (absent ones are skipped) and their columns (None: all; ``t`` is
        always read).
    driver : str
        The table whose row groups define the windows (``"imu"``).

    Yields
    ------
    dict
        ``{table: {column: array}}``: the driver's row group and, of every other table, the
        rows with t after the previous window's last epoch and at or before this window's last
        epoch.  The rows of a table after the driver's last epoch (none in an imusim dataset)
        come in one more window, whose driver part is empty.
    """
    from ..dataset.arrays import iter_row_groups

    def cols(names):
        return None if names is None else list(dict.fromkeys(["t", *names]))

    others = {
        n: _Cursor(source.path, n, cols(c))
        for n, c in tables.items()
        if n != driver and source.has(n)
    }
    names = None
    for group in iter_row_groups(source.path, driver, cols(tables.get(driver))):
        names = list(group)
        t = group["t"]
        t_last = float(t[-1]) if len(t) else -math.inf
        yield {driver: group, **{n: c.take_through(t_last) for n, c in others.items()}}
    rest = {n: c.take_through(math.inf) for n, c in others.items()}
    if any(len(r["t"]) for r in rest.values()):
        yield {driver: {c: np.empty(0) for c in names or ["t"]}, **rest}


# --------------------------------------------------------------------------------------------
# Atomic output
# --------------------------------------------------------------------------------------------


def _listing(root: Path) -> tuple[set[str], list[str]]:
    """Files (relative POSIX paths) under ``root``, and entries that are neither file nor
    folder (symbolic links, sockets...), which an export never writes."""
    files: set[str] = set()
    odd: list[str] = []
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        base = Path(dirpath)
        for d in list(dirnames):
            if (base / d).is_symlink():
                odd.append((base / d).relative_to(root).as_posix())
                dirnames.remove(d)
        for f in filenames:
            p = base / f
            rel = p.relative_to(root).as_posix()
            if p.is_symlink() or not p.is_file():
                odd.append(rel)
            else:
                files.add(rel)
    return files, odd


def _names(items, limit: int = 5) -> str:
    items = sorted(items)
    shown = ", ".join(items[:limit])
    return shown + (f" and {len(items) - limit} more" if len(items) > limit else "")


def _export_mismatch(path: Path, fmt: str) -> str | None:
    """Why the folder ``path`` is not an earlier ``fmt`` export that may be replaced, or None.

    It may be replaced when it is empty, or when it holds the marker of an export of the same
    format and nothing besides the files that marker lists (fewer is fine).
    """
    try:
        if not any(os.scandir(path)):
            return None
    except OSError as exc:
        return f"its contents cannot be listed ({exc.strerror or exc})"
    marker = path / MARKER
    if not marker.is_file() or marker.is_symlink():
        return f"it is not empty and has no {MARKER} (the marker every imusim export writes)"
    try:
        if marker.stat().st_size > _MARKER_MAX_BYTES:
            return f"its {MARKER} is far too large to be an imusim export marker"
        info = json.loads(marker.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        return f"its {MARKER} cannot be read as JSON ({exc})"
    if not isinstance(info, dict) or not isinstance(info.get("files"), list):
        return f"its {MARKER} is not an imusim export marker (it lists no files)"
    if info.get("format") != fmt:
        return f"it holds an export of format {info.get('format')!r}, not {fmt!r}"
    try:
        files, odd = _listing(path)
    except OSError as exc:
        return f"its contents cannot be listed ({exc.strerror or exc})"
    if odd:
        return f"it holds links or special files the export did not write: {_names(odd)}"
    extra = files - {str(f) for f in info["files"]} - {MARKER}
    if extra:
        return f"it holds files the {fmt} export did not write: {_names(extra)}"
    return None


def check_target(out: str | os.PathLike, fmt: str, force: bool) -> Path:
    """Check that an export of format ``fmt`` may be written to ``out``; change nothing.

    Parameters
    ----------
    out : str or path-like
        The folder the export becomes.
    fmt : str
        The format's name.
    force : bool
        Allow replacing an earlier export of the same format.

    Returns
    -------
    Path

    Raises
    ------
    ExportExistsError
        ``out`` exists and ``force`` is false; or it is a file, a symbolic link or a mount
        point; or, with ``force``, it is neither empty nor exactly an earlier ``fmt`` export
        (its :data:`MARKER` names another format, or it holds files the marker does not list).
    """
    target = Path(out)
    if os.fspath(out) == "":
        raise ExportExistsError("the output path is empty; give the folder the export becomes.")
    if not os.path.lexists(target):
        ancestor = folders.existing_ancestor(target)
        if not ancestor.is_dir():
            raise ExportExistsError(
                f"{target} cannot be created: {ancestor} is a file, not a folder. Choose another "
                "output path."
            )
        return target
    if target.is_symlink():
        raise ExportExistsError(
            f"{target} already exists and is a symbolic link; it is never replaced, even with "
            "--force. Choose another output path or remove the link yourself."
        )
    if not target.is_dir():
        raise ExportExistsError(
            f"{target} already exists and is a file; an export is a folder and --force replaces "
            "only an earlier export folder, so choose another output path or remove that file "
            "yourself."
        )
    if not force:
        raise ExportExistsError(
            f"{target} already exists; pass --force to replace an earlier {fmt} export there."
        )
    if os.path.ismount(target):
        raise ExportExistsError(
            f"{target} is a mount point and is not replaced, even with --force; choose a folder "
            "inside it as the output path."
        )
    reason = _export_mismatch(target, fmt)
    if reason is not None:
        raise ExportExistsError(
            f"{target} already exists and is not an earlier imusim {fmt} export: {reason}. "
            f"--force replaces only an empty folder or one holding exactly what an earlier {fmt} "
            f"export wrote (its {MARKER} lists it), so it is left untouched; choose another "
            "output path or remove it yourself."
        )
    return target


class Staging:
    """Build an export beside its target and move it into place when complete.

    Use as a context manager: the format writes into :attr:`work` (which does not exist yet:
    the rosbags writer insists on creating its folder itself), then calls :meth:`commit`.  On
    any exception, KeyboardInterrupt and :class:`imusim.core.interrupt.Interrupted` included, the
    staging folder and the parent folders created for it are removed and the target is left as
    it was.

    Parameters
    ----------
    target : Path
        The folder the export becomes (checked with :func:`check_target`).
    fmt : str
        The format (written to the marker; ``--force`` replaces only an export of the same).
    force : bool
        Whether an earlier export of the same format may be replaced.
    guard : imusim.core.interrupt.SignalGuard, optional
        Held while the staging folder is made, while the export is moved into place and while
        a failed one is removed, so that a signal cannot cut those steps short.
    """

    def __init__(self, target: Path, fmt: str, force: bool, guard=None):
        self._hold = guard.hold if guard is not None else contextlib.nullcontext
        self.target = Path(os.path.abspath(target))
        self.fmt = fmt
        self.force = force
        self.root: Path | None = None
        self.work: Path | None = None
        self._created: list[Path] = []
        self._lock: int | None = None
        self._committed = False

    def __enter__(self) -> Staging:
        with self._hold():
            self._make()
        return self

    def _make(self) -> None:
        try:
            folders.make_parents(self.target, self._created)
            # The staging folders of exports (and the partial folders of datasets) that died.
            folders.sweep_leftovers(self.target.parent)
            self.root = folders.make_partial(self.target, folders.EXPORT)
            self._lock = folders.lock(self.root)  # this one is live: never swept
        except OSError as exc:
            self._cleanup()
            raise ExportError(
                f"{self.target}: cannot create the export's folder there "
                f"({exc.strerror or exc}); nothing was written. Choose a folder you can write to."
            ) from exc
        self.work = self.root / self.target.name

    def commit(self, info: Mapping[str, Any]) -> None:
        """Write the marker (``info`` plus the list of files) and move the export into place."""
        assert self.work is not None and self.root is not None
        if not self.work.is_dir():
            self.work.mkdir()
        files, _ = _listing(self.work)
        marker = {"format": self.fmt, **info, "files": sorted(files)}
        (self.work / MARKER).write_text(json.dumps(marker, indent=1) + "\n", encoding="utf-8")
        with self._hold():
            self._move_into_place()

    def _move_into_place(self) -> None:
        aside = None
        if os.path.lexists(self.target):
            # It may have appeared, or changed, while the export was written.
            check_target(self.target, self.fmt, self.force)
            aside = self.root / ".replaced"
            os.rename(self.target, aside)
        try:
            os.rename(self.work, self.target)
        except BaseException:
            if aside is not None:
                os.rename(aside, self.target)
            raise
        self._committed = True

    def _cleanup(self) -> None:
        if self.root is not None:
            shutil.rmtree(self.root, ignore_errors=True)
        folders.remove_created(self._created)

    def __exit__(self, exc_type, exc, tb) -> None:
        with self._hold():
            try:
                if not self._committed:
                    self._cleanup()
                elif self.root is not None:
                    # The replaced export (if any) waits in the staging folder: remove both.
                    shutil.rmtree(self.root, ignore_errors=True)
            finally:
                folders.unlock(self._lock)
                self._lock = None


# --------------------------------------------------------------------------------------------
# Progress
# --------------------------------------------------------------------------------------------


class Progress:
    """Progress of an export in IMU epochs (or rows), reported to a callback or a tqdm bar.

    Parameters
    ----------
    callback : callable or None
        ``callback(done, total)``; None shows a tqdm bar on stderr when stderr is a terminal and
        tqdm is installed, and nothing otherwise.
    total : int
        The amount of work (IMU epochs, or rows for the CSV export).
    label : str
        What the bar says.
    quiet : bool
        No bar and no callback.
    """

    def __init__(
        self,
        callback: Callable[[int, int], Any] | None,
        total: int,
        label: str,
        quiet: bool = False,
    ):
        self.total = int(total)
        self.done = 0
        self._bar = None
        self._callback = None if quiet else callback
        if self._callback is None and not quiet and _is_terminal(sys.stderr):
            try:
                from tqdm import tqdm
            except ImportError:
                tqdm = None
            if tqdm is not None:
                self._bar = tqdm(total=self.total, desc=label, unit=" rows", leave=False)

    def update(self, n: int) -> None:
        """Record ``n`` more units of work done."""
        self.done += int(n)
        if self._callback is not None:
            self._callback(self.done, self.total)
        if self._bar is not None:
            self._bar.update(int(n))

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


# --------------------------------------------------------------------------------------------
# Text tables
# --------------------------------------------------------------------------------------------


class CsvTable:
    """A delimited text file written window by window, through pyarrow's CSV writer.

    Every float64 is written in the shortest form that reads back to the same double
    (pyarrow's float-to-text cast) with a ``.`` or an exponent always in it: ``0.0``, ``-0.0``,
    ``3.0``, ``0.49``, ``1e-300``.  pyarrow alone writes an integral value as ``0``, ``-0`` or
    ``3``, and a reader that infers column types from the text (DuckDB, polars, pandas) then
    takes a float column that starts with integral values for an integer one: DuckDB turns a
    later 0.49 into 0, polars fails, pandas reads -0.0 as 0.  int64 and bool columns are written
    as such (``true`` / ``false``); a null (NaN in a nullable column) is an empty field.

    Parameters
    ----------
    path : Path
        The file to create.
    header : list of str, optional
        The first line's fields, written as given (no quoting); None for no header line.
    delimiter : str
        Field separator.
    """

    def __init__(self, path: Path, header: list[str] | None, delimiter: str = ","):
        self.path = Path(path)
        self._delimiter = delimiter
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        if header is not None:
            self._file.write((delimiter.join(header) + "\n").encode("utf-8"))
        import pyarrow.csv as pacsv

        self._options = pacsv.WriteOptions(
            include_header=False, delimiter=delimiter, quoting_style="none"
        )

    def write(self, columns: list[np.ndarray], nulls: bool = False) -> None:
        """Append rows: one array per field, all of the same length; NaN as empty if ``nulls``."""
        import pyarrow as pa
        import pyarrow.csv as pacsv

        arrays = [_text_column(np.asarray(a), nulls) for a in columns]
        table = pa.Table.from_arrays(arrays, names=[f"c{i}" for i in range(len(arrays))])
        # One write per window, each with its own schema: a float column is text in a window
        # that holds integral values and float64 (formatted by the writer) in one that holds
        # none, the same text either way.
        pacsv.write_csv(table, self._file, write_options=self._options)

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> CsvTable:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _text_column(a: np.ndarray, nulls: bool):
    """The pyarrow array a column is written from: float64 as text that always reads back as a
    float (see :class:`CsvTable`), anything else as it is."""
    import pyarrow as pa
    import pyarrow.compute as pc

    arr = pa.array(a, from_pandas=nulls)
    if a.dtype.kind != "f":
        return arr
    # Only integral values lack a '.' or an exponent: a column without any stays float64 (the
    # writer formats it as the cast would, faster); in one with some, only they are fixed.
    integral = np.isfinite(a) & (a == np.trunc(a))
    if not integral.any():
        return arr
    # Zeros, the commonest integral value (a level attitude, an ideal IMU's biases), are
    # written directly; the other integral values get '.0' unless their text has an exponent.
    zero = a == 0.0
    signs = pc.if_else(pa.array(np.signbit(a[zero])), "-0.0", "0.0")
    if zero.all():
        return signs
    text = pc.cast(arr, pa.string())  # the shortest text that reads back to the same double
    if zero.any():
        text = pc.replace_with_mask(text, pa.array(zero), signs)
    other = integral & ~zero
    if other.any():
        sub = text.take(np.flatnonzero(other))
        fixed = pc.if_else(
            pc.match_substring(sub, "e"), sub, pc.binary_join_element_wise(sub, ".0", "")
        )
        text = pc.replace_with_mask(text, pa.array(other), fixed)
    return text


def yaml_number(x: float) -> str:
    """A float as YAML reads it back exactly (``repr``; ``.inf``/``.nan`` are not expected)."""
    x = float(x)
    return repr(x) if math.isfinite(x) else ".nan"
