"""The one check of a recorded trajectory's samples, and the error that names their place.

:mod:`imusim.motion.recorded.read` parses a user's file into samples in imusim units, each with its
1-based line or row (:class:`Located`); :func:`validate` then refuses samples that are no
trajectory, the same way for every format, and :class:`RecordedFileError` carries what is
wrong, the file, the place and the key until the profile words it as its one-paragraph
:class:`imusim.core.messages.ProfileError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import Field

from ...core.messages import ProfileError
from ...core.schema import Model, Real
from ...nav import quaternion as quat
from ..vehicles import ALT_RANGE_M, LAT_LIMIT_DEG, MAX_DURATION_S

__all__ = ["Located", "RecordedFileError", "validate"]

#: Smallest number of samples: a quintic spline needs six.
MIN_SAMPLES = 6
#: Largest |1 - |q|| of a recorded quaternion; a file's rounding to 6 digits is 1e-6.
QUAT_NORM_TOL = 1e-3
#: Longitude range [deg]: both the -180..180 and the 0..360 conventions.
LON_RANGE_DEG = (-180.0, 360.0)
#: Largest |roll| and |yaw| [rad]: roll within one turn; yaw unwrapped over up to ~1600 turns.
ROLL_LIMIT_RAD = 2 * math.pi
YAW_LIMIT_RAD = 1e4
#: Largest |pitch| [deg]: z-y-x Euler angles are singular at 90 deg.
PITCH_LIMIT_DEG = 85.0

ANGLES = ("roll", "pitch", "yaw")
QUAT = ("q_w", "q_x", "q_y", "q_z")


class Origin(Model):
    """Geodetic origin of a local (EuRoC) frame, taken as east-north-up there."""

    lat_deg: Real = Field(description="latitude [deg]")
    lon_deg: Real = Field(description="longitude [deg]")
    alt_m: Real = Field(0.0, description="ellipsoidal height [m]")


class RecordedFileError(ValueError):
    """A recorded trajectory file that cannot be used: what is wrong, where, and which key.

    Parameters
    ----------
    message : str
        What is wrong and what is allowed, in words.
    file : Path, optional
        The file (inside a KITTI or EuRoC folder: the file itself) that is wrong.
    where : str, optional
        Where in it, as the user sees it (``"line 9"``, ``"row 8"``).
    key : str
        The profile key the user changes to fix it (``trajectory.file`` unless a mapping,
        unit or origin is at fault).
    """

    def __init__(self, message, file=None, where=None, key="trajectory.file"):
        self.message, self.file, self.where, self.key = str(message), file, where, key
        super().__init__(self.text())

    def text(self) -> str:
        """``"<file>: <where>: <message>"`` (the parts that are known)."""
        head = ": ".join(str(p) for p in (self.file, self.where) if p is not None)
        return f"{head}: {self.message}" if head else self.message

    def profile_error(self, source, file=None) -> ProfileError:
        """The one-paragraph profile error of this problem (``file``: the one the profile names,
        shown when the problem has none of its own)."""
        if self.file is None and file is not None:
            self.file = file
        return ProfileError(source, self.key, " ".join(self.text().split()))


@dataclass
class Located:
    """Where each sample is in the user's file: ``label`` (``line``, ``row``) and its number."""

    file: Path
    label: str
    numbers: np.ndarray
    names: list[str] | None = None
    #: How the angles were read, for a range error (a CSV in radians read as degrees).
    angles: str = ""

    def at(self, i: int) -> str:
        """Where sample ``i`` (0-based) is, as the user finds it."""
        text = f"{self.label} {int(self.numbers[i])}"
        return f"{text} ({self.names[i]})" if self.names is not None else text

    def error(self, i, message, key="trajectory.file") -> RecordedFileError:
        return RecordedFileError(message, self.file, self.at(i), key)


def validate(samples, spec, where: Located):
    """Refuse samples that are no trajectory, naming the line or row of the first bad one.

    Checks, in order: the same number of samples in every column and at least
    :data:`MIN_SAMPLES`; every value finite; time strictly increasing, the run at most
    ``MAX_DURATION_S``; latitude within +-``LAT_LIMIT_DEG``, longitude within
    ``LON_RANGE_DEG``, altitude within ``ALT_RANGE_M``; quaternions of norm 1 within
    ``QUAT_NORM_TOL`` (then normalized); roll, pitch, yaw within their limits; no gap longer
    than ``max_gap_s``; no position or attitude jump faster than ``max_speed_mps`` /
    ``max_rate_dps``.
    """
    t = samples["t"]
    n = len(t)
    for name, col in samples.items():
        if np.shape(col) != (n,):
            raise RecordedFileError(f"{name} has {np.size(col)} values but t has {n}", where.file)
    if n < MIN_SAMPLES:
        raise RecordedFileError(
            f"{n} samples; a quintic spline needs at least {MIN_SAMPLES}", where.file
        )
    for name, col in samples.items():
        bad = np.nonzero(~np.isfinite(col))[0]
        if bad.size:
            raise where.error(int(bad[0]), f"{name} is not a finite number ({col[bad[0]]})")
    dt = np.diff(t)
    bad = np.nonzero(~(dt > 0.0))[0]
    if bad.size:
        i = int(bad[0]) + 1
        raise where.error(
            i, f"time goes backwards or repeats (t = {t[i]:.9g} s after {t[i - 1]:.9g} s)"
        )
    if t[-1] > MAX_DURATION_S:
        i = int(np.searchsorted(t, MAX_DURATION_S, side="right"))
        raise where.error(
            i, f"t = {t[i]:.6g} s from the first sample; a run lasts at most {MAX_DURATION_S:g} s"
        )
    _ranges(samples, spec, where)
    bad = np.nonzero(dt > spec.max_gap_s)[0]
    if bad.size:
        i = int(bad[0]) + 1
        raise where.error(
            i,
            f"a gap of {dt[i - 1]:.6g} s (t = {t[i - 1]:.9g} -> {t[i]:.9g} s) is longer than "
            f"max_gap_s = {spec.max_gap_s:g} s",
        )
    _jumps(samples, spec, where, dt)


def first_index(mask):
    """The index of the first True of ``mask``, or None."""
    bad = np.nonzero(mask)[0]
    return int(bad[0]) if bad.size else None


def _ranges(samples, spec, where):
    hint = f" ({where.angles})" if where.angles else ""
    lat, lon, alt = samples["lat"], samples["lon"], samples["alt"]
    i = first_index(np.abs(lat) > math.radians(LAT_LIMIT_DEG))
    if i is not None:
        what = "is no latitude" if abs(lat[i]) > math.pi / 2 else "is too near a pole"
        raise where.error(
            i,
            f"latitude {math.degrees(lat[i]):.6g} deg {what}: allowed within "
            f"+-{LAT_LIMIT_DEG:g} deg{hint}",
        )
    lo, hi = (math.radians(x) for x in LON_RANGE_DEG)
    i = first_index((lon < lo) | (lon > hi))
    if i is not None:
        raise where.error(
            i,
            f"longitude {math.degrees(lon[i]):.6g} deg is outside [{LON_RANGE_DEG[0]:g}, "
            f"{LON_RANGE_DEG[1]:g}] deg{hint}",
        )
    i = first_index((alt < ALT_RANGE_M[0]) | (alt > ALT_RANGE_M[1]))
    if i is not None:
        raise where.error(
            i,
            f"altitude {alt[i]:.6g} m is outside [{ALT_RANGE_M[0]:g}, {ALT_RANGE_M[1]:g}] m "
            "(ellipsoidal height)",
        )
    if all(k in samples for k in QUAT):
        q = np.stack([samples[k] for k in QUAT], -1)
        norm = np.linalg.norm(q, axis=-1)
        i = first_index(~(np.abs(norm - 1.0) <= QUAT_NORM_TOL))
        if i is not None:
            raise where.error(
                i,
                f"the quaternion (q_w, q_x, q_y, q_z) has norm {norm[i]:.6g}; a rotation is a "
                f"unit quaternion (norm 1 within {QUAT_NORM_TOL:g})",
            )
        pitch = quat.to_euler(q / norm[:, None])[1]
    elif all(k in samples for k in ANGLES):
        for name, limit in (("roll", ROLL_LIMIT_RAD), ("yaw", YAW_LIMIT_RAD)):
            i = first_index(np.abs(samples[name]) > limit)
            if i is not None:
                raise where.error(
                    i,
                    f"{name} {samples[name][i]:.6g} rad is beyond +-{limit:.6g} rad{hint}",
                )
        pitch = samples["pitch"]
    else:
        return
    i = first_index(np.abs(pitch) > math.radians(PITCH_LIMIT_DEG))
    if i is not None:
        raise where.error(
            i,
            f"pitch {math.degrees(pitch[i]):.6g} deg is beyond +-{PITCH_LIMIT_DEG:g} deg "
            "(z-y-x Euler angles are singular at 90 deg)",
        )


def _jumps(samples, spec, where, dt):
    from ...nav import earth

    lat = samples["lat"]
    R_M, R_N = earth.radii(lat[:-1])
    step = np.hypot(
        np.diff(lat) * R_M,
        (np.remainder(np.diff(samples["lon"]) + math.pi, 2 * math.pi) - math.pi)
        * R_N
        * np.cos(lat[:-1]),
    )
    step = np.hypot(step, np.diff(samples["alt"]))
    i = first_index(step > spec.max_speed_mps * dt)
    if i is not None:
        raise where.error(
            i + 1,
            f"the position jumps {step[i]:.6g} m in {dt[i]:.6g} s (faster than max_speed_mps "
            f"= {spec.max_speed_mps:g} m/s)",
        )
    if all(k in samples for k in QUAT):
        q = quat.normalize(np.stack([samples[k] for k in QUAT], -1))
    elif all(k in samples for k in ANGLES):
        q = quat.from_euler(samples["yaw"], samples["pitch"], samples["roll"])
    else:
        return
    turn = quat.angle_between(q[:-1], q[1:])
    i = first_index(turn > math.radians(spec.max_rate_dps) * dt)
    if i is not None:
        raise where.error(
            i + 1,
            f"the attitude jumps {math.degrees(turn[i]):.6g} deg in {dt[i]:.6g} s (faster than "
            f"max_rate_dps = {spec.max_rate_dps:g} deg/s)",
        )
