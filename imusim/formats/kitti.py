"""OxTS packets as in the KITTI raw data: one text file of 30 values per epoch, and the times.

::

    <out>/oxts/dataformat.txt          the 30 fields, as KITTI's devkit describes them
    <out>/oxts/timestamps.txt          one line per epoch: YYYY-MM-DD HH:MM:SS.nnnnnnnnn (UTC)
    <out>/oxts/data/0000000000.txt     lat lon alt roll pitch yaw vn ve vf vl vu ax ay az af al
                                       au wx wy wz wf wl wu pos_accuracy vel_accuracy navstat
                                       numsats posmode velmode orimode

at ``rate_hz`` (10 Hz by default, KITTI's synced rate), on every (imu_rate / rate_hz)-th IMU
epoch.  KITTI's conventions: lat, lon in degrees, angles in radians; the body frame is x
forward, y left, z up; roll positive left side up, pitch positive front down, yaw 0 east and
positive counter-clockwise (the z-y-x Euler angles of the FLU body in the local ENU); vf, vl and
af, al, au, wf, wl, wu are resolved in the local level frame turned by the yaw (parallel to the
Earth's surface).  Position, velocity and attitude are the truth (KITTI's OxTS solution is what
its users take as ground truth); accelerations and rates are the IMU's measurements (what a
filter fed with KITTI's OxTS files reads as its IMU).  ``docs/export.md`` has the details.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..nav import quaternion as quat
from ..nav.local_frame import attitude_flu_enu, frd_to_flu
from .errors import ExportError
from .source import windows

__all__ = ["FIELDS", "OPTIONS", "check", "write"]

OPTIONS: dict[str, Any] = {"rate_hz": 10.0}

#: The 30 fields of an OxTS packet file, in order, with KITTI's devkit descriptions.
FIELDS = {
    "lat": "latitude of the oxts-unit (deg)",
    "lon": "longitude of the oxts-unit (deg)",
    "alt": "altitude of the oxts-unit (m)",
    "roll": "roll angle (rad),    0 = level, positive = left side up,      range: -pi   .. +pi",
    "pitch": "pitch angle (rad),   0 = level, positive = front down,        range: -pi/2 .. +pi/2",
    "yaw": "heading (rad),       0 = east,  positive = counter clockwise, range: -pi   .. +pi",
    "vn": "velocity towards north (m/s)",
    "ve": "velocity towards east (m/s)",
    "vf": "forward velocity, i.e. parallel to earth-surface (m/s)",
    "vl": "leftward velocity, i.e. parallel to earth-surface (m/s)",
    "vu": "upward velocity, i.e. perpendicular to earth-surface (m/s)",
    "ax": "acceleration in x, i.e. in direction of vehicle front (m/s^2)",
    "ay": "acceleration in y, i.e. in direction of vehicle left (m/s^2)",
    "az": "acceleration in z, i.e. in direction of vehicle top (m/s^2)",
    "af": "forward acceleration (m/s^2)",
    "al": "leftward acceleration (m/s^2)",
    "au": "upward acceleration (m/s^2)",
    "wx": "angular rate around x (rad/s)",
    "wy": "angular rate around y (rad/s)",
    "wz": "angular rate around z (rad/s)",
    "wf": "angular rate around forward axis (rad/s)",
    "wl": "angular rate around leftward axis (rad/s)",
    "wu": "angular rate around upward axis (rad/s)",
    "pos_accuracy": "position accuracy (north/east in m)",
    "vel_accuracy": "velocity accuracy (north/east in m/s)",
    "navstat": "navigation status (see navstat_to_string)",
    "numsats": "number of satellites tracked by primary GPS receiver",
    "posmode": "position mode of primary GPS receiver (see gps_mode_to_string)",
    "velmode": "velocity mode of primary GPS receiver (see gps_mode_to_string)",
    "orimode": "orientation mode of primary GPS receiver (see gps_mode_to_string)",
}
_INTEGERS = ("navstat", "numsats", "posmode", "velmode", "orimode")

#: OxTS navigation status "locked" (the INS is initialised and running), as in KITTI's files.
NAVSTAT_LOCKED = 4
#: OxTS position/velocity mode of a fix, by the receiver's accuracy class; 0 is no fix.
GPS_MODE = {"standalone": 3, "sbas": 7, "rtk": 6}
GPS_MODE_NONE = 0
#: Satellites tracked: imusim does not model them; a nominal count with a fix, 0 without.
NUMSATS_FIX = 8
#: Orientation mode: a single antenna gives no GNSS attitude.
ORIMODE = 0


def check(source, options: Mapping[str, Any]) -> dict[str, Any]:
    opts = {**OPTIONS, **options}
    rate, imu_rate = opts["rate_hz"], source.imu_rate_hz
    ok = isinstance(rate, (int, float)) and not isinstance(rate, bool) and math.isfinite(rate)
    step = round(imu_rate / rate) if ok and rate > 0 else 0
    if step < 1 or step * float(rate) != imu_rate:
        raise ExportError(
            f"kitti rate_hz (--rate) {rate!r}: the OxTS epochs are IMU epochs, so the rate "
            f"must divide the IMU rate ({imu_rate:g} Hz) exactly, e.g. 10 (KITTI's synced data), "
            f"{imu_rate:g} or {imu_rate / 2:g}."
        )
    opts["step"] = step
    return opts


def _heading_frame(yaw, v_enu):
    """ENU vectors (n, 3) resolved in the level frame turned by ``yaw``: forward, left, up."""
    c, s = np.cos(yaw), np.sin(yaw)
    e, n, u = v_enu[:, 0], v_enu[:, 1], v_enu[:, 2]
    return np.stack([c * e + s * n, -s * e + c * n, u], axis=-1)


def _timestamps(ns: np.ndarray) -> bytes:
    text = np.datetime_as_string(ns.astype("datetime64[ns]"), unit="ns")
    return ("\n".join(np.char.replace(text, "T", " ").tolist()) + "\n").encode("ascii")


def write(source, work, opts: Mapping[str, Any], progress) -> dict[str, Any]:
    """Write the KITTI oxts folder ``work``; return the marker info."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    oxts = work / "oxts"
    data = oxts / "data"
    data.mkdir(parents=True)
    (oxts / "dataformat.txt").write_text(
        "".join(f"{f + ':':<14}{d}\n" for f, d in FIELDS.items()), encoding="utf-8"
    )
    gnss_cfg = source.config("gnss")
    fix_mode = GPS_MODE.get(gnss_cfg.preset, 3) if gnss_cfg is not None else GPS_MODE_NONE
    step = opts["step"]
    tables = {
        "imu": ["f_x", "f_y", "f_z", "w_x", "w_y", "w_z"],
        "truth": ["lat", "lon", "alt", "v_n", "v_e", "v_d", "q_w", "q_x", "q_y", "q_z"],
        "gnss": ["valid", "sigma_h", "sigma_vel"],
    }
    k0 = 0  # IMU epoch index of the window's first row
    index = 0  # the next packet's file number
    held = None  # the last GNSS epoch of the previous windows (sample and hold)
    options = pacsv.WriteOptions(include_header=False, delimiter=" ", quoting_style="none")
    with open(oxts / "timestamps.txt", "wb") as stamps_file:
        for win in windows(source, tables):
            m, tr = win["imu"], win["truth"]
            n = len(m["t"])
            keep = (k0 + np.arange(n)) % step == 0
            k0 += n
            progress.update(n)
            if not keep.any():
                continue
            t = m["t"][keep]
            q_enu = attitude_flu_enu(
                np.stack([tr[c][keep] for c in ("q_w", "q_x", "q_y", "q_z")], -1)
            )
            yaw, pitch, roll = quat.to_euler(q_enu)
            v_ned = np.stack([tr[c][keep] for c in ("v_n", "v_e", "v_d")], axis=-1)
            v_enu = np.stack([v_ned[:, 1], v_ned[:, 0], -v_ned[:, 2]], axis=-1)
            f_flu = frd_to_flu(np.stack([m[c][keep] for c in ("f_x", "f_y", "f_z")], axis=-1))
            w_flu = frd_to_flu(np.stack([m[c][keep] for c in ("w_x", "w_y", "w_z")], axis=-1))
            v_h = _heading_frame(yaw, v_enu)
            f_h = _heading_frame(yaw, quat.rotate(q_enu, f_flu))
            w_h = _heading_frame(yaw, quat.rotate(q_enu, w_flu))

            # The receiver's state at each packet: its latest epoch at or before it.
            g = win.get("gnss")
            if g is not None and held is not None:
                g = {c: np.concatenate([held[c], g[c]]) for c in held}
            valid, sig_h, sig_v = np.zeros(len(t), bool), np.zeros(len(t)), np.zeros(len(t))
            if g is not None and len(g["t"]):
                j = np.searchsorted(g["t"], t, side="right") - 1
                have = j >= 0  # no GNSS epoch yet (a receiver latency) reads as no fix
                j = np.maximum(j, 0)
                valid = have & g["valid"][j]
                sig_h = np.where(have, g["sigma_h"][j], 0.0)
                sig_v = np.where(have, g["sigma_vel"][j], 0.0)
                held = {c: a[-1:] for c, a in g.items()}
            mode = np.where(valid, fix_mode, GPS_MODE_NONE).astype(np.int64)

            cols = {
                "lat": np.degrees(tr["lat"][keep]),
                "lon": np.degrees(tr["lon"][keep]),
                "alt": tr["alt"][keep],
                "roll": roll,
                "pitch": pitch,
                "yaw": yaw,
                "vn": v_ned[:, 0],
                "ve": v_ned[:, 1],
                "vf": v_h[:, 0],
                "vl": v_h[:, 1],
                "vu": v_enu[:, 2],
                "ax": f_flu[:, 0],
                "ay": f_flu[:, 1],
                "az": f_flu[:, 2],
                "af": f_h[:, 0],
                "al": f_h[:, 1],
                "au": f_h[:, 2],
                "wx": w_flu[:, 0],
                "wy": w_flu[:, 1],
                "wz": w_flu[:, 2],
                "wf": w_h[:, 0],
                "wl": w_h[:, 1],
                "wu": w_h[:, 2],
                # North and east in one number: the horizontal RMS of the per-axis sigma.
                "pos_accuracy": math.sqrt(2.0) * sig_h,
                "vel_accuracy": math.sqrt(2.0) * sig_v,
                "navstat": np.full(len(t), NAVSTAT_LOCKED, dtype=np.int64),
                "numsats": np.where(valid, NUMSATS_FIX, 0).astype(np.int64),
                "posmode": mode,
                "velmode": mode,
                "orimode": np.full(len(t), ORIMODE, dtype=np.int64),
            }
            table = pa.Table.from_arrays([pa.array(cols[f]) for f in FIELDS], names=list(FIELDS))
            buf = io.BytesIO()
            pacsv.write_csv(table, buf, write_options=options)
            # One file per packet, as KITTI stores them: the file system needs one call each.
            for line in buf.getvalue().splitlines(keepends=True):
                (data / f"{index:010d}.txt").write_bytes(line)
                index += 1
            stamps_file.write(_timestamps(source.stamps_ns(t)))
    return {"rate_hz": opts["rate_hz"], "packets": index}
