"""Write trajectories/recorded_drive.csv, the recorded trajectory of trajectories/recorded.yaml.

The shipped ``recorded`` profile stands for a drive logged by a GNSS/INS reference system: a
CSV of time, latitude and longitude in degrees and height in metres at 10 Hz, in a logger's
own column names, with no attitude (imusim derives it from the fitted path).  The samples are
the truth of a short car run (pull away, a right turn, a left bend, a stop), evaluated at 10 Hz
by imusim itself and rounded as a logger prints them: 1e-9 deg (about 0.1 mm) and 0.1 mm of
height, rounding that ``position_noise_m`` in the profile tells the spline to smooth.

Run from the repository's root: ``python docs/examples/make_recorded_csv.py``.  It rewrites the
CSV (reproducibly: the truth is deterministic and the rounding is fixed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import imusim

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "trajectories" / "recorded_drive.csv"
#: Sampling rate of the "logger" [Hz]: a few hundred rows for a 45 s drive.
LOGGER_RATE_HZ = 10

DRIVE = {
    "name": "recorded-source",
    "vehicle": "car",
    "imu_rate_hz": LOGGER_RATE_HZ,
    "initial": {"lat_deg": 45.0703, "lon_deg": 7.6869, "alt_m": 239, "heading_deg": 60},
    "segments": [
        {"hold": {"duration_s": 2}},
        {"accelerate": {"to_speed_mps": 10, "accel_mps2": 1.5}},
        {"straight": {"duration_s": 8}},
        {"turn": {"angle_deg": 90, "rate_dps": 12}},
        {"straight": {"duration_s": 5}},
        {"turn": {"angle_deg": -40, "radius_m": 120}},
        {"straight": {"duration_s": 3}},
        {"accelerate": {"to_speed_mps": 0, "accel_mps2": 2.0}},
        {"hold": {"duration_s": 2}},
    ],
}


def main() -> None:
    truth = imusim.simulate(DRIVE).truth
    lines = ["time_s,latitude_deg,longitude_deg,height_m"]
    for t, lat, lon, alt in zip(
        truth["t"], np.degrees(truth["lat"]), np.degrees(truth["lon"]), truth["alt"], strict=True
    ):
        lines.append(f"{t:.2f},{lat:.9f},{lon:.9f},{alt:.4f}")
    OUT.write_text("\n".join(lines) + "\n", encoding="ascii")
    print(f"wrote {OUT.relative_to(ROOT)}: {len(truth)} rows, {truth['t'].iloc[-1]:.1f} s")


if __name__ == "__main__":
    main()
