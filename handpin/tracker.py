"""The per-frame pipeline: stereo images in, joint angles out.

:class:`Tracker` composes the steps of the data flow (detect, fill occlusions,
triangulate, register, CCD IK, smooth) and owns the only per-frame state. It
does no I/O: a program feeds it :class:`~handpin.io.capture.StereoFrame` objects
and sends each :class:`~handpin.io.frame.FrameRecord` wherever it wants. The
steps are described in ``docs/tracking.md``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from handpin.exceptions import InputError
from handpin.filters import OneEuroFilter
from handpin.hold import NeutralHold
from handpin.ik.ccd import CCDConfig, solve_ccd
from handpin.io.frame import FrameRecord
from handpin.registration import Registration, RegistrationFit, estimate_registration
from handpin.vision.blobs import find_markers
from handpin.vision.lut import ColorLUT
from handpin.vision.markers import REFRESH_EVERY, MarkerDetector
from handpin.vision.occlusion import OcclusionFilter, OcclusionPolicy
from handpin.vision.partial import PartialMarkers

if TYPE_CHECKING:
    from handpin.io.capture import StereoFrame
    from handpin.model import HandModel
    from handpin.types import BoolArray, FloatArray, Image
    from handpin.vision.stereo import StereoRig

STAGES = ("detect", "triangulate", "register", "ik", "filter", "total")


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
        fast_detection: windowed OpenCV detection (True) or the full-table lookup
            of every pixel (the paper); both give the same centroids.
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
        ik: the CCD configuration (None = handpin's default, with priors).
        smoothing: One Euro filter on the output q, or None.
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
    ik: CCDConfig | None = None
    smoothing: SmoothingConfig | None = None

    def __post_init__(self) -> None:
        if not (self.max_reprojection_px > 0 and self.max_epipolar_px > 0):
            raise InputError("max_reprojection_px and max_epipolar_px must be positive pixels, got "
                             f"{self.max_reprojection_px!r} and {self.max_epipolar_px!r}")
        OcclusionFilter(self.occlusion, self.max_gap)  # validates both

    @classmethod
    def paper(cls, **overrides: Any) -> TrackerConfig:
        """Fujiki et al. 2004: full-table lookup, previous centroid on occlusion, plain CCD."""
        base = cls(fast_detection=False, partial_markers=False, occlusion=OcclusionPolicy.PREVIOUS.value, max_gap=None,
                   ik=CCDConfig.paper(), smoothing=None)
        return replace(base, **overrides)


@dataclass
class FrameStats:
    """What the last frame did, for status lines and tests (not part of the output format)."""

    seen_left: BoolArray = field(default_factory=lambda: np.zeros(6, bool))
    seen_right: BoolArray = field(default_factory=lambda: np.zeros(6, bool))
    triangulated: BoolArray = field(default_factory=lambda: np.zeros(6, bool))
    rejected: BoolArray = field(default_factory=lambda: np.zeros(6, bool))
    iterations: int = 0
    converged: bool = False


def _check_registration_fits(registration: Registration | None, hand: HandModel) -> None:
    """A registration fitted to another model (side, hand length) would map the markers wrongly."""
    if registration is None:
        return
    if registration.side is not None and registration.side != hand.side:
        raise InputError(f"the registration was fitted to a {registration.side} hand, the model is a {hand.side} "
                         "hand; use the same side or register again")
    if registration.hand_length is not None and abs(registration.hand_length - hand.hand_length) > 1e-6:
        raise InputError(f"the registration was fitted to a model with hand_length {registration.hand_length:.3f} m, "
                         f"the model has {hand.hand_length:.3f} m; use the same hand length or register again")


class Tracker:
    """Stereo frames -> :class:`FrameRecord` (joint angles, markers, residuals, timings).

    Args:
        hand: the :class:`~handpin.model.HandModel` to fit.
        rig: the calibrated :class:`~handpin.vision.stereo.StereoRig`.
        lut: the marker :class:`~handpin.vision.lut.ColorLUT`.
        registration: camera -> model transform; None = estimate it from the
            neutral-pose hold at the start.
        config: :class:`TrackerConfig`.
        log: called with a one-line message on events (registration waiting / done).
    """

    def __init__(self, hand: HandModel, rig: StereoRig, lut: ColorLUT, registration: Registration | None = None,
                 config: TrackerConfig | None = None, log: Callable[[str], None] | None = None) -> None:
        _check_registration_fits(registration, hand)
        self.hand = hand
        self.rig = rig
        self.lut = lut
        self.config = config or TrackerConfig()
        self.log: Callable[[str], None] = log or (lambda message: None)
        self.registration = registration
        self.registration_fit: RegistrationFit | None = None
        self.stats = FrameStats()
        cfg = self.config
        self._ik_config = cfg.ik or CCDConfig()
        # the two cameras refresh their whole-frame search in different frames
        self._detectors = [MarkerDetector(lut, refresh_offset=k * (REFRESH_EVERY // 2)) for k in range(2)] \
            if cfg.fast_detection else None
        self._partial = [PartialMarkers(lut) for _ in range(2)] if cfg.partial_markers else None
        self._occlusion = [OcclusionFilter(cfg.occlusion, cfg.max_gap) for _ in range(2)]
        self._hold = NeutralHold(cfg.hold_frames, cfg.hold_spread)
        self._filter = None if cfg.smoothing is None else OneEuroFilter(
            cfg.smoothing.min_cutoff, cfg.smoothing.beta, cfg.smoothing.d_cutoff)
        self._q = hand.neutral()
        self._announced = False

    @property
    def registered(self) -> bool:
        """A registration exists (given, or estimated from the neutral-pose hold)."""
        return self.registration is not None

    @property
    def q(self) -> FloatArray:
        """The last IK solution (unfiltered), the warm start of the next frame."""
        return self._q.copy()

    def reset(self) -> None:
        """Forget the per-frame state (detector windows, occlusion history, warm start, filter)."""
        for d in self._detectors or ():
            d.reset()
        for o in self._occlusion:
            o.reset()
        for p in self._partial or ():
            p.reset()
        if self._filter is not None:
            self._filter.reset()
        self._q = self.hand.neutral()

    def detect(self, left: Image, right: Image) -> tuple[FloatArray, FloatArray]:
        """(6, 2) centroids [px] in each image, before occlusion filling."""
        self.rig.check_image_size(left, "left")
        self.rig.check_image_size(right, "right")
        if self._detectors is None:  # the paper: the full table looked up at every pixel
            detections = [find_markers(self.lut.label_reference(image)) for image in (left, right)]
        else:
            detections = [d.detect_full(image) for d, image in zip(self._detectors, (left, right), strict=True)]
        if self._partial is None:
            return detections[0].centroids, detections[1].centroids
        return self._partial[0].apply(left, detections[0]), self._partial[1].apply(right, detections[1])

    def step(self, frame: StereoFrame) -> FrameRecord:
        """Process one :class:`~handpin.io.capture.StereoFrame`."""
        cfg = self.config
        t0 = time.perf_counter()
        uv_l, uv_r = self.detect(frame.left, frame.right)
        # numpy's stubs type .all(axis=...) as "bool or array"; np.all(...) would be typed, and slower
        self.stats.seen_left = np.isfinite(uv_l).all(axis=1)  # type: ignore[assignment]
        self.stats.seen_right = np.isfinite(uv_r).all(axis=1)  # type: ignore[assignment]
        uv_l = self._occlusion[0].update(uv_l)
        uv_r = self._occlusion[1].update(uv_r)
        t1 = time.perf_counter()

        tri = self.rig.triangulate_checked(uv_l, uv_r, max_reprojection_px=cfg.max_reprojection_px,
                                           max_epipolar_px=cfg.max_epipolar_px)
        points_cam = tri.points
        both = np.isfinite(uv_l).all(axis=1) & np.isfinite(uv_r).all(axis=1)
        self.stats.triangulated = tri.valid  # seen in both images and consistent
        self.stats.rejected = both & ~tri.valid
        t2 = time.perf_counter()

        if self.registration is None:
            self._register_from_hold(points_cam)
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
        q_out = self._q if self._filter is None or registration is None else self._filter(self._q, frame.t)
        t5 = time.perf_counter()

        ms = {"detect": (t1 - t0) * 1e3, "triangulate": (t2 - t1) * 1e3, "register": (t3 - t2) * 1e3,
              "ik": (t4 - t3) * 1e3, "filter": (t5 - t4) * 1e3, "total": (t5 - t0) * 1e3}
        return FrameRecord(frame=frame.index, t=frame.t, q=q_out, joint_names=self.hand.joint_names,
                           markers=targets, marker_error=errors, ms=ms, marker_names=self.hand.marker_names,
                           seen=self.stats.triangulated.copy())

    def _register_from_hold(self, points_cam: FloatArray) -> None:
        if not self._announced:
            self.log("registering: hold the hand still in the neutral pose (flat, fingers straight, "
                     "forearm on the table) with all six markers in view")
            self._announced = True
        if not self._hold.add(points_cam):
            return
        fit = estimate_registration(self.hand, self._hold.samples(), with_scale=self.config.registration_scale)
        self.registration, self.registration_fit = fit.registration, fit
        implied = self.hand.hand_length / fit.registration.scale
        self.log(f"registered from {self._hold.collected} frames: residual {fit.rms_mm:.1f} mm RMS, "
                 f"scale {fit.registration.scale:.3f} (your hand is about {implied:.3f} m long)")
        self._q = self.hand.neutral()
