"""ROS 2 bag (rosbag2, MCAP or sqlite3 storage) through the ``rosbags`` library.

Topics, message types, frames and covariances are documented in ``docs/export.md``; in short:

=====================  ==============================================  ================
topic                  type                                            from
=====================  ==============================================  ================
/imu/data_raw          sensor_msgs/msg/Imu (``/imu/data`` with the     imu (+ truth)
                       true orientation)
/imu/mag               sensor_msgs/msg/MagneticField                   mag
/gnss/fix              sensor_msgs/msg/NavSatFix                       gnss
/gnss/vel              geometry_msgs/msg/TwistWithCovarianceStamped    gnss (valid only)
/wheel/twist           geometry_msgs/msg/TwistWithCovarianceStamped    odometer
/baro/height           geometry_msgs/msg/PoseWithCovarianceStamped     baro
/ground_truth/odom     nav_msgs/msg/Odometry                           truth
/tf_static             tf2_msgs/msg/TFMessage                          lever arms
=====================  ==============================================  ================

Serialization.  Every message but ``/tf_static`` has a fixed size (its only strings are constant
frame ids), so a window's messages are packed at once into a numpy structured array laid out as
CDR (little-endian, XCDR1) lays them out: the encapsulation header, each primitive aligned to
its size relative to the payload, strings as a uint32 length (with the NUL) and their bytes.
The layout of every topic is checked once per export against the rosbags serializer
(deserialize and serialize again must give the same bytes), and the tests read every message
back with rosbags' reader and deserializer.  Messages are then handed to the rosbags writer one
by one, as it requires, merged in time order within each window.
"""

from __future__ import annotations

import importlib
import json
import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..nav import earth
from ..nav import quaternion as quat
from .common import ExportDependencyError, ExportError, attitude_flu_enu, frd_to_flu, windows
from .ros import EXACT_VARIANCE, IMU_TOPICS, ROS_DISTRO, patch_storage_metadata, set_ros_distro

__all__ = ["FRAMES", "OPTIONS", "TOPICS", "UNMEASURED_VARIANCE", "check", "require", "write"]

#: The rosbags type store: ROS 2 Jazzy's message definitions and type hashes.
TYPESTORE = "ROS2_JAZZY"
#: rosbag2 metadata version (Iron, Jazzy and later read it).
BAG_VERSION = 8
#: Variance of a component a message carries but the sensor does not measure [unit^2]: large,
#: so that a filter told to fuse it anyway gives it no weight (ROS has no "unknown" marker for
#: single entries of a twist or pose covariance).
UNMEASURED_VARIANCE = 1e6

FRAMES = {
    "world": "map",  # ENU on the tangent plane at the start point (REP-103 axes, REP-105 name)
    "body": "base_link",  # the IMU, FLU
    "gnss": "gnss_link",  # the GNSS antenna
    "wheel": "wheel_link",  # the odometer's wheel
    "mag": "mag_link",  # the magnetometer
}

TOPICS = {
    "imu": (IMU_TOPICS["none"], "sensor_msgs/msg/Imu"),
    "imu_oriented": (IMU_TOPICS["truth"], "sensor_msgs/msg/Imu"),
    "mag": ("/imu/mag", "sensor_msgs/msg/MagneticField"),
    "gnss_fix": ("/gnss/fix", "sensor_msgs/msg/NavSatFix"),
    "gnss_vel": ("/gnss/vel", "geometry_msgs/msg/TwistWithCovarianceStamped"),
    "odometer": ("/wheel/twist", "geometry_msgs/msg/TwistWithCovarianceStamped"),
    "baro": ("/baro/height", "geometry_msgs/msg/PoseWithCovarianceStamped"),
    "truth": ("/ground_truth/odom", "nav_msgs/msg/Odometry"),
    "tf_static": ("/tf_static", "tf2_msgs/msg/TFMessage"),
}

#: The options of this format and their defaults.
OPTIONS = {"storage": "mcap", "imu_orientation": "none", "truth_rate_hz": None}

# sensor_msgs/NavSatStatus and NavSatFix constants.
_STATUS_NO_FIX, _STATUS_FIX, _STATUS_SBAS_FIX, _STATUS_GBAS_FIX = -1, 0, 1, 2
_SERVICE_GPS = 1
_COV_UNKNOWN, _COV_DIAGONAL_KNOWN = 0, 2
#: The NavSatFix status of a fix by the receiver's accuracy class.
_FIX_STATUS = {"standalone": _STATUS_FIX, "sbas": _STATUS_SBAS_FIX, "rtk": _STATUS_GBAS_FIX}
_INT32_MAX = 2**31 - 1


def _diag(values, size: int) -> np.ndarray:
    """A row-major size x size covariance with ``values`` on the diagonal, flattened; a zero
    variance (an exact value, which ROS would read as "unknown") becomes EXACT_VARIANCE."""
    out = np.zeros(size * size)
    out[:: size + 1] = _known(np.asarray(values, dtype=float))
    return out


def _known(variance: np.ndarray) -> np.ndarray:
    """Variances with the zeros of exact values replaced by :data:`EXACT_VARIANCE`."""
    return np.where(variance > 0.0, variance, EXACT_VARIANCE)


# --------------------------------------------------------------------------------------------
# The optional dependency
# --------------------------------------------------------------------------------------------


def require() -> None:
    """Raise :class:`ExportDependencyError` unless ``rosbags`` can be imported."""
    try:
        importlib.import_module("rosbags.rosbag2")
        importlib.import_module("rosbags.typesys")
    except ImportError as exc:
        raise ExportDependencyError(
            "the rosbag2 export needs the optional package rosbags, which is not installed "
            f"({exc}): install it with pip install 'imusim[ros]' (or pip install rosbags) and run "
            "the export again; nothing was written."
        ) from None


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(getattr(Stores, TYPESTORE))


# --------------------------------------------------------------------------------------------
# Options
# --------------------------------------------------------------------------------------------


def check(source, options: Mapping[str, Any]) -> dict[str, Any]:
    """The options, checked against the dataset; raise :class:`ExportError` when not valid."""
    opts = {**OPTIONS, **options}
    if opts["storage"] not in ("mcap", "sqlite3"):
        raise ExportError(
            f"rosbag2 storage (--storage) {opts['storage']!r} is not known; it is mcap (the "
            "default, ROS 2 Iron and later) or sqlite3."
        )
    if opts["imu_orientation"] not in ("none", "truth"):
        raise ExportError(
            "rosbag2 imu_orientation (--imu-orientation) "
            f"{opts['imu_orientation']!r} is not known; it is none (the IMU message says its "
            "orientation is unknown, the default) or truth (the true attitude)."
        )
    rate = source.imu_rate_hz
    truth_rate = opts["truth_rate_hz"]
    if truth_rate is None:
        opts["truth_step"] = 1
    else:
        step = round(rate / truth_rate) if _positive(truth_rate) else 0
        if step < 1 or step * float(truth_rate) != rate:
            raise ExportError(
                f"rosbag2 truth_rate_hz (--truth-rate) {truth_rate!r}: the ground truth is "
                "published on IMU epochs, so the rate must divide the IMU rate "
                f"({rate:g} Hz) exactly, e.g. {rate:g}, {rate / 2:g} or {rate / 10:g}."
            )
        opts["truth_step"] = step
    last_ns = source.stamps_ns(source.manifest.get("duration_s", 0.0))
    if int(last_ns) // 1_000_000_000 > _INT32_MAX:
        raise ExportError(
            "the run ends after 2038-01-19T03:14:07Z, beyond ROS 2's time stamps "
            "(builtin_interfaces/Time counts seconds in an int32); start the run earlier "
            "(start_time) to export it to rosbag2."
        )
    return opts


def _positive(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x > 0


# --------------------------------------------------------------------------------------------
# CDR layouts
# --------------------------------------------------------------------------------------------


class _Layout:
    """The CDR layout of a fixed-size message: numeric fields at their offsets, constant strings.

    Offsets are those of the serialized message, which starts with the 4-byte encapsulation
    header (little-endian CDR); alignment counts from the end of that header.
    """

    def __init__(self, msgtype: str):
        self.msgtype = msgtype
        self._pos = 0
        self._fields: dict[str, tuple[int, str]] = {}
        self._consts: list[tuple[int, bytes]] = []

    def _align(self, size: int) -> int:
        self._pos += -self._pos % size
        return self._pos

    def add(self, name: str, kind: str, count: int = 1) -> _Layout:
        """A primitive field (``"<f8"``, ``"<i4"``, ...), or ``count`` of them in a row."""
        size = np.dtype(kind).itemsize
        off = self._align(size)
        self._fields[name] = (4 + off, kind if count == 1 else f"({count},){kind}")
        self._pos = off + size * count
        return self

    def string(self, text: str) -> _Layout:
        data = text.encode("utf-8") + b"\0"
        off = self._align(4)
        self._consts.append((4 + off, len(data).to_bytes(4, "little") + data))
        self._pos = off + 4 + len(data)
        return self

    def header(self, frame_id: str) -> _Layout:
        """std_msgs/Header: builtin_interfaces/Time stamp (int32 sec, uint32 nanosec), frame_id."""
        return self.add("sec", "<i4").add("nanosec", "<u4").string(frame_id)

    def finish(self) -> _Layout:
        self.size = 4 + self._pos
        self.dtype = np.dtype(
            {
                "names": list(self._fields),
                "formats": [f for _, f in self._fields.values()],
                "offsets": [o for o, _ in self._fields.values()],
                "itemsize": self.size,
            }
        )
        template = bytearray(self.size)
        template[:4] = b"\x00\x01\x00\x00"  # CDR, little-endian; options 0
        for off, data in self._consts:
            template[off : off + len(data)] = data
        self._template = np.frombuffer(bytes(template), dtype=np.uint8)
        return self

    def pack(self, stamps_ns: np.ndarray, **values) -> np.ndarray:
        """The messages of ``len(stamps_ns)`` rows: header stamps and the given fields."""
        n = len(stamps_ns)
        out = np.empty(n, dtype=self.dtype)
        out.view(np.uint8).reshape(n, self.size)[:] = self._template
        out["sec"] = stamps_ns // 1_000_000_000
        out["nanosec"] = stamps_ns % 1_000_000_000
        for name, value in values.items():
            out[name] = value
        return out


def _imu_layout(frame):
    return (
        _Layout(TOPICS["imu"][1])
        .header(frame)
        .add("orientation", "<f8", 4)
        .add("orientation_covariance", "<f8", 9)
        .add("angular_velocity", "<f8", 3)
        .add("angular_velocity_covariance", "<f8", 9)
        .add("linear_acceleration", "<f8", 3)
        .add("linear_acceleration_covariance", "<f8", 9)
        .finish()
    )


def _navsatfix_layout(frame):
    return (
        _Layout(TOPICS["gnss_fix"][1])
        .header(frame)
        .add("status", "<i1")
        .add("service", "<u2")
        .add("lla", "<f8", 3)
        .add("position_covariance", "<f8", 9)
        .add("position_covariance_type", "<u1")
        .finish()
    )


def _twist_layout(frame):
    # geometry_msgs/TwistWithCovarianceStamped: twist.twist (linear xyz, angular xyz), covariance.
    return (
        _Layout(TOPICS["gnss_vel"][1])
        .header(frame)
        .add("twist", "<f8", 6)
        .add("covariance", "<f8", 36)
        .finish()
    )


def _pose_layout(frame):
    # geometry_msgs/PoseWithCovarianceStamped: pose.pose (position xyz, orientation xyzw), cov.
    return (
        _Layout(TOPICS["baro"][1])
        .header(frame)
        .add("pose", "<f8", 7)
        .add("covariance", "<f8", 36)
        .finish()
    )


def _mag_layout(frame):
    return (
        _Layout(TOPICS["mag"][1])
        .header(frame)
        .add("magnetic_field", "<f8", 3)
        .add("magnetic_field_covariance", "<f8", 9)
        .finish()
    )


def _odometry_layout(frame, child):
    return (
        _Layout(TOPICS["truth"][1])
        .header(frame)
        .string(child)
        .add("pose", "<f8", 7)
        .add("pose_covariance", "<f8", 36)
        .add("twist", "<f8", 6)
        .add("twist_covariance", "<f8", 36)
        .finish()
    )


# --------------------------------------------------------------------------------------------
# Topics: each turns a window of the dataset into packed messages
# --------------------------------------------------------------------------------------------


def _stack(cols: Mapping[str, np.ndarray], names) -> np.ndarray:
    return np.stack([cols[c] for c in names], axis=-1)


def _ros_quaternion(q_wxyz: np.ndarray) -> np.ndarray:
    """Scalar-first (w, x, y, z) to ROS's order (x, y, z, w)."""
    return q_wxyz[..., [1, 2, 3, 0]]


class _Topic:
    """One topic: its key in :data:`TOPICS`, the table it comes from, its CDR layout and
    ``build(window) -> (stamps [ns], {field: values})``."""

    def __init__(self, key: str, table: str, layout: _Layout, build):
        self.key, self.table = key, table
        self.name, self.msgtype = TOPICS[key]
        self.layout, self.build = layout, build


def _topics(source, opts) -> list[_Topic]:
    """The topics of this dataset (a table that is absent gives none)."""
    noise = source.noise()
    frame = source.local_frame()
    stamps = source.stamps_ns
    topics: list[_Topic] = []

    # IMU: rate samples in FLU; covariances from the model's per-sample white noise.
    def var(triad):
        return np.square(triad.per_sample_sigma) if triad is not None else np.zeros(3)

    cov_w = _diag(var(noise.gyroscope), 3)
    cov_f = _diag(var(noise.accelerometer), 3)
    oriented = opts["imu_orientation"] == "truth"
    unknown = np.zeros(9)
    unknown[0] = -1.0  # REP-145 / sensor_msgs/Imu: orientation not provided

    def imu(win):
        m, n = win["imu"], len(win["imu"]["t"])
        if oriented:
            q = _ros_quaternion(
                attitude_flu_enu(_stack(win["truth"], ["q_w", "q_x", "q_y", "q_z"]))
            )
            q_cov = _diag(np.zeros(3), 3)  # the truth: exact
        else:
            q, q_cov = np.zeros((n, 4)), unknown
        return stamps(m["t"]), {
            "orientation": q,
            "orientation_covariance": q_cov,
            "angular_velocity": frd_to_flu(_stack(m, ["w_x", "w_y", "w_z"])),
            "angular_velocity_covariance": cov_w,
            "linear_acceleration": frd_to_flu(_stack(m, ["f_x", "f_y", "f_z"])),
            "linear_acceleration_covariance": cov_f,
        }

    key = "imu_oriented" if oriented else "imu"
    topics.append(_Topic(key, "imu", _imu_layout(FRAMES["body"]), imu))

    if source.has("mag"):
        mag_cfg = source.config("mag")
        cov_m = _diag(np.square(mag_cfg.noise_T()) if mag_cfg else np.zeros(3), 3)

        def mag(win):
            m = win["mag"]
            return stamps(m["t"]), {
                "magnetic_field": frd_to_flu(_stack(m, ["m_x", "m_y", "m_z"])),
                "magnetic_field_covariance": cov_m,
            }

        topics.append(_Topic("mag", "mag", _mag_layout(FRAMES["mag"]), mag))

    if source.has("gnss"):
        gnss_cfg = source.config("gnss")
        status = _FIX_STATUS.get(gnss_cfg.preset if gnss_cfg else "standalone", _STATUS_FIX)

        def fix(win):
            g = win["gnss"]
            valid = g["valid"]
            n = len(valid)
            lla = np.stack([np.degrees(g["lat"]), np.degrees(g["lon"]), g["alt"]], axis=-1)
            cov = np.zeros((n, 9))
            # ENU: east and north share the horizontal sigma, up is the vertical one.
            cov[:, 0] = cov[:, 4] = _known(np.square(g["sigma_h"]))
            cov[:, 8] = _known(np.square(g["sigma_v"]))
            cov[~valid] = 0.0
            return stamps(g["t"]), {
                "status": np.where(valid, status, _STATUS_NO_FIX),
                "service": _SERVICE_GPS,
                "lla": lla,  # NaN (null in the Parquet file) without a fix
                "position_covariance": cov,
                "position_covariance_type": np.where(valid, _COV_DIAGONAL_KNOWN, _COV_UNKNOWN),
            }

        def vel(win):
            g = win["gnss"]
            ok = g["valid"]
            v_ned = _stack(g, ["v_n", "v_e", "v_d"])[ok]
            twist = np.zeros((len(v_ned), 6))
            # The antenna's velocity, in its own NED at the measured fix, resolved in the map.
            twist[:, :3] = frame.vector_from_ned(g["lat"][ok], g["lon"][ok], v_ned)
            cov = np.zeros((len(v_ned), 36))
            cov[:, [0, 7, 14]] = _known(np.square(g["sigma_vel"][ok]))[:, None]
            cov[:, [21, 28, 35]] = UNMEASURED_VARIANCE
            return stamps(g["t"][ok]), {"twist": twist, "covariance": cov}

        topics.append(_Topic("gnss_fix", "gnss", _navsatfix_layout(FRAMES["gnss"]), fix))
        topics.append(_Topic("gnss_vel", "gnss", _twist_layout(FRAMES["world"]), vel))

    if source.has("odometer"):
        odo_cfg = source.config("odometer")
        sigma = float(odo_cfg.sigma_mps) if odo_cfg else 0.0
        cov_odo = _diag([sigma**2] + [UNMEASURED_VARIANCE] * 5, 6)

        def odometer(win):
            o = win["odometer"]
            twist = np.zeros((len(o["t"]), 6))
            twist[:, 0] = o["speed"]  # body x: the same axis in FRD and FLU
            return stamps(o["t"]), {"twist": twist, "covariance": cov_odo}

        topics.append(_Topic("odometer", "odometer", _twist_layout(FRAMES["wheel"]), odometer))

    if source.has("baro"):
        baro_cfg = source.config("baro")
        var_h = float(baro_cfg.sigma_m) ** 2 + float(baro_cfg.gm_sigma_m) ** 2 if baro_cfg else 0.0
        cov_b = _diag(
            [UNMEASURED_VARIANCE, UNMEASURED_VARIANCE, var_h] + [UNMEASURED_VARIANCE] * 3, 6
        )
        alt0 = frame.origin[2]

        def baro(win):
            b = win["baro"]
            pose = np.zeros((len(b["t"]), 7))
            pose[:, 2] = b["alt"] - alt0  # height above the map origin's height
            pose[:, 6] = 1.0  # identity orientation (not measured)
            return stamps(b["t"]), {"pose": pose, "covariance": cov_b}

        topics.append(_Topic("baro", "baro", _pose_layout(FRAMES["world"]), baro))

    step = opts["truth_step"]
    cov_truth = _diag(np.zeros(6), 6)  # the truth: exact
    state = {"row": 0}  # the IMU epoch index of the window's first row

    def truth(win):
        tr = win["truth"]
        n = len(tr["t"])
        k0 = state["row"]
        state["row"] += n
        keep = (k0 + np.arange(n)) % step == 0
        cols = {c: a[keep] for c, a in tr.items()}
        lat, lon, alt = cols["lat"], cols["lon"], cols["alt"]
        q = _stack(cols, ["q_w", "q_x", "q_y", "q_z"])
        v_ned = _stack(cols, ["v_n", "v_e", "v_d"])
        pose = np.empty((len(lat), 7))
        pose[:, :3] = frame.position(lat, lon, alt)
        pose[:, 3:] = _ros_quaternion(frame.attitude(lat, lon, q))
        q_nb = quat.conjugate(q)
        # nav_msgs/Odometry: the twist in the child frame (the body): v_eb^b and w_eb^b, the
        # body's rates relative to the Earth-fixed map (the gyro's w_ib^b less Earth rate).
        w_eb = _stack(cols, ["w_x", "w_y", "w_z"]) - quat.rotate(q_nb, earth.earth_rate_n(lat))
        twist = np.empty((len(lat), 6))
        twist[:, :3] = frd_to_flu(quat.rotate(q_nb, v_ned))
        twist[:, 3:] = frd_to_flu(w_eb)
        return stamps(cols["t"]), {
            "pose": pose,
            "pose_covariance": cov_truth,
            "twist": twist,
            "twist_covariance": cov_truth,
        }

    topics.append(
        _Topic("truth", "truth", _odometry_layout(FRAMES["world"], FRAMES["body"]), truth)
    )
    return topics


def _tf_static(store, source, stamp_ns: int) -> bytes | None:
    """The lever arms as static transforms from the body (FLU) to each sensor, serialized."""
    arms = []
    for key, frame in (("gnss", "gnss"), ("odometer", "wheel"), ("mag", "mag")):
        cfg = source.config(key) if source.has(key) else None
        if cfg is not None:
            arms.append((FRAMES[frame], frd_to_flu(np.array(cfg.lever_arm_m, dtype=float))))
    if not arms:
        return None
    t = store.types
    stamp = t["builtin_interfaces/msg/Time"](
        sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
    )
    transforms = [
        t["geometry_msgs/msg/TransformStamped"](
            header=t["std_msgs/msg/Header"](stamp=stamp, frame_id=FRAMES["body"]),
            child_frame_id=child,
            transform=t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](
                    x=float(arm[0]), y=float(arm[1]), z=float(arm[2])
                ),
                rotation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
        )
        for child, arm in arms
    ]
    msg = t["tf2_msgs/msg/TFMessage"](transforms=transforms)
    return bytes(store.serialize_cdr(msg, TOPICS["tf_static"][1]))


def _static_qos():
    """/tf_static's QoS: reliable, transient local, depth 1 (late subscribers get it)."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    infinite = QosTime(9223372036, 854775807)  # RMW_DURATION_INFINITE as rosbag2 writes it
    return [
        Qos(
            QosHistory.KEEP_LAST,
            1,
            QosReliability.RELIABLE,
            QosDurability.TRANSIENT_LOCAL,
            infinite,
            infinite,
            QosLiveliness.AUTOMATIC,
            infinite,
            False,
        )
    ]


def _check_layout(store, topic: _Topic, packed: np.ndarray) -> None:
    """The first message must survive the rosbags deserializer and serializer unchanged."""
    raw = packed[:1].tobytes()
    again = bytes(store.serialize_cdr(store.deserialize_cdr(raw, topic.msgtype), topic.msgtype))
    if again != raw:  # pragma: no cover - a layout bug, caught by the tests
        raise AssertionError(f"{topic.name}: the packed {topic.msgtype} differs from rosbags' CDR")


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def _columns() -> dict[str, list[str]]:
    """The columns each table's topics read."""
    truth = ["lat", "lon", "alt", "v_n", "v_e", "v_d", "q_w", "q_x", "q_y", "q_z"]
    return {
        "imu": ["f_x", "f_y", "f_z", "w_x", "w_y", "w_z"],
        "truth": [*truth, "w_x", "w_y", "w_z"],
        "gnss": [
            "lat",
            "lon",
            "alt",
            "v_n",
            "v_e",
            "v_d",
            "valid",
            "sigma_h",
            "sigma_v",
            "sigma_vel",
        ],
        "odometer": ["speed"],
        "baro": ["alt"],
        "mag": ["m_x", "m_y", "m_z"],
    }


def write(source, work, opts: Mapping[str, Any], progress) -> dict[str, Any]:
    """Write the bag folder ``work`` (created by the rosbags writer); return the marker info."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    import imusim

    store = _typestore()
    storage = StoragePlugin.MCAP if opts["storage"] == "mcap" else StoragePlugin.SQLITE3
    topics = _topics(source, opts)
    lat0, lon0, alt0 = source.origin()
    counts: dict[str, int] = {}
    writer = Writer(work, version=BAG_VERSION, storage_plugin=storage)
    writer.set_custom_data("imusim.version", imusim.__version__)
    writer.set_custom_data("imusim.dataset.read", os.path.abspath(source.path))
    writer.set_custom_data(
        "imusim.map_origin",
        json.dumps(
            {
                "lat_deg": math.degrees(lat0),
                "lon_deg": math.degrees(lon0),
                "alt_m": alt0,
                "frame": "map: ENU on the tangent plane at the IMU's position at t = 0",
            }
        ),  # fmt: skip
    )
    with writer:
        patch_storage_metadata(writer)
        conns = {
            tp.key: writer.add_connection(tp.name, tp.msgtype, typestore=store) for tp in topics
        }
        start = int(source.start_ns)
        tf = _tf_static(store, source, start)
        if tf is not None:
            conn = writer.add_connection(
                TOPICS["tf_static"][0],
                TOPICS["tf_static"][1],
                typestore=store,
                offered_qos_profiles=_static_qos(),
            )
            writer.write(conn, start, tf)
            counts[TOPICS["tf_static"][0]] = 1
        checked: set[str] = set()
        for win in windows(source, _columns()):
            batches = []
            for tp in topics:
                if tp.table not in win or not len(win[tp.table]["t"]):
                    continue
                stamps, values = tp.build(win)
                if not len(stamps):
                    continue
                packed = tp.layout.pack(stamps, **values)
                if tp.key not in checked:
                    _check_layout(store, tp, packed)
                    checked.add(tp.key)
                batches.append((conns[tp.key], stamps, packed))
                counts[tp.name] = counts.get(tp.name, 0) + len(stamps)
            _write_merged(writer, batches)
            progress.update(len(win["imu"]["t"]))
    set_ros_distro(work)
    return {
        "storage": opts["storage"],
        "ros_distro": ROS_DISTRO,
        "imu_orientation": opts["imu_orientation"],
        "truth_rate_hz": opts["truth_rate_hz"],
        "messages": counts,
    }


def _write_merged(writer, batches) -> None:
    """Hand a window's messages of every topic to the writer, in time order (stable: at equal
    stamps in the order of the topics)."""
    if not batches:
        return
    stamps = np.concatenate([b[1] for b in batches])
    which = np.concatenate([np.full(len(b[1]), i) for i, b in enumerate(batches)])
    rows = np.concatenate([np.arange(len(b[1])) for b in batches])
    order = np.argsort(stamps, kind="stable")
    conns = [b[0] for b in batches]
    sizes = [b[2].dtype.itemsize for b in batches]
    views = [memoryview(b[2].view(np.uint8)) for b in batches]
    put = writer.write
    # One call per message: the rosbags writer takes them one at a time.
    for ts, i, r in zip(
        stamps[order].tolist(), which[order].tolist(), rows[order].tolist(), strict=True
    ):
        size = sizes[i]
        put(conns[i], ts, views[i][r * size : (r + 1) * size])
