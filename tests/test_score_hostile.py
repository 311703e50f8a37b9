"""imusim score against impossible and hostile solutions: every corruption of a valid solution
either scores (to finite numbers) or is one paragraph and exit 2, never a traceback; user files
that are FIFOs or devices are refused at once, never waited on or read without end."""

from __future__ import annotations

import functools
import json
import math
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import imusim
from imusim.analysis.score import score as sc
from imusim.analysis.score.covariance import cholesky_pivots, first_not_positive_definite

NAV = ("lat", "lon", "alt", "v_n", "v_e", "v_d", "q_w", "q_x", "q_y", "q_z")
SIGMA = {"pos": 2.0, "v": 0.1, "att": 0.01}  # 1-sigma per block [m, m/s, rad]
RHO = {"ne": 0.3, "nd": -0.2, "ed": 0.1}  # correlations of each block's covariance
ROWS = 12


@functools.cache
def car():
    """The car drive's first 30 s at 20 Hz (ideal IMU: the truth is what is scored)."""
    return imusim.simulate("car", rate_hz=20.0, duration_s=30.0, imu="ideal")


def valid_solution() -> pd.DataFrame:
    """The truth at ROWS epochs with a positive-definite covariance per block (the correlations
    of RHO: their correlation matrix has eigenvalues 0.62, 1.07, 1.31)."""
    s = car().truth[["t", *NAV]].iloc[::20].iloc[:ROWS].reset_index(drop=True)
    for block, sigma in SIGMA.items():
        for a in "ned":
            s[f"sigma_{block}_{a}"] = sigma
        for pair, rho in RHO.items():
            s[f"cov_{block}_{pair}"] = rho * sigma * sigma
    return s


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("hostile") / "ds"
    car().to_parquet(out)
    return out


def cli():
    from imusim.cli import main

    return main


def _numbers(obj):
    """Every number of a JSON-ready summary."""
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, (list, tuple)):
        for v in obj:
            yield from _numbers(v)
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield obj


def _block_matrix(frame, block, row):
    """A block's covariance at a row, built here from the columns (independently of the
    reader): the diagonal from the sigma columns, the rest from the cov columns."""
    s = [float(frame.at[row, f"sigma_{block}_{a}"]) for a in "ned"]
    P = np.diag(np.square(s))
    for (i, j), pair in (((0, 1), "ne"), ((0, 2), "nd"), ((1, 2), "ed")):
        P[i, j] = P[j, i] = float(frame.at[row, f"cov_{block}_{pair}"])
    return P


def _correlation_eigenvalues(P):
    """The eigenvalues of P's correlation matrix (numpy's eigvalsh): P is positive definite
    exactly when they all are, and unlike P's own they do not drown in a sigma of 1e6 next to
    one of 0.01."""
    d = np.sqrt(np.diag(P))
    return np.linalg.eigvalsh(P / np.outer(d, d))


# -- random corruptions --------------------------------------------------------------------------
COLUMNS = ["lat", "lon", "alt"] + [
    f"{kind}_{block}_{x}"
    for block in SIGMA
    for kind, axes in (("sigma", "ned"), ("cov", ("ne", "nd", "ed")))
    for x in axes
]
VALUES = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 1e300, -1e300, 0.0, -1.0, 1e-300, "text"]),
    st.floats(allow_nan=False, allow_infinity=False, width=64),
)


def _must_refuse(column, value, frame, row) -> bool | None:
    """True when the corrupted solution cannot be scored, False when it must be, None when either
    is right (a value near a bound), derived from the physics, not from the reader."""
    if isinstance(value, str) or not math.isfinite(value):
        return True
    if column == "lat":
        return None if abs(abs(value) - math.pi / 2) < 1e-9 else abs(value) > math.pi / 2
    if column == "lon":
        return None if abs(abs(value) - 2 * math.pi) < 1e-9 else abs(value) > 2 * math.pi
    if column == "alt":
        return abs(value) > 1e7 if abs(abs(value) - 1e7) > 1 else None
    block = column.split("_")[1]
    if column.startswith("sigma") and value <= 0:
        return True
    if column.startswith("sigma") and not 1e-14 < value < 1e9:
        return None  # the reader's bounds [1e-15, 1e10], with a margin either side
    if column.startswith("cov") and abs(value) > 1e19:
        return None
    eig = _correlation_eigenvalues(_block_matrix(frame, block, row))
    if abs(eig[0]) < 1e-9:
        return None  # singular to rounding: either answer is right
    return bool(eig[0] < 0)


def _check_refusal(err: str, column):
    assert "\n" not in err and "Traceback" not in err, err
    assert "np.float64" not in err and "np.int64" not in err, err
    assert column in err or "covariance" in err, err


@settings(
    max_examples=80,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(column=st.sampled_from(COLUMNS), row=st.integers(0, ROWS - 1), value=VALUES)
def test_a_corrupted_value_scores_or_is_one_paragraph(column, row, value):
    frame = valid_solution()
    frame[column] = frame[column].astype(object)
    frame.at[row, column] = value
    refuse = _must_refuse(column, value, frame, row)
    try:
        result = sc.score(car(), frame)
    except sc.SolutionError as exc:
        event("refused")
        assert refuse is not False, f"{column}={value!r} refused: {exc}"
        _check_refusal(str(exc), column)
        if refuse and "covariance" not in str(exc):
            assert f"row {row + 1}" in str(exc), str(exc)  # rows counted from 1
        return
    event("scored")
    assert refuse is not True, f"{column}={value!r} at row {row} was scored"
    numbers = list(_numbers(result.summary))
    assert numbers and all(math.isfinite(x) for x in numbers)
    for block, x in result.nees.items():
        assert np.all(np.isfinite(x)) and np.all(x >= 0), block


@settings(max_examples=40, deadline=None)
@given(
    block=st.sampled_from(list(SIGMA)),
    row=st.integers(0, ROWS - 1),
    rho=st.floats(-3.0, 3.0),
    pair=st.sampled_from(list(RHO)),
)
def test_a_correlation_makes_the_covariance_indefinite_or_not(block, row, rho, pair):
    """A correlation replaced: refused exactly when the matrix has an eigenvalue <= 0 (numpy's
    eigvalsh, not the reader's Cholesky), with the row counted from 1."""
    frame = valid_solution()
    sigma = SIGMA[block]
    frame.loc[row, f"cov_{block}_{pair}"] = rho * sigma * sigma
    eig = _correlation_eigenvalues(_block_matrix(frame, block, row))
    if abs(eig[0]) < 1e-9:
        return  # singular to rounding: either answer is right
    if eig[0] > 0:
        event("positive definite")
        sc.score(car(), frame)
        return
    event("indefinite")
    with pytest.raises(sc.SolutionError) as info:
        sc.score(car(), frame)
    message = str(info.value)
    assert f"the {block} covariance" in message and f"row {row + 1}" in message, message
    assert "positive definite" in message and "\n" not in message


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.floats(1e-6, 1e6))
def test_the_cholesky_pivots_against_numpy(seed, scale):
    """The vectorized 3x3 Cholesky: its pivots are numpy's diag(L)^2 for a positive-definite
    matrix, and a matrix with a negative eigenvalue is found (with its index)."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(20, 3, 3)) * scale
    P = A @ np.swapaxes(A, 1, 2) + 1e-3 * scale**2 * np.eye(3)
    L = np.linalg.cholesky(P)
    np.testing.assert_allclose(cholesky_pivots(P), np.einsum("nii->ni", L) ** 2, rtol=1e-8)
    assert first_not_positive_definite(P) is None
    k = int(rng.integers(0, 20))
    w, V = np.linalg.eigh(P[k])
    w[int(rng.integers(0, 3))] = -abs(w[-1]) * rng.uniform(1e-3, 1.0)
    P[k] = (V * w) @ V.T
    P[k] = 0.5 * (P[k] + P[k].T)
    assert first_not_positive_definite(P)[0] == k


# -- the cases of the command line, one by one -----------------------------------------------------
def _local(frame):
    """The position as local NED offsets (zero) instead of lat/lon/alt."""
    out = frame.drop(columns=["lat", "lon", "alt"]).assign(pos_n=0.0, pos_e=0.0, pos_d=0.0)
    return out.drop(columns=[c for c in out if c.startswith(("sigma_pos", "cov_pos"))])


def _set(column, value, row=4):
    def change(s):
        s = s.copy()
        s[column] = s[column].astype(float)
        s.loc[row, column] = value
        return s

    return change


def _variance_instead_of_sigma(s):
    s = s.drop(columns=["sigma_v_e"])
    s["cov_v_ee"] = 0.01
    s.loc[6, "cov_v_ee"] = -0.01
    return s


CASES = {
    "latitude of 38.7 rad": (_set("lat", 38.7), [], "column lat holds 38.7 at row 5"),
    "latitude of 1e300 rad": (_set("lat", 1e300), [], "column lat holds 1e+300 at row 5"),
    "longitude of 7 rad": (_set("lon", 7.0), [], "column lon holds 7 at row 5"),
    "height of 1e300 m": (_set("alt", 1e300), [], "column alt holds 1e+300 at row 5"),
    "origin at 95 deg": (_local, ["-k", "origin=[95, 0, 0]"], "origin lat_deg is 95"),
    "origin of text": (_local, ["-k", "origin=[a, 0, 0]"], "origin lat_deg is 'a'"),
    "origin of nan": (_local, ["-k", "origin=[0, .nan, 0]"], "origin lon_deg is nan"),
    "negative variance": (_variance_instead_of_sigma, [], "column cov_v_ee holds -0.01 at row 7"),
    "negative sigma": (_set("sigma_att_d", -0.01, 2), [], "sigma_att_d holds -0.01 at row 3"),
    "zero sigma": (_set("sigma_pos_e", 0.0, 0), [], "column sigma_pos_e holds 0 at row 1"),
    "indefinite covariance": (
        _set("cov_pos_ne", 2 * SIGMA["pos"] ** 2, 9),
        [],
        "is not positive definite at row 10",
    ),
    "covariance given twice, asymmetric": (
        lambda s: s.assign(cov_v_en=s["cov_v_ne"] + 0.5),
        [],
        "columns cov_v_en and cov_v_ne differ at row 1",
    ),
    "text in a column": (
        lambda s: s.assign(alt=s["alt"].astype(object).where(s.index != 3, "high")),
        [],
        "column alt is not numeric ('high' at row 4)",
    ),
}


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
@pytest.mark.parametrize("case", list(CASES))
def test_an_impossible_solution_is_one_paragraph_and_exit_2(case, fmt, folder, tmp_path):
    change, args, words = CASES[case]
    frame = change(valid_solution())
    path = tmp_path / f"sol.{fmt}"
    if fmt == "csv":
        frame.to_csv(path, index=False)
    else:
        # A Parquet column holds one type: a column with text in it is a text column there.
        text = [c for c in frame if frame[c].dtype == object]
        frame.astype({c: str for c in text}).to_parquet(path)
        if text:
            words = f"column {text[0]} is not numeric"
    res = CliRunner().invoke(cli(), ["score", str(folder), str(path), *args])
    assert res.exit_code == 2, res.output
    assert res.output.startswith(f"error: {path}: ") and res.output.count("\n") == 1, res.output
    assert words in res.output, res.output
    assert "np.float64" not in res.output and isinstance(res.exception, SystemExit)


def test_the_valid_solution_itself_scores(folder, tmp_path):
    """The base of every corruption is a solution that scores: zero error, consistent sigma."""
    path = tmp_path / "sol.csv"
    valid_solution().to_csv(path, index=False)
    res = CliRunner().invoke(cli(), ["score", str(folder), str(path), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output)
    assert set(summary["consistency"]) == {"pos", "v", "att"}
    assert summary["errors"]["north_m"]["max"] < 1e-6


# -- files that are not regular files --------------------------------------------------------------
def _run(args, cwd):
    """The command in a subprocess; a hang is a failure after 120 s, not a stuck test run."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    return subprocess.run(
        [sys.executable, "-m", "imusim", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        stdin=subprocess.DEVNULL,
    )


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
@pytest.mark.parametrize("which", ["solution", "keys", "sidecar", "keys /dev/zero", "/dev/zero"])
def test_a_fifo_or_a_device_is_refused_at_once(which, folder, tmp_path):
    good = tmp_path / "good.csv"
    valid_solution().to_csv(good, index=False)
    if which == "solution":
        bad = tmp_path / "nav.csv"
        os.mkfifo(bad)
        args, named = [str(bad)], bad
    elif which == "keys":
        bad = tmp_path / "keys.yaml"
        os.mkfifo(bad)
        args, named = [str(good), "--keys", str(bad)], bad
    elif which == "sidecar":
        bad = tmp_path / "good.yaml"
        os.mkfifo(bad)
        args, named = [str(good)], bad
    elif which == "keys /dev/zero":
        if not os.path.exists("/dev/zero"):
            pytest.skip("no /dev/zero")
        args, named = [str(good), "--keys", "/dev/zero"], "/dev/zero"
    else:
        if not os.path.exists("/dev/zero"):
            pytest.skip("no /dev/zero")
        named = tmp_path / "zero.csv"
        named.symlink_to("/dev/zero")
        args = [str(named)]
    res = _run(["score", str(folder), *args], tmp_path)
    assert res.returncode == 2, res.stderr
    assert res.stderr.startswith(f"error: {named}: ") and res.stderr.count("\n") == 1, res.stderr
    assert "only a regular file is read" in res.stderr and "Traceback" not in res.stderr
    assert res.stdout == ""


def test_a_keys_file_over_its_bound_is_refused(folder, tmp_path):
    good = tmp_path / "good.csv"
    valid_solution().to_csv(good, index=False)
    keys = tmp_path / "keys.yaml"
    keys.write_text("angle_unit: rad\n" + "#" * (1024**2) + "\n")
    res = CliRunner().invoke(cli(), ["score", str(folder), str(good), "--keys", str(keys)])
    assert res.exit_code == 2 and "larger than the 1,048,576 bytes" in res.output, res.output


def test_a_batch_refuses_an_impossible_run_naming_its_file(tmp_path):
    """The runs of a batch go through the same reader: one run's zero sigma (and a FIFO in place
    of another run's file) is one paragraph naming that file."""
    batch, sols = tmp_path / "batch", tmp_path / "solutions"
    sols.mkdir()
    for r in range(3):
        car().to_parquet(batch / f"run={r:05d}")
        valid_solution().to_csv(sols / f"run={r:05d}.csv", index=False)
    bad = sols / "run=00001.csv"
    _set("sigma_v_n", 0.0, 2)(valid_solution()).to_csv(bad, index=False)
    res = CliRunner().invoke(cli(), ["score", str(batch), str(sols)])
    assert res.exit_code == 2 and res.output.count("\n") == 1, res.output
    assert res.output.startswith(f"error: {bad}: column sigma_v_n holds 0 at row 3"), res.output
    if hasattr(os, "mkfifo"):
        bad.unlink()
        os.mkfifo(bad)
        res = _run(["score", str(batch), str(sols)], tmp_path)
        assert res.returncode == 2 and "no solution for run(s) 1" in res.stderr, res.stderr
