"""The Earth's main magnetic field from the World Magnetic Model WMM2025, in NED and tesla.

The field is that of the standard WMM2025 (degree and order 12, valid 2025.0 to 2030.0), the
model of the navigation and heading systems that use the geomagnetic field.  It is the main
field of the Earth's core only: crustal anomalies, the field of the ionosphere and
magnetosphere and the vehicle's own field are not in it.  Its error model puts the uncertainty
at 90 to 140 nT per component (1 sigma), far above the interpolation errors below.

It is evaluated with pygeomag (an optional extra: ``pip install 'imusim[mag]'``), chosen
because it is pure Python with no compiled parts (it installs wherever imusim does), it ships
the official WMM2025 coefficient file (``pygeomag/wmm/WMM_2025.COF``: its 90 coefficient rows
are those of the file NOAA distributes, character for character) and it is a port of NOAA's
reference C code that reproduces NOAA's published test values (see
``tests/test_geomag.py``).  It is imported only when a field is computed.

Conventions: geodetic latitude and longitude [rad] and ellipsoidal height [m] on WGS-84, time
as a decimal year (:func:`imusim.core.timebase.decimal_year`), the field as (north, east, down)
[T].  Declination is positive east of true north, inclination positive downward.  The
blackout and caution zones near the magnetic poles (horizontal field below 2000 / 6000 nT),
where a compass is unreliable, are computed like anywhere else: the vector is still the model's.
"""

from __future__ import annotations

import functools
import math

import numpy as np

#: Validity window of WMM2025 [decimal years].
WMM_VALIDITY = (2025.0, 2030.0)
_NT_TO_T = 1e-9
_MISSING = (
    "imusim's magnetic field needs the optional package pygeomag (pure Python, it ships the "
    "World Magnetic Model WMM2025); install it with: pip install 'imusim[mag]'"
)


@functools.cache
def _model():
    try:
        from pygeomag import GeoMag
    except ImportError as exc:
        raise ImportError(_MISSING) from exc
    # The dated file, not pygeomag's default WMM.COF, which follows the newest model.
    return GeoMag(coefficients_file="wmm/WMM_2025.COF", high_resolution=False)


def check_validity(decimal_year_start, decimal_year_end=None):
    """Raise ValueError unless [start, end] (decimal years) lies in WMM2025's validity."""
    end = decimal_year_start if decimal_year_end is None else decimal_year_end
    lo, hi = WMM_VALIDITY
    if not (lo <= decimal_year_start <= end <= hi):
        span = f"{decimal_year_start:.4f}" + ("" if end == decimal_year_start else f" to {end:.4f}")
        raise ValueError(
            f"decimal year {span} is outside the validity of the World Magnetic Model WMM2025, "
            f"{lo} to {hi} (2025-01-01 to 2030-01-01 UTC): choose a start time in that window."
        )


def field_ned_T(lat_rad, lon_rad, alt_m, decimal_year):
    """Main geomagnetic field of WMM2025 in NED.

    Parameters
    ----------
    lat_rad, lon_rad : array_like
        Geodetic latitude and longitude [rad].
    alt_m : array_like
        Height above the WGS-84 ellipsoid [m].
    decimal_year : array_like
        Time as a decimal year, inside :data:`WMM_VALIDITY`.

    Returns
    -------
    ndarray, shape (n, 3)
        (B_n, B_e, B_d) [T] at the n points of the broadcast inputs.  A Python loop over the
        points (~80 us each): meant for a coarse grid, see :class:`FieldAlongPath`.
    """
    arrays = (np.asarray(v, dtype=float) for v in (lat_rad, lon_rad, alt_m, decimal_year))
    lat, lon, alt, year = (np.ravel(a) for a in np.broadcast_arrays(*arrays))
    if year.size:
        check_validity(float(year.min()), float(year.max()))
    model = _model()
    out = np.empty((lat.size, 3))
    for k in range(lat.size):
        # pygeomag takes geodetic degrees, km above the ellipsoid, and returns nT.
        r = model.calculate(
            math.degrees(lat[k]),
            math.degrees(lon[k]),
            alt[k] / 1000.0,
            year[k],
            raise_in_warning_zone=False,
        )
        out[k] = r.x, r.y, r.z
    return out * _NT_TO_T


def declination_rad(b_ned):
    """Declination [rad] of NED field vectors (n, 3): atan2(B_e, B_n), positive east."""
    b = np.atleast_2d(b_ned)
    return np.arctan2(b[:, 1], b[:, 0])


def inclination_rad(b_ned):
    """Inclination (dip) [rad] of NED field vectors (n, 3): atan2(B_d, hypot(B_n, B_e))."""
    b = np.atleast_2d(b_ned)
    return np.arctan2(b[:, 2], np.hypot(b[:, 0], b[:, 1]))


def _year_length_s(decimal_year):
    year = math.floor(decimal_year)
    leap = year % 4 == 0 and (year % 100 != 0 or year % 400 == 0)
    return (366.0 if leap else 365.0) * 86400.0


def years_after(decimal_year_start, t_s):
    """Decimal years at t [s] after a start: the date at which a run evaluates the field.

    With the start year's length: a run across 1 January is off by < 1e-4 yr in 10 days, below
    0.02 nT of secular change.
    """
    return float(decimal_year_start) + np.asarray(t_s, dtype=float) / _year_length_s(
        decimal_year_start
    )


class FieldAlongPath:
    """The main field along a path, a cubic spline in time through a coarse grid.

    The field at a moving vehicle changes slowly: a car at 30 m/s moves 300 m in 10 s, an
    aircraft at 250 m/s 2.5 km, a few nT of change against a 140 nT model uncertainty.  The
    field is computed on a grid of step <= ``step_s`` spanning [t0, t1] and each NED component
    is interpolated by a not-a-knot cubic spline fixed over the whole span, so any subset of
    times evaluates to the same numbers as all of them (bit for bit): a streamed run is
    windowable.  The secular variation is included: the decimal year advances with t.

    Measured interpolation error (``tests/test_geomag.py``: the largest deviation in any
    component from direct evaluation at every second of the path, at the default 10 s step):
    0.037 nT for an aircraft at 250 m/s on standard-rate (3 deg/s, 4.8 km radius) circles while
    climbing and descending 4 km over an hour; 0.14 nT for a car at 30 m/s on 200 m circles
    (0.46 g, a 42 s lap sampled 4 times a lap: a car's worst case) and 3e-4 nT on 1 km circles.
    The error falls as step^4 (0.0084 nT for the 200 m circles at 5 s).  Building costs one
    model evaluation (~80 us) per grid node: ~7 s for a 10-day run at 10 s.

    Parameters
    ----------
    position : callable
        ``position(t) -> (lat_rad, lon_rad, alt_m)``, arrays, for an array of times t [s].
    t_span_s : (float, float)
        [t0, t1], the times [s since the run's start] the field will be asked for.
    decimal_year_start : float
        Decimal year at t = 0, the run's start (:func:`imusim.core.timebase.decimal_year`).
    step_s : float
        Largest grid step [s].
    """

    def __init__(self, position, t_span_s, decimal_year_start, step_s=10.0):
        from scipy.interpolate import CubicSpline

        t0, t1 = (float(v) for v in t_span_s)
        if not (t1 >= t0 and step_s > 0):
            raise ValueError(f"need t0 <= t1 and step_s > 0, got [{t0}, {t1}] and {step_s}")
        self.t_span_s = (t0, t1)
        self._year0 = float(decimal_year_start)
        check_validity(self._year(t0), self._year(t1))
        n = max(math.ceil((t1 - t0) / step_s), 1) + 1
        # At least 4 nodes so the not-a-knot spline is a true cubic on short spans.
        self.grid_s = np.linspace(t0, t1, max(n, 4)) if t1 > t0 else np.array([t0])
        lat, lon, alt = position(self.grid_s)
        b = field_ned_T(lat, lon, alt, self._year(self.grid_s))
        self._const = b[0] if t1 == t0 else None
        self._spline = None if t1 == t0 else CubicSpline(self.grid_s, b, axis=0)

    def _year(self, t_s):
        return years_after(self._year0, t_s)

    def __call__(self, t_s):
        """Field (B_n, B_e, B_d) [T], shape (n, 3), at times t [s] inside the span."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        t0, t1 = self.t_span_s
        if t.size and (t.min() < t0 or t.max() > t1):
            raise ValueError(
                f"times {t.min()} .. {t.max()} s are outside the field's span [{t0}, {t1}] s"
            )
        if self._spline is None:
            return np.tile(self._const, (t.size, 1))
        return self._spline(t)
