"""Every export that carries a trajectory imports back to the truth.

A 120 s car is generated, exported (EuRoC, KITTI, CSV, rosbag2), read back through a profile's
``trajectory:`` block, generated again, and the new truth is compared with the original at the
same epochs: position through ECEF within 1 mm, attitude within 1e-4 rad, the epoch times
equal, and no epoch's body rate above 1 rad/s (a car turns at a fraction of that; a body read
upside down, or an Euler angle wrapping at +-pi, shows as hundreds of rad/s).  EuRoC's
ground truth is also read with evo's reader when evo is installed, and the bag's ground truth
with rosbags' reader, and checked against the truth with frame facts of their own (the forward
axis along the velocity, the up axis up).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest

import imusim
from imusim.core.messages import ProfileError
from imusim.formats import export
from imusim.motion.recorded.fit import Recorded, read_samples
from imusim.nav import earth
from imusim.nav import quaternion as quat
from imusim.profile import profile_from_dict

DURATION_S = 120.0
START = "2025-06-01T00:00:00Z"


@pytest.fixture(scope="module")
def car(tmp_path_factory):
    root = tmp_path_factory.mktemp("roundtrip")
    return imusim.generate("car", root / "car", duration_s=DURATION_S), root


def _truth(folder):
    table = pq.read_table(folder / "truth.parquet")
    return {c: table.column(c).to_numpy() for c in table.column_names}


def _replay(root, name, trajectory):
    """Generate the profile that replays ``trajectory``; its truth."""
    profile = {
        "name": name,
        "vehicle": "car",
        "imu_rate_hz": 100,
        "start_time": START,
        "trajectory": trajectory,
        "imu": {"grade": "ideal"},
    }
    return _truth(imusim.generate(profile, root / f"replay_{name}"))


def _assert_same_truth(a, b):
    assert np.array_equal(a["t"], b["t"])  # the same epochs, bit for bit
    ra = earth.geodetic_to_ecef(a["lat"], a["lon"], a["alt"])
    rb = earth.geodetic_to_ecef(b["lat"], b["lon"], b["alt"])
    assert np.max(np.linalg.norm(ra - rb, axis=-1)) < 1e-3
    qa = np.stack([a[k] for k in ("q_w", "q_x", "q_y", "q_z")], -1)
    qb = np.stack([b[k] for k in ("q_w", "q_x", "q_y", "q_z")], -1)
    assert np.max(quat.angle_between(qa, qb)) < 1e-4
    w = np.stack([b[k] for k in ("w_x", "w_y", "w_z")], -1)
    assert np.max(np.linalg.norm(w, axis=-1)) < 1.0


def test_euroc_imports_back_to_the_truth(car):
    ds, root = car
    out = export(ds, "euroc", root / "euroc", quiet=True)
    m = json.loads((ds / "manifest.json").read_text())["profile"]["initial"]
    origin = {"lat_deg": m["lat_deg"], "lon_deg": m["lon_deg"], "alt_m": m["alt_m"]}
    truth = _truth(ds)
    # As the user wrote it: format and origin given.
    _assert_same_truth(
        truth, _replay(root, "euroc", {"file": str(out), "format": "euroc", "origin": origin})
    )
    # The folder alone: recognised as EuRoC, the origin read from the export's sensor.yaml.
    samples = read_samples(Recorded(file=str(out)))
    assert np.array_equal(samples["t"], truth["t"])
    got = earth.geodetic_to_ecef(samples["lat"], samples["lon"], samples["alt"])
    want = earth.geodetic_to_ecef(truth["lat"], truth["lon"], truth["alt"])
    assert np.max(np.linalg.norm(got - want, axis=-1)) < 1e-6


def test_euroc_ground_truth_reads_right_in_evo(car):
    """evo reads p_RS_R and q_RS (w, x, y, z) as EuRoC defines them: the body's forward axis
    turned by q_RS lies along the velocity in R and its up axis points up (z of R)."""
    fi = pytest.importorskip("evo.tools.file_interface")
    ds, root = car
    out = root / "euroc"
    if not out.exists():
        export(ds, "euroc", out, quiet=True)
    traj = fi.read_euroc_csv_trajectory(str(out / "mav0/state_groundtruth_estimate0/data.csv"))
    truth = _truth(ds)
    ns = np.int64(1748736000) * 1_000_000_000 + np.round(truth["t"] * 1e9).astype(np.int64)
    assert np.allclose(traj.timestamps, ns / 1e9, rtol=0, atol=1e-6)
    p = traj.positions_xyz
    # The start point is the origin of R; the run ends where the truth does, through ECEF.
    assert np.all(p[0] == 0.0)
    r = earth.geodetic_to_ecef(truth["lat"], truth["lon"], truth["alt"])
    assert abs(np.linalg.norm(p[-1]) - np.linalg.norm(r[-1] - r[0])) < 1e-6
    q = traj.orientations_quat_wxyz
    forward = quat.rotate(q, np.array([1.0, 0.0, 0.0]))
    up = quat.rotate(q, np.array([0.0, 0.0, 1.0]))
    v = np.gradient(p, traj.timestamps - traj.timestamps[0], axis=0)
    moving = np.linalg.norm(v[:, :2], axis=-1) > 2.0
    heading = v[moving] / np.linalg.norm(v[moving], axis=-1, keepdims=True)
    assert np.min(np.sum(forward[moving] * heading, axis=-1)) > 0.99
    assert np.min(up[:, 2]) > 0.99


def test_kitti_imports_back_to_the_truth(car):
    ds, root = car
    out = export(ds, "kitti", root / "kitti", quiet=True)  # 10 Hz, KITTI's rate
    _assert_same_truth(_truth(ds), _replay(root, "kitti", {"file": str(out)}))


def test_csv_imports_back_to_the_truth(car):
    ds, root = car
    out = export(ds, "csv", root / "csv", quiet=True)
    truth = _truth(ds)
    # The header's units (lat [rad]) say it is imusim's truth, radians and seconds.
    _assert_same_truth(truth, _replay(root, "csv", {"file": str(out / "truth.csv")}))
    samples = read_samples(Recorded(file=str(out / "truth.csv"), format="csv"))
    for key in ("t", "lat", "lon", "alt", "q_w", "q_x", "q_y", "q_z"):
        assert np.array_equal(samples[key], truth[key]), key  # the text is exact


def test_rosbag2_ground_truth_imports_back_to_the_truth(car):
    pytest.importorskip("rosbags")
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ds, root = car
    out = export(ds, "rosbag2", root / "bag", quiet=True)
    truth = _truth(ds)
    _assert_same_truth(truth, _replay(root, "bag", {"file": str(out)}))

    # The bag itself, read with rosbags: the pose of base_link (FLU) in map (ENU).
    store = get_typestore(Stores.ROS2_JAZZY)
    pos, quats = [], []
    with Reader(out) as reader:
        conns = [c for c in reader.connections if c.topic == "/ground_truth/odom"]
        for conn, _, raw in reader.messages(connections=conns):
            msg = store.deserialize_cdr(raw, conn.msgtype)
            p, o = msg.pose.pose.position, msg.pose.pose.orientation
            pos.append((p.x, p.y, p.z))
            quats.append((o.w, o.x, o.y, o.z))
    pos, quats = np.array(pos), np.array(quats)
    assert len(pos) == len(truth["t"])
    r = earth.geodetic_to_ecef(truth["lat"], truth["lon"], truth["alt"])
    assert np.max(np.abs(np.linalg.norm(pos, axis=-1) - np.linalg.norm(r - r[0], axis=-1))) < 1e-6
    v = np.gradient(pos, truth["t"], axis=0)
    moving = np.linalg.norm(v[:, :2], axis=-1) > 2.0
    forward = quat.rotate(quats, np.array([1.0, 0.0, 0.0]))[moving]
    heading = v[moving] / np.linalg.norm(v[moving], axis=-1, keepdims=True)
    assert np.min(np.sum(forward * heading, axis=-1)) > 0.99
    assert np.min(quat.rotate(quats, np.array([0.0, 0.0, 1.0]))[:, 2]) > 0.99


def test_a_folder_without_format_is_recognised_or_refused(car, tmp_path):
    ds, root = car
    out = root / "euroc"
    if not out.exists():
        export(ds, "euroc", out, quiet=True)
    for folder in (out, out / "mav0", out / "mav0" / "state_groundtruth_estimate0"):
        assert len(read_samples(Recorded(file=str(folder)))["t"]) == len(_truth(ds)["t"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ProfileError) as exc:
        read_samples(Recorded(file=str(tmp_path / "empty")), source="p.yaml")
    text = str(exc.value)
    assert text.startswith("p.yaml: trajectory.file: ") and "is a folder" in text
    assert "EuRoC" in text and "Errno" not in text and "\n" not in text
    with pytest.raises(ProfileError, match="is a folder"):
        read_samples(Recorded(file=str(tmp_path / "empty"), format="csv"), source="p.yaml")


def test_initial_is_refused_alongside_a_trajectory():
    base = {"vehicle": "car", "imu_rate_hz": 100, "trajectory": {"file": "x.csv"}}
    assert profile_from_dict(base).initial is None  # the trajectory gives the start
    with pytest.raises(ProfileError, match="initial: a recorded trajectory starts where"):
        profile_from_dict({**base, "initial": {"lat_deg": 45.0, "lon_deg": 7.0}})
    segments = {"vehicle": "car", "imu_rate_hz": 100, "segments": [{"hold": {"duration_s": 1}}]}
    with pytest.raises(ProfileError, match="initial: required key is missing"):
        profile_from_dict(segments)
    assert math.isfinite(
        profile_from_dict({**segments, "initial": {"lat_deg": 1.0, "lon_deg": 2.0}}).initial.lat_deg
    )
