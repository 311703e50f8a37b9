"""The reference filter's model against independent derivations: the discretization of its
base step against Van Loan's exponential (scipy), and its receiver error states against the
generator's exact Gauss-Markov recursion (docs/score.md, "The reference filter")."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

import imusim
from imusim.analysis.filter.model import (
    Discretized,
    ProcessModel,
    initial_covariance,
    series_discretize,
    state_layout,
)
from imusim.analysis.filter.params import sensors_of
from imusim.sensors.gauss_markov import GaussMarkov


def _van_loan(F, W, dt):
    """Phi and Q_k from the 2n-wide exponential of [[-F, W], [0, F^T]] dt."""
    n = len(F)
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -F, W, F.T
    E = expm(M * dt)
    Phi = E[n:, n:].T
    return Phi, Phi @ E[:n, n:]


@pytest.mark.parametrize("dt", [1e-3, 0.1, 1.0, 7.0])
def test_series_matches_the_van_loan_exponential(dt):
    rng = np.random.default_rng(5)
    n = 12
    F = rng.standard_normal((n, n)) * 0.8  # ||F dt|| from 1e-3 to ~40: 0 to 8 doublings
    G = rng.standard_normal((n, 4))
    W = G @ np.diag([1.0, 2.0, 0.5, 3.0]) @ G.T
    Phi, Q = series_discretize(F, W, dt)
    Phi_ref, Q_ref = _van_loan(F, W, dt)
    assert np.allclose(Phi, Phi_ref, rtol=1e-11, atol=1e-12 * np.abs(Phi_ref).max())
    assert np.allclose(Q, Q_ref, rtol=1e-10, atol=1e-11 * np.abs(Q_ref).max())
    assert np.array_equal(Q, Q.T)


def test_gnss_error_states_follow_the_generators_recursion():
    """At the receiver's 5 Hz the filter's Phi and Q of a receiver error state are the
    generator's phi and q^2 (x_k = phi x_(k-1) + q w_k), and its P0 the stationary sigma^2
    the generator draws the first sample from."""
    ds = imusim.simulate("car", seed=1, duration_s=2.0)
    s = sensors_of(ds.manifest, "car")
    g = s.gnss
    lay = state_layout(gnss_pos=True)
    model = ProcessModel.build(lay, s)
    dt = 1.0 / g.rate_hz
    F = np.diag(model.rates)
    G = np.zeros((lay.n, model.Qc.shape[0]))
    G[15:, 12:] = np.eye(lay.n - 15)
    Phi, Q = Discretized(F, G, model.Qc, dt).steps(1)
    gen = GaussMarkov(
        np.random.default_rng(0),
        [g.gm_sigma_h_m, g.gm_sigma_h_m, g.gm_sigma_v_m],
        g.gm_tau_s,
        dt,
        3,
    )
    sl = lay.get("gnss_pos")
    assert np.allclose(np.diag(Phi)[sl], gen.phi, rtol=1e-14)
    assert np.allclose(np.diag(Q)[sl], gen.q**2, rtol=1e-12)
    P0 = initial_covariance(lay, s, 0.7, 80.0, {"pos_m": 1, "alt_m": 1, "vel_mps": 0.1,
                                                "tilt_rad": 1e-3, "yaw_rad": 1e-3})  # fmt: skip
    assert np.allclose(np.diag(P0)[sl], gen.sigma**2, rtol=1e-14)
    # Independent of the navigation errors in P0, as the generator's stream is of the
    # filter's initial draw.
    assert not np.any(P0[sl, :15])
    # The exact recursion: the lag-1 correlation of the stationary process is phi.
    assert math.isclose(float(gen.phi), math.exp(-dt / g.gm_tau_s), rel_tol=1e-15)
