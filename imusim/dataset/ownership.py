"""Which folders are imusim's: the claim of a folder being written, and imusim folders above an
output.

A batch is written by one process at a time: :func:`claim` takes the folder atomically, and a
second process is refused with the first one's pid (:class:`FolderBusyError`).  A dataset or a
batch is never written inside another (:func:`enclosing_imusim_folder`), where its files would
be foreign entries of the outer one.  What a run folder holds that imusim did not write is
:func:`foreign_entries`.
"""

from __future__ import annotations

import json
import os
import re
import uuid
from collections.abc import Iterable
from pathlib import Path

from .folders import _MANIFEST_MAX_BYTES, _owner_gone, fcntl

__all__ = [
    "FolderBusyError",
    "claim",
    "enclosing_imusim_folder",
    "foreign_entries",
    "listed_files",
    "looks_like_batch",
    "release",
]


# --------------------------------------------------------------------------------------------
# Claims: one imusim process at a time writes into a folder (a batch), and the others are told
# which one.  A claim is a file ``<folder>/<name>`` holding the claimant's pid and locked by it
# (flock, which the kernel drops however the process ends).  The file is written and locked
# under a private name first and then hard-linked to ``<name>``: the link either appears with
# the pid already in it and the lock already held, or fails because another claim exists.  A
# claim whose lock nobody holds was left by a process that died; it is taken over while its own
# lock is held, after checking that the name still refers to it, so that of two processes
# taking over the same stale claim only one can win.

#: Largest claim file read (a pid and a newline).
_CLAIM_MAX_BYTES = 64


class FolderBusyError(Exception):
    """Another live process holds the claim on the folder; ``pid`` is its process id (or
    None when it could not be read)."""

    def __init__(self, folder: Path, pid: int | None) -> None:
        self.folder = Path(folder)
        self.pid = pid
        super().__init__(f"{folder} is claimed by process {pid}")


def _claim_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, _CLAIM_MAX_BYTES, 0).decode("ascii").strip()
        return int(text) if text.isdigit() else None
    except (OSError, UnicodeDecodeError, ValueError):
        return None


def _take_stale(path: Path, mine: Path) -> bool | int | None:
    """Replace the claim at ``path`` by ``mine`` if its holder is gone.

    Returns True when replaced, False when ``path`` changed meanwhile (look again), or the
    holder's pid (an int, or None if unreadable) when the claim is live.
    """
    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        return False
    try:
        pid = _claim_pid(fd)
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return pid  # its holder lives
            except OSError:
                if pid is None or not _owner_gone(pid, path):
                    return pid  # no locks here: the pid alone says whether it lives
        elif pid is None or not _owner_gone(pid, path):
            return pid
        try:
            if os.stat(path, follow_symlinks=False).st_ino != os.fstat(fd).st_ino:
                return False  # taken over by another process between our open and our lock
        except FileNotFoundError:
            return False
        os.replace(mine, path)  # under the stale claim's lock: no other process replaces it
        return True
    finally:
        os.close(fd)


def claim(folder: Path, name: str) -> int:
    """Claim the existing ``folder`` for this process; return the descriptor to :func:`release`.

    Raises
    ------
    FolderBusyError
        Another live process holds the claim (its pid is in the error).
    OSError
        The claim file cannot be written (permissions, read-only file system).
    """
    path = Path(folder) / name
    mine = path.with_name(f"{name}.{os.getpid()}-{uuid.uuid4().hex[:8]}")
    fd = os.open(mine, os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o644)
    try:
        os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # a new file: nobody else has it
            except OSError:
                pass  # no locks on this file system: the pid has to do
        for _ in range(100):  # each round is a claim that changed under us: a few at most
            try:
                os.link(mine, path)
                return fd
            except FileExistsError:
                pass
            except OSError:
                # No hard links on this file system: a rename that would replace nobody's claim
                # (a claim that appears between the check and the rename is then replaced).
                if not os.path.lexists(path):
                    os.replace(mine, path)
                    return fd
            taken = _take_stale(path, mine)
            if taken is True:
                return fd
            if taken is not False:
                raise FolderBusyError(folder, taken)
        raise FolderBusyError(folder, None)
    except BaseException:
        os.close(fd)
        raise
    finally:
        try:
            os.unlink(mine)
        except FileNotFoundError:
            pass


def release(folder: Path, name: str, fd: int) -> None:
    """Give up the claim :func:`claim` returned (the file first, while it is still locked)."""
    path = Path(folder) / name
    try:
        if os.stat(path, follow_symlinks=False).st_ino == os.fstat(fd).st_ino:
            os.unlink(path)
    except OSError:
        pass
    finally:
        os.close(fd)


# --------------------------------------------------------------------------------------------
# Folders imusim owns above an output: a dataset or a batch must not be written inside another.

#: ``batch.json`` starts with its format (imusim.batch writes that key first).
_BATCH_HEAD = re.compile(rb'^\s*\{\s*"format"\s*:\s*"imusim-batch/')


def looks_like_batch(path) -> bool:
    """Whether ``path`` is a regular file that starts as the ``batch.json`` imusim writes (only
    its head is read: a batch of many runs has a large one)."""
    from ..core.userfiles import UserFileError, open_regular

    try:
        with open_regular(path, 1 << 50) as f:
            return _BATCH_HEAD.match(f.read(4096)) is not None
    except (UserFileError, OSError):
        return False


def _imusim_kind(folder: Path) -> str | None:
    """ "dataset" or "batch" when ``folder`` holds a manifest imusim wrote, else None."""
    from ..core.userfiles import UserFileError, read_bounded

    if looks_like_batch(folder / "batch.json"):
        return "batch"
    try:
        manifest = json.loads(read_bounded(folder / "manifest.json", _MANIFEST_MAX_BYTES))
    except (UserFileError, OSError, ValueError):
        return None
    conv = manifest.get("conventions") if isinstance(manifest, dict) else None
    fmt = conv.get("format") if isinstance(conv, dict) else None
    return "dataset" if isinstance(fmt, str) and fmt.startswith("imusim-dataset/") else None


def enclosing_imusim_folder(out) -> tuple[Path, str] | None:
    """The nearest folder above ``out`` (its resolved parents) that is an imusim dataset or
    batch, with its kind ("dataset" or "batch"); None when there is none.

    Reads at most a manifest.json and the head of a batch.json per parent; creates nothing.
    """
    folder = Path(os.path.realpath(os.path.abspath(out))).parent
    while True:
        if folder.is_dir():
            kind = _imusim_kind(folder)
            if kind is not None:
                return folder, kind
        if folder == folder.parent:
            return None
        folder = folder.parent


def nesting_problem(out, what: str) -> str | None:
    """Why ``what`` ("dataset" or "batch") may not be written at ``out``: the sentence when
    ``out`` is inside an imusim dataset or batch, else None (:func:`enclosing_imusim_folder`)."""
    found = enclosing_imusim_folder(out)
    if found is None:
        return None
    folder, kind = found
    return (
        f"{out} is inside {folder}, which is an imusim {kind}; a {what} written there "
        f"would become foreign files of that {kind} (which its checks and --force then "
        "refuse): choose an output path outside it."
    )


# --------------------------------------------------------------------------------------------
# What imusim wrote in a folder of its own.


def listed_files(manifest_path) -> set[str]:
    """The plain file names an imusim ``manifest.json`` lists under ``files``; an empty set when
    the file is missing, damaged or not an imusim manifest (then it vouches for nothing)."""
    from ..core.userfiles import UserFileError, read_bounded

    try:
        manifest = json.loads(read_bounded(manifest_path, _MANIFEST_MAX_BYTES))
    except (UserFileError, OSError, ValueError):
        return set()
    conv = manifest.get("conventions") if isinstance(manifest, dict) else None
    fmt = conv.get("format") if isinstance(conv, dict) else None
    files = manifest.get("files") if isinstance(manifest, dict) else None
    if not (isinstance(fmt, str) and fmt.startswith("imusim-dataset/") and isinstance(files, dict)):
        return set()
    return {f for f in files if isinstance(f, str) and f and f == os.path.basename(f)}


def foreign_entries(folder: Path, owned: Iterable[str]) -> list[str]:
    """The entries of ``folder`` that imusim did not write, sorted: every entry but the regular
    files named in ``owned`` (imusim writes no folder, link or other file there)."""
    owned = set(owned)
    with os.scandir(folder) as it:
        return sorted(
            e.name for e in it if not (e.name in owned and e.is_file(follow_symlinks=False))
        )
