"""All the cores for one run: the truth windows evaluated ahead of the sensors.

A window's truth is a pure function of the trajectory and its epochs
(:func:`imusim.nav.inverse.truth_window`), so windows k+1, k+2, ... can be computed while the caller
applies the sensors to window k and the writer encodes it; the values are the serial ones, bit
for bit, and the sensors, which carry state from window to window, still see them in order.

On Linux (elsewhere only with ``PROCESSES = True``: macOS's system libraries are not all safe in
a forked child, which is why Python no longer forks there by default), the windows are computed
by forked worker processes into slots of memory shared with this process: each worker evaluates
its window in cache-sized blocks with a GIL of its own, and the caller receives arrays that are
views of the slot, with nothing pickled or copied.  A slot is reused once the last array viewing
it is gone (the writer has encoded it).  Measured on 2 cores, 600 s of drive_1h at 1 kHz with
the tactical IMU: 0.75 s with two worker processes, 1.08 s with two threads, which share one GIL
and whose small steps wait for each other, 1.11 s in one thread (benchmarks/parallel_windows.py).
Elsewhere, or when this process already runs other threads (forking those is unsafe) or is
itself a pool's worker, threads compute whole windows instead.
"""

from __future__ import annotations

import contextlib
import gc
import mmap
import multiprocessing as mp
import os
import sys
import threading
import weakref
from collections import deque

import numpy as np

from .core.interrupt import worker_signals
from .nav.inverse import COLUMNS, truth_window

__all__ = ["MAX_WORKERS", "PROCESSES", "frozen_heap", "truth_windows", "window_workers"]

#: Whether the windows are computed in worker processes: None on Linux when this process runs no
#: other thread, False for threads (True forks even beside other threads, or on macOS).
PROCESSES: bool | None = None

#: Most workers for one run.  The caller's thread applies the sensors in order and each table has
#: one writer thread, so those bound a run: drive_1h at 1 kHz with the tactical IMU takes 4.7 s
#: of CPU in the workers against 1.4 s in the caller's thread and 1.2 s in the truth table's
#: writer (measured with thread_time), so four workers keep up with them.  More would only hold
#: more windows in memory (two per worker ahead).
MAX_WORKERS = 4


def window_workers() -> int:
    """Workers that evaluate the truth windows of a run ahead of the sensors: the cores."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on every platform
        return max(1, os.cpu_count() or 1)


def truth_windows(traj, rate_hz, bounds, workers):
    """:func:`truth_window` of every ``(k0, k1)`` of ``bounds``, in order.

    ``workers`` processes (or threads, see the module) compute the windows ahead; at most a few
    windows per worker wait (bounded memory), and the workers are stopped when the caller stops
    early.  Callers must not modify the arrays (they may be shared with a worker's slot).
    """
    workers = min(int(workers), MAX_WORKERS, len(bounds))
    if workers <= 1:
        return (truth_window(traj, rate_hz, k0, k1) for k0, k1 in bounds)
    if _can_fork() if PROCESSES is None else PROCESSES:
        return _forked_windows(traj, rate_hz, bounds, workers)
    return _threaded_windows(traj, rate_hz, bounds, workers)


@contextlib.contextmanager
def frozen_heap():
    """Around a fork: the objects this process holds are left out of the children's garbage
    collections, which would write to them, and so copy every page the children share with it.

    Measured: 100 runs of car.yaml with ``--jobs 2`` take 3-4% less time (gc.freeze, Python's
    advice for processes that fork without exec).  This process collects them as before.
    """
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def _can_fork() -> bool:
    # A fork copies only the forking thread: another thread's locks (a writer's, a logging
    # handler's) could be held for ever in the child.  And a daemonic process (a worker of a
    # multiprocessing pool) may not have children.
    return (
        sys.platform.startswith("linux")
        and threading.active_count() == 1
        and not mp.current_process().daemon
    )


# --------------------------------------------------------------------------------------------
# Worker processes
# --------------------------------------------------------------------------------------------

_STOP = None


def _worker(conn, others, traj, rate_hz, slots) -> None:
    """A forked worker: fill slot s with window (k0, k1) for every request, until told to stop."""
    worker_signals()
    for other in others:  # the parent's ends: so that the parent's death reads as EOF here
        other.close()
    while True:
        try:
            request = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            return
        if request is _STOP:
            return
        slot, k0, k1 = request
        try:
            truth_window(traj, rate_hz, k0, k1, out=_views(slots[slot], k1 - k0))
            reply = (slot, None)
        except BaseException as exc:  # noqa: BLE001 - handed to the parent, which raises it
            reply = (slot, exc)
        try:
            try:
                conn.send(reply)
            except OSError:
                raise
            except Exception:  # noqa: BLE001 - an exception that does not pickle
                conn.send((slot, RuntimeError(f"{type(reply[1]).__name__}: {reply[1]}")))
        except OSError:  # the parent is gone
            return


def _views(buffer, n: int) -> dict:
    """The columns of an n-epoch window as consecutive float64 arrays of a slot."""
    base = np.frombuffer(buffer, dtype=np.float64, count=len(COLUMNS) * n)
    return {name: base[i * n : (i + 1) * n] for i, name in enumerate(COLUMNS)}


class _Slots:
    """Shared memory for the windows in flight; a slot is free again when its arrays are gone.

    Only the main thread takes slots and makes their views; a slot in use holds a weak
    reference to its views' base array, which any thread (a writer's) may drop.  No callback
    runs when it goes: Python would run a signal handler inside such a callback too, and drop
    the exception it raises (:class:`imusim.core.interrupt.SignalGuard`).
    """

    _COMPUTING = staticmethod(lambda: True)  # taken, its views not made yet

    def __init__(self, count: int, epochs: int) -> None:
        # Anonymous shared mappings: inherited by the forked workers, gone with the last view.
        self.buffers = [mmap.mmap(-1, len(COLUMNS) * epochs * 8) for _ in range(count)]
        self._use: list = [None] * count  # None, _COMPUTING, or a weak reference to the base

    def take(self) -> int | None:
        for slot, use in enumerate(self._use):
            if use is None or use() is None:
                self._use[slot] = self._COMPUTING
                return slot
        return None

    def columns(self, slot: int, n: int) -> dict:
        cols = _views(self.buffers[slot], n)
        # Every view shares one base array: when the last view goes, the base goes, and the
        # slot can take another window.
        self._use[slot] = weakref.ref(cols[COLUMNS[0]].base)
        return cols


def _forked_windows(traj, rate_hz, bounds, workers):
    """The windows from ``workers`` forked processes, dealt round robin, two per worker ahead."""
    ctx = mp.get_context("fork")
    epochs = max(k1 - k0 for k0, k1 in bounds)
    ahead = 2 * workers
    # The windows ahead, plus those the caller still holds: the sensors' window and the writer's
    # queue of two per table, and the one it is encoding.
    slots = _Slots(ahead + 4, epochs)
    procs, conns = [], []
    try:
        with frozen_heap():
            for _ in range(workers):
                parent, child = ctx.Pipe()
                conns.append(parent)
                p = ctx.Process(
                    target=_worker,
                    args=(child, conns, traj, rate_hz, slots.buffers),
                    name="imusim-window",
                    daemon=True,
                )
                p.start()
                child.close()
                procs.append(p)
        pending: deque = deque()  # (index, slot or None) in window order
        sent = 0

        def top_up():
            nonlocal sent
            while sent < len(bounds) and len(pending) < ahead:
                slot = slots.take()
                if slot is None:
                    if not pending:
                        # The caller holds every slot (it keeps the windows): compute the next
                        # one here rather than wait for a slot that may never come back.
                        pending.append((sent, None))
                        sent += 1
                    return
                try:
                    conns[sent % workers].send((slot, *bounds[sent]))
                except OSError:
                    raise _ended(procs[sent % workers]) from None
                pending.append((sent, slot))
                sent += 1

        top_up()
        while pending:
            index, slot = pending.popleft()
            k0, k1 = bounds[index]
            if slot is None:
                window = truth_window(traj, rate_hz, k0, k1)
            else:
                _receive(conns[index % workers], procs[index % workers], slot)
                window = slots.columns(slot, k1 - k0)
            top_up()
            yield window
    finally:
        for conn in conns:
            try:
                conn.send(_STOP)
            except OSError:
                pass
        for p in procs:
            p.join(timeout=0.05)
            if p.is_alive():  # stopped early, in the middle of a window
                p.terminate()
                p.join()
        for conn in conns:
            conn.close()


def _ended(proc) -> RuntimeError:
    proc.join(timeout=1.0)  # its exit code
    return RuntimeError(
        f"a worker process computing truth windows ended (exit code {proc.exitcode}); run "
        "again with one worker (workers=1) to see why"
    )


def _receive(conn, proc, slot: int) -> None:
    try:
        got, error = conn.recv()
    except (EOFError, OSError):
        raise _ended(proc) from None
    if error is not None:
        raise error
    if got != slot:  # one request at a time per pipe, answered in order
        raise RuntimeError(f"a truth-window worker answered for slot {got}, not {slot}")


# --------------------------------------------------------------------------------------------
# Threads
# --------------------------------------------------------------------------------------------


def _threaded_windows(traj, rate_hz, bounds, workers):
    """The windows from ``workers`` threads: numpy releases the GIL in its large operations."""
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(workers, thread_name_prefix="imusim-window")
    pending: deque = deque()
    todo = iter(bounds)
    # Whole windows: threads sharing the GIL lose more to small steps than the cache saves.
    try:
        for k0, k1 in todo:
            pending.append(pool.submit(truth_window, traj, rate_hz, k0, k1, 0))
            if len(pending) > workers:
                break
        while pending:
            window = pending.popleft().result()
            nxt = next(todo, None)
            if nxt is not None:
                pending.append(pool.submit(truth_window, traj, rate_hz, *nxt, 0))
            yield window
    finally:
        for f in pending:
            f.cancel()
        pool.shutdown(wait=True)
