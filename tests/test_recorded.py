"""Recorded trajectories: samples fitted by a quintic smoothing spline become the truth."""

from __future__ import annotations

import math

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from motion_checks import assert_within_core_bounds, round_trip_errors

from imusim.core.messages import ProfileError
from imusim.motion.recorded.fit import (
    Recorded,
    RecordedTrajectory,
    format_fit_report,
    load_recorded,
)
from imusim.motion.trajectory import build_trajectory
from imusim.nav import earth
from imusim.nav import quaternion as quat
from imusim.nav.inverse import ideal_imu
from imusim.profile import profile_from_dict

LAT0, LON0 = math.radians(45.0), math.radians(7.0)
R_M, R_N = (float(x) for x in earth.radii(LAT0))
W = 2 * math.pi / 20  # a 300 m circle in 20 s, 94 m/s, and a slow pitch and roll


def _analytic(t):
    n, e = 300 * np.sin(W * t), 300 * (1 - np.cos(W * t))
    u = 5 * np.sin(0.5 * W * t)
    yaw, pitch, roll = W * t, 0.05 * np.sin(0.3 * t), 0.1 * np.sin(0.5 * t)
    return n, e, u, yaw, pitch, roll


def _samples(t, attitude=True):
    n, e, u, yaw, pitch, roll = _analytic(t)
    s = {"t": t, "lat": LAT0 + n / R_M, "lon": LON0 + e / (R_N * math.cos(LAT0)), "alt": 100 + u}
    if attitude:
        s.update(yaw=yaw, pitch=pitch, roll=roll)
    return s


@pytest.fixture(scope="module")
def fitted():
    return RecordedTrajectory(_samples(np.arange(0.0, 40.0 + 1e-9, 0.1)), "car", 0.0, 0.0)


def test_analytic_trajectory_at_10_hz_is_recovered(fitted):
    """Within the quintic's interpolation error, ~1e-4 h^6 max|f^(6)| in the interior (measured
    1.1e-4 and 1.2e-4 at h = 0.4 and 0.2 s; the bound asks 1e-3), plus the rounding of lat and
    lon in radians (1e-16 rad * 6.4e6 m)."""
    h = 0.1
    t = np.linspace(2.0, 38.0, 7001)
    n, e, u, yaw, pitch, roll = _analytic(t)
    lat, lon, alt = fitted.position(t)
    err = np.hypot((lat - LAT0) * R_M - n, (lon - LON0) * R_N * math.cos(LAT0) - e)
    assert err.max() < 1e-3 * h**6 * 300 * W**6 + 5e-9
    assert np.abs(alt - 100 - u).max() < 1e-3 * h**6 * 5 * (0.5 * W) ** 6 + 1e-9
    m = fitted.motion(t)
    assert np.max(quat.angle_between(m.q, quat.from_euler(yaw, pitch, roll))) < 1e-3 * h**6 * 0.5**6
    # velocity: the derivative loses one power of h
    v_true = np.stack([300 * W * np.cos(W * t), 300 * W * np.sin(W * t)], -1)
    assert (
        np.max(np.abs(m.v_ned[:, :2] / _scale(lat, alt) - v_true)) < 1e-3 * h**5 * 300 * W**6 + 1e-8
    )
    assert fitted.fit_report["position_max_m"] < 1e-9


def _scale(lat, alt):
    # the NED velocity on the ellipsoid against the plane's: (R(lat) + h) / R(lat0)
    R_Ml, R_Nl = earth.radii(lat)
    return np.stack([(R_Ml + alt) / R_M, (R_Nl + alt) * np.cos(lat) / (R_N * math.cos(LAT0))], -1)


@pytest.mark.parametrize("rate", [100, 400])
def test_round_trip(fitted, rate):
    assert_within_core_bounds(round_trip_errors(fitted, rate))


def test_finite_differences_match_the_rates(fitted):
    """Central differences with h = 1e-3 s: error h^2/6 times the third derivative (300 W^4 =
    2.9 m/s^4 for the velocity's, ~0.05 rad/s^3 for attitude's) plus rounding (1e-16 * 1e2 / h)."""
    h = 1e-3
    t = np.linspace(1.0, 39.0, 377)
    m = fitted.motion(t)
    a_fd = (fitted.velocity(t + h) - fitted.velocity(t - h)) / (2 * h)
    assert np.max(np.abs(a_fd - m.a_ned)) < h**2 / 6 * 300 * W**4 * 1.2 + 1e-9
    lat_p, lon_p, alt_p = fitted.position(t + h)
    lat_m, lon_m, alt_m = fitted.position(t - h)
    assert np.max(np.abs(-(alt_p - alt_m) / (2 * h) - m.v_ned[:, 2])) < 1e-8
    lat, _, alt = fitted.position(t)
    R_Ml, _ = earth.radii(lat)
    # position's third derivative 300 W^3 = 9.3 m/s^3, plus rounding of lat: 1.1e-16 rad / 2h *
    # 6.4e6 m = 3.5e-7 m/s
    tol = h**2 / 6 * 300 * W**3 * 1.2 + 1e-6
    assert np.max(np.abs((lat_p - lat_m) / (2 * h) * (R_Ml + alt) - m.v_ned[:, 0])) < tol
    dq = (fitted.motion(t + h).q - fitted.motion(t - h).q) / (2 * h)
    w_fd = 2.0 * quat.multiply(quat.conjugate(m.q), dq)[:, 1:]
    assert np.max(np.abs(w_fd - m.w_nb_b)) < h**2 / 6 * 0.1 + 1e-10


def test_imusim_truth_parquet_reproduces_the_truth(tmp_path):
    d = {
        "vehicle": "car",
        "imu_rate_hz": 100,
        "initial": {"lat_deg": 45.0, "lon_deg": 7.0, "alt_m": 300.0},
        "segments": [
            {"accelerate": {"to_speed_mps": 15, "accel_mps2": 1.5}},
            {"turn": {"angle_deg": 90, "rate_dps": 10}},
            {"climb": {"to_alt_m": 305, "angle_deg": 2}},
            {"straight": {"duration_s": 5}},
        ],
    }
    traj = build_trajectory(profile_from_dict(d))
    c = ideal_imu(traj, traj.epoch_times(100))
    # A bare table, without the unit metadata of a dataset's truth.parquet: the profile says
    # what it is (auto would read its angles in the default degrees).
    pq.write_table(pa.table(c), tmp_path / "truth.parquet")
    rt = load_recorded(Recorded(file=str(tmp_path / "truth.parquet"), format="imusim"), "car")
    assert rt.attitude_recorded
    t = np.linspace(0.0, traj.duration, 20_001)
    la, lo, al = traj.position(t)
    lb, lob, alb = rt.position(t)
    err = np.hypot((la - lb) * R_M, (lo - lob) * R_N * math.cos(LAT0))
    assert err.max() < 1e-6 and np.abs(al - alb).max() < 1e-6
    assert np.max(quat.angle_between(traj.motion(t).q, rt.motion(t).q)) < 1e-6
    assert rt.fit_report["position_max_m"] < 1e-9
    assert "position residual RMS" in format_fit_report(rt.fit_report)


def test_smoothing_from_the_noise_level():
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 40.0 + 1e-9, 0.1)
    s = _samples(t)
    sigma = 0.05
    noisy = dict(s)
    noisy["lat"] = s["lat"] + rng.normal(0, sigma, len(t)) / R_M
    noisy["lon"] = s["lon"] + rng.normal(0, sigma, len(t)) / (R_N * math.cos(LAT0))
    noisy["alt"] = s["alt"] + rng.normal(0, sigma, len(t))
    rt = RecordedTrajectory(noisy, "car", sigma, 1e-4)
    rep = rt.fit_report
    # residual sum of squares <= N sigma^2 per axis: the 3-D RMS is at most sqrt(3) sigma
    assert 0.5 * sigma < rep["position_rms_m"] <= math.sqrt(3) * sigma * (1 + 1e-3)
    tt = np.linspace(2.0, 38.0, 2001)
    n, e, *_ = _analytic(tt)
    lat, lon, _ = rt.position(tt)
    err = np.hypot((lat - LAT0) * R_M - n, (lon - LON0) * R_N * math.cos(LAT0) - e)
    assert np.sqrt(np.mean(err**2)) < sigma  # the spline averages the noise down


def test_attitude_from_the_vehicle_model(tmp_path):
    t = np.arange(0.0, 30.0 + 1e-9, 0.1)
    s = _samples(t, attitude=False)
    rows = ["time_ms,latitude,longitude,height"]
    rows += [
        f"{1000 * a:.3f},{math.degrees(b):.12f},{math.degrees(c):.12f},{d:.6f}"
        for a, b, c, d in zip(s["t"], s["lat"], s["lon"], s["alt"], strict=True)
    ]
    path = tmp_path / "track.csv"
    path.write_text("\n".join(rows) + "\n")
    spec = Recorded(
        file=str(path),
        columns={"t": "time_ms", "lat": "latitude", "lon": "longitude", "alt": "height"},
        time_unit="ms",
        position_noise_m=1e-3,
        attitude_noise_deg=0.01,
    )
    rt = load_recorded(spec, "car")
    assert not rt.attitude_recorded
    m = rt.motion(np.array([5.0, 12.0]))
    v = m.v_ned
    assert np.max(np.abs(quat.wrap_pi(m.yaw - np.arctan2(v[:, 1], v[:, 0])))) < 1e-3
    assert np.max(np.abs(m.roll)) < 1e-12


def _csv(tmp_path, t, lat, lon, alt):
    rows = ["t,lat,lon,alt"]
    rows += [",".join(repr(float(x)) for x in r) for r in zip(t, lat, lon, alt, strict=True)]
    p = tmp_path / "bad.csv"
    p.write_text("\n".join(rows) + "\n")
    return Recorded(file=str(p))


@pytest.mark.parametrize(
    ("edit", "fragment"),
    [
        # sample i (0-based) is on line i + 2 of the file: line 1 is the header
        (lambda d: d["t"].__setitem__(7, d["t"][6] - 0.05), "line 9: time goes backwards"),
        (lambda d: d["t"].__setitem__(slice(9, None), d["t"][9:] + 5.0), "line 11: a gap of 5.1"),
        (lambda d: d["lat"].__setitem__(12, d["lat"][12] + 0.1), "line 14: the position jumps"),
        (lambda d: d["alt"].__setitem__(4, np.nan), "line 6: alt is not a finite number"),
    ],
)
def test_bad_samples_are_refused(tmp_path, edit, fragment):
    t = np.arange(0.0, 3.0, 0.1)
    d = {
        "t": t.copy(),
        "lat": np.full(t.shape, 45.0) + 1e-5 * t,
        "lon": np.full(t.shape, 7.0),
        "alt": np.full(t.shape, 100.0),
    }
    edit(d)
    with pytest.raises(ProfileError) as exc:
        load_recorded(_csv(tmp_path, d["t"], d["lat"], d["lon"], d["alt"]), "car", source="p.yaml")
    text = str(exc.value)
    assert text.startswith(f"p.yaml: trajectory.file: {tmp_path / 'bad.csv'}: "), text
    assert fragment in text, text
    assert "\n" not in text


def test_kitti_and_euroc_readers(tmp_path):
    oxts = tmp_path / "drive" / "oxts"
    (oxts / "data").mkdir(parents=True)
    stamps = []
    for i in range(12):
        stamps.append(f"2011-09-26 13:02:{25 + i * 0.1:012.9f}")
        # lat lon alt roll pitch yaw (KITTI: yaw from east, counter-clockwise), then 24 more
        vals = [45.0 + 1e-6 * i, 7.0, 100.0, 0.01, 0.02, 0.0] + [0.0] * 24
        (oxts / "data" / f"{i:010d}.txt").write_text(" ".join(f"{v:.12g}" for v in vals))
    (oxts / "timestamps.txt").write_text("\n".join(stamps) + "\n")
    rt = load_recorded(Recorded(file=str(tmp_path / "drive"), format="kitti"), "car")
    m = rt.motion(np.array([0.5]))
    assert abs(math.degrees(m.yaw[0]) - 90.0) < 1e-9  # KITTI yaw 0 = east = NED heading 90
    assert abs(m.pitch[0] + 0.02) < 1e-9 and abs(m.roll[0] - 0.01) < 1e-9
    assert rt.duration == pytest.approx(1.1, abs=1e-9)

    rows = ["#timestamp,p_x,p_y,p_z,q_w,q_x,q_y,q_z"]
    for i in range(12):
        rows.append(f"{1403636579758555392 + i * 5_000_000},{0.01 * i},{0.0},{0.0},1,0,0,0")
    (tmp_path / "gt.csv").write_text("\n".join(rows) + "\n")
    spec = Recorded(
        file=str(tmp_path / "gt.csv"), format="euroc", origin={"lat_deg": 47.0, "lon_deg": 8.5}
    )
    rt = load_recorded(spec, "static")
    v = rt.velocity(np.array([0.02]))
    # x of R = east, 2 m/s; R is a tangent plane, so 4 cm east of the origin its x axis is
    # turned from the local east by ~ d tan(lat) / R = 7e-9 rad (v_n ~ 1.3e-8 m/s).
    assert abs(v[0, 1] - 2.0) < 1e-6 and abs(v[0, 0]) < 1e-7
    with pytest.raises(ProfileError, match="needs an origin"):
        load_recorded(Recorded(file=str(tmp_path / "gt.csv"), format="euroc"), "static")
    with pytest.raises(Exception, match="unknown_key|Extra inputs"):
        Recorded(file="x.csv", unknown_key=1)


def test_a_recorded_trajectory_from_a_yaml_profile(tmp_path):
    """The ``trajectory:`` block end to end: the profile names a truth.parquet, generate flies
    the fitted spline, the manifest carries the fit's residuals, verify closes the round trip."""
    import json

    from click.testing import CliRunner

    import imusim
    from imusim.cli import main

    source = imusim.generate("car", tmp_path / "src", imu="ideal", duration_s=60)
    profile = tmp_path / "replay.yaml"
    profile.write_text(
        "vehicle: car\nimu_rate_hz: 100\n"
        f"trajectory: {{file: {source / 'truth.parquet'}, format: imusim}}\n"
    )
    r = CliRunner().invoke(main, ["generate", "-p", str(profile), "-o", str(tmp_path / "out")])
    assert r.exit_code == 0, r.output
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    fit = manifest["trajectory_fit"]
    assert fit["samples"] == 6001 and fit["position_max_m"] < 1e-6
    r = CliRunner().invoke(main, ["verify", str(tmp_path / "out"), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["horizontal_m"] < 1e-6
    bad = tmp_path / "bad.yaml"
    bad.write_text(profile.read_text() + "segments: [{hold: {duration_s: 1}}]\n")
    r = CliRunner().invoke(main, ["generate", "-p", str(bad), "-o", str(tmp_path / "x")])
    assert r.exit_code == 2 and "not both" in r.output and not (tmp_path / "x").exists()
