"""The command line: datasets as the contract (docs/dataset.md) fixes them, reproducibility, and
bad input.

Bad input must give one paragraph naming the file and the key path, exit status 2, no traceback,
and no output folder created or touched.
"""

from __future__ import annotations

import hashlib
import json
import textwrap
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from strategies import BASE_PROFILE

import imusim
from imusim.cli import main
from imusim.dataset.read import IMU_COLUMNS, TRUTH_COLUMNS
from imusim.sensors.gnss import GNSS_COLUMNS

ROOT = Path(__file__).resolve().parents[1]
CAR = ROOT / "trajectories" / "car.yaml"


def run(*args):
    result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    return result


def sha(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def test_generate_writes_the_dataset_contract(tmp_path):
    out = tmp_path / "car"
    r = run("generate", "--profile", CAR, "--out", out, "--rate", 10, "--imu", "ideal")
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == [
        "baro.parquet",  # car.yaml has aiding sensors (docs/aiding.md)
        "gnss.parquet",
        "imu.parquet",
        "manifest.json",
        "odometer.parquet",
        "truth.parquet",
    ]
    assert pq.read_table(out / "gnss.parquet").column_names[:8] == GNSS_COLUMNS
    truth = pq.read_table(out / "truth.parquet")
    imu = pq.read_table(out / "imu.parquet")
    assert truth.column_names == TRUTH_COLUMNS
    assert imu.column_names == IMU_COLUMNS
    # Units travel with the file.
    assert truth.schema.field("lat").metadata[b"unit"] == b"rad"
    assert imu.schema.field("dtheta_x").metadata[b"unit"] == b"rad"
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["seed"] == 0
    assert manifest["imu_rate_hz"] == 10.0
    assert manifest["files"]["truth.parquet"]["rows"] == truth.num_rows
    assert manifest["files"]["imu.parquet"]["sha256"] == sha(out / "imu.parquet")
    assert manifest["profile"]["segments"], "resolved profile recorded"
    ds = imusim.load(out)
    assert len(ds.truth) == len(ds.imu) == truth.num_rows
    t = ds.truth["t"].to_numpy()
    assert t[0] == 0.0 and np.allclose(np.diff(t), 0.1)
    # Row 0's increments are zero; the ideal IMU equals the truth's ideal columns.
    assert (ds.imu.iloc[0][["dv_x", "dtheta_z"]] == 0).all()
    for c in IMU_COLUMNS:
        assert np.array_equal(ds.imu[c].to_numpy(), ds.truth[c].to_numpy())
    # Yaw is wrapped to (-pi, pi]; the quaternion is a unit quaternion.
    assert ds.truth["yaw"].between(-np.pi, np.pi, inclusive="right").all()
    qn = np.linalg.norm(ds.truth[["q_w", "q_x", "q_y", "q_z"]].to_numpy(), axis=1)
    assert np.max(np.abs(qn - 1)) < 1e-15


def test_same_profile_and_seed_give_identical_bytes(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert run("generate", "--profile", CAR, "--out", a, "--rate", 20, "--seed", 5).exit_code == 0
    assert run("generate", "--profile", CAR, "--out", b, "--rate", 20, "--seed", 5).exit_code == 0
    for name in ("truth.parquet", "imu.parquet"):
        assert sha(a / name) == sha(b / name)


def test_streaming_window_does_not_change_the_data(tmp_path):
    from imusim.pipeline import generate

    a = generate(CAR, tmp_path / "a", rate_hz=20, chunk_epochs=40_000)
    b = generate(CAR, tmp_path / "b", rate_hz=20, chunk_epochs=777)
    ta = pq.read_table(a / "truth.parquet")
    tb = pq.read_table(b / "truth.parquet")
    assert ta.equals(tb)


def test_existing_output_needs_force(tmp_path):
    out = tmp_path / "car"
    assert run("generate", "--profile", CAR, "--out", out, "--rate", 5).exit_code == 0
    before = sha(out / "truth.parquet")
    r = run("generate", "--profile", CAR, "--out", out, "--rate", 10, "--imu", "ideal")
    assert r.exit_code == 2
    assert "--force" in r.output and "Traceback" not in r.output
    assert sha(out / "truth.parquet") == before
    r = run("generate", "--profile", CAR, "--out", out, "--rate", 10, "--force")
    assert r.exit_code == 0
    assert sha(out / "truth.parquet") != before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_verify_reports_json(tmp_path):
    out = tmp_path / "car"
    assert run("generate", "--profile", CAR, "--out", out, "--rate", 50).exit_code == 0
    r = run("verify", out, "--json")
    assert r.exit_code == 0, r.output
    rep = json.loads(r.output)
    for k in ("horizontal_m", "vertical_m", "velocity_mps", "attitude_rad", "duration_s"):
        assert k in rep
    assert rep["horizontal_m"] < 1e-5 and rep["attitude_rad"] < 1e-11
    assert (
        abs(rep["duration_s"] - json.loads((out / "manifest.json").read_text())["duration_s"])
        < 1e-9
    )
    r = run("verify", out)
    assert "worst horizontal" in r.output


def test_verify_not_a_dataset(tmp_path):
    r = run("verify", tmp_path)
    assert r.exit_code == 2 and "manifest.json" in r.output


BASE = BASE_PROFILE

BAD = {
    "malformed yaml": ("vehicle: car\nsegments: [ {hold: \n", ["line"]),
    "unknown key": (
        BASE.replace("rate_dps: 10", "rate_deg: 10"),
        ["rate_deg", "rate_dps", "segments[2].turn"],
    ),
    "missing key": (BASE.replace("lat_deg: 32.0, ", ""), ["initial.lat_deg", "missing"]),
    "zero duration": (
        BASE.replace("duration_s: 2", "duration_s: 0"),
        ["segments[0].hold.duration_s"],
    ),
    "negative duration": (
        BASE.replace("duration_s: 2", "duration_s: -3"),
        ["segments[0].hold.duration_s"],
    ),
    "zero rate": (BASE.replace("imu_rate_hz: 100", "imu_rate_hz: 0"), ["imu_rate_hz"]),
    "turn with no speed": (
        BASE.replace("  - accelerate: {to_speed_mps: 10, accel_mps2: 1}\n", ""),
        ["segments[1].turn", "speed"],
    ),
    "latitude": (BASE.replace("lat_deg: 32.0", "lat_deg: 95"), ["initial.lat_deg", "89"]),
    "segment for vehicle": (
        BASE + "  - rotate: {axis: z, angle_deg: 90, rate_dps: 10}\n",
        ["segments[3]", "rotate"],
    ),
    "unknown segment": (BASE + "  - jump: {height_m: 3}\n", ["segments[3]", "jump"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_profiles_exit_2_and_write_nothing(tmp_path, case):
    text, needles = BAD[case]
    path = tmp_path / "bad.yaml"
    path.write_text(textwrap.dedent(text))
    out = tmp_path / "out"
    r = run("generate", "--profile", path, "--out", out)
    assert r.exit_code == 2, r.output
    assert "Traceback" not in r.output
    assert "bad.yaml" in r.output
    for n in needles:
        assert n in r.output, (n, r.output)
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]
    assert r.output.count("\n") == 1, "one paragraph"


@pytest.mark.parametrize(
    "flag", [["--rate", "0"], ["--rate", "-5"], ["--rate", "nan"], ["--seed", "-1"]]
)
def test_bad_flags(tmp_path, flag):
    out = tmp_path / "out"
    r = run("generate", "--profile", CAR, "--out", out, *flag)
    assert r.exit_code == 2
    assert flag[0] in r.output and "Traceback" not in r.output
    assert not out.exists()


def test_missing_profile_file(tmp_path):
    r = run("generate", "--profile", tmp_path / "nope.yaml", "--out", tmp_path / "o")
    assert r.exit_code == 2 and "nope.yaml" in r.output
    assert not (tmp_path / "o").exists()


def test_cli_as_a_subprocess_has_no_traceback(tmp_path):
    import subprocess
    import sys

    bad = tmp_path / "bad.yaml"
    bad.write_text(BASE.replace("lat_deg: 32.0", "lat_deg: 95"))
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "imusim.cli",
            "generate",
            "--profile",
            str(bad),
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2
    assert "Traceback" not in p.stderr and "initial.lat_deg" in p.stderr


def test_verify_refuses_a_truncated_dataset(tmp_path):
    out = tmp_path / "car"
    assert run("generate", "--profile", CAR, "--out", out, "--rate", 100).exit_code == 0
    f = pq.ParquetFile(out / "imu.parquet")
    assert f.num_row_groups > 1
    pq.write_table(f.read_row_group(0), out / "imu.parquet")
    r = run("verify", out, "--json")
    assert r.exit_code == 2 and "rows" in r.output


@pytest.mark.parametrize(
    "segments, needle",
    [
        ("  - accelerate: {to_speed_mps: 100, accel_mps2: 2}\n  - straight: {duration_s: 20000}\n",
         "latitude"),
        ("  - accelerate: {to_speed_mps: 20, accel_mps2: 1}\n"
         "  - climb: {duration_s: 400, rate_mps: -3}\n", "altitude"),
        ("  - hold: {duration_s: 1e12}\n", "at most"),
    ],
)  # fmt: skip
def test_paths_that_leave_the_allowed_ranges(tmp_path, segments, needle):
    path = tmp_path / "p.yaml"
    path.write_text(
        "vehicle: aircraft\nimu_rate_hz: 10\ninitial: {lat_deg: 85, lon_deg: 0, alt_m: 0}\n"
        "segments:\n" + segments
    )
    r = run("generate", "--profile", path, "--out", tmp_path / "o")
    assert r.exit_code == 2 and needle in r.output and "segments[" in r.output
    assert not (tmp_path / "o").exists()


HOLD = "vehicle: car\nimu_rate_hz: 100\ninitial: {lat_deg: 32.0, lon_deg: 34.8, alt_m: 10}\n" \
       "segments:\n  - hold: {duration_s: 2}\n"  # fmt: skip


def test_generate_summary_on_stderr_and_json_on_stdout(tmp_path):
    """stdout stays empty; stderr tells the folder, the rows of each table (as pyarrow reads
    them), the size and what to do next; --json is the same as one object."""
    out = tmp_path / "car"
    r = CliRunner().invoke(main, ["generate", "-p", CAR, "-o", str(out), "--rate", "10"])
    assert r.exit_code == 0, r.output
    assert r.stdout == ""
    lines = r.stderr.splitlines()
    assert lines[0].startswith(f"wrote {out} in ")
    for name in ("truth", "imu", "gnss", "odometer", "baro"):
        assert f"{name} {pq.ParquetFile(out / f'{name}.parquet').metadata.num_rows:,}" in lines[1]
    assert lines[-1].startswith(f"next: imusim verify {out}")
    assert f'imusim.load("{out}")' in lines[-1]
    # --json: one object, and no summary on stderr.
    other = tmp_path / "car2"
    r = CliRunner().invoke(main, ["generate", "-p", CAR, "-o", str(other), "--rate", "10",
                                  "--json"])  # fmt: skip
    assert r.exit_code == 0 and r.stderr == "", r.output
    rep = json.loads(r.stdout)
    assert rep["kind"] == "dataset" and rep["path"] == str(other)
    for name, t in rep["tables"].items():
        assert t["rows"] == pq.ParquetFile(other / t["file"]).metadata.num_rows, name
    assert rep["size_bytes"] == sum(p.stat().st_size for p in other.iterdir())
    assert rep["epochs"] == rep["tables"]["imu"]["rows"]
    assert rep["next"]["verify"] == f"imusim verify {other}"
    # What it says to do next works.
    assert CliRunner().invoke(main, ["verify", str(other)]).exit_code == 0
    # --quiet: nothing at all.
    r = CliRunner().invoke(main, ["generate", "-p", CAR, "-o", str(tmp_path / "q"), "--rate",
                                  "10", "--quiet"])  # fmt: skip
    assert r.exit_code == 0 and r.output == ""


def test_generate_refuses_dash_as_the_output(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(main, ["generate", "-p", CAR, "-o", "-"])
    assert r.exit_code == 2 and r.stderr.count("\n") == 1
    assert "--out" in r.stderr and "standard output" in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_generate_refuses_a_dataset_inside_a_dataset_or_batch(tmp_path):
    from imusim.batch import generate_batch

    ds = tmp_path / "ds"
    assert run("generate", "--profile", CAR, "--out", ds, "--rate", 10).exit_code == 0
    before = sorted(p.name for p in ds.iterdir())
    batch = tmp_path / "batch"
    generate_batch(CAR, batch, 1, jobs=1, rate_hz=10, duration_s=2.0)
    for inner in (ds / "inner", ds / "a" / "b", batch / "x", batch / "run=00000" / "x"):
        r = CliRunner().invoke(main, ["generate", "-p", CAR, "-o", str(inner), "--rate", "10"])
        assert r.exit_code == 2 and r.stderr.count("\n") == 1, r.output
        assert "is inside" in r.stderr and str(inner) in r.stderr
        assert not inner.exists()
    assert sorted(p.name for p in ds.iterdir()) == before
    # A folder holding a manifest.json that is not imusim's is no dataset: writing below it is
    # the user's business.
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "manifest.json").write_text('{"name": "my project"}')
    r = CliRunner().invoke(main, ["generate", "-p", CAR, "-o", str(tmp_path / "mine" / "car"),
                                  "--rate", "10", "-q"])  # fmt: skip
    assert r.exit_code == 0, r.output


def test_generate_duration_may_shorten_but_not_lengthen(tmp_path):
    path = tmp_path / "hold.yaml"
    path.write_text(HOLD)  # lasts 2 s exactly
    r = CliRunner().invoke(main, ["generate", "-p", str(path), "-o", str(tmp_path / "o"),
                                  "--duration", "2.5"])  # fmt: skip
    assert r.exit_code == 2 and r.stderr.count("\n") == 1, r.output
    assert "--duration" in r.stderr and "lasts 2 s" in r.stderr and "2.5" in r.stderr
    assert not (tmp_path / "o").exists()
    for duration, rows in (("2", 201), ("1.5", 151)):
        out = tmp_path / f"o{duration}"
        r = CliRunner().invoke(main, ["generate", "-p", str(path), "-o", str(out), "--duration",
                                      duration, "-q"])  # fmt: skip
        assert r.exit_code == 0, r.output
        assert pq.ParquetFile(out / "imu.parquet").metadata.num_rows == rows
    # A batch is refused the same way, before anything is written.
    r = CliRunner().invoke(main, ["generate", "-p", str(path), "-o", str(tmp_path / "b"),
                                  "--duration", "3", "--runs", "2"])  # fmt: skip
    assert r.exit_code == 2 and "lasts 2 s" in r.stderr
    assert not (tmp_path / "b").exists()


def test_a_profile_from_stdin_is_named_by_its_name_key_or_stdin(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(main, ["generate", "-p", "-", "-q"], input=HOLD)
    assert r.exit_code == 0, r.output
    assert (tmp_path / "outputs" / "stdin" / "manifest.json").is_file()
    r = CliRunner().invoke(main, ["generate", "-p", "-", "-q"], input="name: hold2\n" + HOLD)
    assert r.exit_code == 0, r.output
    assert (tmp_path / "outputs" / "hold2" / "manifest.json").is_file()
