"""The IMU's physics beyond its biases, as one stage before the error terms of the injector:
the sampling chain, the acceleration effects and the temperature (docs/imu-physics.md).

Per window, :class:`Physics` replaces the ideal f, w, dv, dtheta of ``tables["imu"]`` by what
the sensing elements and the part's digital chain make of them, before
:class:`imusim.sensors.imu.injector.ImuErrors` adds its scale factor, misalignment, biases,
noise, range and quantization at the output rate:

1. the sampling chain (:mod:`.sampling`), when ``imu.sampling`` is given: internal samples with
   the acceleration effects, filtered and decimated; else the acceleration effects
   (:mod:`.acceleration`) at the output rate;
2. the temperature (:mod:`.temperature`), when ``imu.temperature`` is given: the bias and
   scale-factor temperature coefficients, the truth's ``temperature_c`` and the IMU's reading.

Its per-run draws (the coefficients of ``physics_keys``, with ``static_errors: random``) come
from their own streams ``("imu", SENSOR, NAME)``, so adding them changes no other term's draws;
without any of the new keys or blocks the stage does not exist and the data are those of
before, byte for byte.
"""

from __future__ import annotations

import numpy as np

from ...core.streams import stream
from .acceleration import AccelerationEffects
from .physics_keys import EXTRA_NAMES
from .presets import PRESETS
from .sampling import SamplingChain
from .temperature import TEMPERATURE, TemperatureCurve, sensor_reading

__all__ = ["Physics"]

_COLS = {"accelerometer": ("f", "dv"), "gyroscope": ("w", "dtheta")}

#: The coefficients that act on the temperature: without an ``imu.temperature`` block (a grade
#: preset gives them, the profile no curve) they act on nothing and are neither drawn nor run.
_ON_TEMPERATURE = frozenset({"bias_tempco", "scale_factor_tempco"})


def _active(p, config) -> list:
    """The names of the triad's new coefficients that act in this run."""
    warm = getattr(config, "temperature", None) is not None
    return [n for n in EXTRA_NAMES if n in p.extra and (warm or n not in _ON_TEMPERATURE)]


def _drawn(p, config, seed: int) -> dict:
    """The triad's new coefficients for this run (SI arrays): the values, or 1-sigma draws."""
    out = {}
    for name in _active(p, config):
        value = p.extra[name]
        v = np.array(value, dtype=float)
        if p.static_errors != "fixed":
            v = v * stream(seed, "imu", p.sensor, name).standard_normal(v.shape) + 0.0  # no -0
        out[name] = v
    return out


class Physics:
    """The stage of one run; :meth:`build` gives None when the profile uses none of it."""

    def __init__(self, config, params, seed: int, rate_hz: float):
        self.dt = 1.0 / float(rate_hz)
        self.coef = {s: _drawn(getattr(params, s), config, seed) for s in _COLS}
        effects = AccelerationEffects(self.coef["gyroscope"], self.coef["accelerometer"], self.dt)
        self.effects = effects if effects.active else None
        sampling = getattr(config, "sampling", None)
        self.chain = None
        if sampling is not None:
            # The decimation at the nominal rate (checked); rate_hz is the true rate.
            m = sampling.decimation(float(rate_hz)) or round(sampling.odr_hz / rate_hz)
            self.chain = SamplingChain(sampling, rate_hz, m, self.effects)
        self.temp = getattr(config, "temperature", None)
        part = PRESETS.get(getattr(config, "grade", None) or "", {})
        if self.temp is not None:
            # The part's own temperature sensor, where the profile does not say.
            own = {
                key: part[f"temperature_{key}"]
                for key in ("sensor_lsb_c", "sensor_offset_c")
                if getattr(self.temp, key) is None and f"temperature_{key}" in part
            }
            self.temp = self.temp.model_copy(update=own)
        self.curve = TemperatureCurve(self.temp) if self.temp is not None else None
        self.temp_offset_c = 0.0
        if self.temp is not None:
            self.rng_temp = stream(seed, "imu", "temperature", "white_noise")
            if self.temp.sensor_offset_c:
                rng = stream(seed, "imu", "temperature", "offset")
                self.temp_offset_c = float(self.temp.sensor_offset_c * rng.standard_normal())
        self.dT_prev = None

    @classmethod
    def build(cls, config, params, seed: int, rate_hz: float) -> Physics | None:
        uses = any(_active(getattr(params, s), config) for s in _COLS) or any(
            getattr(config, k, None) is not None for k in ("sampling", "temperature")
        )
        return cls(config, params, seed, rate_hz) if uses else None

    def apply(self, traj, k0: int, k1: int, tables: dict) -> None:
        imu = tables["imu"]
        if self.chain is not None:
            rates, incs = self.chain.window(traj, k0, k1)
            for i, a in enumerate("xyz"):
                imu[f"f_{a}"], imu[f"w_{a}"] = rates[i], rates[3 + i]
                imu[f"dv_{a}"], imu[f"dtheta_{a}"] = incs[i], incs[3 + i]
        elif self.effects is not None:
            self.effects.apply(k0, imu)
        if self.curve is None:
            return
        t = np.asarray(imu["t"])
        T = self.curve(t)
        dT = self.curve.hysteretic(t, T) - self.temp.reference_c
        tables["truth"][TEMPERATURE] = T
        imu[TEMPERATURE] = sensor_reading(self.temp, T, self.rng_temp, self.temp_offset_c)
        prev = dT[0] if self.dT_prev is None else self.dT_prev
        dT_before = np.concatenate([[prev], dT[:-1]])
        self.dT_prev = float(dT[-1])
        for sensor, (rate, inc) in _COLS.items():
            kb = self.coef[sensor].get("bias_tempco")
            ks = self.coef[sensor].get("scale_factor_tempco")
            if kb is None and ks is None:
                continue
            R = np.stack([imu[f"{rate}_{a}"] for a in "xyz"])
            D = np.stack([imu[f"{inc}_{a}"] for a in "xyz"])
            if ks is not None:
                R = R + ks[:, None] * dT * R
                D = D + ks[:, None] * (0.5 * (dT_before + dT)) * D
            if kb is not None:
                R = R + kb[:, None] * dT
                trap = 0.5 * self.dt * kb[:, None] * (dT_before + dT)
                if k0 == 0:
                    trap[:, 0] = 0.0  # row 0 has no interval
                D = D + trap
            for i, a in enumerate("xyz"):
                imu[f"{rate}_{a}"], imu[f"{inc}_{a}"] = R[i], D[i]

    def manifest_entry(self) -> dict:
        entry: dict = {
            "order": "sampling chain (or acceleration effects), temperature, then the error "
            "terms of the injector at the output rate",
            "drawn": {s: {k: v.tolist() for k, v in c.items()} for s, c in self.coef.items()},
        }
        if self.chain is not None:
            entry["sampling"] = self.chain.manifest_entry()
        if self.temp is not None:
            entry["temperature"] = self.temp.model_dump(mode="json")
        return entry
