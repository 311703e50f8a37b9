"""The navigation core: each interval's body increments carried through the inertial frame with
gravity, to geodetic position, NED velocity and attitude at the epochs.

Input per interval: the body's rotation dq, U [m/s] and P [m] (from
:mod:`~imusim.nav.mechanization.body` or :mod:`~imusim.nav.mechanization.coning`); the state at the
first epoch: latitude and longitude [rad], height [m], NED velocity [m/s] and q_b^n; the epochs
t [s].

The navigation core does not integrate the navigation-frame rotation step by step.  The seed's
EOM (see :func:`~imusim.nav.mechanization.rhs.navigation_rhs`) are the same equations as

    d^2 r^i / dt^2 = T_b^i f^b + G^i(r),       T_b^n = T_e^n(lat, lon) T_i^e(t) T_b^i,

where i is the inertial frame that coincides with the Earth-fixed frame e at t = 0 and the
gravitation G = g - omega_ie x (omega_ie x r) is the seed's normal gravity with the centrifugal
part removed.  Earth rate, transport rate and Coriolis are then exact (they are the change of
coordinates back to NED), the fast body part (T_b^i and the specific-force integrals) is
vectorized over all intervals, and the body attitude is a cumulative quaternion product done as
a log-depth scan.  Only gravity couples the samples; it varies slowly, so each window of epochs
is solved by a Picard iteration that converges to rounding in a few vectorized passes.  The
inertial position and velocity are carried, and their running sums taken, in extended precision
where numpy has it (:data:`_CARRY`).
"""

from __future__ import annotations

import numpy as np

from .. import earth
from .. import quaternion as quat
from .state import NavState

#: Length of a gravity window [s]; the Picard contraction per pass is ~ (2 g / R) W^2 / 2.
_WINDOW_S = 40.0


def _rz(angle, v):
    """Rotate vectors v (n, 3) about z by angle (n,) [rad] (active)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[:, 0] - s * v[:, 1], s * v[:, 0] + c * v[:, 1], v[:, 2]], -1)


def _gravitation_i(r_i, t, gravity_constant):
    """Gravitation G^i = C_e^i (g^e - omega^2 [x, y, 0]) at inertial positions [m/s^2]."""
    wt = earth.OMEGA_IE * t
    r_e = _rz(-wt, r_i)
    lat, lon, alt = earth.ecef_to_geodetic(r_e)
    gamma = earth.normal_gravity(lat, alt, gravity_constant)
    cl = np.cos(lat)
    w2 = earth.OMEGA_IE**2
    G_e = np.stack(
        [
            -gamma * cl * np.cos(lon) - w2 * r_e[:, 0],
            -gamma * cl * np.sin(lon) - w2 * r_e[:, 1],
            -gamma * np.sin(lat),
        ],
        -1,
    )
    return _rz(wt, G_e)


def _stencil_weights():
    """4-point Lagrange weights for int_0^1 G and int_0^1 (1 - x) G over one interval.

    Keyed by the offset of the first stencil point relative to the interval's start epoch
    (-1: centred, 0: at a window's start, -2: at its end).
    """
    out = {}
    for off in (-1, 0, -2):
        nodes = np.arange(off, off + 4, dtype=float)
        w1, w2 = [], []
        for j in range(4):
            others = np.delete(nodes, j)
            basis = np.polynomial.polynomial.polyfromroots(others) / np.prod(nodes[j] - others)
            i1 = np.polynomial.polynomial.polyint(basis)
            w1.append(np.polynomial.polynomial.polyval(1.0, i1))
            mom = np.polynomial.polynomial.polymul([1.0, -1.0], basis)
            w2.append(np.polynomial.polynomial.polyval(1.0, np.polynomial.polynomial.polyint(mom)))
        out[off] = (np.array(w1), np.array(w2))
    return out


_WEIGHTS = _stencil_weights()


def _gravity_quadrature(G, T):
    """Per-interval int G dt and int (t_k - s) G(s) ds from epoch samples G (m + 1, 3)."""
    m = len(G) - 1
    if m < 3:
        # Too short for a cubic: the trapezoid and its moment.
        I1 = 0.5 * T[:, None] * (G[:-1] + G[1:])
        I2 = T[:, None] ** 2 * (G[:-1] / 3.0 + G[1:] / 6.0)
        return I1, I2
    I1 = np.empty((m, 3))
    I2 = np.empty((m, 3))
    k = np.arange(m)  # interval k spans epochs k and k + 1
    off = np.full(m, -1)
    off[0] = 0
    off[-1] = -2
    for o, (w1, w2) in _WEIGHTS.items():
        sel = k[off == o]
        if sel.size == 0:
            continue
        idx = sel[:, None] + o + np.arange(4)[None, :]
        Gs = G[idx]  # (s, 4, 3)
        I1[sel] = T[sel, None] * np.einsum("j,sjc->sc", w1, Gs)
        I2[sel] = T[sel, None] ** 2 * np.einsum("j,sjc->sc", w2, Gs)
    return I1, I2


def _inertial_state(lat0, lon0, alt0, v0_ned, q0):
    """Position and velocity in the inertial frame i (= e at t = 0), and the attitude q_b^i.

    Position and velocity are in the carried precision (:data:`_CARRY`).
    """
    C_en0 = earth.dcm_ecef_to_ned(lat0, lon0)
    q_bi = quat.normalize(quat.multiply(quat.from_dcm(C_en0.T), q0))
    r0 = earth.geodetic_to_ecef(_CARRY(lat0), _CARRY(lon0), _CARRY(alt0))
    v0 = C_en0.T.astype(_CARRY) @ np.asarray(v0_ned, _CARRY) + np.cross(_OMEGA.astype(_CARRY), r0)
    return r0, v0, q_bi


_OMEGA = np.array([0.0, 0.0, earth.OMEGA_IE])
#: Precision of the carried inertial position and velocity and of their running sums: the x87
#: extended type where numpy has one (else float64).  In float64 a position of 6.4e6 m carries
#: rounding of up to 4.7e-10 m at every window join and in the initial conversion from geodetic
#: coordinates; its vertical part feeds the free-inertial height instability (e-folding in
#: 570 s), which grows it 280-fold over an hour, to ~2e-7 m.  Only the carried state and the
#: sums are extended; everything vectorized over samples stays float64.
_CARRY = np.longdouble


def _propagate(t, dq, U, P, r0, v0, q_bi0, gravity_constant):
    """Inertial position, velocity and body attitude at epochs t from the state at t[0].

    dq, U, P are the body increments of the intervals between the epochs (len(t) - 1 rows).
    r0, v0 (and the returned last position and velocity) are in the carried precision; the
    arrays returned are float64.
    """
    n = len(t)
    wt = earth.OMEGA_IE * t
    q_bi = quat.normalize(quat.cumulative_product(np.vstack([q_bi0[None, :], dq])))
    # Specific-force integrals in the inertial frame.
    Ui = quat.rotate(q_bi[:-1], U)
    Pi = quat.rotate(q_bi[:-1], P)
    T = np.diff(t)
    r = np.empty((n, 3))
    v = np.empty((n, 3))
    r[0], v[0] = r0, v0
    r_k, v_k = np.asarray(r0, _CARRY), np.asarray(v0, _CARRY)
    win = max(8, int(round(_WINDOW_S / max(np.median(T), 1e-9)))) if n > 1 else 1
    k0 = 0
    while k0 < n - 1:
        k1 = min(k0 + win, n - 1)
        if n - 1 - k1 < 4:
            k1 = n - 1
        sl = slice(k0, k1 + 1)
        Tw = T[k0:k1, None].astype(_CARRY)
        tw = t[sl]
        # First guess: gravity fixed to the Earth at the window's start, rotating with it.
        G_e0 = _rz(
            -wt[k0 : k0 + 1], _gravitation_i(r[k0 : k0 + 1], t[k0 : k0 + 1], gravity_constant)
        )
        G = _rz(wt[sl], np.repeat(G_e0, k1 - k0 + 1, axis=0))
        disp = None
        for _ in range(40):
            I1, I2 = _gravity_quadrature(G, T[k0:k1])
            # Velocity change and displacement from the window's start, summed in the carried
            # precision.
            dvel = np.cumsum((Ui[k0:k1] + I1).astype(_CARRY), axis=0)
            vel_prev = np.vstack([np.zeros((1, 3), _CARRY), dvel[:-1]])
            step = (v_k + vel_prev) * Tw + (Pi[k0:k1] + I2)
            new = np.cumsum(step, axis=0)
            change = np.inf if disp is None else float(np.max(np.abs(new - disp)))
            disp = new
            if change < 1e-9:
                break
            r[k0 + 1 : k1 + 1] = r_k + disp
            G = _gravitation_i(r[sl], tw, gravity_constant)
        r[k0 + 1 : k1 + 1] = r_k + disp
        v[k0 + 1 : k1 + 1] = v_k + dvel
        r_k, v_k = r_k + disp[-1], v_k + dvel[-1]
        k0 = k1
    return r, v, q_bi, r_k, v_k


def _nav_state(t, r, v, q_bi):
    """Geodetic position, NED velocity and q_b^n from the inertial solution."""
    n = len(t)
    wt = earth.OMEGA_IE * t
    r_e = _rz(-wt, r)
    v_e = _rz(-wt, v) - quat.cross(_OMEGA, r_e)
    lat, lon, alt = earth.ecef_to_geodetic(r_e)
    C_en = earth.dcm_ecef_to_ned(lat, lon)
    v_ned = np.einsum("nij,nj->ni", C_en, v_e)
    q_ei = np.zeros((n, 4))  # C_i^e = R_z(-omega t)
    q_ei[:, 0] = np.cos(0.5 * wt)
    q_ei[:, 3] = -np.sin(0.5 * wt)
    q_en = quat.from_dcm(C_en)
    q = quat.multiply(q_en, quat.multiply(q_ei, q_bi))
    return NavState(t, lat, lon, alt, v_ned, quat.canonical(quat.normalize(q)))
