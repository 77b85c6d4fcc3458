"""What the adaptive colour model reads from images: the scene's level and balance, confirmed markers' colours.

The scene's level is the median brightness of a grid of about ``LEVEL_SAMPLES`` pixels (:func:`scene_level`);
its near-neutral pixels give the camera's white balance (:func:`neutral_tint`). A confirmed marker's pixels
(:func:`confirmed_pixels`) give a chromatic marker's hue and saturation (:func:`hue_medians`) or the white's
brightness and tint (:func:`white_reading`). The reasoning is in ``docs/vision.md``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import numpy.typing as npt

from handpin.exceptions import InputError
from handpin.vision.chroma_regions import CLIPPED, TINT_LEASH, ChromaRegion, hsv

if TYPE_CHECKING:
    from handpin.types import BoolArray, FloatArray, Image

__all__ = ["confirmed_pixels", "hue_medians", "median", "median_level", "neutral_tint", "scene_level", "white_reading"]

LEVEL_SAMPLES = 1200  # pixels of a frame whose median brightness is the scene's level
_MEAN_BGR = np.full((1, 3), 1.0 / 3.0, np.float32)  # cv2.transform: each pixel's mean of B, G, R
_DARK = 24  # pixels with green below this tell nothing about a tint
WHITE_MIN_UNCLIPPED = 20  # a white teaches its tint only with this many (and half its) pixels under the clip
NEUTRAL_WIDE, NEUTRAL_NARROW = 0.22, 0.12  # saturations of the two passes that find the scene's greys
NEUTRAL_SHARE = 0.05  # fewer of a frame's sampled pixels near-neutral than this: the scene says nothing
_INNER = 0.6  # a confirmed box is sampled inside the ellipse of this fraction of its size (the disc's inner part)


def scene_level(image: Image) -> tuple[float, Image]:
    """The scene's level [8-bit] of a (H, W, 3) uint8 BGR frame, and the (N, 3) pixels of the grid it read.

    The level is the median over a grid of about ``LEVEL_SAMPLES`` pixels of each one's mean of B, G, R.
    """
    h, w = image.shape[:2]
    step = max(1, int(math.sqrt(h * w / LEVEL_SAMPLES)))
    grid = cv2.resize(image, (max(1, w // step), max(1, h // step)), interpolation=cv2.INTER_NEAREST)
    return median_level(cv2.transform(grid, _MEAN_BGR)), np.asarray(grid, np.uint8).reshape(-1, 3)


def neutral_tint(pixels: Image, previous: FloatArray) -> FloatArray | None:
    """The camera's balance (B/G, R/G) from a scene's near-neutral pixels; None if too few of them.

    Neutral is judged twice: within ``NEUTRAL_WIDE`` of grey after the ``previous``
    balance or none (whichever leaves more) is divided out, then within ``NEUTRAL_NARROW`` of the first
    estimate, so skin and colours do not count. Dark or clipped pixels tell nothing.
    """
    b, g, r = pixels[:, 0], pixels[:, 1], pixels[:, 2]
    keep = (g >= _DARK) & (np.maximum(np.maximum(b, g), r) < CLIPPED)
    green = g[keep].astype(np.float32)
    # B/G and R/G apart: numpy's reductions and fancy indexing along a row of 3 cost more than the arithmetic
    ratio_b, ratio_r = b[keep].astype(np.float32) / green, r[keep].astype(np.float32) / green
    least = NEUTRAL_SHARE * len(pixels)

    def neutral(around: FloatArray, width: float) -> BoolArray:
        rel_b, rel_r = ratio_b / np.float32(around[0]), ratio_r / np.float32(around[1])
        hi = np.maximum(np.maximum(rel_b, rel_r), np.float32(1.0))
        lo = np.minimum(np.minimum(rel_b, rel_r), np.float32(1.0))
        return np.asarray(lo >= (1.0 - width) * hi)

    def middle(chosen: BoolArray) -> FloatArray:
        values = [median(ratio_b[chosen]), median(ratio_r[chosen])]
        return np.clip(np.array(values, np.float64), 1.0 / TINT_LEASH, TINT_LEASH)

    # around the last balance or (a camera that jumped) around none: where more of the scene is grey
    wide = max((neutral(start, NEUTRAL_WIDE) for start in (previous, np.ones(2))), key=np.count_nonzero)
    if np.count_nonzero(wide) < least:
        return None
    narrow = neutral(middle(wide).astype(np.float32), NEUTRAL_NARROW)
    if np.count_nonzero(narrow) < least:
        return None
    return middle(narrow)


def median(values: npt.NDArray[np.floating[Any]]) -> FloatArray:
    """The upper median along the first axis (by partition: numpy's median costs more than it does here)."""
    middle = len(values) // 2
    return np.asarray(np.partition(values, middle, axis=0)[middle], np.float64)


def median_level(levels: npt.NDArray[np.generic]) -> float:
    """``np.median`` of a uint8 image, by partition (numpy's median costs more than it does here)."""
    flat = levels.reshape(-1)
    middle = len(flat) // 2
    if len(flat) % 2:
        return float(np.partition(flat, middle)[middle])
    low, high = np.partition(flat, (middle - 1, middle))[middle - 1 : middle + 1].tolist()
    return (low + high) / 2


def confirmed_pixels(image: Image, where: object) -> Image:
    """(N, 3) uint8 BGR pixels of a confirmed marker: in the rectangle inside a box's inner ellipse, or under a mask.

    Kept uint8: each use divides them in floating point, which gives what float pixels would.
    """
    h, w = image.shape[:2]
    if isinstance(where, np.ndarray) and where.ndim == 2:
        if where.shape != (h, w):
            raise InputError(f"a confirmed marker's mask must be ({h}, {w}), got {where.shape}")
        return image[where.astype(bool)]
    try:
        x, y, bw, bh = (int(v) for v in where)  # type: ignore[attr-defined]  # checked by the except
    except (TypeError, ValueError, OverflowError):
        raise InputError(
            f"a confirmed marker is given by a box (x, y, w, h) or an ({h}, {w}) mask, got {where!r}"
        ) from None
    # the rectangle inscribed in the inner ellipse: half-sizes / sqrt(2), at least the centre pixel
    cx, cy = x + (bw - 1) / 2.0, y + (bh - 1) / 2.0
    ax, ay = _INNER * bw / (2.0 * math.sqrt(2.0)), _INNER * bh / (2.0 * math.sqrt(2.0))
    x0, x1 = max(math.ceil(cx - ax), 0), min(max(math.floor(cx + ax), math.ceil(cx - ax)) + 1, w)
    y0, y1 = max(math.ceil(cy - ay), 0), min(max(math.floor(cy + ay), math.ceil(cy - ay)) + 1, h)
    if x1 <= x0 or y1 <= y0 or bw <= 0 or bh <= 0:
        return np.zeros((0, 3), np.uint8)
    return image[y0:y1, x0:x1].reshape(-1, 3)


def hue_medians(
    regions: tuple[ChromaRegion, ...], observed: list[tuple[int, Image]]
) -> list[tuple[float, float] | None]:
    """Per (chromatic marker k, its (N, 3) BGR pixels): (median hue from its region's centre [deg], median S).

    Of the pixels above the region's floors (``regions[k - 1]``; upper medians, as :func:`median`); None where
    none is.
    """
    if not observed:
        return []
    sizes = [len(pixels) for _, pixels in observed]
    hue, sat, val = hsv(np.concatenate([pixels for _, pixels in observed]))
    val_min, chroma_min, center = np.repeat(
        np.array([(r.val_min, r.chroma_min, r.center) for r in (regions[k - 1] for k, _ in observed)]), sizes, axis=0
    ).T  # each pixel's marker's
    keep = (val >= val_min) & (sat * val >= chroma_min)
    offsets = ((hue - center + 180.0) % 360.0 - 180.0)[keep].tolist()
    sats = sat[keep].tolist()
    out: list[tuple[float, float] | None] = []
    kept, start, end = keep.tolist(), 0, 0
    for size in sizes:  # a few dozen values per marker: sorted lists cost less than numpy's calls
        n = sum(kept[start : start + size])
        start += size
        if n == 0:
            out.append(None)
            continue
        out.append((sorted(offsets[end : end + n])[n // 2], sorted(sats[end : end + n])[n // 2]))
        end += n
    return out


def white_reading(pixels: Image) -> tuple[float, list[float] | None]:
    """The white marker's brightness [8-bit] and its tint (B/G, R/G) from its (N, 3) BGR pixels.

    The brightness is the median of each pixel's mean of B, G, R; the tint the median of its unclipped
    pixels' ratios, None if too few are under the clip (a white that is mostly clipped is neutral as far
    as the camera can tell: the few pixels under the clip are those noise pulled down).
    """
    level = float(median(pixels.sum(axis=1) / 3))  # each pixel's mean of B, G, R, as pixels.mean(axis=1)
    unclipped = pixels[(pixels.max(axis=1) < CLIPPED) & (pixels[:, 1] > 0)]
    if len(unclipped) < max(WHITE_MIN_UNCLIPPED, len(pixels) // 2):
        return level, None
    ratios: list[float] = median(unclipped[:, [0, 2]] / unclipped[:, [1]]).tolist()
    return level, ratios
