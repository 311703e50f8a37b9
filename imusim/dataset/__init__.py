"""A dataset folder: written, checked and read.

* :mod:`~imusim.dataset.writer`: the streamed, atomic write of a dataset folder and its manifest;
* :mod:`~imusim.dataset.table_writer`: one table's Parquet file, its codec settings and sha256;
* :mod:`~imusim.dataset.folders`: output folders that appear atomically, locks and sweeps;
* :mod:`~imusim.dataset.ownership`: what imusim wrote, and folders it may not nest in;
* :mod:`~imusim.dataset.manifest`: every manifest field a command reads, checked;
* :mod:`~imusim.dataset.check`: the checker (:func:`check_dataset`, :class:`DatasetError`);
* :mod:`~imusim.dataset.read`: the reader into pandas (:func:`load`, :class:`Dataset`);
* :mod:`~imusim.dataset.arrays`: the tables as numpy arrays (:func:`read_table`,
  :func:`iter_row_groups`, :func:`column_units`).

``from imusim.dataset import load, check_dataset`` is the short path for users; the names are
imported on first use, so that importing one submodule does not import them all.
"""

from ..core.lazy import lazy_exports as _lazy_exports

__all__ = [
    "Dataset",
    "DatasetError",
    "DatasetNotFoundError",
    "check_dataset",
    "column_units",
    "iter_row_groups",
    "load",
    "read_table",
]

#: The public names and the submodule each comes from, imported when first asked for.
_LAZY = {
    "Dataset": "read",
    "load": "read",
    "DatasetError": "check",
    "DatasetNotFoundError": "check",
    "check_dataset": "check",
    "read_table": "arrays",
    "iter_row_groups": "arrays",
    "column_units": "arrays",
}
__getattr__, __dir__ = _lazy_exports(__name__, _LAZY)
