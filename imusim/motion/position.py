"""Position, the one integral of the truth: geodetic latitude, longitude [rad] and height [m].

Latitude, longitude and height are integrated from the NED velocity [m/s] by Chebyshev spectral
collocation (Chebyshev-Lobatto points, ``POSITION_NODES`` of them) on sub-pieces of at most
``POSITION_SUB_PIECE_S`` seconds that never straddle a breakpoint of the path (so no step crosses
a kink), with a Picard iteration for the weak dependence of the radii of curvature on latitude.
The result is a Chebyshev series per sub-piece, exact to float64 rounding, evaluated by
Clenshaw's recurrence: any time window evaluates on its own and any set of times gives the same
truth.  The waypoint planner (:mod:`imusim.motion.waypoints`) integrates its trial legs with the
same :func:`collocation`.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.polynomial import chebyshev as _cheb

from ..nav import earth
from ..nav import quaternion as quat
from .kinematics import POSITION_NODES, POSITION_SUB_PIECE_S
from .pieces import piece_runs

__all__ = ["ChebyshevPosition", "clenshaw", "collocation"]


@functools.cache
def collocation(n):
    """Chebyshev-Lobatto collocation on [-1, 1] with ``n`` points.

    Returns
    -------
    x : ndarray (n,)
        The points, ascending.
    V_inv : ndarray (n, n)
        Nodal values -> Chebyshev coefficients.
    Q : ndarray (n, n)
        Nodal values -> integral from -1 to each x_i of their interpolant.
    """
    x = -np.cos(np.pi * np.arange(n) / (n - 1))
    V_inv = np.linalg.inv(_cheb.chebvander(x, n - 1))
    eye = np.eye(n)
    int_vals = np.stack(
        [_cheb.chebval(x, _cheb.chebint(eye[k], lbnd=-1.0)) for k in range(n)], axis=1
    )
    return x, V_inv, int_vals @ V_inv


def clenshaw(coef, x, idx=None):
    """Chebyshev series sum_k coef[k] T_k(x) by Clenshaw's recurrence, shape (3, n).

    ``coef`` is (K, 3) for one sub-piece, or (K, 3, P) with ``idx`` the sub-piece of each x.
    Component-major, so that every step runs along contiguous rows of samples.
    """

    def ck(k):
        return coef[k][:, None] if idx is None else coef[k][:, idx]

    b1 = np.broadcast_to(ck(-1), (3, x.shape[0])).copy()
    b2 = np.zeros_like(b1)
    x2 = 2.0 * x
    tmp = np.empty_like(b1)
    for k in range(coef.shape[0] - 2, 0, -1):
        np.multiply(x2, b1, out=tmp)
        tmp -= b2
        tmp += ck(k)
        b1, b2, tmp = tmp, b1, b2
    out = x * b1
    out -= b2
    out += ck(0)
    return out


class ChebyshevPosition:
    """Geodetic position integrated from a velocity, as a Chebyshev series per sub-piece.

    Parameters
    ----------
    breakpoints : ndarray (P + 1,)
        Times [s] of the path's piece boundaries, from 0 to the end of the run.
    velocity : callable
        NED velocity [m/s], shape (n, 3), at times t [s] (n,).
    start : tuple of float
        Latitude, longitude [rad] and ellipsoidal height [m] at t = 0.

    Attributes
    ----------
    t0, L : ndarray (S,)
        Start [s] and length [s] of each sub-piece.
    lat_absmax, alt_min, alt_max : ndarray (S,)
        Extremes of |latitude| [rad] and of the height [m] at the nodes of each sub-piece, for the
        range checks of :func:`imusim.motion.trajectory.build_trajectory`.
    """

    def __init__(self, breakpoints, velocity, start):
        lat0, lon0, alt0 = start
        x, V_inv, Q = collocation(POSITION_NODES)

        starts, lengths = [], []
        for a, b in zip(breakpoints[:-1], breakpoints[1:], strict=True):
            m = max(1, math.ceil((b - a) / POSITION_SUB_PIECE_S))
            edges = np.linspace(a, b, m + 1)
            edges[-1] = b
            starts.append(edges[:-1])
            lengths.append(np.diff(edges))
        t0 = np.concatenate(starts)
        L = np.concatenate(lengths)
        tn = t0[:, None] + 0.5 * L[:, None] * (x[None, :] + 1.0)
        v = velocity(tn.ravel()).reshape(tn.shape + (3,))

        def integrate(rate, start_value):
            inc = 0.5 * L[:, None] * (rate @ Q.T)
            totals = inc[:, -1]
            first = start_value + np.concatenate([[0.0], np.cumsum(totals)[:-1]])
            return first[:, None] + inc

        alt = integrate(-v[..., 2], alt0)
        lat = np.full(tn.shape, lat0)
        for _ in range(12):
            R_M, _ = earth.radii(lat)
            new = integrate(v[..., 0] / (R_M + alt), lat0)
            done = np.max(np.abs(new - lat)) <= 1e-15
            lat = new
            if done:
                break
        _, R_N = earth.radii(lat)
        lon = integrate(v[..., 1] / ((R_N + alt) * np.cos(lat)), lon0)

        self.lat_absmax = np.max(np.abs(lat), axis=1)
        self.alt_min = np.min(alt, axis=1)
        self.alt_max = np.max(alt, axis=1)
        values = np.stack([lat, lon, alt], axis=-1)  # (S, n, 3)
        coef = np.einsum("kj,pjc->kpc", V_inv, values).transpose(0, 2, 1)  # (n, 3, S)
        self.t0 = t0
        self.L = L
        self._breaks = np.concatenate([t0, [breakpoints[-1]]])
        self._coef = np.ascontiguousarray(coef)

    def __call__(self, t):
        """Geodetic latitude, longitude [rad] and ellipsoidal height [m] at times t [s]."""
        t = np.asarray(t, dtype=float)
        idx = np.searchsorted(self._breaks, t, side="right") - 1
        np.clip(idx, 0, len(self.t0) - 1, out=idx)
        x = 2.0 * (t - self.t0[idx]) / self.L[idx] - 1.0
        out = np.empty((3,) + x.shape)
        # Sorted times fall in few sub-pieces: Clenshaw on each run of one sub-piece uses its
        # coefficients as scalars instead of gathering them for every sample (the same
        # operations on the same numbers, so the same bits as one gathered recurrence).
        runs = piece_runs(idx, most=17)
        if runs is not None:
            for a, b, piece in runs:
                out[:, a:b] = clenshaw(self._coef[:, :, piece], x[a:b])
        else:
            out[:] = clenshaw(self._coef, x, idx)
        # Longitude is integrated unwrapped (smooth across the antimeridian) and reported in
        # (-pi, pi].
        return out[0], quat.wrap_pi(out[1]), out[2]
