"""Benchmark: generate the one-hour 100 Hz drive through the CLI, against floors measured here.

Prints one table.  Each CLI run is a fresh process, as a user runs it; its peak memory is the
child's maximum resident set size.  The floors are measured in the same run, on the same machine:

* ``import floor``: a fresh interpreter that only imports numpy and pyarrow.parquet;
* ``write floor``: writing equal-sized random float64 tables (truth 32 columns, imu 13 columns,
  360,001 rows) through the same dataset writer (threads, sha256, manifest, atomic rename).

Usage: ``python benchmarks/generate_drive_1h.py [--repeat N] [--rate HZ] [--imu GRADE]
[--no-verify]``; the 1 kHz row is ``--rate 1000 --imu tactical``.  No timing here is
asserted anywhere: the tests check correctness, this script reports speed.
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
sys.path.insert(0, str(ROOT / "benchmarks"))

PROFILE = ROOT / "trajectories" / "drive_1h.yaml"


def _run(cmd):
    """Wall time [s] and peak RSS [MiB] of a child process."""
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    elapsed = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))} failed: {proc.stderr.read().decode()}")
    return elapsed, usage.ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--imu", help="IMU grade for generate (the profile's own by default)")
    ap.add_argument("--no-verify", action="store_true", help="skip the verify row")
    args = ap.parse_args()

    from parquet_floor import parquet_floor

    from imusim.motion.trajectory import build_trajectory
    from imusim.pipeline import resolve

    profile, _ = resolve(PROFILE, args.rate)
    epochs = build_trajectory(profile).n_epochs(args.rate)
    exe = [sys.executable, "-m", "imusim.cli"]
    tmp = Path(tempfile.mkdtemp(prefix="imusim-bench-"))
    try:
        rows = []
        gen = [
            _run(
                [
                    *exe,
                    "generate",
                    "--profile",
                    PROFILE,
                    "--rate",
                    str(args.rate),
                    "--out",
                    tmp / "drive",
                    "--force",
                    *(["--imu", args.imu] if args.imu else []),
                ]
            )
            for _ in range(args.repeat)
        ]
        imp = [
            _run([sys.executable, "-c", "import numpy, pyarrow.parquet"])
            for _ in range(args.repeat)
        ]
        write = [
            parquet_floor(epochs, {"truth": 32, "imu": 13}, tmp / "floor")
            for _ in range(args.repeat)
        ]
        ver = [
            _run([*exe, "verify", tmp / "drive", "--json"])
            for _ in range(0 if args.no_verify else args.repeat)
        ]
        best_gen = min(g[0] for g in gen)
        floor = min(i[0] for i in imp) + min(write)
        rows.append(("imusim generate (CLI, all files)", best_gen, max(g[1] for g in gen)))
        rows.append(
            ("import floor (numpy + pyarrow)", min(i[0] for i in imp), max(i[1] for i in imp))
        )
        rows.append(("write floor (random tables, same writer)", min(write), float("nan")))
        if ver:
            rows.append(
                ("imusim verify (reference integrator)", min(v[0] for v in ver),
                 max(v[1] for v in ver))
            )  # fmt: skip
        grade = f", --imu {args.imu}" if args.imu else ""
        print(f"drive_1h.yaml at {args.rate:g} Hz{grade}: {epochs:,} epochs, best of {args.repeat}")
        print(f"{'stage':<42} {'seconds':>8} {'epochs/s':>12} {'peak MiB':>9} {'/ floor':>8}")
        for name, sec, mem in rows:
            ratio = f"{sec / floor:8.2f}" if name.startswith("imusim generate") else " " * 8
            mem_s = f"{mem:9.0f}" if mem == mem else " " * 9
            print(f"{name:<42} {sec:8.3f} {epochs / sec:12,.0f} {mem_s} {ratio}")
        print(f"floor = import floor + write floor = {floor:.3f} s")
        if os.environ.get("PYTHONDONTWRITEBYTECODE") and not list(
            (ROOT / "imusim").glob("__pycache__/*.pyc")
        ):
            # An installed package has its bytecode compiled by pip; a checkout under this
            # setting compiles imusim's sources at every start (about 0.07 s of the CLI's).
            print("note: PYTHONDONTWRITEBYTECODE is set and imusim has no compiled bytecode: "
                  "every CLI start above compiled imusim's sources")  # fmt: skip
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
