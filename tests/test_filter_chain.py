"""The sampling chain's group delay, and the reference filter on a dataset made with a chain
(imusim.analysis.filter.chain).

The delay is checked against scipy.signal.group_delay (its own evaluation of the filter's
phase) and the analog Butterworth's closed form sqrt(2) / w_c, the sinc's against its linear
phase; the data against the truth's own increments at the stamps; the filter by its NEES
with the delay taken out and left in.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import scipy.signal

import imusim
from imusim.analysis.filter import chain as chain_mod
from imusim.analysis.filter import run_filter
from imusim.analysis.filter import runner as runner_mod
from imusim.nav import quaternion as quat
from imusim.sensors.imu.sampling import _Filter, chain_delays


# scipy warns of a section's small denominator at 1e-3 Hz of 6656 Hz; its delay is still right.
@pytest.mark.filterwarnings("ignore:The filter's denominator is extremely small")
@pytest.mark.parametrize("order", [1, 2, 3, 4])
@pytest.mark.parametrize("bw_hz", [4.3, 33.0, 550.0])
def test_butterworth_delay_is_scipys_group_delay_at_zero_frequency(order, bw_hz):
    fs = 6656.0
    f = _Filter("butterworth", bw_hz, order, fs, 64)
    # Section by section (the whole polynomial is ill-conditioned at 4.3 Hz of 6656 Hz).
    gd = sum(scipy.signal.group_delay((row[:3], row[3:]), w=[1e-3], fs=fs)[1][0] for row in f.sos)
    assert f.delay_samples() == pytest.approx(gd, rel=1e-6)
    if order == 2:
        # The analog prototype: H(s) = 1 / (s^2 / w^2 + sqrt(2) s / w + 1), delay sqrt(2) / w,
        # with the bilinear transform's pre-warped w (its delay differs by O((w / fs)^2)).
        wc = 2.0 * fs * math.tan(math.pi * bw_hz / fs)
        assert f.delay_samples() / fs == pytest.approx(math.sqrt(2.0) / wc, rel=1e-3)


@pytest.mark.parametrize("order", [1, 2, 3])
def test_sinc_delay_is_its_linear_phase(order):
    f = _Filter("sinc", None, order, 1800.0, 18)
    assert f.delay_samples() == pytest.approx(order * (18 - 1) / 2.0, rel=1e-12)
    assert _Filter("none", None, 1, 1800.0, 18).delay_samples() == 0.0


def _turning_car(sampling, rate_hz=104.0, grade=None):
    """25 s of a car at 15 m/s: straight, a 90 deg turn at 18 deg/s, a braking stop."""
    imu = {"sampling": sampling} if grade is None else {"grade": grade, "sampling": sampling}
    return {
        "vehicle": "car",
        "imu_rate_hz": rate_hz,
        "initial": {"lat_deg": 45.0, "lon_deg": 7.0, "alt_m": 300.0, "speed_mps": 15.0},
        "segments": [
            {"straight": {"duration_s": 5}},
            {"turn": {"angle_deg": 90, "rate_dps": 18}},
            {"straight": {"duration_s": 5}},
            {"accelerate": {"to_speed_mps": 0.0, "accel_mps2": 2.0}},
            {"hold": {"duration_s": 3}},
        ],
        "imu": imu,
    }


def _triads(frame, cols):
    return np.column_stack([frame[c].to_numpy() for c in cols])


def test_the_chain_lags_the_motion_and_undelayed_puts_it_back():
    """An ideal IMU behind a Butterworth (gyros 33 Hz, accelerometers 52 Hz, order 2): the
    increments lag the truth's by each triad's delay; taken back, they are the truth's to the
    interpolation's own error, far below what the lag made."""
    sampling = {
        "odr_hz": 6656,
        "bandwidth_hz": 52.0,
        "order": 2,
        "gyroscope": {"bandwidth_hz": 33.0},
    }
    ds = imusim.simulate(_turning_car(sampling), seed=1)
    entry = ds.manifest["sensors"]["ImuErrors"]["physics"]["sampling"]
    delays = chain_delays(entry)
    tau_g = delays["gyroscope"][0] / 104.0
    assert tau_g == pytest.approx(entry["gyroscope"]["delay_s"]["increments"], rel=1e-12)
    assert tau_g == pytest.approx(6.82e-3, rel=1e-3)
    imu = {
        "t": ds.imu["t"].to_numpy(),
        "f": _triads(ds.imu, ["f_x", "f_y", "f_z"]),
        "w": _triads(ds.imu, ["w_x", "w_y", "w_z"]),
        "dv": _triads(ds.imu, ["dv_x", "dv_y", "dv_z"]),
        "dtheta": _triads(ds.imu, ["dtheta_x", "dtheta_y", "dtheta_z"]),
    }
    back = chain_mod.undelayed(imu, delays)
    for col, names in (("dtheta", "dtheta_"), ("dv", "dv_"), ("w", "w_"), ("f", "f_")):
        truth = _triads(ds.truth, [f"{names}{a}" for a in "xyz"])
        inner = slice(2, -2)  # the ends extrapolate
        lagged = np.abs(imu[col] - truth)[inner].max()
        taken = np.abs(back[col] - truth)[inner].max()
        assert taken < lagged / 100.0, (col, taken, lagged)
    # The increments still sum to the chain's own, but for the fraction s of the first and
    # the last interval: the interpolation telescopes.
    for col, sensor in (("dtheta", "gyroscope"), ("dv", "accelerometer")):
        s = delays[sensor][1]
        total = imu[col].sum(axis=0) - back[col].sum(axis=0)
        np.testing.assert_allclose(total, s * (imu[col][1] - imu[col][-1]), atol=1e-9)


def test_undelayed_moves_a_ramp_exactly_and_keeps_row_0():
    n, s = 50, 0.37
    k = np.arange(n, dtype=float)
    rate = np.column_stack([k, 2 * k, -k])  # a ramp: linear interpolation is exact
    inc = np.vstack([np.zeros(3), 0.5 * (rate[1:] + rate[:-1])])  # its trapezoid, dt = 1
    imu = {"t": k, "f": rate, "w": rate, "dv": inc, "dtheta": inc}
    out = chain_mod.undelayed(imu, {"accelerometer": (s, s), "gyroscope": (-s, -s)})
    np.testing.assert_allclose(out["f"], rate + s * np.array([1, 2, -1]), atol=1e-12)
    np.testing.assert_allclose(out["w"], rate - s * np.array([1, 2, -1]), atol=1e-12)
    # The increment of a ramp r(t) over (k - 1 + s, k + s]: r(k - 1/2 + s).
    want = np.vstack([np.zeros(3), (k[1:, None] - 0.5 + s) * np.array([1, 2, -1])])
    np.testing.assert_allclose(out["dv"][:-1], want[:-1], atol=1e-9)
    # The last interval: k + s is past the samples, and the last interval's value goes on.
    np.testing.assert_allclose(out["dv"][-1], inc[-1], atol=1e-9)
    assert np.all(out["dtheta"][0] == 0.0)
    assert out["t"] is imu["t"]


def _minute_of_turns(grade, sampling):
    """A minute of turns both ways at 18 deg/s, a braking and a speeding up, 1 Hz GNSS."""
    prof = _turning_car(sampling, grade=grade)
    turn = lambda deg: {"turn": {"angle_deg": deg, "rate_dps": 18}}  # noqa: E731
    straight = {"straight": {"duration_s": 8}}
    brake = {"accelerate": {"to_speed_mps": 5.0, "accel_mps2": 2.0}}
    speed_up = {"accelerate": {"to_speed_mps": 15.0, "accel_mps2": 1.5}}
    prof["segments"] = [straight, turn(90), straight, turn(-180), straight, turn(90)]
    prof["segments"] += [brake, speed_up, straight]
    prof["gnss"] = {"preset": "standalone", "rate_hz": 1}
    return prof


def _attitude(sol):
    return sol[["q_w", "q_x", "q_y", "q_z"]].to_numpy()


def _apart(a, b):
    """The largest attitude angle [rad] and horizontal velocity [m/s] between two solutions."""
    dq = quat.multiply(_attitude(a), quat.conjugate(_attitude(b)))
    angle = 2.0 * np.arcsin(np.clip(np.linalg.norm(dq[:, 1:], axis=1), 0.0, 1.0))
    dv = a[["v_n", "v_e"]].to_numpy() - b[["v_n", "v_e"]].to_numpy()
    return angle.max(), np.abs(dv).max()


def test_with_the_delay_out_the_filter_answers_as_without_the_chain(monkeypatch):
    """A tactical IMU behind a 20 Hz Butterworth of order 2 (11 ms of delay) and the same run
    without the chain (the same error draws: the chain changes only the motion the part
    sees): with the delay taken out the two solutions agree to a twentieth of the filter's
    own sigma; left in, they are apart by ten sigma in attitude and one in velocity."""
    sampling = {"odr_hz": 2080, "bandwidth_hz": 20.0, "order": 2}
    prof = _minute_of_turns("tactical", sampling)
    plain = _minute_of_turns("tactical", sampling)
    plain["imu"].pop("sampling")
    ds, ds_plain = imusim.simulate(prof, seed=3), imusim.simulate(plain, seed=3)
    want = run_filter(ds_plain)
    taken = run_filter(ds)
    monkeypatch.setattr(runner_mod, "undelayed", lambda imu, delays: imu)
    left = run_filter(ds)
    sigma_att = want[["sigma_att_n", "sigma_att_e", "sigma_att_d"]].to_numpy().min(axis=1)
    sigma_v = want[["sigma_v_n", "sigma_v_e"]].to_numpy().min(axis=1)
    att_taken, v_taken = _apart(taken, want)
    att_left, v_left = _apart(left, want)
    # The rest of the difference is the interpolation's mixing of neighbouring samples' noise
    # (measured: 0.8 % of sigma in attitude, 0.6 % in velocity).
    assert att_taken < 0.05 * np.median(sigma_att) and v_taken < 0.05 * np.median(sigma_v)
    assert att_left > np.median(sigma_att) and v_left > 0.5 * np.median(sigma_v)
    assert att_left > 100 * att_taken and v_left > 20 * v_taken


def test_the_filter_takes_the_automotive_parts_own_chain():
    """``sampling: grade`` of the automotive preset (the ASM330LHH at 104 Hz): taken, with
    both triads' delays."""
    ds = imusim.simulate(_minute_of_turns("automotive", "grade"), seed=4)
    sol = run_filter(ds)
    assert len(sol) > 60 and np.isfinite(sol["sigma_att_d"]).all()
    delays = chain_delays(ds.manifest["sensors"]["ImuErrors"]["physics"]["sampling"])
    assert delays["gyroscope"][0] * (1 / 104) == pytest.approx(6.82e-3, rel=1e-3)
    assert delays["accelerometer"][0] * (1 / 104) == pytest.approx(4.33e-3, rel=1e-3)


def test_a_chain_the_manifest_does_not_record_is_one_paragraph():
    from imusim.analysis.filter.params import FilterError, sensors_of

    sampling = {"odr_hz": 2080, "bandwidth_hz": 20.0, "order": 2}
    prof = _turning_car(sampling, grade="tactical")
    prof["segments"] = [{"straight": {"duration_s": 1}}]
    manifest = json.loads(json.dumps(imusim.simulate(prof, seed=0).manifest))
    assert sensors_of(manifest, "ds").chain_delays["gyroscope"][0] > 0
    del manifest["sensors"]["ImuErrors"]["physics"]["sampling"]
    with pytest.raises(FilterError) as err:
        sensors_of(manifest, "ds")
    msg = str(err.value)
    assert msg.startswith("ds: ") and "sensors.ImuErrors.physics.sampling" in msg
    assert "\n" not in msg
