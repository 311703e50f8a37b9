"""``imusim score``: a navigation solution against the truth; ``imusim filter``: the reference
GNSS/INS filter (docs/score.md).  Heavy modules are imported inside the commands."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import click

from .common import _check_plot_path, _fail, _json, main, progress


def _parse_keys(keys_file, key_values) -> dict:
    """Keys from --keys FILE and -k KEY=VALUE (values read as YAML: numbers, lists...)."""
    import yaml

    from ..score import SolutionError, read_keys

    keys = {}
    if keys_file is not None:
        keys.update(read_keys(keys_file, "the --keys file"))
    for item in key_values:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise SolutionError("score -k", f"expected KEY=VALUE, got {item!r}")
        try:
            keys[name.strip()] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise SolutionError("score -k", f"cannot read the value of {item!r}") from None
    return keys


@main.command("score")
@click.argument("dataset", type=click.Path())
@click.argument("solution", type=click.Path())
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object (SI units).")
@click.option(
    "--plot",
    "plot_path",
    type=click.Path(),
    help="Also save the error time series with the +-3 sigma envelopes (or, for a batch, the "
    "ANEES over time) to this file, e.g. errors.png (needs matplotlib).",
)
@click.option(
    "--keys",
    "keys_file",
    type=click.Path(),
    help="YAML or JSON file of the solution's keys (units, frames; docs/score.md).",
)
@click.option(
    "-k",
    "--key",
    "key_values",
    multiple=True,
    metavar="KEY=VALUE",
    help="One key, e.g. -k angle_unit=deg -k origin=truth (repeatable; over --keys and the "
    "solution's sidecar).",
)
def score(dataset, solution, as_json, plot_path, keys_file, key_values):
    """Score a navigation SOLUTION against the truth of DATASET.

    DATASET is a dataset folder and SOLUTION a .parquet or .csv file; or DATASET is a batch of
    Monte Carlo runs (run=00000/ ... folders) and SOLUTION a folder with one file per run, named
    by its run number.  Prints the errors (north/east/down, velocity, attitude, roll, pitch,
    heading: mean, RMS, max, 95th percentile; CEP50/95) and, with sigma columns, the NEES
    consistency per block and a verdict.
    """
    from .. import score as sc
    from ..dataset import DatasetError

    _check_plot_path(plot_path)
    started = time.perf_counter()
    try:
        keys = _parse_keys(keys_file, key_values)
        if sc.is_batch(dataset):
            result = sc.score_batch(dataset, solution, keys)
        else:
            result = sc.score(dataset, solution, keys)
    except (sc.SolutionError, DatasetError) as exc:
        _fail(str(exc))
    summary = result.summary
    summary["elapsed_s"] = round(time.perf_counter() - started, 3)
    note = None
    if plot_path:
        try:
            (sc.plot_batch if isinstance(result, sc.BatchScore) else sc.plot_score)(
                result, plot_path
            )
            summary["plot"] = str(plot_path)
        except ImportError as exc:
            note = f"note: {exc}; no plot"
            summary["plot"] = None
        except (OSError, ValueError, RuntimeError) as exc:
            _fail(f"score --plot: cannot save {plot_path}: {exc}")
    if note:
        click.echo(note, err=True)
    if as_json:
        click.echo(_json(summary))
        return
    click.echo(sc.format_report(summary))
    if summary.get("plot"):
        click.echo(f"  plot saved to {plot_path}")


@main.command("filter")
@click.argument("dataset", type=click.Path())
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(),
    help="Solution file to write (.parquet or .csv), in the score format.",
)
@click.option("--force", is_flag=True, help="Replace an existing solution file.")
@click.option("--gnss/--no-gnss", default=None, help="Use the GNSS fixes [when present].")
@click.option("--odometer/--no-odometer", default=None, help="Use the odometer [when present].")
@click.option("--baro/--no-baro", default=None, help="Use the barometer [when present].")
@click.option(
    "--gnss-error-states/--no-gnss-error-states",
    default=None,
    help="Augment the receiver's Gauss-Markov errors as states [when it has them].",
)
@click.option(
    "--max-step",
    "max_step_s",
    type=float,
    default=1.0,
    show_default=True,
    help="Longest covariance propagation interval [s].",
)
@click.option(
    "--seed",
    type=int,
    default=None,
    help="Seed of the initial error draw [the dataset's own seed].",
)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar.")
def filter_(
    dataset, out, force, gnss, odometer, baro, gnss_error_states, max_step_s, seed, as_json, quiet
):
    """Run the reference GNSS/INS filter (loosely coupled error-state EKF with feedback) over
    DATASET and write its solution with sigma and covariance columns (docs/score.md)."""
    # The filter's matrices are 20-30 wide, where BLAS threads cost more than they give (and far
    # more on a busy machine): one thread, when numpy is not loaded yet.
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    from ..dataset import DatasetError
    from ..ekf import FilterError, FilterOptions, run_filter, write_solution

    if seed is not None and seed < 0:
        _fail(f"filter --seed: must be a non-negative integer, got {seed}")
    if not (math.isfinite(max_step_s) and 0 < max_step_s <= 60):
        _fail(f"filter --max-step: must be a number of seconds within (0, 60], got {max_step_s:g}")
    path = Path(out)
    if path.suffix.lower() not in (".parquet", ".csv"):
        _fail(
            f"filter --out: {out} must end in .parquet or .csv (the extension chooses the format)"
        )
    if path.exists() and not force:
        _fail(f"filter --out: {out} exists; give --force to replace it")
    started = time.perf_counter()
    options = FilterOptions(
        gnss=gnss,
        odometer=odometer,
        baro=baro,
        gnss_error_states=gnss_error_states,
        max_step_s=max_step_s,
        seed=seed,
    )
    bar, shown = None, 0

    def report(done, total):
        """The bar on stderr (a terminal only, not with --json or --quiet), made at the first
        filter epoch, when the total is known."""
        nonlocal bar, shown
        if bar is None:
            bar = progress(total, "filter", unit=" epochs", quiet=as_json or quiet)
        bar(done - shown)
        shown = done

    try:
        try:
            solution = run_filter(dataset, options, progress=report)
        finally:  # cleared before any message
            if bar is not None:
                bar.close()
        write_solution(solution, path, force=force)
    except (FilterError, DatasetError) as exc:
        _fail(str(exc))
    except OSError as exc:
        _fail(f"filter --out: cannot write {out}: {exc}")
    report = {
        "solution": str(path),
        "epochs": len(solution),
        "states": solution.attrs["states"],
        "updates": solution.attrs["updates"],
        "elapsed_s": round(time.perf_counter() - started, 3),
    }
    if as_json:
        click.echo(_json(report))
        return
    updates = ", ".join(f"{k} {v}" for k, v in report["updates"].items() if v)
    click.echo(
        f"wrote {path}: {report['epochs']} epochs, {len(report['states'])} states, updates: "
        f"{updates or 'none'} ({report['elapsed_s']:.2f} s)"
    )
