"""Continuous-time truth: a motion profile becomes position, velocity and attitude on WGS-84.

The motion is described in path variables whose time histories are piecewise polynomials with
analytic derivatives:

* speed ``s(t)`` along the path [m/s],
* heading (track) ``psi(t)`` [rad], clockwise from north,
* flight-path angle ``gamma(t)`` [rad], positive climbing (for a car: the road slope),
* for a static platform, a rotation angle ``theta(t)`` [rad] about a body axis, applied on top of
  the attitude the segment started with; for the classic strapdown test motions (``coning``,
  ``sculling``) the same slot holds the amplitude envelope E(t) in [0, 1], and the piece's
  :class:`_Osc` gives the closed-form oscillation it scales (``docs/motion.md``).

Every transition ramps in and out with a quintic smoothstep S(u) = 10u^3 - 15u^4 + 6u^5, whose
first and second derivatives vanish at both ends: accelerations, rates and the bank of a
coordinated turn (which follows the turn rate) are then C^2, the jerk is bounded and specific
force and angular rate are continuous with a continuous first derivative.  A cubic smoothstep
would do for continuity alone, but it leaves a kink in the pitch and roll rates at every ramp
end, and an IMU interval that straddles a kink limits any integrator to a few 1e-11 rad per
kink; with the quintic the kink moves to a higher derivative, 100x smaller at 100 Hz.

Velocity in NED, attitude and their derivatives are then closed forms at any time.  Position
is the only integral: latitude, longitude and height are integrated from the NED velocity by
Chebyshev spectral collocation on sub-pieces that never straddle a breakpoint (so no step
crosses a kink), with a Picard iteration for the weak dependence of the radii on latitude.
The result is a Chebyshev series per sub-piece, exact to float64 rounding, so any time window
can be evaluated on its own and any set of times gives the same truth.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import chebyshev as _cheb
from numpy.polynomial import polynomial as _poly

from ..core.messages import ProfileError
from ..nav import earth
from ..nav import quaternion as quat
from .kinematics import Motion, PathError, euler_body_rate, euler_rate_derivative
from .segments import ALT_RANGE_M, LAT_LIMIT_DEG, MAX_DURATION_S, MIN_DURATION_S
from .waypoints import fly_waypoints, leg_horizontal

#: Polynomial coefficients kept per piece (degree 6 at most: the integral of a smoothstep rate).
_K = 7
#: Chebyshev collocation points per position sub-piece.
_N_CHEB = 20
#: Longest position sub-piece [s].
_SUB_PIECE_S = 5.0


def _smoothstep(r):
    """Coefficients (ascending, in tau) of S(tau / r), S(u) = 10u^3 - 15u^4 + 6u^5."""
    return np.array([0.0, 0.0, 0.0, 10.0 / r**3, -15.0 / r**4, 6.0 / r**5])


def _smoothstep_integral(r):
    """Coefficients of int_0^tau S(u / r) du = r (5/2 u^4 - 3 u^5 + u^6), u = tau / r."""
    return np.array([0.0, 0.0, 0.0, 0.0, 2.5 / r**3, -3.0 / r**4, 1.0 / r**5])


def _pad(c):
    out = np.zeros(_K)
    c = np.trim_zeros(np.asarray(c, dtype=float), "b")
    out[: len(c)] = c
    return out


def _rate_profile(x0, peak_rate, ramp, hold):
    """Pieces (duration, coefficients) for x whose rate ramps 0 -> peak -> 0.

    The rate follows a smoothstep up over ``ramp``, stays at ``peak_rate`` for ``hold`` and
    ramps down over ``ramp``; x changes by peak_rate * (hold + ramp) in all.
    """
    si = _smoothstep_integral(ramp)
    pieces = [(ramp, _poly.polyadd([x0], peak_rate * si))]
    x1 = x0 + 0.5 * peak_rate * ramp
    if hold > 0.0:
        pieces.append((hold, np.array([x1, peak_rate])))
        x1 = x1 + peak_rate * hold
    pieces.append((ramp, _poly.polyadd([x1], peak_rate * _poly.polysub([0.0, 1.0], si))))
    return pieces


def _ramp_and_hold(total_change, rate, ramp, duration):
    """Peak rate, ramp and hold times of a rate profile.

    Either the peak ``rate`` (magnitude) or the total ``duration`` is given.  A change too small
    to reach the requested rate within the ramps keeps the ramps and lowers the peak to
    change / ramp: shortening the ramps instead would raise the jerk without bound as the
    change shrinks.  A validated profile's ``duration`` holds two ramps (an explicit ramp that
    does not fit is refused, a default one is filled in at most half the duration); the branch
    that shortens them is kept for profiles built around the validation.
    """
    sign = 1.0 if total_change >= 0.0 else -1.0
    change = abs(total_change)
    if rate is not None:
        if change / rate >= ramp:
            return sign * rate, ramp, change / rate - ramp
        return sign * change / ramp, ramp, 0.0
    if duration >= 2.0 * ramp:
        return sign * change / (duration - ramp), ramp, duration - 2.0 * ramp
    return sign * change / (0.5 * duration), 0.5 * duration, 0.0


_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)


def _integrate_poly_fn(fn, duration):
    """Gauss-Legendre integral over [0, duration] of fn(tau) (fn smooth on the piece)."""
    tau = 0.5 * duration * (_GL_X + 1.0)
    return 0.5 * duration * float(np.dot(_GL_W, fn(tau)))


@dataclass(frozen=True, eq=False)
class _Osc:
    """A closed-form oscillation on a static piece, scaled by the envelope E in ``theta``.

    kind 1 (coning): cone axis e3, tilt alpha = amp * E about u = e1 cos(phi) + e2 sin(phi).
    kind 2 (sculling): angle amp * E * sin(phi) about e3 and displacement -lin * E * sin(phi)
    along the NED direction ``d_ned``.  phi = phase0 + omega * tau on the piece.
    """

    kind: int
    omega: float
    phase0: float
    amp: float
    lin: float
    frame: np.ndarray  # rows e1, e2, e3 (body frame, right-handed)
    d_ned: np.ndarray


_NO_OSC = _Osc(0, 0.0, 0.0, 0.0, 0.0, np.eye(3), np.zeros(3))


@dataclass
class _Piece:
    duration: float
    s: np.ndarray
    psi: np.ndarray
    gam: np.ndarray
    theta: np.ndarray
    axis: np.ndarray
    q0: np.ndarray
    osc: _Osc = _NO_OSC


def _shift(c, tau0):
    """Coefficients (ascending) of p(tau0 + x) for p with coefficients c."""
    return _poly.Polynomial(c)(_poly.Polynomial([tau0, 1.0])).coef


def _perpendicular_frame(axis):
    """Right-handed body frame (e1, e2, e3 = axis) as rows; e1 = x (or y) made perpendicular."""
    e3 = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    ref = np.array([1.0, 0.0, 0.0]) if abs(e3[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - np.dot(ref, e3) * e3
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(e3, e1), e3])


class _Builder:
    """Walks the segments, keeping the state at every boundary, and emits polynomial pieces."""

    def __init__(self, profile):
        ini = profile.initial
        self.vehicle = profile.vehicle
        self.s = float(ini.speed_mps)
        self.psi = math.radians(ini.heading_deg)
        if self.vehicle == "static":
            self.gam = 0.0
            self.q = quat.from_euler(
                self.psi, math.radians(ini.pitch_deg), math.radians(ini.roll_deg)
            )
        else:
            self.gam = math.radians(ini.pitch_deg)
            self.q = np.array([1.0, 0.0, 0.0, 0.0])
        self.h = float(ini.alt_m)
        self.rate_hz = float(profile.imu_rate_hz)
        self.lat0, self.lon0 = math.radians(ini.lat_deg), math.radians(ini.lon_deg)
        # North and east of the start [m] in its tangent plane, for waypoints legs.
        self.ne = np.zeros(2)
        self.waypoint_misses: dict[str, list[float]] = {}
        self.waypoint_arrivals: dict[str, list[float]] = {}
        self.pieces: list[_Piece] = []
        self.segment_starts: list[float] = []
        self.t = 0.0

    def span(self, path, seconds, what):
        """Refuse a derived time span (``what`` takes ``seconds``) that the run cannot fly.

        Given durations and ramps are bounded by the validation; the time of a straight segment
        by distance, of a rate profile at a given rate or of a climb to an altitude follows from
        other keys and the state, so it is checked here, naming the key it comes from.
        """
        if not (math.isfinite(seconds) and seconds <= MAX_DURATION_S):
            raise PathError(
                path,
                f"{what} would take {seconds:.6g} s; a segment lasts at most "
                f"{MAX_DURATION_S:.0f} s (10 days, the longest run)",
            )
        if seconds < MIN_DURATION_S:
            raise PathError(
                path,
                f"{what} takes {seconds:.6g} s; a segment must last at least "
                f"{MIN_DURATION_S:g} s (a shorter one does not advance the clock of the run)",
            )

    def emit(self, duration, s=None, psi=None, gam=None, theta=None, axis=None, osc=_NO_OSC):
        piece = _Piece(
            duration=float(duration),
            s=_pad([self.s] if s is None else s),
            psi=_pad([self.psi] if psi is None else psi),
            gam=_pad([self.gam] if gam is None else gam),
            theta=_pad([0.0] if theta is None else theta),
            axis=np.array([0.0, 0.0, 1.0]) if axis is None else np.asarray(axis, float),
            q0=self.q.copy(),
            osc=osc,
        )
        if self.t + duration == self.t:
            # A piece that does not advance the time in float64 (the constant-rate part of a
            # ramp profile can come out a few ulp long) would be a zero-length piece between two
            # equal breakpoints; its change is below rounding, so it is left out.
            return
        self.pieces.append(piece)
        # Height is a pure quadrature of s sin(gamma): track it for climbs to an altitude.
        self.h += _integrate_poly_fn(
            lambda tau: _poly.polyval(tau, piece.s) * np.sin(_poly.polyval(tau, piece.gam)),
            duration,
        )
        if self.vehicle != "static":
            self.ne = self.ne + leg_horizontal(piece)
        self.s = float(_poly.polyval(duration, piece.s))
        self.psi = float(_poly.polyval(duration, piece.psi))
        self.gam = float(_poly.polyval(duration, piece.gam))
        self.t += duration

    # -- segment kinds -------------------------------------------------------------------------
    def hold(self, seg, path):
        if self.s != 0.0:
            raise PathError(
                path,
                f"the vehicle moves at {self.s:.6g} m/s when this hold starts; a hold is "
                "stationary and needs speed 0: put 'accelerate: {to_speed_mps: 0, ...}' before it",
            )
        self.emit(seg.duration_s)

    def straight(self, seg, path):
        if self.s <= 0.0:
            raise PathError(
                path,
                "the vehicle is stopped when this straight segment starts; straight needs "
                "speed > 0: put an accelerate segment before it, or use hold",
            )
        if seg.duration_s is not None:
            duration = seg.duration_s
        else:
            duration = seg.distance_m / self.s
            self.span(
                path + ".distance_m",
                duration,
                f"at {self.s:.6g} m/s, {seg.distance_m:.6g} m",
            )
        self.emit(duration)

    def accelerate(self, seg, path):
        change = seg.to_speed_mps - self.s
        if change == 0.0:
            raise PathError(
                path + ".to_speed_mps",
                f"the vehicle already moves at {self.s:.6g} m/s; to_speed_mps must differ "
                "from the speed at the start of the segment",
            )
        if seg.accel_mps2 is not None:
            self.span(
                path + ".accel_mps2",
                abs(change) / seg.accel_mps2,
                f"changing the speed by {abs(change):.6g} m/s at {seg.accel_mps2:.6g} m/s^2",
            )
        peak, ramp, hold = _ramp_and_hold(change, seg.accel_mps2, seg.ramp_s, seg.duration_s)
        for duration, c in _rate_profile(self.s, peak, ramp, hold):
            self.emit(duration, s=c)
        self.s = float(seg.to_speed_mps)  # exact, whatever the rounding of the ramps

    def turn(self, seg, path):
        if self.s <= 0.0:
            raise PathError(
                path,
                "the vehicle is stopped when this turn starts (speed 0 m/s); a turn needs "
                "speed > 0: put an accelerate segment before it",
            )
        rate = None
        change = math.radians(seg.angle_deg)
        if seg.rate_dps is not None:
            rate = math.radians(seg.rate_dps)
            key, what = "rate_dps", f"turning {seg.angle_deg:.6g} deg at {seg.rate_dps:.6g} deg/s"
        elif seg.radius_m is not None:
            rate = self.s / seg.radius_m
            key = "radius_m"
            what = f"turning {seg.angle_deg:.6g} deg on a radius of {seg.radius_m:.6g} m at "
            what += f"{self.s:.6g} m/s"
        if rate is not None:
            self.span(f"{path}.{key}", abs(change) / rate if rate > 0 else math.inf, what)
        peak, ramp, hold = _ramp_and_hold(change, rate, seg.ramp_s, seg.duration_s)
        psi_end = self.psi + change
        for duration, c in _rate_profile(self.psi, peak, ramp, hold):
            self.emit(duration, psi=c)
        self.psi = psi_end

    def climb(self, seg, path):
        if self.s <= 0.0:
            raise PathError(
                path,
                "the vehicle is stopped when this climb starts; a climb needs speed > 0: put "
                "an accelerate segment before it",
            )
        s = self.s
        if seg.rate_mps is not None:
            if abs(seg.rate_mps) >= s:
                raise PathError(
                    path + ".rate_mps",
                    f"a vertical rate of {abs(seg.rate_mps):.6g} m/s is not possible at a speed "
                    f"of {s:.6g} m/s; it must be below the speed",
                )
            gam1 = math.asin(seg.rate_mps / s)
        else:
            gam1 = math.radians(seg.angle_deg)
        ramp = seg.ramp_s
        g0 = self.gam

        def ramps_rise(g1, r):
            up = r * s * _integrate_poly_fn(lambda u: np.sin(g0 + (g1 - g0) * _ss(u)), 1.0)
            down = r * s * _integrate_poly_fn(lambda u: np.sin(g1 * (1.0 - _ss(u))), 1.0)
            return up + down

        if seg.to_alt_m is not None:
            dh = seg.to_alt_m - self.h
            if dh == 0.0:
                raise PathError(
                    path + ".to_alt_m",
                    f"the vehicle is already at {self.h:.6g} m; to_alt_m must differ from the "
                    "altitude at the start of the climb",
                )
            gam1 = math.copysign(abs(gam1), dh)
            climb_rate = s * abs(math.sin(gam1))
            self.span(
                path + (".rate_mps" if seg.rate_mps is not None else ".angle_deg"),
                abs(dh) / climb_rate if climb_rate > 0 else math.inf,
                f"climbing {abs(dh):.6g} m at {climb_rate:.6g} m/s",
            )
            hold = (dh - ramps_rise(gam1, ramp)) / (s * math.sin(gam1))
            if hold < 0.0:
                # The ramps alone would overshoot: keep them and climb at a shallower angle.
                lo, hi = 0.0, gam1
                for _ in range(200):
                    mid = 0.5 * (lo + hi)
                    if (ramps_rise(mid, ramp) - dh) * math.copysign(1.0, dh) > 0.0:
                        hi = mid
                    else:
                        lo = mid
                gam1, hold = 0.5 * (lo + hi), 0.0
        else:
            duration = seg.duration_s
            if duration < 2.0 * ramp:
                ramp = 0.5 * duration
            hold = duration - 2.0 * ramp
        self.emit(ramp, gam=_poly.polyadd([g0], (gam1 - g0) * _smoothstep(ramp)))
        if hold > 0.0:
            self.emit(hold, gam=[gam1])
        self.emit(ramp, gam=_poly.polyadd([gam1], -gam1 * _smoothstep(ramp)))
        self.gam = 0.0

    def rotate(self, seg, path):
        axis = np.asarray(seg.axis_vector, dtype=float)
        axis = axis / np.linalg.norm(axis)
        rate = math.radians(seg.rate_dps) if seg.rate_dps is not None else None
        change = math.radians(seg.angle_deg)
        if rate is not None:
            self.span(
                path + ".rate_dps",
                abs(change) / rate if rate > 0 else math.inf,
                f"rotating {seg.angle_deg:.6g} deg at {seg.rate_dps:.6g} deg/s",
            )
        peak, ramp, hold = _ramp_and_hold(change, rate, seg.ramp_s, seg.duration_s)
        for duration, c in _rate_profile(0.0, peak, ramp, hold):
            self.emit(duration, theta=c, axis=axis)
        self.q = quat.normalize(quat.multiply(self.q, quat.from_axis_angle(axis, change)))

    def waypoints(self, seg, path):
        misses, arrivals = fly_waypoints(self, seg, path, self.lat0, self.lon0)
        self.waypoint_misses[path] = misses
        self.waypoint_arrivals[path] = arrivals

    def spin(self, seg, path):
        axis = np.asarray(seg.axis_vector, dtype=float)
        axis = axis / np.linalg.norm(axis)
        rate = math.radians(seg.rate_dps)
        ramp = seg.ramp_s
        hold = seg.duration_s - 2.0 * ramp
        for duration, c in _rate_profile(0.0, rate, ramp, hold):
            self.emit(duration, theta=c, axis=axis)
        change = rate * (hold + ramp)
        self.q = quat.normalize(quat.multiply(self.q, quat.from_axis_angle(axis, change)))

    def _oscillation(self, seg, path, kind, amp, lin, d_ned):
        """Emit an oscillation at seg.frequency_hz under a smoothstep envelope 0 -> 1 -> 0.

        Pieces last at most a quarter period: the ideal IMU's quadrature picks its points from
        the shortest piece (:mod:`imusim.nav.inverse`), so the pieces carry the oscillation's time
        scale to it, and Chebyshev position sub-pieces resolve the cycle.
        """
        f = seg.frequency_hz
        if f > 0.25 * self.rate_hz:
            raise PathError(
                path + ".frequency_hz",
                f"{f:.6g} Hz is above a quarter of the IMU rate ({self.rate_hz:.6g} Hz): a "
                "strapdown algorithm needs at least 4 samples per cycle",
            )
        omega = 2.0 * math.pi * f
        ramp = seg.ramp_s
        hold = seg.duration_s - 2.0 * ramp
        envelope = [(ramp, _smoothstep(ramp))]
        if hold > 0.0:
            envelope.append((hold, np.array([1.0])))
        envelope.append((ramp, _poly.polysub([1.0], _smoothstep(ramp))))
        frame = _perpendicular_frame(seg.axis_vector)
        quarter = 0.25 / f
        offset = 0.0  # time since the segment started [s]
        for length, c in envelope:
            m = max(1, math.ceil(length / quarter - 1e-9))
            edges = np.linspace(0.0, length, m + 1)
            for a, b in zip(edges[:-1], edges[1:], strict=True):
                phase0 = math.fmod(omega * (offset + a), 2.0 * math.pi)
                osc = _Osc(kind, omega, phase0, amp, lin, frame, d_ned)
                self.emit(b - a, theta=_shift(c, a), axis=frame[2], osc=osc)
            offset += length

    def coning(self, seg, path):
        self._oscillation(seg, path, 1, math.radians(seg.half_angle_deg), 0.0, np.zeros(3))

    def sculling(self, seg, path):
        omega = 2.0 * math.pi * seg.frequency_hz
        # The linear oscillation runs along the body's linear_axis at the start, fixed in NED.
        d_ned = quat.rotate(self.q[None, :], np.asarray(seg.linear_vector, float)[None, :])[0]
        lin = seg.accel_amplitude_mps2 / omega**2  # displacement amplitude [m]
        self._oscillation(seg, path, 2, math.radians(seg.angle_amplitude_deg), lin, d_ned)


def _ss(u):
    return u**3 * (10.0 + u * (6.0 * u - 15.0))


class _PiecewisePoly:
    """Piecewise polynomials on shared breakpoints; coefficients ascending in local time."""

    def __init__(self, coeffs):
        self.c = [np.ascontiguousarray(coeffs[:, k]) for k in range(coeffs.shape[1])]
        d = [coeffs]
        # Up to the third derivative: the angular acceleration of a coordinated turn's bank
        # needs the third derivative of the heading (Trajectory.angular_acceleration).
        for _ in range(3):
            prev = d[-1]
            d.append(prev[:, 1:] * np.arange(1, prev.shape[1]))
        self._d = [[np.ascontiguousarray(x[:, k]) for k in range(x.shape[1])] for x in d]
        self.degree = max(
            (k for k in range(coeffs.shape[1]) if np.any(coeffs[:, k] != 0.0)), default=0
        )

    def __call__(self, idx, tau, nu=0, runs=None):
        """The nu-th derivative at local times tau of pieces idx; ``runs`` from :func:`_runs`."""
        c = self._d[nu][: max(self.degree + 1 - nu, 0)]
        if not c:
            return np.zeros_like(tau)
        if runs is None:
            y = c[-1][idx]
            for ck in reversed(c[:-1]):
                y = y * tau + ck[idx]
            return y
        # The coefficients of each run's piece as scalars: the same operations on the same
        # numbers as the gathered recurrence above, without gathering them for every sample.
        out = np.empty_like(tau)
        for a, b, piece in runs:
            y = out[a:b]
            y[:] = c[-1][piece]
            for ck in reversed(c[:-1]):
                y *= tau[a:b]
                y += ck[piece]
        return out


def _runs(idx, most=16):
    """``[(a, b, i), ...]``: idx[a:b] == i, for at most ``most`` runs, else None.

    Times in order fall in few pieces: per run, the piece's coefficients are scalars.
    """
    cuts = np.flatnonzero(idx[1:] != idx[:-1]) + 1
    if not 0 < len(idx) or cuts.size >= most:
        return None
    edges = [0, *cuts.tolist(), len(idx)]
    return [(a, b, int(idx[a])) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def _path_velocity(s, cg, sg, cp, sp):
    """NED velocity of speed s along heading psi and flight-path angle gamma (their cos, sin)."""
    scg = s * cg
    v = np.empty(np.shape(s) + (3,))
    v[..., 0] = scg * cp
    v[..., 1] = scg * sp
    v[..., 2] = -s * sg
    return v


def _clenshaw(coef, x, idx=None):
    """Chebyshev series sum_k coef[k] T_k(x) by Clenshaw's recurrence, shape (3, n).

    ``coef`` is (K, 3) for one sub-piece, or (K, 3, P) with ``idx`` the sub-piece of each x.
    Component-major, so that every step runs along contiguous rows of samples.
    """

    def ck(k):
        return coef[k][:, None] if idx is None else coef[k][:, idx]

    b1 = np.broadcast_to(ck(-1), (3, x.shape[0])).copy()
    b2 = np.zeros_like(b1)
    x2 = 2.0 * x
    tmp = np.empty_like(b1)
    for k in range(coef.shape[0] - 2, 0, -1):
        np.multiply(x2, b1, out=tmp)
        tmp -= b2
        tmp += ck(k)
        b1, b2, tmp = tmp, b1, b2
    out = x * b1
    out -= b2
    out += ck(0)
    return out


class Trajectory:
    """A flown profile: continuous truth that can be evaluated at any times.

    Build it with :func:`build_trajectory`.  All methods are pure functions of time: the state
    at every segment boundary is kept, so a window [t0, t1) evaluates on its own and a chunked
    run gives the same numbers as a single call.
    """

    def __init__(self, profile, builder: _Builder):
        self.vehicle = profile.vehicle
        self.gravity_constant = profile.constant_gravity_mps2
        ini = profile.initial
        self.lat0 = math.radians(ini.lat_deg)
        self.lon0 = math.radians(ini.lon_deg)
        self.alt0 = float(ini.alt_m)
        pieces = builder.pieces
        durations = np.array([p.duration for p in pieces])
        self.breakpoints = np.concatenate([[0.0], np.cumsum(durations)])
        self.duration = float(self.breakpoints[-1])
        self._s = _PiecewisePoly(np.array([p.s for p in pieces]))
        self._psi = _PiecewisePoly(np.array([p.psi for p in pieces]))
        self._gam = _PiecewisePoly(np.array([p.gam for p in pieces]))
        self._theta = _PiecewisePoly(np.array([p.theta for p in pieces]))
        self._axis = np.array([p.axis for p in pieces])
        self._q0 = np.array([p.q0 for p in pieces])
        self._susp = None
        susp = getattr(profile, "suspension", None)
        if susp is not None and self.vehicle == "car":
            from .suspension import SecondOrder, suspension_inputs

            lat, lon = suspension_inputs([p.s for p in pieces], [p.psi for p in pieces])
            omega = 2.0 * math.pi * susp.frequency_hz
            self._susp = (
                SecondOrder(
                    durations, lat, -math.radians(susp.roll_deg_per_mps2), omega, susp.damping
                ),
                SecondOrder(
                    durations, lon, math.radians(susp.pitch_deg_per_mps2), omega, susp.damping
                ),
            )
        self._osc_kind = np.array([p.osc.kind for p in pieces], dtype=int)
        self._has_osc = bool(np.any(self._osc_kind))
        if self._has_osc:
            self._osc_omega = np.array([p.osc.omega for p in pieces])
            self._osc_phase0 = np.array([p.osc.phase0 for p in pieces])
            self._osc_amp = np.array([p.osc.amp for p in pieces])
            self._osc_lin = np.array([p.osc.lin for p in pieces])
            self._osc_frame = np.array([p.osc.frame for p in pieces])
            self._osc_d = np.array([p.osc.d_ned for p in pieces])
        self._build_position()

    # -- path variables -----------------------------------------------------------------------
    def _locate(self, t):
        t = np.asarray(t, dtype=float)
        idx = np.searchsorted(self.breakpoints, t, side="right") - 1
        np.clip(idx, 0, len(self.breakpoints) - 2, out=idx)
        return idx, t - self.breakpoints[idx]

    def velocity(self, t):
        """NED velocity [m/s], shape (n, 3); cheaper than :meth:`motion`."""
        idx, tau = self._locate(t)
        if self.vehicle == "static":
            v = np.zeros(np.shape(t) + (3,))
            if self._has_osc:
                sel = self._osc_kind[idx] == 2
                if np.any(sel):
                    v[sel] = self._sculling_translation(idx[sel], tau[sel])[0]
            return v
        gam, psi = self._gam(idx, tau), self._psi(idx, tau)
        return _path_velocity(self._s(idx, tau), np.cos(gam), np.sin(gam), np.cos(psi), np.sin(psi))

    def motion(self, t) -> Motion:
        """Velocity, its derivative, attitude and body rate relative to NED at times t [s]."""
        idx, tau = self._locate(t)
        if self.vehicle == "static":
            theta = self._theta(idx, tau)
            axis = self._axis[idx]
            q = quat.multiply(self._q0[idx], quat.from_axis_angle(axis, theta))
            w = axis * self._theta(idx, tau, 1)[:, None]
            zero = np.zeros_like(w)
            if self._has_osc:
                v, a = zero, zero.copy()
                self._oscillate(idx, tau, theta, q, w, v, a)
                yaw, pitch, roll = quat.to_euler(q)
                return Motion(v, a, q, w, yaw, pitch, roll)
            yaw, pitch, roll = quat.to_euler(q)
            return Motion(zero, zero.copy(), q, w, yaw, pitch, roll)

        runs = _runs(idx)
        s, sd = self._s(idx, tau, 0, runs), self._s(idx, tau, 1, runs)
        psi, psid = self._psi(idx, tau, 0, runs), self._psi(idx, tau, 1, runs)
        gam, gamd = self._gam(idx, tau, 0, runs), self._gam(idx, tau, 1, runs)
        cg, sg = np.cos(gam), np.sin(gam)
        cp, sp = np.cos(psi), np.sin(psi)
        v = _path_velocity(s, cg, sg, cp, sp)
        # The derivative of v, with the products it shares computed once (each term is
        # evaluated as written, left to right: the same numbers as without sharing).
        sdcg, sgam, spsi = sd * cg, s * gamd, s * psid
        sgamsg, spsicg = sgam * sg, spsi * cg
        a = np.empty_like(v)
        a[:, 0] = sdcg * cp - sgamsg * cp - spsicg * sp
        a[:, 1] = sdcg * sp - sgamsg * sp + spsicg * cp
        a[:, 2] = -sd * sg - sgam * cg
        if self.vehicle == "aircraft":
            # Coordinated turn: the lift tilts to supply the centripetal force.
            psidd = self._psi(idx, tau, 2, runs)
            k = spsi / earth.G0
            roll = np.arctan(k)
            rolld = (sd * psid + s * psidd) / earth.G0 / (1.0 + k * k)
            cr, sr = np.cos(roll), np.sin(roll)
        else:
            roll = np.zeros_like(s)
            # A level body: cos 0 and sin 0 as numbers, exactly what the arrays would hold.
            rolld, cr, sr = 0.0, 1.0, 0.0
        if self._susp is not None:
            return self._suspended(idx, tau, v, a, psi, psid, gam, gamd)
        pitch = gam
        w = euler_body_rate(psid, gamd, rolld, cg, sg, cr, sr)
        q = quat.from_euler(psi, pitch, roll if self.vehicle == "aircraft" else 0.0)
        return Motion(v, a, q, w, quat.wrap_pi(psi), pitch, roll)

    def _suspended(self, idx, tau, v, a, psi, psid, gam, gamd):
        """A car's motion with body roll and pitch on the suspension (imusim.motion.suspension)."""
        sr_, sp_ = self._susp
        roll, rolld = sr_(idx, tau), sr_(idx, tau, 1)
        pitch, pitchd = gam + sp_(idx, tau), gamd + sp_(idx, tau, 1)
        cr, sr = np.cos(roll), np.sin(roll)
        cp, sp = np.cos(pitch), np.sin(pitch)
        w = euler_body_rate(psid, pitchd, rolld, cp, sp, cr, sr)
        q = quat.from_euler(psi, pitch, roll)
        return Motion(v, a, q, w, quat.wrap_pi(psi), pitch, roll)

    def angular_acceleration(self, t):
        """Angular acceleration d w_nb^b / dt of the body relative to NED, in body axes.

        The derivative of :meth:`motion`'s ``w_nb_b``, in closed form from the same path
        variables (one derivative higher), so that a body-axis displacement riding on this
        attitude (:mod:`imusim.motion.vibration`) has an exact second derivative.  Only vibration
        asks
        for it: :meth:`motion` does not compute it.

        Parameters
        ----------
        t : ndarray (n,)
            Times [s].

        Returns
        -------
        ndarray (n, 3)
            d w_nb^b / dt [rad/s^2]: the derivative of the body-axis components.
        """
        idx, tau = self._locate(t)
        if self.vehicle == "static":
            dw = self._axis[idx] * self._theta(idx, tau, 2)[:, None]
            if self._has_osc:
                self._oscillation_acceleration(idx, tau, dw)
            return dw
        psid, psidd = self._psi(idx, tau, 1), self._psi(idx, tau, 2)
        gam, gamd, gamdd = (self._gam(idx, tau, nu) for nu in range(3))
        if self._susp is not None:
            sr_, sp_ = self._susp
            roll, rolld, rolldd = (sr_(idx, tau, nu) for nu in range(3))
            pitch, pitchd, pitchdd = (
                g + sp_(idx, tau, nu) for nu, g in enumerate((gam, gamd, gamdd))
            )
            return euler_rate_derivative(psid, psidd, pitch, pitchd, pitchdd, roll, rolld, rolldd)
        if self.vehicle == "aircraft":
            # roll = atan(k), k = s psi' / g: differentiated twice by the chain rule.
            s, sd, sdd = (self._s(idx, tau, nu) for nu in range(3))
            psiddd = self._psi(idx, tau, 3)
            k = s * psid / earth.G0
            kd = (sd * psid + s * psidd) / earth.G0
            kdd = (sdd * psid + 2.0 * sd * psidd + s * psiddd) / earth.G0
            den = 1.0 + k * k
            roll = np.arctan(k)
            rolld = kd / den
            rolldd = kdd / den - 2.0 * k * kd * kd / (den * den)
        else:
            roll = np.zeros_like(psid)
            rolld = rolldd = roll
        return euler_rate_derivative(psid, psidd, gam, gamd, gamdd, roll, rolld, rolldd)

    def _oscillation_acceleration(self, idx, tau, dw):
        """Overwrite dw in place on the coning and sculling pieces: d/dt of _oscillate's w."""
        kind = self._osc_kind[idx]
        for k in (1, 2):
            sel = np.nonzero(kind == k)[0]
            if sel.size == 0:
                continue
            i, tt = idx[sel], tau[sel]
            e, ed, edd = (self._theta(i, tt, nu) for nu in range(3))
            om = self._osc_omega[i][:, None]
            phi = self._phase(i, tt)
            c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
            fr = self._osc_frame[i]
            e1, e2, e3 = fr[:, 0], fr[:, 1], fr[:, 2]
            amp = self._osc_amp[i][:, None]
            if k == 1:
                # u' = Omega u_perp, u_perp' = -Omega u, alpha = amp E: differentiating
                # w = alpha' u + sin(alpha) Omega u_perp - (1 - cos alpha) Omega e3.
                alpha, alphad, alphadd = amp * e[:, None], amp * ed[:, None], amp * edd[:, None]
                u = e1 * c + e2 * s
                up = -e1 * s + e2 * c
                sa = np.sin(alpha)
                dw[sel] = (
                    (alphadd - sa * om * om) * u
                    + alphad * om * (1.0 + np.cos(alpha)) * up
                    - sa * alphad * om * e3
                )
            else:
                thetadd = amp[:, 0] * (
                    edd * s[:, 0] + 2.0 * ed * om[:, 0] * c[:, 0] - e * om[:, 0] ** 2 * s[:, 0]
                )
                dw[sel] = e3 * thetadd[:, None]

    # -- classic strapdown test motions (static platform) ---------------------------------------
    def _phase(self, i, tau):
        return self._osc_phase0[i] + self._osc_omega[i] * tau

    def _sculling_translation(self, i, tau):
        """NED velocity [m/s] and its derivative [m/s^2] of the sculling displacement.

        x = -X E sin(phi) along d_ned, so that during the hold (E = 1) the acceleration is
        X omega^2 sin(phi): in phase with the angle Theta sin(phi).
        """
        E, Ed, Edd = (self._theta(i, tau, nu) for nu in range(3))
        om = self._osc_omega[i]
        phi = self._phase(i, tau)
        c, s = np.cos(phi), np.sin(phi)
        X = self._osc_lin[i]
        xd = -X * (Ed * s + E * om * c)
        xdd = -X * (Edd * s + 2.0 * Ed * om * c - E * om * om * s)
        d = self._osc_d[i]
        return d * xd[:, None], d * xdd[:, None]

    def _oscillate(self, idx, tau, E, q, w, v, a):
        """Overwrite q, w (and v, a for sculling) in place on the oscillation pieces."""
        kind = self._osc_kind[idx]
        for k in (1, 2):
            sel = np.nonzero(kind == k)[0]
            if sel.size == 0:
                continue
            i, tt, e = idx[sel], tau[sel], E[sel]
            ed = self._theta(i, tt, 1)
            om = self._osc_omega[i][:, None]
            phi = self._phase(i, tt)
            c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
            fr = self._osc_frame[i]
            e1, e2, e3 = fr[:, 0], fr[:, 1], fr[:, 2]
            amp = self._osc_amp[i]
            if k == 1:
                # Q = [cos(alpha/2), sin(alpha/2) u], u = e1 cos(phi) + e2 sin(phi): then
                # w = alpha' u + sin(alpha) phi' u_perp - (1 - cos alpha) phi' e3 exactly
                # (2 Q* dQ/dt), u_perp = -e1 sin(phi) + e2 cos(phi), u x u_perp = e3.
                alpha = (amp * e)[:, None]
                alphad = (amp * ed)[:, None]
                u = e1 * c + e2 * s
                up = -e1 * s + e2 * c
                half = 0.5 * alpha
                Q = np.concatenate([np.cos(half), np.sin(half) * u], axis=1)
                # 1 - cos(alpha) as 2 sin^2(alpha/2): no cancellation at small angles.
                w[sel] = alphad * u + np.sin(alpha) * om * up - 2.0 * np.sin(half) ** 2 * om * e3
            else:
                theta = amp * e * s[:, 0]
                thetad = amp * (ed * s[:, 0] + e * om[:, 0] * c[:, 0])
                Q = quat.from_axis_angle(e3, theta)
                w[sel] = e3 * thetad[:, None]
                v[sel], a[sel] = self._sculling_translation(i, tt)
            q[sel] = quat.multiply(self._q0[i], Q)

    # -- position -----------------------------------------------------------------------------
    def _build_position(self):
        n = _N_CHEB
        x = -np.cos(np.pi * np.arange(n) / (n - 1))  # Chebyshev-Lobatto points on [-1, 1]
        V = _cheb.chebvander(x, n - 1)
        V_inv = np.linalg.inv(V)
        eye = np.eye(n)
        int_vals = np.stack(
            [_cheb.chebval(x, _cheb.chebint(eye[k], lbnd=-1.0)) for k in range(n)], axis=1
        )
        Q = int_vals @ V_inv  # integral from -1 to x_i of the interpolant of nodal values

        starts, lengths = [], []
        for a, b in zip(self.breakpoints[:-1], self.breakpoints[1:], strict=True):
            m = max(1, math.ceil((b - a) / _SUB_PIECE_S))
            edges = np.linspace(a, b, m + 1)
            edges[-1] = b
            starts.append(edges[:-1])
            lengths.append(np.diff(edges))
        t0 = np.concatenate(starts)
        L = np.concatenate(lengths)
        tn = t0[:, None] + 0.5 * L[:, None] * (x[None, :] + 1.0)
        v = self.velocity(tn.ravel()).reshape(tn.shape + (3,))

        def integrate(rate, start_value):
            inc = 0.5 * L[:, None] * (rate @ Q.T)
            totals = inc[:, -1]
            first = start_value + np.concatenate([[0.0], np.cumsum(totals)[:-1]])
            return first[:, None] + inc

        alt = integrate(-v[..., 2], self.alt0)
        lat = np.full(tn.shape, self.lat0)
        for _ in range(12):
            R_M, _ = earth.radii(lat)
            new = integrate(v[..., 0] / (R_M + alt), self.lat0)
            done = np.max(np.abs(new - lat)) <= 1e-15
            lat = new
            if done:
                break
        _, R_N = earth.radii(lat)
        lon = integrate(v[..., 1] / ((R_N + alt) * np.cos(lat)), self.lon0)

        # Extremes per sub-piece, for the range checks of build_trajectory.
        self._pos_lat_absmax = np.max(np.abs(lat), axis=1)
        self._pos_alt_min = np.min(alt, axis=1)
        self._pos_alt_max = np.max(alt, axis=1)
        values = np.stack([lat, lon, alt], axis=-1)  # (P, n, 3)
        coef = np.einsum("kj,pjc->kpc", V_inv, values).transpose(0, 2, 1)  # (n, 3, P)
        self._pos_t0 = t0
        self._pos_L = L
        self._pos_breaks = np.concatenate([t0, [self.duration]])
        self._pos_coef = np.ascontiguousarray(coef)

    def position(self, t):
        """Geodetic latitude, longitude [rad] and ellipsoidal height [m] at times t [s]."""
        t = np.asarray(t, dtype=float)
        idx = np.searchsorted(self._pos_breaks, t, side="right") - 1
        np.clip(idx, 0, len(self._pos_t0) - 1, out=idx)
        x = 2.0 * (t - self._pos_t0[idx]) / self._pos_L[idx] - 1.0
        out = np.empty((3,) + x.shape)
        # Sorted times fall in few sub-pieces: Clenshaw on each run of one sub-piece uses its
        # coefficients as scalars instead of gathering them for every sample (the same
        # operations on the same numbers, so the same bits as one gathered recurrence).
        runs = _runs(idx, most=17)
        if runs is not None:
            for a, b, piece in runs:
                out[:, a:b] = _clenshaw(self._pos_coef[:, :, piece], x[a:b])
        else:
            out[:] = _clenshaw(self._pos_coef, x, idx)
        # Longitude is integrated unwrapped (smooth across the antimeridian) and reported in
        # (-pi, pi].
        return out[0], quat.wrap_pi(out[1]), out[2]

    def epoch_times(self, rate_hz):
        """IMU epochs t_k = k / rate for k = 0 ... floor(duration * rate) [s]."""
        n = int(math.floor(self.duration * rate_hz + 1e-9))
        return np.arange(n + 1) / rate_hz

    def n_epochs(self, rate_hz):
        """Number of IMU epochs (rows) at ``rate_hz``."""
        return int(math.floor(self.duration * rate_hz + 1e-9)) + 1

    def truncated(self, duration_s: float) -> Trajectory:
        """The same motion, ending at ``duration_s`` (or where it ends, if sooner).

        Only the end moves: the motion up to it is the same, bit for bit, so a short run is the
        beginning of the long one.
        """
        out = copy.copy(self)
        out.duration = min(self.duration, float(duration_s))
        out.segment_starts = self.segment_starts[self.segment_starts <= out.duration]
        return out


def build_trajectory(profile, source: str = "<profile>") -> Trajectory:
    """Fly a validated :class:`imusim.profile.model.Profile` into a :class:`Trajectory`.

    Raises
    ------
    imusim.profile.model.ProfileError
        When a segment cannot be flown from the state the previous ones leave (a turn with no
        speed, a hold while moving, a climb faster than the speed...), naming its key path.
    """
    spec = getattr(profile, "trajectory", None)
    if spec is not None:
        # A recorded trajectory instead of segments (imusim.motion.recorded.fit); a relative file
        # is read
        # from the profile's folder.
        from pathlib import Path

        from .recorded.fit import load_recorded

        base = Path(source).parent if not source.startswith("<") else None
        traj = load_recorded(spec, profile.vehicle, source, base, profile.constant_gravity_mps2)
        return _vibrated(traj, profile, source)
    b = _Builder(profile)
    for i, seg in enumerate(profile.segments):
        path = f"segments[{i}].{seg.kind}"
        b.segment_starts.append(b.t)
        try:
            getattr(b, seg.kind)(seg, path)
        except PathError as exc:
            raise ProfileError(source, exc.path, exc.message) from None
        if b.t > MAX_DURATION_S:
            raise ProfileError(
                source,
                path,
                f"the run would last {b.t:.6g} s by the end of this segment; imusim flies runs of "
                f"at most {MAX_DURATION_S:.0f} s ({MAX_DURATION_S / 86400:.1f} days)",
            )
    traj = Trajectory(profile, b)
    traj.segment_starts = np.array(b.segment_starts)
    #: Distance [m, ECEF] between each waypoint and the truth at its arrival time, per segment
    #: path (empty without waypoints segments); imusim.motion.waypoints.fly_waypoints.
    traj.waypoint_misses = b.waypoint_misses
    #: Arrival time [s from the segment's start] of each waypoints leg, per segment path.
    traj.waypoint_arrivals = b.waypoint_arrivals
    _check_ranges(traj, profile, source)
    return _vibrated(traj, profile, source)


def _vibrated(traj, profile, source):
    """The trajectory with the profile's ``vibration:`` block added, if it has one."""
    vib = getattr(profile, "vibration", None)
    if vib is None:
        return traj
    from .vibration import vibrate

    try:
        return vibrate(traj, vib)
    except ValueError as exc:
        raise ProfileError(source, "vibration", str(exc)) from None


#: The NED frame degenerates at the poles; the profile's ranges hold along the whole path
#: (MAX_DURATION_S, the longest run, and ALT_RANGE_M are those of :mod:`imusim.motion.segments`).
MAX_ABS_LAT_DEG = LAT_LIMIT_DEG


def _check_ranges(traj, profile, source):
    """Raise a ProfileError naming the first segment whose path leaves the allowed ranges."""
    # Written as "not within" so that a NaN (a path that is not finite) is refused too.
    bad_lat = ~(traj._pos_lat_absmax <= math.radians(MAX_ABS_LAT_DEG))
    bad_alt = ~((traj._pos_alt_min >= ALT_RANGE_M[0]) & (traj._pos_alt_max <= ALT_RANGE_M[1]))
    bad = np.nonzero(bad_lat | bad_alt)[0]
    if bad.size == 0:
        return
    p = int(bad[0])
    t = float(traj._pos_t0[p])
    i = int(np.searchsorted(traj.segment_starts, t, side="right") - 1)
    kind = profile.segments[i].kind
    what = (
        f"latitude beyond +-{MAX_ABS_LAT_DEG:g} deg (the NED frame is undefined at the poles)"
        if bad_lat[p]
        else f"altitude outside [{ALT_RANGE_M[0]:g}, {ALT_RANGE_M[1]:g}] m"
    )
    raise ProfileError(
        source,
        f"segments[{i}].{kind}",
        f"the path reaches {what} during this segment (near t = {t:.6g} s); shorten it or "
        "change its direction",
    )
