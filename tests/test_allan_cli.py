"""``imusim allan`` on the edge: an ideal IMU's ``imu - truth`` (zero everywhere), and ``--plot``
without matplotlib (refused before anything is computed, for ``analyze`` and ``score`` too)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings

import numpy as np
import pytest
from click.testing import CliRunner

from imusim.analysis.allan import FLICKER_ADEV, read_noise
from imusim.cli import main


@pytest.fixture(scope="module")
def ideal(tmp_path_factory):
    out = tmp_path_factory.mktemp("allan") / "static"
    r = CliRunner().invoke(
        main,
        [
            "generate",
            "--profile",
            "static",
            "--duration",
            "20",
            "--imu",
            "ideal",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    return out


def test_the_errors_of_an_ideal_imu_are_zero_without_a_warning(ideal, tmp_path):
    png = tmp_path / "zero.png"
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # numpy's log of 0
        warnings.simplefilter("error", UserWarning)  # matplotlib's log axis of zeros
        r = CliRunner().invoke(main, ["allan", str(ideal), "--errors", "--json"])
        text = CliRunner().invoke(main, ["allan", str(ideal), "--errors", "--plot", str(png)])
    assert r.exit_code == 0 and r.exception is None, r.output
    assert r.stderr == ""
    rep = json.loads(r.stdout)
    # imu - truth of an ideal IMU is exactly 0: every second difference of its sum is 0.
    for sensor in ("accelerometer", "gyroscope"):
        s = rep[sensor]
        assert all(v == 0.0 for axis in s["adev"].values() for v in axis)
        assert s["identically_zero"] == [True, True, True]
        assert s["white_noise_per_sqrt_hz"] == [0.0, 0.0, 0.0]
        assert s["bias_instability"] == [0.0, 0.0, 0.0]
        assert s["bias_instability_tau_s"] == [None, None, None]  # no minimum to place
    assert text.exit_code == 0 and text.exception is None, text.output
    assert "identically zero" in text.stdout and "undefined" in text.stdout
    assert png.stat().st_size > 1000


def test_read_noise_reads_zeros_and_interpolates_log_log():
    tau = np.array([0.5, 2.0, 8.0])
    a = np.array([[0.0, 4.0, 0.0], [0.0, 1.0, 3.0], [0.0, 2.0, 5.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        noise = read_noise(tau, a)
    # log 1 s is halfway between log 0.5 and log 2: the geometric mean of the neighbours.
    assert noise["white_noise"][0] == 0.0
    assert noise["white_noise"][1] == pytest.approx(math.sqrt(4.0 * 1.0), rel=1e-12)
    assert math.isnan(noise["white_noise"][2])  # next to a single zero: no log-log line
    assert noise["bias_instability"].tolist() == pytest.approx([0.0, 1.0 / FLICKER_ADEV, 0.0])
    assert math.isnan(noise["bias_instability_tau_s"][0])
    assert noise["bias_instability_tau_s"][1:].tolist() == [2.0, 0.5]
    exact = read_noise(np.array([0.1, 1.0, 10.0]), np.array([3.0, 0.0, 1.0]))
    assert exact["white_noise"].tolist() == [0.0]  # 1 s is a cluster time: its value


#: Runs imusim's command line with matplotlib made unimportable (None in sys.modules).
_NO_MATPLOTLIB = (
    "import sys; sys.modules['matplotlib'] = None; from imusim.cli import main; main(sys.argv[1:])"
)


def _without_matplotlib(*args):
    return subprocess.run(
        [sys.executable, "-c", _NO_MATPLOTLIB, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )


def _assert_refused_for_the_plot(r, command, png):
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stdout == "" and "Traceback" not in r.stderr
    assert r.stderr.startswith(f"error: {command} --plot: ") and r.stderr.count("\n") == 1
    assert "pip install 'imusim[plot]'" in r.stderr and "matplotlib" in r.stderr
    assert not png.exists()


def test_allan_plot_without_matplotlib_is_refused_before_computing(ideal, tmp_path):
    png = tmp_path / "adev.png"
    r = _without_matplotlib("allan", ideal, "--plot", png)
    _assert_refused_for_the_plot(r, "allan", png)


def test_analyze_plot_without_matplotlib_is_refused(tmp_path):
    png = tmp_path / "envelopes.png"
    r = _without_matplotlib(
        "analyze", "--profile", "car", "--runs", "2", "--duration", "5", "--plot", png, "--quiet"
    )
    _assert_refused_for_the_plot(r, "analyze", png)


def test_score_plot_without_matplotlib_is_refused_before_the_solution_is_read(ideal, tmp_path):
    png = tmp_path / "errors.png"
    # The solution does not exist: the refusal names the plot, so it came first.
    r = _without_matplotlib("score", ideal, tmp_path / "missing.parquet", "--plot", png)
    _assert_refused_for_the_plot(r, "score", png)
