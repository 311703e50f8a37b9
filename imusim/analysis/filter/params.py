"""The dataset's own error parameters, in the form the filter uses them (SI, per axis).

Everything the filter knows about the sensors comes from the dataset's manifest (its resolved
profile), through the same resolution the generator uses (:func:`imusim.sensors.imu.resolve_imu`,
:class:`imusim.sensors.gnss.GnssConfig`, ...): one definition of every unit conversion.  What
the generator injects and how the filter takes it (docs/score.md, "The reference filter"):

* IMU white noise N [unit/sqrt(Hz)]: the seed's w_a, w_g, spectral density N^2.
* Increment quantization (LSB q): the remainder-carrying quantizer leaves an error of at most
  q / 2 on each increment, uniform, variance q^2 / 12.  Taken as white noise of that variance
  per increment, i.e. an added density q^2 / (12 dt) (the carried remainder makes the true
  integrated error bounded, so this bounds it from above).
* Gauss-Markov bias (sigma, tau): the seed's b_a, b_g; its initial variance sigma^2, or 0 with
  ``initial_bias: zero``.
* Further Gauss-Markov components (``bias_components``, a sum of first-order processes such as a
  flicker floor's): one Gauss-Markov state per component and axis, each with its own sigma and
  tau, exactly as the injector sums them (docs/score.md gives why no single-state overbound
  will do).
* Gyro g-sensitivity (``g_sensitivity``, rad/s per m/s^2): one random-constant state per
  non-zero element G_ij, whose error enters the rate as G_ij f_j, P0 its 1-sigma squared (the
  value itself, known, with ``static_errors: fixed``).
* The responses to the specific force squared: the accelerometers' nonlinearity K2_i (error
  K2_i f_i^2) and the gyros' g^2-sensitivity G2_ij (error G2_ij f_j^2), as a matrix N with
  error sum_j N_ij f_j^2 (diagonal for the accelerometers): one random-constant state per
  non-zero element, as the g-sensitivity.
* The gyros' nonlinearity K2g_i (error K2g_i w_i^2, the response to the rate squared), as the
  diagonal matrix Nw: one random-constant state per non-zero axis.
* The gyros' scale-factor g-sensitivity S (error w_i S_ij f_j, 1 / (m/s^2)): one
  random-constant state per non-zero element, as the g-sensitivity.
* Turn-on bias (1-sigma B0) and bias random walk (K): one random-constant state per axis, P0 =
  B0^2, driven by K^2.
* Scale factor and misalignment: the matrix E of ``(I + E)`` (diagonal: scale factor,
  off-diagonal: misalignment), one random-constant state per element that the profile gives a
  non-zero value, P0 = its 1-sigma squared.
* With ``static_errors: fixed`` the turn-on bias, scale factor and misalignment are the values
  themselves, known: the filter starts from them, with P0 = 0.
* Range: a clipped sample is not an error the filter can model; a dataset whose IMU reaches
  its range is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["FilterError", "Sensors", "Triad", "sensors_of"]


class FilterError(ValueError):
    """A dataset or an option the reference filter cannot work with; ``str(e)`` is one
    paragraph naming the dataset and the reason."""


def _nonzero(M) -> tuple:
    """The (i, j) of the elements of a 3 x 3 matrix that are not zero, row by row."""
    return tuple((i, j) for i in range(3) for j in range(3) if M[i, j] != 0)


@dataclass(frozen=True)
class Triad:
    """One IMU triad's errors in SI (m/s^2 or rad/s), per axis."""

    white: np.ndarray  # white-noise density, quantization included [unit/sqrt(Hz)]
    gm_sigma: np.ndarray  # Gauss-Markov sigma [unit] (0: none)
    gm_tau: np.ndarray  # its correlation time [s] (inf where there is none)
    gm_initial_var: np.ndarray  # variance of the bias at t = 0 [unit^2]
    turn_on: np.ndarray  # turn-on bias: 1-sigma, or the value itself when fixed [unit]
    random_walk: np.ndarray  # bias random-walk density [unit/sqrt(s)]
    E: np.ndarray  # (3, 3) scale factor (diagonal) and misalignment: 1-sigma, or the values
    fixed: bool  # static_errors: fixed (turn-on bias and E are known values)
    range: np.ndarray | None  # the range [unit]
    # Further Gauss-Markov components (K, 3): sigma [unit], tau [s] (inf where sigma is 0) and
    # the variance at t = 0; K = 0 without them.
    extra_sigma: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    extra_tau: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    extra_initial_var: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # Gyro g-sensitivity (3, 3) [rad/s per m/s^2]: 1-sigma, or the values when fixed.
    G: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    # Response to f^2 (3, 3) [unit per (m/s^2)^2]: the accelerometers' nonlinearity on the
    # diagonal, or the gyros' g^2-sensitivity; 1-sigma, or the values when fixed.
    N: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    # Response to w^2 (3, 3) [1 / (rad/s)]: the gyros' nonlinearity on the diagonal (zero for
    # the accelerometers); 1-sigma, or the values when fixed.
    Nw: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    # Scale-factor g-sensitivity (3, 3) [1 / (m/s^2)] of the gyros; 1-sigma, or the values.
    S: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))

    @property
    def const_on(self) -> bool:
        """Whether the triad needs turn-on bias states."""
        return bool(np.any(self.turn_on != 0) or np.any(self.random_walk > 0))

    @property
    def elements(self) -> tuple:
        """The (i, j) elements of E that are not zero: each is one state."""
        return _nonzero(self.E)

    @property
    def g_elements(self) -> tuple:
        """The (i, j) elements of the g-sensitivity that are not zero: each is one state."""
        return _nonzero(self.G)

    @property
    def n_elements(self) -> tuple:
        """The (i, j) elements of the response to f^2 that are not zero: each is one state."""
        return _nonzero(self.N)

    @property
    def s_elements(self) -> tuple:
        """The (i, j) elements of the scale-factor g-sensitivity that are not zero."""
        return _nonzero(self.S)

    @property
    def w_elements(self) -> tuple:
        """The (i, i) elements of the response to w^2 that are not zero: each is one state."""
        return _nonzero(self.Nw)  # diagonal

    @property
    def components(self) -> int:
        """The number of further Gauss-Markov components (each 3 states)."""
        return len(self.extra_sigma)


def _components(p, path):
    """The further Gauss-Markov components of ``p.bias_components`` as (sigma (K, 3), tau (K,
    3)), components that are zero on every axis left out; FilterError for one the filter
    cannot model (a tau that is not a positive finite number where sigma is not 0)."""
    pairs = tuple(getattr(p, "bias_components", None) or ())
    sig = np.zeros((len(pairs), 3))
    tau = np.full((len(pairs), 3), np.inf)
    for c, pair in enumerate(pairs):
        try:
            s_c, t_c = pair
            sig[c] = np.broadcast_to(np.asarray(s_c, dtype=float), 3)
            t_c = np.broadcast_to(np.asarray(t_c, dtype=float), 3)
        except (TypeError, ValueError) as exc:
            raise FilterError(
                f"{path}: the {p.sensor}'s bias_components[{c}] is not a (sigma, tau) pair of "
                f"three values each ({exc}); the reference filter cannot model it"
            ) from None
        on = sig[c] != 0
        if (
            np.any(~np.isfinite(sig[c]))
            or np.any(sig[c] < 0)
            or np.any(on & ~(np.isfinite(t_c) & (t_c > 0)))
        ):
            raise FilterError(
                f"{path}: the {p.sensor}'s bias_components[{c}] has sigma {sig[c].tolist()} and "
                f"tau {t_c.tolist()}; the reference filter models a Gauss-Markov component with "
                "a sigma >= 0 and, where sigma > 0, a positive finite tau [s]"
            )
        tau[c] = np.where(on, t_c, np.inf)
    keep = np.any(sig != 0, axis=1)
    return sig[keep], tau[keep]


def _g_sensitivity(p, path, name="g_sensitivity", unit="rad/s per m/s^2"):
    """A 3 x 3 term of the triad (zeros without it): its attribute, else its extra entry."""
    G = getattr(p, name, None)
    if G is None:
        G = dict(getattr(p, "extra", None) or {}).get(name)
    if G is None:
        return np.zeros((3, 3))
    try:
        G = np.array(G, dtype=float).reshape(3, 3)
    except (TypeError, ValueError):
        raise FilterError(
            f"{path}: the {p.sensor}'s {name} is not a 3 x 3 matrix; the reference filter "
            f"models it as one [{unit}]"
        ) from None
    if not np.all(np.isfinite(G)):
        raise FilterError(f"{path}: the {p.sensor}'s {name} has a value that is not finite")
    return G


def _squared_response(p, path):
    """N of the triad (the module docstring) from its resolved extra parameters."""
    extra = dict(getattr(p, "extra", None) or {})
    if p.sensor == "accelerometer":
        k2 = extra.get("nonlinearity")
        N = np.diag(np.asarray(k2, dtype=float)) if k2 is not None else np.zeros((3, 3))
    else:
        g2 = extra.get("g2_sensitivity")
        N = np.array(g2, dtype=float).reshape(3, 3) if g2 is not None else np.zeros((3, 3))
    if not np.all(np.isfinite(N)):
        raise FilterError(
            f"{path}: the {p.sensor}'s response to f^2 has a value that is not finite"
        )
    return N


def _rate_response(p, path):
    """Nw of the triad (the module docstring): the gyros' nonlinearity on the diagonal."""
    k2 = dict(getattr(p, "extra", None) or {}).get("nonlinearity")
    if p.sensor != "gyroscope" or k2 is None:
        return np.zeros((3, 3))
    Nw = np.diag(np.asarray(k2, dtype=float))
    if not np.all(np.isfinite(Nw)):
        raise FilterError(f"{path}: the gyroscope's nonlinearity has a value that is not finite")
    return Nw


#: The TriadParams fields the filter models (or, like ``keys``, that are no error).
_MODELLED = frozenset(
    {
        "sensor", "white_noise", "gm_sigma", "gm_tau", "random_walk", "turn_on_bias",
        "scale_factor", "misalignment", "range", "increment_lsb", "initial_bias",
        "static_errors", "keys", "bias_components", "g_sensitivity",
        # The flicker floor's keys: the filter models the floor through bias_components.
        "flicker", "flicker_tau_min", "flicker_tau_max",
    }
)  # fmt: skip
#: The entries of ``TriadParams.extra`` (imusim.sensors.imu.physics_keys) the filter models,
#: and the temperature coefficients: they act only through an ``imu.temperature`` block, which
#: :func:`sensors_of` refuses, so in a dataset the filter takes they have acted on nothing.
_MODELLED_EXTRA = frozenset(
    {
        "g_sensitivity",
        "g2_sensitivity",
        "nonlinearity",
        "scale_factor_g_sensitivity",
        "bias_tempco",
        "scale_factor_tempco",
    }
)

#: The keys of a profile's ``imu:`` block the filter knows.
_IMU_KEYS = frozenset({"grade", "accelerometer", "gyroscope", "clock", "sampling"})


def _unmodelled(p, path) -> None:
    """FilterError for an IMU term the filter has no model of: a field of the resolved
    parameters other than those of :data:`_MODELLED` set to anything but its default (a term
    added to the injector after the filter, such as a temperature model)."""
    import dataclasses

    if not dataclasses.is_dataclass(p):
        return
    for f in dataclasses.fields(p):
        if f.name in _MODELLED:
            continue
        default = f.default if f.default is not dataclasses.MISSING else None
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        value = getattr(p, f.name)
        if f.name == "extra" and value is not None:
            value = {k: v for k, v in dict(value).items() if k not in _MODELLED_EXTRA}
            default = {}
        if value is not None and value != default:
            raise FilterError(
                f"{path}: the {p.sensor} has {f.name} = {value!r}, an IMU error the reference "
                "filter has no model of; it models white noise, quantization, Gauss-Markov "
                "bias components, turn-on bias and random walk, scale factor, misalignment, "
                "the gyro's g- and g^2-sensitivity, nonlinearity and scale-factor "
                "g-sensitivity, and the accelerometer's nonlinearity (leave the term out of "
                "the profile to filter it)"
            )


def _triad(p, dt, path="<dataset>") -> Triad:
    if p is None:  # an ideal IMU
        z = np.zeros(3)
        return Triad(z, z, np.full(3, np.inf), z, z, z, np.zeros((3, 3)), False, None)
    _unmodelled(p, path)
    extra_sigma, extra_tau = _components(p, path)
    white = np.asarray(p.white_noise, dtype=float)
    if p.increment_lsb is not None:
        # Quantization as white noise of variance LSB^2 / 12 per increment: a density
        # N_q^2 = LSB^2 / (12 dt), since an increment's white noise has variance N^2 dt.
        white = np.sqrt(white**2 + np.asarray(p.increment_lsb, dtype=float) ** 2 / (12.0 * dt))
    sigma = np.asarray(p.gm_sigma, dtype=float)
    tau = np.where(sigma > 0, np.asarray(p.gm_tau, dtype=float), np.inf)
    fixed = p.static_errors == "fixed"
    E = np.array(p.misalignment, dtype=float)
    E[np.diag_indices(3)] = p.scale_factor
    return Triad(
        white=white,
        gm_sigma=sigma,
        gm_tau=tau,
        gm_initial_var=sigma**2 if p.initial_bias == "stationary" else np.zeros(3),
        turn_on=np.asarray(p.turn_on_bias, dtype=float),
        random_walk=np.asarray(p.random_walk, dtype=float),
        E=E,
        fixed=fixed,
        range=None if p.range is None else np.asarray(p.range, dtype=float),
        extra_sigma=extra_sigma,
        extra_tau=extra_tau,
        extra_initial_var=(
            extra_sigma**2 if p.initial_bias == "stationary" else np.zeros_like(extra_sigma)
        ),
        G=_g_sensitivity(p, path),
        N=_squared_response(p, path),
        Nw=_rate_response(p, path),
        S=_g_sensitivity(p, path, "scale_factor_g_sensitivity", "1 / (m/s^2)"),
    )


@dataclass(frozen=True)
class Sensors:
    """Every sensor's error parameters, as the filter uses them."""

    acc: Triad
    gyro: Triad
    imu_rate_hz: float
    gnss: object = None  # imusim.sensors.gnss.GnssConfig
    odometer: object = None  # imusim.sensors.odometer.OdometerConfig
    baro: object = None  # imusim.sensors.baro.BaroConfig
    mag: object = None  # imusim.sensors.mag.MagConfig
    gravity_constant: float | None = None
    #: Per triad, the sampling chain's delay of the rate samples and of the increments [output
    #: samples] (:mod:`imusim.analysis.filter.chain`); None without a chain.
    chain_delays: dict | None = None


def _chain_delays(manifest, imu, path) -> dict | None:
    """The sampling chain's delays from the manifest's record of it (None without one)."""
    from ...sensors.imu.sampling import chain_delays

    if not (imu or {}).get("sampling"):
        return None
    entry = ((manifest.get("sensors") or {}).get("ImuErrors") or {}).get("physics") or {}
    try:
        return chain_delays(entry["sampling"])
    except (KeyError, TypeError, ValueError) as exc:
        raise FilterError(
            f"{path}: the profile's imu block has a sampling chain, but the manifest's record "
            f"of it (sensors.ImuErrors.physics.sampling) is missing or incomplete ({exc!r}); "
            "the reference filter takes the chain's delay from that record (generate the "
            "dataset again)"
        ) from None


def sensors_of(manifest, path) -> Sensors:
    """The dataset's error parameters from its manifest; FilterError for what the filter
    cannot model (GNSS off the IMU epochs)."""
    from ...sensors.baro import BaroConfig
    from ...sensors.gnss import GnssConfig
    from ...sensors.imu import resolve_imu
    from ...sensors.mag import MagConfig
    from ...sensors.odometer import OdometerConfig

    profile = manifest["profile"]
    rate = float(manifest.get("imu_rate_hz") or profile["imu_rate_hz"])
    imu = profile.get("imu")
    acc = gyro = None
    other = sorted(k for k, v in (imu or {}).items() if k not in _IMU_KEYS and v is not None)
    if other:
        raise FilterError(
            f"{path}: the profile's imu block has {', '.join(other)}, which the reference filter "
            f"has no model of (it knows {', '.join(sorted(_IMU_KEYS))})"
        )
    if imu is not None:
        params = resolve_imu(imu.get("grade"), imu.get("accelerometer"), imu.get("gyroscope"))
        acc, gyro = params.accelerometer, params.gyroscope

    def config(key, cls):
        block = profile.get(key)
        return None if block is None else cls.model_validate(block)

    gnss = config("gnss", GnssConfig)
    if gnss is not None and gnss.align != "imu":
        raise FilterError(
            f"{path}: the GNSS fixes are off the IMU epochs (gnss.align: {gnss.align}); the "
            "reference filter processes measurements at IMU epochs (use gnss.align: imu)"
        )
    if acc is not None and np.any(_g_sensitivity(acc, path) != 0):
        raise FilterError(
            f"{path}: the accelerometer has a g_sensitivity; the reference filter models a "
            "g-sensitivity of the gyroscope only (rad/s per m/s^2)"
        )
    g_const = profile.get("constant_gravity_mps2")
    return Sensors(
        acc=_triad(acc, 1.0 / rate, path),
        gyro=_triad(gyro, 1.0 / rate, path),
        imu_rate_hz=rate,
        gnss=gnss,
        odometer=config("odometer", OdometerConfig),
        baro=config("baro", BaroConfig),
        mag=config("mag", MagConfig),
        gravity_constant=None if g_const is None else float(g_const),
        chain_delays=_chain_delays(manifest, imu, path),
    )


def check_range(imu, s: Sensors, path) -> None:
    """FilterError when a rate sample reaches the IMU's range: a clipped sample has lost an
    unknown part of the motion, which no error state describes."""
    for name, col, triad in (("accelerometer", "f", s.acc), ("gyroscope", "w", s.gyro)):
        if triad.range is None:
            continue
        # A sample at the range (to rounding) was clipped there.
        hit = np.abs(imu[col]) >= triad.range * (1.0 - 1e-12)
        if hit.any():
            k, axis = np.argwhere(hit)[0]
            raise FilterError(
                f"{path}: the {name} reaches its range ({triad.range[axis]:.6g} SI) on axis "
                f"{'xyz'[axis]} at t = {imu['t'][k]:.6g} s; the reference filter cannot model "
                "clipped samples (give the IMU a larger range, or a gentler profile)"
            )


def gm(sigma, tau):
    """A first-order Gauss-Markov process db/dt = -b / tau + w, per axis: the density of w,
    2 sigma^2 / tau, and the rate -1 / tau; both 0 where there is no process (sigma 0 or tau
    inf)."""
    sigma = np.atleast_1d(np.asarray(sigma, dtype=float))
    tau = np.broadcast_to(np.asarray(tau, dtype=float), sigma.shape)
    on = np.isfinite(tau) & (sigma > 0)
    safe = np.where(on, tau, 1.0)
    return np.where(on, 2.0 * sigma**2 / safe, 0.0), np.where(on, -1.0 / safe, 0.0)


def mag_white_T(mag) -> np.ndarray:
    """The magnetometer's white noise per sample [T], its rounding to LSBs included (variance
    LSB^2 / 12: a sample is rounded on its own, so this one is exactly white)."""
    sigma = np.asarray(mag.noise_T(), dtype=float)
    if mag.lsb_nt is not None:
        sigma = np.sqrt(sigma**2 + (mag.lsb_nt * 1e-9) ** 2 / 12.0)
    return sigma


def odometer_variance(o) -> float:
    """Variance of one wheel-speed reading [m^2/s^2]: white noise, and with pulses the count's
    rounding, the difference of two uniform remainders of 1 / pulses_per_m over the counting
    interval 1 / rate_hz: (rate_hz / pulses_per_m)^2 / 6."""
    var = float(o.sigma_mps) ** 2
    if o.pulses_per_m is not None:
        var += (o.rate_hz / o.pulses_per_m) ** 2 / 6.0
    return var


def finite_positive(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0
