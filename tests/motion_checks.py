"""The ideal-IMU round trip that the motion tests share: truth -> ideal IMU -> reference
integrator -> the worst error against the truth, and the core bounds it must stay within."""

from __future__ import annotations

from imusim.nav import mechanization as mech
from imusim.nav.inverse import ideal_imu

#: The round trip's bounds over a run: horizontal and vertical position [m], velocity [m/s],
#: attitude [rad].
CORE_BOUNDS = {
    "horizontal_m": 1e-4,
    "vertical_m": 1e-4,
    "velocity_mps": 1e-7,
    "attitude_rad": 1e-10,
}


def round_trip_errors(traj, rate_hz, columns=None, initial=None):
    """Worst navigation errors of the truth's ideal IMU at ``rate_hz``, integrated from the truth.

    ``columns`` (the truth and ideal-IMU columns) and ``initial`` may be given instead of being
    computed from ``traj``.
    """
    c = ideal_imu(traj, traj.epoch_times(rate_hz)) if columns is None else columns
    ini = {k: v[0] for k, v in c.items()} if initial is None else initial
    nav = mech.integrate(c, ini)
    return {k: float(v.max()) for k, v in mech.navigation_errors(nav, c).items()}


def assert_within_core_bounds(errors, keys=tuple(CORE_BOUNDS)):
    """Every error of ``keys`` below its :data:`CORE_BOUNDS` entry."""
    for key in keys:
        assert errors[key] < CORE_BOUNDS[key], (key, errors)
