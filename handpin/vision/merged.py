"""A marker merged with a blob of its colour: the marker-sized disc inside the blob, found and measured.

:func:`merged_or_whole` is the candidate detector's measure of one blob: the blob itself
(:func:`gated_candidate`), or its marker-sized disc where the blob is larger than the marker.

A marker that touches a blob of its own colour (a wall disc, a photo's red patch) makes one blob with it, whose
centroid is pulled off the marker. Where the marker's apparent diameter is known (the camera's focal length, the
markers' diameter and the predicted depth), :func:`marker_core` finds the place of a blob where a disc of about
that size fits and that is no wider than a disc's centre region: the marker, with the other blob's part beside it.
Its centre is the marker's centre; a blob whose wide parts form a long ridge (a marker smeared along its motion, or
merged with a broad patch) has no such place and is left whole. The reasoning is in ``docs/vision.md``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable, NamedTuple

import cv2
import numpy as np

from handpin.exceptions import InputError
from handpin.vision.candidate import Candidate
from handpin.vision.marker_gate import blob_shape, muted

if TYPE_CHECKING:
    from handpin.types import FloatArray, Image
    from handpin.vision.colors import ColorDistance, ColorModel
    from handpin.vision.marker_gate import MarkerGate
    from handpin.vision.sampled_image import AnyImage

Box = tuple[int, int, int, int]  # (x, y, w, h) [px]

__all__ = [
    "CORE_AREA_RATIO",
    "CORE_FILL",
    "CORE_FIT",
    "CORE_SHIFT_PX",
    "CORE_SPAN",
    "Core",
    "expected_diameters",
    "gated_candidate",
    "marker_core",
    "merged_or_whole",
]

# A blob is looked into when it has more than this many times the pixels of the marker's disc: a marker alone is at
# most its disc plus a rim of colour bleed (MJPG's half-resolution chroma: a pixel all round, 1.3 times a 6 px
# radius disc's area), and the expected diameter comes from the frame's own blobs, rim included.
CORE_AREA_RATIO = 1.25
# The marker's place: where a disc of this fraction of the expected radius fits inside the blob (the marker may be
# a little smaller than the frame's markers, its edge antialiased); those places of a whole disc form a disc of the
# remaining fraction of the radius around its centre.
CORE_FIT = 0.7
# ... and a place at most this many expected radii across is a disc's centre (a smear or a broad patch is wider).
CORE_SPAN = 0.8
# ... and the blob fills at least this share of the disc there: a marker's disc is whole (allowing for a marker up to
# a fifth smaller than expected); a thin region of clutter where a smaller disc just fits is not a marker.
CORE_FILL = 0.6
# [px] the blob is taken for merged only when its centroid is this far off the disc's centre: closer, the other
# blob pulls it by less than the disc's own measure is off (a ragged or antialiased edge), and the blob stays whole.
CORE_SHIFT_PX = 1.0


class Core(NamedTuple):
    """The marker-sized disc found inside a merged blob.

    Attributes:
        uv: its centre (x, y) [px, the mask's offset added].
        mask: 0/255 the blob's pixels within the expected radius of the centre, cut to their box.
        x, y: where that box is [px].
        area: its pixels.
    """

    uv: tuple[float, float]
    mask: Image
    x: int
    y: int
    area: int


def marker_core(
    blob: Image, x: int, y: int, diameter_px: float, near_uv: tuple[float, float] | None = None
) -> Core | None:
    """The marker-sized disc inside a merged blob, or None if the blob is not one or has no such place.

    Args:
        blob: 0/255 mask of one blob, cut to its box at ``(x, y)`` [px].
        x: where the mask's first column is in the image [px].
        y: where its first row is [px].
        diameter_px: the marker's expected apparent diameter [px].
        near_uv: where the marker is expected [px]; of several places, the one nearest it (None = the widest).
    """
    if not diameter_px > 0:
        return None
    radius = diameter_px / 2.0
    area = cv2.countNonZero(blob)
    if area <= CORE_AREA_RATIO * math.pi * radius * radius:
        return None  # no more than the marker itself
    padded = cv2.copyMakeBorder(blob, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    # distance of each pixel's centre to the nearest pixel outside; a pixel's own half width makes it the disc's
    depth = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    fits = (depth >= CORE_FIT * radius + 0.5).astype(np.uint8)
    count, places, stats, centroids = cv2.connectedComponentsWithStats(fits, connectivity=8)
    span = CORE_SPAN * radius + 1.0  # wider is a ridge, not a disc's centre: a smear, or one broad patch
    if count < 2:
        return None  # too thin anywhere for the marker
    best = _nearest(list(range(1, count)), centroids, depth, places, x, y, near_uv)
    px, py, pw, ph, _ = stats[best].tolist()
    if max(pw, ph) > span:
        return None  # the marker's place (nearest the prediction) is no disc's centre: leave the blob whole
    place = places[py : py + ph, px : px + pw] == best
    weight = depth[py : py + ph, px : px + pw] * place
    total = float(weight.sum())
    rows, cols = np.mgrid[py : py + ph, px : px + pw]
    cu, cv = float((weight * cols).sum()) / total, float((weight * rows).sum()) / total
    m = cv2.moments(blob, binaryImage=True)
    if math.hypot(m["m10"] / m["m00"] - cu, m["m01"] / m["m00"] - cv) <= CORE_SHIFT_PX:
        return None  # the blob's centroid is the disc's: nothing pulls it
    core = _disc_cut(blob, cu, cv, radius, x, y)
    return core if core is not None and core.area >= CORE_FILL * math.pi * radius * radius else None


def _nearest(
    indices: list[int],
    centroids: np.ndarray,
    depth: np.ndarray,
    places: np.ndarray,
    x: int,
    y: int,
    near_uv: tuple[float, float] | None,
) -> int:
    """Of the places ``indices``, the one nearest ``near_uv`` (the deepest with None)."""
    if near_uv is None or not (math.isfinite(near_uv[0]) and math.isfinite(near_uv[1])):
        return max(indices, key=lambda i: float(depth[places == i].max()))
    u, v = near_uv[0] - x, near_uv[1] - y
    return min(indices, key=lambda i: (centroids[i][0] - u) ** 2 + (centroids[i][1] - v) ** 2)


def _disc_cut(blob: Image, cu: float, cv: float, radius: float, x: int, y: int) -> Core | None:
    """The blob's pixels within ``radius`` of ``(cu, cv)`` [px of the mask], as a :class:`Core`."""
    h, w = blob.shape[:2]
    rows, cols = np.ogrid[0:h, 0:w]
    inside = ((cols - cu) ** 2 + (rows - cv) ** 2 <= radius * radius) & (blob > 0)
    cut = inside.astype(np.uint8) * 255
    bx, by, bw, bh = cv2.boundingRect(cut)
    if bw * bh == 0:
        return None
    mask = np.ascontiguousarray(cut[by : by + bh, bx : bx + bw])
    return Core((cu + x, cv + y), mask, x + bx, y + by, cv2.countNonZero(mask))


def expected_diameters(expected_px: FloatArray | None, n: int) -> list[float]:
    """The (n,) expected diameters [px] as a list, checked; NaN = unknown (all of them for None)."""
    if expected_px is None:
        return [math.nan] * n
    rows = np.asarray(expected_px, dtype=np.float64)
    if rows.shape != (n,):
        raise InputError(f"expected_px must be ({n},) diameters in pixels or None, got shape {rows.shape}")
    return [float(v) for v in rows.tolist()]


Judge = Callable[..., "Candidate"]  # (mask, uv, area, box, core=False) -> the blob's Candidate, measured and gated


def merged_or_whole(
    judge: Judge, expected: float, near: FloatArray, blob: tuple[Image, tuple[float, float], int, Box]
) -> Candidate:
    """One blob (mask cut to its box, centroid, area, box) measured and gated, or the marker-sized disc inside it.

    A blob the gate admits that is larger than the marker at its depth (``expected`` [px] diameter, NaN =
    unknown) is the marker merged with a blob of its colour (:func:`~handpin.vision.merged.marker_core`), measured
    on the disc nearest ``near`` [px].
    """
    mask, uv, area, box = blob
    whole = judge(mask, uv, area, box)
    if whole.reason is not None or not expected > 0:
        return whole  # a blob the gate rejects is left rejected: its disc would be a fragment of clutter
    core = marker_core(mask, box[0], box[1], expected, (float(near[0]), float(near[1])))
    if core is None:
        return whole
    disc = judge(core.mask, core.uv, core.area, (core.x, core.y, *core.mask.shape[::-1]), True)
    return whole if disc.reason is not None else disc


def gated_candidate(
    gate: MarkerGate,
    colors: ColorModel,
    distances: ColorDistance,
    image: AnyImage,
    k: int,
    blob: Image,
    uv: tuple[float, float],
    area: int,
    box: Box,
    core: bool = False,
) -> Candidate:
    """The :class:`Candidate` of one blob of marker k (its 0/255 mask cut to ``box``), measured and gated."""
    fill, elongation, solidity, holes = blob_shape(blob, area)
    x, y, w, h = box
    bgr = cv2.mean(image[y : y + h, x : x + w], mask=blob)
    distance = distances.distance(k, bgr[0], bgr[1], bgr[2])
    why = gate.reason(area, fill, elongation, solidity, holes) or muted(k, bgr, getattr(colors, "scene_tint", None))
    return Candidate(k, uv, area, box, fill, elongation, distance, why, solidity, holes, core)
