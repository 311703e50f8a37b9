"""A day at 1 kHz: 86.4 million epochs, time, peak memory and size on disk.

The profile is the shipped ``drive_1h`` driven 24 times in a row (it ends parked where it
started its speed profile, so the segments repeat as they are), at ``--rate`` (1000 Hz) with the
``tactical`` IMU: ``imusim generate --profile day.yaml --rate 1000 --imu tactical`` in a fresh
process, which reports its own peak RSS and that of the largest of its truth-window workers
(``ru_maxrss``, :mod:`imusim.windows`).  Their sum, this process plus every worker at the
largest one's peak, over-counts the memory they share.  Against the limits of the issue:
that sum < 1 GB, size on disk <= 55% of the uncompressed size, which is measured in the same
run as the payload of the plain files (rows x float64 columns x 8 B, what ``--compression
none`` writes within its page headers and footer).

It takes minutes; it is not run by the tests.  Run ``python benchmarks/day_1khz.py [--hours 24]
[--rate 1000] [--compression lz4]``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import json, resource, sys, time
from imusim.pipeline import generate
from imusim.windows import window_workers
t0 = time.perf_counter()
generate(sys.argv[1], sys.argv[2], rate_hz=float(sys.argv[3]), imu="tactical",
         compression=sys.argv[4])
print(json.dumps({"elapsed_s": time.perf_counter() - t0,
                  "peak_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                  "worker_kb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,
                  "workers": window_workers()}))
"""


def day_profile(hours: int, folder: Path) -> Path:
    """drive_1h repeated ``hours`` times, as a profile file in ``folder``."""
    hour = yaml.safe_load((ROOT / "trajectories" / "drive_1h.yaml").read_text())
    day = dict(hour, segments=hour["segments"] * hours)
    day["description"] = f"drive_1h driven {hours} times in a row"
    path = folder / "day.yaml"
    path.write_text(yaml.safe_dump(day, sort_keys=False))
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=int, default=24)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--compression", default="lz4")
    ap.add_argument("--keep", help="write the dataset here instead of a temporary folder")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="imusim-day-"))
    try:
        profile = day_profile(args.hours, tmp)
        out = Path(args.keep) if args.keep else tmp / "day"
        res = subprocess.run(
            [sys.executable, "-c", CHILD, str(profile), str(out), str(args.rate),
             args.compression],
            capture_output=True, text=True, check=True, cwd=ROOT,
        )  # fmt: skip
        r = json.loads(res.stdout.strip().splitlines()[-1])
        manifest = json.loads((out / "manifest.json").read_text())
        epochs = manifest["epochs"]
        on_disk = sum(p.stat().st_size for p in out.iterdir())
        plain = sum(f["rows"] * len(f["columns"]) * 8 for f in manifest["files"].values())
        main_mb, worker_mb = r["peak_kb"] / 1024, r["worker_kb"] / 1024
        peak_mb = main_mb + r["workers"] * worker_mb
        print(f"{args.hours} h at {args.rate:g} Hz, tactical IMU, compression {args.compression}")
        print(f"{'quantity':<22} {'value':>14} {'limit':>12}")
        print(f"{'epochs':<22} {epochs:14,d}")
        print(f"{'time [s]':<22} {r['elapsed_s']:14.1f}")
        print(f"{'epochs/s':<22} {epochs / r['elapsed_s']:14,.0f}")
        print(f"{'peak RSS, main [MB]':<22} {main_mb:14.1f}")
        print(f"{'peak RSS, worker [MB]':<22} {worker_mb:14.1f} {'x ' + str(r['workers']):>12}")
        print(f"{'peak RSS, sum [MB]':<22} {peak_mb:14.1f} {'< 1024':>12}")
        print(f"{'uncompressed [GB]':<22} {plain / 1e9:14.2f}")
        print(f"{'on disk [GB]':<22} {on_disk / 1e9:14.2f}")
        print(f"{'on disk / uncompressed':<22} {on_disk / plain:14.1%} {'<= 55%':>12}")
        ok = peak_mb < 1024 and on_disk <= 0.55 * plain
        print("within the limits" if ok else "OUTSIDE the limits")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"(benchmark wall time {time.perf_counter() - t0:.0f} s)")
