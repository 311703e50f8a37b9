"""A car's suspension: body roll and pitch as second-order responses to the accelerations.

Roll and pitch relative to the road follow

    y'' + 2 zeta omega y' + omega^2 y = omega^2 K u(t),

with u the lateral acceleration s psi' (roll, K = -roll gradient: the body leans out of the
turn) or the longitudinal acceleration s' (pitch, K = +pitch gradient: squat under power, dive
under braking).  On every piece of the path u is a polynomial, so the response is a closed form:
a polynomial particular solution (solved from the highest degree down) plus the damped
oscillation e^(-zeta omega tau) (A cos(omega_d tau) + B sin(omega_d tau)), omega_d = omega
sqrt(1 - zeta^2), with A and B carrying y and y' across the breakpoint.  Since u is C^2 (the
path's smoothstep ramps), y is C^4: roll and pitch rates and their derivatives are continuous,
and f and w stay continuous with a continuous derivative.  The response starts in equilibrium
(y = K u(0), y' = 0).  (The lateral acceleration is taken as s psi', i.e. the horizontal one; on
a slope it differs by cos(gamma), a few parts in 1e3 for a 5 % grade.)
"""

from __future__ import annotations

import math

import numpy as np
from numpy.polynomial import polynomial as _poly

__all__ = ["SecondOrder", "suspension_inputs"]


def suspension_inputs(s_coef, psi_coef):
    """Lateral s psi' and longitudinal s' accelerations [m/s^2] per piece (coefficient lists)."""
    lat = [_poly.polymul(s, _poly.polyder(p)) for s, p in zip(s_coef, psi_coef, strict=True)]
    lon = [_poly.polyder(s) for s in s_coef]
    return lat, lon


class SecondOrder:
    """y'' + 2 zeta omega y' + omega^2 y = omega^2 K u on pieces of given durations.

    Parameters
    ----------
    durations : ndarray (P,)
        Piece lengths [s].
    u : list of ndarray
        Per piece, the input's polynomial coefficients (ascending, in local time).
    gain : float
        K [output unit per input unit].
    omega, zeta : float
        Natural frequency [rad/s] and damping ratio (0 < zeta < 1).
    """

    def __init__(self, durations, u, gain, omega, zeta):
        self.a = zeta * omega
        self.b = omega * math.sqrt(1.0 - zeta * zeta)
        deg = max(len(c) for c in u)
        P = len(u)
        self.c = np.zeros((P, deg + 2))
        self.A = np.zeros(P)
        self.B = np.zeros(P)
        w2 = omega * omega
        y0 = gain * float(u[0][0]) if len(u[0]) else 0.0
        yd0 = 0.0
        for p, up in enumerate(u):
            c = self.c[p]
            for k in range(len(up) - 1, -1, -1):
                # w^2 c_k + 2 zeta w (k+1) c_{k+1} + (k+2)(k+1) c_{k+2} = w^2 K u_k
                c[k] = (
                    w2 * gain * up[k]
                    - 2.0 * self.a * (k + 1) * c[k + 1]
                    - (k + 2) * (k + 1) * c[k + 2]
                ) / w2
            self.A[p] = y0 - c[0]
            self.B[p] = (yd0 - c[1] + self.a * self.A[p]) / self.b
            L = float(durations[p])
            y0, yd0 = (float(v[0]) for v in self._eval(np.array([p]), np.array([L]), (0, 1)))

    def _eval(self, idx, tau, orders):
        e = np.exp(-self.a * tau)
        cb, sb = np.cos(self.b * tau), np.sin(self.b * tau)
        A, B = self.A[idx], self.B[idx]
        c = self.c[idx]
        out = []
        for nu in range(max(orders) + 1):
            if nu in orders:
                poly = np.zeros_like(tau)
                for k in range(c.shape[1] - 1, -1, -1):
                    poly = poly * tau + c[:, k]
                out.append(poly + e * (A * cb + B * sb))
            # d/dtau of e^{-a tau}(A cos + B sin): (-a A + b B) cos + (-a B - b A) sin
            A, B = -self.a * A + self.b * B, -self.a * B - self.b * A
            c = c[:, 1:] * np.arange(1, c.shape[1])
        return out

    def __call__(self, idx, tau, nu=0):
        """y^(nu) at local times tau of pieces idx (nu = 0, 1, 2)."""
        return self._eval(np.asarray(idx), np.asarray(tau, float), (nu,))[0]
