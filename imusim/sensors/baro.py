"""Barometric altimeter: the height with white noise, a constant offset and a drifting bias.

The bias is a first-order Gauss-Markov process (exactly discretized, stationary from the first
epoch); the formats and the presets' sources are in ``docs/aiding.md``.
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import Field

from ..core.contract import Column, Table
from ..core.schema import NonNegative, Positive, Real
from ..core.streams import stream
from .base import Plugin
from .clock import ClockConfig, Clocked
from .epochs import MAX_RATE_HZ, AidingSensor
from .gauss_markov import GaussMarkov

__all__ = ["BaroConfig", "Barometer"]


class BaroConfig(Clocked):
    """A barometric altimeter: height with white noise and a drifting bias (docs/aiding.md)."""

    rate_hz: Annotated[Real, Field(gt=0, le=MAX_RATE_HZ)] = 10.0
    sigma_m: NonNegative = 0.3
    gm_sigma_m: NonNegative = 2.0
    gm_tau_s: Positive = 1800.0
    offset_m: Real = 0.0
    clock: ClockConfig | None = None  # the sensor's own clock (imusim.sensors.clock)


class Barometer(AidingSensor):
    """Barometric altimeter: true height + constant offset + Gauss-Markov bias + white noise."""

    name = "baro"

    def __init__(self, config, seed: int):
        super().__init__(config.rate_hz)
        self.use_clock(config.clock, seed)
        self.config = config
        self.sigma = float(config.sigma_m)
        self.white = stream(seed, "baro", "white")
        self.bias = GaussMarkov(
            stream(seed, "baro", "bias_gm"),
            config.gm_sigma_m,
            config.gm_tau_s,
            1.0 / config.rate_hz,
        )

    def measure(self, traj, lo, hi):
        t = self.grid.time(np.arange(lo, hi))
        _, _, alt = traj.position(t)
        n = hi - lo
        bias = self.config.offset_m + self.bias.next(n)[:, 0]
        noise = self.white.standard_normal(n) * self.sigma if self.sigma > 0 else 0.0
        return {"t": t, "alt": alt + bias + noise, "true_alt": alt, "true_bias": bias}

    def manifest_entry(self):
        return {
            **self.config.model_dump(mode="json"),
            **self._epochs_entry(),
            "gm_phi": self.bias.phi,
            "streams": [["baro", "white"], ["baro", "bias_gm"]],
        }


TABLE = Table(
    "baro",
    {
        "t": Column("s", "barometer epoch, time since the start of the run", "-"),
        "alt": Column(
            "m", "measured barometric altitude: true height + bias + white noise", "WGS-84"
        ),
        "true_alt": Column("m", "true ellipsoidal height above the WGS-84 ellipsoid", "WGS-84"),
        "true_bias": Column(
            "m", "true barometer bias (constant offset + Gauss-Markov drift) in alt", "-"
        ),
    },
)

PLUGIN = Plugin(
    key="baro",
    config=BaroConfig,
    build=lambda config, seed, run: Barometer(config, seed),
    summary="barometric altimeter: height with white noise and a Gauss-Markov bias",
    tables=(TABLE,),
    convention="alt = true_alt + true_bias + white noise [m]",
)
