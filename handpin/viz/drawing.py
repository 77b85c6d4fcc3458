"""What the viewer draws: the hand's skin, the measured markers, the residuals, the cameras.

:class:`HandScene` draws synchronously into a ``meshcat.Visualizer`` that the
caller passes in (no global state): the URDF skin, a sphere per measured
marker in its colour, a line from each model marker to its measurement, and
camera frustums. Each draw ends by publishing its number on a "stamp" node
(:func:`ready_js`). See docs/viewer.md, "The scene".
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Iterable

import numpy as np
import pinocchio as pin

from handpin.exceptions import InputError, ViewerError
from handpin.model import MARKER_NAMES
from handpin.viz.camera import ViewCamera
from handpin.viz.server import REPLY_TIMEOUT_S, import_meshcat
from handpin.viz.wire import TransformWire

if TYPE_CHECKING:
    from types import ModuleType

    import meshcat
    import meshcat.geometry

    from handpin.model import HandModel
    from handpin.types import ArrayLike, FloatArray

# Display colours, RGB in 0..1, in MARKER_NAMES order.
MARKER_RGB = {
    "wrist": (1.00, 1.00, 1.00),
    "thumb": (0.10, 0.30, 1.00),
    "index": (1.00, 0.08, 0.08),
    "middle": (0.10, 0.85, 0.10),
    "ring": (0.10, 0.85, 1.00),
    "little": (1.00, 0.90, 0.05),
}
BACKGROUND_TOP = (0.30, 0.33, 0.37)  # 0..1 RGB; meshcat 0.3.2 takes 0..1 here
BACKGROUND_BOTTOM = (0.12, 0.13, 0.15)
FRUSTUM_RGB = (0.85, 0.85, 0.90)

ROOT = "handpin"  # below meshcat's default "/meshcat" root
STAMP_PATH = "/handpin_stamp"  # a top-level empty node: position.x = number of the last draw
CAMERA_PATH = "/Cameras/default"
CAMERA_OBJECT = "/Cameras/default/rotated/<object>"
SKIN_GROUP = "hand/visuals"  # Pinocchio's MeshcatVisualizer puts the URDF visuals of root node "hand" here
_HIDDEN = np.diag([1e-9, 1e-9, 1e-9, 1.0])  # a transform that shrinks a node to nothing


def rgb_int(rgb: Iterable[float]) -> int:
    """0..1 RGB -> the 0xRRGGBB integer that three.js materials take."""
    r, g, b = (int(round(255 * min(max(float(c), 0.0), 1.0))) for c in rgb)
    return (r << 16) | (g << 8) | b


def ready_js(stamp: int) -> str:
    """A JavaScript condition, true on the meshcat page once draw number ``stamp`` (>= 1) has arrived."""
    if int(stamp) < 1:
        raise InputError(f"draw stamps start at 1, got {stamp!r}")
    return (
        "typeof viewer !== 'undefined' && viewer.connection !== undefined "
        "&& viewer.connection.readyState === 1 "
        f"&& viewer.scene_tree.find({STAMP_PATH.strip('/').split('/')!r}).object.position.x >= {int(stamp)}"
    ).replace("'", '"')


HIDE_PANEL_JS = "document.querySelectorAll('.dg.main').forEach(e => e.style.display = 'none')"
"""JavaScript that hides meshcat's "Open Controls" panel (for clean screenshots)."""


def segment_matrix(start: FloatArray, end: FloatArray) -> FloatArray:
    """4x4 transform taking a unit cylinder along y, centred at 0, onto the segment start -> end (hidden if empty)."""
    d = end - start
    length = float(np.linalg.norm(d))
    if not length > 1e-9:
        return _HIDDEN
    y = d / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = helper - y * float(helper @ y)
    x /= np.linalg.norm(x)
    z = np.array([x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0]])  # x cross y
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = x, y * length, z
    T[:3, 3] = 0.5 * (start + end)
    return T


def _translation(p: ArrayLike) -> FloatArray:
    """4x4 transform: a pure translation by ``p`` (3,)."""
    T = np.eye(4)
    T[:3, 3] = p
    return T


def frustum_segments(K: ArrayLike, image_size: tuple[int, int], depth: float) -> FloatArray:
    """(16, 3) endpoints of the 8 edges of a camera's viewing pyramid [m, camera frame, OpenCV axes].

    ``K`` is the 3x3 intrinsic matrix [px], ``image_size`` (width, height) [px],
    ``depth`` the distance of the far rectangle along +z [m].
    """
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError(f"K must be a finite 3x3 intrinsic matrix with fx, fy > 0, got {K.tolist()!r}")
    width, height = image_size
    if not (width > 0 and height > 0 and depth > 0):
        raise InputError(f"image_size must be positive pixels and depth positive metres, got {image_size!r}, {depth!r}")
    corners = np.array(
        [
            [(u - K[0, 2]) / K[0, 0] * depth, (v - K[1, 2]) / K[1, 1] * depth, depth]
            for u, v in ((0, 0), (width, 0), (width, height), (0, height))
        ]
    )
    apex = np.zeros(3)
    segments = [p for c in corners for p in (apex, c)]
    segments += [p for i in range(4) for p in (corners[i], corners[(i + 1) % 4])]
    return np.array(segments)


def check_camera(
    name: str, mMc: ArrayLike, K: ArrayLike, image_size: tuple[int, int], depth: float
) -> tuple[FloatArray, FloatArray]:
    """Check a camera to draw; returns (mMc as 4x4, the frustum's (16, 3) segment ends in the camera frame).

    Args:
        name: a label for its node (e.g. ``"left"``), no ``/``.
        mMc: 4x4 placement of the camera in the model frame (OpenCV camera axes: z forward, y down).
        K: 3x3 intrinsics [px].
        image_size: (width, height) [px].
        depth: length of the viewing pyramid [m].
    """
    if not isinstance(name, str) or not name or "/" in name:
        raise InputError(f"camera name must be a non-empty string without '/', got {name!r}")
    mMc = np.asarray(mMc, dtype=float)
    if mMc.shape != (4, 4) or not np.all(np.isfinite(mMc)):
        raise InputError(f"mMc must be a finite 4x4 transform (camera in the model frame), got shape {mMc.shape}")
    return mMc, frustum_segments(K, image_size, depth)


class _SkinVisualizer:
    """Loads the URDF visuals with Pinocchio's ``MeshcatVisualizer``, one meshcat node per joint.

    Pinocchio's own ``display`` sends one transform per geometry (46 here); with
    each geometry placed once, at its fixed offset, below a node for its parent
    joint, a draw only moves the joint nodes (27 here).
    """

    def __init__(self, hand: HandModel, root: meshcat.Visualizer):
        from pinocchio.visualize import MeshcatVisualizer
        from pinocchio.visualize.meshcat_visualizer import applyScalingOnHomegeneousTransform

        model = hand.model

        class PerJoint(MeshcatVisualizer):
            def getViewerNodeName(self, geometry_object: pin.GeometryObject, geometry_type: object) -> str:
                """The node of a geometry: below its parent joint's node (Pinocchio's API, overridden)."""
                return f"{self.viewerVisualGroupName}/{model.names[geometry_object.parentJoint]}/{geometry_object.name}"

        self.pin = PerJoint(model, None, hand.visual_model)
        self.pin.initViewer(viewer=root)
        self.pin.loadViewerModel(rootNodeName="hand")  # set_object of every visual, colours from the URDF
        self.group = self.pin.viewerVisualGroupName
        for geom in hand.visual_model.geometryObjects:  # the fixed offset of each geometry from its joint
            local = applyScalingOnHomegeneousTransform(geom.placement.homogeneous, geom.meshScale)
            root[self.pin.getViewerNodeName(geom, None)].set_transform(local)
        if self.group != SKIN_GROUP:
            raise ViewerError(f"Pinocchio named the skin's group {self.group!r}, the scene expects {SKIN_GROUP!r}")

    def joint_node(self, joint_id: int) -> str:
        """The node (relative to the scene root) that carries everything attached to a joint."""
        return joint_node(self.pin.model, joint_id)


def joint_node(model: pin.Model, joint_id: int) -> str:
    """The node (relative to the scene root) that carries the skin and frames attached to a joint."""
    return f"{SKIN_GROUP}/{model.names[joint_id]}"


class NodePlacer:
    """Where each moving node of the scene is for a pose: joint nodes, measured markers, residuals.

    Needs no viewer: :class:`HandScene` sends these placements for a live draw, and the replay
    (:mod:`handpin.viz.replay`) puts one per frame into an animation. :attr:`paths` are relative to
    the scene root (``vis[ROOT]``), in the order :meth:`placements` returns the 4x4 matrices.
    """

    def __init__(self, hand: HandModel):
        model = hand.model
        self.hand = hand
        self._data = model.createData()
        self.joint_ids = sorted(
            {int(g.parentJoint) for g in hand.visual_model.geometryObjects}
            | {int(model.frames[int(f)].parentJoint) for f in hand.marker_frame_ids}
        )
        self._marker_fids = [int(i) for i in hand.marker_frame_ids]
        self.joint_paths = [joint_node(model, j) for j in self.joint_ids]
        self.target_paths = [f"targets/{name}" for name in MARKER_NAMES]
        self.residual_paths = [f"residuals/{name}" for name in MARKER_NAMES]
        self.paths = [*self.joint_paths, *self.target_paths, *self.residual_paths]

    def placements(self, q: FloatArray, measured: FloatArray | None) -> list[FloatArray]:
        """The 4x4 placement of each node in :attr:`paths` [m, scene root frame] for a checked pose.

        ``q`` (27,) [rad]; ``measured`` (6, 3) [m, model frame] or None. A marker not measured
        (None, or a NaN row) hides its sphere and its residual (a transform that shrinks them to nothing).
        """
        model, data = self.hand.model, self._data
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        joints = [data.oMi[j].homogeneous for j in self.joint_ids]
        targets, residuals = [], []
        for i, fid in enumerate(self._marker_fids):
            if measured is None or not np.all(np.isfinite(measured[i])):
                targets.append(_HIDDEN)
                residuals.append(_HIDDEN)
                continue
            targets.append(_translation(measured[i]))
            residuals.append(segment_matrix(np.array(data.oMf[fid].translation), measured[i]))
        return [*joints, *targets, *residuals]


def check_markers(markers: ArrayLike, frames: int | None = None) -> FloatArray:
    """``markers`` as a (6, 3) float array [m, model frame] in MARKER_NAMES order, or (frames, 6, 3) per frame.

    NaN rows are markers not measured; any other shape is an InputError saying what is expected.
    """
    arr = np.asarray(markers, dtype=np.float64)
    shape = (len(MARKER_NAMES), 3) if frames is None else (frames, len(MARKER_NAMES), 3)
    if arr.shape != shape:
        per = "" if frames is None else " per frame"
        raise InputError(
            f"markers must be {shape} metres{per} in the order {MARKER_NAMES} (NaN rows for markers not measured), "
            f"got shape {arr.shape}"
        )
    return arr


class HandScene:
    """The hand, its markers and residuals in a meshcat viewer; :meth:`draw` updates them.

    Args:
        hand: the model to show.
        vis: a ``meshcat.Visualizer`` (connected to a server); the scene goes below ``vis[ROOT]``.
        camera: the initial view (the user can orbit freely afterwards).
        marker_radius: radius of the measured-marker spheres [m].
        residual_radius: radius of the marker-to-target cylinders [m].
        frame_axis_length: length of the marker-frame triads [m].
        resend_tolerance: a node whose transform changed by less than this
            (max abs entry difference: ~metres and ~radians) is not re-sent.
        reply_timeout: [s] to wait for the server to acknowledge a draw before
            :meth:`draw` raises ViewerError (the server is taken for dead).
    """

    def __init__(
        self,
        hand: HandModel,
        vis: meshcat.Visualizer,
        camera: ViewCamera | None = None,
        marker_radius: float = 0.0065,
        residual_radius: float = 0.0012,
        frame_axis_length: float = 0.02,
        resend_tolerance: float = 2e-5,
        reply_timeout: float = REPLY_TIMEOUT_S,
    ):
        import_meshcat()
        import meshcat.geometry as mg

        self.hand = hand
        self.vis = vis
        self.camera = camera or ViewCamera.for_hand(hand)
        self.stamp = 0
        self.resend_tolerance = float(resend_tolerance)
        self._root = vis[ROOT]
        self._wire = TransformWire(vis.window.zmq_url, reply_timeout)
        self._skin = _SkinVisualizer(hand, self._root)
        self.placer = NodePlacer(hand)
        self._sent: dict[str, FloatArray] = {}  # path -> the last matrix sent there
        self._paths = [self._root[p].path.lower() for p in self.placer.paths]  # absolute, as the wire sends them
        # The model's marker frames: triads fixed to their joint's node, so they cost nothing per draw.
        for fid in (int(i) for i in hand.marker_frame_ids):
            frame = hand.model.frames[fid]
            node = self._root[f"{self._skin.joint_node(int(frame.parentJoint))}/{frame.name}"]
            node.set_object(_triad(mg, frame_axis_length))
            node.set_transform(frame.placement.homogeneous)
        for name, target_path, residual_path in zip(
            MARKER_NAMES, self.placer.target_paths, self.placer.residual_paths, strict=True
        ):
            color = rgb_int(MARKER_RGB[name])
            emissive = rgb_int(0.35 * np.asarray(MARKER_RGB[name]))
            target = self._root[target_path]
            target.set_object(mg.Sphere(marker_radius), mg.MeshPhongMaterial(color=color, emissive=emissive))
            residual = self._root[residual_path]
            residual.set_object(mg.Cylinder(1.0, residual_radius), mg.MeshBasicMaterial(color=color))
            self._send(target.path.lower(), _HIDDEN)
            self._send(residual.path.lower(), _HIDDEN)
        self._wire.flush()
        vis["/Background"].set_property("top_color", list(BACKGROUND_TOP))
        vis["/Background"].set_property("bottom_color", list(BACKGROUND_BOTTOM))
        vis["/Axes"].set_property("visible", False)  # the world origin is the camera target, not the model's
        self.set_camera(self.camera)

    def _send(self, path: str, matrix: FloatArray, force: bool = False) -> None:
        """Queue a transform unless the node is already there (within ``resend_tolerance``)."""
        last = self._sent.get(path)
        if force or last is None or np.max(np.abs(matrix - last)) > self.resend_tolerance:
            self._wire.send(path, matrix)
            self._sent[path] = np.array(matrix, dtype=float)

    def close(self) -> None:
        """Close this scene's own connection (the nodes stay on the server)."""
        self._wire.close()

    def set_camera(self, camera: ViewCamera) -> None:
        """Point the browser's camera (meshcat's ``setCameraPreset`` is broken in 0.3.2, so set it directly)."""
        self.camera = camera
        target = np.asarray(camera.target)
        self._root.set_transform(_translation(-target))
        # Keep the grid as a table just below the elbow, which rests on it.
        self.vis["/Grid"].set_transform(_translation([0.0, 0.0, -0.04 - target[2]]))
        ex, ey, ez = camera.eye_offset()
        camera_object = self.vis[CAMERA_OBJECT]
        camera_object.set_property("position", [float(ex), float(ez), float(-ey)])  # three.js is y-up
        camera_object.set_property("fov", float(camera.fov_deg))
        self.vis[CAMERA_PATH].set_transform(np.eye(4))

    def show_camera(
        self, name: str, mMc: ArrayLike, K: ArrayLike, image_size: tuple[int, int], depth: float = 0.12
    ) -> None:
        """Draw a camera's viewing pyramid (arguments as in :func:`check_camera`)."""
        import meshcat.geometry as mg

        mMc, points = check_camera(name, mMc, K, image_size, depth)
        node = self._root[f"cameras/{name}"]
        node.set_object(
            mg.LineSegments(
                mg.PointsGeometry(points.T.astype(np.float32)), mg.LineBasicMaterial(color=rgb_int(FRUSTUM_RGB))
            )
        )
        node.set_transform(mMc)

    def draw(self, q: ArrayLike, targets: ArrayLike | None = None, stamp: int | None = None) -> int:
        """Show the model at ``q`` (27,) [rad] and the measured markers ``targets`` (6, 3) [m] or None.

        ``stamp`` is the number to publish for this draw (default: the last one + 1);
        it is returned, and :func:`ready_js` waits for it. Sends at most one
        meshcat command per joint, target and residual (40 here) plus the stamp,
        skipping nodes that did not move.
        """
        q = self.hand.check_q(q)
        measured = None if targets is None else check_markers(targets)
        for path, matrix in zip(self._paths, self.placer.placements(q, measured), strict=True):
            self._send(path, matrix)
        self.stamp = self.stamp + 1 if stamp is None else int(stamp)
        self._send(STAMP_PATH, _translation([self.stamp, 0.0, 0.0]), force=True)
        self._wire.flush()
        return self.stamp


def _triad(mg: ModuleType, length: float) -> meshcat.geometry.LineSegments:
    """x, y, z axes in red, green, blue, ``length`` [m] long, as meshcat line segments."""
    points = np.array(
        [[0, 0, 0], [length, 0, 0], [0, 0, 0], [0, length, 0], [0, 0, 0], [0, 0, length]], dtype=np.float32
    ).T
    colors = np.array(
        [[1, 0, 0], [1, 0.3, 0.3], [0, 0.8, 0], [0.3, 1, 0.3], [0, 0.3, 1], [0.3, 0.5, 1]], dtype=np.float32
    ).T
    return mg.LineSegments(mg.PointsGeometry(points, color=colors), mg.LineBasicMaterial(vertexColors=True))
