"""Kalibr's ``imu.yaml``: the IMU's noise densities and bias random walks, and its rate.

The terms come from :meth:`imusim.sensors.noise.NoiseModel.kalibr` (one definition, shared with the
EuRoC ``sensor.yaml``): the white-noise density N [unit/sqrt(Hz)] and, for the bias, the random
walk sqrt(K^2 + 2 sigma^2 / tau) [unit/sqrt(s)] of a Gauss-Markov bias of sigma and tau plus a
random walk K, the largest axis of each triad.  ``docs/export.md`` says what the mapping keeps
and what it loses.  An ideal IMU has no noise: every term is 0.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .errors import ExportError
from .ros import IMU_TOPICS
from .text import yaml_number

__all__ = ["OPTIONS", "TERMS", "check", "kalibr_terms", "write"]

#: ``imu_orientation`` says which IMU topic of the rosbag2 export Kalibr reads: the one that
#: export writes with the same option (``/imu/data_raw``, or ``/imu/data`` with ``truth``).
OPTIONS: dict[str, Any] = {"imu_orientation": "none"}

#: Kalibr's keys, in its file's order, with their units.
TERMS = {
    "accelerometer_noise_density": "m/s^2/sqrt(Hz)",
    "accelerometer_random_walk": "m/s^3/sqrt(Hz)",
    "gyroscope_noise_density": "rad/s/sqrt(Hz)",
    "gyroscope_random_walk": "rad/s^2/sqrt(Hz)",
}
#: The IMU topic of the rosbag2 export by default, which Kalibr reads the measurements from.
ROSTOPIC = IMU_TOPICS["none"]


def kalibr_terms(source) -> dict[str, float]:
    """The four noise terms and ``update_rate`` [Hz] of the dataset's IMU."""
    terms = dict(source.noise().kalibr())
    # An ideal IMU has no triads, so the noise model gives no rate: it is the IMU rate anyway.
    terms.setdefault("update_rate", source.imu_rate_hz)
    return terms


def check(source, options: Mapping[str, Any]) -> dict[str, Any]:
    opts = {**OPTIONS, **options}
    if opts["imu_orientation"] not in IMU_TOPICS:
        raise ExportError(
            f"kalibr imu_orientation (--imu-orientation) {opts['imu_orientation']!r} is not "
            "known; it is the rosbag2 export's option whose IMU topic imu.yaml names: none "
            f"({IMU_TOPICS['none']}, the default) or truth ({IMU_TOPICS['truth']}). Nothing "
            "was written."
        )
    return opts


def imu_yaml(source, imu_orientation: str = "none") -> str:
    """The text of Kalibr's imu.yaml for the dataset's IMU; ``rostopic`` is the rosbag2
    export's IMU topic for the same ``imu_orientation``."""
    k = kalibr_terms(source)
    lines = [
        "# imusim export: Kalibr IMU noise model (docs/export.md).",
        "# noise_density: the white noise N (ADEV at 1 s); random_walk: sqrt(K^2 + 2 sigma^2 /",
        "# tau) of the Gauss-Markov bias (sigma, tau) and its random walk K; largest axis.",
        "",
        "#Accelerometers",
        f"accelerometer_noise_density: {yaml_number(k['accelerometer_noise_density'])}"
        "  # [m/s^2/sqrt(Hz)] continuous-time noise density",
        f"accelerometer_random_walk: {yaml_number(k['accelerometer_random_walk'])}"
        "  # [m/s^3/sqrt(Hz)] bias random walk",
        "",
        "#Gyroscopes",
        f"gyroscope_noise_density: {yaml_number(k['gyroscope_noise_density'])}"
        "  # [rad/s/sqrt(Hz)] continuous-time noise density",
        f"gyroscope_random_walk: {yaml_number(k['gyroscope_random_walk'])}"
        "  # [rad/s^2/sqrt(Hz)] bias random walk",
        "",
        f"rostopic: {IMU_TOPICS[imu_orientation]}  # the IMU topic of imusim's rosbag2 export"
        f" (imu_orientation {imu_orientation})",
        f"update_rate: {yaml_number(k['update_rate'])}  # [Hz]",
        "",
    ]
    return "\n".join(lines)


def write(source, work, opts: Mapping[str, Any], progress) -> dict[str, Any]:
    """Write ``work/imu.yaml``; return the marker info."""
    work.mkdir()
    (work / "imu.yaml").write_text(imu_yaml(source, opts["imu_orientation"]), encoding="utf-8")
    progress.update(progress.total)
    return {
        "imu_orientation": opts["imu_orientation"],
        "rostopic": IMU_TOPICS[opts["imu_orientation"]],
    }


def progress_total(source) -> int:
    """The progress total: one step (nothing is streamed)."""
    return 1
