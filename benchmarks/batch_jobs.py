"""Benchmark: a Monte Carlo batch with one worker process and with two, byte for byte the same.

Prints one table: the wall time of ``imusim.batch.generate_batch`` for N runs of the shipped car
drive (its automotive IMU, GNSS, odometer, barometer) with ``jobs=1`` and ``jobs=2``, the speed-up,
and whether the two batches hold the same bytes (their batch.json, which lists every file's
sha256).  The floor is one run alone, in this process.

Each batch is written ``--repeat`` times, the two kinds taking turns, and the best time of each
counts: the speed of a shared machine drifts by 10-20% within minutes, more than the effect
measured.

Usage: ``python benchmarks/batch_jobs.py [--runs 100] [--duration S] [--repeat 2]``.  No timing
is asserted in the tests; the machine should be otherwise idle for the speed-up to mean anything.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--duration", type=float, default=None, help="seconds of each run [all]")
    ap.add_argument("--repeat", type=int, default=2, help="writes of each batch, best counts")
    args = ap.parse_args()

    import imusim
    from imusim.batch import generate_batch

    kw = {"duration_s": args.duration}
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        imusim.generate("car", Path(tmp) / "one", **kw)
        floor = time.perf_counter() - start
        walls, hashes = {1: float("inf"), 2: float("inf")}, {}
        for repeat in range(args.repeat):
            for jobs in (1, 2):
                out = Path(tmp) / f"jobs{jobs}-{repeat}"
                start = time.perf_counter()
                generate_batch("car", out, args.runs, seed=0, jobs=jobs, **kw)
                walls[jobs] = min(walls[jobs], time.perf_counter() - start)
                runs = json.loads((out / "batch.json").read_text())["run_list"]
                hashes.setdefault(jobs, set()).add(json.dumps(runs, sort_keys=True))
                shutil.rmtree(out)
    print(f"{args.runs} runs of car.yaml ({args.duration or 'full'} s each), best of {args.repeat}")
    print(f"{'stage':<28} {'seconds':>9} {'runs/s':>8}")
    print(f"{'floor: one run alone':<28} {floor:9.2f} {1 / floor:8.2f}")
    for jobs, wall in walls.items():
        print(f"{f'batch, --jobs {jobs}':<28} {wall:9.2f} {args.runs / wall:8.2f}")
    print(f"speed-up --jobs 2 / --jobs 1: {walls[1] / walls[2]:.2f}x; "
          f"byte-identical: {len(hashes[1] | hashes[2]) == 1}")  # fmt: skip


if __name__ == "__main__":
    main()
