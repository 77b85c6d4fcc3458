"""Type aliases shared by every stage: arrays by element type, images, paths."""

from __future__ import annotations

import os
from typing import Union

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
"""float64 array; the shape is given where it is used, e.g. ``(6, 3)`` metres."""

IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

Image = npt.NDArray[np.uint8]
"""An 8-bit image, ``(H, W, 3)`` BGR unless said otherwise."""

ArrayLike = npt.ArrayLike
PathLike = Union[str, "os.PathLike[str]"]
