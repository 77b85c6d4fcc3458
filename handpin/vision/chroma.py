"""A marker colour classifier that holds while the camera's auto exposure and white balance drift.

:class:`ChromaModel` labels pixels like :class:`~handpin.vision.lut.ColorLUT` (``label``,
``label_unchecked``, ``color_boxes``; one ``calcBackProject`` over a 64^3 BGR table), but its table is built
from rules that a gain does not move: the chromatic markers by hue and saturation, the white marker by low
saturation and brightness *relative to the scene* (:meth:`ChromaModel.observe`, once per frame); the scene's
near-neutral pixels also give the camera's white balance, which is divided out of the white. Keep one
model per camera: :meth:`ChromaModel.adapt` follows each marker's colour slowly from pixels of markers the
caller confirmed, within limits, and :meth:`ChromaModel.drifted` names markers whose colour left its region.
The reasoning is in ``docs/vision.md``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Mapping, Sequence, Union

import cv2
import numpy as np
import numpy.typing as npt

from handpin.exceptions import InputError
from handpin.model import MARKER_NAMES
from handpin.vision.blobs import MIN_AREA, Detection, find_markers
from handpin.vision.lut import DEFAULT_HSV_RANGES, check_bgr_image

if TYPE_CHECKING:
    from handpin.types import BoolArray, FloatArray, Image, IntArray

__all__ = ["ChromaModel", "ChromaRegion", "WhiteRegion", "DEFAULT_CHROMA_REGIONS", "HUE_LEASH_DEG", "TINT_LEASH"]

CELL = 4  # colour cell edge [8-bit levels], as ColorLUT's tables
BINS = 256 // CELL  # 64 = 2^6: a flat cell index is (b << 12) | (g << 6) | r
HUE_LEASH_DEG = 5.0  # an adapted hue window moves at most this far: half the smallest gap between defaults
TINT_LEASH = 1.2  # the white marker's adapted tint (B/G, R/G) stays within [1 / TINT_LEASH, TINT_LEASH]
ADAPT_RATE = 0.05  # weight of one confirmed observation in the exponential average of a hue
WHITE_RATE = 0.25  # the same for the white's tint: the camera's balance, which drifts faster than paint
WHITE_LEARNT = 10  # observations of the white after which its tint counts as learnt
MAX_HUE_STEP = 0.5  # [deg] largest move of a hue window per confirmed observation
MAX_TINT_STEP = 0.02  # largest change of a tint ratio per confirmed observation
LEVEL_SAMPLES = 1200  # pixels of a frame whose median brightness is the scene's level
_MEAN_BGR = np.full((1, 3), 1.0 / 3.0, np.float32)  # cv2.transform: each pixel's mean of B, G, R
REBUILD_EVERY = 60  # adapt() rebuilds the table at most once per this many calls ...
REBUILD_HUE_DEG = 1.0  # ... and only once a hue window has moved this far [deg] since the last build
REBUILD_TINT = 0.02  # ... or a tint ratio this far (the white's cells only) ...
WHITE_REBUILD_EVERY = 10  # ... at most once per this many frames unless it moved three times as far
BALANCE_EVERY = 5  # observe() reads the camera's balance from the scene's greys every this many frames
BALANCE_MEMORY = 3  # readings without greys after which the balance counts as unknown
DRIFT_MEMORY = 30  # adapt() calls for which a marker's last observation counts for drifted()
_CLIPPED = 250  # pixels with a channel at or above this tell nothing about the white's tint
_DARK = 24  # pixels with green below this tell nothing about a tint either
WHITE_MIN_UNCLIPPED = 20  # a white teaches its tint only with this many (and half its) pixels under the clip
NEUTRAL_WIDE, NEUTRAL_NARROW = 0.22, 0.12  # saturations of the two passes that find the scene's greys
NEUTRAL_SHARE = 0.05  # fewer of a frame's sampled pixels near-neutral than this: the scene says nothing
_INNER = 0.6  # a confirmed box is sampled inside the ellipse of this fraction of its size (the disc's inner part)

Box = tuple[int, int, int, int]
Confirmed = Sequence[tuple[Union[int, str], Union[Box, "Image", "BoolArray"]]]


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
            raise InputError(f"ChromaRegion.hue must be (start, end) degrees of a window wider than 0 and "
                             f"narrower than 360, got {self.hue!r}")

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
def _cells() -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Read-only (BINS^3,) B, G, R levels, and hue [deg] of the cell centres, in hist[b, g, r] order."""
    levels = np.arange(BINS, dtype=np.float64) * CELL + (CELL - 1) / 2.0
    b, g, r = (a.ravel() for a in np.meshgrid(levels, levels, levels, indexing="ij"))
    bgr01 = (np.stack([b, g, r], axis=1) / 255.0).astype(np.float32).reshape(1, -1, 3)
    hue = np.asarray(cv2.cvtColor(bgr01, cv2.COLOR_BGR2HSV), np.float64).reshape(-1, 3)[:, 0]
    for a in (b, g, r, hue):
        a.flags.writeable = False
    return b, g, r, hue


F32 = npt.NDArray[np.float32]


@functools.lru_cache(maxsize=4)
def _candidate_cells(regions: tuple[ChromaRegion, ...], white_sat_max: float, white_floor: float
                     ) -> tuple[list[tuple[IntArray, F32]], tuple[IntArray, F32, F32, F32]]:
    """The cells each region may ever label, and those the white may (cached; read-only arrays).

    Per chromatic region: (flat cells, their hue from its centre [deg]) of the cells whose floors are met and
    whose hue is within the window plus the leash. The white: (flat cells, B, G, R) of the cells some tint
    within the leash makes neutral enough and bright enough for the lowest threshold (``white_floor`` / 255).
    """
    b, g, r, hue = _cells()
    mx = np.maximum(np.maximum(b, g), r)
    mn = np.minimum(np.minimum(b, g), r)
    sat = (mx - mn) / np.maximum(mx, 1e-9)
    hue_cells = []
    for region in regions:
        rel = _wrap(hue - region.center)
        idx = np.flatnonzero((np.abs(rel) <= region.half_width + HUE_LEASH_DEG) & (sat >= region.sat_min)
                             & (mx >= 255.0 * region.val_min) & (mx - mn >= 255.0 * region.chroma_min))
        hue_cells.append((idx, rel[idx].astype(np.float32)))
    # a tint within the leash changes min / max of a colour by at most TINT_LEASH^2
    # ... and the mean of B, G, R by at most TINT_LEASH
    idx = np.flatnonzero((mn >= (1.0 - white_sat_max) / TINT_LEASH**2 * mx)
                         & (b + g + r >= 3.0 * (255.0 * white_floor - CELL) / TINT_LEASH))
    f32 = [c[idx].astype(np.float32) for c in (b, g, r)]
    for a in (idx, *f32, *(x for pair in hue_cells for x in pair)):
        a.flags.writeable = False
    return hue_cells, (idx, f32[0], f32[1], f32[2])


def _wrap(deg: FloatArray | float) -> FloatArray:
    """Angles [deg] wrapped to [-180, 180)."""
    return np.asarray((np.asarray(deg) + 180.0) % 360.0 - 180.0, np.float64)


def _hsv(bgr: Image | FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Hue [deg], saturation, value [0, 1] of (N, 3) BGR levels (uint8 or float)."""
    hsv = cv2.cvtColor((bgr / 255.0).astype(np.float32).reshape(1, -1, 3), cv2.COLOR_BGR2HSV)
    hsv = np.asarray(hsv, np.float64).reshape(-1, 3)
    return hsv[:, 0], hsv[:, 1], hsv[:, 2]


class ChromaModel:
    """Per-camera marker colour labels that hold under drifting exposure and white balance.

    The labelling interface is :class:`~handpin.vision.lut.ColorLUT`'s: :meth:`label`,
    :meth:`label_unchecked`, :attr:`color_boxes` (and :attr:`table`, :meth:`detect`).
    Per frame, call :meth:`observe` with the whole image first (the white marker's
    threshold follows the scene's level), then label; after the stereo assignment
    and the IK have confirmed markers, :meth:`adapt`.

    Args:
        regions: the chromatic markers' regions (names ``MARKER_NAMES[1:]``); default
            :data:`DEFAULT_CHROMA_REGIONS`.
        white: the white marker's region.
        rate: weight of one observation in the exponential average of a marker's colour.
        rebuild_every: :meth:`adapt` calls between table rebuilds (at most).
    """

    names = MARKER_NAMES

    adaptive = True  # it follows the scene and learns (the ColorModel interface)

    def __init__(self, regions: Mapping[str, ChromaRegion] | None = None, *, white: WhiteRegion | None = None,
                 rate: float = ADAPT_RATE, rebuild_every: int = REBUILD_EVERY) -> None:
        regions = dict(DEFAULT_CHROMA_REGIONS if regions is None else regions)
        if set(regions) != set(MARKER_NAMES[1:]):
            raise InputError(f"regions must name exactly the chromatic markers {', '.join(MARKER_NAMES[1:])}, "
                             f"got {', '.join(sorted(regions))}")
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 0.0 < rate <= 1.0:
            raise InputError(f"rate must be in (0, 1], got {rate!r}")
        if white is not None and not isinstance(white, WhiteRegion):
            raise InputError(f"white must be a WhiteRegion, got {type(white).__name__}")
        if isinstance(rebuild_every, bool) or not isinstance(rebuild_every, int) or rebuild_every < 1:
            raise InputError(f"rebuild_every must be an int >= 1, got {rebuild_every!r}")
        self.regions = tuple(regions[name] for name in MARKER_NAMES[1:])
        self.white = WhiteRegion() if white is None else white
        self.rate, self.rebuild_every = float(rate), rebuild_every
        self.white_rate = WHITE_RATE
        self._white_count = 0  # observations of the white in a row, each within DRIFT_MEMORY calls
        n = len(MARKER_NAMES)
        self.hue_offset = np.zeros(n)  # [deg] per chromatic marker (index 0, the white, unused)
        self.tint = np.ones(2)  # the white marker's B/G and R/G
        self.scene_tint = np.ones(2)  # the B/G and R/G of the scene's near-neutral pixels (the camera's balance)
        self.white_level = math.nan  # [8-bit] the white marker's learnt brightness (mean of B, G, R)
        self.level = math.nan  # the scene's level [8-bit] of the last observe(); NaN = none yet
        self._observed = np.full((n, 3), np.nan)  # last observation: hue offset [deg] / S, or B/G, R/G, S'
        self._seen = np.full(n, -(10**9))  # adapt() call of each marker's last observation
        self._calls = 0
        self._frames = 0  # observe() calls
        self._white_built_frame = 0
        self._balance_at = -(10**9)  # observe() call of the last balance the scene's greys gave
        self._built_at = 0
        self._built_offset, self._built_tint = self.hue_offset.copy(), self.tint.copy()
        self._threshold = -1.0
        self._candidates()
        self._build()

    @classmethod
    def default(cls) -> ChromaModel:
        """A model with the default regions (a fresh object each call: one per camera)."""
        return cls()

    def __deepcopy__(self, memo: dict[int, object]) -> ChromaModel:
        """A model with the same regions and what this one has learnt, that learns on its own from now."""
        other = type(self)(dict(zip(MARKER_NAMES[1:], self.regions, strict=True)), white=self.white,
                           rate=self.rate, rebuild_every=self.rebuild_every)
        other.white_rate = self.white_rate
        other.hue_offset[:], other.tint[:], other.scene_tint[:] = self.hue_offset, self.tint, self.scene_tint
        other.white_level, other.level, other._white_count = self.white_level, self.level, self._white_count
        other._observed[:], other._seen[:], other._calls = self._observed, self._seen, self._calls
        other._frames, other._balance_at = self._frames, self._balance_at
        other._build()
        return other

    def reset(self) -> None:
        """Forget everything learnt: the default regions again."""
        self.hue_offset[:] = 0.0
        self.tint[:] = 1.0
        self.scene_tint[:] = 1.0
        self._balance_at = -(10**9)
        self.level = math.nan
        self.white_level = math.nan
        self._white_count = 0
        self._observed[:] = np.nan
        self._seen[:] = -(10**9)
        self._build()

    # -- building -------------------------------------------------------------------

    def _candidates(self) -> None:
        """The cells each region may ever label (its floors met, its hue within the leash), once."""
        w = self.white
        widest = max(w.sat_max, w.sat_max_balanced, w.sat_max_learnt)
        self._hue_cells, self._white_bgr = _candidate_cells(self.regions, widest, w.floor)

    def _build(self) -> None:
        """The chromatic labels and the white candidates of the current regions."""
        labels = np.zeros(BINS**3, np.uint8)
        self._white_cells = np.zeros(0, np.intp)
        best = np.full(BINS**3, np.inf, np.float32)
        labelled = []
        for k, (region, (idx, rel)) in enumerate(zip(self.regions, self._hue_cells, strict=True), start=1):
            d = np.abs(rel - np.float32(self.hue_offset[k])) * np.float32(1.0 / region.half_width)
            inside = (d <= 1.0) & (d < best[idx])
            cells = idx[inside]
            labels[cells] = k + 1
            best[cells] = d[inside]
            labelled.append(cells)
        self._white_free = labels[self._white_bgr[0]] == 0  # the white's candidates no chromatic marker took
        self._hist = labels.astype(np.float32).reshape(BINS, BINS, BINS)
        # a cell labelled in an overlap may have lost it to a nearer marker later: keep only its own
        own = [cells[labels[cells] == k + 2] for k, cells in enumerate(labelled)]
        self._boxes = _boxes([np.zeros(0, np.intp), *own])
        self._built_at = self._calls
        self._built_offset = self.hue_offset.copy()
        self._build_white()

    def _build_white(self) -> None:
        """The white's candidate cells for the current tint (the chromatic labels kept), and its box."""
        idx, b, g, r = self._white_bgr
        bt, rt = b * np.float32(1.0 / self.tint[0]), r * np.float32(1.0 / self.tint[1])
        mxt = np.maximum(np.maximum(bt, g), rt)
        mnt = np.minimum(np.minimum(bt, g), rt)
        keep = np.float32(1.0 - self._white_sat_max())
        neutral = mnt >= keep * mxt
        # a colour with a clipped channel is as neutral as the camera shows it, whatever the balance
        mx = np.maximum(np.maximum(b, g), r)
        neutral |= (mx >= np.float32(_CLIPPED)) & (np.minimum(np.minimum(b, g), r) >= keep * mx)
        white = self._white_free & neutral
        self._hist.reshape(-1)[self._white_cells] = 0.0  # the last build's white cells: none is chromatic
        self._white_cells = idx[white]
        self._white_mean = ((bt + g + rt) * np.float32(1.0 / 3.0))[white]
        floor = self._white_mean >= 255.0 * self.white.floor - CELL
        self._boxes[0] = _boxes([self._white_cells[floor]])[0]
        self._built_tint = self.tint.copy()
        self._white_built_frame = self._frames
        self._built_sat = self._white_sat_max()
        self._table: Image | None = None
        self._set_white(self._current_threshold(), force=True)

    def _white_learnt(self) -> bool:
        """Whether the white's tint is known: seen often, and lately."""
        return self._white_count >= WHITE_LEARNT and self._calls - self._seen[0] <= DRIFT_MEMORY

    def _white_sat_max(self) -> float:
        """The white's saturation limit: narrow once its tint is learnt, or while the scene tells the balance."""
        if self._white_learnt():
            return self.white.sat_max_learnt
        balanced = self._frames - self._balance_at <= BALANCE_MEMORY * BALANCE_EVERY
        return self.white.sat_max_balanced if balanced else self.white.sat_max

    def _current_threshold(self) -> float:
        """The white marker's brightness threshold [8-bit] for the last observed scene level."""
        w = self.white
        if math.isnan(self.level):
            return 255.0 * w.ceiling * 0.9  # no scene seen yet: about the default table's 0.78
        threshold = w.relative * self.level
        if self._white_learnt():
            threshold = max(threshold, w.of_learnt * self.white_level)
        return min(max(threshold, 255.0 * w.floor), 255.0 * w.ceiling)

    def _set_white(self, threshold: float, force: bool = False) -> None:
        """Label as white the candidate cells whose tint-corrected mean reaches ``threshold``."""
        threshold = 2.0 * round(threshold / 2.0)  # coarser than that changes no cell of 4 levels much
        if threshold == self._threshold and not force:
            return
        flat = self._hist.reshape(-1)
        if force:
            flat[self._white_cells] = np.where(self._white_mean >= threshold, 1.0, 0.0)
            self._mat = cv2.Mat(self._hist, wrap_channels=False)  # a 3-D histogram, not an image of N channels
        else:  # only the cells whose mean lies between the old and the new threshold change (in place)
            lo, hi = sorted((self._threshold, threshold))
            flips = self._white_cells[(self._white_mean >= lo) & (self._white_mean < hi)]
            flat[flips] = 1.0 if threshold < self._threshold else 0.0
        self._threshold = threshold
        self._table = None

    # -- per frame ------------------------------------------------------------------

    def observe(self, image: Image) -> float:
        """Take the scene's level from a whole (H, W, 3) uint8 BGR frame; returns it [8-bit].

        The level is the median over a grid of about ``LEVEL_SAMPLES`` pixels of each one's mean of B, G, R;
        the white marker's threshold is ``white.relative`` times it, within the floor
        and the ceiling. Call it once per frame, before labelling that frame.
        """
        image = check_bgr_image(image)
        h, w = image.shape[:2]
        step = max(1, int(math.sqrt(h * w / LEVEL_SAMPLES)))
        grid = cv2.resize(image, (max(1, w // step), max(1, h // step)), interpolation=cv2.INTER_NEAREST)
        self.level = _median_level(cv2.transform(grid, _MEAN_BGR))
        if self._frames % BALANCE_EVERY == 0:  # a balance drifts over seconds
            scene = _neutral_tint(np.asarray(grid, np.uint8).reshape(-1, 3), self.scene_tint)
            if scene is not None:
                self.scene_tint, self._balance_at = scene, self._frames
        self._frames += 1
        if not self._white_learnt():  # until the white marker itself is learnt: the scene's greys say the balance
            self.tint = self.scene_tint.copy()
        if self._white_due():
            self._build_white()
        else:
            self._set_white(self._current_threshold())
        return self.level

    def _white_due(self) -> bool:
        """Whether the white's cells are due: its saturation limit changed, or the tint moved (not only by noise)."""
        if self._white_sat_max() != self._built_sat:
            return True
        moved = float(np.max(np.abs(self.tint - self._built_tint)))
        return moved >= 3.0 * REBUILD_TINT or (
            moved >= REBUILD_TINT and self._frames - self._white_built_frame >= WHITE_REBUILD_EVERY)

    def _hues_due(self) -> bool:
        """Whether the hue windows are due: ``rebuild_every`` calls since the last build, and moved since."""
        return self._calls - self._built_at >= self.rebuild_every and bool(
            np.any(np.abs(self.hue_offset - self._built_offset) >= REBUILD_HUE_DEG))

    @property
    def white_threshold(self) -> float:
        """The white marker's current brightness threshold [8-bit levels, mean of B, G, R]."""
        return self._threshold

    def label(self, image: Image) -> Image:
        """(H, W) uint8 label of every pixel of a (H, W, 3) uint8 BGR image (0 = background, k = marker k)."""
        return self.label_unchecked(check_bgr_image(image))

    def label_unchecked(self, image: Image) -> Image:
        """:meth:`label` without checking the image (a (H, W, 3) uint8 BGR array or a window of one)."""
        # a uint8 image gives uint8 labels; the stub says any numeric Mat
        return cv2.calcBackProject([image], [0, 1, 2], self._mat, [0, 256, 0, 256, 0, 256], 1)  # type: ignore[return-value]

    def label_reference(self, image: Image) -> Image:
        """The labels by a plain lookup of :attr:`table` per pixel (as ``ColorLUT.label_reference``; slower)."""
        image = check_bgr_image(image)
        return self.table[image[..., 2], image[..., 1], image[..., 0]]

    def cell_labels(self) -> Image:
        """(64, 64, 64) uint8 labels of the 4-level colour cells, indexed [r, g, b] (a fresh array)."""
        return np.ascontiguousarray(self._hist.astype(np.uint8).transpose(2, 1, 0))

    @property
    def color_boxes(self) -> npt.NDArray[np.uint8]:
        """(6, 2, 3) uint8: per marker the lowest and highest BGR of every colour it may be labelled.

        The white's box holds at every threshold the scene may give, so a box
        changes only when the table or the white's cells are rebuilt (a read-only
        view of the current boxes).
        """
        boxes = self._boxes.view()
        boxes.flags.writeable = False
        return boxes

    @property
    def table(self) -> Image:
        """The current labels as ColorLUT's full (256, 256, 256) ``table[r, g, b]`` (built on demand)."""
        if self._table is None:
            coarse = self._hist.astype(np.uint8).transpose(2, 1, 0)
            self._table = np.repeat(np.repeat(np.repeat(coarse, CELL, 0), CELL, 1), CELL, 2)
        return self._table

    def detect_full(self, image: Image, *, min_area: int | None = None) -> Detection:
        """:class:`~handpin.vision.blobs.Detection` of the six markers in one image (observes it first)."""
        self.observe(image)
        return find_markers(self.label_unchecked(image), MIN_AREA if min_area is None else min_area)

    def detect(self, image: Image, *, min_area: int | None = None) -> FloatArray:
        """(6, 2) float64 centroids (x, y) [px] of the markers' largest blobs; NaN = not seen."""
        return self.detect_full(image, min_area=min_area).centroids

    # -- adaptation -----------------------------------------------------------------

    def adapt(self, image: Image, confirmed: Confirmed) -> None:
        """Move each confirmed marker's colour model a little towards the colour it was seen in.

        Args:
            image: the (H, W, 3) uint8 BGR frame the markers were seen in.
            confirmed: (marker, where) pairs of markers the caller confirmed by geometry (the stereo
                assignment and the IK residual, never by colour alone): marker = index 0..5 or name;
                where = the blob's box (x, y, w, h) [px] (sampled in the rectangle inside its inner ellipse) or an
                (H, W) mask of its pixels.

        A hue window moves by an exponential average of the observed hue, at most
        ``MAX_HUE_STEP`` per call and ``HUE_LEASH_DEG`` in all (so it never reaches a
        neighbour's window); the white's tint likewise within ``TINT_LEASH``. The
        table is rebuilt at most every ``rebuild_every`` calls.
        """
        image = check_bgr_image(image)
        self._calls += 1
        observed = [(self._marker_index(marker), _pixels(image, where)) for marker, where in confirmed]
        # the chromatic markers' hues depend on their pixels only: all measured at once (numpy's per-call cost
        # would dominate on a few dozen pixels each), then each taken in turn
        chromatic = [(k, pixels) for k, pixels in observed if k != 0 and len(pixels)]
        hues = iter(self._hue_medians(chromatic))
        for k, pixels in observed:
            if not len(pixels):
                continue
            seen = self._observe_white(pixels) if k == 0 else self._step_hue(k, next(hues))
            if seen:
                self._seen[k] = self._calls
        if self._hues_due():
            self._build()
        elif self._white_due():
            self._build_white()
        else:
            self._set_white(self._current_threshold())

    def _observe_white(self, pixels: Image) -> bool:
        """The white's brightness, and its tint (B/G, R/G) a step towards the median of its unclipped pixels.

        A white that is mostly clipped is neutral as far as the camera can tell: its
        brightness counts and it counts as seen, but its tint stays (the few pixels
        under the clip are those noise pulled down).
        """
        level = float(_median(pixels.sum(axis=1) / 3))  # each pixel's mean of B, G, R, as pixels.mean(axis=1)
        self.white_level = level if math.isnan(self.white_level) else \
            self.white_level + self.white_rate * (level - self.white_level)
        if self._calls - self._seen[0] > DRIFT_MEMORY:
            self._white_count = 0  # lost for a while: the tint may be stale
        self._white_count += 1
        unclipped = pixels[(pixels.max(axis=1) < _CLIPPED) & (pixels[:, 1] > 0)]
        if len(unclipped) < max(WHITE_MIN_UNCLIPPED, len(pixels) // 2):
            self._observed[0] = [math.nan, math.nan, 0.0]
            return True
        ratios = _median(unclipped[:, [0, 2]] / unclipped[:, [1]]).tolist()
        tint = []  # per ratio a clipped step towards it, within the leash (two numbers: Python's arithmetic)
        for ratio, current in zip(ratios, self.tint.tolist(), strict=True):
            step = min(max(self.white_rate * (ratio - current), -MAX_TINT_STEP), MAX_TINT_STEP)
            tint.append(min(max(current + step, 1.0 / TINT_LEASH), TINT_LEASH))
        corrected = (ratios[0] / tint[0], 1.0, ratios[1] / tint[1])
        self._observed[0] = [ratios[0], ratios[1], 1.0 - min(corrected) / max(corrected)]
        self.tint = np.array(tint)
        return True

    def _hue_medians(self, observed: list[tuple[int, Image]]) -> list[tuple[float, float] | None]:
        """Per (chromatic marker k, its (N, 3) BGR pixels): (median hue from the centre [deg], median S).

        Of the pixels above the region's floors (upper medians, as :func:`_median`); None where none is.
        """
        if not observed:
            return []
        sizes = [len(pixels) for _, pixels in observed]
        hue, sat, val = _hsv(np.concatenate([pixels for _, pixels in observed]))
        val_min, chroma_min, center = np.repeat(np.array([(r.val_min, r.chroma_min, r.center) for r in (
            self.regions[k - 1] for k, _ in observed)]), sizes, axis=0).T  # each pixel's marker's
        keep = (val >= val_min) & (sat * val >= chroma_min)
        offsets = ((hue - center + 180.0) % 360.0 - 180.0)[keep].tolist()
        sats = sat[keep].tolist()
        out: list[tuple[float, float] | None] = []
        kept, start, end = keep.tolist(), 0, 0
        for size in sizes:  # a few dozen values per marker: sorted lists cost less than numpy's calls
            n = sum(kept[start:start + size])
            start += size
            if n == 0:
                out.append(None)
                continue
            out.append((sorted(offsets[end:end + n])[n // 2], sorted(sats[end:end + n])[n // 2]))
            end += n
        return out

    def _step_hue(self, k: int, median: tuple[float, float] | None) -> bool:
        """Chromatic marker k's hue window a step towards the median hue of its pixels; False if they told nothing.

        ``median``: the marker's entry of :meth:`_hue_medians`.
        """
        if median is None:
            return False
        offset, sat = median
        current = float(self.hue_offset[k])
        step = min(max(self.rate * (offset - current), -MAX_HUE_STEP), MAX_HUE_STEP)
        self._observed[k] = [offset, sat, math.nan]
        self.hue_offset[k] = min(max(current + step, -HUE_LEASH_DEG), HUE_LEASH_DEG)
        return True

    def drifted(self) -> list[str]:
        """Names of the markers whose last observed colour (within ``DRIFT_MEMORY`` adapt calls) left its region."""
        out = []
        for k, name in enumerate(MARKER_NAMES):
            if self._calls - self._seen[k] > DRIFT_MEMORY:
                continue
            obs = self._observed[k]
            if k == 0:
                outside = obs[2] > self._white_sat_max()
            else:
                region = self.regions[k - 1]
                outside = (abs(float(_wrap(obs[0] - self.hue_offset[k]))) > region.half_width
                           or obs[1] < region.sat_min)
            if outside:
                out.append(name)
        return out

    @staticmethod
    def _marker_index(marker: int | str) -> int:
        if isinstance(marker, str):
            if marker not in MARKER_NAMES:
                raise InputError(f"unknown marker {marker!r}; expected one of {', '.join(MARKER_NAMES)}")
            return MARKER_NAMES.index(marker)
        if isinstance(marker, bool) or not isinstance(marker, (int, np.integer)) \
                or not 0 <= marker < len(MARKER_NAMES):
            raise InputError(f"marker must be an index 0..{len(MARKER_NAMES) - 1} or a name, got {marker!r}")
        return int(marker)

    def __repr__(self) -> str:
        offsets = {n: round(float(o), 2) for n, o in zip(MARKER_NAMES[1:], self.hue_offset[1:], strict=True)}
        return (f"ChromaModel(hue offsets [deg] {offsets}, white tint {np.round(self.tint, 3).tolist()}, "
                f"white threshold {self._threshold})")


def _neutral_tint(pixels: Image, previous: FloatArray) -> FloatArray | None:
    """The camera's balance (B/G, R/G) from a scene's near-neutral pixels; None if too few of them.

    Neutral is judged twice: within ``NEUTRAL_WIDE`` of grey after the ``previous``
    balance or none (whichever leaves more) is divided out, then within ``NEUTRAL_NARROW`` of the first
    estimate, so skin and colours do not count. Dark or clipped pixels tell nothing.
    """
    px = pixels.astype(np.float32)
    keep = (px[:, 1] >= _DARK) & (px.max(axis=1) < _CLIPPED)
    ratios = px[keep][:, [0, 2]] / px[keep][:, [1]]
    least = NEUTRAL_SHARE * len(pixels)

    def neutral(around: FloatArray, width: float) -> BoolArray:
        rel = ratios / around.astype(np.float32)
        hi = np.maximum(np.maximum(rel[:, 0], rel[:, 1]), 1.0)
        lo = np.minimum(np.minimum(rel[:, 0], rel[:, 1]), 1.0)
        return np.asarray(lo >= (1.0 - width) * hi)

    # around the last balance or (a camera that jumped) around none: where more of the scene is grey
    wide = max((neutral(start, NEUTRAL_WIDE) for start in (previous, np.ones(2))), key=np.count_nonzero)
    if np.count_nonzero(wide) < least:
        return None
    first = np.clip(_median(ratios[wide]), 1.0 / TINT_LEASH, TINT_LEASH)
    narrow = neutral(first, NEUTRAL_NARROW)
    if np.count_nonzero(narrow) < least:
        return None
    return np.clip(_median(ratios[narrow]), 1.0 / TINT_LEASH, TINT_LEASH).astype(np.float64)


def _median(values: FloatArray) -> FloatArray:
    """The upper median along the first axis (by partition: numpy's median costs more than it does here)."""
    middle = len(values) // 2
    return np.asarray(np.partition(values, middle, axis=0)[middle], np.float64)


def _median_level(levels: npt.NDArray[np.generic]) -> float:
    """``np.median`` of a uint8 image, by partition (numpy's median costs more than it does here)."""
    flat = levels.reshape(-1)
    middle = len(flat) // 2
    if len(flat) % 2:
        return float(np.partition(flat, middle)[middle])
    low, high = np.partition(flat, (middle - 1, middle))[middle - 1:middle + 1].tolist()
    return (low + high) / 2


def _pixels(image: Image, where: object) -> Image:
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
        raise InputError(f"a confirmed marker is given by a box (x, y, w, h) or an ({h}, {w}) mask, "
                         f"got {where!r}") from None
    # the rectangle inscribed in the inner ellipse: half-sizes / sqrt(2), at least the centre pixel
    cx, cy = x + (bw - 1) / 2.0, y + (bh - 1) / 2.0
    ax, ay = _INNER * bw / (2.0 * math.sqrt(2.0)), _INNER * bh / (2.0 * math.sqrt(2.0))
    x0, x1 = max(math.ceil(cx - ax), 0), min(max(math.floor(cx + ax), math.ceil(cx - ax)) + 1, w)
    y0, y1 = max(math.ceil(cy - ay), 0), min(max(math.floor(cy + ay), math.ceil(cy - ay)) + 1, h)
    if x1 <= x0 or y1 <= y0 or bw <= 0 or bh <= 0:
        return np.zeros((0, 3), np.uint8)
    return image[y0:y1, x0:x1].reshape(-1, 3)


def _boxes(cells_by_marker: Sequence[IntArray]) -> npt.NDArray[np.uint8]:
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
