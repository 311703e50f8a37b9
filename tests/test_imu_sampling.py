"""The IMU's sampling chain (imusim.sensors.imu.sampling): internal rate, digital low-pass,
decimation, increments of the internal samples.

The filters' responses are derived here independently of the code: the Butterworth low-pass
from its analog prototype (poles on a circle, pre-warped, bilinear transform, written out) and
evaluated by scipy.signal.freqz; the sinc^n decimator and the trapezoid sum from their closed
forms.  The output amplitude of a vibration tone is read off the data by least squares.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal
from refusals import assert_generate_refused

from imusim import pipeline

A = 2.0  # the tone's acceleration amplitude along z [m/s^2]
F_TONE = 300.0


def profile(rate_hz, sampling, duration_s=0.6, tone=True):
    d = {
        "vehicle": "static",
        "imu_rate_hz": rate_hz,
        "constant_gravity_mps2": 9.8,
        "initial": {"lat_deg": 40.0, "lon_deg": -105.0, "alt_m": 1600.0},
        "segments": [{"hold": {"duration_s": duration_s}}],
        "imu": {"sampling": sampling},
    }
    if tone:
        d["vibration"] = {
            "ramp_s": 0.0,
            "tones": [{"frequency_hz": F_TONE, "accel_mps2": [0, 0, A]}],
        }
    return d


def amplitude(t, x, f_hz):
    """Amplitude of the sinusoid at f_hz in x(t) (least squares with a constant)."""
    m = np.column_stack(
        [np.sin(2 * np.pi * f_hz * t), np.cos(2 * np.pi * f_hz * t), np.ones_like(t)]
    )
    c = np.linalg.lstsq(m, x, rcond=None)[0]
    return math.hypot(c[0], c[1])


def butterworth_from_prototype(order, fc_hz, fs_hz):
    """b, a of the digital Butterworth low-pass: analog poles on the circle of the pre-warped
    radius, mapped by the bilinear transform, zeros at z = -1, unit gain at DC."""
    wc = 2.0 * fs_hz * math.tan(math.pi * fc_hz / fs_hz)
    k = np.arange(order)
    poles_s = wc * np.exp(1j * np.pi * (2 * k + order + 1) / (2 * order))
    poles_z = (1 + poles_s / (2 * fs_hz)) / (1 - poles_s / (2 * fs_hz))
    a = np.real(np.poly(poles_z))
    b = np.real(np.poly(-np.ones(order)))
    b *= a.sum() / b.sum()  # H(z = 1) = 1
    return b, a


def steady(ds, column):
    t = ds.truth["t"].to_numpy()
    keep = t >= 0.1  # the filter's transient (poles at 100 Hz) has decayed by e^-40
    return t[keep], ds.imu[column].to_numpy()[keep]


def test_vibration_above_the_bandwidth_is_attenuated_as_the_butterworth_predicts():
    odr, fc, order = 8000.0, 100.0, 2
    ds = pipeline.simulate(profile(1000, {"odr_hz": odr, "bandwidth_hz": fc, "order": order}))
    b, a = butterworth_from_prototype(order, fc, odr)
    _, h = scipy.signal.freqz(b, a, worN=[F_TONE], fs=odr)
    t, fz = steady(ds, "f_z")
    got = amplitude(t, fz, F_TONE)
    assert abs(got - A * abs(h[0])) <= 1e-6 * A, (got, A * abs(h[0]))
    assert abs(h[0]) < 0.12  # 300 Hz is well inside the stop band
    # The increments sum the filtered internal samples by the trapezoid: their response is the
    # filter's times that of the M-sample trapezoid sum, (1/fs) sum_m e^-jwm/fs (1 + e^-jw/fs)/2.
    m = int(odr / 1000)
    z = np.exp(-2j * np.pi * F_TONE / odr)
    trap = abs(sum(z**i for i in range(m)) * (1 + z) / 2) / odr
    t, dvz = steady(ds, "dv_z")
    assert abs(amplitude(t, dvz, F_TONE) - A * abs(h[0]) * trap) <= 1e-6 * A * trap


def test_vibration_above_the_output_nyquist_aliases():
    """300 Hz sampled at 250 Hz appears at |300 - 250| = 50 Hz, attenuated by |H(300 Hz)|."""
    odr, fc = 8000.0, 100.0
    ds = pipeline.simulate(profile(250, {"odr_hz": odr, "bandwidth_hz": fc, "order": 2}))
    b, a = butterworth_from_prototype(2, fc, odr)
    _, h = scipy.signal.freqz(b, a, worN=[F_TONE], fs=odr)
    t, fz = steady(ds, "f_z")
    assert abs(amplitude(t, fz, 50.0) - A * abs(h[0])) <= 1e-6 * A


def test_sinc_decimator_response():
    odr, rate, order = 8000.0, 1000, 3
    ds = pipeline.simulate(profile(rate, {"odr_hz": odr, "filter": "sinc", "order": order}))
    m = odr / rate
    x = math.pi * F_TONE / odr
    want = abs(math.sin(m * x) / (m * math.sin(x))) ** order
    t, fz = steady(ds, "f_z")
    assert abs(amplitude(t, fz, F_TONE) - A * want) <= 1e-6 * A, (
        amplitude(t, fz, F_TONE),
        A * want,
    )


def test_a_static_imu_passes_the_chain_unchanged():
    """Constant input: the filter starts in its steady state and has unit gain at DC."""
    ds = pipeline.simulate(profile(100, {"odr_hz": 3200, "bandwidth_hz": 40}, 1.0, tone=False))
    for c in ("f_x", "f_y", "f_z", "w_x", "w_y", "w_z"):
        assert np.max(np.abs(ds.imu[c] - ds.truth[c])) <= 1e-12 * max(1.0, ds.truth[c].abs().max())
    for c in ("dv_x", "dv_y", "dv_z", "dtheta_x", "dtheta_y", "dtheta_z"):
        assert np.max(np.abs(ds.imu[c] - ds.truth[c])) <= 1e-12 * max(1e-2, ds.truth[c].abs().max())


def test_the_data_do_not_depend_on_the_window_size():
    prof = profile(1000, {"odr_hz": 8000, "bandwidth_hz": 100, "order": 4}, 0.3)
    prof["imu"]["gyroscope"] = {"g2_sensitivity_deg_per_h_per_g2": 30, "static_errors": "fixed"}
    runs = []
    for chunk in (301, 100, 37):
        parts = list(pipeline.plan(prof).chunks(chunk_epochs=chunk, workers=1))
        runs.append(
            {c: np.concatenate([np.asarray(p["imu"][c]) for p in parts]) for c in parts[0]["imu"]}
        )
    for other in runs[1:]:
        for c, v in runs[0].items():
            assert np.array_equal(v, other[c]), c


BAD = {
    "bandwidth_above_nyquist": (
        {"odr_hz": 1000, "bandwidth_hz": 600},
        ["imu.sampling.bandwidth_hz", "Nyquist", "500 Hz"],
    ),
    "odr_not_a_multiple": (
        {"odr_hz": 1050, "bandwidth_hz": 100},
        ["imu.sampling.odr_hz", "multiple"],
    ),
    "negative_bandwidth": ({"odr_hz": 1000, "bandwidth_hz": -5}, ["imu.sampling.bandwidth_hz"]),
    "sinc_with_bandwidth": (
        {"odr_hz": 1000, "filter": "sinc", "bandwidth_hz": 50},
        ["imu.sampling.bandwidth_hz", "decimation"],
    ),
    "butterworth_without_bandwidth": ({"odr_hz": 1000}, ["imu.sampling.bandwidth_hz"]),
    "triad_bandwidth_above_nyquist": (
        {"odr_hz": 1000, "bandwidth_hz": 100, "gyroscope": {"bandwidth_hz": 700}},
        ["imu.sampling.gyroscope.bandwidth_hz", "500 Hz"],
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_sampling_exits_2_with_one_paragraph(tmp_path, case):
    sampling, needles = BAD[case]
    assert_generate_refused(tmp_path, profile(100, sampling, tone=False), needles)


def test_each_triad_may_have_its_own_filter():
    """Accelerometers through the block's Butterworth, gyros through their own sinc^2: each
    output tone is the truth's times its own filter's |H(300 Hz)|."""
    odr, rate = 8000.0, 1000
    sampling = {"odr_hz": odr, "bandwidth_hz": 100.0, "order": 2,
                "gyroscope": {"filter": "sinc", "order": 2}}  # fmt: skip
    prof = profile(rate, sampling)
    prof["vibration"]["tones"][0]["rate_dps"] = [0.5, 0, 0]
    ds = pipeline.simulate(prof)
    b, a = butterworth_from_prototype(2, 100.0, odr)
    _, h = scipy.signal.freqz(b, a, worN=[F_TONE], fs=odr)
    x = math.pi * F_TONE / odr
    m = odr / rate
    h_sinc = abs(math.sin(m * x) / (m * math.sin(x))) ** 2
    t = ds.truth["t"].to_numpy()
    keep = t >= 0.1
    for col, want in (("f_z", abs(h[0])), ("w_x", h_sinc)):
        got = amplitude(t[keep], ds.imu[col].to_numpy()[keep], F_TONE)
        ideal = amplitude(t[keep], ds.truth[col].to_numpy()[keep], F_TONE)
        assert abs(got / ideal - want) <= 1e-6, (col, got / ideal, want)
    entry = ds.manifest["sensors"]["ImuErrors"]["physics"]["sampling"]
    assert entry["gyroscope"]["filter"] == "sinc" and entry["accelerometer"]["bandwidth_hz"] == 100


def automotive(rate_hz, duration_s=0.6):
    """The ASM330LHH's own chain (``sampling: grade``), its other terms off; a tone on both."""
    d = profile(rate_hz, "grade", duration_s)
    d["imu"] = {"grade": "automotive", "sampling": "grade", **IDEAL_TRIADS}
    return d


#: The automotive preset's error terms switched off, so that only the chain acts.
IDEAL_TRIADS = {
    s: {
        "noise_density_ug_per_sqrt_hz" if s == "accelerometer" else "arw_deg_per_sqrt_h": 0.0,
        "static_errors": "fixed",
        **{
            k: 0.0
            for k in (
                "turn_on_bias_mg" if s == "accelerometer" else "turn_on_bias_dps",
                "scale_factor_ppm",
                "misalignment_mrad",
            )
        },
        **(
            {"bias_instability_ug": 0.0}
            if s == "accelerometer"
            else {"flicker_bias_instability_deg_per_h": 0.0}
        ),
    }
    for s in ("accelerometer", "gyroscope")
}


@pytest.mark.parametrize(
    "rate, gyro_bw, tone_hz",
    [(104.0, 33.0, 60.0), (26.0, 8.3, 20.0), (833.0, 267.0, 600.0)],
)
def test_asm330lhh_filters_by_its_output_rate(rate, gyro_bw, tone_hz):
    """At each output rate the part's own bandwidths (data sheet tables 16 and 58: gyro LPF2,
    accelerometer LPF1 at rate / 2) at its internal rate M x rate, M the nearest whole number
    to 6667 / rate: a tone above the output Nyquist appears at its alias with |H(f)|."""
    fs = round(6667.0 / rate) * rate
    prof = automotive(rate, duration_s=max(0.6, 40.0 / rate))
    prof["vibration"]["tones"] = [
        {"frequency_hz": tone_hz, "accel_mps2": [0, 0, A], "rate_dps": [1.0, 0, 0]}
    ]
    ds = pipeline.simulate(prof)
    sampling = ds.manifest["sensors"]["ImuErrors"]["physics"]["sampling"]
    assert sampling["internal_rate_hz"] == fs
    alias = abs(tone_hz - round(tone_hz / rate) * rate)
    t = ds.truth["t"].to_numpy()
    keep = t >= 20.0 / rate  # the filters' transients have decayed
    for col, bw in (("f_z", rate / 2), ("w_x", gyro_bw)):
        b, a = butterworth_from_prototype(2, bw, fs)
        _, h = scipy.signal.freqz(b, a, worN=[tone_hz], fs=fs)
        # The truth's tone, sampled at the output rate, has the same alias.
        ideal = amplitude(t[keep], ds.truth[col].to_numpy()[keep], alias)
        got = amplitude(t[keep], ds.imu[col].to_numpy()[keep], alias)
        assert abs(got / ideal - abs(h[0])) <= 1e-6, (col, got / ideal, abs(h[0]))


def test_asm330lhh_at_its_top_rate_passes_the_samples():
    """At 6667 Hz the part's filters sit at its internal Nyquist frequency: M = 1, no filter."""
    ds = pipeline.simulate(automotive(6667.0, duration_s=0.05))
    entry = ds.manifest["sensors"]["ImuErrors"]["physics"]["sampling"]
    assert entry["decimation"] == 1
    no_delay = {"rates": 0.0, "increments": 0.0}
    assert entry["gyroscope"] == {"filter": "none", "delay_s": no_delay} == entry["accelerometer"]
    for col in ("f_z", "w_x"):
        assert np.max(np.abs(ds.imu[col] - ds.truth[col])) <= 1e-9 * (1 + ds.truth[col].abs().max())


def test_unfiltered_decimation_aliases_at_full_amplitude():
    """filter: none keeps every M-th internal sample: 300 Hz at 250 Hz appears at 50 Hz whole
    (the decimation without a filter that breaks a noise model fitted at the output rate)."""
    ds = pipeline.simulate(profile(250, {"odr_hz": 1000, "filter": "none"}))
    t, fz = steady(ds, "f_z")
    assert abs(amplitude(t, fz, 50.0) - A) <= 1e-6 * A


def test_a_rate_table_survives_the_manifest():
    """A dataset's manifest (JSON) writes the rates as strings; read back they are the same."""
    import json

    from imusim.sensors.imu import ImuConfig

    block = ImuConfig.model_validate({"grade": "automotive", "sampling": "grade"})
    again = ImuConfig.model_validate(json.loads(json.dumps(block.model_dump(mode="json"))))
    assert again.sampling == block.sampling
    assert again.sampling.triad("gyroscope", 104.0) == ("butterworth", 33.0, 2)


RATE_BAD = {
    "rate_not_offered": (
        {"rate": 100},
        ["imu.sampling.rates", "104", "6667", "100 Hz", "imu_rate_hz"],
    ),
    "rate_bandwidth_above_nyquist": (
        {
            "sampling": {
                "odr_hz": 1000,
                "bandwidth_hz": 100,
                "rates": {"100": {"gyroscope": {"bandwidth_hz": 700}}},
            }
        },
        ["imu.sampling.rates.100.gyroscope.bandwidth_hz", "500 Hz", "output rate 100 Hz"],
    ),
    "none_with_bandwidth": (
        {"sampling": {"odr_hz": 1000, "filter": "none", "bandwidth_hz": 100}},
        ["imu.sampling.bandwidth_hz", "filter: none"],
    ),
    "rate_key_not_a_number": (
        {"sampling": {"odr_hz": 1000, "bandwidth_hz": 100, "rates": {"fast": {}}}},
        ["imu.sampling.rates"],
    ),
}


@pytest.mark.parametrize("case", sorted(RATE_BAD))
def test_bad_rate_tables_exit_2_with_one_paragraph(tmp_path, case):
    change, needles = RATE_BAD[case]
    prof = automotive(change.get("rate", 104))
    if "sampling" in change:
        prof["imu"] = {"sampling": change["sampling"]}
        prof["imu_rate_hz"] = 100
    assert_generate_refused(tmp_path, prof, needles)
