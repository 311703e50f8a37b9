"""Inverse mechanization: the true motion becomes the ideal IMU output.

The seed's navigation-frame equations of motion are solved for the sensor quantities:

    f^n    = dv^n/dt - g^n + (Omega_en^n + 2 Omega_ie^n) v^n
    f_ib^b = T_n^b f^n
    w_ib^b = w_nb^b + T_n^b (omega_ie^n + omega_en^n)

with WGS-84 normal gravity, Earth rate and transport rate from :mod:`imusim.nav.earth`.  Nothing is
differenced: the velocity, its derivative, the attitude and the body rate are the trajectory's
closed forms.  The increments dv and dtheta over (t_{k-1}, t_k] are quadratures of these
continuous rates: Gauss-Lobatto on intervals inside one smooth piece, reusing the epoch samples
at both ends (4 points, exact for quintics, when the interval is short against the shortest
piece of the motion, as at 100 Hz; 6 or 8 points at low rates), and 8-point Gauss-Legendre on
each part of an interval that a breakpoint splits.
"""

from __future__ import annotations

import numpy as np

from . import earth
from . import quaternion as quat

_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


def _lobatto(n):
    """Interior points and all weights of n-point Gauss-Lobatto quadrature on [-1, 1]."""
    leg = np.polynomial.legendre
    c = np.zeros(n)
    c[-1] = 1.0  # P_{n-1}
    x = np.sort(leg.legroots(leg.legder(c)).real)
    nodes = np.concatenate([[-1.0], x, [1.0]])
    w = 2.0 / (n * (n - 1) * leg.legval(nodes, c) ** 2)
    return x, w


_LOBATTO = {n: _lobatto(n) for n in (4, 6, 8)}


def _lobatto_points(T, shortest_piece):
    """Points for an interval T long: the error of n-point Lobatto scales as
    (T / piece)^(2n - 2) against the time scale of the motion's polynomials.

    A piece of zero length (equal breakpoints) has no time scale: it takes the most points
    rather than dividing by zero.
    """
    if not shortest_piece > 0.0:
        return 8
    ratio = T / shortest_piece
    return 4 if ratio <= 0.05 else (6 if ratio <= 0.25 else 8)


def _shortest_piece(breakpoints):
    """Length [s] of the shortest piece of nonzero length (0 if there is none)."""
    lengths = np.diff(breakpoints)
    lengths = lengths[lengths > 0.0]
    return float(np.min(lengths)) if lengths.size else 0.0


def body_rates(lat, alt, v_ned, a_ned, q, w_nb_b, gravity_constant=None):
    """Ideal specific force f_ib^b [m/s^2] and angular rate w_ib^b [rad/s] from the truth.

    Parameters
    ----------
    lat, alt : ndarray (n,)
        Geodetic latitude [rad] and ellipsoidal height [m].
    v_ned, a_ned : ndarray (n, 3)
        NED velocity [m/s] and the derivative of its components [m/s^2].
    q : ndarray (n, 4)
        Attitude q_b^n, scalar first.
    w_nb_b : ndarray (n, 3)
        Body rate relative to the navigation frame [rad/s].
    gravity_constant : float, optional
        Constant gravity [m/s^2] instead of WGS-84 normal gravity.

    Returns
    -------
    f_b, w_b : ndarray (n, 3)
    """
    w_ie = earth.earth_rate_n(lat)
    w_en = earth.transport_rate_n(lat, alt, v_ned)
    f_n = a_ned + quat.cross(w_en + 2.0 * w_ie, v_ned)
    f_n[:, 2] -= earth.normal_gravity(lat, alt, gravity_constant)
    q_nb = quat.conjugate(q)
    f_b = quat.rotate(q_nb, f_n)
    w_b = w_nb_b + quat.rotate(q_nb, w_ie + w_en)
    return f_b, w_b


def _rates_at(traj, t, position=None):
    """f_ib^b and w_ib^b at times t; position (lat, lon, alt) evaluated if not given."""
    m = traj.motion(t)
    lat, _, alt = traj.position(t) if position is None else position
    return body_rates(lat, alt, m.v_ned, m.a_ned, m.q, m.w_nb_b, traj.gravity_constant)


def _hermite(p0, d0, p1, d1, s, T):
    """Cubic Hermite interpolation at fraction s of an interval of length T."""
    s2 = s * s
    s3 = s2 * s
    return (
        (2 * s3 - 3 * s2 + 1) * p0
        + (s3 - 2 * s2 + s) * T * d0
        + (-2 * s3 + 3 * s2) * p1
        + (s3 - s2) * T * d1
    )


def increments(traj, t, f_b, w_b, lat, alt, v_ned):
    """Exact increments of f_ib^b and w_ib^b over each interval (t[k-1], t[k]].

    Parameters
    ----------
    traj : Trajectory
    t : ndarray (n,)
        Increasing epoch times [s].
    f_b, w_b : ndarray (n, 3)
        The rates at those epochs (reused as the Lobatto end points).
    lat, alt, v_ned : ndarray
        Truth at the epochs, for interpolating the slowly varying position to interior points.

    Returns
    -------
    dv, dtheta : ndarray (n - 1, 3)
        Integrals of f_ib^b [m/s] and w_ib^b [rad] over each interval.
    """
    t0, t1 = t[:-1], t[1:]
    T = t1 - t0
    # Interior Lobatto points; position there by cubic Hermite (its error is ~T^4 / 384 times
    # the fourth derivative of position, far below what gravity and Earth rate can feel).
    pos_rate = earth.geodetic_rate(lat, alt, v_ned)
    lat_d, alt_d = pos_rate[:, 0], pos_rate[:, 2]
    n_pts = _lobatto_points(float(np.max(T)), _shortest_piece(traj.breakpoints))
    interior, weights = _LOBATTO[n_pts]
    tn, latn, altn = [], [], []
    for x in interior:
        s = 0.5 * (x + 1.0)
        tn.append(t0 + s * T)
        latn.append(_hermite(lat[:-1], lat_d[:-1], lat[1:], lat_d[1:], s, T))
        altn.append(_hermite(alt[:-1], alt_d[:-1], alt[1:], alt_d[1:], s, T))
    tn = np.concatenate(tn)
    m = traj.motion(tn)
    fi, wi = body_rates(
        np.concatenate(latn),
        np.concatenate(altn),
        m.v_ned,
        m.a_ned,
        m.q,
        m.w_nb_b,
        traj.gravity_constant,
    )
    n = len(T)
    h = (0.5 * T)[:, None]
    dv = weights[0] * (f_b[:-1] + f_b[1:])
    dth = weights[0] * (w_b[:-1] + w_b[1:])
    for i in range(len(interior)):
        dv += weights[i + 1] * fi[i * n : (i + 1) * n]
        dth += weights[i + 1] * wi[i * n : (i + 1) * n]
    dv *= h
    dth *= h

    # Intervals with a breakpoint strictly inside: the rates have a kink there, so integrate
    # each smooth part on its own.
    bp = traj.breakpoints
    first = np.searchsorted(bp, t0, side="right")
    last = np.searchsorted(bp, t1, side="left")
    split = np.nonzero(last > first)[0]
    if split.size:
        a_list, b_list, owner = [], [], []
        for k in split:
            edges = np.concatenate([[t0[k]], bp[first[k] : last[k]], [t1[k]]])
            a_list.append(edges[:-1])
            b_list.append(edges[1:])
            owner.append(np.full(len(edges) - 1, k))
        a = np.concatenate(a_list)
        b = np.concatenate(b_list)
        owner = np.concatenate(owner)
        half = 0.5 * (b - a)
        nodes = (0.5 * (a + b))[:, None] + half[:, None] * _GL_X[None, :]
        fs, ws = _rates_at(traj, nodes.ravel())
        wts = (half[:, None] * _GL_W[None, :]).ravel()[:, None]
        own = np.repeat(owner, len(_GL_X))
        dv[split] = 0.0
        dth[split] = 0.0
        np.add.at(dv, own, wts * fs)
        np.add.at(dth, own, wts * ws)
    return dv, dth


#: The columns of :func:`ideal_imu` and :func:`truth_window`, in their order.
COLUMNS = (
    "t", "lat", "lon", "alt", "v_n", "v_e", "v_d", "roll", "pitch", "yaw",
    "q_w", "q_x", "q_y", "q_z",
    *(f"{name}_{ax}" for name in ("f", "w", "dv", "dtheta") for ax in "xyz"),
)  # fmt: skip


def ideal_imu(traj, t, include_first_interval=False):
    """Truth and ideal IMU at epochs t: a dict of the CONVENTIONS truth columns.

    Parameters
    ----------
    traj : Trajectory
    t : ndarray (n,)
        Epoch times [s], increasing.
    include_first_interval : bool
        If False, row 0's increments are zero (a dataset's first epoch).  Chunked runs pass the
        epoch before the chunk as t[0] and drop that row: see :func:`truth_window`.

    Returns
    -------
    dict of ndarray
    """
    t = np.asarray(t, dtype=float)
    lat, lon, alt = traj.position(t)
    m = traj.motion(t)
    f_b, w_b = body_rates(lat, alt, m.v_ned, m.a_ned, m.q, m.w_nb_b, traj.gravity_constant)
    dv = np.zeros_like(f_b)
    dth = np.zeros_like(w_b)
    if len(t) > 1:
        dv[1:], dth[1:] = increments(traj, t, f_b, w_b, lat, alt, m.v_ned)
    q = quat.canonical(m.q)
    cols = {
        "t": t,
        "lat": lat,
        "lon": lon,
        "alt": alt,
        "v_n": m.v_ned[:, 0],
        "v_e": m.v_ned[:, 1],
        "v_d": m.v_ned[:, 2],
        "roll": m.roll,
        "pitch": m.pitch,
        "yaw": m.yaw,
        "q_w": q[:, 0],
        "q_x": q[:, 1],
        "q_y": q[:, 2],
        "q_z": q[:, 3],
    }
    for name, arr in (("f", f_b), ("w", w_b), ("dv", dv), ("dtheta", dth)):
        for i, ax in enumerate("xyz"):
            cols[f"{name}_{ax}"] = arr[:, i]
    return cols


#: Epochs evaluated at a time inside a window when one thread computes the truth: each step
#: of the evaluation then works on arrays of tens of kB, which stay in the core's cache
#: (measured: a 40,000-epoch window at 1 kHz takes 25-32% less CPU in blocks of 5,000).  When
#: several threads compute windows side by side, the smaller steps cost more than they save: each
#: numpy call takes the GIL once, and threads that hand it back and forth ten times as often wait
#: for each other (drive_1h at 1 kHz on 2 cores: 6.9 s in blocks, 5.8 s in whole windows).
#: Every row is computed on its own, so the numbers do not depend on the blocks.
BLOCK_EPOCHS = 5000


def truth_window(traj, rate_hz, k0, k1, block_epochs=None, out=None):
    """Truth and ideal IMU for epochs k0 <= k < k1 at ``rate_hz``, evaluated on their own.

    The increments of row k0 cover (t_{k0-1}, t_{k0}], so the window starts one epoch early
    when k0 > 0; epoch times are k / rate, so windows tile a run exactly.  ``block_epochs``
    (default :data:`BLOCK_EPOCHS`; 0: the window in one piece) evaluates the window in blocks
    that tile it the same way, with the same numbers.  ``out`` (a dict of :data:`COLUMNS` to
    arrays of k1 - k0 values) receives the columns instead of new arrays, e.g. memory shared
    with another process (:mod:`imusim.windows`).
    """
    block = BLOCK_EPOCHS if block_epochs is None else int(block_epochs)
    if out is None and (block <= 0 or k1 - k0 <= block):
        return _truth_block(traj, rate_hz, k0, k1)
    if block <= 0:
        block = k1 - k0
    for a in range(k0, k1, block):
        b = min(a + block, k1)
        part = _truth_block(traj, rate_hz, a, b, copy=False)
        if out is None:
            out = {name: np.empty(k1 - k0) for name in part}
        for name, values in part.items():
            out[name][a - k0 : b - k0] = values
    return out


def _truth_block(traj, rate_hz, k0, k1, copy=True):
    start = max(k0 - 1, 0)
    t = np.arange(start, k1) / rate_hz
    cols = ideal_imu(traj, t)
    if start < k0:
        # Columns of the (n, 3) arrays are strided views: a window's columns are contiguous.
        cols = {k: np.ascontiguousarray(v[1:]) if copy else v[1:] for k, v in cols.items()}
    return cols
