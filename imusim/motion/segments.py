"""The motion part of a profile: vehicles, the start state and the segments (``docs/profiles.md``).

A segment is a mapping with one key, its kind (``hold``, ``straight``, ``accelerate``, ``turn``,
``climb``, ``rotate``, and for a static platform the classic strapdown test motions ``spin``,
``coning``, ``sculling``), holding its parameters.  Checks that need the running state of the
motion (speed, altitude) belong to the trajectory builder.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, ClassVar, Union

from pydantic import (
    AfterValidator,
    BeforeValidator,
    Discriminator,
    Field,
    PlainSerializer,
    PlainValidator,
    Tag,
    field_validator,
    model_validator,
)

from ..core.messages import closest, describe, num, with_choices
from ..core.schema import (
    Model,
    NonNegative,
    NonZero,
    Positive,
    Real,
    check_range,
    exactly_one,
    issues,
)

__all__ = [
    "DEFAULT_RAMP_S",
    "MAX_DURATION_S",
    "MAX_SPEED_MPS",
    "MIN_DURATION_S",
    "SEGMENT_KINDS",
    "SEGMENT_TYPES",
    "VEHICLES",
    "VEHICLE_SEGMENTS",
    "Accelerate",
    "Climb",
    "Coning",
    "Duration",
    "Hold",
    "Initial",
    "Rotate",
    "Sculling",
    "Segment",
    "Spin",
    "Straight",
    "Suspension",
    "Turn",
    "Waypoint",
    "Waypoints",
]

VEHICLES = ("car", "aircraft", "static")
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
LAT_LIMIT_DEG = 89.0
ALT_RANGE_M = (-1000.0, 100000.0)
MAX_IMU_RATE_HZ = 10000.0
MAX_PATH_ANGLE_DEG = 60.0
#: Longest run [s]: 10 days, beyond any navigation test and still cheap to set up.  A segment
#: or ramp longer than the whole run is refused where it is written.
MAX_DURATION_S = 864_000.0
#: Shortest segment or ramp [s].  Far below the IMU interval at the highest rate (100 us at
#: 10 kHz) and far above the float64 step of t at the end of the longest run (864000 s *
#: 2.2e-16 = 1.9e-10 s), so every segment advances the time; and a ramp this short still has
#: finite smoothstep coefficients (they scale as 1 / ramp^5).
MIN_DURATION_S = 1e-6
#: Fastest speed along the path [m/s]: Mach 3, above any car or aircraft (the SR-71 cruised
#: at 980 m/s).  Beyond it the path model of a car or an aircraft means nothing.
MAX_SPEED_MPS = 1000.0
#: Largest heading or roll [deg] given at the start: two turns either way.  Larger angles
#: would lose the turns that follow to rounding (psi + change == psi near 1e300 deg).
MAX_START_ANGLE_DEG = 720.0
#: Largest angle of one turn or rotation [deg]: 100 full turns.
MAX_SEGMENT_ANGLE_DEG = 36_000.0


def _duration(value: float) -> float:
    # Positive is checked first (the message "must be > 0" for 0 and negatives).
    if value < MIN_DURATION_S:
        raise ValueError(
            f"must be at least {num(MIN_DURATION_S)} s (a shorter time does not advance the "
            f"clock of a run in float64 arithmetic), got {num(value)}"
        )
    if value > MAX_DURATION_S:
        raise ValueError(
            f"must be at most {num(MAX_DURATION_S)} s (10 days, the longest run imusim flies), "
            f"got {num(value)}"
        )
    return value


def _bounded(limit: float, unit: str, why: str):
    """An after-validator refusing ``|value| > limit`` with the reason ``why``."""

    def check(value: float) -> float:
        if abs(value) > limit:
            raise ValueError(f"must be within +-{num(limit)} {unit} ({why}), got {num(value)}")
        return value

    return AfterValidator(check)


#: A time span [s]: duration or ramp, within [MIN_DURATION_S, MAX_DURATION_S].
Duration = Annotated[Positive, AfterValidator(_duration)]
_Speed = Annotated[
    NonNegative,
    _bounded(MAX_SPEED_MPS, "m/s", "Mach 3, faster than any car or aircraft"),
]
_SegmentAngle = Annotated[NonZero, _bounded(MAX_SEGMENT_ANGLE_DEG, "deg", "100 full turns")]
_StartAngle = Annotated[Real, _bounded(MAX_START_ANGLE_DEG, "deg", "two full turns either way")]
_Altitude = Annotated[Real, Field(ge=ALT_RANGE_M[0], le=ALT_RANGE_M[1])]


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
# The start state


class Initial(Model):
    """Where and how the motion starts."""

    lat_deg: Real = Field(description="geodetic latitude [deg], within [-89, 89]")
    lon_deg: Real = Field(description="longitude [deg], within [-180, 180]")
    alt_m: Real = Field(0.0, description="ellipsoidal height [m], within [-1000, 100000]")
    heading_deg: _StartAngle = Field(0.0, description="heading [deg], clockwise from north")
    speed_mps: _Speed = Field(0.0, description="speed along the path [m/s], at most 1000")
    pitch_deg: Real = Field(0.0, description="initial pitch / flight-path angle [deg]")
    roll_deg: _StartAngle = Field(0.0, description="initial roll [deg] (static only)")

    @field_validator("lat_deg")
    @classmethod
    def _lat(cls, v: float) -> float:
        if not -LAT_LIMIT_DEG <= v <= LAT_LIMIT_DEG:
            raise ValueError(
                f"latitude must be within [-89, 89] deg, got {num(v)} (the north-east-down "
                "frame is not defined at the poles)"
            )
        return v

    @field_validator("lon_deg")
    @classmethod
    def _lon(cls, v: float) -> float:
        return check_range(v, -180.0, 180.0, "longitude", "deg")

    @field_validator("alt_m")
    @classmethod
    def _alt(cls, v: float) -> float:
        return check_range(v, *ALT_RANGE_M, "altitude", "m")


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
    to_speed_mps: _Speed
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
    to_alt_m: _Altitude | None = None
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
    Positive, _bounded(MAX_OSCILLATION_HZ, "Hz", "the oscillation must stay within the IMU band")
]
#: Largest cone half-angle [deg] and sculling angular amplitude [deg]: the classic test motions
#: are small-angle ones, and 60 deg keeps the cone well away from a tumble.
MAX_OSCILLATION_ANGLE_DEG = 60.0
_OscAngle = Annotated[
    Positive,
    _bounded(MAX_OSCILLATION_ANGLE_DEG, "deg", "a classic test motion is a small-angle one"),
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
    rate_dps: Annotated[NonZero, _bounded(36_000.0, "deg/s", "100 turns per second")]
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
        Positive, _bounded(100.0, "m/s^2", "about 10 g, beyond a test table")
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
    alt_m: _Altitude | None = None
    speed_mps: _Speed | None = None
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


class Suspension(Model):
    """A car's body roll and pitch on its suspension (off unless the profile has this block).

    Roll follows -roll_deg_per_mps2 times the lateral acceleration s psi' (the body leans out of
    the turn), pitch +pitch_deg_per_mps2 times the longitudinal acceleration s' (squat when
    accelerating, dive when braking), each through a second-order response of natural frequency
    ``frequency_hz`` and damping ratio ``damping`` (below 1), so that roll and pitch rates and
    their derivatives stay continuous.  Defaults: 4 deg/g roll and 2 deg/g pitch gradients, a
    1.5 Hz body mode damped at 0.7, typical of a passenger car.
    """

    roll_deg_per_mps2: Annotated[Real, Field(ge=0.0, le=5.0)] = 0.4
    pitch_deg_per_mps2: Annotated[Real, Field(ge=0.0, le=5.0)] = 0.2
    frequency_hz: Annotated[Positive, Field(le=20.0)] = 1.5
    damping: Annotated[Positive, Field(lt=1.0)] = 0.7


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
