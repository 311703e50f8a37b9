"""The grade presets' terms beyond the noise and biases: the gyro g-sensitivity, the temperature
coefficients and the temperature sensor's resolution (docs/imu-errors.md, "Presets").

The expected values are the data sheets' numbers, converted here on their own: BMI088
(BST-BMI088-DS000-19 tables 4-6), ADIS16465 (Rev. B table 1), HG4930 (manual
N61-1175-000-007). The effects are checked against their closed forms on runs that differ only
in the term (the same seed, so every other draw cancels).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from refusals import assert_generate_refused

from imusim import pipeline
from imusim.analysis.filter import run_filter
from imusim.sensors.imu import PRESETS, ImuConfig, resolve_imu

G0 = 9.80665
DPS = math.pi / 180.0
DPH = DPS / 3600.0

#: 1-sigma g-sensitivity per element [rad/s per m/s^2]: BMI088 max 0.1 (deg/s)/g as 3 sigma,
#: ADIS16465 0.009 (deg/s)/g 1 sigma, HG4930 class C 0.5 (deg/h)/g 1 sigma.
G_SENS = {
    "consumer": 0.1 * DPS / G0 / 3.0,
    "industrial": 0.009 * DPS / G0,
    "tactical": 0.5 * DPH / G0,
}


def static(imu, rate_hz=20, duration_s=4.0, roll_deg=20.0, pitch_deg=-35.0):
    return {
        "vehicle": "static",
        "imu_rate_hz": rate_hz,
        "initial": {
            "lat_deg": 52.0,
            "lon_deg": 4.0,
            "alt_m": 10.0,
            "roll_deg": roll_deg,
            "pitch_deg": pitch_deg,
        },  # fmt: skip
        "segments": [{"hold": {"duration_s": duration_s}}],
        "imu": imu,
    }


@pytest.mark.parametrize("grade", sorted(G_SENS))
def test_preset_g_sensitivity_is_the_datasheets(grade):
    G = np.array(resolve_imu(grade, None, None).gyroscope.extra["g_sensitivity"])
    np.testing.assert_allclose(G, np.full((3, 3), G_SENS[grade]), rtol=1e-12)


def test_preset_responses_to_the_specific_force_squared_are_the_datasheets():
    # Nonlinearity NL (% of full scale FS, best straight line) as K2 = 2 NL / FS: the largest
    # deviation of K2 f^2 from its best straight line over +-FS is K2 FS^2 / 2.
    def k2(nl_percent, fs_g):
        return 2.0 * nl_percent / 100.0 / (fs_g * G0)

    consumer = resolve_imu("consumer", None, None).accelerometer.extra["nonlinearity"]
    np.testing.assert_allclose(consumer, k2(0.5, 3.0), rtol=1e-4)  # 3333 ppm/g, rounded
    industrial = resolve_imu("industrial", None, None)
    np.testing.assert_allclose(
        industrial.accelerometer.extra["nonlinearity"], [k2(0.5, 8.0), k2(1.5, 8.0), k2(1.5, 8.0)]
    )
    # Vibration rectification 0.0005 (deg/s)/g^2.
    np.testing.assert_allclose(
        industrial.gyroscope.extra["g2_sensitivity"], np.full((3, 3), 0.0005 * DPS / G0**2)
    )


def test_preset_gyro_nonlinearity_is_the_datasheets():
    # The same rule for the rate, K2g = 2 NL / FS [1 / (rad/s)]: BMI088 0.05 % FS at +-2000
    # deg/s, ASM330LHH 0.01 % FS at +-2000 deg/s (its table's condition), ADIS16465-1 0.2 % FS
    # at +-125 deg/s; the HG4930's scale-factor linearity, 100 ppm, read as of full scale,
    # +-400 deg/s (and +-20 g for its accelerometers).
    def k2(nl_percent, fs):
        return 2.0 * nl_percent / 100.0 / fs

    for grade, nl, fs_dps in (
        ("consumer", 0.05, 2000.0),
        ("automotive", 0.01, 2000.0),
        ("industrial", 0.2, 125.0),
        ("tactical", 0.01, 400.0),
    ):
        got = resolve_imu(grade, None, None).gyroscope.extra["nonlinearity"]
        np.testing.assert_allclose(got, k2(nl, fs_dps * DPS), rtol=1e-12, err_msg=grade)
    acc = resolve_imu("tactical", None, None).accelerometer.extra["nonlinearity"]
    np.testing.assert_allclose(acc, k2(0.01, 20.0 * G0), rtol=1e-12)


def test_hg4930_scale_factor_g_sensitivity_is_its_manuals():
    # "Scale Factor G-Sensitivity (ppm/g 1 sigma): X Axis < 25, Y/Z Axes < 5", to a force in
    # no stated direction: every element of the axis's row [1 / (m/s^2)].
    S = resolve_imu("tactical", None, None).gyroscope.extra["scale_factor_g_sensitivity"]
    want = np.array([[25.0] * 3, [5.0] * 3, [5.0] * 3]) * 1e-6 / G0
    np.testing.assert_allclose(S, want, rtol=1e-12)


def test_bmi088_temperature_coefficients_in_si():
    p = resolve_imu("consumer", None, None)
    np.testing.assert_allclose(p.gyroscope.extra["bias_tempco"], 0.015 * DPS, rtol=1e-12)
    np.testing.assert_allclose(p.gyroscope.extra["scale_factor_tempco"], 0.03e-2, rtol=1e-12)
    np.testing.assert_allclose(p.accelerometer.extra["bias_tempco"], 0.2e-3 * G0, rtol=1e-12)
    np.testing.assert_allclose(p.accelerometer.extra["scale_factor_tempco"], 0.002e-2, rtol=1e-12)


def _gyro(ds):
    return ds.imu[["w_x", "w_y", "w_z"]].to_numpy()


def test_preset_g_sensitivity_acts_as_its_matrix_times_the_specific_force():
    # static_errors: fixed makes every element the 1-sigma itself: each gyro axis then reads
    # G (f_x + f_y + f_z) more than without the term, f the true specific force on the tilt.
    fixed = {"grade": "consumer", "gyroscope": {"static_errors": "fixed"}}
    no_g = {"static_errors": "fixed", "g_sensitivity_deg_per_h_per_g": 0.0}
    off = {"grade": "consumer", "gyroscope": no_g}
    a = pipeline.simulate(static(fixed), seed=3)
    b = pipeline.simulate(static(off), seed=3)
    f = a.truth[["f_x", "f_y", "f_z"]].to_numpy()
    assert np.abs(f).min() > 2.0  # the tilt puts gravity on every axis
    # The scale factor (1 %) and misalignment (5 mrad) of the fixed preset then multiply the
    # sensed rate, g-sensitivity included: (I + E) G f.
    E = np.full((3, 3), 5e-3) + np.diag([0.01 - 5e-3] * 3)
    expected = (np.eye(3) + E) @ np.full(3, 1.0) * G_SENS["consumer"] * f.sum(axis=1)[:, None]
    np.testing.assert_allclose(_gyro(a) - _gyro(b), expected, rtol=1e-9, atol=1e-15)


def test_temperature_terms_act_only_with_a_curve():
    # Without imu.temperature the BMI088's coefficients act on nothing: no column and no draw
    # (the run's physics stage draws the acceleration effects alone).
    a = pipeline.simulate(static({"grade": "consumer"}), seed=5)
    assert "temperature_c" not in a.imu.columns
    drawn = a.manifest["sensors"]["ImuErrors"]["physics"]["drawn"]
    assert {s: sorted(d) for s, d in drawn.items()} == {
        "accelerometer": ["nonlinearity"],
        "gyroscope": ["g_sensitivity", "nonlinearity"],
    }
    # With a warm-up the gyro bias follows the preset's coefficient: 0.015 (deg/s)/K times
    # the difference to the reference, on top of the run at the reference (same seed).
    warm = {"start_c": 15.0, "end_c": 40.0, "time_constant_s": 1.5}
    fixed = {"static_errors": "fixed"}
    hot = pipeline.simulate(
        static({"grade": "consumer", "gyroscope": fixed, "temperature": warm}), seed=5
    )
    ref = pipeline.simulate(
        static({"grade": "consumer", "gyroscope": fixed, "temperature": {"constant_c": 25.0}}),
        seed=5,
    )
    t = hot.truth["t"].to_numpy()
    dT = 40.0 + (15.0 - 40.0) * np.exp(-t / 1.5) - 25.0
    # The sensed rate r = w + G f becomes r (1 + k_s dT) + k_b dT, and then passes the fixed
    # scale factor and misalignment (I + E) as in the run at the reference.
    w = hot.truth[["w_x", "w_y", "w_z"]].to_numpy()
    r = w + G_SENS["consumer"] * hot.truth[["f_x", "f_y", "f_z"]].to_numpy().sum(axis=1)[:, None]
    added = (0.03e-2 * r + 0.015 * DPS) * dT[:, None]
    E = np.full((3, 3), 5e-3) + np.diag([0.01 - 5e-3] * 3)
    expected = _gyro(ref) + added @ (np.eye(3) + E).T
    np.testing.assert_allclose(_gyro(hot), expected, rtol=0, atol=1e-12)
    # The reading is T plus the BMI088's offset (one draw of 1 K sigma), rounded to its
    # 0.125 K/LSB; the profile's own values replace the part's.
    T = hot.truth["temperature_c"].to_numpy()
    offset = hot.imu["temperature_c"].to_numpy() - T
    assert np.ptp(offset) <= 0.125 and abs(offset.mean()) > 0.0
    bare = {**warm, "sensor_offset_c": 0.0}
    plain = pipeline.simulate(static({"grade": "consumer", "temperature": bare}))
    T = plain.truth["temperature_c"].to_numpy()
    np.testing.assert_array_equal(plain.imu["temperature_c"], 0.125 * np.floor(T / 0.125 + 0.5))
    own = pipeline.simulate(
        static({"grade": "consumer", "temperature": {**bare, "sensor_lsb_c": 0.5}})
    )
    T = own.truth["temperature_c"].to_numpy()
    np.testing.assert_array_equal(own.imu["temperature_c"], 0.5 * np.floor(T / 0.5 + 0.5))


def test_the_filter_takes_a_preset_with_dormant_temperature_coefficients():
    prof = static({"grade": "consumer"}, duration_s=3.0)
    prof["gnss"] = {"rate_hz": 1}
    sol = run_filter(pipeline.simulate(prof, seed=1))
    assert len(sol) > 0


def test_sampling_grade_is_the_parts_chain_written_out(tmp_path):
    # The BMI088's gyro at 2000 Hz with 523 Hz, its accelerometer with 280 Hz: the same bytes
    # as the block written out, and the manifest records the block.
    block = {"odr_hz": 2000.0, "filter": "butterworth", "order": 2}
    block.update(gyroscope={"bandwidth_hz": 523.0}, accelerometer={"bandwidth_hz": 280.0})
    a = pipeline.simulate(static({"grade": "consumer", "sampling": "grade"}, rate_hz=100), seed=2)
    b = pipeline.simulate(static({"grade": "consumer", "sampling": block}, rate_hz=100), seed=2)
    assert a.imu.equals(b.imu)
    recorded = a.manifest["profile"]["imu"]["sampling"]
    assert recorded["odr_hz"] == 2000.0 and recorded["gyroscope"]["bandwidth_hz"] == 523.0
    # A grade without a chain of its own, or no grade: one paragraph naming the key.
    for imu, words in (
        ({"grade": "navigation", "sampling": "grade"}, ["imu.sampling", "'navigation' has none"]),
        ({"sampling": "grade"}, ["imu.sampling", "names no grade"]),
    ):
        assert_generate_refused(tmp_path, static(imu), words)


def test_the_hg4930_chain_sums_its_1800_hz_samples():
    # Summed into 100 Hz: each increment is the sum of 18 raw samples over 1800 Hz, and the
    # rate their mean, so dtheta = T w to rounding; against the exact increment the sum is the
    # rectangle rule ending at t_k, off by about (T / (2 f_s)) dw/dt at most.
    prof = {
        "vehicle": "car",
        "imu_rate_hz": 100,
        "initial": {"lat_deg": 52.0, "lon_deg": 4.0, "alt_m": 10.0, "speed_mps": 10.0},
        "segments": [{"turn": {"angle_deg": 90, "rate_dps": 15}}],
        "imu": {"sampling": dict(PRESETS["tactical"]["sampling"])},
    }
    ds = pipeline.simulate(prof)
    W = ["w_x", "w_y", "w_z"]
    D = ["dtheta_x", "dtheta_y", "dtheta_z"]
    w, d = ds.imu[W].to_numpy(), ds.imu[D].to_numpy()
    np.testing.assert_allclose(d[1:], 0.01 * w[1:], rtol=0, atol=1e-15)
    exact = ds.truth[D].to_numpy()
    w_dot = np.abs(np.diff(ds.truth[W].to_numpy(), axis=0)).max() / 0.01
    bound = 0.01 / (2 * 1800.0) * w_dot
    assert 0 < np.abs(d - exact).max() <= 1.5 * bound + 1e-15


def test_the_automotive_preset_is_the_asm330lhh_data_sheet():
    # DocID031239 rev 4, table 3 (typical values as 1 sigma): ARW 0.21 deg/sqrt(h), bias
    # instability 3 deg/h (a flicker floor), zero-rate change 0.005 (deg/s)/degC, sensitivity
    # change 70 ppm/degC; the accelerometer's 60 ug/sqrt(Hz), 0.1 mg/degC and 100 ppm/degC;
    # for both, the sensitivity tolerance +-5 % (a limit, as 3 sigma) and cross-axis 1 %.
    imu = resolve_imu("automotive", None, None)
    g, a = imu.gyroscope, imu.accelerometer
    for t in (g, a):
        np.testing.assert_allclose(t.scale_factor, 0.05 / 3.0, rtol=1e-4)
        off = np.asarray(t.misalignment)
        np.testing.assert_allclose(off[~np.eye(3, dtype=bool)], 0.01, rtol=1e-12)
        assert not np.diag(off).any()
    np.testing.assert_allclose(g.white_noise, 0.21 * DPS / 60.0, rtol=1e-12)
    np.testing.assert_allclose(a.white_noise, 60e-6 * G0, rtol=1e-12)
    np.testing.assert_allclose(g.extra["bias_tempco"], 0.005 * DPS, rtol=1e-12)
    np.testing.assert_allclose(g.extra["scale_factor_tempco"], 70e-6, rtol=1e-12)
    np.testing.assert_allclose(a.extra["bias_tempco"], 0.1e-3 * G0, rtol=1e-12)
    np.testing.assert_allclose(a.extra["scale_factor_tempco"], 100e-6, rtol=1e-12)
    np.testing.assert_allclose(g.flicker, 3.0 * DPH, rtol=1e-12)  # a floor, not a single bias
    assert not np.any(g.gm_sigma)
    assert g.flicker_tau_min == (1.0,) * 3 and g.flicker_tau_max == (1e4,) * 3


def test_the_automotive_chain_is_the_asm330lhh_tables():
    # DocID031239 rev 4: the output data rates; table 16, the gyros' LPF2 cut-off by rate (LPF1
    # off, its default); table 58, the accelerometers' LPF1 at ODR / 2 (LPF2 off). At 6667 Hz
    # both are at the Nyquist frequency of the top rate: no filter.
    lpf2 = {12.5: 4.3, 26: 8.3, 52: 16.7, 104: 33, 208: 67, 416: 133, 833: 267, 1667: 539,
            3333: 1137}  # fmt: skip
    chain = ImuConfig.model_validate({"grade": "automotive", "sampling": "grade"}).sampling
    assert sorted(chain.rates) == sorted([*lpf2, 6667])
    for rate, cut in lpf2.items():
        assert chain.triad("gyroscope", rate)[:2] == ("butterworth", cut)
        assert chain.triad("accelerometer", rate)[:2] == ("butterworth", rate / 2)
    assert chain.triad("gyroscope", 6667)[0] == chain.triad("accelerometer", 6667)[0] == "none"


def test_the_adis16465_temperature_sensor_offset_is_its_data_sheets():
    # "Output = 0x0000 at 0 degC (+-5 degC)", read as 3 sigma; one draw per run, constant.
    assert PRESETS["industrial"]["temperature_sensor_offset_c"] == pytest.approx(5.0 / 3.0, 1e-3)
    ds = pipeline.simulate(static({"grade": "industrial", "temperature": {"constant_c": 20.0}}))
    d = ds.imu["temperature_c"].to_numpy() - ds.truth["temperature_c"].to_numpy()
    assert np.ptp(d) <= 0.1 and abs(d.mean()) > 0.0  # one offset, rounded to the 0.1 degC LSB


def test_the_temperature_sensor_offset_is_one_draw_per_run():
    # The ASM330LHH's +-15 degC offset as 3 sigma: 5 degC, constant over a run, drawn per run.
    block = {"constant_c": 31.0}
    offsets = []
    for seed in range(100):
        ds = pipeline.simulate(
            static({"grade": "automotive", "temperature": block}, duration_s=1.0), seed=seed
        )
        d = ds.imu["temperature_c"].to_numpy() - ds.truth["temperature_c"].to_numpy()
        assert np.ptp(d) <= 1.0 / 256.0  # one offset, rounded to the LSB with the reading
        offsets.append(d.mean())
    # The sample sigma of 100 draws within 3 standard errors (sigma / sqrt(2 n)) of 5, their
    # mean within 3 of 0.
    assert abs(np.std(offsets, ddof=1) - 5.0) < 3.0 * 5.0 / math.sqrt(200)
    assert abs(np.mean(offsets)) < 3.0 * 5.0 / math.sqrt(100)
    own = pipeline.simulate(
        static({"grade": "automotive", "temperature": {**block, "sensor_offset_c": 0.0}}), seed=3
    )
    T = own.truth["temperature_c"].to_numpy()
    np.testing.assert_array_equal(own.imu["temperature_c"], np.floor(T * 256.0 + 0.5) / 256.0)
