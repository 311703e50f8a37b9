"""The rosbag2 export, read back with rosbags' own reader and deserializer.

Every message is converted back to imusim's frames here, independently of the exporter's code
(explicit matrices and scipy's rotations), and compared with the Parquet files: the sign flips
of FRD -> FLU are exact, the rotations agree to rounding.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rosbags")

from rosbags.rosbag2 import Reader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from imusim.dataset.read import load  # noqa: E402
from imusim.formats import export  # noqa: E402
from imusim.nav import earth  # noqa: E402
from imusim.pipeline import generate  # noqa: E402
from imusim.sensors.noise import noise_model  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STORE = get_typestore(Stores.ROS2_JAZZY)
# FLU <-> FRD and ENU <-> NED: the same matrices both ways.
D = np.diag([1.0, -1.0, -1.0])
M = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def car_profile(rate_hz=20):
    """car.yaml at a low rate with a magnetometer: GNSS with its outage at 300-320 s, odometer,
    baro, a right turn, a stop."""
    p = yaml.safe_load((ROOT / "trajectories" / "car.yaml").read_text())
    p["imu_rate_hz"] = rate_hz
    p["mag"] = {"rate_hz": 10, "lever_arm_m": [0.3, -0.2, -0.4]}
    return p


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    # Windows of 997 epochs: GNSS, odometer and baro rows fall on both sides of every window
    # boundary, so the merge of the tables across windows is exercised.
    out = tmp_path_factory.mktemp("ds") / "car"
    return generate(car_profile(), out, duration_s=330, chunk_epochs=997)


@pytest.fixture(scope="module")
def ds(dataset):
    return load(dataset)


def read_bag(path):
    """{topic: (msgtype, [(bag timestamp, message), ...])} through rosbags' reader."""
    out = {}
    with Reader(path) as reader:
        for conn, stamp, raw in reader.messages():
            msg = STORE.deserialize_cdr(raw, conn.msgtype)
            # The exporter's packed bytes are what rosbags itself serializes.
            assert bytes(STORE.serialize_cdr(msg, conn.msgtype)) == bytes(raw), conn.topic
            out.setdefault(conn.topic, (conn.msgtype, []))[1].append((stamp, msg))
    return out


def stamps(msgs):
    return np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for _, m in msgs])


def vec(v):
    return [v.x, v.y, v.z]


def quat_xyzw(q):
    return [q.x, q.y, q.z, q.w]


def c_ecef_enu(lat, lon):
    return M @ earth.dcm_ecef_to_ned(lat, lon)


@pytest.fixture(scope="module")
def bag(dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("bag") / "car_bag"
    export(dataset, "rosbag2", out)
    return out, read_bag(out)


def test_topics_types_and_time_order(bag, ds):
    path, topics = bag
    assert {t: v[0] for t, v in topics.items()} == {
        "/imu/data_raw": "sensor_msgs/msg/Imu",
        "/imu/mag": "sensor_msgs/msg/MagneticField",
        "/gnss/fix": "sensor_msgs/msg/NavSatFix",
        "/gnss/vel": "geometry_msgs/msg/TwistWithCovarianceStamped",
        "/wheel/twist": "geometry_msgs/msg/TwistWithCovarianceStamped",
        "/baro/height": "geometry_msgs/msg/PoseWithCovarianceStamped",
        "/ground_truth/odom": "nav_msgs/msg/Odometry",
        "/tf_static": "tf2_msgs/msg/TFMessage",
    }
    assert (path / f"{path.name}.mcap").is_file()
    # Header stamps are the bag's timestamps, absolute UTC: Dataset.utc() to the nanosecond.
    utc = ds.utc("imu").asi8
    imu = topics["/imu/data_raw"][1]
    assert np.array_equal(stamps(imu), utc)
    assert np.array_equal([s for s, _ in imu], utc)
    for name, table in [("/imu/mag", "mag"), ("/wheel/twist", "odometer"), ("/gnss/fix", "gnss")]:
        assert np.array_equal(stamps(topics[name][1]), ds.utc(table).asi8), name
    # Written in time order across topics and windows.
    with Reader(path) as reader:
        order = [stamp for _, stamp, _ in reader.messages()]
    assert order == sorted(order)


def test_imu_messages_recover_the_imu_table(bag, ds):
    msgs = [m for _, m in bag[1]["/imu/data_raw"][1]]
    w = np.array([vec(m.angular_velocity) for m in msgs]) @ D
    f = np.array([vec(m.linear_acceleration) for m in msgs]) @ D
    imu = ds.imu
    # FLU -> FRD is a sign flip: exact.
    assert np.array_equal(w, imu[["w_x", "w_y", "w_z"]].to_numpy())
    assert np.array_equal(f, imu[["f_x", "f_y", "f_z"]].to_numpy())
    # Orientation unknown (sensor_msgs/Imu: covariance[0] = -1).
    assert all(m.orientation_covariance[0] == -1.0 for m in msgs)
    # Covariances: the model's per-sample white noise, squared, on the diagonal.
    noise = noise_model(ds.manifest)
    for m in msgs[:3]:
        np.testing.assert_array_equal(
            m.angular_velocity_covariance,
            np.diag(np.square(noise.gyroscope.per_sample_sigma)).ravel(),
        )
        np.testing.assert_array_equal(
            m.linear_acceleration_covariance,
            np.diag(np.square(noise.accelerometer.per_sample_sigma)).ravel(),
        )


def test_rest_reads_plus_g_up_and_a_right_turn_a_negative_yaw_rate(bag, ds):
    msgs = [m for _, m in bag[1]["/imu/data_raw"][1]]
    t = ds.imu["t"].to_numpy()
    f = np.array([vec(m.linear_acceleration) for m in msgs])
    w = np.array([vec(m.angular_velocity) for m in msgs])
    rest = t < 19.0  # parked for the first 20 s
    assert np.all(np.abs(f[rest, 2] - 9.80) < 0.4)  # +g along z (up) in FLU
    assert np.all(np.abs(f[rest, :2]) < 0.4)
    # car.yaml's first turn is to the right (+90 deg at 18 deg/s): NED yaw rate > 0.
    right = ds.truth["w_z"].to_numpy() > 0.2
    assert right.sum() > 20
    assert np.all(w[right, 2] < -0.15)  # ENU / FLU yaw rate: negative


def test_navsatfix_degrees_no_fix_in_outages_and_enu_covariance(bag, ds):
    msgs = [m for _, m in bag[1]["/gnss/fix"][1]]
    g = ds.gnss
    valid = g["valid"].to_numpy()
    status = np.array([m.status.status for m in msgs])
    lat = np.radians([m.latitude for m in msgs])
    lon = np.radians([m.longitude for m in msgs])
    alt = np.array([m.altitude for m in msgs])
    # Degrees, back to radians to float precision.
    np.testing.assert_allclose(lat[valid], g["lat"][valid], rtol=0, atol=2e-16)
    np.testing.assert_allclose(lon[valid], g["lon"][valid], rtol=0, atol=2e-16)
    assert np.array_equal(alt[valid], g["alt"][valid])
    # NO_FIX with NaN wherever there is no fix: every epoch of the 300-320 s outage, dropouts.
    t = g["t"].to_numpy()
    outage = (t >= 300) & (t < 320)
    assert outage.sum() == 100 and not valid[outage].any()
    assert np.all(status[~valid] == -1) and np.all(status[valid] == 0)
    assert np.isnan(lat[~valid]).all() and np.isnan(alt[~valid]).all()
    cov_type = np.array([m.position_covariance_type for m in msgs])
    assert np.all(cov_type[valid] == 2) and np.all(cov_type[~valid] == 0)
    # ENU diagonal from the receiver's reported accuracy.
    cov = np.array([m.position_covariance for m in msgs])[valid]
    sig_h, sig_v = g["sigma_h"][valid].to_numpy(), g["sigma_v"][valid].to_numpy()
    assert np.array_equal(cov[:, 0], sig_h**2) and np.array_equal(cov[:, 4], sig_h**2)
    assert np.array_equal(cov[:, 8], sig_v**2)
    assert np.all(cov[:, [1, 2, 3, 5, 6, 7]] == 0)
    assert all(m.header.frame_id == "gnss_link" for m in msgs)


def test_gnss_velocity_in_the_map_frame(bag, ds):
    msgs = bag[1]["/gnss/vel"][1]
    g = ds.gnss[ds.gnss["valid"]]
    assert np.array_equal(stamps(msgs), ds.utc("gnss").asi8[ds.gnss["valid"].to_numpy()])
    lat0, lon0 = ds.truth["lat"].iloc[0], ds.truth["lon"].iloc[0]
    v_map = np.array([vec(m.twist.twist.linear) for _, m in msgs])
    # map (ENU at the start) -> ENU at the measured fix -> NED.
    c = c_ecef_enu(g["lat"].to_numpy(), g["lon"].to_numpy()) @ c_ecef_enu(lat0, lon0).T
    v_ned = np.einsum("nij,nj->ni", c, v_map) @ M
    np.testing.assert_allclose(v_ned, g[["v_n", "v_e", "v_d"]].to_numpy(), rtol=0, atol=1e-13)
    cov = np.array([m.twist.covariance for _, m in msgs])
    np.testing.assert_array_equal(cov[:, 0], g["sigma_vel"].to_numpy() ** 2)
    assert all(m.header.frame_id == "map" for _, m in msgs)


def test_aiding_topics(bag, ds):
    topics = bag[1]
    odo = [m for _, m in topics["/wheel/twist"][1]]
    assert np.array_equal([m.twist.twist.linear.x for m in odo], ds["odometer"]["speed"])
    sigma = ds.manifest["profile"]["odometer"]["sigma_mps"]
    assert odo[0].twist.covariance[0] == sigma**2
    baro = [m for _, m in topics["/baro/height"][1]]
    alt0 = ds.truth["alt"].iloc[0]
    np.testing.assert_allclose(
        [m.pose.pose.position.z + alt0 for m in baro], ds["baro"]["alt"], rtol=0, atol=1e-12
    )
    b = ds.manifest["profile"]["baro"]
    assert baro[0].pose.covariance[14] == b["sigma_m"] ** 2 + b["gm_sigma_m"] ** 2
    mag = [m for _, m in topics["/imu/mag"][1]]
    m_frd = np.array([vec(m.magnetic_field) for m in mag]) @ D
    assert np.array_equal(m_frd, ds["mag"][["m_x", "m_y", "m_z"]].to_numpy())
    # Tesla, and the Earth's field is ~40 uT.
    assert 2e-5 < np.linalg.norm(m_frd, axis=1).mean() < 7e-5
    # The lever arms as static transforms, FRD -> FLU.
    ((_, tf),) = topics["/tf_static"][1]
    arms = {x.child_frame_id: vec(x.transform.translation) for x in tf.transforms}
    prof = ds.manifest["profile"]
    assert arms["gnss_link"] == list(np.array(prof["gnss"]["lever_arm_m"]) @ D)
    assert arms["wheel_link"] == list(np.array(prof["odometer"]["lever_arm_m"]) @ D)
    assert arms["mag_link"] == list(np.array(prof["mag"]["lever_arm_m"]) @ D)
    assert all(x.header.frame_id == "base_link" for x in tf.transforms)


def test_ground_truth_odometry_recovers_the_truth(bag, ds):
    msgs = [m for _, m in bag[1]["/ground_truth/odom"][1]]
    tr = ds.truth
    assert len(msgs) == len(tr)
    assert msgs[0].header.frame_id == "map" and msgs[0].child_frame_id == "base_link"
    lat0, lon0, alt0 = (tr[c].iloc[0] for c in ("lat", "lon", "alt"))
    p = np.array([vec(m.pose.pose.position) for m in msgs])
    r = earth.geodetic_to_ecef(lat0, lon0, alt0) + p @ c_ecef_enu(lat0, lon0)
    lat, lon, alt = earth.ecef_to_geodetic(r)
    np.testing.assert_allclose(lat, tr["lat"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(lon, tr["lon"], rtol=0, atol=1e-15)
    # The height through ECEF twice: coordinates of 6.4e6 m carry 9.3e-10 m of rounding each.
    np.testing.assert_allclose(alt, tr["alt"], rtol=0, atol=1e-8)
    # Orientation: C_frd^ned = C_enu^ned C_map^enu(here) C_flu^map C_frd^flu.
    q_map = Rotation.from_quat([quat_xyzw(m.pose.pose.orientation) for m in msgs])
    c_map_enu = c_ecef_enu(tr["lat"], tr["lon"]) @ c_ecef_enu(lat0, lon0).T
    c_bn = M @ c_map_enu @ q_map.as_matrix() @ D
    q = tr[["q_x", "q_y", "q_z", "q_w"]].to_numpy()
    np.testing.assert_allclose(c_bn, Rotation.from_quat(q).as_matrix(), rtol=0, atol=2e-15)
    # The twist in the child (body) frame: v_eb^b and w_eb^b.
    v_b = np.array([vec(m.twist.twist.linear) for m in msgs]) @ D
    c_nb = Rotation.from_quat(q).inv()
    np.testing.assert_allclose(
        v_b, c_nb.apply(tr[["v_n", "v_e", "v_d"]].to_numpy()), rtol=0, atol=1e-13
    )
    w_b = np.array([vec(m.twist.twist.angular) for m in msgs]) @ D
    w_ie = earth.OMEGA_IE * np.stack([np.cos(tr["lat"]), 0 * tr["lat"], -np.sin(tr["lat"])], -1)
    np.testing.assert_allclose(
        w_b, tr[["w_x", "w_y", "w_z"]].to_numpy() - c_nb.apply(w_ie), rtol=0, atol=1e-17
    )


def test_sqlite3_with_true_orientation_and_decimated_truth(dataset, ds, tmp_path):
    out = tmp_path / "bag3"
    export(dataset, "rosbag2", out, storage="sqlite3", imu_orientation="truth", truth_rate_hz=2)
    assert (out / "bag3.db3").is_file()
    topics = read_bag(out)
    assert "/imu/data" in topics and "/imu/data_raw" not in topics
    msgs = [m for _, m in topics["/imu/data"][1]]
    q = np.array([quat_xyzw(m.orientation) for m in msgs])
    c = Rotation.from_quat(q).as_matrix()  # FLU -> local ENU
    # ENU yaw (counter-clockwise from east) = 90 deg - NED heading.
    yaw_enu = np.arctan2(c[:, 1, 0], c[:, 0, 0])
    expected = np.angle(np.exp(1j * (math.pi / 2 - ds.truth["yaw"].to_numpy())))
    np.testing.assert_allclose(np.angle(np.exp(1j * (yaw_enu - expected))), 0, atol=1e-14)
    q_true = ds.truth[["q_x", "q_y", "q_z", "q_w"]].to_numpy()
    np.testing.assert_allclose(M @ c @ D, Rotation.from_quat(q_true).as_matrix(), atol=2e-15)
    # The true orientation is exact: a tiny diagonal, not all zeros (which means "unknown").
    exact = [1e-18, 0.0, 0.0, 0.0, 1e-18, 0.0, 0.0, 0.0, 1e-18]
    assert all(list(m.orientation_covariance) == exact for m in msgs[:5])
    # Ground truth at 2 Hz: every 10th IMU epoch.
    odom = topics["/ground_truth/odom"][1]
    assert np.array_equal(stamps(odom), ds.utc("truth").asi8[::10])


def test_an_ideal_imu_has_exact_not_unknown_covariances(tmp_path):
    prof = {
        "vehicle": "static",
        "imu_rate_hz": 10,
        "initial": {"lat_deg": 10, "lon_deg": 20, "alt_m": 5, "heading_deg": 30},
        "segments": [{"hold": {"duration_s": 3}}],
    }
    data = generate(prof, tmp_path / "static")
    topics = read_bag(export(data, "rosbag2", tmp_path / "bag"))
    assert set(topics) == {"/imu/data_raw", "/ground_truth/odom"}  # no sensors: no tf either
    (_, first), *_ = topics["/imu/data_raw"][1]
    # Exact rates: sigma 1e-9 on the diagonal (all zeros would read as "unknown").
    exact = [1e-18, 0.0, 0.0, 0.0, 1e-18, 0.0, 0.0, 0.0, 1e-18]
    assert list(first.angular_velocity_covariance) == exact
    assert list(first.linear_acceleration_covariance) == exact
    assert first.orientation_covariance[0] == -1.0  # no orientation: "not provided"
    (_, odom), *_ = topics["/ground_truth/odom"][1]
    diag = np.diag(np.reshape(odom.pose.covariance, (6, 6)))
    assert np.all(diag == 1e-18) and np.count_nonzero(odom.pose.covariance) == 6
    assert np.all(np.diag(np.reshape(odom.twist.covariance, (6, 6))) == 1e-18)
    assert first.linear_acceleration.z == pytest.approx(9.78, abs=0.01)
