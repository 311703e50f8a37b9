"""Car suspension: roll and pitch as second-order responses to the accelerations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from motion_checks import assert_within_core_bounds, round_trip_errors

from imusim.motion.trajectory import build_trajectory
from imusim.motion.vehicles import Suspension
from imusim.nav import quaternion as quat
from imusim.profile import profile_from_dict

CAR = {
    "vehicle": "car",
    "imu_rate_hz": 100,
    "initial": {"lat_deg": 45.0, "lon_deg": 7.0, "alt_m": 300.0},
    "segments": [
        {"accelerate": {"to_speed_mps": 15, "accel_mps2": 1.5}},
        {"turn": {"angle_deg": 90, "rate_dps": 10}},
        {"straight": {"duration_s": 3}},
        {"accelerate": {"to_speed_mps": 0, "accel_mps2": 3}},
        {"hold": {"duration_s": 3}},
    ],
}


def _with_suspension(d, susp):
    return profile_from_dict({**d, "suspension": susp.model_dump()})


@pytest.fixture(scope="module")
def traj():
    return build_trajectory(_with_suspension(CAR, Suspension()))


def test_steady_state_gains(traj):
    """In a steady turn the roll settles at -0.4 deg per m/s^2 of s psi'; under a steady
    acceleration the pitch at +0.2 deg per m/s^2 (the response decays as e^(-zeta omega t),
    zeta omega = 6.6 /s)."""
    bp = traj.breakpoints
    t_turn = 0.5 * (bp[4] + bp[5])  # the turn's constant-rate part
    m = traj.motion(np.array([t_turn]))
    assert math.degrees(m.roll[0]) == pytest.approx(-0.4 * 15 * math.radians(10), rel=1e-9)
    t_acc = 0.5 * (bp[1] + bp[2])  # the first acceleration's constant part
    assert bp[2] - bp[1] > 2.0
    m = traj.motion(np.array([t_acc]))
    assert math.degrees(m.pitch[0]) == pytest.approx(0.2 * 1.5, rel=1e-6)
    assert math.degrees(traj.motion(np.array([traj.duration])).pitch[0]) == pytest.approx(
        0, abs=1e-6
    )


@pytest.mark.parametrize("rate", [100, 400])
def test_round_trip(traj, rate):
    assert_within_core_bounds(round_trip_errors(traj, rate))


def test_rates_are_continuous_and_match_finite_differences(traj):
    """w jumps by less than 1e-9 rad/s across the breakpoints (evaluated 1e-9 s either side:
    the angular acceleration is < 0.1 rad/s^2), and central differences of the attitude
    (h = 1e-4 s) match it to h^2/6 times the third derivative of the angles (omega^3 y_max ~
    1e3 * 0.02 = 20 rad/s^3) plus rounding (1e-16 / h)."""
    bp = traj.breakpoints[1:-1]
    eps = 1e-9
    jump = traj.motion(bp + eps).w_nb_b - traj.motion(bp - eps).w_nb_b
    assert np.max(np.abs(jump)) < 1e-9
    h = 1e-4
    t = np.linspace(0.5, traj.duration - 0.5, 301)
    m = traj.motion(t)
    dq = (traj.motion(t + h).q - traj.motion(t - h).q) / (2 * h)
    w_fd = 2.0 * quat.multiply(quat.conjugate(m.q), dq)[:, 1:]
    assert np.max(np.abs(w_fd - m.w_nb_b)) < h**2 / 6 * 20 + 1e-12 / h


def test_off_unless_asked():
    plain = build_trajectory(profile_from_dict(CAR))
    t = np.linspace(0.0, plain.duration, 101)
    assert np.max(np.abs(plain.motion(t).roll)) == 0.0
    assert plain._susp is None


def test_bad_keys():
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="damping"):
        Suspension(damping=1.0)
    with pytest.raises(ValidationError, match="roll_gain"):
        Suspension(roll_gain=1.0)
