"""The reference filter takes no information along a direction the data cannot see.

A turn theta of the body together with both IMU triads leaves every reading as it was: the
gyros and accelerometers read (I + E) times the body's rate and specific force, and
(I + E + [theta x]) (I - [theta x]) = I + E to first order.  Without a lever arm, an odometer
or a magnetometer (which see the body and not the triads), GNSS cannot see it either.  In the
filter's state, with the attitude error eps in the navigation frame and E's residual x_E = E -
E_hat, it is v = (eps = T_b^n theta, x_Ea = x_Eg = -[theta x]).

So the body's tilt can be known no better than its prior along v: for the tilt u^T x along body
axis k (u picks eps . T_b^n e_k, and u^T v = 1 for theta = e_k), Cauchy-Schwarz gives
var(u^T x) >= (u^T v)^2 / (v^T P^-1 v), and without information along v, v^T P^-1 v stays at
most its prior's, 1 / sigma_tilt^2 + 2 / sigma_a^2 + 2 / sigma_g^2 (two off-diagonal elements
of each E, -1 and +1).  A filter that turned its estimate at each feedback but left P in the
old axes took the observed directions' information along v: on this drive its roll and pitch
sigma fell from 3.5 to 1.9 mrad at the first turn, the true error did not, and over the whole
car drive it was overconfident in attitude.  The carrying map itself is checked on its own
below: it moves V onto the turned V' and leaves the directions orthogonal to V alone.
"""

from __future__ import annotations

import copy
import functools
from pathlib import Path

import numpy as np
import pytest
import yaml

import imusim
from imusim.analysis import filter as flt
from imusim.nav import quaternion as quat

ROOT = Path(__file__).resolve().parents[1]
TILT_RAD = 5e-3
MIS_RAD = 10e-3
#: 1 / sqrt(v^T P0^-1 v), the tilt's floor (module docstring): 3.54 mrad.
FLOOR_RAD = (1.0 / TILT_RAD**2 + 4.0 / MIS_RAD**2) ** -0.5


@functools.cache
def _run():
    p = copy.deepcopy(yaml.safe_load((ROOT / "trajectories" / "car.yaml").read_text()))
    for key in ("odometer", "baro", "mag"):
        p.pop(key, None)
    p["gnss"]["lever_arm_m"] = [0.0, 0.0, 0.0]
    # The ASM330LHH's data sheet (the automotive preset's, written out so that the test does
    # not move with it): +-5 % scale factor as 3 sigma, 1 % cross-axis as 1 sigma.
    triad = {"scale_factor_ppm": 16667.0, "misalignment_mrad": MIS_RAD * 1e3}
    p["imu"] = {"grade": "automotive", "accelerometer": dict(triad), "gyroscope": dict(triad)}
    ds = imusim.simulate(p, seed=3, rate_hz=50, duration_s=150)
    opts = flt.FilterOptions(initial_sigma={"tilt_rad": TILT_RAD})
    return ds, flt.run_filter(ds, opts)


def _body_sigma(ds, sol):
    """1-sigma of the attitude error about the body's x and y axes (m, 2) [rad]."""
    truth = ds.truth.set_index("t").loc[sol.t.to_numpy()]
    C = quat.to_dcm(truth[["q_w", "q_x", "q_y", "q_z"]].to_numpy())
    P = np.empty((len(sol), 3, 3))
    for j, a in enumerate("ned"):
        P[:, j, j] = sol[f"sigma_att_{a}"].to_numpy() ** 2
    for a, b in (("n", "e"), ("n", "d"), ("e", "d")):
        i, j = "ned".index(a), "ned".index(b)
        P[:, i, j] = P[:, j, i] = sol[f"cov_att_{a}{b}"].to_numpy()
    Pb = np.einsum("kji,kjl,klm->kim", C, P, C)
    return np.sqrt(np.stack([Pb[:, 0, 0], Pb[:, 1, 1]], axis=1))


def test_the_tilt_stays_above_its_unobservable_floor():
    ds, sol = _run()
    states = sol.attrs["states"]
    assert {"E_a_xy", "E_a_yx", "E_g_xz", "E_g_zx"} <= set(states)  # v's elements are states
    yaw = np.unwrap(ds.truth["yaw"].to_numpy())
    assert np.ptp(yaw) > np.radians(80)  # the drive turns (its first junction at ~70 s)
    sigma = _body_sigma(ds, sol)
    # 2 % below the floor allows rounding; the filter that kept P in the old axes fell to 53 %.
    assert sigma.min() >= 0.98 * FLOOR_RAD, (sigma.min(axis=0), FLOOR_RAD)


@pytest.mark.parametrize("axis", [0, 1])
def test_the_floor_is_not_met_by_luck_of_the_prior(axis):
    """The bound is reached: the tilt is no worse known than the floor plus the observed
    part (within 30 % of it after the first turn), so the test above is not trivially met by a
    filter that learns nothing."""
    ds, sol = _run()
    late = sol.t.to_numpy() > 100.0
    assert _body_sigma(ds, sol)[late, axis].max() <= 1.3 * FLOOR_RAD


class _Layout:
    """Only what null_directions and carried read: the 9 navigation states, then all nine
    elements of E_a and of E_g."""

    n = 27
    Ea = Eg = tuple((i, j) for i in range(3) for j in range(3))

    @staticmethod
    def get(name):
        return {"Ea": slice(9, 18), "Eg": slice(18, 27)}.get(name)


def test_carried_moves_the_null_directions_and_nothing_else():
    from imusim.analysis.filter.unobservable import carried, null_directions

    q = quat.from_rotvec(np.array([0.02, -0.01, 1.2]))
    x = np.zeros(_Layout.n)
    x[6:9] = [3e-3, -2e-3, 8e-3]
    V = null_directions(_Layout, quat.to_dcm(q))
    turned = quat.multiply(quat.from_rotvec(-x[6:9]), q)  # the estimate after the feedback
    V_new = null_directions(_Layout, quat.to_dcm(turned))
    assert V.shape == (27, 3)
    # Each null direction, as an error of its own, becomes the turned one ...
    for k in range(3):
        v, v_new = V[:, k], V_new[:, k]
        np.testing.assert_allclose(carried(np.outer(v, v), x, _Layout, q), np.outer(v_new, v_new),
                                   atol=1e-15)  # fmt: skip
    # ... and an error Euclidean-orthogonal to them stays as it was.
    rng = np.random.default_rng(5)
    for _ in range(5):
        u = rng.standard_normal(27)
        u -= V @ np.linalg.solve(V.T @ V, V.T @ u)
        np.testing.assert_allclose(carried(np.outer(u, u), x, _Layout, q), np.outer(u, u),
                                   atol=1e-14)  # fmt: skip
    # So whatever P holds along V, it holds along the turned V' after: no information moves in.
    A = rng.standard_normal((27, 27))
    P = A @ A.T
    info = np.diag(V.T @ np.linalg.solve(P, V))
    info_new = np.diag(V_new.T @ np.linalg.solve(carried(P, x, _Layout, q), V_new))
    np.testing.assert_allclose(info_new, info, rtol=1e-9)


def test_carried_leaves_p_alone_without_the_null_directions():
    from imusim.analysis.filter.unobservable import carried

    class NoGyroMisalignment(_Layout):
        Eg = ((0, 0), (1, 1), (2, 2))  # the gyros' scale factors only: no turn is unseen

    P = np.diag(np.arange(1.0, 28.0))
    x = np.zeros(27)
    x[6:9] = [1e-3, 2e-3, 3e-3]
    assert carried(P, x, NoGyroMisalignment, np.array([1.0, 0, 0, 0])) is P
