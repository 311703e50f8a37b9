"""The classic strapdown test motions of a static platform: spin, coning, sculling.

Their truth is closed form (``docs/motion.md``); the tests show the ideal IMU round trip, finite
differences of the truth against its rates, and that imusim's own increments-only strapdown
(two-sample coning and sculling) drifts exactly as Savage's analysis says.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from motion_checks import assert_within_core_bounds, round_trip_errors

from imusim.core.messages import ProfileError
from imusim.motion.trajectory import build_trajectory
from imusim.nav import mechanization as mech
from imusim.nav import quaternion as quat
from imusim.nav.inverse import ideal_imu
from imusim.profile import profile_from_dict

INITIAL = {"lat_deg": 45.0, "lon_deg": 7.0, "alt_m": 300.0}


def _traj(segments, rate=100, initial=INITIAL):
    d = {"vehicle": "static", "imu_rate_hz": rate, "initial": initial, "segments": segments}
    return build_trajectory(profile_from_dict(d))


def _truth(traj, rate):
    c = ideal_imu(traj, traj.epoch_times(rate))
    return c, {k: v[0] for k, v in c.items()}


def _q(c):
    return np.stack([c[k] for k in ("q_w", "q_x", "q_y", "q_z")], -1)


# -- Savage's drift of the n-sample algorithms (docs/motion.md) --------------------------------
def coning_drift_rate(alpha, freq, rate, two_sample=True):
    """Drift rate [rad/s] about the cone axis of imusim's coning algorithm, all orders.

    Classical coning is symmetric under a turn about the cone axis (shifting the phase by psi is
    conjugating by R_z(psi)), so the error of every step, carried into the reference frame, is
    the same vector turned by the phase: its axial component is the drift per step.  It is
    evaluated at phase 0 from the closed forms: Q(phi) = [cos(a/2), sin(a/2) (cos phi, sin phi,
    0)], the exact increment Q(0)* Q(delta), the gyro increments dtheta(a, b) = sin(a)
    (u(b) - u(a)) - (1 - cos a)(b - a) e3 (b - a in phase), and the algorithm's
    phi = dtheta_k + dtheta_{k-1} x dtheta_k / 12 (or dtheta_k alone).
    """
    d = 2.0 * math.pi * freq / rate
    c, s = math.cos(0.5 * alpha), math.sin(0.5 * alpha)

    def cone(p):
        return np.array([[c, s * math.cos(p), s * math.sin(p), 0.0]])

    def dtheta(a, b):
        sa = math.sin(alpha)
        return np.array(
            [
                sa * (math.cos(b) - math.cos(a)),
                sa * (math.sin(b) - math.sin(a)),
                -(1.0 - math.cos(alpha)) * (b - a),
            ]
        )

    exact = quat.multiply(quat.conjugate(cone(0.0)), cone(d))
    phi = dtheta(0.0, d)
    if two_sample:
        phi = phi + np.cross(dtheta(-d, 0.0), phi) / 12.0
    step = quat.multiply(quat.from_rotvec(phi[None]), quat.conjugate(exact))
    ref = quat.multiply(cone(0.0), quat.multiply(step, quat.conjugate(cone(0.0))))
    return float(quat.to_rotvec(ref)[0, 2]) * rate


def sculling_drift_rate(theta, accel, freq, rate):
    """Velocity drift rate [m/s^2] of imusim's two-sample sculling, first order in theta.

    (A theta / delta) [(sin delta - delta) / 2 + (2 sin delta - sin 2 delta) / 12], delta =
    2 pi f / rate: the phase average of the algorithm's error per step (docs/motion.md); it is
    -A theta delta^4 / 60 to leading order, Savage's (Omega dt)^4 for the two-sample algorithm.
    """
    d = 2.0 * math.pi * freq / rate
    return (
        accel * theta * ((math.sin(d) - d) / 2.0 + (2.0 * math.sin(d) - math.sin(2 * d)) / 12.0) / d
    )


def _drift(err, rate, freq, t1, t2):
    """Mean rate of an error vector between two epochs at the same phase of the cycle.

    The error of a periodic motion is a drift plus a part periodic in the cycle; over whole
    periods the periodic part cancels exactly.
    """
    k1 = round(t1 * rate)
    per = round(rate / freq)
    k2 = k1 + per * ((round(t2 * rate) - k1) // per)
    return (err[k2] - err[k1]) / ((k2 - k1) / rate)


@pytest.mark.parametrize(("freq", "alpha_deg"), [(5.0, 1.0), (10.0, 1.0), (2.0, 4.0), (20.0, 0.5)])
def test_coning_drift_of_two_sample_strapdown(freq, alpha_deg):
    rate = 100
    seg = {"coning": {"half_angle_deg": alpha_deg, "frequency_hz": freq, "duration_s": 12.0}}
    traj = _traj([seg], rate)
    c, ini = _truth(traj, rate)
    nav = mech.strapdown(c, ini)
    err = quat.to_rotvec(quat.multiply(nav.q, quat.conjugate(_q(c))))  # NED frame
    drift = _drift(err, rate, freq, 2.0, 11.0)
    alpha = math.radians(alpha_deg)
    exact = coning_drift_rate(alpha, freq, rate)
    # The platform is level at heading 0: the cone axis (body z) is down.
    assert abs(drift[2] / exact - 1.0) < 0.01, (drift, exact)
    assert np.hypot(drift[0], drift[1]) < 0.01 * abs(exact)
    delta = 2.0 * math.pi * freq / rate
    if alpha < 0.1 * delta < 0.07:  # the series holds where alpha^2 << delta^2 << 1
        omega = 2.0 * math.pi * freq
        series = -omega * alpha**2 * delta**4 / 60.0 * (1.0 - 5.0 * delta**2 / 42.0)
        assert abs(exact / series - 1.0) < 0.01


def test_one_sample_algorithm_drifts_as_predicted():
    """A one-sample attitude update (phi = dtheta, no coning correction) on the same increments
    drifts by the one-sample rate: measured against imusim's two-sample strapdown, whose own
    drift is known, the difference is eps_1 - eps_2 (both share the Earth rate and the frame)."""
    rate, freq, alpha_deg = 100, 5.0, 1.0
    seg = {"coning": {"half_angle_deg": alpha_deg, "frequency_hz": freq, "duration_s": 12.0}}
    traj = _traj([seg], rate)
    c, ini = _truth(traj, rate)
    dth = np.stack([c[f"dtheta_{a}"] for a in "xyz"], -1)[1:]
    q1 = quat.cumulative_product(quat.from_rotvec(dth))  # body attitude in the start frame
    prev = np.vstack([np.zeros((1, 3)), dth[:-1]])
    q2 = quat.cumulative_product(quat.from_rotvec(dth + np.cross(prev, dth) / 12.0))
    err = quat.to_rotvec(quat.multiply(q1, quat.conjugate(q2)))  # start frame: z is the cone axis
    err = np.vstack([np.zeros((1, 3)), err])
    drift = _drift(err, rate, freq, 2.0, 11.0)
    alpha = math.radians(alpha_deg)
    expected = coning_drift_rate(alpha, freq, rate, False) - coning_drift_rate(alpha, freq, rate)
    assert abs(drift[2] / expected - 1.0) < 0.01, (drift, expected)


def test_coning_drift_formulas_leading_order():
    """The all-orders formula reduces to Savage's series (alpha^2 << delta^2 << 1).

    One-sample: -Omega (1 - cos a)(1 - sin d / d) = -Omega a^2 d^2 / 12 (1 - d^2 / 20);
    two-sample: -Omega a^2 d^4 / 60 (1 - 5 d^2 / 42), the same series as sculling's.
    """
    alpha, freq, rate = math.radians(0.2), 4.0, 100.0
    omega, d = 2.0 * math.pi * freq, 2.0 * math.pi * freq / rate
    one = coning_drift_rate(alpha, freq, rate, two_sample=False)
    assert abs(one / (-omega * (1.0 - math.cos(alpha)) * (1.0 - math.sin(d) / d)) - 1.0) < 1e-3
    assert abs(one / (-omega * alpha**2 * d**2 / 12.0) - 1.0) < 1e-2
    two = coning_drift_rate(alpha, freq, rate)
    assert abs(two / (-omega * alpha**2 * d**4 / 60.0 * (1.0 - 5.0 * d**2 / 42.0)) - 1.0) < 1e-3
    s_rate = sculling_drift_rate(alpha, 1.0, freq, rate)
    assert abs(s_rate / (-alpha * d**4 / 60.0 * (1.0 - 5.0 * d**2 / 42.0)) - 1.0) < 1e-3
    # The true rate about the cone axis, which the gyro sees and the algorithm must cancel.
    traj = _traj([{"coning": {"half_angle_deg": 3.0, "frequency_hz": 2.0, "duration_s": 4.0}}])
    m = traj.motion(np.array([2.0]))
    assert (
        abs(-m.w_nb_b[0, 2] / (2 * math.pi * 2.0 * (1 - math.cos(math.radians(3.0)))) - 1) < 1e-12
    )


@pytest.mark.parametrize(("freq", "theta_deg"), [(5.0, 1.0), (10.0, 1.0), (20.0, 0.5)])
def test_sculling_drift_of_two_sample_strapdown(freq, theta_deg):
    rate, accel = 100, 1.0
    seg = {
        "sculling": {
            "angle_amplitude_deg": theta_deg,
            "accel_amplitude_mps2": accel,
            "frequency_hz": freq,
            "duration_s": 12.0,
        }
    }
    traj = _traj([seg], rate)
    c, ini = _truth(traj, rate)
    nav = mech.strapdown(c, ini)
    err = nav.v_ned - np.stack([c[k] for k in ("v_n", "v_e", "v_d")], -1)
    drift = _drift(err, rate, freq, 2.0, 11.0)
    expected = sculling_drift_rate(math.radians(theta_deg), accel, freq, rate)
    # Angle about body z (down), acceleration along body x (north): the error is along east.
    assert abs(drift[1] / expected - 1.0) < 0.01, (drift, expected)
    assert abs(drift[0]) < 0.01 * abs(expected) and abs(drift[2]) < 0.01 * abs(expected)


# Gentle enough for the core bounds at 100 Hz with either version of the reference integrator
# (the committed one holds them for a 2 deg cone to 0.4 Hz; docs/motion.md gives the limits).
ROUND_TRIP_SEGMENTS = {
    "coning": {"coning": {"half_angle_deg": 2.0, "frequency_hz": 0.4, "duration_s": 20.0}},
    "sculling": {
        "sculling": {
            "axis": "x",
            "linear_axis": "y",
            "angle_amplitude_deg": 2.0,
            "accel_amplitude_mps2": 1.0,
            "frequency_hz": 1.0,
            "duration_s": 20.0,
        }
    },
    "spin": {"spin": {"axis": [1, 2, 3], "rate_dps": 90.0, "duration_s": 10.0, "ramp_s": 1.0}},
}
TILTED = {**INITIAL, "heading_deg": 30.0, "pitch_deg": 5.0, "roll_deg": -10.0}


@pytest.mark.parametrize("rate", [100, 400])
@pytest.mark.parametrize("kind", sorted(ROUND_TRIP_SEGMENTS))
def test_round_trip(kind, rate):
    segs = [{"hold": {"duration_s": 1.0}}, ROUND_TRIP_SEGMENTS[kind], {"hold": {"duration_s": 1.0}}]
    traj = _traj(segs, 100, TILTED)
    c, ini = _truth(traj, rate)
    assert_within_core_bounds(round_trip_errors(traj, rate, c, ini))


@pytest.mark.parametrize("kind", sorted(ROUND_TRIP_SEGMENTS))
def test_finite_differences_match_the_rates(kind):
    """Central differences of the truth against its closed-form rates.

    The error of a central difference is h^2 / 6 times the third derivative: Omega^3 alpha for
    the attitude, Omega^2 A for the acceleration (plus rounding eps |q| / h).
    """
    seg = {
        "coning": {"coning": {"half_angle_deg": 5.0, "frequency_hz": 3.0, "duration_s": 6.0}},
        "sculling": {
            "sculling": {
                "angle_amplitude_deg": 5.0,
                "accel_amplitude_mps2": 2.0,
                "frequency_hz": 3.0,
                "duration_s": 6.0,
            }
        },
        "spin": ROUND_TRIP_SEGMENTS["spin"],
    }[kind]
    traj = _traj([seg], 100, TILTED)
    h = 1e-5
    t = np.linspace(0.3, traj.duration - 0.3, 97)
    m = traj.motion(t)
    dq = (traj.motion(t + h).q - traj.motion(t - h).q) / (2 * h)
    w_fd = 2.0 * quat.multiply(quat.conjugate(m.q), dq)[:, 1:]
    omega = 2 * math.pi * 3.0
    tol_w = h**2 / 6 * omega**3 * math.radians(5.0) * 10 + 1e-16 / h * 10
    assert np.max(np.abs(w_fd - m.w_nb_b)) < max(tol_w, 1e-9)
    a_fd = (traj.velocity(t + h) - traj.velocity(t - h)) / (2 * h)
    assert np.max(np.abs(a_fd - m.a_ned)) < h**2 / 6 * omega**3 * 2.0 / omega * 10 + 1e-9
    lat, lon, alt = (np.asarray(x) for x in traj.position(np.concatenate([t - h, t + h])))
    v_alt = -(alt[len(t) :] - alt[: len(t)]) / (2 * h)
    assert np.max(np.abs(v_alt - m.v_ned[:, 2])) < 1e-6


def test_coning_and_sculling_end_where_they_started():
    q0 = None
    for seg in (ROUND_TRIP_SEGMENTS["coning"], ROUND_TRIP_SEGMENTS["sculling"]):
        traj = _traj([seg], 100, TILTED)
        m = traj.motion(np.array([0.0, traj.duration]))
        assert quat.angle_between(m.q[:1], m.q[1:])[0] < 1e-12
        assert np.max(np.abs(m.w_nb_b)) < 1e-12 and np.max(np.abs(m.v_ned)) < 1e-12
        q0 = m.q[0] if q0 is None else q0
    # Spin: turns by rate * (duration - ramp) about the axis.
    traj = _traj([{"spin": {"axis": "z", "rate_dps": 90.0, "duration_s": 5.0, "ramp_s": 1.0}}])
    m = traj.motion(np.array([traj.duration]))
    assert abs(math.degrees(m.yaw[0]) - (90.0 * 4.0 - 360.0)) < 1e-9
    assert traj.motion(np.array([2.5])).w_nb_b[0, 2] == pytest.approx(math.radians(90.0), 1e-15)


@pytest.mark.parametrize(
    ("seg", "fragment"),
    [
        (
            {"coning": {"half_angle_deg": 0, "frequency_hz": 1, "duration_s": 4}},
            "segments[0].coning.half_angle_deg",
        ),
        (
            {"coning": {"half_angle_deg": 1, "frequency_hz": 30, "duration_s": 4}},
            "segments[0].coning.frequency_hz: 30 Hz is above a quarter of the IMU rate",
        ),
        (
            {"coning": {"half_angle_deg": 1, "frequency_hz": 1, "duration_s": 4, "ramp": 1}},
            "segments[0].coning",
        ),
        (
            {
                "sculling": {
                    "axis": "z",
                    "linear_axis": "-z",
                    "angle_amplitude_deg": 1,
                    "accel_amplitude_mps2": 1,
                    "frequency_hz": 1,
                    "duration_s": 4,
                }
            },
            "segments[0].sculling.linear_axis: must not be parallel to axis",
        ),
        (
            {"spin": {"axis": "w", "rate_dps": 10, "duration_s": 4}},
            "segments[0].spin.axis: must be one of x, y, z",
        ),
        (
            {"spin": {"axis": "z", "rate_dps": 10, "duration_s": 4, "ramp_s": 3}},
            "segments[0].spin.ramp_s",
        ),
    ],
)
def test_bad_keys(seg, fragment):
    with pytest.raises(ProfileError) as exc:
        _traj([seg])
    assert fragment in str(exc.value), str(exc.value)


def test_a_car_cannot_cone():
    d = {
        "vehicle": "car",
        "imu_rate_hz": 100,
        "initial": INITIAL,
        "segments": [{"coning": {"half_angle_deg": 1, "frequency_hz": 1, "duration_s": 4}}],
    }
    with pytest.raises(ProfileError, match="a car cannot do 'coning'"):
        profile_from_dict(d)
