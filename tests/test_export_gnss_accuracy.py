"""The GNSS receiver's reported accuracy (gnss.parquet sigma_h, sigma_v, sigma_vel).

The receiver reports the model's stationary 1-sigma times ``reported_accuracy_scale``: honest at
1 (the normalized errors have unit spread), optimistic below, pessimistic above; the scale
changes nothing else in the data.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest

from imusim.dataset import check_dataset, read_table
from imusim.nav import earth
from imusim.pipeline import generate
from imusim.profile import ProfileError, profile_from_dict
from imusim.sensors.gnss import GNSS_ACCURACY_COLUMNS, GNSS_COLUMNS, GNSS_TRUE_COLUMNS, TABLE
from imusim.sensors.noise import noise_model


def profile(**gnss):
    return {
        "vehicle": "car",
        "imu_rate_hz": 10,
        "initial": {"lat_deg": 48.7, "lon_deg": 9.1, "alt_m": 300, "heading_deg": 30},
        "segments": [
            {"hold": {"duration_s": 5}},
            {"accelerate": {"to_speed_mps": 10, "accel_mps2": 1.0}},
            {"straight": {"duration_s": 400}},
        ],
        "gnss": {"rate_hz": 10, "outages": [{"start_s": 50, "end_s": 60}], **gnss},
    }


def test_the_columns_come_after_the_contract_and_truth_columns():
    assert TABLE.column_names == GNSS_COLUMNS + GNSS_TRUE_COLUMNS + GNSS_ACCURACY_COLUMNS
    assert GNSS_ACCURACY_COLUMNS == ["sigma_h", "sigma_v", "sigma_vel"]
    assert len(GNSS_TRUE_COLUMNS) == 6
    assert [TABLE.columns[c].unit for c in GNSS_ACCURACY_COLUMNS] == ["m", "m", "m/s"]
    assert not any(TABLE.columns[c].nullable for c in GNSS_ACCURACY_COLUMNS)


@pytest.mark.parametrize("scale", [1.0, 0.5, 3.0])
def test_reported_accuracy_is_the_model_sigma_times_the_scale(tmp_path, scale):
    out = generate(profile(preset="sbas", reported_accuracy_scale=scale), tmp_path / "d",
                   duration_s=100)  # fmt: skip
    check_dataset(out)  # the new columns are registered: the checker accepts them
    g = read_table(out, "gnss")
    sbas = {"h": math.hypot(0.2, 0.38), "v": math.hypot(0.3, 0.86), "vel": 0.05}
    for c, key in (("sigma_h", "h"), ("sigma_v", "v"), ("sigma_vel", "vel")):
        assert np.all(g[c] == pytest.approx(scale * sbas[key], rel=1e-15)), c
    # Filled also without a fix (what the receiver would claim with one).
    assert (~g["valid"]).sum() == 100 and np.isfinite(g["sigma_h"][~g["valid"]]).all()
    assert pq.read_table(out / "gnss.parquet").column("sigma_h").null_count == 0
    # One model: the noise model's stationary sigma of the same run.
    gnss = noise_model(json.loads((out / "manifest.json").read_text())).gnss
    assert g["sigma_h"][0] == pytest.approx(scale * gnss.position_sigma_ned_m[0], rel=1e-15)
    assert g["sigma_v"][0] == pytest.approx(scale * gnss.position_sigma_ned_m[2], rel=1e-15)
    assert g["sigma_vel"][0] == pytest.approx(scale * gnss.velocity_sigma_mps, rel=1e-15)


def test_the_scale_changes_only_the_reported_accuracy(tmp_path):
    a = read_table(generate(profile(), tmp_path / "a", duration_s=60), "gnss")
    b = read_table(
        generate(profile(reported_accuracy_scale=0.25), tmp_path / "b", duration_s=60), "gnss"
    )
    for c in GNSS_COLUMNS + GNSS_TRUE_COLUMNS:
        assert np.array_equal(a[c], b[c], equal_nan=True), c
    assert np.array_equal(b["sigma_h"], 0.25 * a["sigma_h"])


def test_an_honest_receiver_has_unit_normalized_errors(tmp_path):
    # White errors only, so that 4000 fixes are 4000 independent draws.
    gnss = {"preset": "rtk", "sigma_h_m": 1.5, "gm_sigma_h_m": 0.0, "sigma_v_m": 2.0,
            "gm_sigma_v_m": 0.0, "sigma_vel_mps": 0.1, "gm_sigma_vel_mps": 0.0}  # fmt: skip
    g = read_table(generate(profile(**gnss), tmp_path / "d", duration_s=400), "gnss")
    ok = g["valid"]
    r_m, _ = earth.radii(g["true_lat"][ok])
    e_n = (g["lat"][ok] - g["true_lat"][ok]) * (r_m + g["true_alt"][ok])
    e_d = -(g["alt"][ok] - g["true_alt"][ok])
    e_v = g["v_e"][ok] - g["true_v_e"][ok]
    n = ok.sum()
    bound = 4.5 / math.sqrt(2 * n)  # 4.5 standard errors of a sample sigma
    for e, s in ((e_n, g["sigma_h"][ok]), (e_d, g["sigma_v"][ok]), (e_v, g["sigma_vel"][ok])):
        assert abs(np.std(e / s) - 1.0) < bound


@pytest.mark.parametrize("bad", [0, -1.0, "big"])
def test_the_scale_must_be_positive(bad):
    with pytest.raises(ProfileError) as e:
        profile_from_dict(profile(reported_accuracy_scale=bad), source="p.yaml")
    assert "gnss.reported_accuracy_scale" in str(e.value)
