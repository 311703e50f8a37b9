"""``imusim verify`` gives verdicts: exit 0 pass, 1 fail, 2 a dataset it cannot verify.

One minute of the shipped car (automotive IMU, 100 Hz) is generated once.  Copies of it are
changed consistently with their manifest (the sha256 and rows re-recorded, the row groups kept),
so that the checker lets them through and only the verdict can catch them:

* the truth's gyro z stepped by 1e-4 rad/s (rate and increment alike): the ideal IMU no longer
  flies back to its truth; the horizontal error is set against the closed form of a heading
  error growing like k t;
* the IMU's gyro z given a bias ten times the turn-on sigma its manifest states: the round trip
  still passes, the drift's NEES does not.
"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from imusim.cli import main

STEP_RADPS = 1e-4
DURATION_S = 60.0


@pytest.fixture(scope="module")
def car(tmp_path_factory):
    out = tmp_path_factory.mktemp("verdict") / "car"
    r = CliRunner().invoke(
        main, ["generate", "--profile", "car", "--duration", str(DURATION_S), "--out", str(out)]
    )
    assert r.exit_code == 0, r.output
    return out


def _verify(folder, *args):
    r = CliRunner().invoke(main, ["verify", str(folder), *args])
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    return r


def _step_gyro_z(folder: Path, table: str, step_radps: float) -> None:
    """Add ``step_radps`` to ``table``'s w_z from the second row on, and ``step_radps * dt``
    to dtheta_z (the increment over (t_{k-1}, t_k]), then re-record the file in the manifest."""
    path = folder / f"{table}.parquet"
    with pq.ParquetFile(path) as f:
        rows_per_group = f.metadata.row_group(0).num_rows
        data = f.read()
    cols = {n: data.column(n).to_numpy(zero_copy_only=False) for n in data.column_names}
    dt = np.diff(cols["t"], prepend=cols["t"][0])
    cols["w_z"] = cols["w_z"] + np.where(dt > 0, step_radps, 0.0)
    cols["dtheta_z"] = cols["dtheta_z"] + step_radps * dt
    new = pa.table({n: pa.array(v, type=data.schema.field(n).type) for n, v in cols.items()})
    pq.write_table(new.replace_schema_metadata(data.schema.metadata), path,
                   row_group_size=rows_per_group)  # fmt: skip
    mpath = folder / "manifest.json"
    m = json.loads(mpath.read_text())
    m["files"][path.name]["sha256"] = hashlib.sha256(path.read_bytes()).hexdigest()
    m["files"][path.name]["rows"] = pq.ParquetFile(path).metadata.num_rows
    mpath.write_text(json.dumps(m))


def _copy(car, tmp_path):
    folder = tmp_path / "car"
    shutil.copytree(car, folder)
    return folder


def test_the_shipped_car_passes(car):
    r = _verify(car, "--json")
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    assert rep["verdict"] == "pass" and rep["round_trip_verdict"] == "pass"
    assert rep["imu_drift"]["verdict"] == "pass" and rep["imu_drift"]["t_s"]
    for key in ("horizontal_m", "vertical_m", "velocity_mps", "attitude_rad", "duration_s",
                "epochs", "method", "elapsed_s"):  # fmt: skip
        assert key in rep
    assert all(rep["within"].values())
    # The documented bound: 1e-4 m per hour at 100 Hz or faster, as if 60 s at the least.
    assert rep["rate_hz"] == pytest.approx(100.0, rel=1e-9)
    assert rep["bounds"]["horizontal_m"] == pytest.approx(1e-4 * DURATION_S / 3600.0)
    text = _verify(car)
    assert text.exit_code == 0, text.output
    last = text.stdout.strip().splitlines()[-1]
    assert last.startswith("verify: PASS round trip within bounds (horizontal ")
    assert "IMU drift consistent with its model" in last


def test_the_shipped_car_passes_the_strapdown_too(car):
    r = _verify(car, "--json", "--method", "strapdown")
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    assert rep["verdict"] == "pass" and rep["method"] == "strapdown"
    assert rep["bounds"]["horizontal_m"] == pytest.approx(1e-2 * DURATION_S / 3600.0)


def test_a_gyro_step_in_the_truth_fails(car, tmp_path):
    folder = _copy(car, tmp_path)
    _step_gyro_z(folder, "truth", STEP_RADPS)
    r = _verify(folder, "--json")
    assert r.exit_code == 1, r.output
    rep = json.loads(r.stdout)
    assert rep["verdict"] == "fail" and rep["round_trip_verdict"] == "fail"
    assert not any(rep["within"].values())
    # The car drives level: the step is a heading error psi = k s, which turns the specific
    # force, so dv(t) = k int_0^t s z x a ds = k (t z x v(t) - int_0^t z x v ds) and the
    # position error is its integral (Earth rate and Schuler terms are 1e-2 of it in a minute).
    truth = pq.read_table(car / "truth.parquet", columns=["t", "v_n", "v_e"])
    t, vn, ve = (truth.column(c).to_numpy() for c in ("t", "v_n", "v_e"))

    def integral(y):
        return np.concatenate([[0.0], np.cumsum(np.diff(t) * (y[1:] + y[:-1]) / 2)])

    dvn = STEP_RADPS * (t * -ve - integral(-ve))
    dve = STEP_RADPS * (t * vn - integral(vn))
    expected = np.max(np.hypot(integral(dvn), integral(dve)))
    assert rep["horizontal_m"] == pytest.approx(expected, rel=0.05)
    assert rep["attitude_rad"] == pytest.approx(STEP_RADPS * t[-1], rel=0.01)
    text = _verify(folder)
    assert text.exit_code == 1
    assert text.stdout.strip().splitlines()[-1].startswith("verify: FAIL round trip OUT OF")


def test_imu_errors_larger_than_the_manifest_says_fail(car, tmp_path):
    folder = _copy(car, tmp_path)
    m = json.loads((folder / "manifest.json").read_text())
    sigma = m["sensors"]["ImuErrors"]["gyroscope"]["si"]["turn_on_bias_rad_per_s"][2]
    _step_gyro_z(folder, "imu", 10.0 * sigma)
    r = _verify(folder, "--json")
    assert r.exit_code == 1, r.output
    rep = json.loads(r.stdout)
    assert rep["round_trip_verdict"] == "pass"  # the truth is untouched
    drift = rep["imu_drift"]
    assert rep["verdict"] == "fail" and drift["verdict"] == "fail"
    assert not all(drift["within"]["attitude"])
    assert max(drift["nees"]["attitude"]) > drift["nees_bound"]
    text = _verify(folder)
    assert text.exit_code == 1
    assert "IMU drift NOT consistent with its model" in text.stdout.strip().splitlines()[-1]


def test_a_damaged_dataset_is_an_error(car, tmp_path):
    folder = _copy(car, tmp_path)
    path = folder / "truth.parquet"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # the manifest's sha256 no longer matches
    path.write_bytes(bytes(data))
    for args in ((), ("--json",)):
        r = _verify(folder, *args)
        assert r.exit_code == 2, r.output
        assert r.stdout == "" and r.stderr.count("\n") == 1 and "truth.parquet" in r.stderr


def test_the_nees_bound_is_the_bonferroni_chi_square_quantile():
    """Against the closed form of chi-square with 3 dof: P(X > x) = erfc(sqrt(x / 2)) +
    sqrt(2 x / pi) exp(-x / 2)."""
    from imusim.analysis.roundtrip import NEES_ALPHA, nees_bound

    for n in (1, 6, 36):
        x = nees_bound(n)
        tail = math.erfc(math.sqrt(x / 2)) + math.sqrt(2 * x / math.pi) * math.exp(-x / 2)
        assert tail == pytest.approx(NEES_ALPHA / n, rel=1e-9)


def _turning_platform(rate, lat):
    """20 s of a level platform at rest turning at ``rate`` [rad/s] about z, at latitude
    ``lat`` [rad]: the times, the normal gravity there and the truth table."""
    from imusim.nav import earth

    t = np.arange(0.0, 20.25, 0.25)
    g = float(earth.normal_gravity(lat, 0.0))
    zero = np.zeros_like(t)
    truth = {"t": t, "lat": zero + lat, "lon": zero, "alt": zero, "v_n": zero, "v_e": zero,
             "v_d": zero, "q_w": np.cos(rate * t / 2), "q_x": zero, "q_y": zero,
             "q_z": np.sin(rate * t / 2), "f_x": zero, "f_y": zero, "f_z": zero - g,
             "w_x": zero, "w_y": zero, "w_z": zero + rate}  # fmt: skip
    return t, g, truth


def test_the_drift_model_carries_scale_factor_through_a_turn():
    """A platform at rest turning at a constant yaw rate w: a gyro z scale factor s gives a
    heading error s w t, an accelerometer z scale factor s' a vertical velocity error s' g t
    (Earth rate and the vertical channel's instability: below 1e-3 of it in 20 s)."""
    from imusim.analysis.roundtrip import predict_drift_covariance

    rate, sigma_g, sigma_a, lat = 0.3, 1e-3, 2e-3, 0.7
    t, g, truth = _turning_platform(rate, lat)
    zero = np.zeros_like(t)
    P0 = np.zeros((39, 39))  # the system without the acceleration effects' 21 states
    P0[21 + 8, 21 + 8] = sigma_a**2  # E_a[2, 2], the state's entries row by row after 21
    P0[30 + 8, 30 + 8] = sigma_g**2  # E_g[2, 2]
    times = np.array([5.0, 10.0, 20.0])
    inf = np.full(3, np.inf)
    # Without and with the running integrals of f and w (sparse_truth's), which give the
    # steps' mean rates.
    integrals = {f"int_{q}_{c}": zero for q in "fw" for c in "xyz"}
    integrals.update({"int_f_z": -g * t, "int_w_z": rate * t})
    for table in (truth, {**truth, **integrals}):
        P = predict_drift_covariance(table, P0, np.zeros((12, 12)), inf, inf, times)
        assert np.sqrt(P[:, 8, 8]) == pytest.approx(sigma_g * rate * times, rel=1e-3)
        assert np.sqrt(P[:, 5, 5]) == pytest.approx(sigma_a * g * times, rel=1e-3)


@pytest.mark.parametrize(
    ("state", "row", "power", "what"),
    [
        (39 + 8, 8, 1, "g-sensitivity G_zz: heading error G g t"),
        (48 + 2, 5, 2, "nonlinearity K2_z: vertical velocity error K2 g^2 t"),
        (51 + 8, 8, 2, "g^2-sensitivity G2_zz: heading error G2 g^2 t"),
    ],
)
def test_the_drift_model_carries_the_acceleration_effects(state, row, power, what):
    """A level platform at rest: f^b = (0, 0, -g), so each term along z is a constant error of
    size sigma g^power in the heading rate or the vertical acceleration (the heading and the
    vertical velocity stay clear of the Schuler loop over 20 s; the vertical channel's
    instability is below 1e-3 of it)."""
    from imusim.analysis.roundtrip import predict_drift_covariance
    from imusim.nav import earth

    lat, sigma = 0.7, 1e-5
    t = np.arange(0.0, 20.25, 0.25)
    g = float(earth.normal_gravity(lat, 0.0))
    zero = np.zeros_like(t)
    truth = {"t": t, "lat": zero + lat, "lon": zero, "alt": zero, "v_n": zero, "v_e": zero,
             "v_d": zero, "q_w": zero + 1.0, "q_x": zero, "q_y": zero, "q_z": zero,
             "f_x": zero, "f_y": zero, "f_z": zero - g, "w_x": zero, "w_y": zero,
             "w_z": zero}  # fmt: skip
    P0 = np.zeros((72, 72))
    P0[state, state] = sigma**2
    times = np.array([5.0, 10.0, 20.0])
    inf = np.full(3, np.inf)
    P = predict_drift_covariance(truth, P0, np.zeros((12, 12)), inf, inf, times)
    assert np.sqrt(P[:, row, row]) == pytest.approx(sigma * g**power * times, rel=1e-3), what


@pytest.mark.parametrize("term", ["nonlinearity", "scale_factor_g_sensitivity"])
def test_the_drift_model_carries_the_gyro_rate_terms(term):
    """A level platform turning at a constant rate about z: the z gyro's nonlinearity K2g_z
    is a constant heading-rate error K2g rate^2, its scale-factor g-sensitivity S_zz one of
    rate S_zz f_z = -rate S_zz g; the heading error grows as that rate times t."""
    from imusim.analysis.roundtrip import predict_drift_covariance

    rate, lat, sigma = 0.3, 0.7, 1e-3
    t, g, truth = _turning_platform(rate, lat)
    P0 = np.zeros((72, 72))
    # K2g_z, the last of the three states after G2; S_zz, the last of the nine after them
    state, size = (60 + 2, rate**2) if term == "nonlinearity" else (63 + 8, rate * g)
    P0[state, state] = sigma**2
    times = np.array([5.0, 10.0, 20.0])
    inf = np.full(3, np.inf)
    P = predict_drift_covariance(truth, P0, np.zeros((12, 12)), inf, inf, times)
    assert np.sqrt(P[:, 8, 8]) == pytest.approx(sigma * size * times, rel=1e-3)


def test_the_drift_steps_as_the_error_state_model_does():
    """The drift's prediction and errorstate's share one stepping loop: with the matrix-error
    states at zero its first 21 states are predict_covariance's with constant biases, on a
    turning platform with Gauss-Markov and white noise, to 1e-10 of each entry's scale (the two
    systems' widths differ, and so may the Pade degree of their exponentials: 4e-12 here)."""
    from imusim.analysis.roundtrip import predict_drift_covariance
    from imusim.nav import earth
    from imusim.nav import errorstate as es

    rate, lat = 0.3, 0.7
    t = np.arange(0.0, 30.25, 0.25)
    g = float(earth.normal_gravity(lat, 0.0))
    zero = np.zeros_like(t)
    truth = {"t": t, "lat": zero + lat, "lon": zero, "alt": zero, "v_n": zero + 1.0,
             "v_e": zero, "v_d": zero, "q_w": np.cos(rate * t / 2), "q_x": zero, "q_y": zero,
             "q_z": np.sin(rate * t / 2), "f_x": zero, "f_y": zero, "f_z": zero - g,
             "w_x": zero, "w_y": zero, "w_z": zero + rate}  # fmt: skip
    Q = es.noise_psd(1e-3, 2e-5, 1e-3, 300.0, 1e-5, 100.0)
    P0 = np.zeros((72, 72))
    P0[:21, :21] = np.diag([1e-7, 1e-7, 1.0] + [1e-2] * 3 + [1e-6] * 3 + [1e-6] * 12)
    times = np.array([2.0, 7.5, 30.0])
    got = predict_drift_covariance(truth, P0, Q, 300.0, 100.0, times)
    want = es.predict_covariance(
        truth, P0[:21, :21], Q, 300.0, 100.0, times, step_s=1.0, constant_biases=True
    )["P"]
    d = np.sqrt(np.einsum("nii->ni", want))
    assert np.abs(got[:, 21:, 21:]).max() < 1e-24  # zero to the exponential's rounding
    assert np.max(np.abs(got[:, :21, :21] - want) / (d[:, :, None] * d[:, None, :])) < 1e-10
