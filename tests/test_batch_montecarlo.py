"""The Monte Carlo of ``imusim analyze`` on the batch executors, reduced as runs finish."""

from __future__ import annotations

import numpy as np
import pytest

from imusim.analysis.montecarlo import RunningMoments, analyze
from imusim.pipeline import resolve

SMALL = {"runs": 6, "duration_s": 20.0, "grade": "tactical", "seed": 2, "source": "static"}


def test_running_moments_equal_the_two_pass_statistics():
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 1e-3, size=(500, 4, 9)) * np.logspace(-8, 3, 9)
    m = RunningMoments()
    for row in x:
        m.add(row)
    np.testing.assert_allclose(m.mean, x.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(m.std(), x.std(axis=0, ddof=1), rtol=1e-9)


@pytest.fixture(scope="module")
def serial():
    profile, _ = resolve("static")
    return profile, analyze(profile, processes=1, **SMALL)


def _same(a, b):
    for key in ("t", "predicted", "monte_carlo", "mean"):
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_the_result_does_not_depend_on_the_workers(serial):
    profile, ref = serial
    seen = []
    _same(analyze(profile, processes=2, progress=seen.append, **SMALL), ref)
    assert seen == [1] * SMALL["runs"]


def test_dask_local_cluster_gives_the_same_result(serial):
    distributed = pytest.importorskip("distributed")
    profile, ref = serial
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        _same(analyze(profile, scheduler=cluster.scheduler_address, **SMALL), ref)


def test_analyze_flags_for_the_executors(monkeypatch):
    import builtins
    from pathlib import Path

    from click.testing import CliRunner

    from imusim.cli import main

    static = Path(__file__).resolve().parents[1] / "trajectories" / "static.yaml"
    args = ["analyze", "--profile", str(static), "--runs", "2", "--duration", "2"]
    res = CliRunner().invoke(main, [*args, "--jobs", "2", "--scheduler", "tcp://127.0.0.1:1"])
    assert res.exit_code == 2 and "--jobs" in res.output
    real = builtins.__import__

    def no_dask(name, *a, **k):
        if name == "distributed" or name.startswith("distributed."):
            raise ImportError("No module named 'distributed'")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    res = CliRunner().invoke(main, [*args, "--scheduler", "tcp://127.0.0.1:1"])
    assert res.exit_code == 2 and "pip install 'imusim[dask]'" in res.output
    assert "Traceback" not in res.output
