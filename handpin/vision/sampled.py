"""Detection at every n-th pixel: candidates brought back to full resolution, and the coarse whole-frame search.

A camera with more pixels over the same field of view shows the same marker larger, not more of them; the
candidate detector reads the image at the gate's ``sampling_step`` (:mod:`handpin.vision.marker_gate`), so its
work per marker grows far slower than the pixels, and measures the candidates it accepts at full resolution in
their own boxes (:func:`refined`). Its whole-frame search reads coarser still (:class:`CoarseSearch`). The
reasoning is in ``docs/vision.md``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np

from handpin.vision.blobs import cut_to_pixels, label_mask, label_type
from handpin.vision.markers import FrameSearch
from handpin.vision.sampled_image import AnyImage, SampledImage, as_array
from handpin.vision.white import brighter_than_surroundings

if TYPE_CHECKING:
    from handpin.types import Image
    from handpin.vision.background import Region
    from handpin.vision.candidate import Candidate
    from handpin.vision.colors import ColorModel
    from handpin.vision.marker_gate import MarkerGate

__all__ = ["CoarseSearch", "refined", "scaled"]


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


class CoarseSearch:
    """The whole-frame search of an HD camera: the image read at every ``step``-th pixel, once, when first needed.

    Per marker colour, :meth:`places` says where its blobs are (in ``image``'s own samples), for the detector's
    windows: labelled only in the rectangle the colour's box allows (:class:`~handpin.vision.markers.FrameSearch`),
    the white's pixels only where brighter than their surroundings, ``most`` blobs of each colour at most:
    those ``gate`` (that step's) admits by area, largest first, then the too large and the too small down to half
    its smallest area (which the windows report as such).
    """

    def __init__(self, colors: ColorModel, image: AnyImage, step: int) -> None:
        full, own = (image.image, image.step) if isinstance(image, SampledImage) else (image, 1)
        self._image = as_array(SampledImage(full, step)) if step > 1 else full
        self._search = FrameSearch(colors, self._image, 1)
        self._scale = step / own

    def places(
        self, k: int, gate: MarkerGate, most: int, white_kernel: float, within: Region | None = None
    ) -> list[tuple[float, float, int]]:
        """(x, y, half width) of marker k's colour's blobs [``image``'s samples]; ``white_kernel`` [coarse px].

        ``within``: (x0, y0, x1, y1) [``image``'s samples]: only the blobs whose centroid lies in it; None = all.
        """
        region = self._search.region(k + 1)
        if region is None:
            return []
        labels, x, y = region
        mask = label_mask(labels, k + 1)
        if k == 0:
            mask = brighter_than_surroundings(self._image, mask, x, y, white_kernel)
        cut = cut_to_pixels(mask, x, y, 1)  # the components of the pixels' box only: their stats cost per pixel
        if cut is None:
            return []
        mask, x, y = cut
        _, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=label_type(mask))
        areas = stats[1:, cv2.CC_STAT_AREA]
        rank = np.where(areas > gate.max_area, 1, np.where(areas < gate.min_area, 2, 0))
        s = self._scale  # each window as wide as its blob and a coarse sample all round, in image's samples
        if within is not None:  # a blob whose centre is outside cannot be the marker: not looked at
            u, v = (centroids[1:, 0] + x) * s, (centroids[1:, 1] + y) * s
            rank[(u < within[0]) | (u >= within[2]) | (v < within[1]) | (v >= within[3])] = 3
        order = np.lexsort((-areas, rank))
        order = order[rank[order] < 3]
        keep = order[2 * areas[order] >= gate.min_area][:most] + 1  # not noise: half the smallest marker or more
        return [
            (
                (centroids[i, 0] + x) * s,
                (centroids[i, 1] + y) * s,
                math.ceil((max(stats[i, cv2.CC_STAT_WIDTH], stats[i, cv2.CC_STAT_HEIGHT]) / 2 + 1) * s) + 1,
            )
            for i in keep.tolist()
        ]
