"""A picture of a dataset: the path in local north/east with the GNSS fixes, and the IMU.

:func:`local_north_east` puts geodetic positions on the tangent plane at a run's first truth row
(through ECEF, exact at any distance: :class:`imusim.nav.local_frame.LocalFrame`), and
:func:`plot_track` draws a dataset with it (needs matplotlib, the ``plot`` extra:
``pip install 'imusim[plot]'``; imported only when called).  ``docs/examples/make_readme_figure.py``
makes the README's figure with it.
"""

from __future__ import annotations

import numpy as np

from ..nav.local_frame import LocalFrame

__all__ = ["local_north_east", "plot_track"]


def local_north_east(lat_rad, lon_rad, alt_m, origin) -> tuple[np.ndarray, np.ndarray]:
    """North and east [m] of geodetic points on the tangent plane at ``origin``.

    Parameters
    ----------
    lat_rad, lon_rad : array_like
        Geodetic latitude and longitude [rad].
    alt_m : array_like
        Ellipsoidal height [m].
    origin : tuple of float
        ``(lat_rad, lon_rad, alt_m)`` of the plane's origin.

    Returns
    -------
    north_m, east_m : numpy.ndarray
        Coordinates along the plane's north and east axes [m].
    """
    enu = LocalFrame(*origin).position(
        np.asarray(lat_rad, float), np.asarray(lon_rad, float), np.asarray(alt_m, float)
    )
    return enu[..., 1], enu[..., 0]


def plot_track(ds, path, title: str = "", dpi: int = 110) -> None:
    """Save a two-panel figure of a dataset: its path with the GNSS fixes, and its IMU.

    Left: the truth's path in north/east [m] from its first row, the valid GNSS fixes (at the
    antenna, as the receiver reports them) as circles, start and end marked, and a 50 m zoom
    around one fix.  Right: the IMU's
    forward specific force f_x [m/s^2] and yaw-axis rate w_z [deg/s] against time.

    Parameters
    ----------
    ds : imusim.Dataset
        A loaded or simulated dataset (``imusim.load``, ``imusim.simulate``); ``ds.gnss`` may
        be None.
    path : str or path-like
        The image file to write (format from its suffix, e.g. ``.png``).
    title : str
        Figure title; default the profile's name and its description.
    dpi : int
        Resolution of a raster image [dots per inch].
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    truth = ds.truth
    origin = (float(truth["lat"].iloc[0]), float(truth["lon"].iloc[0]), float(truth["alt"].iloc[0]))
    north, east = local_north_east(truth["lat"], truth["lon"], truth["alt"], origin)

    fig, (track, sensors) = plt.subplots(
        1, 2, figsize=(11.0, 4.6), gridspec_kw={"width_ratios": [1.0, 1.25]}
    )
    if ds.gnss is not None:
        fixes = ds.gnss[ds.gnss["valid"].astype(bool)]
        g_north, g_east = local_north_east(fixes["lat"], fixes["lon"], fixes["alt"], origin)
        track.plot(g_east, g_north, "o", ms=5, mfc="none", mew=0.5, color="tab:orange",
                   alpha=0.5, label="GNSS fix")  # fmt: skip
    # The truth over the fixes, thin, so that both show where they overlap.
    track.plot(east, north, color="k", lw=0.8, label="truth", zorder=3)
    if ds.gnss is not None and len(fixes):
        # A zoom of zoom_m around one fix, where the fixes' scatter about the truth shows.
        zoom_m = 25.0
        k = len(fixes) // 3
        inset = track.inset_axes([0.06, 0.56, 0.4, 0.38])
        inset.plot(g_east, g_north, "o", ms=3, mfc="none", mew=0.6, color="tab:orange")
        inset.plot(east, north, color="k", lw=0.8)
        inset.set_xlim(g_east[k] - zoom_m, g_east[k] + zoom_m)
        inset.set_ylim(g_north[k] - zoom_m, g_north[k] + zoom_m)
        inset.set_aspect("equal")
        inset.tick_params(labelsize="x-small")
        inset.set_title(f"{2 * zoom_m:.0f} m x {2 * zoom_m:.0f} m", fontsize="x-small")
        track.indicate_inset_zoom(inset, edgecolor="0.4")
    track.plot(east[0], north[0], "o", color="tab:green", label="start")
    track.plot(east[-1], north[-1], "s", color="tab:red", label="end")
    track.set_aspect("equal", adjustable="datalim")
    track.set_xlabel("east [m]")
    track.set_ylabel("north [m]")
    track.grid(True, alpha=0.3)
    track.legend(loc="lower right", fontsize="small")

    t_min = ds.imu["t"].to_numpy() / 60.0
    sensors.plot(t_min, ds.imu["f_x"], lw=0.6, color="tab:blue")
    sensors.set_xlabel("time [min]")
    sensors.set_ylabel("IMU f_x [m/s^2]", color="tab:blue")
    yaw_rate = sensors.twinx()
    yaw_rate.plot(t_min, np.degrees(ds.imu["w_z"]), lw=0.6, color="tab:purple")
    yaw_rate.set_ylabel("IMU w_z [deg/s]", color="tab:purple")
    sensors.grid(True, alpha=0.3)

    if not title:
        profile = ds.manifest.get("profile", {})
        title = " - ".join(x for x in (profile.get("name"), profile.get("description")) if x)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
