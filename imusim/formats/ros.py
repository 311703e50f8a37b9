"""ROS names and values that more than one export uses, and the bag's ROS distribution.

- :data:`IMU_TOPICS`: the IMU topic of the rosbag2 export, by its ``imu_orientation`` option;
  the Kalibr ``imu.yaml`` names the same topic (one definition for both).
- :data:`ROS_DISTRO`: the distribution a bag's metadata names.  The bags carry ROS 2 Jazzy's
  message definitions and type hashes (the rosbags type store ``ROS2_JAZZY``), so ``jazzy``;
  the rosbags writer itself writes ``rosbags``, which no ROS tool knows, so it is replaced
  (:func:`set_ros_distro`).
- :data:`EXACT_VARIANCE`: the variance written for a value that is exact (the ground truth, an
  ideal IMU).  sensor_msgs/Imu reads an all-zero covariance as "unknown" and element 0 = -1 as
  "not provided"; neither is true of an exact value, so it gets a variance far below any real
  sensor's (sigma 1e-9 in SI units: a navigation-grade gyroscope's per-sample sigma at 100 Hz is
  ~6e-6 rad/s), which a filter treats as (nearly) exact.
"""

from __future__ import annotations

import re
import sqlite3
from pathlib import Path

__all__ = [
    "EXACT_VARIANCE",
    "IMU_TOPICS",
    "ROS_DISTRO",
    "patch_storage_metadata",
    "set_ros_distro",
]

#: The IMU topic by the rosbag2 ``imu_orientation`` option: ``/imu/data_raw`` for rates only,
#: ``/imu/data`` with an orientation, as imu_tools (Madgwick, complementary filter) name them.
IMU_TOPICS = {"none": "/imu/data_raw", "truth": "/imu/data"}
#: The ROS 2 distribution a bag's metadata names: the one whose message definitions it carries.
ROS_DISTRO = "jazzy"
#: Variance [SI unit^2] of an exact value: sigma 1e-9 (see the module docstring).
EXACT_VARIANCE = 1e-18

_WRITER_DISTRO = "rosbags"
_LINE = re.compile(rb"^(\s*ros_distro:\s*)rosbags\s*$", re.M)


def patch_storage_metadata(writer) -> None:
    """Make an open rosbags ``Writer`` store :data:`ROS_DISTRO` in the metadata it embeds in
    the storage file when it closes (the MCAP metadata record; the sqlite3 metadata table).

    The writer hands its storage the metadata text on close; this wraps that one call.
    """
    storage = getattr(writer, "storage", None)
    close = getattr(storage, "close", None)
    if close is None:  # pragma: no cover - another rosbags version: metadata.yaml still is set
        return

    def close_with_distro(version, metadata, *args, **kwargs):
        text = re.sub(r"(?m)^(\s*ros_distro:\s*)rosbags\s*$", rf"\g<1>{ROS_DISTRO}", metadata)
        return close(version, text, *args, **kwargs)

    storage.close = close_with_distro


def set_ros_distro(bag: Path) -> None:
    """After the writer closed: :data:`ROS_DISTRO` in ``metadata.yaml`` and, for the sqlite3
    storage, in its ``schema`` table."""
    meta = Path(bag) / "metadata.yaml"
    meta.write_bytes(_LINE.sub(rb"\g<1>" + ROS_DISTRO.encode(), meta.read_bytes()))
    for db in Path(bag).glob("*.db3"):
        con = sqlite3.connect(db)
        try:
            with con:
                con.execute(
                    "UPDATE schema SET ros_distro = ? WHERE ros_distro = ?",
                    (ROS_DISTRO, _WRITER_DISTRO),
                )
        finally:
            con.close()
