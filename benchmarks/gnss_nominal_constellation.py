"""Write the nominal GPS constellation that ``gnss_raw:`` ships (sensors/gnss_raw/nominal_gps.csv).

Run ``python benchmarks/gnss_nominal_constellation.py`` from the checkout; it rewrites the CSV.
No download: every number is written here.

Source of the numbers
---------------------
* Orbit shape: the GPS Standard Positioning Service Performance Standard (SPS PS, 4th edition,
  2008), section 3.2 and Table 3.2-1 "Baseline 24-Slot Constellation": six orbital planes
  A..F whose ascending nodes are 60 deg apart, inclination 55 deg, semi-major axis 26 559.7 km
  (half a sidereal day), four baseline slots per plane.  The slot phasings below are the
  table's arguments of latitude as far as recalled for this script (they are not checked
  against a copy of the table here); the right ascensions 272.847 deg + k 60 deg are used as
  the longitudes of the ascending node at the reference week's start (broadcast Omega0), so
  the constellation as a whole is turned about the pole against the real one by an arbitrary
  angle.  What matters for a simulation - six planes, 55 deg, four or more satellites each,
  8 to 12 in view - is nominal.
* The seven satellites beyond the 24 baseline slots (PRN 25..31) are spares placed half-way
  between two baseline slots of planes A..F and B, as the operational constellation of about
  31 satellites has them (expandable and spare slots); their exact places are this script's.
* Eccentricity 0.002..0.014, argument of perigee, harmonic corrections (|Cuc|, |Cus| ~ 1e-6 rad,
  |Crc|, |Crs| ~ 10..250 m, |Cic|, |Cis| ~ 1e-7 rad), Delta n ~ 4.5e-9 rad/s, Omega dot
  -8.0e-9 rad/s, IDOT ~ 1e-10 rad/s, clock af0 |.| < 5e-4 s, af1 |.| < 1e-11, TGD ~ -1e-8 .. 1e-8 s:
  drawn uniformly in the ranges typical of broadcast GPS ephemerides (IS-GPS-200 Table
  20-III gives the fields and their scale factors; the magnitudes are those of routine
  broadcast messages), from a fixed seed so that the file is reproducible.

Every value is rounded to the 13 significant digits a RINEX D19.12 field carries, so that the
navigation file imusim exports holds exactly the orbits the observations were made from.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "imusim" / "sensors" / "gnss_raw" / "nominal_gps.csv"
#: Reference epoch of the table: GPS week 2348 (starting 2025-01-05T00:00:00 GPS), toe 0 s.
REF_WEEK = 2348
MU = 3.986005e14  # IS-GPS-200 value [m^3/s^2]
A_M = 26_559_700.0
# SPS PS Table 3.2-1: per plane the arguments of latitude [deg] of slots 1..4.
SLOTS = {
    "A": (268.126, 161.786, 11.676, 41.806),
    "B": (80.956, 173.336, 309.976, 204.376),
    "C": (111.876, 11.796, 339.666, 241.556),
    "D": (135.226, 265.446, 35.156, 167.356),
    "E": (197.046, 302.596, 66.066, 333.686),
    "F": (238.886, 345.226, 105.206, 135.346),
}
RAAN_DEG = {p: 272.847 + 60.0 * k for k, p in enumerate("ABCDEF")}
#: Spares (plane, argument of latitude [deg]): half-way between two baseline slots.
SPARES = (
    ("A", 101.7),
    ("B", 257.2),
    ("C", 61.7),
    ("D", 100.3),
    ("E", 19.0),
    ("F", 290.1),
    ("B", 27.5),
)

FIELDS = (
    "prn",
    "slot",
    "sqrt_a",
    "e",
    "i0",
    "omega0",
    "omega",
    "m0",
    "omega_dot",
    "idot",
    "delta_n",
    "cuc",
    "cus",
    "crc",
    "crs",
    "cic",
    "cis",
    "af0",
    "af1",
    "af2",
    "tgd",
)


def rinex_round(x: float) -> float:
    """x as a RINEX D19.12 field stores it (13 significant digits)."""
    return float(f"{x:.12E}")


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def main() -> None:
    rng = np.random.default_rng(20250105)
    sats = [(p, s + 1, u) for p, us in SLOTS.items() for s, u in enumerate(us)]
    sats += [(p, 5 + k, u) for k, (p, u) in enumerate(SPARES)]
    rows = []
    for prn, (plane, slot, u_deg) in enumerate(sats, start=1):
        e = rng.uniform(0.002, 0.014)
        omega = rng.uniform(-math.pi, math.pi)
        # Argument of latitude u = omega + true anomaly; at e ~ 0.01 mean ~ true anomaly to 1 deg.
        m0 = wrap(math.radians(u_deg) - omega)
        row = {
            "prn": prn,
            "slot": f"{plane}{slot}",
            "sqrt_a": math.sqrt(A_M + rng.uniform(-2000.0, 2000.0)),
            "e": e,
            "i0": math.radians(55.0 + rng.uniform(-1.5, 1.5)),
            "omega0": wrap(math.radians(RAAN_DEG[plane] + rng.uniform(-1.0, 1.0))),
            "omega": omega,
            "m0": m0,
            "omega_dot": -8.0e-9 + rng.uniform(-3e-10, 3e-10),
            "idot": rng.uniform(-3e-10, 3e-10),
            "delta_n": 4.5e-9 + rng.uniform(-5e-10, 5e-10),
            "cuc": rng.uniform(-5e-6, 5e-6),
            "cus": rng.uniform(-5e-6, 5e-6) + 5e-6,
            "crc": rng.uniform(150.0, 300.0),
            "crs": rng.uniform(-120.0, 120.0),
            "cic": rng.uniform(-2e-7, 2e-7),
            "cis": rng.uniform(-2e-7, 2e-7),
            "af0": rng.uniform(-5e-4, 5e-4),
            "af1": rng.uniform(-1e-11, 1e-11),
            "af2": 0.0,
            "tgd": rng.uniform(-1.2e-8, 1.2e-8),
        }
        rows.append(row)
    lines = [
        "# Nominal GPS constellation for imusim's gnss_raw sensor, written by",
        "# benchmarks/gnss_nominal_constellation.py (its docstring gives the sources).",
        f"# reference_week = {REF_WEEK}; toe = toc = 0 s of that week (GPS time)",
        "# valid_from = 2020-01-01; valid_until = 2036-01-01 (UTC start of a run)",
        "# Units: radians, rad/s, m, s, s/s, s/s^2; sqrt_a in m^0.5.",
        ",".join(FIELDS),
    ]
    for row in rows:
        lines.append(
            ",".join(
                str(row[f]) if f in ("prn", "slot") else f"{rinex_round(row[f]):.12E}"
                for f in FIELDS
            )
        )
    OUT.write_text("\n".join(lines) + "\n")
    print(f"wrote {OUT} ({len(rows)} satellites)")


if __name__ == "__main__":
    main()
