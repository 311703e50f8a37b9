"""The frames of the exports, both ways: NED / FRD (imusim) and ENU / FLU (ROS, EuRoC, KITTI).

imusim stores navigation NED and body FRD; ROS (REP-103), EuRoC and KITTI use ENU and a body
x forward, y left, z up (FLU).  The conversions are exact permutations and sign flips:
v_enu = [v_e, v_n, -v_d], v_flu = [v_x, -v_y, -v_z], and the attitude
q_flu^enu = q_ned^enu (x) q_frd^ned (x) q_flu^frd with q_ned^enu a half turn about
(x + y) / sqrt(2) and q_flu^frd a half turn about x.

:class:`LocalFrame` is the world frame of the exports (ROS ``map``, EuRoC ``R``): ENU on the
tangent plane at a fixed origin, computed exactly through ECEF, with the inverse conversions
that read an export back (:mod:`imusim.motion.recorded.fit` replays a EuRoC or rosbag2 ground truth
with
them), so that writing and reading share one definition of every frame.
"""

from __future__ import annotations

import math

import numpy as np

from . import earth
from . import quaternion as quat

__all__ = [
    "C_NED_TO_ENU",
    "Q_FLU_TO_FRD",
    "Q_NED_TO_ENU",
    "LocalFrame",
    "attitude_flu_enu",
    "attitude_frd_ned",
    "frd_to_flu",
    "ned_to_enu",
]

_S = math.sqrt(0.5)
#: q_ned^enu: rotates NED vectors into ENU (a half turn about (x + y) / sqrt(2)), scalar first.
Q_NED_TO_ENU = np.array([0.0, _S, _S, 0.0])
#: q_flu^frd: rotates FLU vectors into FRD (a half turn about x), scalar first.
Q_FLU_TO_FRD = np.array([0.0, 1.0, 0.0, 0.0])
#: C_n^enu as a matrix: [e, n, u] = [n_e, n_n, -n_d].
C_NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FLIP = np.array([1.0, -1.0, -1.0])


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """NED components (..., 3) as ENU: [v_e, v_n, -v_d] (also ENU to NED: it is an involution)."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def frd_to_flu(v: np.ndarray) -> np.ndarray:
    """FRD body components (..., 3) as FLU: [v_x, -v_y, -v_z] (its own inverse)."""
    return np.asarray(v, dtype=float) * _FLIP


def attitude_flu_enu(q_frd_ned: np.ndarray) -> np.ndarray:
    """q_flu^enu (scalar first, w >= 0) of imusim attitudes q_frd^ned (..., 4).

    q_flu^enu = q_ned^enu (x) q_frd^ned (x) q_flu^frd: an FLU vector is turned into FRD, then
    into NED, then into ENU.  The ENU yaw of the result is pi/2 minus the NED heading.
    """
    q = np.asarray(q_frd_ned, dtype=float)
    return quat.canonical(quat.multiply(Q_NED_TO_ENU, quat.multiply(q, Q_FLU_TO_FRD)))


def attitude_frd_ned(q_flu_enu: np.ndarray) -> np.ndarray:
    """q_frd^ned (scalar first, w >= 0) of attitudes q_flu^enu (..., 4): the inverse of
    :func:`attitude_flu_enu`.

    q_frd^ned = q_enu^ned (x) q_flu^enu (x) q_frd^flu, the two half turns being their own
    inverses up to sign (q_enu^ned = -q_ned^enu, q_frd^flu = -q_flu^frd).  Both the body axes
    and the navigation axes are converted: converting only the navigation axes leaves an FLU
    body, which reads as upside down in NED.
    """
    q = np.asarray(q_flu_enu, dtype=float)
    return quat.canonical(
        quat.multiply(quat.conjugate(Q_NED_TO_ENU), quat.multiply(q, quat.conjugate(Q_FLU_TO_FRD)))
    )


def _dcm_ecef_to_enu(lat, lon) -> np.ndarray:
    """C_e^enu (..., 3, 3) at geodetic lat, lon [rad]."""
    return C_NED_TO_ENU @ earth.dcm_ecef_to_ned(lat, lon)


class LocalFrame:
    """ENU on the tangent plane at a fixed origin (the exports' ``map`` / EuRoC ``R`` frame).

    Parameters
    ----------
    lat0, lon0 : float
        Geodetic latitude and longitude of the origin [rad].
    alt0 : float
        Ellipsoidal height of the origin [m].

    Notes
    -----
    Positions go through ECEF: p = C_e^map (r^e(lat, lon, alt) - r^e_0), exact at any distance
    (no flat-Earth approximation).  Vectors and attitudes given in the local ENU (or NED) frame
    at a point are rotated by C_enu^map = C_e^map C_enu^e(lat, lon), which differs from the
    identity by the angle between the two tangent planes, about 1.6e-4 rad per km.  Every
    conversion has its inverse here (``geodetic``, ``vector_to_ned``, ``attitude_to_ned``).
    """

    def __init__(self, lat0: float, lon0: float, alt0: float):
        self.origin = (float(lat0), float(lon0), float(alt0))
        self.r0 = earth.geodetic_to_ecef(lat0, lon0, alt0)
        self.c_e_map = _dcm_ecef_to_enu(lat0, lon0)

    def position(self, lat, lon, alt) -> np.ndarray:
        """Coordinates (n, 3) [m] of geodetic points in the frame."""
        d = earth.geodetic_to_ecef(lat, lon, alt) - self.r0
        return d @ self.c_e_map.T

    def geodetic(self, p) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Geodetic lat, lon [rad] and ellipsoidal height [m] of frame coordinates p (n, 3) [m]:
        the inverse of :meth:`position`, r^e = r^e_0 + C_map^e p."""
        r = self.r0 + np.asarray(p, dtype=float) @ self.c_e_map
        return earth.ecef_to_geodetic(r)

    def rotation_from_enu(self, lat, lon) -> np.ndarray:
        """C_enu^map (n, 3, 3): the local ENU at (lat, lon) into this frame."""
        return self.c_e_map @ np.swapaxes(_dcm_ecef_to_enu(lat, lon), -1, -2)

    def vector_from_ned(self, lat, lon, v_ned) -> np.ndarray:
        """Vectors (n, 3) resolved in the local NED at (lat, lon), resolved in this frame."""
        c = self.rotation_from_enu(lat, lon)
        return np.einsum("nij,nj->ni", c, ned_to_enu(v_ned))

    def vector_to_ned(self, lat, lon, v_map) -> np.ndarray:
        """Vectors (n, 3) resolved in this frame, resolved in the local NED at (lat, lon)."""
        c = self.rotation_from_enu(lat, lon)
        return ned_to_enu(np.einsum("nji,nj->ni", c, np.asarray(v_map, dtype=float)))

    def attitude(self, lat, lon, q_frd_ned) -> np.ndarray:
        """q_flu^map (n, 4), scalar first, w >= 0: the body (FLU) attitude in this frame."""
        c_enu = quat.to_dcm(attitude_flu_enu(q_frd_ned))
        return quat.from_dcm(self.rotation_from_enu(lat, lon) @ c_enu)

    def attitude_to_ned(self, lat, lon, q_flu_map) -> np.ndarray:
        """q_frd^ned (n, 4), scalar first, w >= 0, of body (FLU) attitudes q_flu^map in this
        frame at geodetic (lat, lon): the inverse of :meth:`attitude`."""
        c_map = quat.to_dcm(quat.normalize(np.asarray(q_flu_map, dtype=float)))
        c_enu = np.swapaxes(self.rotation_from_enu(lat, lon), -1, -2) @ c_map
        return attitude_frd_ned(quat.from_dcm(c_enu))
