"""Progress bars: on a terminal's stderr only; silent with --quiet, --json or a pipe."""

from __future__ import annotations

import io
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from imusim.cli import common, main

STATIC = Path(__file__).resolve().parents[1] / "trajectories" / "static.yaml"


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_no_bar_when_stderr_is_not_a_terminal(monkeypatch):
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    bar = common.progress(10, "runs")
    bar(3)
    bar.close()
    assert sys.stderr.getvalue() == ""


def test_a_bar_on_a_terminal_and_none_when_quiet(monkeypatch):
    pytest.importorskip("tqdm")
    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    bar = common.progress(10, "runs", unit=" runs")
    for _ in range(10):
        bar()
    bar.close()
    assert "runs:" in term.getvalue() and "/10" in term.getvalue()  # drawn, then cleared
    quiet = _Terminal()
    monkeypatch.setattr(sys, "stderr", quiet)
    bar = common.progress(10, "runs", quiet=True)
    bar(10)
    bar.close()
    assert quiet.getvalue() == ""


def test_a_bar_starts_no_thread(monkeypatch):
    """A run forks its truth-window workers only while it is single-threaded (imusim.windows):
    the bar of a terminal must not start tqdm's monitor thread."""
    import threading

    pytest.importorskip("tqdm")
    monkeypatch.setattr(sys, "stderr", _Terminal())
    before = threading.active_count()
    bar = common.progress(10, "epochs")
    bar(5)
    assert threading.active_count() == before
    bar.close()


def test_generate_and_batches_report_progress(tmp_path, monkeypatch):
    """The commands hand their work to the bar: epochs of a run, runs of a batch."""
    calls = []

    class Spy:
        def __init__(self, total, desc, unit="it", quiet=False):
            self.total, self.quiet = total, quiet
            calls.append(self)
            self.done = 0

        def __call__(self, n=1):
            self.done += n

        def close(self):
            pass

    monkeypatch.setattr("imusim.cli.generate.progress", Spy)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    args = ["generate", "--profile", "car", "--duration", "5"]
    res = CliRunner().invoke(main, [*args, "--runs", "3", "--jobs", "1", "--out",
                                    str(tmp_path / "b")])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert calls[-1].total == 3 and calls[-1].done == 3 and not calls[-1].quiet
    res = CliRunner().invoke(main, [*args, "--quiet", "--out", str(tmp_path / "one")])
    assert res.exit_code == 0, res.output
    assert calls[-1].quiet


def test_analyze_is_silent_under_json(monkeypatch):
    seen = []

    def spy(total, desc, unit="it", quiet=False):
        seen.append(quiet)
        return common._NoProgress()

    monkeypatch.setattr("imusim.cli.analyze.progress", spy)
    args = ["analyze", "--profile", str(STATIC), "--runs", "2", "--duration", "2", "--jobs", "1"]
    res = CliRunner().invoke(main, [*args, "--json"])
    assert res.exit_code == 0, res.output
    assert seen == [True]


def test_verify_counts_the_epochs_it_flies(tmp_path, monkeypatch):
    """Both flights (the ideal IMU, then the real one) feed the bar; --json silences it."""
    import imusim

    calls = []

    class Spy:
        def __init__(self, total, desc, unit="it", quiet=False):
            self.total, self.quiet, self.done = total, quiet, 0
            calls.append(self)

        def __call__(self, n=1):
            self.done += n

        def close(self):
            pass

    monkeypatch.setattr("imusim.cli.verify.progress", Spy)
    path = imusim.generate("car", tmp_path / "car", duration_s=30)
    assert CliRunner().invoke(main, ["verify", str(path)]).exit_code == 0
    assert calls[-1].total == calls[-1].done == 2 * 3001 and not calls[-1].quiet
    assert CliRunner().invoke(main, ["verify", str(path), "--json"]).exit_code == 0
    assert calls[-1].quiet
