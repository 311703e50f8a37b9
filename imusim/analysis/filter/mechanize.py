"""The filter's total state and its prediction: a strapdown mechanization of the compensated
IMU over one interval, vectorized over the interval's samples.

The increments are compensated with the current estimates of the IMU's errors,
``(I + E_hat)^-1 (D - int b_hat dt)``: the injector's model ``D_meas = (I + E) D + int b dt + ...``
inverted (:mod:`imusim.sensors.imu.injector`).  The Gauss-Markov bias estimates fade over the
interval as their expectation does, b(t) = b(t0) exp(-(t - t0) / tau), and the bias is taken
piecewise linear between epochs as the injector takes it (the trapezoid per increment).

The mechanization is the seed's navigation-frame equations in increment form:

* attitude: T_b^n(t_k) = T_(n0)^(n(t_k)) T_b^n(t_0) T_(b(t_k))^(b(t_0)); the body part is the
  cumulative product of the rotations dtheta_k + dtheta_(k-1) x dtheta_k / 12 (two-sample coning),
  a log-depth scan (:func:`imusim.nav.quaternion.cumulative_product`); the navigation frame turns at
  omega_in^n = omega_ie^n + omega_en^n, first at the window's start, then (second pass) at each
  sample interval's middle from the first pass's velocity and position, its rotation vectors
  summed (their commutators are of order |omega_in dt|^2, 1e-14 rad);
* velocity: v_k = v_(k-1) + T_b^n(t_(k-1)) (dv_k + dtheta_k x dv_k / 2 + (dtheta_(k-1) x dv_k +
  dv_(k-1) x dtheta_k) / 12) + (g^n - (2 omega_ie^n + omega_en^n) x v) dt, the gravity and
  Coriolis term at the sample interval's middle, in two passes (the second with the first's
  velocities and heights);
* position: the trapezoid of D v^n, with the radii and cos(lat) at each sample.

With an ideal IMU this flies car.yaml's first 120 s at 20 Hz back to the truth within
millimetres (tests/test_filter.py); its errors are far below the filter's own sigma.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...nav import earth
from ...nav import errorstate as es
from ...nav import quaternion as quat

__all__ = ["Estimate", "Window", "g_hat", "gm_bias", "mechanize"]


def _z3():
    return np.zeros(3)


@dataclass
class Estimate:
    """The total state: the navigation solution and every sensor-error estimate."""

    lat: float
    lon: float
    alt: float
    v: np.ndarray  # NED [m/s]
    q: np.ndarray  # q_b^n
    ba: np.ndarray = field(default_factory=_z3)  # Gauss-Markov accelerometer bias [m/s^2]
    bg: np.ndarray = field(default_factory=_z3)  # [rad/s]
    ba_on: np.ndarray = field(default_factory=_z3)  # turn-on bias (+ random walk)
    bg_on: np.ndarray = field(default_factory=_z3)
    Ea: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # scale factor, misalignment
    Eg: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    ba_gm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # further GM components
    bg_gm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    Gg: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # gyro g-sensitivity
    # The responses to f^2: accelerometer nonlinearity (diagonal), gyro g^2-sensitivity.
    Na: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    Ng: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    Nw: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # gyro nonlinearity (diag)
    Sg: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # its SF g-sensitivity
    gnss_pos: np.ndarray = field(default_factory=_z3)  # receiver error, NED [m]
    gnss_vel: np.ndarray = field(default_factory=_z3)  # [m/s]
    baro: float = 0.0  # barometer bias [m]
    mag: np.ndarray = field(default_factory=_z3)  # magnetometer bias, body [T]
    prev_inc: tuple | None = None  # the last compensated (dtheta, dv), for coning and sculling


@dataclass
class Window:
    """One mechanized interval: epochs k0 .. k1 (m + 1 rows, m IMU intervals)."""

    t: np.ndarray  # (m + 1,) [s]
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray
    v: np.ndarray  # (m + 1, 3)
    q: np.ndarray  # (m + 1, 4)
    w: np.ndarray  # compensated rate samples w_ib^b (m + 1, 3) [rad/s]
    C: np.ndarray  # T_b^n at the start of each IMU interval (m, 3, 3)
    dtheta: np.ndarray  # compensated increments (m, 3)
    dv: np.ndarray

    def row(self, j: int) -> dict:
        """Row j as an errorstate row (without f)."""
        out = {"lat": self.lat[j], "alt": self.alt[j]}
        out.update(zip(("v_n", "v_e", "v_d"), self.v[j], strict=True))
        out.update(zip(("q_w", "q_x", "q_y", "q_z"), self.q[j], strict=True))
        return out

    def part(self, a: int, b: int) -> Window:
        """Rows a .. b of the window (b > a) as a window of its own (views)."""
        return Window(self.t[a : b + 1], self.lat[a : b + 1], self.lon[a : b + 1],
                      self.alt[a : b + 1], self.v[a : b + 1], self.q[a : b + 1],
                      self.w[a : b + 1], self.C[a:b], self.dtheta[a:b], self.dv[a:b])  # fmt: skip

    def interval_terms(self, Ea, Eg, Gg=(), Na=(), Ng=(), Nw=(), Sg=()):
        """What F needs of the interval: the midpoint row (with f^b such that T_b^n f^b is
        the mean specific force in NED), mean T_b^n, T_b^n at the midpoint, and the E,
        g-sensitivity and f^2-response elements' mean columns."""
        T = float(self.t[-1] - self.t[0])
        j = len(self.t) // 2
        f_n = np.einsum("kij,kj->i", self.C, self.dv) / T
        C_mid = quat.to_dcm(self.q[j])
        mid = self.row(j)
        mid.update(zip(("f_x", "f_y", "f_z"), C_mid.T @ f_n, strict=True))
        Ma = es.scale_misalignment_columns(self.C, self.dv, Ea, T)
        Mg = es.scale_misalignment_columns(self.C, self.dtheta, Eg, T)
        # The g-sensitivity's error G_ij f_j enters the rate as E_g's does w_j: its regressor
        # is the specific force, whose increments are dv.
        Mgs = es.scale_misalignment_columns(self.C, self.dv, Gg, T) if Gg else None
        # The f^2 terms' regressor: per IMU interval the integral of f_j^2, dv_j^2 / dt to
        # first order (the specific force is smooth within one interval).
        sq = self.dv**2 / np.diff(self.t)[:, None] if (Na or Ng) else None
        Mna = es.scale_misalignment_columns(self.C, sq, Na, T) if Na else None
        Mng = es.scale_misalignment_columns(self.C, sq, Ng, T) if Ng else None
        # The gyro nonlinearity's regressor w_i^2, the same way from the angle increments.
        sq_w = self.dtheta**2 / np.diff(self.t)[:, None] if Nw else None
        Mnw = es.scale_misalignment_columns(self.C, sq_w, Nw, T) if Nw else None
        Msg = None
        if Sg:
            # The scale-factor g-sensitivity's regressor w_i f_j, per interval dtheta_i dv_j / dt.
            wf = np.einsum("ki,kj->kij", self.dtheta, self.dv) / np.diff(self.t)[:, None, None]
            cols = np.einsum("kai,kij->aij", self.C, wf) / T
            Msg = np.stack([cols[:, i, j] for i, j in Sg], axis=-1)
        return mid, self.C.mean(axis=0), C_mid, Ma, Mg, Mgs, Mna, Mng, Mnw, Msg


def g_hat(est: Estimate, mid: dict, w=None):
    """The gyro's estimated sensitivity to the specific force at the row ``mid`` (and the
    rate ``w``), d(G f + N f^2 + w S f)/df = G + 2 N diag(f) + diag(w) S (None without
    these terms)."""
    if not (np.any(est.Gg) or np.any(est.Ng) or np.any(est.Sg)):
        return None
    f = np.array([mid["f_x"], mid["f_y"], mid["f_z"]])
    out = est.Gg + 2.0 * est.Ng * f[None, :]
    if w is not None and np.any(est.Sg):
        out = out + np.asarray(w)[:, None] * est.Sg
    return out


def gm_bias(b0, tau, extra, extra_tau, age):
    """The Gauss-Markov bias estimates (m, 3) at ``age`` (m,) [s] after the values ``b0`` (3,)
    and ``extra`` (K, 3) (the further components): each faded as its expectation,
    exp(-age / tau)."""
    with np.errstate(divide="ignore"):
        b = b0 * np.exp(-age[:, None] / tau[None, :])
        for b_c, tau_c in zip(extra, extra_tau, strict=True):
            b = b + b_c * np.exp(-age[:, None] / tau_c[None, :])
    return b


def _compensated(est: Estimate, imu, k0, k1, tau_a, tau_g, extra_tau):
    """Compensated rates (m + 1, 3) and increments (m, 3) over epochs k0 .. k1."""
    t = imu["t"][k0 : k1 + 1]
    age = t - t[0]
    dt = np.diff(t)[:, None]
    out = {}
    for rate, inc, b_gm, b_on, tau, extra, e_tau, E in (
        ("f", "dv", est.ba, est.ba_on, tau_a, est.ba_gm, extra_tau[0], est.Ea),
        ("w", "dtheta", est.bg, est.bg_on, tau_g, est.bg_gm, extra_tau[1], est.Eg),
    ):
        b = gm_bias(b_gm, tau, extra, e_tau, age) + b_on  # (m + 1, 3)
        inv = np.linalg.inv(np.eye(3) + E).T  # rows @ inv.T == (I + E)^-1 rows
        raw_r = imu[rate][k0 : k1 + 1] - b
        raw_d = imu[inc][k0 + 1 : k1 + 1] - 0.5 * dt * (b[:-1] + b[1:])
        out[rate], out[inc] = raw_r @ inv, raw_d @ inv
        # The acceleration effects act before (I + E) in the part, so they come off after it.
        if rate == "w" and np.any(est.Gg):
            # The g-sensitivity's part of the rate, G f (of the compensated specific force);
            # over an increment its integral G dv.
            out["w"] = out["w"] - out["f"] @ est.Gg.T
            out["dtheta"] = out["dtheta"] - out["dv"] @ est.Gg.T
        N = est.Na if rate == "f" else est.Ng
        if np.any(N) and rate == "w":
            # The g^2-sensitivity's part, N f^2, and over an increment the trapezoid of its
            # values at the two epochs (the generator's convention).
            sq = out["f"] ** 2 @ N.T
            out["w"] = out["w"] - sq
            out["dtheta"] = out["dtheta"] - 0.5 * dt * (sq[:-1] + sq[1:])
        own = np.diag(est.Na if rate == "f" else est.Nw)
        # The gyros' scale factor grows by s = S f (of the compensated specific force).
        s = out["f"] @ est.Sg.T if rate == "w" and np.any(est.Sg) else None
        if np.any(own) or s is not None:
            # The triad's nonlinearity and scale-factor change, r_c = (1 + s) r + K2 r^2 per
            # axis: solved for r exactly (the root near r_c / (1 + s), written so that K2 = 0
            # gives it), and the increments less the trapezoid of s r + K2 r^2.
            r_c, a = out[rate], 1.0 if s is None else 1.0 + s
            r = 2.0 * r_c / (a + np.sqrt(np.maximum(a * a + 4.0 * own * r_c, 0.0)))
            sq = own * r**2 + (0.0 if s is None else s * r)
            out[rate] = r
            out[inc] = out[inc] - 0.5 * dt * (sq[:-1] + sq[1:])
    return out["w"], out["dtheta"], out["f"], out["dv"]


def mechanize(
    est: Estimate, imu, k0: int, k1: int, tau_a, tau_g, g_const=None, extra_tau=None
) -> Window:
    """Fly the compensated IMU from epoch k0 to k1 (k1 > k0) from the estimate ``est``;
    ``extra_tau`` the further Gauss-Markov components' tau (K, 3) of the accelerometer and the
    gyro."""
    if extra_tau is None:
        extra_tau = (np.zeros((0, 3)), np.zeros((0, 3)))
    w, dth, _, dv = _compensated(est, imu, k0, k1, tau_a, tau_g, extra_tau)
    t = imu["t"][k0 : k1 + 1]
    dt = np.diff(t)
    m = len(dt)
    if est.prev_inc is None:
        pth, pdv = np.zeros(3), np.zeros(3)
    else:
        pth, pdv = est.prev_inc
    prev_th = np.vstack([pth[None, :], dth[:-1]])
    prev_dv = np.vstack([pdv[None, :], dv[:-1]])
    # Attitude: body rotations with coning, their running product, the nav frame's turn.
    rot = dth + quat.cross(prev_th, dth) / 12.0
    body = quat.cumulative_product(quat.from_rotvec(rot))
    v0 = np.asarray(est.v, dtype=float)
    w_ie = earth.earth_rate_n(est.lat)
    q0 = np.asarray(est.q)[None, :]
    q = np.empty((m + 1, 4))
    q[0] = est.q

    def attitude(turn_per_step):
        """T_b^n at every row, and at each sample interval's start, from the nav frame's turn
        w_in^n dt per interval (m, 3)."""
        nav_turn = quat.from_rotvec(-np.cumsum(turn_per_step, axis=0))
        q[1:] = quat.normalize(quat.multiply(nav_turn, quat.multiply(q0, body)))
        return quat.to_dcm(q[:-1])

    # First pass: the nav frame's turn at the window's start; second: at each sample
    # interval's middle, from the first pass's velocity and position (over a 5 s window in a
    # turn at 100 m/s the transport rate swings by 2e-5 rad/s, which the first pass would
    # leave as 0.05 mrad of attitude).
    C = attitude((w_ie + earth.transport_rate_n(est.lat, est.alt, v0))[None, :] * dt[:, None])
    corr = (
        dv + 0.5 * quat.cross(dth, dv) + (quat.cross(prev_th, dv) + quat.cross(prev_dv, dth)) / 12
    )
    v = np.empty((m + 1, 3))
    v[0] = v0
    lat = np.full(m + 1, est.lat)
    alt = np.full(m + 1, est.alt)
    v_mid = np.broadcast_to(v0, (m, 3))
    for it in range(2):
        # Velocity: increments rotated by the attitude at each interval's start, with sculling.
        dv_n = np.einsum("kij,kj->ki", C, corr)
        lat_mid = 0.5 * (lat[:-1] + lat[1:])
        alt_mid = 0.5 * (alt[:-1] + alt[1:])
        g = earth.normal_gravity(lat_mid, alt_mid, g_const)
        w_en = earth.transport_rate_n(lat_mid, alt_mid, v_mid)
        acc = -quat.cross(2.0 * earth.earth_rate_n(lat_mid) + w_en, v_mid)
        acc[:, 2] += g
        v[1:] = v0 + np.cumsum(dv_n + acc * dt[:, None], axis=0)
        v_mid = 0.5 * (v[:-1] + v[1:])
        alt[1:] = est.alt - np.cumsum(v_mid[:, 2] * dt)
        alt_mid = 0.5 * (alt[:-1] + alt[1:])
        r_m, r_n = earth.radii(lat_mid)
        lat[1:] = est.lat + np.cumsum(v_mid[:, 0] * dt / (r_m + alt_mid))
        if it == 0:
            lat_mid = 0.5 * (lat[:-1] + lat[1:])
            w_in = earth.earth_rate_n(lat_mid) + earth.transport_rate_n(lat_mid, alt_mid, v_mid)
            C = attitude(w_in * dt[:, None])
    lat_mid = 0.5 * (lat[:-1] + lat[1:])
    _, r_n = earth.radii(lat_mid)
    lon = np.empty(m + 1)
    lon[0] = est.lon
    lon[1:] = est.lon + np.cumsum(v_mid[:, 1] * dt / ((r_n + alt_mid) * np.cos(lat_mid)))
    return Window(t, lat, lon, alt, v, q, w, C, dth, dv)
