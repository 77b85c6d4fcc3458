"""Centres of partly hidden markers: the smallest circle around the blob, or the marker dropped.

A finger that half covers a ball marker pulls its blob's centroid toward the visible side. While enough of
the ball's outline is in view, the smallest circle enclosing the blob is the ball's own outline and gives its
centre back; once only a sliver is left, the marker is reported not seen rather than passed on biased. The
reasoning is in ``docs/vision.md``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np

from handpin.vision.blobs import label_mask

if TYPE_CHECKING:
    from handpin.types import BoolArray, FloatArray, Image
    from handpin.vision.blobs import Detection
    from handpin.vision.colors import ColorModel

FULL_FILL = 0.80  # blob area / area of the circle through its bounding box: above = a complete view
RADIUS_MATCH = 0.85  # enclosing radius / last complete radius: below = too little in view


class PartialMarkers:
    """Corrects or rejects the centroids of partly covered markers of one camera.

    It remembers each marker's radius from its last complete view, so it can
    tell a partly covered marker (enclosing circle as large as the ball) from a
    sliver. After :meth:`apply`, ``corrected`` and ``rejected`` are the (n,)
    masks of the markers it moved or dropped.

    Args:
        colors: the colour model that labelled the image.
        n_markers: number of markers (labels 1..n).
    """

    def __init__(self, colors: ColorModel, n_markers: int = 6):
        self.colors = colors
        self.full_radius: FloatArray = np.full(n_markers, np.nan)  # [px] from the last complete view
        self.corrected: BoolArray = np.zeros(n_markers, bool)
        self.rejected: BoolArray = np.zeros(n_markers, bool)

    def reset(self) -> None:
        """Forget the markers' radii: a partly covered marker is dropped until seen whole again."""
        self.full_radius[:] = np.nan

    def apply(self, image: Image, detection: Detection) -> FloatArray:
        """(6, 2) centroids [px]: ``detection``'s, with partly covered markers corrected or NaN."""
        out = detection.centroids.copy()
        self.corrected[:] = False
        self.rejected[:] = False
        boxes = detection.boxes.tolist()  # Python numbers: numpy's per-element cost would dominate on six rows
        for k, area in enumerate(detection.areas.tolist()):
            if area <= 0:
                continue
            x, y, w, h = boxes[k]
            radius_box = max(w, h) / 2.0
            if area >= FULL_FILL * math.pi * radius_box**2:
                self.full_radius[k] = radius_box
                continue
            full = self.full_radius[k]
            if np.isfinite(full) and detection.areas[k] >= FULL_FILL * math.pi * full**2:
                continue  # as many pixels as the whole disc had: not covered, only ragged (a neighbour's pixels)
            fit = self._enclosing_circle(image, k + 1, x, y, w, h)
            if fit is None or not np.isfinite(full) or fit[2] < RADIUS_MATCH * full:
                out[k] = np.nan
                self.rejected[k] = True
            else:
                out[k] = fit[0], fit[1]
                self.corrected[k] = True
        return out

    def _enclosing_circle(
        self, image: Image, label: int, x: int, y: int, w: int, h: int
    ) -> tuple[float, float, float] | None:
        """(cx, cy, r) [px] of the smallest circle around the largest blob of ``label`` in the box."""
        crop = image[y : y + h, x : x + w]
        mask = label_mask(self.colors.label(crop), label)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            return None
        (cx, cy), r = cv2.minEnclosingCircle(max(contours, key=cv2.contourArea))
        # contour points are pixel centres; the outline runs half a pixel outside them
        return cx + x, cy + y, r + 0.5
