"""One object of the room, how it is painted into one camera's image, and where all of them are in a frame.

:class:`RoomObject` is what :class:`~handpin.synthetic.room.Room` places; :func:`paint_object`
draws a wall object (a disc, a ring, a box or a ball) through one camera, anti-aliased at
sub-pixel positions, with its label in an id image, and says where it landed;
:class:`ClutterTruth` is one frame's truth of every object in both images.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import cv2
import numpy as np

from handpin.synthetic.images import draw_sphere
from handpin.synthetic.rig import project_camera_frame

if TYPE_CHECKING:
    import numpy.typing as npt

    from handpin.synthetic.images import BGR
    from handpin.types import BoolArray, FloatArray, Image, IntArray

DISC, BOX, BALL, RING = "disc", "box", "ball", "ring"
_RIM = 36  # points on a disc's projected outline
_SHIFT = 4  # fixed-point bits for OpenCV drawing
_ONE = 1 << _SHIFT
_BALL_AMBIENT = 0.6  # rim brightness of a ball on the wall


@dataclass(frozen=True, eq=False)
class RoomObject:
    """One object of the room.

    Attributes:
        kind: ``"disc"`` (a flat round thing), ``"ring"``, ``"box"`` (a book, a box, a bar) or ``"ball"``.
        place: ``"wall"`` (static, behind the hand), ``"near"`` (static, at hand depth) or ``"moving"``.
        marker: the marker whose colour it has (``MARKER_NAMES`` index); the moving ball's first colour.
        size: ``"speck"``, ``"small"``, ``"marker"``, ``"large"`` or ``"shaped"`` (a ring or a bar): its
            apparent size over a marker's (:data:`~handpin.synthetic.room.SIZE_RATIOS`).
        dark: a darker room version of the colour rather than the marker's paint.
        bgr: its colour (before shading).
        center: (3,) [m, left-camera frame] the point its image centre is the projection of: a ball's
            or disc's centre, a box's front face centre; the moving ball's at t = 0.
        radius: [m] a ball's, disc's or ring's (outer) radius; half the longer side of a box's front face.
        axes: (3, 3) columns: the object's x, y and its normal toward the cameras [left-camera frame].
        half_size: a box's half sides along ``axes`` [m] (0 for the others).
        inner: a ring's inner radius [m] (0 for the others).
    """

    kind: str
    place: str
    marker: int
    size: str
    dark: bool
    bgr: BGR
    center: FloatArray
    radius: float
    axes: FloatArray
    half_size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inner: float = 0.0


@dataclass(frozen=True)
class WallProjection:
    """One wall object in one camera: what the background painting gives the truth."""

    uv: FloatArray  # (2,) [px]
    radius_px: float
    area: float  # [px] the pixels it owns alone (its outline less a ring's hole), inside the image or not


@dataclass(frozen=True, eq=False)
class ClutterTruth:
    """Where every room object is in one frame (rows: :attr:`~handpin.synthetic.room.Room.objects` order).

    Attributes:
        objects: the room's objects.
        centers: (n, 3) [m, left-camera frame].
        markers: (n,) the marker colour of each object in this frame.
        uv_left, uv_right: (n, 2) projected centres [px, distorted]; NaN behind the camera.
        radius_left, radius_right: (n,) apparent radius (of the disc of its outline's area) [px].
        coverage_left, coverage_right: (n,) fraction of each object's outline in the image and not
            hidden by the hand or by nearer objects, 0..1.
        visible_left, visible_right: (n,) ``coverage >= VISIBLE_COVERAGE``.
    """

    objects: tuple[RoomObject, ...]
    centers: FloatArray
    markers: IntArray
    uv_left: FloatArray
    uv_right: FloatArray
    radius_left: FloatArray
    radius_right: FloatArray
    coverage_left: FloatArray
    coverage_right: FloatArray
    visible_left: BoolArray
    visible_right: BoolArray

    def lookalikes(self, marker: int, camera: str) -> IntArray:
        """Indices of the marker-sized objects of ``marker``'s colour in sight of ``camera`` ("left"/"right")."""
        visible = self.visible_left if camera == "left" else self.visible_right
        sized = np.array([o.size == "marker" for o in self.objects], bool)
        return np.flatnonzero(visible & sized & (self.markers == marker))

    def swapped(self) -> ClutterTruth:
        """The same truth with the two images exchanged (for frames whose left and right are swapped)."""
        return ClutterTruth(
            self.objects,
            self.centers,
            self.markers,
            self.uv_right,
            self.uv_left,
            self.radius_right,
            self.radius_left,
            self.coverage_right,
            self.coverage_left,
            self.visible_right,
            self.visible_left,
        )


def paint_object(
    image: Image, ids: Image, obj: RoomObject, label: int, R: FloatArray, T: FloatArray, K: FloatArray, D: FloatArray
) -> WallProjection:
    """Paint one wall object into ``image`` (its label into ``ids``); returns its projection."""
    center_c = R @ obj.center + T
    uv = project_camera_frame(center_c[None], K, D)[0]
    if obj.kind == BALL:
        distance = float(np.linalg.norm(center_c))
        r_px = float(K[0, 0]) * obj.radius / math.sqrt(max(distance**2 - obj.radius**2, 1e-12))
        draw_sphere(image, uv, r_px, obj.bgr, ambient=_BALL_AMBIENT)
        cv2.circle(ids, _point(uv), int(round(r_px * _ONE)), label, -1, cv2.LINE_8, _SHIFT)
        return WallProjection(uv, r_px, math.pi * r_px**2)
    axes_c = R @ obj.axes
    if obj.kind in (DISC, RING):
        angles = np.linspace(0.0, 2 * math.pi, _RIM, endpoint=False)
        circle = np.cos(angles)[:, None] * axes_c[:, 0] + np.sin(angles)[:, None] * axes_c[:, 1]
        outline = project_camera_frame(center_c + obj.radius * circle, K, D)
        contours = [_fixed(outline).reshape(-1, 1, 2)]
        hole = 0.0
        if obj.kind == RING:  # the inner circle, the other way round: a hole
            inner = project_camera_frame(center_c + obj.inner * circle[::-1], K, D)
            contours.append(_fixed(inner).reshape(-1, 1, 2))
            hole = float(cv2.contourArea(inner.astype(np.float32)))
        cv2.fillPoly(image, contours, obj.bgr, cv2.LINE_AA, _SHIFT)
        cv2.fillPoly(ids, contours, label, cv2.LINE_8, _SHIFT)
    else:
        outline, hole = _paint_box(image, ids, obj, label, center_c, axes_c, K, D), 0.0
    area = float(cv2.contourArea(cv2.convexHull(outline.astype(np.float32))))
    return WallProjection(uv, math.sqrt(area / math.pi), area - hole)


def _paint_box(
    image: Image,
    ids: Image,
    obj: RoomObject,
    label: int,
    front_c: FloatArray,
    axes_c: FloatArray,
    K: FloatArray,
    D: FloatArray,
) -> FloatArray:
    """The box's faces that face the camera, the front one in full colour, the others darker."""
    a, b, d = obj.half_size
    body = front_c - d * axes_c[:, 2]  # the box's centre, behind its front face
    signs = np.array([[sx, sy, sz] for sz in (-1, 1) for sy in (-1, 1) for sx in (-1, 1)], float)
    corners = body + (signs * np.array([a, b, d])) @ axes_c.T
    uv = project_camera_frame(corners, K, D)
    faces = (
        ((0, 2, 6, 4), 0, -1.0),
        ((1, 3, 7, 5), 0, 1.0),
        ((0, 1, 5, 4), 1, -1.0),
        ((2, 3, 7, 6), 1, 1.0),
        ((0, 1, 3, 2), 2, -1.0),
        ((4, 5, 7, 6), 2, 1.0),
    )
    for face, axis, sign in faces:
        normal = sign * axes_c[:, axis]
        face_center = corners[list(face)].mean(axis=0)
        if normal @ -face_center <= 0:
            continue
        shade = 1.0 if (axis == 2 and sign > 0) else 0.7
        quad = _fixed(uv[list(face)]).reshape(-1, 1, 2)
        cv2.fillConvexPoly(image, quad, shaded(obj.bgr, shade), cv2.LINE_AA, _SHIFT)
        cv2.fillConvexPoly(ids, quad, label, cv2.LINE_8, _SHIFT)
    return uv


def shaded(bgr: Sequence[float], shade: float) -> BGR:
    """``bgr`` times ``shade``, rounded and clipped to 0..255 (how an object is lit)."""
    b, g, r = (int(round(min(max(c * shade, 0.0), 255.0))) for c in bgr)
    return b, g, r


def _fixed(uv: FloatArray) -> npt.NDArray[np.int32]:
    """(N, 2) sub-pixel positions as OpenCV fixed point (``_SHIFT`` bits); NaN far outside."""
    return np.round(np.clip(np.nan_to_num(np.asarray(uv, float), nan=-1e5), -1e5, 1e5) * _ONE).astype(np.int32)


def _point(uv: FloatArray) -> tuple[int, int]:
    """One sub-pixel position as an OpenCV fixed-point point."""
    x, y = _fixed(np.asarray(uv, float).reshape(1, 2))[0].tolist()
    return int(x), int(y)
