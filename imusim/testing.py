"""Helpers for a user's own tests: the truth at a solution's epochs, the solution's errors, and
an assertion with a readable report.

A solution is a table (a pandas DataFrame or a dict of arrays) with ``t`` [s] and any of
``lat, lon`` [rad], ``alt`` [m], ``v_n, v_e, v_d`` [m/s] and ``q_w, q_x, q_y, q_z`` (scalar first,
body FRD to NED), at epochs of the dataset's truth (every IMU epoch, or any subset of them)::

    from imusim.testing import assert_navigation_close

    def test_my_strapdown(imusim_car_drive):
        solution = my_strapdown(imusim_car_drive.imu)
        assert_navigation_close(imusim_car_drive, solution, horizontal_m=1.0, attitude_rad=1e-3)
"""

from __future__ import annotations

import math

import numpy as np

from .nav.naverror import navigation_errors

__all__ = ["assert_navigation_close", "solution_errors", "truth_at"]

# Two epochs that differ by less than this are the same epoch: far below any IMU interval and
# far above the rounding of t = k / rate.
_SAME_EPOCH_S = 1e-9


def truth_at(dataset, t) -> dict[str, np.ndarray]:
    """The truth's columns at epochs ``t`` [s], which must be epochs of the truth."""
    truth_t = dataset.truth["t"].to_numpy()
    t = np.asarray(t, dtype=float)
    idx = np.clip(np.searchsorted(truth_t, t), 1, len(truth_t) - 1)
    nearest = np.where(np.abs(truth_t[idx - 1] - t) <= np.abs(truth_t[idx] - t), idx - 1, idx)
    off = np.abs(truth_t[nearest] - t)
    if off.size and off.max() > _SAME_EPOCH_S:
        k = int(np.argmax(off))
        raise ValueError(
            f"solution time t = {t[k]!r} s is not an epoch of the truth (the nearest is "
            f"{truth_t[nearest[k]]!r} s): give the solution at IMU epochs"
        )
    return {c: dataset.truth[c].to_numpy()[nearest] for c in dataset.truth.columns}


def _column(solution, name):
    try:
        return np.asarray(solution[name], dtype=float)
    except (KeyError, IndexError):
        return None


def solution_errors(dataset, solution) -> dict[str, np.ndarray]:
    """The solution minus the truth (:func:`imusim.nav.naverror.navigation_errors`), at its
    epochs."""
    t = _column(solution, "t")
    if t is None:
        raise ValueError("the solution has no column 't' (seconds since the start of the run)")
    truth = truth_at(dataset, t)
    cols = {c: _column(solution, c) for c in ("lat", "lon", "alt", "v_n", "v_e", "v_d")}
    v = None
    if all(cols[c] is not None for c in ("v_n", "v_e", "v_d")):
        v = np.stack([cols["v_n"], cols["v_e"], cols["v_d"]], axis=-1)
    q = None
    quat_cols = [_column(solution, c) for c in ("q_w", "q_x", "q_y", "q_z")]
    if all(c is not None for c in quat_cols):
        q = np.stack(quat_cols, axis=-1)
    errors = navigation_errors(
        truth, lat=cols["lat"], lon=cols["lon"], alt=cols["alt"], v_ned=v, q=q
    )
    return {"t": t, **errors}


def assert_navigation_close(
    dataset,
    solution,
    *,
    horizontal_m: float | None = None,
    vertical_m: float | None = None,
    velocity_mps: float | None = None,
    attitude_rad: float | None = None,
) -> dict[str, float]:
    """Assert that a solution stays within the given bounds of the truth at every epoch.

    Returns the worst errors (``horizontal_m``, ``vertical_m``, ``velocity_mps``,
    ``attitude_rad``: those the solution has); raises AssertionError naming each bound exceeded
    with its worst value and when it happened.
    """
    e = solution_errors(dataset, solution)
    series = {}
    if "north_m" in e and "east_m" in e:
        series["horizontal_m"] = np.hypot(e["north_m"], e["east_m"])
    if "down_m" in e:
        series["vertical_m"] = np.abs(e["down_m"])
    if "v_n_mps" in e:
        series["velocity_mps"] = np.sqrt(e["v_n_mps"] ** 2 + e["v_e_mps"] ** 2 + e["v_d_mps"] ** 2)
    if "eps_n_rad" in e:
        series["attitude_rad"] = np.sqrt(
            e["eps_n_rad"] ** 2 + e["eps_e_rad"] ** 2 + e["eps_d_rad"] ** 2
        )
    bounds = {
        "horizontal_m": horizontal_m,
        "vertical_m": vertical_m,
        "velocity_mps": velocity_mps,
        "attitude_rad": attitude_rad,
    }
    worst, failures = {}, []
    for name, bound in bounds.items():
        if bound is None:
            continue
        if name not in series:
            raise ValueError(f"a bound on {name} was given, but the solution has no such columns")
        values = series[name]
        k = int(np.nanargmax(values)) if values.size else 0
        worst[name] = float(values[k]) if values.size else 0.0
        if not np.all(np.isfinite(values)) or worst[name] > bound:
            failures.append(
                f"{name}: worst {worst[name]:.3g} at t = {e['t'][k]:.6g} s > {bound:.3g}"
            )
    for name, values in series.items():
        worst.setdefault(name, float(np.max(values)) if values.size else 0.0)
    if failures:
        raise AssertionError("navigation solution off the truth: " + "; ".join(failures))
    return {k: v for k, v in worst.items() if not math.isnan(v)}
