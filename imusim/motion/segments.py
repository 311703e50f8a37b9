"""The segments of a profile: the pydantic model of each kind and its rules (``docs/profiles.md``).

A segment is a mapping with one key, its kind (``hold``, ``straight``, ``accelerate``, ``turn``,
``climb``, ``rotate``, and for a static platform the classic strapdown test motions ``spin``,
``coning``, ``sculling``), holding its parameters.  Checks that need the running state of the
motion (speed, altitude) belong to the trajectory builder (:mod:`imusim.motion.builder`); the
vehicles, the start state and the limits of a run are in :mod:`imusim.motion.vehicles`.  Angles
are in degrees, times in seconds, rates in deg/s, speeds in m/s, accelerations in m/s^2, as the
keys' names say.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, ClassVar, Union

from pydantic import (
    BeforeValidator,
    Discriminator,
    Field,
    PlainSerializer,
    PlainValidator,
    Tag,
    model_validator,
)

from ..core.messages import closest, describe, num, with_choices
from ..core.schema import Model, NonZero, Positive, Real, exactly_one, issues
from .vehicles import LAT_LIMIT_DEG, Altitude, Duration, Speed, bounded

__all__ = [
    "DEFAULT_RAMP_S",
    "MAX_PATH_ANGLE_DEG",
    "SEGMENT_KINDS",
    "SEGMENT_TYPES",
    "VEHICLE_SEGMENTS",
    "Accelerate",
    "Climb",
    "Coning",
    "Hold",
    "Rotate",
    "Sculling",
    "Segment",
    "Spin",
    "Straight",
    "Turn",
    "Waypoint",
    "Waypoints",
]

SEGMENT_KINDS = (
    "hold",
    "straight",
    "accelerate",
    "turn",
    "climb",
    "rotate",
    "spin",
    "coning",
    "sculling",
    "waypoints",
)
_MOVING_SEGMENTS = ("hold", "straight", "accelerate", "turn", "climb", "waypoints")
VEHICLE_SEGMENTS: dict[str, tuple[str, ...]] = {
    "car": _MOVING_SEGMENTS,
    "aircraft": _MOVING_SEGMENTS,
    "static": ("hold", "rotate", "spin", "coning", "sculling"),
}
# Default ramp-in/ramp-out time [s] of the rate or acceleration, per vehicle and segment kind.
DEFAULT_RAMP_S: dict[str, dict[str, float]] = {
    "car": {"accelerate": 1.0, "turn": 1.5, "climb": 3.0},
    "aircraft": {"accelerate": 2.0, "turn": 4.0, "climb": 5.0},
    "static": {"rotate": 0.5, "spin": 0.5, "coning": 1.0, "sculling": 1.0},
}
_AXES = {
    "x": (1.0, 0.0, 0.0),
    "y": (0.0, 1.0, 0.0),
    "z": (0.0, 0.0, 1.0),
    "-x": (-1.0, 0.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
    "-z": (0.0, 0.0, -1.0),
}
#: Steepest climb or descent [deg] of a car's road or an aircraft's flight path.
MAX_PATH_ANGLE_DEG = 60.0
#: Largest angle of one turn or rotation [deg]: 100 full turns.
MAX_SEGMENT_ANGLE_DEG = 36_000.0


_SegmentAngle = Annotated[NonZero, bounded(MAX_SEGMENT_ANGLE_DEG, "deg", "100 full turns")]


def _ramp_fits(model) -> tuple[tuple, str] | None:
    """The problem when an explicit ramp in and out does not fit in the segment's duration_s.

    The builder would otherwise shorten the ramps to half the duration while the manifest kept
    the value given; a default ramp is filled in at most half the duration instead
    (:mod:`imusim.profile.model`).
    """
    ramp, duration = model.ramp_s, model.duration_s
    if ramp is None or duration is None or 2.0 * ramp <= duration:
        return None
    return (
        ("ramp_s",),
        f"a ramp in and a ramp out of {num(ramp)} s each do not fit in duration_s "
        f"{num(duration)} s: must be at most {num(duration / 2.0)} s (half the duration), "
        f"got {num(ramp)}",
    )


# --------------------------------------------------------------------------------------------------
# Segments


class _Segment(Model):
    kind: ClassVar[str] = ""

    def resolved(self) -> dict:
        """The segment in the YAML's one-key form, absent alternatives left out."""
        return {self.kind: self.model_dump(mode="json", exclude_none=True)}


class Hold(_Segment):
    """Stand still (speed 0) for a time."""

    kind: ClassVar[str] = "hold"
    duration_s: Duration


class Straight(_Segment):
    """Keep speed, heading and altitude for a time or a distance."""

    kind: ClassVar[str] = "straight"
    duration_s: Duration | None = None
    distance_m: Positive | None = None

    @model_validator(mode="after")
    def _alternatives(self):
        problem = exactly_one(self, ("duration_s", "distance_m"))
        if problem:
            raise issues(problem)
        return self


class Accelerate(_Segment):
    """Change speed along the path to ``to_speed_mps``."""

    kind: ClassVar[str] = "accelerate"
    to_speed_mps: Speed
    accel_mps2: Positive | None = None
    duration_s: Duration | None = None
    ramp_s: Duration | None = None

    @model_validator(mode="after")
    def _alternatives(self):
        problems = [
            p for p in (exactly_one(self, ("accel_mps2", "duration_s")), _ramp_fits(self)) if p
        ]
        if problems:
            raise issues(*problems)
        return self


class Turn(_Segment):
    """Change heading by ``angle_deg`` (+ = right, clockwise seen from above) at constant speed."""

    kind: ClassVar[str] = "turn"
    angle_deg: _SegmentAngle
    rate_dps: Positive | None = None
    duration_s: Duration | None = None
    radius_m: Positive | None = None
    ramp_s: Duration | None = None

    @model_validator(mode="after")
    def _alternatives(self):
        alternatives = exactly_one(self, ("rate_dps", "duration_s", "radius_m"))
        problems = [p for p in (alternatives, _ramp_fits(self)) if p]
        if problems:
            raise issues(*problems)
        return self


class Climb(_Segment):
    """Change altitude, either to ``to_alt_m`` or for ``duration_s``; ends level."""

    kind: ClassVar[str] = "climb"
    to_alt_m: Altitude | None = None
    duration_s: Duration | None = None
    rate_mps: Real | None = None
    angle_deg: Real | None = None
    ramp_s: Duration | None = None

    @model_validator(mode="after")
    def _alternatives(self):
        problems = [
            p
            for p in (
                exactly_one(self, ("to_alt_m", "duration_s")),
                exactly_one(self, ("rate_mps", "angle_deg")),
            )
            if p
        ]
        if not problems:
            name = "rate_mps" if self.rate_mps is not None else "angle_deg"
            value = getattr(self, name)
            if self.to_alt_m is not None and value <= 0:
                problems.append(
                    (
                        (name,),
                        f"with to_alt_m, {name} is a magnitude (the target gives the sign): "
                        f"must be > 0, got {num(value)}",
                    )
                )
            elif value == 0:
                problems.append(
                    ((name,), "with duration_s, must be nonzero (negative = descend), got 0")
                )
            if name == "angle_deg" and abs(value) >= MAX_PATH_ANGLE_DEG:
                problems.append(
                    (
                        (name,),
                        f"the climb angle must be within (-60, 60) deg, got {num(value)}",
                    )
                )
        ramp = _ramp_fits(self)
        if ramp:
            problems.append(ramp)
        if problems:
            raise issues(*problems)
        return self


def _axis_value(v: Any):
    """A body axis: one of the names in ``_AXES`` or a finite nonzero 3-vector (kept as given)."""
    allowed = "one of x, y, z, -x, -y, -z or a list of 3 numbers"
    if isinstance(v, str):
        if v in _AXES:
            return v
        raise ValueError(f"must be {allowed}, got {v!r}{closest(v, _AXES)}")
    if isinstance(v, (list, tuple)):
        if len(v) != 3 or not all(
            isinstance(c, (int, float)) and not isinstance(c, bool) for c in v
        ):
            raise ValueError(f"must be {allowed}, got a list of {len(v)} item(s)")
        comps = tuple(float(c) for c in v)
        norm = math.hypot(*comps)
        if not all(math.isfinite(c) for c in comps) or not math.isfinite(norm) or norm == 0:
            raise ValueError(f"must be a finite nonzero vector, got {list(comps)}")
        return comps
    raise ValueError(f"must be {allowed}, got {describe(v)}")


def _axis_out(v):
    return v if isinstance(v, str) else [float(c) for c in v]


#: A body axis as a profile gives it: a name (x, -y...) or a finite nonzero 3-vector, kept as
#: given and written back in the same form.
BodyAxis = Annotated[
    str | tuple[float, float, float], PlainValidator(_axis_value), PlainSerializer(_axis_out)
]


def _unit(axis) -> tuple[float, float, float]:
    """A validated axis (name or vector) as a unit vector in the body frame (FRD)."""
    if isinstance(axis, str):
        return _AXES[axis]
    norm = math.hypot(*axis)
    return (axis[0] / norm, axis[1] / norm, axis[2] / norm)


class Rotate(_Segment):
    """Static platform: rotate by ``angle_deg`` about a body axis (right-hand rule)."""

    kind: ClassVar[str] = "rotate"
    axis: BodyAxis
    angle_deg: _SegmentAngle
    rate_dps: Positive | None = None
    duration_s: Duration | None = None
    ramp_s: Duration | None = None

    @model_validator(mode="after")
    def _alternatives(self):
        problems = [
            p for p in (exactly_one(self, ("rate_dps", "duration_s")), _ramp_fits(self)) if p
        ]
        if problems:
            raise issues(*problems)
        return self

    @property
    def axis_vector(self) -> tuple[float, float, float]:
        """The rotation axis as a unit vector in the body frame (FRD)."""
        return _unit(self.axis)


#: Highest oscillation frequency of a coning or sculling segment [Hz]; the builder also keeps it
#: below a quarter of the IMU rate (a strapdown algorithm needs several samples per cycle).
MAX_OSCILLATION_HZ = 1000.0
_Frequency = Annotated[
    Positive, bounded(MAX_OSCILLATION_HZ, "Hz", "the oscillation must stay within the IMU band")
]
#: Largest cone half-angle [deg] and sculling angular amplitude [deg]: the classic test motions
#: are small-angle ones, and 60 deg keeps the cone well away from a tumble.
MAX_OSCILLATION_ANGLE_DEG = 60.0
_OscAngle = Annotated[
    Positive,
    bounded(MAX_OSCILLATION_ANGLE_DEG, "deg", "a classic test motion is a small-angle one"),
]


class _Axis(_Segment):
    """A segment with a body ``axis`` (name or vector) validated as for ``rotate``."""

    axis: BodyAxis = "z"

    @property
    def axis_vector(self) -> tuple[float, float, float]:
        """The segment's axis as a unit vector in the body frame (FRD)."""
        return _unit(self.axis)


class Spin(_Axis):
    """Static platform: spin about a body axis at ``rate_dps`` for ``duration_s``.

    The rate ramps up over ``ramp_s``, holds and ramps down over ``ramp_s`` within the duration;
    the platform turns by ``rate_dps * (duration_s - ramp_s)`` in all.
    """

    kind: ClassVar[str] = "spin"
    rate_dps: Annotated[NonZero, bounded(36_000.0, "deg/s", "100 turns per second")]
    duration_s: Duration
    ramp_s: Duration | None = None

    @model_validator(mode="after")
    def _ramps(self):
        problem = _ramp_fits(self)
        if problem:
            raise issues(problem)
        return self


class Coning(_Axis):
    """Static platform: classical coning about the body ``axis`` (the cone axis).

    The body's axis-perpendicular plane tilts by the half-angle ``half_angle_deg`` about an axis
    that turns at ``frequency_hz`` in that plane; the half-angle ramps in and out over ``ramp_s``
    (within ``duration_s``), so the segment starts and ends at rest at the same attitude.
    """

    kind: ClassVar[str] = "coning"
    half_angle_deg: _OscAngle
    frequency_hz: _Frequency
    duration_s: Duration
    ramp_s: Duration | None = None

    @model_validator(mode="after")
    def _ramps(self):
        problem = _ramp_fits(self)
        if problem:
            raise issues(problem)
        return self


class Sculling(_Axis):
    """Static platform: an angular oscillation about ``axis`` in phase with a linear one.

    The angle about the body ``axis`` is ``angle_amplitude_deg * sin(2 pi f t)`` and the
    acceleration along ``linear_axis`` (the body axis at the start of the segment, fixed in the
    navigation frame) is ``accel_amplitude_mps2 * sin(2 pi f t)``; both amplitudes ramp in and
    out over ``ramp_s`` within ``duration_s``.
    """

    kind: ClassVar[str] = "sculling"
    linear_axis: BodyAxis = "x"
    angle_amplitude_deg: _OscAngle
    accel_amplitude_mps2: Annotated[
        Positive, bounded(100.0, "m/s^2", "about 10 g, beyond a test table")
    ]
    frequency_hz: _Frequency
    duration_s: Duration
    ramp_s: Duration | None = None

    @model_validator(mode="after")
    def _ramps(self):
        problems = [p for p in (_ramp_fits(self),) if p]
        a, b = _unit(self.axis), _unit(self.linear_axis)
        cross = (
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        )
        if math.hypot(*cross) < 1e-6:
            problems.append(
                (
                    ("linear_axis",),
                    "must not be parallel to axis (sculling needs the linear oscillation "
                    "across the angular one)",
                )
            )
        if problems:
            raise issues(*problems)
        return self

    @property
    def linear_vector(self) -> tuple[float, float, float]:
        """The linear oscillation's direction as a unit vector in the body frame (FRD)."""
        return _unit(self.linear_axis)


class Waypoint(Model):
    """One point of a ``waypoints`` segment: local offsets or geodetic, and the speed there."""

    north_m: Real | None = None
    east_m: Real | None = None
    up_m: Real | None = None
    lat_deg: Real | None = None
    lon_deg: Real | None = None
    alt_m: Altitude | None = None
    speed_mps: Speed | None = None
    time_s: Duration | None = None

    @model_validator(mode="after")
    def _position(self):
        local = self.north_m is not None or self.east_m is not None or self.up_m is not None
        geo = self.lat_deg is not None or self.lon_deg is not None or self.alt_m is not None
        problems = []
        if local and geo:
            problems.append(
                ((), "give north_m/east_m/up_m or lat_deg/lon_deg/alt_m, not a mix of both")
            )
        elif local and (self.north_m is None or self.east_m is None):
            problems.append(((), "a local waypoint needs both north_m and east_m (up_m optional)"))
        elif geo and (self.lat_deg is None or self.lon_deg is None):
            problems.append(
                ((), "a geodetic waypoint needs both lat_deg and lon_deg (alt_m optional)")
            )
        elif not (local or geo):
            problems.append(((), "give north_m and east_m, or lat_deg and lon_deg"))
        if self.speed_mps is not None and self.time_s is not None:
            problems.append(
                ((), "give speed_mps or time_s (the arrival time sets the speed), not both")
            )
        if self.lat_deg is not None and not -LAT_LIMIT_DEG <= self.lat_deg <= LAT_LIMIT_DEG:
            problems.append(
                (("lat_deg",), f"must be within [-89, 89] deg, got {num(self.lat_deg)}")
            )
        if self.lon_deg is not None and not -180.0 <= self.lon_deg <= 180.0:
            problems.append(
                (("lon_deg",), f"must be within [-180, 180] deg, got {num(self.lon_deg)}")
            )
        if problems:
            raise issues(*problems)
        return self


class Waypoints(_Segment):
    """Fly through a list of points, from the current state.

    Each leg turns toward the point (lateral acceleration and its jerk limited), changes
    altitude (a climb at ``climb_angle_deg``), flies straight, and changes speed to the point's
    ``speed_mps`` (acceleration and jerk limited) so as to arrive there at that speed.
    """

    kind: ClassVar[str] = "waypoints"
    points: list[Waypoint] = Field(min_length=1, max_length=10_000)
    lat_accel_mps2: Annotated[Positive, Field(le=50.0)] = 2.0
    accel_mps2: Annotated[Positive, Field(le=50.0)] = 1.5
    jerk_mps3: Annotated[Positive, Field(le=100.0)] = 1.0
    climb_angle_deg: Annotated[Positive, Field(lt=MAX_PATH_ANGLE_DEG)] = 3.0


SEGMENT_TYPES: dict[str, type[_Segment]] = {
    cls.kind: cls
    for cls in (Hold, Straight, Accelerate, Turn, Climb, Rotate, Spin, Coning, Sculling, Waypoints)
}


def _segment_item(value: Any) -> Any:
    """Check the one-key shape of a segment item before it is dispatched on its kind."""
    if isinstance(value, _Segment):
        return value
    known = ", ".join(SEGMENT_KINDS)
    if not isinstance(value, dict):
        raise ValueError(
            f"a segment must be a mapping with one key, the kind ({known}), got {describe(value)}"
        )
    if len(value) != 1:
        keys = ", ".join(repr(str(k)) for k in value) or "none"
        hint = ""
        if len(value) > 1 and any(k in SEGMENT_KINDS for k in value):
            hint = " (indent the parameters under the kind, e.g. '- turn: {angle_deg: 90, ...}')"
        raise ValueError(
            f"a segment must be a mapping with exactly one key, the kind ({known}); "
            f"got keys {keys}{hint}"
        )
    (kind,) = value
    if kind not in SEGMENT_TYPES:
        raise ValueError(
            with_choices(f"unknown segment kind {str(kind)!r}", kind, SEGMENT_KINDS, "known kinds")
        )
    return value


def _segment_tag(value: Any) -> str | None:
    if isinstance(value, _Segment):
        return value.kind
    if isinstance(value, dict) and len(value) == 1:
        return str(next(iter(value)))
    return None


def _unwrap(kind: str):
    def unwrap(value: Any) -> Any:
        return value[kind] if isinstance(value, dict) else value

    return unwrap


Segment = Annotated[
    Union[  # noqa: UP007 - a tagged union of annotated members
        tuple(
            Annotated[cls, BeforeValidator(_unwrap(kind)), Tag(kind)]
            for kind, cls in SEGMENT_TYPES.items()
        )
    ],
    Discriminator(_segment_tag),
    BeforeValidator(_segment_item),
]
"""One segment: an instance of Hold, Straight, Accelerate, Turn, Climb, Rotate, Spin, Coning,
Sculling or Waypoints."""
