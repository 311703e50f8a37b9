"""A dataset folder: written, checked and read.

* :mod:`~imusim.dataset.writer`: the streamed Parquet writer and the manifest;
* :mod:`~imusim.dataset.folders`: output folders that appear atomically, locks and sweeps;
* :mod:`~imusim.dataset.ownership`: what imusim wrote, and folders it may not nest in;
* :mod:`~imusim.dataset.manifest`: every manifest field a command reads, checked;
* :mod:`~imusim.dataset.read`: the checker and the readers (:func:`load`, :class:`Dataset`).
"""
