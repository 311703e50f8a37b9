"""WGS-84 Earth model: the one definition of radii, gravity, Earth and transport rates.

Every module that needs the Earth (the trajectory generator, the inverse and the forward
mechanization, later the error-state model) takes it from here, so that data made by the
generator flies back in the integrator to float64 precision.  The free-inertial vertical
channel e-folds about every 570 s: a 1e-10 m/s^2 disagreement in gravity between two
programs grows into centimetres within an hour.

Conventions (docs/dataset.md): navigation frame NED, geodetic latitude and longitude in
radians, ellipsoidal height in metres.  All functions take arrays of many samples and broadcast.
"""

from __future__ import annotations

import numpy as np

#: Semi-major axis [m].
A = 6378137.0
#: Flattening [-].
F = 1.0 / 298.257223563
#: First eccentricity squared [-].
E2 = F * (2.0 - F)
#: Semi-minor axis [m].
B = A * (1.0 - F)
#: Earth rotation rate omega_ie [rad/s].
OMEGA_IE = 7.292115e-5
#: Earth's gravitational constant GM [m^3/s^2].
GM = 3.986004418e14
#: Normal gravity at the equator [m/s^2].
GAMMA_E = 9.7803253359
#: Somigliana's constant k = (b gamma_p - a gamma_e) / (a gamma_e) [-].
K_SOMIGLIANA = 0.00193185265241
#: m = omega_ie^2 a^2 b / GM [-] (0.00344978650684).
M = OMEGA_IE**2 * A**2 * B / GM
#: Standard gravity [m/s^2]; used only where a law needs a fixed g (coordinated-turn bank).
G0 = 9.80665


def radii(lat):
    """Meridian and normal radii of curvature.

    Parameters
    ----------
    lat : array_like
        Geodetic latitude [rad].

    Returns
    -------
    R_M, R_N : ndarray
        Meridian radius R_M = a (1 - e^2) / (1 - e^2 sin^2 lat)^(3/2) and normal (prime
        vertical) radius R_N = a / (1 - e^2 sin^2 lat)^(1/2) [m].
    """
    s2 = np.sin(lat) ** 2
    w2 = 1.0 - E2 * s2
    w = np.sqrt(w2)
    R_N = A / w
    R_M = R_N * (1.0 - E2) / w2
    return R_M, R_N


def radii_derivatives(lat):
    """dR_M/dlat and dR_N/dlat [m/rad] (the terms the seed's error model neglects)."""
    sc = np.sin(lat) * np.cos(lat)
    w2 = 1.0 - E2 * np.sin(lat) ** 2
    R_M, R_N = radii(lat)
    return 3.0 * R_M * E2 * sc / w2, R_N * E2 * sc / w2


def _somigliana(s2):
    """Normal gravity on the ellipsoid [m/s^2] at sin^2(lat) = s2."""
    return GAMMA_E * (1.0 + K_SOMIGLIANA * s2) / np.sqrt(1.0 - E2 * s2)


def _height_slope(s2):
    """Coefficient of h in the WGS-84 height correction [1/m]."""
    return 2.0 / A * (1.0 + F + M - 2.0 * F * s2)


def normal_gravity(lat, alt, constant_mps2=None):
    """WGS-84 normal gravity magnitude gamma(lat, h).

    Somigliana's closed form on the ellipsoid and the WGS-84 second-order height correction
    gamma = gamma_0 (1 - 2/a (1 + f + m - 2 f sin^2 lat) h + 3 h^2 / a^2).

    Parameters
    ----------
    lat : array_like
        Geodetic latitude [rad].
    alt : array_like
        Ellipsoidal height [m].
    constant_mps2 : float, optional
        If given, a constant gravity [m/s^2] replaces the model (for teaching profiles).

    Returns
    -------
    ndarray
        gamma [m/s^2], positive; the gravity vector in NED is [0, 0, gamma].
    """
    if constant_mps2 is not None:
        return np.full(np.broadcast(lat, alt).shape, float(constant_mps2))
    s2 = np.sin(lat) ** 2
    return _somigliana(s2) * (1.0 - _height_slope(s2) * alt + 3.0 * alt**2 / A**2)


def normal_gravity_derivatives(lat, alt, constant_mps2=None):
    """d gamma / d lat [m/s^2/rad] and d gamma / d h [1/s^2] of :func:`normal_gravity`."""
    if constant_mps2 is not None:
        return 0.0, 0.0
    s2 = np.sin(lat) ** 2
    ds2 = np.sin(2.0 * lat)  # d(sin^2 lat)/dlat
    g0 = _somigliana(s2)
    w2 = 1.0 - E2 * s2
    dg0 = (
        GAMMA_E
        * ds2
        * (K_SOMIGLIANA / np.sqrt(w2) + 0.5 * E2 * (1.0 + K_SOMIGLIANA * s2) / w2**1.5)
    )
    corr = 1.0 - _height_slope(s2) * alt + 3.0 * alt**2 / A**2
    dg_lat = dg0 * corr + g0 * (4.0 * F / A * alt * ds2)
    dg_h = g0 * (-_height_slope(s2) + 6.0 * alt / A**2)
    return dg_lat, dg_h


def earth_rate_n(lat):
    """Earth rate omega_ie^n = omega_ie [cos lat, 0, -sin lat] [rad/s], shape (..., 3)."""
    lat = np.asarray(lat, dtype=float)
    return np.stack([OMEGA_IE * np.cos(lat), np.zeros_like(lat), -OMEGA_IE * np.sin(lat)], axis=-1)


def transport_rate_n(lat, alt, v_ned):
    """Transport rate omega_en^n [rad/s], shape (..., 3).

    omega_en^n = [v_e / (R_N + h), -v_n / (R_M + h), -v_e tan(lat) / (R_N + h)].
    """
    R_M, R_N = radii(lat)
    v_n, v_e = v_ned[..., 0], v_ned[..., 1]
    rn = R_N + alt
    return np.stack([v_e / rn, -v_n / (R_M + alt), -v_e * np.tan(lat) / rn], axis=-1)


def _position_rate_radii(lat, alt):
    """R_M + h and cos(lat) (R_N + h): the seed's D is diag(1 / first, 1 / second, -1)."""
    R_M, R_N = radii(lat)
    return R_M + alt, (R_N + alt) * np.cos(lat)


def geodetic_rate(lat, alt, v_ned):
    """Position rate r_dot = D v^n: [lat_dot, lon_dot, h_dot] [rad/s, rad/s, m/s].

    D = diag(1 / (R_M + h), 1 / (cos(lat) (R_N + h)), -1), the seed's D matrix.
    """
    r_lat, r_lon = _position_rate_radii(lat, alt)
    return np.stack([v_ned[..., 0] / r_lat, v_ned[..., 1] / r_lon, -v_ned[..., 2]], axis=-1)


def D_matrix(lat, alt):
    """The seed's D matrix (..., 3, 3) with r_dot = D v^n."""
    r_lat, r_lon = _position_rate_radii(lat, alt)
    lat = np.asarray(lat, dtype=float)
    out = np.zeros(lat.shape + (3, 3))
    out[..., 0, 0] = 1.0 / r_lat
    out[..., 1, 1] = 1.0 / r_lon
    out[..., 2, 2] = -1.0
    return out


def geodetic_to_ecef(lat, lon, alt):
    """Geodetic (lat, lon [rad], h [m]) to ECEF Cartesian coordinates [m], shape (..., 3)."""
    _, R_N = radii(lat)
    cl = np.cos(lat)
    return np.stack(
        [
            (R_N + alt) * cl * np.cos(lon),
            (R_N + alt) * cl * np.sin(lon),
            (R_N * (1.0 - E2) + alt) * np.sin(lat),
        ],
        axis=-1,
    )


def ecef_to_geodetic(r_e):
    """ECEF [m] to geodetic latitude, longitude [rad] and ellipsoidal height [m].

    Bowring's parametric-latitude iteration, which converges cubically; three passes reach
    float64 precision for any point from the Earth's centre region to far above it.
    The height uses h = p cos(lat) + z sin(lat) - a sqrt(1 - e^2 sin^2 lat), which does not
    lose digits near the poles as p / cos(lat) - R_N would.
    """
    x, y, z = r_e[..., 0], r_e[..., 1], r_e[..., 2]
    p = np.hypot(x, y)
    lon = np.arctan2(y, x)
    ep2 = E2 / (1.0 - E2)
    # Parametric latitude start; each pass: geodetic from parametric, parametric from geodetic.
    beta = np.arctan2(z, (1.0 - F) * p)
    for _ in range(3):
        sb, cb = np.sin(beta), np.cos(beta)
        lat = np.arctan2(z + ep2 * B * sb**3, p - E2 * A * cb**3)
        beta = np.arctan2((1.0 - F) * np.sin(lat), np.cos(lat))
    sl, cl = np.sin(lat), np.cos(lat)
    alt = p * cl + z * sl - A * np.sqrt(1.0 - E2 * sl**2)
    return lat, lon, alt


def dcm_ecef_to_ned(lat, lon):
    """C_e^n (..., 3, 3): rotates ECEF vectors into the local NED frame."""
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    out = np.empty(np.shape(lat) + (3, 3))
    out[..., 0, 0] = -sl * co
    out[..., 0, 1] = -sl * so
    out[..., 0, 2] = cl
    out[..., 1, 0] = -so
    out[..., 1, 1] = co
    out[..., 1, 2] = 0.0
    out[..., 2, 0] = -cl * co
    out[..., 2, 1] = -cl * so
    out[..., 2, 2] = -sl
    return out
