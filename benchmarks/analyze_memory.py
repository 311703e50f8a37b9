"""Peak memory of ``imusim analyze`` against the number of Monte Carlo runs.

The runs are reduced as they finish (Welford's running moments), so the peak RSS must not grow
with ``--runs``.  Each measurement is a fresh ``python -c`` that runs
:func:`imusim.analysis.montecarlo.
analyze` on the shipped car profile over ``--duration`` seconds with the tactical IMU, and
reports its own peak RSS (the parent: the reduction) and the largest peak of its worker
processes (``RUSAGE_CHILDREN``).  The floor is the same measurement at 100 runs, in the same
invocation; the maximum of ``--runs`` is :data:`imusim.analysis.montecarlo.MAX_RUNS` (1,000,000).

Run ``python benchmarks/analyze_memory.py [--duration 10] [--runs 100 1000 10000 100000]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import json, resource, sys, time
from imusim.analysis.montecarlo import analyze
from imusim.pipeline import resolve
profile, _ = resolve("car")
t0 = time.perf_counter()
analyze(profile, runs=int(sys.argv[1]), duration_s=float(sys.argv[2]), grade="tactical",
        source="car")
print(json.dumps({
    "elapsed_s": time.perf_counter() - t0,
    "parent_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
    "worker_kb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,
}))
"""


def measure(runs: int, duration_s: float) -> dict:
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(runs), str(duration_s)],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    res = json.loads(out.stdout.strip().splitlines()[-1])
    res["wall_s"] = time.perf_counter() - t0
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--runs", type=int, nargs="+", default=[100, 1000, 10000, 100000])
    args = ap.parse_args()
    print(f"imusim analyze --profile car --duration {args.duration:g} --imu tactical")
    print(f"{'runs':>7} {'parent MB':>10} {'worker MB':>10} {'vs floor':>9} {'time s':>8}")
    floor = None
    for runs in args.runs:
        r = measure(runs, args.duration)
        floor = floor or r["parent_kb"]
        print(
            f"{runs:7d} {r['parent_kb'] / 1024:10.1f} {r['worker_kb'] / 1024:10.1f} "
            f"{r['parent_kb'] / floor:8.2f}x {r['elapsed_s']:8.1f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
