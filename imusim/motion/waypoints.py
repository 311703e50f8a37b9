"""Fly a ``waypoints`` segment with the builder's own primitives (``docs/motion.md``).

Each leg to a point is a turn toward it, a climb or descent to its altitude, a straight stretch
and a change of speed that ends at the point at its ``speed_mps``.  The primitives are the
builder's quintic-smoothstep ramps, so heading rate (curvature times speed), flight-path rate
and acceleration are C^2 across every join: curvature and its rate are continuous and f and w
are continuous with a continuous derivative.  The ramp times follow from the limits: a
smoothstep ramp of a quantity changed by x over r seconds has a peak rate 1.875 x / r, so the
ramp is r = 1.875 a / j for an acceleration a reached under a jerk limit j.

The turn toward a point is found by a fixed-point iteration on the heading at the end of the
turn: the turn's own displacement (simulated on a copy of the builder) moves the start of the
straight stretch, and the heading is re-aimed from there until it changes by less than 1e-12
rad.  The builder flies in a flat north/east plane (the integral of the NED velocity), in which
a leg ends on its target to float64 accuracy; the truth is integrated on the ellipsoid, where
the same path ends up to about d^2 (1 + tan|lat|) / R away for a leg of length d (0.05 to 0.2 m
at 1 km, metres at 5 km, at 45 deg).  Every point is therefore a geodetic point (one given as
north/east offsets is the point of the tangent plane at the segment's start, see
:func:`_offset_point`) and each leg is aimed by a second fixed-point iteration: fly the leg,
integrate the truth along it on the ellipsoid (:func:`_geodetic_end`, the truth's own scheme),
move the plane target by the miss in metres at the point, and fly again.  The map from target to
arrival is the identity up to O(d tan|lat| / R), so each pass shrinks the miss by that factor
(1e-3 for 5 km at 45 deg): two to four passes bring it below 1e-8 m, mostly to the rounding of
the position, ~1e-9 m.  The misses on the ellipsoid are returned so that the caller can report
them.  Turns and height changes too small to last MIN_DURATION_S at the limits are flown at a
lower rate within their ramps, so that every point, however nearly straight ahead or level, is
met.
"""

from __future__ import annotations

import copy
import math
from types import SimpleNamespace

import numpy as np
from numpy.polynomial import polynomial as _poly

from ..nav import earth
from .kinematics import POSITION_NODES, POSITION_SUB_PIECE_S
from .position import collocation
from .vehicles import MAX_SPEED_MPS, MIN_DURATION_S
from .waypoint_bounds import check_bounds

__all__ = ["fly_waypoints", "leg_horizontal"]

_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)
#: Smoothstep peak-rate factor: max S'(u) = 15/8.
_PEAK = 1.875


def leg_horizontal(piece):
    """North and east displacement [m] of one builder piece (24-point Gauss-Legendre).

    Parameters
    ----------
    piece : imusim.motion.pieces.Piece
        Speed, heading and flight-path angle polynomials over ``piece.duration`` [s].
    """
    tau = 0.5 * piece.duration * (_GL_X + 1.0)
    s = _poly.polyval(tau, piece.s)
    psi = _poly.polyval(tau, piece.psi)
    cg = np.cos(_poly.polyval(tau, piece.gam))
    h = 0.5 * piece.duration
    return np.array(
        [h * np.dot(_GL_W, s * cg * np.cos(psi)), h * np.dot(_GL_W, s * cg * np.sin(psi))]
    )


def _sim(builder):
    """A copy of the builder that can fly ahead without touching the original's pieces."""
    sim = copy.copy(builder)
    sim.pieces = []
    sim.q = builder.q.copy()
    return sim


def _geodetic_end(pieces, start, height_only=False):
    """Ellipsoidal latitude, longitude [rad] and height [m] at the end of ``pieces``.

    The same integration as the truth's
    (:class:`imusim.motion.position.ChebyshevPosition`):
    Chebyshev-Lobatto collocation on sub-pieces of at most ``POSITION_SUB_PIECE_S`` seconds
    within each piece, with a Picard iteration on the latitude for the radii, so that it lands
    where the truth does to rounding (~1e-9 m over a leg).

    Parameters
    ----------
    pieces : list of imusim.motion.pieces.Piece
        Path pieces (car or aircraft: speed, heading, flight-path angle).
    start : tuple of float
        Latitude, longitude [rad] and ellipsoidal height [m] where the first piece starts.
    height_only : bool
        Integrate the height alone (it does not depend on the latitude) and return the
        latitude and longitude of ``start``.

    Returns
    -------
    tuple of float
        Latitude, longitude [rad] and height [m] at the end of the last piece.
    """
    lat0, lon0, h0 = start
    if not pieces:
        return lat0, lon0, h0
    x, _, Q = collocation(POSITION_NODES)
    which, tau, L = [], [], []
    for k, p in enumerate(pieces):
        m = max(1, math.ceil(p.duration / POSITION_SUB_PIECE_S))
        edges = np.linspace(0.0, p.duration, m + 1)
        which += [k] * m
        tau.append(edges[:-1, None] + 0.5 * np.diff(edges)[:, None] * (x[None, :] + 1.0))
        L.append(np.diff(edges))
    tau, L = np.concatenate(tau), np.concatenate(L)
    coef = {
        name: np.array([getattr(pieces[k], name) for k in which]) for name in ("s", "psi", "gam")
    }

    def val(name):
        c = coef[name]
        y = c[:, -1:] * np.ones_like(tau)
        for j in range(c.shape[1] - 2, -1, -1):
            y = y * tau + c[:, j : j + 1]
        return y

    s, psi, gam = val("s"), val("psi"), val("gam")
    vn, ve, vd = s * np.cos(gam) * np.cos(psi), s * np.cos(gam) * np.sin(psi), -s * np.sin(gam)

    def integrate(rate, value0):
        inc = 0.5 * L[:, None] * (rate @ Q.T)
        first = value0 + np.concatenate([[0.0], np.cumsum(inc[:, -1])[:-1]])
        return first[:, None] + inc

    alt = integrate(-vd, h0)
    if height_only:
        return lat0, lon0, float(alt[-1, -1])
    lat = np.full(tau.shape, lat0)
    for _ in range(12):
        R_M, _ = earth.radii(lat)
        new = integrate(vn / (R_M + alt), lat0)
        done = np.max(np.abs(new - lat)) <= 1e-15
        lat = new
        if done:
            break
    _, R_N = earth.radii(lat)
    lon = integrate(ve / ((R_N + alt) * np.cos(lat)), lon0)
    return float(lat[-1, -1]), float(lon[-1, -1]), float(alt[-1, -1])


def _ecef(geo):
    lat, lon, h = geo
    return earth.geodetic_to_ecef(np.array(lat), np.array(lon), np.array(h))


def _offset_point(origin, north, east):
    """Latitude and longitude [rad] of a local waypoint.

    Parameters
    ----------
    origin : tuple of float
        Latitude, longitude [rad] and height [m] of the truth where the segment starts.
    north, east : float
        The point's offsets [m] along the north and east axes of the tangent plane there.

    Returns
    -------
    lat, lon : float
        Geodetic coordinates [rad] of the point of that plane (its foot on the ellipsoid normal
        through it); the point's height is set apart, from ``up_m``, as a height change.
    """
    C_en = earth.dcm_ecef_to_ned(np.array(origin[0]), np.array(origin[1]))
    r = _ecef(origin) + C_en.T @ np.array([north, east, 0.0])
    lat, lon, _ = earth.ecef_to_geodetic(r)
    return float(lat), float(lon)


def _north_east(goal, got):
    """North and east [m] of ``goal`` from ``got`` (lat, lon [rad], h [m]), on the radii midway."""
    mid = 0.5 * (goal[0] + got[0])
    R_M, R_N = earth.radii(np.array([mid]))
    h = 0.5 * (goal[2] + got[2])
    dlon = math.remainder(goal[1] - got[1], 2.0 * math.pi)
    return np.array(
        [(goal[0] - got[0]) * (float(R_M[0]) + h), dlon * (float(R_N[0]) + h) * math.cos(mid)]
    )


class _Leg:
    """The primitives of one leg, with its limits and targets."""

    def __init__(self, seg, key, lat_ramp, acc_ramp, climb_ramp, h_target, speed):
        self.seg, self.key = seg, key
        self.lat_ramp, self.acc_ramp, self.climb_ramp = lat_ramp, acc_ramp, climb_ramp
        self.h_target, self.target_speed = h_target, speed
        self.unwrap = False  # set by _plan
        #: Climb before the turn (set by _plan): only where the turn-then-climb aim does not
        #: converge, a point too near for the climb's ground run after the turn.
        self.climb_first = False

    def turn(self, b, heading):
        # Unwrapped only where _plan found the shorter way round not to converge.
        change = heading - b.psi if self.unwrap else math.remainder(heading - b.psi, 2 * math.pi)
        if abs(change) < 1e-15:
            # Straight ahead: fly the time a turn this small takes (its two ramps) straight, so
            # that a re-aimed pass whose heading moves by rounding keeps the leg's timing (the
            # climb, where the radii see the height, starts at the same place).
            b.straight(SimpleNamespace(duration_s=2.0 * self.lat_ramp, distance_m=None), self.key)
            return
        rate = self.seg.lat_accel_mps2 / b.s  # the lateral acceleration limit at this speed
        # A change of micro-radians at that rate would be refused as lasting less than a segment
        # can (MIN_DURATION_S); it is flown within the turn's ramps at a lower peak rate anyway
        # (pieces.ramp_and_hold), so the rate given is lowered to one where it lasts 10x.
        rate = min(rate, abs(change) / (10.0 * MIN_DURATION_S))
        spec = SimpleNamespace(
            angle_deg=math.degrees(change),
            rate_dps=math.degrees(rate),
            duration_s=None,
            radius_m=None,
            ramp_s=self.lat_ramp,
        )
        b.turn(spec, self.key)

    def climb(self, b):
        dh = abs(self.h_target - b.h)
        # Below a nanometre the change is the rounding of the height's quadrature.
        if dh < 1e-9:
            return
        angle = self.seg.climb_angle_deg
        # A change of micrometres at the full angle would be refused as lasting less than a
        # segment can (MIN_DURATION_S); it is flown within the climb's ramps at a shallower
        # angle anyway, so the angle is lowered to one at which it lasts 10 MIN_DURATION_S.
        floor = 10.0 * MIN_DURATION_S * b.s
        if dh < floor * math.sin(math.radians(angle)):
            angle = math.degrees(math.asin(dh / floor))
        spec = SimpleNamespace(
            to_alt_m=self.h_target,
            duration_s=None,
            rate_mps=None,
            angle_deg=angle,
            ramp_s=self.climb_ramp,
        )
        b.climb(spec, self.key)

    def speed(self, b, to=None):
        to = self.target_speed if to is None else to
        if abs(to - b.s) < 1e-12:
            return
        spec = SimpleNamespace(
            to_speed_mps=to, accel_mps2=self.seg.accel_mps2, duration_s=None, ramp_s=self.acc_ramp
        )
        b.accelerate(spec, self.key)


def _aim(start, leg, target, heading):
    """Heading [rad] at the end of the turn toward ``target`` from builder ``start``, by the
    fixed-point iteration, and whether it converged (to 1e-12 rad)."""
    for _ in range(60):
        sim = _sim(start)
        leg.turn(sim, heading)
        leg.climb(sim)
        d = target - sim.ne
        new = sim.psi + math.remainder(math.atan2(d[1], d[0]) - sim.psi, 2.0 * math.pi)
        done = abs(math.remainder(new - heading, 2.0 * math.pi)) < 1e-12
        heading = new
        if done:
            return heading, True
    return heading, False


def _turn_heading(start, leg, target, hint):
    """Heading of the turn toward ``target`` from ``start`` and whether its aim converged (see
    :func:`_plan` for the way round)."""
    aim = math.atan2(*(target - start.ne)[::-1])
    if hint is not None and hint[1]:
        leg.unwrap = True
        return _aim(start, leg, target, hint[0] + math.remainder(aim - hint[0], 2 * math.pi))
    leg.unwrap = False
    heading, ok = _aim(start, leg, target, aim)
    if not ok:
        leg.unwrap = True
        first = start.psi + math.remainder(aim - start.psi, 2.0 * math.pi)
        heading, ok = _aim(start, leg, target, first)
        if not ok:
            leg.unwrap = False
            heading, ok = _aim(start, leg, target, aim)
    return heading, ok


def _plan(b, leg, target, speed_first, hint=None):
    """Heading, distance left after the turn and climb, straight run [m] and arrival time [s]
    of a leg flown from builder ``b`` (not changed): with ``speed_first`` the speed change comes
    before the turn (a timed leg), else at the end of the leg.

    The turn is the shorter way round (at most 180 deg) unless that iteration does not
    converge: for a point almost straight behind, the turn's own offset moves the aim across
    180 deg and the way flips at every step; the turn is then unwrapped (``leg.unwrap``), and
    may go a little past 180 deg.  ``hint``, the ``(heading, unwrap, climb_first)`` of a plan
    to a nearby target, keeps the way of an unwrapped turn: a re-aimed leg must not flip it;
    its third item keeps a climb flown before the turn (``leg.climb_first``) before it.
    """
    start = _sim(b)
    if speed_first:
        leg.speed(start)
    leg.climb_first = hint is not None and hint[2]
    if leg.climb_first:
        leg.climb(start)
    heading, ok = _turn_heading(start, leg, target, hint)
    if not ok and not leg.climb_first and abs(leg.h_target - start.h) >= 1e-9:
        # The climb after the turn moves the aim with the heading; for a point nearer than its
        # ground run the iteration has no fixed point.  Climbing first keeps the turn's aim as
        # that of a level leg.
        leg.climb_first = True
        leg.climb(start)
        heading, ok = _turn_heading(start, leg, target, None)
    sim = _sim(start)
    leg.turn(sim, heading)
    leg.climb(sim)
    u = [math.cos(sim.psi), math.sin(sim.psi)]
    along = float(np.dot(target - sim.ne, u))
    if speed_first:
        return heading, along, along, sim.t + max(along, 0.0) / sim.s
    tail = _sim(sim)
    leg.speed(tail)
    run = along - float(np.dot(tail.ne - sim.ne, u))
    return heading, along, run, tail.t + max(run, 0.0) / sim.s


def _speed_for_time(
    b, seg, key, lat_ramp, acc_ramp, climb_ramp, h_target, target, t_arrive, hint=None
):
    """Cruise speed [m/s] of a timed leg (speed change first), by bisection on the arrival time,
    which falls as the speed rises."""
    from .kinematics import PathError

    def arrival(v):
        leg = _Leg(seg, key, lat_ramp, acc_ramp, climb_ramp, h_target, v)
        _, along, _, t = _plan(b, leg, target, True, hint)
        return t if along >= 0.0 else math.inf

    # Bracket around the straight-line speed: far from it the turn radius (v^2 / lat_accel)
    # or the speed change would dominate the leg, and the arrival time is not monotonic.
    remaining = t_arrive - b.t
    if not remaining > 0.0:
        raise PathError(key + ".time_s", "the arrival time is not after the leg starts")
    v_line = float(np.hypot(*(target - b.ne))) / remaining
    lo, hi = max(0.5 * v_line, 0.1), min(2.0 * v_line, MAX_SPEED_MPS)
    t_lo, t_hi = arrival(lo), arrival(hi)
    if not t_hi <= t_arrive <= t_lo:
        raise PathError(
            key + ".time_s",
            f"cannot arrive {remaining:.6g} s after the leg starts within the limits: cruising "
            f"at {lo:.6g} to {hi:.6g} m/s (half to twice the straight-line speed) it arrives "
            f"after {t_lo - b.t:.6g} to {t_hi - b.t:.6g} s; move the time or the point",
        )
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if arrival(mid) > t_arrive:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


#: Passes of the aiming iteration at most, and the miss [m] at which it stops: a tenth of the
#: 1e-7 m that the docs promise (the truth integrated over the whole run differs from the legs'
#: own integration by ~1e-8 m), and within a pass of the rounding of a position integrated over
#: a leg (~1e-9 m: lat in rad carries 1e-16 x 6.4e6 m).
_AIM_PASSES = 12
_AIM_TOL_M = 1e-8


def _fly_leg(b, seg, key, ramps, point, target, h_target, t_arrive, hint=None):
    """Fly one leg on builder ``b`` to the plane ``target`` [m] at height ``h_target`` [m].

    Returns the heading [rad] at the end of the leg's turn and whether the turn was unwrapped
    (the ``hint`` of a re-aimed pass, see :func:`_plan`).
    """
    from .kinematics import PathError

    lat_ramp, acc_ramp, climb_ramp = ramps
    speed = b.s if point.speed_mps is None else float(point.speed_mps)
    if t_arrive is not None:
        speed = _speed_for_time(
            b, seg, key, lat_ramp, acc_ramp, climb_ramp, h_target, target, t_arrive, hint
        )
    leg = _Leg(seg, key, lat_ramp, acc_ramp, climb_ramp, h_target, speed)
    first = t_arrive is not None  # a timed leg changes speed first, then cruises
    h_start = b.h
    heading, along, run, _ = _plan(b, leg, target, first, hint)
    if run < 0.0:
        raise PathError(
            key,
            f"the point cannot be reached within the limits from where the leg starts: "
            f"after the turn and the climb {along:.6g} m remain to it and the speed change "
            f"needs {along - run:.6g} m; move it farther, or raise lat_accel_mps2, "
            "accel_mps2 or climb_angle_deg",
        )
    if first:
        leg.speed(b)
    if leg.climb_first:
        leg.climb(b)
    leg.turn(b, heading)
    leg.climb(b)
    if run > 0.0:
        b.straight(SimpleNamespace(duration_s=run / b.s, distance_m=None), key)
    if not first:
        leg.speed(b)
    miss = float(np.hypot(*(b.ne - target)))
    if not miss <= 1e-3 and abs(h_target - h_start) >= 1e-9:
        # Neither the climb after the turn nor before it fits: the height change is the cause.
        height = "alt_m" if point.lat_deg is not None else "up_m"
        raise PathError(
            f"{key}.{height}",
            f"the leg ends {miss:.6g} m from the point: the point is too near for the turn "
            f"toward it and the climb of {abs(h_target - h_start):.6g} m ({height}) at "
            f"climb_angle_deg {seg.climb_angle_deg:.6g}, in either order; move it farther, "
            "change its height less or raise climb_angle_deg",
        )
    if not miss <= 1e-3:
        raise PathError(
            key,
            f"the leg ends {miss:.6g} m from the point: it is too close to the previous one "
            "for the turn (inside the turning circle at this speed and lat_accel_mps2); "
            "move it farther, slow down or raise lat_accel_mps2",
        )
    return heading, leg.unwrap, leg.climb_first


def _goals(seg, origin, start_h):
    """Geodetic goal (lat, lon [rad], h [m] or None for the height kept) of every point, as the
    legs aim at them."""
    out = []
    for point in seg.points:
        if point.lat_deg is not None:
            goal_ll = math.radians(point.lat_deg), math.radians(point.lon_deg)
            h = None if point.alt_m is None else float(point.alt_m)
        else:
            goal_ll = _offset_point(origin, float(point.north_m), float(point.east_m))
            h = None if point.up_m is None else start_h + float(point.up_m)
        out.append((*goal_ll, h))
    return out


def fly_waypoints(b, seg, path, lat0, lon0):
    """Emit the pieces of a ``waypoints`` segment on builder ``b``.

    Parameters
    ----------
    b : imusim.motion.builder.Builder
        The builder, at the state where the segment starts.
    seg : segments.Waypoints
        The segment.
    path : str
        Its key path (``segments[i].waypoints``), for the errors.
    lat0, lon0 : float
        Latitude and longitude [rad] where the run starts (the builder's pieces so far are
        integrated from there to find where the segment starts on the ellipsoid).

    Returns
    -------
    misses : list of float
        Distance [m] between each point and the truth (before any vibration) at its arrival
        time, in ECEF: the rounding of the position, ~1e-9 m.
    arrivals : list of float
        Arrival time of each leg [s from the segment's start].

    Raises
    ------
    PathError
        With the point's key path, when a point cannot be reached within the limits from where
        the previous leg ends.
    """
    from .kinematics import PathError

    ramps = (
        _PEAK * seg.lat_accel_mps2 / seg.jerk_mps3,
        _PEAK * seg.accel_mps2 / seg.jerk_mps3,
        {"car": 3.0, "aircraft": 5.0}[b.vehicle],
    )
    start_h = b.h
    # The truth where the segment starts: the run's first height is where the builder's
    # height was before the climbs of the pieces so far.
    _, _, dh = _geodetic_end(b.pieces, (lat0, lon0, 0.0), height_only=True)
    geo = _geodetic_end(b.pieces, (lat0, lon0, b.h - dh))
    origin = geo
    done = len(b.pieces)  # the pieces whose end ``geo`` is
    check_bounds(b, seg, path, origin, _goals(seg, origin, start_h))
    misses, arrivals = [], []
    t0 = b.t
    for i, point in enumerate(seg.points):
        key = f"{path}.points[{i}]"
        if point.lat_deg is not None:
            goal_ll = math.radians(point.lat_deg), math.radians(point.lon_deg)
            h_goal = b.h if point.alt_m is None else float(point.alt_m)
        else:
            goal_ll = _offset_point(origin, float(point.north_m), float(point.east_m))
            h_goal = b.h if point.up_m is None else start_h + float(point.up_m)
        goal = (*goal_ll, h_goal)
        if b.s <= 0.0 and point.time_s is None:
            if point.speed_mps is None or point.speed_mps <= 0.0:
                raise PathError(
                    key + ".speed_mps",
                    "the vehicle is stopped when this leg starts; give the point a speed_mps "
                    "> 0 to drive there",
                )
            # Pull away first: the leg needs speed to turn.
            _Leg(seg, key, *ramps, h_goal, float(point.speed_mps)).speed(b)
        geo = _geodetic_end(b.pieces[done:], geo)
        done = len(b.pieces)
        t_arrive = None if point.time_s is None else t0 + point.time_s

        # First aim: the point's offset from the leg's start on the radii there; then move the
        # aim by the miss on the ellipsoid (see the module docstring).
        target = b.ne + _north_east(goal, geo)
        best, hint = None, None
        for _ in range(_AIM_PASSES):
            sim = _sim(b)
            hint = _fly_leg(sim, seg, key, ramps, point, target, h_goal, t_arrive, hint)
            got = _geodetic_end(sim.pieces, geo)
            miss = float(np.linalg.norm(_ecef(goal) - _ecef(got)))
            if best is not None and not miss < best[0]:
                break  # at the rounding floor: a further pass only stirs the rounding
            best = (miss, sim, got)
            if miss <= _AIM_TOL_M:
                break
            target = target + _north_east(goal, got)
        miss, sim, geo = best
        # The best pass becomes the leg: its pieces, and the state where it ends.
        b.__dict__.update({k: v for k, v in vars(sim).items() if k != "pieces"})
        b.pieces.extend(sim.pieces)
        done = len(b.pieces)
        misses.append(miss)
        arrivals.append(b.t - t0)
    return misses, arrivals
