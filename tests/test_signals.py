"""``imusim generate`` stopped by a signal in the middle of writing a dataset.

SIGINT, SIGTERM and SIGHUP: exit status 128 + signum, one line on stderr and no traceback, no
partial folder, no target and no parent folder created, an existing dataset replaced with
``--force`` left exactly as it was; a burst of Ctrl-C the same. SIGKILL cannot be cleaned up
after: the partial folder stays, and the next run in that folder reports and removes it, while
the partial folder of a run still going is never touched.

Every run is one hour at 1000 Hz (3.6 million epochs, several seconds), signalled once its
partial folder holds a file; every wait is bounded.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from processes import default_signals

pytestmark = pytest.mark.skipif(
    not hasattr(signal, "SIGHUP") or not sys.platform.startswith("linux"),
    reason="POSIX signals, Linux process semantics",
)

ROOT = Path(__file__).resolve().parents[1]
WAIT_S = 60.0  # bound of every wait; a healthy run needs well under a second for each
PARTIAL = re.compile(r"^\..+\.imusim-partial-\d+-[a-z0-9_]+$")


def _profile(name):
    """A shipped profile file (trajectories/, their one source)."""
    path = ROOT / "trajectories" / f"{name}.yaml"
    assert path.is_file(), f"no shipped profile {path}"
    return path


def _imusim():
    script = Path(sys.executable).parent / "imusim"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "imusim.cli"]


def _generate(out, *extra, profile="drive_1h", rate="1000"):
    cmd = [*_imusim(), "generate", "--profile", str(_profile(profile)), "--rate", rate]
    return [*cmd, "--out", str(out), *extra]


def _start(out, *extra):
    return subprocess.Popen(
        _generate(out, *extra),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # our signals only: not the terminal's, not pytest's
        preexec_fn=default_signals,
    )


def _partials(folder):
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return [p for p in folder.iterdir() if PARTIAL.match(p.name)]


def _wait_mid_write(proc, parent):
    """The run's partial folder, once the writer has opened its first file."""
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        for p in _partials(parent):
            try:
                if any(f.name == "truth.parquet" for f in p.iterdir()):
                    return p
            except FileNotFoundError:
                pass
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the run ended before it was signalled ({proc.returncode}): {err}")
        time.sleep(0.01)
    proc.kill()
    proc.communicate()
    pytest.fail(f"no partial folder with a file appeared in {parent} within {WAIT_S} s")


def _finish(proc):
    try:
        return proc.communicate(timeout=WAIT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail(f"the run did not end within {WAIT_S} s of the signal: it hangs")


def _snapshot(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(Path(folder).rglob("*"))}


def _existing_dataset(path):
    r = subprocess.run(
        _generate(path, profile="car", rate="5"), capture_output=True, text=True, timeout=WAIT_S
    )
    assert r.returncode == 0, r.stderr
    return _snapshot(path)


def _assert_one_line_no_traceback(err, signum):
    assert "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert signal.Signals(signum).name in err, err


@pytest.mark.parametrize("replace", [False, True], ids=["new-nested-target", "force-replace"])
@pytest.mark.parametrize(
    "signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=lambda s: signal.Signals(s).name
)
def test_signal_mid_write_leaves_nothing(tmp_path, signum, replace):
    if replace:
        out = tmp_path / "car"
        before = _existing_dataset(out)
        proc = _start(out, "--force")
    else:
        out = tmp_path / "new" / "a" / "b"  # three folders this run creates
        proc = _start(out)
    _wait_mid_write(proc, out.parent)
    proc.send_signal(signum)
    _, err = _finish(proc)
    assert proc.returncode == 128 + signum, (proc.returncode, err)
    _assert_one_line_no_traceback(err, signum)
    if replace:
        assert sorted(p.name for p in tmp_path.iterdir()) == ["car"]
        assert _snapshot(out) == before
    else:
        assert list(tmp_path.iterdir()) == [], "no partial folder, target or created parent"


def test_repeated_ctrl_c_leaves_nothing(tmp_path):
    """Impatient Ctrl-C: the later ones land while the first one's cleanup runs.

    After the first, one more Ctrl-C every 2 ms until the process has ended (the wait is on its
    exit), so later ones land all through the cleanup, however long it takes on this machine.
    """
    out = tmp_path / "new" / "car"
    proc = _start(out)
    _wait_mid_write(proc, out.parent)
    deadline = time.monotonic() + WAIT_S  # a hang guard
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=0.002)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            pass
    _, err = _finish(proc)
    # A Ctrl-C that lands in the last moments of the interpreter's exit, after Python has reset
    # the handlers, ends it by SIGINT itself: the same status 130 to a shell, after the cleanup.
    assert proc.returncode in (128 + signal.SIGINT, -signal.SIGINT), (proc.returncode, err)
    _assert_one_line_no_traceback(err, signal.SIGINT)
    assert list(tmp_path.iterdir()) == []


def test_sigkill_leftover_is_reported_and_swept_by_the_next_run(tmp_path):
    parent = tmp_path / "outputs"
    parent.mkdir()
    proc = _start(parent / "drive")
    partial = _wait_mid_write(proc, parent)
    proc.kill()
    _finish(proc)
    assert proc.returncode == -signal.SIGKILL
    assert partial.is_dir(), "SIGKILL cannot be cleaned up after"
    r = subprocess.run(
        _generate(parent / "car", profile="car", rate="5"),
        capture_output=True,
        text=True,
        timeout=WAIT_S,
    )
    assert r.returncode == 0, r.stderr
    assert "removed" in r.stderr and partial.name in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert sorted(p.name for p in parent.iterdir()) == ["car"]


def test_partial_of_a_running_generate_is_never_swept(tmp_path):
    proc = _start(tmp_path / "long")
    try:
        partial = _wait_mid_write(proc, tmp_path)
        r = subprocess.run(
            _generate(tmp_path / "car", profile="car", rate="5"),
            capture_output=True,
            text=True,
            timeout=WAIT_S,
        )
        assert r.returncode == 0, r.stderr
        assert partial.is_dir() and (partial / "truth.parquet").is_file()
        assert "removed" not in r.stderr, r.stderr
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        _finish(proc)
    assert proc.returncode == 128 + signal.SIGTERM
    assert sorted(p.name for p in tmp_path.iterdir()) == ["car"]


STARTING = """
import sys

class CtrlC:
    # Ctrl-C while Python imports the command line (before the commands handle signals).
    def find_spec(self, name, path=None, target=None):
        if name == "imusim.cli":
            raise KeyboardInterrupt

sys.meta_path.insert(0, CtrlC())
sys.argv = ["imusim", "generate", "--profile", "car", "--out", sys.argv[1]]
from imusim.console import run

run()
"""


def test_ctrl_c_while_the_command_line_starts_is_one_line(tmp_path):
    r = subprocess.run(
        [sys.executable, "-c", STARTING, str(tmp_path / "car")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 130, r.stderr
    assert r.stderr == "error: interrupted by SIGINT; stopped before it started\n"
    assert list(tmp_path.iterdir()) == []


def test_python_m_imusim_is_the_command_line():
    r = subprocess.run(
        [sys.executable, "-m", "imusim", "--version"], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0, r.stderr
    assert "version" in r.stdout


DROPPED = """
import os, signal, sys, weakref

import numpy as np

from imusim.dataset import read as dataset
from imusim.core.interrupt import handle_signals


def in_a_callback():
    # SIGTERM to itself; its handler runs within this callback's loop, and Python prints and
    # drops the exception it raises (as for one that lands in a __del__ or a collection).
    os.kill(os.getpid(), signal.SIGTERM)
    for _ in range(200000):
        pass


class Lost:
    pass


def chunks():
    for k in range(200):
        if k == 3:
            lost = Lost()
            weakref.finalize(lost, in_a_callback)
            del lost
        t = np.arange(1000.0) + 1000.0 * k
        yield {"imu": {"t": t, **{c: np.zeros(1000) for c in dataset.IMU_COLUMNS if c != "t"}}}


handle_signals()
dataset.write_dataset(sys.argv[1], chunks(), {"profile": {"imu_rate_hz": 1.0}})
print("written", flush=True)
"""


def test_a_signal_whose_exception_was_dropped_still_stops_the_write(tmp_path):
    """A handler's exception raised where Python drops it (a weakref callback here) is raised
    again at the writer's next chunk: the write stops, exit 128 + SIGTERM, nothing left."""
    r = subprocess.run(
        [sys.executable, "-c", DROPPED, str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=WAIT_S,
        start_new_session=True,
        preexec_fn=default_signals,
    )
    assert "Exception ignored" in r.stderr, r.stderr  # the case under test did happen
    assert r.returncode == 128 + signal.SIGTERM, (r.returncode, r.stderr)
    assert list(tmp_path.iterdir()) == []
