"""Profiles: the YAML file a user writes, validated into one pydantic model.

A profile names a vehicle (``car``, ``aircraft`` or ``static``), an IMU rate, a start time, a
start state (:mod:`imusim.motion.vehicles`) and a list of segments
(:mod:`imusim.motion.segments`), and optionally one block per sensor (``imu:``, ``gnss:``,
...).  The sensor blocks are not defined here: :class:`Profile` takes one optional field per
registered sensor plug-in (:mod:`imusim.sensors`), whose module owns the block's schema and
checks.  The format is documented in ``docs/profiles.md``.

Everything that can go wrong while reading a profile is reported as one :class:`ProfileError`
whose text is a single paragraph ``"<source>: <key path>: <what is wrong and what is allowed>"``,
with the key path in the user's terms (``segments[3].turn.rate_dps``).  Checks that need the
running state of the motion (speed, altitude) belong to the trajectory builder, which raises the
same error through :meth:`Profile.error`.

"""

import datetime
import hashlib
import os
import re
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    Field,
    PrivateAttr,
    ValidationError,
    create_model,
    field_validator,
    model_validator,
)

from ..core import timebase
from ..core.messages import ProfileError, closest, describe, format_path, num, with_choices
from ..core.schema import ERROR_TYPE, Model, Positive, Real, issues
from ..core.userfiles import UserFileError, read_bounded
from ..motion.recorded.fit import Recorded
from ..motion.segments import (
    DEFAULT_RAMP_S,
    MAX_PATH_ANGLE_DEG,
    SEGMENT_KINDS,
    SEGMENT_TYPES,
    VEHICLE_SEGMENTS,
    Accelerate,
    Climb,
    Hold,
    Rotate,
    Segment,
    Straight,
    Turn,
)
from ..motion.vehicles import MAX_IMU_RATE_HZ, VEHICLES, Initial, Suspension
from ..motion.vibration import Vibration
from ..sensors import Run, plugins
from ..sensors import broken as broken_plugin
from . import shipped

__all__ = [
    "DEFAULT_RAMP_S",
    "SEGMENT_KINDS",
    "SEGMENT_TYPES",
    "VEHICLES",
    "VEHICLE_SEGMENTS",
    "Accelerate",
    "Climb",
    "Hold",
    "Initial",
    "Profile",
    "ProfileError",
    "Rotate",
    "Segment",
    "Straight",
    "Turn",
    "load_profile",
    "profile_from_dict",
    "profile_from_text",
    "sensor_keys",
]

# --------------------------------------------------------------------------------------------------
# The profile

_NAME_RE = re.compile(r"^\w[\w.\-]*$")
#: Constant gravity is for teaching; 10 g bounds it well above any planet a vehicle drives on.
MAX_GRAVITY_MPS2 = 100.0
#: Most IMU epochs of a generated run: 10 days (the longest run) at 100 Hz fits; the dataset
#: is then about 40 GB and takes minutes to write, so more is surely a mistake.
MAX_EPOCHS = 100_000_000


def sensor_keys() -> tuple[str, ...]:
    """The profile keys of the registered sensor blocks (``imu``, ``gnss``, ...)."""
    return tuple(p.key for p in plugins())


class _Motion(Model):
    """The motion part of a profile: vehicle, rate, gravity, start time and state, segments.

    :class:`Profile` adds one optional field per registered sensor plug-in.
    """

    name: str = Field("profile", description="names the output folder")
    description: str | None = None
    vehicle: Literal["car", "aircraft", "static"]
    imu_rate_hz: Annotated[Real, Field(gt=0, le=MAX_IMU_RATE_HZ)]
    constant_gravity_mps2: Annotated[Positive, Field(le=MAX_GRAVITY_MPS2)] | None = None
    start_time: str = Field(timebase.DEFAULT_START, description="UTC start of the run (t = 0)")
    #: Where and how the motion starts: required with segments, refused with a trajectory (whose
    #: first sample is the start).
    initial: Initial | None = None
    segments: list[Segment] = Field(default_factory=list)
    #: A recorded trajectory instead of segments (docs/motion.md).
    trajectory: Recorded | None = None
    #: Vibration added to the motion (docs/motion.md).
    vibration: Vibration | None = None
    #: A car's roll and pitch on its suspension (docs/motion.md); off unless given.
    suspension: Suspension | None = None

    _source: str = PrivateAttr(default="<profile>")
    _source_sha256: str | None = PrivateAttr(default=None)

    @model_validator(mode="before")
    @classmethod
    def _empty_sensor_means_defaults(cls, data: Any) -> Any:
        # ``gnss:`` with nothing under it reads as null in YAML; the user asked for the sensor,
        # so give it its defaults rather than silently leaving it out.
        if isinstance(data, dict) and any(data.get(k, 0) is None for k in sensor_keys()):
            data = {k: ({} if v is None and k in sensor_keys() else v) for k, v in data.items()}
        return data

    @field_validator("start_time", mode="before")
    @classmethod
    def _start_time(cls, v: Any) -> Any:
        # YAML reads an unquoted 2025-06-01T00:00:00Z as a timestamp, not as text.
        if isinstance(v, (datetime.datetime, datetime.date)):
            v = v.isoformat()
        if not isinstance(v, str):
            raise ValueError(
                f"must be an ISO 8601 date and time in UTC such as '2025-06-01T12:00:00Z', "
                f"got {describe(v)}"
            )
        return timebase.format_utc(timebase.parse_start_time(v))

    @property
    def start(self) -> datetime.datetime:
        """The run's start (t = 0) as an aware UTC datetime."""
        return timebase.parse_start_time(self.start_time)

    @field_validator("name", mode="before")
    @classmethod
    def _name(cls, v: Any) -> Any:
        if not isinstance(v, str) or not _NAME_RE.match(v) or len(v) > 100:
            raise ValueError(
                "must be a short name of letters, digits, '_', '-' and '.' that does not start "
                f"with '.' or '-' (it names the output folder), got {describe(v)}"
            )
        return v

    @field_validator("description", mode="before")
    @classmethod
    def _description(cls, v: Any) -> Any:
        if v is not None and not isinstance(v, str):
            raise ValueError(f"must be text, got {describe(v)}")
        return v

    @field_validator("vehicle", mode="before")
    @classmethod
    def _vehicle(cls, v: Any) -> Any:
        if isinstance(v, str) and v in VEHICLES:
            return v
        hint = closest(v, VEHICLES) if isinstance(v, str) else ""
        raise ValueError(f"must be one of car, aircraft, static, got {describe(v)}{hint}")

    @model_validator(mode="after")
    def _motion_source(self):
        if self.trajectory is None and not self.segments:
            raise issues(
                (
                    (),
                    "give the motion: segments (a non-empty list) or trajectory (a recorded "
                    "trajectory file); none was given",
                )
            )
        if self.trajectory is not None and self.segments:
            raise issues(
                (("trajectory",), "give segments or trajectory, not both: both were given")
            )
        if self.trajectory is None and self.initial is None:
            raise issues((("initial",), "required key is missing"))
        if self.trajectory is not None and self.initial is not None:
            raise issues(
                (
                    ("initial",),
                    "a recorded trajectory starts where its first sample is, with the attitude "
                    "and speed the samples give, so initial (a start position, heading, speed and "
                    "pitch for segments) would be ignored or contradict it; remove initial, or "
                    "give segments instead of trajectory",
                )
            )
        if self.suspension is not None and self.vehicle != "car":
            raise issues(
                (
                    ("suspension",),
                    f"a suspension rolls and pitches a car on its wheels; vehicle is "
                    f"{self.vehicle}",
                )
            )
        return self

    @model_validator(mode="after")
    def _vehicle_rules(self):
        vehicle, ini = self.vehicle, self.initial
        problems: list[tuple[tuple, str]] = []
        if ini is None:  # a recorded trajectory: its samples are checked when it is read
            pass
        elif vehicle == "static":
            if ini.speed_mps != 0:
                problems.append(
                    (
                        ("initial", "speed_mps"),
                        f"must be 0 for a static platform, got {num(ini.speed_mps)}",
                    )
                )
            if not -90.0 <= ini.pitch_deg <= 90.0:
                problems.append(
                    (
                        ("initial", "pitch_deg"),
                        f"pitch must be within [-90, 90] deg, got {num(ini.pitch_deg)}",
                    )
                )
        else:
            if ini.roll_deg != 0:
                problems.append(
                    (
                        ("initial", "roll_deg"),
                        f"must be 0 for {_article(vehicle)} (its roll follows the motion), "
                        f"got {num(ini.roll_deg)}",
                    )
                )
            if not abs(ini.pitch_deg) < MAX_PATH_ANGLE_DEG:
                problems.append(
                    (
                        ("initial", "pitch_deg"),
                        "the initial flight-path angle must be within (-60, 60) deg, "
                        f"got {num(ini.pitch_deg)}",
                    )
                )
        allowed = VEHICLE_SEGMENTS[vehicle]
        ramps = DEFAULT_RAMP_S[vehicle]
        for i, seg in enumerate(self.segments):
            if seg.kind not in allowed:
                problems.append(
                    (
                        ("segments", i),
                        f"{_article(vehicle)} cannot do '{seg.kind}'; segments allowed for "
                        f"{vehicle}: {', '.join(allowed)}",
                    )
                )
            elif "ramp_s" in type(seg).model_fields and seg.ramp_s is None:
                # A segment of duration_s has room for two ramps of at most half of it: the
                # default is filled in no longer, so that the manifest holds the ramp flown.
                ramp = ramps[seg.kind]
                if seg.duration_s is not None:
                    ramp = min(ramp, 0.5 * seg.duration_s)
                # frozen models: the list is ours, its items are replaced by filled copies
                self.segments[i] = seg.model_copy(update={"ramp_s": ramp})
        if problems:
            raise issues(*problems)
        return self

    @model_validator(mode="after")
    def _sensor_rules(self):
        problems = self.sensor_problems(self.imu_rate_hz)
        if problems:
            raise issues(*problems)
        return self

    def sensors(self) -> list[tuple[Any, Any]]:
        """``(plug-in, block)`` of every registered sensor, the block None where not given."""
        return [(p, getattr(self, p.key)) for p in plugins()]

    def sensor_problems(self, imu_rate_hz: float, duration_s: float | None = None):
        """``(key path, message)`` of every sensor setting the run cannot honour."""
        run = Run(self.vehicle, float(imu_rate_hz), self.start, duration_s)
        out: list[tuple[tuple, str]] = []
        for plugin, config in self.sensors():
            if config is not None and plugin.problems is not None:
                out += [((plugin.key, *loc), msg) for loc, msg in plugin.problems(config, run)]
        return out

    def check_run(self, imu_rate_hz: float, duration_s: float) -> None:
        """Check the sensors against the run: its IMU rate (after a ``--rate`` override) and its
        duration (the time of the last IMU epoch, known once the trajectory is built).

        Raises :class:`ProfileError` naming the key path (``gnss.outages[1].end_s``).  A run of
        more than :data:`MAX_EPOCHS` IMU epochs is refused at ``imu_rate_hz``.
        """
        problems = self.sensor_problems(imu_rate_hz, duration_s)
        epochs = duration_s * imu_rate_hz + 1
        if not epochs <= MAX_EPOCHS:
            problems.insert(
                0,
                (
                    ("imu_rate_hz",),
                    f"{num(imu_rate_hz)} Hz over {duration_s:.6g} s is {epochs:.4g} epochs; "
                    f"imusim writes at most {MAX_EPOCHS:,} (10 days at 100 Hz, about 40 GB): "
                    "lower the rate or shorten the profile",
                ),
            )
        if problems:
            raise ProfileError.from_issues(
                self._source, [(format_path(loc), msg) for loc, msg in problems]
            )

    # -- conveniences ------------------------------------------------------------------------------

    @property
    def source(self) -> str:
        """Where the profile came from (a file path or ``"<profile>"``), for error messages."""
        return self._source

    @property
    def source_record(self) -> dict:
        """Where the profile came from, as the manifest records it: the same wherever it is run.

        ``{"profile_source": "car.yaml", "profile_sha256": "<hex>"}`` for a file: its name and
        the sha256 of the bytes read, not the path, which depends on the working directory
        (``car.yaml`` and ``/home/me/car.yaml`` are the same profile) and would leak the
        machine's folders into shared datasets; the digest identifies the content exactly and
        the manifest holds the resolved profile anyway.  ``"<profile>"`` (or the given source)
        and None for a profile that was not read from a file.
        """
        if self._source_sha256 is None:
            return {"profile_source": self._source, "profile_sha256": None}
        return {"profile_source": Path(self._source).name, "profile_sha256": self._source_sha256}

    def error(self, path: str, message: str) -> ProfileError:
        """A :class:`ProfileError` about this profile (for checks done by the trajectory builder).

        Usage: ``raise profile.error(profile.segment_path(3, "rate_mps"), "must be below ...")``.
        """
        return ProfileError(self._source, path, message)

    def segment_path(self, index: int, key: str | None = None) -> str:
        """The user's key path of segment ``index`` or of its ``key``: ``segments[3].turn``."""
        path = f"segments[{index}].{self.segments[index].kind}"
        return f"{path}.{key}" if key else path

    def resolved(self) -> dict:
        """A plain JSON-able dict of the profile with every default filled in.

        Segments are in the YAML's one-key form; ``profile_from_dict(p.resolved())`` gives ``p``
        back.
        """
        return {
            "name": self.name,
            "description": self.description,
            "vehicle": self.vehicle,
            "imu_rate_hz": self.imu_rate_hz,
            "constant_gravity_mps2": self.constant_gravity_mps2,
            # No initial with a recorded trajectory (its first sample is the start).
            **({"initial": self.initial.model_dump(mode="json")} if self.initial else {}),
            "segments": [seg.resolved() for seg in self.segments],
            "start_time": self.start_time,
            # The optional motion blocks only when given: other profiles resolve as before.
            **{
                key: block.model_dump(mode="json")
                for key in ("trajectory", "vibration", "suspension")
                if (block := getattr(self, key)) is not None
            },
            # Sensors the profile does not have are left out (an empty key means the defaults).
            **{p.key: cfg.model_dump(mode="json") for p, cfg in self.sensors() if cfg is not None},
        }


#: A validated profile: the motion (:class:`_Motion`) plus one optional block per sensor plug-in.
Profile = create_model(
    "Profile",
    __base__=_Motion,
    __module__=__name__,
    __doc__="A validated profile; ``segments`` holds the segment models in order and each sensor "
    "plug-in's block is the field of its key (None when the profile has none).",
    **{p.key: (typing.Optional[p.config], None) for p in plugins()},  # noqa: UP045
)


def _article(vehicle: str) -> str:
    return {"car": "a car", "aircraft": "an aircraft", "static": "a static platform"}[vehicle]


# --------------------------------------------------------------------------------------------------
# From pydantic errors to the user's terms


def _models_in(annotation) -> list[type[BaseModel]]:
    """The pydantic models an annotation can hold (through Optional, list, Annotated, unions)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in typing.get_args(annotation) for m in _models_in(arg)]


def _model_at(loc: tuple) -> type[BaseModel] | None:
    """The model of the mapping at key path ``loc`` (for the list of its allowed keys)."""
    model: type[BaseModel] = Profile
    parts = list(loc)
    while parts:
        part = parts.pop(0)
        if isinstance(part, int):
            continue  # an item of a list: the list's model stands for it
        field_ = model.model_fields.get(str(part))
        if field_ is None:
            return None
        found = _models_in(field_.annotation)
        if len(found) > 1:  # a tagged union (segments): the item's kind follows its index
            while parts and isinstance(parts[0], int):
                parts.pop(0)
            kind = parts.pop(0) if parts else None
            found = [m for m in found if getattr(m, "kind", None) == kind]
        if len(found) != 1:
            return None
        model = found[0]
    return model


def _unknown_key(parent: tuple, key: Any) -> str:
    model = _model_at(parent)
    if model is None:
        return f"unknown key {str(key)!r}"
    head = f"unknown key {str(key)!r}"
    if model is Profile and str(key) in Initial.model_fields:
        head += " (it belongs under 'initial')"
    return with_choices(head, key, list(model.model_fields), "allowed keys")


_BOUNDS = {
    "greater_than": ("gt", ">"),
    "greater_than_equal": ("ge", ">="),
    "less_than": ("lt", "<"),
    "less_than_equal": ("le", "<="),
}


def _message(err: dict) -> str:
    typ, ctx, value = err["type"], err.get("ctx") or {}, err.get("input")
    got = describe(value)
    if typ == "missing":
        return "required key is missing"
    if typ in _BOUNDS:
        key, op = _BOUNDS[typ]
        return f"must be {op} {num(ctx[key])}, got {got}"
    if typ in ("float_type", "float_parsing", "int_type", "int_parsing", "int_from_float"):
        return f"must be a number, got {got}"
    if typ == "finite_number":
        return f"must be a finite number, got {got}"
    if typ in ("string_type", "string_unicode"):
        return f"must be text, got {got}"
    if typ in ("model_type", "model_attributes_type", "dict_type"):
        return f"must be a mapping of keys, got {got}"
    if typ in ("list_type", "tuple_type", "iterable_type"):
        return f"must be a list, got {got}"
    if typ == "too_short":
        if ctx.get("min_length") == 1:
            return "must not be empty"
        return f"must have at least {ctx.get('min_length')} items, got {ctx.get('actual_length')}"
    if typ in ("value_error", "assertion_error") and "error" in ctx:
        return str(ctx["error"])
    if typ == "literal_error":
        return f"must be {ctx.get('expected')}, got {got}"
    msg = str(err.get("msg", "invalid value"))
    for prefix in ("Value error, ", "Assertion failed, "):
        msg = msg.removeprefix(prefix)
    return msg.replace("Input should be", "must be") + f", got {got}"


def _issues_from(exc: ValidationError) -> list[tuple[tuple, tuple, str]]:
    """``(path loc, loc of the YAML line to show, message)`` for each pydantic error."""
    out: list[tuple[tuple, tuple, str]] = []
    for err in exc.errors(include_url=False):
        loc = tuple(err["loc"])
        if err["type"] == ERROR_TYPE:
            out.extend((loc + tuple(rel), loc + tuple(rel), m) for rel, m in err["ctx"]["issues"])
        elif err["type"] == "extra_forbidden" and loc:
            # reported at the parent; the message names the key, the line is the key's
            out.append((loc[:-1], loc, _unknown_key(loc[:-1], loc[-1])))
        else:
            out.append((loc, loc, _message(err)))
    return out


# --------------------------------------------------------------------------------------------------
# YAML reading


# libyaml's parser when PyYAML has it: a profile parses ~10x faster, which the pytest plugin's
# cache key (the resolved profile, computed on every fixture call) feels.
_BaseLoader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _Loader(_BaseLoader):
    """Safe YAML loader that rejects duplicate and non-text keys and reads 1e3 as a number."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: set = set()
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                if not isinstance(key, str):
                    raise yaml.constructor.ConstructorError(
                        None,
                        None,
                        f"key {key_node.value!r} is not a name (YAML reads it as {key!r}; "
                        "quote it if you mean the text)",
                        key_node.start_mark,
                    )
                if key in seen:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key!r}", key_node.start_mark
                    )
                seen.add(key)
        return super().construct_mapping(node, deep=deep)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


#: Largest profile [bytes]: the shipped ones are 1-4 KiB; 1 MiB holds tens of thousands of
#: segments, and bounds what a wrong file (a log, /dev/zero) makes imusim read.
MAX_PROFILE_BYTES = 1 << 20
#: Deepest nesting of mappings and lists: a profile needs 4 (segments, an item, its kind, an
#: axis list), its sensor blocks 4 (gnss.outages[1]); 32 leaves room and keeps every later
#: recursive step (YAML composer and constructor, validation, JSON) far from Python's limit.
MAX_NESTING = 32
#: Most values (scalars, mappings, lists) once aliases are expanded: a few anchors referring to
#: each other can stand for billions of values (an "alias bomb") that validation would visit.
MAX_YAML_NODES = 1_000_000


def _check_structure(text: str, source: str) -> None:
    """Refuse YAML nested deeper than MAX_NESTING or expanding to more than MAX_YAML_NODES.

    Walks PyYAML's event stream, which the parser produces with an explicit stack; composing
    or constructing the document recurses once per level and would hit Python's recursion
    limit (a RecursionError) on a deep document, before any check could run on the tree.
    Raises :class:`ProfileError` with the line; YAML errors propagate (the caller words them).
    """
    depth = nodes = 0
    # Per open collection: its anchor, the node count and depth at its start, its deepest level.
    frames: list[list] = []
    anchored: dict[str, tuple[int, int]] = {}  # anchor -> (nodes, levels) it stands for
    for event in yaml.parse(text, Loader=_Loader):
        line = event.start_mark.line + 1 if event.start_mark is not None else 0
        extra_depth = 0
        if isinstance(event, yaml.CollectionStartEvent):
            depth += 1
            nodes += 1
            frames.append([event.anchor, nodes, depth, depth])
        elif isinstance(event, yaml.CollectionEndEvent):
            anchor, start, level, deepest = frames.pop()
            if anchor:
                anchored[anchor] = (nodes - start + 1, deepest - level + 1)
            if frames:
                frames[-1][3] = max(frames[-1][3], deepest)
            depth -= 1
        elif isinstance(event, yaml.ScalarEvent):
            nodes += 1
            if event.anchor:
                anchored[event.anchor] = (1, 0)
        elif isinstance(event, yaml.AliasEvent):
            count, extra_depth = anchored.get(event.anchor, (1, 0))
            nodes += count
            if frames:
                frames[-1][3] = max(frames[-1][3], depth + extra_depth)
        if depth + extra_depth > MAX_NESTING:
            raise ProfileError(
                source,
                "",
                f"the YAML is nested more than {MAX_NESTING} levels deep (line {line}); a "
                "profile needs 4 or 5 levels of mappings and lists",
            )
        if nodes > MAX_YAML_NODES:
            raise ProfileError(
                source,
                "",
                f"the YAML holds more than {MAX_YAML_NODES:,} values once its aliases are "
                f"expanded (line {line}); a profile holds a few hundred",
            )


def _yaml_error(exc: yaml.YAMLError) -> str:
    mark = getattr(exc, "problem_mark", None)
    problem = " ".join(str(getattr(exc, "problem", None) or exc).split())
    context, context_mark = getattr(exc, "context", None), getattr(exc, "context_mark", None)
    if context:
        where = f" at line {context_mark.line + 1}" if context_mark is not None else ""
        problem += f" ({' '.join(str(context).split())}{where})"
    mark = mark or context_mark
    if mark is not None:
        return f"invalid YAML at line {mark.line + 1}, column {mark.column + 1}: {problem}"
    return f"invalid YAML: {problem}"


def _line_of(root, loc: tuple) -> int | None:
    """The 1-based line of the deepest node along ``loc`` in a composed YAML tree."""
    node, line = root, None
    for part in loc:
        if isinstance(node, yaml.MappingNode):
            for key_node, value_node in node.value:
                if key_node.value == str(part):
                    line, node = key_node.start_mark.line + 1, value_node
                    break
            else:
                break
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int):
            if not 0 <= part < len(node.value):
                break
            node = node.value[part]
            line = node.start_mark.line + 1
        else:
            break
    return line


# --------------------------------------------------------------------------------------------------
# Entry points


def _safe_default_name(name: str) -> str:
    cleaned = re.sub(r"[^\w.\-]+", "_", str(name)).lstrip(".-")[:100]
    return cleaned or "profile"


def _validate(data: Any, source: str, default_name: str, text: str | None) -> Profile:
    if not isinstance(data, dict):
        got = "an empty document" if data is None else describe(data)
        raise ProfileError(
            source,
            "",
            "the top level must be a mapping with the keys vehicle, imu_rate_hz, initial, "
            f"segments (and optionally name, description, constant_gravity_mps2), got {got}",
        )
    if "name" not in data:
        data = {"name": _safe_default_name(default_name), **data}
    for key in data:  # a block of a broken sensor plug-in: say why, not "unknown key"
        if isinstance(key, str) and (why := broken_plugin(key)) is not None:
            raise ProfileError(source, "", why)
    try:
        profile = Profile.model_validate(data)
    except ValidationError as exc:
        problems = _issues_from(exc)
        root = None
        if text is not None:
            try:
                root = yaml.compose(text, Loader=_Loader)
            except yaml.YAMLError:  # pragma: no cover - it parsed a moment ago
                root = None
        located = []
        for loc, line_loc, msg in problems:
            line = _line_of(root, line_loc) if root is not None else None
            located.append((line or 0, format_path(loc), f"{msg} (line {line})" if line else msg))
        located.sort(key=lambda item: item[0])  # in the order of the file; stable otherwise
        found = [(path, msg) for _, path, msg in located]
        raise ProfileError.from_issues(source, found) from None
    profile._source = source
    return profile


def profile_from_dict(
    data: dict, source: str = "<profile>", default_name: str = "profile"
) -> Profile:
    """Validate a profile given as a plain dict (as read from YAML).

    ``source`` names where it came from in error messages; ``default_name`` is the name used when
    ``data`` has no ``name``.  Raises :class:`ProfileError`.
    """
    return _validate(data, str(source), default_name, None)


def load_profile(path) -> Profile:
    """Read and validate a profile YAML file; its name defaults to the file's stem.

    ``path`` is a YAML file or, when no file of that name exists, the name of a shipped profile
    (``"car"`` or ``"car.yaml"``, :mod:`imusim.profile.shipped`), as ``imusim generate --profile``
    takes.

    Raises :class:`ProfileError` for a missing or unreadable file, malformed YAML (with line and
    column) and any invalid content (with the key path and line).
    """
    source = str(path)
    if source == "":
        # Path("") is the working directory: say what is wrong rather than "is a directory".
        raise ProfileError(
            "''", "", "the profile path is empty; give a YAML file such as trajectories/car.yaml"
        )
    p = Path(path)
    if not os.path.lexists(p):
        # As the command line does: a path that exists is a path, else a shipped profile's name.
        p = shipped.path(source) or p
    try:
        # A regular file only, opened without blocking and never read past the limit: a FIFO,
        # /dev/zero or a huge file is refused instead of hanging or filling the memory.
        raw = read_bounded(p, MAX_PROFILE_BYTES)
    except UserFileError as exc:
        if "larger than" in str(exc):
            raise ProfileError(
                source,
                "",
                f"larger than {MAX_PROFILE_BYTES >> 20} MiB; a profile is a short YAML file "
                "(the shipped ones are a few KiB): is this the right file?",
            ) from None
        if str(exc) == "no such file":
            raise ProfileError(source, "", "no such profile file") from None
        if str(exc).startswith("is a directory"):
            raise ProfileError(source, "", "is a directory, not a profile file") from None
        raise ProfileError(source, "", str(exc)) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProfileError(
            source, "", f"not a UTF-8 text file (byte {exc.start} cannot be decoded)"
        ) from None
    profile = profile_from_text(text, source, p.stem)
    profile._source_sha256 = hashlib.sha256(raw).hexdigest()
    return profile


def profile_from_text(text: str, source: str = "<profile>", default_name: str = "profile"):
    """Validate a profile given as YAML text (what :func:`load_profile` reads from a file).

    The text's size and structure are bounded before anything recursive sees it
    (:data:`MAX_PROFILE_BYTES`, :data:`MAX_NESTING`, :data:`MAX_YAML_NODES`).  Raises
    :class:`ProfileError`.
    """
    source = str(source)
    if len(text) > MAX_PROFILE_BYTES:
        raise ProfileError(
            source, "", f"larger than {MAX_PROFILE_BYTES >> 20} MiB; a profile is a short file"
        )
    try:
        _check_structure(text, source)
        data = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        raise ProfileError(source, "", _yaml_error(exc)) from None
    return _validate(data, source, default_name, text)


def replace_block(profile: Profile, key: str, data: dict) -> Profile:
    """The profile with its block ``key`` (``"imu"``, ``"gnss"``...) replaced by ``data``.

    The whole profile is validated again, so a block that does not fit the rest (an odometer on
    an aircraft) is refused.  Raises :class:`ProfileError` with the key paths of the problems.
    """
    new = _validate({**profile.resolved(), key: data}, profile.source, profile.name, None)
    new._source_sha256 = profile._source_sha256  # the same file, one block replaced
    return new
