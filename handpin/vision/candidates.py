"""Marker candidates: every blob of each marker colour in one camera, measured and gated by the marker's size.

Where :class:`~handpin.vision.markers.MarkerDetector` keeps the largest blob of a colour, a
:class:`CandidateDetector` keeps several (:class:`Candidate`, the most marker-like first) and leaves the choice
to the stereo assignment. A :class:`~handpin.vision.marker_gate.MarkerGate` rejects what cannot be the physical marker
at any working distance (:mod:`handpin.vision.marker_gate`). Static clutter is learnt as background
(:mod:`handpin.vision.background`). The reasoning is in ``docs/vision.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from handpin.exceptions import InputError
from handpin.model import MARKER_NAMES
from handpin.vision.background import BackgroundMemory, Region
from handpin.vision.blobs import check_count, label_mask
from handpin.vision.colors import ColorDistance, ColorModel, check_colors
from handpin.vision.lut import check_bgr_image
from handpin.vision.marker_gate import MarkerGate, blob_shape, muted
from handpin.vision.markers import REFRESH_EVERY, FrameSearch
from handpin.vision.sampled import AnyImage, SampledImage, as_array, refined, scaled
from handpin.vision.white import brighter_than_surroundings

if TYPE_CHECKING:
    from cv2.typing import MatLike

    from handpin.types import FloatArray, Image

__all__ = ["MAX_PER_MARKER", "Candidate", "CameraCandidates", "CandidateDetector"]

MAX_PER_MARKER = 4  # candidates kept per marker colour
NOISE_AREA = 4  # [px] smaller blobs are noise: not even reported as rejected
MAX_TOO_SMALL = 8  # "too small" blobs reported per colour (the largest), for diagnostics
_MAX_GROWTH = 6  # window enlargements before the colour is searched for in the whole frame
_LABEL_WHOLE_FROM = 2  # markers without a prediction from which the whole frame is labelled at once
# The white's surroundings are judged over a square as wide as the markers' blobs (max of w, h) plus this [px]:
# the opening by it erases a disc up to 1.41 times as wide (one whose inscribed square it exceeds); while no
# marker's size is known, the largest bead the nominal size allows at the near end of the working range.
WHITE_KERNEL_PX, LARGEST_BEAD = 2.0, 1.6
_DISC = math.pi / 4.0  # a disc's share of its bounding box


@dataclass(frozen=True)
class Candidate:
    """One blob of a marker colour in one image.

    Attributes:
        marker: 0..5, ``MARKER_NAMES`` order.
        uv: centroid (x, y) [px].
        area: pixels of the blob.
        box: bounding box (x, y, w, h) [px].
        fill: area / area of the minimum enclosing circle (1 = a full disc); NaN = not measured.
        elongation: major / minor axis of the blob's second moments (>= 1); NaN = not measured.
        color_distance: Mahalanobis distance of the blob's mean colour to the colours the table gives the
            marker (0 = their mean); NaN = not measured.
        reason: None = accepted; else why rejected: "too large", "too small", "elongated", "hollow",
            "background", "too many" (beyond ``max_per_marker``), "muted" (a coloured marker's blob whose mean
            colour, the camera's balance divided out, is less saturated than its colour's floor).
        solidity: area / convex hull area (1 = convex); NaN = not measured.
        holes: fraction of the area inside the blob's outline that is not the blob (0 = no hole); NaN = not
            measured.
    """

    marker: int
    uv: tuple[float, float]
    area: int
    box: tuple[int, int, int, int]
    fill: float
    elongation: float
    color_distance: float
    reason: str | None = None
    solidity: float = math.nan
    holes: float = math.nan

    @property
    def name(self) -> str:
        """The marker's name."""
        return MARKER_NAMES[self.marker]


@dataclass(frozen=True)
class CameraCandidates:
    """The candidates of one image.

    Attributes:
        accepted: 6 tuples, one per marker, the most marker-like first, at most ``max_per_marker`` each.
        rejected: every other blob of at least ``NOISE_AREA`` pixels, with ``reason`` set.
    """

    accepted: tuple[tuple[Candidate, ...], ...]
    rejected: tuple[Candidate, ...]

    def uv(self, marker: int) -> FloatArray:
        """(n, 2) float64 accepted centroids [px] of that marker, best first."""
        return np.array([c.uv for c in self.accepted[marker]], dtype=np.float64).reshape(-1, 2)

    @classmethod
    def empty(cls) -> CameraCandidates:
        """No candidate at all."""
        return cls(tuple(() for _ in MARKER_NAMES), ())


class CandidateDetector:
    """Per-camera detection of every marker-like blob of each colour.

    Keep one per camera and feed it that camera's frames in order. Each marker
    with a predicted position is looked for in a window around it (windows
    grow until no blob touches their edge, so a blob found in a window is
    whole); a marker with no prediction, or none accepted in its window, is
    searched for in the whole frame, labelling only the rectangle its colour
    box allows. Every ``refresh_every`` frames (0 = never) the whole frame is
    labelled, so static clutter is seen and a marker that jumped is found; give
    the second camera ``refresh_offset=refresh_every // 2``. After each frame,
    :meth:`confirm` tells which candidates the tracker used, and the
    background memory learns the others that stay put.

    Args:
        colors: the colour model that labels the pixels (:class:`~handpin.vision.lut.ColorLUT` or
            :class:`~handpin.vision.chroma.ChromaModel`).
        gate: what a marker looks like in this camera.
        max_per_marker: accepted candidates kept per marker, nearest the markers' known size first (else largest).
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
        self._min_area, self._max_area = self._gate.min_area, self._gate.max_area
        self._near_px = self._gate.diameter_px(gate.working_range[0])  # window size of a marker of unknown size
        self.max_per_marker = check_count("max_per_marker", max_per_marker, 1)
        self.refresh_every = check_count("refresh_every", refresh_every, 0)
        self.refresh_offset = check_count("refresh_offset", refresh_offset, 0)
        self.margin = self._gate.window_margin if margin is None else check_count("margin", margin, 1)
        self.background: BackgroundMemory | None = BackgroundMemory(len(MARKER_NAMES)) if background else None
        self._colors: ColorDistance | None = None
        self._shape: tuple[int, ...] | None = None
        self._frame = -1
        n = len(MARKER_NAMES)
        self.searched = np.zeros(n, bool)  # markers searched for in the whole frame by the last call
        self.last: CameraCandidates = CameraCandidates.empty()  # what the last call returned
        self._observed: list[list[Candidate]] = [[] for _ in range(n)]  # not background: accepted + too many
        self._regions: list[list[Region]] = [[] for _ in range(n)]  # searched rectangles per marker
        self._size = [0] * n  # [px] the chosen blob's size (max of w, h), 0 = unknown
        self._area = [0] * n  # [px] the chosen blob's area, 0 = unknown

    def reset(self) -> None:
        """Forget the markers' sizes and the background: the next frame starts afresh."""
        self._size = [0] * len(MARKER_NAMES)
        self._area = [0] * len(MARKER_NAMES)
        self.last = CameraCandidates.empty()
        self._observed = [[] for _ in MARKER_NAMES]
        if self.background is not None:
            self.background.reset()

    # -- detection ----------------------------------------------------------------------

    def detect(self, image: Image, predicted_uv: FloatArray | None = None) -> CameraCandidates:
        """The candidates of this camera's next frame.

        Args:
            image: (H, W, 3) uint8 BGR.
            predicted_uv: (6, 2) [px] where each marker is expected, NaN rows = no idea.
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
        if s == 1:
            return self._detect(image, predicted)
        sampled = self._detect(SampledImage(image, s), predicted / s)  # only what is labelled is read
        kernel = self._white_kernel() * s
        self.last = CameraCandidates(
            tuple(tuple(refined(self.colors, image, c, s, kernel) for c in ok) for ok in sampled.accepted),
            tuple(scaled(c, s) for c in sampled.rejected),
        )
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
        labels = self.colors.label_unchecked(as_array(image)) if refresh or unknown >= _LABEL_WHOLE_FROM else None
        search: FrameSearch | None = None
        for k, (u, v) in enumerate(rows):
            found: tuple[list[Candidate], list[Candidate]] | None = None
            if not refresh and math.isfinite(u) and math.isfinite(v):
                found = self._window(image, k, u, v, labels)
                if found is not None and not found[0]:
                    found = None  # nothing accepted near the prediction: the marker may be anywhere
            if found is None:
                self.searched[k] = True
                self._regions[k] = [whole]
                if labels is not None:
                    found = self._blobs(image, labels, k, 0, 0)
                else:
                    search = search or FrameSearch(self.colors, as_array(image), NOISE_AREA)
                    region = search.region(k + 1)
                    found = ([], []) if region is None else self._blobs(image, region[0], k, region[1], region[2])
            ok, bad = found
            self._observed[k] = ok
            accepted.append(tuple(ok[: self.max_per_marker]))
            rejected.extend(bad)
            rejected.extend(_with_reason(c, "too many") for c in ok[self.max_per_marker :])
        self.last = CameraCandidates(tuple(accepted), tuple(rejected))
        return self.last

    def _window(
        self, image: AnyImage, k: int, u: float, v: float, frame_labels: Image | None
    ) -> tuple[list[Candidate], list[Candidate]] | None:
        """Candidates of marker k in a window around ``(u, v)`` [px], or None if the window keeps growing.

        ``frame_labels``: the whole frame's labels if this frame has them, else None (the window is labelled).
        """
        height, width = image.shape[:2]
        size = self._size[k] or self._near_px
        pad = self.margin + int(math.ceil(size / 2))
        cx, cy = int(round(u)), int(round(v))
        x0, y0, x1, y1 = cx - pad, cy - pad, cx + pad + 1, cy + pad + 1
        for _ in range(_MAX_GROWTH):
            x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
            if x0 >= x1 or y0 >= y1:
                return [], []
            labels = (
                self.colors.label_unchecked(image[y0:y1, x0:x1]) if frame_labels is None else frame_labels[y0:y1, x0:x1]
            )
            ok, bad = self._blobs(image, labels, k, x0, y0)
            clipped = [
                c.box
                for c in ok + bad
                if (c.box[0] == x0 and x0 > 0)
                or (c.box[1] == y0 and y0 > 0)
                or (c.box[0] + c.box[2] == x1 and x1 < width)
                or (c.box[1] + c.box[3] == y1 and y1 < height)
            ]
            if not clipped:
                self._regions[k] = [(x0, y0, x1, y1)]
                return ok, bad
            for bx, by, bw, bh in clipped:  # grow the window around each blob that touches its edge
                grow = self.margin + max(bw, bh) // 2
                x0, y0 = min(x0, bx - grow), min(y0, by - grow)
                x1, y1 = max(x1, bx + bw + grow), max(y1, by + bh + grow)
        return None

    def _blobs(
        self, image: AnyImage, labels: Image, k: int, dx: int, dy: int
    ) -> tuple[list[Candidate], list[Candidate]]:
        """(accepted, rejected) blobs of marker k in a label image cut at ``(dx, dy)`` [px] from ``image``.

        Accepted ones are sorted the most marker-like first (:meth:`_order`); beyond ``max_per_marker`` they
        are not measured (NaN measures), and :meth:`detect` marks them "too many".
        """
        cut = _cut(label_mask(labels, k + 1), dx, dy)
        if cut is not None and k == 0:  # the white: brighter than its own surroundings (vision/white.py)
            cut = _cut(brighter_than_surroundings(image, *cut, self._white_kernel()), cut[1], cut[2])
        if cut is None:
            return [], []
        mask, dx, dy = cut
        bh, bw = mask.shape
        ltype = cv2.CV_16U if ((bh + 1) // 2) * ((bw + 1) // 2) < 65535 else cv2.CV_32S
        count, components, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=ltype)
        rows = stats.tolist()
        centers = centroids.tolist()
        order = self._order(k, rows, count)
        min_area, max_area, memory, limit = self._min_area, self._max_area, self.background, self.max_per_marker
        colors = self._color_model()
        gate_reason = self._gate.reason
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
            blob: Image = mask if count == 2 else _component_mask(components[y : y + h, x : x + w], i)
            fill, elongation, solidity, holes = blob_shape(blob, area)
            bgr = cv2.mean(image[box[1] : box[1] + h, box[0] : box[0] + w], mask=blob)
            distance = colors.distance(k, bgr[0], bgr[1], bgr[2])
            why = gate_reason(area, fill, elongation, solidity, holes) or muted(
                k, bgr, getattr(self.colors, "scene_tint", None)
            )
            cand = Candidate(k, uv, area, box, fill, elongation, distance, why, solidity, holes)
            (ok if why is None else bad).append(cand)
        return ok, bad

    def _order(self, k: int, rows: list[list[int]], count: int) -> list[int] | range:
        """The components 1..count-1 best first: most like the markers seen lately, else largest first.

        All beads are one size: a blob far larger or smaller in area than the markers' median lately, or
        whose box is not a disc's (aspect 1, a quarter of it empty), is less likely one (a photo may hold
        dozens of blobs of the colour). Measured on the components' stats, at no cost.
        """
        if count <= 2:
            return range(1, count)
        known = sorted(area for area in self._area if area)
        if not known:
            return sorted(range(1, count), key=lambda i: -rows[i][4])
        expected = float(known[len(known) // 2])

        def unlike(i: int) -> float:
            _, _, w, h, area = rows[i]
            return abs(math.log(max(area, 1) / expected)) + abs(math.log(w / h)) + abs(math.log(area / (_DISC * w * h)))

        return sorted(range(1, count), key=unlike)

    def _known_size(self, k: int) -> float:
        """[px] marker k's last chosen blob's size (max of w, h), else the median of the other markers'; 0 = none."""
        if self._size[k]:
            return float(self._size[k])
        known = sorted(size for size in self._size if size)
        return float(known[len(known) // 2]) if known else 0.0

    def _white_kernel(self) -> float:
        """[px] the side of a square wider than the white marker can look: from the markers' known sizes."""
        return (self._known_size(0) or LARGEST_BEAD * self._near_px) + WHITE_KERNEL_PX

    def _color_model(self) -> ColorDistance:
        if self._colors is None:
            self._colors = ColorDistance(self.colors)
        return self._colors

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
            chosen = _chosen_index(observed, chosen_uv[k])
            if chosen is not None:
                _, _, w, h = observed[chosen].box
                self._size[k], self._area[k] = max(w, h), observed[chosen].area
            if self.background is not None:
                self.background.update(
                    k, [(c.uv[0], c.uv[1], c.area) for c in observed], chosen, self._regions[k], bool(learning)
                )


def _cut(mask: Image, dx: int, dy: int) -> tuple[Image, int, int] | None:
    """A 0/255 mask cut at ``(dx, dy)`` cut to its pixels' box, and where that is; None if too few pixels."""
    bx, by, bw, bh = cv2.boundingRect(mask)
    if bw * bh < NOISE_AREA:  # no pixel (an empty box), or too few for a blob that is not noise
        return None
    return mask[by : by + bh, bx : bx + bw], dx + bx, dy + by


def _with_reason(c: Candidate, reason: str) -> Candidate:
    """``c`` with another reason: ``dataclasses.replace(c, reason=reason)`` at a fraction of its cost."""
    return Candidate(c.marker, c.uv, c.area, c.box, c.fill, c.elongation, c.color_distance, reason, c.solidity, c.holes)


def _chosen_index(observed: list[Candidate], uv: FloatArray) -> int | None:
    """The candidate whose box (grown by 2 px) holds ``uv``, nearest centroid first; None if none."""
    if not np.isfinite(uv).all():
        return None
    best, best_d2 = None, math.inf
    u, v = float(uv[0]), float(uv[1])
    for i, c in enumerate(observed):
        x, y, w, h = c.box
        if x - 2 <= u <= x + w + 1 and y - 2 <= v <= y + h + 1:
            d2 = (u - c.uv[0]) ** 2 + (v - c.uv[1]) ** 2
            if d2 < best_d2:
                best, best_d2 = i, d2
    return best


def _component_mask(components: MatLike, index: int) -> Image:
    """0/255 ``uint8`` mask of one component of a connected-components image (or a crop of one)."""
    return cv2.compare(components, index, cv2.CMP_EQ)  # type: ignore[call-overload]  # the stub lacks a scalar src2
