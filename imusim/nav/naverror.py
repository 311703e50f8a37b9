"""Navigation errors: a computed solution minus the truth, in the frames a navigation engineer
reads them.

* position: north, east, down [m] along the truth's NED axes (the latitude and longitude
  differences scaled by the radii of curvature, the height difference negated);
* velocity: v_n, v_e, v_d differences [m/s];
* attitude: the small rotation eps [rad] in NED with T_b^n(computed) = exp([eps x]) T_b^n(true),
  the convention of the error-state model (:mod:`imusim.nav.errorstate`), and the heading difference
  wrapped to (-pi, pi].
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from . import earth
from . import quaternion as quat

__all__ = ["attitude_error_rad", "navigation_errors"]


def attitude_error_rad(q_computed, q_true) -> np.ndarray:
    """eps (n, 3) [rad] in NED with T_b^n(computed) = exp([eps x]) T_b^n(true)."""
    return quat.to_rotvec(quat.multiply(np.asarray(q_computed), quat.conjugate(np.asarray(q_true))))


def navigation_errors(truth: Mapping, *, lat=None, lon=None, alt=None, v_ned=None, q=None):
    """The errors of a solution against truth rows of the same epochs.

    Parameters
    ----------
    truth : mapping of str to array
        Truth columns at the solution's epochs (``lat, lon, alt, v_n, v_e, v_d, q_w..q_z``).
    lat, lon : array, optional
        Geodetic latitude and longitude [rad].
    alt : array, optional
        Ellipsoidal height [m].
    v_ned : array (n, 3), optional
        Velocity relative to the Earth in NED [m/s].
    q : array (n, 4), optional
        Attitude quaternion, scalar first, body to NED.

    Returns
    -------
    dict of str to array
        Those of ``north_m, east_m, down_m, v_n_mps, v_e_mps, v_d_mps, eps_n_rad, eps_e_rad,
        eps_d_rad, heading_rad`` that the given solution columns allow.
    """
    t_lat = np.asarray(truth["lat"], dtype=float)
    t_alt = np.asarray(truth["alt"], dtype=float)
    r_m, r_n = earth.radii(t_lat)
    out: dict[str, np.ndarray] = {}
    if lat is not None:
        out["north_m"] = (np.asarray(lat, dtype=float) - t_lat) * (r_m + t_alt)
    if lon is not None:
        dlon = quat.wrap_pi(np.asarray(lon, dtype=float) - np.asarray(truth["lon"], dtype=float))
        out["east_m"] = dlon * (r_n + t_alt) * np.cos(t_lat)
    if alt is not None:
        out["down_m"] = -(np.asarray(alt, dtype=float) - t_alt)
    if v_ned is not None:
        v = np.asarray(v_ned, dtype=float)
        for i, k in enumerate(("v_n", "v_e", "v_d")):
            out[f"{k}_mps"] = v[:, i] - np.asarray(truth[k], dtype=float)
    if q is not None:
        q_true = np.stack(
            [np.asarray(truth[k], dtype=float) for k in ("q_w", "q_x", "q_y", "q_z")], -1
        )
        eps = attitude_error_rad(q, q_true)
        for i, k in enumerate(("n", "e", "d")):
            out[f"eps_{k}_rad"] = eps[:, i]
        yaw = quat.to_euler(np.asarray(q, dtype=float))[0]
        out["heading_rad"] = quat.wrap_pi(yaw - quat.to_euler(q_true)[0])
    return out
