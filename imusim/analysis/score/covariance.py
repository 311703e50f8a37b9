"""Whether a stack of 3x3 matrices are covariances: positive definite, row by row, vectorized.

A solution gives a covariance per epoch and block (``imusim.analysis.score.solution``); the NEES
needs each one
positive definite, and a refusal must name the first epoch that is not.  ``np.linalg.cholesky``
on the stack raises for the whole stack without saying where, so the 3x3 Cholesky factorization
is written out here over all epochs at once.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PIVOT_FRACTION", "cholesky_pivots", "first_not_positive_definite"]

#: A squared Cholesky pivot (the variance of an axis given the axes before it) below this
#: fraction of the axis's own variance is a singular covariance: a correlation within about
#: 5e-13 of +-1, which no filter means, and whose inverse would hold no significant digit.
PIVOT_FRACTION = 1e-12


def cholesky_pivots(P) -> np.ndarray:
    """The squared pivots d_i = L_ii^2 of the Cholesky factorization P = L L^T, per matrix.

    d_0 = P_00, d_1 = P_11 - l_10^2, d_2 = P_22 - l_20^2 - l_21^2 with l_10 = P_10 / L_00,
    l_20 = P_20 / L_00 and l_21 = (P_21 - l_20 l_10) / L_11: the conditional variances of each
    axis given the ones before it.  A symmetric P is positive definite exactly when all three are
    positive.

    Parameters
    ----------
    P : array_like (n, 3, 3)
        Symmetric matrices (only the lower triangle is read).

    Returns
    -------
    ndarray (n, 3)
        d_0, d_1, d_2 in P's unit; NaN after a pivot that is not positive (the factorization
        stops there).
    """
    P = np.asarray(P, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        d0 = P[:, 0, 0]
        L00 = np.sqrt(np.where(d0 > 0, d0, np.nan))
        l10, l20 = P[:, 1, 0] / L00, P[:, 2, 0] / L00
        d1 = P[:, 1, 1] - l10 * l10
        L11 = np.sqrt(np.where(d1 > 0, d1, np.nan))
        l21 = (P[:, 2, 1] - l20 * l10) / L11
        d2 = P[:, 2, 2] - l20 * l20 - l21 * l21
    return np.stack([d0, d1, d2], -1)


def first_not_positive_definite(P, fraction: float = PIVOT_FRACTION):
    """The first matrix of a stack that is not (numerically) positive definite.

    Parameters
    ----------
    P : array_like (n, 3, 3)
        Symmetric matrices.
    fraction : float
        A squared pivot d_i at or below ``fraction * P_ii`` counts as singular.

    Returns
    -------
    tuple of (int, int, float) or None
        ``(row, axis, d)``: the index of the matrix, the axis (0, 1, 2) whose pivot failed and
        that pivot d; None when every matrix is positive definite.
    """
    P = np.asarray(P, dtype=float)
    d = cholesky_pivots(P)
    diag = np.einsum("nii->ni", P)
    with np.errstate(invalid="ignore"):
        ok = d > fraction * np.abs(diag)  # NaN compares False: a stopped factorization fails
    bad = ~ok.all(axis=1)
    if not bad.any():
        return None
    k = int(np.flatnonzero(bad)[0])
    i = int(np.flatnonzero(~ok[k])[0])
    return k, i, float(d[k, i])
