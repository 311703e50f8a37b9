"""The ideal IMU against independent derivations.

* closed form: a stationary platform reads f^b = -C_n^b [0, 0, gamma] and w^b = C_n^b omega_ie^n;
* central finite differences of the truth's velocity and attitude, with Earth rate, transport
  rate and gravity added back by hand (the step size sets the tolerance);
* position against an adaptive DOP853 integration of r_dot = D v;
* increments against adaptive quadrature (scipy.integrate.quad) of the continuous rates.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import quad, solve_ivp
from scipy.spatial.transform import Rotation
from strategies import moving_profile, static_profile

from imusim.motion.trajectory import build_trajectory
from imusim.nav import earth
from imusim.nav.inverse import body_rates, ideal_imu
from imusim.profile import profile_from_dict

H = 1e-4  # finite-difference step [s]


def _build(d):
    return build_trajectory(profile_from_dict(d, source="<hypothesis>"))


def _truth(traj, t):
    lat, lon, alt = traj.position(t)
    m = traj.motion(t)
    return lat, lon, alt, m


def _fd_rates(traj, t):
    """f_ib^b and w_ib^b from central differences of velocity and attitude, built by hand."""
    lat, _, alt, m = _truth(traj, t)
    v_p = traj.velocity(t + H)
    v_m = traj.velocity(t - H)
    a_fd = (v_p - v_m) / (2 * H)
    R = Rotation.from_quat(m.q, scalar_first=True)  # C_b^n
    R_p = Rotation.from_quat(traj.motion(t + H).q, scalar_first=True)
    R_m = Rotation.from_quat(traj.motion(t - H).q, scalar_first=True)
    # w_nb^b: the body rotation over +-H seen from the body, divided by the time.
    w_nb = (R_m.inv() * R_p).as_rotvec() / (2 * H)
    R_M, R_N = earth.radii(lat)
    vn, ve = m.v_ned[:, 0], m.v_ned[:, 1]
    w_ie = np.stack([earth.OMEGA_IE * np.cos(lat), 0 * lat, -earth.OMEGA_IE * np.sin(lat)], -1)
    w_en = np.stack([ve / (R_N + alt), -vn / (R_M + alt), -ve * np.tan(lat) / (R_N + alt)], -1)
    g = np.zeros_like(a_fd)
    g[:, 2] = earth.normal_gravity(lat, alt)
    f_n = a_fd - g + np.cross(w_en + 2 * w_ie, m.v_ned)
    f_b = R.inv().apply(f_n)
    w_b = w_nb + R.inv().apply(w_ie + w_en)
    return f_b, w_b


@settings(max_examples=40, deadline=None)
@given(
    lat=st.floats(-89.0, 89.0),
    alt=st.floats(-400.0, 1e4),
    yaw=st.floats(-180.0, 180.0),
    pitch=st.floats(-89.9, 89.9),
    roll=st.floats(-180.0, 180.0),
)
def test_stationary_closed_form(lat, alt, yaw, pitch, roll):
    traj = _build(
        {
            "vehicle": "static",
            "imu_rate_hz": 10,
            "initial": {
                "lat_deg": lat,
                "lon_deg": 10.0,
                "alt_m": alt,
                "heading_deg": yaw,
                "pitch_deg": pitch,
                "roll_deg": roll,
            },
            "segments": [{"hold": {"duration_s": 2.0}}],
        }
    )
    t = np.array([0.0, 0.7, 2.0])
    c = ideal_imu(traj, t)
    C_nb = Rotation.from_euler("ZYX", [yaw, pitch, roll], degrees=True).inv()
    la = np.radians(lat)
    gamma = earth.normal_gravity(la, alt)
    f_expect = C_nb.apply([0.0, 0.0, -gamma])
    w_expect = C_nb.apply([earth.OMEGA_IE * np.cos(la), 0.0, -earth.OMEGA_IE * np.sin(la)])
    f = np.stack([c["f_x"], c["f_y"], c["f_z"]], -1)
    w = np.stack([c["w_x"], c["w_y"], c["w_z"]], -1)
    assert np.max(np.abs(f - f_expect)) < 1e-9
    assert np.max(np.abs(w - w_expect)) < 1e-9
    # Increments of constant rates are rate * interval.
    dv = np.stack([c["dv_x"], c["dv_y"], c["dv_z"]], -1)
    assert np.max(np.abs(dv[2] - f_expect * 1.3)) < 1e-12
    assert np.all(c["alt"] == alt) or np.max(np.abs(c["alt"] - alt)) < 1e-9


def _away_from_breakpoints(traj, t):
    """Drop times within 2H of a breakpoint, where the jerk may jump and a central difference
    errs by H/4 times the jump (continuity there is tested on its own)."""
    d = np.min(np.abs(t[:, None] - traj.breakpoints[None, :]), axis=1)
    return t[d > 2 * H]


def _check_fd(traj, t):
    t = _away_from_breakpoints(traj, t)
    f_fd, w_fd = _fd_rates(traj, t)
    lat, _, alt, m = _truth(traj, t)
    f, w = body_rates(lat, alt, m.v_ned, m.a_ned, m.q, m.w_nb_b)
    # A central difference errs by H^2/6 times the third derivative of what is differenced: the
    # NED velocity for f, the attitude (whose error shows as the second derivative of the body
    # rate) for w.  Bound both from coarse differences over the whole run (times 2 for safety);
    # add rounding, eps |v| / H.
    grid = np.linspace(0.0, traj.duration, int(traj.duration * 200) + 4)
    lat_g, _, alt_g, mg = _truth(traj, grid)
    _, wg = body_rates(lat_g, alt_g, mg.v_ned, mg.a_ned, mg.q, mg.w_nb_b)
    h = grid[1] - grid[0]
    v3 = np.max(np.abs(np.diff(mg.v_ned, 3, axis=0))) / h**3
    w2 = np.max(np.abs(np.diff(wg, 2, axis=0))) / h**2
    assert np.max(np.abs(f - f_fd)) < 2 * H**2 / 6 * v3 + 1e-8
    assert np.max(np.abs(w - w_fd)) < 2 * H**2 / 6 * w2 + 1e-10


@pytest.mark.parametrize("name", ["car", "aircraft", "calibration"])
def test_shipped_profiles_match_finite_differences(trajectories, name):
    traj = trajectories(name)
    rng = np.random.default_rng(1)
    t = np.concatenate([rng.uniform(H, traj.duration - H, 400), traj.breakpoints[1:-1] + 3 * H])
    _check_fd(traj, np.clip(t, H, traj.duration - H))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(d=st.one_of(moving_profile(), static_profile()), seed=st.integers(0, 2**31))
def test_random_profiles_match_finite_differences(d, seed):
    traj = _build(d)
    rng = np.random.default_rng(seed)
    t = np.concatenate([rng.uniform(H, traj.duration - H, 100), traj.breakpoints[1:-1] + 3 * H])
    _check_fd(traj, np.clip(t, H, traj.duration - H))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(d=st.one_of(moving_profile(), static_profile()))
def test_rates_are_continuous_at_breakpoints(d):
    traj = _build(d)
    b = traj.breakpoints[1:-1]
    if b.size == 0:
        return
    eps = 1e-9
    lat, _, alt, _ = _truth(traj, b)
    rates = []
    for s in (-eps, eps):
        m = traj.motion(b + s)
        rates.append(body_rates(lat, alt, m.v_ned, m.a_ned, m.q, m.w_nb_b))
    # Across 2 eps a continuous rate moves by at most 2 eps max|rate'| (bounded jerk); bound
    # the derivative from a first difference over the run.  A jump of a step would be ~1e6
    # times larger.
    grid = np.linspace(0.0, traj.duration, int(traj.duration * 200) + 3)
    lat_g, _, alt_g, mg = _truth(traj, grid)
    fg, wg = body_rates(lat_g, alt_g, mg.v_ned, mg.a_ned, mg.q, mg.w_nb_b)
    h = grid[1] - grid[0]
    f1 = np.max(np.abs(np.diff(fg, axis=0))) / h
    w1 = np.max(np.abs(np.diff(wg, axis=0))) / h
    assert np.max(np.abs(rates[0][0] - rates[1][0])) < 4 * eps * f1 + 1e-12
    assert np.max(np.abs(rates[0][1] - rates[1][1])) < 4 * eps * w1 + 1e-14


@pytest.mark.parametrize("name", ["car", "aircraft"])
def test_position_against_adaptive_ode(trajectories, name):
    traj = trajectories(name)
    lat0, lon0, alt0 = (x[0] for x in traj.position(np.array([0.0])))

    def rhs(t, y):
        return earth.geodetic_rate(y[0], y[2], traj.velocity(np.array([t]))[0])

    # Restart at each breakpoint so no step straddles a kink of the velocity.
    y = np.array([lat0, lon0, alt0])
    worst = np.zeros(3)
    bp = traj.breakpoints
    for a, b in zip(bp[:-1], bp[1:], strict=True):
        sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-13, atol=[1e-15, 1e-15, 1e-9])
        y = sol.y[:, -1]
        mine = np.array([x[0] for x in traj.position(np.array([b]))])
        worst = np.maximum(worst, np.abs(mine - y))
    R = earth.A
    assert worst[0] * R < 1e-6 and worst[1] * R < 1e-6 and worst[2] < 1e-6


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(d=moving_profile(), rate=st.sampled_from([10.0, 50.0, 100.0, 200.0]))
def test_increments_against_adaptive_quadrature(d, rate):
    traj = _build(d)
    t = traj.epoch_times(rate)
    c = ideal_imu(traj, t)
    rng = np.random.default_rng(0)
    # Random intervals and every interval that holds a breakpoint.
    split = np.searchsorted(t, traj.breakpoints[1:-1])
    ks = np.unique(
        np.concatenate([rng.integers(1, len(t), 8), split[(split > 0) & (split < len(t))]])
    )[:30]

    def rate_fn(s, col):
        lat, _, alt, m = _truth(traj, np.array([s]))
        f, w = body_rates(lat, alt, m.v_ned, m.a_ned, m.q, m.w_nb_b)
        return {"f": f, "w": w}[col[0]][0, "xyz".index(col[-1])]

    for k in ks:
        a, b = t[k - 1], t[k]
        pts = [p for p in traj.breakpoints if a < p < b]
        for col, inc in (
            ("f_x", "dv_x"),
            ("f_z", "dv_z"),
            ("w_z", "dtheta_z"),
            ("w_x", "dtheta_x"),
        ):
            ref, _ = quad(
                rate_fn, a, b, args=(col,), points=pts or None, epsabs=1e-15, epsrel=1e-13
            )
            scale = max(abs(ref), 1e-3 * (b - a))
            assert abs(c[inc][k] - ref) <= 1e-11 * scale + 1e-15, (k, col)
