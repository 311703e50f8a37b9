"""The rate rebuild of the reference integrator: each interval's specific force and angular
rate as polynomials in time, from the samples at the interval's two ends and its increment.

Arrays are component-major (3, ...): the rate samples x [m/s^2 or rad/s] at the epochs, the
increments X [m/s or rad] that end at them, the epochs t [s].  Each interval's rate is a
polynomial in u = (tau - t_{k-1}) / T, T the interval's length [s], with coefficients of u^0 ..
u^4 in the rate's unit.  :func:`_rate_polynomials` is the entry point; the body integrals over
the polynomials are in :mod:`~imusim.nav.mechanization.body`.

**The rebuild.**  Every interval's polynomial keeps the interval's two samples and its
increment exactly.  Four paths, per interval, axis and rate (f and w):

* smooth rates: the quartic that also honours the two neighbouring increments (intervals k - 1,
  k, k + 1).  Rate error O(T^5 x^(5)); the navigation errors converge like T^5 to T^7
  (measured: :mod:`~imusim.nav.mechanization.integrator`).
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

**Measured.**  The rate rebuilt by each path, largest error over its
intervals relative to the largest rate (w; f), on the analytic drive (10 minutes) at 100 Hz:
centred quartic 3e-9; 2e-11 (99.5%; 97.9% of the intervals), kink runs 6e-10; 7e-12 (0.5%;
0.2%), fallback 3e-9; 1e-11 (0.1%; 1.9%); at 10 Hz 5e-5; 1e-6 (95%), 3e-7; 1e-7 (1.1%; 1.3%)
and 2e-5; 5e-7 (3.5%; 3.0%).  On rates with C^2 kinks every 3 s (100 Hz) the kink runs reach
1e-8; 7e-12 and the fallback 6e-8; 7e-11, the quadratic 3e-7; 6e-10 there.
"""

from __future__ import annotations

import math

import numpy as np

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
        :func:`~imusim.nav.mechanization.body._reference_body`).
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
