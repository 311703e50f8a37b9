"""Every manifest field a command reads is checked before it is used (imusim/dataset/manifest.py).

One short dataset (car, 20 s) is generated per module; each example edits its manifest (delete,
null, wrong type, out of range, or a valid value that disagrees with the tables or another
field), in a folder of hard links to the same table files (the tables' sha256 stay right, the
manifest is not hashed), and runs a command that reads a dataset: exit 2, one line ``error: ...``
naming the manifest and the key, no traceback (an unexpected exception escapes CliRunner with
``catch_exceptions=False``), and nothing written.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from imusim.cli import main

DELETE = object()
DURATION_S = 20.0
RATE_HZ = 100.0


def _run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    root = tmp_path_factory.mktemp("manifest_fields")
    folder = root / "car"
    r = _run("generate", "-p", "car", "--duration", DURATION_S, "-o", folder, "--quiet")
    assert r.exit_code == 0, r.output
    solution = root / "solution.parquet"
    r = _run("filter", folder, "--out", solution)
    assert r.exit_code == 0, r.output
    return folder, solution


EXPORTS = ["rosbag2", "euroc", "kitti", "kalibr", "csv"]


def _commands(folder, out, solution):
    """Every command that reads a dataset (analyze reads a profile, not a dataset)."""
    yield ["verify", folder]
    yield ["verify", folder, "--json"]
    yield ["allan", folder]
    yield ["allan", folder, "--errors"]
    for fmt in EXPORTS:
        yield ["export", folder, "--format", fmt, "--out", out / fmt]
    yield ["filter", folder, "--out", out / "solution.parquet"]
    yield ["score", folder, solution]


N_COMMANDS = 2 + 2 + len(EXPORTS) + 2


def _edited(manifest, edits):
    m = json.loads(json.dumps(manifest))
    for path, value in edits:
        node = m
        for k in path[:-1]:
            node = node[k]
        if value is DELETE:
            node.pop(path[-1], None)
        else:
            node[path[-1]] = value
    return m


def _check_refused(pristine, edits, needle, which):
    """Write the edited manifest into a folder of links and run command ``which``."""
    folder, solution = pristine
    manifest = json.loads((folder / "manifest.json").read_text())
    work = Path(tempfile.mkdtemp(dir=folder.parent))
    try:
        ds = work / "ds"
        ds.mkdir()
        for f in folder.iterdir():
            if f.name != "manifest.json":
                os.link(f, ds / f.name)
        text = json.dumps(_edited(manifest, edits))
        (ds / "manifest.json").write_text(text)
        before = sorted(p.name for p in ds.iterdir())
        out = work / "out"
        out.mkdir()
        args = list(_commands(ds, out, solution))[which]
        r = _run(*args)
        assert r.exit_code == 2, (args, edits, r.output)
        err = r.stderr
        assert err.startswith("error: ") and err.count("\n") == 1, (args, edits, err)
        assert "Traceback" not in r.output
        assert f"{ds}/manifest.json" in err and needle in err, (args, edits, needle, err)
        assert list(out.iterdir()) == [], (args, "wrote something")
        assert sorted(p.name for p in ds.iterdir()) == before
        assert (ds / "manifest.json").read_text() == text
    finally:
        shutil.rmtree(work)


def test_the_pristine_dataset_passes_every_command(pristine, tmp_path):
    folder, solution = pristine
    for args in _commands(folder, tmp_path, solution):
        r = _run(*args)
        assert r.exit_code == 0, (args, r.output)


# -- the bad values, per field -------------------------------------------------------------------

_wrong_type = st.sampled_from([None, "text", [1, 2], {"a": 1}, True])
_non_finite = st.sampled_from([math.nan, math.inf, -math.inf])
_not_positive = st.one_of(st.just(0.0), st.floats(max_value=-1e-300, allow_nan=False))


def _valid_times(other_than="2025-06-01T00:00:00Z"):
    import datetime as dt

    return (
        st.datetimes(min_value=dt.datetime(1981, 1, 1), max_value=dt.datetime(2099, 12, 31))
        .map(lambda d: d.replace(microsecond=0).isoformat() + "Z")
        .filter(lambda s: s != other_than)
    )


def _far_from(value, tol, low, high):
    return st.floats(min_value=low, max_value=high, allow_nan=False).filter(
        lambda x: abs(x - value) > tol
    )


def _single(path, values):
    return values.map(lambda v: [(path, v)])


#: field -> (strategy of edit lists, the text the refusal must contain)
FIELDS = {
    "profile": (_single(("profile",), st.one_of(st.just(DELETE), _wrong_type)), "profile"),
    "profile.vehicle": (
        _single(("profile", "vehicle"), st.sampled_from([DELETE, None, "boat", 3])),
        "profile.vehicle",
    ),
    "profile.imu_rate_hz": (
        _single(
            ("profile", "imu_rate_hz"),
            st.one_of(st.just(DELETE), _wrong_type, _not_positive, st.just(1e6)),
        ),
        "profile.imu_rate_hz",
    ),
    "profile.constant_gravity_mps2": (
        _single(
            ("profile", "constant_gravity_mps2"),
            st.one_of(_not_positive, st.floats(min_value=100.5, max_value=1e300), st.just("g")),
        ),
        "profile.constant_gravity_mps2",
    ),
    "profile.start_time": (
        _single(
            ("profile", "start_time"),
            st.one_of(st.sampled_from(["garbage", 3, "1970-01-01T00:00:00Z"]), _valid_times()),
        ),
        "start_time",
    ),
    "profile.initial": (
        _single(("profile", "initial"), st.sampled_from([DELETE, None, "x"])),
        "profile.initial",
    ),
    "profile.segments": (
        _single(("profile", "segments"), st.sampled_from([None, "x", [], [{"fly": {}}]])),
        "profile",
    ),
    "profile.imu": (
        _single(("profile", "imu"), st.sampled_from(["x", 3, {"grade": "bogus"}])),
        "profile.imu",
    ),
    "profile.gnss.rate_hz": (
        _single(
            ("profile", "gnss", "rate_hz"),
            st.one_of(
                _wrong_type.filter(lambda v: v is not None),
                _not_positive,
                st.just(1e6),
                st.sampled_from([1.0, 2.0, 10.0, 20.0, 25.0, 50.0]),  # valid, not the table's
            ),
        ),
        "profile.gnss",
    ),
    "profile.odometer.rate_hz": (
        _single(
            ("profile", "odometer", "rate_hz"),
            st.one_of(_not_positive, st.sampled_from(["10", 1.0, 4.0, 20.0, 50.0])),
        ),
        "profile.odometer",
    ),
    "profile.baro.rate_hz": (
        _single(
            ("profile", "baro", "rate_hz"),
            st.one_of(_not_positive, st.sampled_from(["10", 1.0, 4.0, 20.0, 50.0])),
        ),
        "profile.baro",
    ),
    "imu_rate_hz": (
        st.one_of(
            _single(
                ("imu_rate_hz",),
                st.one_of(
                    _wrong_type,
                    _not_positive,
                    _non_finite,
                    _far_from(RATE_HZ, 1e-3, 1e-3, 10000.0),  # valid, not the table's rate
                    st.just(10001.0),
                ),
            ),
            # deleted: the profile's rate is used, and that one disagrees with the table
            st.just([(("imu_rate_hz",), DELETE), (("profile", "imu_rate_hz"), 200.0)]),
        ),
        "imu_rate_hz",
    ),
    "duration_s": (
        _single(
            ("duration_s",),
            st.one_of(
                _wrong_type, _non_finite, st.floats(max_value=-1e-9), _far_from(20.0, 0.01, 0, 1e9)
            ),
        ),
        "duration_s",
    ),
    "seed": (_single(("seed",), st.sampled_from([None, "0", -1, 1.5, True, [0]])), "seed"),
    "imu_model": (_single(("imu_model",), st.sampled_from([3, None, [], {}])), "imu_model"),
    "time": (
        st.one_of(
            _single(("time",), st.sampled_from([None, "x", 3, []])),
            # deleted: the default start disagrees with a profile that starts elsewhere
            _valid_times().map(lambda t: [(("time",), DELETE), (("profile", "start_time"), t)]),
        ),
        "time",
    ),
    "time.start_time_utc": (
        _single(
            ("time", "start_time_utc"),
            st.one_of(
                st.sampled_from([None, 3, "garbage", "2200-01-01T00:00:00Z"]), _valid_times()
            ),
        ),
        "time.start_time_utc",
    ),
}


@pytest.mark.parametrize("field", list(FIELDS))
@settings(max_examples=5, deadline=None)
@given(data=st.data())
def test_a_bad_manifest_field_is_refused_by_every_command(pristine, field, data):
    edits_strategy, needle = FIELDS[field]
    edits = data.draw(edits_strategy, label="edits")
    which = data.draw(st.integers(0, N_COMMANDS - 1), label="command")
    _check_refused(pristine, edits, needle, which)


@pytest.mark.parametrize("which", range(N_COMMANDS))
@pytest.mark.parametrize(
    ("edits", "needle"),
    [
        ([(("profile",), DELETE)], "profile"),
        ([(("imu_rate_hz",), 50.0)], "imu_rate_hz"),
        ([(("time",), None)], "time"),
        ([(("profile", "gnss", "rate_hz"), 2.0)], "profile.gnss.rate_hz"),
    ],
)
def test_each_command_refuses(pristine, edits, needle, which):
    _check_refused(pristine, edits, needle, which)
