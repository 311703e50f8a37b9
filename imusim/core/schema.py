"""Building blocks of the profile's pydantic models, shared by the motion and every sensor block.

Numbers are real numbers (not true/false, not text) and finite; models refuse unknown keys and
are frozen.  A validator reports problems at key paths relative to its own model through
:func:`issues`, which :mod:`imusim.profile.read` turns into the user's full key paths and lines.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import AfterValidator, AllowInfNan, BaseModel, BeforeValidator, ConfigDict, Field
from pydantic import Strict as _Strict
from pydantic_core import PydanticCustomError

from .messages import describe, num

__all__ = [
    "ERROR_TYPE",
    "Model",
    "NonNegative",
    "NonZero",
    "Positive",
    "Probability",
    "Real",
    "Vector3",
    "check_range",
    "exactly_one",
    "issues",
]

#: The pydantic error type that carries ``(relative key path, message)`` problems.
ERROR_TYPE = "imusim_profile"

Real = Annotated[float, _Strict(), AllowInfNan(False)]
Positive = Annotated[Real, Field(gt=0)]
NonNegative = Annotated[Real, Field(ge=0)]
Probability = Annotated[Real, Field(ge=0, lt=1)]


class Model(BaseModel):
    """A profile mapping: unknown keys are errors, values are read-only once validated."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def issues(*problems: tuple[tuple, str]) -> PydanticCustomError:
    """A pydantic error carrying problems at key paths relative to the model that raises it."""
    summary = "; ".join(
        (".".join(str(p) for p in rel) + ": " if rel else "") + msg for rel, msg in problems
    )
    return PydanticCustomError(
        ERROR_TYPE,
        "{summary}",
        {"summary": summary, "issues": [(tuple(r), m) for r, m in problems]},
    )


def exactly_one(model: BaseModel, names: tuple[str, ...]) -> tuple[tuple, str] | None:
    """The problem when not exactly one of the alternative keys ``names`` is given."""
    given = [n for n in names if getattr(model, n) is not None]
    if len(given) == 1:
        return None
    options = ", ".join(names)
    if not given:
        return ((), f"give exactly one of {options}; none was given")
    if len(given) == 2:
        return ((), f"give exactly one of {options}; got both {given[0]} and {given[1]}")
    return ((), f"give exactly one of {options}; got {', '.join(given[:-1])} and {given[-1]}")


def preset_values(data: dict, presets, default: str) -> dict:
    """The values of the preset ``data`` names (``preset:``, else ``default``), as a new dict;
    the block's own keys then override them.  Raises the block's problem for an unknown one."""
    from .messages import with_choices

    name = data.get("preset", default)
    if not isinstance(name, str) or name not in presets:
        raise issues(
            (
                ("preset",),
                with_choices(f"unknown preset {describe(name)}", name, presets, "presets"),
            )
        )
    return dict(presets[name])


def check_range(value: float, lo: float, hi: float, what: str, unit: str) -> float:
    if not lo <= value <= hi:
        raise ValueError(f"{what} must be within [{num(lo)}, {num(hi)}] {unit}, got {num(value)}")
    return value


def _nonzero(value: float) -> float:
    if value == 0:
        raise ValueError("must be nonzero (its sign gives the direction), got 0")
    return value


NonZero = Annotated[Real, AfterValidator(_nonzero)]


def _vector3(value: Any) -> Any:
    """A body- or NED-frame vector: a list of 3 finite numbers [m]."""
    if isinstance(value, (list, tuple)):
        if len(value) == 3 and all(
            isinstance(c, (int, float)) and not isinstance(c, bool) for c in value
        ):
            comps = tuple(float(c) for c in value)
            if all(math.isfinite(c) for c in comps):
                return comps
            raise ValueError(f"must be 3 finite numbers, got {list(comps)}")
        raise ValueError(
            f"must be a list of 3 numbers [x, y, z], got a list of {len(value)} item(s)"
        )
    raise ValueError(f"must be a list of 3 numbers [x, y, z], got {describe(value)}")


Vector3 = Annotated[tuple[float, float, float], BeforeValidator(_vector3)]
