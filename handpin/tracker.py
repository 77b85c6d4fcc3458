"""The per-frame pipeline: stereo images in, joint angles out.

:class:`Tracker` composes the stages of the data flow in their order (detect,
delay, fill occlusions, triangulate, register, IK, learn colours, smooth).
Each stage owns its own state (``handpin/stages/``); the tracker owns the
order and the frame's statistics. It does no I/O: a program feeds it
:class:`~handpin.io.capture.StereoFrame` objects and sends each
:class:`~handpin.io.frame.FrameRecord` wherever it wants. The steps are
described in ``docs/tracking.md``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import numpy as np

from handpin.io.frame import ONE, PREDICTED, SEEN, FrameRecord
from handpin.registration.proportions import registration_shape
from handpin.registration.registrar import OFF_REASON, NeutralRegistrar, check_registration_fits
from handpin.stages.camera_delay import DelayCorrection
from handpin.stages.color_learning import ColorLearner
from handpin.stages.config import SmoothingConfig, TrackerConfig
from handpin.stages.one_image import OneImageRays, rays_in_model, single_image_rays
from handpin.stages.pose import PoseSolver
from handpin.stages.prediction import MarkerPredictor
from handpin.stages.stereo_markers import StereoMarkerDetector
from handpin.stages.triangulation import rejected_and_reasons, swapped_points, triangulate_pairs
from handpin.vision import assignment
from handpin.vision.colors import Colors, per_camera
from handpin.vision.occlusion import OcclusionFilter

if TYPE_CHECKING:
    from handpin.io.capture import StereoFrame
    from handpin.model import HandModel
    from handpin.registration.neutral_fit import RegistrationFit
    from handpin.registration.similarity import Registration
    from handpin.stages.prediction import Prediction
    from handpin.stages.stereo_markers import Sighting
    from handpin.types import BoolArray, FloatArray, Image
    from handpin.vision.candidate import CameraCandidates
    from handpin.vision.stereo import StereoRig

__all__ = ["STAGES", "SWAPPED_MESSAGE", "FrameStats", "SmoothingConfig", "Tracker", "TrackerConfig"]

STAGES = ("detect", "triangulate", "register", "ik", "filter", "total")
SWAPPED_MESSAGE = "the cameras look swapped: give them in the other order, e.g. --cams RIGHT LEFT"
# The neutral-pose hold and its fit may do without this many markers (one hidden, unsteady, or off while the others
# fit: a marker in front of a blob of its colour); never more, so a registration rests on at least five.
SPARE_MARKERS = 1


@dataclass
class FrameStats:
    """What the last frame did, for status lines and tests (not part of the output format).

    Attributes:
        seen_left, seen_right: (6,) a blob was taken as the marker in that image
            (before the occlusion fill-in).
        triangulated: (6,) the marker has a 3-D point (seen in both images, or
            filled in for a short occlusion, and the pair is consistent).
        rejected: (6,) the marker had blobs in both images but no consistent pair.
        filled: (6,) triangulated from a centroid that a camera's occlusion filter
            filled in (the record's ``predicted``), not from both images.
        one: (6,) placed from one image on its ray at the predicted depth (the record's ``one``;
            :mod:`handpin.stages.one_image`).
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
    filled: BoolArray = field(default_factory=lambda: np.zeros(6, bool))
    one: BoolArray = field(default_factory=lambda: np.zeros(6, bool))
    points_cam: FloatArray = field(default_factory=lambda: np.full((6, 3), np.nan))
    uv_left: FloatArray = field(default_factory=lambda: np.full((6, 2), np.nan))
    uv_right: FloatArray = field(default_factory=lambda: np.full((6, 2), np.nan))
    candidates: tuple[CameraCandidates, CameraCandidates] | None = None
    assignment_reasons: tuple[str | None, ...] = (assignment.NOT_SEEN,) * 6
    iterations: int = 0
    converged: bool = False

    def drop(self, markers: BoolArray) -> None:
        """Take back the ``markers`` (6,) as measured: the IK refused their filled-in points."""
        self.filled, self.triangulated = self.filled & ~markers, self.triangulated & ~markers
        self.points_cam[markers] = np.nan

    def missing(self, names: tuple[str, ...]) -> list[str]:
        """Per marker (of ``names``) not triangulated, or placed from one image, the cameras that lacked it."""
        out: list[str] = []
        for k, name in enumerate(names):
            if self.triangulated[k] and not self.one[k]:  # one placed from one image still lacks the other
                continue
            cameras = [c for c, seen in (("L", self.seen_left[k]), ("R", self.seen_right[k])) if not seen]
            out.extend([f"{name} {c}" for c in cameras] or [name])
        return out


class Tracker:
    """Stereo frames -> :class:`FrameRecord` (joint angles, markers, residuals, timings).

    Args:
        hand: the :class:`~handpin.model.HandModel` to fit.
        rig: the calibrated :class:`~handpin.vision.stereo.StereoRig`.
        colors: the marker colours: a :class:`~handpin.vision.chroma.ChromaModel` (the
            CLI's default; copied per camera, each copy follows its camera's exposure
            and white balance from the markers the geometry confirms) or a fixed
            :class:`~handpin.vision.lut.ColorLUT`.
        registration: camera -> model transform; None = estimate it from the
            neutral-pose hold at the start.
        config: :class:`TrackerConfig`.
        log: called with a one-line message on events (registration waiting,
            refused, done; cameras that look swapped).

    Attributes:
        colors: (left, right) the cameras' colour models.
        stats: :class:`FrameStats` of the last frame.
        ever_triangulated: some marker was triangulated in some frame so far.
    """

    def __init__(
        self,
        hand: HandModel,
        rig: StereoRig,
        colors: Colors,
        registration: Registration | None = None,
        config: TrackerConfig | None = None,
        log: Callable[[str], None] | None = None,
    ) -> None:
        check_registration_fits(registration, hand)
        self.hand = hand
        self.rig = rig
        self.colors = per_camera(colors)  # (left, right)
        self.config = cfg = config or TrackerConfig()
        self.log: Callable[[str], None] = log or (lambda message: None)
        self.registration = registration
        self.registration_fit: RegistrationFit | None = None
        self.ever_triangulated = False
        self.stats = FrameStats()
        self._delay = DelayCorrection(rig, cfg.delay, cfg.working_range[0])
        # a ball on the skin: its centre is marker_offset from it
        self._markers = StereoMarkerDetector(rig, self.colors, cfg, 2.0 * hand.marker_offset, self._delay)
        self._occlusion = [OcclusionFilter(cfg.occlusion, cfg.max_gap) for _ in range(2)]
        self._predictor = MarkerPredictor(hand)
        self._registrar = NeutralRegistrar(
            hand,
            rig.centres,
            self.log,
            frames=cfg.hold_frames,
            spread=cfg.hold_spread,
            spare=SPARE_MARKERS,
            with_scale=cfg.registration_scale,
            max_rms_mm=cfg.max_registration_rms_mm,
            swap=lambda points: swapped_points(rig, points),
        )
        self._pose = PoseSolver(hand, cfg.ik, cfg.smoothing)
        self._learner = ColorLearner(self.colors)

    @property
    def registered(self) -> bool:
        """A registration exists (given, or estimated from the neutral-pose hold)."""
        return self.registration is not None

    @property
    def registration_problem(self) -> str | None:
        """The last reason a registration was refused (or the cameras look swapped); None if none, or registered."""
        return self._registrar.problem

    @property
    def delay_ms(self) -> float | None:
        """The estimated delay of the right camera behind the left [ms] that every record carries; None if none."""
        return self._delay.delay_ms

    @property
    def q(self) -> FloatArray:
        """The last IK solution (unfiltered), the warm start of the next frame."""
        return self._pose.q.copy()

    def reset(self) -> None:
        """Forget the per-frame state (candidates, background, occlusion history, warm start, filter, delay)."""
        self._markers.reset()
        for o in self._occlusion:
            o.reset()
        self._pose.reset()
        self._delay.reset()
        self._registrar.off = None
        self._predictor.reset()

    def missing(self) -> list[str]:
        """What the last frame lacked, e.g. ``["thumb L", "index R"]`` (a marker whose pair was rejected: alone)."""
        return self.stats.missing(self.hand.marker_names)

    def color_drift(self) -> list[str]:
        """Markers whose colour has left its region in a camera, e.g. ``["index L"]`` (adaptive colours only).

        The colour a confirmed marker was last seen in lies outside what its model
        labels: the camera's white balance or exposure moved it further than the
        model follows. Lock the camera, or recalibrate the colours.
        """
        out = [
            f"{name} {camera}"
            for camera, colors in zip(("L", "R"), self.colors, strict=True)
            for name in colors.drifted()
        ]
        return sorted(out, key=lambda m: (self.hand.marker_names.index(m.split()[0]), m))

    def detect(
        self, left: Image, right: Image, t_cams: tuple[float, float] | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """(6, 2) centroids [px] of the markers in each image, before occlusion filling.

        Fast detection: the candidates of both cameras, assigned to the markers
        (see :mod:`handpin.vision.assignment`). Else the largest blob of each
        colour (the paper). Updates ``stats`` (seen, uv, candidates, reasons).
        ``t_cams``: the images' time stamps [s]; with a delay to compensate, the
        later camera's candidates are then assigned at the earlier camera's instant.
        """
        sighting, _ = self._sight(left, right, t_cams)
        return sighting.uv_left, sighting.uv_right

    def _sight(
        self, left: Image, right: Image, t_cams: tuple[float, float] | None
    ) -> tuple[Sighting, Prediction | None]:
        """:meth:`detect`, returning the whole :class:`~handpin.stages.stereo_markers.Sighting` and the prediction."""
        prediction = self._predictor.predict(self.registration, self._pose.q) if self._markers.uses_prediction else None
        sighting = self._markers.detect(left, right, t_cams, prediction, self.registered)
        if sighting.looks_swapped:
            self._registrar.report(SWAPPED_MESSAGE, self._predictor.frames)
        s = self.stats
        s.candidates, s.assignment_reasons = sighting.candidates, sighting.reasons
        s.uv_left, s.uv_right = sighting.chosen_left, sighting.chosen_right
        # numpy's stubs type .all(axis=...) as "bool or array"; np.all(...) would be typed, and slower
        s.seen_left = np.isfinite(sighting.uv_left).all(axis=1)  # type: ignore[assignment]
        s.seen_right = np.isfinite(sighting.uv_right).all(axis=1)  # type: ignore[assignment]
        return sighting, prediction

    def step(self, frame: StereoFrame) -> FrameRecord:
        """Process one :class:`~handpin.io.capture.StereoFrame`."""
        t0 = time.perf_counter()
        sighting, prediction = self._sight(frame.left, frame.right, (frame.t_left, frame.t_right))
        uv_l, uv_r = sighting.uv_left, sighting.uv_right
        t_delay = time.perf_counter()
        # the delay's estimate from the tracks of the chosen centroids, before any fill-in
        self._delay.update(uv_l, uv_r, frame.t_left, frame.t_right, self._predictor.frames)
        t_occlusion = time.perf_counter()
        uv_l = self._occlusion[0].update(uv_l, frame.t_left)  # each camera predicts on its own clock
        uv_r = self._occlusion[1].update(uv_r, frame.t_right)
        t1 = time.perf_counter()
        uv_l, uv_r = self._delay.compensate(uv_l, uv_r)  # the later camera's centroids to the earlier one's instant
        points_cam, valid, rays = self._triangulate(sighting, uv_l, uv_r, prediction)
        reacquired = self._predictor.outside_gate(prediction, points_cam) & ~self.stats.one & ~self.stats.filled
        t2 = time.perf_counter()
        self._register(points_cam)
        self._confirm(valid)
        t3 = time.perf_counter()
        targets, errors = self._solve(points_cam, rays, reacquired)
        t4 = time.perf_counter()
        if self.registered:
            self._learner.learn(
                self._predictor.frames,
                (frame.left, frame.right),
                sighting,
                self.stats.triangulated & ~self.stats.one,
                errors,
            )
        t_adapted = time.perf_counter()
        q_out = self._pose.q if self.registration is None else self._pose.output(frame.t)
        t5 = time.perf_counter()

        estimating = t_occlusion - t_delay  # the delay's estimate counts as part of the stereo step
        adapting = t_adapted - t4  # the colour models' learning counts as part of detection
        ms = {
            "detect": (t1 - t0 - estimating + adapting) * 1e3,
            "triangulate": (t2 - t1 + estimating) * 1e3,
            "register": (t3 - t2) * 1e3,
            "ik": (t4 - t3) * 1e3,
            "filter": (t5 - t_adapted) * 1e3,
            "total": (t5 - t0) * 1e3,
        }
        ms["latency"] = (time.monotonic() - frame.t_capture) * 1e3  # capture to output
        return self._record(frame, q_out, targets, errors, ms)

    def _triangulate(
        self, sighting: Sighting, uv_l: FloatArray, uv_r: FloatArray, prediction: Prediction | None
    ) -> tuple[FloatArray, BoolArray, OneImageRays | None]:
        """This frame's checked 3-D points [m, left camera] and which are valid; into the stats and the history."""
        cfg = self.config
        points_cam, valid = triangulate_pairs(
            self.rig, uv_l, uv_r, sighting.assignment, cfg.max_reprojection_px, cfg.max_epipolar_px
        )
        # a marker one camera saw takes that image's ray, even where the other camera's fill-in triangulated it
        st, filled = self.stats, self._occlusion[0].predicted | self._occlusion[1].predicted
        seen = (st.seen_left, st.seen_right)
        rays = single_image_rays(self.rig, uv_l, uv_r, seen, valid & ~filled, prediction, sighting.depth_range)
        if rays is not None:
            points_cam[rays.valid], valid[rays.valid] = rays.near[rays.valid], True
        off = self._registrar.still_off(points_cam, valid)
        self._remember(sighting, points_cam, valid, rays.valid if rays is not None else np.zeros(len(valid), bool))
        if off is not None:
            reasons = list(self.stats.assignment_reasons)
            reasons[off] = OFF_REASON
            self.stats.assignment_reasons = tuple(reasons)
        return points_cam, valid, rays

    def _record(
        self, frame: StereoFrame, q: FloatArray, targets: FloatArray, errors: FloatArray, ms: dict[str, float]
    ) -> FrameRecord:
        """The frame's :class:`FrameRecord`; its keypoints from the hand and registration of now, at ``q``."""
        keypoints = None
        if self.registration is not None:
            keypoints = self.registration.inverse_apply(self.hand.keypoint_positions(q))
        measured: list[bool] = np.all(np.isfinite(targets), axis=1).tolist()
        states = tuple(
            (PREDICTED if filled else ONE if one else SEEN) if m else None
            for m, filled, one in zip(measured, self.stats.filled.tolist(), self.stats.one.tolist(), strict=True)
        )
        return FrameRecord(
            frame=frame.index,
            t=frame.t,
            q=q,
            joint_names=self.hand.joint_names,
            markers=targets,
            marker_error=errors,
            ms=ms,
            marker_names=self.hand.marker_names,
            seen=self.stats.triangulated.copy(),
            registered=self.registered,
            t_cams=(frame.t_left, frame.t_right),
            skew_ms=self.delay_ms,
            keypoints=keypoints,
            marker_state=states,
        )

    def _remember(self, sighting: Sighting, points_cam: FloatArray, valid: BoolArray, one: BoolArray) -> None:
        """This frame's markers into the stats and the predictor's history."""
        s = self.stats
        s.triangulated = valid  # seen in both images (or filled in, or placed from one) and consistent
        s.one = one
        s.filled = valid & ~one & (self._occlusion[0].predicted | self._occlusion[1].predicted)
        s.points_cam = points_cam
        # a marker placed from one image keeps the reason it has no pair
        s.rejected, s.assignment_reasons = rejected_and_reasons(sighting, s.seen_left, s.seen_right, valid & ~one)
        # a marker placed from one image has the prediction's depth: its history is the model's, not a track
        self._predictor.remember(np.where(one[:, None], np.nan, points_cam), valid & ~one)
        self.ever_triangulated = self.ever_triangulated or bool(valid.any())

    def _register(self, points_cam: FloatArray) -> None:
        """While unregistered: add the frame to the neutral-pose hold; on a fit, register and restart the IK."""
        if self.registration is not None:
            return
        fit = self._registrar.add(points_cam, self._predictor.frames, self.stats.assignment_reasons)
        if fit is not None:
            self.registration, self.registration_fit = fit.registration, fit
            shape = registration_shape(fit.registration)
            if shape is not None and shape != self.hand.shape:  # track with the hand's coarse proportions
                from handpin.model import load_hand

                self.hand = load_hand(shape=shape)
                self._predictor.use_hand(self.hand)
                self._pose = PoseSolver(self.hand, self.config.ik, self.config.smoothing)
            self._pose.restart()

    def _confirm(self, valid: BoolArray) -> None:
        """Tell the detector whether the background may learn now.

        It may while the hand moves or no marker is in view, never during the neutral-pose hold.
        """
        holding = not self.registered and self._registrar.hold.collected > 0
        learning = not holding and (self._predictor.moving() or not valid.any())
        self._markers.confirm(learning)

    def _solve(
        self, points_cam: FloatArray, rays: OneImageRays | None, reacquired: BoolArray
    ) -> tuple[FloatArray, FloatArray]:
        """The IK of this frame's markers (one-image ones on their rays): (6, 3) targets [m, model], (6,) errors [m].

        Like a filled-in marker, one found again in its finger's reach but outside its gate (``reacquired``) is a
        guess: the model refuses it if it cannot meet it (a wall's blob beside the hand, not the finger).
        """
        if self.registration is None:
            n = len(self.hand.marker_names)
            self.stats.iterations, self.stats.converged = 0, False
            return np.full((n, 3), np.nan), np.full(n, np.nan)
        reg = self.registration
        targets = reg.apply(points_cam)
        model_rays = None if rays is None or not rays.valid.any() else rays_in_model(reg, rays)
        guessed = self.stats.filled | reacquired
        result = self._pose.solve(targets, model_rays, guessed)
        dropped = guessed & ~np.isfinite(targets).all(axis=1)  # a filled-in or reacquired marker the model refused
        self.stats.drop(dropped)
        self._predictor.forget_lost(dropped)
        if model_rays is not None:
            one = rays.valid  # type: ignore[union-attr]  # model_rays only with rays
            self.stats.points_cam[one] = reg.inverse_apply(targets[one])  # their points: the IK's
        self.stats.iterations, self.stats.converged = result.iterations, result.converged
        return targets, result.marker_error
