"""A shape's fields as read from a file and written to one: checked values, errors naming the field, exact floats.

Private to :mod:`handpin.shape`: :class:`~handpin.shape.hand.DigitShape` and
:class:`~handpin.shape.hand.HandShape` check their values with these, and their YAML
file is read and written with them (``docs/shape.md``).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from handpin.exceptions import ModelError


def checked_number(value: object, field: str, what: str) -> float:
    """``value`` as a finite float, or a ModelError ``"<field> must be <what>, got <value>"``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        hint = ""
        if isinstance(value, str):
            try:
                float(value)
                hint = " (YAML reads a number without a decimal point before the exponent as text: write 1.0e-3)"
            except ValueError:
                pass
        raise ModelError(f"{field} must be {what}, got {value!r}{hint}")
    return float(value)


def checked_triple(value: object, field: str, what: str) -> tuple[float, float, float]:
    """``value`` as three finite floats, or a ModelError naming ``field``."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)) or len(value) != 3:
        raise ModelError(f"{field} must be a list of 3 numbers ({what}), got {value!r}")
    x, y, z = (checked_number(v, f"{field}[{i}]", "a number of metres") for i, v in enumerate(value))
    return x, y, z


def prefixed(prefix: str, exc: ModelError) -> ModelError:
    """The same error with ``prefix`` in front of its message (a field path or a file name)."""
    return ModelError(f"{prefix}{exc}")


def check_keys(raw: Mapping[Any, Any], known: tuple[str, ...], prefix: str, required: tuple[str, ...]) -> None:
    """A ModelError for the first unknown or missing key of ``raw``."""
    for key in raw:
        if key not in known:
            raise ModelError(f"{prefix}{key} is not a field of a hand shape (expected {', '.join(known)})")
    for key in required:
        if key not in raw:
            raise ModelError(f"{prefix}{key} is missing")


def yaml_float(value: float) -> str:
    """A float as YAML that reads back as the same float (PyYAML wants a '.' before an exponent)."""
    text = repr(float(value))
    mantissa, e, exponent = text.partition("e")
    if e and "." not in mantissa:
        text = f"{mantissa}.0e{exponent}"
    return text
