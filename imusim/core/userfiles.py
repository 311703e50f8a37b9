"""Reading a file the user named: a regular file only, never blocking, never read past a bound.

A path in a profile (``trajectory.file``), on the command line (``--keys``, a solution) or inside
a dataset can name anything: a FIFO that blocks ``open`` until a writer comes, ``/dev/zero`` that
never ends, a directory, a socket.  Every reader of a user's file goes through :func:`open_regular`
or :func:`read_bounded`, so that such a path is one clear error instead of a hang or an exhausted
machine.  Standard library only, so that every layer can use it.
"""

from __future__ import annotations

import io
import os
import stat

__all__ = ["UserFileError", "open_regular", "read_bounded"]


class UserFileError(ValueError):
    """A user's file that cannot be read as asked: ``str(e)`` is what is wrong, in words.

    The caller puts it into its own one-paragraph error, with the file and the key or flag.
    """


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    return "not a regular file"


def open_regular(path, max_bytes: int) -> io.BufferedReader:
    """Open ``path`` for binary reading if it is a regular file of at most ``max_bytes``.

    The file is opened with ``O_NONBLOCK`` (a FIFO then opens at once instead of waiting for a
    writer) and checked with ``fstat`` on the open descriptor, so that what is checked is what is
    read.  Raises :class:`UserFileError` for a missing, unreadable, special or oversized file.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(os.fspath(path), flags)
    except FileNotFoundError:
        raise UserFileError("no such file") from None
    except IsADirectoryError:
        raise UserFileError("is a directory, not a file") from None
    except PermissionError:
        raise UserFileError("permission denied") from None
    except OSError as exc:
        raise UserFileError(f"cannot be opened: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise UserFileError(f"is {_kind(st.st_mode)}; only a regular file is read")
        if st.st_size > max_bytes:
            raise UserFileError(
                f"is {st.st_size:,} bytes, larger than the {max_bytes:,} bytes read at most"
            )
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bounded(path, max_bytes: int) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (see :func:`open_regular`).

    At most one byte past the bound is read, so a file that grows while it is read is refused
    too, and nothing is ever read whole that is larger than the bound.
    """
    with open_regular(path, max_bytes) as f:
        try:
            raw = f.read(max_bytes + 1)
        except OSError as exc:
            raise UserFileError(f"cannot be read: {exc.strerror or exc}") from None
    if len(raw) > max_bytes:
        raise UserFileError(f"is larger than the {max_bytes:,} bytes read at most")
    return raw
