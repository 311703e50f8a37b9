"""Benchmark: the reference integrator's convergence with the IMU rate, and the cost of verify.

Prints two tables.

1. **Cost**: ``imusim verify`` on drive_1h at 100 Hz in fresh processes, best of ``--repeat``:
   wall and CPU time, peak resident memory.  ``--baseline PATH`` also times a previous
   mechanization in place of the current one, on the same dataset in the same run, alternating:
   a single-file ``mechanization.py`` of before the split into a package, or a copy of the
   package's folder ``imusim/nav/mechanization/``.
2. **Convergence**: the worst horizontal and vertical position [m], velocity [m/s] and attitude
   [rad] error of ``imusim verify`` (the truth's ideal IMU flown back to the truth) against the
   rate, for imusim's shipped profiles (car, aircraft, calibration, static, drive_1h, generated
   with ``imu="ideal"``), for the analytic one-hour drive of ``tests/analytic_drive.py``
   (closed-form motion with smooth sin^4 pulses, its IMU derived independently of imusim's
   generator, written through the public writer) and for the same drive with roll rates that
   jump (``analytic_jumps``: sin roll pulses, rates that are not continuous, as foreign data
   can have).  Each cell is ``adaptive (quadratic)``: the
   reference integrator, and in brackets the same data through the quadratic rebuild alone (the
   integrator before the adaptive rebuild; ``mechanization.rebuild._QUADRATIC_ONLY``), both
   in-process through the CLI's ``verify``.  The last column: the worst ratio of the two, and
   whether every error is within the quadratic rebuild's plus the rounding allowance
   :data:`ROUNDING`.

Usage: ``python benchmarks/integrator_convergence.py [--rates 10,50,100,200,400]
[--profiles car,aircraft,calibration,static,drive_1h,analytic,analytic_jumps] [--repeat 3]
[--baseline PATH]
[--keep DIR]`` (``--repeat 0`` skips the cost).  The datasets (about 3 GB at all rates) go to a
temporary folder unless ``--keep`` names one; the analytic drive at 400 Hz takes a few minutes
to generate (extended precision).  Nothing here is asserted: the tests check correctness, this
script reports.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

KEYS = ("horizontal_m", "vertical_m", "velocity_mps", "attitude_rad")
#: Rounding allowance of the no-loss column [m, m, m/s, rad]: half the float64 floor of a
#: one-hour run (1e-8 m, 4e-8 m, 6e-11 m/s, 5e-14 rad; docs/design.md).  There the errors are
#: rounding: the attitude's (a few 1e-15 rad) tilts the platform, and the Schuler loop turns a
#: tilt e into e R of position (6e-9 m for 1e-15 rad) and e sqrt(g R) of velocity; cutting the
#: same record into other windows moves one integrator by more than the allowance (drive_1h at
#: 200 Hz, verify's row groups against one window: 1.1e-8 m, 1.8e-8 m, 3.2e-11 m/s).
ROUNDING = dict(zip(KEYS, (5e-9, 2e-8, 3e-11, 2.5e-14), strict=True))

#: Runs ``imusim verify DIR --json`` with the mechanization from PATH (argv 1, 2): a module
#: file, or a package folder whose siblings its ``__init__`` imports.
_CHILD = """
import importlib.util, os, sys
path = sys.argv[1]
folder = [path] if os.path.isdir(path) else None
init = os.path.join(path, "__init__.py") if folder else path
spec = importlib.util.spec_from_file_location(
    "imusim.nav.mechanization", init, submodule_search_locations=folder
)
module = importlib.util.module_from_spec(spec)
sys.modules["imusim.nav.mechanization"] = module
spec.loader.exec_module(module)
import imusim
imusim.nav.mechanization = module
from imusim.cli import main
main(["verify", sys.argv[2], "--json"])
"""


def _verify(path, quadratic=False):
    """verify --json in this process; with the quadratic rebuild alone if asked."""
    from click.testing import CliRunner

    from imusim.cli import main
    from imusim.nav.mechanization import rebuild

    rebuild._QUADRATIC_ONLY = quadratic
    try:
        r = CliRunner().invoke(main, ["verify", str(path), "--json"])
    finally:
        rebuild._QUADRATIC_ONLY = False
    if r.exit_code != 0:
        raise SystemExit(f"verify {path} failed: {r.output}")
    return json.loads(r.output)


def _dataset(name, rate, tmp):
    out = tmp / f"{name}_{rate:g}"
    if (out / "manifest.json").exists():
        return out
    if name in ("analytic", "analytic_jumps"):
        from analytic_drive import AnalyticDrive

        return AnalyticDrive(3600.0, roll_power=5 if name == "analytic" else 1).write(out, rate)
    import imusim

    profile = ROOT / "trajectories" / f"{name}.yaml"
    return imusim.generate(profile, out, rate_hz=rate, imu="ideal", force=True)


def _run(cmd):
    """Wall time [s], CPU time [s] and peak RSS [MiB] of a child process."""
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    elapsed = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))} failed: {proc.stderr.read().decode()}")
    return elapsed, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024.0


def _cell(new, old):
    return " / ".join(f"{new[k]:.1e} ({old[k]:.1e})" for k in KEYS)


def _loss(new, old):
    """The worst new / old ratio, and whether every error is within old + ROUNDING."""
    worst = max(new[k] / old[k] for k in KEYS)
    return f"{worst:.3f} {'yes' if all(new[k] <= old[k] + ROUNDING[k] for k in KEYS) else 'NO'}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rates", default="10,50,100,200,400")
    ap.add_argument(
        "--profiles", default="car,aircraft,calibration,static,drive_1h,analytic,analytic_jumps"
    )
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "--baseline", type=Path, help="a previous mechanization (module file or package folder)"
    )
    ap.add_argument("--keep", type=Path, help="folder for the datasets (kept; reused)")
    args = ap.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    names = args.profiles.split(",")
    tmp = args.keep or Path(tempfile.mkdtemp(prefix="imusim-conv-"))
    tmp.mkdir(parents=True, exist_ok=True)
    try:
        # The cost first, while this process is small: a child's peak RSS as wait4 reports it
        # includes what it inherited at the fork.
        path = tmp / "drive_1h_100"
        if not (path / "manifest.json").exists():
            profile = ROOT / "trajectories" / "drive_1h.yaml"
            gen = [sys.executable, "-m", "imusim.cli", "generate", "--profile", str(profile),
                   "--rate", "100", "--imu", "ideal", "--out", str(path), "--force"]  # fmt: skip
            _run(gen)
        variants = [("current", ROOT / "imusim" / "nav" / "mechanization")]
        if args.baseline:
            variants.append(("baseline", args.baseline.resolve()))
        results = {label: [] for label, _ in variants}
        if args.repeat > 0:  # --repeat 0: the convergence table alone
            for _ in range(args.repeat):  # alternate, so that load from others hits both alike
                for label, module in variants:
                    cmd = [sys.executable, "-c", _CHILD, str(module), str(path)]
                    results[label].append(_run(cmd))
            print(f"imusim verify drive_1h 100 Hz, fresh processes, best of {args.repeat}:\n")
            print("| integrator | wall [s] | CPU [s] | peak RSS [MiB] |")
            print("| --- | --- | --- | --- |")
            for label, _ in variants:
                runs = results[label]
                wall = min(r[0] for r in runs)
                cpu = min(r[1] for r in runs)
                rss = max(r[2] for r in runs)
                print(f"| {label} | {wall:.2f} | {cpu:.2f} | {rss:.0f} |", flush=True)

        print("\nWorst errors of imusim verify, adaptive rebuild (quadratic rebuild alone):")
        print("horizontal [m] / vertical [m] / velocity [m/s] / attitude [rad]; the worst ratio")
        print("adaptive / quadratic, and whether every error is within the quadratic rebuild's")
        print(f"plus the rounding allowance {tuple(ROUNDING.values())}\n")
        print("| profile | rate | errors | worst ratio, no loss |")
        print("| --- | --- | --- | --- |")
        for name in names:
            for rate in rates:
                path = _dataset(name, rate, tmp)
                new, old = _verify(path), _verify(path, quadratic=True)
                row = f"| {name} | {rate:g} Hz | {_cell(new, old)} | {_loss(new, old)} |"
                print(row, flush=True)
                if args.keep is None:
                    shutil.rmtree(path)
    finally:
        if args.keep is None:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
