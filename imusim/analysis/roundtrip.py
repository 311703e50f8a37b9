"""Flying a dataset's IMU forward from its first truth row: the two facts ``imusim verify`` shows.

1. **The ideal IMU's round trip**: the truth's own ideal columns (f, w, dv, dtheta), integrated by
   the reference mechanization, must give back the truth to the float64 floor.  It proves the
   generator, whatever IMU errors the dataset carries.
2. **The real IMU's free-inertial drift**: the ``imu`` table integrated the same way drifts away
   from the truth; its errors at a few times are set against the 1-sigma that the error-state
   model (:mod:`imusim.nav.errorstate`) predicts from the dataset's own error parameters (with the
   turn-on biases and the scale-factor-and-misalignment matrices as 24 constant states), with
   the normalized estimation error squared (NEES) of each block against its chi-square bound.

Each fact gets a verdict.  The round trip passes when every worst error is within
:func:`round_trip_bounds` (per method, scaled with the duration and, below 100 Hz, the rate);
the drift passes when every NEES is within :func:`nees_bound` (a chi-square bound with a
Bonferroni correction over the times and blocks listed).

Both stream the dataset row group by row group, so memory stays bounded for any length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..core.contract import IMU_COLUMNS
from ..dataset.arrays import iter_row_groups
from ..nav import earth
from ..nav import errorstate as es
from ..nav import mechanization as mech

__all__ = [
    "BOUND_MIN_DURATION_S",
    "BOUND_RATE_HZ",
    "DRIFT_TIMES_S",
    "LINEAR_ATTITUDE_SIGMA_RAD",
    "NEES_ALPHA",
    "RATE_EXPONENT",
    "ROUND_TRIP_BOUND_1H",
    "VERTICAL_TIME_CONSTANT_S",
    "DriftPlan",
    "DriftReport",
    "RoundTrip",
    "drift_report",
    "fly",
    "nees_bound",
    "nees_note",
    "plan_drift",
    "predict_drift_covariance",
    "round_trip_bounds",
    "round_trip_verdict",
    "sparse_truth",
]

#: Candidate report times of the drift [s]: those within the run and the linear model's reach.
DRIFT_TIMES_S = (1.0, 2.0, 5.0, 10.0, 20.0, 60.0, 120.0, 300.0, 600.0, 1200.0, 1800.0, 3600.0)
#: The error-state model is linear in the attitude error: beyond a predicted 1-sigma of 0.02 rad
#: the neglected second-order terms (eps^2 / 2, ~2e-4 of the kept ones) are no longer small
#: against the modelled errors, so later times are not reported.
LINEAR_ATTITUDE_SIGMA_RAD = 0.02
_BLOCKS = {"position": slice(0, 3), "velocity": slice(3, 6), "attitude": slice(6, 9)}

#: The round trip's bound for one hour at BOUND_RATE_HZ or faster, per method [m, m, m/s,
#: rad].  The reference's is the requirement, about 7,000 times what drive_1h reaches;
#: the strapdown's (increments only, two-sample coning and sculling) is set ten times above its
#: worst shipped profile at 10 Hz once scaled (docs/design.md: The verdicts of imusim verify).
ROUND_TRIP_BOUND_1H = {
    "reference": {
        "horizontal_m": 1e-4,
        "vertical_m": 1e-4,
        "velocity_mps": 1e-7,
        "attitude_rad": 1e-10,
    },
    "strapdown": {
        "horizontal_m": 1e-2,
        "vertical_m": 2e-2,
        "velocity_mps": 1e-4,
        "attitude_rad": 2e-8,
    },
}
#: Below this rate the integrators' truncation error is no longer at the float64 floor [Hz].
BOUND_RATE_HZ = 100.0
#: The bound grows like (BOUND_RATE_HZ / rate)^p below BOUND_RATE_HZ: the reference's errors
#: fall at least with the fourth power of the rate there, the strapdown's with the third.
RATE_EXPONENT = {"reference": 4, "strapdown": 3}
#: Shorter runs are bounded as if they lasted this long [s]: their errors are rounding, which
#: does not shrink with the duration.
BOUND_MIN_DURATION_S = 60.0
#: e-folding time of the free-inertial vertical channel, sqrt(a / 2 g) [s] (about 571 s).
VERTICAL_TIME_CONSTANT_S = math.sqrt(earth.A / (2.0 * earth.GAMMA_E))
#: Family-wise probability that one run of an IMU that follows its model fails the drift check.
NEES_ALPHA = 1e-3
#: The 3-dof blocks of the drift, each tested against the NEES bound at every listed time.
NEES_DOF = 3


def round_trip_bounds(duration_s: float, rate_hz: float, method: str = "reference") -> dict:
    """The largest worst error that the round trip may show and still pass.

    ``bound = B_1h * max(duration_s, 60 s) / 3600 s * max(1, (100 Hz / rate_hz)^p)``, with
    ``B_1h`` from :data:`ROUND_TRIP_BOUND_1H` and ``p`` from :data:`RATE_EXPONENT`; beyond one
    hour the vertical and velocity bounds also grow by ``cosh((duration_s - 3600 s) / tau_v)``,
    the free-inertial vertical instability that amplifies any error present at the hour.

    Parameters
    ----------
    duration_s : float
        Duration flown [s].
    rate_hz : float
        IMU rate [Hz] (from the epochs' spacing; not finite or not positive: no rate term).
    method : {"reference", "strapdown"}
        The integrator flown.

    Returns
    -------
    dict
        ``horizontal_m``, ``vertical_m`` [m], ``velocity_mps`` [m/s], ``attitude_rad`` [rad].
    """
    per_hour = ROUND_TRIP_BOUND_1H[method]
    scale = max(float(duration_s), BOUND_MIN_DURATION_S) / 3600.0
    if math.isfinite(rate_hz) and rate_hz > 0:
        scale *= max(1.0, (BOUND_RATE_HZ / rate_hz) ** RATE_EXPONENT[method])
    beyond = max(float(duration_s) - 3600.0, 0.0) / VERTICAL_TIME_CONSTANT_S
    unstable = math.cosh(beyond) if beyond < 700.0 else math.inf
    return {
        k: b * scale * (unstable if k in ("vertical_m", "velocity_mps") else 1.0)
        for k, b in per_hour.items()
    }


def round_trip_verdict(worst: dict, bounds: dict) -> dict:
    """Per quantity whether the worst error is within its bound (a NaN error is not)."""
    return {k: bool(worst[k] <= bounds[k]) for k in bounds}


def nees_bound(n_tests: int, alpha: float = NEES_ALPHA, dof: int = NEES_DOF) -> float:
    """Upper chi-square bound of each of ``n_tests`` NEES values of one run.

    Each NEES (one block at one time) is chi-square with ``dof`` degrees of freedom when the
    IMU follows its model; the values are correlated (the same run at other times, the blocks
    coupled), so the bound is Bonferroni's: each one is above ``chi2.isf(alpha / n_tests, dof)``
    with probability ``alpha / n_tests``, and any of them with probability at most ``alpha``
    whatever the correlation.
    """
    from scipy.stats import chi2

    return float(chi2.isf(alpha / max(int(n_tests), 1), dof))


@dataclass
class RoundTrip:
    """Worst errors of a flown IMU record against the truth, and the error states at times.

    ``worst`` maps ``horizontal_m``, ``vertical_m``, ``velocity_mps``, ``attitude_rad`` to
    ``(worst error, at t)``; ``states`` holds the 9 navigation error states (computed minus
    true: d_lat, d_lon [rad], d_h [m], dv_ned [m/s], eps_ned [rad]) at ``times``.
    ``longest_step_s`` is the longest interval flown (a clocked IMU's dropped samples make
    intervals longer than the period).
    """

    worst: dict
    epochs: int
    duration_s: float
    times: np.ndarray = field(default_factory=lambda: np.empty(0))
    states: np.ndarray = field(default_factory=lambda: np.empty((0, 9)))
    truth_at_times: dict = field(default_factory=dict)
    longest_step_s: float = 0.0


def true_instants(chunks):
    """The row groups of a table as flown: at the true instants, each sample once.

    A table of a sensor with a clock (:mod:`imusim.sensors.clock`) has ``t_true`` beside its
    stamp ``t``: the flight takes ``t = t_true``.  A duplicate repeats the previous row (same
    true instant) and is left out; a dropped sample needs nothing, the next row's increments
    covering the whole interval since the previous delivered one.  Tables without a clock pass
    unchanged.
    """
    last = -np.inf
    for chunk in chunks:
        if "t_true" in chunk:
            chunk = {k: v for k, v in chunk.items() if k != "t_true"} | {"t": chunk["t_true"]}
        t = np.asarray(chunk["t"])
        if t.size:
            fresh = np.diff(t, prepend=last) > 0
            last = float(t[-1])
            if not fresh.all():
                chunk = {k: np.asarray(v)[fresh] for k, v in chunk.items()}
        if len(chunk["t"]):
            yield chunk


def fly(
    dataset, table="truth", *, method="reference", gravity_constant=None, times=(), progress=None
):
    """Integrate ``table``'s IMU columns (``"truth"``: the ideal IMU; ``"imu"``: the real one).

    ``progress(n)`` is called with the epochs of each window flown.  Raises ValueError when the
    tables are not row for row; OSError when they cannot be read.
    """
    from .montecarlo import navigation_error_states

    truths = true_instants(iter_row_groups(dataset, "truth"))
    first_truth = next(truths)
    first = {k: v[0] for k, v in first_truth.items()}
    chunks = true_instants(
        iter_row_groups(dataset, "imu")
        if table == "imu"
        else iter_row_groups(dataset, "truth", columns=IMU_COLUMNS)
    )
    navs = mech.integrate_stream(chunks, first, gravity_constant=gravity_constant, method=method)
    want = np.asarray(sorted(times), dtype=float)
    worst, states, at_times, epochs = {}, [], [], 0
    t_first = t_last = float(first_truth["t"][0])
    t_prev, longest = -np.inf, 0.0
    truth_chunk = first_truth
    for nav in navs:
        if truth_chunk is None:
            truth_chunk = next(truths)
        if len(truth_chunk["t"]) != len(nav.t) or truth_chunk["t"][0] != nav.t[0]:
            raise ValueError("imu.parquet and truth.parquet are not row for row")
        for k, e in mech.navigation_errors(nav, truth_chunk).items():
            i = int(np.argmax(e))
            if k not in worst or e[i] > worst[k][0]:
                worst[k] = (float(e[i]), float(nav.t[i]))
        # The first sample at or after each wanted time (the time itself on a uniform grid;
        # a clocked IMU's true instants fall off the wanted times).
        ahead = want[(want > t_prev) & (want <= nav.t[-1])]
        idx = np.unique(np.searchsorted(nav.t, ahead, side="left"))
        if len(nav.t):
            steps = np.diff(nav.t, prepend=nav.t[0] if t_prev == -np.inf else t_prev)
            longest = max(longest, float(steps.max()))
        t_prev = float(nav.t[-1])
        if idx.size:
            states.append(navigation_error_states(nav, truth_chunk, idx))
            at_times.append({k: np.asarray(v)[idx] for k, v in truth_chunk.items()})
        epochs += len(nav.t)
        t_last = float(nav.t[-1])
        truth_chunk = None
        if progress is not None:
            progress(len(nav.t))
    truth_at = (
        {k: np.concatenate([a[k] for a in at_times]) for k in at_times[0]} if at_times else {}
    )
    return RoundTrip(
        worst=worst,
        epochs=epochs,
        duration_s=t_last - t_first,
        times=truth_at.get("t", np.empty(0)),
        states=np.concatenate(states) if states else np.empty((0, 9)),
        truth_at_times=truth_at,
        longest_step_s=longest,
    )


@dataclass
class DriftPlan:
    """Where to compare the real IMU's drift, and the predicted covariance there: 9 x 9 per
    time (north, east, down position [m], NED velocity [m/s], eps [rad])."""

    times: np.ndarray
    P: np.ndarray
    outside_model: list
    grade: str | None


@dataclass
class DriftReport:
    """The real IMU's errors at a few times against the error-state model's prediction."""

    times: list
    actual: dict  # horizontal_m, vertical_m, velocity_mps, attitude_rad -> list over times
    predicted_sigma: dict  # the same norms of the predicted 1-sigma
    nees: dict  # position, velocity, attitude -> list over times (3 dof each)
    nees_bound_95: float
    outside_model: list  # error terms of the dataset that the 15-state model does not carry
    nees_bound: float = math.inf  # the verdict's bound on every NEES (:func:`nees_bound`)
    within: dict = field(default_factory=dict)  # block -> list over times of NEES <= bound

    @property
    def passed(self) -> bool:
        """Every NEES within the bound: the IMU's drift is consistent with its model."""
        return all(all(v) for v in self.within.values())

    @property
    def worst_nees(self) -> tuple:
        """``(NEES, block, t [s])`` of the largest NEES (NaN first: it fails)."""
        cells = [
            (v, b, t) for b, vs in self.nees.items() for v, t in zip(vs, self.times, strict=True)
        ]
        return max(cells, key=lambda c: math.inf if math.isnan(c[0]) else c[0])

    def as_dict(self) -> dict:
        return {
            "verdict": "pass" if self.passed else "fail",
            "nees_bound": self.nees_bound,
            "nees_alpha": NEES_ALPHA,
            "nees_tests": sum(len(v) for v in self.nees.values()),
            "within": self.within,
            "t_s": self.times,
            "actual": self.actual,
            "predicted_sigma": self.predicted_sigma,
            "nees": self.nees,
            "nees_bound_95": self.nees_bound_95,
            "linear_attitude_sigma_rad": LINEAR_ATTITUDE_SIGMA_RAD,
            "outside_model": self.outside_model,
        }


def sparse_truth(dataset, every_s: float = 0.5) -> dict:
    """The truth's rows every ``every_s`` seconds (the first epoch of each slot), read row group
    by row group: what the covariance prediction samples, in bounded memory.

    Also ``int_f_x`` ... ``int_w_z``: the running sums of the increments dv, dtheta up to each
    kept row (the integrals of f^b and w^b from the first epoch [m/s, rad]), from which a step's
    mean specific force and rate follow exactly, whatever vibration the samples alias.
    """
    keep = []
    carry = np.zeros(6)
    inc = [f"dv_{c}" for c in "xyz"] + [f"dtheta_{c}" for c in "xyz"]
    for chunk in iter_row_groups(dataset, "truth"):
        k = np.round(chunk["t"] / every_s)
        first = np.concatenate([[True], k[1:] != k[:-1]])
        running = carry + np.cumsum(np.column_stack([chunk[c] for c in inc]), axis=0)
        carry = running[-1]
        part = {c: v[first] for c, v in chunk.items()}
        for i, name in enumerate(_INTEGRALS):
            part[name] = running[first, i]
        keep.append(part)
    return {c: np.concatenate([part[c] for part in keep]) for c in keep[0]}


#: The running integrals of f^b and w^b in :func:`sparse_truth`.
_INTEGRALS = tuple(f"int_{q}_{c}" for q in "fw" for c in "xyz")


def plan_drift(manifest, truth) -> DriftPlan | None:
    """The prediction of the real IMU's free-inertial errors; None for an ideal IMU.

    ``truth`` is a truth table for the prediction to sample (:func:`sparse_truth`).  The run
    starts on the truth, so the initial navigation errors are zero.  The Gauss-Markov biases
    start stationary; the turn-on biases are constant biases in six more states, and the scale
    factor and misalignment matrices E_a, E_g (the ``(I + S + M)`` of the injector) in 18 more:
    constant, with E f^b(t) and E w^b(t) entering where a bias does, so their effect follows the
    vehicle's manoeuvres (:func:`predict_drift_covariance`).
    """
    from ..sensors.imu import resolve_imu
    from .montecarlo import model_terms

    imu = manifest["profile"].get("imu")
    if imu is None:
        return None
    params = resolve_imu(imu.get("grade"), imu.get("accelerometer"), imu.get("gyroscope"))
    a, g = params.accelerometer, params.gyroscope
    terms = (a.white_noise, a.gm_sigma, a.turn_on_bias, g.white_noise, g.gm_sigma, g.turn_on_bias)
    if not any(any(v) for v in terms):
        return None
    Q, tau_a, tau_g, var_a, var_g = model_terms(params)
    P0 = np.zeros((_DRIFT_STATES, _DRIFT_STATES))
    P0[9:12, 9:12] = np.diag(var_a)
    P0[12:15, 12:15] = np.diag(var_g)
    P0[15:18, 15:18] = np.diag(np.square(a.turn_on_bias))
    P0[18:21, 18:21] = np.diag(np.square(g.turn_on_bias))
    P0[21:30, 21:30] = np.diag(_matrix_error_var(a))
    P0[30:39, 30:39] = np.diag(_matrix_error_var(g))
    # The acceleration effects (docs/imu-physics.md): per-run constants like E, each 1-sigma.
    P0[39:48, 39:48] = np.diag(_extra_var(g, "g_sensitivity", (3, 3)).ravel())
    P0[48:51, 48:51] = np.diag(_extra_var(a, "nonlinearity", (3,)))
    P0[51:60, 51:60] = np.diag(_extra_var(g, "g2_sensitivity", (3, 3)).ravel())
    P0[60:63, 60:63] = np.diag(_extra_var(g, "nonlinearity", (3,)))
    P0[63:72, 63:72] = np.diag(_extra_var(g, "scale_factor_g_sensitivity", (3, 3)).ravel())
    if not P0[_E_STATES:, _E_STATES:].any():
        P0 = P0[:_E_STATES, :_E_STATES]  # without acceleration effects, the smaller system
    duration = float(truth["t"][-1])
    times = np.array(sorted({t for t in DRIFT_TIMES_S if t < duration} | {duration}))
    g_const = manifest["profile"].get("constant_gravity_mps2")
    pred = predict_drift_covariance(truth, P0, Q, tau_a, tau_g, times, gravity_constant=g_const)
    pred[:, :9, :9] += _flicker_drift(a, g, truth, times, g_const)
    sigma_eps = np.sqrt(np.clip(np.einsum("nii->ni", pred[:, 6:9, 6:9]), 0.0, None))
    linear = np.linalg.norm(sigma_eps, axis=1) <= LINEAR_ATTITUDE_SIGMA_RAD
    keep = linear | (np.arange(len(times)) == 0)  # at least the first time
    rows = es.truth_rows(truth, times[keep])
    r_m, r_n = earth.radii(rows["lat"])
    scale = np.ones((int(keep.sum()), 9))
    scale[:, 0] = r_m + rows["alt"]
    scale[:, 1] = (r_n + rows["alt"]) * np.cos(rows["lat"])
    P = pred[keep, :9, :9] * scale[:, :, None] * scale[:, None, :]
    outside = ["bias random walk"] if any(a.random_walk + g.random_walk) else []
    return DriftPlan(times[keep], P, outside, params.grade)


def _flicker_drift(a, g, truth, times, g_const):
    """The flicker floors' share of the navigation errors' covariance (9 x 9 per time; 0 without).

    The floor is a sum of independent Gauss-Markov components (``bias_components``); the drift
    model is linear and starts from zero navigation error, so they are states of one more
    propagation beside the drift's, on the same F and steps
    (:func:`imusim.nav.errorstate.predict_components_covariance`), each starting at its
    variance sigma_k^2 unless ``initial_bias: zero``, and the navigation blocks add.
    """
    comps = [tuple(getattr(p, "bias_components", ())) for p in (a, g)]
    if not any(comps):
        return 0.0
    return es.predict_components_covariance(
        truth,
        comps[0],
        comps[1],
        times,
        stationary_a=a.initial_bias == "stationary",
        stationary_g=g.initial_bias == "stationary",
        step_s=1.0,
        gravity_constant=g_const,
    )


#: The drift's state: the 15 of the error-state model, constant accelerometer and gyro biases
#: (3 + 3), the accelerometer's and gyro's scale-factor-and-misalignment matrices (9 + 9), the
#: gyro's g-sensitivity G (9), the accelerometer's nonlinearity K2 (3), the gyro's
#: g^2-sensitivity G2 (9), the gyro's nonlinearity K2g (3) and its scale-factor
#: g-sensitivity S (9).
_DRIFT_STATES = 72
#: The states up to and with E_a, E_g: the system of an IMU without acceleration effects.
_E_STATES = 39


def _extra_var(p, name, shape):
    """Variance of each entry of one of the triad's acceleration effects (0 without it)."""
    value = dict(getattr(p, "extra", None) or {}).get(name)
    return np.zeros(shape) if value is None else np.square(np.asarray(value, dtype=float))


def _matrix_error_var(p):
    """Variance of each entry of E = S + M, row by row: the injector draws the diagonal as
    scale_factor * n and adds misalignment * n' to every entry (its diagonal is zero in the
    presets)."""
    return (np.diag(np.square(p.scale_factor)) + np.square(np.asarray(p.misalignment))).ravel()


def _times_matrix(x):
    """H (k, 3, 9) with E x = H vec(E) for E taken row by row: H[i, 3 i + j] = x_j."""
    H = np.zeros((len(x), 3, 9))
    for i in range(3):
        H[:, i, 3 * i : 3 * i + 3] = x
    return H


def _nearest(tt, t):
    """Index of the row of ``tt`` (increasing) nearest to each ``t``."""
    i = np.clip(np.searchsorted(tt, t), 0, len(tt) - 1)
    before = np.clip(i - 1, 0, len(tt) - 1)
    return np.where(np.abs(tt[before] - t) < np.abs(tt[i] - t), before, i)


def _step_means(truth, grid, q):
    """Mean of f^b (``q="f"``) or w^b (``"w"``) over each step of ``grid`` (k, 3): from the
    running integrals of :func:`sparse_truth` where the truth has them and the step spans
    rows, else the sample nearest the step's middle."""
    tt = np.asarray(truth["t"], dtype=float)
    mids = 0.5 * (grid[:-1] + grid[1:])
    mean = np.column_stack([np.asarray(truth[f"{q}_{c}"])[_nearest(tt, mids)] for c in "xyz"])
    if all(f"int_{q}_{c}" in truth for c in "xyz"):
        i0, i1 = _nearest(tt, grid[:-1]), _nearest(tt, grid[1:])
        span = tt[i1] - tt[i0]
        ok = span > 0
        for j, c in enumerate("xyz"):
            integral = np.asarray(truth[f"int_{q}_{c}"], dtype=float)
            mean[ok, j] = (integral[i1[ok]] - integral[i0[ok]]) / span[ok]
    return mean


def predict_drift_covariance(
    truth, P0, Q, tau_a, tau_g, times, *, step_s=1.0, gravity_constant=None
) -> np.ndarray:
    """Covariance (n, k, k) of the drift's state at ``times`` [s] along ``truth``, k the
    size of ``P0``: 72, or 39 without the acceleration effects.

    The 21 states of :func:`imusim.nav.errorstate.predict_covariance` with ``constant_biases``,
    the 18 entries of E_a and E_g: dx/dt = F x + B_a H(f^b) vec(E_a) + B_g H(w^b) vec(E_g), and
    the acceleration effects the same way (B_g H(f^b) vec(G), B_a diag(f^2) K2, B_g H(f^2)
    vec(G2), B_g diag(w^2) K2g, B_g diag(w) H(f^b) vec(S)),
    where B_a, B_g are the columns through which a constant bias enters (an error E x of a
    sensor is a bias of that size).  F and G are taken at each step's middle (the truth's
    nearest row), f^b and w^b as their means over the step (:func:`_step_means`), and each
    step is discretized exactly (Van Loan).  An acceleration-effect state with no variance in
    ``P0`` stays at zero (it is a constant): it is left out of the propagation, whose cost grows
    with the cube of the states propagated, and comes back as zeros in the result.
    """
    grid, mids = es.step_grid(times, step_s)
    rows = es.truth_rows(truth, mids) if mids.size else {}
    f_mean = _step_means(truth, grid, "f")
    H_f = _times_matrix(f_mean)
    w_mean = _step_means(truth, grid, "w")
    H_w = _times_matrix(w_mean)
    # f^2 over a step as the square of its mean: the motion is smooth over the 1 s steps.
    H_f2 = _times_matrix(f_mean**2)
    n = len(P0)  # _DRIFT_STATES, or _E_STATES without the acceleration effects
    live = np.r_[np.arange(min(n, _E_STATES)), _E_STATES + np.flatnonzero(np.diag(P0)[_E_STATES:])]

    def matrices(b0, b1):
        Fs, Gs = np.zeros((b1 - b0, n, n)), np.zeros((b1 - b0, n, 12))
        for i in range(b0, b1):
            row = {k: v[i] for k, v in rows.items()}
            F, G = es._with_constant_biases(
                es.system_matrix(row, tau_a, tau_g, "seed", gravity_constant), es.noise_matrix(row)
            )
            Fs[i - b0, :21, :21] = F
            Fs[i - b0, :9, 21:30] = F[:9, 15:18] @ H_f[i]
            Fs[i - b0, :9, 30:39] = F[:9, 18:21] @ H_w[i]
            if n > _E_STATES:
                Fs[i - b0, :9, 39:48] = F[:9, 18:21] @ H_f[i]  # G f: a gyro bias of that size
                Fs[i - b0, :9, 48:51] = F[:9, 15:18] * f_mean[i] ** 2  # K2_i f_i^2, per axis
                Fs[i - b0, :9, 51:60] = F[:9, 18:21] @ H_f2[i]  # G2 f^2
                Fs[i - b0, :9, 60:63] = F[:9, 18:21] * w_mean[i] ** 2  # K2g_i w_i^2
                # w_i S_ij f_j: row i of H(f) times w_i
                Fs[i - b0, :9, 63:72] = F[:9, 18:21] @ (w_mean[i][:, None] * H_f[i])
            Gs[i - b0, :21] = G
        return Fs[:, live][:, :, live], Gs[:, live]

    # about 12 MB of matrices per block
    P = es.propagate(P0[np.ix_(live, live)], Q, grid, times, matrices, block=256)
    if len(live) == n:
        return P
    out = np.zeros((len(P), n, n))
    out[:, live[:, None], live] = P
    return out


def drift_report(plan: DriftPlan, flown: RoundTrip) -> DriftReport:
    """The flown errors at the plan's times against its predicted 1-sigma, and the NEES."""
    from scipy.stats import chi2

    lat, alt = flown.truth_at_times["lat"], flown.truth_at_times["alt"]
    r_m, r_n = earth.radii(lat)
    e = flown.states.copy()
    e[:, 0] *= r_m + alt
    e[:, 1] *= (r_n + alt) * np.cos(lat)
    s = np.sqrt(np.diagonal(plan.P, axis1=1, axis2=2))

    def norms(x):
        return {
            "horizontal_m": np.hypot(x[:, 0], x[:, 1]).tolist(),
            "vertical_m": np.abs(x[:, 2]).tolist(),
            "velocity_mps": np.linalg.norm(x[:, 3:6], axis=1).tolist(),
            "attitude_rad": np.linalg.norm(x[:, 6:9], axis=1).tolist(),
        }

    nees = {
        name: np.einsum(
            "ni,ni->n", e[:, b], np.linalg.solve(plan.P[:, b, b], e[:, b, None])[..., 0]
        ).tolist()
        for name, b in _BLOCKS.items()
    }
    bound = nees_bound(sum(len(v) for v in nees.values()))
    return DriftReport(
        times=flown.times.tolist(),
        actual=norms(e),
        predicted_sigma=norms(s),
        nees=nees,
        nees_bound_95=float(chi2.ppf(0.95, NEES_DOF)),
        outside_model=plan.outside_model,
        nees_bound=bound,
        within={b: [bool(x <= bound) for x in v] for b, v in nees.items()},
    )


def nees_note(report: DriftReport) -> str:
    """One line on what a single run's NEES can say, and the verdict's bound."""
    n = sum(len(v) for v in report.nees.values())
    note = (
        f"NEES of one run, 3 dof per block: each within {report.nees_bound:.2f} (chi-square's "
        f"upper {NEES_ALPHA / max(n, 1):.2g} quantile, Bonferroni over {n} values: a run that "
        f"follows its model fails with probability <= {NEES_ALPHA:g}); shown while the "
        f"predicted attitude 1-sigma is below {LINEAR_ATTITUDE_SIGMA_RAD} rad, where the "
        "linear model holds"
    )
    if report.outside_model:
        note += "; outside the 15-state model: " + ", ".join(report.outside_model)
    return note
