"""Writing dataset folders: Parquet tables plus ``manifest.json``, streamed and atomic.

:func:`write_dataset` consumes an iterable of chunks and hands each table's chunks to its
writer (:mod:`imusim.dataset.table_writer`: one row group per chunk, from one background thread
per table), so that the caller computes chunk k+1 while chunk k is encoded and written.  Each
table is described by its :class:`imusim.core.contract.Table` (the core tables and those of the
registered sensor plug-ins by default, :func:`registered_tables`).  When every table is closed
and hashed, the manifest lists the files with their rows, sha256 and units.  Nothing appears at
the destination unless the whole write succeeded: the folders it is written into, moved into
place and swept from are :mod:`imusim.dataset.folders`.

Only numpy and pyarrow are imported at module level (by the table writer).
"""

from __future__ import annotations

import copy
import json
import logging
import os
import re
import shutil
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from ..core.contract import IMU, TRUTH, Table, conventions
from ..core.interrupt import SignalGuard
from .folders import (
    DatasetExistsError,
    DatasetWriteError,
    check_output,
    lock,
    make_parents,
    make_partial,
    move_into_place,
    remove_created,
    remove_replaced,
    sweep_leftovers,
    unlock,
    write_error,
)
from .table_writer import _dumps, _TableWriter, parquet_options

__all__ = [
    "DatasetExistsError",
    "DatasetWriteError",
    "check_output",
    "registered_conventions",
    "registered_tables",
    "write_dataset",
]


def registered_tables() -> dict[str, Table]:
    """The core tables and those of every registered sensor plug-in, in file order."""
    from ..sensors import plugins

    return {t.name: t for t in (TRUTH, IMU, *(t for p in plugins() for t in p.tables))}


def table_description(name: str) -> Table | None:
    """The description of the table ``name``: a registered one, or one whose name a sensor's
    block gives (``imu_<name>`` of ``imus:``); None if no sensor writes such a table."""
    from ..sensors import plugins

    known = registered_tables().get(name)
    if known is not None:
        return known
    for p in plugins():
        found = p.table_named(name) if p.table_named is not None else None
        if found is not None:
            return found
    return None


def registered_conventions() -> dict[str, Any]:
    """The conventions with the lines of every registered sensor plug-in."""
    from ..sensors import plugins

    return conventions((p.key, p.convention) for p in plugins() if p.convention)


_TABLE_NAME = re.compile(r"^[a-z][a-z0-9_]*$")
# How long the cleanup waits for a writer thread to stop (it stops after the row group it is
# writing); a thread stuck in the kernel (a hung network file system) must not hang the cleanup.
_JOIN_TIMEOUT_S = 30.0

_log = logging.getLogger(__name__)


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def _file_order(names: Iterable[str], tables: Mapping[str, Table]) -> list[str]:
    names = list(names)
    known = [n for n in tables if n in names]
    return known + [n for n in names if n not in known]


def write_dataset(
    out_dir: str | os.PathLike,
    chunks: Iterable[Mapping[str, Mapping[str, Any]]],
    manifest: Mapping[str, Any],
    *,
    force: bool = False,
    tables: Mapping[str, Table] | None = None,
    conventions: Mapping[str, Any] | None = None,
    compression: str | None = None,
    threads: bool = True,
) -> Path:
    """Stream chunks of tables into a dataset folder, atomically.

    Each table goes to ``<table>.parquet``, one row group per chunk, written by a background
    thread per table (opened on the table's first chunk) behind a queue of two chunks: the
    caller computes the next chunk while the previous ones are encoded, written and finally
    hashed, and memory stays bounded. Everything is written into a hidden sibling folder
    ``.<name>.imusim-partial-<pid>-<random>``, locked while it is written, that is renamed to
    ``out_dir`` only when all files and the manifest are complete.

    Parameters
    ----------
    out_dir : str or path-like
        Destination folder; the folders above it are created if needed.
    chunks : iterable of dict
        Each item is ``{table: {column: 1-D array}}``, e.g. ``{"truth": {...}, "imu": {...}}``.
        A table may be absent from some chunks (GNSS epochs are rarer). Within one chunk all
        columns of a table have equal length; every chunk of a table has the same columns.
        Columns are stored as float64 (bool for the table's bool columns and for bool arrays),
        in the order of the table's description. Arrays are read after the item is handed over,
        so do not modify them afterwards.
    manifest : dict
        Caller's part of the manifest (resolved profile, seed, version, ...). Numpy scalars and
        arrays are converted; NaN and infinity are refused. Not modified.
    force : bool, optional
        Replace an existing dataset folder (see :func:`check_output`). The old folder is moved
        aside and deleted only after the new one is in place.
    tables : dict of str to imusim.core.contract.Table, optional
        The description of every table that may be written (default: the core tables and those
        of the registered sensor plug-ins, :func:`registered_tables`); a column without a
        description is refused.
    conventions : dict, optional
        The conventions written into the manifest and every file (default
        :func:`registered_conventions`).
    compression : str, optional
        Parquet codec, one of :data:`~imusim.dataset.table_writer.COMPRESSIONS` (default
        :data:`~imusim.dataset.table_writer.DEFAULT_COMPRESSION`);
        ``"none"`` writes the plain, uncompressed files of the record. Readers need nothing.
    threads : bool, optional
        Encode each table in its background thread (default), or in the caller's thread as each
        chunk is handed over (False): where the caller computes in one thread and the cores are
        bounded, as in the runs of a batch, the threads only add switching (measured on
        car.yaml: 10-11% less time per run in a batch, with ``--jobs 1`` and ``--jobs 2``).
        The files are the same bytes.

    Returns
    -------
    Path
        ``out_dir``.

    Raises
    ------
    DatasetExistsError
        If ``out_dir`` may not be written (see :func:`check_output`).
    DatasetWriteError
        An :class:`OSError` naming the cause (e.g. "no space left on device") and the folder,
        when the file system refuses a file or folder of the dataset.
    ValueError, TypeError
        On malformed chunks or manifest, raised from the writer threads into the caller.

    Notes
    -----
    On any exception, including KeyboardInterrupt and :class:`imusim.core.interrupt.Interrupted`,
    raised by the chunk iterator, by a writer thread (also while closing or hashing a file) or by
    the file system, the writer threads are stopped, the temporary folder and the folders created
    above it are removed, the exception propagates, and an existing ``out_dir`` is left
    untouched. Called from the main thread, the write is guarded against signals
    (:class:`imusim.core.interrupt.SignalGuard`): one SIGINT, SIGTERM or SIGHUP interrupts it, later
    ones wait until the cleanup is done, and none cuts the creation of the temporary folder or
    the final renames short; a signal whose disposition is the default one is delivered again
    after the cleanup, so that it still ends the process. The partial folders of runs that died
    (SIGKILL, power loss) in the same parent folder are removed first and reported on the
    ``imusim.dataset.writer`` logger. The manifest gets ``"files"`` (per file: ``rows``, ``sha256``
    of
    the file bytes, ``columns`` with their units) and ``"conventions"``. Files are not fsync'ed:
    atomicity holds against crashes of the process, not of the OS.
    """
    from .. import __version__ as version

    out = check_output(out_dir, force)
    # Absolute, so that "." or "outputs/car/" still have a parent and a name to rename to.
    target = Path(os.path.abspath(out))
    # Fail before the computation, not after it, on a manifest that cannot be stored.
    user_manifest = json.loads(_dumps({k: v for k, v in manifest.items()}, None))
    tables = dict(registered_tables() if tables is None else tables)
    conv = copy.deepcopy(registered_conventions() if conventions is None else dict(conventions))
    options = parquet_options(compression)

    writers: dict[str, _TableWriter] = {}
    failures: list[BaseException] = []
    created: list[Path] = []
    tmp: Path | None = None
    held: int | None = None  # the lock on the partial folder
    with SignalGuard() as guard:
        try:
            if target.parent.is_dir():
                sweep_leftovers(target.parent)
            with guard.hold():  # a signal here must not leave an empty partial folder behind
                try:
                    make_parents(target, created)
                    tmp = make_partial(target)
                    # mkdtemp makes the folder private (0700); a dataset gets the usual mode.
                    umask = os.umask(0)
                    os.umask(umask)
                    os.chmod(tmp, 0o777 & ~umask)
                    held = lock(tmp)
                except OSError as exc:
                    raise write_error(exc, target, "creating its folder") from exc
            for chunk in chunks:
                guard.check()  # a signal whose exception was dropped on its way here
                if not isinstance(chunk, Mapping):
                    raise TypeError(
                        f"each chunk must be a dict of tables, got {type(chunk).__name__}"
                    )
                for name, columns in chunk.items():
                    w = writers.get(name)
                    if w is None:
                        if not isinstance(name, str) or not _TABLE_NAME.match(name):
                            raise ValueError(
                                f"table name {name!r} is not a lower-case identifier usable as "
                                "a file name"
                            )
                        path = tmp / f"{name}.parquet"
                        spec = tables.get(name)
                        w = _TableWriter(
                            name, path, spec, version, conv, target, failures, options, threads
                        )
                        writers[name] = w
                    w.put(columns)
            # All tables close and hash concurrently: signal every writer before waiting for any.
            for w in writers.values():
                w.finish()
            for w in writers.values():
                w.join()
            for w in writers.values():
                w.raise_error()
            if not writers:
                raise ValueError("the chunk iterator yielded no tables; nothing to write")

            files = {}
            for name in _file_order(writers, tables):
                w = writers[name]
                files[f"{name}.parquet"] = {"rows": w.rows, "sha256": w.sha256, "columns": w.units}
            full = {k: v for k, v in user_manifest.items() if k not in ("files", "conventions")}
            full["files"] = files
            full["conventions"] = conv
            try:
                (tmp / "manifest.json").write_text(_dumps(full) + "\n", encoding="utf-8")
            except OSError as exc:
                raise write_error(exc, target, "manifest.json") from exc
            with guard.hold():  # the renames and the removal of the old dataset run to the end
                try:
                    aside = move_into_place(tmp, target, force)
                except OSError as exc:
                    raise write_error(exc, target, "moving it into place") from exc
                tmp = None  # it is the dataset now: no cleanup may touch it
                if aside is not None:
                    remove_replaced(aside)
        except BaseException:
            with guard.hold():
                _cleanup(writers, tmp, created)
                # A generator stops now (its workers with it), not when the traceback goes.
                try:
                    if hasattr(chunks, "close"):
                        chunks.close()
                except Exception:  # noqa: BLE001 - the first error is the one to report
                    pass
            raise
        finally:
            unlock(held)
    return out


def _cleanup(writers: Mapping[str, _TableWriter], tmp: Path | None, created: list[Path]) -> None:
    """Stop the writer threads, then remove the temporary folder and the folders made for it."""
    try:
        for w in writers.values():
            w.abort()
        deadline = time.monotonic() + _JOIN_TIMEOUT_S
        for w in writers.values():
            w.join(max(0.0, deadline - time.monotonic()))
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
            if os.path.lexists(tmp):
                _log.warning("note: could not remove the unfinished dataset %s", tmp)
        remove_created(created)
