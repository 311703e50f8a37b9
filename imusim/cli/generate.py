"""``imusim generate``: a dataset folder from a profile; ``imusim profiles``: the shipped ones."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import click

from .common import _fail, _fail_flag, _json, _NonEmptyPath, _read_stdin_profile, main, progress
from .summary import batch_summary, dataset_summary, format_summary


@main.command()
@click.option(
    "-p",
    "--profile",
    "profile_path",
    required=True,
    type=_NonEmptyPath(),
    help="Motion profile: a YAML file, the name of a shipped profile (car, car.yaml; "
    "'imusim profiles' lists them), or - to read it from standard input.",
)
@click.option("-o", "--out", type=_NonEmptyPath(), help="Output folder [outputs/<name>].")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the random streams.")
@click.option("--rate", "rate_hz", type=float, help="IMU rate [Hz]; overrides imu_rate_hz.")
@click.option(
    "--duration",
    "duration_s",
    type=float,
    help="End the run at this time [s] (the motion up to it is the profile's).",
)
@click.option(
    "--force", is_flag=True, help="Replace an existing output folder (only an imusim dataset)."
)
@click.option(
    "--imu",
    "imu_grade",
    metavar="GRADE",
    help="IMU error preset: consumer, automotive, industrial, tactical, navigation, or ideal "
    "(no errors); sets the profile's imu.grade. See docs/imu-errors.md.",
)
@click.option(
    "--runs",
    type=int,
    help="Write a Monte Carlo batch of this many runs: OUT/run=00000/... (Hive partitions) "
    "and OUT/batch.json; run i has the seed SeedSequence(seed).spawn(runs)[i]. A rerun keeps "
    "the complete runs and redoes the others.",
)
@click.option("--jobs", type=int, help="Worker processes of a batch [the machine's cores].")
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    help="Run the batch's runs on the Dask cluster of this scheduler (tcp://host:8786); its "
    "workers must see --out. Needs pip install 'imusim[dask]'.",
)
@click.option(
    "--compression",
    type=click.Choice(["none", "lz4", "zstd"]),
    help="Parquet codec [lz4, float columns BYTE_STREAM_SPLIT]; zstd is ~5% smaller and "
    "slower, none the plain files of earlier versions.",
)
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help="Print what was written as one JSON object on standard output (no summary, no bar).",
)
@click.option(
    "--quiet", "-q", is_flag=True, help="No progress bar and no summary (errors are still told)."
)
def generate(
    profile_path,
    out,
    seed,
    rate_hz,
    duration_s,
    force,
    imu_grade,
    runs,
    jobs,
    scheduler,
    compression,
    as_json,
    quiet,
):
    """Generate a dataset (truth.parquet, imu.parquet, the sensors' tables, manifest.json) from
    a profile, or a batch of them (--runs).

    Standard output stays empty unless --json is given; the summary of what was written and
    what to do next goes to standard error (not with --quiet or --json).
    """
    from ..batch import MAX_BATCH_RUNS

    if out == "-":
        _fail_flag(
            "--out",
            "takes a folder; - (standard output) is not supported for a dataset folder, which "
            "is several files: give a folder such as outputs/car",
        )
    if runs is not None and not 1 <= runs <= MAX_BATCH_RUNS:
        _fail_flag("--runs", f"must be a number of runs within [1, {MAX_BATCH_RUNS}], got {runs}")
    if jobs is not None and not 1 <= jobs <= 1024:
        _fail_flag("--jobs", f"must be a number of worker processes within [1, 1024], got {jobs}")
    if runs is None:
        for flag, value in (("--jobs", jobs), ("--scheduler", scheduler)):
            if value is not None:
                _fail_flag(flag, "applies to a batch only: give --runs N too")
    if scheduler is not None and jobs is not None:
        _fail_flag("--jobs", "is the local pool's size; with --scheduler the cluster's workers run")
    if rate_hz is not None and not (math.isfinite(rate_hz) and 0 < rate_hz <= 10000):
        _fail_flag("--rate", f"must be a rate in Hz within (0, 10000], got {rate_hz:g}")
    if duration_s is not None and not (math.isfinite(duration_s) and 0 < duration_s <= 864000):
        _fail_flag("--duration", f"must be a time in s within (0, 864000], got {duration_s:g}")
    if seed < 0:
        _fail_flag("--seed", f"must be a non-negative integer, got {seed}")
    if imu_grade is not None:
        from ..core.messages import with_choices
        from ..sensors.imu import GRADES

        if imu_grade not in GRADES:
            _fail_flag("--imu", with_choices(f"unknown grade {imu_grade!r}", imu_grade, GRADES,
                                             "known grades"))  # fmt: skip
    from ..batch import BatchError, DaskMissingError, generate_batch
    from ..dataset.writer import DatasetExistsError
    from ..pipeline import DurationError, default_output, resolve, seconds_text
    from ..pipeline import generate as run
    from ..profile.model import ProfileError

    silent = quiet or as_json
    started = time.perf_counter()
    bar = None
    try:
        profile = _read_stdin_profile() if profile_path == "-" else profile_path
        target = Path(out) if out is not None else default_output(resolve(profile, rate_hz)[0])
        if runs is not None:
            bar = progress(runs, "runs", unit=" runs", quiet=silent)
            kept = []

            def done(rec):
                kept.append(rec["kept"])
                bar(1)

            generate_batch(
                profile,
                target,
                runs,
                seed=seed,
                jobs=jobs,
                scheduler=scheduler,
                rate_hz=rate_hz,
                imu=imu_grade,
                duration_s=duration_s,
                compression=compression,
                force=force,
                progress=done,
            )
            bar.close()
            summary = batch_summary(target, runs, sum(kept), time.perf_counter() - started)
        else:
            _refuse_nested(target)
            from ..pipeline import plan

            epochs = None
            if not silent and sys.stderr.isatty():  # the bar's total costs a plan: for a bar
                try:
                    epochs = plan(profile, rate_hz=rate_hz, duration_s=duration_s).manifest[
                        "epochs"
                    ]
                except Exception:  # noqa: BLE001 - the run itself reports a bad profile
                    epochs = None
            bar = progress(epochs, "epochs", unit=" epochs", quiet=silent or epochs is None)
            path = run(
                profile,
                target,
                seed=seed,
                rate_hz=rate_hz,
                imu=imu_grade,
                duration_s=duration_s,
                force=force,
                compression=compression,
                progress=bar,
            )
            bar.close()
            summary = dataset_summary(path, time.perf_counter() - started)
    except DurationError as exc:
        _fail_flag(
            "--duration",
            f"{exc.source} lasts {seconds_text(exc.profile_s)} s; --duration may shorten the "
            f"run but not lengthen it, got {seconds_text(exc.asked_s)} s (give at most "
            f"{seconds_text(exc.profile_s)}, or leave --duration out for the whole profile)",
        )
    except (ProfileError, DatasetExistsError, BatchError, DaskMissingError) as exc:
        _fail(str(exc))
    except OSError as exc:
        _fail(f"cannot write the dataset: {exc}")
    except MemoryError:
        _fail("the run does not fit in memory: shorten the profile or lower --rate")
    finally:
        if bar is not None:
            bar.close()
    if as_json:
        click.echo(_json(summary))
    elif not quiet:
        click.echo(format_summary(summary), err=True)


def _refuse_nested(target: Path) -> None:
    """A dataset is never written inside an imusim dataset or batch."""
    from ..dataset.ownership import nesting_problem

    problem = nesting_problem(target, "dataset")
    if problem is not None:
        _fail(problem)


@main.command()
@click.option("--json", "as_json", is_flag=True, help="Print one JSON list.")
def profiles(as_json):
    """List the shipped profiles: name, description, vehicle, duration and sensors."""
    from ..motion.trajectory import build_trajectory
    from ..profile import shipped
    from ..profile.read import load_profile

    rows = []
    for name in shipped.names():
        path = shipped.path(name)
        profile = load_profile(path)
        duration = build_trajectory(profile, str(path)).duration
        sensors = [p.key for p, cfg in profile.sensors() if cfg is not None]
        imu = profile.imu.grade if profile.imu is not None else None
        rows.append(
            {
                "name": name,
                "description": profile.description or "",
                "vehicle": profile.vehicle,
                "imu_rate_hz": profile.imu_rate_hz,
                "duration_s": duration,
                "imu": imu or ("ideal" if profile.imu is None else "custom"),
                "sensors": [k for k in sensors if k != "imu"],
            }
        )
    if as_json:
        click.echo(_json(rows))
        return
    # The name column as wide as the longest name, so that every row lines up.
    width = max([12, *(len(r["name"]) for r in rows)])
    for r in rows:
        minutes = r["duration_s"] / 60.0
        sensors = ", ".join(r["sensors"]) or "none"
        click.echo(
            f"{r['name']:<{width}} {r['vehicle']:<8} {minutes:6.1f} min  IMU {r['imu']:<10} "
            f"aiding: {sensors}\n{'':<{width + 1}}{r['description']}"
        )
    click.echo("(give one by name: imusim generate --profile car)")
