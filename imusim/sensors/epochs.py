"""The epoch schedule that the aiding sensors share, and their common base class.

An aiding sensor samples the continuous truth at its own epochs t_j = j / rate + offset (on the
IMU epochs when the rate divides the IMU rate and the offset is 0: j / rate and k / imu_rate are
then the same correctly rounded quotient, so the times are bit-for-bit IMU epoch times).  In a
streamed run it adds, to each window of IMU epochs k0 <= k < k1, the rows whose epochs fall in
[k0 / imu_rate, k1 / imu_rate) (the last window also takes the final IMU epoch), so every epoch
belongs to exactly one window.  Its random terms draw from their own named streams, in epoch
order, and its Gauss-Markov states and pulse counts are carried from window to window: the
rows do not depend on how the run is cut into windows, bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.messages import num
from .clock import Clock

__all__ = ["MAX_RATE_HZ", "AidingSensor", "EpochGrid", "rate_problems"]

#: The highest rate of an aiding sensor's own grid [Hz] (the highest IMU rate).
MAX_RATE_HZ = 10000.0


class EpochGrid:
    """The epochs t_j = j / rate_hz + offset_s of a sensor within a run of IMU epochs.

    Parameters
    ----------
    rate_hz : float
        The sensor's rate [Hz].
    offset_s : float
        Time of epoch 0 [s], >= 0.
    imu_rate_hz : float
        The run's IMU rate [Hz].
    n_imu : int
        The run's number of IMU epochs; the sensor's epochs end at the last one, (n_imu - 1) /
        imu_rate_hz.
    """

    def __init__(self, rate_hz: float, offset_s: float, imu_rate_hz: float, n_imu: int):
        self.rate = float(rate_hz)
        self.offset = float(offset_s)
        self.imu_rate = float(imu_rate_hz)
        self.n_imu = int(n_imu)
        self.t_last = (self.n_imu - 1) / self.imu_rate
        #: Number of epochs in the run (those at or before the last IMU epoch).
        self.count = self._first(self.t_last, strict=True)

    def time(self, j):
        """Epoch times [s] of indices j (int or integer array)."""
        return np.asarray(j) / self.rate + self.offset

    def _first(self, tb: float, strict: bool = False) -> int:
        """The first index whose epoch is at or after ``tb`` (strictly after if ``strict``)."""

        def before(j: int) -> bool:
            t = j / self.rate + self.offset
            return t <= tb if strict else t < tb

        j = max(0, math.ceil((tb - self.offset) * self.rate))
        while j > 0 and not before(j - 1):
            j -= 1
        while before(j):
            j += 1
        return j

    def window(self, k0: int, k1: int) -> tuple[int, int]:
        """Index range [lo, hi) of the epochs in the window of IMU epochs k0 <= k < k1."""
        lo = min(self.count, self._first(k0 / self.imu_rate))
        hi = self.count if k1 >= self.n_imu else min(self.count, self._first(k1 / self.imu_rate))
        return lo, hi

    def dividing(self) -> bool:
        """True when every epoch is an IMU epoch."""
        m = round(self.imu_rate / self.rate)
        return self.offset == 0 and m >= 1 and m * self.rate == self.imu_rate


class AidingSensor:
    """A sensor with its own epochs that adds the table ``name`` to the windows it covers."""

    name = ""

    def __init__(self, rate_hz: float, offset_s: float = 0.0):
        self.rate_hz = float(rate_hz)
        self.offset_s = float(offset_s)
        self.grid: EpochGrid | None = None
        self._next = 0  # index of the next epoch to produce
        #: The sensor's own clock (:mod:`imusim.sensors.clock`), set by :meth:`use_clock`.
        self.clock = None

    def use_clock(self, config, seed: int) -> None:
        """Sample and stamp by the clock of ``config`` (a ``clock:`` block, or None: ideal)."""
        if config is not None:
            self.clock = Clock(config, seed, self.name)

    def apply(self, traj, rate_hz, k0, k1, tables):
        if self.grid is None:
            # A clocked sensor ticks at its true rate: its epochs are true instants.
            rate = self.rate_hz if self.clock is None else self.clock.true_rate(self.rate_hz)
            self.grid = EpochGrid(rate, self.offset_s, rate_hz, traj.n_epochs(rate_hz))
        lo, hi = self.grid.window(k0, k1)
        if lo != self._next:
            raise RuntimeError(
                f"{type(self).__name__}: windows must come in time order, from the start "
                f"(expected epoch {self._next}, got {lo})"
            )
        if hi <= lo:
            return
        tables[self.name] = self.measure(traj, lo, hi)
        self._next = hi
        if self.clock is not None:
            self.clock.apply(tables, (self.name,))

    def measure(self, traj, lo: int, hi: int) -> dict:
        """The table's columns for epochs lo <= j < hi."""
        raise NotImplementedError

    def _epochs_entry(self) -> dict:
        return {"first_epoch_s": self.offset_s, "epoch_times": "t_j = j / rate_hz + first_epoch_s"}


def rate_problems(rate_hz: float, imu_rate_hz: float) -> list[tuple[tuple, str]]:
    """The problem of a sensor rate above the IMU rate (relative to the sensor's block)."""
    if rate_hz > imu_rate_hz:
        return [
            (
                ("rate_hz",),
                f"must not exceed the IMU rate ({num(imu_rate_hz)} Hz), got {num(rate_hz)}",
            )
        ]
    return []
