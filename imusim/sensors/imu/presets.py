"""IMU grade presets: five datasheets, in datasheet units, as a profile would write them.

``temperature_sensor_lsb_c`` and ``temperature_sensor_offset_c`` are the part's temperature-sensor
resolution and the 1-sigma of its offset, taken when the profile's ``imu.temperature`` block gives
none; the temperature coefficients act only with such a block (without one the run has no
temperature).

``docs/imu-errors.md`` gives, per value, whether it is the datasheet's or an assumption
(correlation times and averaging times, for instance, are on no datasheet).  A bias instability
the datasheet states (the ASM330LHH's gyros, ADIS16465, HG4930) is a flicker floor
(``flicker_bias_instability_*``, flat from 1 s to 10^4 s); an assumed one (BMI088, the ASM330LHH's
accelerometers) stays the single Gauss-Markov bias peaking at its assumed averaging time, and so
does the HG9900's 1-sigma bias, which is no Allan floor.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

__all__ = ["GRADES", "PRESETS", "freeze", "thaw"]


def freeze(value):
    if isinstance(value, Mapping):
        return MappingProxyType({k: freeze(v) for k, v in value.items()})
    if isinstance(value, (list, tuple)):
        return tuple(freeze(v) for v in value)
    return value


def thaw(value):
    """A :func:`freeze` value as plain dicts and lists again (a profile's own form)."""
    if isinstance(value, Mapping):
        return {k: thaw(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [thaw(v) for v in value]
    return value


#: Grade presets in datasheet units, as a profile would write them (read-only). "part" names the
#: datasheet; docs/imu-errors.md gives, per value, whether it is the datasheet's or an assumption
#: (correlation times and averaging times, for instance, are on no datasheet).
PRESETS: Mapping[str, Mapping[str, Any]] = freeze(
    {
        "ideal": {
            "part": "none: an error-free IMU (imu == truth)",
            "accelerometer": {},
            "gyroscope": {},
        },
        "consumer": {
            "part": "Bosch Sensortec BMI088 (consumer MEMS, drones and robots)",
            "temperature_sensor_lsb_c": 0.125,
            "temperature_sensor_offset_c": 1.0,
            # Taken with ``imu.sampling: grade``: the gyro's 2000 Hz with its widest bandwidth,
            # 523 Hz; the accelerometer's widest, 280 Hz (x, y; 245 Hz on z) at its 1600 Hz,
            # here at the gyro's rate (one internal rate). The filter's order is assumed.
            "sampling": {
                "odr_hz": 2000.0,
                "filter": "butterworth",
                "order": 2,
                "gyroscope": {"bandwidth_hz": 523.0},
                "accelerometer": {"bandwidth_hz": 280.0},
            },
            "accelerometer": {
                "noise_density_ug_per_sqrt_hz": [160.0, 160.0, 190.0],
                "bias_instability_ug": 50.0,
                "bias_instability_tau_s": 100.0,
                "turn_on_bias_mg": 20.0,
                "scale_factor_ppm": 5000.0,
                "misalignment_mrad": 5.0,
                "range_g": 24.0,
                "bias_tempco_mg_per_c": 0.2,
                "scale_factor_tempco_ppm_per_c": 20.0,
                # 0.5 % of full scale at +-3 g, the only range the data sheet gives it for:
                # K2 = 2 NL / FS for a quadratic's deviation from its best straight line.
                "nonlinearity_ppm_per_g": 3333.0,
            },
            "gyroscope": {
                "noise_density_dps_per_sqrt_hz": 0.014,
                "bias_instability_deg_per_h": 5.0,
                "bias_instability_tau_s": 100.0,
                "turn_on_bias_dps": 1.0,
                "scale_factor_ppm": 10000.0,
                "misalignment_mrad": 5.0,
                "range_dps": 2000.0,
                "bias_tempco_dps_per_c": 0.015,
                "scale_factor_tempco_ppm_per_c": 300.0,
                # The datasheet's maximum, 0.1 (deg/s)/g on every axis, is 3 sigma there.
                "g_sensitivity_deg_per_h_per_g": [[120.0] * 3] * 3,
                # 0.05 % of full scale at +-2000 deg/s: K2 = 2 NL / FS.
                "nonlinearity_ppm_per_dps": 0.5,
            },
        },
        "automotive": {
            "part": "STMicroelectronics ASM330LHH (automotive MEMS IMU, dead reckoning, V2X)",
            "temperature_sensor_lsb_c": 1.0 / 256.0,
            # The offset's limits, +-15 degC, as 3 sigma.
            "temperature_sensor_offset_c": 5.0,
            # Taken with ``imu.sampling: grade``: the part filters at its output data rate. The
            # gyros' LPF2 (fixed, table 16; LPF1 off, its default) and the accelerometers'
            # LPF1 at ODR / 2 (table 58, LPF2 off, its default), from the 6667 Hz top rate;
            # at 6667 Hz both sit at the internal Nyquist frequency and pass the samples. The
            # filters' order is assumed.
            "sampling": {
                "odr_hz": 6667.0,
                "filter": "butterworth",
                "order": 2,
                "rates": {
                    rate: {
                        "gyroscope": {"bandwidth_hz": gyro_hz} if gyro_hz else {"filter": "none"},
                        "accelerometer": (
                            {"bandwidth_hz": rate / 2} if gyro_hz else {"filter": "none"}
                        ),
                    }
                    for rate, gyro_hz in (
                        (12.5, 4.3),
                        (26.0, 8.3),
                        (52.0, 16.7),
                        (104.0, 33.0),
                        (208.0, 67.0),
                        (416.0, 133.0),
                        (833.0, 267.0),
                        (1667.0, 539.0),
                        (3333.0, 1137.0),
                        (6667.0, None),
                    )
                },
            },
            "accelerometer": {
                "noise_density_ug_per_sqrt_hz": 60.0,
                "bias_instability_ug": 40.0,
                "bias_instability_tau_s": 100.0,
                "turn_on_bias_mg": 10.0,
                # The sensitivity tolerance, +-5 % at component level, as 3 sigma, and the
                # cross-axis sensitivity, 1 % typical, as 1 sigma (10 mrad).
                "scale_factor_ppm": 16667.0,
                "misalignment_mrad": 10.0,
                "range_g": 8.0,
                "bias_tempco_mg_per_c": 0.1,
                "scale_factor_tempco_ppm_per_c": 100.0,
            },
            "gyroscope": {
                "arw_deg_per_sqrt_h": 0.21,
                "flicker_bias_instability_deg_per_h": 3.0,
                "flicker_tau_min_s": 1.0,
                "flicker_tau_max_s": 10000.0,
                "turn_on_bias_dps": 0.3,
                "scale_factor_ppm": 16667.0,
                "misalignment_mrad": 10.0,
                "range_dps": 250.0,
                "bias_tempco_dps_per_c": 0.005,
                "scale_factor_tempco_ppm_per_c": 70.0,
                # 0.01 % of full scale at +-2000 deg/s, the table's condition: K2 = 2 NL / FS.
                "nonlinearity_ppm_per_dps": 0.1,
            },
        },
        "industrial": {
            "part": "Analog Devices ADIS16465-1 (industrial MEMS IMU, +-125 deg/s)",
            "temperature_sensor_lsb_c": 0.1,
            # "Output = 0x0000 at 0 degC (+-5 degC)": the +-5 degC as 3 sigma.
            "temperature_sensor_offset_c": 1.667,
            # Taken with ``imu.sampling: grade``: 2000 SPS and the -3 dB bandwidths, 550 Hz
            # (gyros) and 600 Hz (accelerometers); the filter's order is assumed.
            "sampling": {
                "odr_hz": 2000.0,
                "filter": "butterworth",
                "order": 2,
                "gyroscope": {"bandwidth_hz": 550.0},
                "accelerometer": {"bandwidth_hz": 600.0},
            },
            "accelerometer": {
                "vrw_mps_per_sqrt_h": 0.012,
                "flicker_bias_instability_ug": 3.6,
                "flicker_tau_min_s": 1.0,
                "flicker_tau_max_s": 10000.0,
                "turn_on_bias_mg": 2.0,
                "scale_factor_ppm": 2500.0,
                "misalignment_deg": 0.05,
                "range_g": 8.0,
                # 0.5 % (x) and 1.5 % (y, z) of full scale at +-8 g, K2 = 2 NL / FS.
                "nonlinearity_ppm_per_g": [1250.0, 3750.0, 3750.0],
            },
            "gyroscope": {
                "arw_deg_per_sqrt_h": 0.15,
                "flicker_bias_instability_deg_per_h": 2.0,
                "flicker_tau_min_s": 1.0,
                "flicker_tau_max_s": 10000.0,
                "turn_on_bias_dps": 0.2,
                "scale_factor_ppm": 2500.0,
                "misalignment_deg": 0.05,
                "range_dps": 125.0,
                # "Linear acceleration effect, any direction, 1 sigma": 0.009 (deg/s)/g.
                "g_sensitivity_deg_per_h_per_g": [[32.4] * 3] * 3,
                # Vibration rectification, 0.0005 (deg/s)/g^2 (2 g rms, 50 Hz to 2 kHz).
                "g2_sensitivity_deg_per_h_per_g2": [[1.8] * 3] * 3,
                # 0.2 % of full scale at +-125 deg/s: K2 = 2 NL / FS.
                "nonlinearity_ppm_per_dps": 32.0,
            },
        },
        "tactical": {
            "part": "Honeywell HG4930CA51 (tactical MEMS IMU, class C)",
            "temperature_sensor_lsb_c": 1.0,
            # Taken with ``imu.sampling: grade``: "sampled at 1800 Hz and then summed" into the
            # 100 Hz navigation data; the rate is the sum's mean (a sinc of order 1).
            "sampling": {"odr_hz": 1800.0, "filter": "sinc", "order": 1, "increments": "summed"},
            "accelerometer": {
                "vrw_mps_per_sqrt_h": 0.03,
                "flicker_bias_instability_ug": 25.0,
                "flicker_tau_min_s": 1.0,
                "flicker_tau_max_s": 10000.0,
                "turn_on_bias_mg": 1.7,
                "scale_factor_ppm": 600.0,
                "misalignment_mrad": 0.5,
                "range_g": 20.0,
                # The scale-factor linearity, 100 ppm (1 sigma), read as of full scale, as the
                # other parts' nonlinearity: K2 = 2 L / FS.
                "nonlinearity_ppm_per_g": 10.0,
            },
            "gyroscope": {
                "arw_deg_per_sqrt_h": 0.04,
                "flicker_bias_instability_deg_per_h": 0.25,
                "flicker_tau_min_s": 1.0,
                "flicker_tau_max_s": 10000.0,
                "turn_on_bias_deg_per_h": 7.0,
                "scale_factor_ppm": 600.0,
                "misalignment_mrad": 0.5,
                "range_dps": 400.0,
                "g_sensitivity_deg_per_h_per_g": [[0.5] * 3] * 3,
                # The scale-factor linearity, 100 ppm (1 sigma), as the accelerometers'.
                "nonlinearity_ppm_per_dps": 0.5,
                # Scale-factor g-sensitivity (1 sigma): x < 25, y and z < 5 ppm/g, to a force
                # in no stated direction: every element of the axis's row, as the bias's.
                "scale_factor_g_sensitivity_ppm_per_g": [[25.0] * 3, [5.0] * 3, [5.0] * 3],
            },
        },
        "navigation": {
            "part": "Honeywell HG9900 (navigation-grade ring-laser-gyro IMU)",
            "accelerometer": {
                "vrw_mps_per_sqrt_h": 0.003,
                "gm_sigma_ug": 25.0,
                "tau_s": 3600.0,
                "scale_factor_ppm": 100.0,
                "misalignment_mrad": 0.02,
            },
            "gyroscope": {
                "arw_deg_per_sqrt_h": 0.002,
                "gm_sigma_deg_per_h": 0.0035,
                "tau_s": 3600.0,
                "scale_factor_ppm": 5.0,
                "misalignment_mrad": 0.01,
            },
        },
    }
)
#: The preset names, for ``--imu GRADE`` and ``imu: {grade: ...}``.
GRADES = tuple(PRESETS)
