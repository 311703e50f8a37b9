"""The filter's initial state: the position from the first fix, the rest drawn from P0.

**Why the first fix.**  A GNSS/INS filter has no truth to start from: it takes its position
from the first fix, and its position error is then the fix's own, e_p = g_0 + w_0 (the
receiver's Gauss-Markov error and its white noise), plus the lever arm's share of the attitude
error.  Drawn instead from P0 about the truth, the start would add a position error of its own
that the fixes cannot remove either (they measure the position plus the receiver's slow error,
and only the receiver's decay separates the two): each run would then carry two held draws, the
receiver's and the filter's, where a real filter has one.

With the antenna at l (body FRD) the IMU is at p = a - T_b^n l, and the start is
p_hat = (fix - offset) - T_hat l with T_hat = (I + [eps x]) T_b^n, so

    e_p = g_0 + w_0 + [(T_b^n l) x] eps      (NED metres),

and P0 holds it exactly: P_pp = R_w + sigma_g^2 + A P_eps A^T, A = [(T_b^n l) x], P_p,eps =
A P_eps, and with the receiver's error as a state (x_g = g - g_hat = g_0 at the start)
P_p,g = sigma_g^2; without it sigma_g^2 is part of the fix's white noise, as in its R.  The
fix used to start is not used again as a measurement.  The velocity and the attitude are drawn
from P0 about the truth (the dataset has no alignment phase), with the run's seed.

The start falls back to the draw for the position too when there is no valid fix at the first
IMU epoch, or the receiver has its own clock (its stamp is then not the IMU's instant).
"""

from __future__ import annotations

import numpy as np

from ...nav import earth
from ...nav import quaternion as quat
from .measurements import skews
from .mechanize import Estimate
from .model import ATT, POS, VEL

__all__ = ["initial_estimate", "start_from_fix"]


def initial_estimate(first, P0, seed, s) -> Estimate:
    """The truth's first row plus a navigation error drawn from P0 (position, velocity,
    attitude)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x1F11]))
    dx = rng.multivariate_normal(np.zeros(9), P0[:9, :9], method="cholesky")
    q_true = np.array([float(first[c]) for c in ("q_w", "q_x", "q_y", "q_z")])
    est = Estimate(
        lat=float(first["lat"]) + dx[0],
        lon=float(first["lon"]) + dx[1],
        alt=float(first["alt"]) + dx[2],
        v=np.array([float(first[c]) for c in ("v_n", "v_e", "v_d")]) + dx[VEL],
        q=quat.canonical(quat.multiply(quat.from_rotvec(dx[ATT]), q_true)),
    )
    for name, triad in (("a", s.acc), ("g", s.gyro)):
        if triad.fixed:  # known values: the filter starts from them
            setattr(est, f"b{name}_on", triad.turn_on.copy())
            setattr(est, f"E{name}", triad.E.copy())
    if s.gyro.fixed:
        est.Gg = s.gyro.G.copy()
    est.Na = s.acc.N.copy() if s.acc.fixed else est.Na
    est.Ng = s.gyro.N.copy() if s.gyro.fixed else est.Ng
    est.Nw = s.gyro.Nw.copy() if s.gyro.fixed else est.Nw
    est.Sg = s.gyro.S.copy() if s.gyro.fixed else est.Sg
    est.ba_gm = np.zeros((s.acc.components, 3))
    est.bg_gm = np.zeros((s.gyro.components, 3))
    return est


def start_from_fix(est: Estimate, P, fix, first, lay, s) -> np.ndarray:
    """Put the estimate's position at the fix ``fix`` (lat, lon [rad], alt [m] of the antenna
    at the first epoch) and return P0 with the position rows of the module docstring."""
    g = s.gnss
    C_true = quat.to_dcm(np.array([float(first[c]) for c in ("q_w", "q_x", "q_y", "q_z")]))
    lever = np.asarray(g.lever_arm_m, dtype=float)
    arm_hat = quat.to_dcm(est.q) @ lever
    offset = np.asarray(g.offset_m, dtype=float)
    lat, alt = float(fix[0]), float(fix[2])
    r_m, r_n = earth.radii(lat)
    rm, rn = r_m + alt, (r_n + alt) * np.cos(lat)
    est.lat = lat - (arm_hat[0] + offset[0]) / rm
    est.lon = float(quat.wrap_pi(float(fix[1]) - (arm_hat[1] + offset[1]) / rn))
    est.alt = alt + arm_hat[2] + offset[2]

    white = np.array([g.sigma_h_m, g.sigma_h_m, g.sigma_v_m]) ** 2
    slow = np.array([g.gm_sigma_h_m, g.gm_sigma_h_m, g.gm_sigma_v_m]) ** 2
    block = lay.get("gnss_pos")
    A = skews(C_true @ lever)
    # The state's position is (d_lat, d_lon, d_h): T maps NED metres to it.
    r_m0, r_n0 = earth.radii(est.lat)
    T = np.diag([1.0 / (r_m0 + est.alt), 1.0 / ((r_n0 + est.alt) * np.cos(est.lat)), -1.0])
    P = P.copy()
    P[POS, :] = 0.0
    P[:, POS] = 0.0
    P_att = P[ATT, ATT]
    S = np.diag(white + slow) + A @ P_att @ A.T
    P[POS, POS] = T @ S @ T
    P[POS, ATT] = T @ A @ P_att
    P[ATT, POS] = P[POS, ATT].T
    if block is not None:
        P[POS, block] = T @ np.diag(slow)
        P[block, POS] = P[POS, block].T
    return P
