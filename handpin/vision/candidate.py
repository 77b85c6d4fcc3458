"""One camera's marker candidates: :class:`Candidate` (one blob, measured) and :class:`CameraCandidates`.

What :class:`~handpin.vision.candidates.CandidateDetector` returns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from handpin.model import MARKER_NAMES

if TYPE_CHECKING:
    from handpin.types import FloatArray

__all__ = ["CameraCandidates", "Candidate", "chosen_index"]


@dataclass(frozen=True)
class Candidate:
    """One blob of a marker colour in one image.

    Attributes:
        marker: 0..5, ``MARKER_NAMES`` order.
        uv: centroid (x, y) [px].
        area: pixels of the blob.
        box: bounding box (x, y, w, h) [px].
        fill: area / area of the minimum enclosing circle (1 = a full disc); NaN = not measured.
        elongation: major / minor axis of the blob's second moments (>= 1); NaN = not measured.
        color_distance: Mahalanobis distance of the blob's mean colour to the colours the table gives the
            marker (0 = their mean); NaN = not measured.
        reason: None = accepted; else why rejected: "too large", "too small", "elongated", "hollow",
            "background", "too many" (beyond ``max_per_marker``, twice that before any size is known), "muted"
            (a coloured marker's blob whose mean colour, the camera's balance divided out, is less saturated than
            its colour's floor).
        solidity: area / convex hull area (1 = convex); NaN = not measured.
        holes: fraction of the area inside the blob's outline that is not the blob (0 = no hole); NaN = not
            measured.
        core: measured on the marker-sized disc inside a larger blob, the marker merged with a blob of its colour
            (:mod:`~handpin.vision.merged`): ``uv``, ``area`` and ``box`` are that disc's; a less certain sighting.
    """

    marker: int
    uv: tuple[float, float]
    area: int
    box: tuple[int, int, int, int]
    fill: float
    elongation: float
    color_distance: float
    reason: str | None = None
    solidity: float = math.nan
    holes: float = math.nan
    core: bool = False

    @property
    def name(self) -> str:
        """The marker's name."""
        return MARKER_NAMES[self.marker]


@dataclass(frozen=True)
class CameraCandidates:
    """The candidates of one image.

    Attributes:
        accepted: 6 tuples, one per marker, the most marker-like first, at most ``max_per_marker`` each
            (twice that while no marker's size is known).
        rejected: every other blob of at least ``NOISE_AREA`` pixels, with ``reason`` set.
    """

    accepted: tuple[tuple[Candidate, ...], ...]
    rejected: tuple[Candidate, ...]

    def uv(self, marker: int) -> FloatArray:
        """(n, 2) float64 accepted centroids [px] of that marker, best first."""
        return np.array([c.uv for c in self.accepted[marker]], dtype=np.float64).reshape(-1, 2)

    @classmethod
    def empty(cls) -> CameraCandidates:
        """No candidate at all."""
        return cls(tuple(() for _ in MARKER_NAMES), ())


def chosen_index(observed: list[Candidate], uv: FloatArray) -> int | None:
    """The candidate whose box (grown by 2 px) holds ``uv``, nearest centroid first; None if none."""
    if not np.isfinite(uv).all():
        return None
    best, best_d2 = None, math.inf
    u, v = float(uv[0]), float(uv[1])
    for i, c in enumerate(observed):
        x, y, w, h = c.box
        if x - 2 <= u <= x + w + 1 and y - 2 <= v <= y + h + 1:
            d2 = (u - c.uv[0]) ** 2 + (v - c.uv[1]) ** 2
            if d2 < best_d2:
                best, best_d2 = i, d2
    return best
