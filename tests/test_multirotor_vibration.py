"""The ``multirotor`` vibration preset round-trips within the core bounds at 1500 Hz.

The preset's tones (75 and 150 Hz) and band (20-300 Hz) are above what the reference
integrator's quadratic per interval follows at 100 and 400 Hz; docs/motion.md gives the
measured round trip of a 180 s flight at each rate and the rate at which the bounds hold.
"""

from __future__ import annotations

import pytest
from motion_checks import assert_within_core_bounds, round_trip_errors

from imusim.motion.trajectory import build_trajectory
from imusim.profile import profile_from_dict

#: A small multirotor-like flight, 5 s: slow, turning and climbing, with the preset on (the
#: docs' 180 s flight cut short to keep the test fast; its round trip grows with the run, so
#: this one holds at 1000 Hz too, 7e-9 m/s, where the 180 s flight does not: 1.1e-7 m/s).
FLIGHT = {
    "vehicle": "aircraft",
    "imu_rate_hz": 1500,
    "initial": {
        "lat_deg": 47.4,
        "lon_deg": 8.5,
        "alt_m": 500.0,
        "heading_deg": 30.0,
        "speed_mps": 8.0,
    },
    "vibration": {"preset": "multirotor"},
    "segments": [
        {"straight": {"duration_s": 1.5}},
        {"turn": {"angle_deg": 30, "rate_dps": 20, "ramp_s": 0.5}},
        {"climb": {"duration_s": 1.5, "angle_deg": 5.0, "ramp_s": 0.5}},
    ],
}


@pytest.fixture(scope="module")
def flight():
    return build_trajectory(profile_from_dict(FLIGHT))


def test_round_trip_at_the_documented_rate(flight):
    e = round_trip_errors(flight, 1500)
    assert_within_core_bounds(e)


def test_400_hz_is_too_coarse(flight):
    """The claim that the rate is needed: at 400 Hz (the 150 Hz tone at 0.375 of the rate) the
    velocity error leaves the bound within seconds."""
    e = round_trip_errors(flight, 400)
    assert e["velocity_mps"] > 1e-7, e
