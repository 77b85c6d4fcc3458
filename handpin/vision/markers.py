"""Fast per-camera marker detection (paper 3.1-3.2, eq. 1) with the centroids of ``ColorLUT.detect``.

A marker's centroid is the mean pixel coordinate of the largest 8-connected blob of its label with at least
``min_area`` pixels (:mod:`handpin.vision.blobs`). :class:`MarkerDetector` labels only a window around each
marker's last blob and searches the whole frame only for a marker it lost; why its centroids equal the
whole-frame ones is in ``docs/vision.md``.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from handpin.types import BoolArray, FloatArray, Image
from handpin.vision.blobs import (
    MIN_AREA,
    Blob,
    Detection,
    check_count,
    find_markers,
    label_mask,
    largest_blob,
    largest_blob_of_label,
)
from handpin.vision.colors import ColorModel, check_colors
from handpin.vision.lut import MARKER_NAMES, ColorLUT, check_bgr_image

# ColorLUT, MARKER_NAMES, MIN_AREA, Detection and find_markers are re-exported: callers import them from here.
__all__ = [
    "BOX_RETEST",
    "MARKER_NAMES",
    "MIN_AREA",
    "REFRESH_EVERY",
    "WINDOW_MARGIN",
    "ColorLUT",
    "Detection",
    "FrameSearch",
    "MarkerDetector",
    "find_markers",
]

WINDOW_MARGIN = 24  # [px] a window reaches this far (or half the blob size) beyond the predicted blob
REFRESH_EVERY = 30  # [frames] between whole-frame detections (a second of 30 Hz video)
SUSPECT_FRACTION = 0.35  # a blob below this fraction of the marker's last normal area is re-searched
_SUSPECT_DECAY = 0.97  # per frame: an old normal area fades, so a marker that truly shrank is accepted
BOX_RETEST = 8  # whole-frame searches of a colour whose box held most of the frame before its box is tested again
_MAX_GROWTH = 6  # window enlargements before a tracked marker is searched for in the whole frame


class MarkerDetector:
    """Fast per-camera marker detection with the centroids of ``ColorLUT.detect``.

    Keep one per camera and feed it that camera's frames in order. Each marker
    seen in the last frame is looked for in a window around its blob, shifted by
    its last motion; a marker not found there, not seen before, or last seen as
    a blob under ``SUSPECT_FRACTION`` of its earlier area (clutter standing in
    for it?) is searched for in the whole frame, so a marker that reappears
    anywhere is found in its first frame back. Every ``refresh_every`` frames
    (0 = never) the whole frame is detected instead; give the second camera of a
    pair ``refresh_offset=refresh_every // 2`` so the two never refresh in the
    same frame. ``searched`` tells which markers the last call searched the whole
    frame for.

    Args:
        colors: the colour model that labels the pixels.
        min_area: smallest blob [px] taken as a marker.
        margin: how far [px] a window reaches beyond the predicted blob (at least half the blob's size).
        refresh_every: frames between whole-frame detections; 0 = never.
        refresh_offset: frames by which this camera's refreshes are shifted.
    """

    _boxes: npt.NDArray[np.int64]  # (6, 4) last blob boxes (x, y, w, h) [px], zeros = not seen
    _centroids: FloatArray  # (6, 2) last centroids [px], NaN = not seen
    _velocity: FloatArray  # (6, 2) [px / frame] last motion of each centroid
    _normal_area: FloatArray  # (6,) [px] the marker's area when last not suspect
    _suspect: BoolArray  # (6,) last blob far smaller than the marker was

    def __init__(
        self,
        colors: ColorModel,
        *,
        min_area: int = MIN_AREA,
        margin: int = WINDOW_MARGIN,
        refresh_every: int = REFRESH_EVERY,
        refresh_offset: int = 0,
    ):
        check_colors(colors)
        self.colors = colors
        self.min_area = check_count("min_area", min_area, 1)
        self.margin = check_count("margin", margin, 1)
        self.refresh_every = check_count("refresh_every", refresh_every, 0)
        self.refresh_offset = check_count("refresh_offset", refresh_offset, 0)
        self._shape: tuple[int, ...] | None = None
        self._frame = -1
        self.searched: BoolArray = np.zeros(len(MARKER_NAMES), bool)
        self.reset()

    def reset(self) -> None:
        """Forget all markers: the next frame is searched whole."""
        n = len(MARKER_NAMES)
        self._boxes = np.zeros((n, 4), np.int64)
        self._centroids = np.full((n, 2), np.nan)
        self._velocity = np.zeros((n, 2))
        self._normal_area = np.zeros(n)
        self._suspect = np.zeros(n, bool)

    def detect(self, image: Image) -> FloatArray:
        """(6, 2) float64 centroids (x, y) [px] of the markers in this frame; NaN = not seen."""
        return self.detect_full(image).centroids

    def detect_full(self, image: Image) -> Detection:
        """:class:`~handpin.vision.blobs.Detection` of the six markers in the next frame of this camera."""
        image = check_bgr_image(image)
        if image.shape != self._shape:
            self._shape = image.shape
            self.reset()
        self._frame += 1
        if self.refresh_every and (self._frame + self.refresh_offset) % self.refresh_every == 0:
            det = find_markers(self.colors.label_unchecked(image), self.min_area)
            self.searched = np.ones(len(MARKER_NAMES), bool)
        else:
            det = self._detect_tracked(image)
        self._remember(det)
        return det

    def _remember(self, det: Detection) -> None:
        moved = det.centroids - self._centroids
        self._velocity = np.where(np.isfinite(moved), moved, 0.0)
        self._centroids = det.centroids.copy()
        self._boxes = det.boxes.copy()
        normal = det.seen & (det.areas >= SUSPECT_FRACTION * self._normal_area)
        self._normal_area = np.where(normal, det.areas, self._normal_area * _SUSPECT_DECAY)
        self._suspect = det.seen & ~normal

    def _detect_tracked(self, image: Image) -> Detection:
        track = (self._boxes[:, 2] > 0) & ~self._suspect
        blobs = [self._track(image, k) if track[k] else None for k in range(len(MARKER_NAMES))]
        self.searched = np.array([b is None for b in blobs])
        if self.searched.any():
            search = FrameSearch(self.colors, image, self.min_area)
            for k in np.flatnonzero(self.searched).tolist():
                blobs[k] = search.find(k + 1)
        return Detection.from_blobs(blobs)

    def _track(self, image: Image, k: int) -> Blob | None:
        """The marker's blob in a window around its predicted box, or None if not there."""
        height, width = image.shape[:2]
        x, y, w, h = (int(v) for v in self._boxes[k])
        dx, dy = (int(round(v)) for v in self._velocity[k])
        pad = max(self.margin, max(w, h) // 2)
        x0, y0, x1, y1 = x + dx - pad, y + dy - pad, x + dx + w + pad, y + dy + h + pad
        for _ in range(_MAX_GROWTH):
            x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
            if x0 >= x1 or y0 >= y1:
                return None
            labels = self.colors.label_unchecked(image[y0:y1, x0:x1])
            blob = largest_blob(label_mask(labels, k + 1), self.min_area, x0, y0)  # in frame coordinates
            if blob is None:
                return None
            clipped = (
                (blob.x == x0 and x0 > 0)
                or (blob.y == y0 and y0 > 0)
                or (blob.x + blob.w == x1 and x1 < width)
                or (blob.y + blob.h == y1 and y1 < height)
            )
            if not clipped:
                return blob
            pad = max(self.margin, max(blob.w, blob.h) // 2)
            x0, y0, x1, y1 = blob.x - pad, blob.y - pad, blob.x + blob.w + pad, blob.y + blob.h + pad
        return None  # a blob that keeps growing: leave it to the whole-frame search


class FrameSearch:
    """Whole-frame search for lost markers in one image, labelling only what it must.

    A marker's pixels all lie in its colour box (``ColorLUT.color_boxes``), so a
    cheap ``inRange`` rules a marker out, or bounds the rectangle to label.
    :class:`~handpin.vision.candidates.CandidateDetector` uses :meth:`region` too.
    """

    def __init__(self, colors: ColorModel, image: Image, min_area: int, unbounded: list[int] | None = None):
        self.colors, self.image, self.min_area = colors, image, min_area
        self._labels: Image | None = None  # the whole frame's labels, once a search needs most of it
        # per label: searches left that skip the box test, which bounded nothing lately (the caller's, kept
        # over frames; None = always test). Either way every pixel of the label is in what is labelled.
        self._unbounded = unbounded

    def region(self, label: int) -> tuple[Image, int, int] | None:
        """(labels, x, y): a labelled rectangle at ``(x, y)`` [px] holding every pixel of ``label``, or None.

        None = fewer than ``min_area`` pixels of the frame can have the label.
        """
        if self._labels is not None:
            return self._labels, 0, 0
        skip = self._unbounded
        if skip is not None and skip[label - 1] > 0:
            skip[label - 1] -= 1
            self._labels = self.colors.label_unchecked(self.image)
            return self._labels, 0, 0
        lo, hi = self.colors.color_boxes[label - 1]
        candidates = cv2.inRange(self.image, lo, hi)
        if cv2.countNonZero(candidates) < self.min_area:
            return None
        x, y, w, h = cv2.boundingRect(candidates)
        height, width = self.image.shape[:2]
        if 2 * w * h > width * height:
            if skip is not None:  # a box that holds most of the scene: not tested again for a while
                skip[label - 1] = BOX_RETEST
            self._labels = self.colors.label_unchecked(self.image)
            return self._labels, 0, 0
        return self.colors.label_unchecked(self.image[y : y + h, x : x + w]), x, y

    def find(self, label: int) -> Blob | None:
        """The largest blob of ``label`` in the whole image, or None."""
        region = self.region(label)
        if region is None:
            return None
        labels, x, y = region
        blob = largest_blob_of_label(labels, label, self.min_area)
        return None if blob is None else blob.shifted(x, y)
