"""Tests of imusim.profile (model and read): the shipped profiles, defaults, round trip, errors."""

import json
import math
import pickle
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import yaml

from imusim.motion.trajectory import build_trajectory
from imusim.profile import Profile, ProfileError, load_profile, profile_from_dict
from imusim.profile.model import (
    DEFAULT_RAMP_S,
    Accelerate,
    Climb,
    Hold,
    Initial,
    Rotate,
    Straight,
    Turn,
)

TRAJECTORIES = Path(__file__).resolve().parents[1] / "trajectories"
SHIPPED = sorted(TRAJECTORIES.glob("*.yaml"))


# --------------------------------------------------------------------------------------------------
# A planner with the trajectory builder's duration formulas and the feasibility rules, to check the
# shipped profiles (exact arithmetic where the inputs allow it).


def _f(x: float) -> Fraction:
    return Fraction(repr(float(x)))


def plan(profile: Profile) -> dict:
    """Walk the segments: total duration [s], and the speeds / rates / altitudes reached."""
    ini = profile.initial
    moving = profile.vehicle != "static"
    v, h, t = _f(ini.speed_mps), _f(ini.alt_m), Fraction(0)
    speeds, turn_rates, lateral, alts = [float(v)], [], [], [float(h)]
    for i, seg in enumerate(profile.segments):
        where = f"{profile.name}: segments[{i}].{seg.kind}"
        if isinstance(seg, Hold):
            assert not moving or v == 0, f"{where}: hold while moving"
            d = _f(seg.duration_s)
        elif isinstance(seg, Straight):
            assert v > 0, f"{where}: straight needs speed"
            d = _f(seg.duration_s) if seg.duration_s else _f(seg.distance_m) / v
        elif isinstance(seg, Accelerate):
            dv = abs(_f(seg.to_speed_mps) - v)
            assert dv > 0, f"{where}: no speed change"
            if seg.duration_s is not None:
                d = _f(seg.duration_s)
            else:
                tau = dv / _f(seg.accel_mps2)
                d = tau + _f(seg.ramp_s) if tau >= _f(seg.ramp_s) else 2 * _f(seg.ramp_s)
            v = _f(seg.to_speed_mps)
        elif isinstance(seg, Turn):
            assert v > 0, f"{where}: turn needs speed"
            angle, ramp = abs(_f(seg.angle_deg)), _f(seg.ramp_s)
            if seg.duration_s is not None:
                d = _f(seg.duration_s)
                rate = float(angle / (d - ramp))
            else:
                if seg.rate_dps is not None:
                    rate = float(seg.rate_dps)
                    d = max(angle / _f(rate), ramp) + ramp
                else:
                    rate = math.degrees(float(v) / seg.radius_m)
                    d = max(Fraction(float(angle) / rate), ramp) + ramp
            turn_rates.append(rate)
            lateral.append(float(v) * math.radians(rate))
        elif isinstance(seg, Climb):
            assert v > 0, f"{where}: climb needs speed"
            if seg.rate_mps is not None:
                rate = _f(seg.rate_mps)
            else:
                rate = Fraction(float(v) * math.sin(math.radians(seg.angle_deg)))
            if seg.to_alt_m is not None:
                d = abs(_f(seg.to_alt_m) - h) / abs(rate) + _f(seg.ramp_s)
                h = _f(seg.to_alt_m)
            else:
                d = _f(seg.duration_s)
                h += rate * (d - _f(seg.ramp_s))
            assert abs(rate) <= v / 4, f"{where}: climb rate {float(rate)} vs speed {float(v)}"
            alts.append(float(h))
        elif isinstance(seg, Rotate):
            if seg.duration_s is not None:
                d = _f(seg.duration_s)
            else:
                d = max(abs(_f(seg.angle_deg)) / _f(seg.rate_dps), _f(seg.ramp_s)) + _f(seg.ramp_s)
        else:  # pragma: no cover
            raise AssertionError(seg)
        assert d > 0, where
        t += d
        speeds.append(float(v))
    return {
        "duration_s": t,
        "speeds": speeds,
        "turn_rates": turn_rates,
        "lateral": lateral,
        "alts": alts,
        "final_speed": float(v),
    }


# --------------------------------------------------------------------------------------------------
# Shipped profiles


def test_all_expected_profiles_are_shipped():
    names = {p.stem for p in SHIPPED}
    assert {"car", "drive_1h", "aircraft", "static", "calibration"} <= names


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_profile_loads_and_is_feasible(path):
    profile = load_profile(path)
    assert profile.name == path.stem
    assert profile.source == str(path)
    assert profile.imu_rate_hz == 100
    assert profile.description
    # From the profile's own place: a recorded trajectory's file is relative to it.
    again = profile_from_dict(profile.resolved(), source=str(path))
    assert again.resolved() == profile.resolved()
    if not _walkable(profile):
        # A waypoint route or a recorded trajectory: the builder is the independent check
        # there (tests/test_waypoints.py, tests/test_recorded.py); here, that it builds and
        # flies inside the vehicle's limits.
        traj = build_trajectory(profile, str(path))
        m = traj.motion(traj.epoch_times(10.0))
        speed = np.linalg.norm(m.v_ned, axis=-1)
        assert traj.duration > 10 and np.all(np.isfinite(speed)) and speed.max() <= 40
        return
    info = plan(profile)
    if profile.vehicle == "car":
        assert max(info["turn_rates"]) <= 20
        assert max(info["lateral"]) <= 4
    if profile.vehicle == "aircraft":
        assert max(info["turn_rates"]) <= 3


def _walkable(profile) -> bool:
    """Whether :func:`plan` can walk the profile: segments of the six classic kinds only."""
    kinds = (Hold, Straight, Accelerate, Turn, Climb, Rotate)
    return bool(profile.segments) and all(isinstance(s, kinds) for s in profile.segments)


def test_shipped_durations():
    got = {p.stem: plan(prof)["duration_s"] for p in SHIPPED if _walkable(prof := load_profile(p))}
    assert got["drive_1h"] == 3600  # exactly, by the builder's formulas
    assert got["static"] == 3600
    assert 600 <= got["car"] <= 1200
    assert 1200 <= got["aircraft"] <= 1800


def test_car_profile_content():
    profile = load_profile(TRAJECTORIES / "car.yaml")
    info = plan(profile)
    kinds = [s.kind for s in profile.segments]
    assert kinds.count("hold") >= 3
    angles = [s.angle_deg for s in profile.segments if s.kind == "turn"]
    assert min(angles) < 0 < max(angles)
    moving = [s for s in info["speeds"] if s > 0]
    assert 8 <= min(moving) and max(moving) <= 17
    assert max(info["alts"]) - profile.initial.alt_m >= 10


def test_drive_1h_has_city_and_highway():
    info = plan(load_profile(TRAJECTORIES / "drive_1h.yaml"))
    assert max(info["speeds"]) >= 30
    assert info["speeds"].count(0.0) >= 4


def test_aircraft_profile_content():
    profile = load_profile(TRAJECTORIES / "aircraft.yaml")
    info = plan(profile)
    assert 65 <= info["speeds"][2] <= 75  # after the take-off roll
    assert 1400 <= max(info["alts"]) <= 1700
    assert all(abs(r - 3) < 1e-12 for r in info["turn_rates"])


def test_calibration_profile_content():
    profile = load_profile(TRAJECTORIES / "calibration.yaml")
    rotations = [s for s in profile.segments if s.kind == "rotate"]
    assert {s.axis for s in rotations} == {"x", "y", "z"}
    assert {abs(s.angle_deg) for s in rotations} == {90, 180}
    holds = [s.duration_s for s in profile.segments if s.kind == "hold"]
    assert all(25 <= d <= 35 for d in holds)
    # the six positions: each body axis down and up (the nav down vector seen in the body)
    down = (0.0, 0.0, 1.0)
    seen = {_axis_down(down)}
    for seg in profile.segments:
        if seg.kind == "rotate":
            down = _rotate(down, seg.axis_vector, -math.radians(seg.angle_deg))
            seen.add(_axis_down(down))
    assert seen == {"+x", "-x", "+y", "-y", "+z", "-z"}
    assert _axis_down(down) == "+z"  # ends level


def _rotate(v, k, a):
    """Rodrigues: rotate vector v about unit axis k by angle a."""
    c, s = math.cos(a), math.sin(a)
    kxv = (k[1] * v[2] - k[2] * v[1], k[2] * v[0] - k[0] * v[2], k[0] * v[1] - k[1] * v[0])
    kv = sum(ki * vi for ki, vi in zip(k, v, strict=True))
    return tuple(v[i] * c + kxv[i] * s + k[i] * kv * (1 - c) for i in range(3))


def _axis_down(d):
    i = max(range(3), key=lambda j: abs(d[j]))
    assert abs(abs(d[i]) - 1) < 1e-9
    return ("+" if d[i] > 0 else "-") + "xyz"[i]


# --------------------------------------------------------------------------------------------------
# Defaults and the Python API


def _base(vehicle="car", **initial):
    ini = {"lat_deg": 45.0, "lon_deg": 7.0}
    ini.update(initial)
    return {"vehicle": vehicle, "imu_rate_hz": 100, "initial": ini}


MOVING = [
    {"hold": {"duration_s": 5}},
    {"accelerate": {"to_speed_mps": 10, "accel_mps2": 1}},
    {"straight": {"distance_m": 100}},
    {"turn": {"angle_deg": -90, "rate_dps": 3}},
    {"climb": {"to_alt_m": 50, "rate_mps": 1}},
]


@pytest.mark.parametrize("vehicle", ["car", "aircraft"])
def test_ramp_defaults_moving(vehicle):
    p = profile_from_dict({**_base(vehicle), "segments": MOVING})
    ramps = {s.kind: s.ramp_s for s in p.segments if hasattr(s, "ramp_s")}
    assert ramps == DEFAULT_RAMP_S[vehicle]
    assert DEFAULT_RAMP_S["car"] == {"accelerate": 1.0, "turn": 1.5, "climb": 3.0}
    assert DEFAULT_RAMP_S["aircraft"] == {"accelerate": 2.0, "turn": 4.0, "climb": 5.0}


def test_defaults_static_and_explicit_ramp_kept():
    segs = [
        {"rotate": {"axis": "z", "angle_deg": 90, "rate_dps": 30}},
        {"rotate": {"axis": [0, 3, 4], "angle_deg": -45, "duration_s": 5, "ramp_s": 1.25}},
    ]
    p = profile_from_dict({**_base("static"), "segments": segs}, default_name="bench")
    assert p.name == "bench"
    assert p.description is None and p.constant_gravity_mps2 is None
    assert p.initial == Initial(lat_deg=45, lon_deg=7)
    assert p.initial.alt_m == 0 and p.initial.speed_mps == 0 and p.initial.heading_deg == 0
    assert p.segments[0].ramp_s == 0.5
    assert p.segments[1].ramp_s == 1.25
    assert p.segments[0].axis_vector == (0.0, 0.0, 1.0)
    assert p.segments[1].axis_vector == pytest.approx((0.0, 0.6, 0.8))
    assert p.segments[0].rate_dps == 30 and p.segments[0].duration_s is None


def test_segment_models_have_kind_and_none_for_absent_options():
    t = Turn(angle_deg=30, radius_m=100)
    assert t.kind == "turn" and Turn.kind == "turn"
    assert t.rate_dps is None and t.duration_s is None and t.ramp_s is None
    assert [c.kind for c in (Hold, Straight, Accelerate, Turn, Climb, Rotate)] == [
        "hold",
        "straight",
        "accelerate",
        "turn",
        "climb",
        "rotate",
    ]


def test_resolved_round_trip_and_json():
    data = {
        **_base("car", alt_m=12.5, heading_deg=-30, speed_mps=5),
        "name": "demo",
        "constant_gravity_mps2": 9.81,
        "segments": [
            {"straight": {"duration_s": 10}},
            {"turn": {"angle_deg": 45, "duration_s": 6}},
            {"climb": {"duration_s": 20, "angle_deg": -2}},
        ],
    }
    p = profile_from_dict(data)
    r = p.resolved()
    assert json.loads(json.dumps(r)) == r
    assert r["segments"][1] == {"turn": {"angle_deg": 45.0, "duration_s": 6.0, "ramp_s": 1.5}}
    assert r["initial"]["roll_deg"] == 0 and r["initial"]["pitch_deg"] == 0
    q = profile_from_dict(r)
    assert q == p and q.resolved() == r
    assert data["segments"][1] == {"turn": {"angle_deg": 45, "duration_s": 6}}  # not mutated


def test_python_construction_with_models():
    p = Profile(
        vehicle="aircraft",
        imu_rate_hz=200,
        initial=Initial(lat_deg=1, lon_deg=2, speed_mps=60),
        segments=[Straight(duration_s=3), Turn(angle_deg=10, rate_dps=3)],
    )
    assert p.segments[1].ramp_s == 4.0
    assert p.name == "profile" and p.source == "<profile>"
    assert profile_from_dict(p.resolved()) == p


def test_error_helpers_for_the_builder():
    p = profile_from_dict({**_base(), "segments": MOVING}, source="x.yaml")
    err = p.error(p.segment_path(3, "rate_dps"), "turning needs speed")
    assert isinstance(err, ProfileError) and isinstance(err, ValueError)
    assert str(err) == "x.yaml: segments[3].turn.rate_dps: turning needs speed"
    assert (err.source, err.path, err.message) == (
        "x.yaml",
        "segments[3].turn.rate_dps",
        err.message,
    )
    assert str(ProfileError("a.yaml", "", "broken")) == "a.yaml: broken"
    again = pickle.loads(pickle.dumps(err))
    assert str(again) == str(err) and again.path == err.path


def test_yaml_1e3_and_line_numbers(tmp_path):
    f = tmp_path / "sci.yaml"
    f.write_text(
        "vehicle: static\nimu_rate_hz: 1e2\ninitial: {lat_deg: 1, lon_deg: 2}\n"
        "segments:\n  - hold: {duration_s: 3.6e3}\n"
    )
    p = load_profile(f)
    assert p.imu_rate_hz == 100 and p.segments[0].duration_s == 3600


# --------------------------------------------------------------------------------------------------
# Bad input: one ProfileError naming the file and the key path


GOOD_YAML = """\
vehicle: car
imu_rate_hz: 100
initial:
  lat_deg: 32.08
  lon_deg: 34.78
segments:
  - hold: {duration_s: 10}
  - accelerate: {to_speed_mps: 15, accel_mps2: 1.5}
  - straight: {duration_s: 30}
  - turn: {angle_deg: 90, rate_dps: 10}
"""


def _error(tmp_path, text, name="bad.yaml") -> ProfileError:
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(ProfileError) as info:
        load_profile(f)
    err = info.value
    text = str(err)
    assert text.startswith(str(f) + ": ")
    assert name in text and "\n" not in text
    for jargon in ("Value error", "input_type", "input_value", "pydantic", "Input should"):
        assert jargon not in text
    return err


def test_good_yaml_is_good(tmp_path):
    f = tmp_path / "good.yaml"
    f.write_text(GOOD_YAML)
    assert load_profile(f).segments[3].rate_dps == 10


def test_missing_file(tmp_path):
    with pytest.raises(ProfileError, match="nothere.yaml: no such profile file"):
        load_profile(tmp_path / "nothere.yaml")


def test_malformed_yaml_gives_line(tmp_path):
    err = _error(tmp_path, GOOD_YAML.replace("lon_deg: 34.78", "lon_deg: [34.78"))
    assert "invalid YAML at line" in str(err)
    err = _error(tmp_path, "vehicle: car\n  imu_rate_hz: 100\n")
    assert "line 2" in str(err)


def test_duplicate_key_gives_line(tmp_path):
    err = _error(tmp_path, GOOD_YAML.replace("  lon_deg: 34.78", "  lon_deg: 34.78\n  lat_deg: 1"))
    assert "duplicate key 'lat_deg'" in str(err) and "line 6" in str(err)


@pytest.mark.parametrize("text", ["- vehicle: car\n", "just text\n", ""])
def test_top_level_not_a_mapping(tmp_path, text):
    assert "top level must be a mapping" in str(_error(tmp_path, text))


def test_unknown_key_with_suggestion(tmp_path):
    err = _error(tmp_path, GOOD_YAML.replace("rate_dps: 10", "rate_deg: 10"))
    assert (
        "segments[3].turn: unknown key 'rate_deg'; did you mean 'rate_dps'? "
        "Allowed keys: angle_deg, rate_dps, duration_s, radius_m, ramp_s (line 10)"
    ) in str(err)
    err = _error(tmp_path, GOOD_YAML.replace("lon_deg:", "lon_dge:"))
    assert "initial: unknown key 'lon_dge'; did you mean 'lon_deg'?" in str(err)


def test_unknown_segment_kind(tmp_path):
    err = _error(tmp_path, GOOD_YAML.replace("- turn:", "- trun:"))
    assert err.path == "segments[3]"
    assert "unknown segment kind 'trun'; did you mean 'turn'?" in str(err)
    assert "hold, straight, accelerate, turn, climb, rotate" in str(err)


def test_segment_with_two_keys(tmp_path):
    err = _error(tmp_path, GOOD_YAML + "  - turn:\n    angle_deg: 90\n")
    assert "segments[4]: a segment must be a mapping with exactly one key" in str(err)


@pytest.mark.parametrize(
    ("old", "new", "path"),
    [
        ("  lat_deg: 32.08\n", "", "initial.lat_deg"),
        ("vehicle: car\n", "", "vehicle"),
        ("angle_deg: 90, ", "", "segments[3].turn.angle_deg"),
    ],
)
def test_missing_required_key(tmp_path, old, new, path):
    err = _error(tmp_path, GOOD_YAML.replace(old, new))
    assert f"{path}: required key is missing" in str(err)


@pytest.mark.parametrize("value", ["0", "-5"])
def test_zero_and_negative_duration(tmp_path, value):
    err = _error(tmp_path, GOOD_YAML.replace("duration_s: 30", f"duration_s: {value}"))
    assert err.path == "segments[2].straight.duration_s"
    assert f"must be > 0, got {value}" in str(err)


@pytest.mark.parametrize("value", ["0", "-100"])
def test_zero_and_negative_imu_rate(tmp_path, value):
    err = _error(tmp_path, GOOD_YAML.replace("imu_rate_hz: 100", f"imu_rate_hz: {value}"))
    assert f"imu_rate_hz: must be > 0, got {value} (line 2)" in str(err)


def test_imu_rate_too_high_and_not_a_number(tmp_path):
    assert "must be <= 10000" in str(_error(tmp_path, GOOD_YAML.replace("100", "20000")))
    assert "must be a number, got 'fast'" in str(_error(tmp_path, GOOD_YAML.replace("100", "fast")))
    assert "must be a number, got true" in str(_error(tmp_path, GOOD_YAML.replace("100", "true")))


def test_latitude_95(tmp_path):
    err = _error(tmp_path, GOOD_YAML.replace("32.08", "95"))
    assert "initial.lat_deg: latitude must be within [-89, 89] deg, got 95" in str(err)


def test_two_alternatives_at_once(tmp_path):
    err = _error(tmp_path, GOOD_YAML.replace("duration_s: 30", "duration_s: 30, distance_m: 50"))
    assert err.path == "segments[2].straight"
    assert "exactly one of duration_s, distance_m; got both" in str(err)


def test_none_of_the_alternatives(tmp_path):
    err = _error(tmp_path, GOOD_YAML.replace(", rate_dps: 10", ""))
    assert err.path == "segments[3].turn"
    assert "exactly one of rate_dps, duration_s, radius_m; none was given" in str(err)


def test_climb_rules(tmp_path):
    bad = GOOD_YAML + "  - climb: {to_alt_m: 10, rate_mps: -1}\n"
    assert "segments[4].climb.rate_mps: with to_alt_m" in str(_error(tmp_path, bad))
    bad = GOOD_YAML + "  - climb: {duration_s: 10, angle_deg: 70}\n"
    assert "segments[4].climb.angle_deg: the climb angle must be within" in str(
        _error(tmp_path, bad)
    )
    good = GOOD_YAML + "  - climb: {duration_s: 10, rate_mps: -1}\n"
    f = tmp_path / "ok.yaml"
    f.write_text(good)
    assert load_profile(f).segments[4].rate_mps == -1


def test_rotate_for_a_car(tmp_path):
    err = _error(tmp_path, GOOD_YAML + "  - rotate: {axis: z, angle_deg: 90, rate_dps: 30}\n")
    assert err.path == "segments[4]"
    assert "a car cannot do 'rotate'" in str(err)
    assert "hold, straight, accelerate, turn, climb" in str(err)


STATIC_YAML = """\
vehicle: static
imu_rate_hz: 100
initial: {lat_deg: 10, lon_deg: 20, roll_deg: 5}
segments:
  - hold: {duration_s: 10}
  - rotate: {axis: [1, 0, 0], angle_deg: 90, rate_dps: 30}
"""


def test_turn_for_static(tmp_path):
    err = _error(tmp_path, STATIC_YAML + "  - turn: {angle_deg: 90, rate_dps: 10}\n")
    assert "segments[2]: a static platform cannot do 'turn'" in str(err)
    assert "hold, rotate" in str(err)


def test_roll_for_a_car(tmp_path):
    err = _error(tmp_path, GOOD_YAML.replace("  lon_deg: 34.78", "  lon_deg: 34.78\n  roll_deg: 3"))
    assert "initial.roll_deg: must be 0 for a car" in str(err)


def test_speed_for_static(tmp_path):
    err = _error(tmp_path, STATIC_YAML.replace("roll_deg: 5", "speed_mps: 2"))
    assert "initial.speed_mps: must be 0 for a static platform, got 2" in str(err)


def test_bad_axis(tmp_path):
    err = _error(tmp_path, STATIC_YAML.replace("[1, 0, 0]", "[0, 0, 0]"))
    assert "segments[1].rotate.axis: must be a finite nonzero vector" in str(err)
    err = _error(tmp_path, STATIC_YAML.replace("[1, 0, 0]", "w"))
    assert "segments[1].rotate.axis: must be one of x, y, z, -x, -y, -z" in str(err)


def test_several_errors_in_one_paragraph(tmp_path):
    text = GOOD_YAML.replace("32.08", "95").replace("duration_s: 30", "duration_s: -1")
    err = _error(tmp_path, text)
    assert [path for path, _ in err.issues] == [
        "initial.lat_deg",
        "segments[2].straight.duration_s",
    ]
    assert "got 95 " in str(err) and "; segments[2].straight.duration_s: must be > 0" in str(err)


def test_profile_from_dict_errors_name_the_source():
    with pytest.raises(ProfileError, match=r"^mine: give the motion: segments .* or trajectory"):
        profile_from_dict({**_base(), "segments": []}, source="mine")
    with pytest.raises(ProfileError, match=r"^<profile>: the top level must be a mapping"):
        profile_from_dict([1, 2])


def test_docs_example_is_valid():
    docs = (TRAJECTORIES.parent / "docs" / "profiles.md").read_text()
    example = docs.split("```yaml\n", 1)[1].split("```", 1)[0]
    p = profile_from_dict(yaml.safe_load(example), source="docs/profiles.md")
    assert [s.kind for s in p.segments][:4] == ["hold", "accelerate", "straight", "turn"]
    assert plan(p)["final_speed"] == 0
