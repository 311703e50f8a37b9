"""The trajectory builder: a profile's segments, walked in order, become path polynomials.

:class:`Builder` keeps the state at every segment boundary (speed [m/s], heading and flight-path
angle [rad], height [m], attitude, time [s], north/east of the start [m]) and emits the pieces
of :mod:`imusim.motion.pieces` for each segment kind (one method per kind, named as the YAML
key).  Checks that need this running state (a turn with no speed, a hold while moving, a climb
faster than the speed, a time span that follows from other keys) raise
:class:`~imusim.motion.kinematics.PathError` with the key path; the checks of the values alone
are the pydantic models' (:mod:`imusim.motion.segments`).  ``waypoints`` segments are flown by
:mod:`imusim.motion.waypoints` with this builder's own primitives.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.polynomial import polynomial as _poly

from ..nav import quaternion as quat
from .kinematics import PathError
from .oscillation import NO_OSC, Osc, perpendicular_frame
from .pieces import (
    Piece,
    integrate_poly_fn,
    pad,
    ramp_and_hold,
    rate_profile,
    shift,
    smoothstep,
    smoothstep_value,
)
from .vehicles import MAX_DURATION_S, MIN_DURATION_S
from .waypoints import fly_waypoints, leg_horizontal

__all__ = ["Builder"]


class Builder:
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
        self.pieces: list[Piece] = []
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

    def emit(self, duration, s=None, psi=None, gam=None, theta=None, axis=None, osc=NO_OSC):
        piece = Piece(
            duration=float(duration),
            s=pad([self.s] if s is None else s),
            psi=pad([self.psi] if psi is None else psi),
            gam=pad([self.gam] if gam is None else gam),
            theta=pad([0.0] if theta is None else theta),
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
        self.h += integrate_poly_fn(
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
        peak, ramp, hold = ramp_and_hold(change, seg.accel_mps2, seg.ramp_s, seg.duration_s)
        for duration, c in rate_profile(self.s, peak, ramp, hold):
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
        peak, ramp, hold = ramp_and_hold(change, rate, seg.ramp_s, seg.duration_s)
        psi_end = self.psi + change
        for duration, c in rate_profile(self.psi, peak, ramp, hold):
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
            S = smoothstep_value
            up = r * s * integrate_poly_fn(lambda u: np.sin(g0 + (g1 - g0) * S(u)), 1.0)
            down = r * s * integrate_poly_fn(lambda u: np.sin(g1 * (1.0 - S(u))), 1.0)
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
        self.emit(ramp, gam=_poly.polyadd([g0], (gam1 - g0) * smoothstep(ramp)))
        if hold > 0.0:
            self.emit(hold, gam=[gam1])
        self.emit(ramp, gam=_poly.polyadd([gam1], -gam1 * smoothstep(ramp)))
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
        peak, ramp, hold = ramp_and_hold(change, rate, seg.ramp_s, seg.duration_s)
        for duration, c in rate_profile(0.0, peak, ramp, hold):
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
        for duration, c in rate_profile(0.0, rate, ramp, hold):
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
        envelope = [(ramp, smoothstep(ramp))]
        if hold > 0.0:
            envelope.append((hold, np.array([1.0])))
        envelope.append((ramp, _poly.polysub([1.0], smoothstep(ramp))))
        frame = perpendicular_frame(seg.axis_vector)
        quarter = 0.25 / f
        offset = 0.0  # time since the segment started [s]
        for length, c in envelope:
            m = max(1, math.ceil(length / quarter - 1e-9))
            edges = np.linspace(0.0, length, m + 1)
            for a, b in zip(edges[:-1], edges[1:], strict=True):
                phase0 = math.fmod(omega * (offset + a), 2.0 * math.pi)
                osc = Osc(kind, omega, phase0, amp, lin, frame, d_ned)
                self.emit(b - a, theta=shift(c, a), axis=frame[2], osc=osc)
            offset += length

    def coning(self, seg, path):
        self._oscillation(seg, path, 1, math.radians(seg.half_angle_deg), 0.0, np.zeros(3))

    def sculling(self, seg, path):
        omega = 2.0 * math.pi * seg.frequency_hz
        # The linear oscillation runs along the body's linear_axis at the start, fixed in NED.
        d_ned = quat.rotate(self.q[None, :], np.asarray(seg.linear_vector, float)[None, :])[0]
        lin = seg.accel_amplitude_mps2 / omega**2  # displacement amplitude [m]
        self._oscillation(seg, path, 2, math.radians(seg.angle_amplitude_deg), lin, d_ned)
