"""imusim filter's progress bar: drawn on a terminal's stderr (a real pseudo-terminal here), never
in a pipe, with --json or with --quiet; it counts the dataset's IMU epochs."""

from __future__ import annotations

import os
import subprocess
import sys

import pandas as pd
import pytest
from click.testing import CliRunner

import imusim

pty = pytest.importorskip("pty")  # POSIX only
pytest.importorskip("tqdm")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("progress") / "car"
    imusim.generate("car", out, rate_hz=20.0, duration_s=20.0)
    return out


def _env():
    return {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), "COLUMNS": "100"}


def _filter_on_a_terminal(dataset, out, *flags):
    """Run ``imusim filter`` with its stderr on a pseudo-terminal of 24 x 100 characters (a
    terminal of no size would have tqdm draw nothing); returns (status, stdout, what the
    terminal received)."""
    import fcntl
    import struct
    import termios

    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    cmd = [sys.executable, "-m", "imusim", "filter", str(dataset), "--out", str(out), *flags]
    proc = subprocess.Popen(
        cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=slave, env=_env()
    )
    os.close(slave)
    received = []
    while True:  # until the child's end closes the terminal (EIO on Linux, b"" elsewhere)
        try:
            chunk = os.read(master, 65536)
        except OSError:
            break
        if not chunk:
            break
        received.append(chunk)
    os.close(master)
    stdout = proc.stdout.read()
    proc.stdout.close()
    status = proc.wait(timeout=300)
    return status, stdout.decode(), b"".join(received).decode("utf-8", "replace")


def test_the_bar_shows_on_a_terminal(dataset, tmp_path):
    status, stdout, terminal = _filter_on_a_terminal(dataset, tmp_path / "sol.parquet")
    assert status == 0, terminal
    rows = len(pd.read_parquet(dataset / "imu.parquet"))
    assert "filter:" in terminal and f"/{rows}" in terminal and "epochs" in terminal, terminal
    assert stdout.startswith("wrote ")


@pytest.mark.parametrize("flag", ["--json", "--quiet"])
def test_no_bar_with_json_or_quiet(dataset, tmp_path, flag):
    status, stdout, terminal = _filter_on_a_terminal(dataset, tmp_path / "sol.parquet", flag)
    assert status == 0, terminal
    assert terminal == "" and stdout


def test_no_bar_in_a_pipe(dataset, tmp_path):
    cmd = [sys.executable, "-m", "imusim", "filter", str(dataset), "--out", str(tmp_path / "s.csv")]
    res = subprocess.run(
        cmd, capture_output=True, text=True, env=_env(), timeout=300, stdin=subprocess.DEVNULL
    )
    assert res.returncode == 0, res.stderr
    assert res.stderr == "" and res.stdout.startswith("wrote ")


def test_the_bar_counts_every_imu_epoch_once(dataset, tmp_path, monkeypatch):
    calls = []

    class Spy:
        def __init__(self, total, desc, unit="it", quiet=False):
            self.total, self.quiet, self.done, self.closed = total, quiet, 0, False
            calls.append(self)

        def __call__(self, n=1):
            assert n >= 0
            self.done += n

        def close(self):
            self.closed = True

    from imusim.cli import main

    monkeypatch.setattr("imusim.cli.filter.progress", Spy)
    res = CliRunner().invoke(main, ["filter", str(dataset), "--out", str(tmp_path / "s.csv")])
    assert res.exit_code == 0, res.output
    rows = len(pd.read_parquet(dataset / "imu.parquet"))
    assert len(calls) == 1 and calls[0].total == calls[0].done == rows
    assert calls[0].closed and not calls[0].quiet
