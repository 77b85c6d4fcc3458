"""The markers in both images: colours, candidates, the stereo assignment, partly covered markers.

:class:`StereoMarkerDetector` is the tracker's front end. It owns each
camera's colour model, candidate detector and partly-covered-marker
correction, and (fast detection) what the next frame's search windows come
from: the last two frames' chosen centroids, and with no prediction the
hand-like group found. The paper's pipeline takes the largest blob of each
colour instead. See ``docs/tracking.md`` and ``docs/vision.md``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from handpin.model import MARKER_NAMES
from handpin.stages.blob_depth import BlobDepth, chosen_blobs, paired_depths
from handpin.stages.search_bounds import SearchBounds
from handpin.vision import assignment
from handpin.vision.assignment import AssignmentLimits, assign
from handpin.vision.blobs import Blob, Detection, find_markers
from handpin.vision.candidate import CameraCandidates, Candidate
from handpin.vision.candidate_pairs import SIZE_MARKERS, within_bead_range
from handpin.vision.candidates import CandidateDetector
from handpin.vision.hand_group import place_template
from handpin.vision.marker_gate import MarkerGate
from handpin.vision.markers import REFRESH_EVERY
from handpin.vision.partial import PartialMarkers

if TYPE_CHECKING:
    from collections.abc import Callable

    from handpin.stages.camera_delay import DelayCorrection
    from handpin.stages.config import TrackerConfig
    from handpin.stages.prediction import Prediction
    from handpin.types import BoolArray, FloatArray, Image
    from handpin.vision.assignment import Assignment
    from handpin.vision.colors import Colors
    from handpin.vision.stereo import StereoRig

# The assignment's stereo checks are this much looser than the tracker's: it sees the raw centroids, before a
# partly covered marker's centre is corrected; the corrected pair then meets the tracker's own thresholds.
ASSIGN_SLACK = 2.0
HAND_MIN_MARKERS = 3  # a hand-like group (no prediction) needs this many markers, else no hand is in view
SWAP_FRAMES = 3  # consecutive frames that fit only with the images swapped before saying so
SWAP_MIN_MARKERS = 4  # markers found in both images before the camera order is questioned
MOTION_FRAMES_KEPT = 5  # a marker's image motion is known for this many frames after it was last measured
DIAMETER_FRAMES = 30  # the markers' diameter their blobs show: the median of this many frames' (1 s at 30 fps)


@dataclass
class Sighting:
    """One frame's markers in both images.

    Attributes:
        uv_left, uv_right: (6, 2) centroids [px] to triangulate (partly covered
            markers corrected, or NaN if too little is in view), NaN = not seen.
        chosen_left, chosen_right: (6, 2) the centroids as chosen, before that correction.
        reasons: per marker None = paired, else why not (``handpin.vision.assignment``).
        candidates: both cameras' candidates (fast detection), else None.
        assignment: the stereo assignment (fast detection), else None.
        corrected: per camera, (6,) the markers whose centre was corrected.
        looks_swapped: the markers have fitted only with the images swapped for
            ``SWAP_FRAMES`` frames (checked while not registered).
        depth_range: per camera (6, 2) [m] the depths in that camera each chosen blob's size allows
            (:class:`~handpin.stages.blob_depth.BlobDepth`; NaN = none), None before it was calibrated.
    """

    uv_left: FloatArray
    uv_right: FloatArray
    chosen_left: FloatArray
    chosen_right: FloatArray
    reasons: tuple[str | None, ...]
    candidates: tuple[CameraCandidates, CameraCandidates] | None
    assignment: Assignment | None
    corrected: tuple[BoolArray, BoolArray]
    looks_swapped: bool = False
    depth_range: tuple[FloatArray, FloatArray] | None = None


class StereoMarkerDetector:
    """Both images -> each marker's centroid in each, through the camera's colour model.

    Args:
        rig: the calibrated pair.
        colors: (left, right) colour models, one per camera.
        config: the tracker's configuration (detection, thresholds, working range).
        marker_diameter_m: the marker ball's diameter [m].
        delay: the delay stage that brings the later camera's candidates to the earlier instant.
    """

    def __init__(
        self,
        rig: StereoRig,
        colors: tuple[Colors, Colors],
        config: TrackerConfig,
        marker_diameter_m: float,
        delay: DelayCorrection,
    ) -> None:
        self.rig = rig
        self.colors = colors
        self._pairs = (
            AssignedCandidates(rig, colors, config, marker_diameter_m, delay) if config.fast_detection else None
        )
        self._partial = [PartialMarkers(c) for c in colors] if config.partial_markers else None
        self._delay = delay

    @property
    def uses_prediction(self) -> bool:
        """The detection looks near a :class:`~handpin.stages.prediction.Prediction` (fast detection)."""
        return self._pairs is not None

    def reset(self) -> None:
        """Forget the candidates, the background memory, the windows and the partly covered markers."""
        if self._pairs is not None:
            self._pairs.reset()
        for p in self._partial or ():
            p.reset()

    def detect(
        self,
        left: Image,
        right: Image,
        t_cams: tuple[float, float] | None,
        prediction: Prediction | None,
        registered: bool,
    ) -> Sighting:
        """This frame's :class:`Sighting`; ``prediction`` is needed with fast detection."""
        self.rig.check_image_size(left, "left")
        self.rig.check_image_size(right, "right")
        for colors, image in zip(self.colors, (left, right), strict=True):
            colors.observe(image)  # an adaptive model follows the scene's brightness and balance
        if self._pairs is None:  # the paper: the full table looked up at every pixel
            detections = [
                find_markers(colors.label_reference(image))
                for colors, image in zip(self.colors, (left, right), strict=True)
            ]
            uv_l, uv_r = detections[0].centroids, detections[1].centroids
            reasons = tuple(
                _seen_reason(bool(sl), bool(sr)) for sl, sr in zip(detections[0].seen, detections[1].seen, strict=True)
            )
            sighting = Sighting(uv_l, uv_r, uv_l, uv_r, reasons, None, None, _none_corrected(len(uv_l)))
        else:
            assert prediction is not None
            detections, sighting = self._pairs.find(left, right, t_cams, prediction, registered)
        if self._partial is not None:
            raw = (sighting.uv_left, sighting.uv_right)
            sighting.uv_left = self._partial[0].apply(left, detections[0])
            sighting.uv_right = self._partial[1].apply(right, detections[1])
            sighting.corrected = (self._partial[0].corrected, self._partial[1].corrected)
            self._delay.follow_correction(raw, (sighting.uv_left, sighting.uv_right))
        return sighting

    def confirm(self, learning: bool) -> None:
        """Tell the candidate detectors which blobs were used, and whether the background may learn now."""
        if self._pairs is not None:
            self._pairs.confirm(learning)


class AssignedCandidates:
    """Fast detection: every candidate blob per camera, and the stereo assignment of each marker's pair."""

    def __init__(
        self,
        rig: StereoRig,
        colors: tuple[Colors, Colors],
        config: TrackerConfig,
        marker_diameter_m: float,
        delay: DelayCorrection,
    ) -> None:
        self.rig = rig
        self._config = config
        self._diameter = marker_diameter_m
        self._delay = delay
        # the two cameras refresh their whole-frame search in different frames
        self._detectors = [
            CandidateDetector(
                colors[k],
                MarkerGate.for_camera(rig, camera, marker_diameter_m, config.working_range),
                background=config.background,
                refresh_offset=k * (REFRESH_EVERY // 2),
            )
            for k, camera in enumerate(("left", "right"))
        ]
        self._reset_windows()

    def _reset_windows(self) -> None:
        n = len(MARKER_NAMES)
        self._uv_last = [np.full((n, 2), np.nan) for _ in range(2)]  # chosen centroids of the previous frame
        self._uv_prev = [np.full((n, 2), np.nan) for _ in range(2)]
        self._chosen_uv = [np.full((n, 2), np.nan) for _ in range(2)]  # this frame's chosen centroids, as detected
        self._hint: FloatArray | None = None  # (6, 3) with no prediction: where the hand-like group puts the markers
        self._frame_diameter: float | None = None  # [m] the markers' diameter their blobs showed lately
        self._diameters: deque[float] = deque(maxlen=DIAMETER_FRAMES)  # [m] what the last frames' blobs showed
        self._blob_depth = BlobDepth()  # the depth a blob's size allows, calibrated on the paired markers
        self._moved = [np.full(n, np.nan) for _ in range(2)]  # [px] per camera each marker's last known move
        self._moved_age = [np.zeros(n, np.int64) for _ in range(2)]  # frames since it was measured
        self._swap_streak = 0

    def reset(self) -> None:
        """Forget the candidates, the background memory and the windows."""
        for d in self._detectors:
            d.reset()
        self._reset_windows()

    def _windows(self, prediction: Prediction) -> list[FloatArray]:
        """The detectors' windows: the last chosen centroids, moved as they moved last; else the prediction's image.

        With no prediction, a marker not found is looked for where the hand-like group says it is.
        """
        windows = [
            np.where(np.isfinite(prev), 2 * last - prev, last)
            for last, prev in zip(self._uv_last, self._uv_prev, strict=True)
        ]
        guess = prediction.points if prediction.points is not None else self._hint
        if guess is not None:
            need = np.isnan(windows[0][:, 0]) | np.isnan(windows[1][:, 0])
            if need.any():
                for window, projected in zip(windows, self.rig.project(guess[need]), strict=True):
                    rows = window[need]
                    window[need] = np.where(np.isnan(rows), projected, rows)
        return windows

    def find(
        self, left: Image, right: Image, t_cams: tuple[float, float] | None, prediction: Prediction, registered: bool
    ) -> tuple[list[Detection], Sighting]:
        """Candidates of both cameras, their assignment, and the chosen blobs as Detections.

        With a delay to compensate, the later camera's candidates are first brought to the
        earlier camera's instant (:class:`~handpin.stages.camera_delay.DelayCorrection`):
        the assignment checks the pairs there.
        """
        windows = self._windows(prediction)
        bounds = SearchBounds(self.rig, prediction)  # a marker its window missed: looked for where it may be paired
        sizes = self._expected_px(prediction)
        found = (
            self._detectors[0].detect(left, windows[0], bounds.for_camera(0), sizes[0]),
            self._detectors[1].detect(right, windows[1], bounds.for_camera(1), sizes[1]),
        )
        paired, moved = self._delay.to_earlier_instant(found, t_cams)
        template = prediction.template
        motion = self._motion()  # per camera each marker's image motion per frame lately
        widen = self._delay.allowance(self._uv_last, self._uv_prev, ASSIGN_SLACK * self._config.max_epipolar_px)
        result = assign(
            self.rig,
            paired[0],
            paired[1],
            self._limits(widen),
            predicted=prediction.points,
            gate_m=prediction.gate_m,
            reach=prediction.reach,
            template=template,
            motion_px=motion,
            views_differ_px=self._views_differ(),
        )
        # with no prediction: the template placed on the group found, for the next frame's windows (a marker a
        # larger look-alike kept out of the candidates is looked for where the hand says it is)
        self._hint = None if template is None else place_template(result.points, template)
        blobs, z_pairs = chosen_blobs(found, result), paired_depths(self.rig, result)
        shown = _blob_diameter(blobs, z_pairs, _focals(self.rig))
        if shown > 0:  # the beads do not change size: the median of recent frames, a fist's hidden markers aside
            self._diameters.append(shown)
            # within the range of real beads the pairs' size check allows
            self._frame_diameter = within_bead_range(float(np.median(self._diameters)), self._diameter)
        depth_range = self._depth_range(blobs, z_pairs, motion)
        swapped = False if registered else self._check_swapped(found, result)
        detections = [_chosen_blobs(found[0], result.index_left), _chosen_blobs(found[1], result.index_right)]
        self._chosen_uv = [result.uv_left, result.uv_right]
        self._delay.keep_chosen(result, moved, detections, self._chosen_uv)
        self._uv_prev, self._uv_last = self._uv_last, list(self._chosen_uv)
        uv_l, uv_r = self._chosen_uv
        return detections, Sighting(
            uv_l, uv_r, uv_l, uv_r, result.reasons, found, result, _none_corrected(len(uv_l)), swapped, depth_range
        )

    def _depth_range(
        self,
        blobs: tuple[list[Candidate | None], ...],
        z_pairs: tuple[FloatArray, FloatArray],
        motion_px: tuple[FloatArray, FloatArray],
    ) -> tuple[FloatArray, FloatArray] | None:
        """The paired markers' views into the blob depth's ratios; per camera (6, 2) the depths each blob allows.

        ``blobs``: per camera each marker's chosen blob; ``z_pairs``: per camera the paired markers' depths;
        ``motion_px``: per camera each marker's image motion per frame (:meth:`_motion`).
        """
        if self._frame_diameter is None:
            return None
        f, size = _focals(self.rig), (int(self.rig.image_size[0]), int(self.rig.image_size[1]))
        self._blob_depth.learn(z_pairs, blobs, f, size, self._frame_diameter, motion_px)
        return self._blob_depth.ranges(blobs, f, size, self._frame_diameter, motion_px)

    def _expected_px(self, prediction: Prediction) -> tuple[FloatArray | None, FloatArray | None]:
        """Per camera the (6,) apparent diameters [px] of the markers at their predicted depths (NaN = unknown).

        The markers' diameter their blobs showed last (:func:`_blob_diameter`) over the depth: where a blob is
        larger, the detector measures the marker-sized disc inside it. None without a prediction.
        """
        points, diameter = prediction.points, self._frame_diameter
        if points is None or diameter is None:
            return None, None
        depths = (self.rig.depth(points, "left"), self.rig.depth(points, "right"))
        out = []
        for f, z in zip(_focals(self.rig), depths, strict=True):
            with np.errstate(invalid="ignore", divide="ignore"):
                out.append(np.where(z > 0, f * diameter / z, np.nan))
        return out[0], out[1]

    def _motion(self) -> tuple[FloatArray, FloatArray]:
        """Per camera (6,) [px] how far each marker's chosen centroid moved in a frame lately (NaN = unknown).

        The last frame's move where the marker was chosen in both of the last two frames, else the last one known
        within ``MOTION_FRAMES_KEPT`` frames (a marker not chosen in a frame keeps the motion it had), else the
        other camera's (both see the same motion, at about the same scale), else the fastest of the hand's markers
        in that camera.
        """
        out = []
        for c, (last, prev) in enumerate(zip(self._uv_last, self._uv_prev, strict=True)):
            moved = np.linalg.norm(last - prev, axis=1)
            known = np.isfinite(moved)
            self._moved[c] = np.where(known, moved, self._moved[c])
            self._moved_age[c] = np.where(known, 0, self._moved_age[c] + 1)
            out.append(np.where(self._moved_age[c] <= MOTION_FRAMES_KEPT, self._moved[c], np.nan))
        scale = _right_per_left(self.rig)
        left, right = out
        both = np.where(np.isnan(left), right / scale, left), np.where(np.isnan(right), left * scale, right)
        return _or_fastest(both[0]), _or_fastest(both[1])

    def _views_differ(self) -> FloatArray:
        """(6,) [left px] how far each marker's image motions in the two views differed in the last frame.

        The right view's motion at the left's scale; where a marker was not chosen in both views in both of the
        last two frames, the largest difference of the hand's markers that were; with none, 0: before any motion
        is seen the two views are taken to agree (both see one motion), so a blob more elongated than its partner
        claims no more smear than the partner's plus ``STILL_SMEAR``.
        """
        moved_l = self._uv_last[0] - self._uv_prev[0]
        moved_r = (self._uv_last[1] - self._uv_prev[1]) / _right_per_left(self.rig)
        return np.nan_to_num(_or_fastest(np.linalg.norm(moved_l - moved_r, axis=1)), nan=0.0)

    def _limits(self, widen_px: float) -> AssignmentLimits:
        """The assignment's limits: ``ASSIGN_SLACK`` x the tracker's stereo thresholds, plus ``widen_px`` [px]."""
        cfg = self._config
        return AssignmentLimits(
            cfg.working_range,
            ASSIGN_SLACK * cfg.max_epipolar_px + widen_px,
            ASSIGN_SLACK * cfg.max_reprojection_px + widen_px,
            min_markers=HAND_MIN_MARKERS,
            marker_diameter_m=self._diameter,
            shown_diameter_m=self._frame_diameter,
        )

    def _check_swapped(self, found: tuple[CameraCandidates, CameraCandidates], result: Assignment) -> bool:
        """Whether the markers have fitted the epipolar geometry only with the images swapped, ``SWAP_FRAMES`` on."""
        both = sum(bool(a) and bool(b) for a, b in zip(found[0].accepted, found[1].accepted, strict=True))
        fits = fits_only_swapped(
            both,
            int(result.assigned.sum()),
            lambda: int(assign(self.rig, found[1], found[0], self._limits(0.0)).assigned.sum()),
        )
        self._swap_streak = self._swap_streak + 1 if fits else 0
        return self._swap_streak >= SWAP_FRAMES

    def confirm(self, learning: bool) -> None:
        """Tell the candidate detectors which blobs were used, and whether the background may learn now."""
        self._detectors[0].confirm(self._chosen_uv[0], learning)
        self._detectors[1].confirm(self._chosen_uv[1], learning)


def fits_only_swapped(both: int, fitted: int, fitted_swapped: Callable[[], int]) -> bool:
    """The camera-order rule of one frame: the markers fit the epipolar geometry only with the images exchanged.

    ``both``: markers found in both images; ``fitted``: how many of them fit as given;
    ``fitted_swapped``: how many fit with the images exchanged (called only when it matters).
    At least :data:`SWAP_MIN_MARKERS` found, fewer than half fitting as given, and all but one
    fitting exchanged (and more than twice as many).
    """
    if both < SWAP_MIN_MARKERS or 2 * fitted >= both:
        return False
    return fitted_swapped() >= max(both - 1, 2 * fitted + 1)


def _focals(rig: StereoRig) -> tuple[float, float]:
    """Both cameras' focal lengths [px] (x)."""
    return float(rig.K1[0, 0]), float(rig.K2[0, 0])


def _right_per_left(rig: StereoRig) -> float:
    """Right-image pixels per left-image pixel at the same depth (the focal lengths' ratio)."""
    f_left, f_right = _focals(rig)
    return f_right / f_left


def _blob_diameter(
    blobs: tuple[list[Candidate | None], ...], z_pairs: tuple[FloatArray, FloatArray], focals: tuple[float, float]
) -> float:
    """[m] the markers' diameter the frame's paired blobs show: the median of their views in both cameras.

    ``blobs``: per camera each marker's chosen blob; ``z_pairs``: per camera the paired markers' depths (NaN = not
    paired). A view's diameter is that of the disc of its blob's area (its colour's rim included, as in every blob)
    at the pair's depth in that camera; a marker merged with a blob of its colour in one image, or partly covered in
    one, is one view among twice as many as markers. 0 with fewer than ``SIZE_MARKERS`` markers paired.
    """
    views = [
        math.sqrt(4.0 * c.area / math.pi) * z / f
        for chosen, zs, f in zip(blobs, z_pairs, focals, strict=True)
        for c, z in zip(chosen, zs.tolist(), strict=True)
        if c is not None and math.isfinite(z)
    ]
    return float(np.median(views)) if len(views) >= 2 * SIZE_MARKERS else 0.0


def _or_fastest(moved: FloatArray) -> FloatArray:
    """(6,) [px] each marker's motion, the fastest known marker's where unknown (all NaN if none is known)."""
    known = moved[np.isfinite(moved)]
    return moved if not len(known) else np.where(np.isnan(moved), known.max(), moved)


def _none_corrected(n: int) -> tuple[BoolArray, BoolArray]:
    return np.zeros(n, bool), np.zeros(n, bool)


def _chosen_blobs(found: CameraCandidates, index: tuple[int | None, ...]) -> Detection:
    """The chosen candidate of each marker (or none) as a :class:`~handpin.vision.blobs.Detection`."""
    blobs: list[Blob | None] = []
    for k, i in enumerate(index):
        if i is None:
            blobs.append(None)
        else:
            c = found.accepted[k][i]
            blobs.append(Blob(c.area, c.uv[0], c.uv[1], *c.box))
    return Detection.from_blobs(blobs)


def _seen_reason(left: bool, right: bool) -> str | None:
    """Why a marker has no stereo pair from what the two cameras saw; None if both saw it."""
    if left and right:
        return None
    if left:
        return assignment.NOT_RIGHT
    return assignment.NOT_LEFT if right else assignment.NOT_SEEN
