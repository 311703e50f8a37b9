"""Body-fixed points away from the IMU: where a GNSS antenna or a magnetometer sits.

A sensor at lever arm l (body FRD, from the IMU) is at r_p^e = r^e + C_n^e C_b^n l and moves
relative to the Earth with d r_p^e / dt = C_n^e (v^n + w_eb^n x C_b^n l), w_eb^n = w_en^n +
C_b^n w_nb^b; both are computed exactly (the position through ECEF and back to geodetic) and the
velocity is resolved in the point's own NED frame.
"""

from __future__ import annotations

import numpy as np

from ..nav import earth
from ..nav import quaternion as quat

__all__ = ["ned_to_ned", "point_state"]


def point_state(traj, t, lever_arm_m):
    """True position and Earth-relative velocity of a point fixed to the body, at times t.

    Parameters
    ----------
    traj : Trajectory
    t : ndarray (n,)
        Times [s].
    lever_arm_m : array_like (3,)
        The point's offset from the IMU in body axes (FRD) [m].

    Returns
    -------
    lat, lon, alt : ndarray (n,)
        Geodetic latitude, longitude [rad] and ellipsoidal height [m] of the point.
    v_ned : ndarray (n, 3)
        The point's velocity relative to the Earth in its local NED frame [m/s].
    """
    t = np.asarray(t, dtype=float)
    lat, lon, alt = traj.position(t)
    m = traj.motion(t)
    lever = np.asarray(lever_arm_m, dtype=float)
    if not np.any(lever):
        return lat, lon, alt, m.v_ned
    arm_n = quat.rotate(m.q, np.broadcast_to(lever, m.v_ned.shape))  # C_b^n l
    # w_eb^n = w_en^n + C_b^n w_nb^b; the point moves by w_eb^n x (C_b^n l) relative to the IMU.
    w_eb_n = earth.transport_rate_n(lat, alt, m.v_ned) + quat.rotate(m.q, m.w_nb_b)
    v_n = m.v_ned + quat.cross(w_eb_n, arm_n)
    c_en = earth.dcm_ecef_to_ned(lat, lon)  # C_e^n at the IMU
    r_e = earth.geodetic_to_ecef(lat, lon, alt) + _transpose_apply(c_en, arm_n)
    v_e = _transpose_apply(c_en, v_n)
    lat_a, lon_a, alt_a = earth.ecef_to_geodetic(r_e)
    v_a = _apply(earth.dcm_ecef_to_ned(lat_a, lon_a), v_e)
    return lat_a, lon_a, alt_a, v_a


def _apply(c, v):
    """c @ v for stacks of 3x3 matrices and 3-vectors, written out (no einsum paths)."""
    return np.stack(
        [c[:, i, 0] * v[:, 0] + c[:, i, 1] * v[:, 1] + c[:, i, 2] * v[:, 2] for i in range(3)], -1
    )


def _transpose_apply(c, v):
    """c^T @ v for stacks of 3x3 matrices and 3-vectors."""
    return np.stack(
        [c[:, 0, i] * v[:, 0] + c[:, 1, i] * v[:, 1] + c[:, 2, i] * v[:, 2] for i in range(3)], -1
    )


def ned_to_ned(lat_from, lon_from, lat_to, lon_to, v):
    """Vectors (n, 3) resolved in the NED frame at one point, re-resolved at another: C_e^n2
    C_n1^e v.  The frames of points a metre apart differ by ~1.6e-7 rad."""
    return _apply(
        earth.dcm_ecef_to_ned(lat_to, lon_to),
        _transpose_apply(earth.dcm_ecef_to_ned(lat_from, lon_from), v),
    )
