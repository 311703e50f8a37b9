"""The Earth model against closed forms and geometry computed independently."""

import sys

import numpy as np
import pytest
from hypothesis import Phase, given, settings, target
from hypothesis import strategies as st

from imusim.nav import earth


def test_constants_match_wgs84():
    assert earth.M == np.float64(earth.OMEGA_IE**2 * earth.A**2 * earth.B / earth.GM)
    assert abs(earth.M - 0.00344978650684) < 1e-14
    assert abs(earth.E2 - 6.69437999014e-3) < 1e-13


def test_normal_gravity_equator_and_pole():
    assert earth.normal_gravity(0.0, 0.0) == earth.GAMMA_E
    # WGS-84 normal gravity at the pole, from the defining constants.
    assert abs(earth.normal_gravity(np.pi / 2, 0.0) - 9.8321849378) < 1e-9


def test_gravity_height_gradient_is_free_air():
    # d gamma / dh ~ -2 gamma / a (1 + f + m - 2 f sin^2 lat): about -3.086e-6 /s^2 at 45 deg.
    lat = np.radians(45.0)
    h = 1.0
    grad = (earth.normal_gravity(lat, h) - earth.normal_gravity(lat, -h)) / (2 * h)
    assert abs(grad + 3.0861e-6) < 2e-9


def test_constant_gravity_option():
    assert np.all(earth.normal_gravity(np.array([0.1, 1.0]), 100.0, 9.81) == 9.81)


@settings(max_examples=60, deadline=None)
@given(lat=st.floats(-1.55, 1.55), lon=st.floats(-3.14, 3.14), alt=st.floats(-500, 2e4))
def test_ecef_round_trip(lat, lon, alt):
    r = earth.geodetic_to_ecef(np.array([lat]), np.array([lon]), np.array([alt]))
    la, lo, h = earth.ecef_to_geodetic(r)
    assert abs(la[0] - lat) < 1e-14
    assert abs(lo[0] - lon) < 1e-14
    assert abs(h[0] - alt) < 1e-8


def test_a_hypothesis_run_imports_no_module():
    """A run that generates, targets, shrinks and explains imports nothing.

    The guard of conftest's ``_import_hypothesis_engine``: pytest rewrites (parses) every
    hypothesis module it imports, and a parse inside a test's deep stack is what failed
    ``test_ecef_round_trip``, the session's first ``@given`` test, on CPython 3.11.7.
    """
    before = set(sys.modules)
    every_phase = settings(max_examples=100, deadline=None, database=None, phases=tuple(Phase))

    @every_phase
    @given(st.floats(0.0, 1.0))
    def passes(x):
        target(x)  # the target phase (hypothesis' optimiser)
        assert x <= 1.0

    @every_phase
    @given(st.floats(0.0, 1.0))
    def fails_above_half(x):
        assert x < 0.5  # shrink and explain

    passes()
    with pytest.raises(AssertionError):
        fails_above_half()
    assert sorted(m for m in set(sys.modules) - before if "hypothesis" in m) == []


@settings(max_examples=30, deadline=None)
@given(lat=st.floats(-1.5, 1.5))
def test_radii_are_curvatures_of_the_ellipsoid(lat):
    # R_M: arc length along the meridian per radian of latitude, from chords of ECEF points.
    d = 1e-5
    p = earth.geodetic_to_ecef(np.array([lat - d, lat + d]), np.zeros(2), np.zeros(2))
    R_M, R_N = earth.radii(lat)
    assert abs(np.linalg.norm(p[1] - p[0]) / (2 * d) / R_M - 1) < 1e-9
    # R_N cos(lat) is the radius of the parallel.
    q = earth.geodetic_to_ecef(np.array([lat]), np.array([0.3]), np.array([0.0]))[0]
    assert abs(np.hypot(q[0], q[1]) / (R_N * np.cos(lat)) - 1) < 1e-13


def test_transport_rate_is_rotation_of_ned_along_the_path():
    # Move north-east at 100 m/s; the NED frame turns relative to ECEF at omega_en.
    lat0, lon0, h = 0.7, 0.2, 300.0
    v = np.array([60.0, 80.0, -5.0])
    dt = 1e-2
    rate = earth.geodetic_rate(lat0, h, v)

    def C_ne(s):
        return earth.dcm_ecef_to_ned(lat0 + rate[0] * s, lon0 + rate[1] * s).T

    dC = (C_ne(dt) - C_ne(-dt)) / (2 * dt)
    omega = C_ne(0.0).T @ dC  # skew matrix of omega_en^n
    w = np.array([omega[2, 1], omega[0, 2], omega[1, 0]])
    assert np.allclose(w, earth.transport_rate_n(lat0, h, v), rtol=0, atol=1e-14)


def test_earth_rate_in_ned():
    lat = 0.4
    w = earth.earth_rate_n(lat)
    C_en = earth.dcm_ecef_to_ned(lat, 1.0)
    assert np.allclose(w, C_en @ np.array([0, 0, earth.OMEGA_IE]), atol=1e-19)
