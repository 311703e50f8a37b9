"""Benchmark: what the IMU error injector adds to generating the one-hour 100 Hz drive.

Runs ``imusim generate --profile drive_1h`` through the CLI, each run a fresh
process as a user runs it, without errors and with every grade preset (``--imu GRADE``), the
variants interleaved so that a busy moment of the machine hits them alike.  Wall time and peak
memory (the child's maximum resident set size, as ``/usr/bin/time -v`` reports it) are the best
of ``--repeat`` runs.  Also times the injector alone on the same number of epochs (no trajectory,
no writing), which is the part the grade adds.

Usage: ``python benchmarks/errors_overhead.py [--repeat N]``.  The issue's budget: the injector
adds at most 30% to the error-free generation.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PROFILE = ROOT / "trajectories" / "drive_1h.yaml"
GRADES = ("tactical", "consumer", "navigation")


def _run(cmd):
    """Wall time [s] and peak RSS [MiB] of a child process."""
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    elapsed = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))} failed: {proc.stderr.read().decode()}")
    return elapsed, usage.ru_maxrss / 1024.0


def _injector_alone(grade: str, n: int, chunk: int = 40_000) -> float:
    """Seconds the injector takes for n epochs of (random) ideal IMU data, best of 3."""
    import numpy as np

    from imusim.dataset.read import IMU_COLUMNS, TRUTH_COLUMNS
    from imusim.sensors.imu import ImuErrors, resolve_imu

    rng = np.random.default_rng(0)
    windows = [(k0, min(k0 + chunk, n)) for k0 in range(0, n, chunk)]
    best = float("inf")
    for _ in range(3):
        tables = []
        for k0, k1 in windows:
            truth = {c: rng.standard_normal(k1 - k0) for c in TRUTH_COLUMNS}
            tables.append({"truth": truth, "imu": {c: truth[c] for c in IMU_COLUMNS}})
        sensor = ImuErrors(resolve_imu(grade), 0, 100.0)
        start = time.perf_counter()
        for (k0, k1), t in zip(windows, tables, strict=True):
            sensor.apply(None, 100.0, k0, k1, t)
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    exe = [sys.executable, "-m", "imusim.cli", "generate", "--profile", str(PROFILE), "--force"]
    variants = {"no errors": []} | {f"--imu {g}": ["--imu", g] for g in GRADES}
    tmp = Path(tempfile.mkdtemp(prefix="imusim-bench-"))
    try:
        best = {v: (float("inf"), 0.0) for v in variants}
        for _ in range(args.repeat):
            for name, extra in variants.items():
                wall, rss = _run([*exe, "--out", str(tmp / "out"), *extra])
                b = best[name]
                best[name] = (min(b[0], wall), max(b[1], rss))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    base = best["no errors"][0]
    print(f"imusim generate {PROFILE.relative_to(ROOT)} (3600 s at 100 Hz, 360,001 epochs), ")
    print(f"best of {args.repeat} fresh processes per variant, on {os.cpu_count()} cores")
    print()
    print(f"| {'variant':<20} | wall [s] | overhead | peak RSS [MiB] | injector alone [s] |")
    print(f"| {'-' * 20} | -------- | -------- | -------------- | ------------------ |")
    for name, (wall, rss) in best.items():
        extra = "" if name == "no errors" else f"{_injector_alone(name.split()[-1], 360_001):.3f}"
        over = "" if name == "no errors" else f"{100.0 * (wall / base - 1.0):+.1f} %"
        print(f"| {name:<20} | {wall:8.2f} | {over:>8} | {rss:14.0f} | {extra:>18} |")


if __name__ == "__main__":
    main()
