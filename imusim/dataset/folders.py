"""Output folders that appear atomically, and that imusim never replaces unless they are its own.

A dataset is written into a hidden sibling of its destination, ``.<name>.imusim-partial-<pid>-
<random>``, locked while it is written, and renamed into place only when complete
(:func:`imusim.dataset.writer.write_dataset`); a replaced dataset is moved aside first and deleted
only
after its successor is in place.  :func:`check_output` decides, before any computation, whether
a destination may be written: a folder is replaced only when it holds exactly an imusim dataset.
Folders left by runs that died are swept by the next run in the same parent folder.  The
failures of the file system become :class:`DatasetWriteError`, one paragraph naming the folder.
"""

from __future__ import annotations

import errno
import json
import logging
import os
import re
import shutil
import tempfile
import uuid
from collections.abc import Iterable
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover - not on Windows: leftovers are told apart by pid alone
    fcntl = None

__all__ = [
    "EXPORT",
    "DatasetExistsError",
    "DatasetWriteError",
    "check_output",
    "existing_ancestor",
    "lock",
    "make_parents",
    "make_partial",
    "move_into_place",
    "remove_created",
    "remove_replaced",
    "sweep_leftovers",
    "unlock",
    "write_error",
]

# A real manifest is ~15 kB; anything far larger is not one, and is not read into memory.
_MANIFEST_MAX_BYTES = 16 << 20
# Hidden siblings of the output: ``.<name>.imusim-partial-<pid>-<random>`` while a dataset is
# written, ``.<name>.imusim-replaced-<pid>-<random>`` for the replaced one until it is deleted.
_PARTIAL = "imusim-partial"
_REPLACED = "imusim-replaced"
#: The kind of the folders an export (imusim.formats) is staged in, ``.<name>.imusim-export-...``.
EXPORT = "imusim-export"
_LEFTOVER = re.compile(
    rf"^\.(?P<name>.*)\.(?P<kind>{_PARTIAL}|{_REPLACED}|{EXPORT})-(?P<pid>[0-9]+)-[A-Za-z0-9_]+$",
    re.S,
)
_NAME_MAX = 100  # of the output's name inside a leftover's name, which must stay < 255 bytes
# A process started this long after a leftover folder last changed cannot be the one that wrote
# it (its pid was reused); the margin covers the 1 s resolution of the boot time in /proc/stat.
_PID_REUSE_MARGIN_S = 2.0

# The writer's logger: these folders are the writer's, and users filter its notes by that name.
_log = logging.getLogger("imusim.dataset.writer")


class DatasetExistsError(Exception):
    """The output folder exists and may not be replaced."""


class DatasetWriteError(OSError):
    """The file system refused the dataset (full disk, quota, permissions, ...).

    An :class:`OSError` with the original ``errno``, whose message names the cause, the output
    folder and the file being written, in one sentence; the original error is its
    ``__cause__``.
    """

    def __str__(self) -> str:
        return str(self.strerror)


_CAUSES = {
    errno.ENOSPC: ("no space left on device", "free some space there or choose another folder"),
    errno.EDQUOT: ("disk quota exceeded", "free some space there or choose another folder"),
    errno.EROFS: ("read-only file system", "choose a folder you can write to"),
    errno.EACCES: ("permission denied", "choose a folder you can write to"),
    errno.EPERM: ("operation not permitted", "choose a folder you can write to"),
    errno.ENAMETOOLONG: ("file name too long", "choose a shorter output path"),
    errno.ENOTDIR: ("a part of the path is a file, not a folder", "choose another output path"),
}


def write_error(exc: OSError, target: Path, what: str) -> DatasetWriteError:
    """``exc`` restated as one sentence naming the cause, ``target`` and ``what`` was written."""
    if isinstance(exc, DatasetWriteError):
        return exc
    code = exc.errno
    cause, advice = _CAUSES.get(
        code, (os.strerror(code).lower() if code else "input/output error", "try again")
    )
    detail = str(exc) or type(exc).__name__
    message = (
        f"{cause} while writing {target} ({what}: {detail}); nothing was written and an "
        f"existing dataset there is unchanged: {advice}."
    )
    err = DatasetWriteError(code or errno.EIO, message)
    err.__cause__ = exc
    return err


def _plain_names(names: Iterable[str], limit: int = 5) -> str:
    names = sorted(names)
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def _dataset_mismatch(path: Path) -> str | None:
    """Why the folder ``path`` may not be replaced, or None when it may.

    It may when it is empty, or when it holds exactly an imusim dataset: a ``manifest.json``
    that parses as JSON, states ``conventions.format`` ``imusim-dataset/...`` and lists its
    ``files``, and besides it exactly those files, no other file and no folder.
    """
    try:
        entries = {e.name: e.is_dir(follow_symlinks=False) for e in os.scandir(path)}
    except OSError as exc:
        return f"its contents cannot be listed ({exc.strerror or exc})"
    if not entries:
        return None
    if "manifest.json" not in entries:
        return f"it is not empty and has no manifest.json (it holds {_plain_names(entries)})"
    mpath = path / "manifest.json"
    if entries["manifest.json"] or not mpath.is_file():
        return "its manifest.json is not a file"
    try:
        if mpath.stat().st_size > _MANIFEST_MAX_BYTES:
            return "its manifest.json is far too large to be an imusim manifest"
        manifest = json.loads(mpath.read_text(encoding="utf-8"))
    except OSError as exc:
        return f"its manifest.json cannot be read ({exc.strerror or exc})"
    except UnicodeDecodeError:
        return "its manifest.json is not UTF-8 text"
    except ValueError as exc:  # json.JSONDecodeError
        return f"its manifest.json is not valid JSON ({exc})"
    conv = manifest.get("conventions") if isinstance(manifest, dict) else None
    fmt = conv.get("format") if isinstance(conv, dict) else None
    if not (isinstance(fmt, str) and fmt.startswith("imusim-dataset/")):
        return (
            "its manifest.json is not an imusim manifest (it has no conventions.format "
            "'imusim-dataset/...')"
        )
    files = manifest.get("files")
    if not isinstance(files, dict) or not all(
        isinstance(f, str) and f and f == os.path.basename(f) and f not in (".", "..")
        for f in files
    ):
        return (
            "its manifest.json is not an imusim manifest (it has no 'files' mapping of plain "
            "file names)"
        )
    folders = [n for n, is_dir in entries.items() if is_dir]
    if folders:
        return f"it holds folders that are not part of the dataset: {_plain_names(folders)}"
    extra = set(entries) - set(files) - {"manifest.json"}
    if extra:
        return f"it holds files that are not part of the dataset: {_plain_names(extra)}"
    missing = set(files) - set(entries)
    if missing:
        return f"files its manifest.json lists are missing: {_plain_names(missing)}"
    return None


def existing_ancestor(path) -> Path:
    """The nearest existing folder (or file) above a path that does not exist yet: where it
    would be created, or what blocks it (a file cannot hold a folder)."""
    ancestor = Path(os.path.abspath(path)).parent
    while not os.path.lexists(ancestor) and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    return ancestor


def check_output(out_dir: str | os.PathLike, force: bool) -> Path:
    """Check that a dataset may be written to ``out_dir``, before any computation.

    Creates, changes and deletes nothing.

    Parameters
    ----------
    out_dir : str or path-like
        Destination folder of the dataset.
    force : bool
        Allow replacing an existing dataset folder.

    Returns
    -------
    Path
        ``out_dir`` as a :class:`~pathlib.Path`.

    Raises
    ------
    DatasetExistsError
        If ``out_dir`` exists and ``force`` is false; if it exists and is not a directory (a
        file is never replaced), is a symbolic link or a mount point; if a folder it would be
        created in is a file; or if ``force`` is given but the folder is neither empty nor
        exactly an imusim dataset (see :func:`_dataset_mismatch`: a parseable ``manifest.json``
        with ``conventions.format`` ``imusim-dataset/...`` and a ``files`` mapping, and nothing
        in the folder but those files and the manifest), which protects e.g. a home folder or
        any folder that merely holds a ``manifest.json`` from being deleted.
    """
    out = Path(out_dir)
    if not os.path.lexists(out):
        ancestor = existing_ancestor(out)
        if not ancestor.is_dir():
            raise DatasetExistsError(
                f"{out} cannot be created: {ancestor} is a file, not a folder, so nothing can be "
                "written beneath it. Choose another output path."
            )
        return out
    if out.is_symlink():
        raise DatasetExistsError(
            f"{out} already exists and is a symbolic link; it is never replaced, even with "
            "--force, because the dataset would land beside its target instead of in it. Choose "
            "another output path or remove the link yourself."
        )
    if not out.is_dir():
        raise DatasetExistsError(
            f"{out} already exists and is not a directory; a dataset is a folder, so choose "
            "another output path or remove that file yourself (--force only replaces an "
            "existing dataset folder)."
        )
    if not force:
        raise DatasetExistsError(f"{out} already exists; pass --force to replace it.")
    if os.path.ismount(out):
        raise DatasetExistsError(
            f"{out} is a mount point; a dataset is written beside its folder and renamed into "
            "place, which a mount point does not allow, so it is not replaced even with "
            "--force. Choose a folder inside it as the output path."
        )
    reason = _dataset_mismatch(out)
    if reason is not None:
        raise DatasetExistsError(
            f"{out} already exists and is not an imusim dataset: {reason}. --force only "
            "replaces an empty folder or one holding exactly an imusim dataset (a manifest.json "
            "of conventions.format 'imusim-dataset/...' and the files it lists, nothing else), "
            "so it is left untouched; choose another output path or remove it yourself."
        )
    return out


def move_into_place(tmp: Path, out: Path, force: bool) -> Path | None:
    """Rename ``tmp`` to ``out``; return the path of the replaced dataset, to be deleted."""
    if not os.path.lexists(out):
        os.rename(tmp, out)
        return None
    check_output(out, force)  # it may have appeared, or changed, while we were computing
    aside = out.parent / f".{out.name[:_NAME_MAX]}.{_REPLACED}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    os.rename(out, aside)
    try:
        os.rename(tmp, out)
    except BaseException:
        os.rename(aside, out)
        raise
    return aside


def remove_replaced(aside: Path) -> None:
    """Delete the dataset that was replaced, if it still is exactly one (nothing else)."""
    reason = _dataset_mismatch(aside)
    if reason is None:
        shutil.rmtree(aside, ignore_errors=True)
    if os.path.lexists(aside):
        _log.warning(
            "note: the replaced dataset was kept as %s (%s); remove it yourself",
            aside,
            reason or "it could not be deleted",
        )


def make_parents(target: Path, created: list[Path]) -> None:
    """Create the missing folders above ``target``, recording in ``created`` those made here."""
    missing = []
    p = target.parent
    while not os.path.lexists(p) and p != p.parent:
        missing.append(p)
        p = p.parent
    for d in reversed(missing):
        try:
            os.mkdir(d)
        except FileExistsError:
            if not os.path.isdir(d):
                raise
            continue  # made by someone else meanwhile: not ours to remove
        created.append(d)


def remove_created(created: list[Path]) -> None:
    """Remove the folders this run created, deepest first, as long as they are empty."""
    for d in reversed(created):
        try:
            os.rmdir(d)
        except OSError:
            return  # someone put something there: it and the folders above it stay


def make_partial(target: Path, kind: str = _PARTIAL) -> Path:
    """Create the hidden folder the dataset (or, ``kind=EXPORT``, the export) is written into,
    beside ``target``."""
    prefix = f".{target.name[:_NAME_MAX]}.{kind}-{os.getpid()}-"
    return Path(tempfile.mkdtemp(prefix=prefix, dir=target.parent))


def lock(path: Path) -> int | None:
    """Hold an exclusive lock on the folder ``path`` while this process writes into it.

    The kernel drops the lock when the process ends, however it ends (SIGKILL too), and it holds
    across processes that cannot see each other's pids (containers sharing a volume), so a later
    run can tell a leftover from a write in progress. None where locks are not available.
    """
    if fcntl is None:
        return None
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)  # no locks on this file system: the pid in the name has to do
        return None
    return fd


def unlock(fd: int | None) -> None:
    if fd is not None:
        os.close(fd)


def _process_start(pid: int) -> float | None:
    """When process ``pid`` started [s since the epoch], from /proc; None if unknown."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read()
        # Fields after the command name (which may hold spaces and parentheses): the 22nd field
        # of the line, starttime in clock ticks since boot, is the 20th after it.
        ticks = int(stat[stat.rindex(b")") + 2 :].split()[19])
        with open("/proc/stat", "rb") as f:
            boot = next(int(line.split()[1]) for line in f if line.startswith(b"btime "))
        return boot + ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return None


def _owner_gone(pid: int, path: Path) -> bool:
    """True when the process that left ``path`` has certainly ended."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except OverflowError:
        return True  # no process can have that pid
    except PermissionError:
        pass  # alive, another user's: is it the writer, or a reuse of its pid?
    except OSError:
        return False
    started = _process_start(pid)
    try:
        changed = path.stat().st_mtime
    except OSError:
        return False
    # A process that started after the folder last changed did not write it: its pid was reused.
    return started is not None and started > changed + _PID_REUSE_MARGIN_S


def sweep_leftovers(parent: Path) -> None:
    """Remove the partial folders of runs that died in ``parent``, and say so.

    A leftover is a folder named like :func:`make_partial`'s or :func:`move_into_place`'s
    that no process holds locked (:func:`lock`) and whose process has ended; one of a live
    process is never touched. A replaced dataset is removed only when the dataset that replaced
    it is in place; otherwise it is the only copy, and is reported and kept.
    """
    try:
        with os.scandir(parent) as it:
            found = [
                (Path(e.path), m)
                for e in it
                if (m := _LEFTOVER.match(e.name)) and e.is_dir(follow_symlinks=False)
            ]
    except OSError:
        return
    flags = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_NOFOLLOW", 0)
    for path, m in found:
        pid = int(m["pid"])
        try:
            fd = os.open(path, flags)
        except OSError:
            continue
        try:
            if fcntl is not None:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    continue  # a live write holds it
                except OSError:
                    pass  # no locks on this file system: go by the pid alone
            if not _owner_gone(pid, path):
                continue
            if m["kind"] == _REPLACED:
                original = parent / m["name"]
                if not original.is_dir():
                    _log.warning(
                        "note: %s holds the dataset that process %d was replacing when it "
                        "stopped, and %s is missing; it is kept: rename it back to %s to "
                        "recover it",
                        path,
                        pid,
                        original,
                        original.name,
                    )
                    continue
                what = "a replaced dataset"
            elif m["kind"] == EXPORT:
                what = "an unfinished export"
            else:
                what = "an unfinished dataset"
            shutil.rmtree(path, ignore_errors=True)
            if os.path.lexists(path):
                _log.warning("note: could not remove %s, %s left by process %d", path, what, pid)
            else:
                _log.warning(
                    "note: removed %s, %s left behind by process %d, which is no longer running",
                    path,
                    what,
                    pid,
                )
        finally:
            os.close(fd)
