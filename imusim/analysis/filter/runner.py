"""The filter's loop: mechanize a window, propagate and update at its measurement epochs,
feed the estimate back at its end, write the solution.

**Windows and steps.**  The run is cut into covariance steps of ``max_step_s`` (1 s) on the
IMU grid, and into feedback windows of whole steps.  Over each window the compensated IMU is
flown in one vectorized call (:func:`imusim.analysis.filter.mechanize.mechanize`), and F, G
are frozen over each of its steps
(:meth:`imusim.analysis.filter.model.ProcessModel.F_and_G`).  The measurement epochs inside a
step (GNSS, odometer, barometer, magnetometer, each processed at the first IMU epoch at or
after its stamp and predicted back to the stamp: :mod:`imusim.analysis.filter.clocks`, with the
time-offset states of aiding clocks other than the IMU's) cut it into sub-steps that are
whole multiples of one base step (their greatest common divisor in IMU samples), discretized
once (the Van Loan integral's series) and composed exactly
(:class:`imusim.analysis.filter.model.Discretized`).

**_window**: a window starts at one step and doubles up to ``feedback_s`` (5 s); when the
attitude correction carried passes ``_REFEED_RAD`` (1 mrad) at a step's end, the window ends
there (the rest of its mechanization is dropped) and the next starts at one step again.  The
EKF is linearized about the mechanized trajectory, and a large correction left unapplied is
what makes that poor: long windows once the errors are small (the cost is per window), short
ones while they are large (docs/score.md).

**Updates between feedbacks.**  Within a window the mechanized trajectory is fixed and the
error estimate x_hat is carried: x_hat <- Phi x_hat, P <- Phi P Phi^T + Q_k from one epoch to
the next, and at each measurement epoch one stacked update with the innovation delta_z - H x_hat
(:func:`imusim.analysis.filter.measurements.update`).  This is the EKF linearized about the
mechanized
trajectory over at most one window; the solution written at an epoch is that trajectory
corrected by x_hat.  At the feedback P's unobservable directions are carried to the new
estimate's (:func:`imusim.analysis.filter.unobservable.carried`).

**Feedback** (closed loop) at the window's end: position and velocity minus their errors,
T_b^n <- exp(-[eps x]) T_b^n, every sensor-error estimate plus its residual; x_hat is reset to
zero and P kept (the reset's Jacobian is I to first order).  The Gauss-Markov estimates fade
over the window as their expectation does, exp(-dt / tau), in the compensation, in the
predicted measurements (the receiver's, barometer's and magnetometer's) and at its end.

**Initial state** (:mod:`imusim.analysis.filter.initial`): the position from the first fix,
with the fix's own error in P0 (correlated with the receiver's error state); the velocity and
attitude the truth's first row plus an error drawn from P0 (seeded); no sensor-error estimate
(a known ``static_errors: fixed`` value excepted).  The dataset has no alignment phase, and a
draw from P0 makes the filter consistent from its first epoch.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from ...nav import quaternion as quat
from .chain import undelayed
from .clocks import aiding_events, clock_pairs, columns, jitter_var, rates_of_change, shifted
from .initial import initial_estimate, start_from_fix
from .measurements import Points, baro, gnss, magnetometer, odometer, update
from .mechanize import Estimate, Window, g_hat, gm_bias, mechanize
from .model import ATT, BA, BG, VEL, Discretized, ProcessModel, initial_covariance, state_layout
from .output import Recorder
from .params import FilterError, check_range, sensors_of
from .unobservable import carried

__all__ = ["DEFAULT_INITIAL_SIGMA", "FilterOptions", "run_filter"]

#: Initial 1-sigma of the navigation errors: horizontal and vertical position [m], velocity
#: [m/s], roll and pitch, heading [rad] (those of
#: :data:`imusim.analysis.montecarlo.DEFAULT_INITIAL`).
DEFAULT_INITIAL_SIGMA = {
    "pos_m": 1.0,
    "alt_m": 1.0,
    "vel_mps": 0.05,
    "tilt_rad": 1e-3,
    "yaw_rad": 3e-3,
}

#: The attitude correction [rad] above which a window is cut short and fed back at its next
#: step (_window in the module docstring).
_REFEED_RAD = 1e-3
_IMU_BLOCKS = ("Ea", "Eg", "Gg", "Na", "Ng", "Nw", "Sg")  #: in interval_terms' order


@dataclass(frozen=True)
class FilterOptions:
    """What the filter uses and how.

    Attributes
    ----------
    gnss, odometer, baro, mag : bool or None
        Use the sensor's measurements; None (default): when the dataset has the sensor.  The
        filter needs GNSS.
    gnss_error_states : bool or None
        Augment the receiver's Gauss-Markov position and velocity errors as states; None
        (default): when the receiver has them.  Without them the filter treats the whole GNSS
        error as white noise of the total variance (and is overconfident: a demonstration).
    imu_error_states : bool or None
        Augment the IMU's turn-on bias, scale factor and misalignment; None (default): the
        terms the IMU has.  False leaves them out (and the filter unmodelled errors).
    max_step_s : float
        The longest covariance step, over which F and G are frozen [s].
    feedback_s : float
        Feedback window [s], a whole number of covariance steps (rounded down, at least one):
        the mechanization is flown over it in one call and the estimate fed back at its end.
    time_offset_states : bool or None
        A time offset and drift state per aiding sensor whose clock is not the IMU's; None
        (default): when the manifest shows such a clock (docs/score.md).
    initial_sigma : mapping
        Initial 1-sigma, keys of :data:`DEFAULT_INITIAL_SIGMA` (missing keys: the defaults).
    seed : int or None
        Seed of the initial error drawn from P0; None (default): the dataset's own seed.
    position_start : {None, "fix", "drawn"}
        The initial position: "fix" the first fix's (:mod:`imusim.analysis.filter.initial`),
        "drawn" the truth's plus a draw from P0 (as the velocity and attitude always are); None
        (default): the fix when there is a valid one at the first IMU epoch on the IMU's
        clock, else drawn.
    """

    gnss: bool | None = None
    odometer: bool | None = None
    baro: bool | None = None
    mag: bool | None = None
    gnss_error_states: bool | None = None
    imu_error_states: bool | None = None
    max_step_s: float = 1.0
    feedback_s: float = 5.0
    time_offset_states: bool | None = None
    initial_sigma: Mapping = field(default_factory=dict)
    seed: int | None = None
    position_start: str | None = None


def _choose(flag, available, what, path):
    if flag is None:
        return available
    if flag and not available:
        raise FilterError(
            f"{path}: the filter was asked to use the {what}, which the dataset has not"
        )
    return bool(flag)


def _as_dataset(dataset):
    from ...dataset.read import Dataset, load

    if isinstance(dataset, Dataset):
        return dataset, str(dataset.path) if dataset.path is not None else "<dataset>"
    return load(dataset), os.fspath(dataset)


def _imu_arrays(ds, path) -> dict:
    frame = ds.imu
    t = frame["t"].to_numpy(dtype=float)
    once = np.append(True, np.diff(t) > 0)
    if not once.all():  # a clock's duplicated rows repeat stamp and increments: used once
        frame = frame[once]
    imu = {"t": t[once]}
    if len(imu["t"]) < 2:
        raise FilterError(f"{path}: the IMU has {len(imu['t'])} epoch(s); the filter needs two")
    for c in ("f", "w", "dv", "dtheta"):
        imu[c] = columns(frame, [f"{c}_{a}" for a in "xyz"])
    return imu


def _corrected(X, pt: Points):
    """The navigation solution (m, 10) of the mechanized points corrected by the errors X."""
    att = quat.from_rotvec(-X[:, ATT])
    qc = quat.canonical(quat.normalize(quat.multiply(att, pt.q)))
    lon = quat.wrap_pi(pt.lon - X[:, 1])
    pos = np.stack([pt.lat - X[:, 0], lon, pt.alt - X[:, 2]], -1)
    return np.concatenate([pos, pt.v - X[:, VEL], qc], axis=-1)


def _feedback(est: Estimate, x, lay) -> None:
    """Apply x to the total state (errors subtracted, residuals added): x is then zero."""
    est.lat -= x[0]
    est.lon = float(quat.wrap_pi(est.lon - x[1]))
    est.alt -= x[2]
    est.v = est.v - x[VEL]
    est.q = quat.canonical(quat.normalize(quat.multiply(quat.from_rotvec(-x[ATT]), est.q)))
    est.ba = est.ba + x[BA]
    est.bg = est.bg + x[BG]
    for name in ("ba_on", "bg_on", "gnss_pos", "gnss_vel", "mag"):
        sl = lay.get(name)
        if sl is not None:
            setattr(est, name, getattr(est, name) + x[sl])
    for name in _IMU_BLOCKS:
        elems = getattr(lay, name)
        if elems:
            E = getattr(est, name).copy()
            for c, (i, j) in enumerate(elems):
                E[i, j] += x[lay.get(name).start + c]
            setattr(est, name, E)
    for name in ("ba_gm", "bg_gm"):
        sl = lay.get(name)
        if sl is not None:
            setattr(est, name, getattr(est, name) + x[sl].reshape(-1, 3))
    if lay.get("baro") is not None:
        est.baro += float(x[lay.get("baro")][0])


def _bias_totals(est, X, lay, age, s):
    """The total accelerometer and gyro bias estimates (m, 6) at epochs ``age`` [s] into an
    interval, with the residual estimates X (m, n): every Gauss-Markov component and the
    turn-on bias."""
    a, g = s.acc, s.gyro
    b = np.concatenate(
        [
            gm_bias(est.ba, a.gm_tau, est.ba_gm, a.extra_tau, age) + est.ba_on + X[:, BA],
            gm_bias(est.bg, g.gm_tau, est.bg_gm, g.extra_tau, age) + est.bg_on + X[:, BG],
        ],
        1,
    )
    for off, name in ((0, "ba_on"), (3, "bg_on"), (0, "ba_gm"), (3, "bg_gm")):
        sl = lay.get(name)
        if sl is not None:
            b[:, off : off + 3] += X[:, sl].reshape(len(X), -1, 3).sum(axis=1)
    return b


def _layout(s, opt, use, path, clocks=()):
    g = s.gnss
    gm_pos = g.gm_sigma_h_m > 0 or g.gm_sigma_v_m > 0
    gm_vel = g.gm_sigma_vel_mps > 0
    aug = _choose(opt.gnss_error_states, gm_pos or gm_vel, "GNSS error states", path)
    imu = opt.imu_error_states is None or bool(opt.imu_error_states)
    lay = state_layout(
        acc_on=imu and s.acc.const_on,
        gyro_on=imu and s.gyro.const_on,
        Ea=s.acc.elements if imu else (),
        Eg=s.gyro.elements if imu else (),
        Gg=s.gyro.g_elements if imu else (),
        Na=s.acc.n_elements if imu else (),
        Ng=s.gyro.n_elements if imu else (),
        Nw=s.gyro.w_elements if imu else (),
        Sg=s.gyro.s_elements if imu else (),
        ka=s.acc.components,
        kg=s.gyro.components,
        gnss_pos=aug and gm_pos,
        gnss_vel=aug and gm_vel,
        baro=use["baro"] and s.baro.gm_sigma_m > 0,
        mag=use["mag"] and any(v > 0 for v in s.mag.gm_sigma_ut),
        clocks=tuple(clocks),
    )
    return lay, aug


def _mag_field(ds, s, use):
    """B^n [T] at a point and time: WMM2025 at the run's date (None without a magnetometer)."""
    if not use["mag"]:
        return None
    from ...core import timebase
    from ...nav import geomag

    year0 = timebase.decimal_year(timebase.parse_start_time(ds.start_time))

    def field_at(lat, lon, alt, t):
        return geomag.field_ned_T(lat, lon, alt, float(geomag.years_after(year0, t)))[0]

    return field_at


def run_filter(dataset, options: FilterOptions | None = None, progress=None):
    """Run the reference GNSS/INS filter over a dataset.

    Parameters
    ----------
    dataset : Dataset or path
        A dataset (:func:`imusim.load`, :func:`imusim.simulate`) or its folder.
    options : FilterOptions, optional
    progress : callable, optional
        ``progress(n)`` at the start (n = 1, the first epoch) and after every interval, with
        the IMU epochs it advanced: the calls add up to the IMU table's rows (its distinct
        stamps: a clock's duplicated row counts once).

    Returns
    -------
    pandas.DataFrame
        The solution in the score format (docs/score.md), one row per filter epoch (every
        measurement epoch and every feedback epoch), after the update.  ``frame.attrs`` holds
        the state names, the update counts, the IMU epochs and ``position_start`` ("fix" or
        "drawn", :attr:`FilterOptions.position_start`).

    Raises
    ------
    FilterError
        A dataset the filter cannot use (no GNSS, aiding stamps of another time base, a
        clipped IMU, a bad option).
    imusim.dataset.check.DatasetError
        A damaged dataset folder.
    """
    import pandas as pd

    opt = options or FilterOptions()
    ds, path = _as_dataset(dataset)
    if not (math.isfinite(opt.max_step_s) and opt.max_step_s > 0):
        raise FilterError(
            f"max_step_s must be a positive number of seconds, got {opt.max_step_s!r}"
        )
    if not (math.isfinite(opt.feedback_s) and opt.feedback_s > 0):
        raise FilterError(
            f"feedback_s must be a positive number of seconds, got {opt.feedback_s!r}"
        )
    unknown = set(opt.initial_sigma) - set(DEFAULT_INITIAL_SIGMA)
    if unknown:
        raise FilterError(
            f"unknown initial_sigma key(s) {', '.join(sorted(unknown))}; the keys are "
            f"{', '.join(DEFAULT_INITIAL_SIGMA)}"
        )
    sig0 = {**DEFAULT_INITIAL_SIGMA, **opt.initial_sigma}
    if opt.position_start not in (None, "fix", "drawn"):
        raise FilterError(
            f"position_start must be None, 'fix' or 'drawn', got {opt.position_start!r}"
        )
    s = sensors_of(ds.manifest, path)
    have = {
        "gnss": ds.gnss is not None and s.gnss is not None,
        "odometer": "odometer" in ds.tables and s.odometer is not None,
        "baro": "baro" in ds.tables and s.baro is not None,
        "mag": "mag" in ds.tables and s.mag is not None,
    }
    what = dict(gnss="GNSS receiver", odometer="odometer", baro="barometer", mag="magnetometer")
    use = {k: _choose(getattr(opt, k), have[k], what[k], path) for k in have}
    if not use["gnss"]:
        raise FilterError(
            f"{path}: the reference filter needs GNSS fixes, and "
            + ("the dataset has none" if not have["gnss"] else "--no-gnss leaves it none")
            + " (without them the position error grows without bound); generate it from a "
            "profile with a gnss: block"
        )
    pairs = clock_pairs(ds.manifest, use)
    other = {name: pair for name, pair in pairs.items() if pair.differs}
    tos = _choose(opt.time_offset_states, bool(other), "time-offset states (for an aiding "
                  "clock other than the IMU's)", path)  # fmt: skip
    clk_pairs = other if tos else {}
    imu = _imu_arrays(ds, path)
    check_range(imu, s, path)
    imu = undelayed(imu, s.chain_delays) if s.chain_delays else imu  # chain.py
    t_imu = imu["t"]
    events = aiding_events(ds, t_imu, use, path)
    lay, aug = _layout(s, opt, use, path, clk_pairs)
    model = ProcessModel.build(lay, s, clk_pairs)
    field_at = _mag_field(ds, s, use)
    # The time-offset estimates (delta [s], delta_dot) at t_clk[0], per sensor with the state.
    clk = {name: np.zeros(2) for name in clk_pairs}
    t_clk = [float(t_imu[0])]

    first = ds.truth.iloc[0]
    imu_ppm = float(((ds.manifest.get("clocks") or {}).get("imu") or {}).get("ppm") or 0.0)
    P = initial_covariance(lay, s, float(first["lat"]), float(first["alt"]), sig0, clk_pairs,
                           imu_ppm)  # fmt: skip
    seed = int(ds.manifest.get("seed", 0)) if opt.seed is None else int(opt.seed)
    est = initial_estimate(first, P, seed, s)
    ks, fixes, backs, stamps = events["gnss"]
    own_clock = "gnss" in pairs and (pairs["gnss"].differs or jitter_var(pairs, "gnss") > 0)
    can_fix = bool(len(ks) and ks[0] == 0 and backs[0] == 0 and not own_clock)
    if opt.position_start == "fix" and not can_fix:
        raise FilterError(
            f"{path}: position_start 'fix' needs a valid GNSS fix at the first IMU epoch, on "
            "the IMU's clock; the dataset has none (use 'drawn', or None to choose)"
        )
    started = "drawn"
    if opt.position_start in (None, "fix") and can_fix:
        # The position from the first fix, which is then not a measurement (initial.py).
        P = start_from_fix(est, P, fixes[0], first, lay, s)
        events["gnss"] = (ks[1:], fixes[1:], backs[1:], stamps[1:])
        started = "fix"
    step = max(1, int(math.floor(opt.max_step_s * s.imu_rate_hz + 1e-9)))
    # The feedback window: a whole number of covariance steps.
    fb = step * max(1, int(math.floor(opt.feedback_s / opt.max_step_s + 1e-9)))
    ends = np.unique(np.append(np.arange(0, len(t_imu), step), len(t_imu) - 1))
    ev_all = np.unique(np.concatenate([e[0] for e in events.values()] + [np.zeros(0, int)]))
    out = Recorder(lay, capacity=len(ev_all) + len(ends) + 1)
    counts = {name: 0 for name in ("gnss", "odometer", "baro", "mag")}
    tau_a, tau_g = s.acc.gm_tau, s.gyro.gm_tau
    extra_tau = (s.acc.extra_tau, s.gyro.extra_tau)
    track = None  # the previous window's last samples (the odometer's counting interval)

    def predictions(win, k0, k1, B_n):
        """Every measurement row in (k0, k1] (or at k0 = k1 = 0), predicted from the
        mechanized window in one vectorized call per sensor and stacked in epoch order:
        (epochs (r,), H (r, n), delta_z (r,), R (r,))."""
        parts = []
        C = None
        for name, (ks, vals, backs, _) in events.items():
            lo, hi = np.searchsorted(ks, [k0 + (k1 > k0), k1 + 1])
            if hi <= lo:
                continue
            kk = ks[lo:hi]
            block = lay.get(f"clock_{name}")
            lag = backs[lo:hi]
            if block is not None:
                lag = lag + clk[name][0] + clk[name][1] * (t_imu[kk] - t_clk[0])
            # Measurements on IMU epochs of a sensor on the IMU's clock: as before stamps.
            plain = block is None and not lag.any() and not jitter_var(pairs, name)
            j = kk - k0
            if C is None:  # T_b^n of the window's rows, once for every sensor (the
                # mechanization's own at the sample intervals' starts, and the last row's)
                C = np.concatenate([win.C, quat.to_dcm(win.q[-1:])])
            pt = Points(win.lat[j], win.lon[j], win.alt[j], win.v[j], win.q[j], win.w[j], C[j])
            z = vals[lo:hi]
            now = _faded(est, model, t_imu[kk] - t_imu[k0])
            if name == "gnss":
                H, dz, R = gnss(pt, now, z, lay, s, aug)
            elif name == "odometer":
                at = t_imu[kk] if plain else t_imu[kk] - lag
                H, dz, R = odometer(pt, _track(track, win), z, at, lay, s)
            elif name == "baro":
                H, dz, R = baro(pt, now, z, lay, s)
            else:
                H, dz, R = magnetometer(pt, now, z, B_n, lay, s)
            if not plain:
                hdot = rates_of_change(win, j, name, pt, B_n, s.mag.soft_iron if s.mag else None)
                H, dz, R = shifted(name, H, dz, R, hdot, lag, jitter_var(pairs, name), block)
            d = H.shape[1]
            parts.append((np.repeat(kk, d), H.reshape(-1, lay.n), dz.reshape(-1), R.reshape(-1)))
        if not parts:
            return np.zeros(0, int), np.zeros((0, lay.n)), np.zeros(0), np.zeros(0)
        if len(parts) == 1:
            return parts[0]
        rows = np.concatenate([p[0] for p in parts])
        order = np.argsort(rows, kind="stable")
        return tuple(np.concatenate([p[i] for p in parts])[order] for i in range(4))

    def count(k0, k1):
        """Count the measurement epochs in (k0, k1] (at k0 = k1 = 0: epoch 0)."""
        for name, (ks, *_) in events.items():
            lo, hi = np.searchsorted(ks, [k0 + (k1 > k0), k1 + 1])
            counts[name] += int(hi - lo)

    def record(win, k0, rows, X, Ps):
        j = np.asarray(rows) - k0
        pt = Points(win.lat[j], win.lon[j], win.alt[j], win.v[j], win.q[j], win.w[j])
        age = t_imu[rows] - t_imu[k0]
        out.add(t_imu[rows], _corrected(X, pt), _bias_totals(est, X, lay, age, s), Ps)

    from .threads import one_blas_thread

    with one_blas_thread():
        win0 = _single(est, imu["w"][0])
        B_n = field_at(est.lat, est.lon, est.alt, 0.0) if field_at else None
        per = predictions(win0, 0, 0, B_n)
        count(0, 0)
        x, P = update(P, np.zeros(lay.n), *per[1:]) if len(per[0]) else (np.zeros(lay.n), P)
        record(win0, 0, [0], x[None, :], P[None])
        P = carried(P, x, lay, est.q)
        _feedback(est, x, lay)
        _clock_feedback(clk, t_clk, x, lay, float(t_imu[0]))
        if progress is not None:
            progress(1)  # the first epoch, where the filter starts
        w0, length = 0, step  # the window starts at one step and doubles (_window)
        while w0 < len(t_imu) - 1:
            w1 = min(w0 + length, len(t_imu) - 1)
            win = mechanize(est, imu, w0, w1, tau_a, tau_g, s.gravity_constant, extra_tau)
            B_n = field_at(est.lat, est.lon, est.alt, t_imu[w0]) if field_at else None
            rows, H, dz, R = predictions(win, w0, w1, B_n)
            lo, hi = np.searchsorted(ends, [w0, w1])
            steps = ends[lo : hi + 1]
            # The epochs where the filter stops: every measurement epoch and step end, each
            # with the rows of its stacked update.
            stops = np.union1d(ev_all[(ev_all > w0) & (ev_all <= w1)], steps[1:])
            cut = np.searchsorted(rows, np.append(stops, w1 + 1), side="left")
            x = np.zeros(lay.n)
            X, Ps = np.empty((len(stops), lay.n)), np.empty((len(stops), lay.n, lay.n))
            i = 0
            for k0, k1 in zip(steps[:-1], steps[1:], strict=True):
                k0, k1 = int(k0), int(k1)
                part = win.part(k0 - w0, k1 - w0)
                terms = part.interval_terms(*(getattr(lay, b) for b in _IMU_BLOCKS))
                F, G = model.F_and_G(*terms, G_hat=g_hat(est, terms[0], part.w.mean(axis=0)))
                j = int(np.searchsorted(stops, k1, side="right"))
                subs = stops[i:j]
                base = math.gcd(*np.diff(np.append(k0, subs)).tolist())
                disc = Discretized(F, G, model.Qc, base * (t_imu[k1] - t_imu[k0]) / (k1 - k0))
                prev = k0
                for k in subs.tolist():
                    Phi, Qd = disc.steps((k - prev) // base)
                    P = Phi @ P @ Phi.T + Qd
                    x = Phi @ x
                    a, b = cut[i], cut[i + 1]
                    if b > a:
                        x, P = update(P, x, H[a:b], dz[a:b], R[a:b])
                    X[i], Ps[i] = x, P
                    prev = k
                    i += 1
                if k1 < w1 and np.max(np.abs(x[ATT])) > _REFEED_RAD:
                    win, stops, X, Ps = win.part(0, k1 - w0), stops[:i], X[:i], Ps[:i]
                    break
            length = step if win.t[-1] < t_imu[w1] else min(2 * length, fb)
            w1 = w0 + len(win.t) - 1
            count(w0, w1)
            record(win, w0, stops, X, Ps)
            _move_on(est, win, model, s)
            P = carried(P, x, lay, est.q)
            _feedback(est, x, lay)
            _clock_feedback(clk, t_clk, x, lay, float(t_imu[w1]))
            track = _corrected_track(win, x)
            if progress is not None:
                progress(w1 - w0)
            w0 = w1

    frame = pd.DataFrame(out.columns())
    frame.attrs.update(
        {
            "states": list(lay.names),
            "updates": counts,
            "gnss_error_states": lay.get("gnss_pos") is not None or lay.get("gnss_vel") is not None,
            "imu_epochs": len(t_imu),
            "time_offsets": _clock_report(clk, t_clk, P, lay),
            "position_start": started,
            "dataset": path,
        }
    )
    return frame


def _clock_feedback(clk, t_clk, x, lay, t_s):
    """Move the time-offset estimates to ``t_s`` [s] along their drift and add x's."""
    for name, c in clk.items():
        sl = lay.get(f"clock_{name}")
        c[0] += c[1] * (t_s - t_clk[0]) + x[sl.start]
        c[1] += x[sl.start + 1]
    t_clk[0] = t_s


def _clock_report(clk, t_clk, P, lay) -> dict:
    """The time-offset estimates at the run's end: t_s, delta_s, drift and their sigmas."""
    out = {}
    for name, c in clk.items():
        i = lay.get(f"clock_{name}").start
        out[name] = {"t_s": t_clk[0], "delta_s": float(c[0]), "drift": float(c[1]),
                     "sigma_delta_s": float(np.sqrt(P[i, i])),
                     "sigma_drift": float(np.sqrt(P[i + 1, i + 1]))}  # fmt: skip
    return out


def _faded(est: Estimate, model: ProcessModel, age):
    """The aiding sensors' error estimates at ``age`` (m,) [s] into a window, each faded as
    its expectation does (exp(-age / tau) for a Gauss-Markov error): rows of gnss_pos,
    gnss_vel, mag (m, 3) and baro (m,)."""
    lay = model.layout
    out = {}
    for name in ("gnss_pos", "gnss_vel", "mag", "baro"):
        sl = lay.get(name)
        value = np.atleast_1d(getattr(est, name))
        if sl is None:
            out[name] = value
            continue
        fade = np.exp(model.rates[sl][None, :] * age[:, None])
        out[name] = value[None, :] * fade if name != "baro" else value[0] * fade[:, 0]
    return SimpleNamespace(**out)


def _move_on(est: Estimate, win: Window, model: ProcessModel, s):
    """The total state at the window's end: the mechanized end point; every Gauss-Markov
    estimate faded as its expectation does."""
    dt = float(win.t[-1] - win.t[0])
    est.lat, est.lon, est.alt = float(win.lat[-1]), float(win.lon[-1]), float(win.alt[-1])
    est.v, est.q = win.v[-1].copy(), win.q[-1].copy()
    end = np.array([dt])
    est.ba = gm_bias(est.ba, s.acc.gm_tau, np.zeros((0, 3)), np.zeros((0, 3)), end)[0]
    est.bg = gm_bias(est.bg, s.gyro.gm_tau, np.zeros((0, 3)), np.zeros((0, 3)), end)[0]
    with np.errstate(divide="ignore"):
        est.ba_gm = est.ba_gm * np.exp(-dt / s.acc.extra_tau)
        est.bg_gm = est.bg_gm * np.exp(-dt / s.gyro.extra_tau)
    fade = model.fade(dt)
    lay = model.layout
    for name in ("gnss_pos", "gnss_vel", "mag"):
        sl = lay.get(name)
        if sl is not None:
            setattr(est, name, getattr(est, name) * fade[sl])
    if lay.get("baro") is not None:
        est.baro *= float(fade[lay.get("baro")][0])
    est.prev_inc = (win.dtheta[-1].copy(), win.dv[-1].copy())


def _corrected_track(win: Window, x):
    """The interval's last 0.5 s of samples, corrected by the feedback x (velocity and
    attitude: what the wheel's mean speed needs), for the next interval's first counts."""
    sl = slice(int(np.searchsorted(win.t, win.t[-1] - 0.5)), None)
    q = quat.multiply(quat.from_rotvec(-x[ATT])[None, :], win.q[sl])
    return (win.t[sl], win.lat[sl], win.alt[sl], win.v[sl] - x[VEL], q, win.w[sl])


def _track(track, win: Window):
    """The window's samples, with the previous interval's tail before."""
    cur = (win.t, win.lat, win.alt, win.v, win.q, win.w)
    if track is None:
        return cur
    return tuple(np.concatenate([a[:-1], b]) for a, b in zip(track, cur, strict=True))


def _single(est: Estimate, w0) -> Window:
    """The one-row window of epoch 0."""
    one = np.ones(1)
    empty = np.zeros((0, 3))
    return Window(np.zeros(1), est.lat * one, est.lon * one, est.alt * one, est.v[None, :],
                  np.asarray(est.q)[None, :], np.asarray(w0)[None, :], np.zeros((0, 3, 3)),
                  empty, empty)  # fmt: skip
