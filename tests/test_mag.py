"""The magnetometer plug-in against independent derivations.

* At rest, the tilt-compensated heading from the true body field equals the true yaw plus the
  declination that pygeomag gives directly (not through imusim.nav.geomag).
* A least-squares ellipsoid fit of the measured field over the six positions and rotations of
  calibration.yaml recovers the hard and soft iron within five times the standard errors of the
  fit, which follow from the noise and the sample geometry (the linearized covariance
  sigma^2 (J^T J)^-1 of the fit).
* The white noise and the Gauss-Markov drift of m - true_m have the specified statistics within
  bounds that follow from the sample size.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from scipy.optimize import least_squares

from imusim.cli import main
from imusim.core import timebase
from imusim.dataset import read_table
from imusim.pipeline import generate
from imusim.profile import ProfileError, profile_from_dict

ROOT = Path(__file__).resolve().parents[1]
CALIBRATION = yaml.safe_load((ROOT / "trajectories" / "calibration.yaml").read_text())
HARD_IRON_UT = [12.0, -7.5, 4.0]
SOFT_IRON = [[1.05, 0.02, -0.01], [0.02, 0.97, 0.03], [-0.01, 0.03, 1.01]]  # symmetric


def _calibration(mag: dict, **top) -> dict:
    return {**CALIBRATION, "name": "calibration", **top, "mag": mag}


def _run(tmp_path, data, seed=0, name="d", **kw):
    return generate(profile_from_dict(data), tmp_path / name, seed=seed, **kw)


def _pygeomag_declination(lat_rad, lon_rad, alt_m, decimal_year) -> float:
    from pygeomag import GeoMag

    result = GeoMag(coefficients_file="wmm/WMM_2025.COF").calculate(
        math.degrees(lat_rad), math.degrees(lon_rad), alt_m / 1000.0, decimal_year
    )
    return math.radians(result.d)


def test_tilt_compensated_heading_is_yaw_plus_declination(tmp_path):
    out = _run(tmp_path, _calibration({"rate_hz": 50, "noise_ut": 0.0, "gm_sigma_ut": 0.0}))
    mag, truth = read_table(out, "mag"), read_table(out, "truth")
    # 50 Hz divides the IMU's 100 Hz: every magnetometer epoch is an IMU epoch, bit for bit.
    rows = np.searchsorted(truth["t"], mag["t"])
    assert np.array_equal(truth["t"][rows], mag["t"])
    roll, pitch, yaw = (truth[c][rows] for c in ("roll", "pitch", "yaw"))
    keep = np.abs(pitch) < math.radians(80)  # the heading is undefined with the x axis vertical
    assert keep.sum() > 5000
    bx, by, bz = (mag[f"true_m_{a}"][keep] for a in "xyz")
    r, p = roll[keep], pitch[keep]
    # Level the body field: undo roll, then pitch (z-y-x Euler angles, FRD to NED).
    xh = bx * np.cos(p) + (by * np.sin(r) + bz * np.cos(r)) * np.sin(p)
    yh = by * np.cos(r) - bz * np.sin(r)
    magnetic_heading = np.arctan2(-yh, xh)
    # The run's date advances with t (the secular variation moves the declination by ~1e-8 rad
    # over the 8 minutes): pygeomag at every 100th kept row, at that row's date.
    year0 = timebase.decimal_year(timebase.parse_start_time(timebase.DEFAULT_START))
    lat, lon, alt = (truth[c][0] for c in ("lat", "lon", "alt"))
    t = mag["t"][keep]
    sample = np.arange(0, t.size, 100)
    declination = np.array(
        [_pygeomag_declination(lat, lon, alt, year0 + t[i] / (365 * 86400.0)) for i in sample]
    )
    err = np.angle(np.exp(1j * (magnetic_heading[sample] + declination - yaw[keep][sample])))
    assert np.max(np.abs(err)) < 1e-9


def _ellipsoid_fit(m, field_norm):
    """Hard iron h and symmetric soft iron S from |S^-1 (m - h)| = |B|, by least squares."""

    def unpack(x):
        h = x[:3]
        a, b, c, d, e, f = x[3:]
        return h, np.array([[a, d, e], [d, b, f], [e, f, c]])

    def residual(x):
        h, S = unpack(x)
        return np.linalg.norm(np.linalg.solve(S, (m - h).T).T, axis=1) - field_norm

    x0 = np.concatenate([m.mean(axis=0), [1, 1, 1, 0, 0, 0]])
    fit = least_squares(residual, x0, x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return unpack(fit.x), fit.jac


def test_ellipsoid_fit_recovers_hard_and_soft_iron(tmp_path):
    sigma_ut = 0.3
    cfg = {
        "rate_hz": 50,
        "hard_iron_ut": HARD_IRON_UT,
        "soft_iron": SOFT_IRON,
        "noise_ut": sigma_ut,
        "gm_sigma_ut": 0.0,
        "lsb_nt": None,
    }
    out = _run(tmp_path, _calibration(cfg), seed=3)
    mag = read_table(out, "mag")
    m = np.stack([mag[f"m_{a}"] for a in "xyz"], axis=1) * 1e6  # uT
    true = np.stack([mag[f"true_m_{a}"] for a in "xyz"], axis=1) * 1e6
    (h, S), jac = _ellipsoid_fit(m, np.linalg.norm(true, axis=1))
    # The residual is the noise projected through S^-1 on the field's direction: for isotropic
    # noise of sigma per axis its standard deviation is sigma |S^-T u| <= sigma ||S^-1||.  The
    # fit's linearized covariance is then at most sigma_r^2 (J^T J)^-1.
    sigma_r = sigma_ut * np.linalg.norm(np.linalg.inv(SOFT_IRON), 2)  # an upper bound
    se = sigma_r * np.sqrt(np.diag(np.linalg.inv(jac.T @ jac)))
    S_true = np.array(SOFT_IRON)
    estimate = np.concatenate([h, np.diag(S), [S[0, 1], S[0, 2], S[1, 2]]])
    truth = np.concatenate(
        [HARD_IRON_UT, np.diag(S_true), [S_true[0, 1], S_true[0, 2], S_true[1, 2]]]
    )
    assert np.all(np.abs(estimate - truth) < 5 * se), (estimate - truth) / se
    # The standard errors are small against the effects: a real recovery, not a loose bound.
    assert np.all(se[:3] < 0.05) and np.all(se[3:] < 1e-3)


def test_noise_and_drift_statistics(tmp_path):
    sigma_ut, gm_ut, tau, rate = 0.4, 0.25, 0.5, 100.0
    data = {
        "name": "still",
        "vehicle": "static",
        "imu_rate_hz": 100,
        "initial": {"lat_deg": -33.9, "lon_deg": 18.4, "alt_m": 20, "heading_deg": 10},
        "segments": [{"hold": {"duration_s": 600}}],
        "mag": {
            "rate_hz": rate,
            "noise_ut": sigma_ut,
            "gm_sigma_ut": gm_ut,
            "gm_tau_s": tau,
            "lsb_nt": None,
        },
    }
    mag = read_table(_run(tmp_path, data, seed=11), "mag")
    err = np.stack([mag[f"m_{a}"] - mag[f"true_m_{a}"] for a in "xyz"]) * 1e6
    drift = np.stack([mag[f"true_bias_{a}"] for a in "xyz"]) * 1e6
    white = err - drift
    n = white.shape[1]
    # White noise: sample variance / sigma^2 has a standard deviation sqrt(2 / (n - 1)).
    ratio = white.var(axis=1, ddof=1) / sigma_ut**2
    assert np.all(np.abs(ratio - 1) < 5 * math.sqrt(2 / (n - 1))), ratio
    lag1 = np.sum(white[:, 1:] * white[:, :-1], axis=1) / np.sum(white**2, axis=1)
    assert np.all(np.abs(lag1) < 5 / math.sqrt(n)), lag1
    # Gauss-Markov: an AR(1) with phi = exp(-dt / tau); the sample variance of n samples has a
    # relative standard deviation sqrt(2 / n (1 + phi^2) / (1 - phi^2)).
    phi = math.exp(-1 / (rate * tau))
    rel = math.sqrt(2 / n * (1 + phi**2) / (1 - phi**2))
    gm_ratio = drift.var(axis=1) / gm_ut**2
    assert np.all(np.abs(gm_ratio - 1) < 5 * rel), gm_ratio
    lag = int(round(rate * tau))
    d = drift - drift.mean(axis=1, keepdims=True)
    corr = np.sum(d[:, lag:] * d[:, :-lag], axis=1) / np.sum(d**2, axis=1)
    # Bartlett: the autocorrelation estimate's standard deviation is about sqrt(rel^2 / 2) here.
    assert np.all(np.abs(corr - math.exp(-1)) < 5 * rel), corr


def test_the_data_do_not_depend_on_the_windows(tmp_path):
    data = _calibration({"rate_hz": 25, "hard_iron_ut": HARD_IRON_UT, "lever_arm_m": [0.3, 0, 0]})
    a = read_table(_run(tmp_path, data, seed=5, name="a"), "mag")
    b = read_table(_run(tmp_path, data, seed=5, name="b", chunk_epochs=997), "mag")
    assert all(a[c].tobytes() == b[c].tobytes() for c in a)


def test_range_and_lsb(tmp_path):
    cfg = {"rate_hz": 10, "range_ut": 20.0, "lsb_nt": 100.0, "noise_ut": 0.0}
    mag = read_table(_run(tmp_path, _calibration(cfg)), "mag")
    m = np.stack([mag[f"m_{a}"] for a in "xyz"])
    assert np.max(np.abs(m)) <= 20e-6 + 1e-18
    counts = m / 100e-9
    assert np.max(np.abs(counts - np.round(counts))) < 1e-6


def test_manifest_records_the_field_and_the_time(tmp_path):
    out = _run(tmp_path, _calibration({"rate_hz": 10}, start_time="2027-03-01T06:00:00Z"))
    manifest = json.loads((out / "manifest.json").read_text())
    entry = manifest["sensors"]["Magnetometer"]["field_at_start_point"]
    assert 20e-6 < entry["total_intensity_T"] < 70e-6
    assert manifest["time"]["start_time_utc"] == "2027-03-01T06:00:00Z"
    assert manifest["time"]["leap_seconds"] == 18
    assert manifest["files"]["mag.parquet"]["columns"]["m_x"] == "T"


@pytest.mark.parametrize(
    ("mag", "top", "words"),
    [
        ({"noise_ut": -1}, {}, ["mag.noise_ut", ">= 0"]),
        ({"preset": "hmc"}, {}, ["mag.preset", "presets: rm3100, lis3mdl, bmm150"]),
        ({"soft_iron": [[1, 0], [0, 1]]}, {}, ["mag.soft_iron", "3x3"]),
        ({"soft_iron": [[1, 0, 0], [0, 0, 0], [0, 0, 1]]}, {}, ["mag.soft_iron", "invertible"]),
        ({"noise_ut": 1, "noise_mgauss": 3}, {}, ["noise_ut and noise_mgauss"]),
        ({"volume": 3}, {}, ["mag", "unknown key 'volume'"]),
        ({}, {"start_time": "2031-01-01T00:00:00Z"}, ["mag", "WMM2025", "start_time"]),
        ({}, {"start_time": "yesterday"}, ["start_time", "ISO 8601"]),
    ],
)
def test_bad_mag_input_is_one_paragraph_and_writes_nothing(tmp_path, mag, top, words):
    data = _calibration({"rate_hz": 10, **mag}, **top)
    with pytest.raises(ProfileError) as info:
        profile_from_dict(data, source="p.yaml")
    text = str(info.value)
    assert text.startswith("p.yaml: ") and "\n" not in text
    assert all(w in text for w in words), text
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(data))
    result = CliRunner().invoke(main, ["generate", "--profile", str(path), "--out", "o"])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert not (tmp_path / "o").exists() and not Path("o").exists()


def test_a_missing_field_model_names_the_install(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "pygeomag" else real(name)
    )
    with pytest.raises(ProfileError, match=r"pip install 'imusim\[mag\]'"):
        profile_from_dict(_calibration({"rate_hz": 10}), source="p.yaml")
