"""Detection at every n-th pixel: an image read at a step, and candidates brought back to full resolution.

A camera with more pixels over the same field of view shows the same marker larger, not more of them; the
candidate detector reads the image at the gate's ``sampling_step`` (:mod:`handpin.vision.marker_gate`), so its
work per marker stays what it is at 640x480, and measures the centroids of the candidates it accepts at full
resolution in their own boxes. The reasoning is in ``docs/vision.md``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

from handpin.vision.blobs import label_mask
from handpin.vision.sampled_image import AnyImage, SampledImage, as_array
from handpin.vision.white import brighter_than_surroundings

if TYPE_CHECKING:
    from handpin.types import Image
    from handpin.vision.candidate import Candidate
    from handpin.vision.colors import ColorModel
    from handpin.vision.marker_gate import MarkerGate

__all__ = ["coarse_blobs", "refined", "scaled"]


def scaled(c: Candidate, s: int) -> Candidate:
    """A candidate found at every s-th pixel, in the full image's pixels (sample i is pixel s i)."""
    from dataclasses import replace

    x, y, w, h = c.box
    return replace(c, uv=(c.uv[0] * s, c.uv[1] * s), area=c.area * s * s, box=(x * s, y * s, w * s, h * s))


def refined(colors: ColorModel, image: Image, c: Candidate, s: int, white_kernel: float) -> Candidate:
    """An accepted candidate found at every s-th pixel, its centroid, area and box measured at full resolution.

    From the pixels of its colour (for the white, brighter than their surroundings: ``white_kernel`` [px]) in
    its box grown by a sample; the scaled sampled blob if they are fewer than half of it.
    """
    from dataclasses import replace

    height, width = image.shape[:2]
    x, y, w, h = c.box
    x0, y0 = max(x * s - s, 0), max(y * s - s, 0)
    x1, y1 = min((x + w) * s + s, width), min((y + h) * s + s, height)
    mask = label_mask(colors.label_unchecked(image[y0:y1, x0:x1]), c.marker + 1)
    if c.marker == 0:
        mask = brighter_than_surroundings(image, mask, x0, y0, white_kernel)
    m = cv2.moments(mask, binaryImage=True)
    if m["m00"] < 0.5 * c.area * s * s:
        return scaled(c, s)
    bx, by, bw, bh = cv2.boundingRect(mask)
    uv = (x0 + m["m10"] / m["m00"], y0 + m["m01"] / m["m00"])
    return replace(c, uv=uv, area=int(m["m00"]), box=(x0 + bx, y0 + by, bw, bh))


def coarse_blobs(
    colors: ColorModel, image: AnyImage, step: int, gate: MarkerGate, most: int
) -> list[list[tuple[float, float]]]:
    """Per marker colour, where its blobs are in the image read at every ``step``-th pixel [in ``image``'s samples].

    The whole-frame search of an HD camera: labelled once at the coarse step, ``most`` blobs of each colour at
    most, as places for the detector's windows: those ``gate`` (that step's) admits by area, largest first, then
    the too large and the too small, which the windows report as such.
    """
    full, own = (image.image, image.step) if isinstance(image, SampledImage) else (image, 1)
    labels = colors.label_unchecked(as_array(SampledImage(full, step)))
    out: list[list[tuple[float, float]]] = []
    for k in range(len(colors.color_boxes)):
        _, _, stats, centroids = cv2.connectedComponentsWithStats(label_mask(labels, k + 1), connectivity=8)
        areas = stats[1:, cv2.CC_STAT_AREA]
        # those the gate admits by area first, largest first, then the too large, then the too small (reasons)
        rank = np.where(areas > gate.max_area, 1, np.where(areas < gate.min_area, 2, 0))
        keep = np.lexsort((-areas, rank))[:most] + 1
        out.append([(centroids[i, 0] * step / own, centroids[i, 1] * step / own) for i in keep.tolist()])
    return out
