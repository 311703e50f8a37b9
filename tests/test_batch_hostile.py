"""A batch never touches what is not imusim's: a user's files in its run folders, a second batch
writing into the same folder, a dataset or batch that would nest inside another.

The promise (docs/dataset.md, Batches): a rerun redoes a damaged run folder only when it holds
nothing but imusim's files; otherwise it refuses in one paragraph, exit status 2, with nothing
changed, even with --force.  A second batch into a folder being written is refused with the
first one's pid.
"""

from __future__ import annotations

import hashlib
import os
import select
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imusim.batch import BATCH_FILE, BatchError, generate_batch, run_name
from imusim.batch_folder import CLAIM_FILE
from imusim.cli import main
from imusim.dataset.ownership import claim, release

#: Small runs: 5 s of the shipped car profile with a noisy IMU.
RUN = {"imu": "tactical", "duration_s": 5.0}
ARGS = ["generate", "--profile", "car", "--imu", "tactical", "--duration", "5", "--seed", "7"]


def _tree(folder: Path) -> dict:
    """Everything below ``folder``, links not followed: path -> bytes, "<dir>" or the link."""
    out = {}
    for root, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = Path(root) / name
            rel = str(p.relative_to(folder))
            if p.is_symlink():
                out[rel] = f"-> {os.readlink(p)}"
            elif p.is_dir():
                out[rel] = "<dir>"
            else:
                out[rel] = p.read_bytes()
    return out


def _digests(folder: Path) -> dict:
    return {k: hashlib.sha256(v).hexdigest() for k, v in _tree(folder).items() if v != "<dir>"}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A fresh batch of 2 runs: what every resumed batch must equal, byte for byte."""
    out = tmp_path_factory.mktemp("ref") / "batch"
    generate_batch("car", out, 2, seed=7, jobs=1, **RUN)
    return out


def _copy(reference: Path, dest: Path) -> Path:
    shutil.copytree(reference, dest, symlinks=True)
    return dest


# --------------------------------------------------------------------------------------------
# A user's entries in a damaged run folder


def test_damaged_manifest_and_a_user_file_is_refused(reference, tmp_path):
    out = _copy(reference, tmp_path / "b")
    run1 = out / run_name(1)
    (run1 / "manifest.json").write_bytes(b"{")
    (run1 / "notes.txt").write_bytes(b"my notes\n")
    before = _tree(out)
    res = CliRunner().invoke(main, [*ARGS, "--runs", "2", "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert res.stdout == "" and res.stderr.count("\n") == 1, res.stderr
    assert str(run1) in res.stderr and "notes.txt" in res.stderr
    assert "Traceback" not in res.output
    assert _tree(out) == before  # nothing changed, the user's file above all


def test_missing_table_and_a_user_folder_is_refused_even_with_force(reference, tmp_path):
    out = _copy(reference, tmp_path / "b")
    run0 = out / run_name(0)
    os.remove(run0 / "imu.parquet")
    (run0 / "mine").mkdir()
    (run0 / "mine" / "data.bin").write_bytes(bytes(range(256)))
    before = _tree(out)
    for force in ([], ["--force"]):
        res = CliRunner().invoke(main, [*ARGS, "--runs", "2", "--out", str(out), *force])
        assert res.exit_code == 2, res.output
        assert str(run0) in res.stderr and "mine" in res.stderr and "imu.parquet" in res.stderr
        assert _tree(out) == before


def test_force_on_another_request_does_not_remove_a_user_file(reference, tmp_path):
    """--force redoes every run of a batch of another request: a complete run holding a user's
    file is then refused too (it would be replaced)."""
    out = _copy(reference, tmp_path / "b")
    (out / run_name(1) / "README").write_text("what this run is for")
    before = _tree(out)
    with pytest.raises(BatchError, match="README") as err:
        generate_batch("car", out, 2, seed=8, jobs=1, force=True, **RUN)
    assert "another request" in str(err.value)
    assert _tree(out) == before


def test_force_removing_extra_runs_spares_a_user_file(reference, tmp_path):
    out = _copy(reference, tmp_path / "b")
    (out / run_name(1) / "keep.me").write_bytes(b"x")
    before = _tree(out)
    with pytest.raises(BatchError, match="beyond the 1 runs"):
        generate_batch("car", out, 1, seed=7, jobs=1, force=True, **RUN)
    assert _tree(out) == before


def test_a_run_folder_that_is_a_link_is_not_followed_nor_removed(reference, tmp_path):
    out = _copy(reference, tmp_path / "b")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "precious").write_bytes(b"p")
    shutil.rmtree(out / run_name(1))
    os.symlink(elsewhere, out / run_name(1))
    before, theirs = _tree(out), _tree(elsewhere)
    with pytest.raises(BatchError, match="symbolic link"):
        generate_batch("car", out, 2, seed=7, jobs=1, **RUN)
    assert _tree(out) == before and _tree(elsewhere) == theirs


def test_a_complete_run_keeps_the_user_file_it_holds(reference, tmp_path):
    """A complete run is kept, not redone: the user's file in it is no obstacle, and stays."""
    out = _copy(reference, tmp_path / "b")
    (out / run_name(0) / "notes.txt").write_bytes(b"mine")
    os.remove(out / run_name(1) / "gnss.parquet")  # the other run is redone
    generate_batch("car", out, 2, seed=7, jobs=1, **RUN)
    assert (out / run_name(0) / "notes.txt").read_bytes() == b"mine"
    got = _digests(out)
    assert got.pop(f"{run_name(0)}/notes.txt")
    assert got == _digests(reference)


DAMAGES = ("manifest broken", "table missing", "table truncated", "user file", "user folder")
USER = {"user file", "user folder"}
# Names a user might choose, none of which imusim writes in a run folder of car.yaml.
names = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_-0123456789", min_size=1, max_size=12).map(
    lambda s: f"u{s}"
)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    damages=st.sets(st.sampled_from(DAMAGES)),
    run=st.sampled_from([0, 1]),
    user_name=names,
    content=st.binary(max_size=64),
    force=st.booleans(),
)
def test_any_damage_with_or_without_user_entries(
    reference, damages, run, user_name, content, force
):
    """Any combination of damage and user entries in a run folder: the user's entries stay
    byte for byte, and the rerun either ends as a fresh batch would (its bytes) or refuses
    with exit 2 and nothing changed."""
    with tempfile.TemporaryDirectory() as tmp:
        out = _copy(reference, Path(tmp) / "b")
        folder = out / run_name(run)
        if "manifest broken" in damages:
            (folder / "manifest.json").write_bytes(b'{"conventions": ')
        if "table missing" in damages:
            os.remove(folder / "imu.parquet")
        if "table truncated" in damages:
            data = (folder / "gnss.parquet").read_bytes()
            (folder / "gnss.parquet").write_bytes(data[: len(data) // 2])
        mine = {}
        if "user file" in damages:
            (folder / f"{user_name}.txt").write_bytes(content)
            mine[f"{run_name(run)}/{user_name}.txt"] = content
        if "user folder" in damages:
            (folder / user_name).mkdir()
            (folder / user_name / "x").write_bytes(content)
            mine[f"{run_name(run)}/{user_name}"] = "<dir>"
            mine[f"{run_name(run)}/{user_name}/x"] = content
        before = _tree(out)
        damaged = bool(damages - USER)
        args = [*ARGS, "--runs", "2", "--jobs", "1", "--out", str(out)]
        res = CliRunner().invoke(main, args + (["--force"] if force else []))
        after = _tree(out)
        assert {k: after.get(k) for k in mine} == mine  # the user's entries, byte for byte
        if mine and damaged:
            assert res.exit_code == 2, res.output
            assert res.stderr.count("\n") == 1 and str(folder) in res.stderr
            assert after == before
        else:
            assert res.exit_code == 0, res.output
            got = _digests(out)
            for k in mine:
                got.pop(k, None)
            assert got == _digests(reference)


# --------------------------------------------------------------------------------------------
# One batch at a time in a folder

_CONTENDER = """
import os, sys
import imusim.batch_folder as bf
from imusim.cli import main

real = bf.claim

def held(folder, name):
    fd = real(folder, name)
    print("claimed", flush=True)
    sys.stdin.readline()  # the claim is held until the test lets go
    return fd

bf.claim = held
os.read(int(os.environ["BARRIER_FD"]), 1)  # both start together
main(sys.argv[1:])
"""


@pytest.mark.parametrize("exists", [True, False], ids=["empty folder", "no folder"])
def test_two_batches_into_one_empty_folder(reference, tmp_path, exists):
    """Both start at once; the one that claims the folder holds it until told to go on, the
    other is refused in one paragraph with the first one's pid, and the first one's batch is
    the fresh batch, byte for byte."""
    out = tmp_path / "b"
    if exists:
        out.mkdir()
    r, w = os.pipe()
    env = {**os.environ, "BARRIER_FD": str(r)}
    cmd = [sys.executable, "-c", _CONTENDER, *ARGS, "--runs", "2", "--jobs", "1", "--out",
           str(out)]  # fmt: skip
    procs = [
        subprocess.Popen(
            cmd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            pass_fds=(r,),
            env=env,
        )  # fmt: skip
        for _ in range(2)
    ]
    os.close(r)
    try:
        os.write(w, b"go")
        os.close(w)
        # Whichever claims first says so; the other ends (its stdout reaches end of file).
        lines = {}
        while len(lines) < 2:
            ready, _, _ = select.select([p.stdout for p in procs if p not in lines], [], [], 120)
            assert ready, "neither contender got anywhere"
            for p in procs:
                if p.stdout in ready:
                    lines[p] = p.stdout.readline()
        winner = next(p for p in procs if lines[p] == b"claimed\n")
        loser = next(p for p in procs if p is not winner)
        _, err = loser.communicate(timeout=120)
        err = err.decode()
        assert loser.returncode == 2, err
        assert err.count("\n") == 1 and "Traceback" not in err
        assert f"another imusim batch (process {winner.pid}) is writing to {out}" in err
        assert "--force" not in err
        winner.stdin.write(b"\n")
        winner.stdin.flush()
        _, err = winner.communicate(timeout=120)
        assert winner.returncode == 0, err
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    assert _digests(out) == _digests(reference)
    assert sorted(os.listdir(out)) == sorted(os.listdir(reference))  # the claim is gone


def test_a_live_claim_refuses_and_a_stale_one_is_taken_over(reference, tmp_path):
    out = tmp_path / "b"
    out.mkdir()
    fd = claim(out, CLAIM_FILE)
    try:
        with pytest.raises(BatchError, match=f"process {os.getpid()}"):
            generate_batch("car", out, 2, seed=7, jobs=1, **RUN)
        assert os.listdir(out) == [CLAIM_FILE]
    finally:
        release(out, CLAIM_FILE, fd)
    assert os.listdir(out) == []
    # A claim left by a process that ended (SIGKILL leaves the file; its lock went with it).
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    (out / CLAIM_FILE).write_text(dead.stdout)
    generate_batch("car", out, 2, seed=7, jobs=1, **RUN)
    assert _digests(out) == _digests(reference)
    assert not (out / CLAIM_FILE).exists()


# --------------------------------------------------------------------------------------------
# Nesting, and folders that are not a batch's


def test_no_batch_inside_a_dataset_or_a_batch(reference, tmp_path):
    from imusim.pipeline import generate

    ds = generate("car", tmp_path / "ds", duration_s=2.0, workers=1)
    for inner in (ds / "inner", ds / "a" / "b", reference / "more", reference / run_name(0) / "x"):
        res = CliRunner().invoke(main, [*ARGS, "--runs", "2", "--out", str(inner)])
        assert res.exit_code == 2 and res.stderr.count("\n") == 1, res.output
        assert "is inside" in res.stderr and "imusim" in res.stderr
        assert not inner.exists()
    # Through a link: the resolved parents count.
    os.symlink(ds, tmp_path / "link")
    res = CliRunner().invoke(main, [*ARGS, "--runs", "2", "--out", str(tmp_path / "link" / "x")])
    assert res.exit_code == 2 and str(ds) in res.stderr
    assert not (ds / "x").exists()


def test_a_batch_json_that_is_not_imusims_is_left_alone(tmp_path):
    out = tmp_path / "b"
    out.mkdir()
    (out / BATCH_FILE).write_text('{"mine": true}')
    before = _tree(out)
    res = CliRunner().invoke(main, [*ARGS, "--runs", "2", "--out", str(out), "--force"])
    assert res.exit_code == 2 and "not a batch manifest imusim wrote" in res.stderr
    assert _tree(out) == before
