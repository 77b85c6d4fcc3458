"""Marker candidates: every blob of each marker colour in one camera, measured and gated by the marker's size.

Where :class:`~handpin.vision.markers.MarkerDetector` keeps the largest blob of a colour, a
:class:`CandidateDetector` keeps several (:class:`Candidate`, the most marker-like first) and leaves the choice
to the stereo assignment. A :class:`~handpin.vision.marker_gate.MarkerGate` rejects what cannot be the physical marker
at any working distance (:mod:`handpin.vision.marker_gate`). Static clutter is learnt as background
(:mod:`handpin.vision.background`). The reasoning is in ``docs/vision.md``.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, Callable, Optional

import cv2
import numpy as np

from handpin.exceptions import InputError
from handpin.model import MARKER_NAMES
from handpin.vision.background import BackgroundMemory, Region
from handpin.vision.blobs import check_count, component_mask, cut_to_pixels, label_mask, label_type, unlike_marker
from handpin.vision.candidate import CameraCandidates, Candidate, chosen_index
from handpin.vision.colors import ColorDistance, ColorModel, check_colors
from handpin.vision.lut import check_bgr_image
from handpin.vision.marker_gate import MIN_SEARCH_DIAMETER, MarkerGate
from handpin.vision.markers import REFRESH_EVERY, FrameSearch
from handpin.vision.merged import expected_diameters, gated_candidate, merged_or_whole
from handpin.vision.sampled import CoarseSearch, refined, scaled
from handpin.vision.sampled_image import AnyImage, SampledImage, as_array
from handpin.vision.search_window import grow_window
from handpin.vision.white import brighter_than_surroundings, compact_blobs

if TYPE_CHECKING:
    from handpin.types import FloatArray, Image

Box = tuple[int, int, int, int]  # (x, y, w, h) [px]
Bounds = Callable[[int], Optional[Region]]  # marker index -> (x0, y0, x1, y1) [px] its pair lies in; None = anywhere

__all__ = ["MAX_PER_MARKER", "CandidateDetector"]

MAX_PER_MARKER = 4  # candidates kept per marker colour (twice that while no marker's size is known)
NOISE_AREA = 4  # [px] smaller blobs are noise: not even reported as rejected
MAX_TOO_SMALL = 8  # "too small" blobs reported per colour (the largest), for diagnostics
_LABEL_WHOLE_FROM = 2  # markers without a prediction from which the whole frame is labelled at once
_COARSE_MOST = 3 * MAX_PER_MARKER  # blobs per colour of the coarse whole-frame search looked at in windows
# The white's surroundings are judged over a square as wide as the markers' blobs (max of w, h) plus this [px]:
# the opening by it erases a disc up to 1.41 times as wide (one whose inscribed square it exceeds); while no
# marker's size is known, the largest bead the nominal size allows at the near end of the working range.
WHITE_KERNEL_PX, LARGEST_BEAD = 2.0, 1.6


class CandidateDetector:
    """Per-camera detection of every marker-like blob of each colour.

    One per camera, fed its frames in order. A marker with a prediction is looked for in a window around it
    (grown until no blob touches its edge); one with none, or none accepted there, in the whole frame (an HD
    camera's read coarser, each blob then in a window), also every ``refresh_every`` frames (0 = never; give the
    second camera ``refresh_offset=refresh_every // 2``). :meth:`confirm` after each frame tells which
    candidates the tracker used; the background memory learns the others that stay put.

    Args:
        colors: the colour model that labels the pixels (:class:`~handpin.vision.lut.ColorLUT` or
            :class:`~handpin.vision.chroma.ChromaModel`).
        gate: what a marker looks like in this camera.
        max_per_marker: accepted candidates kept per marker, nearest the markers' known size first (else largest,
            and twice as many: :func:`_kept_per_marker`).
        background: learn static clutter as background.
        refresh_every: frames between whole-frame detections; 0 = never.
        refresh_offset: frames by which this camera's refreshes are shifted.
        margin: how far [px of the sampled image] a window reaches beyond the predicted blob; None = the
            gate's ``window_margin`` (``WINDOW_ANGLE`` seen from the camera).
        step: look at every step-th pixel of each row and column; None = the gate's ``sampling_step`` (1 for a
            VGA camera). Candidates are found at that step and their centroids then measured at full resolution.
    """

    def __init__(
        self,
        colors: ColorModel,
        gate: MarkerGate,
        *,
        max_per_marker: int = MAX_PER_MARKER,
        background: bool = True,
        refresh_every: int = REFRESH_EVERY,
        refresh_offset: int = 0,
        margin: int | None = None,
        step: int | None = None,
    ) -> None:
        check_colors(colors)
        if not isinstance(gate, MarkerGate):
            raise InputError(f"gate must be a MarkerGate, got {type(gate).__name__}")
        self.colors, self.gate = colors, gate
        # every step-th pixel: the work per marker does not grow with the camera's resolution; all the state below
        # (windows, sizes, background) is in sampled pixels, what detect() returns in the image's own
        self.step = gate.sampling_step if step is None else check_count("step", step, 1)
        self._gate = gate.sampled(self.step)
        # the whole-frame search reads the image coarser still: the far marker as wide as to a VGA camera
        self._coarse_step = max(self.step, int(gate.diameter_px(gate.working_range[1]) // MIN_SEARCH_DIAMETER))
        self._coarse_gate = gate.sampled(self._coarse_step)
        self._min_area, self._max_area = self._gate.min_area, self._gate.max_area
        self._near_px = self._gate.diameter_px(gate.working_range[0])  # window size of a marker of unknown size
        self.max_per_marker = check_count("max_per_marker", max_per_marker, 1)
        self.refresh_every = check_count("refresh_every", refresh_every, 0)
        self.refresh_offset = check_count("refresh_offset", refresh_offset, 0)
        self.margin = self._gate.window_margin if margin is None else check_count("margin", margin, 1)
        self._pad = self.margin + int(math.ceil(self._near_px))  # [px] beyond the bounds: a blob a window would reach
        self.background: BackgroundMemory | None = BackgroundMemory(len(MARKER_NAMES)) if background else None
        self._shape: tuple[int, ...] | None = None
        self._frame = -1
        n = len(MARKER_NAMES)
        self.searched = np.zeros(n, bool)  # markers searched for in the whole frame by the last call
        self.last: CameraCandidates = CameraCandidates.empty()  # what the last call returned
        self._observed: list[list[Candidate]] = [[] for _ in range(n)]  # not background: accepted + too many
        self._regions: list[list[Region]] = [[] for _ in range(n)]  # searched rectangles per marker
        self._size = [0] * n  # [px] the chosen blob's size (max of w, h), 0 = unknown
        self._area = [0] * n  # [px] the chosen blob's area, 0 = unknown
        self._bounds: Bounds | None = None  # this frame's: where each marker's pair may be
        self._unbounded = [0] * n  # per colour: whole-frame searches left that skip its box test (FrameSearch)
        # this frame's: each marker's expected diameter [px] (NaN = unknown) and predicted centroid [px]
        self._expected: tuple[list[float], FloatArray] = ([math.nan] * n, np.full((n, 2), np.nan))

    def reset(self) -> None:
        """Forget the markers' sizes and the background: the next frame starts afresh."""
        self._size = [0] * len(MARKER_NAMES)
        self._area = [0] * len(MARKER_NAMES)
        self.last = CameraCandidates.empty()
        self._observed = [[] for _ in MARKER_NAMES]
        if self.background is not None:
            self.background.reset()

    # -- detection ----------------------------------------------------------------------

    def detect(
        self,
        image: Image,
        predicted_uv: FloatArray | None = None,
        bounds: Bounds | None = None,
        expected_px: FloatArray | None = None,
    ) -> CameraCandidates:
        """The candidates of this camera's next frame.

        Args:
            image: (H, W, 3) uint8 BGR.
            predicted_uv: (6, 2) [px] where each marker is expected, NaN rows = no idea.
            bounds: marker index -> the rectangle (x0, y0, x1, y1) [px] outside which no blob can become that
                marker (the assignment's gate), or None = anywhere: a marker its window missed is searched for
                there instead of in the whole frame. None = anywhere for every marker.
            expected_px: (6,) [px] each marker's expected apparent diameter (NaN = unknown), or None: a blob
                larger than that marker can be is measured on the marker-sized disc inside it, where it has one
                (:func:`~handpin.vision.merged.marker_core`; at full resolution only, ``step`` 1).
        """
        image = check_bgr_image(image)
        n = len(MARKER_NAMES)
        if predicted_uv is None:
            predicted = np.full((n, 2), np.nan)
        else:
            predicted = np.asarray(predicted_uv, dtype=np.float64)
            if predicted.shape != (n, 2):
                raise InputError(f"predicted_uv must be ({n}, 2) pixels or None, got shape {predicted.shape}")
        s = self.step
        self._bounds = bounds
        self._expected = (expected_diameters(expected_px, n) if s == 1 else [math.nan] * n, predicted)
        if s == 1:
            return self._detect(image, predicted)
        sampled = self._detect(SampledImage(image, s), predicted / s)  # only what is labelled is read
        kernel = self._white_kernel() * s
        rejected = [scaled(c, s) for c in sampled.rejected]
        accepted = []
        for ok in sampled.accepted:  # the area at full resolution has the last word (samples quantise it)
            full = [refined(self.colors, image, c, s, kernel) for c in ok]
            rejected.extend(_with_reason(c, why) for c in full if (why := _area_reason(self.gate, c.area)))
            accepted.append(tuple(c for c in full if not _area_reason(self.gate, c.area)))
        self.last = CameraCandidates(tuple(accepted), tuple(rejected))
        return self.last

    def _detect(self, image: AnyImage, predicted: FloatArray) -> CameraCandidates:
        """:meth:`detect` of an image at the detector's own sampling (``predicted`` in its pixels)."""
        n = len(MARKER_NAMES)
        if image.shape != self._shape:
            self._shape = image.shape
            self.reset()
        self._frame += 1
        height, width = image.shape[:2]
        whole: Region = (0, 0, width, height)
        accepted: list[tuple[Candidate, ...]] = []
        rejected: list[Candidate] = []
        self.searched = np.zeros(n, bool)
        refresh = bool(self.refresh_every) and (self._frame + self.refresh_offset) % self.refresh_every == 0
        rows = predicted.tolist()
        unknown = sum(not (math.isfinite(u) and math.isfinite(v)) for u, v in rows)
        # several colours to search for everywhere: labelling the frame once beats a colour box test each
        coarse = self._coarse_step > self.step
        whole_labels = (refresh or unknown >= _LABEL_WHOLE_FROM) and not coarse
        labels = self.colors.label_unchecked(as_array(image)) if whole_labels else None
        search: FrameSearch | None = None
        places: CoarseSearch | None = None
        cap = _kept_per_marker(self.max_per_marker, self._area)
        for k, (u, v) in enumerate(rows):
            found: tuple[list[Candidate], list[Candidate]] | None = None
            if not refresh and math.isfinite(u) and math.isfinite(v):
                found = self._window(image, k, u, v, labels)
                if found is not None and not found[0]:
                    found = None  # nothing accepted near the prediction: the marker may be anywhere
            rect = None if refresh or found is not None else _widened(self._bounds, k, self.step, self._pad)
            if rect is not None and 2 * (rect[2] - rect[0]) * (rect[3] - rect[1]) <= width * height:
                found = self._window(image, k, 0.0, 0.0, labels, rect=rect)  # the assignment's gate bounds it
            if found is None:
                self.searched[k] = True
                self._regions[k] = [whole]
                if coarse:
                    places = places or CoarseSearch(self.colors, image, self._coarse_step)
                    kernel = self._white_kernel() * self.step / self._coarse_step
                    spots = places.places(k, self._coarse_gate, _COARSE_MOST, kernel, rect)
                    found = _around(functools.partial(self._window, image, k), spots, _median_known(self._area))
                    self._regions[k] = [whole]
                elif labels is not None:
                    found = self._blobs(image, labels, k, 0, 0)
                else:
                    search = search or FrameSearch(self.colors, as_array(image), NOISE_AREA, self._unbounded)
                    region = search.region(k + 1)
                    found = ([], []) if region is None else self._blobs(image, region[0], k, region[1], region[2])
            ok, bad = found
            self._observed[k] = ok
            accepted.append(tuple(ok[:cap]))
            rejected.extend(bad)
            rejected.extend(_with_reason(c, "too many") for c in ok[cap:])
        self.last = CameraCandidates(tuple(accepted), tuple(rejected))
        return self.last

    def _window(
        self,
        image: AnyImage,
        k: int,
        u: float,
        v: float,
        frame_labels: Image | None = None,
        pad: int | None = None,
        rect: Region | None = None,
    ) -> tuple[list[Candidate], list[Candidate]] | None:
        """Candidates of marker k in a window around ``(u, v)`` [px], or None if the window keeps growing.

        ``frame_labels``: the whole frame's labels if this frame has them, else None (the window is labelled).
        ``pad``: the window's half width [px] (a blob the coarse search found); None = the margin beyond the marker.
        ``rect``: (x0, y0, x1, y1) [px]: this window instead of one around ``(u, v)``.
        """
        height, width = image.shape[:2]
        if rect is None:
            size = self._size[k] or self._near_px
            pad = self.margin + int(math.ceil(size / 2)) if pad is None else pad
            cx, cy = int(round(u)), int(round(v))
            rect = (cx - pad, cy - pad, cx + pad + 1, cy + pad + 1)

        def blobs(x0: int, y0: int, x1: int, y1: int) -> tuple[list[Candidate], list[Candidate]]:
            window = image[y0:y1, x0:x1]
            labels = self.colors.label_unchecked(window) if frame_labels is None else frame_labels[y0:y1, x0:x1]
            return self._blobs(image, labels, k, x0, y0)

        grown = grow_window(rect, (width, height), blobs, self._max_area, self.margin)
        if grown is None:
            return None
        ok, bad, region = grown
        if region[0] < region[2] and region[1] < region[3]:
            self._regions[k] = [region]
        return ok, bad

    def _blobs(
        self, image: AnyImage, labels: Image, k: int, dx: int, dy: int
    ) -> tuple[list[Candidate], list[Candidate]]:
        """(accepted, rejected) blobs of marker k in a label image cut at ``(dx, dy)`` [px] from ``image``.

        Accepted ones are sorted the most marker-like first (:func:`_best_first`); beyond
        :func:`_kept_per_marker` of them they are not measured (NaN measures), and :meth:`detect` marks them "too many".
        """
        cut = cut_to_pixels(label_mask(labels, k + 1), dx, dy, NOISE_AREA)
        if cut is not None and k == 0:  # the white: brighter than its own surroundings (vision/white.py)
            brighter = brighter_than_surroundings(image, *cut, self._white_kernel())
            cut = cut_to_pixels(compact_blobs(brighter), cut[1], cut[2], NOISE_AREA)
        if cut is None:
            return [], []
        mask, dx, dy = cut
        count, components, stats, centroids = cv2.connectedComponentsWithStats(
            mask, connectivity=8, ltype=label_type(mask)
        )
        rows = stats.tolist()
        centers = centroids.tolist()
        order = _best_first(rows, count, _median_known(self._area))
        min_area, max_area, memory = self._min_area, self._max_area, self.background
        limit = _kept_per_marker(self.max_per_marker, self._area)
        ok: list[Candidate] = []
        bad: list[Candidate] = []
        small = 0
        nan = math.nan
        for i in order:
            x, y, w, h, area = rows[i]
            if area < NOISE_AREA:
                continue
            uv = (centers[i][0] + dx, centers[i][1] + dy)
            box = (x + dx, y + dy, w, h)
            if area < min_area:
                small += 1
                if small <= MAX_TOO_SMALL:
                    bad.append(Candidate(k, uv, area, box, nan, nan, nan, "too small"))
                continue
            if area > max_area:
                bad.append(Candidate(k, uv, area, box, nan, nan, nan, "too large"))
                continue
            if memory is not None and memory.is_background(k, uv[0], uv[1], area):
                bad.append(Candidate(k, uv, area, box, nan, nan, nan, "background"))
                continue
            if len(ok) >= limit:  # surplus: not measured, but the background memory sees it
                ok.append(Candidate(k, uv, area, box, nan, nan, nan))
                continue
            blob: Image = mask if count == 2 else component_mask(components[y : y + h, x : x + w], i)
            judge = functools.partial(gated_candidate, self._gate, self.colors, self._color_distance, image, k)
            cand = merged_or_whole(judge, self._expected[0][k], self._expected[1][k], (blob, uv, area, box))
            (ok if cand.reason is None else bad).append(cand)
        return ok, bad

    def _white_kernel(self) -> float:
        """[px] the side of a square wider than the white marker can look: from the markers' known sizes."""
        return (_known_size(self._size, 0) or LARGEST_BEAD * self._near_px) + WHITE_KERNEL_PX

    @functools.cached_property
    def _color_distance(self) -> ColorDistance:
        return ColorDistance(self.colors)

    # -- feedback -----------------------------------------------------------------------

    def confirm(self, chosen_uv: FloatArray, learning: bool) -> None:
        """After assignment: the (6, 2) centroids [px] the tracker used (NaN = none) for the last frame.

        Candidates not chosen that stay put for ``LEARN_FRAMES`` frames with
        ``learning`` True become background; a chosen candidate never does.
        """
        n = len(MARKER_NAMES)
        chosen_uv = np.asarray(chosen_uv, dtype=np.float64)
        if chosen_uv.shape != (n, 2):
            raise InputError(f"chosen_uv must be ({n}, 2) pixels, got shape {chosen_uv.shape}")
        chosen_uv = chosen_uv / self.step
        for k in range(n):
            observed = self._observed[k]
            chosen = chosen_index(observed, chosen_uv[k])
            if chosen is not None:
                _, _, w, h = observed[chosen].box
                self._size[k], self._area[k] = max(w, h), observed[chosen].area
            if self.background is not None:
                self.background.update(
                    k, [(c.uv[0], c.uv[1], c.area) for c in observed], chosen, self._regions[k], bool(learning)
                )


def _widened(bounds: Bounds | None, k: int, step: int, pad: int) -> Region | None:
    """Marker k's search rectangle [px of the image sampled at ``step``] from the bounds, widened by ``pad``.

    None = the whole frame. Past half the frame, the whole-frame search (which bounds a colour by its box first)
    reads less.
    """
    rect = None if bounds is None else bounds(k)
    if rect is None:
        return None
    s = step
    return rect[0] // s - pad, rect[1] // s - pad, -(-rect[2] // s) + pad, -(-rect[3] // s) + pad


def _area_reason(gate: MarkerGate, area: int) -> str | None:
    """Why a blob of this area [px] cannot be a marker by ``gate``, or None."""
    return "too small" if area < gate.min_area else "too large" if area > gate.max_area else None


def _best_first(rows: list[list[int]], count: int, expected: float) -> list[int] | range:
    """The components 1..count-1 of ``rows`` (connected components' stats) best first: most marker-like.

    All beads are one size: a blob far larger or smaller in area than the markers' median lately
    (``expected``, 0 = none: largest first), or whose box is not a disc's (aspect 1, a quarter of it
    empty), is less likely one (a photo may hold dozens of blobs of the colour). Measured on the
    components' stats, at no cost.
    """
    if count <= 2:
        return range(1, count)
    return sorted(range(1, count), key=lambda i: unlike_marker(rows[i][2], rows[i][3], rows[i][4], expected))


def _known_size(sizes: list[int], k: int) -> float:
    """[px] marker k's last chosen blob's size (max of w, h), else the median of the other markers'; 0 = none."""
    return float(sizes[k]) if sizes[k] else _median_known(sizes)


def _kept_per_marker(max_per_marker: int, areas: list[int]) -> int:
    """Candidates kept per marker: ``max_per_marker``, twice that while no marker's size (``areas``) is known.

    Before any size is known they are kept largest first, and a room's largest blobs of a colour may all
    be wall objects larger than the beads (the hand-like group then picks the markers among more).
    """
    return max_per_marker if _median_known(areas) else 2 * max_per_marker


def _median_known(values: list[int]) -> float:
    """The median of the non-zero values (the upper one of an even count); 0 = none."""
    known = sorted(v for v in values if v)
    return float(known[len(known) // 2]) if known else 0.0


def _around(
    window: Callable[..., tuple[list[Candidate], list[Candidate]] | None],
    places: list[tuple[float, float, int]],
    expected: float,
) -> tuple[list[Candidate], list[Candidate]]:
    """A marker's candidates in ``window`` s around the coarse search's blobs of its colour, most marker-like first."""
    ok: dict[tuple[float, float], Candidate] = {}
    bad: dict[tuple[float, float], Candidate] = {}
    boxes: list[tuple[int, int, int, int]] = []
    for u, v, pad in places:
        if any(x <= u < x + w and y <= v < y + h for x, y, w, h in boxes):
            continue  # a blob a window already measured whole (it touched no window edge): the same blob again
        found = window(u, v, pad=pad)
        if found is not None:
            ok.update((c.uv, c) for c in found[0])
            bad.update((c.uv, c) for c in found[1])
            boxes.extend(c.box for c in found[0] + found[1])
    return sorted(ok.values(), key=lambda c: unlike_marker(c.box[2], c.box[3], c.area, expected)), list(bad.values())


def _with_reason(c: Candidate, reason: str) -> Candidate:
    """``c`` with another reason: ``dataclasses.replace(c, reason=reason)`` at a fraction of its cost."""
    return Candidate(
        c.marker, c.uv, c.area, c.box, c.fill, c.elongation, c.color_distance, reason, c.solidity, c.holes, c.core
    )
