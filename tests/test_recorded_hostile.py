"""Hostile recorded trajectory files: each loads into a valid trajectory or is one paragraph.

``trajectory: {file: ...}`` names a file the user made: it may be empty, cut short, damaged,
hold text where numbers belong, be in other units than it seems, or not be a file at all (a
FIFO, /dev/zero).  The promise: :func:`imusim.motion.recorded.fit.load_recorded` either returns a
trajectory whose motion is finite, or raises a one-paragraph ``ProfileError`` at
``trajectory.*`` naming the file (never another exception, never a numpy warning); and
``imusim generate`` exits 2 with one ``error:`` line, no traceback, and no output folder.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imusim.cli import main
from imusim.core.messages import ProfileError
from imusim.motion.recorded.fit import Recorded, RecordedTrajectory, load_recorded

LAT_DEG, LON_DEG, ALT_M = 0.7, 7.0, 100.0
N = 30  # samples at 10 Hz
T = np.arange(N) * 0.1
# A slow drive north (1e-5 deg/s = 1.1 m/s), a gentle yaw; angles in degrees.
LAT = LAT_DEG + 1e-5 * T
YAW = 10.0 + 2.0 * T
EUROC_NS0 = 1403636579758555392
ANGLE_KEYS = ("roll", "pitch", "yaw")


def csv_text(cols: dict) -> str:
    rows = [",".join(cols)]
    rows += [",".join(repr(float(v)) for v in r) for r in zip(*cols.values(), strict=True)]
    return "\n".join(rows) + "\n"


def valid_columns():
    return {
        "t": T,
        "lat": LAT,
        "lon": np.full(N, LON_DEG),
        "alt": np.full(N, ALT_M),
        "roll": np.zeros(N),
        "pitch": np.zeros(N),
        "yaw": YAW,
    }


def valid_csv() -> bytes:
    return csv_text(valid_columns()).encode()


def valid_parquet() -> bytes:
    sink = pa.BufferOutputStream()
    pq.write_table(pa.table(valid_columns()), sink)
    return sink.getvalue().to_pybytes()


def valid_euroc() -> bytes:
    rows = ["#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_w,q_x,q_y,q_z"]
    for i in range(N):
        rows.append(f"{EUROC_NS0 + i * 100_000_000},{0.1 * i},0,0,1,0,0,0")
    return ("\n".join(rows) + "\n").encode()


def kitti_files() -> dict[str, bytes]:
    stamps = [f"2011-09-26 13:02:{25 + 0.1 * i:012.9f}" for i in range(N)]
    files = {"oxts/timestamps.txt": ("\n".join(stamps) + "\n").encode()}
    for i in range(N):
        vals = [LAT[i], LON_DEG, ALT_M, 0.0, 0.0, 0.0] + [0.0] * 24
        files[f"oxts/data/{i:010d}.txt"] = " ".join(f"{v:.12g}" for v in vals).encode()
    return files


def write_case(folder: Path, kind: str, content) -> Recorded:
    """The file(s) of one case in ``folder`` and the ``trajectory:`` block naming them."""
    if kind == "kitti":
        for name, raw in content.items():
            (folder / "drive" / name).parent.mkdir(parents=True, exist_ok=True)
            (folder / "drive" / name).write_bytes(raw)
        return Recorded(file=str(folder / "drive"), format="kitti")
    name = {"csv": "track.csv", "parquet": "track.parquet", "euroc": "data.csv"}[kind]
    (folder / name).write_bytes(content)
    if kind == "euroc":
        return Recorded(
            file=str(folder / name), format="euroc", origin={"lat_deg": 47.0, "lon_deg": 8.5}
        )
    return Recorded(file=str(folder / name))


def check_loads_or_refuses(spec: Recorded):
    """The property: a trajectory with finite motion, or the one-paragraph ProfileError."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy warning is a leak too
        try:
            rt = load_recorded(spec, "car", source="p.yaml")
        except ProfileError as exc:
            text = str(exc)
            assert "\n" not in text, text
            assert text.startswith("p.yaml: trajectory."), text
            assert Path(spec.file).name in text, text
            return text
    assert isinstance(rt, RecordedTrajectory) and rt.duration > 0
    m = rt.motion(np.linspace(0.0, rt.duration, 7))
    for x in (m.v_ned, m.a_ned, m.q, m.w_nb_b):
        assert np.all(np.isfinite(x))
    return None


VALID = {
    "csv": valid_csv,
    "parquet": valid_parquet,
    "euroc": valid_euroc,
    "kitti": kitti_files,
}


def test_the_valid_files_load():
    """The starting points of the fuzzing are valid (each mutation starts from a loadable file),
    and read the way the format says: lat 0.7 deg stays 0.7 deg."""
    for kind, make in VALID.items():
        with tempfile.TemporaryDirectory() as tmp:
            spec = write_case(Path(tmp), kind, make())
            assert check_loads_or_refuses(spec) is None, kind
            rt = load_recorded(spec, "car")
            if kind != "euroc":
                assert math.degrees(rt.position(np.array([0.0]))[0][0]) == pytest.approx(LAT_DEG)


CELLS = st.sampled_from(
    ["", "x", "nan", "NaN", "inf", "-inf", "1e999", "1e308", "-1e308", "1e30", "0x1p3", "1,2"]
)
#: Examples per property test; IMUSIM_FUZZ_EXAMPLES=2000 for a longer hunt.
EXAMPLES = int(os.environ.get("IMUSIM_FUZZ_EXAMPLES", "60"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _mutate_kitti(files, data, how):
    names = sorted(files)
    name = data.draw(st.sampled_from(names))
    raw = files[name]
    if how == "bytes":
        files[name] = data.draw(st.binary(max_size=200))
    elif how == "truncate":
        files[name] = raw[: data.draw(st.integers(0, len(raw)))]
    else:
        tokens = raw.decode().split("\n" if name.endswith("timestamps.txt") else " ")
        tokens[data.draw(st.integers(0, len(tokens) - 1))] = data.draw(CELLS)
        files[name] = ("\n" if name.endswith("timestamps.txt") else " ").join(tokens).encode()
    return files


def _mutate_bytes(raw: bytes, data, how):
    if how == "bytes":
        return data.draw(st.binary(max_size=400))
    if how == "truncate":
        return raw[: data.draw(st.integers(0, len(raw)))]
    if how == "flip":
        i = data.draw(st.integers(0, len(raw) - 1))
        return raw[:i] + bytes([raw[i] ^ data.draw(st.integers(1, 255))]) + raw[i + 1 :]
    lines = raw.decode().split("\n")
    i = data.draw(st.integers(0, len(lines) - 2))
    cells = lines[i].split(",")
    cells[data.draw(st.integers(0, len(cells) - 1))] = data.draw(CELLS)
    lines[i] = ",".join(cells)
    return "\n".join(lines).encode()


def _mutate_parquet_cell(data):
    cols = valid_columns()
    name = data.draw(st.sampled_from(list(cols)))
    i = data.draw(st.integers(0, N - 1))
    value = data.draw(st.sampled_from(["text", math.nan, math.inf, -math.inf, 1e308, 1e30]))
    if isinstance(value, str):
        cols[name] = pa.array([str(v) for v in cols[name]][:i] + [value] + [""] * (N - i - 1))
    else:
        cols[name] = cols[name].copy()
        cols[name][i] = value
    sink = pa.BufferOutputStream()
    pq.write_table(pa.table(cols), sink)
    return sink.getvalue().to_pybytes()


@FUZZ
@given(
    kind=st.sampled_from(sorted(VALID)),
    how=st.sampled_from(["bytes", "truncate", "flip", "cell"]),
    data=st.data(),
)
def test_a_mutated_file_loads_or_is_one_paragraph(kind, how, data):
    if kind == "kitti":
        content = _mutate_kitti(kitti_files(), data, "cell" if how == "flip" else how)
    elif kind == "parquet" and how == "cell":
        content = _mutate_parquet_cell(data)
    else:
        content = _mutate_bytes(VALID[kind](), data, how)
    with tempfile.TemporaryDirectory() as tmp:
        check_loads_or_refuses(write_case(Path(tmp), kind, content))


# --- through the command line ----------------------------------------------------------------

PROFILE = "vehicle: car\nimu_rate_hz: 100\ntrajectory: {}\n"


def generate(folder: Path, trajectory: str):
    """``imusim generate`` on a profile in ``folder`` with this ``trajectory:`` block."""
    (folder / "p.yaml").write_text(PROFILE.format(trajectory))
    out = folder / "out"
    r = CliRunner().invoke(
        main, ["generate", "-q", "--imu", "ideal", "-p", str(folder / "p.yaml"), "-o", str(out)]
    )
    return r, out


def assert_refused(r, out, *needles):
    assert r.exit_code == 2, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    err = r.stderr
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert "Traceback" not in r.output and "Warning" not in r.output, r.output
    assert "trajectory." in err
    for needle in needles:
        assert needle in err, (needle, err)
    assert not out.exists()
    return err


@settings(
    max_examples=max(EXAMPLES // 3, 10), deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
@given(
    kind=st.sampled_from(["csv", "parquet", "euroc"]),
    how=st.sampled_from(["bytes", "truncate", "cell"]),
    data=st.data(),
)
def test_a_refused_file_is_exit_2_through_the_cli(kind, how, data):
    content = (
        _mutate_parquet_cell(data)
        if kind == "parquet" and how == "cell"
        else _mutate_bytes(VALID[kind](), data, how)
    )
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        spec = write_case(folder, kind, content)
        if check_loads_or_refuses(spec) is None:
            return  # a mutation that is still a trajectory (a cell changed within its range)
        block = "{" + f"file: {Path(spec.file).name}, format: {spec.format}"
        if kind == "euroc":
            block += ", origin: {lat_deg: 47, lon_deg: 8.5}"
        r, out = generate(folder, block + "}")
        assert_refused(r, out, Path(spec.file).name)


# --- the cases that once failed ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "content", "needle"),
    [
        ("empty.csv", b"", "empty.csv: is empty"),
        ("header.csv", b"t,lat,lon,alt\n", "has no data lines"),
        ("damaged.parquet", valid_parquet()[:300], "not a readable Parquet file"),
        ("ragged.csv", valid_csv().replace(b"\n0.5,", b"\n0.5,1,", 1), "line 7: 8 fields"),
        ("text.csv", valid_csv().replace(b"\n0.5,", b"\nnoon,", 1), "line 7: t is 'noon'"),
        ("random.csv", bytes(range(256)), "not UTF-8 text"),
    ],
)
def test_a_bad_table_is_one_paragraph(tmp_path, name, content, needle):
    (tmp_path / name).write_bytes(content)
    assert_refused(
        *generate(tmp_path, f"{{file: {name}}}"), f"trajectory.file: {tmp_path / name}", needle
    )


def test_a_text_column_is_refused_where_used_and_ignored_elsewhere(tmp_path):
    cols = valid_columns()
    cols["note"] = pa.array(["ok"] * N)
    pq.write_table(pa.table(cols), tmp_path / "extra.parquet")
    rt = load_recorded(Recorded(file=str(tmp_path / "extra.parquet")), "car")
    assert rt.duration == pytest.approx(T[-1])
    cols = valid_columns()
    cols["alt"] = pa.array(["high"] * N)
    pq.write_table(pa.table(cols), tmp_path / "text.parquet")
    assert_refused(
        *generate(tmp_path, "{file: text.parquet}"), "the column 'alt' holds string, not numbers"
    )


def test_kitti_folders(tmp_path):
    for sub in "abcd":
        (tmp_path / sub).mkdir()
    files = kitti_files()
    files["oxts/timestamps.txt"] = b""
    spec = write_case(tmp_path / "a", "kitti", files)
    assert_refused(
        *generate(tmp_path / "a", f"{{file: {spec.file}, format: kitti}}"),
        "timestamps.txt: is empty",
    )
    files = kitti_files()
    files["oxts/data/0000000004.txt"] = b"lat lon alt roll pitch yaw"
    spec = write_case(tmp_path / "b", "kitti", files)
    assert_refused(
        *generate(tmp_path / "b", f"{{file: {spec.file}, format: kitti}}"),
        "data/0000000004.txt: line 1: a value is 'lat', not a number",
    )
    files = kitti_files()
    files["oxts/timestamps.txt"] = files["oxts/timestamps.txt"].replace(
        b"13:02:25.5", b"13:02:2x.5"
    )
    spec = write_case(tmp_path / "c", "kitti", files)
    assert_refused(
        *generate(tmp_path / "c", f"{{file: {spec.file}, format: kitti}}"),
        "timestamps.txt: line 6 (data/0000000005.txt): '2011-09-26 13:02:2x.5",
    )
    # a folder that is no KITTI drive: a reading error, not a writing one
    (tmp_path / "d" / "photos").mkdir()
    err = assert_refused(
        *generate(tmp_path / "d", "{file: photos}"),
        "is a folder that holds no trajectory imusim recognises",
    )
    assert "writ" not in err
    assert_refused(
        *generate(tmp_path / "d", "{file: photos, format: kitti}"), "not a KITTI raw OxTS folder"
    )


def test_euroc_with_three_columns(tmp_path):
    rows = ["#timestamp,p_x,p_y"] + [f"{EUROC_NS0 + i * 5_000_000},{0.01 * i},0" for i in range(12)]
    (tmp_path / "gt.csv").write_text("\n".join(rows) + "\n")
    assert_refused(
        *generate(tmp_path, "{file: gt.csv, format: euroc, origin: {lat_deg: 47, lon_deg: 8.5}}"),
        "gt.csv: line 2: 3 fields; a EuRoC ground truth line has at least 8",
    )


def test_an_all_zero_quaternion_names_its_line_without_warnings(tmp_path):
    cols = {"t": T, "lat": LAT, "lon": np.full(N, LON_DEG), "alt": np.full(N, ALT_M)}
    cols.update(q_w=np.ones(N), q_x=np.zeros(N), q_y=np.zeros(N), q_z=np.zeros(N))
    cols["q_w"][5] = 0.0
    (tmp_path / "q.csv").write_text(csv_text(cols))
    assert_refused(*generate(tmp_path, "{file: q.csv}"), "q.csv: line 7: the quaternion", "norm 0")
    cols["q_w"][5] = 2.0
    (tmp_path / "q.csv").write_text(csv_text(cols))
    assert_refused(*generate(tmp_path, "{file: q.csv}"), "line 7", "norm 2")


def _quat_csv(tmp_path, header_units=False):
    cols = {"t": T, "lat": LAT, "lon": np.full(N, LON_DEG), "alt": np.full(N, ALT_M)}
    cols.update(q_w=np.ones(N), q_x=np.zeros(N), q_y=np.zeros(N), q_z=np.zeros(N))
    if header_units:
        rest = {k: v for k, v in cols.items() if k not in ("t", "lat", "lon")}
        lon = np.full(N, math.radians(LON_DEG))
        cols = {"t [s]": T, "lat [rad]": np.radians(LAT), "lon [rad]": lon, **rest}
    (tmp_path / "q.csv").write_text(csv_text(cols))


@pytest.mark.parametrize("unit", ["", ", angle_unit: deg"])
def test_degrees_with_quaternions_stay_degrees(tmp_path, unit):
    """A recorded CSV with quaternion columns is no imusim truth: lat 0.7 deg stays 0.7 deg
    (it once became 0.7 rad = 40.1 deg, exit 0).  Checked with the other side's reader."""
    _quat_csv(tmp_path)
    r, out = generate(tmp_path, "{file: q.csv" + unit + "}")
    assert r.exit_code == 0, r.output
    lat = pq.read_table(out / "truth.parquet", columns=["lat"])["lat"].to_numpy()
    assert math.degrees(lat[0]) == pytest.approx(LAT_DEG, abs=1e-9)


def test_the_unit_a_file_states_is_used_and_a_contradiction_refused(tmp_path):
    _quat_csv(tmp_path, header_units=True)  # 'lat [rad]': as imusim export csv writes
    r, out = generate(tmp_path, "{file: q.csv}")
    assert r.exit_code == 0, r.output
    lat = pq.read_table(out / "truth.parquet", columns=["lat"])["lat"].to_numpy()
    assert math.degrees(lat[0]) == pytest.approx(LAT_DEG, abs=1e-9)
    (tmp_path / "x").mkdir()
    _quat_csv(tmp_path / "x", header_units=True)
    assert_refused(
        *generate(tmp_path / "x", "{file: q.csv, angle_unit: deg}"),
        "trajectory.angle_unit:",
        "states the column 'lat' in rad, but the profile says angle_unit: deg",
    )


def test_an_imusim_truth_parquet_is_read_in_radians_by_its_metadata(tmp_path):
    _quat_csv(tmp_path)
    r, src = generate(tmp_path, "{file: q.csv}")
    assert r.exit_code == 0, r.output
    (tmp_path / "b").mkdir()
    r, out = generate(tmp_path / "b", f"{{file: {src / 'truth.parquet'}}}")
    assert r.exit_code == 0, r.output
    a = pq.read_table(src / "truth.parquet", columns=["lat", "lon"])
    b = pq.read_table(out / "truth.parquet", columns=["lat", "lon"])
    assert np.max(np.abs(a["lat"].to_numpy() - b["lat"].to_numpy())) < 1e-12
    (tmp_path / "c").mkdir()
    assert_refused(
        *generate(tmp_path / "c", f"{{file: {src / 'truth.parquet'}, angle_unit: deg}}"),
        "in rad, but the profile says angle_unit: deg",
    )


@pytest.mark.parametrize(
    ("column", "value", "needle"),
    [
        ("lat", 40.0, "latitude 2291.83 deg is no latitude"),  # 40 rad: degrees read as radians
        ("lon", 7.0, "longitude 401.07 deg is outside [-180, 360] deg"),
        ("alt", 1e7, "altitude 1e+07 m is outside [-1000, 100000] m"),
        ("t", 0.0, "time goes backwards or repeats"),
        ("t", math.inf, "t is not a finite number"),
    ],
)
def test_values_outside_their_range_are_refused(tmp_path, column, value, needle):
    cols = valid_columns()
    cols["lat"], cols["lon"] = np.radians(cols["lat"]), np.radians(cols["lon"])
    cols["roll"], cols["pitch"], cols["yaw"] = (np.radians(cols[k]) for k in ANGLE_KEYS)
    cols[column] = cols[column].copy()
    cols[column][9] = value
    (tmp_path / "r.csv").write_text(csv_text(cols))
    assert_refused(
        *generate(tmp_path, "{file: r.csv, angle_unit: rad}"), "r.csv: line 11: ", needle
    )


def _cli_subprocess(folder: Path, trajectory: str):
    """``imusim generate`` in its own process, killed if it does not end in 120 s."""
    (folder / "p.yaml").write_text(PROFILE.format(trajectory))
    cmd = [sys.executable, "-m", "imusim", "generate", "-q", "-p", str(folder / "p.yaml")]
    cmd += ["-o", str(folder / "out")]
    # The guard: a reader that blocks on the FIFO or reads /dev/zero forever fails the test
    # at the timeout instead of hanging the suite; a correct one returns at once.
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=os.environ.copy())


@pytest.mark.parametrize("kind", ["fifo", "dev-zero"])
def test_a_fifo_or_dev_zero_is_refused_at_once(tmp_path, kind):
    target = tmp_path / "track.csv"
    if kind == "fifo":
        os.mkfifo(target)
        needle = "is a FIFO (named pipe); only a regular file is read"
    else:
        os.symlink("/dev/zero", target)
        needle = "is a character device; only a regular file is read"
    r = _cli_subprocess(tmp_path, "{file: track.csv}")
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stderr.startswith("error: ") and r.stderr.count("\n") == 1, r.stderr
    assert f"trajectory.file: {target}: {needle}" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "out").exists()
