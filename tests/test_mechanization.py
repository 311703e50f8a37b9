"""Forward mechanization: the seed's EOM against the truth, and round trips of the ideal IMU."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from strategies import moving_profile, static_profile

from imusim.motion.trajectory import build_trajectory
from imusim.nav import mechanization as mech
from imusim.nav.inverse import body_rates, ideal_imu
from imusim.profile import profile_from_dict

H = 1e-4


def _initial(c):
    return {k: v[0] for k, v in c.items()}


@pytest.mark.parametrize("name", ["car", "aircraft", "calibration"])
def test_navigation_rhs_matches_truth_derivatives(trajectories, name):
    """The seed's right-hand side, fed the ideal IMU, gives the truth's own time derivatives."""
    traj = trajectories(name)
    rng = np.random.default_rng(3)
    t = rng.uniform(H, traj.duration - H, 300)
    d = np.min(np.abs(t[:, None] - traj.breakpoints[None, :]), axis=1)
    t = t[d > 2 * H]
    lat, lon, alt = traj.position(t)
    m = traj.motion(t)
    f, w = body_rates(lat, alt, m.v_ned, m.a_ned, m.q, m.w_nb_b)
    pos_rate, v_dot, q_dot = mech.navigation_rhs(lat, alt, m.v_ned, m.q, f, w)
    p_plus, p_minus = traj.position(t + H), traj.position(t - H)
    pos_fd = np.stack([(a - b) / (2 * H) for a, b in zip(p_plus, p_minus, strict=True)], -1)
    v_fd = (traj.velocity(t + H) - traj.velocity(t - H)) / (2 * H)
    q_fd = (traj.motion(t + H).q - traj.motion(t - H).q) / (2 * H)
    # rounding: a few ulp of lat (1.1e-16 rad) over 2H, 1e-12 rad/s each
    assert np.max(np.abs(pos_rate[:, :2] - pos_fd[:, :2])) < 1e-11  # rad/s
    assert np.max(np.abs(pos_rate[:, 2] - pos_fd[:, 2])) < 1e-6  # m/s
    assert np.max(np.abs(v_dot - v_fd)) < 1e-5
    assert np.max(np.abs(q_dot - q_fd)) < 1e-7


def test_stationary_platform_stays_put():
    traj = build_trajectory(
        profile_from_dict(
            {
                "vehicle": "static",
                "imu_rate_hz": 100,
                "initial": {
                    "lat_deg": -33.9,
                    "lon_deg": 18.4,
                    "alt_m": 1200.0,
                    "heading_deg": 123.0,
                    "pitch_deg": 10.0,
                    "roll_deg": -40.0,
                },
                "segments": [{"hold": {"duration_s": 1.0}}],
            }
        )
    )
    t = np.array([0.0, 0.5])
    lat, _, alt = traj.position(t)
    m = traj.motion(t)
    f, w = body_rates(lat, alt, m.v_ned, m.a_ned, m.q, m.w_nb_b)
    pos_rate, v_dot, q_dot = mech.navigation_rhs(lat, alt, m.v_ned, m.q, f, w)
    assert np.max(np.abs(pos_rate)) == 0.0
    assert np.max(np.abs(v_dot)) < 1e-14
    assert np.max(np.abs(q_dot)) < 1e-18


def _round_trip(traj, rate, fly=mech.integrate):
    c = ideal_imu(traj, traj.epoch_times(rate))
    nav = fly(c, _initial(c))
    return {k: float(v.max()) for k, v in mech.navigation_errors(nav, c).items()}


#: Bounds at 100 Hz (horizontal m, vertical m, velocity m/s, attitude rad), several times what
#: was measured: car 6.7e-9, 2.8e-9, 1.0e-12, 1.5e-14 (17 min); aircraft 1.8e-8, 3.7e-9,
#: 2.0e-11, 4.1e-15 (27 min at up to 70 m/s with coordinated turns).  The quadratic rebuild
#: alone gave 7e-9, 7e-9, 4e-11, 3e-14 and 8.8e-6, 1.6e-7, 1.0e-8, 1.9e-12.
ROUND_TRIP_BOUNDS = {
    "car": (5e-8, 5e-8, 1e-11, 1e-13),
    "aircraft": (2e-7, 5e-8, 2e-10, 5e-14),
}


@pytest.mark.parametrize("name", sorted(ROUND_TRIP_BOUNDS))
def test_round_trip_reference(trajectories, name):
    e = _round_trip(trajectories(name), 100)
    keys = ("horizontal_m", "vertical_m", "velocity_mps", "attitude_rad")
    for key, bound in zip(keys, ROUND_TRIP_BOUNDS[name], strict=True):
        assert e[key] < bound, (key, e[key])


def test_reference_converges_at_high_order(trajectories):
    """Halving the step must shrink the error by far more than a first-order scheme would."""
    traj = trajectories("aircraft")
    coarse = _round_trip(traj, 10)
    fine = _round_trip(traj, 20)
    assert fine["horizontal_m"] < coarse["horizontal_m"] / 8
    assert fine["attitude_rad"] < coarse["attitude_rad"] / 8


def test_strapdown_increments_only(trajectories):
    traj = trajectories("car")
    e50 = _round_trip(traj, 50, mech.strapdown)
    e100 = _round_trip(traj, 100, mech.strapdown)
    assert e100["horizontal_m"] < 1e-4
    assert e100["attitude_rad"] < 1e-10
    # Coning and sculling are second order or better.
    assert e100["horizontal_m"] < e50["horizontal_m"] / 3


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(d=moving_profile() | static_profile())
def test_round_trip_random_profiles(d):
    traj = build_trajectory(profile_from_dict(d, source="<hypothesis>"))
    e = _round_trip(traj, 100)
    # Short runs (minutes) with manoeuvres up to bank-ins of 20 deg in one second; the worst
    # drawn so far reaches 1e-10 rad, fourth-order in the rate.
    assert e["horizontal_m"] < 1e-5
    assert e["vertical_m"] < 1e-5
    assert e["velocity_mps"] < 1e-7
    assert e["attitude_rad"] < 1e-9


def test_constant_gravity_round_trip():
    d = {
        "vehicle": "car",
        "imu_rate_hz": 50,
        "constant_gravity_mps2": 9.81,
        "initial": {"lat_deg": 10.0, "lon_deg": 20.0},
        "segments": [
            {"accelerate": {"to_speed_mps": 20.0, "accel_mps2": 2.0}},
            {"turn": {"angle_deg": 120.0, "rate_dps": 8.0}},
            {"straight": {"duration_s": 30.0}},
        ],
    }
    traj = build_trajectory(profile_from_dict(d))
    c = ideal_imu(traj, traj.epoch_times(50))
    nav = mech.integrate(c, _initial(c), gravity_constant=9.81)
    e = mech.navigation_errors(nav, c)
    assert e["horizontal_m"].max() < 1e-6 and e["vertical_m"].max() < 1e-6
    # The wrong gravity model is visible: the check is not blind to gravity.
    nav_wrong = mech.integrate(c, _initial(c))
    assert mech.navigation_errors(nav_wrong, c)["vertical_m"].max() > 1e-3


def test_drive_1h_round_trip_through_the_cli(tmp_path):
    """The issue's acceptance run: one hour at 100 Hz, generate then verify, worst epoch."""
    import json

    from click.testing import CliRunner

    from imusim.cli import main

    root = Path(__file__).resolve().parents[1]
    out = tmp_path / "drive_1h"
    runner = CliRunner()
    profile = root / "trajectories" / "drive_1h.yaml"
    r = runner.invoke(main, ["generate", "--profile", str(profile), "--out", str(out)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(main, ["verify", str(out), "--json"])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.output)
    assert rep["epochs"] == 360_001 and rep["duration_s"] == 3600.0
    assert rep["horizontal_m"] <= 1e-4
    assert rep["vertical_m"] <= 1e-4
    assert rep["velocity_mps"] <= 1e-7
    assert rep["attitude_rad"] <= 1e-10


@pytest.mark.parametrize("method", ["reference", "strapdown"])
def test_streamed_windows_join_seamlessly(trajectories, method):
    """Integrating a record window by window (as verify does from row groups) agrees with one
    call: the carried state and the last sample make the joins invisible."""
    traj = trajectories("aircraft")
    c = ideal_imu(traj, traj.epoch_times(50))
    whole = (mech.integrate if method == "reference" else mech.strapdown)(c, _initial(c))
    cuts = [0, 1, 2, 777, 5000, 5001, 33333, len(c["t"])]
    chunks = [{k: v[a:b] for k, v in c.items()} for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    navs = list(mech.integrate_stream(chunks, _initial(c), method=method))
    assert [len(n.t) for n in navs] == [b - a for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    lat = np.concatenate([n.lat for n in navs])
    alt = np.concatenate([n.alt for n in navs])
    v = np.concatenate([n.v_ned for n in navs])
    q = np.concatenate([n.q for n in navs])
    R = 6.4e6
    assert np.max(np.abs(lat - whole.lat)) * R < 1e-7
    assert np.max(np.abs(alt - whole.alt)) < 1e-7
    assert np.max(np.abs(v - whole.v_ned)) < 1e-9
    assert np.max(np.abs(q - whole.q)) < 1e-13
