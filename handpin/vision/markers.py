"""Marker centroids in one camera image (paper 3.1-3.2, eq. 1).

A marker's centroid is the mean pixel coordinate ``(x, y)`` [px] (pixel centres
at integers, OpenCV's convention) of the *largest* 8-connected blob of its
label with at least ``min_area`` pixels, so specks and smaller same-coloured
clutter do not pull it. Results are ``(6, 2)`` float64 in ``MARKER_NAMES``
order, a NaN row for a marker that is not seen.

- :func:`find_markers` does this on a whole label image (stateless); it is what
  ``ColorLUT.detect`` runs.
- :class:`MarkerDetector` (one per camera) gives the same centroids faster: it
  labels only a window around each marker's last blob and searches the whole
  frame only for a marker it lost. A blob in a window is taken whole (the window
  grows while the blob touches its edge), so its centroid equals the full-frame
  one. The detectors can differ only while a *larger* blob of the same label is
  outside a tracked marker's window. The harmful case, a hidden marker stood in
  for by a small same-coloured blob of clutter, is caught: a blob far smaller
  than the marker was is searched for in the whole frame every frame, and every
  ``refresh_every`` frames the whole frame is detected anyway.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from handpin.exceptions import InputError
from handpin.vision.lut import MARKER_NAMES, ColorLUT, check_bgr_image

__all__ = ["MARKER_NAMES", "MIN_AREA", "ColorLUT", "Detection", "MarkerDetector", "find_markers"]

MIN_AREA = 12  # [px] smallest blob taken as a marker (a 2 mm marker at 1 m is ~4 px across)
WINDOW_MARGIN = 24  # [px] a window reaches this far (or half the blob size) beyond the predicted blob
REFRESH_EVERY = 30  # [frames] between whole-frame detections (1 s at 30 fps)
SUSPECT_FRACTION = 0.35  # a blob below this fraction of the marker's last normal area is re-searched
_SUSPECT_DECAY = 0.97  # per frame: an old normal area fades, so a marker that truly shrank is accepted
_MAX_GROWTH = 6  # window enlargements before a tracked marker is searched for in the whole frame


@dataclass(frozen=True)
class Detection:
    """The six markers found in one image.

    centroids: (6, 2) float64 (x, y) [px], NaN row = not seen.
    areas: (6,) int64 pixels of the chosen blob, 0 = not seen.
    boxes: (6, 4) int64 blob bounding box (x, y, w, h) [px], zeros = not seen.
    """

    centroids: np.ndarray
    areas: np.ndarray
    boxes: np.ndarray
    names = MARKER_NAMES

    @property
    def seen(self) -> np.ndarray:
        """(6,) bool: the marker was found."""
        return self.areas > 0

    @classmethod
    def empty(cls) -> "Detection":
        n = len(MARKER_NAMES)
        return cls(np.full((n, 2), np.nan), np.zeros(n, np.int64), np.zeros((n, 4), np.int64))


def _largest_blob(mask: np.ndarray, min_area: int):
    """(area, cx, cy, x, y, w, h) of the largest 8-connected blob of a 0/255 mask, or None."""
    h, w = mask.shape
    ltype = cv2.CV_16U if ((h + 1) // 2) * ((w + 1) // 2) < 65535 else cv2.CV_32S
    n, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=ltype)
    if n <= 1:
        return None
    i = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x, y, bw, bh, area = (int(v) for v in stats[i])
    if area < min_area:
        return None
    return area, float(centroids[i, 0]), float(centroids[i, 1]), x, y, bw, bh


def _blob_of_label(labels: np.ndarray, k: int, min_area: int):
    """Largest blob of label ``k`` in a whole label image, offsets included, or None."""
    mask = cv2.compare(labels, k, cv2.CMP_EQ)
    if cv2.countNonZero(mask) < min_area:
        return None
    x, y, w, h = cv2.boundingRect(mask)  # every pixel of label k lies in here
    blob = _largest_blob(mask[y:y + h, x:x + w], min_area)
    if blob is None:
        return None
    area, cx, cy, bx, by, bw, bh = blob
    return area, cx + x, cy + y, bx + x, by + y, bw, bh


def _check_count(what: str, value, lowest: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lowest:
        raise InputError(f"{what} must be an integer >= {lowest}, got {value!r}")
    return int(value)


def _check_min_area(min_area) -> int:
    return _check_count("min_area", min_area, 1)


def _as_detection(blobs: list) -> Detection:
    det = Detection.empty()
    for k, blob in enumerate(blobs):
        if blob is not None:
            area, cx, cy, x, y, w, h = blob
            det.centroids[k] = cx, cy
            det.areas[k] = area
            det.boxes[k] = x, y, w, h
    return det


def find_markers(labels: np.ndarray, min_area: int = MIN_AREA) -> Detection:
    """The largest blob of each label 1..6 in a whole ``(H, W) uint8`` label image."""
    if not isinstance(labels, np.ndarray) or labels.ndim != 2 or labels.dtype != np.uint8:
        got = f"shape {labels.shape} {labels.dtype}" if isinstance(labels, np.ndarray) else type(labels).__name__
        raise InputError(f"labels must be an (H, W) uint8 label image, got {got}")
    min_area = _check_min_area(min_area)
    return _as_detection([_blob_of_label(labels, k, min_area) for k in range(1, len(MARKER_NAMES) + 1)])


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

    min_area [px], margin [px], refresh_every [frames], refresh_offset [frames].
    """

    def __init__(self, lut: ColorLUT, *, min_area: int = MIN_AREA, margin: int = WINDOW_MARGIN,
                 refresh_every: int = REFRESH_EVERY, refresh_offset: int = 0):
        if not isinstance(lut, ColorLUT):
            raise InputError(f"lut must be a ColorLUT, got {type(lut).__name__}")
        self.lut = lut
        self.min_area = _check_min_area(min_area)
        self.margin = _check_count("margin", margin, 1)
        self.refresh_every = _check_count("refresh_every", refresh_every, 0)
        self.refresh_offset = _check_count("refresh_offset", refresh_offset, 0)
        self._boxes = self._centroids = self._velocity = None
        self._shape = None
        self._frame = -1
        self.searched = np.zeros(len(MARKER_NAMES), bool)
        self.reset()

    def reset(self) -> None:
        """Forget all markers: the next frame is searched whole."""
        n = len(MARKER_NAMES)
        self._boxes = np.zeros((n, 4), np.int64)
        self._centroids = np.full((n, 2), np.nan)
        self._velocity = np.zeros((n, 2))
        self._normal_area = np.zeros(n)  # [px] the marker's area when last not suspect
        self._suspect = np.zeros(n, bool)

    def detect(self, image: np.ndarray) -> np.ndarray:
        """(6, 2) float64 centroids (x, y) [px] of the markers in this frame; NaN = not seen."""
        return self.detect_full(image).centroids

    def detect_full(self, image: np.ndarray) -> Detection:
        """:class:`Detection` of the six markers in the next frame of this camera."""
        image = check_bgr_image(image)
        if image.shape != self._shape:
            self._shape = image.shape
            self.reset()
        self._frame += 1
        if self.refresh_every and (self._frame + self.refresh_offset) % self.refresh_every == 0:
            det = find_markers(self.lut._label(image), self.min_area)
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

    def _detect_tracked(self, image: np.ndarray) -> Detection:
        track = (self._boxes[:, 2] > 0) & ~self._suspect
        blobs = [self._track(image, k) if track[k] else None for k in range(len(MARKER_NAMES))]
        self.searched = np.array([b is None for b in blobs])
        if self.searched.any():
            search = _FrameSearch(self.lut, image, self.min_area)
            for k in np.flatnonzero(self.searched).tolist():
                blobs[k] = search.find(k + 1)
        return _as_detection(blobs)

    def _track(self, image: np.ndarray, k: int):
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
            labels = self.lut._label(image[y0:y1, x0:x1])
            blob = _largest_blob(cv2.compare(labels, k + 1, cv2.CMP_EQ), self.min_area)
            if blob is None:
                return None
            area, cx, cy, bx, by, bw, bh = blob
            clipped = ((bx == 0 and x0 > 0) or (by == 0 and y0 > 0)
                       or (bx + bw == x1 - x0 and x1 < width) or (by + bh == y1 - y0 and y1 < height))
            if not clipped:
                return area, cx + x0, cy + y0, bx + x0, by + y0, bw, bh
            pad = max(self.margin, max(bw, bh) // 2)
            x0, y0, x1, y1 = x0 + bx - pad, y0 + by - pad, x0 + bx + bw + pad, y0 + by + bh + pad
        return None  # a blob that keeps growing: leave it to the whole-frame search


class _FrameSearch:
    """Whole-frame search for lost markers in one image, labelling only what it must.

    A marker's pixels all lie in its colour box (``ColorLUT.color_boxes``), so a
    cheap ``inRange`` rules a marker out, or bounds the rectangle to label.
    """

    def __init__(self, lut: ColorLUT, image: np.ndarray, min_area: int):
        self.lut, self.image, self.min_area = lut, image, min_area
        self._labels = None  # the whole frame's labels, once a search needs most of it

    def find(self, label: int):
        if self._labels is not None:
            return _blob_of_label(self._labels, label, self.min_area)
        lo, hi = self.lut.color_boxes[label - 1]
        candidates = cv2.inRange(self.image, lo, hi)
        if cv2.countNonZero(candidates) < self.min_area:
            return None
        x, y, w, h = cv2.boundingRect(candidates)
        height, width = self.image.shape[:2]
        if 2 * w * h > width * height:
            self._labels = self.lut._label(self.image)
            return _blob_of_label(self._labels, label, self.min_area)
        blob = _blob_of_label(self.lut._label(self.image[y:y + h, x:x + w]), label, self.min_area)
        if blob is None:
            return None
        area, cx, cy, bx, by, bw, bh = blob
        return area, cx + x, cy + y, bx + x, by + y, bw, bh
