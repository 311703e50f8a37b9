"""Three-axis magnetometer: the Earth's main field in the body frame, with the errors of a real
sensor on a real vehicle.

At each epoch t_j the field B^n of the World Magnetic Model WMM2025 (:mod:`imusim.nav.geomag`) is
taken at the sensor's true position (the IMU's position moved by ``lever_arm_m``) and the run's
date (``start_time`` + t), and rotated into the body frame: ``true_m = C_n^b B^n``.  The output is

    m = clip(S true_m + h + b(t_j) + n_j, +-range), then rounded to whole LSBs

* ``S`` (``soft_iron``, 3x3): soft iron, the distortion of the field by nearby permeable metal,
  identity for none;
* ``h`` (``hard_iron_ut``): hard iron, a body-fixed bias from magnetized parts of the vehicle;
* ``b(t)``: a first-order Gauss-Markov bias (thermal drift), exactly discretized, stationary from
  the first epoch (``true_bias_*``);
* ``n_j``: white noise, given as the datasheet gives it: an RMS per sample (``noise_ut``,
  ``noise_mgauss``) or a density (``noise_nt_per_sqrt_hz``, sigma = density sqrt(rate), as
  for the IMU's densities).

A magnetometer sample is an instantaneous reading, not an integral, so its quantization is a
rounding of each sample (unlike the IMU's increments, whose remainder is carried).

The field changes slowly along any path (a few nT per km), so WMM is evaluated on a grid of
10 s along the run and interpolated by a cubic spline: the interpolation error measured against
direct evaluation is 0.04 nT for an aircraft at 250 m/s in 3 deg/s turns and 0.14 nT for a car
at 30 m/s on 200 m circles (tests/test_geomag.py), below 1/300 of WMM2025's own 90-140 nT
uncertainty.  Everything stored is in tesla.
"""

from __future__ import annotations

import importlib.util
import math
from types import MappingProxyType
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BeforeValidator, Field, model_validator

from ..core import timebase
from ..core.contract import Column, Table
from ..core.messages import describe, num
from ..core.schema import Positive, Real, Vector3, issues, preset_values
from ..core.streams import stream
from ..nav import quaternion as quat
from .base import Plugin, Run
from .clock import ClockConfig, Clocked
from .epochs import MAX_RATE_HZ, AidingSensor
from .gauss_markov import GaussMarkov
from .lever import ned_to_ned, point_state

__all__ = ["MAG_PRESETS", "MagConfig", "Magnetometer"]

_UT = 1e-6  # tesla per microtesla
_NT = 1e-9
_MGAUSS = 1e-7  # 1 gauss = 1e-4 T

#: Magnetometer presets, per axis (x, y, z), in the keys' own units (read-only).  Noise, range and
#: LSB are the datasheets'; the thermal drift (Gauss-Markov sigma and time) is on none of them and
#: is an assumption of the order that uncompensated parts show over a run.
MAG_PRESETS = MappingProxyType(
    {
        # PNI RM3100 (magneto-inductive, cycle count 200): gain 75 counts/uT (13 nT LSB), noise
        # 15 nT RMS, range +-800 uT; one 3-axis measurement takes about 3 x 22 ms.
        "rm3100": MappingProxyType(
            {
                "rate_hz": 10.0,
                "noise_ut": 0.015,
                "range_ut": 800.0,
                "lsb_nt": 13.3,
                "gm_sigma_ut": 0.01,
                "gm_tau_s": 600.0,
            }
        ),
        # ST LIS3MDL at +-4 gauss, ultra-high-performance mode: 6842 LSB/gauss (14.6 nT), RMS
        # noise 3.2 mgauss (x, y) and 4.1 mgauss (z).
        "lis3mdl": MappingProxyType(
            {
                "rate_hz": 20.0,
                "noise_mgauss": (3.2, 3.2, 4.1),
                "range_ut": 400.0,
                "lsb_nt": 14.6,
                "gm_sigma_ut": 0.1,
                "gm_tau_s": 600.0,
            }
        ),
        # Bosch BMM150, regular preset (10 Hz): range +-1300 uT (x, y), +-2500 uT (z),
        # resolution 0.3 uT, RMS noise 0.6 uT.
        "bmm150": MappingProxyType(
            {
                "rate_hz": 10.0,
                "noise_ut": 0.6,
                "range_ut": (1300.0, 1300.0, 2500.0),
                "lsb_nt": 300.0,
                "gm_sigma_ut": 0.3,
                "gm_tau_s": 600.0,
            }
        ),
    }
)
_NOISE_KEYS = {"noise_ut": _UT, "noise_mgauss": _MGAUSS, "noise_nt_per_sqrt_hz": _NT}


def _axes(value: Any, positive: bool = False) -> tuple[float, float, float]:
    """One number for all three axes, or one per axis (x, y, z); >= 0 (> 0 if ``positive``)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        comps = (float(value),) * 3
    elif (
        isinstance(value, (list, tuple))
        and len(value) == 3
        and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in value)
    ):
        comps = tuple(float(c) for c in value)
    else:
        got = f"a list of {len(value)} item(s)" if isinstance(value, (list, tuple)) else None
        raise ValueError(
            f"must be a number or a list of 3 numbers (x, y, z), got {got or describe(value)}"
        )
    shown = num(value) if not isinstance(value, (list, tuple)) else str(list(value))
    if not all(math.isfinite(c) for c in comps):
        raise ValueError(f"must be finite, got {shown}")
    if positive and min(comps) <= 0:
        raise ValueError(f"must be > 0, got {shown}")
    if min(comps) < 0:
        raise ValueError(f"must be >= 0, got {shown}")
    return comps


def _matrix(value: Any) -> Any:
    """A 3x3 matrix of finite numbers, as a list of 3 rows."""
    rows = value if isinstance(value, (list, tuple)) else None
    if (
        rows is None
        or len(rows) != 3
        or not all(isinstance(r, (list, tuple)) and len(r) == 3 for r in rows)
        or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for r in rows for c in r)
    ):
        raise ValueError(
            f"must be a 3x3 matrix (a list of 3 rows of 3 numbers), got {describe(value)}"
        )
    return tuple(tuple(float(c) for c in r) for r in rows)


_Axes = Annotated[tuple[float, float, float], BeforeValidator(_axes)]
_PositiveAxes = Annotated[
    tuple[float, float, float], BeforeValidator(lambda v: _axes(v, positive=True))
]
_Matrix = Annotated[tuple[tuple[Real, Real, Real], ...], BeforeValidator(_matrix)]
_IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


class MagConfig(Clocked):
    """A magnetometer: rate, lever arm, iron, noise, drift, range and LSB (docs/sensors.md)."""

    preset: Literal["rm3100", "lis3mdl", "bmm150"] = "lis3mdl"
    rate_hz: Annotated[Real, Field(gt=0, le=MAX_RATE_HZ)]
    lever_arm_m: Vector3 = (0.0, 0.0, 0.0)
    hard_iron_ut: Vector3 = (0.0, 0.0, 0.0)
    soft_iron: _Matrix = _IDENTITY
    noise_ut: _Axes | None = None
    noise_mgauss: _Axes | None = None
    noise_nt_per_sqrt_hz: _Axes | None = None
    gm_sigma_ut: _Axes = (0.0, 0.0, 0.0)
    gm_tau_s: Positive = 600.0
    range_ut: _PositiveAxes | None = None
    lsb_nt: Positive | None = None
    clock: ClockConfig | None = None  # the sensor's own clock (imusim.sensors.clock)

    @model_validator(mode="before")
    @classmethod
    def _from_preset(cls, data: Any) -> Any:
        """Start from the preset's values; the keys given override them (one noise key)."""
        if not isinstance(data, dict):
            return data
        base = preset_values(data, MAG_PRESETS, "lis3mdl")
        if any(k in data for k in _NOISE_KEYS):
            for k in _NOISE_KEYS:
                base.pop(k, None)
        return {**base, **data}

    @model_validator(mode="after")
    def _check(self):
        problems = []
        given = [k for k in _NOISE_KEYS if getattr(self, k) is not None]
        if len(given) > 1:
            problems.append(
                ((), f"{given[0]} and {given[1]} both set the white noise: give only one of them")
            )
        s = np.array(self.soft_iron)
        if not np.all(np.isfinite(s)) or abs(np.linalg.det(s)) < 1e-6:
            problems.append(
                (
                    ("soft_iron",),
                    "must be an invertible 3x3 matrix near the identity (a field maps to a "
                    f"measurement one to one), got determinant {num(float(np.linalg.det(s)))}",
                )
            )
        if self.lsb_nt is not None and self.range_ut is not None:
            if self.lsb_nt * _NT > min(self.range_ut) * _UT:
                problems.append((("lsb_nt",), "must be smaller than the range"))
        if problems:
            raise issues(*problems)
        return self

    def noise_T(self) -> np.ndarray:
        """White noise per sample and axis [T]."""
        for key, factor in _NOISE_KEYS.items():
            value = getattr(self, key)
            if value is not None:
                sigma = np.array(value) * factor
                if key == "noise_nt_per_sqrt_hz":
                    # As for the IMU's densities (and Kalibr's): sigma = density sqrt(rate).
                    sigma = sigma * math.sqrt(self.rate_hz)
                return sigma
        return np.zeros(3)


class Magnetometer(AidingSensor):
    """The magnetometer of a profile's ``mag:`` block (:class:`MagConfig`)."""

    name = "mag"

    def __init__(self, config: MagConfig, seed: int, start, origin):
        super().__init__(config.rate_hz)
        self.use_clock(config.clock, seed)
        self.config = config
        self.start = start
        self.origin = origin
        self.lever = np.array(config.lever_arm_m, dtype=float)
        self.S = np.array(config.soft_iron, dtype=float)
        self.h = np.array(config.hard_iron_ut, dtype=float) * _UT
        self.sigma = config.noise_T()
        self.range = None if config.range_ut is None else np.array(config.range_ut) * _UT
        self.lsb = None if config.lsb_nt is None else config.lsb_nt * _NT
        self.white = stream(seed, "mag", "white")
        self.bias = GaussMarkov(
            stream(seed, "mag", "bias_gm"),
            np.array(config.gm_sigma_ut) * _UT,
            config.gm_tau_s,
            1.0 / config.rate_hz,
            3,
        )
        self.field = None  # the WMM along the run, built with the first window

    def _field(self, traj):
        from ..nav.geomag import FieldAlongPath

        def position(t):
            lat, lon, alt, _ = point_state(traj, t, self.lever)
            return lat, lon, alt

        t_last = max(self.grid.t_last, 1e-9)
        return FieldAlongPath(position, (0.0, t_last), timebase.decimal_year(self.start))

    def true_field_body(self, traj, t) -> np.ndarray:
        """The true field at the sensor, in body axes (FRD) [T], shape (n, 3)."""
        if self.field is None:
            self.field = self._field(traj)
        b_ned = self.field(t)  # in the sensor point's NED frame
        if np.any(self.lever):
            lat_p, lon_p, _, _ = point_state(traj, t, self.lever)
            lat, lon, _ = traj.position(t)
            b_ned = ned_to_ned(lat_p, lon_p, lat, lon, b_ned)
        return quat.rotate(quat.conjugate(traj.motion(t).q), b_ned)

    def measure(self, traj, lo, hi):
        n = hi - lo
        t = self.grid.time(np.arange(lo, hi))
        true = self.true_field_body(traj, t)
        bias = self.bias.next(n)
        m = true @ self.S.T + self.h + bias
        if np.any(self.sigma > 0):
            m = m + self.white.standard_normal((n, 3)) * self.sigma
        if self.range is not None:
            m = np.clip(m, -self.range, self.range)
        if self.lsb is not None:
            m = np.round(m / self.lsb) * self.lsb
        out = {"t": t}
        for i, a in enumerate("xyz"):
            out[f"m_{a}"] = m[:, i]
        for i, a in enumerate("xyz"):
            out[f"true_m_{a}"] = true[:, i]
        for i, a in enumerate("xyz"):
            out[f"true_bias_{a}"] = np.array(bias[:, i])
        return out

    def manifest_entry(self):
        from ..nav.geomag import declination_rad, field_ned_T, inclination_rad

        b0 = field_ned_T(*self.origin, timebase.decimal_year(self.start))[0]
        return {
            **self.config.model_dump(mode="json"),
            **self._epochs_entry(),
            "white_noise_T": self.sigma.tolist(),
            "gm_phi": self.bias.phi,
            "field_model": "WMM2025 (main field), evaluated on a 10 s grid along the run and "
            "interpolated by a cubic spline",
            "field_at_start_point": {
                "ned_T": b0.tolist(),
                "declination_rad": float(declination_rad(b0)[0]),
                "inclination_rad": float(inclination_rad(b0)[0]),
                "total_intensity_T": float(np.linalg.norm(b0)),
            },
            "model": "m = clip(S true_m + h + b + n, +-range), rounded to LSB; true_m = C_n^b B^n",
            "streams": [["mag", "white"], ["mag", "bias_gm"]],
        }


def problems(config: MagConfig, run: Run) -> list[tuple[tuple, str]]:
    """The field model must be installed, and the run must lie within its validity."""
    from ..nav.geomag import WMM_VALIDITY, years_after

    if importlib.util.find_spec("pygeomag") is None:
        return [
            (
                (),
                "the magnetometer's field model (WMM2025) needs the optional package pygeomag, "
                "which is not installed: pip install 'imusim[mag]'",
            )
        ]

    start = timebase.decimal_year(run.start)
    end = float(years_after(start, run.duration_s or 0.0))
    lo, hi = WMM_VALIDITY
    if not lo <= start <= end <= hi:
        return [
            (
                (),
                f"the magnetic field comes from WMM2025, valid from {lo:g}.0 to {hi:g}.0 "
                f"(2025-01-01 to 2030-01-01 UTC), but the run spans the decimal years "
                f"{start:.4f} to {end:.4f}: set start_time within the model's validity",
            )
        ]
    return []


def _tesla(what: str) -> dict[str, Column]:
    axes = {"x": "x (forward)", "y": "y (right)", "z": "z (down)"}
    return {a: Column("T", f"{what} along body {axis}, FRD", "FRD") for a, axis in axes.items()}


TABLE = Table(
    "mag",
    {
        "t": Column("s", "magnetometer epoch, time since the start of the run", "-"),
        **{
            f"m_{a}": c
            for a, c in _tesla(
                "measured magnetic flux density: soft iron, hard iron, drift, noise, range, LSB"
            ).items()
        },
        **{
            f"true_m_{a}": c
            for a, c in _tesla("true main field (WMM2025) at the sensor, without errors").items()
        },
        **{
            f"true_bias_{a}": c
            for a, c in _tesla("true drifting (Gauss-Markov) bias of the measurement").items()
        },
    },
)

PLUGIN = Plugin(
    key="mag",
    config=MagConfig,
    build=lambda config, seed, run: Magnetometer(config, seed, run.start, run.origin),
    summary="three-axis magnetometer: WMM2025 field in the body frame, hard and soft iron, "
    "noise, drift, range, LSB",
    tables=(TABLE,),
    problems=problems,
)
