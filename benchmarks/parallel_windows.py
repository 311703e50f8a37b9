"""All the cores for one run: serial against parallel truth windows.

``imusim.pipeline.generate(..., workers=W)`` evaluates the truth windows (``inverse.truth_window``,
most of a run's time) in W forked worker processes ahead of the sensors, or in W threads where
the platform does not fork (:mod:`imusim.windows`).  This script writes the same run with
``workers=1`` (the floor, measured in the same invocation), with the cores in threads and with
the cores in processes, best of ``--repeat``, in this process, and prints wall time, epochs/s
and CPU time (this process and its workers) / wall time.  It also prints the load average,
since on a shared machine the other processes' load decides what a second core can gain.  The
files are the same bytes every way (tests/test_batch_windows.py).

Run ``python benchmarks/parallel_windows.py [--repeat 3]``: drive_1h at 100 Hz (ideal IMU, all
files) and 600 s of drive_1h at 1 kHz with ``--imu tactical``.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script from a checkout: find the package beside us
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from imusim import windows  # noqa: E402
from imusim.pipeline import generate, plan  # noqa: E402

CASES = [
    ("drive_1h 100 Hz, ideal", {"rate_hz": 100.0}),
    ("drive_1h 600 s 1 kHz, tactical", {"rate_hz": 1000.0, "imu": "tactical", "duration_s": 600}),
]


def _cpu() -> float:
    """CPU time [s] of this process and of its workers that have ended."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def best(kwargs: dict, workers: int, repeat: int) -> tuple[float, float]:
    """Best wall time [s] and its CPU time [s] of writing the run ``repeat`` times."""
    out = Path(tempfile.mkdtemp(prefix="imusim-bench-")) / "run"
    result = (float("inf"), 0.0)
    try:
        for _ in range(repeat):
            shutil.rmtree(out, ignore_errors=True)
            w0, c0 = time.perf_counter(), _cpu()
            generate("drive_1h", out, workers=workers, **kwargs)
            wall, cpu = time.perf_counter() - w0, _cpu() - c0
            result = min(result, (wall, cpu))
    finally:
        shutil.rmtree(out.parent, ignore_errors=True)
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cores = windows.window_workers()
    print(f"{cores} cores, load average {os.getloadavg()[0]:.1f} at the start")
    print(
        f"{'case':<32} {'workers':>12} {'wall s':>8} {'epochs/s':>10} {'cpu/wall':>8} {'vs 1':>6}"
    )
    modes = [(1, None, "1")]
    if cores > 1:
        modes += [(cores, False, f"{cores} threads"), (cores, True, f"{cores} procs")]
    for label, kwargs in CASES:
        epochs = plan("drive_1h", **kwargs).manifest["epochs"]
        floor = None
        for workers, processes, name in modes:
            windows.PROCESSES = processes
            wall, cpu = best(kwargs, workers, args.repeat)
            floor = floor or wall
            print(
                f"{label:<32} {name:>12} {wall:8.3f} {epochs / wall:10,.0f} {cpu / wall:8.2f} "
                f"{floor / wall:5.2f}x",
                flush=True,
            )
    windows.PROCESSES = None
    print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
