"""GPS broadcast orbits and clocks (IS-GPS-200 20.3.3.4.3 and 20.3.3.3.3), and the shipped
nominal constellation.

The constellation is ``nominal_gps.csv`` beside this module: Keplerian broadcast elements of 31
satellites at a reference epoch, written by ``benchmarks/gnss_nominal_constellation.py`` (the
sources of the numbers are in its docstring).  :func:`ephemerides` propagates them to a run:
one ephemeris set per satellite every 2 hours (toe = toc on even GPS hours) covering the run,
mean anomaly, node, inclination and clock carried forward with their own rates, each value
rounded to the 13 significant digits of a RINEX D19.12 field, so that the navigation file the
export writes holds exactly the orbits the observations were made from.

The constants are the interface specification's own (mu, Omega_e, F, and c), not the WGS-84
values of :mod:`imusim.nav.earth`: a user's receiver computes the orbit with these.
"""

from __future__ import annotations

import datetime as _dt
import functools
import hashlib
import math
from pathlib import Path

import numpy as np

__all__ = [
    "C_MPS",
    "EPHEMERIS_FIELDS",
    "OMEGA_E",
    "Ephemerides",
    "almanac_digest",
    "ephemerides",
    "nominal",
    "satellite_state",
    "validity",
]

MU = 3.986005e14  # [m^3/s^2], IS-GPS-200 20.3.3.4.3
OMEGA_E = 7.2921151467e-5  # [rad/s]
F_REL = -4.442807633e-10  # [s/m^0.5], relativistic clock term
C_MPS = 299792458.0
#: The interval between two ephemeris sets [s] (and the fit interval is twice it: 4 h).
TOE_STEP_S = 7200.0
SECONDS_PER_WEEK = 604800.0

ALMANAC = Path(__file__).with_name("nominal_gps.csv")
EPHEMERIS_FIELDS = (
    "sqrt_a", "e", "i0", "omega0", "omega", "m0", "omega_dot", "idot", "delta_n",
    "cuc", "cus", "crc", "crs", "cic", "cis", "af0", "af1", "af2", "tgd",
)  # fmt: skip


def _rinex(x):
    """Values as a RINEX D19.12 field stores them (13 significant digits)."""
    return np.array([float(f"{v:.12E}") for v in np.ravel(x)]).reshape(np.shape(x))


@functools.cache
def nominal() -> dict:
    """The shipped constellation: ``prn`` (int array), ``slot``, each element (arrays), and
    ``reference_week``, ``valid_from``, ``valid_until`` (dates) from the file's header."""
    text = ALMANAC.read_text()
    head = {}
    for line in text.splitlines():
        if line.startswith("#"):
            for part in line[1:].split(";"):
                if "=" in part:
                    k, v = part.split("=", 1)
                    head[k.strip()] = v.strip().split(" ")[0]
    rows = [ln.split(",") for ln in text.splitlines() if ln and not ln.startswith("#")]
    names, data = rows[0], rows[1:]
    out: dict = {"prn": np.array([int(r[0]) for r in data]), "slot": [r[1] for r in data]}
    for i, n in enumerate(names[2:], start=2):
        out[n] = np.array([float(r[i]) for r in data])
    out["reference_week"] = int(head["reference_week"])
    out["valid_from"] = _dt.date.fromisoformat(head["valid_from"])
    out["valid_until"] = _dt.date.fromisoformat(head["valid_until"])
    return out


def almanac_digest() -> str:
    """sha256 of the shipped constellation file (recorded in the manifest)."""
    return hashlib.sha256(ALMANAC.read_bytes()).hexdigest()


def validity() -> tuple[_dt.date, _dt.date]:
    """[from, until) of the UTC start dates the nominal constellation is a credible picture for."""
    n = nominal()
    return n["valid_from"], n["valid_until"]


class Ephemerides:
    """Broadcast ephemeris sets: per set ``prn``, ``toe_gps_s`` (GPS seconds since the GPS epoch
    of toe = toc), ``week``, ``toe_sow`` [s] and each of :data:`EPHEMERIS_FIELDS` (1-D arrays)."""

    def __init__(self, fields: dict):
        self.fields = fields
        self.prn = fields["prn"]
        self.toe_gps_s = fields["toe_gps_s"]

    def __len__(self) -> int:
        return len(self.prn)

    def select(self, prn, t_gps_s):
        """Index of the set of each (prn, time): the satellite's set with the nearest toe."""
        prn = np.asarray(prn)
        t = np.asarray(t_gps_s, dtype=float)
        first = self.toe_gps_s[0]
        n_sat = int(np.sum(self.toe_gps_s == first))
        k = np.clip(np.round((t - first) / TOE_STEP_S), 0, len(self) // n_sat - 1).astype(int)
        return k * n_sat + np.searchsorted(self.prn[:n_sat], prn)


def ephemerides(start_gps_s: float, end_gps_s: float) -> Ephemerides:
    """The ephemeris sets of every satellite for a run [start, end] (GPS seconds since the GPS
    epoch): toe on even GPS hours from the one at or before ``start`` to the one at or after
    ``end``, so the nearest set is never more than 1 hour from any epoch."""
    nom = nominal()
    ref = nom["reference_week"] * SECONDS_PER_WEEK
    k0 = math.floor(start_gps_s / TOE_STEP_S)
    k1 = math.ceil(end_gps_s / TOE_STEP_S)
    n_sat = len(nom["prn"])
    toes = np.repeat(np.arange(k0, k1 + 1) * TOE_STEP_S, n_sat)
    tile = {f: np.tile(nom[f], k1 - k0 + 1) for f in EPHEMERIS_FIELDS}
    dt = toes - ref
    a = tile["sqrt_a"] ** 2
    n = np.sqrt(MU / a**3) + tile["delta_n"]

    def wrap(x):
        return (x + math.pi) % (2 * math.pi) - math.pi

    out = dict(tile)
    out["m0"] = wrap(tile["m0"] + n * dt)
    out["omega0"] = wrap(tile["omega0"] + tile["omega_dot"] * dt)
    out["i0"] = tile["i0"] + tile["idot"] * dt
    # The clock polynomial re-centred on the run's first toe (the clocks are not carried from
    # the reference epoch: operators reset them, and af0 must stay within its 1 ms field).
    dc = toes - toes[0]
    out["af0"] = tile["af0"] + tile["af1"] * dc + tile["af2"] * dc**2
    out["af1"] = tile["af1"] + 2 * tile["af2"] * dc
    out = {f: _rinex(v) for f, v in out.items()}
    out["prn"] = np.tile(nom["prn"], k1 - k0 + 1)
    out["toe_gps_s"] = toes
    out["week"] = np.floor(toes / SECONDS_PER_WEEK).astype(int)
    out["toe_sow"] = toes - out["week"] * SECONDS_PER_WEEK
    out["iode"] = (np.repeat(np.arange(k0, k1 + 1), n_sat) % 256).astype(int)
    return Ephemerides(out)


def satellite_state(eph: Ephemerides, index, t_gps_s):
    """Satellite position in ECEF at its transmission time, and its clock (IS-GPS-200).

    Parameters
    ----------
    eph : Ephemerides
    index : ndarray of int (n,)
        The ephemeris set of each row (:meth:`Ephemerides.select`).
    t_gps_s : ndarray (n,)
        GPS time of transmission [s since the GPS epoch].

    Returns
    -------
    r_m : ndarray (n, 3)
        Antenna phase centre in ECEF (WGS-84) at ``t`` [m], in the Earth-fixed frame of ``t``.
    clock_s : ndarray (n,)
        The satellite clock offset seen on L1 C/A, af0 + af1 (t - toc) + af2 (t - toc)^2 +
        dtr - TGD [s] (IS-GPS-200 20.3.3.3.3.1-2): a pseudorange holds -c clock_s.
    relativity_s : ndarray (n,)
        The relativistic term dtr = F e sqrt(A) sin E [s], included in ``clock_s``.
    """
    f = {k: v[index] for k, v in eph.fields.items() if k in EPHEMERIS_FIELDS}
    t = np.asarray(t_gps_s, dtype=float)
    tk = t - eph.toe_gps_s[index]
    a = f["sqrt_a"] ** 2
    n = np.sqrt(MU / a**3) + f["delta_n"]
    mk = f["m0"] + n * tk
    ek = mk.copy()
    for _ in range(30):  # Newton on Kepler's equation; converges to 1e-15 in a few steps
        step = (ek - f["e"] * np.sin(ek) - mk) / (1 - f["e"] * np.cos(ek))
        ek -= step
        if not step.size or np.max(np.abs(step)) < 1e-15:
            break
    e = f["e"]
    nu = np.arctan2(np.sqrt(1 - e**2) * np.sin(ek), np.cos(ek) - e)
    phi = nu + f["omega"]
    s2, c2 = np.sin(2 * phi), np.cos(2 * phi)
    u = phi + f["cus"] * s2 + f["cuc"] * c2
    r = a * (1 - e * np.cos(ek)) + f["crs"] * s2 + f["crc"] * c2
    inc = f["i0"] + f["idot"] * tk + f["cis"] * s2 + f["cic"] * c2
    x_p, y_p = r * np.cos(u), r * np.sin(u)
    toe_sow = eph.fields["toe_sow"][index]
    node = f["omega0"] + (f["omega_dot"] - OMEGA_E) * tk - OMEGA_E * toe_sow
    cn, sn, ci = np.cos(node), np.sin(node), np.cos(inc)
    pos = np.stack([x_p * cn - y_p * ci * sn, x_p * sn + y_p * ci * cn, y_p * np.sin(inc)], -1)
    rel = F_REL * e * f["sqrt_a"] * np.sin(ek)
    tc = tk  # toc = toe
    clock = f["af0"] + f["af1"] * tc + f["af2"] * tc**2 + rel - f["tgd"]
    return pos, clock, rel


def satellite_velocity(eph: Ephemerides, index, t_gps_s, h_s: float = 0.5):
    """ECEF velocity [m/s] and L1 clock rate [s/s] of the satellites, by central differences of
    :func:`satellite_state` over +-h_s (truncation ~1e-6 m/s, the orbit being smooth)."""
    t = np.asarray(t_gps_s, dtype=float)
    rp, cp, _ = satellite_state(eph, index, t + h_s)
    rm, cm, _ = satellite_state(eph, index, t - h_s)
    return (rp - rm) / (2 * h_s), (cp - cm) / (2 * h_s)
