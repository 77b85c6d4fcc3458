"""The per-frame pipeline: stereo images in, joint angles out.

:class:`Tracker` composes the steps of the data flow (detect, fill occlusions,
triangulate, register, CCD IK, smooth) and owns the only per-frame state. It
does no I/O: a program feeds it :class:`~handpin.io.capture.StereoFrame` objects
and sends each :class:`~handpin.io.frame.FrameRecord` wherever it wants. The
steps are described in ``docs/tracking.md``.
"""

from __future__ import annotations

import itertools
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from handpin.exceptions import InputError
from handpin.filters import OneEuroFilter
from handpin.ik.ccd import CCDConfig, solve_ccd
from handpin.io.frame import FrameRecord
from handpin.registering import OFF_REASON, NeutralRegistrar, check_registration_fits
from handpin.vision import assignment
from handpin.vision.assignment import Assignment, AssignmentLimits, assign
from handpin.vision.blobs import Blob, Detection, find_markers
from handpin.vision.candidates import CameraCandidates, CandidateDetector
from handpin.vision.chroma import ChromaModel
from handpin.vision.colors import Colors, per_camera
from handpin.vision.delay import DelayEstimator, DelayPacing
from handpin.vision.delay_compensation import compensate_candidates
from handpin.vision.hand_group import place_template
from handpin.vision.marker_gate import MarkerGate
from handpin.vision.markers import REFRESH_EVERY
from handpin.vision.occlusion import OcclusionFilter, OcclusionPolicy
from handpin.vision.partial import PartialMarkers

if TYPE_CHECKING:
    from handpin.io.capture import StereoFrame
    from handpin.model import HandModel
    from handpin.registration import Registration, RegistrationFit
    from handpin.types import BoolArray, FloatArray, Image
    from handpin.vision.stereo import StereoRig

STAGES = ("detect", "triangulate", "register", "ik", "filter", "total")

# How far from its prediction a marker may be (docs/tracking.md): GATE_M when it was triangulated in the
# previous frame, growing by GATE_GROWTH_M per frame it was not, up to GATE_MAX_M.
GATE_M = 0.04
GATE_GROWTH_M = 0.005
GATE_MAX_M = 0.06
# A marker lost for more than REACH_AFTER frames may also reappear anywhere within reach of its finger: within the
# finger's straight length (base joint to marker) plus REACH_MARGIN_M of the finger's base on the model.
REACH_AFTER = 3
REACH_MARGIN_M = 0.015
REACH_BASES = {"wrist": "wrist", "thumb": "thumb_cm"}  # the others: the finger's "<name>_mp" keypoint
# The assignment's stereo checks are this much looser than the tracker's: it sees the raw centroids, before a
# partly covered marker's centre is corrected; the corrected pair then meets the tracker's own thresholds.
ASSIGN_SLACK = 2.0
REACQUIRE_FRAMES = 15  # [frames] with no marker triangulated: look for a hand-like group again, not the prediction
HAND_MIN_MARKERS = 3  # a hand-like group (no prediction) needs this many markers, else no hand is in view
MOVING_FRAMES = 5  # [frames] over which the hand must have moved ...
MOVING_M = 0.005  # ... this far (some marker) for the background memory to learn
SWAP_FRAMES = 3  # consecutive frames that fit only with the images swapped before saying so
TOO_LITTLE = "too little in view"  # a reason: the partly covered marker was dropped (handpin.vision.partial)
SWAPPED_MESSAGE = "the cameras look swapped: give them in the other order, e.g. --cams RIGHT LEFT"
# The neutral-pose hold and its fit may do without this many markers (one hidden, unsteady, or off while the others
# fit: a marker in front of a blob of its colour); never more, so a registration rests on at least five.
SPARE_MARKERS = 1
DELAY_MODES = ("estimate", "off")  # TrackerConfig.delay, besides a fixed delay in ms
# An estimated delay under this [s] is taken as none (neither compensated nor widening the assignment's stereo
# checks): compensating it would move the centroids by about their noise, and synchronised cameras (whose estimate
# comes out near 0) then track exactly as without the estimator.
DELAY_MIN_S = 0.001
# Once an estimate has stood this many frames (several fits, each moving it half-way), the delay is refitted only
# every DELAY_SETTLED_EVERY frames: the offset of two clocks does not change (their drift is in the time stamps),
# and a refit costs far more than a frame's update.
DELAY_SETTLE_FRAMES = 30
DELAY_SETTLED_EVERY = 60
# An adaptive colour model learns from a marker only when the geometry confirms it: its blob was chosen by the
# stereo assignment in that camera, it was triangulated, and the IK fits it within this [m].
ADAPT_MAX_ERROR_M = 0.005


@dataclass(frozen=True)
class SmoothingConfig:
    """One Euro filter parameters for the output joint angles (Casiez et al. 2012)."""

    min_cutoff: float = 1.0  # [Hz] cutoff at rest
    beta: float = 10.0  # [1/rad] cutoff rise per rad/s of joint speed (10-20 suits joint angles)
    d_cutoff: float = 1.0  # [Hz] smoothing of the speed estimate


@dataclass(frozen=True)
class TrackerConfig:
    """How the tracker runs; :meth:`paper` gives the 2004 paper's choices.

    Attributes:
        fast_detection: candidate blobs of every marker colour per camera, gated by
            the marker's size and the background memory, and a stereo assignment
            of each marker's left/right pair (True); or the largest blob of each
            colour from the full-table lookup of every pixel (False, the paper).
        partial_markers: correct the centre of a partly covered marker from its
            outline, or drop it if too little is in view (see :mod:`handpin.vision.partial`);
            the paper takes every blob's centroid.
        occlusion, max_gap: what a camera reports for a marker it lost (see
            :class:`~handpin.vision.occlusion.OcclusionFilter`); the paper reuses the
            previous centroid indefinitely.
        max_reprojection_px, max_epipolar_px: a stereo pair worse than this is
            rejected (the marker is treated as not seen) rather than fed to the IK.
        hold_frames, hold_spread: the neutral-pose hold that registers the hand.
        registration_scale: estimate the camera -> model scale (the paper) or keep
            it 1 (metric cameras and a model of the user's own hand length).
        max_registration_rms_mm: a neutral-pose registration with a larger RMS
            residual [mm] is refused (and the hold starts again).
        working_range: (near, far) distance [m] of the hand from the cameras: it
            sizes the marker gate and bounds the working volume of the assignment.
        background: learn static blobs of the marker colours as background (fast
            detection only).
        ik: the CCD configuration (None = handpin's default, with priors).
        smoothing: One Euro filter on the output q, or None.
        delay: the delay of the right camera's exposure behind the left one's.
            ``"estimate"``: estimated from the marker tracks, and the later
            camera's centroids brought to the earlier one's instant before
            triangulation (:class:`~handpin.vision.delay.DelayEstimator`); a
            number: a known delay [ms] (``--delay-ms``), compensated, not
            estimated; ``"off"``: neither (the paper).
    """

    fast_detection: bool = True
    partial_markers: bool = True
    occlusion: str = OcclusionPolicy.PREDICT.value
    max_gap: int | None = 3
    max_reprojection_px: float = 3.0
    max_epipolar_px: float = 4.0
    hold_frames: int = 20
    hold_spread: float = 0.004
    registration_scale: bool = True
    max_registration_rms_mm: float = 3.0
    working_range: tuple[float, float] = (0.25, 1.5)
    background: bool = True
    ik: CCDConfig | None = None
    smoothing: SmoothingConfig | None = None
    delay: str | float = "estimate"

    def __post_init__(self) -> None:
        if isinstance(self.delay, str):
            if self.delay not in DELAY_MODES:
                raise InputError(f"delay must be \"estimate\", \"off\" or a delay in milliseconds, got {self.delay!r}")
        elif isinstance(self.delay, bool) or not isinstance(self.delay, (int, float)) \
                or not abs(self.delay) < 1000.0:  # NaN compares False
            raise InputError(f"delay must be \"estimate\", \"off\" or a delay in milliseconds within +-1000, "
                             f"got {self.delay!r}")
        if not (self.max_reprojection_px > 0 and self.max_epipolar_px > 0):
            raise InputError("max_reprojection_px and max_epipolar_px must be positive pixels, got "
                             f"{self.max_reprojection_px!r} and {self.max_epipolar_px!r}")
        if not self.max_registration_rms_mm > 0:
            raise InputError(f"max_registration_rms_mm must be a positive number of millimetres, "
                             f"got {self.max_registration_rms_mm!r}")
        try:
            near, far = (float(v) for v in self.working_range)
            ok = 0 < near < far < np.inf
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise InputError(f"working_range must be (near, far) metres with 0 < near < far, "
                             f"got {self.working_range!r}")
        OcclusionFilter(self.occlusion, self.max_gap)  # validates both

    @classmethod
    def paper(cls, **overrides: Any) -> TrackerConfig:
        """Fujiki et al. 2004: full-table lookup, previous centroid on occlusion, plain CCD."""
        base = cls(fast_detection=False, partial_markers=False, occlusion=OcclusionPolicy.PREVIOUS.value, max_gap=None,
                   ik=CCDConfig.paper(), smoothing=None, delay="off")
        return replace(base, **overrides)


@dataclass
class FrameStats:
    """What the last frame did, for status lines and tests (not part of the output format).

    Attributes:
        seen_left, seen_right: (6,) a blob was taken as the marker in that image
            (before the occlusion fill-in).
        triangulated: (6,) the marker has a 3-D point (seen in both images, or
            filled in for a short occlusion, and the pair is consistent).
        rejected: (6,) the marker had blobs in both images but no consistent pair.
        points_cam: (6, 3) the triangulated markers [m, left-camera frame], NaN
            where not triangulated.
        uv_left, uv_right: (6, 2) centroids of the blobs taken as the markers [px],
            NaN = none (fast detection: the chosen candidates' centroids, before the
            partly-covered correction).
        candidates: both cameras' candidates (fast detection), else None.
        assignment_reasons: per marker None = triangulated, else why not.
        iterations, converged: of the IK.
    """

    seen_left: BoolArray = field(default_factory=lambda: np.zeros(6, bool))
    seen_right: BoolArray = field(default_factory=lambda: np.zeros(6, bool))
    triangulated: BoolArray = field(default_factory=lambda: np.zeros(6, bool))
    rejected: BoolArray = field(default_factory=lambda: np.zeros(6, bool))
    points_cam: FloatArray = field(default_factory=lambda: np.full((6, 3), np.nan))
    uv_left: FloatArray = field(default_factory=lambda: np.full((6, 2), np.nan))
    uv_right: FloatArray = field(default_factory=lambda: np.full((6, 2), np.nan))
    candidates: tuple[CameraCandidates, CameraCandidates] | None = None
    assignment_reasons: tuple[str | None, ...] = (assignment.NOT_SEEN,) * 6
    iterations: int = 0
    converged: bool = False


class Tracker:
    """Stereo frames -> :class:`FrameRecord` (joint angles, markers, residuals, timings).

    Args:
        hand: the :class:`~handpin.model.HandModel` to fit.
        rig: the calibrated :class:`~handpin.vision.stereo.StereoRig`.
        lut: the marker colours: a :class:`~handpin.vision.chroma.ChromaModel` (the
            CLI's default; copied per camera, each copy follows its camera's exposure
            and white balance from the markers the geometry confirms) or a fixed
            :class:`~handpin.vision.lut.ColorLUT`.
        registration: camera -> model transform; None = estimate it from the
            neutral-pose hold at the start.
        config: :class:`TrackerConfig`.
        log: called with a one-line message on events (registration waiting,
            refused, done; cameras that look swapped).

    Attributes:
        stats: :class:`FrameStats` of the last frame.
        ever_triangulated: some marker was triangulated in some frame so far.
        registration_problem: the last reason a registration was refused (or
            the cameras look swapped); None if none, or once registered.
        delay_ms: the estimated delay of the right camera behind the left [ms]
            that every record carries; None while there is no estimate.
    """

    def __init__(self, hand: HandModel, rig: StereoRig, lut: Colors, registration: Registration | None = None,
                 config: TrackerConfig | None = None, log: Callable[[str], None] | None = None) -> None:
        check_registration_fits(registration, hand)
        self.hand = hand
        self.rig = rig
        self.lut = lut
        self.colors = per_camera(lut)  # (left, right)
        self.config = config or TrackerConfig()
        self.log: Callable[[str], None] = log or (lambda message: None)
        self.registration = registration
        self.registration_fit: RegistrationFit | None = None
        self.ever_triangulated = False
        self.stats = FrameStats()
        cfg = self.config
        self._ik_config = cfg.ik or CCDConfig()
        self._candidates: list[CandidateDetector] | None = None
        self._diameter = 2.0 * hand.marker_offset  # [m] a ball on the skin: its centre is marker_offset from it
        if cfg.fast_detection:
            # the two cameras refresh their whole-frame search in different frames
            self._candidates = [
                CandidateDetector(self.colors[k], MarkerGate.for_camera(rig, camera, self._diameter, cfg.working_range),
                                  background=cfg.background, refresh_offset=k * (REFRESH_EVERY // 2))
                for k, camera in enumerate(("left", "right"))]
        self._partial = [PartialMarkers(colors) for colors in self.colors] if cfg.partial_markers else None
        self._occlusion = [OcclusionFilter(cfg.occlusion, cfg.max_gap) for _ in range(2)]
        self._filter = None if cfg.smoothing is None else OneEuroFilter(
            cfg.smoothing.min_cutoff, cfg.smoothing.beta, cfg.smoothing.d_cutoff)
        self._registrar = NeutralRegistrar(hand, np.stack([np.zeros(3), -rig.R.T @ rig.T]), self.log,
                                           frames=cfg.hold_frames, spread=cfg.hold_spread, spare=SPARE_MARKERS,
                                           with_scale=cfg.registration_scale, max_rms_mm=cfg.max_registration_rms_mm)
        q0 = np.zeros(hand.model.nq)
        self._template = hand.marker_positions(q0)  # the neutral pose, what the hold looks for
        self._reach_bases = [hand.keypoint_names.index(REACH_BASES.get(name, f"{name}_mp"))
                             for name in hand.marker_names]
        self._reach_m = np.linalg.norm(self._template - hand.keypoint_positions(q0)[self._reach_bases],
                                       axis=1) + REACH_MARGIN_M
        self._q = hand.neutral()
        self._delay = None if cfg.delay == "off" else DelayPacing(
            DelayEstimator(rig, fixed_s=None if cfg.delay == "estimate" else float(cfg.delay) / 1e3),
            min_s=DELAY_MIN_S, settle_frames=DELAY_SETTLE_FRAMES, settled_every=DELAY_SETTLED_EVERY)
        self.delay_ms: float | None = None if self._delay is None else self._delay.estimator.delay_ms
        # the farthest a blob may move between two frames of one camera and still be taken for the same blob [px]:
        # the largest gate of the prediction, at the near end of the working range
        self._max_step_px = tuple(float(K[0, 0]) * GATE_MAX_M / cfg.working_range[0] for K in (rig.K1, rig.K2))
        self._reset_motion()

    def _reset_motion(self) -> None:
        """Forget where the markers were: the state the predictions are made from."""
        n = len(self.hand.marker_names)
        self._frames = 0  # frames stepped since the last reset
        self._last_cam = np.full((n, 3), np.nan)  # triangulated in the previous frame [m, left camera]
        self._prev_cam = np.full((n, 3), np.nan)  # and in the one before
        self._last_seen = np.full(n, -(10 ** 9))  # frame count when each marker was last triangulated
        self._last_any = -(10 ** 9)  # when any marker was
        self._uv_last = [np.full((n, 2), np.nan) for _ in range(2)]  # chosen centroids of the previous frame
        self._uv_prev = [np.full((n, 2), np.nan) for _ in range(2)]
        self._recent: deque[FloatArray] = deque(maxlen=MOVING_FRAMES + 1)
        self._swap_streak = 0
        self._hint: FloatArray | None = None  # (6, 3) with no prediction: where the hand-like group puts the markers
        # the candidates and time stamps of the last two frames, latest first
        self._found_before: deque[tuple[tuple[CameraCandidates, CameraCandidates], tuple[float, float]]] = deque(
            maxlen=2)
        self._known: FloatArray | None = None  # (6, 2) the later camera's chosen centroids at the earlier's instant
        self._late_camera = 1  # which camera _known is of (0 left, 1 right)
        self._chosen_uv = [np.full((n, 2), np.nan) for _ in range(2)]  # this frame's chosen centroids, as detected

    @property
    def registered(self) -> bool:
        """A registration exists (given, or estimated from the neutral-pose hold)."""
        return self.registration is not None

    @property
    def registration_problem(self) -> str | None:
        """The last reason a registration was refused (or the cameras look swapped); None if none, or registered."""
        return self._registrar.problem

    @property
    def q(self) -> FloatArray:
        """The last IK solution (unfiltered), the warm start of the next frame."""
        return self._q.copy()

    def reset(self) -> None:
        """Forget the per-frame state (candidates, background, occlusion history, warm start, filter)."""
        for d in self._candidates or ():
            d.reset()
        for o in self._occlusion:
            o.reset()
        for p in self._partial or ():
            p.reset()
        if self._filter is not None:
            self._filter.reset()
        if self._delay is not None:
            self._delay.reset()
            self.delay_ms = self._delay.estimator.delay_ms
        self._q = self.hand.neutral()
        self._registrar.off = None
        self._reset_motion()

    def missing(self) -> list[str]:
        """What the last frame lacked: per marker not triangulated, the cameras that did not find it.

        E.g. ``["thumb L", "index R"]``; a marker found in both images whose
        pair was still rejected is named alone.
        """
        out: list[str] = []
        s = self.stats
        for k, name in enumerate(self.hand.marker_names):
            if s.triangulated[k]:
                continue
            cameras = [c for c, seen in (("L", s.seen_left[k]), ("R", s.seen_right[k])) if not seen]
            out.extend([f"{name} {c}" for c in cameras] or [name])
        return out

    def color_drift(self) -> list[str]:
        """Markers whose colour has left its region in a camera, e.g. ``["index L"]`` (adaptive colours only).

        The colour a confirmed marker was last seen in lies outside what its model
        labels: the camera's white balance or exposure moved it further than the
        model follows. Lock the camera, or recalibrate the colours.
        """
        out: list[str] = []
        for camera, colors in zip(("L", "R"), self.colors, strict=True):
            if isinstance(colors, ChromaModel):
                out.extend(f"{name} {camera}" for name in colors.drifted())
        return sorted(out, key=lambda m: (self.hand.marker_names.index(m.split()[0]), m))

    def detect(self, left: Image, right: Image,
               t_cams: tuple[float, float] | None = None) -> tuple[FloatArray, FloatArray]:
        """(6, 2) centroids [px] of the markers in each image, before occlusion filling.

        Fast detection: the candidates of both cameras, assigned to the markers
        (see :mod:`handpin.vision.assignment`). Else the largest blob of each
        colour (the paper). Updates ``stats`` (seen, uv, candidates, reasons).
        ``t_cams``: the images' time stamps [s]; with a delay to compensate, the
        later camera's candidates are then assigned at the earlier camera's instant.
        """
        self.rig.check_image_size(left, "left")
        self.rig.check_image_size(right, "right")
        for colors, image in zip(self.colors, (left, right), strict=True):
            if isinstance(colors, ChromaModel):  # the white marker's threshold follows the scene's brightness
                colors.observe(image)
        if self._candidates is None:  # the paper: the full table looked up at every pixel
            detections = [find_markers(colors.label_reference(image))
                          for colors, image in zip(self.colors, (left, right), strict=True)]
            uv_l, uv_r = detections[0].centroids, detections[1].centroids
            self.stats.candidates = None
            self.stats.assignment_reasons = tuple(
                _seen_reason(bool(sl), bool(sr)) for sl, sr in zip(detections[0].seen, detections[1].seen, strict=True))
        else:
            detections, uv_l, uv_r = self._detect_candidates(left, right, t_cams)
        self.stats.uv_left, self.stats.uv_right = uv_l, uv_r
        if self._partial is not None:
            raw = (uv_l, uv_r)
            uv_l, uv_r = self._partial[0].apply(left, detections[0]), self._partial[1].apply(right, detections[1])
            if self._known is not None:  # a corrected centre moves as its blob was moved to the other instant
                late = self._late_camera
                corrected = (uv_l, uv_r)[late]
                self._known = np.where(corrected == raw[late], self._known, self._known + (corrected - raw[late]))
        # numpy's stubs type .all(axis=...) as "bool or array"; np.all(...) would be typed, and slower
        self.stats.seen_left = np.isfinite(uv_l).all(axis=1)  # type: ignore[assignment]
        self.stats.seen_right = np.isfinite(uv_r).all(axis=1)  # type: ignore[assignment]
        return uv_l, uv_r

    def _detect_candidates(self, left: Image, right: Image,
                           t_cams: tuple[float, float] | None) -> tuple[list[Detection], FloatArray, FloatArray]:
        """Candidates of both cameras, their assignment, and the chosen blobs as Detections.

        With a delay to compensate, the later camera's candidates are first brought to the
        earlier camera's instant, each through its own blob of the frame before
        (:func:`~handpin.vision.delay_compensation.compensate_candidates`): the assignment checks the
        pairs there, and :attr:`_known` keeps the chosen ones for the triangulation.
        """
        assert self._candidates is not None
        cfg = self.config
        predicted, gate, reach = self._predict()
        # the detectors' windows: the last chosen centroids, moved as they moved last; else the prediction's image
        windows = [np.where(np.isfinite(prev), 2 * last - prev, last)
                   for last, prev in zip(self._uv_last, self._uv_prev, strict=True)]
        if predicted is not None:
            need = np.isnan(windows[0][:, 0]) | np.isnan(windows[1][:, 0])
            if need.any():
                for window, projected in zip(windows, self.rig.project(predicted[need]), strict=True):
                    rows = window[need]
                    window[need] = np.where(np.isnan(rows), projected, rows)
        elif self._hint is not None:  # a marker not found: where the hand-like group says it is
            need = np.isnan(windows[0][:, 0]) | np.isnan(windows[1][:, 0])
            if need.any():
                for window, projected in zip(windows, self.rig.project(self._hint[need]), strict=True):
                    rows = window[need]
                    window[need] = np.where(np.isnan(rows), projected, rows)
        found = (self._candidates[0].detect(left, windows[0]), self._candidates[1].detect(right, windows[1]))
        paired, moved = self._to_earlier_instant(found, t_cams)
        template = None
        if predicted is None:  # the neutral pose until registered, then the last pose
            template = self._template if self.registration is None else self.hand.marker_positions(self._q)
        widen = 0.0 if self._delay is None else self._delay.allowance(self._uv_last, self._uv_prev,
                                                                    ASSIGN_SLACK * cfg.max_epipolar_px)
        limits = AssignmentLimits(cfg.working_range, ASSIGN_SLACK * cfg.max_epipolar_px + widen,
                                  ASSIGN_SLACK * cfg.max_reprojection_px + widen, min_markers=HAND_MIN_MARKERS,
                                  marker_diameter_m=self._diameter)
        result = assign(self.rig, paired[0], paired[1], limits, predicted=predicted, gate_m=gate, reach=reach,
                        template=template)
        self.stats.candidates = found
        self.stats.assignment_reasons = result.reasons
        self._assignment = result
        # with no prediction: the template placed on the group found, for the next frame's windows (a marker a
        # larger look-alike kept out of the candidates is looked for where the hand says it is)
        self._hint = None if template is None else place_template(result.points, template)
        if not self.registered:
            self._check_swapped(found, result)
        detections = [_chosen_blobs(found[0], result.index_left), _chosen_blobs(found[1], result.index_right)]
        self._chosen_uv = [result.uv_left, result.uv_right]
        self._known = None
        if moved is not None:  # the later camera's chosen blobs as detected, and those moved at the earlier instant
            late = self._late_camera
            index = (result.index_left, result.index_right)[late]
            rows = np.array([i is not None and moved[k][i] for k, i in enumerate(index)])
            self._chosen_uv[late] = np.where(rows[:, None], detections[late].centroids, self._chosen_uv[late])
            if rows.any():
                self._known = np.where(rows[:, None], (result.uv_left, result.uv_right)[late], np.nan)
        self._uv_prev, self._uv_last = self._uv_last, list(self._chosen_uv)
        return detections, self._chosen_uv[0], self._chosen_uv[1]

    def _to_earlier_instant(self, found: tuple[CameraCandidates, CameraCandidates], t_cams: tuple[float, float] | None
                            ) -> tuple[tuple[CameraCandidates, CameraCandidates], tuple[tuple[bool, ...], ...] | None]:
        """The candidates to assign: the later camera's at the earlier camera's instant, and which of them moved.

        Unchanged (and None) with no delay to compensate, no time stamps or no frame before.
        """
        before = list(self._found_before)
        if t_cams is None:
            self._found_before.clear()
        else:
            self._found_before.appendleft((found, t_cams))
        if self._delay is None or t_cams is None or not before:
            return found, None
        later = self._delay.later(*t_cams)
        if later is None:
            return found, None
        late, target = later
        self._late_camera = late
        horizon = self._delay.estimator.horizon_s
        frames = list(itertools.takewhile(lambda f: 0 < t_cams[late] - f[1] <= horizon,
                                          ((cands[late], t[late]) for cands, t in before)))
        if not frames:
            return found, None
        moved_found, moved = compensate_candidates(found[late], t_cams[late], frames, target, self._max_step_px[late])
        return ((moved_found, found[1]) if late == 0 else (found[0], moved_found)), moved

    def _predict(self) -> tuple[FloatArray | None, FloatArray, tuple[FloatArray, FloatArray] | None]:
        """Where each marker should be [m, left camera], how far from there it may be [m], and its reach.

        None until registered, and after ``REACQUIRE_FRAMES`` frames without any
        marker: then the assignment looks for a hand-like group instead. A marker
        triangulated in the previous frame is predicted at constant velocity,
        any other at the model's marker at the last solution; its gate grows
        with the frames since it was last triangulated. One lost for more than
        ``REACH_AFTER`` frames may also be anywhere within reach of its finger's
        base on the model: ``(centres, radii)``, NaN rows for the others.
        """
        n = len(self.hand.marker_names)
        registration = self.registration
        if registration is None or self._frames - self._last_any > REACQUIRE_FRAMES:
            return None, np.full(n, GATE_M), None
        since = self._frames - self._last_seen  # 1 = triangulated in the previous frame (this is frame _frames)
        velocity = np.where(np.isfinite(self._prev_cam), self._last_cam - self._prev_cam, 0.0)
        predicted = self._last_cam + velocity
        stale = since > 1
        reach = None
        if stale.any():
            model = registration.inverse_apply(self.hand.marker_positions(self._q))
            predicted[stale] = model[stale]
            lost = since > REACH_AFTER
            if lost.any():
                bases = registration.inverse_apply(self.hand.keypoint_positions(self._q)[self._reach_bases])
                bases[~lost] = np.nan
                reach = (bases, self._reach_m / registration.scale)
        gate = np.minimum(GATE_M + GATE_GROWTH_M * (since - 1), GATE_MAX_M)
        return predicted, gate, reach

    def _check_swapped(self, found: tuple[CameraCandidates, CameraCandidates], result: Assignment) -> None:
        """While unregistered: say so if the markers fit the epipolar geometry only with the images swapped."""
        both = sum(bool(a) and bool(b) for a, b in zip(found[0].accepted, found[1].accepted, strict=True))
        assigned = int(result.assigned.sum())
        if both >= 4 and 2 * assigned < both:
            cfg = self.config
            swapped = assign(self.rig, found[1], found[0], AssignmentLimits(
                cfg.working_range, ASSIGN_SLACK * cfg.max_epipolar_px, ASSIGN_SLACK * cfg.max_reprojection_px,
                min_markers=HAND_MIN_MARKERS, marker_diameter_m=self._diameter))
            fits = int(swapped.assigned.sum()) >= max(both - 1, 2 * assigned + 1)
        else:
            fits = False
        self._swap_streak = self._swap_streak + 1 if fits else 0
        if self._swap_streak >= SWAP_FRAMES:
            self._registrar.report(SWAPPED_MESSAGE, self._frames)

    def step(self, frame: StereoFrame) -> FrameRecord:
        """Process one :class:`~handpin.io.capture.StereoFrame`."""
        t0 = time.perf_counter()
        uv_l, uv_r = self.detect(frame.left, frame.right, (frame.t_left, frame.t_right))
        t_delay = time.perf_counter()
        if self._delay is not None:  # the tracks of the chosen centroids, before any fill-in
            self._delay.update(uv_l, uv_r, frame.t_left, frame.t_right, self._frames)
        t_occlusion = time.perf_counter()
        uv_l = self._occlusion[0].update(uv_l, frame.t_left)  # each camera predicts on its own clock
        uv_r = self._occlusion[1].update(uv_r, frame.t_right)
        t1 = time.perf_counter()
        if self._delay is not None:
            if self._delay.delay() != 0.0:  # the later camera's centroids to the earlier one's instant
                uv_l, uv_r = self._delay.estimator.compensate(uv_l, uv_r, self._known)
            self.delay_ms = self._delay.estimator.delay_ms

        points_cam, valid = self._triangulate(uv_l, uv_r)
        off = self._registrar.still_off(points_cam, valid)
        self._remember(points_cam, valid)
        if off is not None:
            reasons = list(self.stats.assignment_reasons)
            reasons[off] = OFF_REASON
            self.stats.assignment_reasons = tuple(reasons)
        t2 = time.perf_counter()

        if self.registration is None:
            fit = self._registrar.add(points_cam, self._frames, self.stats.assignment_reasons)
            if fit is not None:
                self.registration, self.registration_fit = fit.registration, fit
                self._q = self.hand.neutral()
        self._confirm(valid)
        t3 = time.perf_counter()
        registration = self.registration
        if registration is not None:
            targets = registration.apply(points_cam)
            result = solve_ccd(self.hand, targets, q0=self._q, config=self._ik_config)
            self._q = result.q
            errors = result.marker_error
            self.stats.iterations, self.stats.converged = result.iterations, result.converged
        else:
            n = len(self.hand.marker_names)
            targets, errors = np.full((n, 3), np.nan), np.full(n, np.nan)
            self.stats.iterations, self.stats.converged = 0, False
        t4 = time.perf_counter()
        self._adapt_colors(frame.left, frame.right, errors)
        t_adapted = time.perf_counter()
        q_out = self._q if self._filter is None or registration is None else self._filter(self._q, frame.t)
        t5 = time.perf_counter()

        estimating = t_occlusion - t_delay  # the delay's estimate counts as part of the stereo step
        adapting = t_adapted - t4  # the colour models' learning counts as part of detection
        ms = {"detect": (t1 - t0 - estimating + adapting) * 1e3, "triangulate": (t2 - t1 + estimating) * 1e3,
              "register": (t3 - t2) * 1e3,
              "ik": (t4 - t3) * 1e3, "filter": (t5 - t_adapted) * 1e3, "total": (t5 - t0) * 1e3}
        ms["latency"] = (time.monotonic() - frame.t_capture) * 1e3  # capture to output
        return FrameRecord(frame=frame.index, t=frame.t, q=q_out, joint_names=self.hand.joint_names,
                           markers=targets, marker_error=errors, ms=ms, marker_names=self.hand.marker_names,
                           seen=self.stats.triangulated.copy(), registered=self.registered,
                           t_cams=(frame.t_left, frame.t_right), skew_ms=self.delay_ms)

    def _adapt_colors(self, left: Image, right: Image, errors: FloatArray) -> None:
        """Let each adaptive colour model learn from the markers this frame's geometry confirmed.

        Confirmed (``ADAPT_MAX_ERROR_M``): the stereo assignment chose the blob in
        that camera, the pair was triangulated, and the IK fits the marker; a
        colour alone never confirms anything. A partly covered marker (its centre
        corrected) is left out. The cameras learn in turn, one per frame.
        """
        found = self.stats.candidates
        if found is None or not self.registered:
            return
        confirmed = self.stats.triangulated & (errors <= ADAPT_MAX_ERROR_M)  # NaN compares False
        chosen = (self._assignment.index_left, self._assignment.index_right)
        for camera, (colors, image, candidates, index) in enumerate(
                zip(self.colors, (left, right), found, chosen, strict=True)):
            # the cameras take turns, one a frame: colours drift over seconds, and learning costs about what labelling
            if not isinstance(colors, ChromaModel) or self._frames % 2 != camera:
                continue
            # a partly covered marker's box holds what covers it too
            covered = self._partial[camera].corrected if self._partial is not None else np.zeros(len(index), bool)
            boxes = [(k, candidates.accepted[k][i].box) for k, i in enumerate(index)
                     if i is not None and confirmed[k] and not covered[k]]
            colors.adapt(image, boxes)

    def _triangulate(self, uv_l: FloatArray, uv_r: FloatArray) -> tuple[FloatArray, BoolArray]:
        """(6, 3) points [m, left camera] and (6,) valid: the checked triangulation of this frame's pairs.

        A pair the assignment triangulated unchanged (not corrected, not filled
        in, not moved to the other camera's instant) keeps its point and is only
        held to the tracker's thresholds; the others are triangulated here.
        """
        cfg = self.config
        n = len(uv_l)
        # numpy's stubs type .all(axis=...) as "bool or array"
        both: BoolArray = np.isfinite(uv_l).all(axis=1) & np.isfinite(uv_r).all(axis=1)  # type: ignore[assignment]
        points: FloatArray = np.full((n, 3), np.nan)
        valid: BoolArray = np.zeros(n, np.bool_)
        redo = both
        chosen = self._assignment if self._candidates is not None else None
        if chosen is not None and chosen.epipolar_px is not None and chosen.reprojection_px is not None:
            same = (both & np.isfinite(chosen.points[:, 0]) & (uv_l == chosen.uv_left).all(axis=1)
                    & (uv_r == chosen.uv_right).all(axis=1))
            ok = (same & (chosen.epipolar_px <= cfg.max_epipolar_px)
                  & (chosen.reprojection_px <= cfg.max_reprojection_px))
            points[ok], valid[ok] = chosen.points[ok], True
            redo = both & ~same
        if redo.any():
            tri = self.rig.triangulate_checked(uv_l[redo], uv_r[redo], max_reprojection_px=cfg.max_reprojection_px,
                                               max_epipolar_px=cfg.max_epipolar_px)
            points[redo], valid[redo] = tri.points, tri.valid
        return points, valid

    def _remember(self, points_cam: FloatArray, valid: BoolArray) -> None:
        """Keep this frame's markers for the next frame's predictions and the frame's stats."""
        s = self.stats
        s.triangulated = valid  # seen in both images (or filled in) and consistent
        s.points_cam = points_cam
        if self._candidates is None:
            s.rejected = s.seen_left & s.seen_right & ~valid
            s.assignment_reasons = tuple(None if v else (assignment.NO_EPIPOLAR if r is None else r)
                                         for v, r in zip(valid.tolist(), s.assignment_reasons, strict=True))
        else:
            assert s.candidates is not None
            both = np.array([bool(a) and bool(b) for a, b in zip(s.candidates[0].accepted,
                                                                 s.candidates[1].accepted, strict=True)])
            s.rejected = both & ~valid
            # assigned, and still not triangulated: too little of it in view, or the corrected pair failed
            partly = (np.isfinite(s.uv_left[:, 0]) & ~s.seen_left) | (np.isfinite(s.uv_right[:, 0]) & ~s.seen_right)
            s.assignment_reasons = tuple(
                None if v else r if r is not None else TOO_LITTLE if p else assignment.NO_EPIPOLAR
                for v, r, p in zip(valid.tolist(), s.assignment_reasons, partly.tolist(), strict=True))
        self._prev_cam, self._last_cam = self._last_cam, points_cam
        self._last_seen[valid] = self._frames
        if valid.any():
            self._last_any = self._frames
            self.ever_triangulated = True
        self._recent.append(points_cam)
        self._frames += 1

    def _confirm(self, valid: BoolArray) -> None:
        """Tell the candidate detectors which blobs were used, and whether the background may learn now.

        It may while the hand moves (some marker moved more than ``MOVING_M``
        over the last ``MOVING_FRAMES`` frames) or no marker is in view, never
        during the neutral-pose hold.
        """
        if self._candidates is None:
            return
        holding = not self.registered and self._registrar.hold.collected > 0
        moved = np.linalg.norm(self._recent[-1] - self._recent[0], axis=1)
        moving = bool(np.any(moved > MOVING_M))  # NaN (not seen at both ends) compares False
        learning = not holding and (moving or not valid.any())
        self._candidates[0].confirm(self._chosen_uv[0], learning)
        self._candidates[1].confirm(self._chosen_uv[1], learning)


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
