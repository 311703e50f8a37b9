"""The triad keys of the IMU's physics beyond its biases: temperature coefficients and the
acceleration effects (docs/imu-physics.md).

They are keys of the ``imu.accelerometer`` / ``imu.gyroscope`` mappings like the others, so they
are checked, merged with a preset and resolved by :mod:`imusim.sensors.imu.params`; this module
only lists them (as plain rows, so that it imports nothing of ``params``) and adds the one
kind of value the older keys lack: ``"full"``, a 3x3 matrix whose diagonal may be non-zero
(the gyro g-sensitivity).  Every one is a per-unit constant and follows the triad's
``static_errors`` as the scale factor does: with ``random`` (the default) the value is the
1-sigma of a per-run draw (>= 0), with ``fixed`` the signed value itself.  The resolved SI
values are ``TriadParams.extra`` (and ``TriadParams.g_sensitivity``).
"""

from __future__ import annotations

import math

from ...core.messages import describe, num

__all__ = [
    "EXTRA_NAMES",
    "extra_manifest",
    "extra_params",
    "full_matrix",
    "full_problem",
    "is_number",
    "matrix_form",
    "matrix_items",
]

_G0 = 9.80665  # standard gravity, a unit here (g, ug)
_DPH = math.pi / 180.0 / 3600.0  # deg/h -> rad/s
_UG = 1e-6 * _G0

#: The SI names of the new parameters (the keys of ``TriadParams.extra``).
EXTRA_NAMES = (
    "bias_tempco",
    "scale_factor_tempco",
    "g_sensitivity",
    "g2_sensitivity",
    "scale_factor_g_sensitivity",
    "nonlinearity",
    "asymmetry",
    "cross_coupling",
)


def extra_params(sensor: str, make) -> tuple:
    """The new parameters of ``sensor`` as ``make(name, unit, keys, kind, group, what)``."""
    acc = sensor == "accelerometer"
    rate = "m/s^2" if acc else "rad/s"
    if acc:
        bias = {"bias_tempco_ug_per_c": _UG, "bias_tempco_mg_per_c": 1e-3 * _G0}
        bias["bias_tempco_mps2_per_c"] = 1.0
    else:
        bias = {"bias_tempco_deg_per_h_per_c": _DPH, "bias_tempco_dps_per_c": math.pi / 180.0}
        bias["bias_tempco_rad_per_s_per_c"] = 1.0
    rows = [
        (
            "bias_tempco",
            f"{rate}/degC",
            bias,
            "static",
            "bias_tempco",
            "bias temperature coefficient",
        ),
        (
            "scale_factor_tempco",
            "1/degC",
            {"scale_factor_tempco_ppm_per_c": 1e-6},
            "static",
            "scale_factor_tempco",
            "scale-factor temperature coefficient",
        ),
    ]
    if acc:
        # ppm/g and ug/g^2 are the same coefficient: 1e-6 f (f / g) = (1e-6 / g) f^2.
        quad = {"nonlinearity_ug_per_g2": _UG / _G0**2, "nonlinearity_ppm_per_g": 1e-6 / _G0}
        rows += [
            ("nonlinearity", "1/(m/s^2)", quad, "static", "nonlinearity", "nonlinearity"),
            (
                "asymmetry",
                "1",
                {"asymmetry_ppm": 1e-6},
                "static",
                "asymmetry",
                "scale-factor asymmetry",
            ),
            (
                "cross_coupling",
                "1/(m/s^2)",
                {"cross_coupling_ug_per_g2": _UG / _G0**2},
                "matrix",
                "cross_coupling",
                "cross-axis coupling",
            ),
        ]
    else:
        rows += [
            (
                # ppm/(deg/s): 1e-6 w (w / (deg/s)), the accelerometer's ppm/g for the rate.
                "nonlinearity",
                "1/(rad/s)",
                {"nonlinearity_ppm_per_dps": 1e-6 / (math.pi / 180.0)},
                "static",
                "nonlinearity",
                "nonlinearity",
            ),
            (
                "g_sensitivity",
                "rad/s/(m/s^2)",
                {"g_sensitivity_deg_per_h_per_g": _DPH / _G0},
                "full",
                "g_sensitivity",
                "g-sensitivity",
            ),
            (
                "g2_sensitivity",
                "rad/s/(m/s^2)^2",
                {"g2_sensitivity_deg_per_h_per_g2": _DPH / _G0**2},
                "full",
                "g2_sensitivity",
                "g^2-sensitivity",
            ),
            (
                # The scale factor's change with the specific force: w_i (S f)_i.
                "scale_factor_g_sensitivity",
                "1/(m/s^2)",
                {"scale_factor_g_sensitivity_ppm_per_g": 1e-6 / _G0},
                "full",
                "scale_factor_g_sensitivity",
                "scale-factor g-sensitivity",
            ),
        ]
    return tuple(make(*row) for row in rows)


def is_number(v) -> bool:
    """Whether ``v`` is a finite int or float (not a bool)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def matrix_form(value) -> str | None:
    """How a 3x3 key's value is written: ``"number"``, ``"axes"`` (3 numbers), ``"matrix"``
    (3 rows of 3 numbers), or None for anything else."""
    if is_number(value):
        return "number"
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        return None
    if all(map(is_number, value)):
        return "axes"
    if all(isinstance(r, (list, tuple)) and len(r) == 3 for r in value) and all(
        is_number(c) for r in value for c in r
    ):
        return "matrix"
    return None


def matrix_items(value) -> list:
    """The numbers of a value of :func:`matrix_form` (flattened)."""
    form = matrix_form(value)
    if form == "number":
        return [value]
    return list(value) if form == "axes" else [c for r in value for c in r]


def full_problem(value, fixed: bool) -> str | None:
    """What is wrong with a full 3x3 value (a number or 3 for the diagonal, or a 3x3 matrix)."""
    if matrix_form(value) is not None:
        items = matrix_items(value)
    else:
        return (
            "must be a number (the diagonal: each axis to the input along itself), a list of 3 "
            "numbers (the diagonal, x y z) or a 3x3 matrix (row i: axis i's sensitivity to the "
            f"input along x, y, z), got {describe(value)}"
        )
    if not fixed and any(v < 0 for v in items):
        shown = num(value) if is_number(value) else str(value)
        return (
            f"must be >= 0, got {shown}: with static_errors: random (the default) every element "
            "is the 1-sigma of a per-run draw; use static_errors: fixed to give the signed "
            "matrix itself"
        )
    return None


def full_matrix(value, factor: float) -> tuple:
    """A full 3x3 value in SI (a number or 3 numbers set the diagonal)."""
    if isinstance(value, (list, tuple)) and isinstance(value[0], (list, tuple)):
        return tuple(tuple(float(c) * factor for c in r) for r in value)
    d = [float(value) * factor] * 3 if is_number(value) else [float(v) * factor for v in value]
    return tuple(tuple(d[i] if i == j else 0.0 for j in range(3)) for i in range(3))


def extra_manifest(extra) -> dict:
    """The new parameters in SI, as the manifest records them (only those given)."""
    return {
        k: [list(r) for r in v] if isinstance(v[0], tuple) else list(v) for k, v in extra.items()
    }
