"""Path polynomials: the pieces a segment profile is made of, and their evaluation.

The motion is described in path variables whose time histories are piecewise polynomials with
analytic derivatives, in local time tau [s] from the start of each piece:

* speed ``s(t)`` along the path [m/s],
* heading (track) ``psi(t)`` [rad], clockwise from north,
* flight-path angle ``gamma(t)`` [rad], positive climbing (for a car: the road slope),
* for a static platform, a rotation angle ``theta(t)`` [rad] about a body axis, applied on top of
  the attitude the segment started with; for the classic strapdown test motions (``coning``,
  ``sculling``) the same slot holds the amplitude envelope E(t) in [0, 1], and the piece's
  :class:`~imusim.motion.oscillation.Osc` gives the closed-form oscillation it scales
  (``docs/motion.md``).

Every transition ramps in and out with a quintic smoothstep S(u) = 10u^3 - 15u^4 + 6u^5, whose
first and second derivatives vanish at both ends: accelerations, rates and the bank of a
coordinated turn (which follows the turn rate) are then C^2, the jerk is bounded and specific
force and angular rate are continuous with a continuous first derivative.  A cubic smoothstep
would do for continuity alone, but it leaves a kink in the pitch and roll rates at every ramp
end, and an IMU interval that straddles a kink limits any integrator to a few 1e-11 rad per
kink; with the quintic the kink moves to a higher derivative, 100x smaller at 100 Hz.

Coefficients are ascending in tau.  :mod:`imusim.motion.builder` emits the pieces,
:mod:`imusim.motion.flown` evaluates them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as _poly

from .oscillation import NO_OSC, Osc

__all__ = [
    "PiecewisePoly",
    "Piece",
    "integrate_poly_fn",
    "pad",
    "piece_runs",
    "ramp_and_hold",
    "rate_profile",
    "shift",
    "smoothstep",
    "smoothstep_integral",
    "smoothstep_value",
]

#: Polynomial coefficients kept per piece (degree 6 at most: the integral of a smoothstep rate).
_K = 7


def smoothstep(r):
    """Coefficients (ascending, in tau) of S(tau / r), S(u) = 10u^3 - 15u^4 + 6u^5."""
    return np.array([0.0, 0.0, 0.0, 10.0 / r**3, -15.0 / r**4, 6.0 / r**5])


def smoothstep_integral(r):
    """Coefficients of int_0^tau S(u / r) du = r (5/2 u^4 - 3 u^5 + u^6), u = tau / r."""
    return np.array([0.0, 0.0, 0.0, 0.0, 2.5 / r**3, -3.0 / r**4, 1.0 / r**5])


def pad(c):
    """Coefficients ``c`` (ascending) as the ``_K`` coefficients of a piece, trailing zeros cut."""
    out = np.zeros(_K)
    c = np.trim_zeros(np.asarray(c, dtype=float), "b")
    out[: len(c)] = c
    return out


def rate_profile(x0, peak_rate, ramp, hold):
    """Pieces (duration, coefficients) for x whose rate ramps 0 -> peak -> 0.

    The rate follows a smoothstep up over ``ramp``, stays at ``peak_rate`` for ``hold`` and
    ramps down over ``ramp``; x changes by peak_rate * (hold + ramp) in all.
    """
    si = smoothstep_integral(ramp)
    pieces = [(ramp, _poly.polyadd([x0], peak_rate * si))]
    x1 = x0 + 0.5 * peak_rate * ramp
    if hold > 0.0:
        pieces.append((hold, np.array([x1, peak_rate])))
        x1 = x1 + peak_rate * hold
    pieces.append((ramp, _poly.polyadd([x1], peak_rate * _poly.polysub([0.0, 1.0], si))))
    return pieces


def ramp_and_hold(total_change, rate, ramp, duration):
    """Peak rate, ramp and hold times of a rate profile.

    Either the peak ``rate`` (magnitude) or the total ``duration`` is given.  A change too small
    to reach the requested rate within the ramps keeps the ramps and lowers the peak to
    change / ramp: shortening the ramps instead would raise the jerk without bound as the
    change shrinks.  A validated profile's ``duration`` holds two ramps (an explicit ramp that
    does not fit is refused, a default one is filled in at most half the duration); the branch
    that shortens them is kept for profiles built around the validation.
    """
    sign = 1.0 if total_change >= 0.0 else -1.0
    change = abs(total_change)
    if rate is not None:
        if change / rate >= ramp:
            return sign * rate, ramp, change / rate - ramp
        return sign * change / ramp, ramp, 0.0
    if duration >= 2.0 * ramp:
        return sign * change / (duration - ramp), ramp, duration - 2.0 * ramp
    return sign * change / (0.5 * duration), 0.5 * duration, 0.0


_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)


def integrate_poly_fn(fn, duration):
    """Gauss-Legendre integral over [0, duration] of fn(tau) (fn smooth on the piece)."""
    tau = 0.5 * duration * (_GL_X + 1.0)
    return 0.5 * duration * float(np.dot(_GL_W, fn(tau)))


@dataclass
class Piece:
    """One piece of the path: polynomials in local time tau [s] over ``duration`` [s].

    ``s`` speed [m/s], ``psi`` heading [rad], ``gam`` flight-path angle [rad], ``theta`` the
    rotation angle [rad] about the body ``axis`` (or an oscillation's envelope, see ``osc``);
    ``q0`` the attitude at the piece's start (scalar-first body -> NED).
    """

    duration: float
    s: np.ndarray
    psi: np.ndarray
    gam: np.ndarray
    theta: np.ndarray
    axis: np.ndarray
    q0: np.ndarray
    osc: Osc = NO_OSC


def shift(c, tau0):
    """Coefficients (ascending) of p(tau0 + x) for p with coefficients c."""
    return _poly.Polynomial(c)(_poly.Polynomial([tau0, 1.0])).coef


def smoothstep_value(u):
    """S(u) = 10u^3 - 15u^4 + 6u^5 at u in [0, 1], in Horner form."""
    return u**3 * (10.0 + u * (6.0 * u - 15.0))


class PiecewisePoly:
    """Piecewise polynomials on shared breakpoints; coefficients ascending in local time."""

    def __init__(self, coeffs):
        self.c = [np.ascontiguousarray(coeffs[:, k]) for k in range(coeffs.shape[1])]
        d = [coeffs]
        # Up to the third derivative: the angular acceleration of a coordinated turn's bank
        # needs the third derivative of the heading (Trajectory.angular_acceleration).
        for _ in range(3):
            prev = d[-1]
            d.append(prev[:, 1:] * np.arange(1, prev.shape[1]))
        self._d = [[np.ascontiguousarray(x[:, k]) for k in range(x.shape[1])] for x in d]
        self.degree = max(
            (k for k in range(coeffs.shape[1]) if np.any(coeffs[:, k] != 0.0)), default=0
        )

    def __call__(self, idx, tau, nu=0, runs=None):
        """The nu-th derivative at local times tau [s] of pieces idx.

        ``runs`` from :func:`piece_runs`, for times in order.
        """
        c = self._d[nu][: max(self.degree + 1 - nu, 0)]
        if not c:
            return np.zeros_like(tau)
        if runs is None:
            y = c[-1][idx]
            for ck in reversed(c[:-1]):
                y = y * tau + ck[idx]
            return y
        # The coefficients of each run's piece as scalars: the same operations on the same
        # numbers as the gathered recurrence above, without gathering them for every sample.
        out = np.empty_like(tau)
        for a, b, piece in runs:
            y = out[a:b]
            y[:] = c[-1][piece]
            for ck in reversed(c[:-1]):
                y *= tau[a:b]
                y += ck[piece]
        return out


def piece_runs(idx, most=16):
    """``[(a, b, i), ...]``: idx[a:b] == i, for at most ``most`` runs, else None.

    Times in order fall in few pieces: per run, the piece's coefficients are scalars.
    """
    cuts = np.flatnonzero(idx[1:] != idx[:-1]) + 1
    if not 0 < len(idx) or cuts.size >= most:
        return None
    edges = [0, *cuts.tolist(), len(idx)]
    return [(a, b, int(idx[a])) for a, b in zip(edges[:-1], edges[1:], strict=True)]
