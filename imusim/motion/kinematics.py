"""The path-derived truth at a set of times: what every motion source gives (segments, a recorded
trajectory, vibration on top of either), before position is integrated."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "POSITION_NODES",
    "POSITION_SUB_PIECE_S",
    "Motion",
    "PathError",
    "euler_body_rate",
    "euler_rate_derivative",
]

#: Position is integrated from the path by Chebyshev-Lobatto collocation: points per sub-piece,
#: and the longest sub-piece [s].  One setting for the trajectory and for the waypoint planner,
#: which integrates its trial legs the same way to measure where they pass their points.
POSITION_NODES = 20
POSITION_SUB_PIECE_S = 5.0


@dataclass
class Motion:
    """Path-derived truth at a set of times (no position).

    Attributes
    ----------
    v_ned, a_ned : ndarray (n, 3)
        Velocity of the body relative to the Earth in NED [m/s] and its time derivative
        dv^n/dt [m/s^2] (the derivative of the NED components, as in the seed's EOM).
    q : ndarray (n, 4)
        Attitude quaternion q_b^n, scalar first.
    w_nb_b : ndarray (n, 3)
        Angular rate of the body relative to the navigation frame, in body axes [rad/s].
    yaw, pitch, roll : ndarray (n,)
        z-y-x Euler angles [rad]; yaw in (-pi, pi].
    """

    v_ned: np.ndarray
    a_ned: np.ndarray
    q: np.ndarray
    w_nb_b: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    roll: np.ndarray


class PathError(ValueError):
    """A profile that validates but cannot be flown (raised with the segment's key path)."""

    def __init__(self, path: str, message: str):
        super().__init__(f"{path}: {message}")
        self.path = path
        self.message = message


def euler_body_rate(yawd, pitchd, rolld, cp, sp, cr, sr):
    """Body rate w_nb^b [rad/s] of z-y-x Euler angles, shape (n, 3).

    w = [roll' - yaw' sp, pitch' cr + yaw' sr cp, -pitch' sr + yaw' cr cp], from the angle
    rates [rad/s] and the cosines and sines of pitch (cp, sp) and roll (cr, sr), which the
    callers have already computed for the attitude.
    """
    return np.stack(
        [rolld - yawd * sp, pitchd * cr + yawd * sr * cp, -pitchd * sr + yawd * cr * cp], -1
    )


def euler_rate_derivative(yawd, yawdd, pitch, pitchd, pitchdd, roll, rolld, rolldd):
    """Time derivative of the body rate of z-y-x Euler angles, d w_nb^b / dt [rad/s^2].

    The body rate of yaw, pitch, roll is w = [roll' - yaw' sp, pitch' cr + yaw' sr cp,
    -pitch' sr + yaw' cr cp] (sp = sin pitch, cr = cos roll, ...); this is its derivative by the
    product rule, for sources whose angles have analytic second derivatives.

    Parameters
    ----------
    yawd, yawdd : ndarray (n,)
        First and second derivatives of yaw [rad/s, rad/s^2] (yaw itself does not enter).
    pitch, pitchd, pitchdd : ndarray (n,)
        Pitch [rad] and its first two derivatives [rad/s, rad/s^2].
    roll, rolld, rolldd : ndarray (n,)
        Roll [rad] and its first two derivatives [rad/s, rad/s^2].

    Returns
    -------
    ndarray (n, 3)
        d w_nb^b / dt in body axes [rad/s^2].
    """
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    return np.stack(
        [
            rolldd - yawdd * sp - yawd * pitchd * cp,
            pitchdd * cr
            - pitchd * rolld * sr
            + yawdd * sr * cp
            + yawd * (rolld * cr * cp - pitchd * sr * sp),
            -pitchdd * sr
            - pitchd * rolld * cr
            + yawdd * cr * cp
            - yawd * (rolld * sr * cp + pitchd * cr * sp),
        ],
        -1,
    )
