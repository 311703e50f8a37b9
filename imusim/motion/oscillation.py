"""The classic strapdown test motions of a static platform, ``coning`` and ``sculling``, exactly.

A coning or sculling piece keeps its amplitude envelope E(t) in [0, 1] in the ``theta`` slot of
the path polynomials (:mod:`imusim.motion.pieces`); the oscillation E scales is given here by its
phase phi = phase0 + omega tau [rad] on the piece (omega [rad/s], tau [s] from the piece's
start), so attitude, body rate [rad/s], its derivative [rad/s^2] and, for sculling, the NED
velocity [m/s] and acceleration [m/s^2] of the linear oscillation are exact at any time
(``docs/motion.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..nav import quaternion as quat

__all__ = ["NO_OSC", "Osc", "Oscillations", "perpendicular_frame"]


@dataclass(frozen=True, eq=False)
class Osc:
    """A closed-form oscillation on a static piece, scaled by the envelope E in ``theta``.

    kind 1 (coning): cone axis e3, tilt alpha = amp * E about u = e1 cos(phi) + e2 sin(phi).
    kind 2 (sculling): angle amp * E * sin(phi) about e3 and displacement -lin * E * sin(phi)
    along the NED direction ``d_ned``.  phi = phase0 + omega * tau on the piece.
    """

    kind: int
    omega: float
    phase0: float
    amp: float
    lin: float
    frame: np.ndarray  # rows e1, e2, e3 (body frame, right-handed)
    d_ned: np.ndarray


NO_OSC = Osc(0, 0.0, 0.0, 0.0, 0.0, np.eye(3), np.zeros(3))


def perpendicular_frame(axis):
    """Right-handed body frame (e1, e2, e3 = axis) as rows; e1 = x (or y) made perpendicular."""
    e3 = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    ref = np.array([1.0, 0.0, 0.0]) if abs(e3[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - np.dot(ref, e3) * e3
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(e3, e1), e3])


class Oscillations:
    """The coning and sculling pieces of a static trajectory, evaluated per sample.

    Parameters
    ----------
    pieces : list of imusim.motion.pieces.Piece
        All pieces of the trajectory (those with ``osc.kind`` 0 are left alone).
    envelope : imusim.motion.pieces.PiecewisePoly
        The ``theta`` polynomials of the pieces: the envelope E on an oscillation piece.
    q0 : ndarray (P, 4)
        Attitude at the start of each piece (scalar-first body -> NED).
    """

    def __init__(self, pieces, envelope, q0):
        self.kind = np.array([p.osc.kind for p in pieces], dtype=int)
        self.omega = np.array([p.osc.omega for p in pieces])
        self.phase0 = np.array([p.osc.phase0 for p in pieces])
        self.amp = np.array([p.osc.amp for p in pieces])
        self.lin = np.array([p.osc.lin for p in pieces])
        self.frame = np.array([p.osc.frame for p in pieces])
        self.d_ned = np.array([p.osc.d_ned for p in pieces])
        self.envelope = envelope
        self.q0 = q0

    def acceleration(self, idx, tau, dw):
        """Overwrite dw in place on the coning and sculling pieces: d/dt of oscillate's w."""
        kind = self.kind[idx]
        for k in (1, 2):
            sel = np.nonzero(kind == k)[0]
            if sel.size == 0:
                continue
            i, tt = idx[sel], tau[sel]
            e, ed, edd = (self.envelope(i, tt, nu) for nu in range(3))
            om = self.omega[i][:, None]
            phi = self.phase(i, tt)
            c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
            fr = self.frame[i]
            e1, e2, e3 = fr[:, 0], fr[:, 1], fr[:, 2]
            amp = self.amp[i][:, None]
            if k == 1:
                # u' = Omega u_perp, u_perp' = -Omega u, alpha = amp E: differentiating
                # w = alpha' u + sin(alpha) Omega u_perp - (1 - cos alpha) Omega e3.
                alpha, alphad, alphadd = amp * e[:, None], amp * ed[:, None], amp * edd[:, None]
                u = e1 * c + e2 * s
                up = -e1 * s + e2 * c
                sa = np.sin(alpha)
                dw[sel] = (
                    (alphadd - sa * om * om) * u
                    + alphad * om * (1.0 + np.cos(alpha)) * up
                    - sa * alphad * om * e3
                )
            else:
                thetadd = amp[:, 0] * (
                    edd * s[:, 0] + 2.0 * ed * om[:, 0] * c[:, 0] - e * om[:, 0] ** 2 * s[:, 0]
                )
                dw[sel] = e3 * thetadd[:, None]

    def phase(self, i, tau):
        return self.phase0[i] + self.omega[i] * tau

    def sculling_translation(self, i, tau):
        """NED velocity [m/s] and its derivative [m/s^2] of the sculling displacement.

        x = -X E sin(phi) along d_ned, so that during the hold (E = 1) the acceleration is
        X omega^2 sin(phi): in phase with the angle Theta sin(phi).
        """
        E, Ed, Edd = (self.envelope(i, tau, nu) for nu in range(3))
        om = self.omega[i]
        phi = self.phase(i, tau)
        c, s = np.cos(phi), np.sin(phi)
        X = self.lin[i]
        xd = -X * (Ed * s + E * om * c)
        xdd = -X * (Edd * s + 2.0 * Ed * om * c - E * om * om * s)
        d = self.d_ned[i]
        return d * xd[:, None], d * xdd[:, None]

    def oscillate(self, idx, tau, E, q, w, v, a):
        """Overwrite q, w (and v, a for sculling) in place on the oscillation pieces."""
        kind = self.kind[idx]
        for k in (1, 2):
            sel = np.nonzero(kind == k)[0]
            if sel.size == 0:
                continue
            i, tt, e = idx[sel], tau[sel], E[sel]
            ed = self.envelope(i, tt, 1)
            om = self.omega[i][:, None]
            phi = self.phase(i, tt)
            c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
            fr = self.frame[i]
            e1, e2, e3 = fr[:, 0], fr[:, 1], fr[:, 2]
            amp = self.amp[i]
            if k == 1:
                # Q = [cos(alpha/2), sin(alpha/2) u], u = e1 cos(phi) + e2 sin(phi): then
                # w = alpha' u + sin(alpha) phi' u_perp - (1 - cos alpha) phi' e3 exactly
                # (2 Q* dQ/dt), u_perp = -e1 sin(phi) + e2 cos(phi), u x u_perp = e3.
                alpha = (amp * e)[:, None]
                alphad = (amp * ed)[:, None]
                u = e1 * c + e2 * s
                up = -e1 * s + e2 * c
                half = 0.5 * alpha
                Q = np.concatenate([np.cos(half), np.sin(half) * u], axis=1)
                # 1 - cos(alpha) as 2 sin^2(alpha/2): no cancellation at small angles.
                w[sel] = alphad * u + np.sin(alpha) * om * up - 2.0 * np.sin(half) ** 2 * om * e3
            else:
                theta = amp * e * s[:, 0]
                thetad = amp * (ed * s[:, 0] + e * om[:, 0] * c[:, 0])
                Q = quat.from_axis_angle(e3, theta)
                w[sel] = e3 * thetad[:, None]
                v[sel], a[sel] = self.sculling_translation(i, tt)
            q[sel] = quat.multiply(self.q0[i], Q)
