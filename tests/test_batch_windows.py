"""All the cores for one run (issue 13): truth windows computed ahead in threads, same bytes."""

from __future__ import annotations

import hashlib
import threading

import numpy as np
import pytest

from imusim.pipeline import generate, plan

#: 120 s of the car with every error of the tactical grade (Gauss-Markov biases and quantizers
#: carry state across windows) and its aiding sensors, in 5,000-epoch windows: 3 windows.
RUN = {"imu": "tactical", "duration_s": 120.0, "seed": 11}


def _digests(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("workers", [2, 3])
def test_parallel_windows_write_the_serial_bytes(tmp_path, workers):
    serial = generate("car", tmp_path / "serial", chunk_epochs=5000, workers=1, **RUN)
    threaded = generate("car", tmp_path / "threads", chunk_epochs=5000, workers=workers, **RUN)
    assert _digests(threaded) == _digests(serial)


def test_parallel_windows_give_the_serial_arrays():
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


def test_stopping_early_stops_the_threads():
    run = plan("car", **RUN)
    chunks = run.chunks(1000, 3)
    next(chunks)
    chunks.close()
    assert not [t for t in threading.enumerate() if t.name.startswith("imusim-window")]


@pytest.mark.parametrize("name", ["car", "aircraft", "calibration", "static"])
def test_blocks_inside_a_window_give_the_same_bits(name):
    """truth_window evaluates in cache-sized blocks; any block size gives one evaluation's bits."""
    from imusim import inverse

    run = plan(name, duration_s=60.0)
    rate = run.profile.imu_rate_hz
    n = run.traj.n_epochs(rate)
    whole = inverse.truth_window(run.traj, rate, 1, n, block_epochs=0)
    for block in (1, 7, 1000, None):
        blocked = inverse.truth_window(run.traj, rate, 1, n, block_epochs=block)
        assert blocked.keys() == whole.keys()
        for col, values in whole.items():
            np.testing.assert_array_equal(blocked[col], values, err_msg=f"{col}, block {block}")
            assert blocked[col].flags.c_contiguous
