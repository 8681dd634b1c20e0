"""Building blocks for the validated, frozen configuration.

Every section is a :class:`StrictModel`: unknown keys are errors naming the key, values
are validated on load and the objects are immutable afterwards. Units live in field names
(``mass_kg``) or, where a name cannot carry them, in the field description.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, field_validator

__all__ = ["StrictModel", "Vec3", "Vec6", "as_array"]


class StrictModel(BaseModel):
    """Frozen pydantic model that rejects unknown keys and non-finite floats."""

    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        allow_inf_nan=False,
        validate_default=True,
        use_attribute_docstrings=True,
    )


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
