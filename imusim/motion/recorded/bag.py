"""The ground truth of a ROS 2 bag as recorded samples (``trajectory: {format: rosbag2}``).

A bag of imusim's rosbag2 export carries the truth as ``nav_msgs/msg/Odometry`` on
``/ground_truth/odom``: the pose of ``base_link`` (the IMU, FLU) in ``map`` (ENU on the tangent
plane at the start point) and the geodetic origin of ``map`` in the bag's custom data
(``imusim.map_origin``).  Read here with the ``rosbags`` reader (optional extra ``ros``), the
header stamps as integer nanoseconds, and converted back with the export's own frame
definitions (:class:`imusim.nav.local_frame.LocalFrame`).  A bag from elsewhere is read the same
way when it has that topic; its ``map`` frame then needs ``origin:``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ...core.messages import ProfileError

__all__ = ["GROUND_TRUTH_TOPIC", "read_bag"]

#: The topic the ground truth is read from (the rosbag2 export's ``truth`` topic).
GROUND_TRUTH_TOPIC = "/ground_truth/odom"
_ODOMETRY = "nav_msgs/msg/Odometry"
_METADATA_MAX_BYTES = 1 << 24


def _fail(source, key, message):
    raise ProfileError(source, key, message)


def read_bag(path: Path, origin, source) -> dict[str, np.ndarray]:
    """The samples (t [s from the first], lat, lon [rad], alt [m], q_w..q_z: q_b^n of the FRD
    body) of a bag's ground-truth topic.

    Parameters
    ----------
    path : Path
        The bag folder (with ``metadata.yaml``).
    origin : imusim.motion.recorded.checks.Origin or None
        The geodetic origin of ``map``; None takes the bag's ``imusim.map_origin``.
    source : str
        The profile, for the error messages.
    """
    try:
        from rosbags.rosbag2 import Reader
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:
        _fail(
            source,
            "trajectory.format",
            f"reading a rosbag2 trajectory needs the optional package rosbags ({exc}); install "
            "it with pip install 'imusim[ros]'",
        )
    from ...nav.local_frame import LocalFrame

    store = get_typestore(Stores.ROS2_JAZZY)
    try:
        with Reader(path) as reader:
            conns = [c for c in reader.connections if c.topic == GROUND_TRUTH_TOPIC]
            if not conns or conns[0].msgtype != _ODOMETRY:
                topics = ", ".join(sorted({c.topic for c in reader.connections})) or "none"
                _fail(
                    source,
                    "trajectory.file",
                    f"the bag {str(path)!r} has no {_ODOMETRY} topic {GROUND_TRUTH_TOPIC} to "
                    f"read a trajectory from (its topics: {topics})",
                )
            if origin is None:
                origin = _bag_origin(path, source)
            rows = []
            for conn, _, raw in reader.messages(connections=conns):
                msg = store.deserialize_cdr(raw, conn.msgtype)
                st, p, q = msg.header.stamp, msg.pose.pose.position, msg.pose.pose.orientation
                ns = st.sec * 1_000_000_000 + st.nanosec
                rows.append((ns, p.x, p.y, p.z, q.w, q.x, q.y, q.z))
    except ProfileError:
        raise
    except Exception as exc:  # rosbags' reader errors have no common base but Exception
        _fail(source, "trajectory.file", f"the bag {str(path)!r} cannot be read ({exc})")
    if not rows:
        _fail(source, "trajectory.file", f"the bag's {GROUND_TRUTH_TOPIC} has no messages")
    ns = np.array([r[0] for r in rows], dtype=np.int64)
    d = np.array([r[1:] for r in rows], dtype=float)
    frame = LocalFrame(math.radians(origin.lat_deg), math.radians(origin.lon_deg), origin.alt_m)
    lat, lon, alt = frame.geodetic(d[:, :3])
    q = frame.attitude_to_ned(lat, lon, d[:, 3:])
    return {
        # Integer nanoseconds divided (1e-9 is inexact): k / rate exactly.
        "t": (ns - ns[0]) / 1e9,
        "lat": lat,
        "lon": lon,
        "alt": alt,
        **{k: q[:, i] for i, k in enumerate(("q_w", "q_x", "q_y", "q_z"))},
    }


def _bag_origin(path, source):
    """The origin the rosbag2 export recorded in metadata.yaml's custom_data."""
    import yaml

    from ...core.userfiles import UserFileError, read_bounded
    from .checks import Origin

    try:
        meta = yaml.safe_load(read_bounded(Path(path) / "metadata.yaml", _METADATA_MAX_BYTES))
        info = json.loads(meta["rosbag2_bagfile_information"]["custom_data"]["imusim.map_origin"])
        return Origin.model_validate({k: info[k] for k in ("lat_deg", "lon_deg", "alt_m")})
    except (UserFileError, OSError, yaml.YAMLError, KeyError, TypeError, ValueError):
        _fail(
            source,
            "trajectory.origin",
            f"the bag {str(path)!r} does not record the geodetic origin of its map frame "
            "(imusim.map_origin in its custom data); give origin: {lat_deg, lon_deg, alt_m}",
        )
