"""Monte Carlo batches: N complete datasets of one profile, on all the cores or on a Dask cluster.

``generate_batch(profile, out, runs)`` writes ``out/run=00000/``, ``out/run=00001/``, ... each a
complete dataset (its own ``manifest.json``), and ``out/batch.json``, which lists the runs, their
seeds and the sha256 of their files.  The folder names are Hive partitions, so every reader of
Hive-partitioned Parquet sees one table per file name with a ``run`` column::

    pyarrow.dataset.dataset(imusim.batch.table_files(out, "imu"), partitioning="hive",
                            partition_base_dir=str(out))  # or imusim.batch.read_table(out, "imu")
    duckdb: SELECT * FROM read_parquet('out/run=*/imu.parquet', hive_partitioning = true,
                                       hive_types = {'run': INTEGER})
    polars: pl.scan_parquet("out/run=*/imu.parquet", hive_partitioning=True,
                            hive_schema={"run": pl.Int32})

(the five zero-padded digits keep the folders in run order in a listing; DuckDB and polars
then infer a string unless told the type, as above).

Seeds.  Run ``i`` of a batch of base seed ``s`` has the integer seed
``numpy.random.SeedSequence(s).spawn(N)[i].generate_state(1)[0]`` (a uint32), i.e. the first
word of ``SeedSequence(s, spawn_key=(i,))``: it depends on ``s`` and ``i`` only, not on N, so a
batch can be extended and its runs are statistically independent streams.  ``batch.json``
records the entropy and spawn key of every run.

The bytes do not depend on the number of workers nor on where a run executed: every run is a
pure function of the profile, its seed and the writer settings, written by
:func:`imusim.dataset.writer.write_dataset` (atomic: a run folder appears only when complete), and
``batch.json`` holds no time or host.  A rerun of the same request keeps every run that passes
:func:`imusim.dataset.check.check_dataset` and whose manifest is the one the request gives, and
redoes the others (damaged, or never finished), deleting only imusim's files: a run folder
to redo that holds anything else refuses the batch before any change
(:mod:`imusim.batch_folder`), and one process at a time writes a batch folder.

One executor abstraction (:class:`Executor`) runs the tasks of a batch and of
:mod:`imusim.analysis.montecarlo`: :class:`LocalExecutor`, a pool of forked processes that never
outlive
the call, and :class:`DaskExecutor`, the workers of an existing ``dask.distributed`` cluster
(``pip install 'imusim[dask]'``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .batch_folder import (
    BATCH_FILE,
    BATCH_FORMAT,
    CLAIM_FILE,
    BatchError,
    prepare,
    remove_run,
    run_folders,
    run_name,
    write_json,
)
from .core.interrupt import worker_signals
from .dataset.ownership import release
from .windows import frozen_heap

__all__ = [
    "BATCH_FILE",
    "MAX_BATCH_RUNS",
    "BatchError",
    "DaskExecutor",
    "DaskMissingError",
    "Executor",
    "LocalExecutor",
    "executor_for",
    "generate_batch",
    "read_table",
    "run_name",
    "run_seed",
    "table_files",
]

#: Most runs of a batch: the run folders are named with five digits.
MAX_BATCH_RUNS = 100_000


class DaskMissingError(ImportError):
    """``--scheduler`` needs dask.distributed, which is not installed."""


def run_seed(seed: int, i: int) -> int:
    """The integer seed of run ``i`` of a batch of base seed ``seed``.

    ``SeedSequence(seed).spawn(N)[i]`` is ``SeedSequence(seed, spawn_key=(i,))`` for any
    ``N > i``; its first 32-bit word is the run's seed.
    """
    return int(np.random.SeedSequence(int(seed), spawn_key=(int(i),)).generate_state(1)[0])


# --------------------------------------------------------------------------------------------
# Executors
# --------------------------------------------------------------------------------------------


class Executor:
    """Runs ``fn(shared, item)`` for every item, yielding ``(item, result)`` as runs finish.

    ``shared`` is what every task needs (a profile, the ideal IMU of a span); it is handed to
    the workers once, not per task.  Whatever ends the iteration (an exception in a task, a
    KeyboardInterrupt, the caller closing the generator), the executor's workers stop working
    on the call before it returns.
    """

    #: How many tasks run at once.
    workers: int = 1

    def map_unordered(
        self, fn: Callable[[Any, Any], Any], items: Iterable, shared: Any = None
    ) -> Iterator[tuple[Any, Any]]:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


#: Most items per chunk of the local pool (see :meth:`LocalExecutor.map_unordered`).
MAX_CHUNK = 64

_TASK: tuple[Callable, Any] | None = None  # set before the pool forks: inherited, not pickled


def _pool_task(item):
    fn, shared = _TASK
    return item, fn(shared, item)


class LocalExecutor(Executor):
    """A pool of ``jobs`` forked processes (default: the machine's cores); one runs in-process.

    The pool is made per call and terminated and reaped in a ``finally``, under the signal
    guard of :mod:`imusim.core.interrupt` (a SIGTERM of default disposition becomes an exception for
    the cleanup and is delivered again afterwards), so no worker outlives the call.
    """

    def __init__(self, jobs: int | None = None, chunksize: int | None = None) -> None:
        self.workers = max(1, int(jobs) if jobs else (os.cpu_count() or 1))
        self.chunksize = chunksize

    def map_unordered(self, fn, items, shared=None):
        global _TASK
        if not hasattr(items, "__len__"):
            items = list(items)  # a range stays a range: a million runs need no list
        workers = min(self.workers, len(items))
        if workers <= 1:
            for item in items:
                yield item, fn(shared, item)
            return
        import multiprocessing as mp

        from .core.interrupt import SignalGuard

        # A few chunks per worker amortize the pickling; the cap keeps the results that a
        # caller reducing in item order holds for a slow chunk few, whatever the item count.
        chunk = self.chunksize or min(MAX_CHUNK, max(1, len(items) // (4 * workers)))
        with SignalGuard():
            # Set for the whole call: a worker that dies is replaced by a new fork, which must
            # find the task too.
            _TASK = (fn, shared)
            try:
                with frozen_heap():
                    pool = mp.get_context("fork").Pool(workers, initializer=worker_signals)
                try:
                    yield from pool.imap_unordered(_pool_task, items, chunksize=chunk)
                    pool.close()
                    pool.join()
                finally:
                    pool.terminate()
                    pool.join()
            finally:
                _TASK = None


def _dask_task(item, fn, shared):
    return item, fn(shared, item)


def _import_distributed():
    try:
        import distributed
    except ImportError as exc:
        raise DaskMissingError(
            "--scheduler runs the runs on a Dask cluster and needs dask.distributed, which is "
            "not installed: pip install 'imusim[dask]' (or run without --scheduler, on this "
            "machine's cores)"
        ) from exc
    return distributed


class DaskExecutor(Executor):
    """The workers of an existing ``dask.distributed`` cluster at ``address`` (or a Client).

    Every worker must see the output path (a shared file system).  ``shared`` is scattered to
    the workers once; the tasks are impure (``pure=False``) so that none is taken from a cache.
    Remaining tasks are cancelled when the iteration ends early.
    """

    def __init__(self, address) -> None:
        distributed = _import_distributed()
        self._own = not isinstance(address, distributed.Client)
        if self._own:
            try:
                self.client = distributed.Client(address, set_as_default=False, timeout="10s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise BatchError(
                    f"cannot reach the Dask scheduler at {address} ({exc}); start one "
                    "(dask scheduler, then dask worker on every machine) or correct --scheduler"
                ) from exc
        else:
            self.client = address
        self.workers = max(1, sum(self.client.nthreads().values()))

    def map_unordered(self, fn, items, shared=None):
        from distributed import as_completed

        items = iter(items)
        shared_f = self.client.scatter(shared, broadcast=True) if shared is not None else None

        def submit(item):
            return self.client.submit(_dask_task, item, fn=fn, shared=shared_f, pure=False)

        # A bounded number of tasks in flight, topped up as they finish: the scheduler and
        # this process hold a few per worker, not one per run of a million-run analysis.
        running = [submit(item) for item in itertools.islice(items, 4 * self.workers)]
        if not running:
            return
        pending = as_completed(running, loop=self.client.loop)
        try:
            for fut in pending:
                running.remove(fut)
                yield fut.result()
                for item in itertools.islice(items, 1):
                    nxt = submit(item)
                    running.append(nxt)
                    pending.add(nxt)
        finally:
            self.client.cancel(running)

    def close(self) -> None:
        if self._own:
            self.client.close()


def executor_for(jobs: int | None = None, scheduler=None, chunksize: int | None = None):
    """:class:`DaskExecutor` on ``scheduler`` when given, else :class:`LocalExecutor` (jobs)."""
    if scheduler is not None:
        return DaskExecutor(scheduler)
    return LocalExecutor(jobs, chunksize)


# --------------------------------------------------------------------------------------------
# Batches
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _BatchJob:
    """What every run of a batch shares (pickled once to each worker)."""

    profile: Any  # a validated Profile, so that a remote worker needs no profile file
    out: str
    seed: int
    rate_hz: float | None
    imu: str | None
    duration_s: float | None
    compression: str | None
    redo: bool
    # The file names imusim writes in a run folder: a redone run removes these and no others.
    names: frozenset = frozenset()
    # --jobs J bounds the cores: a run computes its windows and writes its files in one thread
    # (measured on car.yaml: 11% less time per run than with writer threads, even alone).
    window_workers: int | None = 1
    writer_threads: bool = False


def _normal(obj) -> Any:
    """``obj`` as it reads back from JSON (tuples as lists, numpy scalars as numbers)."""
    from .dataset.table_writer import _dumps

    return json.loads(_dumps(obj, None))


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(8 << 20):
            h.update(block)
    return h.hexdigest()


def _plan(job: _BatchJob, seed: int):
    from .pipeline import plan

    return plan(job.profile, seed=seed, rate_hz=job.rate_hz, imu=job.imu, duration_s=job.duration_s)


#: Largest truth [bytes] a worker keeps for the runs of a batch.  Every run of a batch has the
#: same truth (only the seeds differ), so each worker process computes it once: car.yaml's
#: 104,275 epochs are 22 MB, and a 1 kHz hour (750 MB) is computed run by run instead.
TRUTH_CACHE_BYTES = 128 << 20

_truth: tuple[Any, list] | None = None  # (the batch it is the truth of, its windows)


def _shared_truth(job: _BatchJob, run) -> list | None:
    """The truth windows of the batch's runs, computed by the first run of this process."""
    global _truth
    from .nav.inverse import COLUMNS, truth_window
    from .pipeline import imu_true_rate, window_bounds

    rate = imu_true_rate(run.profile)  # a clocked IMU samples at its true rate
    if job.window_workers != 1:
        return None  # a batch of one run spreads its windows over the cores instead
    if run.traj.n_epochs(rate) * len(COLUMNS) * 8 > TRUTH_CACHE_BYTES:
        return None
    key = (job.profile.model_dump_json(), job.rate_hz, job.imu, job.duration_s)
    if _truth is None or _truth[0] != key:
        _truth = None  # another batch's: let it go before this one is computed
        windows = [truth_window(run.traj, rate, k0, k1) for k0, k1 in window_bounds(run.traj, rate)]
        for window in windows:
            for column in window.values():
                column.flags.writeable = False  # shared by the runs: a sensor must not write
        _truth = (key, windows)
    return _truth[1]


def _forget_truth() -> None:
    global _truth
    _truth = None


def _checked(folder: Path, run) -> tuple[dict | None, str]:
    """The manifest of the run folder when it is the complete, undamaged run ``run`` (else
    None), and why it is not, in words."""
    from .dataset.check import DatasetError, check_dataset

    try:
        manifest = check_dataset(folder)
    except (DatasetError, OSError, ValueError) as exc:
        return None, f"it is damaged or unfinished: {exc}"
    expected = _normal({**run.manifest, "conventions": run.conventions})
    found = {k: v for k, v in manifest.items() if k != "files"}
    if found != expected:
        return None, "its manifest is not the one this request gives"
    return manifest, ""


def _complete(folder: Path, run) -> dict | None:
    """The manifest of the run folder when it is the complete, undamaged run ``run``."""
    return _checked(folder, run)[0]


def _why_redone(job: _BatchJob, i: int) -> str | None:
    """Why the existing run folder ``i`` would be redone, or None when it is kept."""
    folder = Path(job.out) / run_name(i)
    if not folder.is_dir():
        return "it is not a folder"
    manifest, why = _checked(folder, _plan(job, run_seed(job.seed, i)))
    return None if manifest is not None else why


def _record(i: int, seed: int, folder: Path, manifest: dict, kept: bool) -> dict:
    files = {name: entry["sha256"] for name, entry in manifest["files"].items()}
    files["manifest.json"] = _sha256(folder / "manifest.json")
    return {"run": i, "path": folder.name, "seed": seed, "files": files, "kept": kept}


def _batch_run(job: _BatchJob, i: int) -> dict:
    """Run ``i`` of the batch: kept when complete and the request's, else (re)written."""
    from .dataset.writer import write_dataset

    seed = run_seed(job.seed, i)
    run = _plan(job, seed)
    folder = Path(job.out) / run_name(i)
    if os.path.lexists(folder):
        manifest = None if job.redo else _complete(folder, run)
        if manifest is not None:
            return _record(i, seed, folder, manifest, kept=True)
        # Damaged, unfinished or of another request: it is redone from scratch, removing only
        # imusim's files (prepare refused the batch if the folder held anything else).
        why = "--force redoes every run" if job.redo else "it is damaged or unfinished"
        remove_run(folder, job.names, why)
    write_dataset(
        folder,
        run.chunks(workers=job.window_workers, truth=_shared_truth(job, run)),
        run.manifest,
        tables=run.tables,
        conventions=run.conventions,
        compression=job.compression,
        threads=job.writer_threads,
    )
    manifest = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    return _record(i, seed, folder, manifest, kept=False)


def generate_batch(
    profile,
    out,
    runs: int,
    seed: int = 0,
    jobs: int | None = None,
    scheduler=None,
    *,
    rate_hz: float | None = None,
    imu: str | None = None,
    duration_s: float | None = None,
    compression: str | None = None,
    force: bool = False,
    progress: Callable[[dict], None] | None = None,
) -> dict:
    """Write ``runs`` complete datasets of ``profile`` as ``out/run=NNNNN/`` and ``batch.json``.

    Parameters
    ----------
    profile : str, Path, dict or Profile
        As for :func:`imusim.pipeline.generate`.
    out : str or Path
        The batch folder (created; an existing batch of the same request is resumed).
    runs : int
        Number of runs, within [1, MAX_BATCH_RUNS].
    seed : int
        Base seed; run i has the seed :func:`run_seed` (seed, i).
    jobs : int, optional
        Local worker processes (default: the machine's cores); ignored with ``scheduler``.
    scheduler : str or distributed.Client, optional
        Address of a Dask scheduler (``tcp://host:8786``): the runs are tasks on its workers,
        which must see ``out``.
    rate_hz, imu, duration_s, compression
        As for :func:`imusim.pipeline.generate`, the same for every run.
    force : bool
        Redo the runs of a batch of another request in ``out``, and remove runs beyond ``runs``
        (only what imusim wrote is ever removed).
    progress : callable, optional
        Called in the caller's process with the record of each finished run.

    Returns
    -------
    dict
        The batch manifest, as written to ``out/batch.json``.

    Raises
    ------
    BatchError
        ``out`` may not hold the batch (not a batch's folder, inside an imusim dataset or batch,
        claimed by another batch being written, or a run folder to redo holds something imusim
        did not write: :mod:`imusim.batch_folder`); nothing is changed.
    imusim.pipeline.DurationError
        ``duration_s`` is longer than the profile; nothing is written.
    imusim.profile.model.ProfileError, ValueError
        Bad profile or argument; nothing is written.
    DaskMissingError
        ``scheduler`` given without dask.distributed installed.
    """
    from . import __version__
    from .dataset.table_writer import parquet_options
    from .pipeline import resolve

    integer = isinstance(runs, (int, np.integer)) and not isinstance(runs, bool)
    if not integer or not 1 <= runs <= MAX_BATCH_RUNS:
        raise ValueError(f"runs must be an integer within [1, {MAX_BATCH_RUNS}], got {runs!r}")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"the seed must be a non-negative integer, got {seed!r}")
    parquet_options(compression)  # an unknown codec fails here, before anything is written
    resolved, _ = resolve(profile, rate_hz)
    job = _BatchJob(resolved, "", int(seed), rate_hz, imu, duration_s, compression, False)
    first = _plan(job, run_seed(seed, 0))  # a bad profile or override fails before any write
    request = _normal(
        {
            "imusim_version": __version__,
            **first.profile.source_record,
            "profile": first.profile.resolved(),
            "seed": int(seed),
            "imu_rate_hz": first.manifest["imu_rate_hz"],
            "duration_s": first.manifest["duration_s"],
            "compression": compression if compression is not None else "default",
        }
    )
    # The executor first: a missing dask or an unreachable scheduler fails before any folder.
    with executor_for(jobs, scheduler, chunksize=1) as ex:
        out = Path(os.path.abspath(out))
        job = dataclasses.replace(job, out=str(out))
        redo, names, held = prepare(
            out, request, runs, force, lambda i: _why_redone(job, i), first.tables
        )
        try:
            # --jobs J bounds the cores: J runs share them, one thread each.  Only a single run
            # with the cores unbounded spreads its windows and its writing over them, as
            # generate does.
            single = runs == 1 and jobs is None and scheduler is None
            job = dataclasses.replace(
                job, redo=redo, names=names, window_workers=None if single else 1,
                writer_threads=single,
            )  # fmt: skip
            return _run_batch(ex, job, request, runs, progress)
        finally:
            release(out, CLAIM_FILE, held)


def _run_batch(ex: Executor, job: _BatchJob, request: dict, runs: int, progress) -> dict:
    """The runs of a prepared batch (its folder claimed), and its ``batch.json``."""
    out, seed = Path(job.out), job.seed
    listing = [
        {"run": i, "path": run_name(i), "seed": run_seed(seed, i), "entropy": int(seed),
         "spawn_key": [i]}
        for i in range(runs)
    ]  # fmt: skip
    batch = {
        "format": BATCH_FORMAT,
        "request": request,
        "runs": runs,
        "seeding": "run i: numpy.random.SeedSequence(seed, spawn_key=(i,))"
        ".generate_state(1)[0] (= SeedSequence(seed).spawn(runs)[i])",
        "partitioning": "hive: run=NNNNN/<table>.parquet, run = i",
        "complete": False,
        "run_list": listing,
    }
    write_json(out / BATCH_FILE, batch)  # what a rerun compares its request to
    records: dict[int, dict] = {}
    try:
        for _, rec in ex.map_unordered(_batch_run, range(runs), job):
            records[rec["run"]] = rec
            if progress is not None:
                progress(rec)
    finally:
        _forget_truth()  # computed here when the runs ran in this process
    for entry in listing:
        entry["files"] = records[entry["run"]]["files"]
    batch["complete"] = True
    write_json(out / BATCH_FILE, batch)
    return batch


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


def table_files(out, table: str) -> list[str]:
    """The files of ``table`` of every run of the batch ``out``, in run order."""
    out = Path(out)
    return [str(out / run_name(i) / f"{table}.parquet") for i in run_folders(out)
            if (out / run_name(i) / f"{table}.parquet").is_file()]  # fmt: skip


def read_table(out, table: str):
    """``table`` of every run as one :class:`pyarrow.Table` with an int32 ``run`` column."""
    import pyarrow as pa
    import pyarrow.dataset as pads

    part = pads.partitioning(pa.schema([("run", pa.int32())]), flavor="hive")
    files = table_files(out, table)
    return pads.dataset(files, partitioning=part, partition_base_dir=str(out)).to_table()
