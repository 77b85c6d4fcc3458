"""Small predicates shared by the argument checks of the config classes and sources."""

from __future__ import annotations

import math
from typing import TypeGuard


def _real(value: object) -> TypeGuard[int | float]:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    return isinstance(value, int) or math.isfinite(value)


def is_real(value: object) -> bool:
    """A finite Python ``int`` or ``float`` (a ``bool`` is not a number here; NaN and inf are not finite)."""
    return _real(value)


def is_positive(value: object) -> bool:
    """A finite number > 0 (see :func:`is_real`)."""
    return _real(value) and value > 0


def is_nonnegative(value: object) -> bool:
    """A finite number >= 0 (see :func:`is_real`)."""
    return _real(value) and value >= 0
