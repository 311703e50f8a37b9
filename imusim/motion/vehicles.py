"""Vehicles, the limits of a run and the start state of a profile (``docs/profiles.md``).

The vehicles (``car``, ``aircraft``, ``static``), the ranges every run keeps (latitude [deg],
altitude [m], duration [s], speed [m/s], IMU rate [Hz]), the field types that carry them into the
pydantic models, the ``initial:`` start state and a car's ``suspension:`` block.  The segment
kinds are in :mod:`imusim.motion.segments`; checks that need the running state of the motion
belong to the trajectory builder (:mod:`imusim.motion.builder`).
"""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator, Field, field_validator

from ..core.messages import num
from ..core.schema import Model, NonNegative, Positive, Real, check_range

__all__ = [
    "ALT_RANGE_M",
    "LAT_LIMIT_DEG",
    "MAX_DURATION_S",
    "MAX_IMU_RATE_HZ",
    "MAX_SPEED_MPS",
    "MAX_START_ANGLE_DEG",
    "MIN_DURATION_S",
    "VEHICLES",
    "Altitude",
    "Duration",
    "Initial",
    "Speed",
    "Suspension",
    "bounded",
]

#: What moves: the vehicle decides the allowed segments and the default ramps.
VEHICLES = ("car", "aircraft", "static")
#: Largest |latitude| [deg] along the path: the north-east-down frame is undefined at the poles.
LAT_LIMIT_DEG = 89.0
#: Allowed ellipsoidal height [m] along the path.
ALT_RANGE_M = (-1000.0, 100000.0)
#: Highest IMU rate [Hz].
MAX_IMU_RATE_HZ = 10000.0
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


def bounded(limit: float, unit: str, why: str):
    """An after-validator refusing ``|value| > limit`` with the reason ``why``."""

    def check(value: float) -> float:
        if abs(value) > limit:
            raise ValueError(f"must be within +-{num(limit)} {unit} ({why}), got {num(value)}")
        return value

    return AfterValidator(check)


#: A time span [s]: duration or ramp, within [MIN_DURATION_S, MAX_DURATION_S].
Duration = Annotated[Positive, AfterValidator(_duration)]
#: A speed along the path [m/s], within [0, MAX_SPEED_MPS].
Speed = Annotated[
    NonNegative,
    bounded(MAX_SPEED_MPS, "m/s", "Mach 3, faster than any car or aircraft"),
]
#: A heading or roll at the start [deg], within +-MAX_START_ANGLE_DEG.
StartAngle = Annotated[Real, bounded(MAX_START_ANGLE_DEG, "deg", "two full turns either way")]
#: An ellipsoidal height [m] within ALT_RANGE_M.
Altitude = Annotated[Real, Field(ge=ALT_RANGE_M[0], le=ALT_RANGE_M[1])]


# --------------------------------------------------------------------------------------------------
# The start state


class Initial(Model):
    """Where and how the motion starts."""

    lat_deg: Real = Field(description="geodetic latitude [deg], within [-89, 89]")
    lon_deg: Real = Field(description="longitude [deg], within [-180, 180]")
    alt_m: Real = Field(0.0, description="ellipsoidal height [m], within [-1000, 100000]")
    heading_deg: StartAngle = Field(0.0, description="heading [deg], clockwise from north")
    speed_mps: Speed = Field(0.0, description="speed along the path [m/s], at most 1000")
    pitch_deg: Real = Field(0.0, description="initial pitch / flight-path angle [deg]")
    roll_deg: StartAngle = Field(0.0, description="initial roll [deg] (static only)")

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
