"""The first-order recursion (imusim.sensors.gauss_markov): exact, window-free, per-axis tau."""

from __future__ import annotations

import math

import numpy as np
import pytest

from imusim.core.streams import stream
from imusim.sensors.gauss_markov import BLOCK, GaussMarkov

DT = 0.01  # s
#: tau / dt per axis: from half a sample (nearly white) to a million samples (nearly constant),
#: and 0.02 where the powers phi^m fall below the flush threshold after 7 samples.
TAU_PER_DT = np.array([0.02, 0.5, 1.0, 3.0, 30.0, 1e3, 1e4, 1e6])
SIGMA = np.array([1.0, 0.5, 2.0, 3e-5, 1.0, 4e-3, 1.0, 7.0])


def _loop(u: np.ndarray, phi, dtype=float) -> np.ndarray:
    """x_i = phi x_{i-1} + u_i from x_{-1} = 0, sample by sample, in ``dtype``."""
    phi = np.asarray(phi, dtype=dtype)
    x, out = np.zeros(u.shape[1], dtype=dtype), np.empty(u.shape, dtype=dtype)
    for i, ui in enumerate(u.astype(dtype)):
        x = phi * x + ui
        out[i] = x
    return out


def _rel(x, ref) -> np.ndarray:
    """Per axis: the largest difference relative to the largest sample."""
    ref = np.asarray(ref, dtype=float)
    return np.max(np.abs(x - ref), axis=0) / np.max(np.abs(ref), axis=0)


def _cut(gm: GaussMarkov, n: int, seed: int) -> np.ndarray:
    """``gm``'s first n samples asked for in random windows (empty to 1500, and one of 2 blocks)."""
    sizes = np.random.default_rng(seed).integers(0, 1500, 60)
    sizes[3] = 2 * BLOCK + 1
    cuts = sizes.cumsum()
    parts, i = [], 0
    for c in [*cuts[cuts < n], n]:
        parts.append(gm.next(c - i))
        i = c
    return np.concatenate(parts)


def test_per_axis_tau_matches_the_sequential_loop_from_half_a_sample_to_a_million():
    """Against the plain loop to 1e-13 of each axis's scale, over 12,000 samples (2 blocks).

    The loop's own rounding accumulates like a random walk (~1e-14 here with phi near 1), the
    blocked recursion's does not: against the same loop in extended precision (the recursion with
    the same float64 phi, evaluated ~2000 times more precisely) it is within a few 1e-16.
    """
    n = 12_000
    gm = GaussMarkov(stream(5, "gm"), SIGMA, TAU_PER_DT * DT, DT, len(SIGMA))
    x = gm.next(n)
    assert x.shape == (n, len(SIGMA)) and not x.flags.writeable
    np.testing.assert_array_equal(gm.phi, np.exp(-1.0 / TAU_PER_DT))
    np.testing.assert_allclose(gm.q, SIGMA * np.sqrt(1.0 - gm.phi**2), rtol=1e-9)
    w = stream(5, "gm").standard_normal((n, len(SIGMA)))
    u = w * gm.q
    u[0] = w[0] * SIGMA  # x_0 from the stationary distribution
    assert np.all(_rel(x, _loop(u, gm.phi)) < 1e-13)
    if np.finfo(np.longdouble).eps < 1e-18:  # x86 80-bit or quad precision
        assert np.all(_rel(x, _loop(u, gm.phi, np.longdouble)) < 2e-15)
    # The same processes one axis at a time, and cut into windows: bit for bit.
    for j in (0, 5, 7):
        alone = GaussMarkov(stream(5, "gm"), SIGMA, TAU_PER_DT[j] * DT, DT, len(SIGMA))
        assert alone.phi == math.exp(-1.0 / TAU_PER_DT[j])  # one tau: a float
    again = GaussMarkov(stream(5, "gm"), SIGMA, TAU_PER_DT * DT, DT, len(SIGMA))
    assert np.array_equal(_cut(again, n, 1), x)


def test_random_walk_is_the_running_sum_from_zero():
    n, density = 3 * BLOCK + 5, np.array([2.0, 1e-4, 0.0])
    rw = GaussMarkov.random_walk(stream(2, "rw"), density, DT, 3)
    assert rw.phi == 1.0 and rw.tau == math.inf
    x = rw.next(n)
    u = stream(2, "rw").standard_normal((n, 3)) * (density * math.sqrt(DT))
    u[0] = 0.0  # drawn and not used: the walk starts at 0
    assert np.all(x[0] == 0.0) and np.all(x[:, 2] == 0.0)
    assert np.all(_rel(x[:, :2], _loop(u, 1.0)[:, :2]) < 1e-13)
    again = GaussMarkov.random_walk(stream(2, "rw"), density, DT, 3)
    assert np.array_equal(_cut(again, n, 2), x)


def test_given_initial_state_and_zero_processes():
    x0 = np.array([3.0, -1.0])
    gm = GaussMarkov(stream(4, "gm"), [1.0, 2.0], [5.0, 0.5], 0.1, 2, initial=x0)
    x = gm.next(50)
    w = stream(4, "gm").standard_normal((50, 2))
    u = w * gm.q
    u[0] = x0  # the first normals are drawn and not used
    assert np.array_equal(x[0], x0)
    assert np.all(_rel(x, _loop(u, gm.phi)) < 1e-13)
    # sigma 0 everywhere: zeros, and nothing drawn from the stream.
    rng = stream(4, "zero")
    assert not GaussMarkov(rng, 0.0, 1.0, 0.1, 3).next(10).any()
    assert rng.standard_normal() == stream(4, "zero").standard_normal()
    assert GaussMarkov(stream(4, "gm"), 1.0, 1.0, 0.1).next(0).shape == (0, 1)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"sigma": 1.0, "tau": 0.0, "dt": 0.1},
        {"sigma": 1.0, "tau": [1.0, -1.0], "dt": 0.1},
        {"sigma": 1.0, "tau": 1.0, "dt": 0.0},
        {"sigma": [1.0, -1.0], "tau": 1.0, "dt": 0.1},
        {"sigma": 1.0, "tau": 1.0, "dt": 0.1, "initial": "zero"},
    ],
)
def test_bad_parameters_are_refused(kwargs):
    with pytest.raises(ValueError):
        GaussMarkov(stream(0, "x"), n_axes=2, **kwargs)
