"""The folder of a batch: claimed by one process, never holding anything of the user's that a
rerun deletes.

:func:`prepare` decides, before any run is computed, whether a batch may be written to a folder,
and claims it (:func:`imusim.dataset.ownership.claim`) for the whole batch: a second imusim batch
into
the same folder is refused with the pid of the first.  A run folder that a rerun redoes (damaged
or unfinished, of another request with ``--force``, or beyond the runs asked for with
``--force``) is removed file by file, and only when it holds nothing but what imusim writes
there: its ``manifest.json``, the ``<table>.parquet`` files of the request's tables, and the
files its manifest or ``batch.json`` lists.  Anything else (a user's notes, a folder, a link)
makes the rerun refuse before it changes anything, even with ``--force``.
"""

from __future__ import annotations

import errno
import json
import os
from collections.abc import Callable, Iterable
from pathlib import Path

from .dataset.folders import make_parents, remove_created
from .dataset.ownership import (
    FolderBusyError,
    claim,
    foreign_entries,
    listed_files,
    looks_like_batch,
    nesting_problem,
    release,
)

__all__ = [
    "BATCH_FILE",
    "BATCH_FORMAT",
    "CLAIM_FILE",
    "BatchError",
    "imusim_names",
    "prepare",
    "remove_run",
    "run_folders",
    "run_name",
    "write_json",
]

#: The batch manifest, beside the run folders.
BATCH_FILE = "batch.json"
#: Format of the batch manifest.
BATCH_FORMAT = "imusim-batch/1"
#: The claim of the process writing the batch (its pid, locked by it); removed when it ends.
CLAIM_FILE = ".imusim-batch.lock"
# A batch manifest is < 1 kB a run; anything far larger is not read into memory.
_BATCH_MAX_BYTES = 1 << 30


class BatchError(Exception):
    """The batch cannot be written to that folder (one paragraph naming it and why)."""


def run_name(i: int) -> str:
    """The folder of run ``i``: ``run=00042`` (a Hive partition ``run`` = 42)."""
    return f"run={i:05d}"


def run_folders(out: Path) -> list[int]:
    """The runs whose folder (or any entry of that name) is in ``out``, in order."""
    found = []
    with os.scandir(out) as it:
        for entry in it:
            name = entry.name
            if len(name) == 9 and name.startswith("run=") and name[4:].isascii():
                if name[4:].isdigit():
                    found.append(int(name[4:]))
    return sorted(found)


def write_json(path: Path, obj: dict) -> None:
    """Write ``obj`` to ``path`` atomically (a reader sees the old or the new file)."""
    from .dataset.table_writer import _dumps

    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(_dumps(obj) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _transient(name: str) -> bool:
    """Entries an imusim batch has in its folder for a moment: its claim, a batch.json being
    replaced."""
    if name == CLAIM_FILE or name.startswith(CLAIM_FILE + "."):
        return True
    return name.startswith(f".{BATCH_FILE}.") and name.endswith(".tmp")


def imusim_names(previous: dict | None, tables: Iterable[str]) -> frozenset[str]:
    """The file names imusim writes in a run folder: ``manifest.json``, ``<table>.parquet`` of
    the request's ``tables``, and every name a previous ``batch.json`` listed for a run (a
    run's own manifest adds its list, :func:`imusim.dataset.ownership.listed_files`)."""
    names = {"manifest.json", *(f"{t}.parquet" for t in tables)}
    listing = previous.get("run_list") if isinstance(previous, dict) else None
    for entry in listing if isinstance(listing, list) else ():
        files = entry.get("files") if isinstance(entry, dict) else None
        if isinstance(files, dict):
            names.update(f for f in files if isinstance(f, str) and f == os.path.basename(f))
    return frozenset(names)


def _foreign(folder: Path, names: Iterable[str]) -> str | None:
    """What in the run folder ``folder`` imusim did not write, in words (None: nothing)."""
    if folder.is_symlink():
        return "it is a symbolic link, which imusim never writes there"
    if not folder.is_dir():
        return "it is a file, not a folder"
    foreign = foreign_entries(folder, names)
    if foreign:  # its manifest is read only then: a batch of many runs has many manifests
        foreign = foreign_entries(folder, {*names, *listed_files(folder / "manifest.json")})
    if not foreign:
        return None
    return f"it holds {_plain(foreign)}, which imusim did not write"


def _plain(names: list[str], limit: int = 5) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def _refusal(folder: Path, why: str, foreign: str) -> BatchError:
    return BatchError(
        f"{folder} would be redone ({why}), but {foreign}; nothing was changed (not even "
        "with --force, which replaces only what imusim wrote): move what is yours out of "
        f"{folder} and run again, or choose another output path."
    )


def remove_run(folder: Path, names: Iterable[str], why: str) -> None:
    """Remove the run folder ``folder`` that is redone: its imusim files, then the empty folder.

    Raises :class:`BatchError`, removing nothing, when it holds anything else (checked by
    :func:`prepare` already; this is for what appeared since).
    """
    foreign = _foreign(folder, names)
    if foreign:
        raise _refusal(folder, why, foreign)
    for name in {*names, *listed_files(folder / "manifest.json")}:
        try:
            os.unlink(folder / name)
        except FileNotFoundError:
            pass
    try:
        os.rmdir(folder)
    except OSError as exc:
        if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
            raise
        left = f"it holds {_plain(foreign_entries(folder, ()))}, which imusim did not write"
        raise _refusal(folder, why, left) from None


def _read_batch(bfile: Path) -> dict | None:
    from .core.userfiles import UserFileError, read_bounded

    try:
        previous = json.loads(read_bounded(bfile, _BATCH_MAX_BYTES))
    except (UserFileError, OSError, ValueError):
        return None
    return previous if isinstance(previous, dict) else None


def _check_folder(out: Path) -> None:
    """Refuse a folder that is not a batch's, before anything is created or claimed."""
    if out.is_symlink() or not out.is_dir():
        raise BatchError(f"{out} exists and is not a folder; choose another output path.")
    bfile = out / BATCH_FILE
    if os.path.lexists(bfile):
        if bfile.is_symlink() or not looks_like_batch(bfile):
            raise BatchError(
                f"{bfile} is not a batch manifest imusim wrote (a regular file starting with "
                f'"format": "{BATCH_FORMAT}"), so {out} is not an imusim batch; it is left '
                "untouched (even with --force): choose another output path."
            )
        return
    with os.scandir(out) as it:
        others = sorted(e.name for e in it if not _transient(e.name))
    if others:
        raise BatchError(
            f"{out} is not empty and holds no {BATCH_FILE}, so it is not an imusim batch "
            f"(it holds {_plain(others)}); it is left untouched (even with --force): choose "
            "another output path."
        )


def _check_not_nested(out: Path) -> None:
    problem = nesting_problem(out, "batch")
    if problem is not None:
        raise BatchError(problem)


def prepare(
    out: Path,
    request: dict,
    runs: int,
    force: bool,
    why_redone: Callable[[int], str | None],
    tables: Iterable[str],
) -> tuple[bool, frozenset[str], int]:
    """Check that the batch may be written to ``out`` and claim it, before any run is computed.

    Parameters
    ----------
    out : Path
        The batch folder (absolute); created when missing.
    request : dict
        What the batch's ``batch.json`` records as its request.
    runs : int
        Runs asked for.
    force : bool
        Redo every run of a batch of another request; remove runs beyond ``runs``.
    why_redone : callable
        ``why_redone(i)`` is why the existing run folder ``i`` would be redone (damaged,
        unfinished), or None when it is complete and kept; asked only of run folders that hold
        something imusim did not write.
    tables : iterable of str
        The tables a run of the request writes.

    Returns
    -------
    redo : bool
        Every run is redone (``force`` on a batch of another request).
    names : frozenset of str
        The file names imusim writes in a run folder (:func:`imusim_names`).
    claim : int
        The claim of ``out``, held until :func:`imusim.dataset.ownership.release`
        (``release(out, CLAIM_FILE, claim)``).

    Raises
    ------
    BatchError
        ``out`` may not hold the batch, or another imusim batch is being written there; nothing
        was changed.
    """
    _check_not_nested(out)
    created: list[Path] = []
    if os.path.lexists(out):
        _check_folder(out)
    else:
        make_parents(out, created)
        try:
            os.mkdir(out)
            created.append(out)
        except FileExistsError:
            _check_folder(out)  # made by another process meanwhile
    try:
        held = claim(out, CLAIM_FILE)
    except FolderBusyError as exc:
        # The folder is the other batch's now, even if this process made it: it stays.
        who = f"process {exc.pid}" if exc.pid is not None else "a process whose id is unknown"
        raise BatchError(
            f"another imusim batch ({who}) is writing to {out}; nothing was changed: wait for "
            "it to end, or choose another output path."
        ) from None
    except OSError:
        remove_created(created)  # the claim could not be written: nothing of this batch stays
        raise
    try:
        _check_folder(out)  # again, now that no other batch can change it
        redo, names = _check_runs(out, request, runs, force, why_redone, tuple(tables))
        return redo, names, held
    except BaseException:
        release(out, CLAIM_FILE, held)
        remove_created(created)
        raise


def _check_runs(out, request, runs, force, why_redone, tables) -> tuple[bool, frozenset[str]]:
    bfile = out / BATCH_FILE
    if not os.path.lexists(bfile):
        return False, imusim_names(None, tables)
    previous = _read_batch(bfile)
    same = (
        previous is not None
        and previous.get("format") == BATCH_FORMAT
        and previous.get("request") == request
    )
    names = imusim_names(previous, tables)
    existing = run_folders(out)
    extra = [i for i in existing if i >= runs]
    if not force and not same:
        raise BatchError(
            f"{out} holds a batch of another request (profile, seed, rate, duration, IMU or "
            "compression differ); pass --force to redo its runs, or choose another output path."
        )
    if extra and not force:
        raise BatchError(
            f"{out} holds {len(extra)} run(s) beyond the {runs} asked for (from "
            f"{run_name(extra[0])}); pass --force to remove them, or ask for more runs."
        )
    for i in existing:
        folder = out / run_name(i)
        foreign = _foreign(folder, names)
        if not foreign:
            continue
        if i >= runs:
            why = f"it is beyond the {runs} runs asked for, and --force removes it"
        elif not same:
            why = "--force redoes every run of a batch of another request"
        else:
            why = why_redone(i)
        if why is not None:
            raise _refusal(folder, why, foreign)
    for i in extra:
        remove_run(out / run_name(i), names, f"it is beyond the {runs} runs asked for")
    return not same, names
