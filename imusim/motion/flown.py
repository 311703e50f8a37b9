"""The truth of a segment profile: the :class:`Trajectory` its pieces make, evaluated at any times.

:mod:`imusim.motion.builder` turns the segments into path polynomials
(:mod:`imusim.motion.pieces`); here they become NED velocity [m/s], its derivative [m/s^2],
attitude (scalar-first quaternion body -> NED), body rate [rad/s] and its derivative [rad/s^2] in
closed form at any times [s], with the coordinated-turn bank of an aircraft, a car's suspension
(:mod:`imusim.motion.suspension`) and the static platform's test motions
(:mod:`imusim.motion.oscillation`) on top.  Position is the one integral
(:mod:`imusim.motion.position`).  Every method is a pure function of time, so any window
evaluates on its own.
"""

from __future__ import annotations

import copy
import math
from typing import TYPE_CHECKING

import numpy as np

from ..nav import earth
from ..nav import quaternion as quat
from .kinematics import Motion, euler_body_rate, euler_rate_derivative
from .oscillation import Oscillations
from .pieces import PiecewisePoly, piece_runs
from .position import ChebyshevPosition

if TYPE_CHECKING:
    from .builder import Builder

__all__ = ["Trajectory", "path_velocity"]


def path_velocity(s, cg, sg, cp, sp):
    """NED velocity of speed s along heading psi and flight-path angle gamma (their cos, sin)."""
    scg = s * cg
    v = np.empty(np.shape(s) + (3,))
    v[..., 0] = scg * cp
    v[..., 1] = scg * sp
    v[..., 2] = -s * sg
    return v


class Trajectory:
    """A flown profile: continuous truth that can be evaluated at any times.

    Build it with :func:`imusim.motion.trajectory.build_trajectory`.  All methods are pure
    functions of time: the state at every segment boundary is kept, so a window [t0, t1)
    evaluates on its own and a chunked run gives the same numbers as a single call.
    """

    def __init__(self, profile, builder: Builder):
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
        self._s = PiecewisePoly(np.array([p.s for p in pieces]))
        self._psi = PiecewisePoly(np.array([p.psi for p in pieces]))
        self._gam = PiecewisePoly(np.array([p.gam for p in pieces]))
        self._theta = PiecewisePoly(np.array([p.theta for p in pieces]))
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
        self._osc = None
        if any(p.osc.kind for p in pieces):
            self._osc = Oscillations(pieces, self._theta, self._q0)
        self._geodetic = ChebyshevPosition(
            self.breakpoints, self.velocity, (self.lat0, self.lon0, self.alt0)
        )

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
            if self._osc is not None:
                sel = self._osc.kind[idx] == 2
                if np.any(sel):
                    v[sel] = self._osc.sculling_translation(idx[sel], tau[sel])[0]
            return v
        gam, psi = self._gam(idx, tau), self._psi(idx, tau)
        return path_velocity(self._s(idx, tau), np.cos(gam), np.sin(gam), np.cos(psi), np.sin(psi))

    def motion(self, t) -> Motion:
        """Velocity, its derivative, attitude and body rate relative to NED at times t [s]."""
        idx, tau = self._locate(t)
        if self.vehicle == "static":
            theta = self._theta(idx, tau)
            axis = self._axis[idx]
            q = quat.multiply(self._q0[idx], quat.from_axis_angle(axis, theta))
            w = axis * self._theta(idx, tau, 1)[:, None]
            zero = np.zeros_like(w)
            if self._osc is not None:
                v, a = zero, zero.copy()
                self._osc.oscillate(idx, tau, theta, q, w, v, a)
                yaw, pitch, roll = quat.to_euler(q)
                return Motion(v, a, q, w, yaw, pitch, roll)
            yaw, pitch, roll = quat.to_euler(q)
            return Motion(zero, zero.copy(), q, w, yaw, pitch, roll)

        runs = piece_runs(idx)
        s, sd = self._s(idx, tau, 0, runs), self._s(idx, tau, 1, runs)
        psi, psid = self._psi(idx, tau, 0, runs), self._psi(idx, tau, 1, runs)
        gam, gamd = self._gam(idx, tau, 0, runs), self._gam(idx, tau, 1, runs)
        cg, sg = np.cos(gam), np.sin(gam)
        cp, sp = np.cos(psi), np.sin(psi)
        v = path_velocity(s, cg, sg, cp, sp)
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
        asks for it: :meth:`motion` does not compute it.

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
            if self._osc is not None:
                self._osc.acceleration(idx, tau, dw)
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

    def position(self, t):
        """Geodetic latitude, longitude [rad] and ellipsoidal height [m] at times t [s]."""
        return self._geodetic(t)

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
