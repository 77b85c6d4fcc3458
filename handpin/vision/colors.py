"""What the detectors need of a colour model, and the tracker's default one.

Two models label marker colours: :class:`~handpin.vision.lut.ColorLUT`, a fixed
table (the paper's, or one calibrated from samples), and
:class:`~handpin.vision.chroma.ChromaModel`, which holds under auto exposure and
white balance and learns from confirmed markers. Both have the
:class:`ColorModel` interface the detectors and the tracker use, so a caller
treats them alike: ``observe`` every frame, ``adapt`` with confirmed markers
where the model is ``adaptive``, ``drifted`` for the markers whose colour left
its region. Only the adaptive one has state, so each camera gets its own
(:func:`per_camera`).
"""

from __future__ import annotations

import copy
import math
from typing import TYPE_CHECKING, Protocol, Union

import numpy as np

from handpin.exceptions import InputError
from handpin.model import MARKER_NAMES
from handpin.vision.chroma import ChromaModel, Confirmed
from handpin.vision.lut import ColorLUT

if TYPE_CHECKING:
    import numpy.typing as npt

    from handpin.types import Image

__all__ = ["ColorDistance", "ColorModel", "Colors", "check_colors", "default_colors", "load_colors", "per_camera"]


class ColorModel(Protocol):
    """The interface of both colour models: labelling, and what a tracker does with a model per frame."""

    adaptive: bool
    """Whether the model learns (``adapt`` changes it, and each camera needs its own)."""

    def label(self, image: Image) -> Image:
        """(H, W) uint8 labels of a (H, W, 3) uint8 BGR image (0 = background, k = marker k)."""
        ...

    def label_unchecked(self, image: Image) -> Image:
        """:meth:`label` of an image (or a window of one) the caller checked."""
        ...

    def label_reference(self, image: Image) -> Image:
        """The labels by a plain per-pixel table lookup (the paper's method)."""
        ...

    @property
    def color_boxes(self) -> npt.NDArray[np.uint8]:
        """(6, 2, 3) uint8 per marker: the lowest and highest BGR it may be labelled at."""
        ...

    def cell_labels(self) -> Image:
        """(64, 64, 64) uint8 labels of the 4-level colour cells, indexed [r, g, b]."""
        ...

    def observe(self, image: Image) -> float | None:
        """Take in a whole (H, W, 3) uint8 BGR frame before labelling it: the scene's level [8-bit], or None."""
        ...

    def adapt(self, image: Image, confirmed: Confirmed) -> None:
        """Learn from the pixels of markers the caller confirmed in ``image`` (an adaptive model only)."""
        ...

    def drifted(self) -> list[str]:
        """Names of the markers whose last observed colour left its region."""
        ...


Colors = Union[ColorLUT, ChromaModel]


def check_colors(colors: object, what: str = "colors") -> Colors:
    """``colors`` if it is a colour model, else an InputError naming ``what``."""
    if not isinstance(colors, (ColorLUT, ChromaModel)):
        raise InputError(f"{what} must be a ColorLUT or a ChromaModel, got {type(colors).__name__}")
    return colors


def default_colors() -> ChromaModel:
    """The tracker's default colour model: the default colours, drift-proof and adapting."""
    return ChromaModel.default()


def load_colors(path: str | None = None, *, fixed: bool = False) -> Colors:
    """The colours a program runs with: the table in ``path`` (``calibrate.py colors``), else the default ones.

    The default colours are adaptive (:func:`default_colors`), or the fixed default table with ``fixed`` (the
    paper's).
    """
    if path:
        return ColorLUT.load(path)
    return ColorLUT.default() if fixed else default_colors()


def per_camera(colors: Colors) -> tuple[Colors, Colors]:
    """One model per camera: the fixed table shared, an adaptive model copied (it learns per camera)."""
    colors = check_colors(colors)
    if colors.adaptive:
        return copy.deepcopy(colors), copy.deepcopy(colors)
    return colors, colors


class ColorDistance:
    """Mean and inverse covariance (BGR) of the colours a table gives each marker."""

    def __init__(self, colors: ColorModel) -> None:
        cells = colors.cell_labels()
        n = len(MARKER_NAMES)
        # every labelled cell's colour once, the moments per label by weighted counts: not a pass per marker
        flat = np.flatnonzero(cells)
        labels = cells.reshape(-1)[flat]
        r, g, b = np.unravel_index(flat, cells.shape)
        bgr = [v * 4.0 + 1.5 for v in (b, g, r)]  # the cells' centres
        count = np.bincount(labels, minlength=n + 1)[1:].astype(np.float64)
        sums = np.array([np.bincount(labels, v, n + 1)[1:] for v in bgr]).T  # (n, 3)
        products = np.array([[np.bincount(labels, u * v, n + 1)[1:] for v in bgr] for u in bgr]).transpose(2, 0, 1)
        seen = count > 0
        self.mean = np.zeros((n, 3))
        self.mean[seen] = sums[seen] / count[seen, None]
        cov = np.zeros((n, 3, 3))
        cov[seen] = products[seen] / count[seen, None, None] - self.mean[seen, :, None] * self.mean[seen, None, :]
        self.inv_cov = np.zeros((n, 3, 3))
        self.inv_cov[seen] = np.linalg.inv(cov[seen] + np.eye(3))  # the population covariance, regularised
        self._params = [
            (tuple(m), tuple(tuple(row) for row in c))
            for m, c in zip(self.mean.tolist(), self.inv_cov.tolist(), strict=True)
        ]

    def distance(self, marker: int, b: float, g: float, r: float) -> float:
        """Mahalanobis distance of one colour (B, G, R) to the marker's colours."""
        (mb, mg, mr), ((a00, a01, a02), (_, a11, a12), (_, _, a22)) = self._params[marker]
        db, dg, dr = b - mb, g - mg, r - mr
        d2 = a00 * db * db + a11 * dg * dg + a22 * dr * dr + 2 * (a01 * db * dg + a02 * db * dr + a12 * dg * dr)
        return math.sqrt(max(d2, 0.0))
