"""``imusim score``: a navigation solution against the truth (docs/score.md); ``imusim filter``
is in :mod:`imusim.cli.filter`.  Heavy modules are imported inside the commands."""

from __future__ import annotations

import time

import click

from .common import _check_plot_path, _fail, _json, main


def _parse_keys(keys_file, key_values) -> dict:
    """Keys from --keys FILE and -k KEY=VALUE (values read as YAML: numbers, lists...)."""
    import yaml

    from ..analysis.score.score import SolutionError, read_keys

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
    from ..analysis.score import score as sc
    from ..dataset.check import DatasetError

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
