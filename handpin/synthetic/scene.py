"""A synthetic stereo scene: the hand moving in front of the virtual rig, with ground truth.

:class:`SyntheticScene` renders stereo pairs of the hand at given joint angles
over a fixed cluttered background per camera, under slowly varying light, with
sensor noise, and reports for every frame what a perfect tracker would
measure (:class:`FrameTruth`). ``room=`` adds coloured objects in 3-D around
the hand (:mod:`handpin.synthetic.room`), with their truth per frame. :func:`demo_sequence` gives natural motions
that start in the neutral pose (for registration); :func:`write_sequence`
records a sequence as the capture module's two videos plus ``truth.npz`` and
``rig.yaml``.

Everything is reproducible: the background, the light's phases and the noise
depend only on the seed, and frame ``i``'s noise only on (seed, i).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator, Sequence

import cv2
import numpy as np
import pinocchio as pin

from handpin.exceptions import InputError
from handpin.registration.similarity import Registration
from handpin.synthetic.camera_effects import CameraDrift, CameraEffects, interpolate_q
from handpin.synthetic.images import cluttered_background, photo_background
from handpin.synthetic.render import Camera, HandRenderer, Light
from handpin.synthetic.rig import rig_for_hand

if TYPE_CHECKING:
    from handpin.model import HandModel
    from handpin.synthetic.render import View
    from handpin.synthetic.room import Room, RoomClutter
    from handpin.synthetic.room_objects import ClutterTruth
    from handpin.types import ArrayLike, BoolArray, FloatArray, Image, PathLike
    from handpin.vision.stereo import StereoRig

TRUTH_NAME, RIG_NAME = "truth.npz", "rig.yaml"
# the fields of ClutterTruth that truth.npz holds per frame (as clutter_<field>)
_CLUTTER_FIELDS = (
    "centers",
    "markers",
    "uv_left",
    "uv_right",
    "radius_left",
    "radius_right",
    "coverage_left",
    "coverage_right",
)
_NOISE_MARGIN = 32  # [px] a noise field is this much larger than the image; frames take shifted crops
BACKDROP_SHIFT_PX = -12  # [px] the right camera sees a backdrop behind the hand shifted by about its disparity


@dataclass(frozen=True)
class Lighting:
    """How the light changes over a sequence: slowly, smoothly, with seeded phases.

    Attributes:
        base: the mean light (its direction, gain, ambient and marker ambient).
        swing_deg: the light's direction circles this far around the base direction [deg].
        swing_period: one circle [s].
        gain_amplitude: the overall brightness varies in ``base.gain * (1 +- gain_amplitude)``.
        gain_period: one brightness cycle [s].
    """

    base: Light = Light()
    swing_deg: float = 25.0
    swing_period: float = 11.0
    gain_amplitude: float = 0.08
    gain_period: float = 7.0

    def __post_init__(self) -> None:
        if not isinstance(self.base, Light):
            raise InputError(f"Lighting.base must be a Light, got {type(self.base).__name__}")
        if not 0.0 <= self.gain_amplitude < 0.5:
            raise InputError(f"Lighting.gain_amplitude must be in [0, 0.5), got {self.gain_amplitude!r}")
        if not 0.0 <= self.swing_deg < 90.0:
            raise InputError(f"Lighting.swing_deg must be in [0, 90) degrees, got {self.swing_deg!r}")
        for name in ("swing_period", "gain_period"):
            if not getattr(self, name) > 0:
                raise InputError(f"Lighting.{name} must be a positive number of seconds, got {getattr(self, name)!r}")

    def at(self, t: float, phases: Sequence[float] = (0.0, 0.0)) -> Light:
        """The :class:`Light` at time ``t`` [s]; ``phases`` [rad] shift the swing and the gain cycles."""
        d = np.asarray(self.base.direction, dtype=float)
        d /= np.linalg.norm(d)
        a = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(d, a)
        swing, angle = math.radians(self.swing_deg), 2 * math.pi * t / self.swing_period + phases[0]
        direction = math.cos(swing) * d + math.sin(swing) * (math.cos(angle) * a + math.sin(angle) * b)
        gain = self.base.gain * (1.0 + self.gain_amplitude * math.sin(2 * math.pi * t / self.gain_period + phases[1]))
        return replace(self.base, direction=tuple(direction.tolist()), gain=gain)


class SensorNoise:
    """Gaussian sensor noise of ``sigma`` [8-bit levels] per channel and pixel, cheap per frame.

    Drawing a whole image of normal deviates per frame is slow, so one field a
    little larger than the image is drawn once and every frame adds a crop of
    it at a random offset: per frame the noise is Gaussian and independent
    between pixels; frames share shifted copies of one field.
    """

    def __init__(self, rng: np.random.Generator, sigma: float, image_size: Sequence[int]) -> None:
        if not 0.0 <= sigma <= 50.0:
            raise InputError(f"noise sigma must be in [0, 50] 8-bit levels, got {sigma!r}")
        self.sigma = float(sigma)
        w, h = image_size
        self.image_size = (int(w), int(h))
        field = rng.standard_normal((h + _NOISE_MARGIN, w + _NOISE_MARGIN, 3), dtype=np.float32) * np.float32(sigma)
        self._field = np.round(field).astype(np.int16)

    def apply(self, image: Image, rng: np.random.Generator) -> Image:
        """A noisy copy of ``image`` ((H, W, 3) uint8 of ``image_size``)."""
        if self.sigma == 0.0:
            return image
        w, h = self.image_size
        dx, dy = (int(v) for v in rng.integers(0, _NOISE_MARGIN + 1, 2))
        return cv2.add(image, self._field[dy : dy + h, dx : dx + w], dtype=cv2.CV_8U)  # type: ignore[return-value]  # CV_8U


def visible_centroids(view: View) -> FloatArray:
    """(6, 2) [px] the centroid of each marker's pixels in sight in ``view`` (NaN where none is, or no labels).

    Where a partly covered marker's visible part is centred, as the blob of exactly its pixels would be.
    """
    out = np.full((len(view.uv), 2), np.nan)
    if view.labels is None or view.radius_px is None:
        return out
    h, w = view.labels.shape
    for k, ((x, y), r) in enumerate(zip(view.uv, view.radius_px, strict=True)):
        if not (view.coverage[k] > 0 and np.isfinite(x) and np.isfinite(y)):
            continue
        x0, y0 = max(int(np.floor(x - r - 2)), 0), max(int(np.floor(y - r - 2)), 0)
        x1, y1 = min(int(np.ceil(x + r + 3)), w), min(int(np.ceil(y + r + 3)), h)
        rows, cols = np.nonzero(view.labels[y0:y1, x0:x1] == k + 1)
        if len(rows):
            out[k] = (x0 + cols.mean(), y0 + rows.mean())
    return out


@dataclass(frozen=True, eq=False)
class FrameTruth:
    """What a perfect tracker would measure in one stereo frame (``MARKER_NAMES`` order).

    Attributes:
        index, t: frame number and time [s].
        q: (27,) joint angles [rad].
        markers: (6, 3) marker centres [m, model frame].
        keypoints: (21, 3) keypoints, ``hand.keypoint_names`` order [m, model frame].
        markers_camera: (6, 3) marker centres in the left camera frame [m], ``cMm * markers``.
        uv_left, uv_right: (6, 2) true marker centres in each image [px, distorted].
        coverage_left, coverage_right: (6,) fraction of each marker's disc seen, 0..1.
        visible_left, visible_right: (6,) bool, coverage >= ``render.VISIBLE_COVERAGE``.
        radius_left, radius_right: (6,) apparent marker radii in each image [px].
        clutter: where each room object is in this frame (None without a room).
        visible_uv_left, visible_uv_right: (6, 2) [px] the centroid of each marker's pixels in sight
            (NaN where none is; None: not known).
        t_right: when the right image was exposed [s]; ``t`` plus the scene's right-camera delay
            (``q``, ``markers``, ``keypoints`` and ``markers_camera`` are of ``t``, the left
            image's instant; ``uv_right`` and the right camera's coverage are of ``t_right``).
    """

    index: int
    t: float
    q: FloatArray
    markers: FloatArray
    keypoints: FloatArray
    markers_camera: FloatArray
    uv_left: FloatArray
    uv_right: FloatArray
    coverage_left: FloatArray
    coverage_right: FloatArray
    visible_left: BoolArray
    visible_right: BoolArray
    radius_left: FloatArray | None = None
    radius_right: FloatArray | None = None
    clutter: ClutterTruth | None = None
    t_right: float | None = None
    visible_uv_left: FloatArray | None = None
    visible_uv_right: FloatArray | None = None

    def swapped(self) -> FrameTruth:
        """The truth of the same frame with its two images exchanged (left <-> right).

        Only what describes an image moves (``uv_*``, ``coverage_*``, ``visible_*``, ``radius_*``, the
        clutter's); ``markers_camera`` stays in the real left camera's frame.
        """
        return replace(
            self,
            uv_left=self.uv_right,
            uv_right=self.uv_left,
            coverage_left=self.coverage_right,
            coverage_right=self.coverage_left,
            visible_left=self.visible_right,
            visible_right=self.visible_left,
            radius_left=self.radius_right,
            radius_right=self.radius_left,
            visible_uv_left=self.visible_uv_right,
            visible_uv_right=self.visible_uv_left,
            clutter=None if self.clutter is None else self.clutter.swapped(),
        )


class SyntheticScene:
    """The hand in front of a stereo rig: rendered pairs with ground truth.

    Args:
        hand: a :class:`~handpin.model.HandModel`.
        rig, cMm: a :class:`~handpin.vision.stereo.StereoRig` and the placement of the
            model frame in its left camera; default :func:`~handpin.synthetic.rig.rig_for_hand`
            (the virtual rig aimed at this hand's working volume).
        seed: seeds the backgrounds, the light's phases and the noise.
        noise_sigma: sensor noise [8-bit levels]; 0 for none.
        lighting: how the light varies (:class:`Lighting`).
        clutter: a cluttered background per camera (else plain mid grey).
        room: coloured objects in 3-D around the hand (:class:`~handpin.synthetic.room.RoomClutter`),
            or None (the default) for none. The room has its own random stream: a scene with a room
            has the same background, light and noise as the one without.
        effects: how the cameras differ from an ideal synchronised pair
            (:class:`~handpin.synthetic.camera_effects.CameraEffects`: right camera delay, auto exposure and
            white balance drift, vignetting, MJPG), or None (the default) for none. The drift has its own
            random stream.
        backdrop: a (h, w, 3) uint8 BGR photograph behind the hand instead of the clutter (scaled to cover
            the image; the right camera's cut shifted by ``BACKDROP_SHIFT_PX``), or None.
    """

    def __init__(
        self,
        hand: HandModel,
        rig: StereoRig | None = None,
        cMm: pin.SE3 | None = None,
        seed: int = 0,
        noise_sigma: float = 2.0,
        lighting: Lighting = Lighting(),
        clutter: bool = True,
        room: RoomClutter | None = None,
        effects: CameraEffects | None = None,
        backdrop: Image | None = None,
    ) -> None:
        if (rig is None) != (cMm is None):
            raise InputError("give both rig and cMm (the model's placement in its left camera), or neither")
        if rig is None or cMm is None:
            rig, cMm = rig_for_hand(hand)
        self.hand, self.rig, self.cMm, self.seed = hand, rig, cMm, int(seed)
        self.cameras = Camera.stereo_pair(rig, cMm)
        self.lighting = lighting
        self.renderer = HandRenderer(hand)
        rng = np.random.default_rng(self.seed)
        w, h = rig.image_size
        self.backgrounds = tuple(
            cluttered_background(rng, rig.image_size) if clutter else np.full((h, w, 3), 128, np.uint8)
            for _ in range(2)
        )
        if backdrop is not None:  # the same random draws as without: only the backgrounds change
            self.backgrounds = tuple(photo_background(backdrop, rig.image_size, s) for s in (0, BACKDROP_SHIFT_PX))
        self._phases = tuple(rng.uniform(0.0, 2 * math.pi, 2))
        self._noise = tuple(SensorNoise(rng, noise_sigma, rig.image_size) for _ in range(2))
        self.room: Room | None = None
        if room is not None:
            from handpin.synthetic.room import Room, RoomClutter

            if not isinstance(room, RoomClutter):
                raise InputError(f"room must be a RoomClutter or None, got {type(room).__name__}")
            self.room = Room(room, hand, rig, cMm, self.seed)
            self.backgrounds = self.room.paint(self.backgrounds)
        if effects is not None and not isinstance(effects, CameraEffects):
            raise InputError(f"effects must be a CameraEffects or None, got {type(effects).__name__}")
        self.effects = effects if effects is not None and effects.active else None
        self.drift: tuple[CameraDrift, CameraDrift] | None = None  # (left, right) with the effects' drift
        if self.effects is not None and self.effects.drift is not None:
            drift_rng = np.random.default_rng((self.seed, 0xD21F7))  # its own stream: nothing else changes
            self.drift = (CameraDrift(self.effects.drift, drift_rng), CameraDrift(self.effects.drift, drift_rng))

    @property
    def right_delay_s(self) -> float:
        """How long after the left camera the right one exposes [s] (0 for a synchronised pair)."""
        return 0.0 if self.effects is None else float(self.effects.right_delay_s)

    def true_registration(self) -> Registration:
        """The exact camera -> model registration of this scene: ``mMc = cMm^-1``, scale 1."""
        R = self.cMm.rotation.T
        return Registration(1.0, R, -R @ self.cMm.translation)

    def render(
        self, q: ArrayLike, index: int = 0, t: float = 0.0, q_right: ArrayLike | None = None
    ) -> tuple[Image, Image, FrameTruth]:
        """``(left, right, truth)`` of the hand at ``q`` as frame ``index`` at time ``t`` [s].

        ``q_right``: the joint angles when the right camera exposes, ``t + right_delay_s``
        (default ``q``; :meth:`frames` interpolates them from the sequence).
        """
        q_checked = self.hand.check_q(q)
        t_right = float(t) + self.right_delay_s
        light = self.lighting.at(t, self._phases)
        balls = None if self.room is None else self.room.balls(t)
        if q_right is None and self.right_delay_s == 0.0:
            views = self.renderer.render_stereo(q_checked, self.cameras, self.backgrounds, light, balls)
        else:
            q_r = q_checked if q_right is None else self.hand.check_q(q_right)
            balls_r = None if self.room is None else self.room.balls(t_right)
            views = (
                self.renderer.render(q_checked, self.cameras[0], self.backgrounds[0], light, balls),
                self.renderer.render(
                    q_r, self.cameras[1], self.backgrounds[1], self.lighting.at(t_right, self._phases), balls_r
                ),
            )
        rng = np.random.default_rng((self.seed, int(index)))
        left, right = (noise.apply(view.image, rng) for noise, view in zip(self._noise, views, strict=True))
        if self.drift is not None:
            left, right = self.drift[0].apply(left, float(t)), self.drift[1].apply(right, t_right)
        if self.effects is not None:
            left, right = self.effects.deliver(left), self.effects.deliver(right)
        markers = self.hand.marker_positions(q_checked)
        truth = FrameTruth(
            index=int(index),
            t=float(t),
            q=q_checked.copy(),
            markers=markers,
            keypoints=self.hand.keypoint_positions(q_checked),
            markers_camera=markers @ self.cMm.rotation.T + self.cMm.translation,
            uv_left=views[0].uv,
            uv_right=views[1].uv,
            coverage_left=views[0].coverage,
            coverage_right=views[1].coverage,
            visible_left=views[0].visible,
            visible_right=views[1].visible,
            radius_left=views[0].radius_px,
            radius_right=views[1].radius_px,
            clutter=None if self.room is None else self._clutter_truth(float(t), t_right, views),
            t_right=t_right,
            visible_uv_left=visible_centroids(views[0]),
            visible_uv_right=visible_centroids(views[1]),
        )
        return left, right, truth

    def _clutter_truth(self, t: float, t_right: float, views: Sequence[View]) -> ClutterTruth:
        """The room's truth: the left image's of ``t``, the right image's of ``t_right``."""
        assert self.room is not None
        truth = self.room.truth(t, views)
        if t_right == t:
            return truth
        right = self.room.truth(t_right, views)
        return replace(
            truth,
            uv_right=right.uv_right,
            radius_right=right.radius_right,
            coverage_right=right.coverage_right,
            visible_right=right.visible_right,
        )

    def frames(self, q_sequence: ArrayLike, fps: float = 30.0) -> Iterator[tuple[int, float, Image, Image, FrameTruth]]:
        """Yield ``(index, t, left, right, truth)`` for each row of ``q_sequence`` (F, 27); t = index / fps.

        With a right-camera delay the right image shows the joint angles interpolated at
        ``t + right_delay_s`` (:func:`~handpin.synthetic.camera_effects.interpolate_q`).
        """
        if not fps > 0:
            raise InputError(f"fps must be a positive number of frames per second, got {fps!r}")
        qs = np.asarray(q_sequence, dtype=float)
        if qs.ndim != 2 or qs.shape[1] != self.hand.nq:
            raise InputError(f"q_sequence must be (F, {self.hand.nq}) joint angles in rad, got shape {qs.shape}")
        delay = self.right_delay_s
        for index, q in enumerate(qs):
            t = index / fps
            q_right = interpolate_q(qs, fps, t + delay) if delay else None
            left, right, truth = self.render(q, index, t, q_right)
            yield index, t, left, right, truth


def demo_sequence(
    hand: HandModel, seconds: float = 20.0, fps: float = 30.0, seed: int = 0, neutral_hold: float = 1.0
) -> FloatArray:
    """Natural motions (grasp, tapping, opposition, wrist, forearm) after a neutral hold: (F, 27) [rad]."""
    from handpin.synthetic.motions import natural_sequence

    return natural_sequence(hand, seconds, fps, np.random.default_rng(seed), neutral_hold=neutral_hold)


def write_sequence(
    directory: PathLike,
    scene: SyntheticScene,
    q_sequence: ArrayLike,
    fps: float = 30.0,
    codec: str = "HFYU",
    overwrite: bool = False,
) -> Path:
    """Record a sequence to ``directory``: the two videos, ``rig.yaml`` and ``truth.npz``.

    left.avi, right.avi and timestamps.csv are written by
    :class:`~handpin.io.recording.StereoRecorder` (the default HuffYUV is
    lossless, and large on noisy frames); ``rig.yaml`` is the scene's rig.

    ``truth.npz`` holds per frame (F leading): ``t`` [s], ``q`` [rad],
    ``markers``, ``keypoints`` [m, model frame], ``markers_camera`` [m, left
    camera], ``uv_left``, ``uv_right`` [px], ``coverage_*``, ``visible_*``,
    ``radius_*`` [px], ``t_right`` [s, the right image's instant]; and
    ``cMm`` (4, 4), ``joint_names``, ``marker_names``, ``keypoint_names``.
    With a room it also holds the clutter's per frame (``clutter_centers``,
    ``clutter_markers``, ``clutter_uv_*``, ``clutter_radius_*``,
    ``clutter_coverage_*``) and ``clutter_kinds``, ``clutter_sizes``.
    Returns the path of ``truth.npz``.
    """
    from handpin.io.capture import StereoFrame
    from handpin.io.recording import StereoRecorder

    fields = [f for f in FrameTruth.__dataclass_fields__ if f not in ("index", "clutter")]
    rows: dict[str, list[Any]] = {f: [] for f in fields}
    if scene.room is not None:
        rows.update({f"clutter_{f}": [] for f in _CLUTTER_FIELDS})
    with StereoRecorder(directory, fps, scene.rig.image_size, codec=codec, overwrite=overwrite) as recorder:
        for index, t, left, right, truth in scene.frames(q_sequence, fps):
            recorder.write(StereoFrame(index, t, left, right))
            for f in fields:
                rows[f].append(getattr(truth, f))
            if truth.clutter is not None:
                for f in _CLUTTER_FIELDS:
                    rows[f"clutter_{f}"].append(getattr(truth.clutter, f))
    folder = Path(directory)
    scene.rig.save(folder / RIG_NAME)
    path = folder / TRUTH_NAME
    _save_truth(path, rows, scene)
    return path


def _save_truth(path: Path, rows: dict[str, list[Any]], scene: SyntheticScene) -> None:
    """Write ``truth.npz`` (see :func:`write_sequence`): the per-frame ``rows`` and what holds for every frame."""
    arrays: dict[str, Any] = {f: np.array(v) for f, v in rows.items()}
    if scene.room is not None:
        arrays["clutter_kinds"] = np.array([o.kind for o in scene.room.objects])
        arrays["clutter_sizes"] = np.array([o.size for o in scene.room.objects])
    np.savez_compressed(
        path,
        **arrays,
        cMm=scene.cMm.homogeneous,
        joint_names=np.array(scene.hand.joint_names),
        marker_names=np.array(scene.hand.marker_names),
        keypoint_names=np.array(scene.hand.keypoint_names),
    )
