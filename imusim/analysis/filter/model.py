"""The filter's error state: its layout in named blocks, and its model F, G, Q.

State order (errors computed minus true; sensor-error states are residuals, true minus
estimate), the seed's 15 first (:data:`imusim.nav.errorstate.STATE_NAMES`)::

    pos  d_lat, d_lon [rad], d_h [m]
    vel  dv_n, dv_e, dv_d [m/s]
    att  eps_n, eps_e, eps_d [rad], T_b^n(computed) = (I + [eps x]) T_b^n(true)
    ba   Gauss-Markov accelerometer bias [m/s^2]      (the seed's b_a)
    bg   Gauss-Markov gyro bias [rad/s]               (the seed's b_g)
    --- augmented, each block only when the dataset has the error ---
    ba_on, bg_on   turn-on bias + bias random walk, a random constant driven by K^2
    ba_gm, bg_gm   further Gauss-Markov bias components, 3 per component (component-major)
    Ea, Eg         elements of the scale-factor / misalignment matrix E (I + E), constants
    Gg             elements of the gyro's g-sensitivity (rad/s per m/s^2), constants
    Na, Ng         elements of the response to f^2: the accelerometer's nonlinearity K2_i
                   (1 / (m/s^2)), the gyro's g^2-sensitivity G2_ij (rad/s per (m/s^2)^2)
    Nw             the gyro's nonlinearity K2g_i, its response to w_i^2 (1 / (rad/s))
    Sg             elements of the gyro's scale-factor g-sensitivity S_ij (1 / (m/s^2))
    gnss_pos       the receiver's Gauss-Markov position error, NED [m]
    gnss_vel       the receiver's Gauss-Markov velocity error, NED [m/s]
    baro           the barometer's Gauss-Markov bias [m]
    mag            the magnetometer's Gauss-Markov bias, body [T]
    clock_<name>   an aiding sensor's time offset against the IMU's clock [s] and its drift
                   [s/s] (:mod:`imusim.analysis.filter.clocks`)

How each enters (the derivation is in docs/score.md): every IMU error is an error of the rate,
delta r = b + b_on + delta E r + w, which the seed puts into the velocity (accelerometer) and
attitude (gyro) errors through +T_b^n: F[vel, ba] = F[vel, ba_on] = T_b^n, F[vel, Ea_ij] =
T_b^n[:, i] f_j (:func:`imusim.nav.errorstate.scale_misalignment_columns`), and the same for the
gyro into att; a g-sensitivity element G_ij has the column T_b^n[:, i] f_j in att, an element
N_ij of the response to f^2 the column T_b^n[:, i] f_j^2, and a gyro nonlinearity K2g_i the
column T_b^n[:, i] w_i^2, a scale-factor g-sensitivity element S_ij the column
T_b^n[:, i] w_i f_j.  A Gauss-Markov state has F = -1 /
tau and driving density 2 sigma^2 / tau; a random constant F = 0 and the density of its random
walk (0 for E).

The covariance is propagated over an interval with F and G frozen there (the nav blocks at the
interval's midpoint, the IMU-error columns at their mean over the interval) and discretized
exactly (the Van Loan integral's series, :func:`series_discretize`) for a base step; the steps
between measurement epochs are whole multiples of it, composed exactly (:class:`Discretized`).

**The receiver's error states against the generator** (:mod:`imusim.sensors.gnss`,
:mod:`imusim.sensors.gauss_markov`).  The generator's Gauss-Markov position error is the exact
AR(1) recursion g_0 ~ N(0, sigma^2), g_k = phi g_(k-1) + q w_k at the receiver's dt, phi =
exp(-dt / tau), q^2 = sigma^2 (1 - phi^2), from its own random stream.  The filter's state has
F = -1 / tau and the density 2 sigma^2 / tau, whose exact discretization over dt is Phi = exp(-dt
/ tau) = phi and Q = int_0^dt exp(-2 s / tau) 2 sigma^2 / tau ds = sigma^2 (1 - exp(-2 dt / tau))
= q^2: the same recursion, at any step (the base step divides the receiver's dt, and the
composition is exact); P0 = sigma^2 is the stationary variance the first sample is drawn from.
The filter's initial position is the first fix's (:mod:`imusim.analysis.filter.initial`): its
error is that fix's white noise plus the receiver's first Gauss-Markov sample, which is also the
error state's value, and P0 holds that cross-covariance; the velocity and attitude errors are
drawn from P0 with the run's seed, independent of the receiver's stream
``("gnss", "position_gm")``, as P0's zero cross-covariance there says.  The solution's position
and the covariance written are both the IMU's (the mechanized point corrected by x_hat, and
P[pos] mapped to NED metres), and the score
compares them with the truth table's, also the IMU's; the antenna enters only through h and H
(the lever arm, :mod:`imusim.analysis.filter.measurements`).  What is left is observability:
the fixes measure the sum of the position error and the receiver's error, white noise aside,
and only the receiver's decay (tau = 600 s for ``standalone``) and the dynamics separate them,
so over a run of 300 s the position error is nearly the receiver's first draw, held: a run's
position NEES is about one chi-square(3) value (mean 3, variance 6), and the mean of N runs
scatters by sqrt(6 / N) (1.2 over 4 runs, 0.7 over 12).  tests/test_filter_model.py checks
phi, q^2 and P0 against the generator's own numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ...nav import earth
from ...nav import errorstate as es
from .params import Sensors, gm

__all__ = [
    "Discretized",
    "ProcessModel",
    "StateLayout",
    "initial_covariance",
    "series_discretize",
    "state_layout",
]

POS, VEL, ATT, BA, BG = (slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15))
#: The accelerometer's augmented error blocks (the seed's b_a aside).
_ACC_BLOCKS = ("ba_on", "ba_gm", "Ea", "Na")
_AXES = "xyz"


@dataclass(frozen=True)
class StateLayout:
    """Where each named block of the error state sits (``blocks[name]`` a slice)."""

    n: int
    names: tuple
    blocks: dict = field(default_factory=dict)
    Ea: tuple = ()  # the (i, j) elements of the accelerometer's E that are states
    Eg: tuple = ()
    Gg: tuple = ()  # the (i, j) elements of the gyro's g-sensitivity that are states
    Na: tuple = ()  # the (i, i) elements of the accelerometer's nonlinearity that are states
    Ng: tuple = ()  # the (i, j) elements of the gyro's g^2-sensitivity that are states
    Nw: tuple = ()  # the (i, i) elements of the gyro's nonlinearity that are states
    Sg: tuple = ()  # the (i, j) elements of the gyro's scale-factor g-sensitivity
    ka: int = 0  # further Gauss-Markov components of the accelerometer (3 states each)
    kg: int = 0

    def get(self, name):
        """The block's slice, or None when the layout has no such block."""
        return self.blocks.get(name)


def state_layout(
    *,
    acc_on=False,
    gyro_on=False,
    Ea=(),
    Eg=(),
    Gg=(),
    Na=(),
    Ng=(),
    Nw=(),
    Sg=(),
    ka=0,
    kg=0,
    gnss_pos=False,
    gnss_vel=False,
    baro=False,
    mag=False,
    clocks=(),
) -> StateLayout:
    """The error-state layout: the seed's 15 states, then the chosen augmented blocks."""
    names = list(es.STATE_NAMES)
    blocks = {"pos": POS, "vel": VEL, "att": ATT, "ba": BA, "bg": BG}
    for key, on, block in (
        ("ba_on", acc_on, [f"b_a_on_{a}" for a in _AXES]),
        ("bg_on", gyro_on, [f"b_g_on_{a}" for a in _AXES]),
        ("ba_gm", ka > 0, [f"b_a_gm{c + 1}_{a}" for c in range(ka) for a in _AXES]),
        ("bg_gm", kg > 0, [f"b_g_gm{c + 1}_{a}" for c in range(kg) for a in _AXES]),
        ("Ea", bool(Ea), [f"E_a_{_AXES[i]}{_AXES[j]}" for i, j in Ea]),
        ("Eg", bool(Eg), [f"E_g_{_AXES[i]}{_AXES[j]}" for i, j in Eg]),
        ("Gg", bool(Gg), [f"G_g_{_AXES[i]}{_AXES[j]}" for i, j in Gg]),
        ("Na", bool(Na), [f"K2_a_{_AXES[i]}" for i, _ in Na]),
        ("Ng", bool(Ng), [f"G2_g_{_AXES[i]}{_AXES[j]}" for i, j in Ng]),
        ("Nw", bool(Nw), [f"K2_g_{_AXES[i]}" for i, _ in Nw]),
        ("Sg", bool(Sg), [f"S_g_{_AXES[i]}{_AXES[j]}" for i, j in Sg]),
        ("gnss_pos", gnss_pos, ["gnss_n", "gnss_e", "gnss_d"]),
        ("gnss_vel", gnss_vel, ["gnss_v_n", "gnss_v_e", "gnss_v_d"]),
        ("baro", baro, ["baro_bias"]),
        ("mag", mag, [f"mag_bias_{a}" for a in _AXES]),
        *((f"clock_{c}", True, [f"dt_{c}", f"dt_dot_{c}"]) for c in clocks),
    ):
        if on:
            blocks[key] = slice(len(names), len(names) + len(block))
            names += block
    return StateLayout(
        n=len(names), names=tuple(names), blocks=blocks, Ea=tuple(Ea), Eg=tuple(Eg),
        Gg=tuple(Gg), Na=tuple(Na), Ng=tuple(Ng), Nw=tuple(Nw), Sg=tuple(Sg), ka=int(ka),
        kg=int(kg),
    )  # fmt: skip


def _gnss_gm(g):
    """Gauss-Markov (density, rate) of the receiver's position and velocity errors."""
    pos = gm([g.gm_sigma_h_m, g.gm_sigma_h_m, g.gm_sigma_v_m], g.gm_tau_s)
    vel = gm(np.full(3, g.gm_sigma_vel_mps), g.gm_tau_vel_s)
    return pos, vel


@dataclass
class ProcessModel:
    """The continuous-time model of a run: the noise densities and the augmented states' own
    dynamics, fixed; the nav blocks and the IMU-error columns change along the path.

    Noise vector: [w_a, w_g, w_agm, w_ggm] (the seed's 12), then one white noise per augmented
    state (its random walk or Gauss-Markov driving noise; 0 for the E elements).
    """

    layout: StateLayout
    s: Sensors
    Qc: np.ndarray  # (m, m) spectral density
    rates: np.ndarray  # (n,) the augmented states' own rate (-1 / tau, or 0), 0 for the seed's

    @classmethod
    def build(cls, lay: StateLayout, s: Sensors, pairs=None) -> ProcessModel:
        """The model of the layout; ``pairs`` the aiding sensors' clock pairs
        (:func:`imusim.analysis.filter.clocks.clock_pairs`) of its time-offset states."""
        q_seed = np.diag(
            es.noise_psd(
                s.acc.white, s.gyro.white, s.acc.gm_sigma, s.acc.gm_tau, s.gyro.gm_sigma,
                s.gyro.gm_tau,
            )
        )  # fmt: skip
        q_aug = np.zeros(lay.n - 15)
        rates = np.zeros(lay.n)

        def put(name, density, rate):
            block = lay.get(name)
            if block is not None:
                i = np.arange(block.start, block.stop)
                q_aug[i - 15] = density
                rates[i] = rate

        put("ba_on", s.acc.random_walk**2, 0.0)
        put("bg_on", s.gyro.random_walk**2, 0.0)
        for name, triad in (("ba_gm", s.acc), ("bg_gm", s.gyro)):
            if lay.get(name) is not None:
                density, rate = gm(triad.extra_sigma.ravel(), triad.extra_tau.ravel())
                put(name, density, rate)
        if s.gnss is not None:
            (dp, rp), (dv, rv) = _gnss_gm(s.gnss)
            put("gnss_pos", dp, rp)
            put("gnss_vel", dv, rv)
        if s.baro is not None:
            put("baro", *gm(s.baro.gm_sigma_m, s.baro.gm_tau_s))
        if s.mag is not None:
            put("mag", *gm(np.array(s.mag.gm_sigma_ut) * 1e-6, s.mag.gm_tau_s))
        for name, pair in (pairs or {}).items():
            block = lay.get(f"clock_{name}")
            if block is not None:
                q_aug[block.start - 15 : block.stop - 15] = (pair.s_f, pair.s_g)
        return cls(lay, s, np.diag(np.concatenate([q_seed, q_aug])), rates)

    def fade(self, dt):
        """exp(rate dt) per state: how the estimate of each augmented state fades."""
        return np.exp(self.rates * dt)

    def F_and_G(self, mid: dict, C_mean, C_mid, Ma, Mg, Mgs=None, Mna=None, Mng=None,
                Mnw=None, Msg=None, G_hat=None):  # fmt: skip
        """F (n, n) and G (n, m) of one interval.

        Parameters
        ----------
        mid : dict
            The state at the interval's midpoint as an errorstate row (``lat, alt, v_*,
            q_*``, and ``f_*`` such that T_b^n f^b is the interval's mean f^n).
        C_mean : ndarray (3, 3)
            The mean of T_b^n over the interval: the biases' column (exact for a constant).
        C_mid : ndarray (3, 3)
            T_b^n at the midpoint: the white noises' input (a rotation, so that isotropic
            noise stays isotropic).
        Ma, Mg : ndarray (3, len(Ea)), (3, len(Eg))
            The E elements' mean columns (:func:`imusim.nav.errorstate.scale_misalignment_columns`).
        Mgs : ndarray (3, len(Gg)), optional
            The g-sensitivity elements' mean columns: the same function with the specific
            force's increments as the regressor.
        Mna, Mng : ndarray (3, len(Na)), (3, len(Ng)), optional
            The response to f^2's mean columns, the regressor f^2.
        Mnw : ndarray (3, len(Nw)), optional
            The gyro nonlinearity's mean columns, the regressor w^2.
        Msg : ndarray (3, len(Sg)), optional
            The scale-factor g-sensitivity's mean columns, the regressor w_i f_j.
        G_hat : ndarray (3, 3), optional
            The gyro's estimated sensitivity to the specific force at the midpoint, d(G f +
            N f^2 + w S f)/df = G + 2 N diag(f) + diag(w) S: the gyro is compensated with the
            compensated specific force, so every accelerometer error e^b moves the rate by
            -G_hat e^b.
        """
        lay, s = self.layout, self.s
        n = lay.n
        F = np.diag(self.rates)
        F[:15, :15] = es.system_matrix(
            mid, s.acc.gm_tau, s.gyro.gm_tau, gravity_constant=s.gravity_constant
        )
        F[VEL, BA] = C_mean
        F[ATT, BG] = C_mean
        for name, rows in (("ba_on", VEL), ("bg_on", ATT)):
            if lay.get(name) is not None:
                F[rows, lay.get(name)] = C_mean
        # Each further component adds to the rate's bias as the seed's does.
        for name, rows, k in (("ba_gm", VEL, lay.ka), ("bg_gm", ATT, lay.kg)):
            if k:
                F[rows, lay.get(name)] = np.tile(C_mean, (1, k))
        if lay.Ea:
            F[VEL, lay.get("Ea")] = Ma
        if lay.Eg:
            F[ATT, lay.get("Eg")] = Mg
        if lay.Gg:
            F[ATT, lay.get("Gg")] = Mgs
        if lay.Na:
            F[VEL, lay.get("Na")] = Mna
        if lay.Ng:
            F[ATT, lay.get("Ng")] = Mng
        if lay.Nw:
            F[ATT, lay.get("Nw")] = Mnw
        if lay.Sg:
            F[ATT, lay.get("Sg")] = Msg
        for name, block in lay.blocks.items():
            if name.startswith("clock_"):  # delta' = delta_dot
                F[block.start, block.start + 1] = 1.0
        G = np.zeros((n, 12 + n - 15))
        G[VEL, 0:3] = C_mid
        G[ATT, 3:6] = C_mid
        if G_hat is not None and np.any(G_hat):
            # The accelerometer's error states move f^b by C^T F[vel, .], and so the rate.
            blocks = [BA] + [lay.get(k) for k in _ACC_BLOCKS if lay.get(k) is not None]
            acc = np.concatenate([np.arange(b.start, b.stop) for b in blocks])
            F[ATT, acc] -= C_mean @ G_hat @ C_mean.T @ F[VEL, acc]
            G[ATT, 0:3] = -C_mid @ G_hat
        G[9:15, 6:12] = np.eye(6)
        G[15:, 12:] = np.eye(n - 15)
        return F, G


def initial_covariance(lay: StateLayout, s: Sensors, lat, alt, sig, pairs=None,
                       imu_ppm=0.0) -> np.ndarray:  # fmt: skip
    """P0: the navigation errors of ``sig`` (keys of DEFAULT_INITIAL_SIGMA), every sensor
    error at its variance at t = 0 (a known, fixed static error at 0); the time-offset states
    of ``pairs`` at :attr:`~imusim.analysis.filter.clocks.ClockPair.p0_sigma`, and an IMU
    clock's rate error ``imu_ppm`` as a vertical acceleration error g ppm 1e-6 in the
    accelerometer's turn-on bias (:mod:`imusim.analysis.filter.clocks`)."""
    r_m, r_n = earth.radii(lat)
    d = np.zeros(lay.n)
    d[0] = sig["pos_m"] / (r_m + alt)
    d[1] = sig["pos_m"] / ((r_n + alt) * math.cos(lat))
    d[2] = sig["alt_m"]
    d[VEL] = sig["vel_mps"]
    d[6:8] = sig["tilt_rad"]
    d[8] = sig["yaw_rad"]
    d[BA] = np.sqrt(s.acc.gm_initial_var)
    d[BG] = np.sqrt(s.gyro.gm_initial_var)
    for name, triad in (("a", s.acc), ("g", s.gyro)):
        if lay.get(f"b{name}_on") is not None and not triad.fixed:
            d[lay.get(f"b{name}_on")] = np.abs(triad.turn_on)
        elems = getattr(lay, f"E{name}")
        if elems and not triad.fixed:
            d[lay.get(f"E{name}")] = [abs(triad.E[i, j]) for i, j in elems]
        if lay.get(f"b{name}_gm") is not None:
            d[lay.get(f"b{name}_gm")] = np.sqrt(triad.extra_initial_var).ravel()
    if lay.Gg and not s.gyro.fixed:
        d[lay.get("Gg")] = [abs(s.gyro.G[i, j]) for i, j in lay.Gg]
    for name, triad, M in (("Na", s.acc, s.acc.N), ("Ng", s.gyro, s.gyro.N),
                           ("Nw", s.gyro, s.gyro.Nw), ("Sg", s.gyro, s.gyro.S)):  # fmt: skip
        elems = getattr(lay, name)
        if elems and not triad.fixed:
            d[lay.get(name)] = [abs(M[i, j]) for i, j in elems]
    g = s.gnss
    if lay.get("gnss_pos") is not None:
        d[lay.get("gnss_pos")] = [g.gm_sigma_h_m, g.gm_sigma_h_m, g.gm_sigma_v_m]
    if lay.get("gnss_vel") is not None:
        d[lay.get("gnss_vel")] = g.gm_sigma_vel_mps
    if lay.get("baro") is not None:
        d[lay.get("baro")] = s.baro.gm_sigma_m
    if lay.get("mag") is not None:
        d[lay.get("mag")] = np.array(s.mag.gm_sigma_ut) * 1e-6
    for name, pair in (pairs or {}).items():
        if lay.get(f"clock_{name}") is not None:
            d[lay.get(f"clock_{name}")] = pair.p0_sigma
    if imu_ppm and lay.get("ba_on") is not None:
        sl = lay.get("ba_on")
        d[sl] = np.hypot(d[sl], earth.G0 * imu_ppm * 1e-6)
    return np.diag(d**2)


class Discretized:
    """Phi and Q_k of an interval's frozen F, G, Q for any whole number of base steps.

    The base step is discretized to rounding by the series of the Van Loan integral
    (:func:`series_discretize`); k steps compose exactly, Phi_(a+b) = Phi_b Phi_a and
    Q_(a+b) = Phi_b Q_a Phi_b^T + Q_b, by binary doubling, and every k asked for is kept.
    """

    def __init__(self, F, G, Qc, base_dt):
        Phi, Qd = series_discretize(F, _noise_input(G, Qc), base_dt)
        self._pow = [(Phi, Qd)]  # 2^i base steps
        self._cache = {1: (Phi, Qd)}

    def _power(self, i):
        while len(self._pow) <= i:
            Phi, Qd = self._pow[-1]
            self._pow.append((Phi @ Phi, _sym(Phi @ Qd @ Phi.T + Qd)))
        return self._pow[i]

    def steps(self, k: int):
        """(Phi, Q_k) of k base steps."""
        if k not in self._cache:
            out = None
            i = 0
            rest = k
            while rest:
                if rest & 1:
                    Phi, Qd = self._power(i)
                    out = (Phi, Qd) if out is None else (Phi @ out[0], Phi @ out[1] @ Phi.T + Qd)
                rest >>= 1
                i += 1
            self._cache[k] = (out[0], _sym(out[1]))
        return self._cache[k]


def _noise_input(G, Qc):
    """W = G Qc G^T, the noise's density in the state."""
    return G @ Qc @ G.T


#: Taylor order and the largest ||F h||_1 of the series step: the first term left out is at
#: most 0.25^13 / 13! ~ 2e-18 of the sum (times e^0.25), far below rounding.
_ORDER, _STEP_NORM = 12, 0.25


def series_discretize(F, W, dt):
    """Phi = exp(F dt) and Q_k = int_0^dt exp(F s) W exp(F s)^T ds, to rounding.

    The same two matrices as Van Loan's exponential of [[-F, W], [0, F^T]] dt
    (:func:`imusim.nav.errorstate.discretize`), without the 2n-wide exponential: for a step
    h = dt / 2^s with ||F h||_1 <= 0.25 both are Taylor series,

        Phi(h) = sum_k (F h)^k / k!,
        Q(h)   = sum_k h^(k+1) / (k+1)! L_k,   L_0 = W,  L_k = F L_(k-1) + L_(k-1) F^T

    (L_k is the k-th derivative of exp(F s) W exp(F s)^T at s = 0), each term from the last
    by T_k = (F h T_(k-1) + (F h T_(k-1))^T) / (k + 1): one product per term and series.
    Then s doublings, Phi(2h) = Phi(h)^2, Q(2h) = Phi(h) Q(h) Phi(h)^T + Q(h), exact
    compositions.  About 35 products of n x n: at n = 43 about the cost of the 2n-wide
    exponential (1.1 against 1.3 ms), without importing scipy (0.3 s or more per command).
    """
    F = np.asarray(F, dtype=float)
    n = F.shape[0]
    norm = float(np.abs(F).sum(axis=0).max()) * dt
    s = max(0, math.ceil(math.log2(norm / _STEP_NORM))) if norm > _STEP_NORM else 0
    h = dt / 2.0**s
    Fh = F * h
    Phi = np.eye(n)
    term = np.eye(n)
    T = np.asarray(W, dtype=float) * h
    Q = T.copy()
    for k in range(1, _ORDER + 1):
        term = (Fh @ term) / k
        Phi += term
        FT = Fh @ T
        T = (FT + FT.T) / (k + 1)
        Q += T
    for _ in range(s):
        Q = Phi @ Q @ Phi.T + Q
        Phi = Phi @ Phi
    return Phi, _sym(Q)


def _sym(P):
    return 0.5 * (P + P.T)
