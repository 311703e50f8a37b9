"""Continuous-time truth: a motion profile becomes position, velocity and attitude on WGS-84.

:func:`build_trajectory` composes the motion sources of a profile:

* segments (including ``waypoints``), walked by :class:`~imusim.motion.builder.Builder` into
  path polynomials with analytic derivatives (:mod:`imusim.motion.pieces`): speed [m/s],
  heading and flight-path angle [rad], and for a static platform a rotation angle [rad] about a
  body axis or the envelope of a coning or sculling motion (:mod:`imusim.motion.oscillation`),
  every transition a quintic smoothstep; they make a :class:`~imusim.motion.flown.Trajectory`
  whose NED velocity, attitude and their derivatives are closed forms at any time, with a
  car's ``suspension:`` (:mod:`imusim.motion.suspension`) on top;
* or a recorded trajectory (``trajectory:``, :mod:`imusim.motion.recorded.fit`);
* and on either, the ``vibration:`` block (:mod:`imusim.motion.vibration`).

Position is the only integral (:mod:`imusim.motion.position`): Chebyshev spectral collocation on
sub-pieces that never straddle a breakpoint, a Chebyshev series per sub-piece exact to float64
rounding, so any time window can be evaluated on its own and any set of times gives the same
truth.  The path must stay within the latitude and altitude ranges of
:mod:`imusim.motion.vehicles` along its whole length.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.messages import ProfileError
from .builder import Builder
from .flown import Trajectory
from .kinematics import PathError
from .vehicles import ALT_RANGE_M, LAT_LIMIT_DEG, MAX_DURATION_S

__all__ = ["MAX_ABS_LAT_DEG", "Trajectory", "build_trajectory"]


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
        # is read from the profile's folder.
        from pathlib import Path

        from .recorded.fit import load_recorded

        base = Path(source).parent if not source.startswith("<") else None
        traj = load_recorded(spec, profile.vehicle, source, base, profile.constant_gravity_mps2)
        return _vibrated(traj, profile, source)
    b = Builder(profile)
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
#: (MAX_DURATION_S, the longest run, and ALT_RANGE_M are those of :mod:`imusim.motion.vehicles`).
MAX_ABS_LAT_DEG = LAT_LIMIT_DEG


def _check_ranges(traj, profile, source):
    """Raise a ProfileError naming the first segment whose path leaves the allowed ranges."""
    # Written as "not within" so that a NaN (a path that is not finite) is refused too.
    geo = traj._geodetic
    bad_lat = ~(geo.lat_absmax <= math.radians(MAX_ABS_LAT_DEG))
    bad_alt = ~((geo.alt_min >= ALT_RANGE_M[0]) & (geo.alt_max <= ALT_RANGE_M[1]))
    bad = np.nonzero(bad_lat | bad_alt)[0]
    if bad.size == 0:
        return
    p = int(bad[0])
    t = float(geo.t0[p])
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
