"""An image read at every n-th pixel of each row and column, only where it is sliced (``docs/vision.md``)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Union

import cv2
import numpy as np

if TYPE_CHECKING:
    from handpin.types import Image

__all__ = ["AnyImage", "SampledImage", "as_array"]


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
