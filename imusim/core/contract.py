"""The data contract: what a table and a column are, the two core tables, and the conventions.

Every file a dataset holds is described by a :class:`Table`: its columns in order, each with its
unit (SI and radians), a one-line description, its frame, its type and whether it may be null.
The writer stores these in each Parquet field's metadata, so that a file read alone still says
what it holds.  ``truth`` and ``imu`` are the core tables, written for every run; each sensor
plug-in declares its own tables beside its model (:mod:`imusim.sensors`).

:func:`conventions` gives the machine-readable statement of the conventions (frames, units,
ellipsoid, gravity, IMU) written into every manifest and every Parquet file; the sensor plug-ins
contribute their lines under ``"aiding"``.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

__all__ = [
    "CONVENTIONS",
    "IMU",
    "IMU_COLUMNS",
    "TRUTH",
    "TRUTH_COLUMNS",
    "Column",
    "Table",
    "conventions",
    "imu_output_columns",
    "position_velocity",
]


@dataclass(frozen=True)
class Column:
    """One column of a table: ``unit`` (SI / rad), one-line ``description`` and ``frame``.

    ``bool`` columns are stored as Parquet booleans, all others as float64; ``nullable`` float
    columns store NaN as a Parquet null (no value, e.g. no GNSS fix).  ``added`` says when a
    column was added to an existing table: a dataset written before it lacks the column and is
    still valid (the contract grows by addition).
    """

    unit: str
    description: str
    frame: str
    bool: bool = False
    nullable: bool = False
    added: str | None = None

    def metadata(self) -> dict[str, str]:
        """The Parquet field metadata."""
        return {"unit": self.unit, "description": self.description, "frame": self.frame}


@dataclass(frozen=True)
class Table:
    """A table of a dataset (``<name>.parquet``): its columns in file order.

    ``long`` tables hold several rows per epoch (one per satellite of ``gnss_raw``): their
    ``t`` is non-decreasing instead of strictly increasing.
    """

    name: str
    columns: dict[str, Column]
    long: bool = False

    @property
    def column_names(self) -> list[str]:
        return list(self.columns)

    def as_written(self, names) -> Table:
        """The table as a file with columns ``names`` holds it: without the columns added after
        the file was written (those it lacks)."""
        present = set(names)
        return Table(
            self.name,
            {c: col for c, col in self.columns.items() if c in present or col.added is None},
            self.long,
        )


_AXES = {"x": "x (forward)", "y": "y (right)", "z": "z (down)"}
_NED = {"n": "north", "e": "east", "d": "down"}

#: The time column of the IMU tables.
TIME = Column("s", "time since the start of the run", "-")


def imu_output_columns(source: str) -> dict[str, Column]:
    """The IMU-output columns f, w, dv, dtheta, shared by truth (ideal) and imu (measured)."""
    cols: dict[str, Column] = {}
    for a, axis in _AXES.items():
        cols[f"f_{a}"] = Column(
            "m/s^2", f"{source} specific force f_ib^b along body {axis}, FRD, sampled at t", "FRD"
        )
    for a, axis in _AXES.items():
        cols[f"w_{a}"] = Column(
            "rad/s", f"{source} angular rate w_ib^b about body {axis}, FRD, sampled at t", "FRD"
        )
    for a, axis in _AXES.items():
        cols[f"dv_{a}"] = Column(
            "m/s",
            f"{source} velocity increment, integral of f_ib^b along body {axis} over "
            "(t_{k-1}, t_k], FRD; zero in row 0",
            "FRD",
        )
    for a, axis in _AXES.items():
        cols[f"dtheta_{a}"] = Column(
            "rad",
            f"{source} angle increment, integral of w_ib^b about body {axis} over "
            "(t_{k-1}, t_k], FRD; zero in row 0",
            "FRD",
        )
    return cols


def position_velocity(where: str, nullable: bool = False) -> dict[str, Column]:
    """Geodetic position and NED velocity columns of a point (``where`` names it)."""
    null = "; null when valid is false" if nullable else ""
    cols = {
        "lat": Column("rad", f"geodetic latitude{where}, WGS-84{null}", "WGS-84", False, nullable),
        "lon": Column("rad", f"geodetic longitude{where}, WGS-84{null}", "WGS-84", False, nullable),
        "alt": Column(
            "m",
            f"ellipsoidal height{where} above the WGS-84 ellipsoid{null}",
            "WGS-84",
            False,
            nullable,
        ),
    }
    for c, name in _NED.items():
        cols[f"v_{c}"] = Column(
            "m/s",
            f"velocity relative to the Earth v_eb^n{where}, {name} component, NED{null}",
            "NED",
            False,
            nullable,
        )
    return cols


# What the true bias columns hold (imusim.sensors.imu, docs/imu-errors.md).
_BIAS = (
    ": turn-on + Gauss-Markov + random-walk bias b(t) at t (the rate sample carries b(t_k), the "
    "increment dt (b(t_{k-1}) + b(t_k)) / 2); excludes white noise, scale factor, misalignment, "
    "saturation and quantization; zero for an ideal IMU"
)


def _attitude() -> dict[str, Column]:
    euler = "z-y-x Euler angle of the body relative to NED"
    quaternion = "true attitude quaternion, {} part; rotates body vectors into NED (T_b^n)"
    return {
        "roll": Column("rad", f"true roll, {euler}", "FRD->NED"),
        "pitch": Column("rad", f"true pitch, {euler}", "FRD->NED"),
        "yaw": Column("rad", f"true yaw (heading), {euler}, in (-pi, pi]", "FRD->NED"),
        "q_w": Column("1", quaternion.format("scalar"), "FRD->NED"),
        **{f"q_{a}": Column("1", quaternion.format(a), "FRD->NED") for a in "xyz"},
    }


#: One row per IMU epoch: true state, ideal IMU output, true sensor errors.
TRUTH = Table(
    "truth",
    {
        "t": TIME,
        **position_velocity(""),
        **_attitude(),
        **imu_output_columns("ideal (error-free)"),
        **{
            f"b_a_{a}": Column(
                "m/s^2", f"true accelerometer bias along body {axis}, FRD{_BIAS}", "FRD"
            )
            for a, axis in _AXES.items()
        },
        **{
            f"b_g_{a}": Column("rad/s", f"true gyroscope bias about body {axis}, FRD{_BIAS}", "FRD")
            for a, axis in _AXES.items()
        },
    },
)
#: Same epochs as truth, row for row: what the IMU outputs.
IMU = Table("imu", {"t": TIME, **imu_output_columns("measured")})

TRUTH_COLUMNS = TRUTH.column_names
IMU_COLUMNS = IMU.column_names

_A = 6378137.0
_F = 1.0 / 298.257223563

#: The core of the conventions (without the sensors' lines); read-only, :func:`conventions`
#: gives a copy with them.
CONVENTIONS: dict[str, Any] = {
    "format": "imusim-dataset/1",
    "units": "SI and radians everywhere; t [s] since start",
    "navigation_frame": "NED (local-level North-East-Down)",
    "body_frame": "FRD (Forward-Right-Down)",
    "position": "geodetic lat, lon [rad] and ellipsoidal height alt [m] on WGS-84",
    "velocity": "v_eb^n: velocity relative to the Earth, resolved in NED [m/s]",
    "quaternion": {
        "components": ["q_w", "q_x", "q_y", "q_z"],
        "order": "scalar first",
        "rotates": "body (FRD) vectors into NED: v^n = q v^b q*, i.e. T_b^n",
    },
    "euler": {
        "sequence": "z-y-x",
        "order": ["yaw", "pitch", "roll"],
        "relative_to": "NED",
        "yaw_range": "(-pi, pi]",
    },
    "ellipsoid": {
        "name": "WGS-84",
        "a": _A,
        "f": _F,
        "inverse_f": 298.257223563,
        "omega_ie": 7.292115e-5,
        "GM": 3.986004418e14,
    },
    "gravity": {
        "model": "WGS-84 normal gravity: Somigliana closed form with height correction",
        "vector": "g^n = [0, 0, gamma(lat, alt)]",
        "gamma_e": 9.7803253359,
        "k": 0.00193185265241,
        "e2": "f (2 - f)",
        "m": 0.00344978650684,
        "m_definition": "omega_ie^2 a^2 b / GM, b = a (1 - f)",
        "gamma_0": "gamma_e (1 + k sin^2 lat) / sqrt(1 - e2 sin^2 lat)",
        "gamma": "gamma_0 (1 - 2/a (1 + f + m - 2 f sin^2 lat) h + 3 h^2 / a^2)",
    },
    "imu": {
        "f": "specific force f_ib^b [m/s^2], FRD, sampled at t",
        "w": "angular rate w_ib^b [rad/s], FRD, sampled at t",
        "increments": "dv [m/s], dtheta [rad]: integrals of f_ib^b, w_ib^b over (t_{k-1}, t_k]; "
        "zero in row 0",
        "errors": "imu[c] - truth[c] is the injected error of column c",
    },
}

_AIDING_TIME = (
    "time of validity of the measurement [s]; on IMU epochs unless the GNSS is aligned with a "
    "latency"
)


def conventions(sensor_lines: Iterable[tuple[str, str]]) -> dict[str, Any]:
    """The conventions with the sensors' ``(key, line)`` statements under ``"aiding"``."""
    out = copy.deepcopy(CONVENTIONS)
    out["aiding"] = {"t": _AIDING_TIME, **dict(sensor_lines), "reference": "docs/aiding.md"}
    return out
