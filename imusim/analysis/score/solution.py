"""Reading a navigation solution into one normalized form, refusing one that cannot be scored.

A *solution* is a table (Parquet, CSV, a DataFrame or a dict of arrays) with ``t`` [s] and any
of a position, a velocity, an attitude (or a heading alone), optionally with their 1-sigma or
covariance; the column names and a few keys say the units and frames (``docs/score.md``).
:func:`read_solution` reads it into a :class:`Solution` and checks every value as it is read,
whatever the source, so that no impossible number reaches a statistic: numeric and finite, a
latitude within +-pi/2 rad, a longitude within +-2 pi rad (both the (-pi, pi] and the [0, 2 pi)
conventions), heights and local positions within +-1e7 m, velocities within +-1e5 m/s, Euler
angles within +-1e4 rad, a sigma within [1e-15, 1e10] and a variance within [1e-30, 1e20] in
the column's unit (inside them every NEES is a finite number), a covariance symmetric and
positive definite (:mod:`imusim.analysis.score.covariance`).  A refusal names the column and its
first bad row,
counted from 1 (a CSV's first data row after the header is row 1; the checked column access is
:mod:`imusim.analysis.score.columns`).  Files are read through :mod:`imusim.core.userfiles`:
regular files
only, never blocking, bounded.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...core.messages import num
from ...core.userfiles import UserFileError, open_regular, read_bounded
from ...nav import earth
from ...nav import quaternion as quat
from .columns import Columns, SolutionError, bound, row, show
from .covariance import PIVOT_FRACTION, first_not_positive_definite

__all__ = [
    "BLOCKS",
    "KEYS",
    "MAX_KEYS_BYTES",
    "MAX_SOLUTION_BYTES",
    "Solution",
    "SolutionError",
    "read_keys",
    "read_solution",
]

#: The largest solution file read [bytes]: the reference filter's 41 columns are 890 bytes a row
#: in CSV, so a day at 10 Hz is 0.72 GiB, and 4 GiB holds about 5.5 days of it.
MAX_SOLUTION_BYTES = 4 * 1024**3
#: The largest keys file (sidecar or --keys) read [bytes]: a few lines of YAML or JSON.
MAX_KEYS_BYTES = 1024**2
#: The keys a sidecar or the command line may give, with what they say.
KEYS = {
    "angle_unit": "rad or deg: lat, lon, roll, pitch, yaw and the attitude sigma/covariance",
    "origin": "truth, or [lat_deg, lon_deg, alt_m]: the origin of local pos_* columns",
    "quaternion": "scalar_first or scalar_last: the order of columns q0, q1, q2, q3",
    "euler": "the rotation sequence of roll/pitch/yaw, scipy style (default ZYX, intrinsic)",
    "attitude_frame": "frd_ned (body FRD to NED, default) or flu_enu (body FLU to ENU)",
    "columns": "a mapping of the file's column names to the names of docs/score.md",
}
#: The blocks of a solution's covariance (``Solution.cov``) and the error series (NED) each one
#: is the covariance of: the NEES blocks of a score.
BLOCKS = {
    "pos": ("north_m", "east_m", "down_m"),
    "v": ("v_n_mps", "v_e_mps", "v_d_mps"),
    "att": ("eps_n_rad", "eps_e_rad", "eps_d_rad"),
}
_SIDECAR_SUFFIXES = (".yaml", ".yml", ".json")
# Physical bounds (see the module's docstring): a value outside is no solution of a vehicle on
# the Earth, and inside them every error and NEES is a finite float.
_MAX_LON_RAD = 2.0 * math.pi
_MAX_ALT_M = 1e7
_MAX_SPEED_MPS = 1e5
_MAX_EULER_RAD = 1e4
_SIGMA_RANGE = (1e-15, 1e10)
_VARIANCE_RANGE = (1e-30, 1e20)
#: Relative tolerance of a covariance's symmetry (cov_pos_ne against cov_pos_en), of sigma_a
#: sigma_b: far above rounding, even of float32 files.
_SYMMETRY_RTOL = 1e-6


@dataclass
class Solution:
    """A solution in one normalized form.

    Attributes
    ----------
    t : ndarray (n,)
        Time [s] on the dataset's time scale.
    lat, lon, alt : ndarray (n,) or None
        Geodetic latitude, longitude [rad] and ellipsoidal height [m].
    v_ned : ndarray (n, 3) or None
        Velocity relative to the Earth, NED [m/s].
    q : ndarray (n, 4) or None
        Attitude q_b^n (body FRD to NED, scalar first).
    heading : ndarray (n,) or None
        Heading [rad] (the z-y-x yaw of body FRD in NED) of a solution that gives a heading
        alone, without roll and pitch; None when ``q`` is given.
    cov : dict of str to ndarray (n, 3, 3)
        Covariance of the blocks ``pos`` (north, east, down [m^2]), ``v`` ([m^2/s^2]) and
        ``att`` (eps in NED [rad^2]) that the solution gives.
    source : str
        Where it came from (for messages).
    """

    t: np.ndarray
    lat: np.ndarray | None = None
    lon: np.ndarray | None = None
    alt: np.ndarray | None = None
    v_ned: np.ndarray | None = None
    q: np.ndarray | None = None
    heading: np.ndarray | None = None
    cov: dict = field(default_factory=dict)
    source: str = "<solution>"


# -- keys -----------------------------------------------------------------------------------------
def _sidecar(path: Path) -> dict:
    """The keys of a solution file's sidecar (same stem, .yaml/.yml/.json), or {}."""
    for suffix in _SIDECAR_SUFFIXES:
        side = path.with_suffix(suffix)
        if side.exists() or side.is_symlink():  # a FIFO or a dangling link is refused, not skipped
            return read_keys(side, "the solution's sidecar keys file")
    return {}


def read_keys(path, what: str = "a keys file") -> dict:
    """Keys from a YAML or JSON file (a mapping) of at most :data:`MAX_KEYS_BYTES`."""
    path = Path(path)
    try:
        text = read_bounded(path, MAX_KEYS_BYTES).decode("utf-8")
    except UserFileError as exc:
        raise SolutionError(path, f"cannot be read as {what}: {exc}") from None
    except UnicodeDecodeError:
        raise SolutionError(path, f"cannot be read as {what}: it is not UTF-8 text") from None
    try:
        if path.suffix.lower() == ".json":
            keys = json.loads(text)
        else:
            import yaml

            keys = yaml.safe_load(text)
    except Exception as exc:  # yaml and json raise their own error types
        text = " ".join(str(exc).split())[:200]
        raise SolutionError(path, f"is not valid as {what} ({text})") from None
    if keys is None:
        return {}
    if not isinstance(keys, dict):
        raise SolutionError(path, f"{what} must hold a mapping of key: value")
    return keys


def _check_keys(keys: Mapping, source) -> dict:
    unknown = [k for k in keys if k not in KEYS]
    if unknown:
        raise SolutionError(
            source,
            f"unknown key(s) {', '.join(map(repr, unknown))}; the keys are "
            + "; ".join(f"{k} ({v})" for k, v in KEYS.items()),
        )
    choices = {
        "angle_unit": ("rad", "deg"),
        "quaternion": ("scalar_first", "scalar_last"),
        "attitude_frame": ("frd_ned", "flu_enu"),
    }
    for key, allowed in choices.items():
        if key in keys and keys[key] not in allowed:
            raise SolutionError(
                source,
                f"unknown {key} {keys[key]!r}: it must be one of {', '.join(allowed)} "
                f"({KEYS[key]})",
            )
    if "columns" in keys and not (
        isinstance(keys["columns"], Mapping)
        and all(isinstance(a, str) and isinstance(b, str) for a, b in keys["columns"].items())
    ):
        raise SolutionError(source, "columns must map file column names to score names (text)")
    return dict(keys)


# -- the table ------------------------------------------------------------------------------------
def _read_file(path: Path, suffix: str) -> dict:
    """The columns of a solution file, opened through :func:`imusim.core.userfiles.open_regular`."""
    with open_regular(path, MAX_SOLUTION_BYTES) as f:
        if suffix == ".parquet":
            import pyarrow.parquet as pq

            with pq.ParquetFile(f) as pf:
                table = pf.read()
            return {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}
        import pandas as pd

        frame = pd.read_csv(f)
        return {str(c): frame[c].to_numpy() for c in frame.columns}


def _load_table(source):
    """A solution source as (dict of column -> array, name, sidecar keys)."""
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        suffix = path.suffix.lower()
        if suffix not in (".parquet", ".csv"):
            raise SolutionError(
                path, f"unknown file type {suffix or '(none)'}: a solution is .parquet or .csv"
            )
        try:
            cols = _read_file(path, suffix)
        except UserFileError as exc:
            why = str(exc) if path.exists() or path.is_symlink() else "does not exist"
            raise SolutionError(path, f"{why}; give a solution file (.parquet or .csv)") from None
        except Exception as exc:  # pyarrow / pandas parser errors
            text = " ".join(str(exc).split())[:200]
            raise SolutionError(path, f"cannot be read as a {suffix[1:]} table ({text})") from None
        return cols, str(path), _sidecar(path)
    if hasattr(source, "columns") and hasattr(source, "to_numpy"):  # a DataFrame
        return {str(c): source[c].to_numpy() for c in source.columns}, "<DataFrame>", {}
    if isinstance(source, Mapping):
        return {str(k): np.asarray(v) for k, v in source.items()}, "<mapping>", {}
    raise SolutionError(repr(source)[:60], "a solution is a file path, a DataFrame or a mapping")


def _angle(cols: Columns, name: str, unit: str, limit_rad: float):
    """An angle column in rad (``name`` in the angle unit, or ``name_deg`` / ``name_rad``),
    each value within +-limit_rad."""
    found = [c for c in (name, f"{name}_deg", f"{name}_rad") if cols.has(c)]
    if len(found) > 1:
        raise SolutionError(cols.name, f"columns {' and '.join(found)} say the same; give one")
    if not found:
        return None
    c = found[0]
    deg = c.endswith("_deg") or (c == name and unit == "deg")
    lim = math.degrees(limit_rad) if deg else limit_rad
    words = _ANGLE_WORDS.get((limit_rad, deg)) or f"+-{bound(lim)} {'deg' if deg else 'rad'}"
    x = cols.get(c, -lim, lim, f"the {name} range {words}")
    return np.radians(x) if deg else x


_ANGLE_WORDS = {
    (0.5 * math.pi, False): "[-pi/2, pi/2] rad",
    (0.5 * math.pi, True): "[-90, 90] deg",
    (_MAX_LON_RAD, False): "[-2 pi, 2 pi] rad",
    (_MAX_LON_RAD, True): "[-360, 360] deg",
}
_ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])
_AXIS = {"n": (0, 1.0), "e": (1, 1.0), "d": (2, 1.0), "u": (2, -1.0)}


def _vector(cols: Columns, prefix: str, what: str, limit: float, unit: str):
    """A NED vector from ``prefix_n, _e, _d`` or ``prefix_e, _n, _u`` (ENU) columns, each
    component within +-limit."""
    have = {a: f"{prefix}_{a}" for a in "nedu" if cols.has(f"{prefix}_{a}")}
    if not have:
        return None
    if set(have) not in ({"n", "e", "d"}, {"n", "e", "u"}):
        raise SolutionError(
            cols.name,
            f"unknown frame for the {what}: columns {', '.join(have.values())}; give "
            f"{prefix}_n, {prefix}_e, {prefix}_d (NED) or {prefix}_e, {prefix}_n, {prefix}_u (ENU)",
        )
    out = np.empty((cols.n, 3))
    for a, c in have.items():
        i, sign = _AXIS[a]
        out[:, i] = sign * cols.get(c, -limit, limit, f"+-{bound(limit)} {unit}")
    return out


_UNITS = {"pos": ("m", "m^2"), "v": ("m/s", "m^2/s^2"), "att": ("rad", "rad^2")}


def _covariance(cols: Columns, block: str, unit: str, scale: float):
    """The NED covariance (n, 3, 3) of a block from sigma_<block>_<axis> and cov_<block>_<ab>
    columns (axes n, e, d or u), checked positive definite, or None.  ``unit`` is the columns'
    angle unit for the attitude block and ``scale`` converts it to rad."""
    sig = {a: f"sigma_{block}_{a}" for a in "nedu" if cols.has(f"sigma_{block}_{a}")}
    pat = re.compile(rf"^cov_{block}_([nedu])([nedu])$")
    cov = {m.groups(): c for c in cols.cols if (m := pat.match(c))}
    if not sig and not cov:
        return None
    axes = set(sig) | {a for pair in cov for a in pair}
    if not axes <= {"n", "e", "d"} and not axes <= {"n", "e", "u"}:
        raise SolutionError(
            cols.name, f"unknown frame for the {block} covariance: axes {', '.join(sorted(axes))}"
        )
    u1, u2 = ("deg", "deg^2") if block == "att" and unit == "deg" else _UNITS[block]
    (s_lo, s_hi), (v_lo, v_hi) = _SIGMA_RANGE, _VARIANCE_RANGE
    P = np.zeros((cols.n, 3, 3))
    given = {}  # (i, j) -> column, to check a pair given both ways
    for a, c in sig.items():
        i, _ = _AXIS[a]
        s = cols.get(
            c,
            s_lo,
            s_hi,
            f"[{bound(s_lo)}, {bound(s_hi)}] {u1}: a sigma must be positive (a zero sigma is a "
            "singular covariance)",
        )
        P[:, i, i] = (s * scale) ** 2
        given[i, i] = c
    for (a, b), c in sorted(cov.items()):
        (i, si), (j, sj) = _AXIS[a], _AXIS[b]
        if i == j:
            if (i, i) in given:
                raise SolutionError(
                    cols.name, f"columns {c} and {given[i, i]} both give a variance"
                )
            words = f"[{bound(v_lo)}, {bound(v_hi)}] {u2}: a variance must be positive"
            P[:, i, i] = cols.get(c, v_lo, v_hi, words) * scale**2
            given[i, i] = c
            continue
        x = cols.get(c, -v_hi, v_hi, f"+-{bound(v_hi)} {u2}") * scale**2 * si * sj
        if (j, i) in given:  # cov_ne and cov_en: the same number twice, as a symmetric P says
            other = P[:, i, j]
            tol = _SYMMETRY_RTOL * np.sqrt(np.abs(P[:, i, i] * P[:, j, j]))
            bad = np.abs(x - other) > np.maximum(tol, _SYMMETRY_RTOL * np.abs(other))
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise SolutionError(
                    cols.name,
                    f"columns {given[j, i]} and {c} differ at {row(k)} ({show(other[k])} and "
                    f"{show(x[k])}): a covariance is symmetric, give each pair once",
                )
            x = 0.5 * (x + other)
        P[:, i, j] = P[:, j, i] = x
        given[i, j] = c
    if sum(i == j for i, j in given) < 3:
        raise SolutionError(
            cols.name,
            f"the {block} covariance needs a sigma (or variance) on all three axes; got "
            f"{', '.join(sorted(given.values()))}",
        )
    bad = first_not_positive_definite(P)
    if bad is not None:
        k, i, d = bad
        names = ", ".join(sorted(given.values()))
        raise SolutionError(
            cols.name,
            f"the {block} covariance of columns {names} is not positive definite at {row(k)}: "
            f"the variance of axis {'ned'[i]} given the axes before it (a Cholesky pivot) is "
            f"{show(d)} {_UNITS[block][1]}, not above {bound(PIVOT_FRACTION)} of its own (a "
            "correlation of magnitude 1 or more); a covariance must be symmetric positive "
            "definite",
        )
    return P


def _attitude(cols: Columns, keys: dict):
    """(q_b^n, None) (body FRD to NED) from quaternion or Euler columns, (None, heading [rad])
    from a yaw alone, or (None, None)."""
    named = [c for c in ("q_w", "q_x", "q_y", "q_z") if cols.has(c)]
    numbered = [c for c in ("q0", "q1", "q2", "q3") if cols.has(c)]
    euler = [
        c for c in ("roll", "pitch", "yaw") if any(cols.has(x) for x in (c, f"{c}_deg", f"{c}_rad"))
    ]
    unit = keys.get("angle_unit", "rad")
    flu_enu = keys.get("attitude_frame", "frd_ned") == "flu_enu"
    seq = keys.get("euler", "ZYX")
    if named or numbered:
        if named and numbered:
            raise SolutionError(cols.name, "give the quaternion once: q_w..q_z or q0..q3")
        if len(named or numbered) < 4:
            raise SolutionError(
                cols.name, f"a quaternion needs four columns; got {', '.join(named or numbered)}"
            )
        if not named and keys.get("quaternion") is None:
            raise SolutionError(
                cols.name,
                "columns q0..q3 do not say where the scalar is: give the key quaternion: "
                "scalar_first or scalar_last (or name them q_w, q_x, q_y, q_z)",
            )
        q = np.stack([cols.get(c) for c in named or numbered], -1)  # both lists in order
        if not named and keys["quaternion"] == "scalar_last":
            q = q[:, [3, 0, 1, 2]]
        with np.errstate(over="ignore"):
            norm = np.linalg.norm(q, axis=-1)
        off = np.abs(norm - 1.0)
        if not np.all(off <= 1e-6):
            k = int(np.flatnonzero(~(off <= 1e-6))[0])
            raise SolutionError(
                cols.name,
                f"the quaternion at {row(k)} has norm {show(norm[k])}; it must be a unit one",
            )
        C = quat.to_dcm(q / norm[:, None])
    elif euler == ["yaw"]:  # a heading alone: the z-y-x yaw, whatever the sequence of a full set
        if seq not in ("ZYX", "xyz"):
            raise SolutionError(
                cols.name,
                f"a yaw without roll and pitch is a heading (the z-y-x yaw); the key euler: "
                f"{seq!r} does not apply to it: give roll, pitch and yaw, or drop the key",
            )
        yaw = _angle(cols, "yaw", unit, _MAX_EULER_RAD)
        # FLU in ENU: the yaw is counted from east, counter-clockwise seen from above.
        return None, quat.wrap_pi(0.5 * math.pi - yaw if flu_enu else yaw)
    elif euler:
        if len(euler) < 3:
            raise SolutionError(
                cols.name,
                f"Euler angles need roll, pitch and yaw (or a yaw alone, a heading); got "
                f"{', '.join(euler)}",
            )
        if not (
            isinstance(seq, str)
            and len(seq) == 3
            and sorted(seq.lower()) == ["x", "y", "z"]
            and (seq.isupper() or seq.islower())
        ):
            raise SolutionError(
                cols.name,
                f"unknown euler sequence {seq!r}: give three axes naming x, y and z once each, "
                "upper case for intrinsic rotations (ZYX: yaw, then pitch, then roll) or lower "
                "case for extrinsic ones (the angle about x is roll, about y pitch, about z yaw)",
            )
        from scipy.spatial.transform import Rotation

        angle = {
            a: _angle(cols, name, unit, _MAX_EULER_RAD)
            for a, name in (("x", "roll"), ("y", "pitch"), ("z", "yaw"))
        }
        C = Rotation.from_euler(seq, np.stack([angle[a] for a in seq.lower()], -1)).as_matrix()
    else:
        return None, None
    if flu_enu:
        C = _ENU_TO_NED @ C @ _FLU_TO_FRD
    return quat.from_dcm(C), None


def read_solution(source, keys: Mapping | None = None, *, truth=None) -> Solution:
    """Read a solution into its normalized form (see docs/score.md for the format), every value
    checked (the module's docstring).

    Parameters
    ----------
    source : path, DataFrame or mapping
        A ``.parquet`` or ``.csv`` file (its sidecar, the same stem with .yaml/.yml/.json, is
        read for keys), or a table in memory.
    keys : mapping, optional
        Keys of :data:`KEYS`; they override the sidecar's.
    truth : mapping, optional
        The truth table, for ``origin: truth`` (its first row is the origin).

    Raises
    ------
    SolutionError
        A solution that cannot be read, does not say its units and frames or holds an
        impossible value, naming the file and the column (and row) or key.
    """
    cols, name, side = _load_table(source)
    keys = _check_keys({**side, **(keys or {})}, name)
    for old, new in keys.get("columns", {}).items():
        if old not in cols:
            raise SolutionError(name, f"keys.columns renames {old!r}, which is not a column")
        if new in cols and new != old:
            raise SolutionError(name, f"keys.columns renames {old!r} to {new!r}, a column it has")
        cols[new] = cols.pop(old)
    if "t" not in cols:
        raise SolutionError(
            name,
            "has no column t: a solution needs the time t [s] of each row on the dataset's time "
            "scale (seconds since the start of the run), and position, velocity or attitude "
            "columns (docs/score.md)",
        )
    n = len(cols["t"])
    c = Columns(cols, name, n)
    t = c.get("t")
    if n == 0:
        raise SolutionError(name, "has no rows")
    steps = np.diff(t)
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise SolutionError(
            name,
            f"t is not strictly increasing at {row(k)} (t = {show(t[k])} s after "
            f"{show(t[k - 1])} s); sort the solution by time and give each epoch once",
        )
    unit = keys.get("angle_unit", "rad")
    sol = Solution(t=t, source=name)
    # Position: geodetic, or local NED/ENU about an origin.
    lat = _angle(c, "lat", unit, 0.5 * math.pi)
    lon = _angle(c, "lon", unit, _MAX_LON_RAD)
    local = _vector(c, "pos", "position", _MAX_ALT_M, "m")
    if (lat is None) != (lon is None):
        raise SolutionError(name, "give latitude and longitude together (lat and lon)")
    if lat is not None and local is not None:
        raise SolutionError(name, "give the position once: lat/lon/alt or local pos_* columns")
    if lat is not None:
        if not c.has("alt"):
            raise SolutionError(name, "lat and lon are given without alt (ellipsoidal height [m])")
        alt = c.get("alt", -_MAX_ALT_M, _MAX_ALT_M, f"+-{bound(_MAX_ALT_M)} m")
        sol.lat, sol.lon, sol.alt = lat, quat.wrap_pi(lon), alt
    elif local is not None:
        sol.lat, sol.lon, sol.alt = _from_local(local, keys.get("origin"), truth, name)
    sol.v_ned = _vector(c, "v", "velocity", _MAX_SPEED_MPS, "m/s")
    sol.q, sol.heading = _attitude(c, keys)
    if sol.lat is None and sol.v_ned is None and sol.q is None and sol.heading is None:
        raise SolutionError(
            name,
            "has no position, velocity or attitude columns (lat/lon/alt, pos_n/e/d, v_n/e/d, "
            "q_w..q_z, roll/pitch/yaw, a yaw alone, ...: docs/score.md)",
        )
    att_scale = math.pi / 180.0 if unit == "deg" else 1.0
    for block, present, scale in (
        ("pos", sol.lat is not None, 1.0),
        ("v", sol.v_ned is not None, 1.0),
        ("att", sol.q is not None, att_scale),
    ):
        P = _covariance(c, block, unit, scale)
        if P is None:
            continue
        if not present:
            raise SolutionError(name, f"gives a {block} covariance without the {block} itself")
        sol.cov[block] = P  # the axis letters said NED or ENU; P is NED (u = -d) either way
    return sol


def _origin(origin, truth, name):
    """The origin (lat, lon [rad], alt [m]) of local positions from the key ``origin``."""
    if origin is None:
        raise SolutionError(
            name,
            "local position columns (pos_*) need an origin: give the key origin: truth (the "
            "truth's first position) or origin: [lat_deg, lon_deg, alt_m]",
        )
    if isinstance(origin, str) and origin == "truth":
        if truth is None:
            raise SolutionError(name, "origin: truth needs the dataset's truth")
        return tuple(float(np.asarray(truth[k])[0]) for k in ("lat", "lon", "alt"))
    fields = ("lat_deg", "lon_deg", "alt_m")
    if isinstance(origin, Mapping) and set(origin) == set(fields):
        values = [origin[f] for f in fields]
    elif isinstance(origin, (list, tuple, np.ndarray)) and len(origin) == 3:
        values = list(origin)
    else:
        raise SolutionError(
            name, f"unknown origin {origin!r}: give truth or [lat_deg, lon_deg, alt_m]"
        )
    limits = (90.0, math.degrees(_MAX_LON_RAD), _MAX_ALT_M)
    for f, v, lim in zip(fields, values, limits, strict=True):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) or not abs(v) <= lim:
            raise SolutionError(
                name,
                f"origin {f} is {show(v)}; it must be a number within [-{num(lim)}, {num(lim)}] "
                "(origin: [lat_deg, lon_deg, alt_m])",
            )
    return math.radians(values[0]), math.radians(values[1]), float(values[2])


def _from_local(p_ned, origin, truth, name):
    """Geodetic position of local NED offsets from an origin (exact, through ECEF)."""
    lat0, lon0, alt0 = _origin(origin, truth, name)
    r0 = earth.geodetic_to_ecef(lat0, lon0, alt0)
    C_ne = earth.dcm_ecef_to_ned(lat0, lon0).T
    r = r0 + p_ned @ C_ne.T
    lat, lon, alt = earth.ecef_to_geodetic(r)
    return lat, lon, alt
