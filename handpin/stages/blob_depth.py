"""A marker's depth from its blob's size: the range one image's blob allows, calibrated on the paired markers.

A ball of diameter D at depth z [m] shows a disc of f * D / z pixels. Two measures of a blob's diameter bound
its depth from opposite sides. The blob's enclosing circle (its area over its fill) keeps the whole diameter while
less than half the ball is covered, and a motion smear only lengthens it: the depth it gives, ``f D / d_circle``,
is rarely farther than the ball. Its minor axis (its area over its elongation, as an ellipse's) keeps the diameter
across a smear, and a cover only shortens it: the depth it gives is rarely nearer. How rarely, and by how much, is
measured in the run itself: the paired markers' triangulated depths against the same two measures of their blobs,
the low and high :data:`QUANTILE` of the ratios over the last :data:`VIEWS_KEPT` views. The range is a bound that
catches the model's gross depth errors for a marker placed from one image (``docs/tracking.md``), not a measurement.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from handpin.types import FloatArray
    from handpin.vision.assignment import Assignment
    from handpin.vision.candidate import CameraCandidates, Candidate
    from handpin.vision.stereo import StereoRig

QUANTILE = 0.01  # the ratios' low (enclosing circle) and high (minor axis) quantile the range is drawn at
VIEWS_KEPT = 600  # paired views the ratios are kept from (about 50 frames of six markers in two images)
MIN_VIEWS = 60  # no range until this many views were measured (about five frames)


def _measures(c: Candidate, size: tuple[int, int]) -> tuple[float, float] | None:
    """(enclosing circle's, minor axis's) diameters [px] of a blob; None where its size says nothing.

    A blob touching the image's border is cut by it; a disc measured inside a merged blob (``core``) is the
    detector's size, not the blob's.
    """
    x, y, w, h = c.box
    if c.core or x <= 0 or y <= 0 or x + w >= size[0] or y + h >= size[1]:
        return None
    if not (c.area > 0 and c.fill > 0 and c.elongation >= 1):  # NaN (not measured) fails too
        return None
    d_area = math.sqrt(4.0 * c.area / math.pi)
    return d_area / math.sqrt(c.fill), d_area / math.sqrt(c.elongation)


class BlobDepth:
    """The depth range [m] a one-image marker's blob allows, from the paired markers' recent views."""

    def __init__(self) -> None:
        self._near: deque[float] = deque(maxlen=VIEWS_KEPT)  # log(z_triangulated / z_circle) per paired view
        self._far: deque[float] = deque(maxlen=VIEWS_KEPT)  # log(z_triangulated / z_minor)

    def reset(self) -> None:
        """Forget the measured ratios."""
        self._near.clear()
        self._far.clear()

    def learn(
        self,
        z_pairs: tuple[FloatArray, FloatArray],
        blobs: tuple[list[Candidate | None], ...],
        f: tuple[float, float],
        size: tuple[int, int],
        diameter: float,
    ) -> None:
        """Add the views of the paired markers: per camera (6,) depths [m] (NaN = not paired) and chosen blobs."""
        for z, chosen, fc in zip(z_pairs, blobs, f, strict=True):
            for zk, c in zip(z.tolist(), chosen, strict=True):
                m = None if c is None or not zk > 0 else _measures(c, size)
                if m is not None:
                    self._near.append(math.log(zk * m[0] / (fc * diameter)))
                    self._far.append(math.log(zk * m[1] / (fc * diameter)))

    def ranges(
        self, blobs: tuple[list[Candidate | None], ...], f: tuple[float, float], size: tuple[int, int], diameter: float
    ) -> tuple[FloatArray, FloatArray] | None:
        """Per camera (6, 2) [m] (nearest, farthest) depth in that camera of each chosen blob's marker (NaN = none).

        None until :data:`MIN_VIEWS` paired views were measured.
        """
        if len(self._near) < MIN_VIEWS:
            return None
        low = math.exp(float(np.quantile(self._near, QUANTILE)))
        high = math.exp(float(np.quantile(self._far, 1.0 - QUANTILE)))
        out = []
        for chosen, fc in zip(blobs, f, strict=True):
            band = np.full((len(chosen), 2), np.nan)
            for k, c in enumerate(chosen):
                m = None if c is None else _measures(c, size)
                if m is not None:
                    band[k] = fc * diameter / m[0] * low, fc * diameter / m[1] * high
            out.append(band)
        return out[0], out[1]


def chosen_blobs(
    found: tuple[CameraCandidates, CameraCandidates], result: Assignment
) -> tuple[list[Candidate | None], list[Candidate | None]]:
    """Per camera each marker's chosen blob (None = none chosen)."""
    return tuple(  # type: ignore[return-value]
        [None if i is None else cands.accepted[k][i] for k, i in enumerate(index)]
        for cands, index in zip(found, (result.index_left, result.index_right), strict=True)
    )


def paired_depths(rig: StereoRig, result: Assignment) -> tuple[FloatArray, FloatArray]:
    """Per camera (6,) the depths [m] of the markers paired in both images (NaN = not paired)."""
    paired = np.array(
        [a is not None and b is not None for a, b in zip(result.index_left, result.index_right, strict=True)]
    )
    points = np.where(paired[:, None], result.points, np.nan)
    return rig.depth(points, "left"), rig.depth(points, "right")
