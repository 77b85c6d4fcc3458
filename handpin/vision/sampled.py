"""Detection at every n-th pixel: an image read at a step, and candidates brought back to full resolution.

A camera with more pixels over the same field of view shows the same marker larger, not more of them; the
candidate detector reads the image at the gate's ``sampling_step`` (:mod:`handpin.vision.marker_gate`), so its
work per marker stays what it is at 640x480, and measures the centroids of the candidates it accepts at full
resolution in their own boxes. The reasoning is in ``docs/vision.md``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Union

import cv2
import numpy as np

from handpin.vision.blobs import label_mask
from handpin.vision.white import brighter_than_surroundings

if TYPE_CHECKING:
    from handpin.types import Image
    from handpin.vision.candidates import Candidate
    from handpin.vision.colors import ColorModel

__all__ = ["SampledImage", "as_array", "refined", "scaled"]


class SampledImage:
    """Every ``step``-th pixel of each row and column of an image, read only where it is sliced.

    Sample ``(i, j)`` is pixel ``(step i, step j)``; the last partial row and column are left out. Slicing
    (``sampled[y0:y1, x0:x1]``) gives a contiguous (h, w, 3) array; :func:`as_array` the whole sampled image.
    """

    def __init__(self, image: Image, step: int) -> None:
        self.image, self.step = image, int(step)
        height, width = image.shape[:2]
        self.shape: tuple[int, ...] = (height // self.step, width // self.step, 3)
        self._whole: Image | None = None

    def __getitem__(self, key: tuple[slice, slice]) -> Image:
        rows, cols = key
        y0, y1, _ = rows.indices(self.shape[0])
        x0, x1, _ = cols.indices(self.shape[1])
        if y1 <= y0 or x1 <= x0:
            return np.zeros((max(y1 - y0, 0), max(x1 - x0, 0), 3), np.uint8)
        s = self.step
        crop = self.image[y0 * s : y1 * s, x0 * s : x1 * s]
        # an exact integer ratio: INTER_NEAREST reads source pixel s i for sample i
        return cv2.resize(crop, (x1 - x0, y1 - y0), interpolation=cv2.INTER_NEAREST)  # type: ignore[return-value]


AnyImage = Union["Image", SampledImage]


def as_array(image: AnyImage) -> Image:
    """The whole image as an array (a sampled one read once, then kept)."""
    if not isinstance(image, SampledImage):
        return image
    if image._whole is None:
        image._whole = image[0 : image.shape[0], 0 : image.shape[1]]
    return image._whole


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
