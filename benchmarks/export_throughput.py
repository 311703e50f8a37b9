"""Benchmark: export a one-hour 1 kHz dataset to rosbag2 and EuRoC, against floors of this run.

Prints one table.  The dataset is ``drive_1h.yaml`` at 1000 Hz with an IMU grade (3,600,001
epochs, about 1.3 GB of Parquet), with a GNSS receiver (5 Hz), an odometer and a barometer
(10 Hz) added so that every aiding path of the bag is timed.  Each export runs in a fresh
process, as ``imusim export`` does; the child reports its wall time and its peak resident set
size (``resource.getrusage``).  Linux carries a process's peak RSS across ``exec`` into the
program it starts, so this driver imports nothing heavy itself (the dataset is generated in a
child too): a child's figure is its own.  The floors, measured in the same run on the same
machine:

* ``import floor``: a fresh interpreter that imports the export and its libraries;

* ``read floor``: reading the columns the exports read, row group by row group
  (:func:`imusim.dataset.arrays.iter_row_groups`), and nothing else;
* ``check floor``: :func:`imusim.dataset.check.check_dataset`, which every export runs first;
* ``rosbags write floor``: as many ready-made 324-byte messages as the bag holds, handed to the
  rosbags MCAP writer one by one (the per-message cost no exporter can avoid).

Usage: ``python benchmarks/export_throughput.py [--rate HZ] [--imu GRADE] [--keep DIR]``.
Nothing here is asserted by the tests; the peak memory bound (500 MiB) is checked and reported.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PROFILE = ROOT / "trajectories" / "drive_1h.yaml"
LIMIT_MIB = 500.0

# Each child prints one JSON line: its own wall time and peak RSS.
_PRELUDE = """
import json, resource, sys, time
started = time.perf_counter()
"""
_EPILOGUE = """
print(json.dumps({"s": time.perf_counter() - started,
                  "mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}))
"""

EXPORT = """
from imusim.formats import export
export(sys.argv[1], sys.argv[2], sys.argv[3], quiet=True, **json.loads(sys.argv[4]))
"""

IMPORTS = """
import imusim.formats, imusim.formats.rosbag2, imusim.formats.euroc
import imusim.dataset.check, imusim.dataset.arrays
import numpy, pyarrow.parquet, pyarrow.csv, rosbags.rosbag2, rosbags.typesys
"""

GENERATE = """
import yaml, imusim
profile = yaml.safe_load(open(sys.argv[1]).read())
profile["gnss"] = {"preset": "standalone", "rate_hz": 5}
profile["odometer"] = {"rate_hz": 10}
profile["baro"] = {"rate_hz": 10}
imusim.generate(profile, sys.argv[2], rate_hz=float(sys.argv[3]), imu=sys.argv[4], force=True)
"""

READ = """
from imusim.dataset.arrays import iter_row_groups
n = 0
for name, cols in (("imu", None), ("truth", None)):
    for group in iter_row_groups(sys.argv[1], name, cols):
        n += len(group["t"])
"""

CHECK = """
from imusim.dataset.check import check_dataset
check_dataset(sys.argv[1])
"""

ROSBAGS_FLOOR = """
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
store = get_typestore(Stores.ROS2_JAZZY)
count = int(sys.argv[2])
data = memoryview(b"\\x00\\x01\\x00\\x00" + bytes(320))
with Writer(sys.argv[1], version=8, storage_plugin=StoragePlugin.MCAP) as w:
    conn = w.add_connection("/imu/data_raw", "sensor_msgs/msg/Imu", typestore=store)
    for i in range(count):
        w.write(conn, 1748736000000000000 + i * 1000000, data)
"""


def child(code: str, *args: str) -> dict:
    res = subprocess.run(
        [sys.executable, "-c", _PRELUDE + code + _EPILOGUE, *map(str, args)],
        capture_output=True,
        text=True,
    )
    if res.returncode != 0:
        raise SystemExit(f"child failed: {res.stderr}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def size_mb(path: Path) -> float:
    if path.is_file():
        return path.stat().st_size / 1e6
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=1000.0, help="IMU rate [Hz]")
    ap.add_argument("--imu", default="tactical", help="IMU grade")
    ap.add_argument("--keep", type=Path, help="dataset folder to reuse (made if missing)")
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="imusim-export-bench-"))
    data = args.keep or tmp / "drive_1h"
    try:
        if not (data / "manifest.json").is_file():
            res = child(GENERATE, PROFILE, data, args.rate, args.imu)
            print(f"generated {data}: {res}", file=sys.stderr)
        manifest = json.loads((data / "manifest.json").read_text())
        epochs = manifest["files"]["imu.parquet"]["rows"]
        data_mb = size_mb(data)
        messages = 2 * epochs + sum(
            manifest["files"][f"{n}.parquet"]["rows"] for n in ("gnss", "odometer", "baro")
        )

        rows = []

        def report(stage, res, out_mb=None, in_mb=None):
            mb = out_mb if out_mb is not None else in_mb
            rate = None if stage == "import floor" else epochs / res["s"]
            rows.append((stage, res["s"], rate, mb / res["s"] if mb else None, res["mib"]))
            print(f"{stage}: {res}", file=sys.stderr)

        report("import floor", child(IMPORTS))
        report("read floor (imu + truth, by row group)", child(READ, data), in_mb=data_mb)
        report("check floor (check_dataset)", child(CHECK, data), in_mb=data_mb)
        floor_bag = tmp / "floor_bag"
        report(
            f"rosbags write floor ({messages:,} messages)",
            child(ROSBAGS_FLOOR, floor_bag, messages),
            out_mb=size_mb(floor_bag),
        )
        shutil.rmtree(floor_bag)
        for fmt, opts in (
            ("rosbag2", {}),
            ("rosbag2", {"storage": "sqlite3"}),
            ("euroc", {}),
        ):
            out = tmp / f"{fmt}_{len(opts)}"
            res = child(EXPORT, data, fmt, out, json.dumps(opts))
            label = f"export {fmt}" + (f" ({opts['storage']})" if opts else "")
            report(label, res, out_mb=size_mb(out))
            shutil.rmtree(out)

        print(
            f"\n{epochs:,} IMU epochs at {args.rate:g} Hz, IMU grade {args.imu}; dataset "
            f"{data_mb:,.0f} MB; MB/s is the output written (read and check: the dataset read)\n"
        )
        print("| stage | seconds | IMU epochs/s | MB/s | peak MiB |")
        print("| --- | --- | --- | --- | --- |")
        for stage, s, eps, mbs, mib in rows:
            eps_text = f"{eps:,.0f}" if eps else ""
            mbs_text = f"{mbs:,.0f}" if mbs else ""
            print(f"| {stage} | {s:.1f} | {eps_text} | {mbs_text} | {mib:.0f} |")
        worst = max(r[4] for r in rows if r[0].startswith("export"))
        verdict = "within" if worst < LIMIT_MIB else "OVER"
        print(f"\npeak RSS of the exports: {worst:.0f} MiB, {verdict} the {LIMIT_MIB:.0f} MiB")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
