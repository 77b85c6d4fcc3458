"""Blobs of a label image: the largest 8-connected blob of a label, and the six markers' :class:`Detection`.

Both the colour table (:meth:`ColorLUT.detect <handpin.vision.lut.ColorLUT.detect>`, whole frame) and the
per-camera :class:`~handpin.vision.markers.MarkerDetector` (windows) find their blobs here, so the two give the
same centroids. Label images are ``(H, W) uint8``, ``0`` = background, ``k`` = marker ``MARKER_NAMES[k - 1]``;
pixel coordinates have pixel centres at integers (OpenCV's convention).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple, Sequence

import cv2
import numpy as np
import numpy.typing as npt

from handpin.exceptions import InputError
from handpin.model import MARKER_NAMES
from handpin.types import BoolArray, FloatArray, Image

if TYPE_CHECKING:
    from cv2.typing import MatLike

__all__ = [
    "component_mask",
    "cut_to_pixels",
    "unlike_marker",
    "MIN_AREA",
    "Blob",
    "Detection",
    "check_count",
    "find_markers",
    "label_mask",
    "largest_blob",
    "largest_blob_of_label",
]

MIN_AREA = 12  # [px] smallest blob taken as a marker: a disc about 4 px across


class Blob(NamedTuple):
    """One 8-connected blob: ``area`` [px], centroid ``(cx, cy)`` [px], bounding box ``(x, y, w, h)`` [px]."""

    area: int
    cx: float
    cy: float
    x: int
    y: int
    w: int
    h: int

    def shifted(self, dx: int, dy: int) -> Blob:
        """The blob in the coordinates of the image a window at ``(dx, dy)`` [px] was cut from."""
        return Blob(self.area, self.cx + dx, self.cy + dy, self.x + dx, self.y + dy, self.w, self.h)


@dataclass(frozen=True)
class Detection:
    """The six markers found in one image, rows in ``MARKER_NAMES`` order.

    Attributes:
        centroids: (6, 2) float64 (x, y) [px], NaN row = not seen.
        areas: (6,) int64 pixels of the chosen blob, 0 = not seen.
        boxes: (6, 4) int64 blob bounding box (x, y, w, h) [px], zeros = not seen.
    """

    centroids: FloatArray
    areas: npt.NDArray[np.int64]
    boxes: npt.NDArray[np.int64]
    names = MARKER_NAMES

    @property
    def seen(self) -> BoolArray:
        """(6,) bool: the marker was found."""
        return self.areas > 0

    @classmethod
    def empty(cls) -> Detection:
        """No marker seen."""
        n = len(MARKER_NAMES)
        return cls(np.full((n, 2), np.nan), np.zeros(n, np.int64), np.zeros((n, 4), np.int64))

    @classmethod
    def from_blobs(cls, blobs: Sequence[Blob | None]) -> Detection:
        """The detection of one blob (or None = not seen) per marker; markers beyond ``blobs`` are not seen."""
        n = len(MARKER_NAMES)
        if len(blobs) > n:
            raise InputError(f"blobs must be at most one per marker ({n}), got {len(blobs)}")
        rows = [*blobs, *([None] * (n - len(blobs)))]
        # three arrays built from rows: a numpy call per element would cost more than the rest of the detection
        nan = float("nan")
        return cls(
            np.array([(nan, nan) if b is None else (b.cx, b.cy) for b in rows], np.float64),
            np.array([0 if b is None else b.area for b in rows], np.int64),
            np.array([(0, 0, 0, 0) if b is None else (b.x, b.y, b.w, b.h) for b in rows], np.int64),
        )


def check_count(what: str, value: object, lowest: int) -> int:
    """``value`` as an ``int`` if it is an integer >= ``lowest`` (not a bool), else :class:`InputError`."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lowest:
        raise InputError(f"{what} must be an integer >= {lowest}, got {value!r}")
    return int(value)


def label_mask(labels: Image, label: int) -> Image:
    """0/255 ``uint8`` mask of the pixels of ``labels`` equal to ``label``."""
    return cv2.compare(labels, label, cv2.CMP_EQ)  # type: ignore[call-overload]  # the stub lacks a scalar src2


def largest_blob(mask: Image, min_area: int, dx: int = 0, dy: int = 0) -> Blob | None:
    """The largest 8-connected blob of a 0/255 mask if it has at least ``min_area`` pixels, else None.

    ``(dx, dy)`` [px] is added to the blob's coordinates: the position of the
    mask's window in the image it was cut from.
    """
    n, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=label_type(mask))
    if n <= 1:
        return None
    i = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x, y, bw, bh, area = (int(v) for v in stats[i])
    if area < min_area:
        return None
    return Blob(area, float(centroids[i, 0]) + dx, float(centroids[i, 1]) + dy, x + dx, y + dy, bw, bh)


def label_type(mask: Image) -> int:
    """The connected components' label type for a mask: 16 bits if they cannot run out (half as much work)."""
    h, w = mask.shape
    return cv2.CV_16U if ((h + 1) // 2) * ((w + 1) // 2) < 65535 else cv2.CV_32S  # 8-connected: enough numbers


def largest_blob_of_label(labels: Image, label: int, min_area: int) -> Blob | None:
    """The largest blob of ``label`` in a label image (or window of one), or None."""
    mask = label_mask(labels, label)
    if cv2.countNonZero(mask) < min_area:
        return None
    x, y, w, h = cv2.boundingRect(mask)  # every pixel of the label lies in here
    return largest_blob(mask[y : y + h, x : x + w], min_area, x, y)


def find_markers(labels: Image, min_area: int = MIN_AREA) -> Detection:
    """The largest blob of each label 1..6 in a whole ``(H, W) uint8`` label image."""
    if not isinstance(labels, np.ndarray) or labels.ndim != 2 or labels.dtype != np.uint8:
        got = f"shape {labels.shape} {labels.dtype}" if isinstance(labels, np.ndarray) else type(labels).__name__
        raise InputError(f"labels must be an (H, W) uint8 label image, got {got}")
    min_area = check_count("min_area", min_area, 1)
    return Detection.from_blobs([largest_blob_of_label(labels, k, min_area) for k in range(1, len(MARKER_NAMES) + 1)])


_DISC = math.pi / 4.0  # a disc's share of its bounding box


def unlike_marker(w: int, h: int, area: int, expected: float) -> float:
    """How unlike a marker a blob's box and area are: off the expected area (0 = unknown: largest first), no disc."""
    if not expected:
        return -float(area)
    return abs(math.log(max(area, 1) / expected)) + abs(math.log(w / h)) + abs(math.log(area / (_DISC * w * h)))


def cut_to_pixels(mask: Image, dx: int, dy: int, noise_area: int) -> tuple[Image, int, int] | None:
    """A 0/255 mask cut at ``(dx, dy)`` cut to its pixels' box, and where that is; None if fewer than ``noise_area``."""
    bx, by, bw, bh = cv2.boundingRect(mask)
    if bw * bh < noise_area:  # no pixel (an empty box), or too few for a blob that is not noise
        return None
    return mask[by : by + bh, bx : bx + bw], dx + bx, dy + by


def component_mask(components: MatLike, index: int) -> Image:
    """0/255 ``uint8`` mask of one component of a connected-components image (or a crop of one)."""
    return cv2.compare(components, index, cv2.CMP_EQ)  # type: ignore[call-overload]  # the stub lacks a scalar src2
