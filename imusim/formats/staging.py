"""Atomic output: an export is built beside its target and moved into place when complete.

:func:`check_target` decides, before anything is written, whether an export may be written to a
path.  :class:`Staging` builds the export in a hidden folder beside the target and renames it
into place when complete; on any failure or interrupt it removes what it made.  It replaces only
an earlier export of the same format, recognised by the marker file :data:`MARKER` that lists
what that export wrote.  The folder is made, locked and swept as a dataset's partial folder is
(:mod:`imusim.dataset.folders`).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..dataset import folders
from .errors import ExportError, ExportExistsError

__all__ = ["MARKER", "Staging", "check_target"]

#: The file each export writes into its folder: format, imusim version, the dataset exported and
#: every file written (relative paths).  ``--force`` replaces a folder only when this file says
#: it holds an export of the same format and the folder holds nothing else.
MARKER = ".imusim-export.json"
_MARKER_MAX_BYTES = 1 << 24  # a real marker of a 10-day KITTI export is ~10 MB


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
