"""The colour regions of :class:`~handpin.vision.chroma.ChromaModel`, and the 64^3 colour cells they may label.

A chromatic marker is a hue window with floors on saturation, value and chroma (:class:`ChromaRegion`); the
white marker is nearly neutral and bright relative to the scene (:class:`WhiteRegion`). The model's table has
one cell per 4 levels of B, G and R (:func:`cell_levels`); :func:`candidate_cells` gives, once per set of
regions, the cells each region may ever label within the leashes its adaptation is held to. The reasoning is
in ``docs/vision.md``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import cv2
import numpy as np
import numpy.typing as npt

from handpin.exceptions import InputError
from handpin.model import MARKER_NAMES
from handpin.vision.lut import DEFAULT_HSV_RANGES

if TYPE_CHECKING:
    from handpin.types import FloatArray, Image, IntArray

__all__ = [
    "BINS",
    "CELL",
    "CLIPPED",
    "DEFAULT_CHROMA_REGIONS",
    "HUE_LEASH_DEG",
    "TINT_LEASH",
    "ChromaRegion",
    "WhiteRegion",
    "candidate_cells",
    "cell_boxes",
    "cell_levels",
    "hsv",
    "wrap_deg",
]

CELL = 4  # colour cell edge [8-bit levels], as ColorLUT's tables
BINS = 256 // CELL  # 64 = 2^6: a flat cell index is (b << 12) | (g << 6) | r
HUE_LEASH_DEG = 5.0  # an adapted hue window moves at most this far: half the smallest gap between defaults
TINT_LEASH = 1.2  # the white marker's adapted tint (B/G, R/G) stays within [1 / TINT_LEASH, TINT_LEASH]
CLIPPED = 250  # pixels with a channel at or above this tell nothing about the white's tint

F32 = npt.NDArray[np.float32]


@dataclass(frozen=True)
class ChromaRegion:
    """A chromatic marker's colours: a hue window and floors on saturation, value and chroma.

    Hue [deg] runs from ``hue[0]`` to ``hue[1]`` (through 0 when ``hue[0] > hue[1]``);
    ``sat_min`` is relative to brightness (a gain does not change it); ``val_min``
    and ``chroma_min`` (= (max - min) / 255) are noise floors set for the lowest gain.
    """

    hue: tuple[float, float]
    sat_min: float
    val_min: float = 0.2
    chroma_min: float = 0.15

    def __post_init__(self) -> None:
        try:
            lo, hi = (float(h) for h in self.hue)
        except (TypeError, ValueError):
            raise InputError(f"ChromaRegion.hue must be (start, end) degrees, got {self.hue!r}") from None
        if not (np.isfinite(lo) and np.isfinite(hi)) or (hi - lo) % 360.0 == 0.0:
            raise InputError(
                f"ChromaRegion.hue must be (start, end) degrees of a window wider than 0 and "
                f"narrower than 360, got {self.hue!r}"
            )

    @property
    def center(self) -> float:
        """Middle of the hue window [deg, 0..360)."""
        lo, hi = self.hue
        return (lo + ((hi - lo) % 360.0) / 2.0) % 360.0

    @property
    def half_width(self) -> float:
        """Half the hue window's width [deg]."""
        lo, hi = self.hue
        return ((hi - lo) % 360.0) / 2.0


@dataclass(frozen=True)
class WhiteRegion:
    """The white marker: nearly neutral, and bright relative to the scene.

    Attributes:
        sat_max: highest saturation while the white's own tint is not learnt, after the balance the
            scene's greys give is divided out (wide enough for a balance of blue and red +-12 % apart
            when the scene has no greys to tell it).
        sat_max_learnt: highest saturation after the learnt tint is divided out, once the white has
            been seen recently (as the default table's white, which pastel surfaces exceed).
        sat_max_balanced: highest saturation, before the white is learnt, while the scene's greys
            tell the balance (divided out).
        relative: the mean of B, G, R must reach ``relative`` x the scene's level
            (the median over the image of each pixel's mean of B, G, R).
        of_learnt: once the white is learnt, the mean must also reach ``of_learnt`` x the white's
            own learnt brightness (which a gain moves as it moves the white).
        floor: lowest brightness threshold, / 255 (a dark scene does not make grey white).
        ceiling: highest brightness threshold, / 255 (a bright scene does not hide the white).
    """

    sat_max: float = 0.24
    sat_max_learnt: float = 0.15
    sat_max_balanced: float = 0.18
    relative: float = 1.4
    of_learnt: float = 0.75
    floor: float = 0.5
    ceiling: float = 0.9


def _default_regions() -> dict[str, ChromaRegion]:
    """The hue windows and saturation floors of :data:`~handpin.vision.lut.DEFAULT_HSV_RANGES`."""
    regions = {}
    for name in MARKER_NAMES[1:]:
        r = DEFAULT_HSV_RANGES[name]
        regions[name] = ChromaRegion(hue=r.hue, sat_min=r.sat[0])
    return regions


# Hue windows and saturation floors of the default table (gaps >= 10 deg between neighbours); the value and
# chroma floors of the default table, times 0.75 (the lowest gain), are the noise floors.
DEFAULT_CHROMA_REGIONS: dict[str, ChromaRegion] = _default_regions()


@functools.lru_cache(maxsize=1)
def cell_levels() -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Read-only (BINS^3,) B, G, R levels, and hue [deg] of the cell centres, in hist[b, g, r] order."""
    levels = np.arange(BINS, dtype=np.float64) * CELL + (CELL - 1) / 2.0
    b, g, r = (a.ravel() for a in np.meshgrid(levels, levels, levels, indexing="ij"))
    bgr01 = (np.stack([b, g, r], axis=1) / 255.0).astype(np.float32).reshape(1, -1, 3)
    hue = np.asarray(cv2.cvtColor(bgr01, cv2.COLOR_BGR2HSV), np.float64).reshape(-1, 3)[:, 0]
    for a in (b, g, r, hue):
        a.flags.writeable = False
    return b, g, r, hue


@functools.lru_cache(maxsize=4)
def candidate_cells(
    regions: tuple[ChromaRegion, ...], white_sat_max: float, white_floor: float
) -> tuple[list[tuple[IntArray, F32]], tuple[IntArray, F32, F32, F32]]:
    """The cells each region may ever label, and those the white may (cached; read-only arrays).

    Per chromatic region: (flat cells, their hue from its centre [deg]) of the cells whose floors are met and
    whose hue is within the window plus the leash. The white: (flat cells, B, G, R) of the cells some tint
    within the leash makes neutral enough and bright enough for the lowest threshold (``white_floor`` / 255).
    """
    b, g, r, hue = cell_levels()
    mx = np.maximum(np.maximum(b, g), r)
    mn = np.minimum(np.minimum(b, g), r)
    sat = (mx - mn) / np.maximum(mx, 1e-9)
    hue_cells = []
    for region in regions:
        rel = wrap_deg(hue - region.center)
        idx = np.flatnonzero(
            (np.abs(rel) <= region.half_width + HUE_LEASH_DEG)
            & (sat >= region.sat_min)
            & (mx >= 255.0 * region.val_min)
            & (mx - mn >= 255.0 * region.chroma_min)
        )
        hue_cells.append((idx, rel[idx].astype(np.float32)))
    # a tint within the leash changes min / max of a colour by at most TINT_LEASH^2
    # ... and the mean of B, G, R by at most TINT_LEASH
    idx = np.flatnonzero(
        (mn >= (1.0 - white_sat_max) / TINT_LEASH**2 * mx)
        & (b + g + r >= 3.0 * (255.0 * white_floor - CELL) / TINT_LEASH)
    )
    f32 = [c[idx].astype(np.float32) for c in (b, g, r)]
    for a in (idx, *f32, *(x for pair in hue_cells for x in pair)):
        a.flags.writeable = False
    return hue_cells, (idx, f32[0], f32[1], f32[2])


def wrap_deg(deg: FloatArray | float) -> FloatArray:
    """Angles [deg] wrapped to [-180, 180)."""
    return np.asarray((np.asarray(deg) + 180.0) % 360.0 - 180.0, np.float64)


def hsv(bgr: Image | FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Hue [deg], saturation, value [0, 1] of (N, 3) BGR levels (uint8 or float)."""
    out = cv2.cvtColor((bgr / 255.0).astype(np.float32).reshape(1, -1, 3), cv2.COLOR_BGR2HSV)
    out = np.asarray(out, np.float64).reshape(-1, 3)
    return out[:, 0], out[:, 1], out[:, 2]


def cell_boxes(cells_by_marker: Sequence[IntArray]) -> npt.NDArray[np.uint8]:
    """(6, 2, 3) uint8 BGR boxes holding every colour of each marker's flat hist[b, g, r] cells."""
    boxes = np.zeros((len(cells_by_marker), 2, 3), np.uint8)
    for k, cells in enumerate(cells_by_marker):
        if len(cells) == 0:
            boxes[k] = [[255, 255, 255], [0, 0, 0]]
            continue
        g, r = (cells >> 6) & (BINS - 1), cells & (BINS - 1)
        lo = [int(cells.min()) >> 12, int(g.min()), int(r.min())]
        hi = [int(cells.max()) >> 12, int(g.max()), int(r.max())]
        boxes[k] = [[c * CELL for c in lo], [c * CELL + CELL - 1 for c in hi]]
    return boxes
