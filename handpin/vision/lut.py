"""The colour look-up table: every 8-bit RGB colour -> a marker label (paper 3.1).

A :class:`ColorLUT` holds the full ``256 x 256 x 256`` table of the paper, indexed ``table[r, g, b]``,
``uint8``: ``0`` = background, ``k`` = marker ``MARKER_NAMES[k - 1]``. It is built from HSV ranges
(:meth:`ColorLUT.default`) or from sample pixels (:meth:`ColorLUT.from_samples`), and applied exactly but faster
than the plain lookup by OpenCV's ``calcBackProject`` (``docs/vision.md`` says how). Images are OpenCV's
``(H, W, 3) uint8`` BGR; sample pixels are ``(N, 3) uint8`` BGR rows.
"""

from __future__ import annotations

import functools
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

import cv2
import numpy as np
import numpy.typing as npt

from handpin.checks import is_positive
from handpin.exceptions import CalibrationError, InputError
from handpin.model import MARKER_NAMES
from handpin.types import ArrayLike, BoolArray, FloatArray, Image, IntArray, PathLike
from handpin.vision.blobs import MIN_AREA, Detection, find_markers

if TYPE_CHECKING:
    from cv2.typing import MatLike

__all__ = [
    "MARKER_NAMES",
    "BACKGROUND",
    "DEFAULT_HSV_RANGES",
    "DEFAULT_THRESHOLD",
    "HSVRange",
    "ColorLUT",
    "check_bgr_image",
]

BACKGROUND = "background"  # the sample name for pixels that must stay unlabelled
FORMAT = "handpin-color-lut/1"
TABLE_SHAPE = (256, 256, 256)
CELL = 4  # colour cell edge [8-bit levels]: the tables built here are constant on 4^3 cells
BINS = 256 // CELL


@dataclass(frozen=True)
class HSVRange:
    """A box in HSV with a lowest chroma.

    Hue [deg] runs from ``hue[0]`` to ``hue[1]`` (wrapping through 0 when
    ``hue[0] > hue[1]``), saturation and value are in [0, 1], and the lowest
    chroma ``S * V`` = (max - min) / 255 keeps dim, greyish surfaces out.
    """

    hue: tuple[float, float]
    sat: tuple[float, float]
    val: tuple[float, float]
    chroma: float = 0.0

    def contains(self, h: npt.NDArray[np.float32], s: npt.NDArray[np.float32], v: npt.NDArray[np.float32]) -> BoolArray:
        """(N,) mask of the colours (hue [deg], saturation, value; (N,) each) inside the box."""
        lo, hi = self.hue
        in_hue = (h >= lo) & (h <= hi) if lo <= hi else (h >= lo) | (h <= hi)
        return (
            in_hue
            & (s >= self.sat[0])
            & (s <= self.sat[1])
            & (v >= self.val[0])
            & (v <= self.val[1])
            & (s * v >= self.chroma)
        )


# Default marker colours (paper Fig. 4). Gaps of >= 10 deg of hue are left between
# neighbouring colours (orange, lime, teal, azure, purple stay unlabelled); white
# needs saturation <= 0.15 so lit skin (saturation 0.2-0.6) is not white; the
# chromatic colours need saturation >= 0.4 so pastel and grey surfaces are not,
# and chroma >= 0.2 (51 levels between the largest and smallest channel) so
# sensor noise on dim, slightly tinted surfaces is not either.
DEFAULT_HSV_RANGES: dict[str, HSVRange] = {
    "wrist": HSVRange(hue=(0.0, 360.0), sat=(0.0, 0.15), val=(0.78, 1.0)),
    "thumb": HSVRange(hue=(212.0, 255.0), sat=(0.45, 1.0), val=(0.25, 1.0), chroma=0.2),
    "index": HSVRange(hue=(345.0, 10.0), sat=(0.50, 1.0), val=(0.25, 1.0), chroma=0.2),
    "middle": HSVRange(hue=(90.0, 148.0), sat=(0.40, 1.0), val=(0.25, 1.0), chroma=0.2),
    "ring": HSVRange(hue=(170.0, 196.0), sat=(0.40, 1.0), val=(0.35, 1.0), chroma=0.2),
    "little": HSVRange(hue=(45.0, 66.0), sat=(0.45, 1.0), val=(0.35, 1.0), chroma=0.2),
}

# from_samples: the per-marker ellipsoid in CIE Lab (L 0..100, a, b about -128..127).
SIGMA_FLOOR_LAB = (4.0, 2.5, 2.5)  # smallest standard deviation per axis [Lab units]
SHADE_SIGMA = 0.07  # extra std along black -> mean colour, / |mean|: 3 std = +-21 % brightness
DEFAULT_THRESHOLD = 3.0  # Mahalanobis radius of a marker's colour region


def check_bgr_image(image: object, what: str = "image") -> Image:
    """Return ``image`` if it is a ``(H, W, 3) uint8`` BGR array, else raise InputError."""
    if not isinstance(image, np.ndarray):
        raise InputError(f"{what} must be a (H, W, 3) uint8 BGR image, got {type(image).__name__}")
    if image.ndim != 3 or image.shape[2] != 3 or image.shape[0] < 1 or image.shape[1] < 1:
        raise InputError(f"{what} must be a (H, W, 3) uint8 BGR image, got shape {image.shape}")
    if image.dtype != np.uint8:
        raise InputError(f"{what} must be a (H, W, 3) uint8 BGR image, got dtype {image.dtype}")
    return image


def _cell_centers_rgb01() -> npt.NDArray[np.float32]:
    """(BINS^3, 3) float32 RGB in [0, 1] of the colour cell centres, in table[r, g, b] order."""
    levels = (np.arange(BINS, dtype=np.float32) * CELL + (CELL - 1) / 2.0) / 255.0
    r, g, b = np.meshgrid(levels, levels, levels, indexing="ij")
    return np.stack([r.ravel(), g.ravel(), b.ravel()], axis=1)


def _convert(rgb01: npt.NDArray[np.float32], code: int) -> npt.NDArray[np.float32]:
    """cv2.cvtColor on an (N, 3) float32 array of colours."""
    return np.asarray(cv2.cvtColor(rgb01.reshape(1, -1, 3), code), np.float32).reshape(-1, 3)


def _expand(coarse: Image) -> Image:
    """(BINS, BINS, BINS) cell labels -> the full (256, 256, 256) table."""
    return np.repeat(np.repeat(np.repeat(coarse, CELL, axis=0), CELL, axis=1), CELL, axis=2)


def _coarsest_exact(table: Image) -> tuple[int, Image]:
    """(cell edge, cell labels) for the largest cell in (4, 2, 1) the table is constant on."""
    for cell in (4, 2):
        n = 256 // cell
        coarse = table[::cell, ::cell, ::cell]
        blocks = table.reshape(n, cell, n, cell, n, cell)
        if (blocks == coarse[:, None, :, None, :, None]).all():
            return cell, np.ascontiguousarray(coarse)
    return 1, table


@functools.lru_cache(maxsize=1)
def _default_coarse() -> Image:
    """(BINS, BINS, BINS) read-only cell labels of :data:`DEFAULT_HSV_RANGES`."""
    hsv = _convert(_cell_centers_rgb01(), cv2.COLOR_RGB2HSV)  # H [deg], S, V in [0, 1]
    h, s, v = hsv[:, 0], hsv[:, 1], hsv[:, 2]
    labels = np.zeros(len(hsv), np.uint8)
    for k, name in enumerate(MARKER_NAMES, start=1):
        labels[DEFAULT_HSV_RANGES[name].contains(h, s, v) & (labels == 0)] = k
    labels.flags.writeable = False
    return labels.reshape(BINS, BINS, BINS)


def _check_samples(name: str, pixels: ArrayLike) -> Image:
    pixels = np.asarray(pixels)
    if pixels.ndim != 2 or pixels.shape[1] != 3 or len(pixels) == 0 or pixels.dtype != np.uint8:
        raise CalibrationError(
            f"samples for {name!r} must be an (N, 3) uint8 BGR array with N >= 1, "
            f"got shape {pixels.shape} {pixels.dtype}"
        )
    return pixels


def _lab(bgr_pixels: Image) -> npt.NDArray[np.float32]:
    """(N, 3) CIE Lab of (N, 3) uint8 BGR pixels."""
    return _convert(bgr_pixels[:, ::-1].astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab)


def _mahalanobis2(points: npt.NDArray[np.float32], samples: npt.NDArray[np.float32]) -> FloatArray:
    """Squared Mahalanobis distance of (N, 3) Lab points to the ellipsoid of (M, 3) Lab samples.

    The covariance of the samples gets a floor per axis (noise-free samples would
    give a degenerate ellipsoid) and an extra spread along the line from black to
    the mean colour, the direction in which shading moves a surface's colour.
    """
    mean = samples.mean(axis=0)
    cov = np.cov(samples.T, bias=True) if len(samples) > 1 else np.zeros((3, 3))
    cov = cov + np.diag(np.square(SIGMA_FLOOR_LAB))
    norm = float(np.linalg.norm(mean))
    if norm > 0:
        axis = mean / norm
        cov = cov + (SHADE_SIGMA * norm) ** 2 * np.outer(axis, axis)
    d = points - mean
    return np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d)


def _cell_index(bgr_pixels: Image) -> IntArray:
    """Flat cell index (r, g, b order) of each (N, 3) BGR pixel."""
    c = bgr_pixels.astype(np.intp) // CELL
    return (c[:, 2] * BINS + c[:, 1]) * BINS + c[:, 0]


class ColorLUT:
    """A ``(256, 256, 256) uint8`` RGB -> marker label table (0 = background).

    Build it with :meth:`default` or :meth:`from_samples`, or :meth:`load` a
    saved one. :meth:`label` labels an image; :meth:`detect` finds the six
    markers' centroids in it (see :mod:`handpin.vision.markers` for the fast, stateful
    per-camera detector).
    """

    names = MARKER_NAMES
    adaptive = False  # it learns nothing: one table serves both cameras

    def __init__(self, table: Image, meta: Mapping[str, Any] | None = None):
        """``table``: (256, 256, 256) uint8 indexed [r, g, b], values 0..6; ``meta``: JSON-able notes."""
        if not isinstance(table, np.ndarray) or table.shape != TABLE_SHAPE or table.dtype != np.uint8:
            got = f"shape {table.shape} {table.dtype}" if isinstance(table, np.ndarray) else type(table).__name__
            raise CalibrationError(f"a colour table must be a (256, 256, 256) uint8 array, got {got}")
        if int(table.max()) > len(MARKER_NAMES):
            raise CalibrationError(f"colour table labels must be 0..{len(MARKER_NAMES)}, got {int(table.max())}")
        self.table = table
        self.meta: dict[str, Any] = dict(meta or {})  # JSON-able notes, saved with the table
        self._coarse: tuple[int, Image] | None = None

    # -- building -------------------------------------------------------------------

    @classmethod
    def default(cls) -> ColorLUT:
        """The table of :data:`DEFAULT_HSV_RANGES` (cached; a fresh object each call)."""
        lut = cls(_default_full(), meta={"source": "default HSV ranges"})
        lut._coarse = (CELL, _default_coarse())
        return lut

    @classmethod
    def from_samples(
        cls, pixels_by_marker: Mapping[str, ArrayLike], *, threshold: float = DEFAULT_THRESHOLD
    ) -> ColorLUT:
        """A table from sample pixels of the user's own markers under their own light.

        ``pixels_by_marker``: marker name -> (N, 3) uint8 BGR pixels, for all six
        markers; the optional name ``"background"`` gives pixels of the scene that
        must stay unlabelled (skin, clothes ...). Each marker's colour region is an
        ellipsoid in CIE Lab around its samples (covariance with a floor and an
        extra spread along the shading direction), radius ``threshold`` in
        Mahalanobis units; where regions overlap the nearest marker wins. A colour
        cell that holds a background sample and none of the winning marker's
        samples is background.
        """
        unknown = sorted(set(pixels_by_marker) - set(MARKER_NAMES) - {BACKGROUND})
        if unknown:
            raise CalibrationError(
                f"unknown marker name(s) {', '.join(unknown)}; expected names from "
                f"{', '.join(MARKER_NAMES)} or {BACKGROUND!r}"
            )
        missing = [m for m in MARKER_NAMES if m not in pixels_by_marker]
        if missing:
            raise CalibrationError(
                f"no samples for marker(s) {', '.join(missing)}; all six ({', '.join(MARKER_NAMES)}) are needed"
            )
        if not is_positive(threshold):
            raise CalibrationError(f"threshold must be a positive number of standard deviations, got {threshold}")
        samples = {name: _check_samples(name, pixels) for name, pixels in pixels_by_marker.items()}
        centers = _convert(_cell_centers_rgb01(), cv2.COLOR_RGB2Lab)
        d2 = np.stack([_mahalanobis2(centers, _lab(samples[m])) for m in MARKER_NAMES])
        nearest = np.argmin(d2, axis=0)
        inside = d2[nearest, np.arange(len(centers))] <= threshold**2
        labels = np.where(inside, nearest + 1, 0).astype(np.uint8)
        if BACKGROUND in samples:
            bg_cells = np.zeros(len(labels), bool)
            bg_cells[_cell_index(samples[BACKGROUND])] = True
            own = np.zeros(len(labels), bool)
            for k, m in enumerate(MARKER_NAMES, start=1):
                cells = _cell_index(samples[m])
                own[cells[labels[cells] == k]] = True
            labels[bg_cells & ~own] = 0
        coarse = labels.reshape(BINS, BINS, BINS)
        meta = {
            "source": "samples",
            "colour_space": "CIE Lab",
            "threshold": float(threshold),
            "samples": {name: int(len(p)) for name, p in samples.items()},
        }
        lut = cls(_expand(coarse), meta=meta)
        lut._coarse = (CELL, coarse)
        return lut

    # -- files ----------------------------------------------------------------------

    def save(self, path: PathLike) -> Path:
        """Write a compressed .npz (``table``, ``names``, ``meta`` as JSON, ``format``)."""
        path = Path(path)
        if path.suffix != ".npz":
            raise CalibrationError(f"{path}: a colour table is saved as .npz, got suffix {path.suffix!r}")
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path,
            table=self.table,
            names=np.array(MARKER_NAMES),
            meta=np.array(json.dumps(self.meta)),
            format=np.array(FORMAT),
        )
        return path

    @classmethod
    def load(cls, path: PathLike) -> ColorLUT:
        """Read a table written by :meth:`save`; anything else -> CalibrationError naming the file."""
        path = Path(path)
        if not path.is_file():
            raise CalibrationError(f"colour table {path} does not exist")
        if not zipfile.is_zipfile(path):  # np.load would try it as a pickle and suggest allow_pickle
            raise CalibrationError(
                f"{path} is not a colour table .npz (not a zip archive; write one with scripts/calibrate.py colors)"
            )
        try:
            loaded = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise CalibrationError(f"{path} is not a colour table .npz ({exc})") from None
        try:
            with loaded:
                arrays = {key: loaded[key] for key in loaded.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise CalibrationError(f"{path} is not a readable colour table .npz ({exc})") from None
        if "table" not in arrays:
            raise CalibrationError(f"{path}: expected an .npz with a 'table' array, got keys {sorted(arrays)}")
        table = arrays["table"]
        if table.shape != TABLE_SHAPE or table.dtype != np.uint8:
            raise CalibrationError(
                f"{path}: 'table' must be a (256, 256, 256) uint8 array, got shape {table.shape} {table.dtype}"
            )
        names = tuple(str(n) for n in arrays.get("names", np.array(MARKER_NAMES)).ravel())
        if names != MARKER_NAMES:
            raise CalibrationError(f"{path}: 'names' must be {', '.join(MARKER_NAMES)}, got {', '.join(names)}")
        try:
            meta = json.loads(str(arrays["meta"])) if "meta" in arrays else {}
        except ValueError:
            raise CalibrationError(f"{path}: 'meta' is not JSON text") from None
        try:
            return cls(table, meta=meta)
        except CalibrationError as exc:
            raise CalibrationError(f"{path}: {exc}") from None

    # -- labelling ------------------------------------------------------------------

    @property
    def cell(self) -> int:
        """Edge [levels] of the colour cells the table is constant on: 4, 2 or 1."""
        return self._cells()[0]

    def _cells(self) -> tuple[int, Image]:
        """(cell edge, cell labels): the coarsest cells the table is constant on."""
        if self._coarse is None:
            self._coarse = _coarsest_exact(self.table)
        return self._coarse

    @functools.cached_property
    def _backproject_hist(self) -> MatLike | None:
        """The cell table as OpenCV's histogram over (B, G, R) bins, or None if cell == 1."""
        cell, coarse = self._cells()
        if cell == 1:
            return None  # 256 bins per channel: calcBackProject is no faster than the lookup
        hist = np.ascontiguousarray(coarse.transpose(2, 1, 0), dtype=np.float32)
        return cv2.Mat(hist, wrap_channels=False)  # a 3-D histogram, not a 2-D image of N channels

    def label(self, image: Image) -> Image:
        """(H, W) uint8 label of every pixel of a (H, W, 3) uint8 BGR image (exact table labels)."""
        return self.label_unchecked(check_bgr_image(image))

    def label_unchecked(self, image: Image) -> Image:
        """:meth:`label` without checking the image, for the hot path of a caller that checked it already.

        ``image`` must be a (H, W, 3) uint8 BGR array or a window of one (the
        detectors label many windows of a frame they checked once).
        """
        hist = self._backproject_hist
        if hist is None:
            return self.table[image[..., 2], image[..., 1], image[..., 0]]
        # a uint8 image gives uint8 labels; the stub says any numeric Mat
        return cv2.calcBackProject([image], [0, 1, 2], hist, [0, 256, 0, 256, 0, 256], 1)  # type: ignore[return-value]

    def label_reference(self, image: Image) -> Image:
        """The paper's straightforward lookup ``table[r, g, b]`` per pixel, in numpy (slower than :meth:`label`)."""
        image = check_bgr_image(image)
        return self.table[image[..., 2], image[..., 1], image[..., 0]]

    def cell_labels(self) -> Image:
        """(64, 64, 64) uint8 labels of the 4-level colour cells, indexed [r, g, b].

        Exact for a table constant on such cells; a sample at each cell's corner of a finer one.
        """
        cell, coarse = self._cells()
        return coarse if cell == CELL else self.table[::CELL, ::CELL, ::CELL]

    @functools.cached_property
    def color_boxes(self) -> npt.NDArray[np.uint8]:
        """(6, 2, 3) uint8: per marker the lowest and highest BGR of its colours.

        Every pixel the table labels as marker k lies in box k, so a frame with
        fewer than ``min_area`` pixels in the box cannot hold the marker. A marker
        with no colours has an empty box (low > high).
        """
        cell, coarse = self._cells()
        boxes = np.zeros((len(MARKER_NAMES), 2, 3), np.uint8)
        for k in range(1, len(MARKER_NAMES) + 1):
            idx = np.nonzero(coarse == k)
            if len(idx[0]) == 0:
                boxes[k - 1] = [[255, 255, 255], [0, 0, 0]]
                continue
            lo = [int(i.min()) * cell for i in idx]
            hi = [int(i.max()) * cell + cell - 1 for i in idx]
            boxes[k - 1] = [lo[::-1], hi[::-1]]  # r, g, b -> b, g, r
        return boxes

    # -- the colour model's per-frame interface (a fixed table: nothing to learn) ----

    def observe(self, image: Image) -> None:
        """Nothing: a fixed table does not follow the scene (as ``ChromaModel.observe``)."""

    def adapt(self, image: Image, confirmed: object) -> None:
        """Nothing: a fixed table does not learn from confirmed markers (as ``ChromaModel.adapt``)."""

    def drifted(self) -> list[str]:
        """No marker: a fixed table has no observed colours to leave their regions (as ``ChromaModel.drifted``)."""
        return []

    # -- detection (stateless, whole frame) -----------------------------------------

    def detect_full(self, image: Image, *, min_area: int | None = None) -> Detection:
        """:class:`~handpin.vision.blobs.Detection` of the six markers in one image, whole frame."""
        return find_markers(self.label(image), MIN_AREA if min_area is None else min_area)

    def detect(self, image: Image, *, min_area: int | None = None) -> FloatArray:
        """(6, 2) float64 centroids (x, y) [px] of the markers' largest blobs; NaN = not seen."""
        return self.detect_full(image, min_area=min_area).centroids

    def __repr__(self) -> str:
        cell, coarse = self._cells()
        counts = np.bincount(coarse.ravel(), minlength=len(MARKER_NAMES) + 1)[1:] * cell**3
        per_marker = dict(zip(MARKER_NAMES, counts.tolist(), strict=True))
        return f"ColorLUT(colours per marker: {per_marker}, meta={self.meta})"


@functools.lru_cache(maxsize=1)
def _default_full() -> Image:
    """The read-only full table of :data:`DEFAULT_HSV_RANGES`."""
    table = _expand(_default_coarse())
    table.flags.writeable = False
    return table
