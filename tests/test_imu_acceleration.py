"""Acceleration effects of the IMU (imusim.sensors.imu.acceleration): gyro g- and g^2-sensitivity,
accelerometer nonlinearity, asymmetry and cross-axis coupling; and the gyros' nonlinearity.

The expected values are derived here, independently of the code: the specific force of a body
at rest from its roll and pitch (f^b = -C_n^b g^n with constant gravity, so no gravity model is
involved), the mean of a squared tone (a^2 / 2) for the rectification, and the unit factors
written out (deg/h -> rad/s, g, ug).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from refusals import assert_generate_refused

from imusim import pipeline
from imusim.sensors.imu import resolve_imu

G = 9.8  # the profiles' constant gravity [m/s^2]
G0 = 9.80665  # the unit g
DPH = math.pi / 180.0 / 3600.0  # deg/h -> rad/s


def static(roll_deg=0.0, pitch_deg=0.0, rate_hz=10, duration_s=1.0, imu=None, **extra):
    d = {
        "vehicle": "static",
        "imu_rate_hz": rate_hz,
        "constant_gravity_mps2": G,
        "initial": {
            "lat_deg": 45.0,
            "lon_deg": 7.0,
            "alt_m": 300.0,
            "heading_deg": 20.0,
            "roll_deg": roll_deg,
            "pitch_deg": pitch_deg,
        },
        "segments": [{"hold": {"duration_s": duration_s}}],
        **extra,
    }
    if imu is not None:
        d["imu"] = imu
    return d


def f_body(roll_deg, pitch_deg):
    """Specific force at rest in FRD body axes: -C_n^b [0, 0, g] for z-y-x Euler angles."""
    r, p = math.radians(roll_deg), math.radians(pitch_deg)
    return np.array(
        [G * math.sin(p), -G * math.sin(r) * math.cos(p), -G * math.cos(r) * math.cos(p)]
    )


TILTS = [(0.0, 0.0), (0.0, 30.0), (45.0, 0.0), (-20.0, 60.0), (90.0, 0.0)]
G_DPH_PER_G = [[3.0, 1.0, -2.0], [0.5, 4.0, 1.0], [-1.0, 2.0, 5.0]]


def test_g_sensitive_gyro_on_a_tilt_table():
    gyro = {"g_sensitivity_deg_per_h_per_g": G_DPH_PER_G, "static_errors": "fixed"}
    Gsi = np.array(G_DPH_PER_G) * DPH / G0
    biases, forces = [], []
    for roll, pitch in TILTS:
        ds = pipeline.simulate(static(roll, pitch, imu={"gyroscope": gyro}))
        err = ds.imu[["w_x", "w_y", "w_z"]].to_numpy() - ds.truth[["w_x", "w_y", "w_z"]].to_numpy()
        biases.append(err.mean(axis=0))
        forces.append(f_body(roll, pitch))
        # The increments carry the same bias times the interval (row 0 has none).
        cols = ["dtheta_x", "dtheta_y", "dtheta_z"]
        inc = ds.imu[cols].to_numpy()[1:] - ds.truth[cols].to_numpy()[1:]
        np.testing.assert_allclose(
            inc, np.broadcast_to(0.1 * Gsi @ forces[-1], inc.shape), rtol=1e-9
        )
    for k in range(1, len(TILTS)):
        change = biases[k] - biases[0]
        want = Gsi @ (forces[k] - forces[0])
        assert np.linalg.norm(change - want) <= 0.02 * np.linalg.norm(want), (
            TILTS[k],
            change,
            want,
        )
        np.testing.assert_allclose(change, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())


def test_g_sensitivity_on_triad_params_in_si():
    p = resolve_imu(None, None, {"g_sensitivity_deg_per_h_per_g": [1.0, 2.0, 3.0]}).gyroscope
    want = np.diag([1.0, 2.0, 3.0]) * math.pi / (180.0 * 3600.0 * 9.80665)
    np.testing.assert_allclose(np.array(p.g_sensitivity), want, rtol=1e-15)
    assert resolve_imu("navigation").gyroscope.g_sensitivity is None  # its data sheet has none


def test_random_g_sensitivity_is_a_per_run_draw_and_applied_as_recorded():
    gyro = {"g_sensitivity_deg_per_h_per_g": 10.0}  # 1-sigma of each diagonal element
    ds = pipeline.simulate(static(0.0, 30.0, imu={"gyroscope": gyro}))
    drawn = np.array(
        ds.manifest["sensors"]["ImuErrors"]["physics"]["drawn"]["gyroscope"]["g_sensitivity"]
    )
    assert np.count_nonzero(drawn - np.diag(np.diag(drawn))) == 0
    assert np.all(np.abs(np.diag(drawn)) < 5 * 10 * DPH / G0) and np.any(np.diag(drawn) != 0)
    err = (
        ds.imu[["w_x", "w_y", "w_z"]].to_numpy() - ds.truth[["w_x", "w_y", "w_z"]].to_numpy()
    ).mean(0)
    np.testing.assert_allclose(err, drawn @ f_body(0.0, 30.0), rtol=1e-9)
    other = pipeline.simulate(static(0.0, 30.0, imu={"gyroscope": gyro}), seed=1)
    assert not np.array_equal(other.imu["w_x"].to_numpy(), ds.imu["w_x"].to_numpy())


def test_accelerometer_nonlinearity_asymmetry_cross_coupling():
    roll, pitch = -20.0, 60.0
    acc = {
        "nonlinearity_ug_per_g2": [50.0, -30.0, 20.0],
        "asymmetry_ppm": [100.0, 200.0, -300.0],
        "cross_coupling_ug_per_g2": [[0, 10.0, 0], [0, 0, -5.0], [3.0, 0, 0]],
        "static_errors": "fixed",
    }
    ds = pipeline.simulate(static(roll, pitch, imu={"accelerometer": acc}))
    f = f_body(roll, pitch)
    ug_g2 = 1e-6 * G0 / G0**2
    want = (
        np.array([50.0, -30.0, 20.0]) * ug_g2 * f**2
        + 0.5 * np.array([100.0, 200.0, -300.0]) * 1e-6 * np.abs(f)
        + np.array([10.0 * f[0] * f[1], -5.0 * f[1] * f[2], 3.0 * f[2] * f[0]]) * ug_g2
    )
    err = ds.imu[["f_x", "f_y", "f_z"]].to_numpy() - ds.truth[["f_x", "f_y", "f_z"]].to_numpy()
    np.testing.assert_allclose(err, np.broadcast_to(want, err.shape), rtol=1e-7)
    inc = (
        ds.imu[["dv_x", "dv_y", "dv_z"]].to_numpy() - ds.truth[["dv_x", "dv_y", "dv_z"]].to_numpy()
    )
    np.testing.assert_allclose(inc[1:], np.broadcast_to(0.1 * want, inc[1:].shape), rtol=1e-7)
    assert np.all(inc[0] == 0.0)


@pytest.mark.parametrize("chain", [False, True])
def test_g2_sensitivity_rectifies_vibration(chain):
    """A tone of amplitude a along z (f_z = -g + a sin): the mean of f_z^2 is g^2 + a^2 / 2, also
    when the tone (300 Hz) is far above the filter's bandwidth: the rectified part is DC."""
    a, k2 = 3.0, 40.0  # m/s^2; deg/h/g^2 of axis x to f_z^2
    gyro = {"g2_sensitivity_deg_per_h_per_g2": [[0, 0, k2], [0, 0, 0], [0, 0, 0]],
            "static_errors": "fixed"}  # fmt: skip
    imu = {"gyroscope": gyro}
    if chain:
        imu["sampling"] = {"odr_hz": 6000, "bandwidth_hz": 50.0, "order": 2}
    vib = {"ramp_s": 0.0, "tones": [{"frequency_hz": 300.0, "accel_mps2": [0, 0, a]}]}
    ds = pipeline.simulate(static(rate_hz=600, duration_s=0.5, imu=imu, vibration=vib))
    t = ds.truth["t"].to_numpy()
    keep = t >= 0.1  # after the filter's transient; 120 whole periods of the tone
    err = (ds.imu["w_x"].to_numpy() - ds.truth["w_x"].to_numpy())[keep][:-1]
    want = k2 * DPH / G0**2 * (G**2 + a**2 / 2)
    assert abs(err.mean() - want) <= 1e-3 * want, (err.mean(), want)


@pytest.mark.parametrize("chain", [False, True])
def test_gyro_nonlinearity_acts_on_the_rate_squared(chain):
    """An angular vibration of amplitude W about x: the gyro adds K2g w_x^2 at every sample,
    K2g = value x 1e-6 / (deg/s) (ppm of the rate per deg/s); through a filter far below the
    tone the mean of it, K2g (W^2 / 2 + w_e^2), is what passes (w_e the earth rate's x part)."""
    W_dps, k2_ppm = 20.0, 300.0
    k2 = k2_ppm * 1e-6 / math.radians(1.0)  # 1 / (rad/s)
    gyro = {"nonlinearity_ppm_per_dps": [k2_ppm, 0.0, 0.0], "static_errors": "fixed"}
    imu = {"gyroscope": gyro}
    f_hz = 300.0 if chain else 7.0
    if chain:
        imu["sampling"] = {"odr_hz": 6000, "bandwidth_hz": 50.0, "order": 2}
    vib = {"ramp_s": 0.0, "tones": [{"frequency_hz": f_hz, "rate_dps": [W_dps, 0, 0]}]}
    ds = pipeline.simulate(static(rate_hz=600, duration_s=0.5, imu=imu, vibration=vib))
    w = ds.truth["w_x"].to_numpy()
    err = ds.imu["w_x"].to_numpy() - w
    if not chain:
        np.testing.assert_allclose(err, k2 * w**2, rtol=1e-9, atol=1e-18)
        dth = ds.imu["dtheta_x"].to_numpy() - ds.truth["dtheta_x"].to_numpy()
        np.testing.assert_allclose(dth[1:], 0.5 / 600 * k2 * (w[1:] ** 2 + w[:-1] ** 2), rtol=1e-7)
        return
    keep = ds.truth["t"].to_numpy() >= 0.1  # after the filter's transient; whole periods
    w_e = 7.292115e-5 * math.cos(math.radians(45.0)) * math.cos(math.radians(20.0))
    want = k2 * (math.radians(W_dps) ** 2 / 2 + w_e**2)
    got = err[keep][:-1].mean()
    assert abs(got - want) <= 1e-3 * want, (got, want)


def test_gyro_scale_factor_g_sensitivity_on_a_turn():
    """A car turning at 15 deg/s: the gyros' scale factor grows by S f, w_i += w_i sum_j S_ij
    f_j, S = value x 1e-6 / g (ppm per g); the z gyro's error is then w_z (S_zy f_y + S_zz f_z),
    its lateral part of one sign in either turn (f_y w_z = v w_z^2)."""
    S_ppm = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 400.0, 100.0]]
    gyro = {"scale_factor_g_sensitivity_ppm_per_g": S_ppm, "static_errors": "fixed"}
    prof = {
        "vehicle": "car",
        "imu_rate_hz": 50,
        "constant_gravity_mps2": G,
        "initial": {"lat_deg": 52.0, "lon_deg": 4.0, "alt_m": 10.0, "speed_mps": 10.0},
        "segments": [
            {"turn": {"angle_deg": 90, "rate_dps": 15}},
            {"turn": {"angle_deg": -90, "rate_dps": 15}},
        ],  # fmt: skip
        "imu": {"gyroscope": gyro},
    }
    ds = pipeline.simulate(prof)
    w, f = ds.truth["w_z"].to_numpy(), ds.truth[["f_y", "f_z"]].to_numpy()
    want = w * (400.0 * f[:, 0] + 100.0 * f[:, 1]) * 1e-6 / G0
    err = ds.imu["w_z"].to_numpy() - w
    np.testing.assert_allclose(err, want, rtol=1e-9, atol=1e-18)
    for c in ("w_x", "w_y"):
        assert np.array_equal(ds.imu[c], ds.truth[c]), c
    turning = np.abs(w) > 0.2  # both turns: the lateral part is positive in each
    assert np.all(w[turning] * f[turning, 0] > 0)


BAD = {
    "negative_scale_factor_g_sensitivity": (
        {"gyroscope": {"scale_factor_g_sensitivity_ppm_per_g": -3.0}},
        ["imu.gyroscope.scale_factor_g_sensitivity_ppm_per_g", ">= 0"],
    ),
    "negative_gyro_nonlinearity": (
        {"gyroscope": {"nonlinearity_ppm_per_dps": [1.0, -2.0, 0.0]}},
        ["imu.gyroscope.nonlinearity_ppm_per_dps", ">= 0"],
    ),
    "negative_g_sensitivity": (
        {"gyroscope": {"g_sensitivity_deg_per_h_per_g": [[1, -2, 0], [0, 1, 0], [0, 0, 1]]}},
        ["imu.gyroscope.g_sensitivity_deg_per_h_per_g", ">= 0", "static_errors: fixed"],
    ),
    "negative_nonlinearity": (
        {"accelerometer": {"nonlinearity_ppm_per_g": -5}},
        ["imu.accelerometer.nonlinearity_ppm_per_g", ">= 0"],
    ),
    "bad_matrix": (
        {"gyroscope": {"g2_sensitivity_deg_per_h_per_g2": [[1, 2], [3, 4]]}},
        ["imu.gyroscope.g2_sensitivity_deg_per_h_per_g2", "3x3 matrix"],
    ),
    "cross_coupling_diagonal": (
        {"accelerometer": {"cross_coupling_ug_per_g2": [[1, 0, 0], [0, 0, 0], [0, 0, 0]]}},
        ["imu.accelerometer.cross_coupling_ug_per_g2", "diagonal"],
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_acceleration_keys_exit_2_with_one_paragraph(tmp_path, case):
    imu, needles = BAD[case]
    assert_generate_refused(tmp_path, static(imu=imu), needles)


def test_the_data_do_not_depend_on_the_window_size():
    imu = {
        "gyroscope": {
            "g_sensitivity_deg_per_h_per_g": 5.0,
            "g2_sensitivity_deg_per_h_per_g2": 9.0,
            "nonlinearity_ppm_per_dps": 40.0,
        },
        "accelerometer": {"nonlinearity_ug_per_g2": 30.0, "asymmetry_ppm": 50.0},
    }
    vib = {"ramp_s": 0.0, "tones": [{"frequency_hz": 40.0, "accel_mps2": [1.0, 0.5, 2.0],
                                     "rate_dps": [3.0, 1.0, 2.0]}]}  # fmt: skip
    prof = static(rate_hz=400, duration_s=0.5, imu=imu, vibration=vib)
    runs = []
    for chunk in (201, 13, 7):
        parts = list(pipeline.plan(prof).chunks(chunk_epochs=chunk, workers=1))
        runs.append(
            {c: np.concatenate([np.asarray(p["imu"][c]) for p in parts]) for c in parts[0]["imu"]}
        )
    for other in runs[1:]:
        for c, v in runs[0].items():
            assert np.array_equal(v, other[c]), c
