"""The forward integrators: an IMU record, whole or in consecutive windows, through a body front
end and the navigation core.

:func:`integrate` (the reference: :mod:`~imusim.nav.mechanization.rebuild` and
:mod:`~imusim.nav.mechanization.body`) and :func:`strapdown` (increments only:
:mod:`~imusim.nav.mechanization.coning`) fly a whole record; :func:`integrate_stream` flies one that
arrives in windows (a dataset's row groups) with bounded memory, every interval rebuilt from the
same rows wherever the record is cut.  The imu columns are those of CONVENTIONS: ``t`` [s],
``f_*`` [m/s^2], ``w_*`` [rad/s], ``dv_*`` [m/s], ``dtheta_*`` [rad]; the solution is a
:class:`~imusim.nav.mechanization.state.NavState`, from the navigation core
(:mod:`~imusim.nav.mechanization.inertial`).

**Measured** (worst epoch of ``imusim verify``, the ideal IMU flown back; the table over
10-400 Hz is printed by ``benchmarks/integrator_convergence.py``).  At 100 Hz over the analytic
hour of ``tests/analytic_drive.py`` (sin^4 acceleration and yaw-rate pulses, hills, roll; all
rates C^3): 1.3e-8 m horizontal, 2.2e-8 m vertical, 3.7e-11 m/s, 4.0e-15 rad, where the
quadratic rebuild alone gives 1.2e-4 m, 1.0e-5 m, 2.2e-7 m/s, 2.4e-11 rad.  drive_1h 1.1e-8 /
1.1e-8 / 1.8e-11 / 2.2e-15, car 6.7e-9 / 2.8e-9 / 1.0e-12 / 1.5e-14, aircraft 1.8e-8 / 3.7e-9 /
2.0e-11 / 4.2e-15.  At 10 Hz: analytic 1.2e-2 / 3.9e-3 / 1.4e-5 / 1.7e-9 (quadratic 1.2 /
0.11 / 2.2e-3 / 2.4e-7), car 4.0e-7 / 9.4e-8 / 1.2e-9 / 8.9e-13 (1.4e-5 / 3.3e-5 / 3.7e-7 /
1.1e-11), aircraft 2.4e-3 / 1.3e-4 / 3.0e-6 / 5.0e-10 (4.9e-2 / 2.3e-4 / 5.8e-5 / 1.2e-8).
The quadratic rebuild converges like T^4; the adaptive one like T^5 to T^7 down to the float64
floor, which it reaches at 100 Hz.
"""

from __future__ import annotations

import numpy as np

from .body import _AHEAD, _BEHIND, _reference_body
from .coning import _increment_body
from .inertial import _inertial_state, _nav_state, _propagate
from .state import NavState


def _initial(truth_row):
    lat0, lon0, alt0 = (float(truth_row[k]) for k in ("lat", "lon", "alt"))
    v0 = np.array([float(truth_row[k]) for k in ("v_n", "v_e", "v_d")])
    q0 = np.array([float(truth_row[k]) for k in ("q_w", "q_x", "q_y", "q_z")])
    return lat0, lon0, alt0, v0, q0


def _rows(chunk):
    """(t, f, w, dv, dtheta) of one window of imu columns; the vectors component-major (3, n)."""
    return (np.asarray(chunk["t"], dtype=float),) + tuple(
        np.stack([np.asarray(chunk[f"{p}_{a}"], dtype=float) for a in "xyz"])
        for p in ("f", "w", "dv", "dtheta")
    )


def _nonempty(chunks):
    for chunk in chunks:
        rows = _rows(chunk)
        if rows[0].size:
            yield rows


def _join(parts):
    return tuple(np.concatenate(z, axis=-1) for z in zip(*parts, strict=True))


def _first_rows(windows, m):
    """The first m rows of consecutive windows (fewer if they hold fewer)."""
    parts, have = [], 0
    for rows in windows:
        if have >= m:
            break
        parts.append(tuple(x[..., : m - have] for x in rows))
        have += len(parts[-1][0])
    return _join(parts) if parts else None


def _last_rows(windows, m):
    """The last m rows of consecutive windows (fewer if they hold fewer)."""
    parts, have = [], 0
    for rows in reversed(windows):
        if have >= m:
            break
        parts.insert(0, tuple(x[..., max(0, len(rows[0]) - (m - have)) :] for x in rows))
        have += len(parts[0][0])
    return _join(parts)


def integrate_stream(chunks, initial, gravity_constant=None, method="reference", substeps=None):
    """Integrate an IMU record that arrives in consecutive windows, with bounded memory.

    Parameters
    ----------
    chunks : iterable of mappings
        Consecutive windows of the CONVENTIONS imu columns (``t, f_*, w_*, dv_*, dtheta_*``),
        the first starting at the record's first epoch (e.g. a dataset's row groups).
    initial : mapping
        A truth row: the state at the first epoch.
    gravity_constant : float, optional
        Constant gravity [m/s^2] if the dataset was made with one.
    method : {"reference", "strapdown"}
        :func:`integrate` or :func:`strapdown`.
    substeps : None
        Ignored; kept so that older calls still work (the reference integrator used to take
        RK4 steps per interval).

    Yields
    ------
    NavState
        The solution at each window's epochs.  The windows join seamlessly: the state and the
        last rows of a window carry into the next one, and the reference integrator reads
        ``_AHEAD`` (11) rows ahead before it integrates a window, so every interval is rebuilt
        from the same rows wherever the record is cut.  At most two windows are held at a time
        (more only while windows shorter than 11 rows follow each other).
    """
    if method not in ("reference", "strapdown"):
        raise ValueError(f"method must be 'reference' or 'strapdown', got {method!r}")
    lat0, lon0, alt0, v0, q0 = _initial(initial)
    state = _inertial_state(lat0, lon0, alt0, v0, q0)
    ahead = _AHEAD if method == "reference" else 0
    source = _nonempty(chunks)
    queue = []  # windows read and not yet integrated; queue[0] is the next one
    ended = False
    hist = None  # the record's last rows before queue[0]
    read = 0  # the record's rows before queue[0]
    while True:
        while not ended and (not queue or sum(len(q[0]) for q in queue[1:]) < ahead):
            rows = next(source, None)
            ended = rows is None
            if not ended:
                queue.append(rows)
        if not queue:
            return
        cur = queue.pop(0)
        seen = [cur] if hist is None else [hist, cur]
        h = 0 if hist is None else len(hist[0])
        nxt = _first_rows(queue, ahead) if ahead else None
        rows = _join(seen + ([nxt] if nxt is not None else []))
        end = h + len(cur[0])  # rows[:end] are the record's rows so far
        first = max(h, 1)  # the intervals end at rows first .. end - 1 (row 0 ends none)
        t = rows[0]
        if method == "reference":
            dq, U, P = _reference_body(rows, first, end - first, 0 if read == h else None)
        else:
            prev = (rows[4][:, first - 1], rows[3][:, first - 1]) if read else (None, None)
            dq, U, P = _increment_body(
                np.diff(t[first - 1 : end]),
                rows[4][:, first:end].T,
                rows[3][:, first:end].T,
                *prev,
                first=read < 2,
            )
        tt = t[first - 1 : end]
        r, v, q_bi, r_end, v_end = _propagate(tt, dq, U, P, *state, gravity_constant)
        nav = _nav_state(tt, r, v, q_bi)
        if h:
            nav = NavState(*(x[1:] for x in (nav.t, nav.lat, nav.lon, nav.alt, nav.v_ned, nav.q)))
        state = (r_end, v_end, q_bi[-1])
        hist = _last_rows(seen, _BEHIND)
        read += len(cur[0])
        yield nav


def _concatenate(navs):
    navs = list(navs)
    return NavState(
        *(np.concatenate([getattr(n, k) for n in navs]) for k in NavState.__annotations__)
    )


def integrate(imu, initial, gravity_constant=None, substeps=None):
    """Reference integration of an IMU record (samples and increments) from an initial state.

    The rates are rebuilt per interval as quartics where they are smooth and as quadratics at
    kinks (see :mod:`~imusim.nav.mechanization.rebuild`); the body integrals over them are exact to
    rounding.

    Parameters
    ----------
    imu : mapping of column -> array
        CONVENTIONS imu columns: ``t``, ``f_*``, ``w_*``, ``dv_*``, ``dtheta_*``.
    initial : mapping
        A truth row with ``lat, lon, alt, v_n, v_e, v_d, q_w, q_x, q_y, q_z``.
    gravity_constant : float, optional
        Constant gravity [m/s^2] if the dataset was made with one.
    substeps : None
        Ignored (the integrator used to take this many RK4 steps per interval).

    Returns
    -------
    NavState

    See Also
    --------
    integrate_stream : the same for a record that arrives in windows.
    """
    return _concatenate(integrate_stream([imu], initial, gravity_constant, "reference", substeps))


def strapdown(imu, initial, gravity_constant=None):
    """Increments-only strapdown integration (coning and sculling); see :func:`integrate`."""
    return _concatenate(integrate_stream([imu], initial, gravity_constant, "strapdown"))
