"""The progress of an export: the caller's ``progress(done, total)``, a tqdm bar, or nothing.

:class:`Progress` calls the caller's callback after every window, or shows a tqdm bar on stderr
when there is none, stderr is a terminal and tqdm is installed, or shows nothing (``quiet``).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

__all__ = ["Progress"]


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
