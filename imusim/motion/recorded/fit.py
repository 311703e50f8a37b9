"""A recorded trajectory as the motion source: samples fitted by a quintic smoothing spline.

The samples (t, lat, lon, alt and optionally roll/pitch/yaw or a quaternion) are checked (time
increasing, no gap longer than ``max_gap_s``, no jump faster than ``max_speed_mps`` or
``max_rate_dps``, all finite), then fitted, per axis, by a quintic smoothing spline
(``scipy.interpolate.make_splrep``, k = 5) whose residual sum of squares is at most
N sigma^2 for the stated noise level sigma (``position_noise_m``, ``attitude_noise_deg``; 0
interpolates).  A quintic spline is C^4: velocity, acceleration, attitude and body rate are
continuous with continuous derivatives, so f and w are continuous and the ideal IMU is exact.
The fitted spline is the truth from then on, exact and windowable like the segments' truth.

Position is fitted as north, east and up offsets [m] in the tangent plane of the first sample,
n = (lat - lat0) R_M(lat0), e = (lon - lon0) R_N(lat0) cos(lat0); the truth maps them back
linearly (lat = lat0 + n / R_M(lat0), ...), so the spline's derivatives give the NED velocity
v_N = (R_M(lat) + h) lat', v_E = (R_N(lat) + h) cos(lat) lon', v_D = -h' and its derivative
exactly (with dR/dlat).  Attitude is fitted as z-y-x Euler angles (yaw unwrapped); the body rate
follows from the Euler rates.  Without a recorded attitude the vehicle's model derives one from
the fitted path (a car: yaw along the track, pitch along the slope; an aircraft: coordinated
bank atan(s psi' / g)).  Euler angles are singular at pitch +-90 deg: refused there.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from ...core.messages import ProfileError
from ...core.schema import Model, NonNegative, Positive
from ...core.userfiles import UserFileError, open_regular
from ...nav import earth
from ...nav import quaternion as quat
from ..kinematics import Motion, euler_body_rate, euler_rate_derivative
from .checks import Origin
from .read import (
    MAX_TRAJECTORY_BYTES,
    Located,
    RecordedFileError,
    read_euroc,
    read_kitti,
    read_table,
    table_samples,
)
from .read import validate as _validate

__all__ = [
    "Origin",
    "Recorded",
    "RecordedTrajectory",
    "format_fit_report",
    "load_recorded",
    "read_samples",
]

#: Spline degree: quintic, so that the second derivative of position (f) and the first of
#: attitude (w) are C^2.
_K = 5
_ANGLES = ("roll", "pitch", "yaw")
_QUAT = ("q_w", "q_x", "q_y", "q_z")


class Recorded(Model):
    """The ``trajectory:`` block: a recorded trajectory file and how to read and fit it."""

    file: str
    format: Literal["auto", "csv", "parquet", "imusim", "kitti", "euroc", "rosbag2"] = "auto"
    columns: dict[str, str] = Field(default_factory=dict)
    #: None (not said): the unit the file states for a column, else deg (format imusim: rad).
    #: A unit said here that the file contradicts is refused (imusim.motion.recorded.read).
    angle_unit: Literal["deg", "rad"] | None = None
    #: None (not said): the unit the file states for the time column, else s.
    time_unit: Literal["s", "ms", "us", "ns"] | None = None
    position_noise_m: NonNegative = 0.0
    attitude_noise_deg: NonNegative = 0.0
    max_gap_s: Positive = 1.0
    max_speed_mps: Positive = 1000.0
    max_rate_dps: Positive = 3600.0
    origin: Origin | None = None


def _fail(source, path, message):
    # The profile names the file and turns this into its one-paragraph ProfileError.
    raise RecordedFileError(message, key=path)


def _kitti(folder: Path):
    """KITTI raw OxTS folder: oxts/timestamps.txt and oxts/data/*.txt (lat lon alt roll pitch yaw
    first).  KITTI: roll positive left side up, pitch positive front down, yaw from east
    counter-clockwise; converted to NED z-y-x angles.  Returns ``(samples, located)``."""
    root = folder / "oxts" if (folder / "oxts").is_dir() else folder
    ns, d, where = read_kitti(root)
    samples = {
        # Integer nanoseconds divided (not multiplied by 1e-9, which is inexact): k / rate.
        "t": ns / 1e9,
        "lat": np.radians(d[:, 0]),
        "lon": np.radians(d[:, 1]),
        "alt": d[:, 2],
        "roll": d[:, 3],
        "pitch": -d[:, 4],
        "yaw": 0.5 * math.pi - d[:, 5],
    }
    return samples, where


def _euroc(path: Path, origin: Origin | None, source):
    """EuRoC state_groundtruth_estimate0/data.csv: ns timestamps, p_RS_R [m], q_RS (w, x, y, z).

    R is east-north-up on the tangent plane at ``origin`` (or, for imusim's own export, at the
    origin its ``sensor.yaml`` records) and S is the sensor's frame, x forward, y left, z up;
    both are converted exactly to geodetic coordinates and q_b^n of an FRD body
    (:class:`imusim.nav.local_frame.LocalFrame`, the definition the export writes with).
    Returns ``(samples, located)``.
    """
    from ...nav.local_frame import LocalFrame
    from .euroc import find_ground_truth, recorded_origin

    folder, path = path, find_ground_truth(path)
    if path is None:
        _fail(source, "trajectory.file", _not_a_trajectory_folder(folder, "euroc"))
    if origin is None:
        recorded = recorded_origin(path)
        try:
            origin = None if recorded is None else Origin.model_validate(recorded)
        except ValueError:
            origin = None  # an unreadable record is no origin: asked for below
    if origin is None:
        _fail(
            source,
            "trajectory.origin",
            "a EuRoC ground truth needs an origin (lat_deg, lon_deg, alt_m): the geodetic point "
            "where its R frame's axes point east, north and up",
        )
    # Nanoseconds since 1970 (~1.4e18) lose 256 ns in float64: difference them as integers,
    # and divide (k / rate exactly) rather than multiply by the inexact 1e-9.
    d, ns, where = read_euroc(path)
    frame = LocalFrame(math.radians(origin.lat_deg), math.radians(origin.lon_deg), origin.alt_m)
    lat, lon, alt = frame.geodetic(d[:, 1:4])
    q = frame.attitude_to_ned(lat, lon, d[:, 4:8])
    return {
        "t": (ns - ns[0]) / 1e9,
        "lat": lat,
        "lon": lon,
        "alt": alt,
        **{k: q[:, i] for i, k in enumerate(_QUAT)},
    }, where


def _path(spec: Recorded, base: Path | None) -> Path:
    """The file the profile names; a relative one is in the profile's folder ``base``."""
    path = Path(spec.file)
    return base / path if base is not None and not path.is_absolute() else path


def _read(spec: Recorded, base: Path | None, source="<profile>"):
    """``(samples, located)`` of the file ``spec`` names; raises :class:`RecordedFileError`.

    The format is what the profile says; ``auto`` recognises a folder by its layout (KITTI,
    EuRoC, rosbag2, an imusim dataset) and a file as Parquet, a EuRoC ground truth or CSV by its
    content (:func:`_detect_format`).  Which columns and units are used is the profile's or the
    file's, never a guess from the column names (:func:`imusim.motion.recorded.read.table_samples`).
    """
    path = _path(spec, base)
    fmt = spec.format
    try:
        is_dir, exists = path.is_dir(), path.exists() or path.is_symlink()
        if exists and fmt == "auto":
            fmt = _detect_format(path, source)
    except OSError as exc:
        raise RecordedFileError(f"cannot be looked at ({exc.strerror or exc})", path) from None
    if not exists:
        raise RecordedFileError("no such file or folder", path)
    if fmt in ("kitti", "euroc", "rosbag2"):
        _fixed_layout(spec, fmt)
    if fmt == "kitti":
        return _kitti(path)
    if fmt == "euroc":
        return _euroc(path, spec.origin, source)
    if fmt == "rosbag2":
        from .bag import read_bag

        samples = read_bag(path, spec.origin, source)
        rows = np.arange(1, len(samples["t"]) + 1)
        return samples, Located(path, "message", rows)
    if fmt == "imusim" and is_dir:
        path = path / "truth.parquet"
    elif is_dir:
        raise RecordedFileError(_not_a_trajectory_folder(path, fmt), path)
    return table_samples(read_table(path, fmt), spec, fmt)


def _fixed_layout(spec: Recorded, fmt: str):
    """KITTI and EuRoC files have fixed columns and units: a mapping or unit said for them would
    be ignored, so it is refused rather than silently overruled."""
    said = {
        "columns": bool(spec.columns),
        "angle_unit": spec.angle_unit is not None,
        "time_unit": spec.time_unit is not None,
    }
    for key, given in said.items():
        if given:
            raise RecordedFileError(
                f"format {fmt} has fixed columns and units (KITTI: lat, lon [deg], angles "
                f"[rad], stamps; EuRoC: ns stamps, p [m], q): remove {key}",
                key=f"trajectory.{key}",
            )


_FOLDER_FORMATS = (
    "a KITTI drive (oxts/timestamps.txt and oxts/data/), a EuRoC folder "
    "(mav0/state_groundtruth_estimate0/data.csv), a rosbag2 folder (metadata.yaml) or an imusim "
    "dataset (truth.parquet)"
)


def _not_a_trajectory_folder(path: Path, fmt) -> str:
    return (
        f"is a folder, and not one a {fmt} trajectory is read from; a folder must be "
        f"{_FOLDER_FORMATS}, and a csv or parquet trajectory is a file"
    )


def _detect_format(path: Path, source) -> str:
    """``format: auto``: a folder by its layout, a file by its suffix (a EuRoC ground truth CSV
    by its header); the formats ``_table`` reads are left to it."""
    from .euroc import find_ground_truth

    if path.is_dir():
        if (path / "oxts").is_dir() or (path / "timestamps.txt").is_file():
            return "kitti"
        if find_ground_truth(path) is not None:
            return "euroc"
        if (path / "metadata.yaml").is_file():
            return "rosbag2"
        if (path / "truth.parquet").is_file():
            return "imusim"
        raise RecordedFileError(
            f"is a folder that holds no trajectory imusim recognises; give {_FOLDER_FORMATS}, "
            "or a csv or parquet file, or say which with format:",
            path,
        )
    try:
        # Only the head is read, of a regular file only (a FIFO would block here).
        with open_regular(path, MAX_TRAJECTORY_BYTES) as fh:
            head = fh.read(4096)
    except UserFileError:
        return "auto"  # read_table says what is wrong with it
    return "euroc" if head.startswith(b"#timestamp") and b"p_RS_R_x" in head else "auto"


def read_samples(spec: Recorded, source="<profile>", base: Path | None = None):
    """The samples of a recorded trajectory, in imusim units: t [s from the first sample],
    lat, lon [rad], alt [m], and roll/pitch/yaw [rad] or q_w..q_z (q_b^n), if recorded.

    Raises a one-paragraph :class:`ProfileError` for a file that cannot be read; the samples
    are not yet checked (:func:`load_recorded` checks them).
    """
    try:
        with np.errstate(all="ignore"):  # see load_recorded
            return _read(spec, base, source)[0]
    except RecordedFileError as exc:
        raise exc.profile_error(source, _path(spec, base)) from None


def _attitude_quaternions(samples):
    if all(k in samples for k in _QUAT):
        return quat.normalize(np.stack([samples[k] for k in _QUAT], -1))
    if all(k in samples for k in _ANGLES):
        return quat.from_euler(samples["yaw"], samples["pitch"], samples["roll"])
    return None


def _fit(t, y, sigma):
    """Quintic smoothing spline with residual sum of squares <= N sigma^2 (0: interpolate)."""
    from scipy.interpolate import make_splrep  # scipy only when a recording is fitted

    return make_splrep(t, y, k=_K, s=len(t) * sigma**2)


class RecordedTrajectory:
    """A trajectory whose truth is the smoothing spline of recorded samples.

    It has the interface of :class:`imusim.motion.flown.Trajectory` (``motion``, ``position``,
    ``velocity``, ``breakpoints``, ``duration``, ``epoch_times``, ``n_epochs``, ``truncated``),
    and ``fit_report``, the residuals of the fit (a dict for the manifest).
    """

    def __init__(self, samples, vehicle, sigma_pos, sigma_att, gravity_constant=None):
        self.vehicle = vehicle
        self.gravity_constant = gravity_constant
        t = np.asarray(samples["t"], float)
        lat, lon, alt = samples["lat"], samples["lon"], samples["alt"]
        self.lat0, self.lon0, self.alt0 = float(lat[0]), float(lon[0]), float(alt[0])
        R_M0, R_N0 = (float(r) for r in earth.radii(self.lat0))
        self._sn = R_M0
        self._se = R_N0 * math.cos(self.lat0)
        n = (lat - self.lat0) * self._sn
        e = np.unwrap(lon - self.lon0) * self._se
        self._pos = [_fit(t, y, sigma_pos) for y in (n, e, alt - self.alt0)]
        self.duration = float(t[-1])
        q = _attitude_quaternions(samples)
        self.attitude_recorded = q is not None
        if q is None:
            yaw, pitch, roll = self._model_attitude(t)
        else:
            yaw, pitch, roll = quat.to_euler(q)
            if np.any(np.abs(pitch) > math.radians(85.0)):
                i = int(np.nonzero(np.abs(pitch) > math.radians(85.0))[0][0])
                raise ValueError(f"row {i}: pitch beyond +-85 deg (Euler angles are singular)")
            yaw = np.unwrap(yaw)
        self._att = [_fit(t, y, sigma_att) for y in (yaw, pitch, roll)]
        knots = np.unique(np.concatenate([s.t for s in self._pos + self._att]))
        self.breakpoints = knots[(knots >= 0.0) & (knots <= self.duration)]
        self.segment_starts = np.array([0.0])
        self.fit_report = self._report(t, n, e, alt, q, sigma_pos, sigma_att)

    def _model_attitude(self, t):
        """Yaw along the track and pitch along the slope (car), plus bank (aircraft), sampled at
        the sample times from the fitted path; held through stops (speed below 0.5 m/s)."""
        vn, ve, vd = (s(t, 1) for s in self._pos)
        vd = -vd
        vh = np.hypot(vn, ve)
        moving = vh > 0.5
        if not np.any(moving):
            z = np.zeros_like(t)
            return z, z.copy(), z.copy()
        idx = np.maximum.accumulate(np.where(moving, np.arange(len(t)), 0))
        first = int(np.argmax(moving))
        idx[:first] = first
        yaw = np.unwrap(np.arctan2(ve, vn)[idx])
        pitch = np.arctan2(-vd, vh)[idx]
        roll = np.zeros_like(t)
        if self.vehicle == "aircraft":
            an, ae = (s(t, 2) for s in self._pos[:2])
            psid = np.where(moving, (vn * ae - ve * an) / np.maximum(vh, 0.5) ** 2, 0.0)
            roll = np.arctan(vh * psid / earth.G0)
        return yaw, pitch, roll

    def _report(self, t, n, e, alt, q, sigma_pos, sigma_att):
        dp = np.stack(
            [self._pos[0](t) - n, self._pos[1](t) - e, self._pos[2](t) - (alt - self.alt0)], -1
        )
        rp = np.linalg.norm(dp, axis=-1)
        report = {
            "samples": int(len(t)),
            "spline_degree": _K,
            "position_noise_m": float(sigma_pos),
            "attitude_noise_rad": float(sigma_att),
            "position_rms_m": float(np.sqrt(np.mean(rp**2))),
            "position_max_m": float(np.max(rp)),
            "attitude_recorded": bool(q is not None),
        }
        if q is not None:
            ra = quat.angle_between(q, self._quat(t))
            report["attitude_rms_rad"] = float(np.sqrt(np.mean(ra**2)))
            report["attitude_max_rad"] = float(np.max(ra))
        return report

    def _quat(self, t):
        yaw, pitch, roll = (s(t) for s in self._att)
        return quat.from_euler(yaw, pitch, roll)

    def position(self, t):
        """Geodetic latitude, longitude [rad] and ellipsoidal height [m] at times t [s]."""
        t = np.asarray(t, float)
        n, e, u = (s(t) for s in self._pos)
        return self.lat0 + n / self._sn, quat.wrap_pi(self.lon0 + e / self._se), self.alt0 + u

    def _velocity(self, t):
        t = np.asarray(t, float)
        n, e, u = (s(t) for s in self._pos)
        nd, ed, ud = (s(t, 1) for s in self._pos)
        lat, h = self.lat0 + n / self._sn, self.alt0 + u
        R_M, R_N = earth.radii(lat)
        latd, lond = nd / self._sn, ed / self._se
        v = np.stack([(R_M + h) * latd, (R_N + h) * np.cos(lat) * lond, -ud], -1)
        return v, (t, lat, h, latd, lond, ud, R_M, R_N)

    def velocity(self, t):
        """NED velocity [m/s], shape (n, 3)."""
        return self._velocity(t)[0]

    def motion(self, t) -> Motion:
        """Velocity, its derivative, attitude and body rate at times t [s] (see module doc)."""
        v, (t, lat, h, latd, lond, ud, R_M, R_N) = self._velocity(t)
        ndd, edd, udd = (s(t, 2) for s in self._pos)
        latdd, londd = ndd / self._sn, edd / self._se
        dRM, dRN = earth.radii_derivatives(lat)
        cl, sl = np.cos(lat), np.sin(lat)
        a = np.stack(
            [
                (dRM * latd + ud) * latd + (R_M + h) * latdd,
                (dRN * latd + ud) * cl * lond
                - (R_N + h) * sl * latd * lond
                + (R_N + h) * cl * londd,
                -udd,
            ],
            -1,
        )
        yaw, pitch, roll = (s(t) for s in self._att)
        yd, pd, rd = (s(t, 1) for s in self._att)
        cr, sr = np.cos(roll), np.sin(roll)
        cp, sp = np.cos(pitch), np.sin(pitch)
        w = euler_body_rate(yd, pd, rd, cp, sp, cr, sr)
        q = quat.from_euler(yaw, pitch, roll)
        return Motion(v, a, q, w, quat.wrap_pi(yaw), pitch, roll)

    def angular_acceleration(self, t):
        """Angular acceleration d w_nb^b / dt [rad/s^2], shape (n, 3), in body axes.

        The derivative of :meth:`motion`'s body rate from the Euler splines' first two
        derivatives (the quintic is C^4, so it is continuous); used by body-axis vibration.

        Parameters
        ----------
        t : ndarray (n,)
            Times [s].
        """
        t = np.asarray(t, float)
        yaw_d, pitch_d, roll_d = (s(t, 1) for s in self._att)
        yaw_dd, pitch_dd, roll_dd = (s(t, 2) for s in self._att)
        pitch, roll = self._att[1](t), self._att[2](t)
        return euler_rate_derivative(yaw_d, yaw_dd, pitch, pitch_d, pitch_dd, roll, roll_d, roll_dd)

    def epoch_times(self, rate_hz):
        """IMU epochs t_k = k / rate for k = 0 ... floor(duration * rate) [s]."""
        n = int(math.floor(self.duration * rate_hz + 1e-9))
        return np.arange(n + 1) / rate_hz

    def n_epochs(self, rate_hz):
        """Number of IMU epochs (rows) at ``rate_hz``."""
        return int(math.floor(self.duration * rate_hz + 1e-9)) + 1

    def truncated(self, duration_s: float):
        """The same motion, ending at ``duration_s`` (or where it ends, if sooner)."""
        import copy

        out = copy.copy(self)
        out.duration = min(self.duration, float(duration_s))
        return out


def format_fit_report(report) -> str:
    """One line for the console: the fit's residuals."""
    text = (
        f"recorded trajectory: {report['samples']} samples, quintic spline; position residual "
        f"RMS {report['position_rms_m']:.3g} m, max {report['position_max_m']:.3g} m"
    )
    if "attitude_rms_rad" in report:
        text += (
            f"; attitude residual RMS {math.degrees(report['attitude_rms_rad']):.3g} deg, max "
            f"{math.degrees(report['attitude_max_rad']):.3g} deg"
        )
    return text


def load_recorded(
    spec: Recorded, vehicle: str, source="<profile>", base=None, gravity_constant=None
) -> RecordedTrajectory:
    """Read, check and fit a recorded trajectory (raises a one-paragraph ProfileError)."""
    try:
        # A huge but finite value (1e308) may overflow in a format's conversion: the result is
        # inf or nan, which the validation refuses at its line, instead of a numpy warning.
        with np.errstate(all="ignore"):
            samples, where = _read(spec, base, source)
            _validate(samples, spec, where)
    except RecordedFileError as exc:
        raise exc.profile_error(source, _path(spec, base)) from None
    try:
        return RecordedTrajectory(
            samples,
            vehicle,
            spec.position_noise_m,
            math.radians(spec.attitude_noise_deg),
            gravity_constant,
        )
    except ValueError as exc:
        raise ProfileError(source, "trajectory.file", str(exc)) from None
