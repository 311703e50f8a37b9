"""Forward mechanization: the seed's navigation-frame equations integrated forward.

Two integrators share one navigation core:

* :func:`integrate` is the reference.  It uses everything a dataset has: the rates sampled at
  both ends of each interval and their integrals (the increments).  From them it rebuilds each
  interval's rates, per axis, as a polynomial in time (below), and integrates the body attitude,
  the specific force rotated by it and its second integral over that polynomial to rounding.
* :func:`strapdown` uses the increments alone, as a classic strapdown algorithm does: two-sample
  coning and sculling corrections with the exact constant-rate rotation terms.

**The rebuild.**  Every interval's polynomial keeps the interval's two samples and its
increment exactly.  Four paths, per interval, axis and rate (f and w):

* smooth rates: the quartic that also honours the two neighbouring increments (intervals k - 1,
  k, k + 1).  Rate error O(T^5 x^(5)); the navigation errors converge like T^5 to T^7
  (measured below).
* a kink (ramp ends, segment breakpoints, pulse edges in foreign data: a jump in any derivative
  of the rate): the intervals around it are rebuilt as two pieces, the quartics of the clean
  intervals on either side carried across, meeting at the kink time that the increments give,
  and pulled onto each interval's own samples and increment.  Error O(T^5) as well, from
  carrying a quartic over at most eight intervals, where the model passes its test (below).
* a rate jump (a rate that is not continuous, as foreign data can have: a kink run whose two
  sides do not meet anywhere in it, below): the run's intervals get the quadratic through the
  two samples with the interval's mean, O(T^3), and nothing else, on all six rates.  This is
  exactly the quadratic rebuild that the integrator used everywhere before.
* where none of these holds (kinks closer than a few intervals or too close to tell apart at
  the rate, noisy data): that quadratic with the quartic's odd part in flux form (below) where
  it is defined, a correction that keeps the first moments consistent.

Kinks are found from the data alone, from the disagreement between samples and increments:
each interval's quartic is tested on the samples at the far ends of its neighbours, which it
was not fitted to, and passes if it predicts them at least 1 / 0.05 = 20 times better than the
interval's quadratic does.  On smooth rates the quartic misses them by ~T^5 x^(5) and the
quadratic by ~T^3 x^(3), a ratio of (omega T)^2 / 30 or less: the test passes up to
omega T ~ 1.2 (12 rad/s at 10 Hz).  A kink inside the three intervals spoils both predictions
alike (ratios of 0.05 to 1).  Rates that the quadratic fits to rounding (1e-11 of their size)
pass whatever the ratio.  A stretch of failures, widened by one interval on each side, is a
kink run if it is at most 6 + 2 intervals long; its two-piece model is taken if it explains the
run's increments 1 / 0.05^2 = 400 times better than either side's quartic alone, with the two
sides meeting (their gap at the kink at most 0.05 of their gap across the interval), at an
epoch as well.  A run whose model fails and whose sides stay more than 0.5 of their gap across
the interval apart everywhere in it (and by more than the rate's rounding) holds a jump.

Why whole runs and not each interval on its own: the attitude and the position are driven by
the intervals' first moments (int (1 - u) x du), and the quadratic's first-moment errors
telescope along a smooth piece of motion, so that a quartic next to a quadratic leaves the
quadratic's share uncancelled.  The quartic's odd part, the only part that moves a first moment,
is a difference of fluxes G_k - G_{k-1} at the epochs (the disagreement between a sample and
the two increments beside it); with that form wherever the quartic fails, the first moments
still add up away from a kink, and the kink runs replace the rest.

**No loss at kinks.**  The run test is strict because a wrong two-piece model is worse than the
quadratic: with a model taken at 20 times better (the previous threshold), car.yaml at 20 Hz had
C^2 kinks put one interval off (its rate is 0 before a segment start on an epoch and cubic after
it; the sides' quartics carried over the run missed by more than the kink's position changes the
misfit), an interval the quadratic rebuilds exactly got 1e-3 m/s^2 wrong, and the horizontal
error was 16% above the quadratic rebuild's; and models whose sides did not meet were let
through at epochs, which took rate jumps for kinks (1.6 times the quadratic rebuild's vertical
error at 50 Hz).  Either change alone leaves a loss (the 400 alone: 2% on that vertical; sides
that meet at epochs too, alone: car.yaml at 20 Hz 41% worse).  With both the adaptive rebuild is
no worse than the quadratic rebuild on every shipped profile at 10-400 Hz, within a rounding
allowance where both sit at the float64 floor (half the floor of an hour: 5e-9 m, 2e-8 m,
3e-11 m/s, 2.5e-14 rad, less than cutting the same record into other windows moves either), and
on the tests' kinked and low-rate cases (``tests/test_integrator_convergence.py``).  The
segment starts that imusim's manifests list are
not used: the ramp ends inside segments are kinks too and are not listed, and foreign data have
no such list, so the kinks are found from the data alone everywhere.

**No loss at jumps.**  Rates that jump got the flux-form fallback before: the runs around a jump
fail (their sides do not meet), and the flux at the epochs beside a jump is the jump's size, so
its odd part, which the quadratic rebuild does not have, moved the jump intervals' first moments
away from the truth (11% more first-moment error on the jumping roll rate of the analytic drive
with sin roll pulses at 100 Hz; +0.4% attitude error against the quadratic rebuild there, +0.6%
vertical at 10 Hz).  The quadratic alone on the jumping axis removes that loss at 100 Hz but
leaves up to 0.6% at 10-50 Hz and 0.05% at 200 Hz: a jump in one rate comes with kinks in the
others at the same instant (a roll-rate jump turns the specific force), and the quadratic
rebuild's errors in the coupled rates there partly cancel its error in the jumping one, so that
rebuilding them better (the two-piece models, 6 to 3000 times smaller first-moment errors there)
loses that cancellation.  With all six rates rebuilt by the quadratic in the jump's run, the
analytic drive with jumps (10 minutes) is at 10 and 100 Hz below the quadratic rebuild in every
error (by 0.01% to 0.36%), at 200 Hz within 0.001%, at 50 Hz within 0.016% and at 20 Hz within
0.16%.  That remainder is not at the jumps: with the intervals around every breakpoint of the
drive (known, not detected) given the quadratic it is still 0.07% at 20 Hz, 0.014% at 50 Hz and
0.001% at 200 Hz.  It is the quadratic rebuild's own error on the smooth intervals between the
jumps, which the quartic removes and which at the worst epoch partly cancels the jumps' error or
adds to it, depending on the record: rebuilding the smooth intervals as 2 adaptive - quadratic
(the quadratic's error mirrored) doubles the difference from the quadratic rebuild in every
error at 20 to 200 Hz (ratio 1.92 to 2.01 wherever the difference is above the rounding
allowance), and on the first 100 to 400 s of the 20 Hz record every error is below the quadratic
rebuild's.  No rebuild more accurate than the quadratic between the jumps can be held to the
quadratic rebuild's worst error exactly.  Jump runs longer than 6 + 2 intervals (two jumps
within a few intervals) are not found and keep the flux-form fallback (24 of 252 jumps at 20 Hz,
4 at 100 Hz): about half of the 20 Hz remainder.  Over the hour of
``benchmarks/integrator_convergence.py`` (``analytic_jumps``, flown by verify in row groups) the
largest excess over the quadratic rebuild is 0.47% at 10 Hz, 0.075% at 50 Hz, 0.0034% at 100 Hz
and at most 0.0003% at 200 and 400 Hz (the previous version: 0.89%, 0.072%, 0.069%, 0.009%,
0.10%); with the intervals around every breakpoint given the quadratic it would be 0.33%,
0.004%, 0.002%: at 50 Hz the jumps that are not found make nearly all of it.

**The body integrals.**  The rotation vector of the body relative to the interval's start obeys
Bortz's equation; it is solved at 5 Gauss-Legendre nodes by Picard passes on its
non-commutative part (the commutative part, the integral of the rate, is exact), and the rotated
force is summed at the same nodes.  The increments are honoured to rounding.

**Measured** (worst epoch of ``imusim verify``, the ideal IMU flown back; the table over
10-400 Hz is printed by ``benchmarks/integrator_convergence.py``).  At 100 Hz over the analytic
hour of ``tests/analytic_drive.py`` (sin^4 acceleration and yaw-rate pulses, hills, roll; all
rates C^3): 1.3e-8 m horizontal, 2.2e-8 m vertical, 3.7e-11 m/s, 4.0e-15 rad, where the
quadratic rebuild alone gives 1.2e-4 m, 1.0e-5 m, 2.2e-7 m/s, 2.4e-11 rad.  drive_1h 1.1e-8 /
1.1e-8 / 1.8e-11 / 2.2e-15, car 6.7e-9 / 2.8e-9 / 1.0e-12 / 1.5e-14, aircraft 1.8e-8 / 3.7e-9 /
2.0e-11 / 4.2e-15.  At 10 Hz: analytic 1.2e-2 / 3.9e-3 / 1.4e-5 / 1.7e-9 (quadratic 1.2 /
0.11 / 2.2e-3 / 2.4e-7), car 4.0e-7 / 9.4e-8 / 1.2e-9 / 8.9e-13 (1.4e-5 / 3.3e-5 / 3.7e-7 /
1.1e-11), aircraft 2.4e-3 / 1.3e-4 / 3.0e-6 / 5.0e-10 (4.9e-2 / 2.3e-4 / 5.8e-5 / 1.2e-8).
The quadratic rebuild converges like T^4; the adaptive one like T^5 to T^7 down to the float64
floor, which it reaches at 100 Hz.  The rate rebuilt by each path, largest error over its
intervals relative to the largest rate (w; f), on the analytic drive (10 minutes) at 100 Hz:
centred quartic 3e-9; 2e-11 (99.5%; 97.9% of the intervals), kink runs 6e-10; 7e-12 (0.5%;
0.2%), fallback 3e-9; 1e-11 (0.1%; 1.9%); at 10 Hz 5e-5; 1e-6 (95%), 3e-7; 1e-7 (1.1%; 1.3%)
and 2e-5; 5e-7 (3.5%; 3.0%).  On rates with C^2 kinks every 3 s (100 Hz) the kink runs reach
1e-8; 7e-12 and the fallback 6e-8; 7e-11, the quadratic 3e-7; 6e-10 there.

The navigation core does not integrate the navigation-frame rotation step by step.  The seed's
EOM (see :func:`navigation_rhs`) are the same equations as

    d^2 r^i / dt^2 = T_b^i f^b + G^i(r),       T_b^n = T_e^n(lat, lon) T_i^e(t) T_b^i,

where i is the inertial frame that coincides with the Earth-fixed frame e at t = 0 and the
gravitation G = g - omega_ie x (omega_ie x r) is the seed's normal gravity with the centrifugal
part removed.  Earth rate, transport rate and Coriolis are then exact (they are the change of
coordinates back to NED), the fast body part (T_b^i and the specific-force integrals) is
vectorized over all intervals, and the body attitude is a cumulative quaternion product done as
a log-depth scan.  Only gravity couples the samples; it varies slowly, so each window of epochs
is solved by a Picard iteration that converges to rounding in a few vectorized passes.  The
inertial position and velocity are carried, and their running sums taken, in extended precision
where numpy has it (:data:`_CARRY`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import earth, naverror
from . import quaternion as quat

#: Length of a gravity window [s]; the Picard contraction per pass is ~ (2 g / R) W^2 / 2.
_WINDOW_S = 40.0


@dataclass
class NavState:
    """Navigation solution at epochs: geodetic position, NED velocity, attitude q_b^n."""

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    v_ned: np.ndarray
    q: np.ndarray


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


# -- body front ends ------------------------------------------------------------------------------
# The reference front end works on component-major arrays (3, ...): its cross products and
# polynomial evaluations are then operations on contiguous rows, three times faster.

#: Kink threshold: a quartic passes where it predicts the two samples it was not fitted to at
#: least 1 / _KAPPA times better than the interval's quadratic does; the two sides of a kink
#: run's model must meet at the kink to _KAPPA of their gap across the interval.
_KAPPA = 0.05
#: A kink run's model is taken where it explains the run's increments 1 / _KAPPA_RUN = 400
#: times better than either side alone.  1 / _KAPPA (20) let through models that put a C^2
#: kink one interval off, which the increments barely tell apart when the sides' quartics
#: carried over the run miss by more than that (car.yaml at 20 Hz: a misfit ratio of 0.03,
#: an interval the quadratic rebuilds exactly rebuilt 1e-3 m/s^2 wrong, the run's horizontal
#: error 16% above the quadratic rebuild's).  The runs that the stricter test rejects go to the
#: fallback (flux form), which loses nothing on the cases measured (the module's description).
_KAPPA_RUN = _KAPPA**2
#: Rate jumps: a kink run whose model fails and whose two sides come no closer anywhere in the
#: run than this fraction of their gap across the interval holds a jump, not a kink.  The sides
#: of a kink cross: their least gap ratio is below 0.3 in every rejected run of car and
#: aircraft at 10 and 20 Hz and of the analytic drive, smooth (25, 100 Hz) and kinked (20, 50,
#: 100 Hz), none of which has a run taken for a jump.  Those of a jump J differ by about J
#: everywhere: the ratio is 0.9 to 1 at 100 and 200 Hz, at 20 Hz as well but for 15 of 222 runs
#: (0.2 to 0.9, a jump next to a steep slope), above one half wherever J exceeds about three
#: times the change of the sides' difference over the interval.
_JUMP_GAP = 0.5


def _cross3(a, b):
    """Cross product over axis 0 of component-major arrays (3, ...)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a[1] * b[2], a[2] * b[1], out=out[0])
    np.subtract(a[2] * b[0], a[0] * b[2], out=out[1])
    np.subtract(a[0] * b[1], a[1] * b[0], out=out[2])
    return out


def _F3(u):  # antiderivative of phi3 = u (1 - u) (1 - 2u)
    return u * u * (0.5 - u + 0.5 * u * u)


def _F4(u):  # antiderivative of phi4 = u (1 - u) (u - u^2 - 1/5)
    return u * u * (-0.1 + u * (0.4 + u * (-0.5 + 0.2 * u)))


def _phi3(u):
    return u * (1.0 - u) * (1.0 - 2.0 * u)


def _phi4(u):
    return u * (1.0 - u) * (u - u * u - 0.2)


def _quartic_fit(q, T, stencil):
    """The quartic q + b phi3 + c phi4 of one stencil, and whether it passes the kink test.

    ``q`` = (c0, c1, c2) is the interval's quadratic in u; phi3 and phi4 vanish at u = 0 and 1
    and integrate to zero over [0, 1], so the quartic keeps the interval's own two samples and
    increment.  ``stencil`` = (I1, a1, b1, I2, a2, b2, x1, z1, x2, z2): two neighbouring
    increments I over [a, b] (in u) fix b and c; the samples x at u = z, which neither fit uses,
    test it (see the module's description).  NaN in the stencil (no neighbour) fails the test.
    Returns b, c, whether it passes, and the quartic's and the quadratic's misses of the
    samples.
    """
    c0, c1, c2 = q
    I1, a1, b1, I2, a2, b2, x1, z1, x2, z2 = stencil

    def FQ(u):
        return u * (c0 + u * (0.5 * c1 + u * c2 / 3.0))

    with np.errstate(invalid="ignore"):
        m11, m12 = _F3(b1) - _F3(a1), _F4(b1) - _F4(a1)
        m21, m22 = _F3(b2) - _F3(a2), _F4(b2) - _F4(a2)
        r1 = I1 / T - (FQ(b1) - FQ(a1))
        r2 = I2 / T - (FQ(b2) - FQ(a2))
        det = m11 * m22 - m12 * m21
        b = (m22 * r1 - m12 * r2) / det
        c = (m11 * r2 - m21 * r1) / det
        e2 = (c0 + z1 * (c1 + z1 * c2) - x1, c0 + z2 * (c1 + z2 * c2) - x2)
        e4 = np.maximum(
            np.abs(e2[0] + b * _phi3(z1) + c * _phi4(z1)),
            np.abs(e2[1] + b * _phi3(z2) + c * _phi4(z2)),
        )
        e2 = np.maximum(np.abs(e2[0]), np.abs(e2[1]))
        ok = e4 <= _KAPPA * e2
    return b, c, ok, e4, e2


def _affine(coef, offset, scale):
    """Coefficients (5, s) of p(offset + scale u) from those (5, s) of p(u)."""
    out = np.zeros_like(coef)
    for i in range(5):
        for j in range(i + 1):
            out[j] += coef[i] * _BINOM[i, j] * offset ** (i - j) * scale**j
    return out


_BINOM = np.array([[math.comb(i, j) for j in range(5)] for i in range(5)], dtype=float)
#: Rates that the quadratic fits to this fraction of their size are clean whatever the
#: quartic's test says (constant rates: the test compares rounding with rounding).
_FLOOR = 1e-11
#: Context of the kink model [intervals]: a run of at most _RUN intervals that fail the test,
#: with one more on each side, and the clean intervals beyond it whose quartics it extends.
_RUN = 6
_CONTEXT = _RUN + 4
#: Kink positions tried per interval of a run.
_TAU = np.linspace(0.0, 1.0, 33)
#: The quadratic rebuild alone everywhere (what the reference integrator did before the
#: quartics; kept for comparisons in the tests and the benchmark).
_QUADRATIC_ONLY = False


def _antiderivative(coef):
    """Coefficients (6, ...) of the antiderivative that vanishes at u = 0."""
    return np.concatenate([np.zeros_like(coef[:1]), coef / np.arange(1.0, 6.0)[:, None]], 0)


def _polyval(coef, u):
    """p(u) for coefficients (d, s) and u (s,) or (s, m)."""
    u = np.asarray(u, dtype=float)
    idx = (...,) + (None,) * (u.ndim - 1)
    out = np.zeros(np.broadcast_shapes(coef.shape[1:] + (1,) * (u.ndim - 1), u.shape))
    for c in coef[::-1]:
        out = out * u + c[idx]
    return out


def _moment(coef, a, b):
    """int_a^b (1 - u) p(u) du for coefficients (5, s) and bounds (s,)."""
    out = np.zeros(np.broadcast_shapes(coef.shape[1:], np.shape(a), np.shape(b)))
    for i, c in enumerate(coef):
        out += c * (
            (b ** (i + 1) - a ** (i + 1)) / (i + 1) - (b ** (i + 2) - a ** (i + 2)) / (i + 2)
        )
    return out


def _kink_runs(bad, n):
    """Runs [a, b) of intervals to rebuild around kinks, per axis, from the test failures.

    ``bad`` (3, n + 2 C) flags the intervals -C .. n + C - 1 whose quartic failed; each run
    is a stretch of failures widened by one interval on each side (a failure next to a kink can
    pass the test when the kink lies at the far edge of its stencil), at most _RUN + 2 long,
    meeting the block's n intervals and with clean intervals on both sides inside the context.
    Returns axis, a, length (block indices).
    """
    C = _CONTEXT
    wide = bad.copy()
    wide[:, 1:] |= bad[:, :-1]
    wide[:, :-1] |= bad[:, 1:]
    pad = np.zeros((3, 1), bool)
    edge = np.diff(np.concatenate([pad, wide, pad], axis=1).astype(np.int8), axis=1)
    ax, a = np.nonzero(edge == 1)
    _, b = np.nonzero(edge == -1)  # runs are ordered alike, axis by axis
    a, b = a - C, b - C  # block indices: [a, b) is the run
    keep = (b - a <= _RUN + 2) & (a - 1 >= -C) & (b < n + C) & (b > 0) & (a < n)
    return ax[keep], a[keep], (b - a)[keep]


def _kink_misfit(PL, PR, m, ends):
    """The mean misfit of a kink interval as a polynomial in the kink position u: its rate is
    the left model before u, the right one after (antiderivatives PL, PR (6, s)), pulled onto
    its samples (``ends`` = the sum of the two pulls).  Returns K, D with misfit(u) = K - D(u).
    """
    return m - PR.sum(0) - 0.5 * ends, PL - PR


def _rebuild_runs(x, X, t, coef, runs, n):
    """The two-piece rate model of each kink run (see :func:`_rate_polynomials`).

    Returns the interval polynomials (axis, interval, coef (5, s)) and the kink intervals'
    pieces (axis, interval, tau, left (5, s), right (5, s)) of the runs whose model holds, and
    the flags (n,) of the block's intervals 0 .. n - 1 that lie in a run holding a rate jump.
    """
    C, off = _CONTEXT, _CONTEXT + 2  # the end sample of block interval i is column i + off
    polys, pieces = [], []
    jumps = np.zeros(n, bool)
    ax_all, a_all, L_all = runs
    div = np.arange(1.0, 6.0)[None, :, None]
    for L in np.unique(L_all):
        sel = np.nonzero(L_all == L)[0]
        ax, a = ax_all[sel], a_all[sel]
        s = ax.size
        j = a[None, :] + np.arange(L)[:, None]  # (L, s) the run's intervals
        t0, Tj = t[j + off - 1], t[j + off] - t[j + off - 1]
        # The clean intervals on either side, and their quartics carried over the run.
        models = []
        for src in (a - 1, a + L):
            c_src = coef[ax, :, src + C].T  # (5, s)
            t_src, T_src = t[src + off - 1], t[src + off] - t[src + off - 1]
            models.append(
                np.stack([_affine(c_src, (t0[o] - t_src) / T_src, Tj[o] / T_src) for o in range(L)])
            )
        pl, pr = models  # (L, 5, s)
        xs, xe, m = x[ax, j + off - 1], x[ax, j + off], X[ax, j + off] / Tj  # (L, s)
        l0, l1 = xs - pl[:, 0], xe - pr.sum(1)  # the pulls onto the samples at u = 0 and 1
        PL = np.concatenate([np.zeros_like(pl[:, :1]), pl / div], 1)
        PR = np.concatenate([np.zeros_like(pr[:, :1]), pr / div], 1)
        # Each interval taken wholly on one side, pulled onto its samples: its mean misfit.
        dl = m - PL.sum(1) - 0.5 * (l0 + xe - pl.sum(1))
        dr = m - PR.sum(1) - 0.5 * (xs - pr[:, 0] + l1)
        # A kink in interval o at tau: the intervals before it on the left, after it on the
        # right; the best (o, tau) on a grid, for the least summed misfit.
        grid = np.broadcast_to(_TAU, (s, _TAU.size))
        best, at, tau = np.full(s, np.inf), np.zeros(s, int), np.zeros(s)
        closest, apart = np.full(s, np.inf), np.full(s, np.inf)  # the sides' least gap, / sep
        for o in range(L):
            K, D = _kink_misfit(PL[o], PR[o], m[o], l0[o] + l1[o])
            d = np.abs(K[:, None] - _polyval(D, grid))
            # A kink, not a jump: the two sides must meet at tau, at an epoch too (exempting
            # the epochs let two-piece models of rate jumps through: 1.6 times the quadratic
            # rebuild's vertical error at 50 Hz on the analytic drive with jumping roll rates).
            diff = pl[o] - pr[o]
            gap = np.abs(_polyval(diff, grid))
            sep = np.maximum(np.abs(diff[0]), np.abs(diff.sum(0)))[:, None]
            d = np.where(gap <= _KAPPA * sep, d, np.inf)
            closest = np.fmin(closest, gap.min(1))
            with np.errstate(invalid="ignore", divide="ignore"):
                apart = np.fmin(apart, (gap / sep).min(1))
            k = np.argmin(d, axis=1)
            total = np.abs(dl[:o]).sum(0) + np.abs(dr[o + 1 :]).sum(0) + d[np.arange(s), k]
            better = total < best
            best = np.where(better, total, best)
            at = np.where(better, o, at)
            tau = np.where(better, _TAU[k], tau)
        # The model holds where it explains the run 1 / _KAPPA_RUN times better than either
        # side carried over all of it.
        good = best <= _KAPPA_RUN * np.minimum(np.abs(dl).sum(0), np.abs(dr).sum(0))
        cols = np.arange(s)
        plk, prk = pl[at, :, cols].T, pr[at, :, cols].T  # (5, s): the kink interval's models
        K, D = _kink_misfit(PL[at, :, cols].T, PR[at, :, cols].T, m[at, cols],
                            l0[at, cols] + l1[at, cols])  # fmt: skip
        # The kink time: the root of the kink interval's misfit next to the grid's best, to
        # 1e-6 of the interval.
        lo, hi = np.maximum(tau - 1.0 / 32.0, 0.0), np.minimum(tau + 1.0 / 32.0, 1.0)
        glo = K - _polyval(D, lo)
        root = np.sign(glo) * np.sign(K - _polyval(D, hi)) <= 0
        for _ in range(16):
            mid = 0.5 * (lo + hi)
            gm = K - _polyval(D, mid)
            same = np.sign(gm) == np.sign(glo)
            lo, glo, hi = np.where(same, mid, lo), np.where(same, gm, glo), np.where(same, hi, mid)
        refined = 0.5 * (lo + hi)
        diff = plk - prk
        gap = np.abs(_polyval(diff, refined))
        sep = np.maximum(np.abs(diff[0]), np.abs(diff.sum(0)))
        tau = np.where(root & (gap <= _KAPPA * sep), refined, tau)
        delta = K - _polyval(D, tau)
        # A jump: the sides stay apart across the whole run, by more than the rate's rounding.
        size = np.maximum(np.abs(xs).max(0), np.abs(xe).max(0))
        jump = ~good & (apart > _JUMP_GAP) & (closest > _FLOOR * size)
        inside = j[:, jump]
        jumps[inside[(inside >= 0) & (inside < n)]] = True
        for o in range(L):
            inside = good & (j[o] >= 0) & (j[o] < n)
            side = inside & (o != at)
            if side.any():
                p = np.where(o < at, pl[o], pr[o])[:, side]
                q = _corrections(p, xs[o, side], xe[o, side], m[o, side])
                polys.append((ax[side], j[o, side], p + q))
            k = inside & (o == at)
            if k.any():
                q = np.zeros((5, k.sum()))
                q[0] = l0[o, k]
                q[1] = l1[o, k] - l0[o, k] + 6.0 * delta[k]
                q[2] = -6.0 * delta[k]
                pieces.append((ax[k], j[o, k], tau[k], plk[:, k] + q, prk[:, k] + q))
    return polys, pieces, jumps


def _corrections(p, xs, xe, m):
    """Coefficients (5, s) that pull polynomials p onto both samples and the interval's mean:
    (xs - p(0)) (1 - u) + (xe - p(1)) u + delta 6 u (1 - u)."""
    s = xs.shape[-1]
    l0 = xs - _polyval(p, np.zeros(s))
    l1 = xe - _polyval(p, np.ones(s))
    delta = m - _polyval(_antiderivative(p), np.ones(s)) - 0.5 * (l0 + l1)
    out = np.zeros_like(p)
    out[0] = l0
    out[1] = l1 - l0 + 6.0 * delta
    out[2] = -6.0 * delta
    return out


def _quadratic(x, X, t):
    """The quadratic rebuild (coefficients (3, 5, n), u^3 and u^4 zero) of the block's
    intervals: the two samples and the mean; arguments as for :func:`_rate_polynomials`."""
    i = np.arange(len(t) - 2 * _CONTEXT - 3) + _CONTEXT + 2
    T = t[i] - t[i - 1]
    xa, xb = x[:, i - 1], x[:, i]
    alpha = 6.0 * (X[:, i] / T - 0.5 * (xa + xb))
    z = np.zeros_like(alpha)
    return np.stack([xa, xb - xa + alpha, -alpha, z, z], axis=1)


def _rate_polynomials(x, X, t):
    """Per-interval rate polynomials in u = (tau - t_{k-1}) / T of one rate, with the kink
    intervals' two pieces.

    Parameters
    ----------
    x : ndarray (3, n + 2 C + 3)
        Rate samples at the epochs from C + 2 before the block's first interval's end to C + 1
        after its last one's (C = :data:`_CONTEXT`; NaN beyond the record).
    X : ndarray (3, n + 2 C + 3)
        The increment ending at each of those epochs (NaN where there is none).
    t : ndarray (n + 2 C + 3,)
        The epochs [s] (NaN beyond the record).

    Returns
    -------
    coef : ndarray (3, 5, n)
        Coefficients of u^0 .. u^4 per axis and interval.
    pieces : tuple or None
        (axis, interval, tau, left, right) of the intervals that hold a kink: the rate is the
        polynomial ``left`` (5, s) before u = tau and ``right`` after it.
    jumps : ndarray (n,) of bool
        The intervals of the kink runs that hold a rate jump on some axis (see
        :func:`_reference_body`).
    """
    C = _CONTEXT
    n = len(t) - 2 * C - 3
    lengths = np.concatenate([[np.nan], np.diff(t)])
    # The centred quartic of the intervals -C .. n + C - 1 (column i + C + 2 holds the end of
    # interval i).
    i = np.arange(-C, n + C) + C + 2
    T = lengths[i]
    xa, xb = x[:, i - 1], x[:, i]
    alpha = 6.0 * (X[:, i] / T - 0.5 * (xa + xb))  # the quadratic: both samples, the mean
    q = (xa, xb - xa + alpha, -alpha)
    lp = -lengths[i - 1] / T  # u at the previous interval's start
    ln = 1.0 + lengths[i + 1] / T  # u at the next interval's end
    stencil = (X[:, i - 1], lp, 0.0, X[:, i + 1], 1.0, ln, x[:, i - 2], lp, x[:, i + 1], ln)
    if _QUADRATIC_ONLY:
        return _quadratic(x, X, t), None, np.zeros(n, bool)
    b, c, ok, _, e2 = _quartic_fit(q, T, stencil)
    # Rates the quadratic fits to rounding (constant ones) are clean whatever the test says.
    scale = np.max(np.maximum(np.abs(xa), np.abs(xb)), axis=0)
    clean = ok | (e2 <= _FLOOR * scale)
    # Where the quartic fails, its odd part comes from the flux form: b = 60 (G_k - G_{k-1}) /
    # T^2 with G_k = T_k T_{k+1} ((T_{k+1} m_k + T_k m_{k+1}) / (T_k + T_{k+1}) - x_k) / 120 at
    # the epochs, the disagreement between the sample and the neighbouring increments (this is
    # the centred quartic's b on a uniform grid).  The fluxes telescope: whatever they are near
    # a kink, the intervals' first moments, which drive the attitude and position errors, add up
    # right away from it.  The even part, which moves no first moment, is dropped there.
    mean = X / lengths
    e = np.arange(-C - 1, n + C) + C + 2  # the epochs ending intervals -C - 1 .. n + C - 1
    Tl, Tr = lengths[e], lengths[e + 1]
    with np.errstate(invalid="ignore"):
        G = Tl * Tr * ((Tr * mean[:, e] + Tl * mean[:, e + 1]) / (Tl + Tr) - x[:, e]) / 120.0
        flux_b = 60.0 * (G[:, 1:] - G[:, :-1]) / T**2
    b = np.where(ok, b, np.where(np.isnan(flux_b), 0.0, flux_b))
    c = np.where(ok, c, 0.0)  # NaN where the test failed for want of neighbours
    c0, c1, c2 = q
    coef = np.stack([c0, c1 + b - 0.2 * c, c2 - 3.0 * b + 1.2 * c, 2.0 * (b - c), c], axis=1)
    coef = np.where(np.isnan(coef), 0.0, coef)
    runs = _kink_runs(~clean, n)
    out = coef[:, :, C : C + n].copy()
    pieces, jumps = None, np.zeros(n, bool)
    if runs[0].size:
        polys, found, jumps = _rebuild_runs(x, X, t, coef, runs, n)
        for ax, k, p in polys:
            out[ax, :, k] = p.T
        if found:
            pieces = tuple(np.concatenate(z, axis=-1) for z in zip(*found, strict=True))
    return out, pieces, jumps


def _without(pieces, drop):
    """The kink pieces of the intervals not flagged in ``drop`` (n,), or None."""
    if pieces is None:
        return None
    keep = ~drop[pieces[1]]
    return tuple(z[..., keep] for z in pieces) if keep.any() else None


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


# -- navigation core ------------------------------------------------------------------------------
def _rz(angle, v):
    """Rotate vectors v (n, 3) about z by angle (n,) [rad] (active)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]], -1)


def _gravitation_i(r_i, t, gravity_constant):
    """Gravitation G^i = C_e^i (g^e - omega^2 [x, y, 0]) at inertial positions [m/s^2]."""
    wt = earth.OMEGA_IE * t
    r_e = _rz(-wt, r_i)
    lat, lon, alt = earth.ecef_to_geodetic(r_e)
    gamma = earth.normal_gravity(lat, alt, gravity_constant)
    cl = np.cos(lat)
    w2 = earth.OMEGA_IE**2
    G_e = np.stack(
        [
            -gamma * cl * np.cos(lon) - w2 * r_e[:, 0],
            -gamma * cl * np.sin(lon) - w2 * r_e[:, 1],
            -gamma * np.sin(lat),
        ],
        -1,
    )
    return _rz(wt, G_e)


def _stencil_weights():
    """4-point Lagrange weights for int_0^1 G and int_0^1 (1 - x) G over one interval.

    Keyed by the offset of the first stencil point relative to the interval's start epoch
    (-1: centred, 0: at a window's start, -2: at its end).
    """
    out = {}
    for off in (-1, 0, -2):
        nodes = np.arange(off, off + 4, dtype=float)
        w1, w2 = [], []
        for j in range(4):
            others = np.delete(nodes, j)
            basis = np.polynomial.polynomial.polyfromroots(others) / np.prod(nodes[j] - others)
            i1 = np.polynomial.polynomial.polyint(basis)
            w1.append(np.polynomial.polynomial.polyval(1.0, i1))
            mom = np.polynomial.polynomial.polymul([1.0, -1.0], basis)
            w2.append(np.polynomial.polynomial.polyval(1.0, np.polynomial.polynomial.polyint(mom)))
        out[off] = (np.array(w1), np.array(w2))
    return out


_WEIGHTS = _stencil_weights()


def _gravity_quadrature(G, T):
    """Per-interval int G dt and int (t_k - s) G(s) ds from epoch samples G (m + 1, 3)."""
    m = len(G) - 1
    if m < 3:
        # Too short for a cubic: the trapezoid and its moment.
        I1 = 0.5 * T[:, None] * (G[:-1] + G[1:])
        I2 = T[:, None] ** 2 * (G[:-1] / 3.0 + G[1:] / 6.0)
        return I1, I2
    I1 = np.empty((m, 3))
    I2 = np.empty((m, 3))
    k = np.arange(m)  # interval k spans epochs k and k + 1
    off = np.full(m, -1)
    off[0] = 0
    off[-1] = -2
    for o, (w1, w2) in _WEIGHTS.items():
        sel = k[off == o]
        if sel.size == 0:
            continue
        idx = sel[:, None] + o + np.arange(4)[None, :]
        Gs = G[idx]  # (s, 4, 3)
        I1[sel] = T[sel, None] * np.einsum("j,sjc->sc", w1, Gs)
        I2[sel] = T[sel, None] ** 2 * np.einsum("j,sjc->sc", w2, Gs)
    return I1, I2


def _inertial_state(lat0, lon0, alt0, v0_ned, q0):
    """Position and velocity in the inertial frame i (= e at t = 0), and the attitude q_b^i.

    Position and velocity are in the carried precision (:data:`_CARRY`).
    """
    C_en0 = earth.dcm_ecef_to_ned(lat0, lon0)
    q_bi = quat.normalize(quat.multiply(quat.from_dcm(C_en0.T), q0))
    r0 = earth.geodetic_to_ecef(_CARRY(lat0), _CARRY(lon0), _CARRY(alt0))
    v0 = C_en0.T.astype(_CARRY) @ np.asarray(v0_ned, _CARRY) + np.cross(_OMEGA.astype(_CARRY), r0)
    return r0, v0, q_bi


_OMEGA = np.array([0.0, 0.0, earth.OMEGA_IE])
#: Precision of the carried inertial position and velocity and of their running sums: the x87
#: extended type where numpy has one (else float64).  In float64 a position of 6.4e6 m carries
#: rounding of up to 4.7e-10 m at every window join and in the initial conversion from geodetic
#: coordinates; its vertical part feeds the free-inertial height instability (e-folding in
#: 570 s), which grows it 280-fold over an hour, to ~2e-7 m.  Only the carried state and the
#: sums are extended; everything vectorized over samples stays float64.
_CARRY = np.longdouble


def _propagate(t, dq, U, P, r0, v0, q_bi0, gravity_constant):
    """Inertial position, velocity and body attitude at epochs t from the state at t[0].

    dq, U, P are the body increments of the intervals between the epochs (len(t) - 1 rows).
    r0, v0 (and the returned last position and velocity) are in the carried precision; the
    arrays returned are float64.
    """
    n = len(t)
    wt = earth.OMEGA_IE * t
    q_bi = quat.normalize(quat.cumulative_product(np.vstack([q_bi0[None, :], dq])))
    # Specific-force integrals in the inertial frame.
    Ui = quat.rotate(q_bi[:-1], U)
    Pi = quat.rotate(q_bi[:-1], P)
    T = np.diff(t)
    r = np.empty((n, 3))
    v = np.empty((n, 3))
    r[0], v[0] = r0, v0
    r_k, v_k = np.asarray(r0, _CARRY), np.asarray(v0, _CARRY)
    win = max(8, int(round(_WINDOW_S / max(np.median(T), 1e-9)))) if n > 1 else 1
    k0 = 0
    while k0 < n - 1:
        k1 = min(k0 + win, n - 1)
        if n - 1 - k1 < 4:
            k1 = n - 1
        sl = slice(k0, k1 + 1)
        Tw = T[k0:k1, None].astype(_CARRY)
        tw = t[sl]
        # First guess: gravity fixed to the Earth at the window's start, rotating with it.
        G_e0 = _rz(
            -wt[k0 : k0 + 1], _gravitation_i(r[k0 : k0 + 1], t[k0 : k0 + 1], gravity_constant)
        )
        G = _rz(wt[sl], np.repeat(G_e0, k1 - k0 + 1, axis=0))
        disp = None
        for _ in range(40):
            I1, I2 = _gravity_quadrature(G, T[k0:k1])
            # Velocity change and displacement from the window's start, summed in the carried
            # precision.
            dvel = np.cumsum((Ui[k0:k1] + I1).astype(_CARRY), axis=0)
            vel_prev = np.vstack([np.zeros((1, 3), _CARRY), dvel[:-1]])
            step = (v_k + vel_prev) * Tw + (Pi[k0:k1] + I2)
            new = np.cumsum(step, axis=0)
            change = np.inf if disp is None else float(np.max(np.abs(new - disp)))
            disp = new
            if change < 1e-9:
                break
            r[k0 + 1 : k1 + 1] = r_k + disp
            G = _gravitation_i(r[sl], tw, gravity_constant)
        r[k0 + 1 : k1 + 1] = r_k + disp
        v[k0 + 1 : k1 + 1] = v_k + dvel
        r_k, v_k = r_k + disp[-1], v_k + dvel[-1]
        k0 = k1
    return r, v, q_bi, r_k, v_k


def _nav_state(t, r, v, q_bi):
    """Geodetic position, NED velocity and q_b^n from the inertial solution."""
    n = len(t)
    wt = earth.OMEGA_IE * t
    r_e = _rz(-wt, r)
    v_e = _rz(-wt, v) - quat.cross(_OMEGA, r_e)
    lat, lon, alt = earth.ecef_to_geodetic(r_e)
    C_en = earth.dcm_ecef_to_ned(lat, lon)
    v_ned = np.einsum("nij,nj->ni", C_en, v_e)
    q_ei = np.zeros((n, 4))  # C_i^e = R_z(-omega t)
    q_ei[:, 0] = np.cos(0.5 * wt)
    q_ei[:, 3] = -np.sin(0.5 * wt)
    q_en = quat.from_dcm(C_en)
    q = quat.multiply(q_en, quat.multiply(q_ei, q_bi))
    return NavState(t, lat, lon, alt, v_ned, quat.canonical(quat.normalize(q)))


def _initial(truth_row):
    lat0, lon0, alt0 = (float(truth_row[k]) for k in ("lat", "lon", "alt"))
    v0 = np.array([float(truth_row[k]) for k in ("v_n", "v_e", "v_d")])
    q0 = np.array([float(truth_row[k]) for k in ("q_w", "q_x", "q_y", "q_z")])
    return lat0, lon0, alt0, v0, q0


def _rows(chunk):
    """(t, f, w, dv, dtheta) of one window of imu columns; the vectors component-major (3, n)."""
    return (np.asarray(chunk["t"], dtype=float),) + tuple(
        np.stack([np.asarray(chunk[f"{p}_{a}"], dtype=float) for a in "xyz"])
        for p in ("f", "w", "dv", "dtheta")
    )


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


def _nonempty(chunks):
    for chunk in chunks:
        rows = _rows(chunk)
        if rows[0].size:
            yield rows


def _join(parts):
    return tuple(np.concatenate(z, axis=-1) for z in zip(*parts, strict=True))


def _first_rows(windows, m):
    """The first m rows of consecutive windows (fewer if they hold fewer)."""
    parts, have = [], 0
    for rows in windows:
        if have >= m:
            break
        parts.append(tuple(x[..., : m - have] for x in rows))
        have += len(parts[-1][0])
    return _join(parts) if parts else None


def _last_rows(windows, m):
    """The last m rows of consecutive windows (fewer if they hold fewer)."""
    parts, have = [], 0
    for rows in reversed(windows):
        if have >= m:
            break
        parts.insert(0, tuple(x[..., max(0, len(rows[0]) - (m - have)) :] for x in rows))
        have += len(parts[0][0])
    return _join(parts)


def integrate_stream(chunks, initial, gravity_constant=None, method="reference", substeps=None):
    """Integrate an IMU record that arrives in consecutive windows, with bounded memory.

    Parameters
    ----------
    chunks : iterable of mappings
        Consecutive windows of the CONVENTIONS imu columns (``t, f_*, w_*, dv_*, dtheta_*``),
        the first starting at the record's first epoch (e.g. a dataset's row groups).
    initial : mapping
        A truth row: the state at the first epoch.
    gravity_constant : float, optional
        Constant gravity [m/s^2] if the dataset was made with one.
    method : {"reference", "strapdown"}
        :func:`integrate` or :func:`strapdown`.
    substeps : None
        Ignored; kept so that older calls still work (the reference integrator used to take
        RK4 steps per interval).

    Yields
    ------
    NavState
        The solution at each window's epochs.  The windows join seamlessly: the state and the
        last rows of a window carry into the next one, and the reference integrator reads
        ``_AHEAD`` (11) rows ahead before it integrates a window, so every interval is rebuilt
        from the same rows wherever the record is cut.  At most two windows are held at a time
        (more only while windows shorter than 11 rows follow each other).
    """
    if method not in ("reference", "strapdown"):
        raise ValueError(f"method must be 'reference' or 'strapdown', got {method!r}")
    lat0, lon0, alt0, v0, q0 = _initial(initial)
    state = _inertial_state(lat0, lon0, alt0, v0, q0)
    ahead = _AHEAD if method == "reference" else 0
    source = _nonempty(chunks)
    queue = []  # windows read and not yet integrated; queue[0] is the next one
    ended = False
    hist = None  # the record's last rows before queue[0]
    read = 0  # the record's rows before queue[0]
    while True:
        while not ended and (not queue or sum(len(q[0]) for q in queue[1:]) < ahead):
            rows = next(source, None)
            ended = rows is None
            if not ended:
                queue.append(rows)
        if not queue:
            return
        cur = queue.pop(0)
        seen = [cur] if hist is None else [hist, cur]
        h = 0 if hist is None else len(hist[0])
        nxt = _first_rows(queue, ahead) if ahead else None
        rows = _join(seen + ([nxt] if nxt is not None else []))
        end = h + len(cur[0])  # rows[:end] are the record's rows so far
        first = max(h, 1)  # the intervals end at rows first .. end - 1 (row 0 ends none)
        t = rows[0]
        if method == "reference":
            dq, U, P = _reference_body(rows, first, end - first, 0 if read == h else None)
        else:
            prev = (rows[4][:, first - 1], rows[3][:, first - 1]) if read else (None, None)
            dq, U, P = _increment_body(
                np.diff(t[first - 1 : end]),
                rows[4][:, first:end].T,
                rows[3][:, first:end].T,
                *prev,
                first=read < 2,
            )
        tt = t[first - 1 : end]
        r, v, q_bi, r_end, v_end = _propagate(tt, dq, U, P, *state, gravity_constant)
        nav = _nav_state(tt, r, v, q_bi)
        if h:
            nav = NavState(*(x[1:] for x in (nav.t, nav.lat, nav.lon, nav.alt, nav.v_ned, nav.q)))
        state = (r_end, v_end, q_bi[-1])
        hist = _last_rows(seen, _BEHIND)
        read += len(cur[0])
        yield nav


def _concatenate(navs):
    navs = list(navs)
    return NavState(
        *(np.concatenate([getattr(n, k) for n in navs]) for k in NavState.__annotations__)
    )


def integrate(imu, initial, gravity_constant=None, substeps=None):
    """Reference integration of an IMU record (samples and increments) from an initial state.

    The rates are rebuilt per interval as quartics where they are smooth and as quadratics at
    kinks (see the module's description); the body integrals over them are exact to rounding.

    Parameters
    ----------
    imu : mapping of column -> array
        CONVENTIONS imu columns: ``t``, ``f_*``, ``w_*``, ``dv_*``, ``dtheta_*``.
    initial : mapping
        A truth row with ``lat, lon, alt, v_n, v_e, v_d, q_w, q_x, q_y, q_z``.
    gravity_constant : float, optional
        Constant gravity [m/s^2] if the dataset was made with one.
    substeps : None
        Ignored (the integrator used to take this many RK4 steps per interval).

    Returns
    -------
    NavState

    See Also
    --------
    integrate_stream : the same for a record that arrives in windows.
    """
    return _concatenate(integrate_stream([imu], initial, gravity_constant, "reference", substeps))


def strapdown(imu, initial, gravity_constant=None):
    """Increments-only strapdown integration (coning and sculling); see :func:`integrate`."""
    return _concatenate(integrate_stream([imu], initial, gravity_constant, "strapdown"))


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
