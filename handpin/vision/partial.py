"""Centres of partly hidden markers.

A ball marker that a finger half covers leaves a blob whose centroid (eq. 1)
lies off the ball's centre, toward the visible side: a pixel of bias is several
millimetres of depth at 0.5 m with a 0.12 m baseline. While more than half of
the ball's outline is in view, the smallest circle enclosing the blob is still
the ball's own outline, so its centre is the ball's centre. With less in view
it is the circle on the longest chord of the visible part, whose centre is
still nearer the ball's centre than the blob's centroid is (measured on the
synthetic scene, this beats dropping such markers). Once the visible part is
a small sliver, the enclosing circle is clearly smaller than the ball, and the
marker is reported not seen rather than passed on with a biased centre.

:class:`PartialMarkers` (one per camera) remembers each marker's radius from its
last complete view, so it can tell the two cases apart.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

FULL_FILL = 0.80  # blob area / area of the circle through its bounding box: above = a complete view
RADIUS_MATCH = 0.85  # enclosing radius / last complete radius: below = too little in view


class PartialMarkers:
    """Corrects or rejects the centroids of partly covered markers of one camera.

    Args:
        lut: the :class:`~handpin.vision.lut.ColorLUT` that labelled the image.
        n_markers: number of markers (labels 1..n).
    """

    def __init__(self, lut, n_markers: int = 6):
        self.lut = lut
        self.full_radius = np.full(n_markers, np.nan)  # [px] from the last complete view
        self.corrected = np.zeros(n_markers, bool)
        self.rejected = np.zeros(n_markers, bool)

    def reset(self) -> None:
        self.full_radius[:] = np.nan

    def apply(self, image: np.ndarray, detection) -> np.ndarray:
        """(6, 2) centroids [px]: ``detection``'s, with partly covered markers corrected or NaN."""
        out = detection.centroids.copy()
        self.corrected[:] = False
        self.rejected[:] = False
        for k in np.flatnonzero(detection.areas > 0).tolist():
            x, y, w, h = (int(v) for v in detection.boxes[k])
            radius_box = max(w, h) / 2.0
            if detection.areas[k] >= FULL_FILL * math.pi * radius_box ** 2:
                self.full_radius[k] = radius_box
                continue
            fit = self._enclosing_circle(image, k + 1, x, y, w, h)
            full = self.full_radius[k]
            if fit is None or not np.isfinite(full) or fit[2] < RADIUS_MATCH * full:
                out[k] = np.nan
                self.rejected[k] = True
            else:
                out[k] = fit[0], fit[1]
                self.corrected[k] = True
        return out

    def _enclosing_circle(self, image, label: int, x: int, y: int, w: int, h: int):
        """(cx, cy, r) [px] of the smallest circle around the largest blob of ``label`` in the box."""
        crop = image[y:y + h, x:x + w]
        mask = cv2.compare(self.lut.label(crop), label, cv2.CMP_EQ)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            return None
        (cx, cy), r = cv2.minEnclosingCircle(max(contours, key=cv2.contourArea))
        # contour points are pixel centres; the outline runs half a pixel outside them
        return cx + x, cy + y, r + 0.5
