"""Building blocks for the validated, frozen configuration.

Every section is a :class:`StrictModel`: unknown keys are errors naming the key, values
are validated on load and the objects are immutable afterwards. Units live in field names
(``mass_kg``) or, where a name cannot carry them, in the field description.
"""

from __future__ import annotations

import types
import typing
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, field_validator, model_validator

__all__ = ["StrictModel", "Vec3", "Vec6", "as_array"]


def _is_tuple_type(annotation: Any) -> bool:
    """True for ``tuple[...]`` and ``tuple[...] | None`` annotations."""
    origin = typing.get_origin(annotation)
    if origin is tuple or annotation is tuple:
        return True
    if origin is typing.Union or origin is types.UnionType:
        return any(_is_tuple_type(a) for a in typing.get_args(annotation))
    return False


class StrictModel(BaseModel):
    """Frozen pydantic model that rejects unknown keys, non-finite floats and loose types.

    Types are strict (pydantic's strict mode): a float key takes an integer or a float, never a
    bool (``mass_kg: true``) or a string (``"3"``); an integer key takes only an integer (not
    ``2.5``, not ``2.0``); a bool key only ``true`` / ``false`` (not ``0``, ``1`` or ``"yes"``);
    a string key only a string. YAML lists are accepted where the schema has a tuple (YAML has
    no tuples); their elements are strict too.
    """

    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        strict=True,
        allow_inf_nan=False,
        validate_default=True,
        use_attribute_docstrings=True,
    )

    @model_validator(mode="before")
    @classmethod
    def _lists_to_tuples(cls, data: Any) -> Any:
        """YAML and JSON give lists; strict mode wants tuples where the schema has them."""
        if not isinstance(data, dict):
            return data
        out = dict(data)
        for name, info in cls.model_fields.items():
            v = out.get(name)
            if isinstance(v, list) and _is_tuple_type(info.annotation):
                out[name] = tuple(v)
        return out


#: Three finite floats (a position or direction in metres, or per-axis values).
Vec3 = tuple[float, float, float]
#: Six finite floats, one per body degree of freedom [X, Y, Z, K, M, N].
Vec6 = tuple[float, float, float, float, float, float]


def as_array(values: tuple[float, ...]) -> np.ndarray:
    """Return a configuration tuple as a fresh 1-D float64 array."""
    return np.array(values, dtype=np.float64)


def nonnegative_each(values: tuple[float, ...]) -> tuple[float, ...]:
    """Validator helper: every element must be >= 0."""
    if any(v < 0 for v in values):
        raise ValueError(f"every element must be >= 0, got {list(values)}")
    return values


def positive_each(values: tuple[float, ...]) -> tuple[float, ...]:
    """Validator helper: every element must be > 0."""
    if any(v <= 0 for v in values):
        raise ValueError(f"every element must be > 0, got {list(values)}")
    return values


__all__ += ["nonnegative_each", "positive_each", "field_validator"]
