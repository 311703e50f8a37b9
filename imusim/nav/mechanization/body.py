"""The body integrals of the reference integrator: over each interval, the body's rotation and
the specific force integrated in the frame of the interval's start, from the rebuilt rates.

Per interval of length T [s]: the rotation dq of the body, b(t_k) relative to b(t_{k-1}),
U = int_0^T C f dtau [m/s] and P = int_0^T (T - tau) C f dtau [m], with C the body's rotation
since t_{k-1} and f the specific force [m/s^2], rebuilt with the angular rate [rad/s] by
:mod:`~imusim.nav.mechanization.rebuild`.  :func:`_reference_body` runs a record's rows, with the
context that the rebuild reads on either side, block by block.

**The body integrals.**  The rotation vector of the body relative to the interval's start obeys
Bortz's equation; it is solved at 5 Gauss-Legendre nodes by Picard passes on its
non-commutative part (the commutative part, the integral of the rate, is exact), and the rotated
force is summed at the same nodes.  The increments are honoured to rounding.
"""

from __future__ import annotations

import numpy as np

from .. import quaternion as quat
from .rebuild import (
    _CONTEXT,
    _antiderivative,
    _moment,
    _polyval,
    _quadratic,
    _rate_polynomials,
    _without,
)

# The reference front end works on component-major arrays (3, ...): its cross products and
# polynomial evaluations are then operations on contiguous rows, three times faster.


def _cross3(a, b):
    """Cross product over axis 0 of component-major arrays (3, ...)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a[1] * b[2], a[2] * b[1], out=out[0])
    np.subtract(a[2] * b[0], a[0] * b[2], out=out[1])
    np.subtract(a[0] * b[1], a[1] * b[0], out=out[2])
    return out


def _rate_at_nodes(coef, pieces):
    """A rate's values and its integral from the interval's start at the Gauss nodes
    (3, m, n), and its first moments int_0^1 (1 - u) p du (3, n)."""
    val = _VAL @ coef
    integ = _INT @ coef
    mom = _MOMENT @ coef
    if pieces is not None:
        ax, k, tau, left, right = pieces
        u = np.broadcast_to(_GU, tau.shape + _GU.shape)
        before = u < tau[:, None]
        val[ax, :, k] = np.where(before, _polyval(left, u), _polyval(right, u))
        PL, PR = _antiderivative(left), _antiderivative(right)
        at_tau = (_polyval(PL, tau) - _polyval(PR, tau))[:, None]
        integ[ax, :, k] = np.where(before, _polyval(PL, u), at_tau + _polyval(PR, u))
        mom[ax, k] = _moment(left, np.zeros_like(tau), tau) + _moment(right, tau, np.ones_like(tau))
    return val, integ, mom


def _gauss_nodes(m):
    """Gauss-Legendre nodes u and weights on [0, 1], and the integration matrix S with
    sum_j S[i, j] p(u_j) = int_0^{u_i} p(u) du for every polynomial p of degree < m."""
    x, w = np.polynomial.legendre.leggauss(m)
    u = 0.5 * (x + 1.0)
    powers = u[:, None] ** np.arange(1, m + 1) / np.arange(1, m + 1)
    return u, 0.5 * w, powers @ np.linalg.inv(np.vander(u, m, increasing=True))


#: Nodes of the body integrals: 5-point Gauss-Legendre integrates degree 9 exactly.
_GU, _GW, _GS = _gauss_nodes(5)
_POW = np.arange(5)
_VAL = _GU[:, None] ** _POW  # rate polynomial -> its values at the nodes
_INT = _GU[:, None] ** (_POW + 1) / (_POW + 1)  # -> its integral from 0 to the nodes
_MOMENT = 1.0 / ((_POW + 1.0) * (_POW + 2.0))  # int_0^1 (1 - u) u^i du
#: Picard passes of the rotation vector: two at the nodes, a third for the end value.  Each
#: pass gains one order of |w| T (3e-3 at 100 Hz for 0.3 rad/s).
_PICARD = 3


def _small_angle(a2):
    """sin(a) / a and (1 - cos a) / a^2 at a^2 = a2 (their series where a < 0.03 rad)."""
    series = (
        1.0 - a2 / 6.0 * (1.0 - a2 / 20.0 * (1.0 - a2 / 42.0 * (1.0 - a2 / 72.0))),
        0.5 - a2 / 24.0 * (1.0 - a2 / 30.0 * (1.0 - a2 / 56.0 * (1.0 - a2 / 90.0))),
    )
    small = a2 < 1e-3
    if small.all():  # the usual case: the body turns by less than 0.03 rad per interval
        return series
    a = np.sqrt(a2)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (
            np.where(small, series[0], np.sin(a) / a),
            np.where(small, series[1], (1.0 - np.cos(a)) / a2),
        )


def _polynomial_body(T, w, theta, f, f_moment, dth, dv):
    """Body rotation and specific-force integrals over each interval from its rebuilt rates.

    Parameters
    ----------
    T : ndarray (n,)
        Interval lengths [s].
    w, f : ndarray (3, m, n)
        w_ib^b [rad/s] and f_ib^b [m/s^2] at the Gauss-Legendre nodes (:func:`_rate_at_nodes`).
    theta : ndarray (3, m, n)
        The integral of w from the interval's start to the nodes [rad].
    f_moment : ndarray (3, n)
        int_0^1 (1 - u) f du [m/s^2].
    dth, dv : ndarray (3, n)
        The increments, which the rebuilt rates integrate to.

    Returns
    -------
    dq : ndarray (n, 4)
        Rotation of the body over the interval, b(t_k) relative to b(t_{k-1}).
    U, P : ndarray (n, 3)
        int_0^T C f dtau and int_0^T (T - tau) C f dtau in the frame of b(t_{k-1}), C the
        body's rotation since t_{k-1}.

    Notes
    -----
    The rotation vector phi(u) of b(t_{k-1} + u T) relative to b(t_{k-1}) obeys Bortz's equation
    phi' = w + phi x w / 2 + beta phi x (phi x w), beta = 1/12 + |phi|^2 / 720 + |phi|^4 / 30240.
    It is solved at the nodes by Picard passes on phi - theta, theta the commutative part; the
    end value is dtheta plus the non-commutative part, and U is dv plus the rotation's effect, so
    the increments are honoured to rounding.  U and the rotation's part of P are Gauss-Legendre
    sums over the nodes (exact for degree 9).
    """
    phi = theta
    for it in range(_PICARD):
        pw = _cross3(phi, w)
        p2 = phi[0] ** 2 + phi[1] ** 2 + phi[2] ** 2
        g = 0.5 * pw + (1.0 / 12.0 + p2 * (1.0 / 720.0 + p2 / 30240.0)) * _cross3(phi, pw)
        if it < _PICARD - 1:
            phi = theta + T * (_GS @ g)
    end = dth + T * (_GW @ g)
    s1, s2 = _small_angle(phi[0] ** 2 + phi[1] ** 2 + phi[2] ** 2)
    pf = _cross3(phi, f)
    rot = s1 * pf + s2 * _cross3(phi, pf)  # C f - f at the nodes
    U = dv + T * (_GW @ rot)
    P = T * T * (f_moment + (_GW * (1.0 - _GU)) @ rot)
    return quat.from_rotvec(end.T), U.T, P.T


#: Rows of the record that the reference rebuild reads before an interval's end and after it
#: (the kink runs around it, and the quartics and tests at their ends).
_BEHIND, _AHEAD = _CONTEXT + 2, _CONTEXT + 1
#: Intervals rebuilt at a time: 8192 keep the arrays of a block (1 MB each) in cache, twice as
#: fast as a whole window of 40,000.
_BLOCK = 8192


def _stencil_rows(a, j0, m):
    """Rows j0 - _BEHIND .. j0 + m - 1 + _AHEAD of ``a`` (rows along the last axis), NaN beyond
    its ends."""
    pad = a.shape[:-1]
    before = max(0, _BEHIND - j0)
    after = max(0, j0 + m + _AHEAD - a.shape[-1])
    inner = a[..., max(0, j0 - _BEHIND) : j0 + m + _AHEAD]
    return np.concatenate(
        [np.full(pad + (before,), np.nan), inner, np.full(pad + (after,), np.nan)], -1
    )


def _reference_body(rows, first, count, row0):
    """Body increments (:func:`_polynomial_body`) of the ``count`` intervals that end at rows
    ``first`` .. ``first + count - 1`` of ``rows``.

    ``rows`` carries up to _BEHIND rows before the first interval's end and _AHEAD after the
    last one's (fewer only at the record's ends), so that every interval is rebuilt from the
    same rows wherever the record was cut into windows.  ``row0`` is the index in ``rows`` of
    the record's first row, whose increment covers no interval, or None.  The work goes in
    blocks of :data:`_BLOCK` intervals, whose arrays stay in the processor's cache.
    """
    out = ([np.zeros((0, 4))], [np.zeros((0, 3))], [np.zeros((0, 3))])
    for j0 in range(first, first + count, _BLOCK):
        m = min(_BLOCK, first + count - j0)
        t, f, w, dv, dth = (_stencil_rows(a, j0, m) for a in rows)
        if row0 is not None and 0 <= row0 - j0 + _BEHIND < len(t):
            k = row0 - j0 + _BEHIND
            dv[:, k] = dth[:, k] = np.nan  # row 0's increment covers nothing
        own = slice(_BEHIND, _BEHIND + m)
        T = np.diff(t)[_BEHIND - 1 : _BEHIND - 1 + m]
        cw, pw, jw = _rate_polynomials(w, dth, t)
        cf, pf, jf = _rate_polynomials(f, dv, t)
        # Around a rate jump on any axis of either rate, all six rates get the quadratic
        # rebuild: a jump in one comes with kinks in the others at the same instant (a jump in
        # the roll rate turns the specific force), and the quadratic rebuild's errors there
        # partly cancel one another.  The jumping axis alone rebuilt so left the analytic
        # drive with jumps 0.05% (200 Hz) to 0.6% (20 Hz) above the quadratic rebuild's
        # vertical error; all six, within 0.001% at 200 Hz and below it at 10 and 100 Hz.
        jump = jw | jf
        if jump.any():
            cw[:, :, jump] = _quadratic(w, dth, t)[:, :, jump]
            cf[:, :, jump] = _quadratic(f, dv, t)[:, :, jump]
            pw, pf = _without(pw, jump), _without(pf, jump)
        w_nodes, w_int, _ = _rate_at_nodes(cw, pw)
        f_nodes, _, f_moment = _rate_at_nodes(cf, pf)
        body = _polynomial_body(T, w_nodes, T * w_int, f_nodes, f_moment, dth[:, own], dv[:, own])
        for acc, x in zip(out, body, strict=True):
            acc.append(x)
    return tuple(np.concatenate(acc) for acc in out)
