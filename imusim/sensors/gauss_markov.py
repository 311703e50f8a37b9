"""First-order Gauss-Markov processes and random walks, discretized exactly, generated in blocks.

This module is the one implementation of the first-order recursion in imusim: the IMU biases
(:mod:`imusim.sensors.imu`: Gauss-Markov bias and random walk), the GNSS position and velocity
errors (:mod:`imusim.sensors.gnss`), the barometer bias (:mod:`imusim.sensors.baro`) and the
magnetometer's drift (:mod:`imusim.sensors.mag`) all use :class:`GaussMarkov`.

A first-order Gauss-Markov process x(t) with standard deviation sigma and correlation time tau
has the autocorrelation sigma^2 exp(-|dt| / tau).  Sampled every dt it is exactly the AR(1)
recursion

    x_0 ~ N(0, sigma^2)                              (the stationary distribution)
    x_k = phi x_{k-1} + q w_k,  w_k ~ N(0, 1)        phi = exp(-dt / tau), q = sigma sqrt(1 - phi^2)

so every sample has the variance sigma^2 and the correlation at lag m is phi^m, whatever dt is:
no Euler step, no start-up transient.  tau and sigma (so phi and q) may differ per axis.  A
random walk of density N (rate or acceleration random walk) is the case phi = 1, q = N sqrt(dt):
the limit tau -> inf at fixed 2 sigma^2 / tau = N^2.  It starts from x_0 = 0
(:meth:`GaussMarkov.random_walk`).

**Vectorized, exact.**  The recursion y_k = phi y_{k-1} + u_k is sequential but linear.  The
samples are cut into tiles of 16: within a tile the response from a zero state is the product with
the 16x16 lower-triangular matrix of the powers phi^(i - j); the states at the tile ends obey the
same recursion with phi^16 and are solved the same way, level by level (8192 -> 512 -> 32 -> 2 ->
1 tiles); then each tile adds phi^(k + 1) times the state before it.  Every sample is a short sum
of terms no larger than the recursion's own, weighted by powers phi^m <= 1 of the stored phi
(nothing grows, nothing cancels), so the rounding stays at the level of one step of the sequential
loop, ~1e-16 of the process's scale, for any tau: from far below dt (the powers vanish: white
noise) to a random walk (phi = 1: a running sum).  It does not accumulate with the length of the
run, as the sequential loop's own rounding does (like a random walk: ~1e-14 after 30,000 samples
with phi near 1).  Powers below 1e-150 are set to zero: they are far below rounding, and
subnormal numbers would slow the products down by orders of magnitude.

**Blocks at fixed positions.**  Samples are generated :data:`BLOCK` at a time, block j holding the
samples [j BLOCK, (j + 1) BLOCK) counted from the first sample of the run, each block from the
state at the end of the previous one, with the driving normals drawn block by block from the
process's own stream (consecutive draws continue one sequence whatever their sizes).  The windows
a caller asks for are cut from these blocks, so the samples are bit-for-bit the same however a run
is cut into windows.  A block of 3 axes takes ~0.1 ms of recursion after ~0.3 ms of drawing its
normals, and 200 kB; the matrices of every level are computed once per process.

**No scipy.**  ``scipy.signal.lfilter`` does the same recursion (one axis at a time), but importing
it costs 0.3 to 1 s on the generate path, more than the recursion of an hour at 100 Hz takes here
(~25 ms for 3 axes, normals included); a Python loop costs 0.1 to 1 us per sample.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["BLOCK", "GaussMarkov"]

#: Samples per generated block (fixed positions: 0, BLOCK, 2 BLOCK, ... from the run's start).
BLOCK = 8192
#: Samples per tile of the blocked recursion.
_TILE = 16
#: Powers phi^m below this are set to zero (no subnormal numbers in the products).
_TINY = 1e-150


def _powers(phi: np.ndarray, m: np.ndarray) -> np.ndarray:
    """phi^m (0 where m < 0 or where it is below :data:`_TINY`); ``phi`` broadcast against ``m``."""
    p = np.power(phi, np.maximum(m, 0.0))
    return np.where((m >= 0) & (p >= _TINY), p, 0.0)


class _Recursion:
    """Solves y_k = phi y_{k-1} + u_k along axis 1 of inputs (c, n) of a fixed length ``n``.

    ``phi`` (c,) in [0, 1] per row (1: a running sum).  Tiles of 16 samples, level by level (see
    the module docstring); the matrices of every level are computed once, from powers of ``phi``
    itself, so the result is the sequential recursion with that phi, to rounding.
    """

    def __init__(self, phi: np.ndarray, n: int):
        phi = np.asarray(phi, dtype=float)[:, None, None]
        k = np.arange(_TILE, dtype=float)
        lag = k[:, None] - k[None, :]
        stride = 1.0  # samples per step at this level: phi^stride is the level's phi
        self.levels = []
        while True:
            m = -(-n // _TILE)
            T = _powers(phi, stride * lag)  # (c, 16, 16), lower triangular
            grow = _powers(phi[:, :, 0], stride * (k + 1.0))[:, None, :]  # phi^(k + 1), (c, 1, 16)
            self.levels.append((n, m, T.transpose(0, 2, 1).copy(), grow))
            if m == 1:
                break
            n, stride = m, stride * _TILE

    def __call__(self, u: np.ndarray, y0: np.ndarray, level: int = 0) -> np.ndarray:
        """y (c, n) from the inputs ``u`` (c, n) and the state before the first, ``y0`` (c,)."""
        n, m, Tt, grow = self.levels[level]
        c = u.shape[0]
        if n == m * _TILE:
            X = np.ascontiguousarray(u).reshape(c, m, _TILE)
        else:
            X = np.zeros((c, m * _TILE))
            X[:, :n] = u
            X = X.reshape(c, m, _TILE)
        P = np.matmul(X, Tt)  # (c, m, tile): the zero-start response of each tile
        if m > 1:
            ends = self(P[:, :, -1], y0, level + 1)  # the state at the end of every tile
            before = np.concatenate([y0[:, None], ends[:, :-1]], axis=1)
        else:
            ends, before = None, y0[:, None]
        P += grow * before[:, :, None]
        if ends is not None:
            P[:, :, -1] = ends  # the carried states, exactly as the next level computed them
        return P.reshape(c, m * _TILE)[:, :n]


class GaussMarkov:
    """Samples of independent first-order Gauss-Markov processes, one per axis (column).

    Parameters
    ----------
    rng : numpy.random.Generator
        The process's own random stream (see :func:`imusim.core.streams.stream`); it draws
        ``n_axes``
        standard normals per sample, in sample order, :data:`BLOCK` samples at a time.
    sigma : float or array_like (n_axes,)
        Standard deviation of each process [unit], >= 0: its stationary value, which the first
        sample has too with ``initial="stationary"``.
    tau : float or array_like (n_axes,)
        Correlation time [s], > 0; ``math.inf`` makes a random constant (phi = 1, q = 0).
    dt : float
        Sample interval [s], > 0.
    n_axes : int, optional
        Number of independent processes (axes).
    initial : "stationary" or array_like (n_axes,), optional
        The first sample x_0 [unit]: ``sigma w_0`` with the stream's first normals (the stationary
        distribution, the default), or the given values (zeros, or a draw from another stream);
        the first normals are then drawn and not used.

    Attributes
    ----------
    phi : float or ndarray (n_axes,)
        exp(-dt / tau), a float when ``tau`` is one number.
    q : ndarray (n_axes,)
        Standard deviation of the driving term [unit], sigma sqrt(1 - phi^2) (computed as
        sigma sqrt(-expm1(-2 dt / tau)), without cancellation when phi is near 1).

    Call :meth:`next` with the number of samples of each window, in order.  A process that is
    identically zero (sigma 0 on every axis) returns zeros and draws nothing.
    """

    def __init__(self, rng, sigma, tau, dt: float, n_axes: int = 1, initial="stationary"):
        n_axes = int(n_axes)
        tau_axes = np.broadcast_to(np.asarray(tau, dtype=float), (n_axes,))
        sigma = np.broadcast_to(np.asarray(sigma, dtype=float), (n_axes,)).copy()
        if not (dt > 0 and np.all(tau_axes > 0)):
            raise ValueError(f"tau and dt must be > 0, got tau={tau}, dt={dt}")
        if np.any(sigma < 0):
            raise ValueError(f"sigma must be >= 0, got {sigma}")
        self.sigma = sigma
        self.tau = float(tau) if np.ndim(tau) == 0 else tau_axes.copy()
        alpha = float(dt) / tau_axes  # -ln(phi) per axis
        self.alpha = float(alpha[0]) if np.ndim(tau) == 0 else alpha
        self.phi = math.exp(-self.alpha) if np.ndim(tau) == 0 else np.exp(-alpha)
        q = sigma * np.sqrt(-np.expm1(-2.0 * alpha))
        if isinstance(initial, str):
            if initial != "stationary":
                raise ValueError(f"initial must be 'stationary' or values, got {initial!r}")
            first = None
        else:
            first = np.broadcast_to(np.asarray(initial, dtype=float), (n_axes,)).copy()
        active = bool(np.any(sigma > 0)) or (first is not None and bool(np.any(first != 0)))
        self._start(rng, dt, n_axes, np.broadcast_to(self.phi, (n_axes,)), q, first, active)

    @classmethod
    def random_walk(cls, rng, density, dt: float, n_axes: int = 1) -> GaussMarkov:
        """Random walks x_0 = 0, x_k = x_{k-1} + density sqrt(dt) w_k: the case phi = 1.

        Parameters
        ----------
        rng : numpy.random.Generator
            The walk's own random stream; ``n_axes`` standard normals per sample, the first
            sample's drawn and not used (the walk starts at 0).
        density : float or array_like (n_axes,)
            The random walk's density [unit/sqrt(s)], >= 0 (e.g. rate random walk [rad/s/sqrt(s)]):
            var(x_k) = density^2 k dt.
        dt : float
            Sample interval [s], > 0.
        n_axes : int, optional
            Number of independent walks (axes).

        Returns
        -------
        GaussMarkov
            With ``tau = inf``, ``sigma = inf`` (not stationary), ``phi = 1.0`` and
            ``q = density sqrt(dt)``.
        """
        n_axes = int(n_axes)
        density = np.broadcast_to(np.asarray(density, dtype=float), (n_axes,)).copy()
        if not dt > 0 or np.any(density < 0):
            raise ValueError(f"need dt > 0 and density >= 0, got dt={dt}, density={density}")
        walk = cls.__new__(cls)
        walk.sigma = np.full(n_axes, math.inf)
        walk.tau, walk.alpha, walk.phi = math.inf, 0.0, 1.0
        q = density * math.sqrt(dt)
        walk._start(rng, dt, n_axes, np.ones(n_axes), q, np.zeros(n_axes), bool(np.any(q > 0)))
        return walk

    def _start(self, rng, dt, n_axes, phi, q, first, active) -> None:
        self.rng = rng
        self.dt = float(dt)
        self.n_axes = n_axes
        self.q = q
        self.active = active
        self._first = first  # x_0, or None for sigma w_0
        self._recursion = _Recursion(phi, BLOCK) if active else None
        self._blocks = 0  # blocks generated
        self._last = np.zeros(n_axes)  # the state at the end of the last block
        self._buf = np.zeros(
            (n_axes, 0)
        )  # the samples generated, not yet returned (n_axes, < BLOCK)

    def _block(self) -> np.ndarray:
        """The next block of samples, (n_axes, BLOCK)."""
        w = self.rng.standard_normal((BLOCK, self.n_axes))  # sample by sample (x, y, z)
        u = (w * self.q).T  # scaled before transposing
        if self._blocks == 0:
            u[:, 0] = w[0] * self.sigma if self._first is None else self._first
        x = self._recursion(u, self._last)
        self._last = x[:, -1].copy()
        self._blocks += 1
        return x

    def next(self, n: int) -> np.ndarray:
        """The next ``n`` samples [unit], shape (n, n_axes), read-only.

        Transposed, ``next(n).T`` is (n_axes, n) with contiguous rows.
        """
        n = int(n)
        if not self.active:
            return np.zeros((n, self.n_axes))
        pieces, have = [self._buf], self._buf.shape[1]
        while have < n:
            pieces.append(self._block())
            have += BLOCK
        joined = np.concatenate(pieces, axis=1) if len(pieces) > 1 else pieces[0]
        x, self._buf = joined[:, :n], joined[:, n:]
        x.flags.writeable = False
        return x.T
