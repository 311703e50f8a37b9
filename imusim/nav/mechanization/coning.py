"""The strapdown front end: each interval's body increments from the IMU's increments alone, as
a classic strapdown algorithm computes them.

From the increments dtheta [rad] and dv [m/s] of each interval of length T [s] and of the one
before it: the body's rotation dq (two-sample coning), U [m/s] and P [m] as defined in
:mod:`~imusim.nav.mechanization.body` (the exact constant-rate rotation terms, two-sample sculling,
and the position's correction for a linearly varying force).  The navigation core
(:mod:`~imusim.nav.mechanization.inertial`) carries them as it carries the reference front end's.
"""

from __future__ import annotations

import numpy as np

from .. import quaternion as quat


def _increment_body(T, dth, dv, prev_dth=None, prev_dv=None, first=True):
    """Classic two-sample coning and sculling from the increments alone.

    Coning: phi_k = dtheta_k + dtheta_{k-1} x dtheta_k / 12.  Velocity: the exact
    constant-rate rotation of dv (coefficients (1 - cos a) / a^2 and (a - sin a) / a^3) plus
    two-sample sculling (dtheta_{k-1} x dv_k + dv_{k-1} x dtheta_k) / 12.  Position: the
    constant-rate double integral plus the correction for a linearly varying force.
    ``prev_dth``, ``prev_dv`` are the increments of the interval before the first one (a
    streamed window's predecessor); the record's very first interval (``first``) has none.
    """
    z = np.zeros((1, 3))
    p_th = z if first or prev_dth is None else np.asarray(prev_dth, float).reshape(1, 3)
    p_v = z if first or prev_dv is None else np.asarray(prev_dv, float).reshape(1, 3)
    prev_th = np.vstack([p_th, dth[:-1]])
    prev_v = np.vstack([p_v, dv[:-1]])
    phi = dth + quat.cross(prev_th, dth) / 12.0
    a2 = np.einsum("ij,ij->i", dth, dth)
    a = np.sqrt(a2)
    small = a < 1e-3
    with np.errstate(invalid="ignore", divide="ignore"):
        c1 = np.where(small, 0.5 - a2 / 24.0 + a2 * a2 / 720.0, (1.0 - np.cos(a)) / a2)
        c2 = np.where(small, 1.0 / 6.0 - a2 / 120.0 + a2 * a2 / 5040.0, (a - np.sin(a)) / (a2 * a))
    cx = quat.cross(dth, dv)
    U = dv + c1[:, None] * cx + c2[:, None] * quat.cross(dth, cx)
    U += (quat.cross(prev_th, dv) + quat.cross(prev_v, dth)) / 12.0
    Tc = T[:, None]
    has_prev = np.arange(len(T))[:, None] > (0 if first else -1)
    slope = np.where(has_prev, dv - prev_v, 0.0)
    P = Tc * (0.5 * dv + cx / 6.0 + quat.cross(dth, cx) / 24.0 - slope / 12.0)
    return quat.from_rotvec(phi), U, P
