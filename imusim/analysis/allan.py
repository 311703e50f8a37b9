"""Overlapping Allan deviation of IMU data, vectorized with cumulative sums.

The Allan variance at cluster time tau = m dt is half the mean square of the difference of
consecutive averages over tau (IEEE Std 952, Annex C).  With the integral x_k of the signal at the
epochs (for an IMU: the running sum of the increments dv or dtheta, which are exact integrals),
every overlapping pair of clusters is one second difference,

    AVAR(tau) = sum_k (x_{k+2m} - 2 x_{k+m} + x_k)^2 / (2 tau^2 (N - 2m + 1)),

so each cluster time costs three vector operations over the run, whatever m is.

Noise terms read off the curve (IEEE Std 952): white rate noise (angle / velocity random walk) N
has ADEV = N / sqrt(tau), so N = ADEV(1 s); flicker rate noise (bias instability) B has a flat
floor ADEV = 0.664 B; a rate random walk K rises as K sqrt(tau / 3).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "FLICKER_ADEV",
    "cluster_sizes",
    "edf",
    "overlapping_adev",
    "plot_adev",
    "read_noise",
]

#: ADEV floor of flicker rate noise per unit of bias instability (IEEE Std 952).
FLICKER_ADEV = 0.664


def cluster_sizes(n: int, per_decade: int = 8, dt: float | None = None) -> np.ndarray:
    """Log-spaced cluster sizes m for ``n`` intervals: 1 ... n // 2.

    With ``dt`` the whole decades of tau (0.01 s, 0.1 s, 1 s, ...) are included exactly, so that
    ADEV(1 s) is a value of the curve, not an interpolation.
    """
    top = n // 2
    if top < 1:
        return np.zeros(0, dtype=np.int64)
    m = np.unique(np.round(np.logspace(0, np.log10(top), int(per_decade * np.log10(top)) + 1)))
    if dt is not None:
        decades = 10.0 ** np.arange(-6, 10)
        exact = np.round(decades / dt)
        ok = (exact >= 1) & (exact <= top) & np.isclose(exact * dt, decades, rtol=1e-9)
        m = np.union1d(m, exact[ok])
    return m.astype(np.int64)


def overlapping_adev(increments, dt: float, m=None):
    """Overlapping Allan deviation from increments over consecutive intervals.

    Parameters
    ----------
    increments : array_like (n,) or (n, k)
        Integrals of the signal over consecutive intervals of length ``dt`` (dv [m/s], dtheta
        [rad]; or rate samples times dt), one column per axis.
    dt : float
        Interval [s].
    m : array_like of int, optional
        Cluster sizes; default :func:`cluster_sizes`.

    Returns
    -------
    tau : ndarray (j,)
        Cluster times m dt [s].
    adev : ndarray (j, k) or (j,)
        Allan deviation [signal unit / s, e.g. m/s^2 or rad/s].
    """
    inc = np.asarray(increments, dtype=float)
    one = inc.ndim == 1
    inc = inc[:, None] if one else inc
    n = inc.shape[0]
    m = cluster_sizes(n, dt=dt) if m is None else np.asarray(m, dtype=np.int64)
    if m.size and (m.min() < 1 or m.max() > n // 2):
        raise ValueError(f"cluster sizes must be within [1, {n // 2}] for {n} intervals")
    # Removing the mean rate leaves every second difference unchanged (it only adds a straight
    # line to x) and keeps the running sum small: a static accelerometer integrates gravity.
    x = np.zeros((n + 1, inc.shape[1]))
    np.cumsum(inc - inc.mean(axis=0), axis=0, out=x[1:])
    adev = np.empty((m.size, inc.shape[1]))
    for i, mi in enumerate(m):
        d = x[2 * mi :] - 2.0 * x[mi:-mi] + x[: -2 * mi]
        adev[i] = np.sqrt(np.einsum("ij,ij->j", d, d) / (2.0 * (mi * dt) ** 2 * d.shape[0]))
    tau = m * dt
    return tau, (adev[:, 0] if one else adev)


def edf(n_phase: int, m, noise: str):
    """Equivalent degrees of freedom of the overlapping Allan variance.

    The estimate is distributed as AVAR chi^2(edf) / edf, so ADEV has the relative standard
    deviation ~ 1 / sqrt(2 edf).  Approximations of Howe, Allan and Barnes (1981), as tabulated in
    NIST SP 1065 (Riley 2008), Table 5, for ``n_phase`` phase points (increments + 1) and cluster
    size ``m``:

    * ``"white_rate"`` (white FM: angle / velocity random walk):
      [3 (N - 1) / (2 m) - 2 (N - 2) / N] 4 m^2 / (4 m^2 + 5);
    * ``"flicker_rate"`` (flicker FM: bias instability): 5 N^2 / (4 m (N + 3 m)) for m >= 2;
    * ``"rate_random_walk"`` (random-walk FM): (N - 2) / m ((N - 1)^2 - 3 m (N - 1) + 4 m^2) /
      (N - 3)^2.
    """
    N = float(n_phase)
    m = np.asarray(m, dtype=float)
    if noise == "white_rate":
        return (3.0 * (N - 1.0) / (2.0 * m) - 2.0 * (N - 2.0) / N) * 4.0 * m**2 / (4.0 * m**2 + 5.0)
    if noise == "flicker_rate":
        return np.where(
            m < 2, 2.0 * (N - 2.0) / (2.3 * N - 4.9), 5.0 * N**2 / (4.0 * m * (N + 3.0 * m))
        )
    if noise == "rate_random_walk":
        return (N - 2.0) / m * ((N - 1.0) ** 2 - 3.0 * m * (N - 1.0) + 4.0 * m**2) / (N - 3.0) ** 2
    raise ValueError(f"unknown noise {noise!r}: white_rate, flicker_rate or rate_random_walk")


def read_noise(tau, adev, max_tau: float | None = None) -> dict:
    """White-noise density and bias instability read off an Allan-deviation curve.

    Parameters
    ----------
    tau : ndarray (j,)
        Cluster times [s].
    adev : ndarray (j,) or (j, k)
        Allan deviation [unit].
    max_tau : float, optional
        Search the minimum only up to this cluster time [s]: with fewer than ~10 clusters in the
        run the estimates scatter by tens of percent and the smallest of them is biased low
        (callers pass a tenth of the run's duration).

    Returns
    -------
    dict
        ``white_noise``: ADEV at tau = 1 s (log-log interpolated if 1 s is not a cluster time)
        [unit sqrt(s)], i.e. the density N of white rate noise; ``bias_instability``: the
        minimum of the curve / 0.664 [unit]; ``bias_instability_tau_s``: where it is; each one
        value per column.  A curve that is zero everywhere reads 0 and 0, with NaN for where.
    """
    tau = np.asarray(tau, dtype=float)
    a = np.asarray(adev, dtype=float)
    a = a[:, None] if a.ndim == 1 else a
    usable = tau <= max_tau if max_tau is not None and np.any(tau <= max_tau) else tau > 0
    i = np.flatnonzero(usable)[np.argmin(a[usable], axis=0)]
    cols = np.arange(a.shape[1])
    # A curve that is zero everywhere (an ideal IMU's imu - truth) has no minimum to place.
    flat_zero = ~np.any(a > 0, axis=0)
    return {
        "white_noise": _at_one_second(tau, a),
        "bias_instability": a[i, cols] / FLICKER_ADEV,
        "bias_instability_tau_s": np.where(flat_zero, math.nan, tau[i]),
    }


def _at_one_second(tau, a):
    """ADEV at tau = 1 s per column: the value when 1 s is a cluster time, else log-log
    interpolated between its neighbours; 0 between two zeros, NaN out of range or next to a
    single zero (the log of 0 is not a number, and no warning is raised for it)."""
    out = np.full(a.shape[1], math.nan)
    j = int(np.searchsorted(tau, 1.0))
    if j < tau.size and math.isclose(tau[j], 1.0, rel_tol=1e-9):
        return a[j].copy()
    if j == 0 or j == tau.size:
        return out
    lo, hi = a[j - 1], a[j]
    w = -math.log(tau[j - 1]) / (math.log(tau[j]) - math.log(tau[j - 1]))
    both = (lo > 0) & (hi > 0)
    out[both] = np.exp((1.0 - w) * np.log(lo[both]) + w * np.log(hi[both]))
    out[(lo == 0) & (hi == 0)] = 0.0
    return out


def plot_adev(curves: dict, path, title: str = "") -> None:
    """Save a log-log plot of Allan-deviation curves (needs matplotlib).

    Parameters
    ----------
    curves : dict
        ``{panel title: (tau [s], {label: adev array}, y-axis label)}``, one panel each.
    path : str or path-like
        The image file to write (format from its suffix, e.g. ``.png``).
    title : str
        Figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(curves), figsize=(6.0 * len(curves), 4.5), squeeze=False)
    for ax, (name, (tau, lines, ylabel)) in zip(axes[0], curves.items(), strict=True):
        drawn = 0
        for label, y in lines.items():
            y = np.asarray(y, dtype=float)
            if np.any(y > 0):  # a log axis has no place for zeros
                ax.loglog(tau, np.where(y > 0, y, np.nan), marker=".", label=label)
                drawn += 1
        if not drawn:
            ax.text(0.5, 0.5, "zero at every tau", ha="center", transform=ax.transAxes)
        ax.set_title(name)
        ax.set_xlabel("averaging time tau [s]")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", alpha=0.3)
        if drawn:
            ax.legend()
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
