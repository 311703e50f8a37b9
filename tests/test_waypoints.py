"""The ``waypoints`` segment: smooth legs through points within the limits (docs/motion.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from motion_checks import assert_within_core_bounds, round_trip_errors

from imusim.core.messages import ProfileError
from imusim.motion.trajectory import build_trajectory
from imusim.nav import mechanization as mech
from imusim.nav.inverse import body_rates, ideal_imu
from imusim.profile import profile_from_dict

INITIAL = {"lat_deg": 45.0, "lon_deg": 7.0, "alt_m": 300.0, "heading_deg": 10.0}
POINTS = [
    {"north_m": 800, "east_m": 50, "speed_mps": 15},
    {"north_m": 1200, "east_m": 900, "up_m": 5},
    {"north_m": 200, "east_m": 1500, "speed_mps": 10},
    {"north_m": -300, "east_m": 900, "speed_mps": 0},
]
LIMITS = {"lat_accel_mps2": 2.0, "accel_mps2": 1.5, "jerk_mps3": 1.0}


def _traj(vehicle="car", points=POINTS, before=(), after=(), **limits):
    seg = {"waypoints": {"points": points, **limits}}
    d = {
        "vehicle": vehicle,
        "imu_rate_hz": 100,
        "initial": INITIAL,
        "segments": [*before, seg, *after],
    }
    return build_trajectory(profile_from_dict(d))


@pytest.fixture(scope="module", params=["car", "aircraft"])
def traj(request):
    return _traj(request.param, **LIMITS)


@pytest.mark.parametrize("rate", [100, 400])
def test_round_trip(traj, rate):
    assert_within_core_bounds(round_trip_errors(traj, rate))


# WGS-84, written out here so that the checks do not lean on imusim.nav.earth.
_A = 6378137.0
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)


def _ecef(lat, lon, h):
    """Geodetic latitude, longitude [rad] and height [m] to ECEF [m] (WGS-84)."""
    n = _A / math.sqrt(1.0 - _E2 * math.sin(lat) ** 2)
    return np.array(
        [
            (n + h) * math.cos(lat) * math.cos(lon),
            (n + h) * math.cos(lat) * math.sin(lon),
            (n * (1.0 - _E2) + h) * math.sin(lat),
        ]
    )


def _geodetic(r):
    """ECEF [m] to latitude, longitude [rad]: fixed point on lat = atan(z / (p (1 - e^2 N / (N
    + h)))), which contracts by ~e^2 per pass."""
    p = math.hypot(r[0], r[1])
    lat = math.atan2(r[2], p * (1.0 - _E2))
    for _ in range(60):
        n = _A / math.sqrt(1.0 - _E2 * math.sin(lat) ** 2)
        h = p / math.cos(lat) - n
        lat = math.atan2(r[2], p * (1.0 - _E2 * n / (n + h)))
    return lat, math.atan2(r[1], r[0])


def _truth_ecef(traj, t):
    lat, lon, alt = traj.position(np.array([t]))
    return _ecef(float(lat[0]), float(lon[0]), float(alt[0]))


def _tangent_points(traj, t0, points):
    """ECEF [m] of local points: north_m, east_m along the axes of the tangent plane where the
    truth is at t0, carried along the ellipsoid normal to the start's height plus up_m (the
    height kept without up_m)."""
    lat, lon, alt = (float(x[0]) for x in traj.position(np.array([t0])))
    origin = _ecef(lat, lon, alt)
    north = np.array(
        [-math.sin(lat) * math.cos(lon), -math.sin(lat) * math.sin(lon), math.cos(lat)]
    )
    east = np.array([-math.sin(lon), math.cos(lon), 0.0])
    out, h = [], alt
    for p in points:
        la, lo = _geodetic(origin + p["north_m"] * north + p["east_m"] * east)
        h = alt + p["up_m"] if "up_m" in p else h
        out.append(_ecef(la, lo, h))
    return out


def _misses(traj, t0, goals):
    """Distance [m] between the truth at each leg's arrival time and its point (ECEF)."""
    (arrivals,) = traj.waypoint_arrivals.values()
    return [
        float(np.linalg.norm(_truth_ecef(traj, t0 + t) - g))
        for t, g in zip(arrivals, goals, strict=True)
    ]


def test_passes_through_the_points(traj):
    """Local points are the points of the tangent plane at the segment's start: the truth is on
    each at its arrival time to the rounding of the position (1e-9 m), where the flat plane the
    legs are planned in would miss by d^2 (1 + tan|lat|) / R, 0.3 m at 1.5 km and 45 deg."""
    misses = _misses(traj, 0.0, _tangent_points(traj, 0.0, POINTS))
    assert max(misses) < 1e-7, misses
    (recorded,) = traj.waypoint_misses.values()
    assert max(recorded) < 1e-7
    # The truth's own record agrees with the independent check to rounding.
    assert np.allclose(recorded, misses, rtol=0.0, atol=3e-8)
    _, _, alt = traj.position(np.array([traj.duration]))
    assert abs(alt[0] - (INITIAL["alt_m"] + 5.0)) < 1e-6


def test_limits_are_respected(traj):
    t = np.linspace(0.0, traj.duration, 60_001)
    m = traj.motion(t)
    idx, tau = traj._locate(t)
    sd, sdd = traj._s(idx, tau, 1), traj._s(idx, tau, 2)
    s, psid = traj._s(idx, tau), traj._psi(idx, tau, 1)
    assert np.max(np.abs(sd)) <= LIMITS["accel_mps2"] * (1 + 1e-12)
    assert np.max(np.abs(sdd)) <= LIMITS["jerk_mps3"] * (1 + 1e-9)
    assert np.max(np.abs(s * psid)) <= LIMITS["lat_accel_mps2"] * (1 + 1e-9)
    # lateral jerk: d(s psi')/dt
    lat_jerk = sd * psid + s * traj._psi(idx, tau, 2)
    assert np.max(np.abs(lat_jerk)) <= LIMITS["jerk_mps3"] * (1 + 1e-9)
    assert np.all(np.isfinite(m.w_nb_b))


def test_rates_are_continuous_and_match_finite_differences(traj):
    """f and w are continuous across every join; central differences of the truth agree with
    the closed-form derivatives to h^2/6 times the third derivative (jerk rate <~ 1 m/s^4,
    angular acceleration rate <~ 1 rad/s^3) plus rounding (1e-16 * 20 m/s / h)."""
    bp = traj.breakpoints[1:-1]
    eps = 1e-9
    rates = []
    for tt in (bp - eps, bp + eps):
        lat, _, alt = traj.position(tt)
        m = traj.motion(tt)
        rates.append(body_rates(lat, alt, m.v_ned, m.a_ned, m.q, m.w_nb_b))
    assert np.max(np.abs(rates[0][0] - rates[1][0])) < 1e-7
    assert np.max(np.abs(rates[0][1] - rates[1][1])) < 1e-9
    h = 1e-3
    t = np.linspace(1.0, traj.duration - 1.0, 501)
    m = traj.motion(t)
    a_fd = (traj.velocity(t + h) - traj.velocity(t - h)) / (2 * h)
    assert np.max(np.abs(a_fd - m.a_ned)) < h**2 / 6 * 10 + 1e-10
    from imusim.nav import quaternion as quat

    dq = (traj.motion(t + h).q - traj.motion(t - h).q) / (2 * h)
    w_fd = 2.0 * quat.multiply(quat.conjugate(m.q), dq)[:, 1:]
    assert np.max(np.abs(w_fd - m.w_nb_b)) < h**2 / 6 * 10 + 1e-10


def test_mixes_with_other_segments():
    before = [
        {"accelerate": {"to_speed_mps": 12.0, "accel_mps2": 1.0}},
        {"straight": {"duration_s": 5}},
    ]
    after = [
        {"accelerate": {"to_speed_mps": 8.0, "accel_mps2": 1.0}},
        {"turn": {"angle_deg": 90, "rate_dps": 10}},
    ]
    points = [{"north_m": 600, "east_m": 400}, {"north_m": 900, "east_m": -200, "speed_mps": 14}]
    traj = _traj("car", points, before, after)
    # The points are offsets from where the segment starts, in the tangent plane there.
    t0 = traj.segment_starts[2]
    assert max(_misses(traj, t0, _tangent_points(traj, t0, points))) < 1e-7
    c = ideal_imu(traj, traj.epoch_times(100))
    nav = mech.integrate(c, {k: v[0] for k, v in c.items()})
    e = mech.navigation_errors(nav, c)
    assert e["horizontal_m"].max() < 1e-4 and e["attitude_rad"].max() < 1e-10


def test_geodetic_points():
    points = [
        {"lat_deg": 45.005, "lon_deg": 7.004, "speed_mps": 20},
        {"lat_deg": 45.0, "lon_deg": 7.008, "alt_m": 305.0},
    ]
    traj = _traj("car", points)
    goals = [_ecef(math.radians(45.005), math.radians(7.004), INITIAL["alt_m"])]
    goals.append(_ecef(math.radians(45.0), math.radians(7.008), 305.0))
    assert max(_misses(traj, 0.0, goals)) < 1e-7


def _offset(lat, lon, north, east):
    """Latitude, longitude [rad] ``north``, ``east`` [m] from (lat, lon) on a sphere: any point
    near there will do, the legs just need lengths and bearings that are known roughly."""
    r = 6.371e6
    return lat + north / r, lon + east / (r * math.cos(lat))


@settings(
    max_examples=24,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    vehicle=st.sampled_from(["car", "aircraft"]),
    lat_deg=st.floats(-85.0, 85.0),
    lon_deg=st.floats(-180.0, 180.0),
    legs=st.lists(
        st.tuples(
            st.floats(1500.0, 8000.0),  # length [m]
            st.floats(-math.pi, math.pi),  # bearing [rad]
            st.floats(-40.0, 40.0),  # height change [m]
            st.sampled_from([None, 8.0, 15.0, 25.0]),  # speed at the point [m/s]
        ),
        min_size=1,
        max_size=3,
    ),
    speed=st.floats(8.0, 25.0),
)
def test_geodetic_points_are_reached_exactly(vehicle, lat_deg, lon_deg, legs, speed):
    """At any latitude, across the antimeridian, for legs of several km: the truth (integrated
    on the ellipsoid) is on every lat/lon/alt point at its arrival time, to 1e-7 m, checked
    against an independent WGS-84 geodetic-to-ECEF conversion."""
    lat, lon, h = math.radians(lat_deg), math.radians(lon_deg), 200.0
    points, goals = [], []
    for length, bearing, dh, v in legs:
        lat, lon = _offset(lat, lon, length * math.cos(bearing), length * math.sin(bearing))
        h += dh
        lon_deg_wrapped = math.degrees(math.remainder(lon, 2.0 * math.pi))
        p = {"lat_deg": math.degrees(lat), "lon_deg": lon_deg_wrapped, "alt_m": h}
        if v is not None:
            p["speed_mps"] = v
        points.append(p)
        goals.append(_ecef(math.radians(p["lat_deg"]), math.radians(p["lon_deg"]), h))
    d = {
        "vehicle": vehicle,
        "imu_rate_hz": 100,
        "initial": {
            "lat_deg": lat_deg,
            "lon_deg": lon_deg,
            "alt_m": 200.0,
            "heading_deg": 0.0,
            "speed_mps": speed,
        },
        "segments": [{"waypoints": {"points": points, "climb_angle_deg": 5.0}}],
    }
    traj = build_trajectory(profile_from_dict(d))
    misses = _misses(traj, 0.0, goals)
    assert max(misses) < 1e-7, misses


@pytest.mark.parametrize(
    ("points", "fragment"),
    [
        ([{"north_m": 10}], "segments[0].waypoints.points[0]: a local waypoint needs both"),
        ([{"north_m": 10, "east_m": 5, "lat_deg": 4}], "not a mix of both"),
        (
            [{"north_m": 10, "east_m": 5, "speed": 4}],
            "segments[0].waypoints.points[0]: unknown key 'speed'",
        ),
        ([{"north_m": 10, "east_m": 5}], "the vehicle is stopped when this leg starts"),
        (
            # 30 m ahead is too short to stop from 20 m/s (a point behind the vehicle is reached
            # by turning round: turns are not limited to 180 deg).
            [
                {"north_m": 400, "east_m": 70, "speed_mps": 20},
                {"north_m": 430, "east_m": 75, "speed_mps": 0},
            ],
            "segments[0].waypoints.points[1]: the point cannot be reached within the limits",
        ),
    ],
)
def test_bad_waypoints(points, fragment):
    with pytest.raises(ProfileError) as exc:
        _traj("car", points)
    assert fragment in str(exc.value), str(exc.value)


def test_a_static_platform_has_no_waypoints():
    d = {
        "vehicle": "static",
        "imu_rate_hz": 100,
        "initial": INITIAL,
        "segments": [{"waypoints": {"points": [{"north_m": 1, "east_m": 1}]}}],
    }
    with pytest.raises(ProfileError, match="cannot do 'waypoints'"):
        profile_from_dict(d)


def test_arrival_times():
    """A point with time_s is reached at that time (the leg's cruise speed is solved by
    bisection to 1e-12 relative); the ride stays within the limits and round-trips."""
    initial = {**INITIAL, "speed_mps": 10.0}
    d = {
        "vehicle": "car",
        "imu_rate_hz": 100,
        "initial": initial,
        "segments": [
            {"straight": {"duration_s": 2}},
            {
                "waypoints": {
                    "points": [
                        {"north_m": 800, "east_m": 50, "time_s": 60},
                        {"north_m": 1200, "east_m": 900, "time_s": 120},
                        {"north_m": 200, "east_m": 1500, "speed_mps": 10},
                    ]
                }
            },
        ],
    }
    traj = build_trajectory(profile_from_dict(d))
    (arrivals,) = traj.waypoint_arrivals.values()
    assert abs(arrivals[0] - 60.0) < 1e-6 and abs(arrivals[1] - 120.0) < 1e-6
    t0 = traj.segment_starts[1]
    pts = d["segments"][1]["waypoints"]["points"]
    assert max(_misses(traj, t0, _tangent_points(traj, t0, pts))) < 1e-7
    c = ideal_imu(traj, traj.epoch_times(100))
    e = mech.navigation_errors(mech.integrate(c, {k: v[0] for k, v in c.items()}), c)
    assert e["horizontal_m"].max() < 1e-4 and e["attitude_rad"].max() < 1e-10
    bad = {**d}
    bad["segments"] = [
        d["segments"][0],
        {"waypoints": {"points": [{"north_m": 800, "east_m": 50, "time_s": 5}]}},
    ]
    with pytest.raises(ProfileError, match=r"points\[0\]\.time_s: cannot arrive 5 s"):
        build_trajectory(profile_from_dict(bad))
    both = [{"north_m": 800, "east_m": 50, "time_s": 5, "speed_mps": 3}]
    with pytest.raises(ProfileError, match="give speed_mps or time_s"):
        _traj("car", both)


def test_a_point_straight_behind():
    """Back to the start after 1.5 km north: the shorter way round flips between left and right
    at every step of the heading iteration (the turn's own offset moves the aim across 180
    deg), so the turn is taken unwrapped, a little past 180 deg, and the point is met."""
    points = [
        {"north_m": 1500, "east_m": 0, "speed_mps": 15},
        {"north_m": 0, "east_m": 0},
    ]
    traj = _traj("car", points)
    assert max(_misses(traj, 0.0, _tangent_points(traj, 0.0, points))) < 1e-7
    idx, tau = traj._locate(np.linspace(0.0, traj.duration, 20_001))
    assert np.max(np.abs(traj._s(idx, tau) * traj._psi(idx, tau, 1))) <= 2.0 * (1 + 1e-9)


# -- bounds checked before a leg is built (imusim/motion/waypoint_bounds.py)
# ---------------------------

#: The polar semi-axis less 1 km (the lowest altitude allowed): no path is nearer the centre.
_R_MIN = _A * (1.0 - _F) - 1000.0
_TEN_DAYS_S = 864_000.0


def _arc_bound(lat0, lon0, lat1, lon1):
    """The great-circle arc [m] on a sphere of _R_MIN between the points' geocentric
    directions: no path above the ellipsoid between them is shorter."""
    u, v = _ecef(lat0, lon0, 0.0), _ecef(lat1, lon1, 0.0)
    return _R_MIN * math.atan2(np.linalg.norm(np.cross(u, v)), np.dot(u, v))


def test_the_antipode_is_refused_before_anything_is_built(tmp_path):
    import os
    import subprocess
    import sys
    import time

    profile = tmp_path / "far.yaml"
    profile.write_text(
        "vehicle: car\nimu_rate_hz: 100\n"
        "initial: {lat_deg: 0.5, lon_deg: 0.5, alt_m: 0, heading_deg: 0, speed_mps: 10}\n"
        "segments:\n  - waypoints:\n      points: [{lat_deg: -0.5, lon_deg: -179.5}]\n"
    )
    started = time.perf_counter()
    r = subprocess.run(
        [sys.executable, "-m", "imusim", "generate", "-p", profile, "-o", tmp_path / "out"],
        capture_output=True,
        text=True,
        timeout=60,  # a hang guard only: the refusal takes well under a second of CPU
        env=dict(os.environ),
    )
    elapsed = time.perf_counter() - started
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith(f"error: {profile}: segments[0].waypoints.points[0]: ")
    assert "864000 s" in r.stderr and r.stderr.count("\n") == 1
    # The bound it states is the arc, to the metre.
    bound = _arc_bound(*np.radians([0.5, 0.5, -0.5, -179.5]))
    assert f"{bound:.6g} m" in r.stderr, (bound, r.stderr)
    assert not (tmp_path / "out").exists()
    assert elapsed < 60


@settings(
    max_examples=12,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
@given(
    lat=st.floats(-89.0, 89.0),
    lon=st.floats(-180.0, 180.0),
    speed=st.floats(1.0, 20.0),
    rate=st.sampled_from([100.0, 1000.0, 10000.0]),
)
def test_far_points_are_refused_by_the_bound_they_break(lat, lon, speed, rate):
    """Refused exactly when the independent lower bound on the leg's time breaks a limit
    (10 days, or MAX_EPOCHS epochs at the IMU rate), and then at once; a point the bound does
    not refuse is not refused for that reason (the cheap legs among them are built)."""
    from imusim.profile.model import MAX_EPOCHS

    initial = {**INITIAL, "speed_mps": 5.0}
    d = _arc_bound(*np.radians([initial["lat_deg"], initial["lon_deg"], lat, lon]))
    t_min = d / max(5.0, speed)
    limit = min(_TEN_DAYS_S, (MAX_EPOCHS - 1) / rate)
    assume(abs(t_min - limit) > 0.01 * limit)  # clear of the threshold either way
    assume(t_min > limit or d < 3000.0)  # a far leg within the limits takes long to build
    prof = {
        "vehicle": "car",
        "imu_rate_hz": rate,
        "initial": initial,
        "segments": [
            {"waypoints": {"points": [{"lat_deg": lat, "lon_deg": lon, "speed_mps": speed}]}}
        ],
    }
    try:
        traj = build_trajectory(profile_from_dict(prof))
    except ProfileError as exc:
        text = str(exc)
        breaks = "864000 s" in text or f"{MAX_EPOCHS:,}" in text
        assert breaks == (t_min > limit), (t_min, limit, text)
        return
    assert t_min < limit
    assert traj.duration >= t_min


def test_a_climb_after_a_turn_to_a_near_point_is_flown_before_the_turn():
    """up_m: 5 to a point 300 m away after a turn: the turn-then-climb aim has no fixed point
    there (the climb's ground run moves the aim with the heading), so the leg climbs first, and
    meets the point in height too."""
    for vehicle in ("car", "aircraft"):
        pts = [{"north_m": 300, "east_m": 0, "up_m": 5}]
        d = {
            "vehicle": vehicle,
            "imu_rate_hz": 100,
            "initial": {**INITIAL, "speed_mps": 10.0},
            "segments": [
                {"turn": {"angle_deg": 90, "rate_dps": 10}},
                {"waypoints": {"points": pts}},
            ],
        }
        traj = build_trajectory(profile_from_dict(d))
        t0 = float(traj.segment_starts[1])
        misses = _misses(traj, t0, _tangent_points(traj, t0, pts))
        assert max(misses) < 1e-7, (vehicle, misses)
