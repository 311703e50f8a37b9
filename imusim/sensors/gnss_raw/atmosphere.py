"""Signal delays of the atmosphere on GPS L1: Klobuchar ionosphere, Saastamoinen troposphere.

* Ionosphere: the broadcast model of IS-GPS-200 20.3.3.5.2.5 (Klobuchar), with its eight
  coefficients (alpha [s, s/sc, s/sc^2, s/sc^3], beta [s, s/sc, ...]) - the same ones the
  navigation file's header carries (``GPSA`` / ``GPSB``).  Delay on the code, advance of the
  same size on the carrier phase.
* Troposphere: Saastamoinen's zenith hydrostatic and wet delays (1972) with a standard
  atmosphere at the antenna's height (1013.25 hPa, 15 degC at sea level, lapse 6.5 K/km,
  relative humidity 50 %) and the simple mapping function 1 / sin(elevation).
"""

from __future__ import annotations

import numpy as np

__all__ = ["KLOBUCHAR_ALPHA", "KLOBUCHAR_BETA", "klobuchar_s", "saastamoinen_m"]

#: Typical broadcast values (of the magnitude of the coefficients GPS sent in 2010-2020),
#: each exactly representable in the header's D12.4 fields.
KLOBUCHAR_ALPHA = (1.1176e-08, 7.4506e-09, -5.9605e-08, -5.9605e-08)
KLOBUCHAR_BETA = (9.0112e04, 0.0, -1.9661e05, -6.5536e04)
RELATIVE_HUMIDITY = 0.5
GPS_PI = 3.1415926535898  # IS-GPS-200's value for the semicircle conversion


def klobuchar_s(lat_rad, lon_rad, elevation_rad, azimuth_rad, gps_tow_s, alpha, beta):
    """Ionospheric delay on L1 [s] (IS-GPS-200 20.3.3.5.2.5, vectorized).

    Parameters are the user's geodetic latitude and longitude [rad], the satellite's elevation
    and azimuth [rad] and the GPS time of week [s]; ``alpha`` and ``beta`` the 4 + 4
    broadcast coefficients.
    """
    phi_u = np.asarray(lat_rad) / GPS_PI
    lam_u = np.asarray(lon_rad) / GPS_PI
    el = np.asarray(elevation_rad) / GPS_PI
    az = np.asarray(azimuth_rad)
    psi = 0.0137 / (el + 0.11) - 0.022
    phi_i = np.clip(phi_u + psi * np.cos(az), -0.416, 0.416)
    lam_i = lam_u + psi * np.sin(az) / np.cos(phi_i * GPS_PI)
    phi_m = phi_i + 0.064 * np.cos((lam_i - 1.617) * GPS_PI)
    t = np.mod(4.32e4 * lam_i + np.asarray(gps_tow_s, dtype=float), 86400.0)
    f = 1.0 + 16.0 * (0.53 - el) ** 3
    amp = np.maximum(sum(a * phi_m**n for n, a in enumerate(alpha)), 0.0)
    per = np.maximum(sum(b * phi_m**n for n, b in enumerate(beta)), 72000.0)
    x = 2.0 * np.pi * (t - 50400.0) / per
    day = 5.0e-9 + amp * (1.0 - x**2 / 2.0 + x**4 / 24.0)
    return f * np.where(np.abs(x) < 1.57, day, 5.0e-9)


def saastamoinen_m(lat_rad, height_m, elevation_rad):
    """Tropospheric delay [m]: Saastamoinen zenith delays in a standard atmosphere, mapped with
    1 / sin(elevation).  Heights are clamped to [0, 10 km] (the standard atmosphere's range
    used here)."""
    h = np.clip(np.asarray(height_m, dtype=float), 0.0, 1.0e4)
    pressure_hpa = 1013.25 * (1.0 - 2.2557e-5 * h) ** 5.2568
    temp_k = 15.0 - 6.5e-3 * h + 273.15
    e_hpa = RELATIVE_HUMIDITY * 6.108 * np.exp((17.15 * temp_k - 4684.0) / (temp_k - 38.45))
    lat = np.asarray(lat_rad, dtype=float)
    zhd = 0.0022768 * pressure_hpa / (1.0 - 0.00266 * np.cos(2 * lat) - 0.00028 * h / 1e3)
    zwd = 0.002277 * (1255.0 / temp_k + 0.05) * e_hpa
    return (zhd + zwd) / np.sin(np.asarray(elevation_rad, dtype=float))
