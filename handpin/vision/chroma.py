"""A marker colour classifier that holds while the camera's auto exposure and white balance drift.

:class:`ChromaModel` labels pixels like :class:`~handpin.vision.lut.ColorLUT` (``label``,
``label_unchecked``, ``color_boxes``; one ``calcBackProject`` over a 64^3 BGR table), but its table is built
from rules that a gain does not move: the chromatic markers by hue and saturation, the white marker by low
saturation and brightness *relative to the scene* (:meth:`ChromaModel.observe`, once per frame); the scene's
near-neutral pixels also give the camera's white balance, which is divided out of the white. Keep one
model per camera: :meth:`ChromaModel.adapt` follows each marker's colour slowly from pixels of markers the
caller confirmed, within limits, and :meth:`ChromaModel.drifted` names markers whose colour left its region.
What it has learnt is one :class:`ChromaState`; its regions are in :mod:`~handpin.vision.chroma_regions`,
its table in :mod:`~handpin.vision.chroma_table`, and what it reads from images in
:mod:`~handpin.vision.chroma_readings`. The reasoning is in ``docs/vision.md``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Mapping, Sequence, Union

import numpy as np

from handpin.exceptions import InputError
from handpin.model import MARKER_NAMES
from handpin.vision.blobs import MIN_AREA, Detection, find_markers
from handpin.vision.chroma_readings import confirmed_pixels, hue_medians, neutral_tint, scene_level, white_reading
from handpin.vision.chroma_regions import (
    DEFAULT_CHROMA_REGIONS,
    HUE_LEASH_DEG,
    TINT_LEASH,
    ChromaRegion,
    WhiteRegion,
    wrap_deg,
)
from handpin.vision.chroma_table import ChromaTable
from handpin.vision.lut import check_bgr_image

if TYPE_CHECKING:
    import numpy.typing as npt

    from handpin.types import BoolArray, FloatArray, Image, IntArray

__all__ = ["ChromaModel", "ChromaState", "Confirmed"]

ADAPT_RATE = 0.05  # weight of one confirmed observation in the exponential average of a hue
WHITE_RATE = 0.25  # the same for the white's tint: the camera's balance, which drifts faster than paint
WHITE_LEARNT = 10  # observations of the white after which its tint counts as learnt
MAX_HUE_STEP = 0.5  # [deg] largest move of a hue window per confirmed observation
MAX_TINT_STEP = 0.02  # largest change of a tint ratio per confirmed observation
REBUILD_EVERY = 60  # adapt() rebuilds the table at most once per this many calls ...
REBUILD_HUE_DEG = 1.0  # ... and only once a hue window has moved this far [deg] since the last build
REBUILD_TINT = 0.02  # ... or a tint ratio this far (the white's cells only) ...
WHITE_REBUILD_EVERY = 10  # ... at most once per this many frames unless it moved three times as far
BALANCE_EVERY = 5  # observe() reads the camera's balance from the scene's greys every this many frames
BALANCE_MEMORY = 3  # readings without greys after which the balance counts as unknown
DRIFT_MEMORY = 30  # adapt() calls for which a marker's last observation counts for drifted()
_NEVER = -(10**9)  # the call of an event that has not happened
_N = len(MARKER_NAMES)

Box = tuple[int, int, int, int]
Confirmed = Sequence[tuple[Union[int, str], Union[Box, "Image", "BoolArray"]]]


@dataclass
class ChromaState:
    """What a :class:`ChromaModel` has learnt, and how one confirmed observation moves it.

    Attributes:
        hue_offset: (6,) [deg] how far each chromatic marker's hue window moved (index 0, the white, unused).
        tint: the white marker's B/G and R/G.
        scene_tint: the B/G and R/G of the scene's near-neutral pixels (the camera's balance).
        white_level: [8-bit] the white marker's learnt brightness (mean of B, G, R); NaN = none yet.
        white_gain: the white's learnt brightness over the scene's level it was seen at (a camera's gain
            scales both, so the ratio holds while the white is not seen); NaN = none yet.
        level: the scene's level [8-bit] of the last ``observe()``; NaN = none yet.
        white_count: observations of the white in a row, each within ``DRIFT_MEMORY`` adapt calls.
        own_tint, own_count: the mean B/G, R/G of the white's own readings in those (to ``WHITE_LEARNT``), how many.
        observed: (6, 3) each marker's last observation: hue offset [deg], S, NaN; the white's B/G, R/G, S'.
        seen: (6,) the adapt call of each marker's last observation.
        balance_at: the observe call of the last balance the scene's greys gave.
    """

    hue_offset: FloatArray = field(default_factory=lambda: np.zeros(_N))
    tint: FloatArray = field(default_factory=lambda: np.ones(2))
    scene_tint: FloatArray = field(default_factory=lambda: np.ones(2))
    white_level: float = math.nan
    white_gain: float = math.nan
    level: float = math.nan
    white_count: int = 0
    own_tint: FloatArray = field(default_factory=lambda: np.ones(2))
    own_count: int = 0
    observed: FloatArray = field(default_factory=lambda: np.full((_N, 3), np.nan))
    seen: IntArray = field(default_factory=lambda: np.full(_N, _NEVER))
    balance_at: int = _NEVER

    def learn_white(self, level: float, ratios: list[float] | None, rate: float, call: int, sat_max: float) -> None:
        """The white's brightness, and its tint (B/G, R/G) a step towards the ``ratios`` it was seen with.

        A white whose pixels gave no ratios (mostly clipped) is neutral as far as the camera can
        tell: its brightness counts and it counts as seen, but its tint stays. At the ``WHITE_LEARNT``-th
        observation in a row, a white whose own readings (``own_tint``) the tint so far (the scene's greys: warm
        walls, skin) leaves more saturated than ``sat_max`` (the learnt white's limit) takes them as its tint.
        """
        self.white_level = (
            level if math.isnan(self.white_level) else self.white_level + rate * (level - self.white_level)
        )
        if self.level > 0:
            gain = level / self.level
            self.white_gain = gain if math.isnan(self.white_gain) else self.white_gain + rate * (gain - self.white_gain)
        if call - self.seen[0] > DRIFT_MEMORY:
            self.white_count = self.own_count = 0  # lost for a while: the tint may be stale
        self.white_count += 1
        if ratios is not None and self.white_count <= WHITE_LEARNT:
            self.own_count += 1
            self.own_tint = self.own_tint + (np.asarray(ratios) - self.own_tint) / self.own_count
        if self.white_count == WHITE_LEARNT and self.own_count:  # learnt: not left outside its own limit
            corrected = (float(self.own_tint[0] / self.tint[0]), 1.0, float(self.own_tint[1] / self.tint[1]))
            if 1.0 - min(corrected) / max(corrected) > sat_max:
                self.tint = np.clip(self.own_tint, 1.0 / TINT_LEASH, TINT_LEASH)
        if ratios is None:
            self.observed[0] = [math.nan, math.nan, 0.0]
            return
        tint = []  # per ratio a clipped step towards it, within the leash (two numbers: Python's arithmetic)
        for ratio, current in zip(ratios, self.tint.tolist(), strict=True):
            step = min(max(rate * (ratio - current), -MAX_TINT_STEP), MAX_TINT_STEP)
            tint.append(min(max(current + step, 1.0 / TINT_LEASH), TINT_LEASH))
        corrected = (ratios[0] / tint[0], 1.0, ratios[1] / tint[1])
        self.observed[0] = [ratios[0], ratios[1], 1.0 - min(corrected) / max(corrected)]
        self.tint = np.array(tint)

    def learn_hue(self, k: int, median: tuple[float, float] | None, rate: float) -> bool:
        """Chromatic marker k's hue window a step towards the median hue of its pixels; False if they told nothing.

        ``median``: the marker's entry of :func:`~handpin.vision.chroma_readings.hue_medians`.
        """
        if median is None:
            return False
        offset, sat = median
        current = float(self.hue_offset[k])
        step = min(max(rate * (offset - current), -MAX_HUE_STEP), MAX_HUE_STEP)
        self.observed[k] = [offset, sat, math.nan]
        self.hue_offset[k] = min(max(current + step, -HUE_LEASH_DEG), HUE_LEASH_DEG)
        return True


class ChromaModel:
    """Per-camera marker colour labels that hold under drifting exposure and white balance.

    The labelling interface is :class:`~handpin.vision.lut.ColorLUT`'s: :meth:`label`,
    :meth:`label_unchecked`, :attr:`color_boxes` (and :attr:`table`, :meth:`detect`).
    Per frame, call :meth:`observe` with the whole image first (the white marker's
    threshold follows the scene's level), then label; after the stereo assignment
    and the IK have confirmed markers, :meth:`adapt`.

    Args:
        regions: the chromatic markers' regions (names ``MARKER_NAMES[1:]``); default
            :data:`~handpin.vision.chroma_regions.DEFAULT_CHROMA_REGIONS`.
        white: the white marker's region.
        rate: weight of one observation in the exponential average of a marker's colour.
        rebuild_every: :meth:`adapt` calls between table rebuilds (at most).
    """

    names = MARKER_NAMES
    adaptive = True  # it learns: one model per camera, adapted with confirmed markers

    def __init__(
        self,
        regions: Mapping[str, ChromaRegion] | None = None,
        *,
        white: WhiteRegion | None = None,
        rate: float = ADAPT_RATE,
        rebuild_every: int = REBUILD_EVERY,
    ) -> None:
        regions = dict(DEFAULT_CHROMA_REGIONS if regions is None else regions)
        if set(regions) != set(MARKER_NAMES[1:]):
            raise InputError(
                f"regions must name exactly the chromatic markers {', '.join(MARKER_NAMES[1:])}, "
                f"got {', '.join(sorted(regions))}"
            )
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
        self._learnt = ChromaState()
        self._calls = 0  # adapt() calls
        self._frames = 0  # observe() calls
        self._labels = ChromaTable(self.regions, self.white)
        self._build()

    @classmethod
    def default(cls) -> ChromaModel:
        """A model with the default regions (a fresh object each call: one per camera)."""
        return cls()

    def __deepcopy__(self, memo: dict[int, object]) -> ChromaModel:
        """A model with the same regions and what this one has learnt, that learns on its own from now."""
        other = type(self)(
            dict(zip(MARKER_NAMES[1:], self.regions, strict=True)),
            white=self.white,
            rate=self.rate,
            rebuild_every=self.rebuild_every,
        )
        other.white_rate = self.white_rate
        other._learnt = copy.deepcopy(self._learnt, memo)
        other._calls, other._frames = self._calls, self._frames
        other._build()
        return other

    def reset(self) -> None:
        """Forget everything learnt: the default regions again."""
        self._learnt = ChromaState()
        self._build()

    # -- what it has learnt ---------------------------------------------------------

    @property
    def hue_offset(self) -> FloatArray:
        """(6,) [deg] how far each chromatic marker's hue window moved (index 0, the white, unused)."""
        return self._learnt.hue_offset

    @property
    def tint(self) -> FloatArray:
        """The white marker's B/G and R/G (the scene's balance until the white is learnt)."""
        return self._learnt.tint

    @property
    def scene_tint(self) -> FloatArray:
        """The B/G and R/G of the scene's near-neutral pixels: the camera's balance."""
        return self._learnt.scene_tint

    @property
    def white_level(self) -> float:
        """[8-bit] the white marker's learnt brightness (mean of B, G, R); NaN = none yet."""
        return self._learnt.white_level

    @property
    def level(self) -> float:
        """The scene's level [8-bit] of the last :meth:`observe`; NaN = none yet."""
        return self._learnt.level

    # -- building -------------------------------------------------------------------

    def _build(self) -> None:
        """The chromatic labels and the white candidates of the current regions."""
        self._labels.build_hues(self._learnt.hue_offset)
        self._built_at, self._built_offset = self._calls, self._learnt.hue_offset.copy()
        self._build_white()

    def _build_white(self) -> None:
        """The white's candidate cells for the current tint (the chromatic labels kept), and its box."""
        sat_max = self._white_sat_max()
        self._built_tint, self._white_built_frame, self._built_sat = self._learnt.tint.copy(), self._frames, sat_max
        self._labels.build_white(self._learnt.tint, sat_max, self._current_threshold())

    def _relabel_white(self) -> None:
        """The white's cells rebuilt if due, else relabelled for the current threshold."""
        if self._white_due():
            self._build_white()
        else:
            self._labels.set_white(self._current_threshold())

    def _white_learnt(self) -> bool:
        """Whether the white's tint is known: seen often, and lately."""
        return self._learnt.white_count >= WHITE_LEARNT and self._calls - self._learnt.seen[0] <= DRIFT_MEMORY

    def _white_sat_max(self) -> float:
        """The white's saturation limit: narrow once its tint is learnt, or while the scene tells the balance."""
        if self._white_learnt():
            return self.white.sat_max_learnt
        balanced = self._frames - self._learnt.balance_at <= BALANCE_MEMORY * BALANCE_EVERY
        return self.white.sat_max_balanced if balanced else self.white.sat_max

    def _current_threshold(self) -> float:
        """The white marker's brightness threshold [8-bit] for the last observed scene level."""
        w, learnt = self.white, self._learnt
        if math.isnan(learnt.level):
            return 255.0 * w.ceiling * 0.9  # no scene seen yet: about the default table's 0.78
        threshold = w.relative * learnt.level
        if self._white_learnt():  # the learnt white, at the scene's current gain
            threshold = max(threshold, w.of_learnt * learnt.white_gain * learnt.level)
        return min(max(threshold, 255.0 * w.floor), 255.0 * w.ceiling)

    def _white_due(self) -> bool:
        """Whether the white's cells are due: its saturation limit changed, or the tint moved (not only by noise)."""
        if self._white_sat_max() != self._built_sat:
            return True
        moved = float(np.max(np.abs(self._learnt.tint - self._built_tint)))
        return moved >= 3.0 * REBUILD_TINT or (
            moved >= REBUILD_TINT and self._frames - self._white_built_frame >= WHITE_REBUILD_EVERY
        )

    def _hues_due(self) -> bool:
        """Whether the hue windows are due: ``rebuild_every`` calls since the last build, and moved since."""
        return self._calls - self._built_at >= self.rebuild_every and bool(
            np.any(np.abs(self._learnt.hue_offset - self._built_offset) >= REBUILD_HUE_DEG)
        )

    # -- per frame ------------------------------------------------------------------

    def observe(self, image: Image) -> float:
        """Take the scene's level from a whole (H, W, 3) uint8 BGR frame; returns it [8-bit].

        The level is the median over a grid of about ``LEVEL_SAMPLES`` pixels of each one's mean of B, G, R
        (:func:`~handpin.vision.chroma_readings.scene_level`); the white marker's threshold is
        ``white.relative`` times it, within the floor and the ceiling. Call it once per frame, before
        labelling that frame.
        """
        image = check_bgr_image(image)
        learnt = self._learnt
        learnt.level, grid = scene_level(image)
        if self._frames % BALANCE_EVERY == 0:  # a balance drifts over seconds
            scene = neutral_tint(grid, learnt.scene_tint)
            if scene is not None:
                if self._white_learnt():  # a balance scales the white's B/G, R/G as it scales the greys'
                    moved = learnt.tint * scene / learnt.scene_tint
                    learnt.tint = np.clip(moved, 1.0 / TINT_LEASH, TINT_LEASH)
                learnt.scene_tint, learnt.balance_at = scene, self._frames
        self._frames += 1
        if not self._white_learnt():  # until the white marker itself is learnt: the scene's greys say the balance
            learnt.tint = learnt.scene_tint.copy()
        self._relabel_white()
        return learnt.level

    @property
    def white_threshold(self) -> float:
        """The white marker's current brightness threshold [8-bit levels, mean of B, G, R]."""
        return self._labels.threshold

    def label(self, image: Image) -> Image:
        """(H, W) uint8 label of every pixel of a (H, W, 3) uint8 BGR image (0 = background, k = marker k)."""
        return self._labels.label_unchecked(check_bgr_image(image))

    def label_unchecked(self, image: Image) -> Image:
        """:meth:`label` without checking the image (a (H, W, 3) uint8 BGR array or a window of one)."""
        return self._labels.label_unchecked(image)

    def label_reference(self, image: Image) -> Image:
        """The labels by a plain lookup of :attr:`table` per pixel (as ``ColorLUT.label_reference``; slower)."""
        image = check_bgr_image(image)
        return self.table[image[..., 2], image[..., 1], image[..., 0]]

    def cell_labels(self) -> Image:
        """(64, 64, 64) uint8 labels of the 4-level colour cells, indexed [r, g, b] (a fresh array)."""
        return self._labels.cell_labels()

    @property
    def color_boxes(self) -> npt.NDArray[np.uint8]:
        """(6, 2, 3) uint8: per marker the lowest and highest BGR of every colour it may be labelled.

        The white's box holds at every threshold the scene may give, so a box
        changes only when the table or the white's cells are rebuilt (a read-only
        view of the current boxes).
        """
        return self._labels.boxes

    @property
    def table(self) -> Image:
        """The current labels as ColorLUT's full (256, 256, 256) ``table[r, g, b]`` (built on demand)."""
        return self._labels.full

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
        observed = [(_marker_index(marker), confirmed_pixels(image, where)) for marker, where in confirmed]
        # the chromatic markers' hues depend on their pixels only: all measured at once (numpy's per-call cost
        # would dominate on a few dozen pixels each), then each taken in turn
        chromatic = [(k, pixels) for k, pixels in observed if k != 0 and len(pixels)]
        hues = iter(hue_medians(self.regions, chromatic))
        learnt = self._learnt
        for k, pixels in observed:
            if not len(pixels):
                continue
            if k == 0:
                learnt.learn_white(*white_reading(pixels), self.white_rate, self._calls, self.white.sat_max_learnt)
            elif not learnt.learn_hue(k, next(hues), self.rate):
                continue
            learnt.seen[k] = self._calls
        if self._hues_due():
            self._build()
        else:
            self._relabel_white()

    def drifted(self) -> list[str]:
        """Names of the markers whose last observed colour (within ``DRIFT_MEMORY`` adapt calls) left its region."""
        learnt, out = self._learnt, []
        for k, name in enumerate(MARKER_NAMES):
            if self._calls - learnt.seen[k] > DRIFT_MEMORY:
                continue
            obs = learnt.observed[k]
            if k == 0:
                outside = obs[2] > self._white_sat_max()
            else:
                region = self.regions[k - 1]
                outside = (
                    abs(float(wrap_deg(obs[0] - learnt.hue_offset[k]))) > region.half_width or obs[1] < region.sat_min
                )
            if outside:
                out.append(name)
        return out

    def __repr__(self) -> str:
        offsets = {n: round(float(o), 2) for n, o in zip(MARKER_NAMES[1:], self.hue_offset[1:], strict=True)}
        return (
            f"ChromaModel(hue offsets [deg] {offsets}, white tint {np.round(self.tint, 3).tolist()}, "
            f"white threshold {self.white_threshold})"
        )


def _marker_index(marker: int | str) -> int:
    """The index 0..5 of a marker given by index or name; InputError otherwise."""
    if isinstance(marker, str):
        if marker not in MARKER_NAMES:
            raise InputError(f"unknown marker {marker!r}; expected one of {', '.join(MARKER_NAMES)}")
        return MARKER_NAMES.index(marker)
    if isinstance(marker, bool) or not isinstance(marker, (int, np.integer)) or not 0 <= marker < len(MARKER_NAMES):
        raise InputError(f"marker must be an index 0..{len(MARKER_NAMES) - 1} or a name, got {marker!r}")
    return int(marker)
