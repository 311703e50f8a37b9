"""The IMU's sampling chain in the reference filter: its group delay taken out of the samples.

A part that low-passes its internal samples before it decimates them outputs, for the slow
motion a navigation filter follows, the motion of an instant tau earlier.  Its response is
H(f) = e^{-j 2 pi f tau} (1 + O((f / f_c)^3)) for the Butterworth (order 2: the phase is
sqrt(2) x + (sqrt(2) / 3) x^3 and the gain 1 - x^4 / 2, x = f / f_c) and exactly a delay for
the linear-phase sinc, with tau the group delay at zero frequency
(:func:`imusim.sensors.imu.sampling.chain_delays`).  The ASM330LHH's gyros at 104 Hz (33 Hz,
order 2) lag by 6.8 ms and its accelerometers (52 Hz) by 4.3 ms: in a car's 18 deg/s turn the
heading lags by 2 mrad, and the two triads disagree on the attitude under the lateral force.
That part's own errors are larger (on the car its filter's ANEES is the same either way), but
a tactical IMU behind a 20 Hz filter (11 ms) moves the filter's attitude by ten of its sigmas.

So the filter takes each triad's samples back to their stamps before it uses them, with s =
tau / dt the delay in output samples (the chain runs on the IMU's own clock, so s does not
depend on its rate error):

* the rate samples by linear interpolation at k + s;
* the increments by the linear interpolation of their running sum V, V'(t_k) = V(t_k +
  tau), so that d'_k = (1 - a) d_{k+i} + a d_{k+i+1} (i, a the whole and fractional parts of
  s).  The sums over many intervals telescope: the random walks of the noise are the part's,
  and the error of the interpolation, of order x' tau dt / 2 for a signal x, does not grow
  (1e-5 m/s for a car's 1 m/s^3 of jerk).  The white noise of one interval has (1 - a)^2 +
  a^2 of its variance, shared a (1 - a) with the next: the filter's per-interval noise is
  exact over the many intervals between two aiding measurements.

At the ends, where k + s leaves the samples, the edge interval's slope goes on.  A clock's
dropped samples are not interpolated across: the shift is a fraction of one interval.
"""

from __future__ import annotations

import numpy as np

__all__ = ["undelayed"]

#: The columns of each triad: its rate samples and its increments.
_COLUMNS = {"accelerometer": ("f", "dv"), "gyroscope": ("w", "dtheta")}


def _at(x: np.ndarray, s: float) -> np.ndarray:
    """x (n, 3) at the fractional rows k + s, linear between rows and beyond the ends."""
    n = len(x)
    u = np.clip(np.arange(n) + s, 0.0, n - 1.0)
    i = np.minimum(np.floor(u).astype(int), n - 2)
    frac = (np.arange(n) + s - i)[:, None]  # beyond the ends: the edge interval's slope
    return x[i] + frac * (x[i + 1] - x[i])


def undelayed(imu: dict, delays: dict) -> dict:
    """The IMU's arrays with each triad's chain delay taken out (the module docstring).

    Parameters
    ----------
    imu : dict
        ``t`` (n,) and ``f``, ``w``, ``dv``, ``dtheta`` (n, 3); row 0 has no interval (its
        increments are zero).
    delays : dict
        Per triad (``accelerometer``, ``gyroscope``), the delay of its rate samples and of its
        increments [output samples] (:func:`imusim.sensors.imu.sampling.chain_delays`).

    Returns
    -------
    dict
        New arrays for the shifted columns; ``t`` and row 0's zero increments are kept.
    """
    out = dict(imu)
    if len(imu["t"]) < 2:
        return out
    for sensor, (rate_col, inc_col) in _COLUMNS.items():
        s_rate, s_inc = delays[sensor]
        if s_rate:
            out[rate_col] = _at(imu[rate_col], s_rate)
        if s_inc:
            d = imu[inc_col]
            # The running sum at each stamp, V(t_0) = 0 (row 0 is no interval); before t_0
            # it goes on with row 1's interval, after the last stamp with the last one's.
            V_s = _at(np.cumsum(d, axis=0), s_inc)
            inc = np.zeros_like(d)
            inc[1:] = np.diff(V_s, axis=0)
            out[inc_col] = inc
    return out
