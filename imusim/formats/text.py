"""Text output of the exports: CSV tables and YAML numbers that read back to the same float64.

:class:`CsvTable` writes a delimited text file window by window (the CSV export and EuRoC's
``data.csv``), every float in the shortest form that reads back to the same
double, always with a ``.`` or an exponent so that readers that infer column types take it for a
float.  :func:`yaml_number` is the same promise for a number in a YAML file.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["CsvTable", "yaml_number"]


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
