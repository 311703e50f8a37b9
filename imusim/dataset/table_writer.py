"""Writing one table of a dataset: a Parquet file, one row group per chunk, and its sha256.

The codec settings (:data:`COMPRESSIONS`, :func:`parquet_options`, measured on the target
machine), the columns turned into Arrow arrays without pandas, the file's schema with the
``unit``, ``description`` and ``frame`` of every field and the ``imusim`` key (a JSON statement
of the table, the version, the conventions and the units), and the sha256 computed as the bytes
are written.  Each table is written by its own background thread behind a queue of
:data:`_QUEUE_SIZE` chunks, or in the caller's thread; :func:`imusim.dataset.writer.write_dataset`
hands every table of the dataset its chunks and assembles the folder and its manifest.

Only numpy and pyarrow are imported at module level.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import queue
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..core.contract import Table
from .folders import write_error

__all__ = [
    "COMPRESSIONS",
    "DEFAULT_COMPRESSION",
    "PARQUET_WRITE_OPTIONS",
    "parquet_options",
]

# --------------------------------------------------------------------------------------------
# Writer settings
# --------------------------------------------------------------------------------------------

# Measured on the 2-core target machine, pyarrow 26, 360,001 rows x 32 float64 columns written in
# 10 row groups, best of 7, page cache (disk and tmpfs alike):
#
#   compression   random data         smooth sin data     truth-like (lat ~ const, 6 zero cols)
#   none          121 ms  92.2 MB     123 ms  92.2 MB     124 ms  92.2 MB
#   snappy        129 ms  92.2 MB     126 ms  92.2 MB     208 ms  57.1 MB
#   lz4           129 ms  92.6 MB     132 ms  92.6 MB     211 ms  56.6 MB
#   zstd(1)       219 ms  88.4 MB     220 ms  87.9 MB     288 ms  34.5 MB
#
# Float64 mantissas of smooth or noisy signals are incompressible to byte-oriented codecs; only
# constant columns (biases switched off) shrink, and at ~1.7x the write time.
#
# The real tables were measured instead (benchmarks/parquet_codecs.py: 180 s of drive_1h,
# tactical IMU, truth 32 and imu 13 float64 columns, best of 3, same machine): stored
# BYTE_STREAM_SPLIT, the sign/exponent and high mantissa bytes of smooth signals become long
# runs that a codec does find.  Size and write time against no compression:
#
#   setting       truth 100 Hz   imu 100 Hz   truth 1 kHz         imu 1 kHz
#   none          100%  1.00x    100%  1.00x  100% 1.00x (54 ms)  100% 1.00x (22 ms)
#   snappy         54%  1.23x     96%  0.91x   51% 1.54x           96% 0.93x
#   lz4            54%  1.18x     97%  0.88x   50% 1.29x           97% 1.25x
#   lz4+bss        30%  1.20x     83%  1.12x   26% 1.24x           84% 1.31x
#   zstd(1)        42%  5.11x     88%  2.03x   42% 2.11x           88% 2.64x
#   zstd(1)+bss    28%  3.57x     81%  4.38x   25% 1.86x           80% 2.50x
#   zstd(3)+bss    27%  2.20x     81%  4.75x   24% 2.23x           80% 2.88x
#
# (the 100 Hz times are 2-20 ms and noisy). A whole 1 kHz dataset (truth + imu) is 43% of
# uncompressed with lz4+bss at 1.27x the write time, 41% with zstd(1)+bss at 2.05x: lz4 with
# BYTE_STREAM_SPLIT is the default, zstd the choice for archives, none the setting of the record.
#
# Statistics on every column cost ~10% (min/max over all floats) and are useless for
# non-monotonic data; keeping them for ``t`` only leaves time-window filtering cheap at no
# measurable cost. Dictionary encoding never pays on floats. Non-nullable fields (arrays
# from numpy have no nulls) save the definition levels: another ~10% (130 -> 117 ms).
PARQUET_WRITE_OPTIONS: dict[str, Any] = {
    "compression": "none",
    "use_dictionary": False,
    "write_statistics": ["t"],
}

#: The codecs ``write_dataset(compression=...)`` and ``--compression`` offer.  ``"none"`` is the
#: setting of the record above (plain encoding, no codec: what tests/test_byte_identity.py
#: compares); ``"lz4"`` and ``"zstd"`` store the float64 columns BYTE_STREAM_SPLIT, which
#: gathers the bytes of equal significance (sign and exponent first) so that a codec finds the
#: redundancy a byte-oriented codec cannot see in interleaved float64s.
COMPRESSIONS: dict[str, dict[str, Any]] = {
    "none": {"compression": "none"},
    "lz4": {"compression": "lz4", "byte_stream_split": True},
    "zstd": {"compression": "zstd", "compression_level": 1, "byte_stream_split": True},
}
#: The measured best trade-off of size against write time (benchmarks/parquet_codecs.py).
DEFAULT_COMPRESSION = "lz4"


def parquet_options(compression: str | None = None) -> dict[str, Any]:
    """The writer options of a codec of :data:`COMPRESSIONS` (default
    :data:`DEFAULT_COMPRESSION`); ``byte_stream_split`` is resolved per table to its float
    columns.  Raises ValueError for an unknown codec."""
    name = DEFAULT_COMPRESSION if compression is None else compression
    if name not in COMPRESSIONS:
        raise ValueError(f"unknown compression {name!r}; choose one of {', '.join(COMPRESSIONS)}")
    return {**PARQUET_WRITE_OPTIONS, **COMPRESSIONS[name]}


_QUEUE_SIZE = 2  # chunks in flight per table: enough to overlap, small enough to bound memory
_HASH_BLOCK = 8 << 20  # hashlib releases the GIL for large updates, so hashing overlaps too
_STOP = object()
# How often a caller waiting to hand over a chunk looks whether the writer thread has died, so
# that no failure of the thread can leave the caller waiting forever.
_POLL_S = 0.1


# --------------------------------------------------------------------------------------------
# Writing a table
# --------------------------------------------------------------------------------------------


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    raise TypeError(f"manifest value of type {type(obj).__name__} is not JSON serializable")


def _dumps(obj: Any, indent: int | None = 2) -> str:
    return json.dumps(
        obj, indent=indent, ensure_ascii=False, allow_nan=False, default=_json_default
    )


class _HashingFile(io.RawIOBase):
    """A file opened for writing that hashes its bytes (sha256) as they are written.

    Parquet is written front to back, never rewritten, so the digest of what went through
    ``write`` is the file's: it is computed while the run is still computing, instead of by
    reading the whole file again after it is closed.
    """

    def __init__(self, path: Path) -> None:
        self._f = open(path, "wb", buffering=0)  # noqa: SIM115 - closed by close()
        self._h = hashlib.sha256()
        self._pos = 0

    def writable(self) -> bool:
        return True

    def write(self, data) -> int:
        view = memoryview(data).cast("B")
        self._h.update(view)
        done = 0
        while done < len(view):  # a raw write may take only part of the bytes
            done += self._f.write(view[done:])
        self._pos += done
        return done

    def tell(self) -> int:
        return self._pos

    def close(self) -> None:
        if not self.closed:
            self._f.close()
        super().close()

    def hexdigest(self) -> str:
        return self._h.hexdigest()


def _sha256(path: Path) -> str:
    """The sha256 of a file's bytes (what a reader checks against the manifest)."""
    h = hashlib.sha256()
    buf = bytearray(_HASH_BLOCK)
    view = memoryview(buf)
    with open(path, "rb", buffering=0) as f:
        while n := f.readinto(buf):
            h.update(view[:n])
    return h.hexdigest()


class _TableWriter:
    """Writes one table, one row group per chunk, then the sha256: from a background thread, or
    in the caller's thread as each chunk is handed over (``threaded=False``)."""

    def __init__(
        self,
        name: str,
        path: Path,
        table: Table | None,
        version: str,
        conv: Mapping[str, Any],
        target: Path | None = None,
        failures: list[BaseException] | None = None,
        options: Mapping[str, Any] | None = None,
        threaded: bool = True,
    ) -> None:
        self.name = name
        self.options = dict(PARQUET_WRITE_OPTIONS if options is None else options)
        self.path = path
        self.target = target if target is not None else path.parent
        self.spec = table.columns if table is not None else {}
        self.version = version
        self.conventions = conv
        self.schema: pa.Schema | None = None
        self.rows = 0
        self.sha256: str | None = None
        self.columns: list[str] | None = None
        self.units: dict[str, str] = {}
        self.error: BaseException | None = None
        # The errors of every writer of the dataset, so that a caller waiting for room in this
        # writer's queue learns at once that another writer has failed.
        self._failures = failures if failures is not None else []
        self._chunks = 0
        self._abort = threading.Event()
        self._writer: pq.ParquetWriter | None = None
        self._sink: _HashingFile | None = None
        self._queue: queue.Queue = queue.Queue(maxsize=_QUEUE_SIZE)
        self._thread: threading.Thread | None = None
        if threaded:
            self._thread = threading.Thread(
                target=self._run, name=f"imusim-write-{name}", daemon=True
            )
            self._thread.start()

    # -- caller side ------------------------------------------------------------------------
    #
    # The thread never waits for the caller once it has failed or finished, and the caller never
    # waits for a thread that has ended: put() looks at the threads every _POLL_S, abort() does
    # not block at all. So no failure on either side (a full disk while closing or hashing, an
    # exception in the chunk iterator, a signal) can leave one waiting for the other.

    def put(self, item: Any) -> None:
        """Hand a chunk (or the stop marker) to the thread; raise the error of a failed writer.

        Blocks while _QUEUE_SIZE chunks are pending (bounded memory), but never on a thread that
        has ended, nor once a writer of the dataset has failed.
        """
        if self._thread is None:
            self._inline(item)
            return
        while True:
            self.raise_error()
            if self._failures:
                raise self._failures[0]
            if not self._thread.is_alive():
                raise RuntimeError(f"the writer thread of table {self.name!r} ended early")
            try:
                self._queue.put(item, timeout=_POLL_S)
                return
            except queue.Full:
                continue

    def finish(self) -> None:
        """Ask the thread to close and hash the file; :meth:`join` waits for it."""
        self.put(_STOP)

    def abort(self) -> None:
        """Make the thread stop after the row group it is writing, without blocking."""
        self._abort.set()
        if self._thread is None:
            self._close_quietly()
            return
        try:
            self._queue.put_nowait(_STOP)  # wakes a thread waiting for a chunk
        except queue.Full:
            pass  # the thread has chunks to take, and stops at the next one it takes

    def join(self, timeout: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout)

    def raise_error(self) -> None:
        """Raise the error of the thread, if it failed."""
        if self.error is not None:
            raise self.error

    # -- writing ------------------------------------------------------------------------------

    def _write(self, item: Any) -> None:
        table = self._table(item)
        if self._writer is None:
            self._sink = _HashingFile(self.path)
            self._writer = pq.ParquetWriter(self._sink, table.schema, **self._writer_options())
        if table.num_rows:
            # One row group per chunk, whatever pyarrow's default maximum row group.
            self._writer.write_table(table, row_group_size=table.num_rows)
        self.rows += table.num_rows
        self._chunks += 1

    def _close(self) -> None:
        if self._writer is not None:
            closing, self._writer = self._writer, None
            closing.close()
            self._sink.close()
            if not self._abort.is_set():
                self.sha256 = self._sink.hexdigest()

    def _failed(self, exc: BaseException) -> BaseException:
        """Record the error (an OSError named after the file), close the file, return it."""
        if isinstance(exc, OSError):
            exc = write_error(exc, self.target, self.path.name)
        self.error = exc
        self._failures.append(exc)
        self._close_quietly()
        return exc

    def _close_quietly(self) -> None:
        for closable in (self._writer, self._sink):
            if closable is not None:
                try:
                    closable.close()
                except Exception:  # noqa: BLE001 - the first error is the one to report
                    pass
        self._writer = None

    def _inline(self, item: Any) -> None:
        self.raise_error()
        if self._failures:
            raise self._failures[0]
        try:
            if item is _STOP:
                self._close()
            else:
                self._write(item)
        except BaseException as exc:
            failure = self._failed(exc)
            if failure is exc:
                raise
            raise failure from exc

    def _run(self) -> None:
        try:
            while True:
                item = self._queue.get()
                if item is _STOP or self._abort.is_set():
                    break
                self._write(item)
            self._close()
        except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
            self._failed(exc)
        finally:
            # Nothing more will be taken: drop what is queued, so that the memory goes and a
            # caller waiting in put() gets room at once (it then sees the error or the end).
            while True:
                try:
                    self._queue.get_nowait()
                except queue.Empty:
                    break

    def _writer_options(self) -> dict[str, Any]:
        options = dict(self.options)
        # Every column's encoding named, not left to pyarrow's default, which changes between
        # releases (pyarrow 27 writes booleans RLE, 26 PLAIN): the same files from any version.
        # BYTE_STREAM_SPLIT for the floats where asked; booleans PLAIN, which every reader
        # knows.
        split = options.pop("byte_stream_split", False)
        encoding = {}
        for f in self.schema:
            if pa.types.is_boolean(f.type):
                encoding[f.name] = "PLAIN"
            elif split and pa.types.is_floating(f.type):
                encoding[f.name] = "BYTE_STREAM_SPLIT"
        if encoding:
            options["column_encoding"] = encoding
        return options

    def _table(self, columns: Mapping[str, Any]) -> pa.Table:
        if not isinstance(columns, Mapping):
            raise TypeError(
                f"table {self.name!r}: each chunk must map column names to 1-D arrays, got "
                f"{type(columns).__name__}"
            )
        if self.columns is None:
            self._init_schema(columns)
        elif set(columns) != set(self.columns):
            missing = [c for c in self.columns if c not in columns]
            extra = [c for c in columns if c not in self.columns]
            raise ValueError(
                f"table {self.name!r}, chunk {self._chunks}: columns differ from the first chunk "
                f"(missing {missing}, unexpected {extra})"
            )
        arrays = []
        n = None
        for name, fld in zip(self.columns, self.schema, strict=True):
            a = np.asarray(columns[name])
            if a.ndim != 1:
                raise ValueError(
                    f"table {self.name!r}, chunk {self._chunks}, column {name!r}: expected a 1-D "
                    f"array, got shape {a.shape}"
                )
            if a.dtype.kind not in "biuf":
                raise TypeError(
                    f"table {self.name!r}, chunk {self._chunks}, column {name!r}: expected real "
                    f"numbers or bools, got dtype {a.dtype}"
                )
            if n is None:
                n = a.shape[0]
            elif a.shape[0] != n:
                raise ValueError(
                    f"table {self.name!r}, chunk {self._chunks}: column {name!r} has {a.shape[0]} "
                    f"rows but {self.columns[0]!r} has {n}"
                )
            arrays.append(_to_arrow(a, fld.type, fld.nullable))
        return pa.Table.from_arrays(arrays, schema=self.schema)

    def _init_schema(self, columns: Mapping[str, Any]) -> None:
        order = [c for c in self.spec if c in columns]
        if not columns:
            raise ValueError(f"table {self.name!r}: the first chunk has no columns")
        undocumented = [c for c in columns if c not in self.spec]
        if undocumented:
            raise ValueError(
                f"table {self.name!r}: columns {undocumented} have no imusim.core.contract.Column; "
                "describe their unit, description and frame in the table of the sensor that "
                "writes them, so that the file states what it holds"
            )
        fields = []
        for c in order:
            col = self.spec[c]
            is_bool = col.bool or np.asarray(columns[c]).dtype == np.bool_
            fields.append(
                pa.field(
                    c,
                    pa.bool_() if is_bool else pa.float64(),
                    # Required fields skip the definition levels; only nullable columns carry
                    # nulls (from NaN).
                    nullable=col.nullable and not is_bool,
                    metadata=col.metadata(),
                )
            )
        self.units = {c: self.spec[c].unit for c in order}
        file_meta = {
            "table": self.name,
            "version": self.version,
            "conventions": self.conventions,
            "units": self.units,
        }
        self.schema = pa.schema(fields, metadata={b"imusim": _dumps(file_meta, None).encode()})
        self.columns = order


def _to_arrow(a: np.ndarray, type_: pa.DataType, nullable: bool = False) -> pa.Array:
    """Wrap a 1-D numpy array as an Arrow array; NaN becomes null when ``nullable``.

    Builds the buffers directly: ``pa.array`` would import pandas (0.2 s) on its first call
    to find out whether it was given a Series, and here it never is.
    """
    if type_ == pa.bool_():
        bits = np.packbits(a.astype(np.bool_, copy=False), bitorder="little")
        return pa.Array.from_buffers(type_, a.shape[0], [None, pa.py_buffer(bits)])
    a = np.ascontiguousarray(a, dtype=np.float64)  # no copy for contiguous native float64
    if nullable:
        missing = np.isnan(a)
        n_null = int(np.count_nonzero(missing))
        if n_null:
            validity = pa.py_buffer(np.packbits(~missing, bitorder="little"))
            return pa.Array.from_buffers(
                type_, a.shape[0], [validity, pa.py_buffer(a)], null_count=n_null
            )
    return pa.Array.from_buffers(type_, a.shape[0], [None, pa.py_buffer(a)])
