"""The forward mechanization's solution and its errors against the truth.

:class:`NavState` holds a solution at epochs ``t`` [s]: geodetic latitude and longitude [rad],
ellipsoidal height [m], NED velocity [m/s] and the attitude quaternion q_b^n (scalar first, body
to NED).  :func:`navigation_errors` reduces it against truth rows to the four norms that
``imusim verify`` reports [m, m, m/s, rad], from the component errors of
:func:`imusim.nav.naverror.navigation_errors`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import naverror


@dataclass
class NavState:
    """Navigation solution at epochs: geodetic position, NED velocity, attitude q_b^n."""

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    v_ned: np.ndarray
    q: np.ndarray


def navigation_errors(nav: NavState, truth):
    """Errors of a navigation solution against the truth, per epoch.

    Returns
    -------
    dict of ndarray
        ``horizontal_m``, ``vertical_m``, ``velocity_mps`` (norm of the NED velocity error) and
        ``attitude_rad`` (angle of the rotation between true and computed attitude): the norms
        of :func:`imusim.nav.naverror.navigation_errors`.
    """
    e = naverror.navigation_errors(
        truth, lat=nav.lat, lon=nav.lon, alt=nav.alt, v_ned=nav.v_ned, q=nav.q
    )
    return {
        "horizontal_m": np.hypot(e["north_m"], e["east_m"]),
        "vertical_m": np.abs(e["down_m"]),
        "velocity_mps": np.sqrt(e["v_n_mps"] ** 2 + e["v_e_mps"] ** 2 + e["v_d_mps"] ** 2),
        "attitude_rad": np.sqrt(e["eps_n_rad"] ** 2 + e["eps_e_rad"] ** 2 + e["eps_d_rad"] ** 2),
    }
