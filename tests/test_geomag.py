"""WMM2025 against NOAA's published test values; the spline along a path against direct values.

Sources of the numbers (none is computed here):

* ``REPORT``: the test-value table of the WMM2025 technical report (NOAA NCEI / BGS), the 12
  points at 2025.0 and 2027.5, 0 and 100 km: X, Y, Z, H, F [nT] to 0.1 nT, I, D [deg] to 0.01.
* ``NOAA``: rows of NOAA's 100-point WMM2025 test file (``wmm/WMM2025_FINAL_TEST_VALUES.txt`` in
  NOAA/CIRES's repository of the official ``wmm`` Python package), heights 0 to 83 km, with the
  secular variation: D, I [deg] to 0.01, H, X, Y, Z, F [nT] to 1 nT, dD, dI [deg/yr] to 0.01,
  dH, dX, dY, dZ, dF [nT/yr] to 0.1.  The polar rows lie in the blackout and caution zones.
* ``TABLE_3B``: the report's worked example (2027.5, 100 km, 80 S, 240 E) printed to 1e-10 nT.

Each is reproduced to half its last printed digit.
"""

import math
import sys

import numpy as np
import pytest

from imusim.nav import geomag

pytest.importorskip("pygeomag")

# year, height km, lat, lon deg, X, Y, Z, H, F nT, I, D deg
REPORT = [
    (2025.0, 0, 80, 0, 6521.6, 145.9, 54791.5, 6523.2, 55178.5, 83.21, 1.28),
    (2025.0, 0, 0, 120, 39677.8, -109.6, -10580.2, 39677.9, 41064.3, -14.93, -0.16),
    (2025.0, 0, -80, 240, 6117.5, 15751.9, -52022.5, 16898.1, 54698.2, -72.00, 68.78),
    (2025.0, 100, 80, 0, 6216.0, 92.4, 52598.8, 6216.7, 52964.9, 83.26, 0.85),
    (2025.0, 100, 0, 120, 37688.6, -96.2, -10152.1, 37688.7, 39032.1, -15.08, -0.15),
    (2025.0, 100, -80, 240, 5907.6, 14780.3, -49540.7, 15917.1, 52035.0, -72.19, 68.21),
    (2027.5, 0, 80, 0, 6500.8, 294.5, 54869.4, 6507.5, 55253.9, 83.24, 2.59),
    (2027.5, 0, 0, 120, 39701.6, -167.4, -10381.8, 39702.0, 41036.9, -14.65, -0.24),
    (2027.5, 0, -80, 240, 6200.7, 15730.3, -51783.7, 16908.3, 54474.2, -71.92, 68.49),
    (2027.5, 100, 80, 0, 6196.7, 233.8, 52670.5, 6201.1, 53034.3, 83.29, 2.16),
    (2027.5, 100, 0, 120, 37711.5, -148.7, -9969.8, 37711.8, 39007.4, -14.81, -0.23),
    (2027.5, 100, -80, 240, 5984.0, 14760.1, -49317.7, 15927.0, 51825.7, -72.10, 67.93),
]

# The file's columns, in its order: year, km, lat, lon, D, I, H, X, Y, Z, F, dD, dI, dH, dX, dY,
# dZ, dF.
NOAA = """
2025.0 28  89 -121  -99.77  88.47  1504  -255  -1482  56194 56214  2.49 -0.01  10.3  62.7 -21.2   18.1  18.3
2025.0 48  80  -96  -29.91  87.77  2164  1876  -1079  55623 55665  1.25 -0.06  55.5  71.6  13.2  -12.1 -10.0
2025.0 54  82   87   54.89  87.68  2302  1324   1883  56741 56787  0.88  0.04 -34.2 -48.7  -7.5   41.1  39.7
2025.0 65  43   93    0.50  64.10 24301 24300    211  50038 55627 -0.02  0.03  -3.9  -3.9  -8.4   60.4  52.6
2025.0 51 -33  109   -5.49 -67.50 21838 21738  -2090 -52710 57055  0.07  0.03  29.8  32.2  23.7   -3.3  14.5
2025.5 69  38 -144   12.93  56.97 23096 22511   5168  35526 42374 -0.11 -0.01 -34.0 -23.6 -49.0  -62.1 -70.6
2026.0 83  86  -46  -30.61  86.84  3000  2582  -1528  54279 54362  1.22 -0.00   3.3  35.4  53.4   15.6  15.7
2026.5 12 -79  115 -137.58 -77.37 13023 -9614  -8786 -58104 59546 -0.24  0.01   7.5 -42.6  35.5   37.0 -34.5
2027.0 61  59  -77  -16.48  78.68 10885 10438  -3087  54398 55476  0.23 -0.07  59.7  69.6  25.1  -67.6 -54.6
2027.5  0 -13  -59  -17.49 -15.26 22401 21366  -6733  -6112 23220 -0.17 -0.39 -68.9 -86.1 -44.1 -143.2 -28.7
2027.5 73 -72   95 -102.64 -76.49 13307 -2912 -12984 -55399 56975 -0.24 -0.01  -8.4 -51.5  20.2    6.2  -8.0
2028.0 75  79  125  -18.59  87.42  2582  2448   -823  57309 57367 -0.91  0.02 -21.2 -33.2 -32.1   39.1  38.1
2028.5 55  86   70   67.64  87.57  2370   902   2192  55926 55976  1.34  0.01 -13.2 -56.3   8.9   32.4  31.8
2029.0 50  87 -154  -73.48  89.07   907   258   -869  55992 56000  1.56 -0.06  62.9  41.6 -53.3   13.4  14.4
2029.5 63  88   26   36.52  87.37  2540  2041   1512  55287 55345  1.38  0.00  -1.0 -37.1  48.4   25.1  25.0
2029.5 77 -18  138    4.45 -47.55 31848 31751   2472 -34817 47186 -0.04  0.01   0.9   2.5 -20.2   14.3  -9.9
"""  # noqa: E501
NOAA_ROWS = [tuple(float(v) for v in line.split()) for line in NOAA.strip().splitlines()]

TABLE_3B = {"X": 5983.9760496518, "Y": 14760.1359757868, "Z": -49317.6706154255}
TABLE_3B_RATES = {"X": 30.5553533530, "Y": -8.0494228995, "Z": 89.2174069382}


def field_nT(year, km, lat_deg, lon_deg):
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    return geomag.field_ned_T(lat, lon, km * 1000.0, year)[0] * 1e9


def secular_variation_nT(year, km, lat_deg, lon_deg):
    # The WMM is linear in time, so a one-year difference is the rate exactly.
    step = 1.0 if year + 1.0 <= 2030.0 else -1.0
    return (
        field_nT(year + step, km, lat_deg, lon_deg) - field_nT(year, km, lat_deg, lon_deg)
    ) / step


@pytest.mark.parametrize("row", REPORT, ids=lambda r: f"{r[0]}-{r[1]}km-{r[2]}-{r[3]}")
def test_report_table(row):
    year, km, lat, lon, X, Y, Z, H, F, I, D = row
    b = field_nT(year, km, lat, lon)
    got = [*b, math.hypot(b[0], b[1]), np.linalg.norm(b)]
    assert np.abs(np.subtract(got, [X, Y, Z, H, F])).max() <= 0.0501
    assert abs(math.degrees(geomag.inclination_rad(b)[0]) - I) <= 0.00501
    assert abs(math.degrees(geomag.declination_rad(b)[0]) - D) <= 0.00501


@pytest.mark.parametrize("row", NOAA_ROWS, ids=lambda r: f"{r[0]}-{r[1]:g}km-{r[2]:g}-{r[3]:g}")
def test_noaa_test_values_with_secular_variation(row):
    year, km, lat, lon, D, I, H, X, Y, Z, F, dD, dI, dH, dX, dY, dZ, dF = row
    b = field_nT(year, km, lat, lon)
    h, f = math.hypot(b[0], b[1]), np.linalg.norm(b)
    assert np.abs(np.subtract([*b, h, f], [X, Y, Z, H, F])).max() <= 0.501
    assert abs(math.degrees(geomag.declination_rad(b)[0]) - D) <= 0.00501
    assert abs(math.degrees(geomag.inclination_rad(b)[0]) - I) <= 0.00501
    x, y, z = b
    xd, yd, zd = secular_variation_nT(year, km, lat, lon)
    hd = (x * xd + y * yd) / h
    fd = (x * xd + y * yd + z * zd) / f
    assert np.abs(np.subtract([xd, yd, zd, hd, fd], [dX, dY, dZ, dH, dF])).max() <= 0.0501
    assert abs(math.degrees((x * yd - y * xd) / h**2) - dD) <= 0.00501
    assert abs(math.degrees((h * zd - z * hd) / f**2) - dI) <= 0.00501


def test_report_worked_example_to_1e_6_nT():
    # pygeomag's rounded semi-minor axis (6356.7523142 km) moves the field by ~1e-6 nT.
    b = field_nT(2027.5, 100, -80, 240)
    rates = secular_variation_nT(2027.5, 100, -80, 240)
    assert np.abs(b - list(TABLE_3B.values())).max() < 2e-6
    assert np.abs(rates - list(TABLE_3B_RATES.values())).max() < 1e-7


def test_units_are_tesla_radians_and_metres():
    from pygeomag import GeoMag

    ref = GeoMag(coefficients_file="wmm/WMM_2025.COF").calculate(47.6, -122.3, 1.5, 2026.25)
    got = geomag.field_ned_T(math.radians(47.6), math.radians(-122.3), 1500.0, 2026.25)
    assert got.shape == (1, 3)
    assert np.allclose(got[0], np.array([ref.x, ref.y, ref.z]) * 1e-9, rtol=1e-13, atol=0)
    assert 2e-5 < np.linalg.norm(got) < 7e-5  # the Earth's field is 22 to 67 uT
    # Inputs broadcast: three latitudes at one place and time.
    grid = geomag.field_ned_T(np.radians([-30.0, 0.0, 30.0]), 0.2, 0.0, 2026.0)
    assert grid.shape == (3, 3)
    assert np.array_equal(grid[1], geomag.field_ned_T(0.0, 0.2, 0.0, 2026.0)[0])


def test_declination_is_positive_east_and_inclination_positive_down():
    assert geomag.declination_rad([1.0, 1.0, 0.0])[0] == pytest.approx(math.pi / 4)
    assert geomag.declination_rad([1.0, -1.0, 0.0])[0] == pytest.approx(-math.pi / 4)
    assert geomag.inclination_rad([1.0, 0.0, 1.0])[0] == pytest.approx(math.pi / 4)
    east = field_nT(2025.0, 0, -80, 240)  # the report: D = +68.78 deg, Y > 0
    west = field_nT(2025.0, 0, 0, 120)  # the report: D = -0.16 deg, Y < 0
    assert east[1] > 0 and geomag.declination_rad(east)[0] > 0
    assert west[1] < 0 and geomag.declination_rad(west)[0] < 0
    assert geomag.inclination_rad(field_nT(2025.0, 0, 80, 0))[0] > 0  # dips down in the north


@pytest.mark.parametrize(
    "start, end", [(2024.99, 2025.5), (2029.5, 2030.01), (2031.0, 2031.0), (2026.0, 2025.0)]
)
def test_check_validity_names_the_model_and_window(start, end):
    with pytest.raises(
        ValueError,
        match=r"outside the validity of the World Magnetic Model WMM2025, 2025.0 to 2030.0",
    ):
        geomag.check_validity(start, end)


def test_outside_validity_raises_everywhere():
    geomag.check_validity(2025.0, 2030.0)
    with pytest.raises(ValueError, match="WMM2025"):
        geomag.field_ned_T(0.0, 0.0, 0.0, 2030.5)
    with pytest.raises(ValueError, match="WMM2025"):  # a 10-day run starting 2 days too late
        geomag.FieldAlongPath(lambda t: (0 * t, 0 * t, 0 * t), (0, 864000), 2030.0 - 8 / 365)


def test_missing_pygeomag_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygeomag", None)
    geomag._model.cache_clear()
    try:
        with pytest.raises(ImportError, match=r"pip install 'imusim\[mag\]'"):
            geomag.field_ned_T(0.0, 0.0, 0.0, 2026.0)
    finally:
        geomag._model.cache_clear()


def circling_path(lat_deg, lon_deg, speed_mps, radius_m, alt_m, climb_m, climb_period_s):
    """Circles of ``radius_m`` drifting at half the speed, the height a sine: a smooth path."""
    lat0, lon0, w, r_earth = (
        math.radians(lat_deg),
        math.radians(lon_deg),
        speed_mps / radius_m,
        6.371e6,
    )

    def position(t):
        t = np.asarray(t, dtype=float)
        north = 0.5 * speed_mps * t * math.cos(0.3) + radius_m * np.sin(w * t)
        east = 0.5 * speed_mps * t * math.sin(0.3) + radius_m * (1.0 - np.cos(w * t))
        lat = lat0 + north / r_earth
        alt = alt_m + climb_m * np.sin(2.0 * np.pi * t / climb_period_s)
        return lat, lon0 + east / (r_earth * np.cos(lat)), alt

    return position


YEAR0 = 2025.5  # a run start (mid-2025: the days-per-year is 365)
PATHS = {
    # 250 m/s on a standard-rate (3 deg/s) circle, r = 4775 m, climbing 6000 +- 4000 m: 1 h.
    "aircraft": (circling_path(45.0, 10.0, 250.0, 4775.0, 6000.0, 4000.0, 1800.0), 3600.0, 0.1),
    # 30 m/s on a 200 m circle (0.46 g, a 42 s lap: 4 grid steps a lap, a car's worst case).
    "car_r200": (circling_path(48.8, 9.2, 30.0, 200.0, 300.0, 30.0, 300.0), 1800.0, 0.3),
    # 30 m/s on a 1 km circle (a motorway curve).
    "car_r1000": (circling_path(48.8, 9.2, 30.0, 1000.0, 300.0, 30.0, 300.0), 1800.0, 1e-3),
}


def interpolation_error_nT(position, duration_s, step_s=10.0):
    along = geomag.FieldAlongPath(position, (0.0, duration_s), YEAR0, step_s=step_s)
    t = np.arange(0.0, duration_s + 0.5, 1.0)
    direct = geomag.field_ned_T(*position(t), YEAR0 + t / (365 * 86400.0))
    return np.abs(along(t) - direct).max() * 1e9


@pytest.mark.parametrize("name", PATHS)
def test_spline_along_path_against_direct_evaluation(name):
    # Measured: aircraft 3.7e-2 nT, car on a 200 m circle 0.14 nT, on a 1 km circle 2.7e-4 nT
    # (the FieldAlongPath docstring).  The bounds allow 2 to 4x that (other platforms' libm and
    # spline rounding), and each is below 1/300 of the model's own 90 to 140 nT uncertainty.
    position, duration_s, bound_nT = PATHS[name]
    assert interpolation_error_nT(position, duration_s) < bound_nT


def test_spline_error_falls_as_the_fourth_power_of_the_step():
    position, duration_s, _ = PATHS["car_r200"]
    coarse, fine = (interpolation_error_nT(position, duration_s, s) for s in (10.0, 5.0))
    assert fine < coarse / 8.0  # cubic spline: h^4, measured 16.7x


def test_secular_variation_along_a_stationary_path():
    def still(t):
        return np.full_like(t, 0.7), np.full_like(t, -1.9), np.full_like(t, 250.0)

    ten_days = 864000.0
    along = geomag.FieldAlongPath(still, (0.0, ten_days), YEAR0, step_s=3600.0)
    years = YEAR0 + np.array([0.0, ten_days]) / (365 * 86400.0)
    direct = geomag.field_ned_T(0.7, -1.9, 250.0, years)
    got = along([0.0, ten_days])
    assert np.abs(got - direct).max() < 1e-15  # 1e-6 nT: the field is linear in time
    assert np.abs(got[1] - got[0]).max() > 5e-10  # and it did change by more than 0.5 nT


def test_evaluation_is_windowable_bit_for_bit():
    position, duration_s, _ = PATHS["aircraft"]
    along = geomag.FieldAlongPath(position, (0.0, duration_s), YEAR0)
    t = np.arange(0.0, duration_s, 0.01)
    whole = along(t)
    assert np.array_equal(
        np.concatenate([along(t[i : i + 7777]) for i in range(0, t.size, 7777)]), whole
    )
    pick = np.random.default_rng(0).choice(t.size, 500, replace=False)
    assert np.array_equal(along(t[pick]), whole[pick])
    assert np.array_equal(along(t[123456]), whole[123456:123457])
    with pytest.raises(ValueError, match="outside the field's span"):
        along([duration_s + 1.0])
