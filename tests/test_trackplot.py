"""imusim.analysis.trackplot: local north/east against the ellipsoid's closed-form radii, and the
figure of a dataset written as an image matplotlib reads back."""

from __future__ import annotations

import math

import numpy as np
import pytest

from imusim.analysis.trackplot import local_north_east, plot_track

# WGS-84, written out here rather than taken from imusim.nav.earth.
A_M = 6378137.0
E2 = (1.0 / 298.257223563) * (2.0 - 1.0 / 298.257223563)


@pytest.mark.parametrize("lat_deg", [-60.0, 0.0, 38.7, 80.0])
def test_small_offsets_are_the_meridian_and_prime_vertical_arcs(lat_deg):
    """A step dlat north (dlon east) is (R_M + h) dlat ((R_N + h) cos(lat) dlon) on the plane;
    the parallel curves away from the plane's east axis by d^2 tan(lat) / (2 (R_N + h)) (the
    meridians converge), 4.4e-5 m for d = 10 m at 80 deg; the rest is below 1e-7 m."""
    lat, lon, h = math.radians(lat_deg), math.radians(7.0), 120.0
    s2 = math.sin(lat) ** 2
    r_m = A_M * (1 - E2) / (1 - E2 * s2) ** 1.5
    r_n = A_M / math.sqrt(1 - E2 * s2)
    dlat = 10.0 / (r_m + h)
    dlon = 10.0 / ((r_n + h) * math.cos(lat))
    north, east = local_north_east([lat + dlat, lat], [lon, lon + dlon], [h, h], (lat, lon, h))
    convergence = 10.0**2 * math.tan(lat) / (2 * (r_n + h))
    np.testing.assert_allclose(north, [10.0, convergence], rtol=0, atol=1e-7)
    np.testing.assert_allclose(east, [0.0, 10.0], rtol=0, atol=1e-7)


def test_plot_track_writes_an_image_of_both_panels(tmp_path):
    pytest.importorskip("matplotlib")
    import matplotlib.image

    import imusim

    ds = imusim.simulate("route", duration_s=40.0)
    out = tmp_path / "route.png"
    plot_track(ds, out, dpi=50)
    image = matplotlib.image.imread(out)
    assert image.shape[0] > 100 and image.shape[1] > 2 * image.shape[0]  # two panels side by side
    assert image[..., :3].std() > 0.05  # something drawn, not a blank canvas
