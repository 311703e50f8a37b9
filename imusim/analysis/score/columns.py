"""Checked access to the columns of a solution table, and the error of a solution.

Every value a score uses passes :meth:`Columns.get`: numeric, finite and within the range its
physics allows, or a :class:`SolutionError` naming the column and its first bad row, counted
from 1 (a CSV's first data row after the header is row 1), with the value as a plain number.
"""

from __future__ import annotations

import math

import numpy as np

from ...core.messages import num

__all__ = ["Columns", "SolutionError", "bound", "row", "show"]


class SolutionError(ValueError):
    """A solution that cannot be scored; ``str(e)`` is one paragraph naming the solution (file)
    and what is wrong, and how to give it instead."""

    def __init__(self, source, reason: str):
        self.source = str(source)
        self.reason = reason
        super().__init__(f"{self.source}: {reason}")

    def __str__(self) -> str:
        return f"{self.source}: {self.reason}"


def row(k) -> str:
    """A 0-based index as the user counts rows: from 1 (a CSV's header not counted)."""
    return f"row {int(k) + 1}"


def bound(x: float) -> str:
    """A bound as it is written: 1e10, 1e-15."""
    return f"{x:.0e}".replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")


def show(value) -> str:
    """A value in a message: a plain number (never ``np.float64(...)``), or text quoted."""
    if isinstance(value, str):
        return repr(str(value))  # np.str_ too, shown as the text it is
    if isinstance(value, bytes):
        return repr(bytes(value))
    try:
        return num(float(value))
    except (TypeError, ValueError):
        return repr(value)[:40]


def _first_non_number(raw) -> int | None:
    """The index of the first value of a column that is not a number, or None."""
    import pandas as pd

    try:
        series = pd.Series(np.asarray(raw, dtype=object))
        coerced = pd.to_numeric(series, errors="coerce")
    except (TypeError, ValueError):
        return None
    bad = np.flatnonzero((coerced.isna() & series.notna()).to_numpy())
    return int(bad[0]) if bad.size else None


class Columns:
    """Column access with the checks every column gets: numeric, finite, within its range."""

    def __init__(self, cols: dict, name: str, n: int):
        self.cols, self.name, self.n = cols, name, n

    def has(self, c) -> bool:
        return c in self.cols

    def get(self, c, low=-math.inf, high=math.inf, what="") -> np.ndarray:
        """Column ``c`` as floats, every value finite and within [low, high] (``what`` says the
        allowed range in words)."""
        raw = self.cols[c]
        try:
            x = np.asarray(raw, dtype=float).reshape(-1)
            if x.shape != (self.n,):
                raise ValueError
        except (TypeError, ValueError):
            k = _first_non_number(raw)
            at = f" ({show(raw[k])} at {row(k)})" if k is not None else ""
            raise SolutionError(
                self.name, f"column {c} is not numeric{at}; every value must be a number"
            ) from None
        bad = ~np.isfinite(x)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise SolutionError(
                self.name,
                f"column {c} holds {show(raw[k])} at {row(k)}; every value must be finite",
            )
        out = (x < low) | (x > high)
        if out.any():
            k = int(np.flatnonzero(out)[0])
            raise SolutionError(
                self.name,
                f"column {c} holds {show(x[k])} at {row(k)}, outside {what or 'its range'}",
            )
        return x
