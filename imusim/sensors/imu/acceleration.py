"""Acceleration effects of a real IMU: the gyros' g- and g^2-sensitivity, the accelerometers'
scale-factor nonlinearity, asymmetry and cross-axis coupling; and the gyros' own nonlinearity,
which acts on the rate as the accelerometers' acts on the force, and the gyros' scale-factor
g-sensitivity (docs/imu-physics.md).

With ``f`` the true specific force at the sensor [m/s^2] and ``w`` the true rate [rad/s] (body
axes), per axis i:

    gyro i:           w_i += sum_j G_ij f_j + sum_j G2_ij f_j^2 + K2g_i w_i^2
                             + w_i sum_j S_ij f_j
    accelerometer i:  f_i += K2_i f_i^2 + (A_i / 2) |f_i| + sum_{j != i} C_ij f_i f_j

``G`` [rad/s per m/s^2] is the g-sensitivity (a full 3x3: a gyro feels the force along its own
axis and across it), ``G2`` [rad/s per (m/s^2)^2] the g^2-sensitivity, which rectifies
vibration: a tone of amplitude a along j adds the mean G2_ij a^2 / 2.  ``K2`` is the
second-order nonlinearity (ppm/g and ug/g^2 are the same coefficient), ``A`` the scale-factor
asymmetry (SF+ - SF-) / SF: the scale factor is (1 + A/2) for positive inputs and (1 - A/2) for
negative ones.  ``C`` couples the product of an axis's input with the others'.  ``K2g`` is
the gyros' second-order nonlinearity [1/(rad/s)] (ppm/(deg/s)), ``S`` [1/(m/s^2)] their
scale factor's change with the specific force (ppm/g; a full 3x3 as G).

The rate samples get the terms of f(t_k) exactly.  The increments get the linear term exactly
(``G dv``: the integral of G f is G times the integral of f) and the non-linear terms by the
trapezoid of their values at the epochs, the convention of the bias terms; with a sampling
chain (:mod:`imusim.sensors.imu.sampling`) every term is applied to the internal samples before
the digital filter instead, as in the part, so that vibration above the bandwidth is still
rectified.
"""

from __future__ import annotations

import numpy as np

__all__ = ["AccelerationEffects"]


class AccelerationEffects:
    """The acceleration terms of a run, their coefficients drawn (or given) once per run.

    Parameters
    ----------
    gyro, accel : dict
        SI coefficients as drawn: ``g_sensitivity``, ``g2_sensitivity``,
        ``scale_factor_g_sensitivity`` (3x3 arrays) and ``nonlinearity`` (3,) for the gyros;
        ``nonlinearity``, ``asymmetry`` (3,) and ``cross_coupling`` (3x3, zero diagonal) for
        the accelerometers.  Absent keys are off.
    dt : float
        The output interval [s] (for the trapezoid of the non-linear terms).
    """

    def __init__(self, gyro: dict, accel: dict, dt: float):
        self.G = gyro.get("g_sensitivity")
        self.G2 = gyro.get("g2_sensitivity")
        self.K2g = gyro.get("nonlinearity")
        self.S = gyro.get("scale_factor_g_sensitivity")
        self.K2 = accel.get("nonlinearity")
        self.A = accel.get("asymmetry")
        self.C = accel.get("cross_coupling")
        self.dt = float(dt)
        self.f_prev = None  # the true specific force at the epoch before the window
        self.w_prev = None  # and the true rate

    @property
    def active(self) -> bool:
        terms = (self.G, self.G2, self.K2g, self.S, self.K2, self.A, self.C)
        return any(v is not None for v in terms)

    def gyro_terms(self, f: np.ndarray, w: np.ndarray, linear: bool = True) -> np.ndarray | None:
        """What the gyros add for a specific force f and a rate w (3, n); ``linear`` False
        leaves out G f."""
        out = None
        if linear and self.G is not None:
            out = self.G @ f
        if self.G2 is not None:
            sq = self.G2 @ (f * f)
            out = sq if out is None else out + sq
        if self.K2g is not None:
            own = self.K2g[:, None] * w * w
            out = own if out is None else out + own
        if self.S is not None:
            sf = w * (self.S @ f)
            out = sf if out is None else out + sf
        return out

    def accel_terms(self, f: np.ndarray) -> np.ndarray | None:
        """What the accelerometers add for a specific force f (3, n)."""
        out = None
        if self.K2 is not None:
            out = self.K2[:, None] * f * f
        if self.A is not None:
            a = 0.5 * self.A[:, None] * np.abs(f)
            out = a if out is None else out + a
        if self.C is not None:
            c = f * (self.C @ f)  # C has a zero diagonal: sum_{j != i} C_ij f_i f_j
            out = c if out is None else out + c
        return out

    def on_samples(self, f: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Internal samples (3, n) of a sampling chain with the terms added (new arrays)."""
        dw = self.gyro_terms(f, w)
        df = self.accel_terms(f)
        return (f if df is None else f + df), (w if dw is None else w + dw)

    def apply(self, k0: int, imu: dict) -> None:
        """Add the terms to a window's output-rate columns of ``imu`` (replaced, not changed)."""
        f = np.stack([imu[f"f_{a}"] for a in "xyz"])
        w = np.stack([imu[f"w_{a}"] for a in "xyz"])
        prev = f[:, :1] if self.f_prev is None else self.f_prev[:, None]
        prev_w = w[:, :1] if self.w_prev is None else self.w_prev[:, None]
        self.f_prev, self.w_prev = f[:, -1].copy(), w[:, -1].copy()
        both = np.concatenate([prev, f], axis=1)  # f at t_{k-1} and t_k of each interval
        both_w = np.concatenate([prev_w, w], axis=1)
        # the non-linear terms, then the linear one
        gyro = self.gyro_terms(both, both_w, linear=False)
        if self.G is not None:
            dv = np.stack([imu[f"dv_{a}"] for a in "xyz"])
            lin_rate, lin_inc = self.G @ f, self.G @ dv  # exact: G is linear
        else:
            lin_rate = lin_inc = None
        for rate, inc, nonlinear, lin in (
            ("w", "dtheta", gyro, (lin_rate, lin_inc)),
            ("f", "dv", self.accel_terms(both), (None, None)),
        ):
            if nonlinear is None and lin[0] is None:
                continue
            R = np.stack([imu[f"{rate}_{a}"] for a in "xyz"])
            D = np.stack([imu[f"{inc}_{a}"] for a in "xyz"])
            if lin[0] is not None:
                R, D = R + lin[0], D + lin[1]
            if nonlinear is not None:
                trap = 0.5 * self.dt * (nonlinear[:, :-1] + nonlinear[:, 1:])
                if k0 == 0:
                    trap[:, 0] = 0.0  # row 0 has no interval
                R, D = R + nonlinear[:, 1:], D + trap
            for i, a in enumerate("xyz"):
                imu[f"{rate}_{a}"], imu[f"{inc}_{a}"] = R[i], D[i]
