"""An analytic car drive, written independently of imusim's trajectory and inverse modules.

The motion is closed-form; nothing is integrated numerically except the increments:

* Horizontal track: planar coordinates X (north) and Y (east) [m] whose second derivatives are
  sums of sin^4 acceleration pulses, ``A sin^4(pi (t - s) / P)`` on ``[s, s + P]`` along a
  direction fixed per pulse, either along the velocity at the pulse's start (speeding up,
  braking) or across it (turns: the heading follows the velocity, so a lateral pulse is a
  yaw-rate pulse of about ``A / V``).  Their first and second integrals are closed forms.
  Geodetic position ``lat = lat0 + X / R0``, ``lon = lon0 + Y / (R0 cos lat0)``.
* Hills: the height is a sum of sinusoids.
* Attitude: yaw and pitch along the velocity (yaw = atan2(v_e, v_n), pitch =
  atan2(-v_d, hypot(v_n, v_e)), no side slip), roll = a lean into each turn (a sin^n pulse over
  the turn's window) plus short sin^n bumps and a slow sinusoid; n = ``roll_power``, 5 by
  default.
* Velocity and acceleration in NED from the geodetic rates and the WGS-84 radii (and their
  latitude derivatives), written out here; the body rate from the Euler-angle rates.

The ideal IMU follows from the navigation-frame equations of motion, with WGS-84 normal
gravity, Earth and transport rate all taken from the dataset contract's constants
(:data:`imusim.core.contract.CONVENTIONS`), not from :mod:`imusim.nav.earth`:

    f^n = dv^n/dt - g^n + (Omega_en + 2 Omega_ie) v^n,   f_ib^b = C_n^b f^n,
    w_ib^b = w_nb^b + C_n^b (w_ie^n + w_en^n).

The pulses' edges are the motion's breakpoints, where a derivative jumps, as in real data: the
sin^4 acceleration pulses make f (and the yaw rate) C^3; sin^5 roll pulses make the roll rate
C^3 too, so every rate is C^3 ("smooth pulses").  ``roll_power=4`` gives C^2 roll rates (the
kinks of imusim's own ramps) and ``roll_power=1`` rates that jump, for the tests at kinks.  The
increments are Gauss-Legendre quadrature per interval, on each side of a breakpoint inside it:
the rates are analytic on each piece, their fastest harmonic 5 pi / P <= 10.5 rad/s (roll
bumps of 1.5 s), so 8 nodes (exact for degree 15) at 100 Hz and 16 at low rates leave an error
far below float64 rounding (``tests/test_integrator_convergence.py`` checks them against scipy's
adaptive ``quad``).  Everything is evaluated in extended precision and rounded once.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from imusim.core.contract import CONVENTIONS, IMU_COLUMNS, TRUTH_COLUMNS

_ELL = CONVENTIONS["ellipsoid"]
_GRAV = CONVENTIONS["gravity"]
A_WGS = float(_ELL["a"])
F_WGS = float(_ELL["f"])
E2 = F_WGS * (2.0 - F_WGS)
B_WGS = A_WGS * (1.0 - F_WGS)
OMEGA = float(_ELL["omega_ie"])
GM = float(_ELL["GM"])
M_GRAV = OMEGA**2 * A_WGS**2 * B_WGS / GM  # the contract's m_definition
GAMMA_E = float(_GRAV["gamma_e"])
K_SOM = float(_GRAV["k"])

#: Reference radius of the planar coordinates [m] (any constant would do).
R0 = 6371000.0

#: Working precision: the x87 extended type where numpy has it (64-bit mantissa).  The truth is
#: rounded to float64 once, at the end: float64 arithmetic on the way would leave errors of a
#: fraction of an ulp that are correlated from one epoch to the next, a bias of ~1e-15 m/s^2 in
#: the vertical specific force that the free-inertial height (e-folding in 570 s) turns into
#: 1e-7 m in an hour.
_WORK = np.longdouble


def _gauss_legendre(n, work=_WORK):
    """n-point Gauss-Legendre nodes and weights on [-1, 1] in the working precision (Newton
    steps from numpy's float64 nodes)."""
    x = np.polynomial.legendre.leggauss(n)[0].astype(work)
    for _ in range(3):
        p0, p1 = np.ones_like(x), x
        for k in range(2, n + 1):
            p0, p1 = p1, ((2 * k - 1) * x * p1 - (k - 1) * p0) / k
        dp = n * (x * p1 - p0) / (x * x - 1)
        x = x - p1 / dp
    p0, p1 = np.ones_like(x), x
    for k in range(2, n + 1):
        p0, p1 = p1, ((2 * k - 1) * x * p1 - (k - 1) * p0) / k
    dp = n * (x * p1 - p0) / (x * x - 1)
    return x, 2 / ((1 - x * x) * dp * dp)


class _Pulses:
    """Sums of pulses ``w_c sin^n(pi (t - s) / P)`` on ``[s, s + P]`` per channel c.

    :meth:`evaluate` gives, per channel, the pulse sum (J0), its time derivative (D) and, for
    n = 4, its first and second integrals from the pulse's start (J1, J2), in closed form.  A
    sin^n pulse is C^(n-1) at its edges: its n-th derivative jumps there.
    """

    def __init__(self, start, duration, weights, power=4, work=_WORK):
        self.n = int(power)
        self.work = work
        self.s = np.asarray(start, float)
        self.P = np.asarray(duration, float)
        self.e = self.s + self.P
        self.W = np.atleast_2d(np.asarray(weights, float))  # (channels, pulses)
        # Completed pulses contribute J1 = 3P/8 and J2 = 3P^2/16 + 3P/8 (t - e): prefix sums by
        # end time give every epoch's total at once.
        order = np.argsort(self.e, kind="stable")
        self._e_sorted = self.e[order]
        P, e = self.P.astype(work), self.e.astype(work)
        j1 = 3.0 * P / 8.0
        j2 = 3.0 * P**2 / 16.0
        Wo = self.W[:, order].astype(work)
        zero = np.zeros((self.W.shape[0], 1), work)
        self._c1 = np.hstack([zero, np.cumsum(Wo * j1[order], axis=1)])
        self._c2 = np.hstack([zero, np.cumsum(Wo * (j2 - j1 * e)[order], axis=1)])

    def evaluate(self, t):
        """J0, D, J1, J2 (channels, n) at times t, in the working precision."""
        work = self.work
        t = np.asarray(t, work)
        order = np.argsort(t, kind="stable")
        ts = t[order]
        nc = self.W.shape[0]
        J0, D, J1, J2 = (np.zeros((nc, ts.size), work) for _ in range(4))
        pi = np.arccos(work(-1.0))
        done = np.searchsorted(self._e_sorted, ts, side="right")
        J1 += self._c1[:, done]
        J2 += ts * self._c1[:, done] + self._c2[:, done]
        lo = np.searchsorted(ts, self.s, side="right")
        hi = np.searchsorted(ts, self.e, side="left")
        for k in np.nonzero(hi > lo)[0]:  # one slice per active pulse, not per sample
            sl = slice(lo[k], hi[k])
            om = pi / work(self.P[k])
            u = om * (ts[sl] - work(self.s[k]))
            su, cu = np.sin(u), np.cos(u)
            s2u = np.sin(2.0 * u)
            w = self.W[:, k : k + 1].astype(work)
            J0[:, sl] += w * su**self.n
            D[:, sl] += w * (self.n * om * su ** (self.n - 1) * cu)
            if self.n != 4:
                continue
            J1[:, sl] += w * ((3.0 * u / 8.0 - s2u / 4.0 + np.sin(4.0 * u) / 32.0) / om)
            # (cos 2u - 1) / 8 = -sin^2 u / 4 and (cos 4u - 1) / 128 = -sin^2 2u / 64: no
            # cancellation near u = 0.
            J2[:, sl] += w * ((3.0 * u**2 / 16.0 - su**2 / 4.0 + s2u**2 / 64.0) / om**2)
        inv = np.empty_like(order)
        inv[order] = np.arange(order.size)
        return tuple(x[:, inv] for x in (J0, D, J1, J2))


def _radii(lat):
    """R_M, R_N [m] and their latitude derivatives [m/rad]."""
    s, c = np.sin(lat), np.cos(lat)
    w2 = 1.0 - E2 * s * s
    w = np.sqrt(w2)
    R_N = A_WGS / w
    R_M = A_WGS * (1.0 - E2) / (w2 * w)
    dR_N = A_WGS * E2 * s * c / (w2 * w)
    dR_M = 3.0 * A_WGS * (1.0 - E2) * E2 * s * c / (w2 * w2 * w)
    return R_M, R_N, dR_M, dR_N


def _gravity(lat, h):
    """WGS-84 normal gravity [m/s^2] as the contract states it."""
    s2 = np.sin(lat) ** 2
    g0 = GAMMA_E * (1.0 + K_SOM * s2) / np.sqrt(1.0 - E2 * s2)
    return g0 * (
        1.0 - 2.0 / A_WGS * (1.0 + F_WGS + M_GRAV - 2.0 * F_WGS * s2) * h + 3.0 * h**2 / A_WGS**2
    )


def _dcm_nb(yaw, pitch, roll):
    """C_n^b (n, 3, 3) = (R_z(yaw) R_y(pitch) R_x(roll))^T."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    C = np.empty(yaw.shape + (3, 3), yaw.dtype)  # C_b^n
    C[:, 0, 0] = cy * cp
    C[:, 0, 1] = cy * sp * sr - sy * cr
    C[:, 0, 2] = cy * sp * cr + sy * sr
    C[:, 1, 0] = sy * cp
    C[:, 1, 1] = sy * sp * sr + cy * cr
    C[:, 1, 2] = sy * sp * cr - cy * sr
    C[:, 2, 0] = -sp
    C[:, 2, 1] = cp * sr
    C[:, 2, 2] = cp * cr
    return np.swapaxes(C, 1, 2)


def _quaternion(yaw, pitch, roll):
    """q_b^n, scalar first, q_w >= 0, of z-y-x Euler angles."""
    cy, sy = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
    cp, sp = np.cos(0.5 * pitch), np.sin(0.5 * pitch)
    cr, sr = np.cos(0.5 * roll), np.sin(0.5 * roll)
    q = np.stack(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ],
        -1,
    )
    return np.where(q[:, :1] < 0.0, -q, q)


class AnalyticDrive:
    """A closed-form car drive of ``duration_s`` seconds near Stuttgart, drawn from ``seed``.

    Manoeuvres at 8-33 m/s: sin^4 pulses of 3-10 s, longitudinal up to 2.5 m/s^2 and lateral up
    to 3.5 m/s^2 (yaw rates up to 0.4 rad/s), overlapping at times; hills of 4-20 m over 2-8
    minutes (pitch up to 6 deg); roll leaning 0.6 deg per m/s^2 out of turns, bumps of up to
    1.5 deg lasting 1.5-4 s.  ``precise=False`` evaluates in float64 (faster, for tests far
    above the float64 floor).
    """

    def __init__(self, duration_s=3600.0, seed=15, roll_power=5, precise=True):
        self.duration = float(duration_s)
        self.work = _WORK if precise else np.float64
        rng = np.random.default_rng(seed)
        self.lat0, self.lon0, self.h0 = math.radians(48.78), math.radians(9.18), 260.0
        self.v0 = 12.0 * np.array([math.cos(0.5), math.sin(0.5)])  # planar X, Y [m/s]
        starts, durs, ax, ay, lean = [], [], [], [], []
        t = 5.0
        while t < self.duration - 12.0:
            P = rng.uniform(3.0, 10.0)
            vel = self.v0 + self._pulse_velocity(t, starts, durs, ax, ay)
            speed = float(np.hypot(*vel))
            along = vel / speed
            kind = rng.choice(["along", "across", "both"], p=[0.35, 0.45, 0.2])
            if kind in ("along", "both"):
                a = rng.uniform(0.5, 2.5)
                # Keep the speed within city limits: the pulse changes it by 3 A P / 8.
                if speed > 24.0 or (speed > 12.0 and rng.random() < 0.5):
                    a = -min(a, (speed - 6.0) / (0.375 * P))
                starts.append(t), durs.append(P), ax.append(a * along[0]), ay.append(a * along[1])
                lean.append(0.0)
            if kind in ("across", "both"):
                a = rng.uniform(0.5, 3.5) * rng.choice([-1.0, 1.0])  # + = to the right
                right = np.array([-along[1], along[0]])
                starts.append(t), durs.append(P), ax.append(a * right[0]), ay.append(a * right[1])
                lean.append(-0.0105 * a)  # leans out of the turn [rad]
            t += P * rng.uniform(0.4, 1.6)
        self._acc = _Pulses(starts, durs, [ax, ay], work=self.work)
        nb = int(self.duration / 9.0)
        bs = np.sort(rng.uniform(2.0, self.duration - 5.0, nb))
        bd = rng.uniform(1.5, 4.0, nb)
        br = rng.uniform(0.004, 0.026, nb) * rng.choice([-1.0, 1.0], nb)
        self._roll = _Pulses(np.concatenate([starts, bs]), np.concatenate([durs, bd]),
                             [np.concatenate([lean, br])], roll_power, self.work)  # fmt: skip
        self.hills = [
            (rng.uniform(4.0, 20.0), 2.0 * math.pi / rng.uniform(120.0, 480.0), rng.uniform(0, 6.3))
            for _ in range(4)
        ]
        self.camber = (0.004, 2.0 * math.pi / 47.0)
        edges = np.concatenate([self._acc.s, self._acc.e, self._roll.s, self._roll.e])
        self.breakpoints = np.unique(edges[(edges > 0.0) & (edges < self.duration)])
        self.segment_starts = np.unique(np.concatenate([[0.0], self._acc.s]))
        speed = np.hypot(*self.planar(np.linspace(0.0, self.duration, 20001))[1])
        if not speed.min() > 3.0:
            raise ValueError(f"seed {seed}: the drive slows to {speed.min():.2f} m/s")

    @staticmethod
    def _pulse_velocity(t, starts, durs, ax, ay):
        if not starts:
            return np.zeros(2)
        _, _, J1, _ = _Pulses(starts, durs, [ax, ay]).evaluate(np.array([t]))
        return J1[:, 0]

    def planar(self, t):
        """X, Y [m], their rates [m/s] and second derivatives [m/s^2], each (2, n)."""
        t = np.asarray(t, self.work)
        J0, _, J1, J2 = self._acc.evaluate(t)
        pos = self.v0[:, None] * t + J2
        return pos, self.v0[:, None] + J1, J0

    def state(self, t):
        """Truth and ideal IMU at times t (n,): a dict of arrays in the working precision."""
        t = np.asarray(t, self.work)
        (X, Y), (Xd, Yd), (Xdd, Ydd) = self.planar(t)
        c0 = math.cos(self.lat0)
        lat = self.lat0 + X / R0
        lon = self.lon0 + Y / (R0 * c0)
        lat_d, lon_d = Xd / R0, Yd / (R0 * c0)
        lat_dd, lon_dd = Xdd / R0, Ydd / (R0 * c0)
        h, h_d, h_dd = np.full_like(t, self.h0), np.zeros_like(t), np.zeros_like(t)
        for amp, om, ph in self.hills:
            h += amp * np.sin(om * t + ph)
            h_d += amp * om * np.cos(om * t + ph)
            h_dd -= amp * om**2 * np.sin(om * t + ph)
        R_M, R_N, dR_M, dR_N = _radii(lat)
        cl, sl = np.cos(lat), np.sin(lat)
        v = np.stack([(R_M + h) * lat_d, (R_N + h) * cl * lon_d, -h_d], -1)
        a = np.stack(
            [
                (dR_M * lat_d + h_d) * lat_d + (R_M + h) * lat_dd,
                (dR_N * lat_d + h_d) * cl * lon_d
                - (R_N + h) * sl * lat_d * lon_d
                + (R_N + h) * cl * lon_dd,
                -h_dd,
            ],
            -1,
        )
        vh2 = v[:, 0] ** 2 + v[:, 1] ** 2
        vh = np.sqrt(vh2)
        yaw = np.arctan2(v[:, 1], v[:, 0])
        pitch = np.arctan2(-v[:, 2], vh)
        yaw_d = (v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0]) / vh2
        vh_d = (v[:, 0] * a[:, 0] + v[:, 1] * a[:, 1]) / vh
        pitch_d = (-a[:, 2] * vh + v[:, 2] * vh_d) / (vh2 + v[:, 2] ** 2)
        J0, D, _, _ = self._roll.evaluate(t)
        ra, rom = self.camber
        roll = J0[0] + ra * np.sin(rom * t)
        roll_d = D[0] + ra * rom * np.cos(rom * t)
        sp, cp = np.sin(pitch), np.cos(pitch)
        sr, cr = np.sin(roll), np.cos(roll)
        w_nb = np.stack(
            [
                roll_d - yaw_d * sp,
                pitch_d * cr + yaw_d * sr * cp,
                -pitch_d * sr + yaw_d * cr * cp,
            ],
            -1,
        )
        w_ie = np.stack([OMEGA * cl, np.zeros_like(t), -OMEGA * sl], -1)
        w_en = np.stack(
            [v[:, 1] / (R_N + h), -v[:, 0] / (R_M + h), -v[:, 1] * sl / cl / (R_N + h)], -1
        )
        f_n = a + np.cross(w_en + 2.0 * w_ie, v)
        f_n[:, 2] -= _gravity(lat, h)
        C_nb = _dcm_nb(yaw, pitch, roll)
        f_b = np.einsum("nij,nj->ni", C_nb, f_n)
        w_b = w_nb + np.einsum("nij,nj->ni", C_nb, w_ie + w_en)
        return {
            "t": t,
            "lat": lat,
            "lon": lon,
            "alt": h,
            "v_ned": v,
            "a_ned": a,
            "yaw": yaw,
            "pitch": pitch,
            "roll": roll,
            "q": _quaternion(yaw, pitch, roll),
            "f_b": f_b,
            "w_b": w_b,
        }

    def rates(self, t):
        """f_ib^b [m/s^2] and w_ib^b [rad/s] at times t, each (n, 3)."""
        s = self.state(t)
        return s["f_b"], s["w_b"]

    def increments(self, t0, t1, nodes=None):
        """Integrals of f_ib^b and w_ib^b over (t0, t1] per interval, each (n, 3).

        Gauss-Legendre with ``nodes`` points (default: 8 for intervals up to 12 ms, else 16) on
        each part of an interval that the breakpoints split.
        """
        t0, t1 = np.asarray(t0, float), np.asarray(t1, float)
        if nodes is None:
            nodes = 8 if float(np.max(t1 - t0, initial=0.0)) <= 0.012 else 16
        x, wts = _gauss_legendre(nodes, self.work)
        bp = self.breakpoints
        first = np.searchsorted(bp, t0, side="right")
        last = np.searchsorted(bp, t1, side="left")
        whole = np.nonzero(last <= first)[0]
        lo, hi, owner = [t0[whole]], [t1[whole]], [whole]
        for k in np.nonzero(last > first)[0]:  # one pass per breakpoint, not per sample
            edges = np.concatenate([[t0[k]], bp[first[k] : last[k]], [t1[k]]])
            lo.append(edges[:-1]), hi.append(edges[1:]), owner.append(np.full(edges.size - 1, k))
        lo, hi, owner = (np.concatenate(z) for z in (lo, hi, owner))
        lo, hi = lo.astype(self.work), hi.astype(self.work)
        half = 0.5 * (hi - lo)
        tn = (0.5 * (lo + hi))[:, None] + half[:, None] * x[None, :]
        f, w = self.rates(tn.ravel())
        wt = (half[:, None] * wts[None, :]).ravel()[:, None]
        dv = np.zeros((t0.size, 3), self.work)
        dth = np.zeros((t0.size, 3), self.work)
        own = np.repeat(owner, nodes)
        np.add.at(dv, own, wt * f)
        np.add.at(dth, own, wt * w)
        return dv, dth

    def window(self, t, t_before=None):
        """Truth columns (the contract's, ideal IMU) at epochs t; increments from t_before."""
        t = np.asarray(t, float)
        s = self.state(t)
        prev = np.concatenate([[t[0] if t_before is None else t_before], t[:-1]])
        dv, dth = self.increments(prev, t)
        if t_before is None:
            dv[0] = dth[0] = 0.0
        cols = {"t": t, "lat": s["lat"], "lon": s["lon"], "alt": s["alt"]}
        for i, c in enumerate("ned"):
            cols[f"v_{c}"] = s["v_ned"][:, i]
        cols.update(roll=s["roll"], pitch=s["pitch"], yaw=s["yaw"])
        for i, c in enumerate("wxyz"):
            cols[f"q_{c}"] = s["q"][:, i]
        for name, arr in (("f", s["f_b"]), ("w", s["w_b"]), ("dv", dv), ("dtheta", dth)):
            for i, ax in enumerate("xyz"):
                cols[f"{name}_{ax}"] = arr[:, i]
        for b in ("b_a", "b_g"):
            for ax in "xyz":
                cols[f"{b}_{ax}"] = np.zeros_like(t)
        # Rounded to float64 once, here.
        return {k: np.asarray(v, dtype=np.float64) for k, v in cols.items()}

    def epochs(self, rate_hz):
        return np.arange(int(math.floor(self.duration * rate_hz + 1e-9)) + 1) / rate_hz

    def chunks(self, rate_hz, chunk_epochs=40_000):
        """Consecutive windows of truth columns at ``rate_hz`` (for :func:`write_dataset`)."""
        n = self.epochs(rate_hz).size
        for k0 in range(0, n, chunk_epochs):
            k1 = min(k0 + chunk_epochs, n)
            t = np.arange(k0, k1) / rate_hz
            yield self.window(t, None if k0 == 0 else (k0 - 1) / rate_hz)

    def write(self, out_dir, rate_hz, chunk_epochs=40_000):
        """Write the drive as a dataset through the public writer; return its path."""
        from imusim.dataset.writer import write_dataset

        def tables():
            for cols in self.chunks(rate_hz, chunk_epochs):
                yield {
                    "truth": {k: cols[k] for k in TRUTH_COLUMNS},
                    "imu": {k: cols[k] for k in IMU_COLUMNS},
                }

        n = self.epochs(rate_hz).size
        manifest = {
            "generator": "tests/analytic_drive.py (closed form, independent of imusim's generator)",
            # No imusim profile made it; verify reads only the gravity choice and the IMU errors
            # from here (none: WGS-84 gravity, the ideal IMU).
            "profile": {"name": "analytic_drive", "imu_rate_hz": float(rate_hz)},
            "imu_rate_hz": float(rate_hz),
            "duration_s": (n - 1) / rate_hz,
            "epochs": n,
            "imu_model": "ideal (no sensor errors)",
            # The starts of the acceleration pulses only: the roll pulses' edges and the pulse
            # ends are breakpoints too, as in foreign data that lists only some of them.
            "segment_start_s": [float(x) for x in self.segment_starts],
        }
        return Path(write_dataset(out_dir, tables(), manifest, force=True))
