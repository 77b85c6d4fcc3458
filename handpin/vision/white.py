"""The white marker's own rule: brighter than its own surroundings by a margin.

Neutral and bright is not enough for the white marker: a light grey object, paper, a bright wall and the rim
of lit skin are as well. The marker is a compact ball, no wider than a square of side ``kernel_px``; the level
of its surroundings at a pixel is the image's grey opening by that square (the brightest level that
structures larger than the marker reach there), and a white pixel must be ``WHITE_CONTRAST`` (or
``WHITE_RELATIVE`` of it) brighter than it.
A grey object behind the marker is then its surroundings, not part of its blob; a straight edge (a rim) opens
to itself and is never brighter than its surroundings. The opening runs on the region shrunk by about an eighth
of the kernel, so it costs little even on a whole frame;
the coarse level is the brightest of each pixel's neighbours, so an edge's bright side is not taken for brighter
than its surroundings. The reasoning is in ``docs/vision.md``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np

from handpin.vision.blobs import label_type

if TYPE_CHECKING:
    from handpin.types import Image
    from handpin.vision.sampled_image import AnyImage

__all__ = ["WHITE_CONTRAST", "WHITE_RELATIVE", "brighter_than_surroundings", "compact_blobs", "compact_part"]

WHITE_CONTRAST = 16  # [8-bit levels] a white pixel is at least this much brighter than its surroundings (noise) ...
WHITE_RELATIVE = 0.1  # ... and this fraction of their level (a textured bright floor's grain)
# A white blob (holes filled) over EXCESS times its widest inscribed disc (and filling less than _DISC_BOX of its
# box; a disc fills pi / 4) keeps what a disc CORE times that one's width covers; blobs under _SPLIT_FROM px are
# left alone.
EXCESS, CORE, _DISC_BOX, _SPLIT_FROM = 1.6, 0.9, 0.7, 20
_COARSE = 8  # the opening runs on pixels this many times smaller than the kernel (at least 1 px)


def brighter_than_surroundings(image: AnyImage, mask: Image, x: int, y: int, kernel_px: float) -> Image:
    """The pixels of a 0/255 white ``mask`` cut at ``(x, y)`` from ``image`` that are brighter than their surroundings.

    Args:
        image: the whole (H, W, 3) uint8 BGR image (or one read at a step).
        mask: (h, w) 0/255 uint8 candidate white pixels of the region at ``(x, y)`` [px].
        x: [px] the region's left edge in ``image``.
        y: [px] its top edge.
        kernel_px: [px] the side of a square wider than the marker can look.

    Returns the mask with the pixels that are not ``WHITE_CONTRAST`` above their surroundings cleared (a new array).
    """
    height, width = image.shape[:2]
    h, w = mask.shape
    pad = int(math.ceil(kernel_px))
    x0, y0, x1, y1 = max(x - pad, 0), max(y - pad, 0), min(x + w + pad, width), min(y + h + pad, height)
    gray = cv2.cvtColor(image[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY)
    q = max(1, int(kernel_px // _COARSE))
    small = cv2.resize(gray, (max(1, -(-(x1 - x0) // q)), max(1, -(-(y1 - y0) // q))), interpolation=cv2.INTER_AREA)
    side = int(math.ceil(kernel_px / q)) + 1  # the kernel, and the coarse pixel a structure may start in
    surroundings = cv2.morphologyEx(small, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_RECT, (side, side)))
    # the brightest of each coarse pixel's neighbours: the bright side of an edge keeps its level when scaled up
    surroundings = cv2.dilate(surroundings, cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3)))
    level = cv2.resize(surroundings, (x1 - x0, y1 - y0), interpolation=cv2.INTER_LINEAR)
    ry, rx = y - y0, x - x0
    around = level[ry : ry + h, rx : rx + w]
    # the margin: WHITE_CONTRAST up to 160, WHITE_RELATIVE of the level above (uint8 arithmetic saturates at 255)
    need = cv2.max(cv2.add(around, WHITE_CONTRAST), cv2.addWeighted(around, 1.0 + WHITE_RELATIVE, around, 0.0, 0.0))
    brighter = cv2.compare(gray[ry : ry + h, rx : rx + w], need, cv2.CMP_GE)
    return cv2.bitwise_and(mask, brighter)  # type: ignore[return-value]  # uint8 in, uint8 out


def compact_part(mask: Image, width_px: int) -> Image:
    """The part of a 0/255 ``mask`` that a disc ``width_px`` wide can cover, rim pixels kept.

    A ball's image is at least as wide as the ball in every direction; a thinner bright structure
    (a rim, a pipe, an edge's highlight) touching it would pull its centroid away. The mask's opening
    by the disc (odd-sized, so symmetric) finds what is compact; the mask's pixels within a pixel of
    that are kept, so a disc's ragged rim stays and its centroid does not move. Below 3 px the mask is
    returned as it is (too small a disc to tell a structure from the marker).
    """
    if width_px < 3:
        return mask
    half = (width_px | 1) // 2  # an odd disc, symmetric about its centre (OpenCV's MORPH_ELLIPSE is not quite)
    grid = np.arange(-half, half + 1)
    disc = ((grid[:, None] ** 2 + grid[None, :] ** 2) <= (half + 0.5) ** 2).astype(np.uint8)
    compact = cv2.morphologyEx(mask, cv2.MORPH_OPEN, disc)
    near = cv2.dilate(compact, cv2.getStructuringElement(cv2.MORPH_RECT, (3, 3)))
    return cv2.bitwise_and(mask, near)  # type: ignore[return-value]  # uint8 in, uint8 out


def compact_blobs(mask: Image) -> Image:
    """A 0/255 ``mask`` with each blob that is more than a disc cut to its compact part (a new array if any is).

    A blob's widest inscribed disc (its distance transform's peak plus half a pixel, radius r; holes
    filled, as a highlight or a clipped centre leaves them) is the marker's if one is in
    it; a blob of more than ``EXCESS`` times that disc's area, and not box-filling like a disc, has
    something else attached (a rim, a pipe, a highlight), and keeps what a disc ``CORE`` x 2r wide covers
    (:func:`compact_part`). The scale is the blob's own, so a lone marker, near or far, is never cut.
    """
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=label_type(mask))
    out = mask
    for i, (x, y, w, h, area) in enumerate(stats.tolist()):
        if i == 0 or area < _SPLIT_FROM or area >= _DISC_BOX * w * h:
            continue
        own = labels[y : y + h, x : x + w] == i
        pad = 1 + max(w, h) // 2  # room for the disc all round: the image's edge must not shape the opening
        blob = np.zeros((h + 2 * pad, w + 2 * pad), np.uint8)
        blob[pad:-pad, pad:-pad][own] = 255
        # holes filled (a highlight or a clipped centre cut out of a marker does not make it less of a disc)
        outside = blob.copy()
        cv2.floodFill(outside, None, (0, 0), 128)
        solid = np.where(outside == 0, np.uint8(255), blob)
        # the distance to the nearest outside pixel's centre: the disc's radius is half a pixel more
        radius = float(cv2.distanceTransform(solid, cv2.DIST_L2, 5).max()) + 0.5
        if np.count_nonzero(solid) <= EXCESS * math.pi * radius * radius:
            continue
        core = cv2.bitwise_and(compact_part(solid, int(CORE * 2.0 * radius)), blob)[pad:-pad, pad:-pad]
        if out is mask:
            out = mask.copy()
        window = out[y : y + h, x : x + w]
        window[own] = core[own]
    return out
