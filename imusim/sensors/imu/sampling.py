"""The IMU's sampling chain: internal samples at the output data rate of the sensing element,
a digital low-pass filter, decimation to the output rate (docs/imu-physics.md).

A MEMS IMU samples its sensing elements at an internal rate (``odr_hz``, e.g. 6.4 kHz), filters
the samples with a digital low-pass and outputs every M-th filtered sample, M = odr / output
rate (a whole number).  So motion and vibration above the filter's bandwidth are attenuated by
the filter's response |H(f)| and whatever passes above the output's Nyquist frequency aliases,
as in the part.  The filters:

* ``butterworth``: a digital Butterworth low-pass of ``order`` and -3 dB frequency
  ``bandwidth_hz`` (the bilinear transform of the analog prototype, pre-warped so that the -3 dB
  point is exactly at ``bandwidth_hz``), which must lie below the internal Nyquist odr / 2;
* ``sinc``: the sinc^order (CIC) decimator: ``order`` cascaded moving averages of M internal
  samples, |H(f)| = |sin(pi f M / odr) / (M sin(pi f / odr))|^order; its -3 dB frequency follows
  from M (0.443 output rate for order 1), so it takes no ``bandwidth_hz``;
* ``none``: no filter, every M-th internal sample (a part whose filter is off aliases all).

A part that sets its filters by its output data rate (the ASM330LHH) lists its rates in
``rates``, each with the triads' keys at that rate; its rates are nominal, and the internal rate
is the output rate times the nearest whole M to ``odr_hz`` / rate.

The ideal rates at the internal instants t_j = j / odr come from the trajectory itself
(:func:`imusim.nav.inverse.body_rates` of its closed forms), window by window, with the
filter's state and the last filtered sample carried over, so that the data do not depend on the
window size.  The filter starts in its steady state for the first sample (the part has been on
before the run).  The output rate sample at t_k is the filtered sample at t_k (j = k M); the
increment over (t_{k-1}, t_k] integrates the filtered internal samples by the trapezoid,
``sum (y_{j-1} + y_j) / 2 / odr`` over the M internal intervals, which is how delta-angle and
delta-velocity outputs of parts such as the ADIS1646x are described (integrated at the internal
rate from the filtered samples); with ``increments: summed`` it is the sum of the M raw internal
samples of the interval divided by the internal rate, as parts that sum their samples into
navigation data make it (the HG4930 at 1800 Hz).  The acceleration effects
(:mod:`imusim.sensors.imu.acceleration`) act on the internal samples before the filter.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from ...core.schema import Model, Positive, issues
from ...nav.inverse import body_rates

__all__ = [
    "MAX_ODR_HZ",
    "SamplingChain",
    "SamplingConfig",
    "chain_delays",
    "decimation",
    "sampling_problems",
]

#: The highest internal rate accepted [Hz]: above every MEMS IMU's (a few tens of kHz); the
#: truth is evaluated at that rate.
MAX_ODR_HZ = 100_000.0
#: Internal samples evaluated at a time: bounds the memory of a window at a high rate.
_BLOCK_SAMPLES = 65536
_TRIADS = ("accelerometer", "gyroscope")
#: How a manifest names summed increments (:func:`chain_delays` reads it back).
_SUMMED = "sum of the raw internal samples"
_KINDS = Literal["butterworth", "sinc", "none"]


class TriadFilter(Model):
    """``imu.sampling.accelerometer`` / ``.gyroscope``: that triad's filter, where it differs."""

    filter: _KINDS | None = None
    bandwidth_hz: Positive | None = None
    order: Annotated[int, Field(ge=1, le=8)] | None = None


class RateFilters(Model):
    """``imu.sampling.rates.R``: the triads' filters at the output rate R, where they differ."""

    accelerometer: TriadFilter | None = None
    gyroscope: TriadFilter | None = None


class SamplingConfig(Model):
    """The ``imu.sampling`` block: internal rate, digital low-pass, decimation."""

    odr_hz: Annotated[Positive, Field(le=MAX_ODR_HZ)]
    filter: _KINDS = "butterworth"
    bandwidth_hz: Positive | None = None
    order: Annotated[int, Field(ge=1, le=8)] = 2
    accelerometer: TriadFilter | None = None
    gyroscope: TriadFilter | None = None
    #: The output rates the part offers [Hz], each with the filters it sets at that rate (a
    #: part whose bandwidth follows its output data rate, such as the ASM330LHH). With it,
    #: ``odr_hz`` is the part's nominal internal rate and a run must use one of these rates.
    rates: dict[Positive, RateFilters] | None = None
    #: How the increments are made: ``integrated`` (the trapezoid of the filtered internal
    #: samples, as the ADIS1646x describe theirs) or ``summed`` (the sum of the raw internal
    #: samples over the interval, divided by the internal rate, as the HG4930 makes its
    #: navigation data).
    increments: Literal["integrated", "summed"] = "integrated"

    def triad(self, sensor: str, rate_hz: float | None = None) -> tuple[str, float | None, int]:
        """``(filter, bandwidth_hz, order)`` of a triad at an output rate of ``rates``: the
        rate's keys, else the triad's own, else the block's."""
        layers = [getattr(self, sensor) or TriadFilter()]
        if rate_hz is not None and self.rates:
            layers.append(getattr(self.rates[rate_hz], sensor) or TriadFilter())
        kind, bw, order = self.filter, self.bandwidth_hz, self.order
        for layer in layers:
            if layer.filter is not None and layer.filter != kind:
                # A layer that switches the filter drops the bandwidth it inherited.
                kind, bw = layer.filter, None
            bw = layer.bandwidth_hz if layer.bandwidth_hz is not None else bw
            order = layer.order or order
        return kind, bw, order

    def decimation(self, rate_hz: float) -> int | None:
        """M, internal samples per output interval at ``rate_hz``, or None when there is none.

        Without ``rates``, odr_hz / rate_hz must be a whole number. With them, a part's rates
        are nominal (the ASM330LHH's 104 Hz is 6667 Hz / 64.1): M is the nearest whole number,
        and the internal rate is M times the output rate.
        """
        if self.rates:
            return max(1, round(self.odr_hz / rate_hz))
        return decimation(self.odr_hz, rate_hz)

    def rate_key(self, rate_hz: float, rel: float = 1e-9) -> float | None:
        """The key of ``rates`` that is ``rate_hz`` (to ``rel``), or None."""
        for r in self.rates or ():
            if abs(r - rate_hz) <= rel * r:
                return r
        return None

    @field_validator("rates", mode="before")
    @classmethod
    def _rate_keys(cls, value):
        # JSON (a dataset's manifest) writes the rates as strings: read "104.0" as 104.
        if not isinstance(value, dict):
            return value
        out = {}
        for key, filters in value.items():
            try:
                out[float(key) if isinstance(key, str) else key] = filters
            except ValueError:
                out[key] = filters  # left for the key's own check to name
        return out

    @model_validator(mode="after")
    def _check(self):
        problems = []
        for rate in self.rates or [None]:
            fs = self.odr_hz if rate is None else self.decimation(rate) * rate
            for sensor in _TRIADS:
                problems += self._triad_problems(sensor, rate, fs)
        if problems:
            unique = list(dict.fromkeys(problems))  # both triads inheriting one bad key
            raise issues(*unique)
        return self

    def _triad_problems(self, sensor: str, rate, fs: float) -> list:
        kind, bw, _ = self.triad(sensor, rate)
        # The key to name: the innermost layer that gives the bandwidth (or should).
        path: tuple = ("bandwidth_hz",)
        own = getattr(self, sensor)
        if own is not None and (own.bandwidth_hz is not None or own.filter is not None):
            path = (sensor, "bandwidth_hz")
        if rate is not None:
            at = getattr(self.rates[rate], sensor)
            if at is not None and (at.bandwidth_hz is not None or at.filter is not None):
                path = ("rates", f"{rate:g}", sensor, "bandwidth_hz")
        where = "" if rate is None else f" (at the output rate {rate:g} Hz)"
        if kind in ("sinc", "none"):
            if bw is None:
                return []
            why = (
                "a sinc (CIC) filter's bandwidth follows from the decimation (about 0.443 of "
                "the output rate for order 1)"
                if kind == "sinc"
                else "filter: none passes the internal samples as they are"
            )
            return [(path, f"{why}{where}; remove bandwidth_hz, or use filter: butterworth")]
        if bw is None:
            return [
                (
                    path,
                    "a butterworth filter needs its -3 dB frequency bandwidth_hz [Hz], below "
                    f"the internal Nyquist frequency odr_hz / 2{where}",
                )
            ]
        if not bw < 0.5 * fs:
            return [
                (
                    path,
                    f"must be below the Nyquist frequency of the internal rate, odr_hz / 2 = "
                    f"{0.5 * fs:g} Hz{where}, got {bw:g} Hz (a digital filter cannot pass "
                    "more than half its sample rate)",
                )
            ]
        return []


def decimation(odr_hz: float, rate_hz: float) -> int | None:
    """M = odr / rate when it is a whole number >= 1 (to 1e-9), else None."""
    m = odr_hz / rate_hz
    n = round(m)
    return int(n) if n >= 1 and abs(m - n) <= 1e-9 * m else None


def sampling_problems(config: SamplingConfig, rate_hz: float) -> list[tuple[tuple, str]]:
    """The settings a run at ``rate_hz`` cannot honour (key paths relative to the block)."""
    if config.rates:
        if config.rate_key(rate_hz) is not None:
            return []
        offered = ", ".join(f"{r:g}" for r in sorted(config.rates))
        return [
            (
                ("rates",),
                f"the part outputs at {offered} Hz and sets its filters by that rate; the IMU "
                f"rate is {rate_hz:g} Hz: imu_rate_hz (and --rate, if given) must be one of them, "
                "or give the chain without rates",
            )
        ]
    if decimation(config.odr_hz, rate_hz) is None:
        return [
            (
                ("odr_hz",),
                f"must be a whole multiple of the IMU rate ({rate_hz:g} Hz): the output is every "
                f"M-th internal sample; got {config.odr_hz:g} Hz ({config.odr_hz / rate_hz:.6g} "
                "times the rate)",
            )
        ]
    return []


class SamplingChain:
    """The streamed chain of one run: both triads' internal samples, filter, decimation.

    Parameters
    ----------
    config : SamplingConfig
    rate_hz : float
        The output rate in true time [Hz]; the internal rate is M times it.
    decimate : int
        M, internal samples per output interval.
    effects : AccelerationEffects or None
        Terms applied to the internal samples before the filter.
    """

    def __init__(self, config: SamplingConfig, rate_hz: float, decimate: int, effects=None):
        self.config, self.M = config, int(decimate)
        self.fs = self.M * float(rate_hz)
        self.effects = effects
        # The entry of the part's rates this run uses; the true rate may differ from its nominal
        # one by the clock's drift (ppm), far less than the rates differ from each other.
        key = config.rate_key(float(rate_hz), 1e-3) if config.rates else None
        if config.rates and key is None:
            raise ValueError(f"the sampling chain has no entry for {rate_hz:g} Hz in its rates")
        # rows 0-2 (f) and 3-5 (w) of the internal samples
        self.filters = [_Filter(*config.triad(s, key), self.fs, self.M) for s in _TRIADS]
        self.y_prev = None  # the last filtered internal sample (6,)

    def _filter(self, x: np.ndarray) -> np.ndarray:
        return np.concatenate([self.filters[0](x[:3]), self.filters[1](x[3:])])

    def window(self, traj, k0: int, k1: int) -> tuple[np.ndarray, np.ndarray]:
        """Rate samples and increments (6, k1 - k0) of output epochs k0 <= k < k1: rows
        f_x, f_y, f_z, w_x, w_y, w_z (and dv, dtheta)."""
        rates = np.empty((6, k1 - k0))
        incs = np.empty((6, k1 - k0))
        step = max(1, _BLOCK_SAMPLES // self.M)
        for a in range(k0, k1, step):
            b = min(a + step, k1)
            j = np.arange(0 if a == 0 else (a - 1) * self.M + 1, (b - 1) * self.M + 1)
            t = j / self.fs
            lat, _, alt = traj.position(t)
            m = traj.motion(t)
            f, w = body_rates(lat, alt, m.v_ned, m.a_ned, m.q, m.w_nb_b, traj.gravity_constant)
            f, w = f.T, w.T
            if self.effects is not None:
                f, w = self.effects.on_samples(f, w)
            fw = np.concatenate([f, w])
            y = self._filter(fw)
            first = a == 0
            rates[:, a - k0 : b - k0] = y[:, :: self.M] if first else y[:, self.M - 1 :: self.M]
            if self.config.increments == "summed":
                # The part's own sum of the M raw samples ending at each output epoch.
                raw = fw[:, 1:] if first else fw
                sums = raw.reshape(6, -1, self.M).sum(axis=2) / self.fs
            else:
                yp = y if first else np.concatenate([self.y_prev[:, None], y], axis=1)
                pairs = 0.5 * (yp[:, :-1] + yp[:, 1:])
                sums = pairs.reshape(6, -1, self.M).sum(axis=2) / self.fs
            if first:
                incs[:, 0] = 0.0  # row 0 has no interval
                incs[:, 1 : b - k0] = sums
            else:
                incs[:, a - k0 : b - k0] = sums
            self.y_prev = y[:, -1].copy()
        return rates, incs

    def delays(self) -> dict[str, tuple[float, float]]:
        """Per triad, the group delay at zero frequency of its rate samples and of its
        increments [output samples]: the rates and integrated increments are the filter's
        own delay; summed increments lead by half an internal sample."""
        return _delays(self.filters, self.M, self.config.increments == "summed")

    def manifest_entry(self) -> dict:
        delays = self.delays()
        return {
            "odr_hz": self.config.odr_hz,
            "internal_rate_hz": self.fs,
            "decimation": self.M,
            "increments": (
                _SUMMED
                if self.config.increments == "summed"
                else "trapezoid of the filtered internal samples"
            ),
            **{
                s: {
                    **f.manifest_entry(),
                    # for the reader: the latency of the slow motion in the output [s]
                    "delay_s": {
                        "rates": delays[s][0] * self.M / self.fs,
                        "increments": delays[s][1] * self.M / self.fs,
                    },
                }
                for s, f in zip(_TRIADS, self.filters, strict=True)
            },
        }


def chain_delays(entry: dict) -> dict[str, tuple[float, float]]:
    """:meth:`SamplingChain.delays` of the chain a dataset's manifest describes (its
    ``physics.sampling`` entry): per triad, the group delay of the rate samples and of the
    increments at zero frequency [output samples]."""
    M, fs = int(entry["decimation"]), float(entry["internal_rate_hz"])
    filters = []
    for sensor in _TRIADS:
        e = entry[sensor]
        bw = e.get("bandwidth_hz") if e["filter"] == "butterworth" else None
        filters.append(_Filter(e["filter"], bw, int(e.get("order", 1)), fs, M))
    return _delays(filters, M, entry.get("increments") == _SUMMED)


def _delays(filters, M: int, summed: bool) -> dict[str, tuple[float, float]]:
    out = {}
    for sensor, f in zip(_TRIADS, filters, strict=True):
        rates = f.delay_samples() / M
        # The raw samples of (t_{k-1}, t_k] are each the midpoint of their internal interval.
        out[sensor] = (rates, -0.5 / M if summed else rates)
    return out


class _Filter:
    """One triad's digital low-pass at the internal rate, its state carried between calls."""

    def __init__(self, kind: str, bandwidth_hz, order: int, fs: float, decimate: int):
        import scipy.signal as ss  # only runs with a sampling chain pay for the import

        self.ss, self.kind, self.order, self.fs, self.M = ss, kind, order, fs, decimate
        self.bandwidth_hz = bandwidth_hz
        if kind == "butterworth":
            self.sos, self.b = ss.butter(order, bandwidth_hz, fs=fs, output="sos"), None
        elif kind == "none":
            self.sos, self.b = None, np.ones(1)
        else:
            box = np.full(decimate, 1.0 / decimate)
            b = box
            for _ in range(order - 1):
                b = np.convolve(b, box)
            self.sos, self.b = None, b
        self.zi = None  # the state after the last internal sample

    def response(self, f_hz) -> np.ndarray:
        """|H(f)| of the filter as applied, at frequencies f [Hz]."""
        w = np.asarray(f_hz, dtype=float)
        if self.sos is not None:
            _, h = self.ss.sosfreqz(self.sos, worN=w, fs=self.fs)
        else:
            _, h = self.ss.freqz(self.b, [1.0], worN=w, fs=self.fs)
        return np.abs(h)

    def delay_samples(self) -> float:
        """The group delay at zero frequency [internal samples]: how far behind its input a
        slowly varying signal comes out.  For H = B(z) / A(z), arg H(e^jw) = -w (sum k b_k /
        sum b_k - sum k a_k / sum a_k) + O(w^3) about w = 0, section by section."""
        if self.kind == "none":
            return 0.0
        if self.sos is None:
            sections = [(self.b, np.ones(1))]
        else:
            sections = [(row[:3], row[3:]) for row in self.sos]
        delay = 0.0
        for b, a in sections:
            delay += np.arange(len(b)) @ b / b.sum() - np.arange(len(a)) @ a / a.sum()
        return float(delay)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.kind == "none":
            return x
        ss = self.ss
        if self.zi is None:  # steady state for the first sample
            if self.sos is not None:
                self.zi = ss.sosfilt_zi(self.sos)[:, None, :] * x[None, :, :1]
            else:
                self.zi = ss.lfilter_zi(self.b, [1.0])[None, :] * x[:, :1]
        if self.sos is not None:
            y, self.zi = ss.sosfilt(self.sos, x, axis=1, zi=self.zi)
        else:
            y, self.zi = ss.lfilter(self.b, [1.0], x, axis=1, zi=self.zi)
        return y

    def manifest_entry(self) -> dict:
        if self.kind == "none":
            return {"filter": "none"}
        entry = {"filter": self.kind, "order": self.order}
        if self.kind == "butterworth":
            entry["bandwidth_hz"] = self.bandwidth_hz
        else:  # the -3 dB point of sinc^order, found on the response
            f = np.linspace(0.0, 0.5 * self.fs / self.M, 2001)[1:]
            entry["bandwidth_hz"] = float(f[np.argmax(self.response(f) < math.sqrt(0.5))])
        return entry
