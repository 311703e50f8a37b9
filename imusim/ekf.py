"""A reference GNSS/INS filter: loosely coupled error-state EKF with feedback (closed loop).

This module is meant to be read.  It shows, on imusim's own data, how the seed's error-state
model (:mod:`imusim.errorstate`) becomes a working navigation filter, and it is the proof that
a dataset's sensors, truth and error parameters agree with each other: run it over Monte Carlo
runs and the scores (:mod:`imusim.score`) are consistent (ANEES inside its chi-square bounds).

The filter
----------
* **Mechanization** (the "total state"): :func:`imusim.mechanization.strapdown` flies the IMU's
  increments, less the current bias estimates, from one filter epoch to the next in one
  vectorized call per interval.
* **Error state** x, errors computed minus true, in the order of
  :data:`imusim.errorstate.STATE_NAMES` (d_lat, d_lon [rad], d_h [m], dv_ned [m/s], eps_ned
  [rad], b_a [m/s^2], b_g [rad/s]) followed by the augmented states the dataset calls for
  (:func:`state_layout`): the IMU's turn-on bias with its random walk (a random constant per
  axis, for accelerometers and gyros), the GNSS receiver's Gauss-Markov position and velocity
  errors (NED [m], [m/s]) and the barometer's Gauss-Markov bias [m].  The sensor-error states
  are residuals, the true error minus its estimate: the IMU bias residual enters the velocity
  and attitude errors through +T_b^n, as in the seed.
* **Propagation**: P_k+1 = Phi P_k Phi^T + Q_k with Phi and Q_k from the seed's F, G and
  spectral density Q (:func:`imusim.errorstate.system_matrix`, ``noise_matrix``,
  ``noise_psd``), frozen at the interval's midpoint and
  discretized exactly by Van Loan (:func:`imusim.errorstate.discretize`), one Phi per interval.
  Intervals are at most ``max_step_s`` long (1 s), also through a GNSS outage.
* **Measurements**, each as delta_z = h(estimate) - z = H x + v:
  GNSS position and velocity of the antenna (lever arm l, body FRD),
  ``r_a = r + T_b^n l`` and ``v_a = v + T_b^n (w_ib^b x l) - w_ie^n x T_b^n l``;
  the odometer's forward wheel speed, ``s = k e_x^T (T_n^b v + w_eb^b x l)`` (k: the known scale
  factor; averaged over the counting interval when the wheel speed is counted in pulses);
  barometric height, ``h + b_baro + offset``.  R is the sensor's own white noise from the
  manifest (:func:`imusim.noise.noise_model` and the resolved profile).
* **Feedback**: after each update the estimate is applied to the mechanization (position,
  velocity, attitude T_b^n <- exp(-[eps x]) T_b^n) and to the sensor-error estimates (bias
  <- bias + residual), and the error state is reset to zero; P is kept (the reset Jacobian is
  I to first order).

What it does not model (and a score will show): the IMU's scale factor and misalignment, range
clipping and quantization; GNSS fixes off the IMU epochs (``gnss.align: latency``).  The
initial state is the truth's first row plus an error drawn from P0 (``seed``): the dataset has
no alignment phase, and a draw from P0 makes the filter consistent from its first epoch.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from . import earth
from . import errorstate as es
from . import quaternion as quat
from .mechanization import strapdown

__all__ = [
    "DEFAULT_INITIAL_SIGMA",
    "FilterError",
    "FilterOptions",
    "StateLayout",
    "monte_carlo",
    "run_filter",
    "state_layout",
    "write_solution",
]

#: Initial 1-sigma of the navigation errors: horizontal and vertical position [m], velocity
#: [m/s], roll and pitch, heading [rad] (those of :data:`imusim.montecarlo.DEFAULT_INITIAL`).
DEFAULT_INITIAL_SIGMA = {
    "pos_m": 1.0,
    "alt_m": 1.0,
    "vel_mps": 0.05,
    "tilt_rad": 1e-3,
    "yaw_rad": 3e-3,
}

#: Two epochs closer than this are one epoch (far below an IMU interval, far above the
#: rounding of t = k / rate).
_SAME_EPOCH_S = 1e-9


class FilterError(ValueError):
    """A dataset or an option the reference filter cannot work with; ``str(e)`` is one
    paragraph naming the dataset and the reason."""


@dataclass(frozen=True)
class FilterOptions:
    """What the filter uses and how.

    Attributes
    ----------
    gnss, odometer, baro : bool or None
        Use the sensor's measurements; None (default): when the dataset has the sensor.
    gnss_error_states : bool or None
        Augment the GNSS receiver's Gauss-Markov position and velocity errors as states; None
        (default): when the receiver has them (``gm_sigma_*`` > 0).  Without them the filter
        treats the whole GNSS error as white noise of the total variance.
    imu_bias_states : bool or None
        Augment the turn-on bias (and its random walk) as random-constant states; None: when the
        IMU has them.
    max_step_s : float
        Longest propagation interval [s] (one Phi per interval).
    initial_sigma : mapping
        Initial 1-sigma, keys of :data:`DEFAULT_INITIAL_SIGMA` (missing keys: the defaults).
    seed : int or None
        Seed of the initial error drawn from P0; None (default): the dataset's own seed, so that
        the runs of a Monte Carlo batch draw independent initial errors.
    """

    gnss: bool | None = None
    odometer: bool | None = None
    baro: bool | None = None
    gnss_error_states: bool | None = None
    imu_bias_states: bool | None = None
    max_step_s: float = 1.0
    initial_sigma: Mapping = field(default_factory=dict)
    seed: int | None = None


# -- the state vector -----------------------------------------------------------------------------
@dataclass(frozen=True)
class StateLayout:
    """Where each block of the error state sits; ``None`` for a block that is not used.

    The first 15 states are the seed's (:data:`imusim.errorstate.STATE_NAMES`).
    """

    n: int
    names: tuple
    bias_a_const: slice | None = None  # turn-on + random-walk accelerometer bias [m/s^2]
    bias_g_const: slice | None = None  # turn-on + random-walk gyro bias [rad/s]
    gnss_pos: slice | None = None  # GNSS Gauss-Markov position error, NED [m]
    gnss_vel: slice | None = None  # GNSS Gauss-Markov velocity error, NED [m/s]
    baro: slice | None = None  # barometer Gauss-Markov bias [m]


POS, VEL, ATT, BA, BG = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15))


def state_layout(const_bias=False, gnss_pos=False, gnss_vel=False, baro=False) -> StateLayout:
    """The error-state layout: the seed's 15 states and the chosen augmented blocks."""
    names = list(es.STATE_NAMES)
    blocks = {}
    for key, on, block in (
        ("bias_a_const", const_bias, [f"b_a_const_{a}" for a in "xyz"]),
        ("bias_g_const", const_bias, [f"b_g_const_{a}" for a in "xyz"]),
        ("gnss_pos", gnss_pos, ["gnss_n", "gnss_e", "gnss_d"]),
        ("gnss_vel", gnss_vel, ["gnss_v_n", "gnss_v_e", "gnss_v_d"]),
        ("baro", baro, ["baro_bias"]),
    ):
        if on:
            blocks[key] = slice(len(names), len(names) + len(block))
            names += block
    return StateLayout(n=len(names), names=tuple(names), **blocks)


# -- the dataset's error parameters ---------------------------------------------------------------
@dataclass
class _Sensors:
    """Error parameters in SI, per axis, as the filter uses them."""

    vrw: np.ndarray  # accelerometer white noise [m/s^2/sqrt(Hz)]
    arw: np.ndarray  # gyro white noise [rad/s/sqrt(Hz)]
    sigma_a: np.ndarray  # Gauss-Markov bias sigma [m/s^2] and time [s] (inf: none)
    tau_a: np.ndarray
    sigma_g: np.ndarray
    tau_g: np.ndarray
    turn_on_a: np.ndarray  # turn-on bias 1-sigma [m/s^2], [rad/s]
    turn_on_g: np.ndarray
    rw_a: np.ndarray  # bias random-walk density [m/s^2/sqrt(s)], [rad/s/sqrt(s)]
    rw_g: np.ndarray
    gnss: object = None  # imusim.noise.GnssNoise
    odometer: object = None  # imusim.sensors.odometer.OdometerConfig
    baro: object = None  # imusim.sensors.baro.BaroConfig
    imu_rate_hz: float = 100.0


class _Triad(NamedTuple):
    white: np.ndarray  # white-noise density [unit/sqrt(Hz)]
    sigma: np.ndarray  # Gauss-Markov sigma [unit]
    tau: np.ndarray  # and time [s]; inf where there is none
    turn_on: np.ndarray  # turn-on bias 1-sigma [unit]
    random_walk: np.ndarray  # bias random-walk density [unit/sqrt(s)]


def _triad_terms(triad) -> _Triad:
    if triad is None:  # an ideal IMU
        z = np.zeros(3)
        return _Triad(z, z, np.full(3, np.inf), z, z)
    sigma = np.asarray(triad.gm_sigma, dtype=float)
    return _Triad(
        white=np.asarray(triad.white_noise_density, dtype=float),
        sigma=sigma,
        tau=np.where(sigma > 0, np.asarray(triad.gm_tau_s, dtype=float), np.inf),
        turn_on=np.asarray(triad.turn_on_bias_sigma, dtype=float),
        random_walk=np.asarray(triad.random_walk_density, dtype=float),
    )


def _sensors(manifest) -> _Sensors:
    """The dataset's own error parameters (imusim.noise and the resolved profile)."""
    from .noise import noise_model
    from .sensors.baro import BaroConfig
    from .sensors.odometer import OdometerConfig

    nm = noise_model(manifest)
    a, g = _triad_terms(nm.accelerometer), _triad_terms(nm.gyroscope)
    profile = manifest["profile"]
    odo, baro = profile.get("odometer"), profile.get("baro")
    return _Sensors(
        vrw=a.white,
        arw=g.white,
        sigma_a=a.sigma,
        tau_a=a.tau,
        sigma_g=g.sigma,
        tau_g=g.tau,
        turn_on_a=a.turn_on,
        turn_on_g=g.turn_on,
        rw_a=a.random_walk,
        rw_g=g.random_walk,
        gnss=nm.gnss,
        odometer=None if odo is None else OdometerConfig.model_validate(odo),
        baro=None if baro is None else BaroConfig.model_validate(baro),
        imu_rate_hz=float(manifest.get("imu_rate_hz") or profile["imu_rate_hz"]),
    )


# -- process model ------------------------------------------------------------------------------
def _gauss_markov(sigma, tau):
    """A first-order Gauss-Markov process db/dt = -b / tau + w: the density of w, 2 sigma^2 /
    tau, and F = -1 / tau, per axis; both 0 where there is no process (sigma 0 or tau inf)."""
    sigma = np.atleast_1d(np.asarray(sigma, dtype=float))
    tau = np.broadcast_to(np.asarray(tau, dtype=float), sigma.shape)
    on = np.isfinite(tau) & (sigma > 0)
    safe = np.where(on, tau, 1.0)
    return np.where(on, 2.0 * sigma**2 / safe, 0.0), np.where(on, -1.0 / safe, 0.0)


@dataclass
class _ProcessModel:
    """The continuous-time driving noise: G's extra columns and Q, fixed for the run.

    Noise vector: [w_a, w_g, w_agm, w_ggm] (the seed's, 12) followed by one white noise per
    augmented state (its random walk or Gauss-Markov driving noise).
    """

    layout: StateLayout
    Qc: np.ndarray  # (m, m) spectral density
    F_aug: np.ndarray  # (n, n): the augmented states' own dynamics (diagonal)
    tau_a: np.ndarray
    tau_g: np.ndarray


def _process_model(layout: StateLayout, s: _Sensors) -> _ProcessModel:
    """Q of the seed's noises (errorstate.noise_psd) and of one driving noise per augmented
    state, and the augmented states' own F (their diagonal)."""
    n = layout.n
    q_seed = np.diag(es.noise_psd(s.vrw, s.arw, s.sigma_a, s.tau_a, s.sigma_g, s.tau_g))
    q_aug = np.zeros(n - 15)
    F_aug = np.zeros((n, n))

    def put(block, density, rate):
        if block is not None:
            i = np.arange(block.start, block.stop)
            q_aug[i - 15] = density
            F_aug[i, i] = rate

    # Turn-on bias and random walk: a random constant driven by the random walk, F = 0.
    put(layout.bias_a_const, s.rw_a**2, 0.0)
    put(layout.bias_g_const, s.rw_g**2, 0.0)
    if s.gnss is not None:
        g = s.gnss
        put(
            layout.gnss_pos,
            *_gauss_markov([g.gm_sigma_h_m, g.gm_sigma_h_m, g.gm_sigma_v_m], g.gm_tau_s),
        )
        put(layout.gnss_vel, *_gauss_markov(np.full(3, g.gm_sigma_vel_mps), g.gm_tau_vel_s))
    if s.baro is not None:
        put(layout.baro, *_gauss_markov(s.baro.gm_sigma_m, s.baro.gm_tau_s))
    Qc = np.diag(np.concatenate([q_seed, q_aug]))
    return _ProcessModel(layout, Qc, F_aug, s.tau_a, s.tau_g)


def _F_and_G(model: _ProcessModel, row: Mapping):
    """F (n, n) and G (n, m) at one state: the seed's blocks and the augmented ones.

    The constant IMU biases enter exactly as the Gauss-Markov ones do: +T_b^n into the velocity
    error (accelerometer) and the attitude error (gyro).
    """
    lay = model.layout
    n = lay.n
    F = model.F_aug.copy()
    F[:15, :15] = es.system_matrix(row, model.tau_a, model.tau_g)
    G = np.zeros((n, 12 + n - 15))
    G[:15, :12] = es.noise_matrix(row)
    G[15:, 12:] = np.eye(n - 15)
    if lay.bias_a_const is not None:
        C = F[VEL, BA]  # T_b^n, as the seed puts it
        F[VEL, lay.bias_a_const] = C
        F[ATT, lay.bias_g_const] = C
    return F, G


def _initial_covariance(lay: StateLayout, s: _Sensors, lat, alt, sig: Mapping) -> np.ndarray:
    """P0: the navigation errors of ``sig``, every sensor error at its stationary variance."""
    r_m, r_n = earth.radii(lat)
    d = np.zeros(lay.n)
    d[0] = sig["pos_m"] / (r_m + alt)
    d[1] = sig["pos_m"] / ((r_n + alt) * math.cos(lat))
    d[2] = sig["alt_m"]
    d[3:6] = sig["vel_mps"]
    d[6:8] = sig["tilt_rad"]
    d[8] = sig["yaw_rad"]
    d[BA] = s.sigma_a
    d[BG] = s.sigma_g
    if lay.bias_a_const is not None:
        d[lay.bias_a_const] = s.turn_on_a
        d[lay.bias_g_const] = s.turn_on_g
    if lay.gnss_pos is not None:
        d[lay.gnss_pos] = [s.gnss.gm_sigma_h_m, s.gnss.gm_sigma_h_m, s.gnss.gm_sigma_v_m]
    if lay.gnss_vel is not None:
        d[lay.gnss_vel] = s.gnss.gm_sigma_vel_mps
    if lay.baro is not None:
        d[lay.baro] = s.baro.gm_sigma_m
    return np.diag(d**2)


# -- the total state: navigation solution and sensor-error estimates ----------------------------
@dataclass
class _Estimate:
    """The mechanization's state at one epoch and the sensor-error estimates."""

    lat: float
    lon: float
    alt: float
    v: np.ndarray  # NED [m/s]
    q: np.ndarray  # q_b^n
    b_a_gm: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [m/s^2]
    b_g_gm: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [rad/s]
    b_a_const: np.ndarray = field(default_factory=lambda: np.zeros(3))
    b_g_const: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gnss_pos: np.ndarray = field(default_factory=lambda: np.zeros(3))  # GNSS error, NED [m]
    gnss_vel: np.ndarray = field(default_factory=lambda: np.zeros(3))  # [m/s]
    baro: float = 0.0  # barometer bias [m]

    def row(self) -> dict:
        """The state as a truth-like row (the initial state :func:`strapdown` takes)."""
        out = {"lat": self.lat, "lon": self.lon, "alt": self.alt}
        out.update(zip(("v_n", "v_e", "v_d"), self.v, strict=True))
        out.update(zip(("q_w", "q_x", "q_y", "q_z"), self.q, strict=True))
        return out


def _apply_feedback(est: _Estimate, x: np.ndarray, lay: StateLayout) -> None:
    """Correct the total state with the estimated error x and so reset x to zero.

    Navigation errors are computed minus true: subtract them; the attitude error is
    T_b^n(computed) = (I + [eps x]) T_b^n(true), so T_b^n <- exp(-[eps x]) T_b^n.  Sensor-error
    states are residuals (true minus estimate): add them to the estimates.
    """
    est.lat -= x[0]
    est.lon = float(quat.wrap_pi(est.lon - x[1]))
    est.alt -= x[2]
    est.v = est.v - x[VEL]
    est.q = quat.canonical(quat.normalize(quat.multiply(quat.from_rotvec(-x[ATT]), est.q)))
    est.b_a_gm = est.b_a_gm + x[BA]
    est.b_g_gm = est.b_g_gm + x[BG]
    if lay.bias_a_const is not None:
        est.b_a_const = est.b_a_const + x[lay.bias_a_const]
        est.b_g_const = est.b_g_const + x[lay.bias_g_const]
    if lay.gnss_pos is not None:
        est.gnss_pos = est.gnss_pos + x[lay.gnss_pos]
    if lay.gnss_vel is not None:
        est.gnss_vel = est.gnss_vel + x[lay.gnss_vel]
    if lay.baro is not None:
        est.baro += float(x[lay.baro][0])


# -- mechanization between filter epochs ----------------------------------------------------------
def _decay(tau, dt):
    """exp(-dt / tau) per axis, for times dt (n,) [s]: how a Gauss-Markov estimate fades."""
    with np.errstate(divide="ignore"):
        return np.exp(-np.asarray(dt, dtype=float)[:, None] / np.asarray(tau)[None, :])


@dataclass
class _Window:
    """The mechanized interval between two filter epochs."""

    t: np.ndarray  # IMU epochs t_k0 .. t_k1 [s]
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    v: np.ndarray  # (m, 3)
    q: np.ndarray  # (m, 4)
    w_b: np.ndarray  # compensated angular rate samples w_ib^b (m, 3) [rad/s]
    f_n_mean: np.ndarray  # mean specific force over the interval in NED [m/s^2]


def _mechanize(est: _Estimate, imu: Mapping, k0: int, k1: int, s: _Sensors, g_const) -> _Window:
    """Fly the IMU from epoch k0 to k1 with the current bias estimates removed.

    The Gauss-Markov bias estimates fade as their expectation does, b(t) = b(t0) exp(-(t -
    t0) / tau); an increment over (t_{k-1}, t_k] loses the trapezoid dt (b(t_{k-1}) + b(t_k))
    / 2 of them, as the dataset's own increments carry the true bias.
    """
    sl = slice(k0, k1 + 1)
    t = imu["t"][sl]
    age = t - t[0]
    b_a = est.b_a_gm * _decay(s.tau_a, age) + est.b_a_const  # (m, 3)
    b_g = est.b_g_gm * _decay(s.tau_g, age) + est.b_g_const
    dt = np.diff(t)[:, None]
    # strapdown's inertial frame is the Earth frame at t = 0 of its record: give it the time
    # since the start of the interval.
    window = {"t": age}
    comp = {}
    for rate, inc, b in (("f", "dv", b_a), ("w", "dtheta", b_g)):
        r = imu[rate][sl] - b
        d = imu[inc][sl].copy()
        d[1:] -= 0.5 * dt * (b[:-1] + b[1:])
        comp[rate], comp[inc] = r, d
        for i, a in enumerate("xyz"):
            window[f"{rate}_{a}"] = r[:, i]
            window[f"{inc}_{a}"] = d[:, i]
    nav = strapdown(window, est.row(), gravity_constant=g_const)
    # Mean specific force in NED: the increments rotated by the attitude at the start of each
    # IMU interval (the F matrix wants f^n = T_b^n f^b over the interval).
    f_n = quat.rotate(nav.q[:-1], comp["dv"][1:]).sum(axis=0) / max(t[-1] - t[0], 1e-12)
    return _Window(t, nav.lat, nav.lon, nav.alt, nav.v_ned, nav.q, comp["w"], f_n)


def _mid_row(win: _Window) -> dict:
    """The state at the interval's midpoint as an errorstate row (F is frozen there)."""
    j = len(win.t) // 2
    q = win.q[j]
    f_b = quat.rotate(quat.conjugate(q), win.f_n_mean)  # so that T_b^n f_b = mean f^n
    row = {"lat": win.lat[j], "alt": win.alt[j]}
    row.update(zip(("v_n", "v_e", "v_d"), win.v[j], strict=True))
    row.update(zip(("q_w", "q_x", "q_y", "q_z"), q, strict=True))
    row.update(zip(("f_x", "f_y", "f_z"), f_b, strict=True))
    return row


# -- measurements: delta_z = h(estimate) - z = H x + v ------------------------------------------
@dataclass
class _Measurement:
    H: np.ndarray  # (p, n)
    dz: np.ndarray  # (p,)
    R: np.ndarray  # (p,) white-noise variances


def _ned_scale(lat, alt):
    """d(north, east, down) / d(d_lat, d_lon, d_h): the position error in metres."""
    r_m, r_n = earth.radii(lat)
    return np.diag([r_m + alt, (r_n + alt) * math.cos(lat), -1.0])


def _gnss_measurement(est, w_b, fix, lay, s: _Sensors, augmented: bool) -> _Measurement:
    """GNSS antenna position (NED [m]) and velocity [m/s] against the mechanization.

    Predicted antenna: r_a = r + T_b^n l and v_a = v + T_b^n (w_ib^b x l) - w_ie^n x T_b^n l
    (the second term is the body's rotation, the third removes the Earth's: v_a is relative to
    the Earth).  With the error state: delta(T_b^n u) = -[(T_b^n u) x] eps, and the gyro's
    residual bias adds T_b^n (b_g x l) = -T_b^n [l x] b_g.  The receiver's Gauss-Markov error,
    when augmented, is estimated and removed from z; its residual enters with H = -I.
    """
    g = s.gnss
    n = lay.n
    C = quat.to_dcm(est.q)
    lever = np.asarray(g.lever_arm_m, dtype=float)
    arm = C @ lever
    r_m, r_n = earth.radii(est.lat)
    rm, rn = r_m + est.alt, (r_n + est.alt) * math.cos(est.lat)
    # Position: the antenna predicted from the state, minus the fix, in metres north/east/down.
    dz_p = np.array(
        [
            (est.lat + arm[0] / rm - fix["lat"]) * rm,
            float(quat.wrap_pi(est.lon + arm[1] / rn - fix["lon"])) * rn,
            -(est.alt - arm[2] - fix["alt"]),
        ]
    )
    H_p = np.zeros((3, n))
    H_p[:, POS] = _ned_scale(est.lat, est.alt)
    H_p[:, ATT] = -es.skew(arm)
    # Velocity.
    w_ie = earth.earth_rate_n(est.lat)
    u_n = C @ np.cross(w_b, lever)
    v_a = est.v + u_n - np.cross(w_ie, arm)
    dz_v = v_a - np.array([fix["v_n"], fix["v_e"], fix["v_d"]])
    H_v = np.zeros((3, n))
    H_v[:, VEL] = np.eye(3)
    H_v[:, ATT] = -es.skew(u_n) + es.skew(w_ie) @ es.skew(arm)
    H_v[:, BG] = -C @ es.skew(lever)
    if lay.bias_g_const is not None:
        H_v[:, lay.bias_g_const] = H_v[:, BG]
    # Noise: the receiver's white noise; its Gauss-Markov part too when it is not a state.  The
    # gyro's white noise in the rate sample moves the lever-arm velocity by ~ N sqrt(rate) |l|.
    var_p = np.array([g.sigma_h_m, g.sigma_h_m, g.sigma_v_m]) ** 2
    var_v = np.full(3, g.sigma_vel_mps**2)
    gm_p = np.array([g.gm_sigma_h_m, g.gm_sigma_h_m, g.gm_sigma_v_m]) ** 2
    gm_v = np.full(3, g.gm_sigma_vel_mps**2)
    if augmented and lay.gnss_pos is not None:
        dz_p += est.gnss_pos
        H_p[:, lay.gnss_pos] = -np.eye(3)
    else:
        var_p = var_p + gm_p
    if augmented and lay.gnss_vel is not None:
        dz_v += est.gnss_vel
        H_v[:, lay.gnss_vel] = -np.eye(3)
    else:
        var_v = var_v + gm_v
    gyro_sample_sigma = float(np.max(s.arw)) * math.sqrt(s.imu_rate_hz)  # [rad/s]
    var_v = var_v + (gyro_sample_sigma * np.linalg.norm(lever)) ** 2
    return _Measurement(
        np.vstack([H_p, H_v]), np.concatenate([dz_p, dz_v]), np.concatenate([var_p, var_v])
    )


def _wheel_speed(lat, alt, v, q, w_b, lever, scale):
    """Measured-like forward speed of the wheel: k e_x^T (T_n^b v + w_eb^b x l), per epoch."""
    q_nb = quat.conjugate(q)
    w_in = earth.earth_rate_n(lat) + earth.transport_rate_n(lat, alt, v)  # w_ie^n + w_en^n
    w_eb = w_b - quat.rotate(q_nb, w_in)  # w_eb^b = w_ib^b - T_n^b (w_ie^n + w_en^n)
    v_b = quat.rotate(q_nb, v) + quat.cross(w_eb, np.broadcast_to(lever, v.shape))
    return scale * v_b[..., 0]


def _odometer_measurement(est, win: _Window, hist: _Window | None, z, t, lay, s) -> _Measurement:
    """The wheel's forward speed against the mechanization.

    H: d s / d dv = k (T_n^b)_x, d s / d eps = k (T_n^b [v x])_x (since T_n^b(computed) = T_n^b
    (I - [eps x])), d s / d b_g = -k [l x]_x.  With pulses the dataset's speed is the count over
    (t_{j-1}, t_j] divided by the interval: the prediction is the trapezoid mean of the
    mechanized speed over it, and the count's rounding adds (1 / (ppm dt))^2 / 6 of variance
    (the difference of two uniform remainders).
    """
    o = s.odometer
    lever = np.asarray(o.lever_arm_m, dtype=float)
    k = 1.0 + o.scale_factor_percent / 100.0
    C = quat.to_dcm(est.q)
    var = o.sigma_mps**2
    if o.pulses_per_m is None:  # the speed at t_j: the mechanization's at the window's end
        pred = float(_wheel_speed(win.lat, win.alt, win.v, win.q, win.w_b, lever, k)[-1])
    else:  # the mean speed over the counting interval (t_j - dt, t_j]
        dt = 1.0 / o.rate_hz
        parts = [w for w in (hist, win) if w is not None]
        tt = np.concatenate([w.t for w in parts])
        speed = np.concatenate(
            [_wheel_speed(w.lat, w.alt, w.v, w.q, w.w_b, lever, k) for w in parts]
        )
        tt, first = np.unique(tt, return_index=True)  # the windows share their joining epoch
        speed = speed[first]
        inside = tt >= t - dt - _SAME_EPOCH_S
        tt, speed = tt[inside], speed[inside]
        span = tt[-1] - tt[0]
        mean = (
            np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(tt)) / span if span > 0 else speed[-1]
        )
        pred = float(mean)
        var += (1.0 / (o.pulses_per_m * dt)) ** 2 / 6.0
    H = np.zeros((1, lay.n))
    H[0, VEL] = k * C[:, 0]
    H[0, ATT] = k * C[:, 0] @ es.skew(est.v)
    H[0, BG] = -k * es.skew(lever)[0]
    if lay.bias_g_const is not None:
        H[0, lay.bias_g_const] = H[0, BG]
    return _Measurement(H, np.array([pred - z]), np.array([var]))


def _baro_measurement(est, z, lay, s) -> _Measurement:
    """Barometric height: predicted h + b_baro + offset against the reading; H = [d_h: 1, b: -1]."""
    b = s.baro
    H = np.zeros((1, lay.n))
    H[0, 2] = 1.0
    var = b.sigma_m**2
    pred = est.alt + b.offset_m
    if lay.baro is not None:
        pred += est.baro
        H[0, lay.baro] = -1.0
    else:
        var += b.gm_sigma_m**2
    return _Measurement(H, np.array([pred - z]), np.array([var]))


def _update(P, meas: list[_Measurement]):
    """One Kalman update with the stacked measurements, Joseph form.

    K = P H^T (H P H^T + R)^-1, x = K delta_z, P = (I - K H) P (I - K H)^T + K R K^T.
    Returns x and the updated P.
    """
    H = np.vstack([m.H for m in meas])
    dz = np.concatenate([m.dz for m in meas])
    R = np.diag(np.concatenate([m.R for m in meas]))
    S = H @ P @ H.T + R
    K = np.linalg.solve(S, H @ P).T  # S is symmetric: K^T = S^-1 H P
    x = K @ dz
    A = np.eye(len(P)) - K @ H
    P = A @ P @ A.T + K @ R @ K.T
    return x, 0.5 * (P + P.T)


def _move_on(est: _Estimate, win: _Window, dt: float, model: _ProcessModel, s: _Sensors):
    """The total state at the end of an interval: the mechanized end point, and every
    Gauss-Markov estimate faded by exp(-dt / tau), as its expectation does."""
    lay = model.layout
    est.lat, est.lon, est.alt = float(win.lat[-1]), float(win.lon[-1]), float(win.alt[-1])
    est.v, est.q = win.v[-1].copy(), win.q[-1].copy()
    est.b_a_gm = est.b_a_gm * _decay(s.tau_a, [dt])[0]
    est.b_g_gm = est.b_g_gm * _decay(s.tau_g, [dt])[0]
    fade = np.exp(model.F_aug.diagonal() * dt)  # 1 for a state that does not decay
    if lay.gnss_pos is not None:
        est.gnss_pos = est.gnss_pos * fade[lay.gnss_pos]
    if lay.gnss_vel is not None:
        est.gnss_vel = est.gnss_vel * fade[lay.gnss_vel]
    if lay.baro is not None:
        est.baro *= float(fade[lay.baro][0])


# -- BLAS threads -------------------------------------------------------------------------------
def _openblas_thread_controls():
    """(get, set) of the number of threads of every OpenBLAS loaded in this process (Linux).

    numpy and scipy each bring their own OpenBLAS, whose symbols carry a build prefix and
    suffix (``scipy_openblas_set_num_threads64_``): every such pair found is returned.
    """
    import ctypes

    try:
        with open("/proc/self/maps", encoding="utf-8") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower()}
    except OSError:
        return []
    controls = []
    for path in sorted(p for p in paths if p.startswith("/")):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for prefix in ("", "scipy_"):
            for suffix in ("", "_", "64_"):
                get = getattr(lib, f"{prefix}openblas_get_num_threads{suffix}", None)
                put = getattr(lib, f"{prefix}openblas_set_num_threads{suffix}", None)
                if get is not None and put is not None:
                    controls.append((get, put))
                    break
            else:
                continue
            break
    return controls


@contextlib.contextmanager
def _one_blas_thread():
    """Run with one OpenBLAS thread, and restore the counts after.

    The filter's matrices are 20 to 30 wide (the Van Loan exponential 40 to 60), where BLAS
    threads cost more than they give, and on a busy machine far more (measured: the Van Loan
    exponential 70 times slower with two threads on two loaded cores).  Best effort: where no
    OpenBLAS is found (another BLAS, another system) nothing changes.
    """
    saved = []
    try:
        for get, put in _openblas_thread_controls():
            saved.append((put, int(get())))
            put(1)
    except (OSError, ValueError, AttributeError):
        pass
    try:
        yield
    finally:
        for put, n in saved:
            put(n)


# -- the filter -----------------------------------------------------------------------------------
def _on_grid(t_imu, t, what, path):
    """Indices of the IMU epochs at times t; FilterError for a time off the grid."""
    k = np.clip(np.searchsorted(t_imu, t), 0, len(t_imu) - 1)
    prev = np.clip(k - 1, 0, len(t_imu) - 1)
    k = np.where(np.abs(t_imu[prev] - t) < np.abs(t_imu[k] - t), prev, k)
    off = np.abs(t_imu[k] - t)
    if off.size and off.max() > _SAME_EPOCH_S:
        j = int(np.argmax(off))
        raise FilterError(
            f"{path}: the {what} epoch t = {t[j]!r} s is not an IMU epoch; the reference filter "
            "processes measurements at IMU epochs (use a rate that divides the IMU rate, and "
            "gnss.align: imu)"
        )
    return k


def _columns(frame, names):
    return {c: np.asarray(frame[c], dtype=float) for c in names}


def _as_dataset(dataset):
    from .dataset import Dataset, load

    if isinstance(dataset, Dataset):
        return dataset, str(dataset.path) if dataset.path is not None else "<dataset>"
    return load(dataset), os.fspath(dataset)


def _choose(flag, available, what, path):
    if flag is None:
        return available
    if flag and not available:
        raise FilterError(
            f"{path}: the filter was asked to use the {what}, which the dataset has not"
        )
    return bool(flag)


def _imu_arrays(ds, path) -> dict:
    """The IMU record as arrays: ``t`` (n,), ``f``, ``w``, ``dv``, ``dtheta`` (n, 3)."""
    frame = ds.imu
    imu = {"t": frame["t"].to_numpy(dtype=float)}
    if len(imu["t"]) < 2:
        raise FilterError(f"{path}: the IMU has {len(imu['t'])} epoch(s); the filter needs two")
    for c in ("f", "w", "dv", "dtheta"):
        imu[c] = np.stack([frame[f"{c}_{a}"].to_numpy(dtype=float) for a in "xyz"], -1)
    return imu


def _measurement_events(ds, t_imu, gnss, odometer, baro, path) -> dict[int, dict]:
    """The measurements to use, by IMU epoch index: {k: {"gnss": fix, "odometer": speed,
    "baro": height}} (valid GNSS fixes only; no odometer at row 0, which closes no interval)."""
    events: dict[int, dict] = {}
    if gnss:
        fixes = ds.gnss[ds.gnss["valid"].to_numpy(bool)]
        cols = _columns(fixes, ("t", "lat", "lon", "alt", "v_n", "v_e", "v_d"))
        for j, k in enumerate(_on_grid(t_imu, cols["t"], "GNSS", path)):
            events.setdefault(int(k), {})["gnss"] = {c: cols[c][j] for c in cols}
    if odometer:
        od = _columns(ds["odometer"], ("t", "speed"))
        for j, k in enumerate(_on_grid(t_imu, od["t"], "odometer", path)):
            if k > 0:
                events.setdefault(int(k), {})["odometer"] = od["speed"][j]
    if baro:
        ba = _columns(ds["baro"], ("t", "alt"))
        for j, k in enumerate(_on_grid(t_imu, ba["t"], "barometer", path)):
            events.setdefault(int(k), {})["baro"] = ba["alt"][j]
    return events


def _initial_estimate(first, P0, seed) -> _Estimate:
    """The truth's first row plus a navigation error drawn from P0 (seeded); no sensor-error
    estimate yet (the true ones are the dataset's draws, which P0 covers)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x1F11]))
    dx = rng.multivariate_normal(np.zeros(9), P0[:9, :9], method="cholesky")
    q_true = np.array([float(first[c]) for c in ("q_w", "q_x", "q_y", "q_z")])
    return _Estimate(
        lat=float(first["lat"]) + dx[0],
        lon=float(first["lon"]) + dx[1],
        alt=float(first["alt"]) + dx[2],
        v=np.array([float(first[c]) for c in ("v_n", "v_e", "v_d")]) + dx[VEL],
        q=quat.canonical(quat.multiply(quat.from_rotvec(dx[ATT]), q_true)),
    )


def run_filter(dataset, options: FilterOptions | None = None, *, progress=None):
    """Run the reference GNSS/INS filter over a dataset.

    Parameters
    ----------
    dataset : Dataset or path
        A dataset (:func:`imusim.load`, :func:`imusim.simulate`) or its folder.
    options : FilterOptions, optional
    progress : callable, optional
        ``progress(done, total)`` after each filter epoch, in IMU epochs (the command line's
        bar).

    Returns
    -------
    pandas.DataFrame
        The solution in the score format (docs/score.md), one row per filter epoch (every
        measurement epoch and at least every ``max_step_s``), after the update: ``t``, ``lat``,
        ``lon`` [rad], ``alt`` [m], ``v_n, v_e, v_d`` [m/s], ``q_w .. q_z``, the 1-sigma
        ``sigma_pos_n/e/d`` [m], ``sigma_v_n/e/d`` [m/s], ``sigma_att_n/e/d`` [rad] and the
        off-diagonal covariances ``cov_pos_ne`` ... ``cov_att_ed``, the bias estimates
        ``b_a_x .. b_g_z`` with their sigma ``sigma_b_a_x ..``.  ``frame.attrs`` holds the
        state layout and the update counts.

    Raises
    ------
    FilterError
        A dataset the filter cannot use (no GNSS, measurements off the IMU epochs, a bad
        option).
    imusim.dataset.DatasetError
        A damaged dataset folder.
    """
    import pandas as pd

    opt = options or FilterOptions()
    ds, path = _as_dataset(dataset)
    if not (math.isfinite(opt.max_step_s) and opt.max_step_s > 0):
        raise FilterError(
            f"max_step_s must be a positive number of seconds, got {opt.max_step_s!r}"
        )
    unknown = set(opt.initial_sigma) - set(DEFAULT_INITIAL_SIGMA)
    if unknown:
        raise FilterError(
            f"unknown initial_sigma key(s) {', '.join(sorted(unknown))}; the keys are "
            f"{', '.join(DEFAULT_INITIAL_SIGMA)}"
        )
    sig0 = {**DEFAULT_INITIAL_SIGMA, **opt.initial_sigma}
    s = _sensors(ds.manifest)
    g_const = ds.manifest["profile"].get("constant_gravity_mps2")
    use_gnss = _choose(opt.gnss, ds.gnss is not None, "GNSS receiver", path)
    use_odo = _choose(opt.odometer, "odometer" in ds.tables, "odometer", path)
    use_baro = _choose(opt.baro, "baro" in ds.tables, "barometer", path)
    if not (use_gnss or use_odo or use_baro):
        raise FilterError(
            f"{path}: no aiding sensor to use (the filter needs GNSS, odometer or baro)"
        )
    g = s.gnss
    gm_pos = use_gnss and (g.gm_sigma_h_m > 0 or g.gm_sigma_v_m > 0)
    gm_vel = use_gnss and g.gm_sigma_vel_mps > 0
    aug_gnss = _choose(opt.gnss_error_states, gm_pos or gm_vel, "GNSS error states", path)
    has_const = any(np.any(a > 0) for a in (s.turn_on_a, s.turn_on_g, s.rw_a, s.rw_g))
    const = has_const if opt.imu_bias_states is None else bool(opt.imu_bias_states)
    lay = state_layout(
        const_bias=const,
        gnss_pos=aug_gnss and gm_pos,
        gnss_vel=aug_gnss and gm_vel,
        baro=use_baro and s.baro.gm_sigma_m > 0,
    )
    model = _process_model(lay, s)

    imu = _imu_arrays(ds, path)
    t_imu = imu["t"]
    events = _measurement_events(ds, t_imu, use_gnss, use_odo, use_baro, path)
    # Filter epochs: every measurement epoch and a regular grid of at most max_step_s.
    step = max(1, int(math.floor(opt.max_step_s * s.imu_rate_hz + 1e-9)))
    epochs = np.array(sorted(set(range(0, len(t_imu), step)) | {len(t_imu) - 1} | set(events)))
    first = ds.truth.iloc[0]
    P = _initial_covariance(lay, s, float(first["lat"]), float(first["alt"]), sig0)
    seed = int(ds.manifest.get("seed", 0)) if opt.seed is None else int(opt.seed)
    est = _initial_estimate(first, P, seed)

    out = _Recorder(len(epochs), lay)
    counts = {"gnss": 0, "odometer": 0, "baro": 0}

    def measure_and_update(k, win, hist, w_b):
        """The update with every measurement of epoch k, then the feedback (closed loop)."""
        nonlocal P
        ev = events.get(k, {})
        meas = []
        if "gnss" in ev:
            meas.append(_gnss_measurement(est, w_b, ev["gnss"], lay, s, aug_gnss))
        if "odometer" in ev:
            meas.append(_odometer_measurement(est, win, hist, ev["odometer"], t_imu[k], lay, s))
        if "baro" in ev:
            meas.append(_baro_measurement(est, ev["baro"], lay, s))
        for name in ev:
            counts[name] += 1
        if meas:
            x, P = _update(P, meas)
            _apply_feedback(est, x, lay)
        out.add(t_imu[k], est, P)

    with _one_blas_thread():
        measure_and_update(0, None, None, imu["w"][0])  # no bias estimate yet at epoch 0
        hist = None
        for k0, k1 in zip(epochs[:-1], epochs[1:], strict=True):
            win = _mechanize(est, imu, int(k0), int(k1), s, g_const)
            dt = float(win.t[-1] - win.t[0])
            F, G = _F_and_G(model, _mid_row(win))
            Phi, Qd = es.discretize(F, G, model.Qc, dt)  # Van Loan, F frozen at the midpoint
            P = Phi @ P @ Phi.T + Qd
            P = 0.5 * (P + P.T)
            _move_on(est, win, dt, model, s)
            measure_and_update(int(k1), win, hist, win.w_b[-1])
            hist = win
            if progress is not None:
                progress(int(k1) + 1, len(t_imu))

    frame = pd.DataFrame(out.columns())
    frame.attrs.update(
        {
            "states": list(lay.names),
            "updates": counts,
            "gnss_error_states": lay.gnss_pos is not None or lay.gnss_vel is not None,
            "dataset": path,
        }
    )
    return frame


class _Recorder:
    """The solution table, one row per filter epoch (preallocated columns)."""

    NAV = ("lat", "lon", "alt", "v_n", "v_e", "v_d", "q_w", "q_x", "q_y", "q_z")
    AXES = "ned"

    def __init__(self, n, lay: StateLayout):
        self.lay = lay
        self.i = 0
        names = ["t", *self.NAV]
        for block in ("pos", "v", "att"):
            names += [f"sigma_{block}_{a}" for a in self.AXES]
            names += [f"cov_{block}_{a}{b}" for a, b in (("n", "e"), ("n", "d"), ("e", "d"))]
        names += [f"b_{s}_{a}" for s in "ag" for a in "xyz"]
        names += [f"sigma_b_{s}_{a}" for s in "ag" for a in "xyz"]
        self.data = {c: np.empty(n) for c in names}

    def add(self, t, est: _Estimate, P):
        d, i, lay = self.data, self.i, self.lay
        d["t"][i] = t
        for c, v in zip(self.NAV, (est.lat, est.lon, est.alt, *est.v, *est.q), strict=True):
            d[c][i] = v
        T = _ned_scale(est.lat, est.alt)
        blocks = {"pos": T @ P[POS, POS] @ T.T, "v": P[VEL, VEL], "att": P[ATT, ATT]}
        for name, cov in blocks.items():
            for j, a in enumerate(self.AXES):
                d[f"sigma_{name}_{a}"][i] = math.sqrt(max(cov[j, j], 0.0))
            for (a, b), (j, l) in zip(
                (("n", "e"), ("n", "d"), ("e", "d")), ((0, 1), (0, 2), (1, 2)), strict=True
            ):
                d[f"cov_{name}_{a}{b}"][i] = cov[j, l]
        # Total bias estimates and their sigma (Gauss-Markov plus constant part).
        for sensor, gm, const, sl_gm, sl_c in (
            ("a", est.b_a_gm, est.b_a_const, BA, lay.bias_a_const),
            ("g", est.b_g_gm, est.b_g_const, BG, lay.bias_g_const),
        ):
            var = np.diag(P[sl_gm, sl_gm]).copy()
            if sl_c is not None:
                var += np.diag(P[sl_c, sl_c]) + 2.0 * np.diag(P[sl_gm, sl_c])
            for j, a in enumerate("xyz"):
                d[f"b_{sensor}_{a}"][i] = gm[j] + const[j]
                d[f"sigma_b_{sensor}_{a}"][i] = math.sqrt(max(var[j], 0.0))
        self.i += 1

    def columns(self):
        return {c: v[: self.i] for c, v in self.data.items()}


def write_solution(frame, path, *, force=False) -> Path:
    """Write a solution table to ``path``: Parquet (``.parquet``) or CSV (``.csv``).

    Raises
    ------
    FilterError
        Another extension, or an existing file without ``force``.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        raise FilterError(
            f"{path}: the solution's extension chooses its format, .parquet or .csv; got "
            f"{suffix or 'none'}"
        )
    if path.exists() and not force:
        raise FilterError(f"{path}: exists; give --force to replace it")
    if not path.parent.is_dir():
        raise FilterError(f"{path}: folder {path.parent} does not exist")
    tmp = path.with_name(f".{path.name}.tmp")
    if suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.Table.from_pandas(frame, preserve_index=False), tmp)
    else:
        frame.to_csv(tmp, index=False, float_format="%.17g")
    os.replace(tmp, path)
    return path


# -- Monte Carlo: many runs of a profile, filtered and scored ------------------------------------
#: Environment of spawned workers (where fork is not available): one BLAS thread from the start,
#: for the same reason as :func:`_one_blas_thread`.
_WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def _worker_environment():
    saved = {k: os.environ.get(k) for k in _WORKER_ENV}
    os.environ.update(_WORKER_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _one_run(job):
    """Simulate run ``seed`` of a profile, filter it with each variant, score each solution."""
    from .pipeline import simulate
    from .score import score

    profile, seed, sim, variants = job
    ds = simulate(profile, seed=seed, **sim)
    out = {}
    for name, options in variants.items():
        out[name] = score(ds, run_filter(ds, options))  # seed None: the run's own
    return out


def monte_carlo(profile, runs, variants=None, *, first_seed=0, processes=None, **simulate_kw):
    """Filter and score ``runs`` simulated runs of a profile; the consistency over all of them.

    Each run is :func:`imusim.simulate` with seed ``first_seed + r`` (its own sensor errors),
    filtered by :func:`run_filter` with each of ``variants`` (the initial error drawn with the
    run's seed unless a variant sets one) and scored by :func:`imusim.score.score`;
    :func:`imusim.score.combine_runs` gives the ANEES over the runs.  Runs go to ``processes``
    worker processes (default: the machine's cores), forked (or, where there is no fork,
    spawned: then call this under ``if __name__ == "__main__":`` in a script).

    Parameters
    ----------
    profile : str, Path or dict
        A profile (a shipped name, a file, or a dict as read from YAML).
    runs : int
        Number of runs (at least 2).
    variants : mapping of str to FilterOptions, optional
        Filter settings to compare on the same data; default ``{"filter": FilterOptions()}``.
    **simulate_kw
        ``rate_hz``, ``imu``, ``duration_s`` for :func:`imusim.simulate`.

    Returns
    -------
    dict of str to imusim.score.BatchScore
        Per variant.
    """
    import multiprocessing as mp

    from .score import combine_runs

    variants = dict(variants or {"filter": FilterOptions()})
    if isinstance(profile, (str, os.PathLike)) and os.path.exists(profile):
        profile = os.fspath(profile)
    jobs = [(profile, first_seed + r, simulate_kw, variants) for r in range(runs)]
    processes = max(1, min(processes or os.cpu_count() or 1, runs))
    if processes == 1:
        results = [_one_run(j) for j in jobs]
    else:
        # Forked workers share the parent's modules; where there is no fork they are spawned,
        # and then a script must call this under ``if __name__ == "__main__":``.
        method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
        with _worker_environment():
            pool = mp.get_context(method).Pool(processes)
        try:
            results = pool.map(_one_run, jobs, chunksize=1)
            pool.close()
            pool.join()
        finally:
            pool.terminate()
            pool.join()
    seeds = [first_seed + r for r in range(runs)]
    return {name: combine_runs([r[name] for r in results], seeds) for name in variants}
