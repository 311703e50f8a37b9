"""The seed's navigation-frame equations of motion: the right-hand side that the forward
mechanization solves and that the error-state model linearizes.

State: latitude [rad], height [m], NED velocity v^n [m/s] and the attitude q_b^n (NED
navigation frame, FRD body); inputs: the specific force f_ib^b [m/s^2] and the angular rate
w_ib^b [rad/s].  The reference integrator does not step these equations: it integrates the
same motion in the inertial frame (:mod:`~imusim.nav.mechanization.inertial`), which makes Earth
rate, transport rate and Coriolis exact; :func:`navigation_rhs` is the check of it and the model
that :mod:`imusim.nav.errorstate` linearizes.
"""

from __future__ import annotations

import numpy as np

from .. import earth
from .. import quaternion as quat


def navigation_rhs(lat, alt, v_ned, q, f_b, w_b, gravity_constant=None):
    """The seed's navigation-frame equations of motion (right-hand side).

    r_dot = D v^n,  v_dot^n = T_b^n f^b + g^n - (Omega_en^n + 2 Omega_ie^n) v^n,
    T_dot_b^n = T_b^n Omega_ib^b - (Omega_ie^n + Omega_en^n) T_b^n, in quaternion form
    q_dot = 1/2 q ⊗ w_ib^b - 1/2 w_in^n ⊗ q.

    Parameters
    ----------
    lat, alt : ndarray (n,)
        Latitude [rad], height [m].
    v_ned : ndarray (n, 3)
        NED velocity [m/s].
    q : ndarray (n, 4)
        Attitude q_b^n.
    f_b, w_b : ndarray (n, 3)
        Specific force f_ib^b [m/s^2] and angular rate w_ib^b [rad/s].

    Returns
    -------
    pos_rate : ndarray (n, 3)
        [lat_dot, lon_dot, h_dot] [rad/s, rad/s, m/s].
    v_dot : ndarray (n, 3)
        [m/s^2].
    q_dot : ndarray (n, 4)
        [1/s].
    """
    w_ie = earth.earth_rate_n(lat)
    w_en = earth.transport_rate_n(lat, alt, v_ned)
    g = np.zeros_like(v_ned)
    g[:, 2] = earth.normal_gravity(lat, alt, gravity_constant)
    v_dot = quat.rotate(q, f_b) + g - quat.cross(w_en + 2.0 * w_ie, v_ned)
    zero = np.zeros(len(v_ned))[:, None]
    q_dot = 0.5 * quat.multiply(q, np.concatenate([zero, w_b], -1)) - 0.5 * quat.multiply(
        np.concatenate([zero, w_ie + w_en], -1), q
    )
    return earth.geodetic_rate(lat, alt, v_ned), v_dot, q_dot
