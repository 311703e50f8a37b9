"""A profile fuzzer: random damage to the shipped profiles never gives anything but a ProfileError.

Each example takes a shipped profile (``trajectories/*.yaml``, shortened to its first
segments so that no example flies an hour), applies one to three random mutations (a value
replaced by another type or by an extreme magnitude: 0, negative, 1e-300, 1e300, nan, inf; a key
removed, added or misspelt; a list and a mapping swapped; a value nested deeper; segments
dropped, repeated or reordered) and goes through what ``imusim generate`` does before it writes:
YAML text -> validation -> trajectory -> the sensors' checks against the run.  Each step either
accepts the profile or raises :class:`ProfileError` whose text is one paragraph starting with
the source; any other exception is a bug.  A few examples go through the command line itself
(``imusim generate`` at 5 Hz): exit 0 or 2, and no traceback.

Under CI (tests/conftest.py) the examples are derandomized; the budget is fixed here.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import yaml
from click.testing import CliRunner
from conftest import TRAJECTORIES
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imusim.cli import main
from imusim.motion.trajectory import build_trajectory
from imusim.nav.inverse import ideal_imu
from imusim.profile import ProfileError, profile_from_text

#: Segments kept of each shipped profile: enough for every kind to appear, short to fly.
KEEP_SEGMENTS = 8
SOURCE = "fuzz.yaml"


def _shortened(path: Path) -> dict | None:
    data = yaml.safe_load(path.read_text())
    if "segments" not in data:
        return None  # a recorded trajectory: its files are fuzzed in test_recorded_hostile.py
    data["segments"] = data["segments"][:KEEP_SEGMENTS]
    for block in data.values():
        if isinstance(block, dict) and "outages" in block:
            block["outages"] = [{"start_s": 5, "end_s": 8}]  # within the shortened run
    return data


SHIPPED = {
    p.stem: base for p in sorted(TRAJECTORIES.glob("*.yaml")) if (base := _shortened(p)) is not None
}

NUMBERS = [0, 0.0, -1, -1e-300, 1e-300, 1e-17, 1e300, -1e300, math.nan, math.inf, -math.inf,
           2**70, 0.5, 1e6, 89.9, -90.0, 360.0]  # fmt: skip
OTHERS = [True, None, "", "x", "1e3", "car", [], {}, [1, 2, 3], [0, 0, 0], {"a": 1}]


def _paths(node, prefix=()):
    """Every key path of a nested structure (inner nodes and leaves)."""
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


def _get(node, path):
    for part in path:
        node = node[part]
    return node


def _replace(data, path, value):
    if not path:
        return value
    _get(data, path[:-1])[path[-1]] = value
    return data


@st.composite
def mutation(draw, data):
    """Apply one random mutation to ``data`` (a copy is changed and returned)."""
    data = copy.deepcopy(data)  # the top level too may have become a number or a list
    paths = _paths(data)
    path = draw(st.sampled_from(paths))
    value = _get(data, path) if path else data
    kind = draw(st.sampled_from(["value", "number", "number", "number", "param", "param", "remove",
                                 "add", "rename", "swap", "nest", "segments"]))  # fmt: skip
    numbers = [q for q in paths if q and type(_get(data, q)) in (int, float)]
    if kind == "number" and numbers:
        # A number of the profile pushed to an extreme magnitude or sign.
        target = draw(st.sampled_from(numbers))
        return _replace(data, target, draw(st.sampled_from(NUMBERS)))
    params = [q for q in paths if len(q) == 3 and q[0] == "segments" and
              isinstance(_get(data, q), dict)]  # fmt: skip
    if kind == "param" and params:
        # A segment key (given or added) set to an extreme: durations, ramps, rates, distances.
        target = draw(st.sampled_from(params))
        key = draw(st.sampled_from(["duration_s", "ramp_s", "distance_m", "rate_dps", "radius_m",
                                    "accel_mps2", "to_speed_mps", "angle_deg", "rate_mps",
                                    "to_alt_m"]))  # fmt: skip
        _get(data, target)[key] = draw(st.sampled_from(NUMBERS))
        return data
    if kind in ("value", "number", "param"):
        new = draw(st.sampled_from(NUMBERS + OTHERS) | st.floats(allow_nan=True) | st.integers())
        return _replace(data, path, new)
    if kind == "remove" and path:
        parent = _get(data, path[:-1])
        del parent[path[-1]]
        return data
    if kind == "add" and isinstance(value, dict):
        key = draw(st.sampled_from(["extra", "duration_s", "rate_dps", "ramp_s", "lat_deg", "imu",
                                    "gnss", "hold", "1", ""]))  # fmt: skip
        value[key] = draw(st.sampled_from(NUMBERS + OTHERS))
        return data
    if kind == "rename" and path and isinstance(path[-1], str):
        parent = _get(data, path[:-1])
        parent[path[-1] + draw(st.sampled_from(["_", "s", "x"]))] = parent.pop(path[-1])
        return data
    if kind == "swap":
        if isinstance(value, dict):
            return _replace(data, path, list(value.values()))
        if isinstance(value, list):
            return _replace(data, path, {f"k{i}": v for i, v in enumerate(value)})
    if kind == "nest":
        depth = draw(st.sampled_from([1, 2, 40]))
        for _ in range(depth):
            value = draw(st.sampled_from([[value], {"x": value}]))
        return _replace(data, path, value)
    segments = data.get("segments") if isinstance(data, dict) else None
    if kind == "segments" and isinstance(segments, list) and segments:
        segs = data["segments"]
        i = draw(st.integers(0, len(segs) - 1))
        how = draw(st.sampled_from(["drop", "repeat", "reverse", "first"]))
        if how == "drop":
            del segs[i]
        elif how == "repeat":
            segs.insert(i, copy.deepcopy(segs[i]))
        elif how == "reverse":
            segs.reverse()
        else:
            segs.insert(0, segs.pop(i))
        return data
    return _replace(data, path, draw(st.sampled_from(NUMBERS)))


@st.composite
def mutated_profile(draw):
    data = SHIPPED[draw(st.sampled_from(sorted(SHIPPED)))]
    for _ in range(draw(st.integers(1, 3))):
        data = draw(mutation(data))
    return data


@st.composite
def mutated_text(draw):
    """A mutated profile as YAML text; sometimes with a value nested far too deep, written as
    text (the YAML dumper, like the loader, recurses once per level)."""
    text = _dump(draw(mutated_profile()))
    depth = draw(st.sampled_from([0, 0, 0, 0, 33, 1000]))
    if depth and text.startswith(("vehicle", "description", "name", "imu_rate_hz")):
        text += "extra: " + "[" * depth + "]" * depth + "\n"
    return text


def _dump(data) -> str:
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True)


def _one_paragraph(exc: ProfileError) -> None:
    text = str(exc)
    assert text.startswith(f"{SOURCE}: "), text
    assert "\n" not in text, text
    for jargon in ("Traceback", "pydantic", "input_value", "Input should"):
        assert jargon not in text, text


def fly(text: str):
    """What generate does before writing: validate, build, check the sensors against the run.

    Returns the profile when accepted, None when refused with a good ProfileError; any other
    exception propagates (the bug the fuzzer looks for).
    """
    try:
        profile = profile_from_text(text, SOURCE, "fuzz")
        traj = build_trajectory(profile, SOURCE)
        rate = float(profile.imu_rate_hz)
        profile.check_run(rate, (traj.n_epochs(rate) - 1) / rate)
    except ProfileError as exc:
        _one_paragraph(exc)
        return None
    # Accepted: the truth and the ideal IMU are finite numbers everywhere (an accepted value
    # that overflows the physics would show up here as inf or nan).  A coarse grid plus every
    # breakpoint and its neighbours: cheap, and where the pieces meet.
    bp = traj.breakpoints
    t = np.unique(np.clip(np.concatenate([np.linspace(0.0, traj.duration, 101), bp,
                                          bp + 1e-3, bp - 1e-3]), 0.0, traj.duration))  # fmt: skip
    with np.errstate(all="ignore"):
        cols = ideal_imu(traj, t)
    bad = [k for k, v in cols.items() if not np.all(np.isfinite(v))]
    assert not bad, f"accepted, but not finite: {bad}"
    return profile


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_text())
def test_mutated_profiles_are_accepted_or_refused_in_one_paragraph(text):
    fly(text)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_profile())
def test_mutated_profiles_through_the_command_line(tmp_path_factory, data):
    folder = tmp_path_factory.mktemp("fuzz")
    path = folder / SOURCE
    path.write_text(_dump(data))
    # At 5 Hz and at most 8 segments a run writes in a fraction of a second; a profile the
    # mutation made hours long is refused here rather than written.
    profile = fly(path.read_text())
    if profile is not None and profile_duration(profile) > 4000:
        return
    out = folder / "out"
    r = CliRunner().invoke(main, ["generate", "--profile", str(path), "--out", str(out),
                                  "--rate", "5"])  # fmt: skip
    assert r.exit_code in (0, 2), r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    assert "Traceback" not in r.output
    if r.exit_code == 2:
        assert r.stderr.startswith("error: ") and r.stderr.count("\n") == 1, r.stderr
        assert not out.exists()
    else:
        assert (out / "manifest.json").is_file()


def profile_duration(profile) -> float:
    return build_trajectory(profile, SOURCE).duration


def test_the_shortened_shipped_profiles_fly():
    for data in SHIPPED.values():
        assert fly(_dump(data)) is not None
