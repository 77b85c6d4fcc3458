"""One-dimensional minimisation shared by the stages (hand-length fit, camera-delay fit)."""

from __future__ import annotations

import math
from typing import Callable

_RATIO = (math.sqrt(5.0) - 1.0) / 2.0  # the golden section


def golden_section(f: Callable[[float], float], lo: float, hi: float, tolerance: float) -> float:
    """The x in [lo, hi] minimising a unimodal ``f``, to within ``tolerance`` (golden-section search)."""
    a, b = lo, hi
    c, d = b - _RATIO * (b - a), a + _RATIO * (b - a)
    fc, fd = f(c), f(d)
    while b - a > tolerance:
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - _RATIO * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + _RATIO * (b - a)
            fd = f(d)
    return c if fc <= fd else d
