"""The IMU's errors, as a sensor plug-in: the ``imu:`` block, its presets, checks and injector.

* :mod:`.presets`: the grade presets (five datasheets) in datasheet units;
* :mod:`.params`: every datasheet key with its unit and factor to SI, the checks of a profile's
  ``imu:`` block, the resolution of preset plus overrides to SI (:func:`resolve_imu`);
* :mod:`.injector`: :class:`ImuErrors`, which turns each window's ideal IMU into a real one.

The IMU writes no table of its own: it changes ``imu`` and sets the true bias columns of
``truth`` (see :mod:`imusim.core.contract`).  The formats and measured statistics are in
``docs/imu-errors.md``.
"""

from __future__ import annotations

from typing import Any

from pydantic import model_validator

from ...core.schema import issues
from ..base import Plugin
from ..clock import ClockConfig, Clocked
from .injector import BLOCK, ImuErrors
from .params import (
    FLICKER_ADEV,
    G0,
    GM_ADEV_PEAK,
    GM_ADEV_PEAK_TAU,
    GM_SIGMA_PER_BIAS_INSTABILITY,
    SENSOR_PARAMETERS,
    SENSORS,
    ImuParams,
    TriadParams,
    gm_allan_variance,
    imu_problems,
    resolve_imu,
)
from .presets import GRADES, PRESETS

__all__ = [
    "BLOCK",
    "FLICKER_ADEV",
    "G0",
    "GM_ADEV_PEAK",
    "GM_ADEV_PEAK_TAU",
    "GM_SIGMA_PER_BIAS_INSTABILITY",
    "GRADES",
    "PLUGIN",
    "PRESETS",
    "SENSORS",
    "SENSOR_PARAMETERS",
    "ImuConfig",
    "ImuErrors",
    "ImuParams",
    "TriadParams",
    "gm_allan_variance",
    "imu_problems",
    "resolve_imu",
]


class ImuConfig(Clocked):
    """The IMU's error model: a grade preset and per-sensor datasheet keys that override it.

    The sensor mappings are checked by :func:`imu_problems` (keys, units, values, conflicting
    spellings).
    """

    grade: str | None = None
    accelerometer: dict[str, Any] | None = None
    gyroscope: dict[str, Any] | None = None
    clock: ClockConfig | None = None  # the sensor's own clock (imusim.sensors.clock)

    @model_validator(mode="after")
    def _check(self):
        problems = imu_problems(self.grade, self.accelerometer, self.gyroscope)
        if problems:
            raise issues(*problems)
        return self


PLUGIN = Plugin(
    key="imu",
    config=ImuConfig,
    build=lambda config, seed, run: ImuErrors.from_config(config, seed, run.imu_rate_hz),
    summary="IMU errors: white noise, Gauss-Markov and random-walk biases, turn-on bias, scale "
    "factor, misalignment, range and quantization",
)
