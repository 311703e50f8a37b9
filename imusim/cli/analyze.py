"""``imusim analyze``: the error-state model's predicted sigma against a Monte Carlo."""

from __future__ import annotations

import math

import click

from .common import (
    _check_plot_path,
    _fail,
    _fail_flag,
    _json,
    _NonEmptyPath,
    _profile_argument,
    _save_figure,
    main,
    progress,
)


@main.command()
@click.option(
    "-p",
    "--profile",
    "profile_path",
    required=True,
    type=_NonEmptyPath(),
    help="Motion profile: a YAML file, the name of a shipped profile (car, car.yaml), or - "
    "to read it from standard input.",
)
@click.option("--runs", type=int, default=200, show_default=True, help="Monte Carlo runs.")
@click.option(
    "--duration",
    "duration_s",
    type=float,
    default=600.0,
    show_default=True,
    help="Analysed span from the start [s].",
)
@click.option("--imu", "imu_grade", help="IMU grade [the profile's imu, else tactical].")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the runs.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--plot", "plot_path", type=_NonEmptyPath(), help="Save the envelopes.")
@click.option("--jobs", type=int, help="Worker processes [the machine's cores].")
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    help="Run the Monte Carlo runs on the Dask cluster of this scheduler (tcp://host:8786). "
    "Needs pip install 'imusim[dask]'.",
)
@click.option("--quiet", "-q", is_flag=True, help="No progress bar.")
def analyze(
    profile_path, runs, duration_s, imu_grade, seed, as_json, plot_path, jobs, scheduler, quiet
):
    """Predicted (error-state model) against Monte Carlo sigma of free-inertial errors.

    The runs are reduced as they finish (running moments), so memory does not grow with --runs
    (at most 1,000,000)."""
    from ..analysis.montecarlo import MAX_ANALYSIS_EPOCHS, MAX_RUNS
    from ..motion.vehicles import MAX_DURATION_S

    if not 2 <= runs <= MAX_RUNS:
        _fail_flag(
            "--runs",
            f"must be within [2, {MAX_RUNS}], got {runs}: a sample standard deviation needs at "
            f"least 2 runs, and {MAX_RUNS:,} already give it to +-0.14% (95%), a hundred times "
            "finer than the model check needs (a million 10 s runs take about two hours on 2 "
            "cores)",
        )
    if not (math.isfinite(duration_s) and 0 < duration_s <= MAX_DURATION_S):
        _fail_flag(
            "--duration",
            f"must be a number of seconds within (0, {MAX_DURATION_S:.0f}] (10 days), "
            f"got {duration_s:g}",
        )
    if seed < 0:
        _fail_flag("--seed", f"must be a non-negative integer, got {seed}")
    if jobs is not None and not 1 <= jobs <= 1024:
        _fail_flag("--jobs", f"must be a number of worker processes within [1, 1024], got {jobs}")
    if scheduler is not None and jobs is not None:
        _fail_flag("--jobs", "is the local pool's size; with --scheduler the cluster's workers run")
    if scheduler is not None:
        from ..batch import DaskMissingError, _import_distributed

        try:
            _import_distributed()
        except DaskMissingError as exc:
            _fail(str(exc))
    _check_plot_path(plot_path)
    import numpy as np

    from ..analysis.montecarlo import analyze as run
    from ..batch import BatchError
    from ..profile.model import ProfileError
    from ..sensors.imu import GRADES

    if imu_grade is not None and imu_grade not in GRADES:
        _fail_flag("--imu", f"unknown grade '{imu_grade}'; known grades: {', '.join(GRADES)}")
    try:
        profile, source = _profile_argument(profile_path)
        span = min(duration_s, _profile_duration(profile, source))
        epochs = math.floor(span * profile.imu_rate_hz + 1e-9) + 1
        if epochs > MAX_ANALYSIS_EPOCHS:
            _fail_flag(
                "--duration",
                f"{span:g} s at {profile.imu_rate_hz:g} Hz is {epochs:,} epochs; the analysis "
                f"holds the span in memory in every worker and takes at most "
                f"{MAX_ANALYSIS_EPOCHS:,} (about 0.75 GB each): shorten --duration to at most "
                f"{(MAX_ANALYSIS_EPOCHS - 1) / profile.imu_rate_hz:g} s",
            )
        report_t = sorted({t for t in (60.0, 300.0, 600.0) if t <= span} | {span})
        times = np.union1d(report_t, np.linspace(0.0, span, 61)[1:]) if plot_path else report_t
        bar = progress(runs, "runs", unit=" runs", quiet=quiet or as_json)
        try:
            full = run(
                profile,
                runs=runs,
                duration_s=span,
                grade=imu_grade,
                seed=seed,
                times=times,
                source=source,
                processes=jobs,
                scheduler=scheduler,
                progress=bar,
            )
        finally:
            bar.close()
    except ProfileError as exc:
        _fail(str(exc))
    except BatchError as exc:  # an unreachable --scheduler
        _fail(str(exc))
    if plot_path:
        _plot_envelopes(full, runs, plot_path)
    # The analysis puts report times on IMU epochs: keep the one nearest each requested time.
    keep = np.unique([int(np.argmin(np.abs(full["t"] - t))) for t in report_t])
    per_time = ("t", "predicted", "monte_carlo", "ratio", "mean")
    result = {k: (v[keep] if k in per_time else v) for k, v in full.items()}
    if as_json:
        report = {"runs": result["runs"], "grade": result["grade"], "part": result["part"]}
        for i, (name, unit) in enumerate(zip(result["states"], result["units"], strict=True)):
            report[name] = {
                "unit": unit,
                "t": result["t"].tolist(),
                "predicted": result["predicted"][:, i].tolist(),
                "monte_carlo": result["monte_carlo"][:, i].tolist(),
            }
        click.echo(_json(report))
        return
    click.echo(
        f"{profile_path}: {result['runs']} runs, IMU {result['grade']} ({result['part']}), "
        "white noise + Gauss-Markov biases, free inertial"
    )
    click.echo(f"{'state':<10} {'t [s]':>7} {'predicted':>11} {'monte carlo':>12} {'ratio':>6}")
    for i, name in enumerate(result["states"]):
        for j, t in enumerate(result["t"]):
            click.echo(
                f"{name:<10} {t:7.1f} {result['predicted'][j, i]:11.4g} "
                f"{result['monte_carlo'][j, i]:12.4g} {result['ratio'][j, i]:6.3f}"
            )
    bound = 1.96 * np.sqrt(1.0 / (2 * (runs - 1)))
    click.echo(f"(the sample sigma of {runs} runs is within +-{bound:.0%} of the true one, 95%)")


def _profile_duration(profile, source):
    from ..motion.trajectory import build_trajectory

    return build_trajectory(profile, str(source)).duration


def _plot_envelopes(res, runs, plot_path):
    """Predicted sigma over time against the Monte Carlo sample sigma, one panel per state."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        click.echo(
            "note: matplotlib is not installed (pip install 'imusim[plot]'); no plot", err=True
        )
        return
    fig, axes = plt.subplots(3, 3, figsize=(12, 8), sharex=True)
    for i, ax in enumerate(axes.ravel()):
        ax.plot(res["t"], res["predicted"][:, i], "k-", label="predicted 1-sigma")
        ax.plot(res["t"], res["monte_carlo"][:, i], "r.", label=f"Monte Carlo ({runs} runs)")
        ax.set_title(f"{res['states'][i]} [{res['units'][i]}]")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    _save_figure(fig, plot_path)
    plt.close(fig)
