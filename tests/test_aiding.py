"""Aiding sensors: GNSS receiver (lever arm, errors, outages, presets), odometer, barometer.

Statistical tolerances follow from the sample size N and are derived where they are used; they
are set at 4.5 standard deviations of the estimator (a false alarm about once in 150,000 checks;
the seeds are fixed, so the tests are deterministic anyway).
"""

from __future__ import annotations

import functools
import hashlib
import math
import textwrap
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from strategies import BASE_PROFILE

from imusim import pipeline
from imusim.cli import main
from imusim.core.streams import stream
from imusim.dataset import load, read_table
from imusim.motion.trajectory import build_trajectory
from imusim.nav import earth
from imusim.nav import quaternion as quat
from imusim.profile import Profile, ProfileError, profile_from_dict
from imusim.sensors.baro import BaroConfig, Barometer
from imusim.sensors.epochs import EpochGrid
from imusim.sensors.gauss_markov import GaussMarkov
from imusim.sensors.gnss import (
    GNSS_COLUMNS,
    GNSS_PRESETS,
    GNSS_TRUE_COLUMNS,
    GnssConfig,
    GnssReceiver,
    antenna_state,
)
from imusim.sensors.odometer import Odometer, OdometerConfig, wheel_speed

ROOT = Path(__file__).resolve().parents[1]
K = 4.5  # tolerance in standard deviations of each estimator

# --------------------------------------------------------------------------------------------------
# Helpers


def _car(segments, imu_rate=100, **extra):
    return {
        "vehicle": "car",
        "imu_rate_hz": imu_rate,
        "initial": {"lat_deg": 45.0, "lon_deg": 7.0, "alt_m": 250.0, "heading_deg": 30.0},
        "segments": segments,
        **extra,
    }


@functools.cache
def long_drive():
    """About 5000 s of driving: straights, turns both ways, hills (a lever arm sees rotation)."""
    segs = [{"hold": {"duration_s": 10}}, {"accelerate": {"to_speed_mps": 15, "accel_mps2": 1.5}}]
    for i in range(56):
        segs += [
            {"straight": {"duration_s": 60}},
            {"turn": {"angle_deg": 90 if i % 2 else -120, "rate_dps": 15}},
            {"climb": {"duration_s": 20, "rate_mps": 1.0 if i % 2 else -1.0}},
        ]
    return build_trajectory(profile_from_dict(_car(segs)))


def run_sensor(sensor, traj, imu_rate, chunk):
    """Feed a sensor the windows a run of ``chunk`` IMU epochs per window would; concatenate."""
    n = traj.n_epochs(imu_rate)
    parts = []
    for k0 in range(0, n, chunk):
        tables = {}
        sensor.apply(traj, float(imu_rate), k0, min(k0 + chunk, n), tables)
        if sensor.name in tables:
            parts.append(tables[sensor.name])
    return {c: np.concatenate([p[c] for p in parts]) for c in parts[0]}


def gnss(**kw):
    """A GNSS config with every error off unless given."""
    zero = {k: 0.0 for k in GNSS_PRESETS["standalone"] if not k.startswith("gm_tau")}
    return GnssConfig(**{**zero, **kw})


def ned_residuals(tab):
    """Measured minus true at the antenna: position [m] along N, E, D and velocity [m/s]."""
    lat, alt = tab["true_lat"], tab["true_alt"]
    r_m, r_n = earth.radii(lat)
    pos = np.stack(
        [
            (tab["lat"] - lat) * (r_m + alt),
            (tab["lon"] - tab["true_lon"]) * (r_n + alt) * np.cos(lat),
            -(tab["alt"] - alt),
        ],
        -1,
    )
    vel = np.stack([tab[f"v_{c}"] - tab[f"true_v_{c}"] for c in "ned"], -1)
    return pos, vel


def autocorr(x, lag):
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


def sha(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


# --------------------------------------------------------------------------------------------------
# Gauss-Markov


def _sequential(u, phi):
    x, out = np.zeros(u.shape[1]), np.empty_like(u)
    for i in range(u.shape[0]):
        x = phi * x + u[i]
        out[i] = x
    return out


@pytest.mark.parametrize(
    "tau, dt",
    [
        (100.0, 0.2),  # long blocks
        (0.25, 0.05),  # 1500-sample blocks
        (0.2 / 0.66, 0.2),  # just past the switch: 65 weights -> blocks of ~450
        (0.2 / 0.67, 0.2),  # just before it: the truncated convolution
        (0.01, 0.2),  # nearly white
        (1e7, 0.01),  # nearly a random constant
    ],
)
def test_gauss_markov_is_the_exact_recursion_in_any_windows(tau, dt):
    n = 5000
    gm = GaussMarkov(stream(3, "test"), [1.0, 0.5, 2.0], tau, dt, 3)
    x = gm.next(n)
    w = stream(3, "test").standard_normal((n, 3))
    u = w * gm.q
    u[0] = w[0] * gm.sigma  # x_0 from the stationary distribution
    assert gm.phi == math.exp(-dt / tau)
    # q = sigma sqrt(1 - phi^2), computed without cancellation when phi is near 1.
    assert np.allclose(gm.q, gm.sigma * math.sqrt(-math.expm1(-2 * dt / tau)), rtol=1e-14, atol=0)
    assert np.allclose(gm.q, gm.sigma * math.sqrt(1.0 - gm.phi**2), rtol=1e-6, atol=0)
    np.testing.assert_allclose(x, _sequential(u, gm.phi), rtol=0, atol=1e-13 * 2.0)
    # Cut into arbitrary windows: bit for bit the same samples.
    again = GaussMarkov(stream(3, "test"), [1.0, 0.5, 2.0], tau, dt, 3)
    cuts = np.random.default_rng(1).integers(1, 700, 40).cumsum()
    parts, i = [], 0
    for c in list(cuts[cuts < n]) + [n]:
        parts.append(again.next(c - i))
        i = c
    assert np.array_equal(np.concatenate(parts), x)


def test_gauss_markov_is_stationary_from_the_first_sample():
    # N = 4000 independent processes. Sample std: relative sd 1/sqrt(2N) = 1.1%. Correlation
    # between samples 0 and 20 (phi^20 = exp(-1)): sd (1 - rho^2)/sqrt(N) = 1.4%.
    sigma, tau, dt, N = 2.0, 2.0, 0.1, 4000
    x = np.array([GaussMarkov(stream(s, "gm"), sigma, tau, dt).next(21)[:, 0] for s in range(N)])
    for k in (0, 1, 20):
        assert abs(x[:, k].std() / sigma - 1) < K / math.sqrt(2 * N)
    rho = np.corrcoef(x[:, 0], x[:, 20])[0, 1]
    assert abs(rho - math.exp(-1)) < K * (1 - math.exp(-2)) / math.sqrt(N)


# --------------------------------------------------------------------------------------------------
# GNSS statistics


def test_gnss_white_noise_has_the_specified_sigma_per_axis():
    traj = long_drive()
    cfg = gnss(
        rate_hz=20, sigma_h_m=1.5, sigma_v_m=3.0, sigma_vel_mps=0.1, lever_arm_m=[1, 0.5, -1]
    )
    tab = run_sensor(GnssReceiver(cfg, seed=11), traj, 100, 40_000)
    pos, vel = ned_residuals(tab)
    N = len(tab["t"])
    assert N > 95_000
    # iid normal: the sample std has relative sd 1/sqrt(2N) (0.22% at N = 1e5); the mean has
    # sd sigma/sqrt(N); the lag-1 autocorrelation of white noise has sd 1/sqrt(N).
    for x, s in [*zip(pos.T, [1.5, 1.5, 3.0], strict=True), *zip(vel.T, [0.1] * 3, strict=True)]:
        assert abs(x.std() / s - 1) < K / math.sqrt(2 * N)
        assert abs(x.mean()) < K * s / math.sqrt(N)
        assert abs(autocorr(x, 1)) < K / math.sqrt(N)
    # The axes are independent: correlation sd 1/sqrt(N).
    assert abs(np.corrcoef(pos[:, 0], pos[:, 1])[0, 1]) < K / math.sqrt(N)


def test_gnss_correlated_error_has_sigma_and_tau_and_the_offset():
    traj = long_drive()
    dt, tau, tau_v = 0.05, 0.25, 0.5
    cfg = gnss(
        rate_hz=20,
        gm_sigma_h_m=2.0,
        gm_sigma_v_m=4.0,
        gm_tau_s=tau,
        gm_sigma_vel_mps=0.2,
        gm_tau_vel_s=tau_v,
        offset_m=[1.0, -2.0, 3.0],
        lever_arm_m=[0.3, 0.2, -1.5],
    )
    tab = run_sensor(GnssReceiver(cfg, seed=12), traj, 100, 40_000)
    pos, vel = ned_residuals(tab)
    N = len(tab["t"])
    for x, s, t_c, off in [
        *zip(pos.T, [2.0, 2.0, 4.0], [tau] * 3, [1.0, -2.0, 3.0], strict=True),
        *zip(vel.T, [0.2] * 3, [tau_v] * 3, [0.0] * 3, strict=True),
    ]:
        phi = math.exp(-dt / t_c)
        # AR(1): the sample variance has relative sd sqrt(2/N (1+phi^2)/(1-phi^2)), so the std
        # has half of it (0.50% for phi = e^-0.2 at N = 1e5, 0.71% for e^-0.1).
        g = (1 + phi**2) / (1 - phi**2)
        assert abs(x.std() / s - 1) < K * math.sqrt(g / (2 * N))
        # The mean's sd is sigma sqrt((1+phi)/((1-phi) N)).
        assert abs(x.mean() - off) < K * s * math.sqrt((1 + phi) / ((1 - phi) * N))
        # Autocorrelation at lag tau/dt is exp(-1); Bartlett's formula for AR(1) gives its sd,
        # sqrt(((1+phi^2)(1-phi^2k)/(1-phi^2) - 2k phi^2k) / N)  (0.0055 at k = 5, N = 1e5).
        k = round(t_c / dt)
        sd = math.sqrt((g * (1 - phi ** (2 * k)) - 2 * k * phi ** (2 * k)) / N)
        assert abs(autocorr(x, k) - math.exp(-1)) < K * sd


# --------------------------------------------------------------------------------------------------
# Lever arm


def _during_turns(traj, rate, min_rate=0.02):
    t = traj.epoch_times(rate)
    m = traj.motion(t)
    return t[np.abs(m.w_nb_b[:, 2]) > min_rate]


@pytest.mark.parametrize("name", ["aircraft", "car"])
def test_lever_arm_is_exact_during_turns(trajectories, name):
    traj = trajectories(name)
    lever = np.array([1.5, -0.7, -2.0])
    tab = run_sensor(
        GnssReceiver(gnss(rate_hz=10, lever_arm_m=lever.tolist()), 0), traj, 100, 40_000
    )
    # With the errors off the measurement is the truth at the antenna.
    for c in GNSS_COLUMNS[1:-1]:
        assert np.array_equal(tab[c], tab[f"true_{c}"])
    assert tab["valid"].all()
    turning = np.isin(tab["t"], _during_turns(traj, 10))
    assert turning.sum() > 100
    t = tab["t"][turning]
    lat, lon, alt = traj.position(t)
    m = traj.motion(t)
    # Position: the antenna seen from the IMU, in body axes, is the lever arm (1e-6 m).
    d_e = earth.geodetic_to_ecef(
        tab["lat"][turning], tab["lon"][turning], tab["alt"][turning]
    ) - earth.geodetic_to_ecef(lat, lon, alt)
    d_n = np.einsum("kij,kj->ki", earth.dcm_ecef_to_ned(lat, lon), d_e)
    d_b = quat.rotate(quat.conjugate(m.q), d_n)
    assert np.max(np.abs(d_b - lever)) < 1e-6
    # Velocity: the time derivative of the antenna's ECEF position, by a 5-point central
    # difference (h = 0.01 s: rounding ~ 2e-9 m / h, truncation ~ h^4), in the antenna's NED.
    h = 0.01

    def r_ant(tt):
        a = antenna_state(traj, tt, lever)
        return earth.geodetic_to_ecef(a[0], a[1], a[2])

    v_e = (r_ant(t - 2 * h) - 8 * r_ant(t - h) + 8 * r_ant(t + h) - r_ant(t + 2 * h)) / (12 * h)
    v_n = np.einsum(
        "kij,kj->ki", earth.dcm_ecef_to_ned(tab["lat"][turning], tab["lon"][turning]), v_e
    )
    v_meas = np.stack([tab[f"v_{c}"][turning] for c in "ned"], -1)
    assert np.max(np.abs(v_meas - v_n)) < 1e-6
    # The textbook v + C_b^n (w_nb^b x l) agrees to first order only (it drops w_en x C l and
    # the rotation between the IMU's and the antenna's NED frames, ~ v |l| / R).
    textbook = m.v_ned + quat.rotate(m.q, quat.cross(m.w_nb_b, np.broadcast_to(lever, (len(t), 3))))
    bound = 3 * np.max(np.linalg.norm(m.v_ned, axis=1)) * np.linalg.norm(lever) / earth.A
    assert np.max(np.abs(textbook - v_meas)) < bound


def test_zero_lever_arm_is_the_trajectory_truth_bit_for_bit(trajectories):
    traj = trajectories("car")
    tab = run_sensor(GnssReceiver(gnss(rate_hz=5), 0), traj, 100, 40_000)
    lat, lon, alt = traj.position(tab["t"])
    v = traj.motion(tab["t"]).v_ned
    for c, ref in [("lat", lat), ("lon", lon), ("alt", alt), ("v_n", v[:, 0]), ("v_d", v[:, 2])]:
        assert np.array_equal(tab[c], ref)


# --------------------------------------------------------------------------------------------------
# Epochs, outages, dropouts


def test_epochs_are_imu_epochs_or_offset_by_the_latency(trajectories):
    traj = trajectories("car")
    imu_t = traj.epoch_times(100)
    tab = run_sensor(GnssReceiver(gnss(rate_hz=20), 0), traj, 100, 777)
    assert np.array_equal(tab["t"], imu_t[::5])  # bit for bit the IMU epochs
    lat_cfg = gnss(rate_hz=3, align="latency", latency_s=0.07)
    tab = run_sensor(GnssReceiver(lat_cfg, 0), traj, 100, 777)
    j = np.arange(len(tab["t"]))
    assert np.array_equal(tab["t"], j / 3 + 0.07)
    assert tab["t"][-1] <= imu_t[-1] < tab["t"][-1] + 1 / 3
    # An odometer may sample faster than the IMU: its own grid, every epoch once.
    odo = run_sensor(Odometer(OdometerConfig(rate_hz=40), 0), traj, 10, 7)
    assert np.array_equal(odo["t"], np.arange(len(odo["t"])) / 40)
    assert odo["t"][-1] == traj.epoch_times(10)[-1]
    # The epoch grid puts every epoch into exactly one window, at any window size.
    grid = EpochGrid(3.0, 0.07, 100.0, len(imu_t))
    for chunk in (1, 7, 33, 1000):
        spans = [grid.window(k, min(k + chunk, len(imu_t))) for k in range(0, len(imu_t), chunk)]
        assert spans[0][0] == 0 and spans[-1][1] == grid.count
        assert all(a[1] == b[0] for a, b in zip(spans, spans[1:], strict=False))


def test_outages_and_dropouts(tmp_path):
    segs = [
        {"hold": {"duration_s": 20}},
        {"accelerate": {"to_speed_mps": 12, "accel_mps2": 1.5}},
        {"straight": {"duration_s": 300}},
    ]
    outages = [{"start_s": 30, "end_s": 60}, {"start_s": 100.4, "end_s": 101.6}]
    prof = profile_from_dict(
        _car(segs, imu_rate=10, gnss={"preset": "sbas", "rate_hz": 5, "outages": outages}),
        default_name="outage",
    )
    out = pipeline.generate(prof, tmp_path / "o")
    g = read_table(out, "gnss")
    for o in outages:
        inside = (g["t"] >= o["start_s"]) & (g["t"] < o["end_s"])
        assert not g["valid"][inside].any()
        # Epochs on a 0.2 s grid: a window [start, end) holds (end - start) * rate of them.
        assert inside.sum() == round((o["end_s"] - o["start_s"]) * 5)
        for c in GNSS_COLUMNS[1:-1]:
            assert np.isnan(g[c][inside]).all()
        for c in GNSS_TRUE_COLUMNS:
            assert np.isfinite(g[c][inside]).all()
    assert g["valid"].sum() == len(g["t"]) - 150 - 6
    assert np.isfinite(g["lat"][g["valid"]]).all()
    # Stored as Parquet nulls, not NaN; pandas sees NaN.
    f = pq.read_table(out / "gnss.parquet")
    assert f.column("lat").null_count == 156 and f.column("true_lat").null_count == 0
    assert f.schema.field("lat").nullable and not f.schema.field("t").nullable
    ds = load(out, verify=True)
    assert ds.gnss["lat"].isna().sum() == 156 and ds.gnss["valid"].dtype == np.bool_

    # Random dropouts: a binomial count, sd sqrt(N p (1 - p)).
    p, N = 0.2, 100_000
    cfg = gnss(rate_hz=20, dropout_probability=p)
    tab = run_sensor(GnssReceiver(cfg, 5), long_drive(), 100, 40_000)
    N = len(tab["t"])
    dropped = (~tab["valid"]).sum()
    assert abs(dropped - p * N) < K * math.sqrt(N * p * (1 - p))
    assert np.isnan(tab["v_e"][~tab["valid"]]).all()


# --------------------------------------------------------------------------------------------------
# Odometer and barometer


def test_odometer_speed_scale_factor_noise_and_zero_when_stopped(trajectories):
    traj = trajectories("car")
    lever = [-1.3, 0.8, 0.3]  # rear right wheel
    plain = OdometerConfig(rate_hz=10, lever_arm_m=lever, scale_factor_percent=0.5, sigma_mps=0)
    tab = run_sensor(Odometer(plain, 0), traj, 100, 40_000)
    stopped = tab["true_speed"] == 0
    assert stopped.sum() > 100 and (tab["speed"][stopped] == 0).all()
    assert np.array_equal(tab["speed"][~stopped], 1.005 * tab["true_speed"][~stopped])
    # The wheel's forward speed: the derivative of the wheel point's ECEF position, in body x.
    t = _during_turns(traj, 10)
    h = 0.01

    def r_wheel(tt):
        lat, lon, alt = traj.position(tt)
        arm = quat.rotate(traj.motion(tt).q, np.broadcast_to(lever, (len(tt), 3)))
        c = earth.dcm_ecef_to_ned(lat, lon)
        return earth.geodetic_to_ecef(lat, lon, alt) + np.einsum("kji,kj->ki", c, arm)

    v_e = (r_wheel(t - 2 * h) - 8 * r_wheel(t - h) + 8 * r_wheel(t + h) - r_wheel(t + 2 * h)) / (
        12 * h
    )
    lat, lon, _ = traj.position(t)
    v_b = quat.rotate(
        quat.conjugate(traj.motion(t).q),
        np.einsum("kij,kj->ki", earth.dcm_ecef_to_ned(lat, lon), v_e),
    )
    assert np.max(np.abs(wheel_speed(traj, t, lever) - v_b[:, 0])) < 1e-6
    # In a right turn the right wheel is slower than the body.
    body = wheel_speed(traj, t, [0, 0, 0])
    right = traj.motion(t).w_nb_b[:, 2] > 0
    assert (wheel_speed(traj, t, lever)[right] < body[right]).all()

    # White noise where the wheel turns: sample std with relative sd 1/sqrt(2N).
    noisy = OdometerConfig(rate_hz=50, lever_arm_m=lever, scale_factor_percent=0, sigma_mps=0.05)
    tab = run_sensor(Odometer(noisy, 1), traj, 100, 40_000)
    moving = tab["true_speed"] != 0
    r = tab["speed"][moving] - tab["true_speed"][moving]
    assert abs(r.std() / 0.05 - 1) < K / math.sqrt(2 * moving.sum())
    assert (tab["speed"][~moving] == 0).all()


def test_odometer_pulses(trajectories):
    traj = trajectories("car")
    cfg = OdometerConfig(rate_hz=10, pulses_per_m=20, scale_factor_percent=-1.0, sigma_mps=0)
    dt = 0.1
    tab = run_sensor(Odometer(cfg, 0), traj, 100, 40_000)
    assert tab["speed"][0] == 0
    # Whole pulses per interval; together they are the scaled distance, to one pulse.
    pulses = tab["speed"] * 20 * dt
    assert np.allclose(pulses, np.round(pulses), atol=1e-9)
    distance = np.sum(tab["true_speed"][1:] + tab["true_speed"][:-1]) * dt / 2  # trapezoid
    counted = pulses.sum() / 20
    assert abs(counted - 0.99 * distance) < 1 / 20 + 1e-3 * distance / 1000
    # Each interval's count follows the interval's mean speed to within one pulse.
    mean = (tab["true_speed"][1:] + tab["true_speed"][:-1]) / 2 * 0.99
    assert np.max(np.abs(tab["speed"][1:] - mean)) < 1 / (20 * dt) + 0.05
    stopped = (tab["true_speed"][1:] == 0) & (tab["true_speed"][:-1] == 0)
    assert (tab["speed"][1:][stopped] == 0).all()
    # Window-size independent, pulse remainder carried.
    again = run_sensor(Odometer(cfg, 0), traj, 100, 333)
    assert all(np.array_equal(tab[c], again[c]) for c in tab)


def test_barometer_noise_and_drifting_bias():
    traj = long_drive()
    dt, tau = 0.05, 0.5
    cfg = BaroConfig(rate_hz=20, sigma_m=0.4, gm_sigma_m=3.0, gm_tau_s=tau, offset_m=-5.0)
    tab = run_sensor(Barometer(cfg, 2), traj, 100, 40_000)
    N = len(tab["t"])
    assert np.array_equal(tab["true_alt"], traj.position(tab["t"])[2])
    white = tab["alt"] - tab["true_alt"] - tab["true_bias"]
    assert abs(white.std() / 0.4 - 1) < K / math.sqrt(2 * N)
    assert abs(autocorr(white, 1)) < K / math.sqrt(N)
    drift = tab["true_bias"] + 5.0
    phi = math.exp(-dt / tau)
    g = (1 + phi**2) / (1 - phi**2)
    assert abs(drift.std() / 3.0 - 1) < K * math.sqrt(g / (2 * N))
    k = round(tau / dt)
    sd = math.sqrt((g * (1 - phi ** (2 * k)) - 2 * k * phi ** (2 * k)) / N)
    assert abs(autocorr(drift, k) - math.exp(-1)) < K * sd


# --------------------------------------------------------------------------------------------------
# Through the pipeline: streams and windows


SEGS = [
    {"hold": {"duration_s": 5}},
    {"accelerate": {"to_speed_mps": 10, "accel_mps2": 2}},
    {"turn": {"angle_deg": 90, "rate_dps": 15}},
    {"straight": {"duration_s": 20}},
    {"turn": {"angle_deg": -180, "radius_m": 20}},
    {"accelerate": {"to_speed_mps": 0, "accel_mps2": 2}},
    {"hold": {"duration_s": 5}},
]
AIDING = {
    "gnss": {
        "preset": "standalone",
        "rate_hz": 5,
        "align": "latency",
        "latency_s": 0.03,
        "lever_arm_m": [0.5, 0, -1.2],
        "gm_sigma_vel_mps": 0.02,
        "dropout_probability": 0.1,
        "outages": [{"start_s": 10, "end_s": 15}],
    },
    "odometer": {"rate_hz": 10, "lever_arm_m": [-1.3, -0.8, 0.3], "pulses_per_m": 30},
    "baro": {"rate_hz": 25},
}


def test_aiding_tables_do_not_depend_on_the_window_size(tmp_path):
    prof = profile_from_dict(_car(SEGS, imu_rate=50, **AIDING), default_name="w")
    a = pipeline.generate(prof, tmp_path / "a", seed=4)
    b = pipeline.generate(prof, tmp_path / "b", seed=4, chunk_epochs=37)
    for name in ("gnss", "odometer", "baro", "truth", "imu"):
        ta, tb = pq.read_table(a / f"{name}.parquet"), pq.read_table(b / f"{name}.parquet")
        assert ta.num_rows > 0 and ta.equals(tb), name
    assert pq.ParquetFile(b / "gnss.parquet").metadata.num_row_groups > 10


def test_adding_aiding_sensors_does_not_change_the_other_draws(tmp_path):
    # With IMU errors on (the IMU's own named streams), when the error injector is there.
    imu_grade = {"imu": {"grade": "consumer"}} if "imu" in Profile.model_fields else {}
    bare = profile_from_dict(_car(SEGS, imu_rate=50, **imu_grade), default_name="x")
    gnss_only = profile_from_dict(
        _car(SEGS, imu_rate=50, **imu_grade, gnss=AIDING["gnss"]), default_name="x"
    )
    full = profile_from_dict(_car(SEGS, imu_rate=50, **imu_grade, **AIDING), default_name="x")
    a = pipeline.generate(bare, tmp_path / "a", seed=9)
    b = pipeline.generate(gnss_only, tmp_path / "b", seed=9)
    c = pipeline.generate(full, tmp_path / "c", seed=9)
    for name in ("truth.parquet", "imu.parquet"):
        assert sha(a / name) == sha(b / name) == sha(c / name)
    if imu_grade:  # the IMU does draw: it is not the ideal IMU
        ds = load(a)
        assert not np.array_equal(ds.imu["w_x"].to_numpy(), ds.truth["w_x"].to_numpy())
    assert sha(b / "gnss.parquet") == sha(c / "gnss.parquet")
    manifest = load(c).manifest
    assert {"GnssReceiver", "Odometer", "Barometer"} <= set(manifest["sensors"])
    assert manifest["profile"]["gnss"]["sigma_h_m"] == GNSS_PRESETS["standalone"]["sigma_h_m"]
    assert manifest["files"]["odometer.parquet"]["columns"]["speed"] == "m/s"


# --------------------------------------------------------------------------------------------------
# Presets and validation


def test_presets_are_read_only_and_overridable():
    with pytest.raises(TypeError):
        GNSS_PRESETS["rtk"]["sigma_h_m"] = 1.0  # type: ignore[index]
    with pytest.raises(TypeError):
        GNSS_PRESETS["mine"] = {}  # type: ignore[index]
    cfg = GnssConfig(preset="rtk", sigma_h_m=0.5)
    assert cfg.sigma_h_m == 0.5 and GNSS_PRESETS["rtk"]["sigma_h_m"] == 0.01
    assert cfg.gm_tau_s == GNSS_PRESETS["rtk"]["gm_tau_s"]
    assert GnssConfig().preset == "standalone"
    p = profile_from_dict(_car(SEGS, gnss={"preset": "sbas", "rate_hz": 2}, baro={}))
    assert profile_from_dict(p.resolved()) == p

    # The documented 95% / CEP figures of each preset (docs/aiding.md).
    def total(name, axis):
        pr = GNSS_PRESETS[name]
        return math.hypot(pr[f"sigma_{axis}_m"], pr[f"gm_sigma_{axis}_m"])

    assert (
        2.9 < 2.4477 * total("standalone", "h") < 3.2
        and 4.8 < 1.96 * total("standalone", "v") < 5.1
    )
    assert (
        abs(2.4477 * total("sbas", "h") - 1.06) < 0.02
        and abs(1.96 * total("sbas", "v") - 1.79) < 0.02
    )
    assert (
        abs(1.1774 * total("rtk", "h") - 0.02) < 0.001
        and abs(0.6745 * total("rtk", "v") - 0.02) < 0.001
    )


def test_docs_list_every_key():
    docs = (ROOT / "docs" / "aiding.md").read_text()
    for model in (GnssConfig, OdometerConfig, BaroConfig):
        for key in model.model_fields:
            assert f"`{key}`" in docs, key
    for c in GNSS_COLUMNS + GNSS_TRUE_COLUMNS + ["speed", "true_speed", "true_bias"]:
        assert f"`{c}`" in docs, c


BASE = BASE_PROFILE

BAD = {
    "rate above the IMU rate": (
        BASE.replace("imu_rate_hz: 100", "imu_rate_hz: 10") + "gnss: {rate_hz: 20}\n",
        [],
        ["gnss.rate_hz", "IMU rate"],
    ),
    "rate not dividing": (BASE + "gnss: {rate_hz: 3}\n", [], ["gnss.rate_hz", "divide"]),
    "rate not dividing after --rate": (
        BASE + "gnss: {rate_hz: 5}\n",
        ["--rate", "8"],
        ["gnss.rate_hz", "divide", "8 Hz"],
    ),
    "negative sigma": (BASE + "gnss: {sigma_h_m: -1}\n", [], ["gnss.sigma_h_m", ">= 0"]),
    "negative velocity sigma": (
        BASE + "gnss:\n  preset: rtk\n  sigma_vel_mps: -0.1\n",
        [],
        ["gnss.sigma_vel_mps", "line 10"],
    ),
    "outage after the run": (
        BASE + "gnss:\n  outages:\n    - {start_s: 1, end_s: 2}\n    - {start_s: 5, end_s: 500}\n",
        [],
        ["gnss.outages[1].end_s", "within the run"],
    ),
    "outage before the run": (
        BASE + "gnss: {outages: [{start_s: -1, end_s: 2}]}\n",
        [],
        ["gnss.outages[0].start_s", ">= 0"],
    ),
    "outage start after end": (
        BASE + "gnss: {outages: [{start_s: 3, end_s: 2}]}\n",
        [],
        ["gnss.outages[0]", "start_s must be before end_s"],
    ),
    "outage start equals end": (
        BASE + "gnss: {outages: [{start_s: 2, end_s: 2}]}\n",
        [],
        ["gnss.outages[0]", "start_s must be before end_s"],
    ),
    "unknown preset": (BASE + "gnss: {preset: rtkk}\n", [], ["gnss.preset", "'rtk'"]),
    "unknown gnss key": (
        BASE + "gnss: {sigma_m: 1}\n",
        [],
        ["gnss", "sigma_m", "llowed keys: preset"],
    ),
    "latency without align": (BASE + "gnss: {latency_s: 0.1}\n", [], ["gnss.latency_s"]),
    "lever arm of two numbers": (BASE + "gnss: {lever_arm_m: [1, 2]}\n", [], ["lever_arm_m"]),
    "dropout of one": (BASE + "gnss: {dropout_probability: 1}\n", [], ["dropout_probability"]),
    "odometer on an aircraft": (
        BASE.replace("vehicle: car", "vehicle: aircraft") + "odometer: {}\n",
        [],
        ["odometer", "vehicle car"],
    ),
    "odometer rate zero": (BASE + "odometer: {rate_hz: 0}\n", [], ["odometer.rate_hz", "> 0"]),
    "baro negative sigma": (BASE + "baro: {sigma_m: -0.5}\n", [], ["baro.sigma_m"]),
    "baro zero tau": (BASE + "baro: {gm_tau_s: 0}\n", [], ["baro.gm_tau_s", "> 0"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_aiding_input_exits_2_and_writes_nothing(tmp_path, case):
    text, flags, needles = BAD[case]
    path = tmp_path / "bad.yaml"
    path.write_text(textwrap.dedent(text))
    out = tmp_path / "out" / "run"
    r = CliRunner().invoke(
        main,
        ["generate", "--profile", str(path), "--out", str(out), *flags],
        catch_exceptions=False,
    )
    assert r.exit_code == 2, r.output
    # CliRunner keeps an escaped exception in r.exception, not in the output.
    assert r.exception is None or isinstance(r.exception, SystemExit)
    assert "Traceback" not in r.output
    assert r.output.startswith(f"error: {path}: ")
    for n in needles:
        assert n in r.output, (n, r.output)
    assert r.output.count("\n") == 1, "one paragraph"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml"]


def test_check_run_names_the_key_path():
    p = profile_from_dict(
        _car(SEGS, gnss={"outages": [{"start_s": 1, "end_s": 1e4}]}), source="s.yaml"
    )
    with pytest.raises(ProfileError) as e:
        p.check_run(100.0, 60.0)
    assert e.value.path == "gnss.outages[0].end_s" and str(e.value).startswith("s.yaml: gnss.")
    p.check_run(100.0, 1e4)
