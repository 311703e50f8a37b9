"""All the cores for one run: truth windows computed ahead, same bytes.

The windows are computed in forked worker processes into shared memory, or in threads
(:mod:`imusim.windows`); every test that does not depend on the mode runs in both.
"""

from __future__ import annotations

import hashlib
import multiprocessing
import os
import threading

import numpy as np
import pytest

from imusim import windows
from imusim.pipeline import dataset_chunks, generate, plan


@pytest.fixture(params=[True, False], ids=["processes", "threads"])
def mode(request, monkeypatch):
    monkeypatch.setattr(windows, "PROCESSES", request.param)
    return request.param


#: 120 s of the car with every error of the tactical grade (Gauss-Markov biases and quantizers
#: carry state across windows) and its aiding sensors, in 5,000-epoch windows: 3 windows.
RUN = {"imu": "tactical", "duration_s": 120.0, "seed": 11}


def _digests(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("workers", [2, 3])
def test_parallel_windows_write_the_serial_bytes(tmp_path, workers, mode):
    serial = generate("car", tmp_path / "serial", chunk_epochs=5000, workers=1, **RUN)
    threaded = generate("car", tmp_path / "threads", chunk_epochs=5000, workers=workers, **RUN)
    assert _digests(threaded) == _digests(serial)


def test_parallel_windows_give_the_serial_arrays(mode):
    """The caller keeps every window here: more than the shared slots hold (see below)."""
    chunks = {}
    for workers in (1, 4):
        run = plan("car", **RUN)
        chunks[workers] = list(run.chunks(2000, workers))
    assert len(chunks[1]) == len(chunks[4]) > 4
    for a, b in zip(chunks[1], chunks[4], strict=True):
        assert a.keys() == b.keys()
        for table in a:
            for col in a[table]:
                np.testing.assert_array_equal(a[table][col], b[table][col], err_msg=col)


def test_stopping_early_stops_the_workers(mode):
    run = plan("car", **RUN)
    chunks = run.chunks(1000, 3)
    next(chunks)
    chunks.close()
    assert not [t for t in threading.enumerate() if t.name.startswith("imusim-window")]
    assert not multiprocessing.active_children()


def _counting_parent(monkeypatch):
    """Count the windows computed in this process once the workers have forked."""
    calls = []
    original = windows.truth_window

    def counted(*args, **kwargs):
        calls.append(args[2])
        return original(*args, **kwargs)

    return calls, lambda: monkeypatch.setattr(windows, "truth_window", counted)


def test_slots_are_reused_once_the_caller_lets_go(monkeypatch):
    """A caller that drops each window (the writer) gets every one of 60 from the workers."""
    monkeypatch.setattr(windows, "PROCESSES", True)
    run = plan("car", **RUN)
    calls, count_from_now = _counting_parent(monkeypatch)
    chunks = dataset_chunks(run.traj, run.profile.imu_rate_hz, 200, run.sensors, 2)
    n = len(next(chunks)["truth"]["t"])
    count_from_now()
    n += sum(len(chunk["truth"]["t"]) for chunk in chunks)
    assert n == run.traj.n_epochs(run.profile.imu_rate_hz) == 12001
    assert calls == []


def test_a_caller_that_keeps_every_window_gets_them_all(monkeypatch):
    """With every slot held, the next window is computed in this process instead of waiting."""
    monkeypatch.setattr(windows, "PROCESSES", True)
    traj = plan("car", **RUN).traj
    bounds = [(k, k + 500) for k in range(0, 12000, 500)]
    it = windows.truth_windows(traj, 100.0, bounds, 2)
    kept = [next(it)]
    calls, count_from_now = _counting_parent(monkeypatch)
    count_from_now()
    kept += list(it)
    assert calls, "no window was computed here, so none can have waited for a slot"
    for (k0, k1), window in zip(bounds, kept, strict=True):
        serial = windows.truth_window(traj, 100.0, k0, k1)
        for col, values in serial.items():
            np.testing.assert_array_equal(window[col], values, err_msg=f"{col}, window {k0}")


def _windows_in_a_pool_worker(k):
    traj = plan("car", **RUN).traj
    bounds = [(k, k + 500) for k in range(0, 3000, 500)]
    return sum(len(w["t"]) for w in windows.truth_windows(traj, 100.0, bounds, 2))


def test_a_pool_worker_computes_its_windows_in_threads():
    """A worker of a multiprocessing pool is daemonic and may not fork children of its own."""
    with multiprocessing.get_context("fork").Pool(1) as pool:
        assert pool.map(_windows_in_a_pool_worker, [0]) == [3000]


def _failing_window(traj, rate_hz, k0, k1, **kwargs):
    if k0 >= 3000:
        raise ValueError(f"window {k0} refused")
    return windows.inverse_truth_window(traj, rate_hz, k0, k1, **kwargs)


def _dying_window(traj, rate_hz, k0, k1, **kwargs):
    if k0 >= 3000:
        os._exit(7)
    return windows.inverse_truth_window(traj, rate_hz, k0, k1, **kwargs)


@pytest.mark.parametrize(
    ("window", "error", "match"),
    [
        (_failing_window, ValueError, "window 3000 refused"),
        (_dying_window, RuntimeError, "ended \\(exit code 7\\)"),
    ],
    ids=["raises", "dies"],
)
def test_a_failing_worker_stops_the_run_with_its_error(monkeypatch, window, error, match):
    monkeypatch.setattr(windows, "PROCESSES", True)
    monkeypatch.setattr(windows, "inverse_truth_window", windows.truth_window, raising=False)
    monkeypatch.setattr(windows, "truth_window", window)  # inherited by the forked workers
    traj = plan("car", **RUN).traj
    bounds = [(k, k + 1000) for k in range(0, 6000, 1000)]
    with pytest.raises(error, match=match):
        for _ in windows.truth_windows(traj, 100.0, bounds, 2):
            pass
    assert not multiprocessing.active_children()


@pytest.mark.parametrize("name", ["car", "aircraft", "calibration", "static"])
def test_blocks_inside_a_window_give_the_same_bits(name):
    """truth_window evaluates in cache-sized blocks; any block size gives one evaluation's bits."""
    from imusim.nav import inverse

    run = plan(name, duration_s=60.0)
    rate = run.profile.imu_rate_hz
    n = run.traj.n_epochs(rate)
    whole = inverse.truth_window(run.traj, rate, 1, n, block_epochs=0)
    assert tuple(whole) == inverse.COLUMNS  # the layout of a worker's shared slot
    for block in (1, 7, 1000, None):
        blocked = inverse.truth_window(run.traj, rate, 1, n, block_epochs=block)
        assert blocked.keys() == whole.keys()
        for col, values in whole.items():
            np.testing.assert_array_equal(blocked[col], values, err_msg=f"{col}, block {block}")
            assert blocked[col].flags.c_contiguous


CHILD = """
import multiprocessing, sys
from imusim import windows
from imusim.pipeline import plan
windows.PROCESSES = True
traj = plan("car").traj
it = windows.truth_windows(traj, 1000.0, [(k, k + 20000) for k in range(0, 1000000, 20000)], 2)
next(it)
print(" ".join(str(p.pid) for p in multiprocessing.active_children()), flush=True)
for _ in it:
    pass
"""


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="forked workers, seen in /proc")
def test_workers_end_quietly_when_the_parent_is_killed():
    """SIGKILL leaves the workers' pipes without a reader: they end, and print nothing."""
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    pids = [int(p) for p in proc.stdout.readline().split()]
    assert len(pids) == 2
    proc.kill()
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    deadline = time.monotonic() + 30
    alive = pids
    while alive and time.monotonic() < deadline:
        time.sleep(0.05)
        alive = [p for p in pids if os.path.exists(f"/proc/{p}") and _running(p)]
    assert not alive, f"workers {alive} outlived their parent"
    assert err == ""


def _running(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0] != "Z"
    except OSError:
        return False


def test_a_failed_write_stops_the_workers_at_once(tmp_path, monkeypatch):
    """The writer fails mid-run (a full disk): the workers end with the write, not with the
    traceback that still refers to the run's generator."""
    import errno

    from imusim.dataset import table_writer, writer

    monkeypatch.setattr(windows, "PROCESSES", True)
    real = table_writer._HashingFile.write
    calls = []

    def filling(self, data):
        calls.append(1)
        if len(calls) > 40:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, data)

    monkeypatch.setattr(table_writer._HashingFile, "write", filling)
    with pytest.raises(writer.DatasetWriteError) as info:
        generate("car", tmp_path / "car", chunk_epochs=2000, workers=2, **RUN)
    assert info.value.errno == errno.ENOSPC
    assert not multiprocessing.active_children()
    assert list(tmp_path.iterdir()) == []


def test_the_workers_of_one_run_are_bounded(monkeypatch):
    """However many cores, one run forks at most MAX_WORKERS workers (their windows are memory)."""
    monkeypatch.setattr(windows, "PROCESSES", True)
    traj = plan("car", **RUN).traj
    bounds = [(k, k + 500) for k in range(0, 6000, 500)]
    it = windows.truth_windows(traj, 100.0, bounds, 64)
    next(it)
    assert len(multiprocessing.active_children()) == windows.MAX_WORKERS
    it.close()
    assert not multiprocessing.active_children()
