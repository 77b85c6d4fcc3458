"""A recorded run replayed in the meshcat viewer: one animation clip of the live view's scene, frame by frame.

:func:`build_clip` turns poses and measured markers per frame into the placement of every node
the live view moves (:class:`~handpin.viz.drawing.NodePlacer`: joint nodes, marker spheres,
residual lines), as meshcat animation tracks; :class:`ReplayView` serves the scene with that clip,
so the browser's animation panel plays, pauses, scrubs (its time slider) and changes the speed
(its ``timeScale``). The arrays come from the caller (reading a poses file is ``cli/view.py``'s
job). See docs/viewer.md, "Replay".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from handpin.exceptions import InputError
from handpin.viz.camera import ViewCamera
from handpin.viz.drawing import ROOT, NodePlacer, check_markers, ready_js

if TYPE_CHECKING:
    import meshcat

    from handpin.model import HandModel
    from handpin.types import ArrayLike, FloatArray, Image
    from handpin.viz.browser import Page
    from handpin.viz.server import MeshcatServer

PROPERTIES = (("position", "vector3", 3), ("quaternion", "quaternion", 4), ("scale", "vector3", 3))
DISCRETE = 2300  # three.js InterpolateDiscrete: each instant shows one recorded frame, as the live view did
FLOAT32_EXT = 0x17  # the msgpack extension type meshcat's page decodes as a Float32Array
CAMERA_SAMPLES = 60  # frames looked at to centre the view on the motion


def filled_poses(hand: HandModel, q: ArrayLike) -> FloatArray:
    """(F, nq) poses to show [rad]: a row with any NaN (no angles) repeats the last pose, q = 0 before the first."""
    q = np.array(q, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != hand.model.nq:
        raise InputError(f"q must be (frames, {hand.model.nq}) joint angles [rad], got shape {q.shape}")
    last = hand.neutral()
    for k in range(len(q)):
        if np.all(np.isfinite(q[k])):
            last = q[k]
        else:
            q[k] = last
    return q


def quaternions_xyzw(R: FloatArray) -> FloatArray:
    """(N, 4) unit quaternions (x, y, z, w), w >= 0, of (N, 3, 3) rotation matrices (three.js's order)."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    d0, d1, d2 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    # Four candidate forms, each well conditioned where its own component is the largest.
    w = np.stack([1 + d0 + d1 + d2, R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], 1)
    x = np.stack([R[:, 2, 1] - R[:, 1, 2], 1 + d0 - d1 - d2, R[:, 0, 1] + R[:, 1, 0], R[:, 0, 2] + R[:, 2, 0]], 1)
    y = np.stack([R[:, 0, 2] - R[:, 2, 0], R[:, 0, 1] + R[:, 1, 0], 1 - d0 + d1 - d2, R[:, 1, 2] + R[:, 2, 1]], 1)
    z = np.stack([R[:, 1, 0] - R[:, 0, 1], R[:, 0, 2] + R[:, 2, 0], R[:, 1, 2] + R[:, 2, 1], 1 - d0 - d1 + d2], 1)
    forms = np.stack([w, x, y, z], 1)  # (N, form, [w x y z])
    best = np.argmax(np.stack([1 + d0 + d1 + d2, 1 + d0 - d1 - d2, 1 - d0 + d1 - d2, 1 - d0 - d1 + d2], 1), 1)
    wxyz = forms[np.arange(len(R)), best]
    wxyz /= np.linalg.norm(wxyz, axis=1, keepdims=True)
    wxyz *= np.where(wxyz[:, :1] < 0, -1.0, 1.0)
    return wxyz[:, [1, 2, 3, 0]]


def decompose(M: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(N, 4, 4) transforms ``T R S`` (a rotation times a scale along its own axes) -> position, quaternion, scale.

    Returns (N, 3) translations, (N, 4) quaternions (x, y, z, w) and (N, 3) scales, the three
    properties a three.js node is animated by.
    """
    M = np.asarray(M, dtype=np.float64).reshape(-1, 4, 4)
    scale = np.linalg.norm(M[:, :3, :3], axis=1)  # the length of each column
    R = M[:, :3, :3] / np.where(scale > 0, scale, 1.0)[:, None, :]
    return M[:, :3, 3].copy(), quaternions_xyzw(R), scale


@dataclass(frozen=True)
class ReplayClip:
    """The replay's animation: per node of the scene, position, quaternion and scale at every frame.

    Attributes:
        fps: clip frames per second (the recording's rate times the replay speed).
        q: (F, nq) the pose shown at each frame [rad].
        markers: (F, 6, 3) the measured markers [m, model frame], NaN rows = not measured.
        tracks: node path (relative to the scene root) -> property name -> (F, 3 or 4) values.
    """

    fps: float
    q: FloatArray
    markers: FloatArray
    tracks: dict[str, dict[str, FloatArray]] = field(repr=False)

    @property
    def frames(self) -> int:
        """The number of frames in the clip."""
        return len(self.q)

    @property
    def duration(self) -> float:
        """[s] from the first frame to the last at :attr:`fps` (the time slider's range)."""
        return (self.frames - 1) / self.fps

    def time_of(self, k: int) -> float:
        """[s] the clip time at which frame ``k`` (0-based, in the clip) is shown."""
        return k / self.fps

    def lower(self, root_path: str) -> list[dict[str, Any]]:
        """The ``set_animation`` payload: one clip per node, its tracks as Float32Arrays, stepped per frame.

        ``root_path`` is the scene root's meshcat path (``vis[ROOT].path.lower()``).
        """
        import umsgpack

        times = umsgpack.Ext(FLOAT32_EXT, np.arange(self.frames, dtype="<f4").tobytes())  # in frames: fps scales them
        animations = []
        for path, properties in self.tracks.items():
            tracks = [
                {
                    "name": f".{name}",
                    "type": jstype,
                    "times": times,
                    "values": umsgpack.Ext(FLOAT32_EXT, np.ascontiguousarray(properties[name], dtype="<f4").tobytes()),
                    "interpolation": DISCRETE,
                }
                for name, jstype, _ in PROPERTIES
            ]
            animations.append(
                {"path": f"{root_path}/{path}", "clip": {"fps": self.fps, "name": "default", "tracks": tracks}}
            )
        return animations


def build_clip(hand: HandModel, q: ArrayLike, markers: ArrayLike, fps: float) -> ReplayClip:
    """The replay of ``q`` (F, nq) [rad; NaN rows: no angles] and ``markers`` (F, 6, 3) at ``fps`` frames per second.

    Every node is placed as :meth:`HandScene.draw <handpin.viz.drawing.HandScene.draw>` places it
    for that frame: the links by Pinocchio's forward kinematics of the frame's pose (the last pose
    where a frame has none, q = 0 before the first), the markers and residual lines as measured.
    """
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be a positive number of frames per second, got {fps!r}")
    shown = filled_poses(hand, q)
    if len(shown) == 0:
        raise InputError("a replay needs at least one frame")
    measured = check_markers(markers, len(shown))
    placer = NodePlacer(hand)
    matrices = np.array([placer.placements(shown[k], measured[k]) for k in range(len(shown))])  # (F, nodes, 4, 4)
    tracks: dict[str, dict[str, FloatArray]] = {}
    for n, path in enumerate(placer.paths):
        position, quaternion, scale = decompose(matrices[:, n])
        tracks[path] = {"position": position, "quaternion": quaternion, "scale": scale}
    return ReplayClip(float(fps), shown, measured, tracks)


def replay_camera(hand: HandModel, q: FloatArray) -> ViewCamera:
    """The view centred on the pose (of up to CAMERA_SAMPLES evenly spaced ones) whose palm is nearest their mean."""
    picks = np.unique(np.linspace(0, len(q) - 1, min(len(q), CAMERA_SAMPLES)).round().astype(int))
    palms = np.array([hand.keypoints(q[k])["middle_mp"] for k in picks])
    nearest = picks[int(np.argmin(np.linalg.norm(palms - palms.mean(axis=0), axis=1)))]
    return ViewCamera.for_hand(hand, q=q[nearest])


def replay_ready_js(stamp: int, clips: int) -> str:
    """True on the page once the scene's draw ``stamp`` and the replay's ``clips`` node animations have arrived."""
    return f"({ready_js(stamp)}) && viewer.animator.actions.length === {int(clips)}"


def seek_js(seconds: float) -> str:
    """JavaScript that pauses the replay and moves its time slider to ``seconds``, as a user dragging it does."""
    return (
        "(() => { const a = viewer.animator; if (!a.playing) { a.play(); } a.pause(); "
        f"a.time_scrubber.setValue({float(seconds)!r}); return a.time; }})()"
    )


class _Animation:
    """What ``meshcat.Visualizer.set_animation`` sends: anything with ``lower()``."""

    def __init__(self, payload: list[dict[str, Any]]):
        self._payload = payload

    def lower(self) -> list[dict[str, Any]]:
        return self._payload


class ReplayView:
    """A meshcat server showing the hand with a replay clip; :meth:`close` stops it (also ``with``).

    Args:
        hand: the model the poses are of.
        clip: what :func:`build_clip` made for it.
        play: start playing as soon as a page opens (else it waits at the first frame).
        loop: play again from the start at the end, forever (else once).
        camera: the initial view (default :func:`replay_camera`).
    """

    def __init__(
        self, hand: HandModel, clip: ReplayClip, play: bool = True, loop: bool = False, camera: ViewCamera | None = None
    ):
        from handpin.viz.drawing import HandScene
        from handpin.viz.server import MeshcatServer, connect

        self.clip = clip
        self.server: MeshcatServer | None = MeshcatServer()
        self.url = self.server.web_url
        self._vis: meshcat.Visualizer | None = None
        try:
            self._vis = connect(self.server.zmq_url)
            scene = HandScene(hand, self._vis, camera or replay_camera(hand, clip.q))
            self.stamp = scene.draw(clip.q[0], clip.markers[0])  # the first frame, also before the clip arrives
            scene.close()
            payload = clip.lower(self._vis[ROOT].path.lower())
            self._vis.set_animation(_Animation(payload), play=play, repetitions=math.inf if loop else 1)
        except BaseException:
            self.close()
            raise
        self.ready_js = replay_ready_js(self.stamp, len(payload))

    @property
    def running(self) -> bool:
        """True while the server is alive."""
        return self.server is not None and self.server.running

    def pictures(self, page: Page, frames: list[int], prepare_js: str | None = None) -> list[Image]:
        """Screenshots of ``page`` (open on :attr:`url`) with the time slider at each of ``frames`` (in the clip)."""
        for k in frames:
            if not 0 <= k < self.clip.frames:
                raise InputError(f"frame {k} is not in the clip's 0..{self.clip.frames - 1}")
        page.wait_for(self.ready_js, timeout=60.0)
        if prepare_js:
            page.evaluate(prepare_js)
        images = []
        for k in frames:
            page.evaluate(seek_js(self.clip.time_of(k)))
            page.wait_for("true")
            images.append(page.capture())
        return images

    def close(self) -> None:
        """Close the connection and stop the server (idempotent)."""
        if self._vis is not None:
            self._vis.window.zmq_socket.close(linger=0)
            self._vis = None
        if self.server is not None:
            self.server.stop()
            self.server = None

    def __enter__(self) -> ReplayView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
